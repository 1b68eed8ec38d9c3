"""The frame's per-fleet pieces against what they replaced: ``Sitl._snapshots`` (one copy)
against ``Sitl._snapshot`` per vehicle (the same values, and private: not views of the
world), ``VehicleSnapshot.of`` against the constructor, ``Sitl._telemetry`` against its
frozen old copy."""

from __future__ import annotations

import dataclasses
import math
import random
from pathlib import Path

import numpy as np
import pytest

from companion.control.gains import load_gains
from sitl_sim.clock import ClockConfig
from sitl_sim.firmware.api import VehicleSnapshot
from sitl_sim.mavlink.endpoint import PortPlan
from sitl_sim.mavlink.telemetry import TelemetrySnapshot
from sitl_sim.physics import layout as L
from sitl_sim.server import Sitl, SitlConfig
from tests.sitl.conftest import free_port_offset
from uavcore.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[2]
_HOSTILE = (math.nan, math.inf, -math.inf, -0.0, 0.0, 1e200, -1e-200, 5e-324)


def _value(rng: random.Random, scale: float) -> float:
    if rng.random() < 0.1:
        return rng.choice(_HOSTILE)
    return rng.uniform(-scale, scale)


def _sitl(n: int) -> Sitl:
    offset = free_port_offset(n)
    af = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    ports = PortPlan(14580 + offset, 14540 + offset, 18570 + offset, 14550 + offset,
                     gcs_link=False)  # fmt: skip
    start = np.array([[3.0 * i, -2.0 * i, 0.0] for i in range(n)])
    cfg = SitlConfig(
        airframes=(af,) * n,
        gains=(gains,) * n,
        start_ned_m=start,
        start_yaw_rad=np.zeros(n),
        clock=ClockConfig("lockstep"),
        ports=ports,
    )
    return Sitl(cfg)


def _fields(s: object) -> list[object]:
    return [v.tobytes() if isinstance(v, np.ndarray) else repr(v) for v in vars(s).values()]


def test_snapshots_match_snapshot_of_each_vehicle() -> None:
    rng = random.Random(9)
    sitl = _sitl(3)
    try:
        for _ in range(200):
            state = sitl.world.state
            for i in range(3):
                state[i] = [_value(rng, 20.0) for _ in range(L.STATE_SIZE)]
                if rng.random() < 0.3:
                    state[i, 2] = rng.choice((0.0, -1e-6, -2e-6, 1e-7, -0.5))
            snaps = sitl._snapshots()
            for i, s in enumerate(snaps):
                ref = sitl._snapshot(i)
                assert _fields(s) == _fields(ref)
                assert type(s.on_ground) is bool
            before = [_fields(s) for s in snaps]
            state[:] = 1234.5  # the world moves on: the snapshots do not
            assert [_fields(s) for s in snaps] == before
    finally:
        sitl.close()


def _reference_telemetry(sitl: Sitl, i: int) -> TelemetrySnapshot:
    """``Sitl._telemetry`` as it was (scalar PWM bounds, np.minimum/np.maximum)."""
    x = sitl.world.state[i].copy()
    motor = sitl.cfg.airframes[i].motor
    pwm = sitl.world.pwm_us[i].copy()
    norm = (pwm - motor.pwm_min_us) / (motor.pwm_max_us - motor.pwm_min_us)
    return TelemetrySnapshot(
        time_s=sitl.now_s,
        pos_ned_m=x[L.POS] - sitl.home_offset_ned_m[i],
        vel_ned_m_s=x[L.VEL],
        q_frd_to_ned=x[L.QUAT],
        rates_frd_rad_s=x[L.RATES],
        servo_pwm_us=pwm,
        actuator_norm=np.minimum(np.maximum(norm, 0.0), 1.0),
    )


def test_telemetry_matches_the_reference() -> None:
    rng = random.Random(12)
    sitl = _sitl(2)
    pwm_values = (math.nan, math.inf, -math.inf, -0.0, 999.0, 1000.0, 2000.0, 2000.5)
    try:
        for _ in range(300):
            for i in range(2):
                sitl.world.state[i] = [_value(rng, 20.0) for _ in range(L.STATE_SIZE)]
                sitl.world.pwm_us[i] = [
                    rng.choice(pwm_values) if rng.random() < 0.3 else rng.uniform(900, 2100)
                    for _ in range(4)
                ]
                got, ref = sitl._telemetry(i), _reference_telemetry(sitl, i)
                assert type(got) is type(ref)
                assert _fields(got) == _fields(ref)
    finally:
        sitl.close()


def test_snapshot_of_is_the_constructors_object() -> None:
    arrays = [np.arange(3.0), np.arange(3.0) + 1, np.array([1.0, 0, 0, 0]), np.zeros(3)]
    for on_ground in (True, False):
        a = VehicleSnapshot(*arrays, on_ground)
        b = VehicleSnapshot.of(*arrays, on_ground)
        assert type(a) is type(b)
        assert list(vars(a).items()) == list(vars(b).items())
        assert repr(a) == repr(b)
        with pytest.raises(dataclasses.FrozenInstanceError):
            b.on_ground = not on_ground  # type: ignore[misc]
        assert dataclasses.replace(b, on_ground=not on_ground).on_ground is not on_ground
