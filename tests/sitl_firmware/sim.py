"""In-process closed loop for firmware tests: World (1 kHz) + firmware + AttitudeStage (250 Hz).

No sockets, no clocks: the loop advances simulated time only. A test drives it with
commands and SET_ATTITUDE_TARGET streams and records what the firmware reports.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.control.gains import load_gains
from sitl_sim.firmware.api import (
    AttitudeTargetIn,
    Cmd,
    CommandIn,
    CommandOut,
    LandedState,
    MavResult,
    StatusText,
    VehicleSnapshot,
)
from sitl_sim.firmware.attitude_stage import AttitudeStage
from sitl_sim.firmware.commander import VehicleFirmware
from sitl_sim.firmware.params import ParamStore
from sitl_sim.physics import layout as L
from sitl_sim.physics.world import World
from uavcore.airframe import load_airframe
from uavcore.rotation import quat_from_euler_zyx

ROOT = Path(__file__).resolve().parents[2]
NAN = math.nan
PHYSICS_HZ = 1000
FW_HZ = 250


def make_firmware(persona: str, **kw: object) -> VehicleFirmware:
    """A firmware for the x500 with its gains; ``defaults`` go to the ParamStore."""
    airframe = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    defaults = kw.pop("defaults", None)
    persist = kw.pop("persist_path", None)
    params = ParamStore(persona, gains, defaults=defaults, persist_path=persist)  # type: ignore[arg-type]
    return VehicleFirmware(persona, airframe, gains, params, **kw)  # type: ignore[arg-type]


def command(cmd: int, *params: float) -> CommandIn:
    """A COMMAND_LONG from a GCS; missing params are NaN (as MAVSDK sends to PX4)."""
    p = list(params) + [NAN] * (7 - len(params))
    return CommandIn(int(cmd), tuple(p), 245, 190)  # type: ignore[arg-type]


def attitude_target(
    roll_deg: float = 0.0,
    pitch_deg: float = 0.0,
    yaw_deg: float = 0.0,
    thrust: float = 0.5,
    type_mask: int = 7,
    rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
    q: tuple[float, float, float, float] | None = None,
) -> AttitudeTargetIn:
    """A SET_ATTITUDE_TARGET as MAVSDK's set_attitude builds it (mask 7 by default)."""
    if q is None:
        qq = quat_from_euler_zyx(
            math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg)
        )
        q = (float(qq[0]), float(qq[1]), float(qq[2]), float(qq[3]))
    return AttitudeTargetIn(0, type_mask, q, rates, thrust)


@dataclass
class Sim:
    """One vehicle closed in the loop with its firmware."""

    fw: VehicleFirmware
    world: World = field(init=False)
    stage: AttitudeStage = field(init=False)
    now_s: float = 0.0
    events: list[tuple[float, StatusText]] = field(default_factory=list)
    landed_states: list[tuple[float, LandedState]] = field(default_factory=list)
    stream: AttitudeTargetIn | None = None
    """sent every ``stream_period_s`` while not None"""
    stream_period_s: float = 0.05
    _next_stream_s: float = 0.0
    _stage_version: int = -1

    def __post_init__(self) -> None:
        self.world = World([self.fw.airframe], dt_s=1.0 / PHYSICS_HZ)
        self.stage = AttitudeStage(self.fw.airframe, self.fw.attitude_params())
        self._stage_version = self.fw.params_version

    def snapshot(self) -> VehicleSnapshot:
        v = self.world.vehicle(0)
        return VehicleSnapshot(
            v.pos_ned_m, v.vel_ned_m_s, v.q_frd_to_ned, v.rates_frd_rad_s, v.on_ground
        )

    @property
    def alt_m(self) -> float:
        return -float(self.world.state[0, 2])

    @property
    def vz_up_m_s(self) -> float:
        return -float(self.world.state[0, 5])

    def cmd(self, cmd: int, *params: float) -> CommandOut:
        out = self.fw.handle_command(command(cmd, *params), self.now_s)
        assert out is not None
        return out

    def arm(self, force: bool = False) -> CommandOut:
        return self.cmd(Cmd.COMPONENT_ARM_DISARM, 1.0, 21196.0 if force else NAN)

    def disarm(self, force: bool = False) -> CommandOut:
        return self.cmd(Cmd.COMPONENT_ARM_DISARM, 0.0, 21196.0 if force else NAN)

    def set_mode_px4(self, main: int, sub: int = 0) -> CommandOut:
        return self.cmd(Cmd.DO_SET_MODE, 1.0, float(main), float(sub))

    def set_mode_ap(self, mode: int) -> CommandOut:
        return self.cmd(Cmd.DO_SET_MODE, 1.0, float(mode), 0.0)

    def send(self, msg: AttitudeTargetIn) -> bool:
        return self.fw.handle_attitude_target(msg, self.now_s).accepted

    def run(self, duration_s: float, until: Callable[[Sim], bool] | None = None) -> bool:
        """Fly ``duration_s`` of simulated time (or until ``until(sim)``); True if stopped."""
        n = round(duration_s * FW_HZ)
        dt = 1.0 / FW_HZ
        k_phys = PHYSICS_HZ // FW_HZ
        for _ in range(n):
            if self.stream is not None and self.now_s >= self._next_stream_s - 1e-9:
                self.fw.handle_attitude_target(self.stream, self.now_s)
                self._next_stream_s = self.now_s + self.stream_period_s
            x = self.world.state[0]
            self.fw.set_rotor_speeds(x[L.ROTOR])
            out = self.fw.step(self.now_s, self.snapshot(), dt)
            for e in out.events:
                self.events.append((self.now_s, e))
            ls = self.fw.landed_state()
            if not self.landed_states or self.landed_states[-1][1] != ls:
                self.landed_states.append((self.now_s, ls))
            if self.fw.params_version != self._stage_version:
                self.stage.params = self.fw.attitude_params()
                self._stage_version = self.fw.params_version
            if out.setpoint is None:
                self.stage.reset()
                self.world.set_pwm(np.full((1, 4), float(self.fw.airframe.motor.pwm_min_us)))
            else:
                so = self.stage.step(x[L.QUAT], x[L.RATES], out.setpoint, dt)
                self.world.set_pwm(so.mix.pwm_us[None, :])
            self.world.step(k_phys)
            self.now_s = round(self.now_s + dt, 9)
            if until is not None and until(self):
                return True
        return False

    def texts(self) -> list[str]:
        return [e.text for _, e in self.events]

    def landed_sequence(self) -> list[LandedState]:
        return [s for _, s in self.landed_states]


ACCEPTED = MavResult.ACCEPTED
