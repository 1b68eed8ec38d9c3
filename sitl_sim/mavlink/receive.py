"""Fast decoding of the common incoming datagram: clean unsigned MAVLink 2 hot messages.

In lockstep every companion sends one SET_ATTITUDE_TARGET per tick (and a HEARTBEAT
per second, a few COMMAND_LONGs); pymavlink's ``parse_buffer`` walks each datagram
byte by byte through its legacy parser. :func:`decode_datagram` gives, for a datagram
made only of well-formed frames of :data:`HOT_MSG_IDS`, the same message objects
``parse_buffer`` would (same class, fields, ``get_msgbuf()`` bytes, header, CRC),
from one header walk (:func:`uavcore.mavlink_frames.split_frames`; a datagram that is
exactly one unsigned MAVLink 2 frame, the usual case, is recognised from its first
header directly), one C CRC (:func:`uavcore.mavlink_frames.x25_crc`) and one
``struct`` unpack per frame.

Every other datagram gives None, and the endpoint parses it with pymavlink as before,
so each drop counter and reply stays pymavlink's: garbage or an incomplete trailing
frame anywhere in it, MAVLink 1, any incompat flag (signed frames included), an id
outside :data:`HOT_MSG_IDS`, a bad CRC. Nothing is filtered here: signing, targets
and own echoes are the endpoint's (``VehicleEndpoint._accept``), on these objects.

Decoding follows ``MAVLink.decode`` of the ardupilotmega dialect: a MAVLink 2 payload
shorter than the message (trailing zeros cut by the sender) is padded with zeros, a
longer one cut; fields are put in declaration order, arrays as lists, strings cut at
the first trailing NUL. What is not reproduced: pymavlink's parser statistics
(``total_packets_received`` and the like), which nothing reads.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavcore.mavlink_frames import CRC_LEN, HEADER_LEN_V2, MAGIC_V2, split_frames, x25_crc

HOT_MSG_IDS = frozenset(
    {
        mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        mavlink2.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
    }
)
"""Message ids decoded here; any other id sends its datagram to pymavlink's parser."""

_OVERHEAD_V2 = HEADER_LEN_V2 + CRC_LEN
"""bytes of an unsigned MAVLink 2 frame besides its payload"""
_PYMAVLINK_HEADER_LEN_V1 = 6
"""pymavlink slices ``_payload`` from this offset for MAVLink 2 frames too (kept as is)."""


@dataclass(frozen=True)
class MessageLayout:
    """How ``MAVLink.decode`` turns one message's payload into its constructor's arguments.

    Attributes:
        cls: the pymavlink message class.
        crc_extra: the CRC_EXTRA byte, as a 1-byte string appended to the CRC input.
        size: payload size of the full message (extensions included) [bytes].
        fields: per constructor argument, in declaration order, ``(index, count)`` into
            the unpacked tuple: ``count == 0`` a scalar (or a string), else an array
            of ``count`` values (a list).
        strings: positions of the arguments that are strings (NULs stripped on the right).
    """

    cls: type[mavlink2.MAVLink_message]
    crc_extra: bytes
    size: int
    fields: tuple[tuple[int, int], ...]
    strings: tuple[int, ...]

    @staticmethod
    def of(cls: type[mavlink2.MAVLink_message]) -> MessageLayout:
        """The layout of ``cls``, from its ``orders``, ``lengths`` and ``unpacker``."""
        lengths = list(cls.lengths)
        orders = list(cls.orders)
        sample = cls.unpacker.unpack(bytes(cls.unpacker.size))
        fields: list[tuple[int, int]] = []
        if sum(lengths) == len(lengths):  # no arrays: one unpacked value per field
            fields = [(orders[i], 0) for i in range(len(sample))]
        else:
            for order in orders:
                n = lengths[order]
                tip = sum(lengths[:order])
                scalar = n == 1 or isinstance(sample[tip], bytes)
                fields.append((tip, 0 if scalar else n))
        strings = tuple(
            i for i, (tip, n) in enumerate(fields) if n == 0 and isinstance(sample[tip], bytes)
        )
        return MessageLayout(
            cls, bytes((cls.crc_extra,)), cls.unpacker.size, tuple(fields), strings
        )


LAYOUTS: dict[int, MessageLayout] = {
    msgid: MessageLayout.of(mavlink2.mavlink_map[msgid]) for msgid in sorted(HOT_MSG_IDS)
}
"""Layouts of the hot messages, by id."""


def decode_frame(
    layout: MessageLayout, data: bytes, msgid: int, sysid: int, compid: int, seq: int
) -> mavlink2.MAVLink_message | None:
    """The message of one unsigned MAVLink 2 frame ``data`` of ``layout``; None on a bad CRC.

    Args:
        layout: the message's layout (``LAYOUTS[msgid]``).
        data: the whole frame, magic to CRC, incompat flags 0 (the caller checks).
        msgid, sysid, compid, seq: from its header.
    """
    end = len(data) - CRC_LEN
    crc = data[end] | data[end + 1] << 8
    if x25_crc(data[1:end] + layout.crc_extra) != crc:
        return None
    payload = data[HEADER_LEN_V2:end]
    short = layout.size - len(payload)
    if short > 0:
        payload += bytes(short)
    elif short < 0:
        payload = payload[: layout.size]
    t = layout.cls.unpacker.unpack(payload)
    args: list[object] = [t[i] if n == 0 else list(t[i : i + n]) for i, n in layout.fields]
    for i in layout.strings:
        args[i] = t[layout.fields[i][0]].rstrip(b"\x00")
    msg = layout.cls(*args)
    buf = bytearray(data)
    msg._msgbuf = buf
    msg._payload = buf[_PYMAVLINK_HEADER_LEN_V1:end]
    msg._crc = crc
    msg._header = mavlink2.MAVLink_header(msgid, 0, data[3], data[1], seq, sysid, compid)
    return msg


