"""The real sitl-sim process driven by MAVProxy (the console ground station) on its GCS link.

A field engineer's session, typed into ``mavproxy.py`` over its stdin, with the
vehicle's own ground truth (the SITL's ``vehicle0.csv``) checked afterwards:
connect, fetch the parameters and read one, GUIDED, arm, ``takeoff 10``, land.

How MAVProxy is driven (1.8.75): ``--cmd`` runs its commands at start-up, before the
link has seen a HEARTBEAT (no vehicle, mode names or parameters yet: "mode GUIDED"
then does nothing useful), and ``--non-interactive`` does not read stdin at all. So
MAVProxy runs interactively with stdin a pipe, and each command is sent once the
output shows that the previous one took effect (every wait is bounded). Its console
prints a prompt without a newline, so lines can start with e.g. ``GUIDED> ``.

What MAVProxy showed against the SITL before the fixes (each now has a focused test):
"FTP: request timed out" after ~12 s (it fetches parameters as ``@PARAM/param.pck``
over MAVLink FTP first; tests/sitl_mavlink/test_ftp.py), "fence breach" (the ArduPilot
SYS_STATUS lacked the geofence health bit; test_sys_status_geofence.py) and "Arming
checks disabled" (no ARMING_CHECK parameter; tests/sitl_firmware/test_arming_check.py).

MAVProxy quirks that are not the SITL's (a real autopilot shows them too):
- it asks for the ArduPilot streams (REQUEST_DATA_STREAM) at start-up only if the
  vehicle is already known, and otherwise every 15 s; ArduCopter streams nothing until
  asked (its SRn_* defaults are 0), so the engineer types ``set streamrate 10``;
- with PX4, ``mode NAME`` fails ("required argument is not a float": MAVProxy passes
  pymavlink's px4_map tuple to set_mode), and ``takeoff 10`` sends param7 = 10 m,
  which PX4 reads as AMSL; the PX4 flight therefore uses ``long`` commands, with
  param7 NaN (MIS_TAKEOFF_ALT), as MAVSDK does; PX4 never sets the SYS_STATUS geofence
  bits either, so MAVProxy says "fence breach" with a real PX4 too (not checked here).

The terrain module is left out of MAVProxy's default modules: it starts an SRTM
file-list download from the internet when it loads, and these tests stay on loopback.
MAVProxy must be installed (``python3 tasks.py test`` installs it, console core only,
tasks.py MAVPROXY_PINS); without it the tests fail, they do not skip.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from companion.control.gains import load_gains
from sitl_sim.firmware.params import ardupilot_specs, px4_specs
from tests.sitl.conftest import ROOT, SitlProcess
from uavcore.localhost import stop_process

StartSitl = Callable[..., SitlProcess]

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(120)]

MAVPROXY_MODULES = (
    "log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,"
    "misc,cmdlong,battery,output,adsb,layout"
)
"""MAVProxy 1.8.75's --default-modules without terrain (see the module doc)."""
ARMED = r"(?<![A-Z])ARMED\b"
GAINS = ROOT / "configs" / "gains" / "x500_quadx.toml"  # the SITL's default airframe
DISARMED = r"\bDISARMED\b"


def _mavproxy_script() -> Path:
    if importlib.util.find_spec("MAVProxy") is None:
        pytest.fail(
            "MAVProxy is not installed in this Python: `python3 tasks.py test` installs it "
            "(pip install --no-deps, see MAVPROXY_PINS in tasks.py)"
        )
    script = Path(sys.executable).with_name("mavproxy.py")
    if not script.exists():
        pytest.fail(f"MAVProxy is importable but {script} is missing")
    return script


