"""The swarm link's state messages as raw MAVLink 2 packets, without pymavlink (pure).

The five messages a publish carries (HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT,
NAMED_VALUE_FLOAT, NAMED_VALUE_INT of the common dialect, which ardupilotmega includes)
as precompiled ``struct`` formats with their fields in wire order (MAVLink sorts them
by type size), their CRC_EXTRA, and:

- :func:`build_packet`: a MAVLink 2 packet of a payload, as pymavlink's ``pack``
  makes it byte for byte (trailing zeros of the payload cut, at least one byte kept;
  X.25 CRC over the header after the magic, the payload and CRC_EXTRA; with a key the
  13-byte signature: link_id, 48-bit timestamp [10 us], first 6 bytes of
  SHA-256(key + packet));
- :func:`state_fields`: the CRC check of a received packet and its fields (a payload
  cut by the sender is padded back with zeros; a longer one is read to the message's
  length, as pymavlink does). ``char`` arrays come back as pymavlink gives them: up to
  the first NUL, decoded as ASCII with replacement characters.

The CRC is :func:`uavcore.mavlink_frames.x25_crc` (CRC-16/MCRF4XX, in C through
``binascii``). Packets are checked against pymavlink in the tests.
"""

from __future__ import annotations

import binascii
import hashlib
import struct
from typing import Any, NamedTuple

from uavcore.mavlink_frames import CRC_LEN, IFLAG_SIGNED, MAGIC_V2, SIGNATURE_LEN, x25_crc
from uavcore.mavlink_frames import HEADER_LEN_V2 as HEADER_LEN
from uavcore.mavlink_frames import REVERSED_BITS as _REVERSED_BITS

_HEADER = struct.Struct("<7BHB")
_CRC = struct.Struct("<H")
_SIGNING_TRAILER = struct.Struct("<BQ")
"""link_id then the timestamp; only its first 7 bytes go out (a 48-bit timestamp)."""


class MessageSpec(NamedTuple):
    """One message's wire layout.

    Attributes:
        msgid: MAVLink message id.
        name: its name (pymavlink's ``get_type()``).
        crc_extra: the CRC_EXTRA seed of its definition.
        payload: the full payload's struct format (fields in wire order).
        field_names: the fields in wire order (pymavlink's ``ordered_fieldnames``).
    """

    msgid: int
    name: str
    crc_extra: int
    payload: struct.Struct
    field_names: tuple[str, ...]


