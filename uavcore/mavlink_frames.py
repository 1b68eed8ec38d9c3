"""Split a buffer of MAVLink 1/2 bytes into packets by reading headers only.

:func:`split_frames` walks a datagram (or a stream buffer) the way pymavlink's
``parse_char`` does with ``robust_parsing``, without its per-byte buffer, CRC or
payload decoding:

- a packet starts at a magic byte (``0xFE`` MAVLink 1, ``0xFD`` MAVLink 2); its
  length is taken from the header (payload length, plus the 13-byte signature when a
  MAVLink 2 packet has the signed incompat flag) and the whole packet is taken as is,
  so a corrupt packet is not resynchronised inside (pymavlink neither);
- bytes before a magic byte are garbage: skipped up to the next magic byte and
  counted (pymavlink makes one BAD_DATA per such run);
- a packet whose declared length runs past the end of the buffer is left unconsumed:
  :attr:`Split.rest` says where it starts (a UDP receiver drops it, a stream reader
  keeps it for the next read).

Nothing here checks the CRC, the signature or the incompat flags beyond reading
them: the caller decides (``pymavlink``'s ``MAVLink.decode`` checks the CRC;
:class:`uavcore.signing.FrameVerifier` the signature). Pure: no pymavlink, no sockets.

Header layouts (bytes):

- MAVLink 1: magic, len, seq, sysid, compid, msgid; payload; CRC (2).
- MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, msgid (3, little
  endian); payload; CRC (2); signature (13, when ``incompat & 0x01``).
"""

from __future__ import annotations

import binascii
import struct
from typing import NamedTuple

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_LEN_V1 = 6
"""MAVLink 1 header, magic included [bytes]."""
HEADER_LEN_V2 = 10
"""MAVLink 2 header, magic included [bytes]."""
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
"""MAVLink 2 incompat flag of a signed packet."""

_V1 = struct.Struct("<6B")
_V2 = struct.Struct("<7BHB")
_OVERHEAD_V1 = HEADER_LEN_V1 + CRC_LEN
_OVERHEAD_V2 = HEADER_LEN_V2 + CRC_LEN
_MIN_HEADER = 3
"""Bytes needed to know a packet's length: magic, len, incompat flags (as pymavlink)."""


REVERSED_BITS = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
"""Each byte with its bits reversed, for ``bytes.translate``: the X.25 CRC is ``crc_hqx``
of the reversed bytes (:func:`x25_crc`). The fast paths that chain ``crc_hqx`` over parts
of a frame (SITL telemetry, swarm link) share this one table."""
_REVERSED_BITS = REVERSED_BITS


