"""Helpers for the companion tests: config files in a tmp folder, a companion subprocess."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"

SHORT_MISSION = """
[mission]
name = "short_steps"
description = "a short paper-like reference for tests"
[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_amsl_m = 488.0
[takeoff]
altitude_m = 3.0
climb_speed_m_s = 1.5
settle_s = 1.0
[reference]
kind = "paper"
[reference.paper]
steps = [
    { t_s = 0.0, axis = "x", delta_m = 3.0 },
    { t_s = 4.0, axis = "y", delta_m = 3.0 },
    { t_s = 8.0, axis = "z", delta_m = -2.0 },
]
step_time_s = 3.0
parabola_start_s = 11.0
parabola_length_x_m = 8.0
parabola_speed_x_m_s = 2.0
parabola_ramp_s = 2.0
hold_after_s = 1.0
[landing]
descent_speed_m_s = 1.0
handover_height_m = 1.0
"""


def fleet_toml(
    *,
    url: str = "udpin:127.0.0.1:14540",
    profile: str = "px4",
    mission: str | Path = CONFIGS / "missions" / "hover_test.toml",
    clock: str = "wall",
    lockstep: bool = False,
    extra_failsafe: str = "",
    log_dir: str | Path = "logs",
) -> str:
    """A complete, valid fleet config (absolute paths to the shipped files)."""
    return f"""
[vehicle]
name = "test0"
sysid = 1
[autopilot]
url = "{url}"
profile = "{profile}"
[thrust]
airframe = "{CONFIGS / "vehicles" / "x500_quadx.toml"}"
mapping = "max_thrust"
[control]
gains = "{CONFIGS / "gains" / "x500_quadx.toml"}"
rate_hz = 50.0
clock = "{clock}"
lockstep = {"true" if lockstep else "false"}
[mission]
file = "{mission}"
[log]
dir = "{log_dir}"
[failsafe]
telemetry_stale_s = 1.0
{extra_failsafe}
"""


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


class Companion:
    """A ``python -m companion`` subprocess; always ended by PID (see :meth:`stop`)."""

    def __init__(self, args: list[str], out_dir: Path) -> None:
        self.out_path = out_dir / "companion.out"
        self.err_path = out_dir / "companion.err"
        with self.out_path.open("wb") as fo, self.err_path.open("wb") as fe:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "companion", *args], cwd=ROOT, stdout=fo, stderr=fe
            )

    def output(self) -> str:
        return self.out_path.read_text(errors="replace") + self.err_path.read_text(errors="replace")

    def wait(self, timeout_s: float) -> int:
        """Exit status within ``timeout_s`` (the process is killed and the test fails if not)."""
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            msg = f"companion still running after {timeout_s} s:\n{self.output()}"
            raise AssertionError(msg) from None

    def wait_for_line(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no line with {text!r} within {timeout_s} s:\n{self.output()}")

    def signal(self, signum: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.proc.pid, signum)

    def stop(self) -> None:
        if self.proc.poll() is None:
            for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 3.0)):
                self.signal(sig)
                try:
                    self.proc.wait(timeout=wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue


def summary(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "summary.json").read_text())
