"""The .tlog holds every frame sent and received, in simulated time, readable by pymavlink."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sitl_sim.mavlink import SIM_EPOCH_UNIX_S
from tests.sitl_mavlink import Harness, mavutil

pytestmark = pytest.mark.sitl


def read_tlog(path: Path) -> list:
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while (m := log.recv_match()) is not None:
            out.append(m)
    finally:
        log.close()
    return out


def test_tlog_readable_with_sim_timestamps(tmp_path: Path) -> None:
    path = tmp_path / "v1.tlog"
    h = Harness(tlog_path=path)
    try:
        h.hello()
        h.command(400, 1.0)
        h.run(2.0)
        end_s = h.now_s
        sent = h.ep.counters["tx_messages"]
        received = h.ep.counters["rx_messages"]
    finally:
        h.close()
    msgs = read_tlog(path)
    types = {m.get_type() for m in msgs}
    assert {"HEARTBEAT", "ATTITUDE", "COMMAND_LONG", "COMMAND_ACK"} <= types
    assert len(msgs) == sent + received
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps)
    assert stamps[0] == pytest.approx(SIM_EPOCH_UNIX_S, abs=0.01)
    assert stamps[-1] == pytest.approx(SIM_EPOCH_UNIX_S + end_s, abs=0.01)
    from_us = [m for m in msgs if m.get_srcSystem() == 1]
    assert all(m.get_srcComponent() == 1 for m in from_us)

    dump = Path(sys.executable).with_name("mavlogdump.py")
    if dump.exists():
        out = subprocess.run(
            [sys.executable, str(dump), "--types", "COMMAND_ACK", str(path)],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
        assert "COMMAND_ACK" in out.stdout


def test_tlog_identical_across_runs(tmp_path: Path) -> None:
    blobs = []
    for run in range(2):
        path = tmp_path / f"run{run}.tlog"
        h = Harness(tlog_path=path)
        try:
            h.run(1.0)
        finally:
            h.close()
        blobs.append(path.read_bytes())
    assert blobs[0] == blobs[1] and len(blobs[0]) > 1000


def test_buffered_records_are_the_per_frame_records(tmp_path: Path) -> None:
    """Same file bytes as one timestamp + frame write per record, flushes anywhere."""
    import random
    import struct

    from sitl_sim.mavlink.tlog import BUFFER_BYTES, TlogWriter

    rng = random.Random(4)
    w = TlogWriter(tmp_path / "a.tlog")
    want = bytearray()
    epoch_us = round(SIM_EPOCH_UNIX_S * 1e6)
    now = 0.0
    for k in range(20000):
        if rng.random() < 0.3:
            now = rng.choice([now + 0.004, now + 1e-7, -1.0, 0.0, -0.0, now, 1e6 + k * 1e-6])
        frame = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60)))
        w.write(now, frame)
        want += struct.pack(">Q", epoch_us + max(0, round(now * 1e6))) + frame
        if rng.random() < 0.001:
            w.flush()
            assert (tmp_path / "a.tlog").read_bytes() == want  # readable mid-run
    assert len(want) > 2 * BUFFER_BYTES and w.frames == 20000
    w.close()
    w.write(1.0, b"late")  # after close: ignored
    assert (tmp_path / "a.tlog").read_bytes() == want
