"""Position references: position, velocity, acceleration and yaw as functions of time.

Every reference is a frozen dataclass with ``sample(t_s) -> ReferenceSample``; time is
passed in (mission time [s], 0 at the start of the reference). All are NED [m].

- :class:`HoverReference`: hold a point.
- :class:`WaypointReference`: rest-to-rest segments between waypoints at a cruise speed,
  each a "smooth trapezoid" (speed ramps shaped by smoothstep, so acceleration is
  continuous and bounded by ``max_accel_m_s2``).
- :class:`PaperLeaderReference`: the paper's leader path (Figs 2-4): "different step
  inputs, then an inhomogeneous parabolic path". The paper gives no numbers; the
  defaults of :class:`PaperLeaderParams` are chosen at the paper's scale:

  ====  ==========================================  ==========================
  t [s]  step (each a 4 s minimum-jerk transition)  position after [m] (NED)
  ====  ==========================================  ==========================
  0      z -10 (climb to 10 m altitude)             (0, 0, -10)
  10     x +10                                      (10, 0, -10)
  20     y +10                                      (10, 10, -10)
  30     z -5 (climb to 15 m)                       (10, 10, -15)
  40     parabola: x advances 60 m at 2 m/s,        (70, 40, -15) at t = 73 s
         y = y0 + 0.2 u + 0.005 u^2, u = x - x0
  ====  ==========================================  ==========================

  Ideal steps would ask the position loop for infinite acceleration, so each step is
  a minimum-jerk transition of ``step_time_s`` (peak speed 1.875 d / T, peak
  acceleration 5.77 d / T^2: 4.7 m/s and 3.6 m/s^2 for 10 m in 4 s). The parabola's
  x progress starts and ends with smoothstep speed ramps of ``parabola_ramp_s``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from uavcore.rotation import FloatArray, as_vector


@dataclass(frozen=True)
class ReferenceSample:
    """Reference at one instant.

    Attributes:
        pos_ned_m: position [m].
        vel_ned_m_s: velocity [m/s].
        acc_ned_m_s2: acceleration [m/s^2].
        yaw_rad: yaw (Z-Y-X) [rad].
    """

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    acc_ned_m_s2: FloatArray
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", as_vector(self.pos_ned_m, 3, "pos_ned_m"))
        object.__setattr__(self, "vel_ned_m_s", as_vector(self.vel_ned_m_s, 3, "vel_ned_m_s"))
        object.__setattr__(self, "acc_ned_m_s2", as_vector(self.acc_ned_m_s2, 3, "acc_ned_m_s2"))
        if not math.isfinite(self.yaw_rad):
            raise ValueError(f"yaw_rad: must be finite, got {self.yaw_rad}")

    @classmethod
    def of_floats(
        cls,
        pos_ned_m: Sequence[float],
        vel_ned_m_s: Sequence[float],
        acc_ned_m_s2: Sequence[float],
        yaw_rad: float,
    ) -> ReferenceSample:
        """The sample of three float triples [m, m/s, m/s^2] and a yaw [rad]: the same
        as the constructor (read-only float arrays, ValueError when a value is not
        finite) without its array copies and per-value checks.

        One finite sum stands for the checks: a NaN or infinity among the values makes
        it non-finite; only then (or when a sum of finite values overflows) are the
        values checked one by one, by the constructor."""
        px, py, pz = pos_ned_m
        vx, vy, vz = vel_ned_m_s
        ax, ay, az = acc_ned_m_s2
        if not math.isfinite(px + py + pz + vx + vy + vz + ax + ay + az + yaw_rad):
            return cls(np.array(pos_ned_m, dtype=float), np.array(vel_ned_m_s, dtype=float),
                       np.array(acc_ned_m_s2, dtype=float), yaw_rad)  # fmt: skip
        sample = object.__new__(cls)
        object.__setattr__(sample, "pos_ned_m", _read_only3(px, py, pz))
        object.__setattr__(sample, "vel_ned_m_s", _read_only3(vx, vy, vz))
        object.__setattr__(sample, "acc_ned_m_s2", _read_only3(ax, ay, az))
        object.__setattr__(sample, "yaw_rad", yaw_rad)
        return sample


def _read_only3(x: float, y: float, z: float) -> FloatArray:
    """A new read-only float array ``[x, y, z]``."""
    a = np.array((x, y, z), dtype=float)
    a.setflags(write=False)
    return a


class Reference(Protocol):
    """Anything with ``sample(t_s) -> ReferenceSample``."""

    def sample(self, t_s: float) -> ReferenceSample: ...


# Smooth 1-D primitives: (s, s_dot, s_ddot) -----------------------------------------------


def min_jerk(t_s: float, duration_s: float) -> tuple[float, float, float]:
    """Rest-to-rest minimum-jerk progress from 0 to 1 over ``duration_s``.

    Returns (s [1], s_dot [1/s], s_ddot [1/s^2]); 0 before t = 0, 1 after the end.
    """
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0
    if t_s >= duration_s:
        return 1.0, 0.0, 0.0
    x = t_s / duration_s
    s = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
    sd = 30.0 * x * x * (1.0 - x) ** 2 / duration_s
    sdd = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / duration_s**2
    return s, sd, sdd


def smooth_trapezoid(
    t_s: float, length_m: float, speed_m_s: float, ramp_s: float
) -> tuple[float, float, float]:
    """Distance along a rest-to-rest move with smoothstep speed ramps.

    Speed ramps from 0 to ``speed_m_s`` as ``3 x^2 - 2 x^3`` over ``ramp_s`` (peak
    acceleration ``1.5 speed / ramp``), cruises, and ramps down symmetrically; requires
    ``length_m >= speed_m_s * ramp_s``. Duration ``length/speed + ramp``.
    Returns (s [m], s_dot [m/s], s_ddot [m/s^2]).
    """
    v, tr = speed_m_s, ramp_s
    if length_m <= 0.0:
        return 0.0, 0.0, 0.0
    if length_m < v * tr * (1.0 - 1e-12):
        raise ValueError(f"length {length_m} m too short for speed {v} m/s and ramp {tr} s")
    total = length_m / v + tr
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0
    if t_s >= total:
        return length_m, 0.0, 0.0

    def ramp(t: float) -> tuple[float, float, float]:
        x = t / tr
        return (
            v * tr * (x**3 - 0.5 * x**4),
            v * (3 * x * x - 2 * x**3),
            v / tr * (6 * x - 6 * x * x),
        )

    if t_s < tr:
        return ramp(t_s)
    if t_s <= total - tr:
        return 0.5 * v * tr + v * (t_s - tr), v, 0.0
    s, sd, sdd = ramp(total - t_s)
    return length_m - s, sd, -sdd


# References ------------------------------------------------------------------------------


@dataclass(frozen=True)
class HoverReference:
    """Hold ``pos_ned_m`` [m] with yaw ``yaw_rad`` [rad]."""

    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, -10.0)
    yaw_rad: float = 0.0

    def sample(self, t_s: float) -> ReferenceSample:
        """The same sample at any time."""
        return ReferenceSample(np.array(self.pos_ned_m), np.zeros(3), np.zeros(3), self.yaw_rad)


@dataclass(frozen=True)
class WaypointReference:
    """Rest-to-rest straight segments through ``points_ned_m`` [m].

    Each segment cruises at ``cruise_speed_m_s`` [m/s] with smoothstep ramps whose peak
    acceleration is ``max_accel_m_s2`` [m/s^2]; a segment too short to reach cruise speed
    is flown at the lower speed ``sqrt(L a / 1.5)``. The vehicle stops at each waypoint
    (so corners are flyable) and holds the last one. Yaw is constant ``yaw_rad``.
    """

    points_ned_m: tuple[tuple[float, float, float], ...]
    cruise_speed_m_s: float = 2.0
    max_accel_m_s2: float = 1.5
    yaw_rad: float = 0.0
    _segments: tuple[tuple[float, float, float, float], ...] = field(
        init=False, repr=False, compare=False, default=()
    )

    def __post_init__(self) -> None:
        if len(self.points_ned_m) < 1:
            raise ValueError("points_ned_m: need at least one waypoint")
        if not (self.cruise_speed_m_s > 0.0 and self.max_accel_m_s2 > 0.0):
            raise ValueError("cruise_speed_m_s: speed and max_accel_m_s2 must be > 0")
        segs = []
        t0 = 0.0
        pts = [np.asarray(p, dtype=float) for p in self.points_ned_m]
        for a, b in itertools.pairwise(pts):
            length = float(np.linalg.norm(b - a))
            v = self.cruise_speed_m_s
            if length < 1.5 * v * v / self.max_accel_m_s2:
                v = math.sqrt(length * self.max_accel_m_s2 / 1.5)
            ramp = 1.5 * v / self.max_accel_m_s2 if v > 0.0 else 0.0
            duration = length / v + ramp if v > 0.0 else 0.0
            segs.append((t0, length, v, ramp))
            t0 += duration
        object.__setattr__(self, "_segments", tuple(segs))

    @property
    def duration_s(self) -> float:
        """Time to reach the last waypoint [s]."""
        if not self._segments:
            return 0.0
        t0, length, v, ramp = self._segments[-1]
        return t0 + (length / v + ramp if v > 0.0 else 0.0)

    def sample(self, t_s: float) -> ReferenceSample:
        """Reference at time ``t_s`` [s] (0 = leaving the first waypoint)."""
        pts = self.points_ned_m
        zero = np.zeros(3)
        if not self._segments or t_s <= 0.0:
            return ReferenceSample(np.array(pts[0]), zero, zero, self.yaw_rad)
        for i, (t0, length, v, ramp) in enumerate(self._segments):
            end = t0 + (length / v + ramp if v > 0.0 else 0.0)
            if t_s < end:
                a = np.asarray(pts[i], dtype=float)
                d = (np.asarray(pts[i + 1], dtype=float) - a) / length
                s, sd, sdd = smooth_trapezoid(t_s - t0, length, v, ramp)
                return ReferenceSample(a + s * d, sd * d, sdd * d, self.yaw_rad)
        return ReferenceSample(np.array(pts[-1]), zero, zero, self.yaw_rad)


@dataclass(frozen=True)
class LeaderStep:
    """One step of the leader path: at ``t_s`` [s], move ``delta_m`` [m] along ``axis`` (NED)."""

    t_s: float
    axis: Literal["x", "y", "z"]
    delta_m: float


_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class PaperLeaderParams:
    """Numbers of the paper-like leader path (see the module docstring for the table).

    Attributes:
        start_ned_m: start point [m] (NED; z = 0 is the ground at home).
        steps: the steps, in time order.
        step_time_s: duration of each minimum-jerk step transition [s].
        parabola_start_s: time the parabola starts [s] (after the last step ends).
        parabola_length_x_m: north distance covered by the parabola [m].
        parabola_speed_x_m_s: north speed along the parabola [m/s].
        parabola_ramp_s: smoothstep ramp of that speed at both ends [s].
        parabola_b: linear coefficient b of ``y = y0 + b u + a u^2`` [1].
        parabola_a_per_m: quadratic coefficient a [1/m].
        yaw_rad: constant yaw [rad].
    """

    start_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    steps: tuple[LeaderStep, ...] = (
        LeaderStep(0.0, "z", -10.0),
        LeaderStep(10.0, "x", 10.0),
        LeaderStep(20.0, "y", 10.0),
        LeaderStep(30.0, "z", -5.0),
    )
    step_time_s: float = 4.0
    parabola_start_s: float = 40.0
    parabola_length_x_m: float = 60.0
    parabola_speed_x_m_s: float = 2.0
    parabola_ramp_s: float = 3.0
    parabola_b: float = 0.2
    parabola_a_per_m: float = 0.005
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if not self.step_time_s > 0.0:
            raise ValueError(f"step_time_s: must be > 0, got {self.step_time_s}")
        times = [s.t_s for s in self.steps]
        if times != sorted(times):
            raise ValueError("steps: must be in time order")
        if self.steps and self.parabola_start_s < times[-1] + self.step_time_s:
            raise ValueError(
                f"parabola_start_s: must be >= last step time + step_time_s "
                f"({times[-1] + self.step_time_s}), got {self.parabola_start_s}"
            )
        for s in self.steps:
            if s.axis not in _AXIS_INDEX:
                raise ValueError(f"steps: axis must be x, y or z, got {s.axis!r}")
        if not (self.parabola_speed_x_m_s > 0.0 and self.parabola_ramp_s > 0.0):
            raise ValueError("parabola_speed_x_m_s: speed and ramp must be > 0")
        if self.parabola_length_x_m < self.parabola_speed_x_m_s * self.parabola_ramp_s:
            raise ValueError(
                "parabola_length_x_m: too short for parabola_speed_x_m_s * parabola_ramp_s"
            )

    @property
    def end_time_s(self) -> float:
        """Time the parabola ends and the path holds its last point [s]."""
        return (
            self.parabola_start_s
            + self.parabola_length_x_m / self.parabola_speed_x_m_s
            + (self.parabola_ramp_s)
        )


@dataclass(frozen=True)
class PaperLeaderReference:
    """The paper's leader reference: steps in x, y, z, then a parabola at constant altitude."""

    params: PaperLeaderParams = PaperLeaderParams()

    def sample(self, t_s: float) -> ReferenceSample:
        """Reference at time ``t_s`` [s]."""
        p = self.params
        pos = np.array(p.start_ned_m, dtype=float)
        vel = np.zeros(3)
        acc = np.zeros(3)
        for st in p.steps:
            s, sd, sdd = min_jerk(t_s - st.t_s, p.step_time_s)
            i = _AXIS_INDEX[st.axis]
            pos[i] += st.delta_m * s
            vel[i] += st.delta_m * sd
            acc[i] += st.delta_m * sdd
        u, ud, udd = smooth_trapezoid(
            t_s - p.parabola_start_s,
            p.parabola_length_x_m,
            p.parabola_speed_x_m_s,
            p.parabola_ramp_s,
        )
        a, b = p.parabola_a_per_m, p.parabola_b
        slope = b + 2.0 * a * u
        pos[0] += u
        vel[0] += ud
        acc[0] += udd
        pos[1] += b * u + a * u * u
        vel[1] += slope * ud
        acc[1] += 2.0 * a * ud * ud + slope * udd
        return ReferenceSample(pos, vel, acc, p.yaw_rad)
