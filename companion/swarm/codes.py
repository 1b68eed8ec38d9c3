"""The swarm link's integer codes: ``fm_status`` and ``fm_shape`` packing, phase and decision.

``fm_status`` (NAMED_VALUE_INT value, and the HEARTBEAT's ``custom_mode``)::

    phase | slot << 8 | member << 16 | decision << 24

``phase``, ``slot`` and ``member`` are 0..255 and ``decision`` 0..127, so the value is a
non-negative int32. ``fm_shape`` (NAMED_VALUE_INT value)::

    shape_code | generation << 8

``shape_code`` 0..255 (an index into :data:`companion.formation.shapes.SHAPES`) and
``generation`` 0..65535 (incremented by each accepted reconfiguration).

The link does not interpret ``phase`` and ``decision``; :class:`PhaseCode` and
:class:`DecisionCode` are the codes the companion uses (mirroring
:class:`companion.runtime.sequence.Phase` and
:class:`companion.formation.leader_loss.MemberDecision`), so a log reader can name them.
Pure: no I/O.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

BYTE_MAX = 255
DECISION_MAX = 127
GENERATION_MAX = 65535
_STATUS_MAX = (DECISION_MAX << 24) | 0xFFFFFF
_SHAPE_MAX = (GENERATION_MAX << 8) | 0xFF


class PhaseCode(enum.IntEnum):
    """``phase`` of ``fm_status``: the flight sequence step (0 = not known)."""

    UNKNOWN = 0
    STREAMS = 1
    HEALTH = 2
    PRESTREAM = 3
    ARM = 4
    OFFBOARD = 5
    TAKEOFF = 6
    MISSION = 7
    LAND = 8
    AUTOLAND = 9
    ENDING = 10
    MONITOR = 11
    DONE = 12

    @classmethod
    def of(cls, name: str) -> PhaseCode:
        """The code of a phase name (``"mission"`` -> MISSION); UNKNOWN if not a phase."""
        return cls.__members__.get(name.upper(), cls.UNKNOWN)


class DecisionCode(enum.IntEnum):
    """``decision`` of ``fm_status``: what the member does (0 = none yet)."""

    NONE = 0
    FOLLOW = 1
    LEAD = 2
    HOLD = 3
    LAND = 4

    @classmethod
    def of(cls, name: str) -> DecisionCode:
        """The code of a decision name (``"follow"`` -> FOLLOW); NONE if not a decision."""
        return cls.__members__.get(name.upper(), cls.NONE)


class FmStatus(NamedTuple):
    """The fields of ``fm_status``."""

    phase: int
    slot: int
    member: int
    decision: int


class FmShape(NamedTuple):
    """The fields of ``fm_shape``."""

    shape_code: int
    generation: int


def _check(name: str, value: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= hi:
        raise ValueError(f"{name} must be an integer 0..{hi}, got {value!r}")


def pack_status(phase: int, slot: int, member: int, decision: int) -> int:
    """``fm_status`` of its fields; ValueError names a field out of range."""
    if (
        type(phase) is int
        and type(slot) is int
        and type(member) is int
        and type(decision) is int
        and 0 <= phase <= BYTE_MAX
        and 0 <= slot <= BYTE_MAX
        and 0 <= member <= BYTE_MAX
        and 0 <= decision <= DECISION_MAX
    ):  # the usual case: plain ints in range (the checks below would all pass)
        return phase | slot << 8 | member << 16 | decision << 24
    _check("phase", phase, BYTE_MAX)
    _check("slot", slot, BYTE_MAX)
    _check("member", member, BYTE_MAX)
    _check("decision", decision, DECISION_MAX)
    return phase | slot << 8 | member << 16 | decision << 24


def unpack_status(value: int) -> FmStatus:
    """The fields of an ``fm_status`` value; ValueError if it is not 0..2**31-1."""
    if type(value) is int and 0 <= value <= _STATUS_MAX:  # the usual case (no checks fail)
        return FmStatus(value & 0xFF, (value >> 8) & 0xFF, (value >> 16) & 0xFF, value >> 24)
    _check("fm_status", value, (DECISION_MAX << 24) | 0xFFFFFF)
    return FmStatus(value & 0xFF, (value >> 8) & 0xFF, (value >> 16) & 0xFF, value >> 24)


def pack_shape(shape_code: int, generation: int) -> int:
    """``fm_shape`` of its fields; ValueError names a field out of range."""
    if (
        type(shape_code) is int
        and type(generation) is int
        and 0 <= shape_code <= BYTE_MAX
        and 0 <= generation <= GENERATION_MAX
    ):
        return shape_code | generation << 8
    _check("shape_code", shape_code, BYTE_MAX)
    _check("generation", generation, GENERATION_MAX)
    return shape_code | generation << 8


def unpack_shape(value: int) -> FmShape:
    """The fields of an ``fm_shape`` value; ValueError if it is not 0..2**24-1."""
    if type(value) is int and 0 <= value <= _SHAPE_MAX:
        return FmShape(value & 0xFF, value >> 8)
    _check("fm_shape", value, (GENERATION_MAX << 8) | 0xFF)
    return FmShape(value & 0xFF, value >> 8)
