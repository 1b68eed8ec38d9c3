"""SET_ATTITUDE_TARGET (id 82) as an unsigned MAVLink 2 packet, without pymavlink (pure).

The companion sends one per control tick; pymavlink builds it through a message object,
a header object, a ``bytearray`` and its CRC class (about 5 us). :func:`pack_attitude_target`
gives the same bytes from one precompiled ``struct`` (the ardupilotmega definition's
fields in wire order, ``time_boot_ms, q[4], body rates[3], thrust, target_system,
target_component, type_mask``; no extension fields), as pymavlink's ``MAVLink_message._pack``
makes them for MAVLink 2: trailing zero bytes of the payload cut (at least one kept),
the 10-byte header, and the X.25 CRC (:func:`uavcore.mavlink_frames.crc_field`) over the
header after the magic, the payload and CRC_EXTRA. With a non-zero type_mask (the last
payload byte) nothing is cut, and header and payload are one ``struct`` pack. Signed
links keep pymavlink's own packing (tests/companion/test_loop_attitude_packet.py
compares the two).
"""

from __future__ import annotations

import struct

from uavcore.mavlink_frames import MAGIC_V2, crc_field

MSG_ID = 82
"""MAVLINK_MSG_ID_SET_ATTITUDE_TARGET."""
CRC_EXTRA = 49
"""CRC_EXTRA of SET_ATTITUDE_TARGET."""

_PAYLOAD = struct.Struct("<I4fffffBBB")
"""pymavlink's payload format of the message (its ``unpacker``)."""
_HEADER = struct.Struct("<7BHB")
"""MAVLink 2 header: magic, len, incompat, compat, seq, sysid, compid, msgid (24 bits)."""
_UNCUT = struct.Struct(_HEADER.format + _PAYLOAD.format[1:])
"""Header and whole payload in one: a packet whose last payload byte (type_mask) is
not zero keeps its whole payload on the wire."""


def pack_attitude_target(
    seq: int,
    sysid: int,
    compid: int,
    time_boot_ms: int,
    target_system: int,
    target_component: int,
    type_mask: int,
    q_frd_to_ned: tuple[float, float, float, float] | list[float],
    body_rates_frd_rad_s: tuple[float, float, float],
    thrust: float,
) -> bytes:
    """One unsigned MAVLink 2 SET_ATTITUDE_TARGET packet, byte for byte pymavlink's.

    Args:
        seq: packet sequence number 0..255.
        sysid, compid: the sender.
        time_boot_ms: stamp [ms], 0..2^32-1.
        target_system, target_component: the autopilot.
        type_mask: ATTITUDE_TARGET_TYPEMASK bits (7: ignore the body rates).
        q_frd_to_ned: attitude [w, x, y, z] (sent as float32).
        body_rates_frd_rad_s: body roll, pitch, yaw rates [rad/s] (float32).
        thrust: the wire thrust (float32).

    Raises ``struct.error`` for a value out of its field's range, as pymavlink does.
    """
    w, x, y, z = q_frd_to_ned
    p, q, r = body_rates_frd_rad_s
    if type_mask:
        unsigned = _UNCUT.pack(
            MAGIC_V2, _PAYLOAD.size, 0, 0, seq, sysid, compid, MSG_ID, 0,
            time_boot_ms, w, x, y, z, p, q, r, thrust, target_system, target_component, type_mask,
        )  # fmt: skip
    else:
        payload = _PAYLOAD.pack(
            time_boot_ms, w, x, y, z, p, q, r, thrust, target_system, target_component, type_mask
        )
        body = payload.rstrip(b"\x00") or payload[:1]
        head = _HEADER.pack(MAGIC_V2, len(body), 0, 0, seq, sysid, compid, MSG_ID, 0)
        unsigned = head + body
    return unsigned + crc_field(unsigned, CRC_EXTRA)
