"""Gains files (``configs/gains/*.toml``): schema, loader, and params for the controllers.

A gains file holds, per axis (roll, pitch, yaw, x, y, z), the paper's k1, k2, c1, c2,
and the limits of the two loops. It is loaded with :mod:`uavcore.schema`, so a bad file
gives a :class:`uavcore.schema.ConfigError` naming file, key and value. Combined with an
:class:`uavcore.airframe.Airframe` (inertia, mass, thrust and moment authority) it yields
:class:`companion.control.attitude.AttitudeParams` and
:class:`companion.control.position.PositionParams`.

Integrator limits are given as the largest acceleration the integral term may
contribute, ``|KI * int(e)|`` [rad/s^2 or m/s^2], which does not change when the gains
are re-tuned; the controllers receive ``|int(e)| <= limit / KI``.

Moment limits are fractions of the airframe's largest moments
(:func:`max_moments_n_m`), or absolute values in N m when given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.control import backstepping as bs
from companion.control.attitude import AttitudeParams
from companion.control.position import PositionParams, ThrustMapping
from uavcore.airframe import GRAVITY_M_S2, Airframe
from uavcore.rotation import FloatArray
from uavcore.schema import load_file, spec


@dataclass(frozen=True)
class AxisGainsSpec:
    """One axis table: ``[attitude.roll]`` ... ``[position.z]``."""

    k1: float = field(metadata=spec(doc="k1: error weight of chi1", unit="1/s", gt=0.0))
    k2: float = field(
        metadata=spec(doc="k2: integral weight of chi1 (0 = PD)", unit="1/s^2", ge=0.0)
    )
    c1: float = field(metadata=spec(doc="c1: first-step damping", unit="1/s", gt=0.0))
    c2: float = field(metadata=spec(doc="c2: second-step damping", unit="1/s", gt=0.0))

    def to_gains(self, axis: str) -> bs.AxisGains:
        """The validated law parameters of axis ``axis``."""
        return bs.AxisGains(k1=self.k1, k2=self.k2, c1=self.c1, c2=self.c2, axis=axis)


@dataclass(frozen=True)
class GainsInfo:
    """``[info]``: identification of the gain set."""

    name: str = field(metadata=spec(doc="short name of the gain set"))
    airframe: str = field(metadata=spec(doc="airframe name (airframe.name) the gains are for"))
    description: str = field(default="", metadata=spec(doc="how the gains were obtained"))


@dataclass(frozen=True)
class AttitudeGainsSpec:
    """``[attitude]``: the attitude loop (body axes)."""

    roll: AxisGainsSpec
    pitch: AxisGainsSpec
    yaw: AxisGainsSpec
    integral_accel_limit_rad_s2: float = field(
        metadata=spec(
            doc="largest |KI * int(e)| per axis (integrator clamp)", unit="rad/s^2", ge=0.0
        )
    )
    roll_pitch_moment_frac: float = field(
        default=0.5,
        metadata=spec(
            doc="roll/pitch moment limit, fraction of the airframe maximum", gt=0.0, le=1.0
        ),
    )
    yaw_moment_frac: float = field(
        default=0.3,
        metadata=spec(doc="yaw moment limit, fraction of the airframe maximum", gt=0.0, le=1.0),
    )
    roll_pitch_moment_n_m: float | None = field(
        default=None,
        metadata=spec(
            doc="absolute roll/pitch moment limit (overrides the fraction)", unit="N m", gt=0.0
        ),
    )
    yaw_moment_n_m: float | None = field(
        default=None,
        metadata=spec(doc="absolute yaw moment limit (overrides the fraction)", unit="N m", gt=0.0),
    )


@dataclass(frozen=True)
class PositionGainsSpec:
    """``[position]``: the position loop (NED axes)."""

    x: AxisGainsSpec
    y: AxisGainsSpec
    z: AxisGainsSpec
    max_tilt_deg: float = field(
        metadata=spec(doc="largest tilt of the thrust axis", unit="deg", gt=0.0, lt=90.0)
    )
    integral_accel_limit_xy_m_s2: float = field(
        metadata=spec(doc="largest |KI * int(e)| on x and y", unit="m/s^2", ge=0.0)
    )
    integral_accel_limit_z_m_s2: float = field(
        metadata=spec(doc="largest |KI * int(e)| on z", unit="m/s^2", ge=0.0)
    )
    max_error_xy_m: float = field(
        metadata=spec(doc="clamp of the horizontal position error fed to the law", unit="m", gt=0.0)
    )
    max_error_z_m: float = field(
        metadata=spec(doc="clamp of the vertical position error fed to the law", unit="m", gt=0.0)
    )
    min_thrust_frac: float = field(
        metadata=spec(doc="smallest collective thrust, fraction of max thrust", gt=0.0, lt=1.0)
    )
    max_thrust_frac: float = field(
        metadata=spec(doc="largest collective thrust, fraction of max thrust", gt=0.0, le=1.0)
    )

    def __post_init__(self) -> None:
        if self.max_thrust_frac <= self.min_thrust_frac:
            raise ValueError(
                f"max_thrust_frac: must exceed min_thrust_frac ({self.min_thrust_frac})"
            )


@dataclass(frozen=True)
class GainsFile:
    """A complete gains file."""

    info: GainsInfo
    attitude: AttitudeGainsSpec
    position: PositionGainsSpec


def load_gains(path: str | Path) -> GainsFile:
    """Load and validate a gains TOML file; raises :class:`uavcore.schema.ConfigError`."""
    return load_file(GainsFile, path)


def max_moments_n_m(airframe: Airframe) -> FloatArray:
    """Largest body moments (roll, pitch, yaw) [N m] the rotors can make at full speed.

    Roll/pitch: one side at full thrust, the other at zero: ``l T_max`` for the "+"
    frame, ``2 (l/sqrt 2) T_max`` for quad-X. Yaw: the CCW pair at full speed, the CW
    pair stopped: ``2 (d/b) T_max``. (The mixer also has to keep the collective thrust,
    so the limits are set to a fraction of these.)
    """
    t = airframe.max_rotor_thrust_n
    arm = airframe.body.arm_length_m
    rp = arm * t if airframe.airframe.frame == "plus" else math.sqrt(2.0) * arm * t
    yaw = 2.0 * airframe.rotor.drag_torque_coeff_n_m_s2 / airframe.rotor.thrust_coeff_n_s2 * t
    return np.array([rp, rp, yaw])


def _integral_limit(gains: bs.AxisGains, accel_limit: float) -> float:
    ki = gains.ki
    return math.inf if ki == 0.0 else accel_limit / ki


def _check_airframe(gains: GainsFile, airframe: Airframe, strict: bool) -> None:
    if strict and gains.info.airframe != airframe.name:
        raise ValueError(
            f"info.airframe: gains '{gains.info.name}' are for airframe "
            f"'{gains.info.airframe}', not '{airframe.name}'"
        )


def attitude_params(gains: GainsFile, airframe: Airframe, strict: bool = True) -> AttitudeParams:
    """Attitude-controller parameters for ``airframe`` (inertia, moment limits).

    ``strict`` requires ``gains.info.airframe == airframe.name`` (ValueError otherwise).
    """
    _check_airframe(gains, airframe, strict)
    a = gains.attitude
    axes = (a.roll.to_gains("roll"), a.pitch.to_gains("pitch"), a.yaw.to_gains("yaw"))
    mmax = max_moments_n_m(airframe)
    rp = a.roll_pitch_moment_n_m or a.roll_pitch_moment_frac * float(mmax[0])
    yaw = a.yaw_moment_n_m or a.yaw_moment_frac * float(mmax[2])
    return AttitudeParams(
        roll=axes[0],
        pitch=axes[1],
        yaw=axes[2],
        inertia_diag_kg_m2=airframe.inertia_diag_kg_m2,
        moment_limit_frd_n_m=np.array([rp, rp, yaw]),
        integral_limit_rad_x_s=np.array(
            [_integral_limit(g, a.integral_accel_limit_rad_s2) for g in axes]
        ),
    )


def position_params(
    gains: GainsFile,
    airframe: Airframe,
    thrust_mapping: ThrustMapping = "max_thrust",
    hover_thrust_norm: float | None = None,
    strict: bool = True,
) -> PositionParams:
    """Position-controller parameters for ``airframe``.

    Args:
        gains: the loaded gains file.
        airframe: mass and thrust figures.
        thrust_mapping: "max_thrust" (bundled SITL) or "hover_thrust" (real autopilot).
        hover_thrust_norm: hover throttle for "hover_thrust" (e.g. PX4's MPC_THR_HOVER);
            default: the airframe's ``hover_thrust_norm``.
        strict: require ``gains.info.airframe == airframe.name``.

    Raises ValueError when the thrust limit cannot hold the weight.
    """
    _check_airframe(gains, airframe, strict)
    p = gains.position
    axes = (p.x.to_gains("x"), p.y.to_gains("y"), p.z.to_gains("z"))
    t_max = airframe.max_thrust_n
    weight = airframe.body.mass_kg * GRAVITY_M_S2
    if p.max_thrust_frac * t_max <= weight:
        raise ValueError(
            f"position.max_thrust_frac: {p.max_thrust_frac} of {t_max:.2f} N does not "
            f"exceed the weight {weight:.2f} N of '{airframe.name}'"
        )
    if p.min_thrust_frac * t_max >= weight:
        raise ValueError(
            f"position.min_thrust_frac: {p.min_thrust_frac} of {t_max:.2f} N is not below "
            f"the weight {weight:.2f} N of '{airframe.name}'"
        )
    lim = [
        _integral_limit(axes[0], p.integral_accel_limit_xy_m_s2),
        _integral_limit(axes[1], p.integral_accel_limit_xy_m_s2),
        _integral_limit(axes[2], p.integral_accel_limit_z_m_s2),
    ]
    return PositionParams(
        x=axes[0],
        y=axes[1],
        z=axes[2],
        mass_kg=airframe.body.mass_kg,
        max_tilt_rad=math.radians(p.max_tilt_deg),
        thrust_min_n=p.min_thrust_frac * t_max,
        thrust_max_n=p.max_thrust_frac * t_max,
        vehicle_max_thrust_n=t_max,
        hover_thrust_norm=(
            airframe.hover_thrust_norm if hover_thrust_norm is None else hover_thrust_norm
        ),
        thrust_mapping=thrust_mapping,
        integral_limit_m_x_s=np.array(lim),
        error_limit_xy_m=p.max_error_xy_m,
        error_limit_z_m=p.max_error_z_m,
    )
