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
from typing import Literal

import numpy as np

from companion.control import backstepping as bs
from companion.control.attitude import AttitudeSetpoint
from companion.control.references import ReferenceSample
from uavcore.airframe import GRAVITY_M_S2
from uavcore.rotation import FloatArray, as_vector, quat_from_matrix

ThrustMapping = Literal["max_thrust", "hover_thrust"]
"""How newtons map to ``thrust_norm`` (see the module docstring, item 5)."""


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


@dataclass(frozen=True)
class PositionState:
    """Controller memory: per-axis integral of the position error, NED [m s]."""

    integral_ned_m_x_s: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "integral_ned_m_x_s", as_vector(self.integral_ned_m_x_s, 3, "integral_ned_m_x_s")
        )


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


def clamp_error(error_ned_m: FloatArray, limit_xy_m: float, limit_z_m: float) -> FloatArray:
    """Position error [m] with its horizontal norm and its vertical part clamped."""
    e = np.array(error_ned_m, dtype=float)
    n = float(np.hypot(e[0], e[1]))
    if n > limit_xy_m:
        e[:2] *= limit_xy_m / n
    e[2] = min(max(e[2], -limit_z_m), limit_z_m)
    return e


def limit_thrust_vector(
    force_ned_n: FloatArray, thrust_min_n: float, thrust_max_n: float, max_tilt_rad: float
) -> FloatArray:
    """Clip a desired rotor force [N] to the thrust and tilt limits, vertical first.

    The upward part ``-F_z`` is clipped to ``[thrust_min_n, thrust_max_n]``; the
    horizontal part keeps its direction and is scaled to at most
    ``min(up * tan(max_tilt), sqrt(thrust_max^2 - up^2))``.
    """
    f = np.asarray(force_ned_n, dtype=float)
    up = min(max(-float(f[2]), thrust_min_n), thrust_max_n)
    h = f[:2].copy()
    h_norm = float(np.linalg.norm(h))
    h_max = min(up * math.tan(max_tilt_rad), math.sqrt(max(thrust_max_n**2 - up * up, 0.0)))
    if h_norm > h_max:
        h *= h_max / h_norm
    return np.array([h[0], h[1], -up])


def attitude_from_thrust(force_ned_n: FloatArray, yaw_rad: float) -> FloatArray:
    """Attitude ``q_frd_to_ned`` whose -z body axis is along ``force_ned_n`` and Z-Y-X yaw is
    ``yaw_rad``. The force must point upward (``F_z < 0``) and must not be horizontal."""
    fx, fy, fz = np.asarray(force_ned_n, dtype=float).tolist()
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
    r = np.array([[xx, yx, zx], [xy, yy, zy], [xz, yz, zz]])
    return quat_from_matrix(r)


def step(
    params: PositionParams, state: PositionState, inp: PositionInput, dt_s: float
) -> tuple[PositionOutput, PositionState]:
    """One position-control step (see the module docstring).

    Args:
        params: gains, vehicle figures and limits.
        state: integrators from the previous step (or :func:`reset`).
        inp: measured position/velocity and the reference sample.
        dt_s: time since the previous step [s].

    Returns:
        (output, new_state).
    """
    ref = inp.reference
    err = clamp_error(
        inp.pos_ned_m - ref.pos_ned_m, params.error_limit_xy_m, params.error_limit_z_m
    )
    coupling = np.array([0.0, 0.0, params.gravity_m_s2])
    terms = []
    for i, g in enumerate(params.gains):
        ax_in = bs.AxisInput(
            error=float(err[i]),
            rate=float(inp.vel_ned_m_s[i]),
            rate_ff=float(ref.vel_ned_m_s[i]),
            accel_ff=float(ref.acc_ned_m_s2[i]),
            coupling=float(coupling[i]),
            inertia=params.mass_kg,
        )
        terms.append(bs.law(g, bs.AxisState(float(state.integral_ned_m_x_s[i])), ax_in))
    f_cmd = np.array([t.u for t in terms])
    f = limit_thrust_vector(f_cmd, params.thrust_min_n, params.thrust_max_n, params.max_tilt_rad)
    sats = [bs.saturation_direction(float(f_cmd[i]), float(f[i]), 1e-9) for i in range(3)]
    new_integral = np.array(
        [
            bs.integrate(
                g,
                bs.AxisState(float(state.integral_ned_m_x_s[i])),
                float(err[i]),
                dt_s,
                sats[i],
                float(params.integral_limit_m_x_s[i]),
            ).integral
            for i, g in enumerate(params.gains)
        ]
    )
    thrust_n = float(np.linalg.norm(f))
    q = attitude_from_thrust(f, ref.yaw_rad)
    sp = AttitudeSetpoint(
        q_frd_to_ned=q,
        thrust_norm=thrust_norm_from_newtons(params, thrust_n),
        rates_ff_frd_rad_s=None,
        thrust_n=thrust_n,
    )
    out = PositionOutput(
        setpoint=sp,
        error_ned_m=err,
        force_cmd_ned_n=f_cmd,
        force_ned_n=f,
        vel_des_ned_m_s=np.array([t.rate_des for t in terms]),
        chi1=np.array([t.chi1 for t in terms]),
        chi2=np.array([t.chi2 for t in terms]),
        saturation=(sats[0], sats[1], sats[2]),
        tilt_rad=math.acos(min(1.0, -float(f[2]) / thrust_n)),
    )
    return out, PositionState(new_integral)
