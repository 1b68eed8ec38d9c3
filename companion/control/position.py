"""Position controller: the backstepping-PID law on x, y, z (NED), inverted to attitude + thrust.

Runs in each companion at 50-100 Hz. Pure: ``step(params, state, inputs, dt_s) ->
(output, new_state)``.

1. Per axis (mass in place of inertia) the law of :mod:`backstepping` gives the force
   the rotors must produce, ``F_i = m (-KP e - KI I - KD e_dot - coupling_i + acc_ref_i)``
   with ``e = pos - pos_ref``, ``e_dot = vel - vel_ref`` (measured velocity) and the
   coupling ``(0, 0, g)``: gravity is the plant's own acceleration in NED, so
   compensating it is the hover feed-forward. Then ``F = -T * z_body_ned``.
   Before the law, the position error is clamped (horizontal norm to
   ``error_limit_xy_m``, vertical to ``error_limit_z_m``): far from the reference the
   loop then flies at a bounded closing speed (about ``KP/KD * limit``) instead of
   accelerating at full tilt and overshooting; inside the limits the law is unchanged.
   The paper has no such limit; its steps are small.
2. Limits, vertical first: the upward component ``-F_z`` is clipped to
   ``[thrust_min_n, thrust_max_n]``; the horizontal component is scaled down (keeping its
   direction) so that the tilt stays within ``max_tilt_rad`` and ``|F| <= thrust_max_n``.
3. Anti-windup: an axis whose achieved force differs from the command is saturated in
   that direction, and its integrator is frozen against it (conditional integration),
   then clamped to ``integral_limit_m_x_s``.
4. Inversion: ``z_body = -F/|F|``; the body x axis is ``y_c x z_body`` normalised with
   ``y_c = (-sin yaw, cos yaw, 0)``, which keeps the Z-Y-X yaw of the result exactly the
   commanded yaw; thrust ``T = |F|``.
5. Normalised thrust, an explicit option (:data:`ThrustMapping`):
   ``"max_thrust"``: ``thrust_norm = T / vehicle_max_thrust_n`` (the bundled SITL's map);
   ``"hover_thrust"``: ``thrust_norm = hover_thrust_norm * T / (m g)`` (what PX4 and
   ArduPilot expect: their thrust is a throttle whose hover value they estimate).

No body-rate feed-forward is produced (``rates_ff_frd_rad_s = None``): the attitude
loop is fast enough for the paper's paths. The law's virtual control (eq 13, here a
desired velocity) is reported in the output for logging.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal, NamedTuple

import numpy as np

from companion.control import backstepping as bs
from companion.control.attitude import AttitudeSetpoint
from companion.control.references import ReferenceSample
from uavcore.airframe import GRAVITY_M_S2
from uavcore.rotation import FloatArray, as_vector, quat_from_matrix, quat_of_elements

ThrustMapping = Literal["max_thrust", "hover_thrust"]
"""How newtons map to ``thrust_norm`` (see the module docstring, item 5)."""


class _AxisConstants(NamedTuple):
    """What :func:`step` needs of one axis's gains, computed once per parameter set.

    Attributes:
        k1, k2: backstepping k1 [1/s], k2 [1/s^2].
        k2_over_k1: k2 / k1 [1/s].
        c1_over_k1: c1 / k1 [1].
        kp, ki, kd: the PID gains of eq 23 [1/s^2, 1/s^3, 1/s].
        integral_limit: limit of |int(e) dt| [m s].
    """

    k1: float
    k2: float
    k2_over_k1: float
    c1_over_k1: float
    kp: float
    ki: float
    kd: float
    integral_limit: float


class _LawConstants(NamedTuple):
    """Per-axis constants (x, y, z) and ``tan(max_tilt_rad)`` [1] of a parameter set."""

    x: _AxisConstants
    y: _AxisConstants
    z: _AxisConstants
    tan_max_tilt: float


def _axis_constants(g: bs.AxisGains, integral_limit: float) -> _AxisConstants:
    kp, ki, kd = bs.pid_from_backstepping(g.k1, g.k2, g.c1, g.c2)
    return _AxisConstants(g.k1, g.k2, g.k2 / g.k1, g.c1 / g.k1, kp, ki, kd, integral_limit)


def _finite3(v: list[float], name: str) -> list[float]:
    """``v`` (three floats), ValueError naming ``name`` as :func:`as_vector` if one is not
    finite."""
    x, y, z = v
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name}: must be finite, got {v}")
    return v


def _vector3(x: float, y: float, z: float, name: str) -> FloatArray:
    """A read-only array of three floats, ValueError naming ``name`` if one is not finite
    (what :func:`uavcore.rotation.as_vector` gives, without its copy and shape check)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name}: must be finite, got {[x, y, z]}")
    a = np.array((x, y, z))
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PositionParams:
    """Gains, vehicle figures and limits of the position controller.

    Attributes:
        x, y, z: per-axis backstepping parameters (NED).
        mass_kg: vehicle mass [kg].
        max_tilt_rad: largest tilt of the thrust axis from vertical, in (0, pi/2) [rad].
        thrust_min_n: smallest collective thrust commanded (> 0, keeps attitude
            authority and a defined thrust direction) [N].
        thrust_max_n: largest collective thrust commanded [N].
        vehicle_max_thrust_n: thrust at thrust_norm = 1 for the "max_thrust" map [N].
        hover_thrust_norm: thrust_norm that hovers, for the "hover_thrust" map [0..1].
        thrust_mapping: "max_thrust" or "hover_thrust".
        integral_limit_m_x_s: per-axis limit of |int(e) dt| [m s] (inf: none).
        error_limit_xy_m: clamp of the horizontal position error's norm [m] (inf: none).
        error_limit_z_m: clamp of the vertical position error [m] (inf: none).
        gravity_m_s2: g [m/s^2].
    """

    x: bs.AxisGains
    y: bs.AxisGains
    z: bs.AxisGains
    mass_kg: float
    max_tilt_rad: float
    thrust_min_n: float
    thrust_max_n: float
    vehicle_max_thrust_n: float
    hover_thrust_norm: float
    thrust_mapping: ThrustMapping = "max_thrust"
    integral_limit_m_x_s: FloatArray = field(
        default_factory=lambda: np.array([math.inf, math.inf, math.inf])
    )
    error_limit_xy_m: float = math.inf
    error_limit_z_m: float = math.inf
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        if not (self.error_limit_xy_m > 0.0 and self.error_limit_z_m > 0.0):
            raise ValueError(
                f"error_limit_xy_m: error limits must be > 0, got {self.error_limit_xy_m}, "
                f"{self.error_limit_z_m}"
            )
        if not self.mass_kg > 0.0:
            raise ValueError(f"mass_kg: must be > 0, got {self.mass_kg}")
        if not 0.0 < self.max_tilt_rad < 0.5 * math.pi:
            raise ValueError(f"max_tilt_rad: must be in (0, pi/2), got {self.max_tilt_rad}")
        if not 0.0 < self.thrust_min_n < self.thrust_max_n:
            raise ValueError(
                f"thrust_min_n: need 0 < thrust_min_n < thrust_max_n, got "
                f"{self.thrust_min_n} and {self.thrust_max_n}"
            )
        if not self.vehicle_max_thrust_n > 0.0:
            raise ValueError(f"vehicle_max_thrust_n: must be > 0, got {self.vehicle_max_thrust_n}")
        if not 0.0 < self.hover_thrust_norm < 1.0:
            raise ValueError(f"hover_thrust_norm: must be in (0, 1), got {self.hover_thrust_norm}")
        if self.thrust_mapping not in ("max_thrust", "hover_thrust"):
            raise ValueError(
                "thrust_mapping: must be 'max_thrust' or 'hover_thrust', "
                f"got {self.thrust_mapping!r}"
            )
        ilim = np.array(self.integral_limit_m_x_s, dtype=float)
        if ilim.shape != (3,) or np.any(np.isnan(ilim)) or np.any(ilim < 0.0):
            raise ValueError(f"integral_limit_m_x_s: need 3 values >= 0, got {ilim.tolist()}")
        ilim.setflags(write=False)
        object.__setattr__(self, "integral_limit_m_x_s", ilim)

    @property
    def gains(self) -> tuple[bs.AxisGains, bs.AxisGains, bs.AxisGains]:
        """(x, y, z) gains."""
        return (self.x, self.y, self.z)

    @cached_property
    def law_constants(self) -> _LawConstants:
        """The gains' derived figures :func:`step` uses, computed on first use."""
        lim = self.integral_limit_m_x_s.tolist()
        return _LawConstants(
            _axis_constants(self.x, lim[0]),
            _axis_constants(self.y, lim[1]),
            _axis_constants(self.z, lim[2]),
            math.tan(self.max_tilt_rad),
        )


