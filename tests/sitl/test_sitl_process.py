"""The real sitl-sim process over MAVLink (pymavlink): start-up, CLI errors, a take-off."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tests.sitl.conftest import ROOT, SitlProcess

pytestmark = pytest.mark.sitl


def _wait(conn: object, type_: str | list[str], timeout_s: float = 5.0) -> object:
    msg = conn.recv_match(type=type_, blocking=True, timeout=timeout_s)  # type: ignore[attr-defined]
    assert msg is not None, f"no {type_} within {timeout_s} s"
    return msg


def test_three_vehicles_each_on_its_own_port_with_its_own_sysid(sitl_process) -> None:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process("--quiet", vehicles=3)
    for i in range(3):
        conn = sim.pymavlink(i)
        hb = _wait(conn, "HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (i + 1, 1)  # type: ignore[attr-defined]
        assert hb.autopilot == 12 and hb.type == 2  # type: ignore[attr-defined]


def test_take_off_and_land_flown_by_the_firmware(sitl_process) -> None:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process("--quiet", "--clock", "speedup", "--speedup", "4")
    conn = sim.pymavlink(0)
    _wait(conn, "HEARTBEAT")
    conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # type: ignore[attr-defined]
    assert _wait(conn, "COMMAND_ACK").result == 0  # type: ignore[attr-defined]
    nan = float("nan")
    conn.mav.command_long_send(1, 1, 22, 0, nan, nan, nan, nan, nan, nan, nan)  # type: ignore[attr-defined]
    assert _wait(conn, "COMMAND_ACK").result == 0  # type: ignore[attr-defined]
    deadline = time.monotonic() + 10.0
    alt = 0.0
    while time.monotonic() < deadline and alt < 2.3:
        alt = _wait(conn, "GLOBAL_POSITION_INT").relative_alt / 1000.0  # type: ignore[attr-defined]
    assert alt >= 2.3  # MIS_TAKEOFF_ALT 2.5 m
    conn.mav.command_long_send(1, 1, 21, 0, 0, 0, 0, nan, nan, nan, nan)  # type: ignore[attr-defined]
    assert _wait(conn, "COMMAND_ACK").result == 0  # type: ignore[attr-defined]
    deadline = time.monotonic() + 15.0
    armed = True
    while time.monotonic() < deadline and armed:
        hb = _wait(conn, "HEARTBEAT")
        armed = bool(hb.base_mode & 128)  # type: ignore[attr-defined]
    assert not armed  # landed and auto-disarmed


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--vehicles", "0"], "--vehicles"),
        (["--airframe", "/nonexistent.toml"], "file not found"),
        (["--home", "47.3,8.5"], "--home"),
        (["--clock", "speedup", "--speedup", "-3"], "speedup"),
        (["--vehicles", "11"], "is the GCS port"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(args: list[str], needle: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_sim.cli", "--quiet", "--port-offset", "31000", *args],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_a_port_in_use_is_a_clear_error(sitl_process) -> None:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process("--quiet")
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_sim.cli", "--quiet", "--port-offset", str(sim.offset)],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and str(14580 + sim.offset) in proc.stderr


def test_per_vehicle_start_positions_from_a_start_file(sitl_process, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from uavcore.geo import GeoPoint, ned_from_geodetic

    start = tmp_path / "start.toml"
    start.write_text(
        "[[vehicle]]\nnorth_m = 0.0\neast_m = 0.0\n"
        "[[vehicle]]\nnorth_m = 30.0\neast_m = -20.0\nyaw_deg = 90.0\n"
    )
    sim: SitlProcess = sitl_process("--quiet", "--start", str(start), vehicles=2)
    home = GeoPoint(47.397742, 8.545594, 488.0)
    conn = sim.pymavlink(1)
    gpi = _wait(conn, "GLOBAL_POSITION_INT")
    ned = ned_from_geodetic(gpi.lat / 1e7, gpi.lon / 1e7, gpi.alt / 1000.0, home)  # type: ignore[attr-defined]
    assert abs(ned[0] - 30.0) < 0.05 and abs(ned[1] + 20.0) < 0.05
    assert abs(gpi.hdg / 100.0 - 90.0) < 0.5  # type: ignore[attr-defined]
    lpn = _wait(conn, "LOCAL_POSITION_NED")
    assert abs(lpn.x) < 0.01 and abs(lpn.y) < 0.01  # type: ignore[attr-defined]  # relative to its own home


def test_a_start_file_with_the_wrong_count_is_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]
    start = tmp_path / "start.toml"
    start.write_text("[[vehicle]]\nnorth_m = 0.0\neast_m = 0.0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "sitl_sim.cli", "-q", "--vehicles", "2", "--start", str(start),
         "--port-offset", "31400"],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert str(start) in proc.stderr and "vehicle" in proc.stderr
