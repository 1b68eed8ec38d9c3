"""Unsigned MAVLink 2 frames of pymavlink message objects, without ``msg.pack``.

``FrameEncoder.frame(msg, seq)`` returns the same bytes as pymavlink's
``msg.pack(mav)`` for an unsigned MAVLink 2 sender with ``mav.seq = seq`` (the
endpoint falls back to ``msg.pack`` while signing is on), in less than half the
CPU time (about 1.1 us against 2.6 us for ATTITUDE): per message class, a
precompiled layout (the class's own payload ``struct`` and ``operator.attrgetter``s
of its fields in wire order) replaces pymavlink's per-call header object, bytearray
building and per-field attribute reads.

``FrameEncoder.frame_args(cls, args, seq)`` gives the frame of ``cls(*args)``
without building that object (the telemetry path: about 0.7 us for ATTITUDE):
``args`` are the class's constructor arguments, in its ``fieldnames`` order (the
missing trailing ones take its defaults), put in wire order by an
``operator.itemgetter`` (nothing at all when the orders agree).

Frame (MAVLink 2, unsigned): magic 0xFD, payload length, incompat flags 0, compat
flags 0, seq, sysid, compid, msgid (3 bytes little-endian), the payload with its
trailing zero bytes removed (at least one byte is kept), then the CRC-16/MCRF4XX of
everything after the magic plus the message's ``crc_extra`` byte, little-endian.
"""

from __future__ import annotations

import inspect
import operator
import struct
from binascii import crc_hqx
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from uavcore.mavlink_frames import REVERSED_BITS as _REVERSED_BITS
from uavcore.mavlink_frames import x25_crc

MAGIC_V2 = b"\xfd"
_HEADER_AFTER_MAGIC = struct.Struct("<BBBBBBHB")
"""length, incompat flags, compat flags, seq, sysid, compid, msgid bits 0-15, bits 16-23"""
_CRC = struct.Struct("<H")
_CHAR = ord("c")


class _Layout:
    """How one message class is laid out on the wire."""

    __slots__ = (
        "arg_defaults",
        "arg_values",
        "crc_extra",
        "msgid_hi",
        "msgid_lo",
        "name",
        "payload",
        "values",
    )

    def __init__(self, cls: type[mavlink2.MAVLink_message]) -> None:
        self.payload: struct.Struct = cls.unpacker
        self.crc_extra = bytes([cls.crc_extra])
        self.msgid_lo = cls.id & 0xFFFF
        self.msgid_hi = cls.id >> 16
        self.values = _wire_values(cls)
        self.arg_values = _wire_values_of_args(cls)
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        self.arg_defaults = tuple(p.default for p in params)
        """the constructor's defaults (``Parameter.empty`` where none), fieldnames order"""
        self.name: str = cls.msgname

    def complete(self, args: Sequence[Any]) -> tuple[Any, ...]:
        """``args`` with the constructor's defaults for the missing trailing ones.

        Raises TypeError as the constructor would (too many, or a required one missing).
        """
        n, defaults = len(args), self.arg_defaults
        if n > len(defaults):
            raise TypeError(f"{self.name}: {n} arguments, at most {len(defaults)}")
        rest = defaults[n:]
        if any(d is inspect.Parameter.empty for d in rest):
            raise TypeError(f"{self.name}: {n} arguments, a required one is missing")
        return (*args, *rest)


def _layout(cls: type[mavlink2.MAVLink_message]) -> _Layout:
    lay = _LAYOUTS.get(cls)
    if lay is None:
        lay = _LAYOUTS[cls] = _Layout(cls)
    return lay


