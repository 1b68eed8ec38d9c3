"""The mixer's allocation and PWM mapping as a numba kernel on scalars (the SITL's hot path).

Exactly :meth:`sitl_sim.physics.mixer.Mixer.mix` followed by ``.pwm_us``: the same
operations in the same order (so the same bits), the same desaturation priority
(roll/pitch, then collective thrust, then yaw), the same steady-state PWM map
(:func:`uavcore.airframe.speed_to_pwm_us`). ``Mixer`` stays the reference:
tests/sitl_firmware/test_fleet_attitude.py checks the two agree bit for bit on random
requests.

Per-vehicle constants are packed into one row of :data:`MIX_PARAMS_SIZE` floats by
:func:`pack_mix_params` (the inverse allocation matrix, thrust range, thrust
coefficient, ESC map).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sitl_sim.physics.mixer import Mixer

# offsets into a packed row (pack_mix_params)
MIX_INVERSE = 0
"""16 values: the (4, 4) inverse allocation matrix, row-major"""
MIX_THRUST_MIN_N = 16
MIX_THRUST_MAX_N = 17
MIX_THRUST_COEFF_N_S2 = 18
MIX_SPEED_AT_PWM_MIN_RAD_S = 19
MIX_SPEED_AT_PWM_MAX_RAD_S = 20
MIX_PWM_MIN_US = 21
MIX_PWM_MAX_US = 22
MIX_PARAMS_SIZE = 23


def pack_mix_params(mixer: Mixer) -> np.ndarray:
    """One vehicle's mixer constants as a (MIX_PARAMS_SIZE,) row for :func:`mix_pwm_kernel`."""
    row = np.empty(MIX_PARAMS_SIZE)
    row[MIX_INVERSE : MIX_INVERSE + 16] = np.asarray(mixer.inverse, dtype=float).ravel()
    row[MIX_THRUST_MIN_N] = mixer.rotor_thrust_min_n
    row[MIX_THRUST_MAX_N] = mixer.rotor_thrust_max_n
    row[MIX_THRUST_COEFF_N_S2] = mixer.thrust_coeff_n_s2
    row[MIX_SPEED_AT_PWM_MIN_RAD_S] = mixer.motor.speed_at_pwm_min_rad_s
    row[MIX_SPEED_AT_PWM_MAX_RAD_S] = mixer.motor.speed_at_pwm_max_rad_s
    row[MIX_PWM_MIN_US] = mixer.motor.pwm_min_us
    row[MIX_PWM_MAX_US] = mixer.motor.pwm_max_us
    return row


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` on one float (NaN passes through, as there)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True)
def mix_pwm_kernel(
    p: np.ndarray, thrust_n: float, m0: float, m1: float, m2: float, pwm_out: np.ndarray
) -> bool:
    """Collective thrust [N] and moments (roll, pitch, yaw) [N m] to PWM [us] in ``pwm_out`` (4,).

    ``p`` is a packed row (:func:`pack_mix_params`). Returns True when the request had to
    be changed to fit the rotors' thrust range (``MixOutput.saturated``).
    """
    lo = p[MIX_THRUST_MIN_N]
    hi = p[MIX_THRUST_MAX_N]
    t_coll = np.empty(4)
    t_rp = np.empty(4)
    t_yaw = np.empty(4)
    t = np.empty(4)
    inside = True
    for j in range(4):
        r = MIX_INVERSE + 4 * j
        t_coll[j] = p[r] * thrust_n
        t_rp[j] = p[r + 1] * m0 + p[r + 2] * m1
        t_yaw[j] = p[r + 3] * m2
        t[j] = t_coll[j] + t_rp[j] + t_yaw[j]
        if not (t[j] >= lo - 1e-12 and t[j] <= hi + 1e-12):
            inside = False
    saturated = not inside
    if saturated:
        # 1. roll/pitch: scale down only if their spread exceeds the range
        rp_min = min(min(t_rp[0], t_rp[1]), min(t_rp[2], t_rp[3]))
        rp_max = max(max(t_rp[0], t_rp[1]), max(t_rp[2], t_rp[3]))
        spread = rp_max - rp_min
        if spread > hi - lo:
            scale = (hi - lo) / spread
            for j in range(4):
                t_rp[j] = t_rp[j] * scale
            rp_min = min(min(t_rp[0], t_rp[1]), min(t_rp[2], t_rp[3]))
            rp_max = max(max(t_rp[0], t_rp[1]), max(t_rp[2], t_rp[3]))
        # 2. collective: shift uniformly to fit (np.mean: left-to-right sum / 4)
        per_rotor = (((t_coll[0] + t_coll[1]) + t_coll[2]) + t_coll[3]) / 4.0
        per_rotor = min(max(per_rotor, lo - rp_min), hi - rp_max)
        # 3. yaw: the largest fraction that still fits
        alpha = 1.0
        for j in range(4):
            base = per_rotor + t_rp[j]
            if t_yaw[j] > 0.0:
                alpha = min(alpha, (hi - base) / t_yaw[j])
            elif t_yaw[j] < 0.0:
                alpha = min(alpha, (lo - base) / t_yaw[j])
        alpha = max(alpha, 0.0)
        for j in range(4):
            t[j] = (per_rotor + t_rp[j]) + alpha * t_yaw[j]
    w_lo = p[MIX_SPEED_AT_PWM_MIN_RAD_S]
    w_hi = p[MIX_SPEED_AT_PWM_MAX_RAD_S]
    pwm_lo = p[MIX_PWM_MIN_US]
    pwm_hi = p[MIX_PWM_MAX_US]
    for j in range(4):
        speed = math.sqrt(_clip(t[j], lo, hi) / p[MIX_THRUST_COEFF_N_S2])
        frac = _clip((speed - w_lo) / (w_hi - w_lo), 0.0, 1.0)
        pwm_out[j] = pwm_lo + frac * (pwm_hi - pwm_lo)
    return saturated
