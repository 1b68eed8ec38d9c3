"""``sitl-sim`` user errors: one ``sitl-sim: error:`` line naming the option, the value and
what is allowed, exit 2, no traceback; and the clock options' rules (sitl_sim/cli.py).

The range table runs ``main(argv)`` in-process with the server replaced by a stub that
fails the test (a missed check must not start a world); the audit's cases run the real
``python -m sitl_sim.cli`` (bounded timeouts, free loopback ports); the two that start
the world are marked ``sitl``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from sitl_sim import cli
from tests.sitl.conftest import ROOT, SitlProcess, free_port_offset

TIMEOUT_S = 60.0
"""bound on one CLI process that should exit by itself (a cold numba cache included)"""


def _run(*args: str, module: str = "sitl_sim.cli") -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", module, "--port-offset", str(free_port_offset(1)), *args],
        capture_output=True, text=True, timeout=TIMEOUT_S, cwd=ROOT,
    )  # fmt: skip


def _one_error_line(code: int, stderr: str, *needles: str) -> str:
    assert code == 2, stderr
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("sitl-sim: error: "), stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


# --- every numeric option's range, and the clock options' rules (in-process) ------------

BAD = [
    # (arguments, what the one line must name: the option, the value, the other option)
    (["--physics-hz", "0"], ["--physics-hz", "0.0", "> 0"]),
    (["--physics-hz", "-5"], ["--physics-hz", "-5.0", "> 0"]),
    (["--physics-hz", "nan"], ["--physics-hz", "nan"]),
    (["--physics-hz", "inf"], ["--physics-hz", "inf"]),
    (["--attitude-hz", "0"], ["--attitude-hz", "0.0", "> 0"]),
    (["--attitude-hz", "-250"], ["--attitude-hz", "-250.0"]),
    (["--attitude-hz", "300"], ["--attitude-hz", "300.0", "divide --physics-hz 1000"]),
    (["--attitude-hz", "2000"], ["--attitude-hz", "2000.0", "--physics-hz"]),
    (["--physics-hz", "0", "--attitude-hz", "0"], ["--physics-hz"]),
    (["--clock", "speedup", "--speedup", "0"], ["--speedup", "0.0", "0.01..10000"]),
    (["--speedup", "-3"], ["--speedup", "-3.0", "0.01..10000"]),
    (["--speedup", "nan"], ["--speedup", "nan"]),
    (["--speedup", "1e6"], ["--speedup", "1000000.0"]),
    (["--clock", "lockstep", "--lockstep-period-ms", "0"], ["--lockstep-period-ms", "0.0"]),
    (["--clock", "lockstep", "--lockstep-period-ms", "-20"], ["--lockstep-period-ms", "1..1000"]),
    (["--clock", "lockstep", "--lockstep-period-ms", "nan"], ["--lockstep-period-ms", "nan"]),
    (["--clock", "lockstep", "--lockstep-period-ms", "2000"], ["--lockstep-period-ms", "2000"]),
    (
        ["--clock", "lockstep", "--lockstep-period-ms", "25"],
        ["--lockstep-period-ms", "25.0", "4 ms at --attitude-hz 250"],
    ),
    (
        ["--clock", "lockstep", "--attitude-hz", "1000", "--lockstep-period-ms", "2.5"],
        ["--lockstep-period-ms", "2.5", "--attitude-hz 1000"],
    ),
    (["--clock", "lockstep", "--lockstep-timeout", "0"], ["--lockstep-timeout", "0.0", "> 0"]),
    (["--clock", "lockstep", "--lockstep-timeout", "-1"], ["--lockstep-timeout", "-1.0"]),
    (["--clock", "lockstep", "--lockstep-timeout", "nan"], ["--lockstep-timeout", "nan"]),
    (["--clock", "lockstep", "--lockstep-timeout", "inf"], ["--lockstep-timeout", "inf"]),
    (["--duration", "0"], ["--duration", "0.0", "> 0"]),
    (["--duration", "-1"], ["--duration", "-1.0"]),
    (["--duration", "nan"], ["--duration", "nan"]),
    (["--duration", "inf"], ["--duration", "inf"]),
    (["--spacing", "0"], ["--spacing", "0.0", "> 0"]),
    (["--spacing", "nan"], ["--spacing", "nan"]),
    (["--vehicles", "0"], ["--vehicles", "0", "1..200"]),
    (["--vehicles", "201"], ["--vehicles", "201", "1..200"]),
    (["--port-offset", "60000"], ["--port-offset", "60000", "1..65535"]),
    (["--port-offset", "-20000"], ["--port-offset", "-20000", "1..65535"]),
    (["--api-remote-base", "0"], ["--api-remote-base", "0", "1..65535"]),
    (["--api-remote-base", "70000"], ["--api-remote-base", "70000"]),
    # an option of another clock would do nothing: an error naming both options
    (["--clock", "lockstep", "--speedup", "5"], ["--speedup", "5.0", "--clock lockstep"]),
    (["--clock", "realtime", "--speedup", "5"], ["--speedup", "5.0", "--clock realtime"]),
    (["--lockstep-timeout", "3"], ["--lockstep-timeout", "3.0", "--clock lockstep"]),
    (["--lockstep-period-ms", "40"], ["--lockstep-period-ms", "40.0", "--clock lockstep"]),
    (
        ["--clock", "speedup", "--lockstep-period-ms", "40"],
        ["--lockstep-period-ms", "--clock lockstep", "speedup"],
    ),
    (["--speedup", "5", "--lockstep-timeout", "1"], ["--lockstep-timeout", "--clock lockstep"]),
    # addresses
    (["--host", "999.1.1.1"], ["--host", "'999.1.1.1'", "IPv4"]),
    (["--host", "1.2.3.4.5"], ["--host", "'1.2.3.4.5'", "IPv4"]),
    (["--host", "::1"], ["--host", "'::1'", "IPv4"]),
]


class _NoWorld:
    def __init__(self, cfg: object) -> None:
        raise AssertionError("a bad argument got past the checks: the world was built")


@pytest.mark.parametrize(("args", "needles"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_a_bad_option_value_is_one_line_naming_it(
    args: list[str],
    needles: list[str],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr(cli, "Sitl", _NoWorld)
    code = cli.main(["--quiet", *args])
    _one_error_line(code, capsys.readouterr().err, *needles)


@pytest.mark.parametrize(
    ("args", "kind", "speedup", "period_s", "timeout_s"),
    [
        ([], "realtime", 1.0, 0.02, 5.0),
        (["--clock", "realtime"], "realtime", 1.0, 0.02, 5.0),
        (["--speedup", "5"], "speedup", 5.0, 0.02, 5.0),  # --speedup alone: the speedup clock
        (["--clock", "speedup"], "speedup", 1.0, 0.02, 5.0),
        (["--clock", "speedup", "--speedup", "5"], "speedup", 5.0, 0.02, 5.0),  # fleet run's
        (["--clock", "lockstep"], "lockstep", 1.0, 0.02, 5.0),
        (["--clock", "lockstep", "--lockstep-timeout", "1"], "lockstep", 1.0, 0.02, 1.0),
        (["--clock", "lockstep", "--lockstep-period-ms", "40"], "lockstep", 1.0, 0.04, 5.0),
    ],
)
def test_the_clock_options_that_are_accepted(
    args: list[str], kind: str, speedup: float, period_s: float, timeout_s: float
) -> None:
    clock = cli._config(cli._parser().parse_args(args)).clock
    assert (clock.kind, clock.speedup) == (kind, speedup)
    assert (clock.lockstep_period_s, clock.lockstep_timeout_s) == (period_s, timeout_s)


def test_the_fleet_launchers_arguments_are_accepted(tmp_path: Path) -> None:
    """What fleet/setup.py passes (read there, not imported: it is not this module's)."""
    start = tmp_path / "start.toml"
    start.write_text("[[vehicle]]\nnorth_m = 0.0\neast_m = 0.0\n" * 3)
    common = ["--vehicles", "3", "--port-offset", "2000", "--start", str(start),
              "--log-dir", str(tmp_path / "sitl"), "--api-remote-base", "14540",
              "--no-gcs-link", "--home", "47.397742,8.545594,488.0"]  # fmt: skip
    for extra in (
        ["--clock", "speedup", "--speedup", "5"],
        ["--clock", "lockstep", "--lockstep-timeout", "1"],
        ["--clock", "realtime"],
    ):
        cfg = cli._config(cli._parser().parse_args(common + extra))
        assert cfg.clock.kind == extra[1] and cfg.n == 3
    assert (tmp_path / "sitl").is_dir()


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "0.0.0.0"])
def test_good_hosts_pass_the_host_check(host: str) -> None:
    cli._check_host(host)


