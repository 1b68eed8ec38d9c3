"""The real sitl-sim process flown by MAVSDK 4's native Python binding, as an independent client.

Checklist: /work/shared/reference/mavlink-checklist.md, "Minimal set for MAVSDK 4.x +
Offboard attitude" and sections 1-5. MAVSDK's own timeouts run on the wall clock
(heartbeat 3 s, offboard mode watchdog 3 s, commands 0.5 s x 3), so the flights with
Offboard run ``--clock realtime``; only the tests without an Offboard stream use a
2x speed-up, which only makes heartbeats and answers come sooner in wall time.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TypeVar

import pytest
from mavsdk import Autopilot, Vehicle
from mavsdk.plugins.info import Version
from mavsdk.plugins.offboard import Attitude, AttitudeRate, OffboardError, OffboardResult
from mavsdk.plugins.param import ParamError, ParamResult
from mavsdk.plugins.telemetry import (
    EulerAngle,
    FixType,
    FlightMode,
    LandedState,
    Position,
    Telemetry,
)

from tests.sitl.conftest import SitlProcess, sitl_events, sitl_tlog
from tests.sitl.mavsdk_client import (
    MavsdkSession,
    Recorder,
    angle_diff_deg,
    quaternion_to_euler_deg,
    wait_until,
)

T = TypeVar("T")
StartSitl = Callable[..., SitlProcess]

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(120)]

HOME_LAT, HOME_LON, HOME_ALT = 47.397742, 8.545594, 488.0
SIM_EPOCH_US = 1735689600 * 1_000_000  # 2025-01-01T00:00:00Z, sitl_sim's SYSTEM_TIME epoch
OFFBOARD, LOITER, LAND = 0x00060000, 0x03040000, 0x06040000  # PX4 custom_mode (checklist 2.1)
MAV_STATE_CRITICAL, MAV_MODE_FLAG_SAFETY_ARMED = 5, 128
REALTIME = ("--quiet", "--no-gcs-link", "--clock", "realtime")
HEARTBEAT_WAIT_S = 4.0
"""bound on waiting for state a HEARTBEAT carries (armed, flight mode): 1 Hz, so up to
a period plus the command's own round trip, and a loaded machine's stalls"""
SPEEDUP2 = ("--quiet", "--no-gcs-link", "--clock", "speedup", "--speedup", "2")


def _east_m(lon_deg: float, lon0_deg: float, lat_deg: float) -> float:
    return math.radians(lon_deg - lon0_deg) * 6378137.0 * math.cos(math.radians(lat_deg))


def _valid(value: T, field: str) -> T | None:
    """``value`` once MAVSDK has filled it (its getters return NaN / 0 until the first message)."""
    x = getattr(value, field)
    return None if x == 0 or math.isnan(x) else value


def _position(tel: Telemetry) -> Position | None:
    return _valid(tel.position(), "latitude_deg")


# --- 1. discovery -----------------------------------------------------------------------


def test_discovery_finds_a_connected_px4_quadrotor_with_version_and_telemetry(
    sitl_process: StartSitl,
) -> None:
    sim: SitlProcess = sitl_process(*REALTIME)
    t0 = time.monotonic()
    with MavsdkSession(sim.api_port(0), timeout_s=10.0) as s:
        assert time.monotonic() - t0 < 6.0  # the SITL speaks first (checklist 1.6)
        assert s.system is not None
        s.wait_connected(3.0)
        assert s.system.get_system_id() == 1
        assert s.system.has_autopilot()
        assert 1 in s.system.component_ids()
        assert s.system.autopilot_type() == Autopilot.PX4  # HEARTBEAT autopilot 12
        assert s.system.vehicle_type() == Vehicle.MULTICOPTER  # HEARTBEAT type 2

        # AUTOPILOT_VERSION answered (REQUEST_MESSAGE 148 at connect, Info re-asks every 2 s).
        version = wait_until(s.info.get_version, 5.0, "Info.get_version()")
        v = version
        assert (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch) == (1, 15, 0)
        assert version.flight_sw_version_type == Version.FlightSoftwareVersionType.RELEASE
        ident = s.info.get_identification()
        assert ident.legacy_uid >> 48 == 0x5157 and ident.legacy_uid & 0xFF == 1  # uid | sysid

        tel = s.telemetry
        # HOME_POSITION comes at 0.5 Hz
        home = wait_until(lambda: _valid(tel.home(), "timestamp_us"), 6.0, "home (HOME_POSITION)")
        assert home.latitude_deg == pytest.approx(HOME_LAT, abs=1e-7)
        assert home.longitude_deg == pytest.approx(HOME_LON, abs=1e-7)
        assert home.absolute_altitude_m == pytest.approx(HOME_ALT, abs=0.01)
        pos = wait_until(lambda: _valid(tel.position(), "latitude_deg"), 2.0, "position")
        assert pos.latitude_deg == pytest.approx(HOME_LAT, abs=1e-6)
        assert pos.longitude_deg == pytest.approx(HOME_LON, abs=1e-6)
        assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.05)
        assert wait_until(tel.health_all_ok, 6.0, "health_all_ok()")  # SYS_STATUS bits + home
        assert tel.health().is_armable  # PREARM_CHECK bit
        assert tel.gps_info().fix_type == FixType.FIX_3D and tel.gps_info().num_satellites >= 6
        battery = tel.battery()
        assert 14.0 < battery.voltage_v < 16.9 and battery.remaining_percent > 90.0
        # SYSTEM_TIME, 1 Hz
        wait_until(lambda: tel.unix_epoch_time() > SIM_EPOCH_US, 4.0, "unix_epoch_time()")
        assert not tel.armed()
        assert tel.flight_mode() == FlightMode.HOLD  # PX4 boots in AUTO.LOITER without RC
        assert tel.landed_state() == LandedState.ON_GROUND and not tel.in_air()


def test_heartbeat_pause_disconnects_after_3_s_and_resume_reconnects(
    sitl_process: StartSitl,
) -> None:
    """Checklist 1.3: the SITL process is frozen (SIGSTOP) for 3.5 s, then resumed."""
    sim: SitlProcess = sitl_process(*REALTIME)
    with MavsdkSession(sim.api_port(0)) as s:
        system = s.system
        assert system is not None
        s.wait_connected(3.0)
        events = Recorder()
        system.subscribe_is_connected(events)
        os.kill(sim.proc.pid, signal.SIGSTOP)
        try:
            t0 = time.monotonic()
            wait_until(lambda: not system.is_connected(), 6.0, "is_connected() false")
            lost_after = time.monotonic() - t0
        finally:
            os.kill(sim.proc.pid, signal.SIGCONT)
        # 3 s after the last heartbeat, which came up to 1 s before SIGSTOP (MAVSDK's
        # own timer thread may run late on a loaded machine)
        assert 1.8 < lost_after < 5.5
        t1 = time.monotonic()
        s.wait_connected(5.0)
        assert time.monotonic() - t1 < 3.5  # the next heartbeat is due within 1 s
        # the callbacks run on MAVSDK's thread: wait for the reconnect's to be recorded
        wait_until(lambda: events.changes()[-2:] == [False, True], 3.0, "False, then True")
        pos = wait_until(lambda: _valid(s.telemetry.position(), "latitude_deg"), 3.0, "position")
        assert pos.latitude_deg == pytest.approx(HOME_LAT, abs=1e-6)


# --- 2. offboard attitude ---------------------------------------------------------------


def test_offboard_attitude_climbs_tracks_and_telemetry_is_consistent(
    sitl_process: StartSitl,
) -> None:
    sim: SitlProcess = sitl_process(*REALTIME)
    with MavsdkSession(sim.api_port(0)) as s:
        s.wait_connected()
        tel, off = s.telemetry, s.offboard
        wait_until(tel.health_all_ok, 6.0, "health_all_ok()")

        # checklist 3.1: start() without a setpoint is refused locally
        with pytest.raises(OffboardError) as e:
            off.start()
        assert e.value.result == OffboardResult.NO_SETPOINT_SET

        s.action.arm()
        wait_until(tel.armed, HEARTBEAT_WAIT_S, "armed() after arm()")  # heartbeat at 1 Hz
        off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.7))
        t_start = time.monotonic()
        off.start()  # DO_SET_MODE 1|128, 6 -> ACCEPTED
        assert off.is_active()
        wait_until(
            lambda: tel.flight_mode() == FlightMode.OFFBOARD,
            HEARTBEAT_WAIT_S,
            "flight_mode OFFBOARD",
        )
        wait_until(lambda: tel.position().relative_altitude_m > 1.0, 8.0, "relative altitude > 1 m")
        climb_s = time.monotonic() - t_start
        assert climb_s < 8.0

        # telemetry while climbing level
        wait_until(tel.in_air, 3.0, "in_air()")  # EXTENDED_SYS_STATE
        assert tel.landed_state() == LandedState.IN_AIR
        assert tel.armed() and tel.flight_mode() == FlightMode.OFFBOARD
        pos = tel.position()
        assert pos.latitude_deg == pytest.approx(HOME_LAT, abs=2e-6)  # ~0.2 m: straight up
        assert pos.longitude_deg == pytest.approx(HOME_LON, abs=3e-6)
        amsl = HOME_ALT + pos.relative_altitude_m
        assert pos.absolute_altitude_m == pytest.approx(amsl, abs=0.05)
        euler = tel.attitude_euler()
        assert abs(euler.roll_deg) < 3.0 and abs(euler.pitch_deg) < 3.0
        assert angle_diff_deg(euler.yaw_deg, 0.0) < 3.0
        q = tel.attitude_quaternion()
        assert math.sqrt(q.w**2 + q.x**2 + q.y**2 + q.z**2) == pytest.approx(1.0, abs=1e-3)
        assert q.w > 0.99
        assert tel.velocity_ned().down_m_s < -0.5  # climbing
        pv = tel.position_velocity_ned()  # LOCAL_POSITION_NED, 30 Hz vs 50 Hz: allow lag
        assert pv.position.down_m == pytest.approx(-tel.position().relative_altitude_m, abs=0.5)

        # attitude tracks a new setpoint (checklist "Attitude tracks the setpoints")
        target = (10.0, -5.0, 30.0)
        off.set_attitude(Attitude(*target, 0.55))

        def tracked() -> bool:
            e = tel.attitude_euler()
            got = (e.roll_deg, e.pitch_deg, e.yaw_deg)
            return max(angle_diff_deg(a, b) for a, b in zip(got, target, strict=True)) < 1.5

        wait_until(tracked, 3.0, f"attitude_euler within 1.5 deg of {target}")
        time.sleep(0.3)  # settled: ATTITUDE and ATTITUDE_QUATERNION describe the same attitude
        e, q = tel.attitude_euler(), tel.attitude_quaternion()
        from_q = quaternion_to_euler_deg(q.w, q.x, q.y, q.z)
        for a, b in zip((e.roll_deg, e.pitch_deg, e.yaw_deg), from_q, strict=True):
            assert angle_diff_deg(a, b) < 1.0, (e, q)
        assert tel.flight_mode() == FlightMode.OFFBOARD  # MAVSDK kept streaming

        # stop(): MAVSDK switches to Hold (DO_SET_MODE 4/3) and stops the stream
        off.stop()
        assert not off.is_active()
        wait_until(
            lambda: tel.flight_mode() == FlightMode.HOLD, HEARTBEAT_WAIT_S, "HOLD after stop()"
        )
        assert tel.armed() and tel.in_air()


def test_offboard_attitude_rate_yaws_at_the_commanded_rate(
    sitl_process: StartSitl,
) -> None:
    """set_attitude_rate sends SET_ATTITUDE_TARGET with type_mask 128 (attitude ignored)."""
    sim: SitlProcess = sitl_process(*REALTIME)
    with MavsdkSession(sim.api_port(0)) as s:
        s.wait_connected()
        tel, off = s.telemetry, s.offboard
        wait_until(tel.health_all_ok, 6.0, "health_all_ok()")
        s.action.arm()
        off.set_attitude_rate(AttitudeRate(0.0, 0.0, 20.0, 0.7))  # deg/s, thrust
        off.start()
        wait_until(
            lambda: tel.flight_mode() == FlightMode.OFFBOARD,
            HEARTBEAT_WAIT_S,
            "flight_mode OFFBOARD",
        )
        wait_until(lambda: tel.position().relative_altitude_m > 1.0, 6.0, "relative altitude > 1 m")

        def yaw_rate_deg_s() -> float | None:
            r = math.degrees(tel.attitude_angular_velocity_body().yaw_rad_s)
            return r if abs(r - 20.0) < 1.0 else None

        rate = wait_until(yaw_rate_deg_s, 4.0, "body yaw rate 20 deg/s (ATTITUDE yawspeed)")
        # the yaw change over 1 s of simulated time, from the attitude's own stamp
        # (ATTITUDE time_boot_ms), not from the wall clock a loaded machine stretches
        e0 = tel.attitude_euler()

        def one_s_later() -> EulerAngle | None:
            e = tel.attitude_euler()
            return e if e.timestamp_us >= e0.timestamp_us + 1_000_000 else None

        e1 = wait_until(one_s_later, 5.0, "1 s of simulated time in attitude_euler().timestamp_us")
        dt_s = (e1.timestamp_us - e0.timestamp_us) / 1e6
        assert (e1.yaw_deg - e0.yaw_deg) % 360.0 == pytest.approx(20.0 * dt_s, abs=3.0), (
            e0, e1, rate
        )  # fmt: skip
        e = tel.attitude_euler()
        assert abs(e.roll_deg) < 3.0 and abs(e.pitch_deg) < 3.0


# --- 3. offboard loss -------------------------------------------------------------------


def test_offboard_loss_holds_with_critical_status_then_lands_per_com_obl_rc_act(
    sitl_process: StartSitl, tmp_path: Path
) -> None:
    """MAVSDK flies Offboard; destroying the instance cuts the setpoint stream at once.

    pymavlink then listens on the same port (only one socket can have it) and reads
    the HEARTBEATs: Offboard, then AUTO.LOITER with system_status CRITICAL, then
    COM_OBL_RC_ACT = 4 (Land). When is judged from the SITL's own log, in simulated
    time: Hold COM_OF_LOSS_T (1 s) after the last set-point it received, Land
    COM_FAIL_ACT_T (5 s) after that.
    """
    log = tmp_path / "log"
    sim: SitlProcess = sitl_process(*REALTIME, "--log-dir", str(log))
    with MavsdkSession(sim.api_port(0)) as s:
        s.wait_connected()
        tel, off = s.telemetry, s.offboard
        s.param.set_param_int("COM_OBL_RC_ACT", 4)  # Land after the failsafe Hold
        assert s.param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
        assert s.param.get_param_float("COM_FAIL_ACT_T") == pytest.approx(5.0)
        wait_until(tel.health_all_ok, 6.0, "health_all_ok()")
        s.action.arm()
        off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.7))
        off.start()
        wait_until(lambda: tel.position().relative_altitude_m > 2.0, 8.0, "relative altitude > 2 m")
        wait_until(
            lambda: tel.flight_mode() == FlightMode.OFFBOARD,
            HEARTBEAT_WAIT_S,
            "flight_mode OFFBOARD",
        )
        off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.45))
        time.sleep(0.2)
    # instance destroyed: no more SET_ATTITUDE_TARGET (nor MAVSDK heartbeats)
    t_cut = time.monotonic()

    conn = sim.pymavlink(0)
    # (custom_mode, system_status, base_mode) of each heartbeat
    beats: list[tuple[int, int, int]] = []
    deadline = t_cut + 15.0  # Land is due about 6 s after the cut
    while time.monotonic() < deadline:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)  # type: ignore[attr-defined]
        assert hb is not None, f"heartbeats stopped; got {beats}"
        beats.append((hb.custom_mode, hb.system_status, hb.base_mode))
        if hb.custom_mode == LAND:
            break
    assert all(b[2] & MAV_MODE_FLAG_SAFETY_ARMED for b in beats), beats
    # on the wire: Offboard (maybe), then Hold with CRITICAL, then Land still CRITICAL
    modes = [m for k, (m, _, _) in enumerate(beats) if k == 0 or beats[k - 1][0] != m]
    assert modes in ([OFFBOARD, LOITER, LAND], [LOITER, LAND]), beats
    assert all(st == MAV_STATE_CRITICAL for m, st, _ in beats if m in (LOITER, LAND)), beats
    conn.close()  # type: ignore[attr-defined]
    sim.connections.clear()

    # a new MAVSDK client sees the failsafe landing
    with MavsdkSession(sim.api_port(0)) as s2:
        s2.wait_connected()
        tel2 = s2.telemetry
        wait_until(lambda: tel2.flight_mode() == FlightMode.LAND, HEARTBEAT_WAIT_S, "LAND")
        wait_until(lambda: tel2.landed_state() == LandedState.LANDING, 4.0, "LANDING")
        wait_until(tel2.armed, HEARTBEAT_WAIT_S, "armed()")

    # when, in the SITL's simulated time
    sim.stop()
    received = [t for t, m in sitl_tlog(log / "vehicle0.tlog", "SET_ATTITUDE_TARGET")
                if m.get_srcSystem() != 1]  # fmt: skip
    texts = {e["text"]: round(1000 * e["t_s"]) for e in sitl_events(log)
             if e["kind"] == "statustext" and e["text"].startswith("Failsafe: ")}  # fmt: skip
    t_hold = texts["Failsafe: offboard lost, holding"]
    t_land = texts["Failsafe: offboard lost, landing"]
    t_last = max(t for t in received if t <= t_hold)
    assert 1000 < t_hold - t_last <= 1100, (t_last, t_hold)  # COM_OF_LOSS_T
    assert not [t for t in received if t_hold < t <= t_land], "set-points after the cut"
    assert 5000 <= t_land - t_hold <= 5100, (t_hold, t_land)  # COM_FAIL_ACT_T


# --- 4. params, takeoff, land -----------------------------------------------------------


def test_param_round_trips_real32_and_int32_and_takeoff_altitude(
    sitl_process: StartSitl, tmp_path: Path
) -> None:
    log = tmp_path / "log"
    sim: SitlProcess = sitl_process(*SPEEDUP2, "--log-dir", str(log))
    with MavsdkSession(sim.api_port(0)) as s:
        s.wait_connected()
        p = s.param
        assert p.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        p.set_param_float("MIS_TAKEOFF_ALT", 4.25)
        assert p.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(4.25)
        with pytest.raises(ParamError) as e:
            p.get_param_int("MIS_TAKEOFF_ALT")  # REAL32 on the wire
        assert e.value.result == ParamResult.WRONG_TYPE

        assert p.get_param_int("COM_OBL_RC_ACT") == 0  # INT32, packed bytewise (PX4)
        p.set_param_int("COM_OBL_RC_ACT", 3)
        assert p.get_param_int("COM_OBL_RC_ACT") == 3
        p.set_param_int("COM_OBL_RC_ACT", 7)
        assert p.get_param_int("COM_OBL_RC_ACT") == 7
        with pytest.raises(ParamError) as e:
            p.get_param_float("COM_OBL_RC_ACT")
        assert e.value.result == ParamResult.WRONG_TYPE
        assert p.get_param_int("MAV_SYS_ID") == 1
        assert p.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)

        # Action's takeoff altitude is MIS_TAKEOFF_ALT (checklist 4.3)
        a = s.action
        assert a.get_takeoff_altitude() == pytest.approx(4.25)
        a.set_takeoff_altitude(3.5)
        assert a.get_takeoff_altitude() == pytest.approx(3.5)
        assert p.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
        assert a.get_return_to_launch_altitude() == pytest.approx(60.0)  # RTL_RETURN_ALT

    # answered the first time (no MAVSDK retry needed): in the SITL's own log the first
    # request is answered before any other comes, in the very frame it arrived
    sim.stop()
    first: list[tuple[int, str]] = []
    for t, m in sitl_tlog(log / "vehicle0.tlog", "PARAM_REQUEST_READ", "PARAM_VALUE"):
        if m.param_id == "MIS_TAKEOFF_ALT":
            first.append((t, m.get_type()))
            if m.get_type() == "PARAM_VALUE":
                break
    assert [name for _, name in first] == ["PARAM_REQUEST_READ", "PARAM_VALUE"], first
    assert first[1][0] == first[0][0], first  # answered in the frame it arrived


def test_action_takeoff_and_land_go_through_the_landed_states(
    sitl_process: StartSitl,
) -> None:
    sim: SitlProcess = sitl_process(*SPEEDUP2)
    with MavsdkSession(sim.api_port(0)) as s:
        s.wait_connected()
        tel, a = s.telemetry, s.action
        wait_until(tel.health_all_ok, 6.0, "health_all_ok()")
        a.set_takeoff_altitude(3.0)
        landed, modes = Recorder(), Recorder()
        tel.subscribe_landed_state(landed)
        tel.subscribe_flight_mode(modes)
        wait_until(lambda: landed.values() and modes.values(), 4.0, "first landed state, mode")
        a.arm()
        a.takeoff()  # NAV_TAKEOFF, params NaN -> MIS_TAKEOFF_ALT

        def took_off() -> bool:
            return tel.flight_mode() == FlightMode.HOLD and tel.landed_state() == LandedState.IN_AIR

        wait_until(took_off, 8.0, "take-off ends in HOLD, IN_AIR")
        assert tel.position().relative_altitude_m == pytest.approx(3.0, abs=0.35)
        assert tel.in_air() and tel.armed()
        a.land()  # NAV_LAND
        wait_until(lambda: tel.flight_mode() == FlightMode.LAND, HEARTBEAT_WAIT_S, "LAND")
        wait_until(lambda: tel.landed_state() == LandedState.ON_GROUND, 10.0, "ON_GROUND")
        assert tel.position().relative_altitude_m == pytest.approx(0.0, abs=0.1)
        wait_until(lambda: not tel.armed(), 5.0, "auto-disarm (COM_DISARM_LAND 2 s simulated)")
        assert not tel.in_air()
        assert landed.changes() == [
            LandedState.ON_GROUND, LandedState.TAKING_OFF, LandedState.IN_AIR,
            LandedState.LANDING, LandedState.ON_GROUND,
        ]  # fmt: skip
        assert modes.changes() == [
            FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.HOLD, FlightMode.LAND,
        ]  # fmt: skip


# --- 5. three vehicles ------------------------------------------------------------------


def test_three_vehicles_each_port_has_its_own_system(
    sitl_process: StartSitl,
) -> None:
    sim: SitlProcess = sitl_process(*REALTIME, vehicles=3)
    for i in range(3):
        with MavsdkSession(sim.api_port(i)) as s:
            assert s.system is not None
            s.wait_connected()
            assert s.system.get_system_id() == i + 1
            time.sleep(0.3)
            assert s.mavsdk.system_count() == 1  # nobody else's traffic on vehicle i's port


def test_three_vehicles_in_one_instance_arm_one_the_others_stay_disarmed(
    sitl_process: StartSitl,
) -> None:
    """MAVSDK 4 multi-system: one instance, one connection per vehicle port, get_systems()."""
    from mavsdk.plugins.action import Action

    sim: SitlProcess = sitl_process(*REALTIME, vehicles=3)
    with MavsdkSession(*(sim.api_port(i) for i in range(3)), wait_autopilot=False) as s:
        m = s.mavsdk
        wait_until(lambda: m.system_count() == 3, 5.0, "three systems")
        systems = {sys_.get_system_id(): sys_ for sys_ in m.get_systems()}
        assert sorted(systems) == [1, 2, 3]
        for sys_ in systems.values():
            wait_until(sys_.is_connected, 3.0, f"system {sys_.get_system_id()} connected")
            assert sys_.has_autopilot() and sys_.autopilot_type() == Autopilot.PX4
        tel = {k: Telemetry(v) for k, v in systems.items()}
        act = {k: Action(v) for k, v in systems.items()}
        for k in (1, 2, 3):  # spaced 5 m east (--spacing default), each with its own home
            pos = wait_until(partial(_position, tel[k]), 2.0, f"position of {k}")
            assert pos.latitude_deg == pytest.approx(HOME_LAT, abs=1e-6)
            east = _east_m(pos.longitude_deg, HOME_LON, HOME_LAT)
            assert east == pytest.approx(5.0 * (k - 1), abs=0.05)
            assert not tel[k].armed()

        act[2].arm()
        wait_until(tel[2].armed, HEARTBEAT_WAIT_S, "system 2 armed")
        t_end = time.monotonic() + 1.5  # more than one heartbeat period of each
        while time.monotonic() < t_end:
            assert not tel[1].armed() and not tel[3].armed()
            time.sleep(0.05)
        act[2].disarm()
        wait_until(lambda: not tel[2].armed(), HEARTBEAT_WAIT_S, "system 2 disarmed")
        assert not tel[1].armed() and not tel[3].armed()
