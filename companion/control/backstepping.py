"""The paper's backstepping-PID law for one double-integrator axis (Section III, eqs 8-23).

Pure functions over frozen dataclasses: no I/O, no clocks. The same law runs on the
attitude axes (roll, pitch, yaw; "inertia" = principal moment of inertia [kg m^2],
output = moment [N m]) and on the translational axes (x, y, z in NED; "inertia" =
mass [kg], output = force [N]).

The law (paper-notes.md, checked derivation)
--------------------------------------------
With the error ``e = x - x_des`` and its integral ``I = int(e) dt``::

    chi1     = k1 e + k2 I                                         (eq 10)
    rate_des = rate_ff - (k2/k1) e - (c1/k1) chi1   (virtual control, eq 13)
    chi2     = rate - rate_des                                      (eq 14)

Choosing ``d(chi2)/dt = -c2 chi2 - k1 chi1`` makes ``V2 = (chi1^2 + chi2^2)/2``
decrease as ``dV2/dt = -c1 chi1^2 - c2 chi2^2`` and yields the PID form
``e_ddot = -KD e_dot - KP e - KI I`` with (eq 23, correct as printed)::

    KP = k1^2 + c1 k2/k1 + c1 c2 + c2 k2/k1
    KI = k1 k2 + c1 c2 k2/k1
    KD = c1 + k2/k1 + c2

The axis output is ``u = inertia * (-KP e - KI I - KD e_dot - coupling + accel_ff)``
where ``coupling`` is the known acceleration the plant adds by itself
(``x_ddot = u/inertia + coupling``: gyroscopic terms for attitude, gravity for
translation) and ``accel_ff = x_des_ddot``. ``k2 = 0`` gives the paper's PD law.

The characteristic polynomial factors as
``s^3 + KD s^2 + KP s + KI = (s + k2/k1) (s^2 + (c1 + c2) s + c1 c2 + k1^2)``,
which is Hurwitz for any positive k1, k2, c1, c2; :func:`gains_from_poles` uses this
factorisation for pole placement.

Departures from the printed equations
-------------------------------------
- ``e_dot`` is ``rate - rate_ff`` from the *measured* rate (gyro or velocity), never a
  differentiated error, so set-point steps give no derivative kick.
- The output is the true moment / force ``inertia * (...)``; eqs 22, 24 and 25 divide by
  the arm length l, which belongs to the mixer (U2, U3 are thrust differences there).
- Each axis gets its own coupling term and its own feed-forward (eqs 22/24 swap them).
- Saturation with anti-windup (integrator clamp and conditional integration) is added;
  the paper has none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from uavcore.schema import spec


@dataclass(frozen=True)
class AxisGains:
    """Backstepping parameters of one axis (paper's k1, k2, c1, c2; per-axis k3..k6 etc.).

    Units: with e in [X] (rad or m), k1 and c1, c2 are [1/s], k2 is [1/s^2] so that
    ``chi1 = k1 e + k2 int(e)`` is in [X/s] (a rate). Raises ValueError (message
    ``"<field>: ..."`` naming the axis and the value) unless k1 > 0, c1 > 0, c2 > 0,
    k2 >= 0, all finite.
    """

    k1: float = field(metadata=spec(doc="k1: error weight of chi1", unit="1/s", gt=0.0))
    k2: float = field(
        metadata=spec(doc="k2: integral weight of chi1 (0 = PD)", unit="1/s^2", ge=0.0)
    )
    c1: float = field(metadata=spec(doc="c1: first-step damping", unit="1/s", gt=0.0))
    c2: float = field(metadata=spec(doc="c2: second-step damping", unit="1/s", gt=0.0))
    axis: str = "axis"
    """Axis name used in error messages only (e.g. "roll", "x")."""

    def __post_init__(self) -> None:
        for name, lower, strict in (
            ("k1", 0.0, True),
            ("k2", 0.0, False),
            ("c1", 0.0, True),
            ("c2", 0.0, True),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{name}: axis '{self.axis}': must be a finite number, got {v!r}")
            if (strict and not v > lower) or (not strict and not v >= lower):
                rel = ">" if strict else ">="
                raise ValueError(f"{name}: axis '{self.axis}': must be {rel} 0, got {name} = {v!r}")

    @property
    def kp(self) -> float:
        """KP of eq 23 [1/s^2]."""
        return pid_from_backstepping(self.k1, self.k2, self.c1, self.c2)[0]

    @property
    def ki(self) -> float:
        """KI of eq 23 [1/s^3]."""
        return pid_from_backstepping(self.k1, self.k2, self.c1, self.c2)[1]

    @property
    def kd(self) -> float:
        """KD of eq 23 [1/s]."""
        return pid_from_backstepping(self.k1, self.k2, self.c1, self.c2)[2]

    @property
    def is_pd(self) -> bool:
        """True when k2 = 0 (no integral action: the paper's PD for altitude and yaw)."""
        return self.k2 == 0.0


def pid_from_backstepping(k1: float, k2: float, c1: float, c2: float) -> tuple[float, float, float]:
    """(KP, KI, KD) of eq 23 from the backstepping parameters (units as AxisGains)."""
    kp = k1 * k1 + c1 * k2 / k1 + c1 * c2 + c2 * k2 / k1
    ki = k1 * k2 + c1 * c2 * k2 / k1
    kd = c1 + k2 / k1 + c2
    return kp, ki, kd


def gains_from_poles(
    omega_n_rad_s: float, zeta: float, integral_pole_rad_s: float = 0.0, axis: str = "axis"
) -> AxisGains:
    """Backstepping parameters placing the closed-loop poles.

    The poles are ``-integral_pole_rad_s`` (the integrator's real pole, ``k2/k1``;
    0 gives PD) and the roots of ``s^2 + 2 zeta omega_n s + omega_n^2``
    (``c1 + c2 = 2 zeta omega_n``, ``c1 c2 + k1^2 = omega_n^2``), for any zeta > 0:
    ``c1 = c2 = zeta omega_n`` when that leaves ``k1^2 >= omega_n^2 / 2`` (zeta <= 1/sqrt(2)),
    otherwise ``c1 c2 = omega_n^2 / 2`` (unequal, c2 > c1) so that k1 stays away from 0.
    ``k2 = integral_pole * k1``.
    """
    if not (omega_n_rad_s > 0.0 and zeta > 0.0 and integral_pole_rad_s >= 0.0):
        raise ValueError(
            f"axis '{axis}': need omega_n > 0, zeta > 0, integral pole >= 0; got "
            f"{omega_n_rad_s}, {zeta}, {integral_pole_rad_s}"
        )
    a = 2.0 * zeta * omega_n_rad_s
    b = omega_n_rad_s**2
    return _from_quadratic(a, b, integral_pole_rad_s, axis)


def _from_quadratic(a: float, b: float, p: float, axis: str) -> AxisGains:
    """k1, k2, c1, c2 with c1 + c2 = a, c1 c2 + k1^2 = b, k2/k1 = p."""
    prod = min(a * a / 4.0, b / 2.0)
    disc = math.sqrt(max(a * a / 4.0 - prod, 0.0))
    # c1 + c2 and c1 c2 are what matter; the larger goes to c2, the rate-loop gain that
    # a body-rate set-point (second step only) sees.
    c1, c2 = a / 2.0 - disc, a / 2.0 + disc
    k1 = math.sqrt(b - prod)
    return AxisGains(k1=k1, k2=p * k1, c1=c1, c2=c2, axis=axis)


def gains_from_pid(kp: float, ki: float, kd: float, axis: str = "axis") -> AxisGains:
    """Backstepping parameters realising given (KP, KI, KD) (inverse of eq 23).

    Possible when ``s^3 + kd s^2 + kp s + ki`` (or ``s^2 + kd s + kp`` for ki = 0) is
    Hurwitz. With three real roots the slowest one is taken as the integrator pole.
    Raises ValueError naming the axis otherwise.
    """
    import numpy as np  # local: only this helper needs polynomial roots

    if ki == 0.0:
        if not (kd > 0.0 and kp > 0.0):
            raise ValueError(f"axis '{axis}': PD gains need kp > 0 and kd > 0, got {kp}, {kd}")
        return _from_quadratic(kd, kp, 0.0, axis)
    roots = np.roots([1.0, kd, kp, ki])
    if not np.all(roots.real < 0.0):
        raise ValueError(f"axis '{axis}': (kp, ki, kd) = ({kp}, {ki}, {kd}) is not Hurwitz")
    real = [r for r in roots if abs(r.imag) < 1e-9 * max(1.0, abs(r))]
    p = -max(r.real for r in real)  # slowest real root
    a = kd - p
    b = ki / p
    return _from_quadratic(a, b, p, axis)


@dataclass(frozen=True)
class AxisLimits:
    """Saturation and anti-windup of one axis.

    ``output_min``/``output_max`` bound u (N m or N); ``integral_limit`` bounds
    ``|int(e) dt|`` (units of e times s: rad s or m s). Infinite means no limit.
    """

    output_min: float = -math.inf
    output_max: float = math.inf
    integral_limit: float = math.inf

    def __post_init__(self) -> None:
        if not self.output_min < self.output_max:
            raise ValueError(
                f"output_max: must exceed output_min ({self.output_min}), got {self.output_max}"
            )
        if not self.integral_limit >= 0.0:
            raise ValueError(f"integral_limit: must be >= 0, got {self.integral_limit}")


@dataclass(frozen=True)
class AxisParams:
    """Gains and limits of one axis: the ``params`` of :func:`step`."""

    gains: AxisGains
    limits: AxisLimits = AxisLimits()


@dataclass(frozen=True)
class AxisState:
    """Controller memory of one axis: ``integral = int(e) dt`` [units of e times s]."""

    integral: float = 0.0


def reset() -> AxisState:
    """Fresh state (zero integrator): call on every mode change or re-arm."""
    return AxisState()


@dataclass(frozen=True)
class AxisInput:
    """Inputs of one axis at one instant.

    Attributes:
        error: e = x - x_des [X] (rad or m).
        rate: measured rate dx/dt [X/s] (gyro rate or velocity).
        rate_ff: desired rate dx_des/dt [X/s]; ``e_dot = rate - rate_ff``.
        accel_ff: desired acceleration d2x_des/dt2 [X/s^2].
        coupling: known plant acceleration to compensate [X/s^2]
            (plant: ``x_ddot = u / inertia + coupling``).
        inertia: moment of inertia [kg m^2] or mass [kg] of the axis.
    """

    error: float
    rate: float
    rate_ff: float = 0.0
    accel_ff: float = 0.0
    coupling: float = 0.0
    inertia: float = 1.0


@dataclass(frozen=True)
class AxisTerms:
    """The law's intermediate values, unsaturated.

    Attributes:
        chi1: k1 e + k2 int(e) [X/s] (eq 10).
        chi2: rate - rate_des [X/s] (eq 14).
        rate_des: virtual control of eq 13, the desired rate [X/s].
        accel_cmd: commanded axis acceleration ``-KP e - KI I - KD e_dot - coupling
            + accel_ff`` [X/s^2] (what u/inertia must supply).
        u: ``inertia * accel_cmd`` [N m or N], before saturation.
    """

    chi1: float
    chi2: float
    rate_des: float
    accel_cmd: float
    u: float


@dataclass(frozen=True)
class AxisOutput:
    """Result of :func:`step`: saturated output u [N m or N], saturation flag, terms.

    ``saturation`` is +1 when the output was clipped at ``output_max``, -1 at
    ``output_min``, 0 otherwise.
    """

    u: float
    saturation: int
    terms: AxisTerms


def law(gains: AxisGains, state: AxisState, inp: AxisInput) -> AxisTerms:
    """Evaluate the backstepping-PID law (unsaturated) for the current integrator."""
    k1, k2, c1 = gains.k1, gains.k2, gains.c1
    e = inp.error
    e_dot = inp.rate - inp.rate_ff
    chi1 = k1 * e + k2 * state.integral
    rate_des = inp.rate_ff - (k2 / k1) * e - (c1 / k1) * chi1
    chi2 = inp.rate - rate_des
    kp, ki, kd = pid_from_backstepping(gains.k1, gains.k2, gains.c1, gains.c2)
    accel = -kp * e - ki * state.integral - kd * e_dot - inp.coupling + inp.accel_ff
    return AxisTerms(
        chi1=chi1, chi2=chi2, rate_des=rate_des, accel_cmd=accel, u=inp.inertia * accel
    )


def saturation_direction(u_cmd: float, u_achieved: float, tol: float = 1e-12) -> int:
    """+1 when the achieved output is below the command (clipped high), -1 above, else 0."""
    scale = tol * max(1.0, abs(u_cmd))
    if u_cmd - u_achieved > scale:
        return 1
    if u_achieved - u_cmd > scale:
        return -1
    return 0


def integrate(
    gains: AxisGains,
    state: AxisState,
    error: float,
    dt_s: float,
    saturation: int = 0,
    integral_limit: float = math.inf,
) -> AxisState:
    """Advance ``int(e) dt`` by ``error * dt_s`` with anti-windup.

    Conditional integration: the integrator term of u is ``-KI * I``, so integrating
    ``e`` moves u by ``-KI e dt``; while the output is clipped high (``saturation =
    +1``) an ``e < 0`` (which would raise u further) is not integrated, and likewise
    for clipped low. The result is clamped to ``|I| <= integral_limit``. With k2 = 0
    (PD) the integrator stays at zero.
    """
    if dt_s < 0.0 or not math.isfinite(dt_s):
        raise ValueError(f"dt_s: must be a finite number >= 0, got {dt_s}")
    if gains.k2 == 0.0:
        return AxisState(0.0)
    integral = state.integral
    if saturation * error >= 0.0:
        integral += error * dt_s
    integral = min(max(integral, -integral_limit), integral_limit)
    return AxisState(integral)


def step(
    params: AxisParams, state: AxisState, inp: AxisInput, dt_s: float
) -> tuple[AxisOutput, AxisState]:
    """One control step of one axis: law, saturation, anti-windup integration.

    The output uses the integrator value at the start of the step (forward Euler);
    the returned state holds the integral advanced by ``inp.error * dt_s``.
    """
    terms = law(params.gains, state, inp)
    lim = params.limits
    u = min(max(terms.u, lim.output_min), lim.output_max)
    sat = saturation_direction(terms.u, u)
    new_state = integrate(params.gains, state, inp.error, dt_s, sat, lim.integral_limit)
    return AxisOutput(u=u, saturation=sat, terms=terms), new_state


# Lyapunov analysis ------------------------------------------------------------------------


def lyapunov_v2(chi1: float, chi2: float) -> float:
    """V2 = (chi1^2 + chi2^2) / 2 (eq 18) [X^2/s^2]."""
    return 0.5 * (chi1 * chi1 + chi2 * chi2)


def lyapunov_v2_dot(gains: AxisGains, chi1: float, chi2: float) -> float:
    """dV2/dt = -c1 chi1^2 - c2 chi2^2 along unsaturated closed-loop motion [X^2/s^3]."""
    return -gains.c1 * chi1 * chi1 - gains.c2 * chi2 * chi2


def chi_derivatives(gains: AxisGains, chi1: float, chi2: float) -> tuple[float, float]:
    """(d chi1/dt, d chi2/dt) of the closed loop: (k1 chi2 - c1 chi1, -c2 chi2 - k1 chi1)."""
    return gains.k1 * chi2 - gains.c1 * chi1, -gains.c2 * chi2 - gains.k1 * chi1