# --- the audit's cases, as the user ran them -------------------------------------------


@pytest.mark.parametrize(
    ("value", "needle"), [("0", "'--physics-hz' = 0.0"), ("-5", "'--physics-hz' = -5.0")]
)
def test_physics_hz_zero_or_negative_names_physics_hz(value: str, needle: str) -> None:
    proc = _run("--quiet", "--physics-hz", value, "--duration", "0.1")
    line = _one_error_line(proc.returncode, proc.stderr, needle, "must be a number > 0 Hz")
    assert "attitude_hz" not in line


def _log_dirs(tmp: Path) -> list[tuple[Path, str]]:
    (tmp / "a_file").write_text("x")
    dirs = [
        (tmp / "a_file", "exists and is not a folder"),
        (tmp / "a_file" / "sub", "cannot create this folder"),
    ]
    if Path("/proc/self").exists():  # Linux: /proc takes no new folders, even from root
        dirs.append((Path("/proc/x"), "cannot create this folder"))
    return dirs


@pytest.mark.parametrize("option", ["--log-dir", "--param-dir"])
def test_an_output_folder_that_cannot_be_created_is_one_line(option: str, tmp_path: Path) -> None:
    for folder, needle in _log_dirs(tmp_path):
        proc = _run("--quiet", "--speedup", "100", "--duration", "0.1", option, str(folder))
        _one_error_line(proc.returncode, proc.stderr, f"'{option}' = '{folder}'", needle)