@dataclass(frozen=True)
class PositionState:
    """Controller memory: per-axis integral of the position error, NED [m s]."""

    integral_ned_m_x_s: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "integral_ned_m_x_s", as_vector(self.integral_ned_m_x_s, 3, "integral_ned_m_x_s")
        )

    @classmethod
    def of_validated(cls, integral_ned_m_x_s: FloatArray) -> PositionState:
        """A state around an array already checked as ``__post_init__`` would (read-only,
        float, shape (3,), finite), without checking it again."""
        state = object.__new__(cls)
        object.__setattr__(state, "integral_ned_m_x_s", integral_ned_m_x_s)
        return state


def reset() -> PositionState:
    """Fresh state (zero integrators): on entering offboard control or any mode change."""
    return PositionState()


@dataclass(frozen=True)
class PositionInput:
    """Measured position and velocity (NED) and the reference sample of this step."""

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    reference: ReferenceSample

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", as_vector(self.pos_ned_m, 3, "pos_ned_m"))
        object.__setattr__(self, "vel_ned_m_s", as_vector(self.vel_ned_m_s, 3, "vel_ned_m_s"))

    @classmethod
    def of_arrays(
        cls, pos_ned_m: FloatArray, vel_ned_m_s: FloatArray, reference: ReferenceSample
    ) -> PositionInput:
        """An input around two float arrays of shape (3,) (a :class:`VehicleState`'s),
        neither copied nor checked: :func:`step` checks that they are finite, with the
        errors of ``__post_init__``. The caller must not change them while it is in use."""
        inp = object.__new__(cls)
        object.__setattr__(inp, "pos_ned_m", pos_ned_m)
        object.__setattr__(inp, "vel_ned_m_s", vel_ned_m_s)
        object.__setattr__(inp, "reference", reference)
        return inp


