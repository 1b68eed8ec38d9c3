"""Motor mixing (paper eqs 1-4): collective thrust and moments to rotor thrusts to PWM, and back.

The allocation matrix follows from the rotor layout (uavcore.airframe), so
the paper's "+" frame and the PX4/ArduPilot quad-X share one code path:

    U1 = sum t_i                       collective thrust [N]
    U2 = sum -y_i t_i                  roll moment  [N m]   (eq 2 for "+": d (t3 - t4))
    U3 = sum  x_i t_i                  pitch moment [N m]   (eq 3 for "+": d (t1 - t2))
    U4 = sum  s_i (d / b) t_i          yaw moment   [N m]   (eq 4: q1 + q2 - q3 - q4)

with (x_i, y_i) the rotor position in FRD, s_i = +1 for CCW rotors and
q_i = (d / b) t_i the rotor's drag torque. Unlike the paper's eqs 22 and 24,
U2..U4 here are true moments in N m (no division by the arm length).

When the request does not fit the rotors' thrust range the mixer keeps, in
this order: roll and pitch (scaled down only if they alone do not fit),
then collective thrust (shifted as little as needed), then as much yaw as
fits, the priority PX4's and ArduPilot's mixers use without air-mode.
The mapping to PWM is steady-state (the motor lag lives in the physics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uavcore.airframe import Airframe, Motor, pwm_to_speed_rad_s, speed_to_pwm_us


@dataclass(frozen=True)
class MixOutput:
    """Result of one mix: per rotor, in output-channel order."""

    rotor_thrust_n: np.ndarray
    """(4,) thrust per rotor [N]"""
    rotor_speed_rad_s: np.ndarray
    """(4,) steady-state rotor speed for that thrust [rad/s]"""
    pwm_us: np.ndarray
    """(4,) ESC PWM [us]"""
    saturated: bool
    """True when the request was changed to fit the thrust range"""


@dataclass(frozen=True)
class Mixer:
    """Allocation for one airframe (build with :meth:`from_airframe`)."""

    allocation: np.ndarray
    """(4, 4): (U1, U2, U3, U4) = allocation @ rotor_thrust_n"""
    inverse: np.ndarray
    """(4, 4): rotor_thrust_n = inverse @ (U1, U2, U3, U4)"""
    thrust_coeff_n_s2: float
    rotor_thrust_min_n: float
    rotor_thrust_max_n: float
    motor: Motor

    @classmethod
    def from_airframe(cls, airframe: Airframe) -> Mixer:
        pos_frd_m, spin = airframe.rotor_layout()
        ratio_m = airframe.rotor.drag_torque_coeff_n_m_s2 / airframe.rotor.thrust_coeff_n_s2
        a = np.vstack([np.ones(4), -pos_frd_m[:, 1], pos_frd_m[:, 0], spin * ratio_m])
        return cls(
            allocation=a,
            inverse=np.linalg.inv(a),
            thrust_coeff_n_s2=airframe.rotor.thrust_coeff_n_s2,
            rotor_thrust_min_n=airframe.min_rotor_thrust_n,
            rotor_thrust_max_n=airframe.max_rotor_thrust_n,
            motor=airframe.motor,
        )

    def wrench(self, rotor_thrust_n: np.ndarray) -> np.ndarray:
        """(U1 [N], U2, U3, U4 [N m]) produced by the given rotor thrusts [N]."""
        return self.allocation @ np.asarray(rotor_thrust_n, dtype=float)

    def allocate(self, thrust_n: float, moments_frd_n_m: np.ndarray) -> tuple[np.ndarray, bool]:
        """Rotor thrusts [N] for collective thrust [N] and moments (roll, pitch, yaw) [N m].

        Returns the thrusts, inside [rotor_thrust_min_n, rotor_thrust_max_n],
        and whether the request had to be changed to get there.
        """
        lo, hi = self.rotor_thrust_min_n, self.rotor_thrust_max_n
        m = np.asarray(moments_frd_n_m, dtype=float)
        inv = self.inverse
        t_coll = inv[:, 0] * thrust_n
        t_rp = inv[:, 1] * m[0] + inv[:, 2] * m[1]
        t_yaw = inv[:, 3] * m[2]
        t = t_coll + t_rp + t_yaw
        if np.all(t >= lo - 1e-12) and np.all(t <= hi + 1e-12):
            return np.clip(t, lo, hi), False
        # 1. roll/pitch: scale down only if their spread exceeds the range.
        spread = float(t_rp.max() - t_rp.min())
        if spread > hi - lo:
            t_rp = t_rp * ((hi - lo) / spread)
        # 2. collective: shift (uniformly, as inv[:, 0] is uniform for these frames) to fit.
        per_rotor = float(np.mean(t_coll))
        per_rotor = min(max(per_rotor, lo - float(t_rp.min())), hi - float(t_rp.max()))
        base = per_rotor + t_rp
        # 3. yaw: the largest fraction that still fits.
        alpha = 1.0
        for i in range(4):
            if t_yaw[i] > 0.0:
                alpha = min(alpha, (hi - base[i]) / t_yaw[i])
            elif t_yaw[i] < 0.0:
                alpha = min(alpha, (lo - base[i]) / t_yaw[i])
        alpha = max(alpha, 0.0)
        return np.clip(base + alpha * t_yaw, lo, hi), True

    def mix(self, thrust_n: float, moments_frd_n_m: np.ndarray) -> MixOutput:
        """Collective thrust [N] and moments [N m] to rotor thrusts, speeds and PWM."""
        t, sat = self.allocate(thrust_n, moments_frd_n_m)
        speed = np.sqrt(t / self.thrust_coeff_n_s2)
        return MixOutput(t, speed, speed_to_pwm_us(self.motor, speed), sat)

    def unmix_pwm(self, pwm_us: np.ndarray) -> np.ndarray:
        """Steady-state (U1, U2, U3, U4) that the given PWM [us] produce."""
        speed = pwm_to_speed_rad_s(self.motor, np.asarray(pwm_us, dtype=float))
        return self.wrench(self.thrust_coeff_n_s2 * speed**2)
