"""Airframes as data: one TOML file per airframe, loaded into frozen dataclasses.

Frames and rotor numbering
--------------------------
Body frame FRD (x forward, y right, z down); world frame NED. A rotor's
``spin`` is +1 when it turns counter-clockwise seen from above (CCW) and -1
when clockwise. A CCW rotor's drag torque on the body is clockwise seen from
above, which is a *positive* yaw moment about +z (FRD), so the yaw moment is
``sum(spin_i * d * Omega_i**2)`` and the signed residual rotor speed of the
gyroscopic term is ``Omega_r = sum(spin_i * Omega_i)``.

Rotor index i (0-based in code, "motor i+1" in docs) is always the
autopilot's output channel: SERVO_OUTPUT_RAW servo{i+1}. Two layouts:

``quad_x`` (PX4 and ArduPilot quad-X, identical in both; mavlink-checklist 7.3)
    M1 front-right CCW, M2 rear-left CCW, M3 front-left CW, M4 rear-right CW.

``plus`` (the paper's eqs 1-4 numbering)
    M1 front CCW, M2 rear CCW, M3 left CW, M4 right CW. Then
    U2 (roll)  = d (t3 - t4)   (left minus right: right side down),
    U3 (pitch) = d (t1 - t2)   (front minus rear: nose up),
    U4 (yaw)   = q1 + q2 - q3 - q4 (CCW pair minus CW pair),
    which is eqs 2-4 exactly. The paper's eq 7 numbers the same rotors
    differently (front, right, rear, left = T1, T2, T3, T4, so its l(T1 - T3)
    is our l(t1 - t2) and its l(-T2 + T4) is our l(t3 - t4)).
    The paper's "anterior and posterior rotors spin counter-clockwise" fixes
    the spins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from uavcore.schema import load_file, spec

GRAVITY_M_S2 = 9.80665
"""Standard gravity [m/s^2]; +z in NED points down, so gravity is +GRAVITY_M_S2 in z."""

FrameKind = Literal["plus", "quad_x"]


@dataclass(frozen=True)
class AirframeInfo:
    """Identification of the airframe."""

    name: str = field(metadata=spec(doc="short name used in logs and reports"))
    frame: FrameKind = field(
        metadata=spec(doc="rotor layout: 'plus' (paper) or 'quad_x' (PX4/ArduPilot)")
    )
    description: str = field(default="", metadata=spec(doc="free text: origin of the figures"))


@dataclass(frozen=True)
class Body:
    """Rigid body: mass, geometry, inertia and translational drag (paper eq 7)."""

    mass_kg: float = field(metadata=spec(doc="take-off mass", unit="kg", gt=0.0, le=1000.0))
    arm_length_m: float = field(
        metadata=spec(doc="centre of mass to rotor axis", unit="m", gt=0.0, le=10.0)
    )
    inertia_xx_kg_m2: float = field(metadata=spec(doc="roll inertia", unit="kg m^2", gt=0.0))
    inertia_yy_kg_m2: float = field(metadata=spec(doc="pitch inertia", unit="kg m^2", gt=0.0))
    inertia_zz_kg_m2: float = field(metadata=spec(doc="yaw inertia", unit="kg m^2", gt=0.0))
    rotor_height_m: float = field(
        default=0.0,
        metadata=spec(doc="h: rotor plane above the centre of mass", unit="m", ge=-1.0, le=1.0),
    )
    drag_area_m2: float = field(
        default=0.0,
        metadata=spec(doc="A_c: reference area of translational drag", unit="m^2", ge=0.0),
    )
    drag_coeff_x: float = field(
        default=0.0, metadata=spec(doc="C_x: drag coefficient, north", ge=0.0)
    )
    drag_coeff_y: float = field(
        default=0.0, metadata=spec(doc="C_y: drag coefficient, east", ge=0.0)
    )
    drag_coeff_z: float = field(
        default=0.0, metadata=spec(doc="C_z: drag coefficient, down", ge=0.0)
    )
    air_density_kg_m3: float = field(
        default=1.225, metadata=spec(doc="rho: air density", unit="kg/m^3", gt=0.0, le=2.0)
    )

    def __post_init__(self) -> None:
        ixx, iyy, izz = self.inertia_xx_kg_m2, self.inertia_yy_kg_m2, self.inertia_zz_kg_m2
        # Principal moments of any rigid body obey the triangle inequality.
        for name, a, b, c in (
            ("inertia_zz_kg_m2", izz, ixx, iyy),
            ("inertia_xx_kg_m2", ixx, iyy, izz),
            ("inertia_yy_kg_m2", iyy, ixx, izz),
        ):
            if a > (b + c) * (1.0 + 1e-9):
                raise ValueError(
                    f"{name}: non-physical inertia: each principal moment must not exceed "
                    "the sum of the other two"
                )


@dataclass(frozen=True)
class Rotor:
    """One rotor (all four alike): T = b Omega^2, Q = d Omega^2, plus small terms."""

    thrust_coeff_n_s2: float = field(
        metadata=spec(doc="b: thrust per rotor speed squared", unit="N s^2/rad^2", gt=0.0)
    )
    drag_torque_coeff_n_m_s2: float = field(
        metadata=spec(doc="d: drag torque per rotor speed squared", unit="N m s^2/rad^2", gt=0.0)
    )
    inertia_kg_m2: float = field(
        default=0.0, metadata=spec(doc="J_r: rotor + motor-bell inertia", unit="kg m^2", ge=0.0)
    )
    hub_force_coeff_n_s2_rad_m: float = field(
        default=0.0,
        metadata=spec(
            doc="H = c_h * Omega * v_inplane: hub (in-plane drag) force coefficient",
            unit="N s^2/(rad m)",
            ge=0.0,
        ),
    )
    rolling_moment_coeff_n_s2_rad: float = field(
        default=0.0,
        metadata=spec(
            doc="R_m = c_rm * Omega * v_inplane: rolling moment coefficient",
            unit="N s^2/rad",
            ge=0.0,
        ),
    )


@dataclass(frozen=True)
class Motor:
    """Motor and ESC: PWM to commanded speed (affine), first-order lag, saturation."""

    time_constant_s: float = field(
        metadata=spec(doc="first-order lag of rotor speed", unit="s", gt=0.0, le=1.0)
    )
    speed_at_pwm_max_rad_s: float = field(
        metadata=spec(doc="rotor speed at PWM max (the saturation limit)", unit="rad/s", gt=0.0)
    )
    speed_at_pwm_min_rad_s: float = field(
        default=0.0, metadata=spec(doc="rotor speed at PWM min", unit="rad/s", ge=0.0)
    )
    pwm_min_us: int = field(
        default=1000, metadata=spec(doc="ESC PWM at zero throttle", unit="us", ge=500, le=2500)
    )
    pwm_max_us: int = field(
        default=2000, metadata=spec(doc="ESC PWM at full throttle", unit="us", ge=500, le=2500)
    )

    def __post_init__(self) -> None:
        if self.pwm_max_us <= self.pwm_min_us:
            raise ValueError(f"pwm_max_us: must be greater than pwm_min_us ({self.pwm_min_us})")
        if self.speed_at_pwm_max_rad_s <= self.speed_at_pwm_min_rad_s:
            raise ValueError(
                "speed_at_pwm_max_rad_s: must be greater than speed_at_pwm_min_rad_s "
                f"({self.speed_at_pwm_min_rad_s})"
            )


@dataclass(frozen=True)
class Airframe:
    """A complete airframe file (``configs/vehicles/*.toml``)."""

    airframe: AirframeInfo
    body: Body
    rotor: Rotor
    motor: Motor

    def __post_init__(self) -> None:
        weight_n = self.body.mass_kg * GRAVITY_M_S2
        if self.max_thrust_n <= weight_n:
            raise ValueError(
                "motor.speed_at_pwm_max_rad_s: non-physical: the maximum thrust "
                f"4 b Omega_max^2 = {self.max_thrust_n:.3f} N does not exceed the weight "
                f"m g = {weight_n:.3f} N, so the vehicle cannot hover (raise the speed limit "
                "or rotor.thrust_coeff_n_s2, or lower body.mass_kg)"
            )
        if self.motor.speed_at_pwm_min_rad_s > self.hover_rotor_speed_rad_s:
            raise ValueError(
                "motor.speed_at_pwm_min_rad_s: non-physical: above the hover rotor speed "
                f"{self.hover_rotor_speed_rad_s:.1f} rad/s, so the vehicle can never descend"
            )

    # Derived figures -------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.airframe.name

    @property
    def inertia_diag_kg_m2(self) -> np.ndarray:
        """(Ixx, Iyy, Izz) [kg m^2]."""
        b = self.body
        return np.array([b.inertia_xx_kg_m2, b.inertia_yy_kg_m2, b.inertia_zz_kg_m2])

    @property
    def max_rotor_thrust_n(self) -> float:
        """Thrust of one rotor at full speed [N]."""
        return self.rotor.thrust_coeff_n_s2 * self.motor.speed_at_pwm_max_rad_s**2

    @property
    def min_rotor_thrust_n(self) -> float:
        """Thrust of one rotor at PWM min [N]."""
        return self.rotor.thrust_coeff_n_s2 * self.motor.speed_at_pwm_min_rad_s**2

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust with all rotors at full speed [N]."""
        return 4.0 * self.max_rotor_thrust_n

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed at which four rotors carry the weight [rad/s]."""
        return math.sqrt(self.body.mass_kg * GRAVITY_M_S2 / (4.0 * self.rotor.thrust_coeff_n_s2))

    @property
    def hover_thrust_norm(self) -> float:
        """Hover collective thrust as a fraction of max_thrust_n [0..1]."""
        return self.body.mass_kg * GRAVITY_M_S2 / self.max_thrust_n

    @property
    def hover_pwm_us(self) -> float:
        """PWM at which the ESC map gives the hover rotor speed [us]."""
        return float(speed_to_pwm_us(self.motor, np.array(self.hover_rotor_speed_rad_s)))

    def rotor_layout(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotor positions and spins in output-channel order.

        Returns:
            pos_frd_m: (4, 3) rotor hub positions relative to the centre of mass,
                FRD [m]; z = -rotor_height_m (rotor plane above the CoM).
            spin: (4,) +1 for CCW seen from above, -1 for CW.
        """
        return rotor_layout(self.airframe.frame, self.body.arm_length_m, self.body.rotor_height_m)


def rotor_layout(
    frame: FrameKind, arm_length_m: float, rotor_height_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Rotor hub positions (4, 3) FRD [m] and spins (4,) for a frame kind (see module doc)."""
    arm = arm_length_m
    if frame == "quad_x":
        a = arm / math.sqrt(2.0)
        xy = [(a, a), (-a, -a), (a, -a), (-a, a)]
        spin = [1.0, 1.0, -1.0, -1.0]
    elif frame == "plus":
        xy = [(arm, 0.0), (-arm, 0.0), (0.0, -arm), (0.0, arm)]
        spin = [1.0, 1.0, -1.0, -1.0]
    else:  # pragma: no cover - excluded by the schema's Literal
        raise ValueError(f"unknown frame {frame!r}")
    pos = np.array([[x, y, -rotor_height_m] for x, y in xy])
    return pos, np.array(spin)


def pwm_to_speed_rad_s(motor: Motor, pwm_us: np.ndarray) -> np.ndarray:
    """ESC map: PWM [us] to commanded rotor speed [rad/s], affine and saturated."""
    span = motor.pwm_max_us - motor.pwm_min_us
    frac = np.clip((np.asarray(pwm_us, dtype=float) - motor.pwm_min_us) / span, 0.0, 1.0)
    lo, hi = motor.speed_at_pwm_min_rad_s, motor.speed_at_pwm_max_rad_s
    return lo + frac * (hi - lo)


def speed_to_pwm_us(motor: Motor, speed_rad_s: np.ndarray) -> np.ndarray:
    """Inverse ESC map: rotor speed [rad/s] to PWM [us], saturated to [pwm_min, pwm_max]."""
    lo, hi = motor.speed_at_pwm_min_rad_s, motor.speed_at_pwm_max_rad_s
    frac = np.clip((np.asarray(speed_rad_s, dtype=float) - lo) / (hi - lo), 0.0, 1.0)
    return motor.pwm_min_us + frac * (motor.pwm_max_us - motor.pwm_min_us)


def load_airframe(path: str | Path) -> Airframe:
    """Load and validate an airframe TOML file; raises uavcore.schema.ConfigError."""
    return load_file(Airframe, path)
