"""The attitude law's attitude-mode step as one numba kernel (the SITL's hot path).

Exactly :func:`companion.control.attitude.step` for an
:class:`~companion.control.attitude.AttitudeSetpoint` (quaternion error, shortest-path
rotation vector, rate feed-forward rotated into the current body frame, the per-axis
backstepping-PID law of :mod:`companion.control.backstepping` with saturation and
conditional-integration anti-windup), written on scalars so one call costs a few
microseconds instead of ~100 us of small-array NumPy. The Python law stays the
reference: tests/sitl_firmware/test_attitude_kernel.py checks the two agree on random
inputs. Rate set-points keep using the Python law (they are rare).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from companion.control import attitude as att


@njit(cache=True)
def _sat_dir(u_cmd: float, u: float) -> int:
    scale = 1e-12 * max(1.0, abs(u_cmd))
    if u_cmd - u > scale:
        return 1
    if u - u_cmd > scale:
        return -1
    return 0


@njit(cache=True)
def attitude_kernel(
    q: np.ndarray,
    rates: np.ndarray,
    q_sp: np.ndarray,
    ff_sp: np.ndarray,
    integral: np.ndarray,
    gains: np.ndarray,
    inertia: np.ndarray,
    mlim: np.ndarray,
    ilim: np.ndarray,
    dt_s: float,
    out: np.ndarray,
) -> None:
    """One attitude-mode step. ``gains`` (3, 4): k1, k2, c1, c2 per axis. ``out`` (7, 3):
    moments, new integral, error, chi1, chi2, rate_des, saturation (as floats)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    qw, qx, qy, qz = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    # q_err = conj(q_sp) * q
    pw, px, py, pz = q_sp[0], -q_sp[1], -q_sp[2], -q_sp[3]
    ew = pw * qw - px * qx - py * qy - pz * qz
    ex = pw * qx + px * qw + py * qz - pz * qy
    ey = pw * qy - px * qz + py * qw + pz * qx
    ez = pw * qz + px * qy - py * qx + pz * qw
    # feed-forward in the current body frame: R(conj(q_err)) @ ff (before the sign flip)
    w, x, y, z = ew, -ex, -ey, -ez
    f0, f1, f2 = ff_sp[0], ff_sp[1], ff_sp[2]
    ff0 = (1 - 2 * (y * y + z * z)) * f0 + 2 * (x * y - w * z) * f1 + 2 * (x * z + w * y) * f2
    ff1 = 2 * (x * y + w * z) * f0 + (1 - 2 * (x * x + z * z)) * f1 + 2 * (y * z - w * x) * f2
    ff2 = 2 * (x * z - w * y) * f0 + 2 * (y * z + w * x) * f1 + (1 - 2 * (x * x + y * y)) * f2
    # shortest-path rotation vector of q_err
    if ew < 0.0:
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    cw = min(max(ew, -1.0), 1.0)
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    k = 2.0 / max(cw, 1e-12) if s < 1e-09 else 2.0 * math.atan2(s, cw) / s
    err = (ex * k, ey * k, ez * k)
    ff = (ff0, ff1, ff2)
    p, qq, r = rates[0], rates[1], rates[2]
    ixx, iyy, izz = inertia[0], inertia[1], inertia[2]
    coupling = ((iyy - izz) * qq * r / ixx, (izz - ixx) * p * r / iyy, (ixx - iyy) * p * qq / izz)
    for i in range(3):
        k1, k2, c1, c2 = gains[i, 0], gains[i, 1], gains[i, 2], gains[i, 3]
        e = err[i]
        rate = rates[i]
        integ = integral[i]
        e_dot = rate - ff[i]
        chi1 = k1 * e + k2 * integ
        rate_des = ff[i] - (k2 / k1) * e - (c1 / k1) * chi1
        chi2 = rate - rate_des
        kp = k1 * k1 + c1 * k2 / k1 + c1 * c2 + c2 * k2 / k1
        ki = k1 * k2 + c1 * c2 * k2 / k1
        kd = c1 + k2 / k1 + c2
        accel = -kp * e - ki * integ - kd * e_dot - coupling[i]
        u_cmd = inertia[i] * accel
        u = min(max(u_cmd, -mlim[i]), mlim[i])
        sat = _sat_dir(u_cmd, u)
        if k2 == 0.0:
            new_i = 0.0
        else:
            new_i = integ
            if sat * e >= 0.0:
                new_i += e * dt_s
            new_i = min(max(new_i, -ilim[i]), ilim[i])
        out[0, i] = u
        out[1, i] = new_i
        out[2, i] = e
        out[3, i] = chi1
        out[4, i] = chi2
        out[5, i] = rate_des
        out[6, i] = sat


class AttitudeKernel:
    """:func:`attitude_kernel` with the parameters of one vehicle packed once."""

    def __init__(self, params: att.AttitudeParams) -> None:
        self.gains = np.array([[g.k1, g.k2, g.c1, g.c2] for g in params.gains], dtype=float)
        self.inertia = np.array(params.inertia_diag_kg_m2, dtype=float)
        self.mlim = np.array(params.moment_limit_frd_n_m, dtype=float)
        self.ilim = np.array(params.integral_limit_rad_x_s, dtype=float)
        self._out = np.zeros((7, 3))
        self._zero3 = np.zeros(3)

    def step(
        self,
        state: att.AttitudeState,
        q_frd_to_ned: np.ndarray,
        rates_frd_rad_s: np.ndarray,
        sp: att.AttitudeSetpoint,
        dt_s: float,
    ) -> tuple[att.AttitudeOutput, att.AttitudeState]:
        """As :func:`companion.control.attitude.step` for an attitude set-point."""
        q = np.asarray(q_frd_to_ned, dtype=float)
        rates = np.asarray(rates_frd_rad_s, dtype=float)
        if not (q.shape == (4,) and rates.shape == (3,) and np.all(np.isfinite(q))
                and np.all(np.isfinite(rates)) and float(q @ q) > 1e-24):  # fmt: skip
            # the reference law raises the same errors for bad measurements
            return att.step(_params_of(self), state, att.AttitudeInput(q, rates, sp), dt_s)
        integral = state.integral_rad_x_s if state.mode == "attitude" else self._zero3
        ff = self._zero3 if sp.rates_ff_frd_rad_s is None else np.asarray(sp.rates_ff_frd_rad_s)
        o = self._out
        attitude_kernel(q, rates, np.asarray(sp.q_frd_to_ned, dtype=float), ff,
                        np.asarray(integral, dtype=float), self.gains, self.inertia,
                        self.mlim, self.ilim, float(dt_s), o)  # fmt: skip
        sat = (int(o[6, 0]), int(o[6, 1]), int(o[6, 2]))
        out = att.AttitudeOutput(
            moments_frd_n_m=o[0].copy(),
            thrust_norm=sp.thrust_norm,
            thrust_n=sp.thrust_n,
            error_frd_rad=o[2].copy(),
            rates_des_frd_rad_s=o[5].copy(),
            chi1=o[3].copy(),
            chi2=o[4].copy(),
            saturation=sat,
            mode="attitude",
        )
        return out, att.AttitudeState(o[1].copy(), "attitude")


def _params_of(k: AttitudeKernel) -> att.AttitudeParams:
    from companion.control import backstepping as bs

    g = [bs.AxisGains(*row) for row in k.gains.tolist()]
    return att.AttitudeParams(g[0], g[1], g[2], k.inertia, k.mlim, k.ilim)
