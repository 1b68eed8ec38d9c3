"""A frozen copy of the position step as it was before its scalar rewrite (for tests only).

The reference for ``test_position_equivalence.py``: the original array-based
:func:`companion.control.position.step` with the backstepping helpers it called
(``law``, ``saturation_direction``, ``integrate``, ``pid_from_backstepping``) copied in,
so that later changes to :mod:`companion.control.backstepping` cannot move it. Do not
optimise this file: its value is that it does not change.
"""

from __future__ import annotations

import math

import numpy as np

from companion.control.attitude import AttitudeSetpoint
from companion.control.position import (
    PositionInput,
    PositionOutput,
    PositionParams,
    PositionState,
)
from uavcore.rotation import FloatArray, quat_from_matrix


def _pid(k1: float, k2: float, c1: float, c2: float) -> tuple[float, float, float]:
    kp = k1 * k1 + c1 * k2 / k1 + c1 * c2 + c2 * k2 / k1
    ki = k1 * k2 + c1 * c2 * k2 / k1
    kd = c1 + k2 / k1 + c2
    return kp, ki, kd


def _law(
    k1: float, k2: float, c1: float, c2: float, integral: float, e: float, rate: float,
    rate_ff: float, accel_ff: float, coupling: float, inertia: float,
) -> tuple[float, float, float, float]:  # fmt: skip
    """(chi1, chi2, rate_des, u) of the backstepping law."""
    e_dot = rate - rate_ff
    chi1 = k1 * e + k2 * integral
    rate_des = rate_ff - (k2 / k1) * e - (c1 / k1) * chi1
    chi2 = rate - rate_des
    kp, ki, kd = _pid(k1, k2, c1, c2)
    accel = -kp * e - ki * integral - kd * e_dot - coupling + accel_ff
    return chi1, chi2, rate_des, inertia * accel


def _saturation_direction(u_cmd: float, u_achieved: float, tol: float) -> int:
    scale = tol * max(1.0, abs(u_cmd))
    if u_cmd - u_achieved > scale:
        return 1
    if u_achieved - u_cmd > scale:
        return -1
    return 0


def _integrate(
    k2: float, integral: float, error: float, dt_s: float, saturation: int, limit: float
) -> float:
    if dt_s < 0.0 or not math.isfinite(dt_s):
        raise ValueError(f"dt_s: must be a finite number >= 0, got {dt_s}")
    if k2 == 0.0:
        return 0.0
    if saturation * error >= 0.0:
        integral += error * dt_s
    return min(max(integral, -limit), limit)


def _thrust_norm(params: PositionParams, thrust_n: float) -> float:
    if params.thrust_mapping == "max_thrust":
        t = thrust_n / params.vehicle_max_thrust_n
    else:
        t = params.hover_thrust_norm * thrust_n / (params.mass_kg * params.gravity_m_s2)
    return min(max(t, 0.0), 1.0)


def _clamp_error(error_ned_m: FloatArray, limit_xy_m: float, limit_z_m: float) -> FloatArray:
    e = np.array(error_ned_m, dtype=float)
    n = float(np.hypot(e[0], e[1]))
    if n > limit_xy_m:
        e[:2] *= limit_xy_m / n
    e[2] = min(max(e[2], -limit_z_m), limit_z_m)
    return e


def _limit(f_ned_n: FloatArray, t_min: float, t_max: float, max_tilt_rad: float) -> FloatArray:
    f = np.asarray(f_ned_n, dtype=float)
    up = min(max(-float(f[2]), t_min), t_max)
    h = f[:2].copy()
    h_norm = float(np.linalg.norm(h))
    h_max = min(up * math.tan(max_tilt_rad), math.sqrt(max(t_max**2 - up * up, 0.0)))
    if h_norm > h_max:
        h *= h_max / h_norm
    return np.array([h[0], h[1], -up])


def _attitude(force_ned_n: FloatArray, yaw_rad: float) -> FloatArray:
    fx, fy, fz = np.asarray(force_ned_n, dtype=float).tolist()
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if n <= 0.0 or fz >= 0.0:
        raise ValueError(f"force_ned_n: must point upward (z < 0), got {[fx, fy, fz]}")
    zx, zy, zz = -fx / n, -fy / n, -fz / n
    cx, cy = -math.sin(yaw_rad), math.cos(yaw_rad)
    xx, xy, xz = cy * zz, -cx * zz, cx * zy - cy * zx
    xn = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / xn, xy / xn, xz / xn
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    r = np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])
    return quat_from_matrix(r)


def step(
    params: PositionParams, state: PositionState, inp: PositionInput, dt_s: float
) -> tuple[PositionOutput, PositionState]:
    """The original position step (same arguments and results as ``position.step``)."""
    ref = inp.reference
    err = _clamp_error(
        inp.pos_ned_m - ref.pos_ned_m, params.error_limit_xy_m, params.error_limit_z_m
    )
    coupling = np.array([0.0, 0.0, params.gravity_m_s2])
    terms = []
    for i, g in enumerate(params.gains):
        terms.append(
            _law(g.k1, g.k2, g.c1, g.c2, float(state.integral_ned_m_x_s[i]), float(err[i]),
                 float(inp.vel_ned_m_s[i]), float(ref.vel_ned_m_s[i]),
                 float(ref.acc_ned_m_s2[i]), float(coupling[i]), params.mass_kg)
        )  # fmt: skip
    f_cmd = np.array([t[3] for t in terms])
    f = _limit(f_cmd, params.thrust_min_n, params.thrust_max_n, params.max_tilt_rad)
    sats = [_saturation_direction(float(f_cmd[i]), float(f[i]), 1e-9) for i in range(3)]
    new_integral = np.array(
        [
            _integrate(g.k2, float(state.integral_ned_m_x_s[i]), float(err[i]), dt_s, sats[i],
                       float(params.integral_limit_m_x_s[i]))
            for i, g in enumerate(params.gains)
        ]
    )  # fmt: skip
    thrust_n = float(np.linalg.norm(f))
    q = _attitude(f, ref.yaw_rad)
    sp = AttitudeSetpoint(
        q_frd_to_ned=q,
        thrust_norm=_thrust_norm(params, thrust_n),
        rates_ff_frd_rad_s=None,
        thrust_n=thrust_n,
    )
    out = PositionOutput(
        setpoint=sp,
        error_ned_m=err,
        force_cmd_ned_n=f_cmd,
        force_ned_n=f,
        vel_des_ned_m_s=np.array([t[2] for t in terms]),
        chi1=np.array([t[0] for t in terms]),
        chi2=np.array([t[1] for t in terms]),
        saturation=(sats[0], sats[1], sats[2]),
        tilt_rad=math.acos(min(1.0, -float(f[2]) / thrust_n)),
    )
    return out, PositionState(new_integral)
