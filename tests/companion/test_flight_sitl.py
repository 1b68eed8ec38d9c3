"""End to end over MAVLink: ``sitl-sim`` and ``companion --config`` as real processes.

Each test starts its own SITL on free ports (``sitl_process``) and a companion subprocess
(``companion_process``); both are ended by PID at teardown, and every wait is bounded.
Flights use the short paper-like mission of helpers.SHORT_MISSION (take-off to 3 m, three
steps, a short parabola, land: about 35 s of simulated time).
"""

from __future__ import annotations

import os
import signal
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from .helpers import ROOT, SHORT_MISSION, Companion, fleet_toml, summary, write

pytestmark = pytest.mark.sitl

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

THRESHOLDS = tomllib.loads((ROOT / "tests" / "data" / "companion_thresholds.toml").read_text())
API_LOCAL = 14580
FLIGHT_WALL_S = 120.0


def _setup(
    tmp_path: Path, url: str, profile: str = "px4", lockstep: bool = False, extra: str = ""
) -> tuple[Path, Path]:
    mission = write(tmp_path / "short.toml", SHORT_MISSION)
    cfg = write(
        tmp_path / "fleet.toml",
        fleet_toml(url=url, profile=profile, mission=mission, clock="autopilot",
                   lockstep=lockstep, extra_failsafe=extra),
    )  # fmt: skip
    return cfg, tmp_path / "run"


def _tlog(path: Path) -> list[Any]:
    conn = mavutil.mavlink_connection(str(path))
    out = []
    while (m := conn.recv_msg()) is not None:
        if m.get_type() != "BAD_DATA":
            out.append(m)
    conn.close()
    return out


def _assert_flight(run: Path, key: str) -> dict[str, Any]:
    s = summary(run)
    assert s["exit_code"] == 0, s
    names = [p["name"] for p in s["phases"]]
    for phase in ("health", "arm", "offboard", "takeoff", "mission", "land", "autoland", "done"):
        assert phase in names
    tr, lim = s["tracking"], THRESHOLDS[key]
    assert tr["samples"] > 500
    assert tr["rmse_m"] < lim["rmse_max_m"], tr
    assert tr["max_error_m"] < lim["max_error_max_m"], tr
    assert s["setpoints_rejected"] == 0
    return s