@dataclass(frozen=True)
class PositionOutput:
    """Result of one position step.

    Attributes:
        setpoint: attitude + thrust set-point for the autopilot.
        error_ned_m: position error after the error clamp [m].
        force_cmd_ned_n: rotor force the law asks for, before limits [N].
        force_ned_n: rotor force after tilt and thrust limits (= -T z_body) [N].
        vel_des_ned_m_s: the law's virtual control (eq 13), a desired velocity [m/s].
        chi1: per-axis chi1 [m/s].
        chi2: per-axis chi2 = vel - vel_des [m/s].
        saturation: per-axis +1 / -1 when the achieved force is below / above the command.
        tilt_rad: tilt of the commanded thrust axis from vertical [rad].
    """

    setpoint: AttitudeSetpoint
    error_ned_m: FloatArray
    force_cmd_ned_n: FloatArray
    force_ned_n: FloatArray
    vel_des_ned_m_s: FloatArray
    chi1: FloatArray
    chi2: FloatArray
    saturation: tuple[int, int, int]
    tilt_rad: float


def thrust_norm_from_newtons(params: PositionParams, thrust_n: float) -> float:
    """Collective thrust [N] to ``thrust_norm`` [0..1] with the configured mapping (clipped)."""
    if params.thrust_mapping == "max_thrust":
        t = thrust_n / params.vehicle_max_thrust_n
    else:
        t = params.hover_thrust_norm * thrust_n / (params.mass_kg * params.gravity_m_s2)
    return min(max(t, 0.0), 1.0)


def _clamp_xy(ex: float, ey: float, limit_xy_m: float) -> tuple[float, float]:
    """Horizontal error [m] with its norm clamped to ``limit_xy_m``.

    The norm is numpy's ``hypot`` (not ``math.hypot``, which rounds differently), and it
    is only computed when the squared norm does not put the error clearly inside the
    limit (``ex^2 + ey^2 < limit^2 (1 - 1e-9)`` is far beyond the rounding of either).
    """
    s2 = ex * ex + ey * ey
    if s2 < limit_xy_m * limit_xy_m * (1.0 - 1e-9):
        return ex, ey
    n = float(np.hypot(ex, ey))
    if n > limit_xy_m:
        k = limit_xy_m / n
        return ex * k, ey * k
    return ex, ey


def clamp_error(error_ned_m: FloatArray, limit_xy_m: float, limit_z_m: float) -> FloatArray:
    """Position error [m] with its horizontal norm and its vertical part clamped."""
    ex, ey, ez = np.asarray(error_ned_m, dtype=float).tolist()
    ex, ey = _clamp_xy(ex, ey, limit_xy_m)
    return np.array([ex, ey, min(max(ez, -limit_z_m), limit_z_m)])


