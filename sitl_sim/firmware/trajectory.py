"""Smooth references for the firmware's automatic modes, and the guided vertical loop.

:class:`TargetShaper` turns a goal point (take-off altitude, hold point, home) into a
reference (position, velocity, acceleration) that moves toward it at bounded speed and
acceleration, so that the position controller flies a sane climb (e.g. PX4's
MPC_TKO_SPEED 1.5 m/s) instead of a step. Horizontal motion is shaped as a 2-D vector,
vertical motion separately with its own up and down speeds. The speed toward the goal
is ``min(v_max, sqrt(2 a d), K_APPROACH d)`` (brake in time, then a gentle final
approach) and the velocity follows it with at most ``a`` of acceleration.

:class:`VerticalController` is ArduCopter's guided-angle vertical channel: a climb-rate
demand (acceleration-limited) is integrated into an altitude reference, the backstepping
law of the position loop's z axis gives the vertical force, and the collective thrust is
that force divided by the current tilt's cosine (ArduPilot's "angle boost").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.control import backstepping as bs
from companion.control.position import PositionParams
from companion.control.references import ReferenceSample

K_APPROACH = 1.5
"""final-approach gain of the shaper: speed = K_APPROACH * distance near the goal [1/s]"""


@dataclass(frozen=True)
class ShaperLimits:
    """Speed and acceleration limits of a shaped reference.

    Attributes:
        v_xy_m_s: horizontal speed [m/s].
        v_up_m_s: climb speed [m/s].
        v_down_m_s: descent speed [m/s].
        a_xy_m_s2: horizontal acceleration [m/s^2].
        a_z_m_s2: vertical acceleration [m/s^2].
    """

    v_xy_m_s: float
    v_up_m_s: float
    v_down_m_s: float
    a_xy_m_s2: float
    a_z_m_s2: float


def _approach(
    pos: np.ndarray, vel: np.ndarray, goal: np.ndarray, v_max: float, a_max: float, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = goal - pos
    dist = float(np.linalg.norm(d))
    if dist < 1e-9:
        v_des = np.zeros_like(pos)
    else:
        speed = min(v_max, math.sqrt(2.0 * a_max * dist), K_APPROACH * dist)
        v_des = d / dist * speed
    dv = v_des - vel
    n = float(np.linalg.norm(dv))
    if n > a_max * dt:
        dv *= a_max * dt / n
    new_vel = vel + dv
    new_pos = pos + 0.5 * (vel + new_vel) * dt
    acc = dv / dt if dt > 0.0 else np.zeros_like(pos)
    return new_pos, new_vel, acc


class TargetShaper:
    """A reference point that chases a goal under speed and acceleration limits (NED)."""

    def __init__(self) -> None:
        self.pos_ned_m = np.zeros(3)
        self.vel_ned_m_s = np.zeros(3)
        self.acc_ned_m_s2 = np.zeros(3)

    def reset(self, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray | None = None) -> None:
        """Restart at ``pos_ned_m`` [m] moving at ``vel_ned_m_s`` [m/s] (default at rest)."""
        self.pos_ned_m = np.array(pos_ned_m, dtype=float)
        self.vel_ned_m_s = np.zeros(3) if vel_ned_m_s is None else np.array(vel_ned_m_s, float)
        self.acc_ned_m_s2 = np.zeros(3)

    def step(
        self, goal_ned_m: np.ndarray, limits: ShaperLimits, dt_s: float, yaw_rad: float
    ) -> ReferenceSample:
        """Advance ``dt_s`` [s] toward ``goal_ned_m`` [m]; returns the new reference."""
        g = np.asarray(goal_ned_m, dtype=float)
        pxy, vxy, axy = _approach(
            self.pos_ned_m[:2], self.vel_ned_m_s[:2], g[:2], limits.v_xy_m_s, limits.a_xy_m_s2, dt_s
        )
        v_z = limits.v_up_m_s if g[2] < self.pos_ned_m[2] else limits.v_down_m_s
        pz, vz, az = _approach(
            self.pos_ned_m[2:], self.vel_ned_m_s[2:], g[2:], v_z, limits.a_z_m_s2, dt_s
        )
        self.pos_ned_m = np.concatenate([pxy, pz])
        self.vel_ned_m_s = np.concatenate([vxy, vz])
        self.acc_ned_m_s2 = np.concatenate([axy, az])
        return self.sample(yaw_rad)

    def sample(self, yaw_rad: float) -> ReferenceSample:
        """The current reference with yaw ``yaw_rad`` [rad]."""
        return ReferenceSample(self.pos_ned_m, self.vel_ned_m_s, self.acc_ned_m_s2, yaw_rad)

    def at_goal(self, goal_ned_m: np.ndarray, tol_m: float = 0.05) -> bool:
        """True when the reference sits at the goal (within ``tol_m`` [m]) and is at rest."""
        d = float(np.linalg.norm(np.asarray(goal_ned_m, dtype=float) - self.pos_ned_m))
        return d <= tol_m and float(np.linalg.norm(self.vel_ned_m_s)) < 0.05


class VerticalController:
    """Climb-rate demand to collective thrust (ArduCopter guided angle, ``input_vel_accel_z``).

    Uses the z axis of the firmware's position parameters (gains, mass, thrust limits,
    integrator and error clamps).
    """

    def __init__(self, params: PositionParams) -> None:
        self.params = params
        self.z_ref_m = 0.0
        self.vz_ref_m_s = 0.0
        self.integral = bs.AxisState()

    def reset(self, z_ned_m: float, vz_ned_m_s: float = 0.0) -> None:
        """Restart holding altitude ``z_ned_m`` [m, down] with vertical speed ``vz_ned_m_s``."""
        self.z_ref_m = float(z_ned_m)
        self.vz_ref_m_s = float(vz_ned_m_s)
        self.integral = bs.AxisState()

    def step(
        self,
        climb_rate_m_s: float,
        accel_limit_m_s2: float,
        z_ned_m: float,
        vz_ned_m_s: float,
        cos_tilt: float,
        dt_s: float,
    ) -> float:
        """One step; returns the collective thrust [N].

        Args:
            climb_rate_m_s: demand, up positive [m/s].
            accel_limit_m_s2: how fast the demand may change [m/s^2].
            z_ned_m, vz_ned_m_s: measured down position [m] and velocity [m/s].
            cos_tilt: cosine of the current tilt (body z axis vs down) [1].
            dt_s: step [s].
        """
        p = self.params
        target = -climb_rate_m_s
        dv = min(max(target - self.vz_ref_m_s, -accel_limit_m_s2 * dt_s), accel_limit_m_s2 * dt_s)
        acc = dv / dt_s if dt_s > 0.0 else 0.0
        self.vz_ref_m_s += dv
        self.z_ref_m += self.vz_ref_m_s * dt_s
        # keep the reference within the error clamp of the vehicle (no wind-up of the ref)
        lim = p.error_limit_z_m
        self.z_ref_m = min(max(self.z_ref_m, z_ned_m - lim), z_ned_m + lim)
        err = z_ned_m - self.z_ref_m
        terms = bs.law(
            p.z,
            self.integral,
            bs.AxisInput(
                error=err,
                rate=vz_ned_m_s,
                rate_ff=self.vz_ref_m_s,
                accel_ff=acc,
                coupling=p.gravity_m_s2,
                inertia=p.mass_kg,
            ),
        )
        up_cmd = -terms.u
        c = max(cos_tilt, 0.5)
        thrust = min(max(up_cmd / c, p.thrust_min_n), p.thrust_max_n)
        sat = bs.saturation_direction(terms.u, -thrust * c, 1e-9)
        self.integral = bs.integrate(
            p.z, self.integral, err, dt_s, sat, float(p.integral_limit_m_x_s[2])
        )
        return thrust
