"""Closed loop through the full nonlinear physics: convergence, exit statuses, disturbances."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.control.attitude import AttitudeSetpoint
from companion.control.gains import GainsFile, load_gains
from companion.control.references import HoverReference, ReferenceSample
from sitl_sim.closed_loop import LoopRates, simulate
from sitl_sim.physics.wind import Wind
from tests.conftest import ROOT
from uavcore.airframe import Airframe, load_airframe
from uavcore.rotation import quat_angle_rad, quat_from_euler_zyx

NAMES = ("os4_plus", "x500_quadx")


def setup_vehicle(name: str) -> tuple[Airframe, GainsFile]:
    """The shipped airframe and its shipped gains."""
    return (
        load_airframe(ROOT / "configs" / "vehicles" / f"{name}.toml"),
        load_gains(ROOT / "configs" / "gains" / f"{name}.toml"),
    )


class StepReference:
    """A position step at ``t_step_s`` from ``p0`` to ``p1`` (NED, m), zero velocity and yaw."""

    def __init__(self, p0: list[float], p1: list[float], t_step_s: float) -> None:
        self.p0, self.p1, self.t_step_s = np.array(p0), np.array(p1), t_step_s

    def sample(self, t_s: float) -> ReferenceSample:
        p = self.p1 if t_s >= self.t_step_s else self.p0
        return ReferenceSample(p, np.zeros(3), np.zeros(3), 0.0)


def _attitude_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    """(start, target) attitudes: random, near-opposite, and across the yaw wrap."""
    rng = np.random.default_rng(7)
    pairs = []
    for _ in range(6):
        a = rng.uniform([-0.8, -0.8, -math.pi], [0.8, 0.8, math.pi])
        b = rng.uniform([-0.5, -0.5, -math.pi], [0.5, 0.5, math.pi])
        pairs.append((quat_from_euler_zyx(*a), quat_from_euler_zyx(*b)))
    level = quat_from_euler_zyx(0.0, 0.0, 0.0)
    half = math.radians(179.0) / 2.0  # 179 deg about an axis tilted from x towards y
    axis = np.array([math.cos(0.3), math.sin(0.3), 0.0])
    pairs.append((np.array([math.cos(half), *(math.sin(half) * axis)]), level))
    pairs.append(
        (
            quat_from_euler_zyx(0, 0, math.radians(179)),
            quat_from_euler_zyx(0, 0, math.radians(-179)),
        )
    )
    return pairs


PAIRS = _attitude_pairs()


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("pair", range(len(PAIRS)), ids=lambda i: f"pair{i}")
def test_attitude_converges_through_the_physics_from_many_pairs(name: str, pair: int) -> None:
    af, gains = setup_vehicle(name)
    q0, q_des = PAIRS[pair]
    sp = AttitudeSetpoint(q_des, af.hover_thrust_norm)
    r = simulate(
        af, gains, 4.0, attitude_command=lambda t: sp, start_pos_ned_m=np.array([0.0, 0.0, -500.0]),
        start_q_frd_to_ned=q0, fly_away_m=1e9,
    )  # fmt: skip
    assert r.ok, r.message
    start_err = math.degrees(quat_angle_rad(q0, q_des))
    final_err = math.degrees(quat_angle_rad(r.q_frd_to_ned[-1], q_des))
    assert final_err < 1.0, f"{start_err:.0f} deg start error left {final_err:.2f} deg"
    assert np.linalg.norm(r.rates_frd_rad_s[-1]) < math.radians(2.0)


def test_yaw_across_the_wrap_takes_the_short_way() -> None:
    af, gains = setup_vehicle("os4_plus")
    q0, q_des = PAIRS[-1]  # 179 deg -> -179 deg: 2 deg the short way
    sp = AttitudeSetpoint(q_des, af.hover_thrust_norm)
    r = simulate(af, gains, 2.0, attitude_command=lambda t: sp, start_q_frd_to_ned=q0)
    worst = max(math.degrees(quat_angle_rad(q, q_des)) for q in r.q_frd_to_ned)
    assert worst < 2.5  # never swung the long way round (358 deg)


@pytest.mark.parametrize("name", NAMES)
def test_takes_off_from_the_ground_and_holds_a_hover(name: str) -> None:
    af, gains = setup_vehicle(name)
    target = np.array([0.0, 0.0, -5.0])
    r = simulate(
        af, gains, 15.0, reference=HoverReference(target, 0.0), start_pos_ned_m=np.zeros(3),
        start_on_ground=True,
    )  # fmt: skip
    assert r.ok, r.message
    assert np.linalg.norm(r.pos_ned_m[-1] - target) < 0.05
    assert np.linalg.norm(r.vel_ned_m_s[-1]) < 0.05


@pytest.mark.parametrize("name", NAMES)
def test_constant_wind_is_rejected_by_the_integrators(name: str) -> None:
    """A steady 5 m/s crosswind: the horizontal integrators remove the offset."""
    af, gains = setup_vehicle(name)
    target = np.array([0.0, 0.0, -20.0])
    wind = Wind(constant_ned_m_s=(0.0, 5.0, 0.0))
    r = simulate(af, gains, 40.0, reference=HoverReference(target, 0.0), wind=wind)
    assert r.ok, r.message
    peak = float(np.max(np.abs(r.pos_ned_m[:, 1] - target[1])))
    final = float(np.abs(r.pos_ned_m[-1, 1] - target[1]))
    assert peak > 0.05  # the wind did push the vehicle
    assert final < 0.2 * peak and final < 0.1


def test_unstable_gains_end_the_run_with_a_status_not_an_exception() -> None:
    af, gains = setup_vehicle("os4_plus")
    roll = dataclasses.replace(gains.attitude.roll, c1=200.0, c2=300.0, k1=400.0)
    bad = dataclasses.replace(gains, attitude=dataclasses.replace(gains.attitude, roll=roll))
    r = simulate(af, bad, 10.0, reference=HoverReference(np.array([0.0, 0.0, -20.0]), 0.0),
                 start_q_frd_to_ned=quat_from_euler_zyx(0.3, 0.0, 0.0))  # fmt: skip
    assert not r.ok
    assert r.status in ("nan", "fly_away", "crash")
    assert len(r.t_s) < 10.0 * 250


def test_a_vehicle_with_no_thrust_crashes() -> None:
    af, gains = setup_vehicle("x500_quadx")
    sp = AttitudeSetpoint(np.array([1.0, 0.0, 0.0, 0.0]), 0.0)
    r = simulate(
        af, gains, 10.0, attitude_command=lambda t: sp, start_pos_ned_m=np.array([0, 0, -10.0])
    )
    assert r.status == "crash"
    assert "touched the ground" in r.message
    assert r.t_s[-1] == pytest.approx(math.sqrt(2 * 10.0 / 9.81), abs=0.15)


def test_stage_rates_must_divide_each_other() -> None:
    with pytest.raises(ValueError, match="attitude_hz"):
        LoopRates(physics_hz=1000.0, attitude_hz=300.0)
    with pytest.raises(ValueError, match="position_hz"):
        LoopRates(physics_hz=1000.0, attitude_hz=250.0, position_hz=40.0)
    r = LoopRates(physics_hz=1000.0, attitude_hz=500.0, position_hz=100.0)
    assert (r.physics_per_attitude, r.attitude_per_position) == (2, 5)


def test_faster_stage_rates_fly_the_same_path() -> None:
    """500/100 Hz and 250/50 Hz loops agree to centimetres on a 5 m step."""
    af, gains = setup_vehicle("os4_plus")
    ref = StepReference([0, 0, -20.0], [5.0, 0, -20.0], 1.0)
    slow = simulate(af, gains, 8.0, reference=ref)
    fast = simulate(af, gains, 8.0, reference=ref, rates=LoopRates(1000.0, 500.0, 100.0))
    assert slow.ok and fast.ok
    assert np.linalg.norm(slow.pos_ned_m[-1] - fast.pos_ned_m[-1]) < 0.05
