"""One member's published state (:class:`SwarmSample`) and a reconfiguration command.

Pure: dataclasses and range checks, no I/O. A sample is validated when it is built, so
one that exists is always fit to publish and to use: every float finite, every code in
range (limits below). The link builds received samples through the same constructor and
drops (and counts) those that raise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from companion.formation.shapes import SHAPES
from companion.swarm.codes import BYTE_MAX, DECISION_MAX, GENERATION_MAX

MAX_DISTANCE_M = 100_000.0
"""A sample farther than this from the mission origin is out of range [m]."""
MAX_SPEED_M_S = 300.0
"""Per-axis velocity limit [m/s] (GLOBAL_POSITION_INT carries int16 cm/s: 327.67 m/s)."""
MAX_ANGLE_RAD = 2.0 * math.pi
"""Attitude angles beyond +-2 pi are out of range [rad]."""
MAX_RATE_RAD_S = 100.0
"""Yaw rates beyond this are out of range [rad/s]."""
MAX_STAMP_MS = 0xFFFFFFFF
"""time_boot_ms is uint32 [ms]."""
MAV_STATE_MAX = 8
"""MAV_STATE values are 0 (UNINIT) .. 8 (FLIGHT_TERMINATION)."""
MAX_SPACING_M = 1000.0
"""Largest formation spacing a command may ask for [m]."""

FloatArray = NDArray[np.float64]
_SHAPE_CODE_MAX = len(SHAPES) - 1


def _vector3(name: str, value: ArrayLike) -> tuple[FloatArray, float, float, float]:
    """A read-only float copy of a 3-vector and its components; ValueError if not finite."""
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {np.shape(value)}")
    x, y, z = v.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    v.setflags(write=False)
    return v, x, y, z


def _in_range(name: str, value: int, lo: int, hi: int) -> None:
    if type(value) is int and lo <= value <= hi:  # the common case first: a plain int
        return
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer {lo}..{hi}, got {value!r}")


def _finite(name: str, value: float, limit: float) -> None:
    if not (math.isfinite(value) and abs(value) <= limit):
        raise ValueError(f"{name} must be finite and within +-{limit:g}, got {value!r}")


@dataclass(frozen=True, eq=False)
class SwarmSample:
    """One member's state at one autopilot time, as carried by the swarm link.

    Attributes:
        sysid: the member's MAVLink system id, 1..255; 0 is allowed for our own sample
            (the link publishes with its own sysid; received samples always carry one).
        stamp_ms: the autopilot's time_boot_ms of the state [ms], 0..2**32-1.
        pos_ned_m: (3,) position in the mission NED frame [m], within MAX_DISTANCE_M.
        vel_ned_m_s: (3,) velocity in the mission NED frame [m/s], each axis within
            MAX_SPEED_M_S.
        roll_rad, pitch_rad, yaw_rad: attitude, Z-Y-X Euler [rad], yaw 0 = north.
        yaw_rate_rad_s: yaw rate [rad/s].
        member: the member's identity (its config [formation] slot), 0..255.
        slot: its current formation slot, 0..255.
        phase: flight phase code, 0..255 (:class:`companion.swarm.codes.PhaseCode`).
        decision: decision code, 0..127 (:class:`companion.swarm.codes.DecisionCode`).
        shape_code: index into :data:`companion.formation.shapes.SHAPES`.
        shape_generation: formation generation, 0..65535.
        mission_t_s: mission time [s], >= 0 in the mission, -1.0 outside.
        health: a MAV_STATE value, 0..8.
        received_wall_s: ``time.monotonic()`` at receipt [s] (0 for our own samples).
        spacing_m: the formation's slot spacing [m] (0 = not sent: the mission's).

    The arrays are read-only copies. Equality is identity (arrays do not compare as bool).
    """

    sysid: int
    stamp_ms: int
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_rad_s: float
    member: int
    slot: int
    phase: int
    decision: int
    shape_code: int
    shape_generation: int
    mission_t_s: float
    health: int
    received_wall_s: float = field(default=0.0)
    spacing_m: float = field(default=0.0)

    def __post_init__(self) -> None:
        if not self._checked_fast():
            self._check()

    def _checked_fast(self) -> bool:
        """The checks of :meth:`_check` for the usual types (ints, floats), in its order,
        without raising; True (arrays stored) if all pass, else False (nothing stored:
        :meth:`_check` then raises the error, or accepts other types such as numpy
        integers). Comparisons stand for the finiteness checks: NaN and inf fail them."""
        sysid, stamp = self.sysid, self.stamp_ms
        if not (
            type(sysid) is int
            and 0 <= sysid <= BYTE_MAX
            and type(stamp) is int
            and 0 <= stamp <= MAX_STAMP_MS
        ):
            return False
        pos = np.array(self.pos_ned_m, dtype=float).reshape(-1)
        if pos.shape != (3,):
            return False
        n, e, d = pos.tolist()
        if not math.hypot(n, e, d) <= MAX_DISTANCE_M:  # NaN, inf: hypot is NaN or inf
            return False
        vel = np.array(self.vel_ned_m_s, dtype=float).reshape(-1)
        if vel.shape != (3,):
            return False
        vn, ve, vd = vel.tolist()
        roll, pitch, yaw, rate = self.roll_rad, self.pitch_rad, self.yaw_rad, self.yaw_rate_rad_s
        member, slot, phase, decision = self.member, self.slot, self.phase, self.decision
        code, generation = self.shape_code, self.shape_generation
        t, health, spacing, wall = (
            self.mission_t_s,
            self.health,
            self.spacing_m,
            self.received_wall_s,
        )
        if not (
            abs(vn) <= MAX_SPEED_M_S
            and abs(ve) <= MAX_SPEED_M_S
            and abs(vd) <= MAX_SPEED_M_S
            and type(roll) is float
            and abs(roll) <= MAX_ANGLE_RAD
            and type(pitch) is float
            and abs(pitch) <= MAX_ANGLE_RAD
            and type(yaw) is float
            and abs(yaw) <= MAX_ANGLE_RAD
            and type(rate) is float
            and abs(rate) <= MAX_RATE_RAD_S
            and type(member) is int
            and 0 <= member <= BYTE_MAX
            and type(slot) is int
            and 0 <= slot <= BYTE_MAX
            and type(phase) is int
            and 0 <= phase <= BYTE_MAX
            and type(decision) is int
            and 0 <= decision <= DECISION_MAX
            and type(code) is int
            and 0 <= code <= _SHAPE_CODE_MAX
            and type(generation) is int
            and 0 <= generation <= GENERATION_MAX
            and type(t) is float
            and (0.0 <= t < math.inf or t == -1.0)
            and type(health) is int
            and 0 <= health <= MAV_STATE_MAX
            and type(spacing) is float
            and 0.0 <= spacing <= MAX_SPACING_M
            and type(wall) is float
            and -math.inf < wall < math.inf
        ):
            return False
        pos.setflags(write=False)
        vel.setflags(write=False)
        object.__setattr__(self, "pos_ned_m", pos)
        object.__setattr__(self, "vel_ned_m_s", vel)
        return True

    def _check(self) -> None:
        """Every check, raising ValueError at the first that fails; stores the arrays."""
        _in_range("sysid", self.sysid, 0, BYTE_MAX)
        _in_range("stamp_ms", self.stamp_ms, 0, MAX_STAMP_MS)
        pos, n, e, d = _vector3("pos_ned_m", self.pos_ned_m)
        if math.hypot(n, e, d) > MAX_DISTANCE_M:
            raise ValueError(f"pos_ned_m is more than {MAX_DISTANCE_M:g} m from the origin")
        vel, vn, ve, vd = _vector3("vel_ned_m_s", self.vel_ned_m_s)
        if max(abs(vn), abs(ve), abs(vd)) > MAX_SPEED_M_S:
            raise ValueError(f"vel_ned_m_s must be within +-{MAX_SPEED_M_S:g} m/s per axis")
        object.__setattr__(self, "pos_ned_m", pos)
        object.__setattr__(self, "vel_ned_m_s", vel)
        _finite("roll_rad", self.roll_rad, MAX_ANGLE_RAD)
        _finite("pitch_rad", self.pitch_rad, MAX_ANGLE_RAD)
        _finite("yaw_rad", self.yaw_rad, MAX_ANGLE_RAD)
        _finite("yaw_rate_rad_s", self.yaw_rate_rad_s, MAX_RATE_RAD_S)
        _in_range("member", self.member, 0, BYTE_MAX)
        _in_range("slot", self.slot, 0, BYTE_MAX)
        _in_range("phase", self.phase, 0, BYTE_MAX)
        _in_range("decision", self.decision, 0, DECISION_MAX)
        _in_range("shape_code", self.shape_code, 0, len(SHAPES) - 1)
        _in_range("shape_generation", self.shape_generation, 0, GENERATION_MAX)
        t = self.mission_t_s
        if not (math.isfinite(t) and (t >= 0.0 or t == -1.0)):
            raise ValueError(f"mission_t_s must be >= 0 or -1.0 (outside the mission), got {t!r}")
        _in_range("health", self.health, 0, MAV_STATE_MAX)
        if not (math.isfinite(self.spacing_m) and 0.0 <= self.spacing_m <= MAX_SPACING_M):
            raise ValueError(f"spacing_m must be in 0..{MAX_SPACING_M:g} m, got {self.spacing_m!r}")
        if not math.isfinite(self.received_wall_s):
            raise ValueError("received_wall_s must be finite")


@dataclass(frozen=True)
class ShapeCommand:
    """A formation reconfiguration received on the swarm link (COMMAND_LONG MAV_CMD_USER_1).

    Attributes:
        shape_code: index into :data:`companion.formation.shapes.SHAPES`.
        spacing_m: new spacing [m]; 0 = keep the current spacing.
        sender_sysid, sender_compid: who sent it (the COMMAND_ACK goes back to them).
        address: the (host, port) it came from (the ACK is sent there).
    """

    shape_code: int
    spacing_m: float
    sender_sysid: int
    sender_compid: int
    address: tuple[str, int]

    @property
    def shape(self) -> str:
        """The shape's name."""
        return SHAPES[self.shape_code]


def shape_params_error(param1: float, param2: float) -> str | None:
    """Why (param1 = shape code, param2 = spacing [m]) is not a valid command, or None."""
    if not math.isfinite(param1) or param1 != int(param1) or not 0 <= param1 < len(SHAPES):
        return f"formation: shape code {param1!r} is not 0..{len(SHAPES) - 1} ({', '.join(SHAPES)})"
    if not math.isfinite(param2) or not 0.0 <= param2 <= MAX_SPACING_M:
        return f"formation: spacing {param2!r} m is not 0..{MAX_SPACING_M:g} m (0 = keep)"
    return None