def _wire_values(cls: type[mavlink2.MAVLink_message]) -> Callable[[Any], Sequence[Any]]:
    """A function giving a message's payload values in wire order, arrays flattened.

    As the generated ``pack`` methods: char arrays are one value (the raw bytes kept
    in ``_<name>_raw``); other arrays contribute one value per element.
    """
    # native_format is "<" then one type letter per field in wire order
    segments: list[tuple[list[str], bool]] = []  # (names, is_array)
    for i, (name, n) in enumerate(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)):
        if n and cls.native_format[i + 1] != _CHAR:
            segments.append(([name], True))
            continue
        attr = f"_{name}_raw" if n else name
        if segments and not segments[-1][1]:
            segments[-1][0].append(attr)
        else:
            segments.append(([attr], False))
    getters = [
        (operator.attrgetter(*names), is_array or len(names) > 1) for names, is_array in segments
    ]
    if len(getters) == 1:
        get, flat = getters[0]
        return get if flat else lambda m: (get(m),)

    def values(m: Any) -> list[Any]:
        out: list[Any] = []
        for get, flat in getters:
            if flat:
                out.extend(get(m))
            else:
                out.append(get(m))
        return out

    return values


def _wire_values_of_args(
    cls: type[mavlink2.MAVLink_message],
) -> Callable[[Sequence[Any]], Sequence[Any]] | None:
    """A function giving the payload values in wire order from ``cls``'s constructor
    arguments (``cls.fieldnames`` order), arrays flattened; None when they are in wire
    order already, with no array to flatten.

    As ``frame``: a char array is one value (the bytes given), another array gives
    all its elements (so a wrong length fails in ``struct.pack``).
    """
    names = list(cls.fieldnames)
    picks: list[tuple[int, int]] = []  # (argument index, array length or 0)
    for i, (name, n) in enumerate(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)):
        picks.append((names.index(name), n if n and cls.native_format[i + 1] != _CHAR else 0))
    if all(n == 0 for _, n in picks):
        order = [j for j, _ in picks]
        if order == list(range(len(names))):
            return None
        pick = operator.itemgetter(*order)
        return pick if len(order) > 1 else lambda a: (pick(a),)

    # runs of scalars become one itemgetter each, arrays are spliced in whole
    ops: list[tuple[bool, Any]] = []  # (is_array, argument index or getter)
    run: list[int] = []
    for j, n in [*picks, (-1, 1)]:  # a sentinel array ends the last run
        if n and run:
            get = operator.itemgetter(*run)
            ops.append((False, get if len(run) > 1 else lambda a, g=get: (g(a),)))
            run = []
        if n and j >= 0:
            ops.append((True, j))
        elif not n:
            run.append(j)

    def values(args: Sequence[Any]) -> list[Any]:
        out: list[Any] = []
        for is_array, op in ops:
            out.extend(args[op] if is_array else op(args))
        return out

    return values


_LAYOUTS: dict[type, _Layout] = {}


class FrameEncoder:
    """Unsigned MAVLink 2 frames from one sender.

    Args:
        sysid: the sender's system id (1..255).
        compid: the sender's component id (0..255).
    """

    def __init__(self, sysid: int, compid: int) -> None:
        self.sysid = sysid
        self.compid = compid

    def frame(self, msg: mavlink2.MAVLink_message, seq: int) -> bytes:
        """The frame of ``msg`` with sequence number ``seq`` (0..255).

        Raises what ``msg.pack`` raises for the same message (``struct.error`` for a
        value out of its field's range, TypeError for a wrong type).
        """
        lay = _LAYOUTS.get(type(msg)) or _layout(type(msg))
        return self._frame(lay, lay.payload.pack(*lay.values(msg)), seq)

    def frame_args(
        self, cls: type[mavlink2.MAVLink_message], args: Sequence[Any], seq: int
    ) -> bytes:
        """The frame of ``cls(*args)`` with sequence number ``seq`` (0..255).

        Missing trailing arguments take the constructor's defaults (the MAVLink 2
        extension fields). Raises TypeError for arguments the constructor would
        refuse, and what ``frame(cls(*args), seq)`` raises for a value out of its
        field's range or of a wrong type (``struct.error``).
        """
        lay = _LAYOUTS.get(cls) or _layout(cls)
        return self._frame(lay, payload_of_args(lay, args), seq)

    def _frame(self, lay: _Layout, full: bytes, seq: int) -> bytes:
        payload = full.rstrip(b"\x00") or full[:1]
        core = (
            _HEADER_AFTER_MAGIC.pack(
                len(payload), 0, 0, seq, self.sysid, self.compid, lay.msgid_lo, lay.msgid_hi
            )
            + payload
        )
        crc = x25_crc(core + lay.crc_extra)
        return MAGIC_V2 + core + _CRC.pack(crc)


