"""In-process closed loop: physics + emulated attitude loop + companion position loop, no sockets.

The three stages run at their own rates, each an integer divisor of the
physics rate (defaults: physics 1 kHz, attitude 250 Hz, position 50 Hz):

    every position tick:  state -> reference(t) -> position law -> attitude set-point
    every attitude tick:  state + set-point -> attitude law -> mixer -> PWM (held)
    every physics step:   RK4 with PWM held

The controllers see the true state (no sensor model yet). The run stops early
with an exit status, RotorPy-style:

    ok        the whole duration was flown
    nan       the state became non-finite
    fly_away  the vehicle left the reference by more than ``fly_away_m``
    crash     it touched the ground faster than ``crash_speed_m_s``

Used by the tests, the gain tuner (``companion tune``) and Monte Carlo runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from companion.control import attitude as att
from companion.control import position as pos
from companion.control.gains import GainsFile, attitude_params, position_params
from companion.control.references import Reference
from sitl_sim.firmware.attitude_stage import AttitudeStage
from sitl_sim.physics import layout as L
from sitl_sim.physics.wind import Wind
from sitl_sim.physics.world import World
from uavcore.airframe import Airframe

ExitStatus = Literal["ok", "nan", "fly_away", "crash"]

AttitudeCommand = Callable[[float], att.AttitudeSetpoint | att.RateSetpoint]
"""An attitude-only run's command: simulated time [s] -> set-point (bypasses the position loop)."""


@dataclass(frozen=True)
class LoopRates:
    """Rates of the three stages [Hz]; attitude and position must divide the physics rate."""

    physics_hz: float = 1000.0
    attitude_hz: float = 250.0
    position_hz: float = 50.0

    def __post_init__(self) -> None:
        for name in ("attitude_hz", "position_hz"):
            r = getattr(self, name)
            ratio = self.physics_hz / r
            if r <= 0 or abs(ratio - round(ratio)) > 1e-9:
                raise ValueError(f"{name}: {r} Hz must divide physics_hz {self.physics_hz} Hz")
        ratio = self.attitude_hz / self.position_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"position_hz: {self.position_hz} Hz must divide attitude_hz {self.attitude_hz} Hz"
            )

    @property
    def physics_per_attitude(self) -> int:
        return round(self.physics_hz / self.attitude_hz)

    @property
    def attitude_per_position(self) -> int:
        return round(self.attitude_hz / self.position_hz)