def x25_crc(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25 CRC, seed 0xFFFF) of ``data``.

    The bit-reflected form of ``binascii.crc_hqx``'s CRC-CCITT: ``crc_hqx`` over the
    bit-reversed bytes, reversed back, so it runs in C. A frame's CRC covers everything
    after the magic byte plus the message's CRC_EXTRA byte.
    """
    c = binascii.crc_hqx(bytes(data).translate(_REVERSED_BITS), 0xFFFF)
    return _REVERSED_BITS[c & 0xFF] << 8 | _REVERSED_BITS[c >> 8]


_REVERSED_BYTE = [bytes((b,)) for b in _REVERSED_BITS]
"""``_REVERSED_BYTE[b]``: the one byte ``b`` with its bits reversed."""


def crc_field(unsigned: bytes, crc_extra: int) -> bytes:
    """The two CRC bytes (little endian, as on the wire) of a packet whose header and
    payload are ``unsigned`` (magic byte first; the CRC covers what follows it, plus
    ``crc_extra``): ``struct.pack("<H", x25_crc(unsigned[1:] + bytes((crc_extra,))))``
    without building that buffer."""
    c = binascii.crc_hqx(
        _REVERSED_BYTE[crc_extra], binascii.crc_hqx(unsigned[1:].translate(_REVERSED_BITS), 0xFFFF)
    )
    return bytes((_REVERSED_BITS[c >> 8], _REVERSED_BITS[c & 0xFF]))


def unsigned_crc_ok(packet: bytes, crc_extra: int) -> bool:
    """True if the last two bytes of an unsigned packet (MAVLink 1, or 2 without the
    signed flag: nothing after the CRC) are the CRC-16/MCRF4XX of the bytes between
    the magic byte and the CRC plus ``crc_extra``, little endian.

    The same answer as comparing :func:`x25_crc` of ``packet[1:-2] + bytes((crc_extra,))``
    with the CRC field, without building that buffer or reversing the result: the
    register of ``crc_hqx`` (bit-reversed bytes in) is compared with the bit-reversed
    CRC bytes (the low byte of the register is the reversed high byte of the CRC).
    """
    c = binascii.crc_hqx(
        _REVERSED_BYTE[crc_extra], binascii.crc_hqx(packet[1:-2].translate(_REVERSED_BITS), 0xFFFF)
    )
    return c == _REVERSED_BITS[packet[-2]] << 8 | _REVERSED_BITS[packet[-1]]


class Frame(NamedTuple):
    """One packet found by :func:`split_frames`.

    Attributes:
        msgid: message id (24 bits in MAVLink 2, 8 in MAVLink 1).
        sysid: source system id.
        compid: source component id.
        incompat_flags: MAVLink 2 incompat flags (0 for MAVLink 1); bit 0 is signed.
        seq: packet sequence number.
        data: the whole packet, magic to CRC (and signature), as sliced from the input.
    """

    msgid: int
    sysid: int
    compid: int
    incompat_flags: int
    seq: int
    data: bytes

    @property
    def version(self) -> int:
        """1 or 2: the MAVLink version of the packet (from its magic byte)."""
        return 1 if self.data[0] == MAGIC_V1 else 2

    @property
    def signed(self) -> bool:
        """True if the packet is MAVLink 2 with the signed incompat flag."""
        return bool(self.incompat_flags & IFLAG_SIGNED)


class Split(NamedTuple):
    """What :func:`split_frames` found in one buffer.

    Attributes:
        frames: the complete packets, in order.
        garbage_bytes: bytes skipped outside any packet.
        garbage_runs: runs of skipped bytes (pymavlink reports one BAD_DATA per run).
        rest: offset of an incomplete trailing packet (``len(data)`` when none) [bytes].
    """

    frames: list[Frame]
    garbage_bytes: int
    garbage_runs: int
    rest: int


def _next_magic(buf: bytes, start: int) -> int:
    """Offset of the first magic byte at or after ``start`` (``len(buf)`` if none)."""
    v1 = buf.find(b"\xfe", start)
    v2 = buf.find(b"\xfd", start)
    if v1 < 0:
        return len(buf) if v2 < 0 else v2
    return v1 if v2 < 0 or v1 < v2 else v2


def v2_packets(data: bytes) -> list[bytes] | None:
    """The packets of ``data`` if it is nothing but complete MAVLink 2 packets (signed
    or not, back to back from its first byte to its last), else None (empty, any
    MAVLink 1 packet, garbage, a truncated tail: ask :func:`split_frames`).

    When not None, the list is ``[f.data for f in split_frames(data).frames]`` and
    ``split_frames`` would find no garbage and no incomplete tail; reading only three
    header bytes per packet and building no :class:`Frame` makes it the cheap first
    look at a datagram.
    """
    n = len(data)
    packets: list[bytes] = []
    i = 0
    while i < n:
        if data[i] != MAGIC_V2 or n - i < _OVERHEAD_V2:
            return None
        end = i + data[i + 1] + _OVERHEAD_V2
        if data[i + 2] & IFLAG_SIGNED:
            end += SIGNATURE_LEN
        if end > n:
            return None
        packets.append(data[i:end])
        i = end
    return packets if packets else None


def frame_of(packet: bytes) -> Frame:
    """The :class:`Frame` of one complete packet (as :func:`split_frames` gives it)."""
    if packet[0] == MAGIC_V1:
        _, _, seq, sysid, compid, msgid = _V1.unpack_from(packet)
        return Frame(msgid, sysid, compid, 0, seq, packet)
    _, _, incompat, _, seq, sysid, compid, lo, hi = _V2.unpack_from(packet)
    return Frame(lo | (hi << 16), sysid, compid, incompat, seq, packet)


def split_frames(data: bytes | bytearray | memoryview) -> Split:
    """Split ``data`` into MAVLink packets by their headers (see the module docstring).

    Args:
        data: received bytes: one UDP datagram, or a stream buffer. A ``bytes`` input
            is sliced without an extra copy; other types are copied once to ``bytes``.

    Returns:
        The packets (each ``data`` a ``bytes`` slice), the garbage skipped and the
        offset of an incomplete trailing packet.
    """
    buf = data if isinstance(data, bytes) else bytes(data)
    n = len(buf)
    frames: list[Frame] = []
    garbage_bytes = 0
    garbage_runs = 0
    i = 0
    unpack_v2 = _V2.unpack_from
    unpack_v1 = _V1.unpack_from
    while i < n:
        magic = buf[i]
        if magic == MAGIC_V2:
            if n - i < _MIN_HEADER:
                break
            incompat = buf[i + 2]
            end = i + buf[i + 1] + _OVERHEAD_V2
            if incompat & IFLAG_SIGNED:
                end += SIGNATURE_LEN
            if end > n:  # also covers a short header: a packet is longer than its header
                break
            _, _, _, _, seq, sysid, compid, lo, hi = unpack_v2(buf, i)
            frames.append(Frame(lo | (hi << 16), sysid, compid, incompat, seq, buf[i:end]))
            i = end
        elif magic == MAGIC_V1:
            if n - i < _MIN_HEADER:
                break
            end = i + buf[i + 1] + _OVERHEAD_V1
            if end > n:
                break
            _, _, seq, sysid, compid, msgid = unpack_v1(buf, i)
            frames.append(Frame(msgid, sysid, compid, 0, seq, buf[i:end]))
            i = end
        else:
            j = _next_magic(buf, i + 1)
            garbage_bytes += j - i
            garbage_runs += 1
            i = j
    return Split(frames, garbage_bytes, garbage_runs, i)