def test_px4_lockstep_flight(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--clock", "lockstep")
    cfg, run = _setup(tmp_path, f"udpout:127.0.0.1:{API_LOCAL + sim.offset}", lockstep=True)
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    assert c.wait(FLIGHT_WALL_S) == 0, c.output()
    s = _assert_flight(run, "px4_lockstep")
    assert "companion silent" not in sim.output()
    # one setpoint per 20 ms tick, stamped with the tick time, from tick 0 on
    stamps = [m.time_boot_ms for m in _tlog(run / "mavlink.tlog")
              if m.get_type() == "SET_ATTITUDE_TARGET"]  # fmt: skip
    assert stamps[0] == 0 and all(t % 20 == 0 for t in stamps)
    assert len(stamps) == len(set(stamps)) and stamps == sorted(stamps)
    assert stamps[-1] - stamps[0] == 20 * (len(stamps) - 1)  # no tick missed
    cpu = s["loop_cpu"]  # the loop's own CPU count, from its first tick (after prestream)
    assert len(stamps) - 100 <= cpu["ticks"] < len(stamps), (cpu, len(stamps))
    assert cpu["cpu_s"] > 0.0
    assert cpu["cpu_ms_per_tick"] == pytest.approx(1000.0 * cpu["cpu_s"] / cpu["ticks"], rel=2e-3)
    span_s = 0.02 * (cpu["ticks"] - 1)  # one tick per 20 ms of autopilot time, none missed
    assert cpu["cpu_ms_per_loop_s"] == pytest.approx(1000.0 * cpu["cpu_s"] / span_s, rel=1e-2)
    assert cpu["span_s"] == pytest.approx(span_s, abs=1e-3) and cpu["ticks_kept"] == 1.0


def test_ardupilot_speedup_flight(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--persona", "ardupilot", "--clock", "speedup", "--speedup", "5")
    cfg, run = _setup(tmp_path, f"udpin:127.0.0.1:{sim.api_port(0)}", profile="ardupilot")
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    assert c.wait(FLIGHT_WALL_S) == 0, c.output()
    s = _assert_flight(run, "ardupilot_speedup")
    assert s["thrust_semantics"] == "climb_rate"
    assert "GUIDED_NOGPS" in c.output()


def _gcs(sim: Any) -> Any:
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{sim.gcs_port()}", source_system=255, source_component=190
    )
    sim.connections.append(conn)
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None, "no heartbeat on the GCS link"
    return conn


def _set_param(gcs: Any, name: str, value: float, ptype: int) -> None:
    """Set a parameter over the GCS link (re-sent until its PARAM_VALUE comes, bounded)."""
    deadline = time.monotonic() + 10.0
    got = None
    while got is None and time.monotonic() < deadline:
        gcs.mav.param_set_send(1, 1, name.encode(), value, ptype)
        got = gcs.recv_match(
            type="PARAM_VALUE",
            blocking=True,
            timeout=1.0,
            condition=f"PARAM_VALUE.param_id=='{name}'",
        )
    assert got is not None and got.param_value == value, got


def _px4_speedup5(sitl_process: Callable[..., Any]) -> tuple[Any, Any]:
    """A PX4 SITL at x5 and its GCS link. COM_OF_LOSS_T 1 s would be 0.2 s of wall time,
    less than a loaded machine may stall the companion's set-point stream: 5 s (1 s of
    wall time) so that such a stall is no offboard loss (none of these tests is about it)."""
    sim = sitl_process("--clock", "speedup", "--speedup", "5")
    gcs = _gcs(sim)
    _set_param(gcs, "COM_OF_LOSS_T", 5.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    return sim, gcs


def _drain(conn: Any, wall_s: float = 3.0) -> None:
    """Read what the GCS link queued while the test waited (bounded)."""
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline and conn.recv_msg() is not None:
        pass


def test_ardupilot_collective_thrust_flight(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--persona", "ardupilot", "--clock", "speedup", "--speedup", "5")
    gcs = _gcs(sim)
    deadline = time.monotonic() + 10.0
    got = None
    while got is None and time.monotonic() < deadline:
        gcs.mav.param_set_send(1, 1, b"GUID_OPTIONS", 8.0, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
        got = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
    assert got is not None and got.param_value == 8.0
    cfg, run = _setup(tmp_path, f"udpin:127.0.0.1:{sim.api_port(0)}", profile="ardupilot")
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    assert c.wait(FLIGHT_WALL_S) == 0, c.output()
    s = _assert_flight(run, "ardupilot_thrust_speedup")
    assert s["thrust_semantics"] == "collective"


def test_sitl_killed_mid_flight_is_stale(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim, _ = _px4_speedup5(sitl_process)
    cfg, run = _setup(tmp_path, f"udpin:127.0.0.1:{sim.api_port(0)}")
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    c.wait_for_line("phase mission", 60.0)
    sim.stop()
    t0 = time.monotonic()
    assert c.wait(30.0) == 4, c.output()
    # 1 s stale limit + 3 s for the hold's ACK, twice over for a loaded machine
    assert time.monotonic() - t0 < 16.0
    s = summary(run)
    assert [f["kind"] for f in s["failsafes"]] == ["stale"]
    assert s["failsafes"][0]["action"] == "hold"
    assert "telemetry stale" in s["exit_reason"]


def test_gcs_mode_change_is_a_takeover(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim, gcs = _px4_speedup5(sitl_process)
    cfg, run = _setup(tmp_path, f"udpin:127.0.0.1:{sim.api_port(0)}",
                      extra="takeover_monitor_s = 3.0")  # fmt: skip
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    c.wait_for_line("phase mission", 60.0)
    _drain(gcs)
    gcs.mav.command_long_send(1, 1, 176, 0, 129, 4, 3, 0, 0, 0, 0)  # AUTO.LOITER
    ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=10.0)
    assert ack is not None and ack.command == 176 and ack.result == 0
    assert c.wait(20.0) == 5, c.output()
    s = summary(run)
    assert s["failsafes"][0]["kind"] == "takeover" and "AUTO.LOITER" in s["exit_reason"]
    # after the autopilot showed LOITER, the companion sent no setpoint and no mode change
    msgs = _tlog(run / "mavlink.tlog")
    hb = [(i, m.custom_mode) for i, m in enumerate(msgs)
          if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]  # fmt: skip
    offboard = next(i for i, mode in hb if mode == 0x00060000)
    first = next(i for i, mode in hb if i > offboard and mode == 0x03040000)
    after = [m.get_type() for m in msgs[first:] if m.get_srcComponent() == 191]
    assert "SET_ATTITUDE_TARGET" not in after and "COMMAND_LONG" not in after
    _drain(gcs)
    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
    assert hb is not None and hb.custom_mode == 0x03040000  # still holding: never switched back


def test_sigint_mid_flight_holds_and_exits(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim, _ = _px4_speedup5(sitl_process)
    cfg, run = _setup(tmp_path, f"udpin:127.0.0.1:{sim.api_port(0)}")
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    c.wait_for_line("phase mission", 60.0)
    c.signal(signal.SIGINT)
    assert c.wait(10.0) == 130, c.output()
    s = summary(run)
    assert s["failsafes"] == [
        {"kind": "signal", "reason": "SIGINT received", "t_s": s["failsafes"][0]["t_s"],
         "action": "hold"}
    ]  # fmt: skip
    cmds = [m for m in _tlog(run / "mavlink.tlog") if m.get_type() == "COMMAND_LONG"]
    assert (cmds[-1].command, cmds[-1].param2, cmds[-1].param3) == (176, 4.0, 3.0)
    acks = [m for m in _tlog(run / "mavlink.tlog") if m.get_type() == "COMMAND_ACK"]
    assert acks[-1].command == 176 and acks[-1].result == 0


def test_check_against_running_sitl(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process()
    cfg, run = _setup(tmp_path, f"udpin:127.0.0.1:{sim.api_port(0)}")
    c = companion_process("--config", str(cfg), "--check", "--run-dir", str(run))
    assert c.wait(30.0) == 0, c.output()
    out = c.output()
    assert "matches profile 'px4'" in out and "never armed" in out
    s = summary(run)
    assert s["check_report"]["distance_to_origin_m"] < 1.0
    sent = [m for m in _tlog(run / "mavlink.tlog") if m.get_srcComponent() == 191]
    assert not any(m.get_type() == "SET_ATTITUDE_TARGET" for m in sent)  # no setpoints
    assert not any(getattr(m, "command", 0) == 400 for m in sent)  # never arms


def test_check_ardupilot_and_profile_mismatch(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--persona", "ardupilot")
    cfg, run = _setup(tmp_path, f"udpin:127.0.0.1:{sim.api_port(0)}", profile="ardupilot")
    c = companion_process("--config", str(cfg), "--check", "--run-dir", str(run))
    assert c.wait(30.0) == 0, c.output()
    assert "climb_rate" in c.output()
    bad = write(tmp_path / "px4.toml", cfg.read_text().replace('"ardupilot"', '"px4"'))
    c2 = companion_process("--config", str(bad), "--check", "--run-dir", str(tmp_path / "r2"))
    assert c2.wait(30.0) == 3
    assert "the autopilot is ArduPilot (HEARTBEAT.autopilot 3) but the profile is 'px4'" in (
        c2.output()
    )
