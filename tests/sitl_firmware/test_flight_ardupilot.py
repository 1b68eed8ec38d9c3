"""ArduPilot persona in closed loop: guided angle control, take-off, land (checklist 6, 11)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_sim.firmware.api import Cmd, LandedState, MavResult
from uavcore.rotation import euler_zyx_from_quat

from .sim import Sim, attitude_target, make_firmware

LS = LandedState


def guided_nogps(**kw: object) -> Sim:
    kw.setdefault("defaults", {"SIM_EKF_READY_T": 0.0})
    s = Sim(make_firmware("ardupilot", **kw))
    assert s.set_mode_ap(20).result == MavResult.ACCEPTED
    assert s.arm().result == MavResult.ACCEPTED
    return s


def mean_climb(s: Sim, seconds: float) -> float:
    z0, t0 = s.alt_m, s.now_s
    s.run(seconds)
    return (s.alt_m - z0) / (s.now_s - t0)


def test_climb_rate_semantics() -> None:
    s = guided_nogps()
    s.stream = attitude_target(thrust=0.75)
    s.run(2.0)
    assert mean_climb(s, 2.0) == pytest.approx(1.25, abs=0.05)  # half of WPNAV_SPEED_UP
    s.stream = attitude_target(thrust=0.6)
    s.run(1.5)
    assert mean_climb(s, 2.0) == pytest.approx(0.5, abs=0.03)  # checklist 11
    s.stream = attitude_target(thrust=0.5)
    s.run(2.0)
    z0 = s.alt_m
    zs = []
    for _ in range(20):
        s.run(0.5)
        zs.append(s.alt_m)
    assert max(abs(z - z0) for z in zs) < 0.03  # holds within a few cm over 10 s
    s.stream = attitude_target(thrust=0.3)
    s.run(1.5)
    assert mean_climb(s, 1.0) == pytest.approx(-0.6, abs=0.03)  # checklist 11


def test_wpnav_speed_up_param_scales_climb() -> None:
    s = guided_nogps()
    assert not isinstance(s.fw.params.set("WPNAV_SPEED_UP", 100.0), str)
    s.stream = attitude_target(thrust=1.0)
    s.run(2.0)
    assert mean_climb(s, 1.5) == pytest.approx(1.0, abs=0.05)


def test_attitude_follows_q_while_altitude_is_held() -> None:
    s = guided_nogps()
    s.stream = attitude_target(thrust=0.8)
    s.run(3.0)
    s.stream = attitude_target(roll_deg=8.0, yaw_deg=-20.0, thrust=0.5)
    s.run(2.5)  # the climb stops at WPNAV_ACCEL_Z
    z0 = s.alt_m
    s.run(2.0)
    rpy = np.degrees(euler_zyx_from_quat(s.world.state[0, 6:10]))
    assert np.allclose(rpy, [8.0, 0.0, -20.0], atol=0.5)
    assert abs(s.alt_m - z0) < 0.1  # angle boost keeps the altitude while tilted
    assert s.world.state[0, 4] > 0.5  # rolled right: moving east


def test_guid_options_8_thrust_semantics() -> None:
    s = guided_nogps()
    assert not isinstance(s.fw.params.set("GUID_OPTIONS", 8), str)
    s.stream = attitude_target(thrust=-0.5)  # negative thrust: 0, stays on the ground
    s.run(1.0)
    assert s.alt_m == 0.0
    s.stream = attitude_target(thrust=0.7)
    s.run(1.5)
    v1 = s.vz_up_m_s
    s.run(0.5)
    assert s.vz_up_m_s > v1 > 0.5  # collective thrust above hover accelerates upward
    s.stream = attitude_target(thrust=s.fw.airframe.hover_thrust_norm)
    s.run(0.5)
    v2 = s.vz_up_m_s
    s.run(1.0)
    # hover thrust: no acceleration but the drag's (about -0.27 m/s^2 at 3.5 m/s)
    assert -0.35 < s.vz_up_m_s - v2 < 0.0


def test_guid_timeout_levels_and_stops() -> None:
    s = guided_nogps()
    s.stream = attitude_target(roll_deg=5.0, thrust=0.75)
    s.run(3.0)
    s.stream = None
    s.run(2.9)
    assert s.vz_up_m_s > 1.0  # still the last target within GUID_TIMEOUT
    s.run(2.1)
    rpy = np.degrees(euler_zyx_from_quat(s.world.state[0, 6:10]))
    assert abs(rpy[0]) < 0.5 and abs(s.vz_up_m_s) < 0.05
    assert not s.fw.in_offboard_control()
    assert "Guided: attitude target timed out, holding" in s.texts()


def test_rejected_targets_keep_last_good() -> None:
    s = guided_nogps()
    s.stream = attitude_target(thrust=0.75)
    s.run(2.5)
    s.stream = None
    bad = [
        attitude_target(roll_deg=30.0, thrust=0.75, type_mask=1 | 2),  # mixed rate bits
        attitude_target(q=(0.95, 0.3, 0.0, 0.0), thrust=0.75),  # non-unit
        attitude_target(roll_deg=30.0, thrust=0.9, type_mask=7 | 64),  # throttle ignored
        attitude_target(roll_deg=30.0, thrust=math.nan),
    ]
    for i in range(30):
        assert not s.send(bad[i % len(bad)])
        s.run(0.05)
    rpy = np.degrees(euler_zyx_from_quat(s.world.state[0, 6:10]))
    assert abs(rpy[0]) < 0.5
    assert s.vz_up_m_s == pytest.approx(1.25, abs=0.05)  # the last good climb demand
    assert sum(t.startswith("Setpoint rejected") for t in s.texts()) == 2


def test_guided_takeoff_then_land_disarms() -> None:
    s = Sim(make_firmware("ardupilot", defaults={"SIM_EKF_READY_T": 0.0}))
    assert s.set_mode_ap(4).result == MavResult.ACCEPTED
    assert s.arm().result == MavResult.ACCEPTED
    assert s.cmd(Cmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0).result == MavResult.ACCEPTED
    s.run(1.0)
    assert s.fw.landed_state() == LS.TAKEOFF
    vmax = 0.0

    def done(x: Sim) -> bool:
        nonlocal vmax
        vmax = max(vmax, x.vz_up_m_s)
        return x.fw.landed_state() == LS.IN_AIR

    assert s.run(8.0, until=done)
    assert 1.5 < vmax < 2.6  # WPNAV_SPEED_UP 2.5 m/s, WPNAV_ACCEL_Z 1 m/s^2 over 4 m
    s.run(3.0)
    assert abs(s.alt_m - 4.0) < 0.05 and s.fw.heartbeat().mode_name == "GUIDED"
    assert s.fw.heartbeat().base_mode & 8  # position controlled
    assert s.cmd(Cmd.NAV_LAND).result == MavResult.ACCEPTED
    assert s.fw.heartbeat().custom_mode == 9
    s.run(2.0)
    assert -s.vz_up_m_s == pytest.approx(0.5, abs=0.1)  # LAND_SPEED 50 cm/s below 10 m
    assert s.run(15.0, until=lambda x: not x.fw.armed)
    assert s.landed_sequence()[-3:] == [LS.IN_AIR, LS.LANDING, LS.ON_GROUND]
    assert s.alt_m < 0.01


def test_guided_nogps_on_ground_idles_until_climb_demand() -> None:
    s = guided_nogps()
    s.stream = attitude_target(thrust=0.4)
    s.run(2.0)
    assert s.alt_m == 0.0 and s.fw.landed_state() == LS.ON_GROUND
    s.stream = attitude_target(thrust=0.6)
    s.run(2.0)
    assert s.alt_m > 0.3


def test_disarm_delay_after_guided_landing() -> None:
    s = guided_nogps()
    s.stream = attitude_target(thrust=0.7)
    s.run(2.0)
    s.stream = attitude_target(thrust=0.0)
    assert s.run(10.0, until=lambda x: x.fw.landed_state() == LS.ON_GROUND)
    t = s.now_s
    assert s.run(12.0, until=lambda x: not x.fw.armed)
    assert s.now_s - t == pytest.approx(10.0, abs=0.05)  # DISARM_DELAY
