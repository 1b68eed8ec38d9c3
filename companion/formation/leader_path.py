"""The troop's path: the mission reference detoured round the obstacles and re-timed.

The leader flies this path; a promoted leader flies it too (every member builds the same
path from the same mission file, so no one has to send it). Without obstacles it is the
mission reference itself. With obstacles (:mod:`companion.formation.detour`):

1. the mission reference is sampled every ``dt_s`` [s] over its duration;
2. the plan-view polyline is detoured round every detour circle (runs inside a circle go
   on its arc: the paper's half-circle bypass, Fig 11); the down column is unchanged (the
   paper holds altitude during avoidance);
3. corners where the path meets an arc are rounded with a moving average of
   ``smooth_s`` [s], and any point the rounding pulled inside a circle is pushed back
   onto it (the clearance guarantee stays exact);
4. the path is re-timed so that it is never flown faster than the original reference at
   the same point: a step of plan length ``dq`` where the original moved ``dp`` takes
   ``max(dt, dq / max(dp / dt, v_floor))``. The bypass therefore takes longer than the
   chord it replaces, the rest of the mission is shifted later in time, and after the
   last obstacle the troop resumes the original path;
5. velocity and acceleration are central differences of the re-timed table, linearly
   interpolated between samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from companion.control.references import Reference, ReferenceSample
from companion.formation.detour import DetourCircle, detour_path_ne_m, detour_point_ne_m

V_FLOOR_M_S = 0.5
"""Slowest speed [m/s] used to time a detour step where the original path stands still."""


@dataclass(frozen=True)
class TabulatedReference:
    """A reference given as samples: times (k,) [s], positions, velocities and
    accelerations (k, 3) NED [m, m/s, m/s^2]; linear interpolation, held at both ends."""

    t_s: NDArray[np.float64]
    pos_ned_m: NDArray[np.float64]
    vel_ned_m_s: NDArray[np.float64]
    acc_ned_m_s2: NDArray[np.float64]
    yaw_rad: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def sample(self, t_s: float) -> ReferenceSample:
        t = self.t_s
        if t_s <= t[0]:
            i, w = 0, 0.0
        elif t_s >= t[-1]:
            last = len(t) - 1
            return ReferenceSample(self.pos_ned_m[last], np.zeros(3), np.zeros(3), self.yaw_rad)
        else:
            i = int(np.searchsorted(t, t_s, side="right")) - 1
            w = (t_s - t[i]) / (t[i + 1] - t[i])
        j = min(i + 1, len(t) - 1)
        # (1 - w) a[i] + w a[j] per element, in floats (the same operations as on the rows)
        w = float(w)
        u = 1.0 - w
        p0, p1, p2 = self.pos_ned_m[i].tolist()
        q0, q1, q2 = self.pos_ned_m[j].tolist()
        v0, v1, v2 = self.vel_ned_m_s[i].tolist()
        b0, b1, b2 = self.vel_ned_m_s[j].tolist()
        a0, a1, a2 = self.acc_ned_m_s2[i].tolist()
        c0, c1, c2 = self.acc_ned_m_s2[j].tolist()
        return ReferenceSample.of_floats(
            (u * p0 + w * q0, u * p1 + w * q1, u * p2 + w * q2),
            (u * v0 + w * b0, u * v1 + w * b1, u * v2 + w * b2),
            (u * a0 + w * c0, u * a1 + w * c1, u * a2 + w * c2),
            self.yaw_rad,
        )


@dataclass(frozen=True)
class TroopPath:
    """The troop path and what it was built from.

    Attributes:
        reference: sample(t) in mission time [s].
        duration_s: mission time at which the path ends [s] (original duration plus the
            bypasses' extra time).
        circles: the detour circles used (empty without obstacles).
        extra_time_s: how much longer than the original reference it takes [s].
    """

    reference: Reference
    duration_s: float
    circles: tuple[DetourCircle, ...]
    extra_time_s: float


def _moving_average(p: NDArray[np.float64], half: int) -> NDArray[np.float64]:
    if half <= 0:
        return p
    k = len(p)
    pad = np.vstack([np.repeat(p[:1], half, axis=0), p, np.repeat(p[-1:], half, axis=0)])
    c = np.cumsum(np.vstack([np.zeros((1, p.shape[1])), pad]), axis=0)
    w = 2 * half + 1
    return (c[w : w + k] - c[:k]) / w


def build_troop_path(
    base: Reference,
    duration_s: float,
    circles: tuple[DetourCircle, ...],
    yaw_rad: float = 0.0,
    dt_s: float = 0.05,
    smooth_s: float = 2.0,
) -> TroopPath:
    """The troop path of ``base`` (duration ``duration_s`` [s]) round ``circles``.

    Without circles returns ``base`` unchanged. Raises ValueError when the path starts or
    ends inside a circle (:func:`companion.formation.detour.validate_mission` catches that
    first, with the obstacle named).
    """
    if not circles:
        return TroopPath(base, duration_s, (), 0.0)
    k = max(2, int(np.ceil(duration_s / dt_s)) + 1)
    t = np.linspace(0.0, duration_s, k)
    p = np.array([base.sample(float(ti)).pos_ned_m for ti in t])
    q = detour_path_ne_m(p, circles, max_step_m=None)
    if smooth_s > 0.0:
        moved = np.any(np.abs(q[:, :2] - p[:, :2]) > 1e-9, axis=1)
        if np.any(moved):
            sm = _moving_average(q[:, :2], round(0.5 * smooth_s / (t[1] - t[0])))
            q[:, :2] = np.where(moved[:, None] | _near(moved, smooth_s, t), sm, q[:, :2])
            for c in circles:  # rounding may cut into a circle: push back onto it
                for i in range(len(q)):
                    q[i, :2] = detour_point_ne_m(q[i, :2], c)
    dt = float(t[1] - t[0])
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
    dq = np.linalg.norm(np.diff(q, axis=0), axis=1)
    speed = dp / dt
    steps = np.maximum(dt, dq / np.maximum(speed, V_FLOOR_M_S))
    steps = np.where(dq <= dp + 1e-12, dt, steps)  # unchanged parts keep their timing
    tau = np.concatenate([[0.0], np.cumsum(steps)])
    vel = np.gradient(q, tau, axis=0)
    acc = np.gradient(vel, tau, axis=0)
    vel[0] = base.sample(0.0).vel_ned_m_s
    vel[-1] = 0.0
    ref = TabulatedReference(tau, q, vel, acc, yaw_rad)
    return TroopPath(ref, float(tau[-1]), tuple(circles), float(tau[-1] - duration_s))


def _near(moved: NDArray[np.bool_], smooth_s: float, t: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Samples within ``smooth_s`` [s] of a detoured one (where the rounding applies)."""
    half = round(smooth_s / (t[1] - t[0]))
    idx = np.flatnonzero(moved)
    out = np.zeros_like(moved)
    for a, b in _runs(idx):
        out[max(0, a - half) : b + half + 1] = True
    return out[:, None]


def _runs(idx: NDArray[np.intp]) -> list[tuple[int, int]]:
    runs: list[tuple[int, int]] = []
    for i in idx.tolist():
        if runs and i == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    return runs