def _norm(v: FloatArray) -> float:
    """``np.linalg.norm`` of a 1-D float array, without its checks: the same ``dot``
    (BLAS, which may fuse multiply-adds) and square root, so the same bits."""
    return math.sqrt(v.dot(v))


def _limit_xy(
    fx: float, fy: float, up: float, thrust_max_n: float, tan_max_tilt: float
) -> tuple[float, float]:
    """Horizontal force [N] scaled (direction kept) to the tilt and total-thrust limits
    for the upward part ``up`` [N] (see :func:`limit_thrust_vector`)."""
    h_norm = _norm(np.array((fx, fy)))
    h_max = min(up * tan_max_tilt, math.sqrt(max(thrust_max_n**2 - up * up, 0.0)))
    if h_norm > h_max:
        k = h_max / h_norm
        return fx * k, fy * k
    return fx, fy


def limit_thrust_vector(
    force_ned_n: FloatArray, thrust_min_n: float, thrust_max_n: float, max_tilt_rad: float
) -> FloatArray:
    """Clip a desired rotor force [N] to the thrust and tilt limits, vertical first.

    The upward part ``-F_z`` is clipped to ``[thrust_min_n, thrust_max_n]``; the
    horizontal part keeps its direction and is scaled to at most
    ``min(up * tan(max_tilt), sqrt(thrust_max^2 - up^2))``.
    """
    fx, fy, fz = np.asarray(force_ned_n, dtype=float).tolist()
    up = min(max(-fz, thrust_min_n), thrust_max_n)
    hx, hy = _limit_xy(fx, fy, up, thrust_max_n, math.tan(max_tilt_rad))
    return np.array([hx, hy, -up])


def _attitude_matrix(fx: float, fy: float, fz: float, yaw_rad: float) -> list[list[float]]:
    """Rows of the FRD-to-NED rotation whose -z body axis is along the force [N] and whose
    Z-Y-X yaw is ``yaw_rad`` (see :func:`attitude_from_thrust`)."""
    e = _attitude_elements(fx, fy, fz, yaw_rad)
    return [list(e[0:3]), list(e[3:6]), list(e[6:9])]


def _attitude_elements(fx: float, fy: float, fz: float, yaw_rad: float) -> tuple[float, ...]:
    """:func:`_attitude_matrix` as its nine elements, row by row."""
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if n <= 0.0 or fz >= 0.0:
        raise ValueError(f"force_ned_n: must point upward (z < 0), got {[fx, fy, fz]}")
    # body z along -force, body x = y_c x z_b (normalised), body y = z_b x x_b; in floats,
    # as numpy's cross/norm/column_stack cost ~50 us per call on 3-vectors
    zx, zy, zz = -fx / n, -fy / n, -fz / n
    cx, cy = -math.sin(yaw_rad), math.cos(yaw_rad)  # y_c = (cx, cy, 0)
    xx, xy, xz = cy * zz, -cx * zz, cx * zy - cy * zx
    xn = math.sqrt(xx * xx + xy * xy + xz * xz)  # non-zero: z_b has a positive down part
    xx, xy, xz = xx / xn, xy / xn, xz / xn
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return (xx, yx, zx, xy, yy, zy, xz, yz, zz)


def attitude_from_thrust(force_ned_n: FloatArray, yaw_rad: float) -> FloatArray:
    """Attitude ``q_frd_to_ned`` whose -z body axis is along ``force_ned_n`` and Z-Y-X yaw is
    ``yaw_rad``. The force must point upward (``F_z < 0``) and must not be horizontal."""
    fx, fy, fz = np.asarray(force_ned_n, dtype=float).tolist()
    return quat_from_matrix(_attitude_matrix(fx, fy, fz, yaw_rad))


def _axis_law(
    c: _AxisConstants,
    integral: float,
    e: float,
    rate: float,
    rate_ff: float,
    accel_ff: float,
    coupling: float,
    inertia: float,
) -> tuple[float, float, float, float]:
    """(chi1, chi2, rate_des, u) of :func:`backstepping.law` for one axis, in floats
    (the same operations in the same order, so the same bits)."""
    e_dot = rate - rate_ff
    chi1 = c.k1 * e + c.k2 * integral
    rate_des = rate_ff - c.k2_over_k1 * e - c.c1_over_k1 * chi1
    chi2 = rate - rate_des
    accel = -c.kp * e - c.ki * integral - c.kd * e_dot - coupling + accel_ff
    return chi1, chi2, rate_des, inertia * accel


