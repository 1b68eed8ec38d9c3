"""PX4 persona flown in closed loop: physics 1 kHz, firmware + attitude stage 250 Hz."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_sim.firmware.api import Cmd, LandedState, MavResult, MavState
from uavcore.rotation import euler_zyx_from_quat

from .sim import Sim, attitude_target, make_firmware

LS = LandedState


def takeoff(s: Sim) -> None:
    assert s.arm().result == MavResult.ACCEPTED
    assert s.cmd(Cmd.NAV_TAKEOFF).result == MavResult.ACCEPTED  # params NaN as from MAVSDK
    assert s.run(15.0, until=lambda x: x.fw.mode.name == "AUTO.LOITER")


@pytest.mark.parametrize("alt", [2.5, 4.0])
def test_takeoff_to_mis_takeoff_alt_then_loiter(alt: float) -> None:
    s = Sim(make_firmware("px4"))
    if alt != 2.5:
        assert not isinstance(s.fw.params.set("MIS_TAKEOFF_ALT", alt), str)
    assert s.arm().result == MavResult.ACCEPTED
    assert s.cmd(Cmd.NAV_TAKEOFF).result == MavResult.ACCEPTED
    assert s.fw.heartbeat().custom_mode == 0x02040000
    s.run(1.0)
    assert s.fw.landed_state() == LS.TAKEOFF
    vmax = 0.0

    def done(x: Sim) -> bool:
        nonlocal vmax
        vmax = max(vmax, x.vz_up_m_s)
        return x.fw.mode.name == "AUTO.LOITER"

    assert s.run(10.0, until=done)
    assert 1.35 < vmax < 1.7  # MPC_TKO_SPEED 1.5 m/s
    assert abs(s.alt_m - alt) < ALT_TOL
    s.run(3.0)  # holds
    assert abs(s.alt_m - alt) < 0.05
    assert np.hypot(*s.world.state[0, :2]) < 0.05
    assert s.landed_sequence() == [LS.ON_GROUND, LS.TAKEOFF, LS.IN_AIR]
    assert "Takeoff detected" in s.texts()


ALT_TOL = 0.3


def test_land_then_auto_disarm_after_2s() -> None:
    s = Sim(make_firmware("px4"))
    takeoff(s)
    assert s.cmd(Cmd.NAV_LAND).result == MavResult.ACCEPTED
    assert s.fw.heartbeat().custom_mode == 0x06040000
    s.run(1.5)
    assert s.fw.landed_state() == LS.LANDING
    assert 0.55 < -s.vz_up_m_s < 0.85  # MPC_LAND_SPEED 0.7 m/s below MPC_LAND_ALT2
    assert s.run(10.0, until=lambda x: x.fw.landed_state() == LS.ON_GROUND)
    t_landed = s.now_s
    assert s.fw.armed
    assert s.run(3.0, until=lambda x: not x.fw.armed)
    assert 1.95 <= s.now_s - t_landed <= 2.05
    assert s.landed_sequence()[-2:] == [LS.LANDING, LS.ON_GROUND]
    assert "Landing detected" in s.texts() and "Disarmed by landing" in s.texts()
    assert s.fw.heartbeat().system_status == MavState.STANDBY


def test_offboard_attitude_climb_and_track() -> None:
    s = Sim(make_firmware("px4"))
    s.stream = attitude_target(thrust=0.6)
    s.run(0.2)
    assert s.set_mode_px4(6).result == MavResult.ACCEPTED
    assert s.arm().result == MavResult.ACCEPTED
    s.run(3.0)
    assert s.alt_m > 1.0 and s.vz_up_m_s > 0.3  # 0.6 > hover 0.57: climbs
    s.stream = attitude_target(roll_deg=10.0, pitch_deg=-5.0, yaw_deg=30.0, thrust=0.58)
    s.run(2.0)
    rpy = np.degrees(euler_zyx_from_quat(s.world.state[0, 6:10]))
    assert np.allclose(rpy, [10.0, -5.0, 30.0], atol=0.5)
    assert s.fw.in_offboard_control()


def test_offboard_loss_holds_then_lands_by_failsafe_action() -> None:
    s = Sim(make_firmware("px4"))
    assert not isinstance(s.fw.params.set("COM_OBL_RC_ACT", 4), str)
    s.stream = attitude_target(thrust=0.62)
    s.run(0.2)
    s.set_mode_px4(6)
    s.arm()
    s.run(3.0)
    s.stream = None
    t_lost = s.now_s
    assert s.run(2.0, until=lambda x: x.fw.mode.name != "OFFBOARD")
    assert s.now_s - t_lost == pytest.approx(1.0, abs=0.06)
    hb = s.fw.heartbeat()
    assert hb.mode_name == "AUTO.LOITER" and hb.system_status == MavState.CRITICAL
    s.run(2.0)  # braking
    pos0 = s.world.state[0, :3].copy()
    s.run(2.5)
    assert np.linalg.norm(s.world.state[0, :3] - pos0) < 0.3  # holds where it stopped
    assert s.run(1.0, until=lambda x: x.fw.mode.name == "AUTO.LAND")
    assert s.run(30.0, until=lambda x: not x.fw.armed)
    assert s.alt_m < 0.01
    assert "Failsafe: offboard lost, landing" in s.texts()


def test_rejected_setpoints_never_move_the_vehicle() -> None:
    s = Sim(make_firmware("px4"))
    hover = s.fw.airframe.hover_thrust_norm
    s.world.set_vehicle(
        0,
        pos_ned_m=np.array([0.0, 0.0, -10.0]),
        rotor_speed_rad_s=np.full(4, s.fw.airframe.hover_rotor_speed_rad_s),
    )
    good = attitude_target(thrust=hover)
    assert s.send(good)
    assert s.set_mode_px4(6).result == MavResult.ACCEPTED
    assert s.arm(force=True).result == MavResult.ACCEPTED  # in the air
    s.stream = good
    s.run(0.5)
    bad = [
        attitude_target(roll_deg=40.0, thrust=math.nan),
        attitude_target(q=(0.9, 0.3, 0.0, 0.0), thrust=hover),  # non-unit
        attitude_target(roll_deg=40.0, thrust=1.5),
        attitude_target(type_mask=128, rates=(math.inf, 0.0, 0.0), thrust=hover),
    ]
    for i in range(16):  # 0.8 s of garbage at 20 Hz, all rejected
        assert not s.send(bad[i % len(bad)])
        s.stream = None
        s.run(0.05)
    rpy = np.degrees(euler_zyx_from_quat(s.world.state[0, 6:10]))
    assert np.all(np.abs(rpy[:2]) < 0.5)
    assert abs(s.alt_m - 10.0) < 0.3
    warns = [t for t in s.texts() if t.startswith("Setpoint rejected")]
    assert 1 <= len(warns) <= 1 + 1  # rate-limited: <= 1 per second


def test_kill_in_air_falls_and_lands() -> None:
    s = Sim(make_firmware("px4"))
    takeoff(s)
    assert s.disarm().result == MavResult.TEMPORARILY_REJECTED
    assert s.disarm(force=True).result == MavResult.ACCEPTED
    s.run(0.3)
    assert s.vz_up_m_s < -2.0  # free fall
    assert s.run(3.0, until=lambda x: x.fw.landed_state() == LS.ON_GROUND)
    assert not s.fw.armed


def test_rtl_climbs_returns_and_lands() -> None:
    s = Sim(make_firmware("px4"))
    assert not isinstance(s.fw.params.set("RTL_RETURN_ALT", 5.0), str)
    takeoff(s)
    s.world.set_vehicle(0, pos_ned_m=np.array([6.0, -4.0, -2.5]))  # pretend it flew away
    s.run(0.02)
    assert s.cmd(Cmd.NAV_RETURN_TO_LAUNCH).result == MavResult.ACCEPTED
    assert s.fw.heartbeat().custom_mode == 0x05040000
    max_alt = 0.0

    def track(x: Sim) -> bool:
        nonlocal max_alt
        max_alt = max(max_alt, x.alt_m)
        return not x.fw.armed

    assert s.run(40.0, until=track)
    assert 4.8 < max_alt < 5.4
    assert np.hypot(*s.world.state[0, :2]) < 0.3
    assert s.landed_sequence()[-2:] == [LS.LANDING, LS.ON_GROUND]
