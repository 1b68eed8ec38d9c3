"""The inner loop of every vehicle in one numba call per frame: attitude law, mixer, PWM.

:class:`FleetAttitude` does for N vehicles what N :class:`~sitl_sim.firmware.attitude_stage.
AttitudeStage` objects do one by one (the reference, still used by the in-process loops):
per vehicle, the attitude-mode law (:func:`~sitl_sim.firmware.attitude_kernel.
attitude_kernel`) or the rate-mode law (companion.control.attitude, "rates" branch), then
the mixer (:func:`~sitl_sim.physics.mixer_kernel.mix_pwm_kernel`: allocation with the
roll/pitch > thrust > yaw desaturation priority, steady-state PWM map, output-channel
order), or PWM min with the integrators reset when the motors are off. Same operations in
the same order as the reference, so the same bits: tests/sitl_firmware/
test_fleet_attitude.py steps both on random cases.

A vehicle whose measured attitude or rates are not finite (or whose quaternion is zero)
takes the reference path, which raises the reference's error.

numba's on-disk cache (``cache=True``) is keyed on this file only: after editing
attitude_kernel.py or sitl_sim/physics/mixer_kernel.py, a stale compiled copy of them
may live on inside :func:`fleet_attitude_kernel` until this file changes too (or the
``__pycache__`` entries go); the bit-for-bit tests fail if it does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from companion.control import attitude as att
from sitl_sim.firmware.attitude_kernel import AttitudeKernel, attitude_kernel
from sitl_sim.physics import layout as L
from sitl_sim.physics.mixer import Mixer
from sitl_sim.physics.mixer_kernel import MIX_PWM_MIN_US, mix_pwm_kernel, pack_mix_params
from uavcore.airframe import Airframe

KIND_OFF = 0
"""no set-point: motors at PWM min, integrators reset"""
KIND_ATTITUDE = 1
"""attitude (+ optional rate feed-forward) set-point"""
KIND_RATES = 2
"""body-rate set-point"""

MODE_NONE, MODE_ATTITUDE, MODE_RATES = 0, 1, 2
"""controller mode codes (``FleetAttitude.mode``), indices into MODES"""
MODES: tuple[att.Mode, ...] = ("none", "attitude", "rates")
"""controller mode names by code"""

_Q0, _Q1 = L.QUAT.start, L.QUAT.stop
_W0, _W1 = L.RATES.start, L.RATES.stop


@njit(cache=True)
def _measurement_ok(x: np.ndarray) -> bool:
    """Attitude and rates of one state row finite, quaternion not zero."""
    for k in range(_Q0, _W1):
        if not np.isfinite(x[k]):
            return False
    q0, q1, q2, q3 = x[_Q0], x[_Q0 + 1], x[_Q0 + 2], x[_Q0 + 3]
    return q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3 > 1e-24


@njit(cache=True)
def fleet_attitude_kernel(
    kind: np.ndarray,
    state: np.ndarray,
    q_sp: np.ndarray,
    rates_ff: np.ndarray,
    rates_sp: np.ndarray,
    thrust_norm: np.ndarray,
    integral: np.ndarray,
    mode: np.ndarray,
    gains: np.ndarray,
    inertia: np.ndarray,
    mlim: np.ndarray,
    ilim: np.ndarray,
    max_thrust_n: np.ndarray,
    mix: np.ndarray,
    dt_s: float,
    pwm_us: np.ndarray,
    deferred: np.ndarray,
    rows: np.ndarray,
) -> int:
    """One inner-loop step of the vehicles ``rows`` (see the module doc); arrays indexed by
    vehicle.

    ``kind`` (N,) KIND_*; ``state`` (N, STATE_SIZE) world state; ``q_sp`` (N, 4),
    ``rates_ff`` (N, 3) [rad/s], ``rates_sp`` (N, 3) [rad/s], ``thrust_norm`` (N,) [0..1]
    the set-points; ``integral`` (N, 3) [rad s] and ``mode`` (N,) (index into MODES) the
    controller memory, updated; ``gains`` (N, 3, 4), ``inertia`` (N, 3) [kg m^2], ``mlim``
    (N, 3) [N m], ``ilim`` (N, 3) [rad s], ``max_thrust_n`` (N,) [N], ``mix`` (N,
    MIX_PARAMS_SIZE) the constants; ``pwm_us`` (N, 4) [us] the output. ``deferred`` (N,)
    is set True for vehicles left to the reference path (bad measurement), whose memory
    and PWM this call leaves unchanged; returns how many there are. ``rows`` (M,) int64:
    the vehicles to step, each vehicle's arithmetic the same whichever others are in it;
    the other vehicles' entries are left as they are.
    """
    out = np.empty((7, 3))
    zero3 = np.zeros(3)
    n_deferred = 0
    for r in range(rows.shape[0]):
        i = rows[r]
        deferred[i] = False
        if kind[i] == KIND_OFF:
            integral[i, :] = 0.0
            mode[i] = MODE_NONE
            pwm_us[i, :] = mix[i, MIX_PWM_MIN_US]
            continue
        x = state[i]
        if not _measurement_ok(x):
            deferred[i] = True
            n_deferred += 1
            continue
        rates = x[_W0:_W1]
        if kind[i] == KIND_ATTITUDE:
            integ = integral[i] if mode[i] == MODE_ATTITUDE else zero3
            attitude_kernel(x[_Q0:_Q1], rates, q_sp[i], rates_ff[i], integ,
                            gains[i], inertia[i], mlim[i], ilim[i], dt_s, out)  # fmt: skip
            m0, m1, m2 = out[0, 0], out[0, 1], out[0, 2]
            integral[i, :] = out[1]
            mode[i] = MODE_ATTITUDE
        else:  # rate mode: chi1 = 0, d(chi2)/dt = -c2 chi2 (companion.control.attitude)
            ixx, iyy, izz = inertia[i, 0], inertia[i, 1], inertia[i, 2]
            p, q, r = rates[0], rates[1], rates[2]
            coupling = ((iyy - izz) * q * r / ixx, (izz - ixx) * p * r / iyy,
                        (ixx - iyy) * p * q / izz)  # fmt: skip
            m = np.empty(3)
            for a in range(3):
                u = inertia[i, a] * (-gains[i, a, 3] * (rates[a] - rates_sp[i, a]) - coupling[a])
                m[a] = min(max(u, -mlim[i, a]), mlim[i, a])
            m0, m1, m2 = m[0], m[1], m[2]
            integral[i, :] = 0.0
            mode[i] = MODE_RATES
        thrust_n = min(max(thrust_norm[i], 0.0), 1.0) * max_thrust_n[i]
        mix_pwm_kernel(mix[i], thrust_n, m0, m1, m2, pwm_us[i])
    return n_deferred


class FleetAttitude:
    """Attitude law + mixer state and constants of N vehicles (see the module doc).

    Per frame: :meth:`set_setpoint` for each vehicle, then one :meth:`step`.
    """

    def __init__(self, airframes: Sequence[Airframe], params: Sequence[att.AttitudeParams]) -> None:
        n = len(airframes)
        if len(params) != n:
            raise ValueError(f"params: {len(params)} for {n} airframes")
        self.airframes = tuple(airframes)
        self.mixers = tuple(Mixer.from_airframe(a) for a in airframes)
        self.mix = np.stack([pack_mix_params(m) for m in self.mixers])
        self.max_thrust_n = np.array([a.max_thrust_n for a in airframes], dtype=float)
        self.params = list(params)
        self.gains = np.zeros((n, 3, 4))
        self.inertia = np.zeros((n, 3))
        self.mlim = np.zeros((n, 3))
        self.ilim = np.zeros((n, 3))
        for i, p in enumerate(params):
            self.set_params(i, p)
        self.kind = np.zeros(n, dtype=np.int64)
        self.q_sp = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1))
        self.rates_ff = np.zeros((n, 3))
        self.rates_sp = np.zeros((n, 3))
        self.thrust_norm = np.zeros(n)
        self.integral = np.zeros((n, 3))
        """controller memory: integral of the attitude error per vehicle [rad s]"""
        self.mode = np.zeros(n, dtype=np.int64)
        """controller memory: mode per vehicle (index into MODES)"""
        self.pwm_us = np.empty((n, 4))
        self._deferred = np.zeros(n, dtype=np.bool_)
        self.all_rows = np.arange(n, dtype=np.int64)
        """every vehicle's index: :meth:`step`'s default ``rows``"""
        self._setpoints: list[att.AttitudeSetpoint | att.RateSetpoint | None] = [None] * n

    def set_params(self, i: int, params: att.AttitudeParams) -> None:
        """New gains and limits for vehicle i (parameters changed); keeps its memory."""
        k = AttitudeKernel(params)
        self.params[i] = params
        self.gains[i], self.inertia[i], self.mlim[i], self.ilim[i] = (
            k.gains, k.inertia, k.mlim, k.ilim)  # fmt: skip

    def set_setpoint(self, i: int, sp: att.AttitudeSetpoint | att.RateSetpoint | None) -> None:
        """Vehicle i's set-point for the next :meth:`step` (None: motors off).

        Set-points are immutable (frozen, read-only arrays), so one seen before is not
        copied again.
        """
        if sp is self._setpoints[i]:
            return
        self._setpoints[i] = sp
        if sp is None:
            self.kind[i] = KIND_OFF
        elif isinstance(sp, att.AttitudeSetpoint):
            self.kind[i] = KIND_ATTITUDE
            self.q_sp[i] = sp.q_frd_to_ned
            self.rates_ff[i] = 0.0 if sp.rates_ff_frd_rad_s is None else sp.rates_ff_frd_rad_s
            self.thrust_norm[i] = sp.thrust_norm
        else:
            self.kind[i] = KIND_RATES
            self.rates_sp[i] = sp.rates_frd_rad_s
            self.thrust_norm[i] = sp.thrust_norm

    def step(self, state: np.ndarray, dt_s: float, rows: np.ndarray | None = None) -> np.ndarray:
        """One inner-loop step for the world state (N, STATE_SIZE); returns PWM (N, 4) [us].

        ``rows`` (int64 indices) steps only those vehicles (default: all); the others'
        memory and PWM rows stay as they are. The returned array is reused by the next call.
        """
        if rows is None:
            rows = self.all_rows
        # (numba's Dispatcher stub does not take a star-argument: the ignores)
        n_deferred = fleet_attitude_kernel(  # type: ignore[call-arg]
            *self.kernel_arrays(state),  # type: ignore[arg-type]
            float(dt_s), self.pwm_us, self._deferred, rows,
        )  # fmt: skip
        if n_deferred:
            for i in rows[self._deferred[rows]].tolist():
                self._reference_step(i, state[i], dt_s)
        return self.pwm_us

    def kernel_arrays(self, state: np.ndarray) -> tuple[np.ndarray, ...]:
        """:func:`fleet_attitude_kernel`'s arguments before ``dt_s``, with the world
        ``state`` (N, STATE_SIZE): its set-points, memory and constants."""
        return (
            self.kind, state, self.q_sp, self.rates_ff, self.rates_sp, self.thrust_norm,
            self.integral, self.mode, self.gains, self.inertia, self.mlim, self.ilim,
            self.max_thrust_n, self.mix,
        )  # fmt: skip

    def controller_state(self, i: int) -> att.AttitudeState:
        """Vehicle i's controller memory as the reference law's state."""
        return att.AttitudeState(self.integral[i].copy(), MODES[int(self.mode[i])])

    def _reference_step(self, i: int, x: np.ndarray, dt_s: float) -> None:
        sp = self._setpoints[i]
        assert sp is not None
        inp = att.AttitudeInput(x[L.QUAT], x[L.RATES], sp)  # raises for a bad measurement
        out, new = att.step(self.params[i], self.controller_state(i), inp, dt_s)
        self.integral[i] = new.integral_rad_x_s
        self.mode[i] = MODES.index(new.mode)
        thrust_n = min(max(sp.thrust_norm, 0.0), 1.0) * float(self.max_thrust_n[i])
        self.pwm_us[i] = self.mixers[i].mix(thrust_n, out.moments_frd_n_m).pwm_us
