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
from pymavlink.mavftp import MAVFTP, FtpError, OP_OpenFileRO, OP_ReadFile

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


def _spy_requests(ftp: MAVFTP) -> list[tuple[int, int]]:
    """(seq, opcode) of every FTP request ``ftp`` sends from now on (a retransmission
    keeps its request's seq)."""
    sent: list[tuple[int, int]] = []
    mav = ftp.master.mav
    send = mav.file_transfer_protocol_send

    def spy(network: int, target_system: int, target_component: int, payload, *a, **kw):  # type: ignore[no-untyped-def]
        sent.append((payload[0] | payload[1] << 8, payload[3]))
        return send(network, target_system, target_component, payload, *a, **kw)

    mav.file_transfer_protocol_send = spy
    return sent


def test_mavftp_getparams_from_the_ardupilot_persona(
    sitl_process: StartSitl, tmp_path: Path
) -> None:
    sim = sitl_process("--quiet", "--persona", "ardupilot")
    ftp = _ftp(sim)
    # pymavlink retries after 0.5 s (1 s for the open) without an answer: with these
    # timers a retry means a lost or missing answer, not a loaded machine's stall
    # (idle detection must stay below the 5 s its session's end waits for)
    ftp.ftp_settings.retry_time = 3.0
    ftp.ftp_settings.read_retry_time = 3.5
    ftp.ftp_settings.idle_detection_time = 4.5
    sent = _spy_requests(ftp)
    values, defaults = tmp_path / "values.parm", tmp_path / "defaults.parm"
    ret = ftp.cmd_getparams([str(values), str(defaults)])
    assert ret.error_code == FtpError.Success
    ret = ftp.process_ftp_reply("getparams", timeout=20)
    assert ret.error_code == FtpError.Success, ret.error_code
    # one burst on loopback, no retries: every request sent once, no gap re-read
    seqs = [seq for seq, _ in sent]
    assert len(seqs) == len(set(seqs)) and OP_ReadFile not in {op for _, op in sent}, sent
    assert ftp.open_retries == 0 and ftp.read_retries == 0
    got, got_defaults = _parm_file(values), _parm_file(defaults)
    specs = ardupilot_specs(load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml"))
    assert set(got) == {sp.name for sp in specs}
    for sp in specs:
        assert got[sp.name] == pytest.approx(sp.default, rel=1e-6), sp.name
        assert got_defaults[sp.name] == pytest.approx(sp.default, rel=1e-6), sp.name


def test_mavftp_open_is_refused_at_once_by_the_px4_persona(sitl_process: StartSitl) -> None:
    sim = sitl_process("--quiet")
    ftp = _ftp(sim)
    # pymavlink re-sends the open after read_retry_time without an answer (1 s): 2 s
    # here, so a re-sent open means no NAK, not a loaded machine's stall; and it waits
    # for idle_detection_time of silence after the NAK (3.7 s): 2.5 s here
    ftp.ftp_settings.read_retry_time = 2.0
    ftp.ftp_settings.idle_detection_time = 2.5
    sent = _spy_requests(ftp)
    t0 = time.monotonic()
    ftp.cmd_get(["@PARAM/param.pck?withdefaults=1"], callback=lambda fh: None)
    ret = ftp.process_ftp_reply("OpenFileRO", timeout=5)
    assert ret.error_code == FtpError.FileNotFound, ret.error_code
    # the NAK answered the first open: it was not re-sent
    assert [op for _, op in sent].count(OP_OpenFileRO) == 1 and ftp.open_retries == 0, sent
    assert time.monotonic() - t0 < 2.5 + 2.5  # the idle wait, not the 5 s timeout