def test_an_unknown_host_is_one_line_naming_host() -> None:
    proc = _run("--quiet", "--host", "999.1.1.1", "--duration", "0.1")
    _one_error_line(proc.returncode, proc.stderr, "'--host' = '999.1.1.1'", "IPv4 address")


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_speedup_with_another_clock_names_both(clock: str) -> None:
    proc = _run("--quiet", "--clock", clock, "--speedup", "5", "--duration", "0.5")
    _one_error_line(proc.returncode, proc.stderr, "'--speedup' = 5.0", f"--clock {clock}")


def test_python_dash_m_sitl_sim_is_the_console_script() -> None:
    proc = _run("--help", module="sitl_sim")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: sitl-sim ") and "--clock" in proc.stdout
    proc = _run("--quiet", "--physics-hz", "0", module="sitl_sim")
    _one_error_line(proc.returncode, proc.stderr, "'--physics-hz' = 0.0")


# --- the two that start the world ------------------------------------------------------


@pytest.mark.sitl
def test_speedup_alone_runs_the_speedup_clock(sitl_process: Callable[..., SitlProcess]) -> None:
    sim: SitlProcess = sitl_process("--speedup", "5", "--duration", "10", "--no-gcs-link")
    assert sim.proc.wait(timeout=TIMEOUT_S) == 0, sim.output()
    out = sim.output()
    assert "clock speedup x5;" in out, out
    assert "stopped (duration reached): 10.00 s simulated" in out, out
    # 10 s at x5 is 2 s of wall time, real time would be 10 s: the 6 s allowed leave a
    # loaded machine 4 s of stalls and still fail a real-time clock
    wall_s = float(out.split(" s simulated in ")[1].split(" s wall")[0])
    assert wall_s < 6.0, out


@pytest.mark.sitl
def test_lockstep_says_once_that_it_waits_for_its_clients(
    sitl_process: Callable[..., SitlProcess],
) -> None:
    sim: SitlProcess = sitl_process("--clock", "lockstep", "--duration", "1", vehicles=2)
    first, last = 14580 + sim.offset, 14580 + sim.offset + 1
    deadline = time.monotonic() + 20.0
    while "waiting for" not in sim.output() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # still waiting: no client; the line is not repeated
    assert sim.proc.poll() is None, sim.output()
    waits = [ln for ln in sim.output().splitlines() if "waiting for" in ln]
    assert len(waits) == 1, sim.output()
    assert waits[0].startswith("sitl-sim: lockstep: waiting for each of the 2 lockstep clients")
    assert f"first set-point (SET_ATTITUDE_TARGET) to API UDP ports {first}-{last}" in waits[0]
    assert "after 60 s of wall time" in waits[0]
