"""A whole publish datagram decoded in one go, for the link's receive fast path (pure).

Every publish (:mod:`companion.swarm`) is one datagram of back-to-back MAVLink 2
packets: an optional HEARTBEAT, then ATTITUDE, NAMED_VALUE_FLOAT ``mission_t``,
NAMED_VALUE_FLOAT ``fm_spacing``, NAMED_VALUE_INT ``fm_status``, NAMED_VALUE_INT
``fm_shape`` and GLOBAL_POSITION_INT. :func:`parse_publish` checks a datagram against
exactly that layout (each header's magic, message id, length and incompat flags, one
sender for all packets), checks the CRCs over one bit-reversed copy of the datagram, and
unpacks all the state fields with one ``struct`` call (each payload zero-padded back to
its full length, as :func:`companion.swarm.packets.state_fields` does). It also asks the
same ``time_boot_ms`` in every state packet and the four names spelled exactly.

Anything else (other ids or order, a missing ``fm_spacing``, garbage, a cut or bad-CRC
packet, MAVLink 1, other senders in between, unusual names or stamps) is None: the link
then takes its general path, which decides and counts everything. A datagram this
accepts is also one the general path's split takes whole (whole state packets with good
CRCs), so both paths see the same frames. Signatures and values are not checked here.
"""

from __future__ import annotations

import binascii
import struct
from typing import Any, NamedTuple

from companion.swarm.packets import (
    ATTITUDE,
    GLOBAL_POSITION_INT,
    HEARTBEAT,
    NAMED_VALUE_FLOAT,
    NAMED_VALUE_INT,
    MessageSpec,
)
from uavcore.mavlink_frames import (
    CRC_LEN,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V2,
    SIGNATURE_LEN,
)
from uavcore.mavlink_frames import REVERSED_BITS as _REVERSED_BITS

_HEADER = struct.Struct("<7BHB")
"""magic, len, incompat flags, compat flags, seq, sysid, compid, msgid (low 16, high 8)."""
_ZEROS = bytes(64)

_STATE_SPECS: tuple[MessageSpec, ...] = (
    ATTITUDE,
    NAMED_VALUE_FLOAT,
    NAMED_VALUE_FLOAT,
    NAMED_VALUE_INT,
    NAMED_VALUE_INT,
    GLOBAL_POSITION_INT,
)
"""The state packets of a publish, in wire order (after the optional HEARTBEAT)."""

STATE_LAYOUT = struct.Struct("<" + "".join(s.payload.format.lstrip("<") for s in _STATE_SPECS))
"""All the state payloads of a publish, back to back (29 fields, see the indices below)."""

# indices into PublishDatagram.values (STATE_LAYOUT's fields)
ATT_STAMP, ATT_ROLL, ATT_PITCH, ATT_YAW, ATT_YAWSPEED = 0, 1, 2, 3, 6
MISSION_T_STAMP, MISSION_T = 7, 8
SPACING_STAMP, SPACING = 10, 11
STATUS_STAMP, STATUS = 13, 14
SHAPE_STAMP, SHAPE = 16, 17
GPI_STAMP, GPI_LAT, GPI_LON, GPI_ALT, GPI_VX, GPI_VY, GPI_VZ, GPI_HDG = (
    19,
    20,
    21,
    22,
    24,
    25,
    26,
    27,
)
_NAMES = ((9, b"mission_t"), (12, b"fm_spacing"), (15, b"fm_status"), (18, b"fm_shape"))
"""(index, name) of the four NAMED_VALUE_* names, as their 10-byte fields hold them."""
_NAME_FIELDS = tuple((i, name.ljust(10, b"\x00")) for i, name in _NAMES)


class _Packet(NamedTuple):
    msgid: int
    size: int
    """Full payload length [bytes]."""
    crc_extra: bytes
    """CRC_EXTRA, bit-reversed (fed to ``crc_hqx`` after the packet)."""


