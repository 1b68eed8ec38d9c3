"""``fly_frames`` (a run of attitude frames in one numba call) against the per-frame calls
it replaces: ``FleetAttitude.step``, ``World.set_pwm``, ``World.step_rows``, bit for bit.

Random fleets of two airframes, random states and set-points (motors off, attitude with
and without rate feed-forward, body rates), a subset of the vehicles flown, calm, steady
and gusty wind, a non-finite thrust (PWM min, as ``set_pwm`` gives), and a vehicle whose
attitude is not finite (the reference path's error in both)."""

from __future__ import annotations

import copy
import math
import random
from pathlib import Path

import numpy as np
import pytest

from companion.control import attitude as att
from companion.control.gains import attitude_params, load_gains
from sitl_sim.firmware.fleet_attitude import FleetAttitude
from sitl_sim.frames_kernel import fly_frames
from sitl_sim.physics import layout as L
from sitl_sim.physics.wind import Gust, Wind
from sitl_sim.physics.world import World
from uavcore.airframe import load_airframe
from uavcore.rotation import quat_from_euler_zyx

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("x500_quadx", "os4_plus")
AIRFRAMES = {n: load_airframe(ROOT / "configs" / "vehicles" / f"{n}.toml") for n in NAMES}
GAINS = {n: load_gains(ROOT / "configs" / "gains" / f"{n}.toml") for n in NAMES}
PARAMS = {n: attitude_params(GAINS[n], AIRFRAMES[n], strict=False) for n in NAMES}
DT_S, PPA, FRAMES = 1e-3, 4, 5
WINDS = {
    "calm": Wind(),
    "steady": Wind(constant_ned_m_s=(3.0, -2.0, 0.5)),
    "gusty": Wind(constant_ned_m_s=(1.0, 0.0, 0.0),
                  gusts=(Gust(start_s=0.5, duration_s=0.05, peak_ned_m_s=(0.0, 6.0, -1.0)),)),
}  # fmt: skip


def _setpoint(rng: random.Random) -> att.AttitudeSetpoint | att.RateSetpoint | None:
    k = rng.random()
    if k < 0.15:
        return None
    if k < 0.75:
        q = quat_from_euler_zyx(rng.uniform(-3, 3), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3))
        ff = None if rng.random() < 0.5 else np.array([rng.uniform(-2, 2) for _ in range(3)])
        return att.AttitudeSetpoint(q, rng.uniform(0.0, 1.0), ff)
    return att.RateSetpoint(np.array([rng.uniform(-4, 4) for _ in range(3)]), rng.uniform(0, 1))


def _fleet(seed: int, wind: Wind) -> tuple[World, FleetAttitude, np.ndarray]:
    rng = random.Random(seed)
    n = rng.randint(1, 6)
    names = [rng.choice(NAMES) for _ in range(n)]
    airframes = [AIRFRAMES[x] for x in names]
    world = World(airframes, np.array([[10.0 * i, 0.0, -20.0] for i in range(n)]),
                  [rng.uniform(-3, 3) for _ in range(n)], wind=wind, dt_s=DT_S)  # fmt: skip
    attitude = FleetAttitude(airframes, [PARAMS[x] for x in names])
    for i in range(n):
        x = world.state[i]
        x[L.VEL] = [rng.uniform(-5, 5) for _ in range(3)]
        x[L.QUAT] = quat_from_euler_zyx(rng.uniform(-3, 3), rng.uniform(-1, 1), rng.uniform(-1, 1))
        x[L.RATES] = [rng.uniform(-2, 2) for _ in range(3)]
        x[L.ROTOR] = [rng.uniform(200.0, 900.0) for _ in range(4)]
        attitude.set_setpoint(i, _setpoint(rng))
    # a few per-frame rounds first, so that integrators and modes carry over
    for f in range(3):
        world.set_pwm(attitude.step(world.state, PPA * DT_S))
        world.step_rows(attitude.all_rows, f * PPA, PPA)
    rows = np.array(sorted(rng.sample(range(n), rng.randint(1, n))), dtype=np.int64)
    return world, attitude, rows


def _per_frame(world: World, attitude: FleetAttitude, rows: np.ndarray, at0: int):  # type: ignore[no-untyped-def]
    xs = np.zeros((FRAMES, world.n, L.STATE_SIZE))
    pwm = np.zeros((FRAMES, world.n, 4))
    for f in range(FRAMES):
        world.set_pwm(attitude.step(world.state, PPA * DT_S, rows))
        world.step_rows(rows, at0 + f * PPA, PPA)
        xs[f, rows] = world.state[rows]
        pwm[f, rows] = world.pwm_us[rows]
    return xs, pwm


def _same(a: World, b: World, fa: FleetAttitude, fb: FleetAttitude) -> None:
    for name in ("state", "pwm_us", "impact_speed_m_s", "_wind_rows"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("integral", "mode", "pwm_us"):
        np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name), err_msg=name)


@pytest.mark.parametrize("wind", list(WINDS))
@pytest.mark.parametrize("seed", range(12))
def test_fly_frames_is_the_per_frame_calls_bit_for_bit(seed: int, wind: str) -> None:
    world, attitude, rows = _fleet(seed, WINDS[wind])
    if seed % 4 == 3:  # a non-finite thrust: PWM min on that vehicle, as set_pwm gives
        attitude.thrust_norm[int(rows[0])] = math.nan
    at0 = 125 * PPA  # t = 0.5 s: the gust starts
    ref_world, ref_att = copy.deepcopy(world), copy.deepcopy(attitude)
    ref_xs, ref_pwm = _per_frame(ref_world, ref_att, rows, at0)
    xs = np.zeros((FRAMES, world.n, L.STATE_SIZE))
    pwm = np.zeros((FRAMES, world.n, 4))
    fly_frames(world, attitude, rows, at0, FRAMES, PPA, PPA * DT_S, xs, pwm)
    _same(world, ref_world, attitude, ref_att)
    np.testing.assert_array_equal(xs[:, rows], ref_xs[:, rows])
    np.testing.assert_array_equal(pwm[:, rows], ref_pwm[:, rows])


def test_a_vehicle_with_a_bad_attitude_fails_as_in_the_per_frame_calls() -> None:
    world, attitude, rows = _fleet(5, Wind())
    world.state[int(rows[-1]), L.QUAT] = math.nan
    ref_world, ref_att = copy.deepcopy(world), copy.deepcopy(attitude)
    with pytest.raises(Exception) as ref_err:
        _per_frame(ref_world, ref_att, rows, 0)
    xs = np.zeros((FRAMES, world.n, L.STATE_SIZE))
    pwm = np.zeros((FRAMES, world.n, 4))
    with pytest.raises(type(ref_err.value)):
        fly_frames(world, attitude, rows, 0, FRAMES, PPA, PPA * DT_S, xs, pwm)
    _same(world, ref_world, attitude, ref_att)
