"""PX4 persona conformance against the real process (shared/reference/mavlink-checklist.md).

pymavlink on vehicle 0's API link. Rates and timeouts are measured in simulated time
(the messages' ``time_boot_ms``), so the speed-up clock is used wherever the test is
about simulated time; latency limits (100 ms) are wall time, in real time.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.sitl.conftest import SitlProcess, sitl_events, sitl_tlog
from tests.sitl.lockstep_client import (
    MASK_RATES_THRUST,
    Setpoint,
    StreamClient,
)

pytestmark = pytest.mark.sitl

SPEEDUP = ("--quiet", "--clock", "speedup", "--speedup", "4")
OFFBOARD = 0x00060000
LOITER = 0x03040000
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_UNSUPPORTED = 0, 1, 3
STANDBY, ACTIVE, CRITICAL = 3, 4, 5
NAN = float("nan")


def _client(sim: SitlProcess, i: int = 0) -> StreamClient:
    c = StreamClient(sim.pymavlink(i), sysid=i + 1)
    c.heartbeat()  # the SITL speaks first; now pymavlink can answer
    return c


def _arm_offboard(c: StreamClient, thrust: float = 0.7) -> None:
    """Arm, stream ``thrust`` level, OFFBOARD (ACCEPTED), wait for the OFFBOARD heartbeat."""
    c.stream(Setpoint(thrust))
    c.pump(sim_s=0.2)
    assert c.command(400, 1).result == MAV_RESULT_ACCEPTED
    assert c.command(176, 1, 6, 0).result == MAV_RESULT_ACCEPTED
    c.heartbeat(lambda h: h.custom_mode == OFFBOARD)


def _signed(m: object) -> bool:
    """The frame carries a signature (incompat flag 0x01), verified or not."""
    buf = m.get_msgbuf()  # type: ignore[attr-defined]
    return buf[0] == 0xFD and bool(buf[2] & 0x01)


def _alt(c: StreamClient) -> float:
    return -float(c.wait("LOCAL_POSITION_NED").z)


# --- 1. discovery ---------------------------------------------------------------------------


def test_heartbeat_fields_and_rate(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    c.pump(sim_s=6.2)
    hbs = [(t, h) for t, h in c.heartbeats if t >= 0]
    _, hb = hbs[-1]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.get_msgbuf()[0] == 0xFD and not _signed(hb)  # MAVLink 2, unsigned
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (2, 12, 3)
    assert hb.base_mode & 1 and not hb.base_mode & 128  # custom mode, disarmed
    assert hb.custom_mode == LOITER and hb.system_status == STANDBY  # PX4 boots in Hold
    times = [t for t, _ in hbs]
    span = times[-1] - times[0]
    rate = (len(times) - 1) / (span / 1000.0)
    assert 0.8 <= rate <= 1.2, f"HEARTBEAT at {rate:.2f} Hz simulated ({times})"


def _request_answer_order(c: StreamClient, cmd: int, params: tuple[float, ...]) -> float:
    """Send one request for AUTOPILOT_VERSION; assert the ACK comes before the message
    (waiting up to 5 s for both) and return the ACK's wall latency [s]."""
    t0 = time.monotonic()
    c.mav.command_long_send(1, 1, cmd, 0, *params, *[0.0] * (7 - len(params)))
    order = []
    ack_s = float("inf")
    while "AUTOPILOT_VERSION" not in order and time.monotonic() - t0 < 5.0:
        m = c.step()
        if m is not None and m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION"):
            order.append(m.get_type())
            if m.get_type() == "COMMAND_ACK":
                ack_s = time.monotonic() - t0
                assert (m.command, m.result) == (cmd, MAV_RESULT_ACCEPTED)
                assert m.get_srcComponent() == 1 and m.target_system == 255
    assert order == ["COMMAND_ACK", "AUTOPILOT_VERSION"], order
    return ack_s