def _packet(spec: MessageSpec) -> _Packet:
    return _Packet(spec.msgid, spec.payload.size, bytes((_REVERSED_BITS[spec.crc_extra],)))


_STATES = tuple(_packet(s) for s in _STATE_SPECS)
_WITH_HEARTBEAT = (_packet(HEARTBEAT), *_STATES)
_STATE_IDS = tuple(s.msgid for s in _STATE_SPECS)
_WITH_HEARTBEAT_IDS = (HEARTBEAT.msgid, *_STATE_IDS)


class PublishDatagram(NamedTuple):
    """The content of one publish datagram (see :func:`parse_publish`).

    Attributes:
        sysid, compid: the sender of every packet.
        system_status: the HEARTBEAT's ``system_status`` (a MAV_STATE), None without one.
        values: the state fields (:data:`STATE_LAYOUT`; names as 10 raw bytes).
        frame_ends: where each packet ends in the datagram [bytes], in order (the
            first starts at 0, each next one where the previous ends).
        msgids: the message id of each packet, in order.
    """

    sysid: int
    compid: int
    system_status: int | None
    values: tuple[Any, ...]
    frame_ends: list[int]
    msgids: tuple[int, ...]

    def frames(self, data: bytes) -> list[bytes]:
        """The packets of ``data`` (the datagram this was parsed from), in order."""
        out = []
        start = 0
        for end in self.frame_ends:
            out.append(data[start:end])
            start = end
        return out


def parse_publish(data: bytes) -> PublishDatagram | None:
    """The content of ``data`` if it is exactly one publish (module doc), else None.

    Never raises on any input: every offset is checked against the length before use.
    """
    n = len(data)
    if n < HEADER_LEN_V2 or data[0] != MAGIC_V2:
        return None
    rev = data.translate(_REVERSED_BITS)
    crc_hqx = binascii.crc_hqx
    sysid = data[5]
    compid = data[6]
    ends = []
    bodies = []
    system_status = None
    i = 0
    header = _HEADER.unpack_from
    for msgid, size, extra in _STATES if data[7] else _WITH_HEARTBEAT:
        if i + HEADER_LEN_V2 > n:
            return None
        magic, length, flags, _, _, sys_k, comp_k, id_lo, id_hi = header(data, i)
        if (
            magic != MAGIC_V2
            or id_lo != msgid
            or id_hi
            or length > size
            or flags & ~IFLAG_SIGNED
            or sys_k != sysid
            or comp_k != compid
        ):
            return None
        end = i + HEADER_LEN_V2 + length  # the CRC's offset
        nxt = end + CRC_LEN + (SIGNATURE_LEN if flags else 0)
        if nxt > n:
            return None
        # the CRC as sent, read from the bit-reversed copy, is crc_hqx's value big endian
        if crc_hqx(extra, crc_hqx(rev[i + 1 : end], 0xFFFF)) != rev[end] << 8 | rev[end + 1]:
            return None
        body = data[i + HEADER_LEN_V2 : end]
        if length < size:  # trailing zeros cut by the sender
            body += _ZEROS[: size - length]
        if msgid == HEARTBEAT.msgid:  # only ever first
            system_status = HEARTBEAT.payload.unpack(body)[4]
        else:
            bodies.append(body)
        ends.append(nxt)
        i = nxt
    if i != n:
        return None
    values = STATE_LAYOUT.unpack(b"".join(bodies))
    stamp = values[ATT_STAMP]
    if not (
        values[MISSION_T_STAMP] == stamp
        and values[SPACING_STAMP] == stamp
        and values[STATUS_STAMP] == stamp
        and values[SHAPE_STAMP] == stamp
        and values[GPI_STAMP] == stamp
    ):
        return None
    for index, name in _NAME_FIELDS:
        if values[index] != name:
            return None
    ids = _STATE_IDS if system_status is None else _WITH_HEARTBEAT_IDS
    return PublishDatagram(sysid, compid, system_status, values, ends, ids)
