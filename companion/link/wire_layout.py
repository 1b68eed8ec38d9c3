"""What the receive path needs to know about a message without decoding it.

For a packet split out by :func:`uavcore.mavlink_frames.split_frames`, the link needs
to accept or reject it as pymavlink's ``MAVLink.decode`` would (CRC with the message's
CRC extra byte; unknown ids are accepted unchecked, as ``MAVLink_unknown``), and, for
a message whose content it does not use, only its ``time_boot_ms`` field (the
autopilot clock that paces lockstep ticks). :func:`wire_layouts` reads both from a
pymavlink dialect's message classes; :func:`crc_ok` and :func:`read_uint32` work on
the raw packet bytes.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from uavcore.mavlink_frames import (
    CRC_LEN,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    SIGNATURE_LEN,
    x25_crc,
)

_FIELD = re.compile(r"(\d*)([a-zA-Z])")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")


@dataclass(frozen=True, slots=True)
class WireLayout:
    """One message type of the dialect, as seen on the wire.

    Attributes:
        name: message name (``msg.get_type()``).
        crc_extra: the CRC extra byte of its definition.
        time_boot_ms_offset: byte offset of its uint32 ``time_boot_ms`` field in the
            (zero-padded) payload, or None if it has no such field [bytes].
    """

    name: str
    crc_extra: int
    time_boot_ms_offset: int | None


def field_offset(msgtype: Any, field: str) -> int:
    """Byte offset of ``field`` in the wire payload of a pymavlink message class.

    The wire order is ``ordered_fieldnames``; ``unpacker.format`` holds one struct
    token per field in that order (``'4f'`` for an array), little endian, unpadded.
    """
    tokens = _FIELD.findall(msgtype.unpacker.format.lstrip("<"))
    names = list(msgtype.ordered_fieldnames)
    if len(tokens) != len(names):
        raise ValueError(f"{msgtype.msgname}: {len(tokens)} format tokens, {len(names)} fields")
    k = names.index(field)
    return struct.calcsize("<" + "".join(count + code for count, code in tokens[:k]))


def wire_layouts(mavlink_map: dict[int, Any]) -> dict[int, WireLayout]:
    """Layouts of every message class of a dialect's ``mavlink_map`` (msgid -> class)."""
    out: dict[int, WireLayout] = {}
    for msgid, msgtype in mavlink_map.items():
        offset = None
        if "time_boot_ms" in msgtype.fieldnames:
            i = msgtype.fieldnames.index("time_boot_ms")
            if msgtype.fieldtypes[i] != "uint32_t":
                raise ValueError(f"{msgtype.msgname}.time_boot_ms is {msgtype.fieldtypes[i]}")
            offset = field_offset(msgtype, "time_boot_ms")
        out[msgid] = WireLayout(msgtype.msgname, int(msgtype.crc_extra), offset)
    return out


@dataclass(frozen=True, slots=True)
class FieldsReader:
    """Some scalar fields of one message type, read from the bytes of an unsigned
    MAVLink 2 packet with the values pymavlink's ``MAVLink.decode`` gives them.

    As ``decode``: the payload is zero-padded to the message's full size (MAVLink 2
    trailing-zero truncation) and bytes beyond it are ignored; the whole payload is
    unpacked by the message's own wire struct and the fields are picked from it.

    Attributes:
        payload: the message's wire payload struct (extensions included), little endian.
        pick: the fields' values, in the order asked, from the unpacked payload tuple.
    """

    payload: struct.Struct
    pick: Callable[[tuple[Any, ...]], tuple[Any, ...]]

    def read(self, packet: bytes) -> tuple[Any, ...]:
        """The fields of ``packet`` (an unsigned MAVLink 2 packet of this message)."""
        size = self.payload.size
        length = packet[1]
        if length >= size:
            return self.pick(self.payload.unpack_from(packet, HEADER_LEN_V2))
        body = packet[HEADER_LEN_V2 : HEADER_LEN_V2 + length]
        return self.pick(self.payload.unpack(body + bytes(size - length)))


def fields_reader(msgtype: Any, fields: tuple[str, ...]) -> FieldsReader:
    """A :class:`FieldsReader` of ``fields`` (scalar numeric fields, not arrays or
    strings) of the pymavlink message class ``msgtype``.

    A field's position in the unpacked tuple is the items of the struct tokens before
    it in wire order (``ordered_fieldnames``): a ``'4f'`` array gives 4, a ``'20s'``
    string 1.
    """
    tokens = _FIELD.findall(msgtype.unpacker.format.lstrip("<"))
    names = list(msgtype.ordered_fieldnames)
    if len(tokens) != len(names) or not fields:
        raise ValueError(f"{msgtype.msgname}: cannot read {fields}")
    items = [1 if code == "s" else int(count or 1) for count, code in tokens]
    positions = []
    for field in fields:
        k = names.index(field)
        count, code = tokens[k]
        if code == "s" or int(count or 1) != 1:
            raise ValueError(f"{msgtype.msgname}.{field} is not a scalar number")
        positions.append(sum(items[:k]))
    payload = struct.Struct(msgtype.unpacker.format)
    if positions == list(range(positions[0], positions[0] + len(positions))):
        pick: Callable[[tuple[Any, ...]], tuple[Any, ...]] = itemgetter(
            slice(positions[0], positions[0] + len(positions))
        )
    else:
        pick = itemgetter(*positions)
    return FieldsReader(payload, pick)


def crc_end(frame: bytes) -> int:
    """Offset of the CRC in a complete packet (just past the payload) [bytes]."""
    if frame[0] != MAGIC_V1 and frame[2] & IFLAG_SIGNED:
        return len(frame) - CRC_LEN - SIGNATURE_LEN
    return len(frame) - CRC_LEN


def crc_ok(frame: bytes, crc_extra: int) -> bool:
    """True if the packet's CRC-16/MCRF4XX over header and payload (magic excluded)
    plus ``crc_extra`` matches its CRC field (as pymavlink's ``MAVLink.decode``)."""
    end = crc_end(frame)
    received: int = _U16.unpack_from(frame, end)[0]
    return x25_crc(frame[1:end] + bytes((crc_extra,))) == received


def read_uint32(frame: bytes, offset: int) -> int:
    """The little-endian uint32 at ``offset`` [bytes] of a packet's payload; bytes past
    the payload's wire length read as zero (MAVLink 2 trailing-zero truncation)."""
    start = HEADER_LEN_V1 if frame[0] == MAGIC_V1 else HEADER_LEN_V2
    length = frame[1]
    if offset + 4 <= length:
        value: int = _U32.unpack_from(frame, start + offset)[0]
        return value
    present = frame[start + offset : start + min(length, offset + 4)] if offset < length else b""
    return int.from_bytes(present + bytes(4 - len(present)), "little")
