"""MAVLink FTP against the real sitl-sim process, with pymavlink's MAVFTP client.

pymavlink's ``mavftp`` (what MethodicConfigurator and ``mavftp.py getparams`` use) reads
ArduPilot's parameters as ``@PARAM/param.pck?withdefaults=1``, as MAVProxy and Mission
Planner do (ArduPilot: libraries/GCS_MAVLink/GCS_FTP.cpp, AP_Filesystem_Param.cpp). The
PX4 persona answers the open with a NAK (PX4 1.15 has no such file), so a client can
fall back at once instead of timing out.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink.mavftp import MAVFTP, FtpError

from companion.control.gains import load_gains
from sitl_sim.firmware.params import ardupilot_specs
from tests.sitl.conftest import ROOT, SitlProcess

StartSitl = Callable[..., SitlProcess]

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


def _parm_file(path: Path) -> dict[str, float]:
    out = {}
    for line in path.read_text().splitlines():
        parts = line.replace(",", " ").split()
        if len(parts) >= 2 and not line.startswith("#"):
            out[parts[0]] = float(parts[1])
    return out


def _ftp(sim: SitlProcess) -> MAVFTP:
    conn = sim.pymavlink(0)
    conn.wait_heartbeat(timeout=10)  # type: ignore[attr-defined]
    return MAVFTP(conn, 1, 1)


def test_mavftp_getparams_from_the_ardupilot_persona(
    sitl_process: StartSitl, tmp_path: Path
) -> None:
    sim = sitl_process("--quiet", "--persona", "ardupilot")
    ftp = _ftp(sim)
    values, defaults = tmp_path / "values.parm", tmp_path / "defaults.parm"
    t0 = time.monotonic()
    ret = ftp.cmd_getparams([str(values), str(defaults)])
    assert ret.error_code == FtpError.Success
    ret = ftp.process_ftp_reply("getparams", timeout=10)
    assert ret.error_code == FtpError.Success, ret.error_code
    assert time.monotonic() - t0 < 3.0  # one burst on loopback, no retries
    got, got_defaults = _parm_file(values), _parm_file(defaults)
    specs = ardupilot_specs(load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml"))
    assert set(got) == {sp.name for sp in specs}
    for sp in specs:
        assert got[sp.name] == pytest.approx(sp.default, rel=1e-6), sp.name
        assert got_defaults[sp.name] == pytest.approx(sp.default, rel=1e-6), sp.name


def test_mavftp_open_is_refused_at_once_by_the_px4_persona(sitl_process: StartSitl) -> None:
    sim = sitl_process("--quiet")
    ftp = _ftp(sim)
    t0 = time.monotonic()
    ftp.cmd_get(["@PARAM/param.pck?withdefaults=1"], callback=lambda fh: None)
    ret = ftp.process_ftp_reply("OpenFileRO", timeout=5)
    assert ret.error_code == FtpError.FileNotFound, ret.error_code
    # the NAK comes at once; pymavlink then waits for its idle_detection_time of silence
    assert time.monotonic() - t0 < float(ftp.ftp_settings.idle_detection_time) + 1.0
