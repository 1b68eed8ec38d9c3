"""Setpoint guard: nothing non-finite, non-unit or out of range is ever sent.

Every setpoint passes :meth:`SetpointGuard.filter` before SET_ATTITUDE_TARGET. A bad one
(NaN/inf anywhere, a quaternion whose norm is off by more than 1e-3 — what PX4 and
ArduPilot reject —, thrust outside 0..1, a tilt beyond the limit) is replaced by the
last good setpoint (or the idle setpoint, level with zero thrust, if there is none
yet) and reported, so the caller logs it; ``consecutive`` counts rejections in a row
so the caller can give up (hold) when the law keeps producing garbage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uavcore.rotation import FloatArray

QUAT_NORM_TOL = 1e-3
IDLE_Q = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class GuardedSetpoint:
    """What may be sent: attitude [w, x, y, z] (unit) and wire thrust [0..1]."""

    q_frd_to_ned: FloatArray
    thrust: float


def tilt_rad(q_frd_to_ned: FloatArray | list[float]) -> float:
    """Angle between the body z axis and the NED down axis [rad]."""
    x, y = float(q_frd_to_ned[1]), float(q_frd_to_ned[2])
    r22 = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2] of a unit quaternion
    return math.acos(min(1.0, max(-1.0, r22)))


def _check(
    q_frd_to_ned: FloatArray, thrust: float, max_tilt_rad: float
) -> tuple[str | None, list[float]]:
    """(why the setpoint must not be sent or None, its quaternion normalised when it may).

    In floats: the norm is ``np.linalg.norm``'s (numpy's ``dot``, then the square root),
    the unit quaternion ``q / norm``, so the values are those of the array form.
    """
    q = np.asarray(q_frd_to_ned, dtype=float)
    if q.shape != (4,):
        return f"quaternion has shape {q.shape}", []
    w, x, y, z = q.tolist()
    if not (
        math.isfinite(w)
        and math.isfinite(x)
        and math.isfinite(y)
        and math.isfinite(z)
        and math.isfinite(thrust)
    ):
        return "non-finite value", []
    norm = math.sqrt(q.dot(q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        return f"quaternion norm {norm:.6f} is not 1", []
    if not 0.0 <= thrust <= 1.0:
        return f"thrust {thrust:.4g} outside 0..1", []
    unit = [w / norm, x / norm, y / norm, z / norm]
    tilt = tilt_rad(unit)
    if tilt > max_tilt_rad:
        return f"tilt {math.degrees(tilt):.1f} deg above {math.degrees(max_tilt_rad):.1f} deg", []
    return None, unit


def check(q_frd_to_ned: FloatArray, thrust: float, max_tilt_rad: float) -> str | None:
    """Why a setpoint must not be sent (None: it may)."""
    return _check(q_frd_to_ned, thrust, max_tilt_rad)[0]


class SetpointGuard:
    """Holds the last good setpoint and counts rejections.

    Args:
        max_tilt_rad: largest tilt allowed [rad] (the gains' max tilt plus a margin).
    """

    def __init__(self, max_tilt_rad: float) -> None:
        self.max_tilt_rad = max_tilt_rad
        self.last_good: GuardedSetpoint | None = None
        self.rejected = 0
        self.consecutive = 0

    def filter(self, q_frd_to_ned: FloatArray, thrust: float) -> tuple[GuardedSetpoint, str | None]:
        """(setpoint to send, rejection reason or None)."""
        reason, unit = _check(q_frd_to_ned, thrust, self.max_tilt_rad)
        if reason is None:
            good = GuardedSetpoint(np.array(unit), float(thrust))
            self.last_good = good
            self.consecutive = 0
            return good, None
        self.rejected += 1
        self.consecutive += 1
        return self.last_good or GuardedSetpoint(IDLE_Q.copy(), 0.0), reason
