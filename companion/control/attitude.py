"""Attitude controller: the backstepping-PID law on the three body axes (paper eqs 22, 24, 25).

Runs inside the SITL's emulated firmware at 250-500 Hz (a real autopilot uses its own
loop instead). Pure: ``step(params, state, inputs, dt_s) -> (output, new_state)``.

Inputs are the measured attitude ``q_frd_to_ned`` and gyro rates ``rates_frd_rad_s``, and
one of two set-points:

- :class:`AttitudeSetpoint` (q_frd_to_ned, optional body-rate feed-forward): the full
  two-step law. The error is the body-frame rotation vector of ``conj(q_des) * q``
  (shortest path; correct at large angles and across the yaw wrap), not a difference
  of Euler angles.
- :class:`RateSetpoint` (body rates): enters at the law's second step. With no
  attitude loop chi1 = 0, so ``chi2 = rate - rate_sp`` and ``d(chi2)/dt = -c2 chi2``:
  a rate loop of bandwidth c2 per axis, no integrator.

Outputs are the moments U2 (roll), U3 (pitch), U4 (yaw) as true moments [N m] about the
FRD axes (``moments_frd_n_m``), saturated per axis; the collective thrust passes through
(the mixer is elsewhere and must not divide U2, U3 by the arm length again: the paper's
eqs 22/24 carry a "divide by l" because its U2, U3 are thrust differences).

Departures from the paper
-------------------------
- The paper writes the law on Euler angles and Euler rates. Here the error is the
  quaternion rotation vector and the rates are body rates (equal for small angles);
  this is what makes large-angle and yaw-wrap behaviour right.
- Each axis gets its own coupling term (eqs 22/24 swap them): from Euler's equations
  ``Ixx p_dot = (Iyy - Izz) q r + L`` etc., the compensated accelerations are
  ``(Iyy - Izz) q r / Ixx`` (roll), ``(Izz - Ixx) p r / Iyy`` (pitch),
  ``(Ixx - Iyy) p q / Izz`` (yaw). The rotor gyroscopic term ``J_r Omega_r`` is not
  compensated (the controller does not measure rotor speeds); the law rejects it.
- The angular-acceleration feed-forward of the paper (phi_ddot_des ...) is zero here:
  the companion sends attitude (and optionally rates), not angular accelerations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from companion.control import backstepping as bs
from uavcore.rotation import (
    FloatArray,
    as_vector,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    rotate_vector,
    rotvec_from_quat,
)

AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class AttitudeSetpoint:
    """Attitude and collective-thrust set-point (what SET_ATTITUDE_TARGET carries).

    Attributes:
        q_frd_to_ned: desired attitude [w, x, y, z] (normalised on construction).
        thrust_norm: collective thrust, normalised [0..1] (see position.ThrustMapping).
        rates_ff_frd_rad_s: optional body-rate feed-forward [rad/s], in the desired
            body frame; None means zero.
        thrust_n: the collective thrust in newtons when known (None from MAVLink) [N].
    """

    q_frd_to_ned: FloatArray
    thrust_norm: float
    rates_ff_frd_rad_s: FloatArray | None = None
    thrust_n: float | None = None

    def __post_init__(self) -> None:
        q = as_vector(self.q_frd_to_ned, 4, "q_frd_to_ned")
        q = quat_normalize(q)
        q.setflags(write=False)
        object.__setattr__(self, "q_frd_to_ned", q)
        if self.rates_ff_frd_rad_s is not None:
            ff = as_vector(self.rates_ff_frd_rad_s, 3, "rates_ff_frd_rad_s")
            object.__setattr__(self, "rates_ff_frd_rad_s", ff)
        if not 0.0 <= self.thrust_norm <= 1.0:
            raise ValueError(f"thrust_norm: must be in [0, 1], got {self.thrust_norm}")

    @classmethod
    def of_quaternion(
        cls, q_frd_to_ned: Sequence[float], thrust_norm: float, thrust_n: float | None = None
    ) -> AttitudeSetpoint:
        """``AttitudeSetpoint(q, thrust_norm, None, thrust_n)`` from four floats [w, x, y, z],
        without the array round trips: the same checks and errors, and the normalisation
        of :func:`uavcore.rotation.quat_normalize` (its one-quaternion path: the same
        operations, so the same bits)."""
        w, x, y, z = q_frd_to_ned
        if not (math.isfinite(w) and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise ValueError(f"q_frd_to_ned: must be finite, got {[w, x, y, z]}")
        s = math.sqrt(w * w + x * x + y * y + z * z)
        if not math.isfinite(s) or s < 1e-12:
            raise ValueError(f"cannot normalize quaternion {[w, x, y, z]}")
        if not 0.0 <= thrust_norm <= 1.0:
            raise ValueError(f"thrust_norm: must be in [0, 1], got {thrust_norm}")
        q = np.array((w / s, x / s, y / s, z / s))
        q.setflags(write=False)
        sp = object.__new__(cls)
        object.__setattr__(sp, "q_frd_to_ned", q)
        object.__setattr__(sp, "thrust_norm", thrust_norm)
        object.__setattr__(sp, "rates_ff_frd_rad_s", None)
        object.__setattr__(sp, "thrust_n", thrust_n)
        return sp


@dataclass(frozen=True)
class RateSetpoint:
    """Body-rate and collective-thrust set-point.

    Attributes:
        rates_frd_rad_s: desired body rates (p, q, r) [rad/s].
        thrust_norm: collective thrust, normalised [0..1].
        thrust_n: collective thrust in newtons when known [N].
    """

    rates_frd_rad_s: FloatArray
    thrust_norm: float
    thrust_n: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "rates_frd_rad_s", as_vector(self.rates_frd_rad_s, 3, "rates_frd_rad_s")
        )
        if not 0.0 <= self.thrust_norm <= 1.0:
            raise ValueError(f"thrust_norm: must be in [0, 1], got {self.thrust_norm}")


@dataclass(frozen=True)
class AttitudeParams:
    """Gains and limits of the attitude controller.

    Attributes:
        roll, pitch, yaw: per-axis backstepping parameters (body x, y, z).
        inertia_diag_kg_m2: (Ixx, Iyy, Izz) [kg m^2].
        moment_limit_frd_n_m: symmetric per-axis moment limits (> 0) [N m].
        integral_limit_rad_x_s: per-axis limit of |int(e) dt| [rad s] (inf: none).
    """

    roll: bs.AxisGains
    pitch: bs.AxisGains
    yaw: bs.AxisGains
    inertia_diag_kg_m2: FloatArray
    moment_limit_frd_n_m: FloatArray
    integral_limit_rad_x_s: FloatArray = field(
        default_factory=lambda: np.array([math.inf, math.inf, math.inf])
    )

    def __post_init__(self) -> None:
        inertia = as_vector(self.inertia_diag_kg_m2, 3, "inertia_diag_kg_m2")
        if not np.all(inertia > 0.0):
            raise ValueError(f"inertia_diag_kg_m2: must be > 0, got {inertia.tolist()}")
        lim = as_vector(self.moment_limit_frd_n_m, 3, "moment_limit_frd_n_m")
        if not np.all(lim > 0.0):
            raise ValueError(f"moment_limit_frd_n_m: must be > 0, got {lim.tolist()}")
        ilim = np.array(self.integral_limit_rad_x_s, dtype=float)
        if ilim.shape != (3,) or np.any(np.isnan(ilim)) or np.any(ilim < 0.0):
            raise ValueError(f"integral_limit_rad_x_s: need 3 values >= 0, got {ilim.tolist()}")
        ilim.setflags(write=False)
        object.__setattr__(self, "inertia_diag_kg_m2", inertia)
        object.__setattr__(self, "moment_limit_frd_n_m", lim)
        object.__setattr__(self, "integral_limit_rad_x_s", ilim)

    @property
    def gains(self) -> tuple[bs.AxisGains, bs.AxisGains, bs.AxisGains]:
        """(roll, pitch, yaw) gains."""
        return (self.roll, self.pitch, self.yaw)

    def axis_params(self, i: int) -> bs.AxisParams:
        """Per-axis law parameters of body axis i (0 roll, 1 pitch, 2 yaw)."""
        m = float(self.moment_limit_frd_n_m[i])
        return bs.AxisParams(
            self.gains[i], bs.AxisLimits(-m, m, float(self.integral_limit_rad_x_s[i]))
        )


Mode = Literal["none", "attitude", "rates"]


@dataclass(frozen=True)
class AttitudeState:
    """Controller memory: per-axis integral of the attitude error [rad s], and the mode.

    A step in a different mode than ``mode`` starts from zero integrators.
    """

    integral_rad_x_s: FloatArray = field(default_factory=lambda: np.zeros(3))
    mode: Mode = "none"

    def __post_init__(self) -> None:
        v = as_vector(self.integral_rad_x_s, 3, "integral_rad_x_s")
        object.__setattr__(self, "integral_rad_x_s", v)


def reset() -> AttitudeState:
    """Fresh controller state (zero integrators): on arming and on every mode change."""
    return AttitudeState()


@dataclass(frozen=True)
class AttitudeInput:
    """Measured attitude and rates, and the set-point of this step.

    Attributes:
        q_frd_to_ned: measured attitude [w, x, y, z].
        rates_frd_rad_s: measured body rates (gyro) [rad/s].
        setpoint: attitude or body-rate set-point.
    """

    q_frd_to_ned: FloatArray
    rates_frd_rad_s: FloatArray
    setpoint: AttitudeSetpoint | RateSetpoint

    def __post_init__(self) -> None:
        q = quat_normalize(as_vector(self.q_frd_to_ned, 4, "q_frd_to_ned"))
        q.setflags(write=False)
        object.__setattr__(self, "q_frd_to_ned", q)
        object.__setattr__(
            self, "rates_frd_rad_s", as_vector(self.rates_frd_rad_s, 3, "rates_frd_rad_s")
        )


@dataclass(frozen=True)
class AttitudeOutput:
    """Result of one attitude step.

    Attributes:
        moments_frd_n_m: saturated moments (U2 roll, U3 pitch, U4 yaw) [N m].
        thrust_norm: collective thrust passed through [0..1].
        thrust_n: collective thrust passed through [N] (None if unknown).
        error_frd_rad: attitude error rotation vector (zeros in rate mode) [rad].
        rates_des_frd_rad_s: desired body rates: eq 13's virtual control, or the rate
            set-point in rate mode [rad/s].
        chi1: per-axis chi1 [rad/s] (zeros in rate mode).
        chi2: per-axis chi2 = rate - rate_des [rad/s].
        saturation: per-axis +1 / -1 when clipped at the upper / lower moment limit.
        mode: "attitude" or "rates".
    """

    moments_frd_n_m: FloatArray
    thrust_norm: float
    thrust_n: float | None
    error_frd_rad: FloatArray
    rates_des_frd_rad_s: FloatArray
    chi1: FloatArray
    chi2: FloatArray
    saturation: tuple[int, int, int]
    mode: Mode


def coupling_accel_frd_rad_s2(
    inertia_diag_kg_m2: FloatArray, rates_frd_rad_s: FloatArray
) -> FloatArray:
    """Gyroscopic (Coriolis) angular accelerations of the free rigid body [rad/s^2].

    From Euler's equations ``I w_dot = -w x (I w) + tau``:
    ``((Iyy - Izz) q r / Ixx, (Izz - Ixx) p r / Iyy, (Ixx - Iyy) p q / Izz)``.
    """
    ixx, iyy, izz = (float(v) for v in inertia_diag_kg_m2)
    p, q, r = (float(v) for v in rates_frd_rad_s)
    return np.array(
        [(iyy - izz) * q * r / ixx, (izz - ixx) * p * r / iyy, (ixx - iyy) * p * q / izz]
    )


def step(
    params: AttitudeParams, state: AttitudeState, inp: AttitudeInput, dt_s: float
) -> tuple[AttitudeOutput, AttitudeState]:
    """One attitude-control step (see the module docstring).

    Args:
        params: gains, inertia and limits.
        state: integrators and mode from the previous step (or :func:`reset`).
        inp: measurement and set-point.
        dt_s: time since the previous step [s] (used for the integrators only).

    Returns:
        (output, new_state).
    """
    sp = inp.setpoint
    rates = inp.rates_frd_rad_s
    coupling = coupling_accel_frd_rad_s2(params.inertia_diag_kg_m2, rates)
    inertia = params.inertia_diag_kg_m2
    moments = np.zeros(3)
    chi1 = np.zeros(3)
    chi2 = np.zeros(3)
    rates_des = np.zeros(3)
    sats = [0, 0, 0]

    if isinstance(sp, RateSetpoint):
        # Second step only: chi1 = 0, d(chi2)/dt = -c2 chi2.
        for i, g in enumerate(params.gains):
            c2i = rates[i] - sp.rates_frd_rad_s[i]
            u = inertia[i] * (-g.c2 * c2i - coupling[i])
            m = params.moment_limit_frd_n_m[i]
            moments[i] = min(max(u, -m), m)
            sats[i] = bs.saturation_direction(u, moments[i])
            chi2[i] = c2i
        rates_des = np.array(sp.rates_frd_rad_s)
        out = AttitudeOutput(
            moments_frd_n_m=moments,
            thrust_norm=sp.thrust_norm,
            thrust_n=sp.thrust_n,
            error_frd_rad=np.zeros(3),
            rates_des_frd_rad_s=rates_des,
            chi1=chi1,
            chi2=chi2,
            saturation=(sats[0], sats[1], sats[2]),
            mode="rates",
        )
        return out, AttitudeState(np.zeros(3), "rates")

    integral = state.integral_rad_x_s if state.mode == "attitude" else np.zeros(3)
    q_err = quat_multiply(quat_conjugate(sp.q_frd_to_ned), inp.q_frd_to_ned)
    error = rotvec_from_quat(q_err)
    if sp.rates_ff_frd_rad_s is None:
        ff = np.zeros(3)
    else:
        # desired-body-frame feed-forward expressed in the current body frame
        ff = rotate_vector(quat_conjugate(q_err), sp.rates_ff_frd_rad_s)
    new_integral = np.zeros(3)
    for i in range(3):
        ax_in = bs.AxisInput(
            error=float(error[i]),
            rate=float(rates[i]),
            rate_ff=float(ff[i]),
            accel_ff=0.0,
            coupling=float(coupling[i]),
            inertia=float(inertia[i]),
        )
        ax_out, ax_state = bs.step(
            params.axis_params(i), bs.AxisState(float(integral[i])), ax_in, dt_s
        )
        moments[i] = ax_out.u
        sats[i] = ax_out.saturation
        chi1[i] = ax_out.terms.chi1
        chi2[i] = ax_out.terms.chi2
        rates_des[i] = ax_out.terms.rate_des
        new_integral[i] = ax_state.integral
    out = AttitudeOutput(
        moments_frd_n_m=moments,
        thrust_norm=sp.thrust_norm,
        thrust_n=sp.thrust_n,
        error_frd_rad=error,
        rates_des_frd_rad_s=rates_des,
        chi1=chi1,
        chi2=chi2,
        saturation=(sats[0], sats[1], sats[2]),
        mode="attitude",
    )
    return out, AttitudeState(new_integral, "attitude")