def layout(cls: type[mavlink2.MAVLink_message]) -> _Layout:
    """The wire layout of ``cls`` (payload struct, CRC extra, id), built once per class."""
    return _LAYOUTS.get(cls) or _layout(cls)


def payload_of_args(lay: _Layout, args: Sequence[Any]) -> bytes:
    """The whole (untrimmed) payload of ``cls(*args)``, ``lay`` being ``cls``'s layout.

    Raises as ``FrameEncoder.frame_args``.
    """
    if len(args) != len(lay.arg_defaults):
        args = lay.complete(args)
    get = lay.arg_values
    return lay.payload.pack(*(args if get is None else get(args)))


# --- frames from parts: the payload's share of the work done once, the seq's per link -------

_SEQ_BYTE = tuple(bytes((i,)) for i in range(256))
_SEQ_BYTE_REVERSED = tuple(bytes((_REVERSED_BITS[i],)) for i in range(256))
_HEAD = tuple(MAGIC_V2 + bytes((n, 0, 0)) for n in range(256))
"""magic, payload length n, incompat and compat flags (0): the frame up to its seq"""
_CRC_OF_HEAD = tuple(
    crc_hqx(bytes((n, 0, 0)).translate(_REVERSED_BITS), 0xFFFF) for n in range(256)
)
"""the reflected CRC state after length n and the two flag bytes"""
_CRC_BE = struct.Struct(">H")

FrameParts = tuple[bytes, int, bytes, bytes]
"""An unsigned frame but for its seq: (magic .. compat flags, CRC state after them, sysid ..
payload, sysid .. payload + CRC extra with reversed bits); see ``frame_parts``."""


def frame_ids(lay: _Layout, sysid: int, compid: int) -> bytes:
    """The header bytes after the seq: sysid, compid, msgid (3 bytes little-endian)."""
    return bytes((sysid, compid, lay.msgid_lo & 0xFF, lay.msgid_lo >> 8, lay.msgid_hi))


def frame_parts(lay: _Layout, full: bytes, sysid: int, compid: int) -> FrameParts:
    """What the frames of payload ``full`` (untrimmed) share whatever their seq.

    ``frame_of_parts(frame_parts(lay, full, sysid, compid), seq)`` is
    ``FrameEncoder(sysid, compid)._frame(lay, full, seq)``, byte for byte.
    """
    payload = full.rstrip(b"\x00") or full[:1]
    tail = frame_ids(lay, sysid, compid) + payload
    n = len(payload)
    return _HEAD[n], _CRC_OF_HEAD[n], tail, (tail + lay.crc_extra).translate(_REVERSED_BITS)


def frame_of_parts(parts: FrameParts, seq: int) -> bytes:
    """The unsigned MAVLink 2 frame of ``parts`` (``frame_parts``) with sequence ``seq``.

    The CRC runs on from the state after the flags through the (reversed) seq and the
    rest, and is reflected back by packing it big-endian and reversing each byte.
    """
    head, crc, tail, tail_reversed = parts
    crc = crc_hqx(tail_reversed, crc_hqx(_SEQ_BYTE_REVERSED[seq], crc))
    return b"".join((head, _SEQ_BYTE[seq], tail, _CRC_BE.pack(crc).translate(_REVERSED_BITS)))