def test_autopilot_version_on_request_ack_first_within_100_ms(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process("--quiet"))  # real time: the limit is wall time
    for cmd, params in ((512, (148,)), (520, (1,))):
        # every answer in order; the latency of the best of up to 5 tries (a loaded
        # machine may stall either process for longer than 0.1 s now and then)
        acks_s = []
        while len(acks_s) < 5 and min(acks_s, default=1.0) > 0.1:
            acks_s.append(_request_answer_order(c, cmd, params))
        assert min(acks_s) <= 0.1, f"ACKs after {[round(x * 1000) for x in acks_s]} ms"
    av = c.latest["AUTOPILOT_VERSION"]
    want = (
        mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mavlink2.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    )
    assert av.capabilities == want, f"{av.capabilities:#x} != {want:#x}"
    assert not av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_FTP  # no MAVLink FTP here
    # an id we cannot send: UNSUPPORTED
    assert c.command(512, 12345).result == MAV_RESULT_UNSUPPORTED


# --- 4. commands ----------------------------------------------------------------------------


def test_every_command_long_gets_exactly_one_ack(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    sent = [
        (31000, (0,)),  # unknown command
        (512, (12345,)),  # unknown message id
        (511, (30, 50000)),  # SET_MESSAGE_INTERVAL ATTITUDE 20 Hz
        (410, ()),  # GET_HOME_POSITION
        (400, (1,)),  # arm
        (400, (1,)),  # duplicate: ACKed again
        (400, (0,)),  # disarm
        (400, (0,)),  # duplicate
        (176, (1, 4, 3, NAN, NAN, NAN, NAN)),  # DO_SET_MODE Hold, NaN in unused params
    ]
    want = [3, 3, 0, 0, 0, 0, 0, 0, 0]
    for cmd, params in sent:
        p = list(params) + [0.0] * (7 - len(params))
        c.mav.command_long_send(1, 1, cmd, 0, *p)
    c.mav.command_long_send(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # another system: ignored
    c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # sentinel: arm again
    c.pump(until=lambda m: m.get_type() == "COMMAND_ACK" and len(c.acks) == len(sent) + 1)
    c.pump(sim_s=1.0)  # anything late would show up here
    got = [(a.command, a.result) for a in c.acks]
    assert got == [(cmd, r) for (cmd, _), r in zip(sent, want, strict=True)] + [(400, 0)], got
    for a in c.acks:
        assert a.get_srcSystem() == 1 and a.get_srcComponent() == 1
        assert (a.target_system, a.target_component) == (255, 0)  # the sender (pymavlink)
    assert c.heartbeat().base_mode & 128  # the other system's arm did not count; ours did


# --- 5. telemetry ---------------------------------------------------------------------------

DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GPS_RAW_INT": 10.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYS_STATUS": 5.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "ACTUATOR_OUTPUT_STATUS": 10.0,
    "SYSTEM_TIME": 1.0,
    "BATTERY_STATUS": 0.5,
    "HOME_POSITION": 0.5,
}


def _rates(c: StreamClient, sim_s: float) -> dict[str, float]:
    """Measured rate [Hz, simulated] of each type over ``sim_s`` (first to last arrival)."""
    c.keep_log = True
    c.stamped.clear()
    c.pump(sim_s=sim_s, wall_s=30.0)
    c.keep_log = False
    by: dict[str, list[int]] = {}
    for t, name in c.stamped:
        by.setdefault(name, []).append(t)
    return {
        n: (len(ts) - 1) / ((ts[-1] - ts[0]) / 1000.0)
        for n, ts in by.items()
        if len(ts) >= 3 and ts[-1] > ts[0]
    }


def test_default_rates_within_20_percent_in_simulated_time(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    rates = _rates(c, 10.0)
    bad = {
        n: round(rates.get(n, 0.0), 2)
        for n, hz in DEFAULT_RATES_HZ.items()
        if not 0.8 * hz <= rates.get(n, 0.0) <= 1.2 * hz
    }
    assert not bad, f"rates off by more than 20 %: {bad} (measured {rates})"


def test_timesync_requests_at_10_hz(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    assert 8.0 <= _rates(c, 3.0).get("TIMESYNC", 0.0) <= 12.0


def test_set_message_interval_changes_a_rate(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    assert c.command(511, 30, 50_000).result == 0  # ATTITUDE 20 Hz
    assert c.command(511, 36, 4_000).result == 0  # SERVO_OUTPUT_RAW 250 Hz
    assert c.command(511, 32, -1).result == 0  # LOCAL_POSITION_NED off
    r = _rates(c, 3.0)
    assert 16.0 <= r["ATTITUDE"] <= 24.0 and 200.0 <= r["SERVO_OUTPUT_RAW"] <= 300.0, r
    assert "LOCAL_POSITION_NED" not in r
    assert c.command(510, 30).result == 0
    assert c.wait("MESSAGE_INTERVAL").interval_us == 50_000
    assert c.command(511, 30, 0).result == 0  # back to the default
    assert 80.0 <= _rates(c, 2.0)["ATTITUDE"] <= 120.0


# --- 4.2 arming -----------------------------------------------------------------------------


def test_arm_disarm_and_kill_in_the_air(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    assert c.command(400, 1).result == 0
    t0 = c.newest_ms
    c.heartbeat(lambda h: h.base_mode & 128 and h.system_status == ACTIVE)
    assert c.newest_ms - t0 <= 1100
    assert c.command(400, 0).result == 0
    c.heartbeat(lambda h: not h.base_mode & 128)
    # take off, then try to disarm in the air: refused; 21196 kills
    assert c.command(400, 1).result == 0
    assert c.command(22, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == 0
    c.pump(until=lambda m: m.get_type() == "LOCAL_POSITION_NED" and -m.z > 2.0, wall_s=15)
    assert c.command(400, 0).result == MAV_RESULT_TEMPORARILY_REJECTED
    assert c.heartbeat().base_mode & 128
    assert c.command(400, 0, 21196).result == 0
    t_kill = c.newest_ms
    c.pump(until=lambda m: m.get_type() == "LOCAL_POSITION_NED" and -m.z < 0.2, wall_s=5)
    # free fall from 2 m takes 0.64 s; the slowest landing (0.7 m/s) would take 3 s
    assert c.newest_ms - t_kill < 1200, "kill did not drop the vehicle"
    assert not c.heartbeat().base_mode & 128


# --- 2, 3. offboard -------------------------------------------------------------------------


def test_offboard_needs_a_setpoint_stream(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    assert c.command(400, 1).result == 0
    assert c.command(176, 1, 6, 0).result == MAV_RESULT_TEMPORARILY_REJECTED
    c.stream(Setpoint(0.1))
    c.pump(sim_s=1.2)  # > 1 s of 20 Hz set-points
    ack = c.command(176, 129, 6, 0)  # armed: base mode 1 + 128 as MAVSDK sends
    assert ack.result == MAV_RESULT_ACCEPTED
    t_ack = c.newest_ms
    c.heartbeat(lambda h: h.custom_mode == OFFBOARD)
    assert c.newest_ms - t_ack <= 1100, "OFFBOARD heartbeat later than 1.1 s"


def test_attitude_target_thrust_climbs_and_body_rates_work(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    _arm_offboard(c, 0.7)
    z0 = _alt(c)
    c.pump(sim_s=2.0)
    lp = c.wait("LOCAL_POSITION_NED")
    assert -lp.z > z0 + 1.0 and lp.vz < -0.5, f"thrust 0.7 did not climb: {lp}"
    att = c.wait("ATTITUDE")
    assert abs(att.roll) < 0.05 and abs(att.pitch) < 0.05
    # body rates + thrust (mask 128): yaw at 0.5 rad/s, roll/pitch rates 0
    c.stream(Setpoint(0.6, type_mask=MASK_RATES_THRUST, body_rates_rad_s=(0.0, 0.0, 0.5)))
    c.pump(sim_s=1.0)
    att = c.wait("ATTITUDE")
    assert abs(att.yawspeed - 0.5) < 0.1, att
    assert abs(att.rollspeed) < 0.1 and abs(att.pitchspeed) < 0.1
    assert c.heartbeat().custom_mode == OFFBOARD


def _loss_after_stop(c: StreamClient) -> None:
    """Stop the stream; wait for the failsafe text and the heartbeat of Hold."""
    c.stream(None)
    n_texts = len(c.texts)
    c.pump(
        until=lambda m: any(t.startswith("Failsafe: offboard lost") for _, t in c.texts[n_texts:]),
        wall_s=10,
    )
    assert any(x.startswith("Failsafe: offboard lost") for _, x in c.texts[n_texts:])
    hb = c.heartbeat(lambda h: h.custom_mode != OFFBOARD)
    assert hb.custom_mode == LOITER and hb.system_status == CRITICAL and hb.base_mode & 128


def _losses_s(log: Path) -> list[float]:
    """From the SITL's own log (simulated time, as the firmware counts it): for each
    offboard-loss failsafe, the seconds since the last set-point it had received."""
    received = [t for t, m in sitl_tlog(log / "vehicle0.tlog", "SET_ATTITUDE_TARGET")
                if m.get_srcSystem() == 255]  # fmt: skip
    out = []
    for e in sitl_events(log):
        if e["kind"] == "statustext" and e["text"].startswith("Failsafe: offboard lost"):
            t_fs = round(1000 * e["t_s"])
            out.append((t_fs - max(t for t in received if t <= t_fs)) / 1000.0)
    return out


def test_offboard_loss_failsafe_after_com_of_loss_t(sitl_process, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    log = tmp_path / "log"
    sim = sitl_process(*SPEEDUP, "--log-dir", str(log))
    c = _client(sim)
    _arm_offboard(c, 0.65)
    c.pump(sim_s=1.0)
    _loss_after_stop(c)  # COM_OF_LOSS_T = 1 s
    # COM_OF_LOSS_T = 3 s
    c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 3.0, mavlink2.MAV_PARAM_TYPE_REAL32)
    pv = c.wait("PARAM_VALUE", lambda p: p.param_id == "COM_OF_LOSS_T")
    assert pv.param_value == 3.0
    c.stream(Setpoint(0.6))
    c.pump(sim_s=0.3)
    assert c.command(176, 129, 6, 0).result == 0  # a commanded mode clears the failsafe
    c.heartbeat(lambda h: h.custom_mode == OFFBOARD and h.system_status == ACTIVE)
    _loss_after_stop(c)
    sim.stop()
    losses = _losses_s(log)
    assert len(losses) == 2, losses
    assert 0.95 <= losses[0] <= 1.15, f"left OFFBOARD {losses[0]:.3f} s after the last set-point"
    assert 2.95 <= losses[1] <= 3.15, f"left OFFBOARD {losses[1]:.3f} s after the last set-point"


# --- params, ping, time, home, mission ------------------------------------------------------


def test_param_list_has_consistent_count_and_indices(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    c.mav.param_request_list_send(1, 1)
    seen: dict[int, object] = {}

    def done(m: object) -> bool:
        if m.get_type() == "PARAM_VALUE":
            seen[m.param_index] = m
        return bool(seen) and len(seen) >= next(iter(seen.values())).param_count

    assert c.pump(until=done, wall_s=15) is not None, f"only {len(seen)} PARAM_VALUE"
    count = next(iter(seen.values())).param_count
    assert count > 20 and sorted(seen) == list(range(count))
    assert {p.param_count for p in seen.values()} == {count}
    names = {p.param_id: p for p in seen.values()}
    assert len(names) == count
    for name in ("MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "COM_OF_LOSS_T"):
        assert names[name].param_type == mavlink2.MAV_PARAM_TYPE_REAL32
    c.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    pv = c.wait("PARAM_VALUE", lambda p: p.param_id == "COM_OF_LOSS_T")
    assert (pv.param_value, pv.param_count, pv.param_index) == (
        1.0, count, names["COM_OF_LOSS_T"].param_index
    )  # fmt: skip


def test_ping_timesync_home_and_empty_mission(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    c.mav.ping_send(123456789, 42, 0, 0)
    p = c.wait("PING")
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (123456789, 42, 255, 0)
    c.mav.timesync_send(0, 987654321)
    # the autopilot also sends its own TIMESYNC requests (tc1 = 0): wait for our reply
    ts = c.wait("TIMESYNC", lambda m: m.ts1 == 987654321)
    assert ts.tc1 > 0
    assert abs(ts.tc1 / 1e6 - c.newest_ms) < 100  # simulated ns, same clock as time_boot_ms
    for cmd, params in ((512, (242,)), (410, ())):
        assert c.command(cmd, *params).result == 0
        home = c.wait("HOME_POSITION")
        assert (home.latitude, home.longitude) == (473977420, 85455940)
        assert abs(home.altitude - 488_000) <= 1
    for mtype in (0, 1, 2):
        c.mav.mission_request_list_send(1, 1, mtype)
        mc = c.wait("MISSION_COUNT", lambda m, t=mtype: m.mission_type == t)
        assert mc.count == 0 and mc.target_system == 255


# --- collisions -----------------------------------------------------------------------------


def test_two_vehicles_too_close_report_a_collision(sitl_process, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sim = sitl_process(*SPEEDUP, "--spacing", "0.3", "--log-dir", str(tmp_path / "log"), vehicles=2)
    c = _client(sim, 0)
    c.pump(sim_s=1.0)
    sim.stop()
    # The vehicles touch from the first frame on, which may come before any client listens
    # (the world starts as soon as the ports are bound), so the wire check reads what
    # vehicle 1's link sent from its tlog rather than from a client that may have missed it.
    log = mavutil.mavlink_connection(str(tmp_path / "log" / "vehicle0.tlog"))
    sent = []
    while (m := log.recv_match(type="STATUSTEXT")) is not None:
        sent.append(m)
    log.close()
    hits = [m for m in sent if "Collision" in m.text]
    assert hits and hits[0].text == "Collision with vehicle 2"
    assert hits[0].severity == mavlink2.MAV_SEVERITY_CRITICAL
    events = [json.loads(ln) for ln in (tmp_path / "log" / "events.jsonl").read_text().splitlines()]
    coll = [e for e in events if e["kind"] == "collision"]
    assert coll and coll[0]["vehicle"] == 0 and coll[0]["other"] == 1
    assert coll[0]["distance_m"] == pytest.approx(0.3, abs=0.01)


# --- 8. signing -----------------------------------------------------------------------------

KEY = bytes(range(1, 33))


def test_signing_end_to_end(sitl_process, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    keyfile = tmp_path / "sitl.key"
    keyfile.write_text(KEY.hex() + "\n")
    sim = sitl_process(*SPEEDUP, "--signing-key", str(keyfile), "--log-dir", str(tmp_path / "log"))
    c = _client(sim)
    assert _signed(c.heartbeat()) and _signed(c.wait("ATTITUDE"))  # our output is signed
    # unsigned command: dropped, no ACK
    c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    c.pump(sim_s=1.0)
    assert not c.acks and not c.heartbeat().base_mode & 128
    # unsigned RADIO_STATUS is let through (checklist 8.6; it lands in the tlog)
    c.mav.radio_status_send(200, 190, 100, 10, 5, 0, 0)
    # signed: ACKed, and incoming frames verify with the key
    c.conn.setup_signing(KEY, sign_outgoing=True)
    ack = c.command(400, 1)
    assert ack.result == 0 and ack.get_signed() and ack.get_link_id() == 0  # verified, API link
    c.pump(sim_s=0.5)
    assert c.mav.signing.goodsig_count > 10 and c.mav.signing.badsig_count == 0
    # a replayed signed frame is dropped
    frame = c.mav.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0).pack(c.mav)
    c.conn.write(frame)
    assert c.wait("COMMAND_ACK").result == 0  # disarmed
    c.conn.write(frame)  # same timestamp again
    n = len(c.acks)
    c.pump(sim_s=1.0)
    assert len(c.acks) == n
    sim.stop()
    log = mavutil.mavlink_connection(str(tmp_path / "log" / "vehicle0.tlog"))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert "RADIO_STATUS" in types


def test_without_a_key_everything_is_unsigned(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*SPEEDUP))
    c.pump(sim_s=0.5)
    assert not any(_signed(c.latest[n]) for n in ("HEARTBEAT", "ATTITUDE", "SYS_STATUS"))
    ack = c.command(400, 1)  # an unsigned command is taken
    assert ack.result == 0 and not _signed(ack)
