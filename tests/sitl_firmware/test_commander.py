"""Firmware state machine with synthetic snapshots (no physics): arming, offboard, failsafes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_sim.firmware.api import (
    Cmd,
    LandedState,
    MavResult,
    MavState,
    Severity,
    VehicleSnapshot,
)
from sitl_sim.firmware.commander import VehicleFirmware

from .sim import NAN, attitude_target, command, make_firmware

DT = 1.0 / 250

GROUND = VehicleSnapshot(np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), True)
AIR = VehicleSnapshot(
    np.array([0.0, 0.0, -10.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), False
)


class Clock:
    """Steps a firmware with a fixed snapshot; optionally streams a setpoint."""

    def __init__(self, fw: VehicleFirmware, snap: VehicleSnapshot = GROUND) -> None:
        self.fw = fw
        self.snap = snap
        self.now = 0.0
        self.texts: list[tuple[Severity, str]] = []
        self.setpoints: list[object] = []

    def cmd(self, c: int, *p: float) -> MavResult:
        out = self.fw.handle_command(command(c, *p), self.now)
        assert out is not None
        if out.text:
            assert len(out.text) <= 50
        return out.result

    def run(self, seconds: float, stream: object = None, period: float = 0.05) -> None:
        next_sp = self.now
        for _ in range(round(seconds / DT)):
            if stream is not None and self.now >= next_sp - 1e-9:
                self.fw.handle_attitude_target(stream, self.now)  # type: ignore[arg-type]
                next_sp = self.now + period
            out = self.fw.step(self.now, self.snap, DT)
            self.setpoints.append(out.setpoint)
            self.texts += [(e.severity, e.text) for e in out.events]
            self.now = round(self.now + DT, 9)

    def airborne(self) -> None:
        """Pretend it flew up: snapshot in the air long enough for take-off detection."""
        self.snap = AIR
        self.run(0.3)
        assert self.fw.landed_state() != LandedState.ON_GROUND


def px4() -> Clock:
    return Clock(make_firmware("px4"))


def ap(**kw: object) -> Clock:
    kw.setdefault("defaults", {"SIM_EKF_READY_T": 0.0})
    return Clock(make_firmware("ardupilot", **kw))


# ---- arming ------------------------------------------------------------------------------------
def test_arm_disarm_idempotent_px4() -> None:
    c = px4()
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 1) == MavResult.ACCEPTED
    assert c.fw.armed and c.fw.heartbeat().armed
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 1) == MavResult.ACCEPTED  # duplicate
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 0) == MavResult.ACCEPTED
    assert not c.fw.armed
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 0) == MavResult.ACCEPTED  # duplicate
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 3) == MavResult.DENIED
    c.run(0.01)
    assert [t for _, t in c.texts] == ["Armed by external command", "Disarmed by external command"]


def test_disarmed_means_no_setpoint() -> None:
    c = px4()
    c.run(0.1)
    assert all(sp is None for sp in c.setpoints)
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.run(0.1)
    assert c.setpoints[-1] is not None


def test_disarm_in_air_refused_kill_works() -> None:
    c = px4()
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.airborne()
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 0) == MavResult.TEMPORARILY_REJECTED
    assert c.fw.armed
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 0, 21196) == MavResult.ACCEPTED
    assert not c.fw.armed
    c.run(0.01)
    assert c.setpoints[-1] is None
    assert (Severity.CRITICAL, "Kill: motors off in flight") in c.texts


def test_ardupilot_refusals_are_failed() -> None:
    c = ap()
    c.cmd(Cmd.DO_SET_MODE, 1, 20)
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.airborne()
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 0) == MavResult.FAILED
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 0, 21196) == MavResult.ACCEPTED


@pytest.mark.parametrize("force", [False, True])
def test_prearm_not_landed(force: bool) -> None:
    c = px4()
    c.airborne()  # disarmed, in the air (e.g. after a kill)
    r = c.cmd(Cmd.COMPONENT_ARM_DISARM, 1, 21196 if force else NAN)
    assert r == (MavResult.ACCEPTED if force else MavResult.TEMPORARILY_REJECTED)


def test_prearm_mode_not_armable() -> None:
    c = px4()
    assert c.cmd(Cmd.NAV_LAND) == MavResult.ACCEPTED
    out = c.fw.handle_command(command(Cmd.COMPONENT_ARM_DISARM, 1), c.now)
    assert out is not None and out.result == MavResult.TEMPORARILY_REJECTED
    assert "Land" in out.text
    a = ap()
    out = a.fw.handle_command(command(Cmd.COMPONENT_ARM_DISARM, 1), 0.0)  # in STABILIZE
    assert out is not None and out.result == MavResult.FAILED and "armable" in out.text


def test_ardupilot_ekf_ready_delay() -> None:
    c = ap(defaults={"SIM_EKF_READY_T": 3.0})
    assert c.cmd(Cmd.DO_SET_MODE, 1, 20) == MavResult.ACCEPTED
    assert not c.fw.estimator_ready(c.now)
    out = c.fw.handle_command(command(Cmd.COMPONENT_ARM_DISARM, 1), c.now)
    assert out is not None and out.result == MavResult.FAILED and "EKF" in out.text
    c.run(3.0)
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 1) == MavResult.ACCEPTED


def test_px4_arm_in_offboard_needs_live_stream() -> None:
    c = px4()
    c.run(0.5, stream=attitude_target(thrust=0.0))
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.ACCEPTED
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 1) == MavResult.ACCEPTED


def test_auto_disarm_preflight_px4() -> None:
    c = px4()
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.run(9.9)
    assert c.fw.armed
    c.run(0.2)
    assert not c.fw.armed
    assert (Severity.INFO, "Disarmed by auto preflight disarming") in c.texts


def test_auto_disarm_ardupilot_disarm_delay() -> None:
    c = ap()
    c.cmd(Cmd.DO_SET_MODE, 1, 4)
    assert not isinstance(c.fw.params.set("DISARM_DELAY", 4), str)
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.run(3.9)
    assert c.fw.armed
    c.run(0.2)
    assert not c.fw.armed


# ---- offboard (PX4) ----------------------------------------------------------------------------
def test_offboard_rejected_without_stream_accepted_with() -> None:
    c = px4()
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.TEMPORARILY_REJECTED
    c.run(1.2, stream=attitude_target(thrust=0.5), period=0.4)  # 2.5 Hz for > 1 s
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.ACCEPTED
    assert c.fw.heartbeat().custom_mode == 0x00060000 and c.fw.in_offboard_control()


def test_offboard_single_setpoint_then_start_like_mavsdk() -> None:
    c = px4()
    assert c.fw.handle_attitude_target(attitude_target(thrust=0.5), 0.0).accepted
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.ACCEPTED  # PX4's rule: recency only


def test_offboard_entry_min_rate_option() -> None:
    c = Clock(make_firmware("px4", offboard_entry_min_rate_hz=2.0))
    c.fw.handle_attitude_target(attitude_target(thrust=0.5), 0.0)
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.TEMPORARILY_REJECTED
    c.run(1.0, stream=attitude_target(thrust=0.5), period=0.1)
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.ACCEPTED


def test_stale_stream_rejected() -> None:
    c = px4()
    c.run(1.0, stream=attitude_target(thrust=0.5))
    c.run(1.5)  # stream stopped > COM_OF_LOSS_T ago
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.TEMPORARILY_REJECTED


def start_offboard_in_air(c: Clock, thrust: float = 0.57) -> None:
    sp = attitude_target(thrust=thrust)
    c.run(0.5, stream=sp)
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.ACCEPTED
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.snap = AIR
    c.run(0.5, stream=sp)


def loss_time(c: Clock, limit_s: float = 10.0) -> float:
    t0 = c.now
    last = t0
    c.fw.handle_attitude_target(attitude_target(thrust=0.57), t0)
    while c.fw.heartbeat().mode_name == "OFFBOARD" and c.now - t0 < limit_s:
        c.run(DT)
    return c.now - last


def test_offboard_setpoint_flies_only_in_offboard() -> None:
    c = px4()
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.run(0.2, stream=attitude_target(roll_deg=10, thrust=0.3))
    # in Hold on the ground: idle, not the streamed 0.3 thrust
    assert c.setpoints[-1].thrust_norm == 0.0  # type: ignore[attr-defined]
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.ACCEPTED
    c.run(0.02, stream=attitude_target(roll_deg=10, thrust=0.3))
    sp = c.setpoints[-1]
    assert sp.thrust_norm == pytest.approx(0.3)  # type: ignore[attr-defined]
    assert sp.q_frd_to_ned[1] == pytest.approx(math.sin(math.radians(5)))  # type: ignore[attr-defined]


@pytest.mark.parametrize("loss_s", [1.0, 3.0])
def test_offboard_loss_failsafe(loss_s: float) -> None:
    c = px4()
    if loss_s != 1.0:
        assert not isinstance(c.fw.params.set("COM_OF_LOSS_T", loss_s), str)
    start_offboard_in_air(c)
    t = loss_time(c)
    assert loss_s < t <= loss_s + 0.02
    hb = c.fw.heartbeat()
    assert hb.mode_name == "AUTO.LOITER" and hb.system_status == MavState.CRITICAL
    assert (Severity.CRITICAL, "Failsafe: offboard lost, holding") in c.texts
    # returning setpoints do not re-enter OFFBOARD
    c.run(1.0, stream=attitude_target(thrust=0.57))
    assert c.fw.heartbeat().mode_name == "AUTO.LOITER" and c.fw.failsafe
    # a commanded mode clears the failsafe
    assert c.cmd(Cmd.DO_SET_MODE, 1, 6, 0) == MavResult.ACCEPTED
    hb = c.fw.heartbeat()
    assert hb.mode_name == "OFFBOARD" and hb.system_status == MavState.ACTIVE


@pytest.mark.parametrize(
    ("action", "mode", "armed"),
    [(0, "AUTO.LOITER", True), (4, "AUTO.LAND", True), (3, "AUTO.RTL", True),
     (5, "AUTO.LOITER", True), (7, "AUTO.LOITER", False)],
)  # fmt: skip
def test_failsafe_action_after_com_fail_act_t(action: int, mode: str, armed: bool) -> None:
    c = px4()
    assert not isinstance(c.fw.params.set("COM_OBL_RC_ACT", action), str)
    start_offboard_in_air(c)
    loss_time(c)
    c.run(4.9)
    assert c.fw.heartbeat().mode_name == "AUTO.LOITER" and c.fw.armed
    c.run(0.2)
    assert c.fw.heartbeat().mode_name == mode and c.fw.armed == armed
    if armed:
        assert c.fw.heartbeat().system_status == MavState.CRITICAL


def test_offboard_loss_while_disarmed_goes_to_hold_without_failsafe() -> None:
    c = px4()
    c.run(0.3, stream=attitude_target(thrust=0.0))
    c.cmd(Cmd.DO_SET_MODE, 1, 6, 0)
    c.run(1.2)
    assert c.fw.heartbeat().mode_name == "AUTO.LOITER" and not c.fw.failsafe


def test_failsafe_blocks_arming_until_mode_commanded() -> None:
    c = px4()
    assert not isinstance(c.fw.params.set("COM_OBL_RC_ACT", 7), str)
    start_offboard_in_air(c)
    loss_time(c)
    c.run(5.1)
    assert not c.fw.armed and c.fw.failsafe
    c.snap = GROUND
    c.run(0.5)
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 1) == MavResult.TEMPORARILY_REJECTED
    assert c.cmd(Cmd.DO_SET_MODE, 1, 4, 3) == MavResult.ACCEPTED
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 1) == MavResult.ACCEPTED


def test_rejected_setpoint_is_not_proof_of_life_and_warns_rate_limited() -> None:
    c = px4()
    start_offboard_in_air(c)
    good = c.setpoints[-1]
    bad = attitude_target(thrust=math.nan)
    t0 = c.now
    n0 = len(c.setpoints)
    verdicts = []
    while c.now - t0 < 1.5:
        verdicts.append(c.fw.handle_attitude_target(bad, c.now))
        c.run(0.05)
    assert not any(v.accepted for v in verdicts)
    assert all("thrust" in v.reason for v in verdicts)
    # flew the last good set-point until the loss failsafe, then left OFFBOARD
    assert c.fw.heartbeat().mode_name == "AUTO.LOITER"
    offboard_sps = c.setpoints[n0 : n0 + round(0.9 / DT)]
    assert all(sp is good for sp in offboard_sps)
    warnings = [t for s, t in c.texts if t.startswith("Setpoint rejected")]
    assert len(warnings) == 2  # at most one per second over 1.5 s


def test_last_attitude_target() -> None:
    c = px4()
    assert c.fw.last_attitude_target() is None
    m = attitude_target(thrust=0.4)
    c.fw.handle_attitude_target(m, 0.0)
    c.fw.handle_attitude_target(attitude_target(thrust=2.0), 0.01)
    assert c.fw.last_attitude_target() is m


# ---- ArduPilot guided --------------------------------------------------------------------------
def test_ardupilot_ignores_targets_outside_guided() -> None:
    c = ap()
    v = c.fw.handle_attitude_target(attitude_target(thrust=0.6), 0.0)
    assert not v.accepted and "guided" in v.reason
    c.run(0.1)
    assert not any(t.startswith("Setpoint") for _, t in c.texts)
    assert c.fw.last_attitude_target() is None


def test_ardupilot_guided_timeout_flag() -> None:
    c = ap()
    c.cmd(Cmd.DO_SET_MODE, 1, 20)
    c.run(0.5, stream=attitude_target(thrust=0.5))
    assert c.fw.in_offboard_control()
    c.run(2.9)
    assert c.fw.in_offboard_control()
    c.run(0.2)
    assert not c.fw.in_offboard_control()


def test_ardupilot_takeoff_rules() -> None:
    c = ap()
    assert c.cmd(Cmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == MavResult.FAILED  # not GUIDED
    c.cmd(Cmd.DO_SET_MODE, 1, 4)
    assert c.cmd(Cmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == MavResult.FAILED  # not armed
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    assert c.cmd(Cmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == MavResult.ACCEPTED


def test_px4_takeoff_below_the_vehicle_is_accepted_and_holds_there() -> None:
    """As PX4's navigator: NAV_TAKEOFF to an AMSL altitude below the vehicle is accepted,
    says "Already higher than takeoff altitude" and does not descend (it was refused)."""
    c = Clock(make_firmware("px4", home_alt_amsl_m=488.0))
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.airborne()  # at 10 m above home
    assert c.cmd(Cmd.NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 488.0 + 5.0) == MavResult.ACCEPTED
    c.run(0.5)
    assert (Severity.CRITICAL, "Already higher than takeoff altitude") in c.texts
    assert c.fw.heartbeat().mode_name == "AUTO.LOITER"  # take-off done at once: Hold
    assert c.fw._goal[2] == pytest.approx(-10.0)  # held where it is, not 5 m


def test_px4_takeoff_without_altitude_climbs_mis_takeoff_alt_from_where_it_is() -> None:
    c = Clock(make_firmware("px4", home_alt_amsl_m=488.0))
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.airborne()
    assert c.cmd(Cmd.NAV_TAKEOFF) == MavResult.ACCEPTED  # param7 NaN
    c.run(0.1)
    assert (Severity.INFO, "Using default takeoff altitude: 2.5 m") in c.texts
    assert c.fw._goal[2] == pytest.approx(-12.5)


def test_unknown_command_is_none() -> None:
    fw = make_firmware("px4")
    assert fw.handle_command(command(31000), 0.0) is None


def test_flight_termination_px4_locks_out() -> None:
    c = px4()
    c.cmd(Cmd.COMPONENT_ARM_DISARM, 1)
    c.airborne()
    assert c.cmd(Cmd.DO_FLIGHTTERMINATION, 1) == MavResult.ACCEPTED
    assert not c.fw.armed
    c.snap = GROUND
    c.run(0.5)
    assert c.cmd(Cmd.COMPONENT_ARM_DISARM, 1, 21196) == MavResult.TEMPORARILY_REJECTED
