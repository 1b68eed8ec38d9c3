"""The MAVSDK link backend (``[autopilot] backend = "mavsdk"``, PX4 profile).

Unit tests: URL translation to MAVSDK's forms, the config rules (PX4 only, wall clock
only), flight-mode and result mappings, the setpoint conversion. SITL tests (``sitl``):
``sitl-sim`` in real time (MAVSDK's timeouts and setpoint resends are on the wall clock)
and ``companion --config`` as real processes, every wait bounded: a full flight of the
short mission of helpers.SHORT_MISSION, ``--check``, and the failsafes (GCS takeover,
SIGINT, SITL killed).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mavsdk.plugins.action import ActionResult
from mavsdk.plugins.offboard import OffboardResult
from mavsdk.plugins.telemetry import FlightMode

from companion.config import load_config, mavsdk_url
from companion.link.api import AttitudeCommand, CommandResult
from companion.link.mavsdk_link import (
    MavsdkLink,
    attitude_of,
    command_result_of,
    px4_custom_mode_of,
)
from companion.link.profiles import PX4
from uavcore.rotation import quat_from_euler_zyx
from uavcore.schema import ConfigError

from .helpers import SHORT_MISSION, Companion, fleet_toml, summary, write

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

MAVSDK_RMSE_MAX_M = 0.13
"""Tracking RMSE limit of the realtime MAVSDK flight (mission phase, 3-D). Measured 0.065 m
(max error 0.143 m) on 2026-12-15, 2-core machine, sitl-sim --clock realtime; the same as
the pymavlink lockstep flight (0.065 m): MAVSDK adds no visible delay. Loosened x2, like
tests/data/companion_thresholds.toml."""
MAVSDK_MAX_ERROR_MAX_M = 0.45
"""The largest single error of a real-time flight depends on the shared VM's scheduling:
0.143 m typically, 0.303 m once in six fresh-clone CI runs (RMSE 0.067 m in that run,
normal): a late tick or two. The RMSE bound above is the tracking check; this one catches
a diverging flight."""
"""Max 3-D error limit of the same flight (measured 0.143 m, x2)."""
FLIGHT_WALL_S = 120.0
"""Bound of the realtime flight (measured 39 s: 8.5 s take-off, 18 s mission, 12 s landing)."""


def _short_mission(tmp_path: Path) -> Path:
    return write(tmp_path / "short.toml", SHORT_MISSION)


def _mavsdk_toml(url: str, mission: str | Path, **kw: Any) -> str:
    text = fleet_toml(url=url, mission=mission, **kw)
    return text.replace('profile = "px4"\n', 'profile = "px4"\nbackend = "mavsdk"\n')


# --- unit tests -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("url", "baud", "expected"),
    [
        ("udpin:127.0.0.1:14540", 921600, "udpin://127.0.0.1:14540"),
        ("udpin:0.0.0.0:14541", 921600, "udpin://0.0.0.0:14541"),
        ("udpout:127.0.0.1:14580", 921600, "udpout://127.0.0.1:14580"),
        ("tcp:localhost:5760", 921600, "tcpout://localhost:5760"),
        ("/dev/ttyAMA0", 921600, "serial:///dev/ttyAMA0:921600"),
        ("/dev/serial/by-id/usb-PX4", 57600, "serial:///dev/serial/by-id/usb-PX4:57600"),
        ("COM3", 115200, "serial://COM3:115200"),
    ],
)
def test_mavsdk_url_forms(url: str, baud: int, expected: str) -> None:
    assert mavsdk_url(url, baud) == expected


def test_mavsdk_url_rejects_what_the_config_rejects() -> None:
    with pytest.raises(ValueError, match="expected"):
        mavsdk_url("udp://:14540")


def test_backend_defaults_to_pymavlink(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path / "fleet.toml", fleet_toml()))
    assert cfg.spec.autopilot.backend == "pymavlink"


def test_mavsdk_backend_loads_with_px4_and_wall_clock(tmp_path: Path) -> None:
    text = _mavsdk_toml("udpin:127.0.0.1:14540", _short_mission(tmp_path))
    cfg = load_config(write(tmp_path / "fleet.toml", text))
    assert cfg.spec.autopilot.backend == "mavsdk"


def test_mavsdk_with_ardupilot_is_a_config_error(tmp_path: Path) -> None:
    text = _mavsdk_toml("udpin:127.0.0.1:14540", _short_mission(tmp_path))
    p = write(tmp_path / "fleet.toml", text.replace('profile = "px4"', 'profile = "ardupilot"'))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert "autopilot.backend" in msg and "'mavsdk'" in msg and "PX4 only" in msg


@pytest.mark.parametrize("lockstep", [False, True])
def test_mavsdk_needs_the_wall_clock(tmp_path: Path, lockstep: bool) -> None:
    text = _mavsdk_toml("udpout:127.0.0.1:14580", _short_mission(tmp_path),
                        clock="autopilot", lockstep=lockstep)  # fmt: skip
    with pytest.raises(ConfigError) as e:
        load_config(write(tmp_path / "fleet.toml", text))
    assert "control.clock" in str(e.value) and "clock = 'wall'" in str(e.value)


def test_unknown_backend_is_a_config_error(tmp_path: Path) -> None:
    text = fleet_toml().replace('profile = "px4"\n', 'profile = "px4"\nbackend = "grpc"\n')
    with pytest.raises(ConfigError) as e:
        load_config(write(tmp_path / "fleet.toml", text))
    assert "autopilot.backend" in str(e.value)


def test_flight_modes_map_to_the_px4_profile() -> None:
    assert PX4.is_offboard(px4_custom_mode_of(FlightMode.OFFBOARD))
    assert PX4.is_mode(px4_custom_mode_of(FlightMode.HOLD), PX4.hold_mode)
    assert PX4.is_mode(px4_custom_mode_of(FlightMode.LAND), PX4.land_mode)
    assert PX4.mode_name(px4_custom_mode_of(FlightMode.POSCTL)) == "POSCTL"
    assert PX4.mode_name(px4_custom_mode_of(FlightMode.RETURN_TO_LAUNCH)) == "AUTO.RTL"
    for mode in FlightMode:  # only OFFBOARD counts as ours (anything else is a takeover)
        assert PX4.is_offboard(px4_custom_mode_of(mode)) == (mode is FlightMode.OFFBOARD)


def test_results_map_to_command_results() -> None:
    assert command_result_of(ActionResult.SUCCESS) is CommandResult.ACCEPTED
    assert command_result_of(ActionResult.COMMAND_DENIED) is CommandResult.DENIED
    assert command_result_of(ActionResult.TIMEOUT) is CommandResult.TIMEOUT
    assert command_result_of(ActionResult.NO_SYSTEM) is CommandResult.FAILED
    assert command_result_of(OffboardResult.SUCCESS) is CommandResult.ACCEPTED
    assert command_result_of(OffboardResult.NO_SETPOINT_SET) is CommandResult.TEMPORARILY_REJECTED
    assert command_result_of(None) is CommandResult.FAILED


@pytest.mark.parametrize(
    "euler_deg", [(0.0, 0.0, 0.0), (10.0, -5.0, 30.0), (-25.0, 20.0, 179.0), (3.0, 4.0, -120.0)]
)
def test_setpoint_quaternion_survives_mavsdk_euler_angles(
    euler_deg: tuple[float, float, float],
) -> None:
    q = quat_from_euler_zyx(*np.radians(euler_deg))
    att = attitude_of(AttitudeCommand(0, q, 0.42))
    assert att.thrust_value == pytest.approx(0.42)
    back = quat_from_euler_zyx(*np.radians([att.roll_deg, att.pitch_deg, att.yaw_deg]))
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-12  # MAVSDK rebuilds Z-Y-X


def test_bad_connection_is_a_connection_error(tmp_path: Path) -> None:
    link = MavsdkLink("serial:///dev/ttyDOESNOTEXIST:921600", 1, PX4, log_dir=tmp_path)
    with pytest.raises(ConnectionError, match="CONNECTION_ERROR"):
        link.connect()
    link.close()  # idempotent after a failed connect
    assert link.arm().result(timeout=1.0) is CommandResult.FAILED  # no system: resolved at once


# --- SITL -----------------------------------------------------------------------------------


def _setup(tmp_path: Path, sim: Any, extra: str = "") -> tuple[Path, Path]:
    cfg = write(
        tmp_path / "fleet.toml",
        _mavsdk_toml(f"udpin:127.0.0.1:{sim.api_port(0)}", _short_mission(tmp_path),
                     extra_failsafe=extra),
    )  # fmt: skip
    return cfg, tmp_path / "run"


def _gcs(sim: Any) -> Any:
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{sim.gcs_port()}", source_system=255, source_component=190
    )
    sim.connections.append(conn)
    assert conn.wait_heartbeat(timeout=10) is not None, "no heartbeat on the GCS link"
    return conn


def _mode_after(gcs: Any, wall_s: float = 5.0) -> int | None:
    """custom_mode of the newest autopilot HEARTBEAT on the GCS link, reading ``wall_s``."""
    deadline, mode = time.monotonic() + wall_s, None
    while time.monotonic() < deadline:
        m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcComponent() == 1:
            mode = int(m.custom_mode)
    return mode


@pytest.mark.sitl
def test_mavsdk_flight_realtime(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--clock", "realtime")
    cfg, run = _setup(tmp_path, sim)
    t0 = time.monotonic()
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    assert c.wait(FLIGHT_WALL_S) == 0, c.output()
    wall_s = time.monotonic() - t0
    s = summary(run)
    assert s["exit_code"] == 0 and s["backend"] == "mavsdk", s
    names = [p["name"] for p in s["phases"]]
    for phase in ("health", "prestream", "arm", "offboard", "takeoff", "mission", "land",
                  "autoland", "done"):  # fmt: skip
        assert phase in names
    tr = s["tracking"]
    assert tr["samples"] > 500  # 18 s of mission at 50 Hz = 900
    assert tr["rmse_m"] < MAVSDK_RMSE_MAX_M, tr
    assert tr["max_error_m"] < MAVSDK_MAX_ERROR_MAX_M, tr
    assert s["setpoints_rejected"] == 0 and s["setpoints_sent"] > 1000
    assert "in OFFBOARD" in c.output() and "landed and disarmed" in c.output()
    assert not (run / "mavlink.tlog").exists()
    incoming = (run / "mavlink_in.jsonl").read_text().splitlines()
    assert len(incoming) > 1000 and any('"GLOBAL_POSITION_INT"' in m for m in incoming[:500])
    print(f"mavsdk flight: rmse {tr['rmse_m']:.3f} m, max {tr['max_error_m']:.3f} m, "
          f"wall {wall_s:.1f} s")  # fmt: skip


@pytest.mark.sitl
def test_mavsdk_check(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--clock", "realtime")
    cfg, run = _setup(tmp_path, sim)
    c = companion_process("--config", str(cfg), "--check", "--run-dir", str(run))
    assert c.wait(30.0) == 0, c.output()
    assert "matches profile 'px4'" in c.output() and "never armed" in c.output()
    s = summary(run)
    assert s["check_report"]["distance_to_origin_m"] < 1.0 and s["setpoints_sent"] == 0


@pytest.mark.sitl
def test_mavsdk_gcs_mode_change_is_a_takeover(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--clock", "realtime")
    gcs = _gcs(sim)
    cfg, run = _setup(tmp_path, sim, extra="takeover_monitor_s = 3.0")
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    c.wait_for_line("phase mission", 60.0)
    gcs.mav.command_long_send(1, 1, 176, 0, 129, 4, 3, 0, 0, 0, 0)  # AUTO.LOITER
    assert c.wait(20.0) == 5, c.output()
    s = summary(run)
    assert s["failsafes"][0]["kind"] == "takeover" and "AUTO.LOITER" in s["exit_reason"]
    assert _mode_after(gcs) == PX4.hold_mode  # never switched back to OFFBOARD


@pytest.mark.sitl
def test_mavsdk_sigint_holds(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--clock", "realtime")
    gcs = _gcs(sim)
    cfg, run = _setup(tmp_path, sim)
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    c.wait_for_line("phase mission", 60.0)
    c.signal(signal.SIGINT)
    assert c.wait(10.0) == 130, c.output()
    s = summary(run)
    assert [(f["kind"], f["action"]) for f in s["failsafes"]] == [("signal", "hold")]
    assert "hold: ACCEPTED" in c.output()
    assert _mode_after(gcs) == PX4.hold_mode


@pytest.mark.sitl
def test_mavsdk_sitl_killed_is_stale(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--clock", "realtime")
    cfg, run = _setup(tmp_path, sim)
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    c.wait_for_line("phase mission", 60.0)
    sim.stop()
    t0 = time.monotonic()
    assert c.wait(30.0) == 4, c.output()
    # 1 s stale limit + at most 3 s for the hold's answer, twice over for a loaded machine
    assert time.monotonic() - t0 < 16.0
    s = summary(run)
    assert [(f["kind"], f["action"]) for f in s["failsafes"]] == [("stale", "hold")]