def _integrate(c: _AxisConstants, integral: float, error: float, dt_s: float, sat: int) -> float:
    """:func:`backstepping.integrate` for one axis in floats (``dt_s`` already checked)."""
    if c.k2 == 0.0:
        return 0.0
    if sat * error >= 0.0:
        integral += error * dt_s
    return min(max(integral, -c.integral_limit), c.integral_limit)


def step(
    params: PositionParams, state: PositionState, inp: PositionInput, dt_s: float
) -> tuple[PositionOutput, PositionState]:
    """One position-control step (see the module docstring).

    In floats rather than 3-element arrays (numpy costs about 1 us per call on them);
    the operations and their order are those of the array form, and the three norms
    that were ``np.linalg.norm`` still use numpy's ``dot``, so the results are the same
    bits (tests/control/test_position_equivalence.py).

    Args:
        params: gains, vehicle figures and limits.
        state: integrators from the previous step (or :func:`reset`).
        inp: measured position/velocity and the reference sample.
        dt_s: time since the previous step [s].

    Returns:
        (output, new_state).
    """
    if dt_s < 0.0 or not math.isfinite(dt_s):
        raise ValueError(f"dt_s: must be a finite number >= 0, got {dt_s}")
    ref = inp.reference
    law = params.law_constants
    cx, cy, cz = law.x, law.y, law.z
    px, py, pz = _finite3(inp.pos_ned_m.tolist(), "pos_ned_m")
    vx, vy, vz = _finite3(inp.vel_ned_m_s.tolist(), "vel_ned_m_s")
    rx, ry, rz = ref.pos_ned_m.tolist()
    rvx, rvy, rvz = ref.vel_ned_m_s.tolist()
    rax, ray, raz = ref.acc_ned_m_s2.tolist()
    ix, iy, iz = state.integral_ned_m_x_s.tolist()
    m = params.mass_kg

    ex, ey = _clamp_xy(px - rx, py - ry, params.error_limit_xy_m)
    ez = min(max(pz - rz, -params.error_limit_z_m), params.error_limit_z_m)
    chi1_x, chi2_x, vdes_x, ux = _axis_law(cx, ix, ex, vx, rvx, rax, 0.0, m)
    chi1_y, chi2_y, vdes_y, uy = _axis_law(cy, iy, ey, vy, rvy, ray, 0.0, m)
    chi1_z, chi2_z, vdes_z, uz = _axis_law(cz, iz, ez, vz, rvz, raz, params.gravity_m_s2, m)

    up = min(max(-uz, params.thrust_min_n), params.thrust_max_n)
    fx, fy = _limit_xy(ux, uy, up, params.thrust_max_n, law.tan_max_tilt)
    fz = -up
    sat_x = bs.saturation_direction(ux, fx, 1e-9)
    sat_y = bs.saturation_direction(uy, fy, 1e-9)
    sat_z = bs.saturation_direction(uz, fz, 1e-9)
    new_integral = _vector3(
        _integrate(cx, ix, ex, dt_s, sat_x),
        _integrate(cy, iy, ey, dt_s, sat_y),
        _integrate(cz, iz, ez, dt_s, sat_z),
        "integral_ned_m_x_s",
    )
    f = np.array((fx, fy, fz))
    thrust_n = _norm(f)
    q = quat_of_elements(*_attitude_elements(fx, fy, fz, ref.yaw_rad))
    sp = AttitudeSetpoint.of_quaternion(q, thrust_norm_from_newtons(params, thrust_n), thrust_n)
    out = PositionOutput(
        setpoint=sp,
        error_ned_m=np.array((ex, ey, ez)),
        force_cmd_ned_n=np.array((ux, uy, uz)),
        force_ned_n=f,
        vel_des_ned_m_s=np.array((vdes_x, vdes_y, vdes_z)),
        chi1=np.array((chi1_x, chi1_y, chi1_z)),
        chi2=np.array((chi2_x, chi2_y, chi2_z)),
        saturation=(sat_x, sat_y, sat_z),
        tilt_rad=math.acos(min(1.0, up / thrust_n)),
    )
    return out, PositionState.of_validated(new_integral)