@dataclass(frozen=True)
class ClosedLoopResult:
    """Time series at the attitude rate, and how the run ended.

    Arrays have one row per attitude tick (K rows).
    """

    status: ExitStatus
    message: str
    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    q_frd_to_ned: np.ndarray
    rates_frd_rad_s: np.ndarray
    ref_pos_ned_m: np.ndarray
    """reference position (NaN in attitude-only runs)"""
    ref_vel_ned_m_s: np.ndarray
    q_sp_frd_to_ned: np.ndarray
    """attitude set-point (NaN rows in rate mode)"""
    thrust_norm: np.ndarray
    moments_frd_n_m: np.ndarray
    pwm_us: np.ndarray
    mixer_saturated: np.ndarray
    """bool per tick"""
    rates: LoopRates = field(default_factory=LoopRates)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def simulate(
    airframe: Airframe,
    gains: GainsFile,
    duration_s: float,
    *,
    reference: Reference | None = None,
    attitude_command: AttitudeCommand | None = None,
    rates: LoopRates | None = None,
    wind: Wind | None = None,
    start_pos_ned_m: np.ndarray | None = None,
    start_yaw_rad: float = 0.0,
    start_q_frd_to_ned: np.ndarray | None = None,
    start_rates_frd_rad_s: np.ndarray | None = None,
    start_on_ground: bool = False,
    fly_away_m: float = 50.0,
    crash_speed_m_s: float = 2.0,
) -> ClosedLoopResult:
    """Fly one vehicle in closed loop for ``duration_s`` of simulated time.

    Args:
        airframe: the vehicle (physics and controller figures).
        gains: attitude and position gains (companion.control.gains).
        duration_s: simulated time to fly [s].
        reference: position reference for the position loop; or
        attitude_command: an attitude-only command (exactly one of the two).
        rates: stage rates (default 1000/250/50 Hz).
        wind: wind field (default calm).
        start_pos_ned_m: start position [m]; default the reference's position at t=0
            (attitude-only runs: 20 m up).
        start_yaw_rad: start heading [rad] (level start).
        start_q_frd_to_ned: start attitude (overrides start_yaw_rad; airborne starts).
        start_rates_frd_rad_s: start body rates [rad/s] (airborne starts).
        start_on_ground: start resting on the ground with rotors stopped; otherwise
            airborne at the start position with rotors at hover speed.
        fly_away_m: distance from the reference that ends the run as fly_away [m].
        crash_speed_m_s: touchdown speed that ends the run as crash [m/s].
    """
    if (reference is None) == (attitude_command is None):
        raise ValueError("give exactly one of reference and attitude_command")
    rates = rates or LoopRates()
    att_params = attitude_params(gains, airframe, strict=False)
    pos_params = position_params(gains, airframe, "max_thrust", strict=False)
    stage = AttitudeStage(airframe, att_params)

    if start_pos_ned_m is None:
        if reference is not None:
            start = np.array(reference.sample(0.0).pos_ned_m, dtype=float)
        else:
            start = np.array([0.0, 0.0, -20.0])
    else:
        start = np.array(start_pos_ned_m, dtype=float)
    if start_on_ground:
        start[2] = 0.0
    world = World(
        [airframe], start[None, :], [start_yaw_rad], wind=wind, dt_s=1.0 / rates.physics_hz
    )
    if not start_on_ground:
        world.set_vehicle(
            0,
            rotor_speed_rad_s=np.full(4, airframe.hover_rotor_speed_rad_s),
            q_frd_to_ned=start_q_frd_to_ned,
            rates_frd_rad_s=start_rates_frd_rad_s,
        )

    n_att = round(duration_s * rates.attitude_hz)
    dt_att = 1.0 / rates.attitude_hz
    dt_pos = 1.0 / rates.position_hz
    k_phys = rates.physics_per_attitude
    k_pos = rates.attitude_per_position
    nan3 = np.full(3, np.nan)

    rec = {
        name: np.full((n_att, width), np.nan)
        for name, width in (
            ("pos", 3), ("vel", 3), ("q", 4), ("w", 3), ("rp", 3), ("rv", 3),
            ("qsp", 4), ("thr", 1), ("mom", 3), ("pwm", 4), ("sat", 1),
        )
    }  # fmt: skip
    t = np.arange(n_att) * dt_att
    pstate = pos.reset()
    setpoint: att.AttitudeSetpoint | att.RateSetpoint | None = None
    ref_pos, ref_vel = nan3, nan3
    status: ExitStatus = "ok"
    message = f"flew {duration_s:.1f} s"
    k = 0
    for k in range(n_att):
        x = world.state[0]
        if not np.all(np.isfinite(x)):
            status, message = "nan", f"state became non-finite at t = {t[k]:.3f} s"
            break
        if k % k_pos == 0:
            if reference is not None:
                ref = reference.sample(t[k])
                ref_pos, ref_vel = ref.pos_ned_m, ref.vel_ned_m_s
                dist = float(np.linalg.norm(x[L.POS] - ref_pos))
                if dist > fly_away_m:
                    status = "fly_away"
                    message = f"{dist:.1f} m from the reference at t = {t[k]:.3f} s"
                    break
                out, pstate = pos.step(
                    pos_params, pstate, pos.PositionInput(x[L.POS], x[L.VEL], ref), dt_pos
                )
                setpoint = out.setpoint
            else:
                assert attitude_command is not None
                setpoint = attitude_command(float(t[k]))
        assert setpoint is not None
        so = stage.step(x[L.QUAT], x[L.RATES], setpoint, dt_att)
        world.set_pwm(so.mix.pwm_us[None, :])
        rec["pos"][k], rec["vel"][k] = x[L.POS], x[L.VEL]
        rec["q"][k], rec["w"][k] = x[L.QUAT], x[L.RATES]
        rec["rp"][k], rec["rv"][k] = ref_pos, ref_vel
        if isinstance(setpoint, att.AttitudeSetpoint):
            rec["qsp"][k] = setpoint.q_frd_to_ned
        rec["thr"][k] = setpoint.thrust_norm
        rec["mom"][k] = so.control.moments_frd_n_m
        rec["pwm"][k] = so.mix.pwm_us
        rec["sat"][k] = float(so.mix.saturated)
        world.step(k_phys)
        if world.impact_speed_m_s[0] > crash_speed_m_s:
            status = "crash"
            message = (
                f"touched the ground at {world.impact_speed_m_s[0]:.2f} m/s "
                f"(limit {crash_speed_m_s} m/s) at t = {t[k]:.3f} s"
            )
            k += 1
            break
    else:
        k = n_att
    n = k  # rows recorded (a nan/fly_away break happens before row k is written)
    return ClosedLoopResult(
        status=status,
        message=message,
        t_s=t[:n],
        pos_ned_m=rec["pos"][:n],
        vel_ned_m_s=rec["vel"][:n],
        q_frd_to_ned=rec["q"][:n],
        rates_frd_rad_s=rec["w"][:n],
        ref_pos_ned_m=rec["rp"][:n],
        ref_vel_ned_m_s=rec["rv"][:n],
        q_sp_frd_to_ned=rec["qsp"][:n],
        thrust_norm=rec["thr"][:n, 0],
        moments_frd_n_m=rec["mom"][:n],
        pwm_us=rec["pwm"][:n],
        mixer_saturated=rec["sat"][:n, 0] > 0.5,
        rates=rates,
    )