HEARTBEAT = MessageSpec(
    0,
    "HEARTBEAT",
    50,
    struct.Struct("<IBBBBB"),
    ("custom_mode", "type", "autopilot", "base_mode", "system_status", "mavlink_version"),
)
ATTITUDE = MessageSpec(
    30,
    "ATTITUDE",
    39,
    struct.Struct("<Iffffff"),
    ("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
)
GLOBAL_POSITION_INT = MessageSpec(
    33,
    "GLOBAL_POSITION_INT",
    104,
    struct.Struct("<IiiiihhhH"),
    ("time_boot_ms", "lat", "lon", "alt", "relative_alt", "vx", "vy", "vz", "hdg"),
)
NAMED_VALUE_FLOAT = MessageSpec(
    251, "NAMED_VALUE_FLOAT", 170, struct.Struct("<If10s"), ("time_boot_ms", "value", "name")
)
NAMED_VALUE_INT = MessageSpec(
    252, "NAMED_VALUE_INT", 44, struct.Struct("<Ii10s"), ("time_boot_ms", "value", "name")
)
STATE_SPECS: dict[int, MessageSpec] = {
    s.msgid: s
    for s in (HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT, NAMED_VALUE_FLOAT, NAMED_VALUE_INT)
}
"""The state messages by id."""
NAME_FIELD = 2
"""Index of ``name`` in the NAMED_VALUE_* fields."""
_NAMED_IDS = frozenset({NAMED_VALUE_FLOAT.msgid, NAMED_VALUE_INT.msgid})
_CRC_EXTRA = {s.msgid: bytes((s.crc_extra,)) for s in STATE_SPECS.values()}
_HEADER_TAIL = {
    s.msgid: (s.msgid & 0xFFFF, s.msgid >> 16, bytes((_REVERSED_BITS[s.crc_extra],)))
    for s in STATE_SPECS.values()
}
"""Per message: the header's msgid fields, and CRC_EXTRA bit-reversed."""


def build_packet(
    spec: MessageSpec,
    payload: bytes,
    seq: int,
    sysid: int,
    compid: int,
    key: bytes | None = None,
    link_id: int = 0,
    timestamp: int = 0,
) -> bytes:
    """One MAVLink 2 packet of a full-length ``payload``; signed with ``key`` when given.

    Args:
        spec: the message.
        payload: its fields packed with ``spec.payload``.
        seq: sequence number 0..255.
        sysid, compid: the sender.
        key: 32-byte signing key, or None (unsigned).
        link_id: signing link id.
        timestamp: signing timestamp [10 us since 2015-01-01].
    """
    body = payload.rstrip(b"\x00") or payload[:1]
    msgid = spec.msgid
    head = _HEADER.pack(
        MAGIC_V2,
        len(body),
        IFLAG_SIGNED if key is not None else 0,
        0,
        seq,
        sysid,
        compid,
        msgid & 0xFFFF,
        msgid >> 16,
    )
    unsigned = head + body
    packet = unsigned + _CRC.pack(x25_crc(unsigned[1:] + _CRC_EXTRA[msgid]))
    if key is None:
        return packet
    packet += _SIGNING_TRAILER.pack(link_id, timestamp)[:7]
    return packet + hashlib.sha256(key + packet).digest()[:6]


def build_packets(
    payloads: list[tuple[MessageSpec, bytes]], seq: int, sysid: int, compid: int
) -> list[bytes]:
    """Unsigned :func:`build_packet` of each full-length payload, in order, with sequence
    numbers from ``seq`` (mod 256): the same bytes, with the loop's lookups hoisted and
    the CRC taken as ``crc_hqx`` of the bit-reversed packet (as ``x25_crc`` does)."""
    out = []
    pack_header = _HEADER.pack
    pack_crc = _CRC.pack
    rev = _REVERSED_BITS
    crc_hqx = binascii.crc_hqx
    for spec, payload in payloads:
        body = payload.rstrip(b"\x00") or payload[:1]
        lo, hi, extra = _HEADER_TAIL[spec.msgid]
        unsigned = pack_header(MAGIC_V2, len(body), 0, 0, seq, sysid, compid, lo, hi) + body
        c = crc_hqx(extra, crc_hqx(unsigned[1:].translate(rev), 0xFFFF))
        out.append(unsigned + pack_crc(rev[c & 0xFF] << 8 | rev[c >> 8]))
        seq = (seq + 1) & 0xFF
    return out


def state_fields(packet: bytes, msgid: int, incompat_flags: int) -> tuple[Any, ...] | None:
    """The fields of a whole MAVLink 2 packet of a state message, in wire order.

    Args:
        packet: the packet, magic to CRC (and signature).
        msgid, incompat_flags: from its header.

    Returns:
        The values as pymavlink decodes them: ints, floats (float32 widened), and the
        ``name`` of NAMED_VALUE_* as a ``str`` (up to the first NUL, ASCII, bad bytes
        replaced); None if it is not one: another message id, MAVLink 1, unknown
        incompat flags, or a bad CRC.
    """
    spec = STATE_SPECS.get(msgid)
    if spec is None or packet[0] != MAGIC_V2 or incompat_flags & ~IFLAG_SIGNED:
        return None
    end = len(packet) - (CRC_LEN + SIGNATURE_LEN if incompat_flags else CRC_LEN)
    if packet[end] | packet[end + 1] << 8 != x25_crc(packet[1:end] + _CRC_EXTRA[msgid]):
        return None
    body = packet[HEADER_LEN:end]
    size = spec.payload.size
    if len(body) < size:  # trailing zeros cut by the sender
        body += bytes(size - len(body))
    fields = spec.payload.unpack_from(body)
    if msgid in _NAMED_IDS:
        name = fields[NAME_FIELD].split(b"\x00", 1)[0].decode("ascii", "replace")
        return (fields[0], fields[1], name)
    return fields