def decode_datagram(data: bytes) -> list[mavlink2.MAVLink_message] | None:
    """Every message of a datagram of clean hot frames (see the module docstring), or None.

    None means: parse ``data`` with pymavlink (anything else in it, or nothing at all).
    """
    n = len(data)
    if n >= _OVERHEAD_V2 and data[0] == MAGIC_V2 and data[2] == 0 and data[1] + _OVERHEAD_V2 == n:
        # exactly one unsigned MAVLink 2 frame (the lockstep set-point): its header alone
        # says so, and split_frames' tuples cost more than the rest when caches are cold
        msgid = data[7] | data[8] << 8 | data[9] << 16
        layout = LAYOUTS.get(msgid)
        if layout is None:
            return None
        msg = decode_frame(layout, data, msgid, data[5], data[6], data[4])
        return None if msg is None else [msg]
    split = split_frames(data)
    frames = split.frames
    if split.garbage_runs or split.rest != len(data) or not frames:
        return None
    out: list[mavlink2.MAVLink_message] = []
    for msgid, sysid, compid, incompat, seq, frame in frames:
        layout = LAYOUTS.get(msgid)
        if layout is None or incompat or frame[0] != MAGIC_V2:
            return None
        msg = decode_frame(layout, frame, msgid, sysid, compid, seq)
        if msg is None:
            return None
        out.append(msg)
    return out


_SET_ATTITUDE_TARGET = LAYOUTS[mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET]
_SAT_ID_BYTES = mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET.to_bytes(3, "little")
"""the message id as it stands in a MAVLink 2 header (bytes 7-9)"""
_SAT_FORMAT = "<I4fffffBBB"
"""the payload layout ``decode_set_attitude_target`` documents (pymavlink's, checked)"""
_SAT_FAST = _SET_ATTITUDE_TARGET.cls.unpacker.format == _SAT_FORMAT
"""False if another pymavlink lays the message out otherwise: then never the fast path"""


def decode_set_attitude_target(data: bytes) -> tuple[Any, ...] | None:
    """The unpacked payload of a datagram that is exactly one clean SET_ATTITUDE_TARGET.

    The lockstep set-point, without a message object: for a datagram that is one unsigned
    MAVLink 2 frame (incompat flags 0) of SET_ATTITUDE_TARGET with a good CRC and no
    bytes beyond the base payload, the payload's values as ``MAVLink.decode`` unpacks them
    (zeros for a payload cut short), in wire order: ``(time_boot_ms, q[0..3],
    body_roll_rate, body_pitch_rate, body_yaw_rate, thrust, target_system,
    target_component, type_mask)``. Anything else gives None (the caller takes the general
    path); that includes a payload that carries the ``thrust_body`` extension, which this
    dialect's message lacks (:func:`set_attitude_target_thrust_body` reads it there).
    """
    n = len(data)
    if (
        not _SAT_FAST
        or n < _OVERHEAD_V2
        or data[0] != MAGIC_V2
        or data[2] != 0
        or data[1] + _OVERHEAD_V2 != n
        or data[1] > _SET_ATTITUDE_TARGET.size
        or data[7:10] != _SAT_ID_BYTES
    ):
        return None
    end = n - CRC_LEN
    if x25_crc(data[1:end] + _SET_ATTITUDE_TARGET.crc_extra) != data[end] | data[end + 1] << 8:
        return None
    payload = data[HEADER_LEN_V2:end]
    short = _SET_ATTITUDE_TARGET.size - len(payload)
    if short > 0:
        payload += bytes(short)
    return _SET_ATTITUDE_TARGET.cls.unpacker.unpack(payload)


SAT_BASE_PAYLOAD_LEN = 39
"""SET_ATTITUDE_TARGET's payload without extensions [bytes] (common.xml)"""
_THRUST_BODY = struct.Struct("<3f")
"""the ``thrust_body`` extension, float[3], right after the base payload"""


def set_attitude_target_thrust_body(frame: bytes | bytearray) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET's ``thrust_body`` (a MAVLink 2 extension, float[3]) from its frame.

    The pymavlink dialect in use has no such field, so its message drops the bytes; PX4
    flies them when type_mask has THRUST_BODY_SET. ``frame`` is one complete frame as
    received (``get_msgbuf()``); a MAVLink 1 frame has no extensions, and a payload cut
    short (MAVLink 2 trims trailing zeros) reads as zeros, as the protocol says.
    """
    if len(frame) < HEADER_LEN_V2 or frame[0] != MAGIC_V2:
        return (0.0, 0.0, 0.0)
    payload = bytes(frame[HEADER_LEN_V2 : HEADER_LEN_V2 + frame[1]])
    ext = payload[SAT_BASE_PAYLOAD_LEN : SAT_BASE_PAYLOAD_LEN + _THRUST_BODY.size]
    return _THRUST_BODY.unpack(ext + bytes(_THRUST_BODY.size - len(ext)))
