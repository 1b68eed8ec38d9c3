"""SIGINT and SIGTERM end a SITL run cleanly: the loop stops, the logs are written out and
the end line names the signal; also when the SITL was started with SIGINT ignored (as a
non-interactive shell's ``&`` starts it), where Python would otherwise keep ignoring it."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from tests.sitl.conftest import SitlProcess, sitl_tlog

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize(
    ("sig", "ignore_sigint"),
    [(signal.SIGTERM, False), (signal.SIGINT, True)],
    ids=["sigterm", "sigint_ignored_at_start"],
)
def test_a_signal_ends_the_run_with_its_logs(
    sitl_process, tmp_path: Path, sig: signal.Signals, ignore_sigint: bool
) -> None:  # type: ignore[no-untyped-def]
    log = tmp_path / "log"
    sim: SitlProcess = sitl_process("--log-dir", str(log), ignore_sigint=ignore_sigint)
    time.sleep(1.5)  # the world runs in real time meanwhile (its telemetry goes nowhere)
    os.kill(sim.proc.pid, sig)
    rc = sim.proc.wait(timeout=30)
    out = sim.output()
    assert rc == 0, out
    assert f"stopped (interrupted by {sig.name})" in out, out
    stamps = [ms for ms, _ in sitl_tlog(log / "vehicle0.tlog", "HEARTBEAT")]
    assert stamps and stamps[-1] >= 1000  # the tlog was written out, not lost in a buffer
    rows = (log / "vehicle0.csv").read_text().splitlines()
    assert len(rows) > 2
    for line in (log / "events.jsonl").read_text().splitlines():
        json.loads(line)  # complete lines only