class Mavproxy:
    """``mavproxy.py`` as a child process: stdin for commands, stdout read by a thread."""

    def __init__(self, gcs_port: int, workdir: Path) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, HOME=str(workdir), PYTHONUNBUFFERED="1")  # no ~/.mavproxy
        cmd = [
            sys.executable, str(_mavproxy_script()),
            f"--master=udpin:127.0.0.1:{gcs_port}",
            f"--state-basedir={workdir}",
            f"--default-modules={MAVPROXY_MODULES}",
        ]  # fmt: skip
        self.proc = subprocess.Popen(
            cmd,
            cwd=workdir,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
        )
        self.t0 = time.monotonic()
        self.lines: list[tuple[float, str]] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append((time.monotonic() - self.t0, line.rstrip("\n")))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def transcript(self) -> str:
        with self._cond:
            return "\n".join(f"{t:6.2f} {text}" for t, text in self.lines)

    def mark(self) -> int:
        with self._cond:
            return len(self.lines)

    def send(self, command: str) -> int:
        """Type ``command``; returns the output position before it (for ``expect``)."""
        at = self.mark()
        with self._cond:
            self.lines.append((time.monotonic() - self.t0, f">>> {command}"))
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return at

    def expect(self, pattern: str, timeout_s: float, since: int = 0) -> re.Match[str]:
        """The first output line from ``since`` on matching ``pattern`` (wait at most
        ``timeout_s`` wall seconds; fail with the transcript)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            i = since
            while True:
                while i < len(self.lines):
                    text = self.lines[i][1]
                    i += 1
                    if text.startswith(">>> "):
                        continue
                    m = rx.search(text)
                    if m:
                        return m
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    break
                self._cond.wait(min(left, 0.2))
        pytest.fail(f"MAVProxy: no {pattern!r} within {timeout_s} s\n{self.transcript()}")

    def relative_alt_m(self) -> float:
        """``status GLOBAL_POSITION_INT``: the last one MAVProxy got, relative_alt [m]."""
        at = self.send("status GLOBAL_POSITION_INT")
        m = self.expect(r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)", 5.0, since=at)
        return int(m.group(1)) / 1000.0

    def climb_to(self, alt_m: float, timeout_s: float) -> float:
        deadline = time.monotonic() + timeout_s
        alt = self.relative_alt_m()
        while alt < alt_m and time.monotonic() < deadline:
            time.sleep(0.25)
            alt = self.relative_alt_m()
        assert alt >= alt_m, f"relative_alt {alt:.2f} m < {alt_m} m\n{self.transcript()}"
        return alt

    def stop(self) -> int | None:
        """End of input makes MAVProxy exit; then SIGINT/SIGTERM/SIGKILL by PID."""
        with contextlib.suppress(OSError):
            if self.proc.stdin is not None and not self.proc.stdin.closed:
                self.proc.stdin.close()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5.0)
        rc = stop_process(self.proc)
        self._reader.join(timeout=2.0)
        return rc


def _ground_truth(log_dir: Path) -> list[dict[str, str]]:
    with (log_dir / "vehicle0.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _flew_to_10_m_and_back(log_dir: Path, modes_seen: tuple[str, ...]) -> list[str]:
    """From the SITL's own ground truth: the vehicle climbed to ~10 m, went through
    ``modes_seen`` and ended disarmed on the ground; returns the mode of every row."""
    rows = _ground_truth(log_dir)
    heights = [-float(r["down_m"]) for r in rows]
    modes = [r["mode"] for r in rows]
    assert 9.5 <= max(heights) <= 10.8, max(heights)
    for mode in modes_seen:
        assert mode in modes, sorted(set(modes))
    assert rows[-1]["armed"] == "0" and heights[-1] < 0.2, rows[-1]
    return modes


def _check_clean(mp: Mavproxy) -> None:
    text = mp.transcript()
    assert "FTP: request timed out" not in text, text
    assert "Traceback" not in text, text


def test_mavproxy_flies_the_ardupilot_persona(sitl_process: StartSitl, tmp_path: Path) -> None:
    log_dir = tmp_path / "sitl"
    sim = sitl_process(
        "--quiet", "--persona", "ardupilot", "--clock", "speedup", "--speedup", "4",
        "--log-dir", str(log_dir),
    )  # fmt: skip
    mp = Mavproxy(sim.gcs_port(), tmp_path / "mavproxy")
    try:
        mp.expect(r"Detected vehicle 1:1 on link 0", 15.0)
        mp.expect(r"Mode STABILIZE", 5.0)  # ArduCopter boots in STABILIZE
        # parameters over MAVLink FTP (@PARAM/param.pck), as from a real ArduPilot
        n = int(mp.expect(r"Received (\d+) parameters \(ftp\)", 10.0).group(1))
        assert n == len(ardupilot_specs(load_gains(GAINS)))  # the whole table
        at = mp.send("param show SYSID_THISMAV")
        mp.expect(r"SYSID_THISMAV\s+1\b", 5.0, since=at)
        mp.send("set streamrate 10")
        # GPS_RAW_INT: the streams are on. From the start of the transcript: MAVProxy may
        # have asked for them (and printed this) before the command above
        mp.expect(r"GPS lock at", 5.0)

        at = mp.send("mode GUIDED")
        mp.expect(r"DO_SET_MODE: ACCEPTED", 5.0, since=at)
        mp.expect(r"Mode GUIDED", 5.0, since=at)  # the next HEARTBEAT
        at = mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5.0, since=at)
        mp.expect(ARMED, 5.0, since=at)
        at = mp.send("takeoff 10")
        mp.expect(r"NAV_TAKEOFF: ACCEPTED", 5.0, since=at)
        alt = mp.climb_to(9.5, 15.0)
        assert alt < 11.0

        at = mp.send("mode LAND")
        mp.expect(r"DO_SET_MODE: ACCEPTED", 5.0, since=at)
        mp.expect(r"Mode LAND", 5.0, since=at)
        mp.expect(DISARMED, 30.0, since=at)  # LAND disarms once landed
        _check_clean(mp)
        text = mp.transcript()
        assert "fence breach" not in text, text  # the geofence health bit
        assert "Arming checks disabled" not in text, text  # ARMING_CHECK = 1
        assert (tmp_path / "mavproxy" / "mav.tlog").stat().st_size > 10_000
    finally:
        mp.stop()
        sim.stop()

    modes = _flew_to_10_m_and_back(log_dir, ("STABILIZE", "GUIDED", "LAND"))
    assert modes.index("GUIDED") < modes.index("LAND")


def test_mavproxy_flies_the_px4_persona(sitl_process: StartSitl, tmp_path: Path) -> None:
    log_dir = tmp_path / "sitl"
    sim = sitl_process(
        "--quiet", "--clock", "speedup", "--speedup", "2", "--log-dir", str(log_dir),
    )  # fmt: skip
    mp = Mavproxy(sim.gcs_port(), tmp_path / "mavproxy")
    try:
        mp.expect(r"Detected vehicle 1:1 on link 0", 15.0)
        mp.expect(r"Mode LOITER", 5.0)  # PX4 boots in Hold (AUTO.LOITER)
        # the FTP open is NAKed at once (PX4 has no @PARAM file), so MAVProxy falls back to
        # PARAM_REQUEST_LIST without its ~12 s of retries
        n = int(mp.expect(r"Received (\d+) parameters$", 8.0).group(1))
        assert n == len(px4_specs(load_gains(GAINS)))
        at = mp.send("param show MAV_SYS_ID")
        mp.expect(r"MAV_SYS_ID\s+1\b", 5.0, since=at)
        at = mp.send("param set MIS_TAKEOFF_ALT 10")
        deadline = time.monotonic() + 5.0
        while True:  # the PARAM_VALUE echo updates MAVProxy's copy
            at = mp.send("param show MIS_TAKEOFF_ALT")
            m = mp.expect(r"MIS_TAKEOFF_ALT\s+(\S+)", 5.0, since=at)
            if float(m.group(1)) == 10.0 or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert float(m.group(1)) == 10.0

        at = mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 5.0, since=at)
        mp.expect(ARMED, 5.0, since=at)
        at = mp.send("long NAV_TAKEOFF 0 0 0 nan nan nan nan")
        mp.expect(r"NAV_TAKEOFF: ACCEPTED", 5.0, since=at)
        mp.expect(r"Mode TAKEOFF", 5.0, since=at)
        alt = mp.climb_to(9.5, 15.0)
        assert alt < 11.0
        mp.expect(r"Mode LOITER", 10.0, since=at)  # take-off done: Hold

        at = mp.send("long NAV_LAND 0 0 0 nan nan nan nan")
        mp.expect(r"NAV_LAND: ACCEPTED", 5.0, since=at)
        mp.expect(r"Mode LAND", 5.0, since=at)
        mp.expect(DISARMED, 30.0, since=at)  # COM_DISARM_LAND after landing
        _check_clean(mp)
    finally:
        mp.stop()
        sim.stop()

    _flew_to_10_m_and_back(log_dir, ("AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.LAND"))
