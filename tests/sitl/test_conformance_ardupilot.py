"""ArduCopter persona (``--persona ardupilot``) against the real process (checklist 6, 11).

Streams only after REQUEST_DATA_STREAM / SET_MESSAGE_INTERVAL; GUIDED_NOGPS and GUIDED;
arming after the estimator-ready delay (SIM_EKF_READY_T, 2 s simulated); thrust as a
climb-rate demand, GUID_OPTIONS = 8 collective thrust, GUID_TIMEOUT.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.sitl.conftest import SitlProcess, sitl_events, sitl_tlog
from tests.sitl.lockstep_client import Setpoint, StreamClient

pytestmark = pytest.mark.sitl

AP = ("--quiet", "--persona", "ardupilot", "--clock", "speedup", "--speedup", "4")
GUIDED, GUIDED_NOGPS, STABILIZE = 4, 20, 0
MAV_RESULT_ACCEPTED, MAV_RESULT_FAILED = 0, 4
WPNAV_SPEED_UP_M_S = 2.5


def _client(sim: SitlProcess) -> StreamClient:
    c = StreamClient(sim.pymavlink(0))
    c.heartbeat()
    return c


def _all_streams(c: StreamClient, hz: int = 50) -> None:
    c.mav.request_data_stream_send(1, 1, 0, hz, 1)
    c.wait("ATTITUDE")


def _airborne_nogps(c: StreamClient) -> None:
    """GUIDED_NOGPS, armed once the estimator is ready, climbing to about 3 m at 0.75."""
    _all_streams(c)
    assert c.command(176, 1, GUIDED_NOGPS).result == MAV_RESULT_ACCEPTED
    c.pump(until=lambda m: c.newest_ms >= 2100, wall_s=5)  # SIM_EKF_READY_T 2 s
    c.stream(Setpoint(0.5))
    assert c.command(400, 1).result == MAV_RESULT_ACCEPTED
    c.stream(Setpoint(0.75))
    c.pump(
        until=lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 3000, wall_s=10
    )


def _vz_up_m_s(c: StreamClient, sim_s: float) -> tuple[float, float]:
    """(mean climb rate [m/s], altitude change [m]) over ``sim_s`` from GLOBAL_POSITION_INT."""
    vz: list[float] = []
    alts: list[float] = []

    def take(m: object) -> bool:
        if m.get_type() == "GLOBAL_POSITION_INT":
            vz.append(-m.vz / 100.0)
            alts.append(m.relative_alt / 1000.0)
        return False

    c.pump(sim_s=sim_s, until=take, wall_s=10)
    return statistics.fmean(vz), alts[-1] - alts[0]


def test_heartbeat_only_until_streams_are_requested(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*AP))
    hb = c.heartbeat()
    assert (hb.autopilot, hb.type, hb.custom_mode, hb.base_mode) == (3, 2, STABILIZE, 81)
    c.pump(until=lambda m: len(c.heartbeats) >= 4, wall_s=3)
    assert set(c.latest) == {"HEARTBEAT"}, sorted(c.latest)
    # SET_MESSAGE_INTERVAL turns one stream on
    assert c.command(511, mavlink2.MAVLINK_MSG_ID_ATTITUDE, 100_000).result == 0
    c.pump(sim_s=1.0)
    assert set(c.latest) == {"HEARTBEAT", "COMMAND_ACK", "ATTITUDE"}, sorted(c.latest)
    # REQUEST_DATA_STREAM(ALL, 10 Hz) the rest
    c.mav.request_data_stream_send(1, 1, 0, 10, 1)
    c.keep_log = True
    c.pump(sim_s=3.0)
    n = sum(1 for t, name in c.stamped if name == "GLOBAL_POSITION_INT" and t > c.newest_ms - 2000)
    assert 16 <= n <= 24, f"{n} GLOBAL_POSITION_INT in 2 s at 10 Hz"
    assert {"SYS_STATUS", "GPS_RAW_INT", "LOCAL_POSITION_NED", "SYSTEM_TIME"} <= set(c.latest)


def test_modes_and_arming_after_the_estimator_is_ready(sitl_process, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    # the estimator gets ready later than the default 2 s (0.5 s of wall time at x4, less
    # than a loaded machine may need to connect): the first arm must come before it
    ready_ms = 8000
    params = tmp_path / "params"
    params.mkdir()
    (params / "vehicle0.json").write_text(
        json.dumps({"persona": "ardupilot", "params": {"SIM_EKF_READY_T": ready_ms / 1000}})
    )
    c = _client(sitl_process(*AP, "--param-dir", str(params)))
    _all_streams(c)
    assert c.command(400, 1).result == MAV_RESULT_FAILED  # in STABILIZE, estimator not ready
    # the ACK went out before the next ATTITUDE: the arm was judged before that one's stamp
    assert c.wait("ATTITUDE").time_boot_ms < ready_ms, "too slow to test before SIM_EKF_READY_T"
    c.mav.param_request_read_send(1, 1, b"SIM_EKF_READY_T", -1)
    assert (
        c.wait("PARAM_VALUE", lambda p: p.param_id == "SIM_EKF_READY_T").param_value
        == ready_ms / 1000
    )
    assert c.command(176, 1, GUIDED_NOGPS).result == MAV_RESULT_ACCEPTED
    c.heartbeat(lambda h: h.custom_mode == GUIDED_NOGPS)
    assert c.pump(until=lambda m: c.newest_ms >= ready_ms + 100, wall_s=15) is not None
    assert c.command(176, 1, GUIDED).result == MAV_RESULT_ACCEPTED
    hb = c.heartbeat(lambda h: h.custom_mode == GUIDED)
    assert hb.autopilot == 3 and hb.base_mode & 1
    assert c.command(400, 1).result == MAV_RESULT_ACCEPTED
    c.heartbeat(lambda h: h.base_mode & 128)


def test_guided_nogps_thrust_is_a_climb_rate(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*AP))
    _airborne_nogps(c)
    c.pump(sim_s=1.0)  # settle at the commanded rate
    vz, _ = _vz_up_m_s(c, 1.5)
    want = (0.75 - 0.5) * 2 * WPNAV_SPEED_UP_M_S  # 1.25 m/s, half of WPNAV_SPEED_UP
    assert abs(vz - want) <= 0.2 * want, f"thrust 0.75 climbs at {vz:.2f} m/s, want {want}"
    c.stream(Setpoint(0.5))
    c.pump(sim_s=1.5)
    vz, dalt = _vz_up_m_s(c, 2.0)
    assert abs(vz) < 0.1 and abs(dalt) < 0.2, (
        f"thrust 0.5 does not hold: {vz:.2f} m/s, {dalt:.2f} m"
    )


def test_guid_options_8_makes_thrust_collective(sitl_process) -> None:  # type: ignore[no-untyped-def]
    c = _client(sitl_process(*AP))
    _airborne_nogps(c)
    c.stream(Setpoint(0.5))
    c.pump(sim_s=1.0)
    c.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8, mavlink2.MAV_PARAM_TYPE_INT32)
    assert c.wait("PARAM_VALUE", lambda p: p.param_id == "GUID_OPTIONS").param_value == 8
    # as a climb rate 0.9 would ask 2.0 m/s, and no climb-rate demand exceeds WPNAV_SPEED_UP;
    # as collective thrust it accelerates beyond both
    c.stream(Setpoint(0.9))
    c.pump(sim_s=1.0)
    vz, _ = _vz_up_m_s(c, 0.5)
    assert vz > 1.2 * WPNAV_SPEED_UP_M_S, f"thrust 0.9 collective climbs at {vz:.2f} m/s"
    c.stream(Setpoint(0.1))
    c.pump(sim_s=1.0)
    v1, _ = _vz_up_m_s(c, 0.3)
    assert v1 < vz - 2.0, f"thrust 0.1 collective did not slow the climb ({vz:.2f} -> {v1:.2f})"


def test_guid_timeout_levels_and_stops_the_climb(sitl_process, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    log = tmp_path / "log"
    sim = sitl_process(*AP, "--log-dir", str(log))
    c = _client(sim)
    _airborne_nogps(c)
    c.stream(None)  # last target: climb at 1.25 m/s
    n = len(c.texts)
    c.pump(until=lambda m: any("timed out" in t for _, t in c.texts[n:]), wall_s=10)
    assert any("timed out" in t for _, t in c.texts[n:]), c.texts[n:]
    vz_before = -c.latest["GLOBAL_POSITION_INT"].vz / 100.0
    assert vz_before > 0.8  # still climbing until the timeout
    c.pump(sim_s=2.0)
    vz, _ = _vz_up_m_s(c, 1.0)
    att = c.wait("ATTITUDE")
    assert abs(vz) < 0.2 and abs(att.roll) < 0.05 and abs(att.pitch) < 0.05, (vz, att)
    assert c.heartbeat().custom_mode == GUIDED_NOGPS  # stays in the mode, holding
    # GUID_TIMEOUT 3 s counts from the target's arrival: timed from the SITL's own log
    # (simulated time), not from the client's stamps, which lag it by the link's latency
    sim.stop()
    (t_out,) = [
        round(1000 * e["t_s"]) for e in sitl_events(log) if "attitude target timed out" in e["text"]
    ]
    received = [t for t, m in sitl_tlog(log / "vehicle0.tlog", "SET_ATTITUDE_TARGET")
                if m.get_srcSystem() == 255 and t <= t_out]  # fmt: skip
    assert received, "no set-point in the tlog"
    assert 2.95 <= (t_out - received[-1]) / 1000.0 <= 3.15, (received[-1], t_out)
