"""Fixtures that start the real ``sitl-sim`` process on free loopback ports and always end it.

Usage in a test::

    def test_x(sitl_process):
        sim = sitl_process("--vehicles", "2", "--persona", "px4")
        conn = sim.pymavlink(0)         # pymavlink connection to vehicle 0's API link
        ...

Each started process gets its own ``--port-offset`` (a block of free ports), its
output goes to files in the test's tmp folder (shown on failure), and the
fixture terminates it by PID at the end of the test, killing it if it does not
exit within 5 s.

The fixture returns once the process has bound its last port, read from
``/proc/net/udp`` and the process's own file descriptors: probing by binding the port
(the fallback where /proc is missing) can take it just as the SITL binds it, which
then exits with "port in use".
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from uavcore.localhost import PortLease, stop_process, udp_port_free

ROOT = Path(__file__).resolve().parents[2]
API_LOCAL, API_REMOTE, GCS_LOCAL, GCS_REMOTE = 14580, 14540, 18570, 14550


_free = udp_port_free


_used_offsets: set[int] = set()


_leases: list[PortLease] = []


def udp_ports_bound_by(pid: int) -> set[int] | None:
    """The local UDP ports (IPv4) of the sockets process ``pid`` holds, from /proc
    without touching the ports; None where that cannot be read (no /proc: not Linux)."""
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
        table = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    inodes = set()
    for fd in fds:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for line in table:
        cols = line.split()  # sl local_address rem_address st ... uid timeout inode ...
        if len(cols) > 9 and cols[9] in inodes:
            ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def free_port_offset(n_vehicles: int) -> int:
    """A --port-offset whose every port (API, GCS, both directions) is free now, leased to
    this test process until it exits (so that test runs in parallel, and fleet
    launchers, never plan on the same block; a block is never reused in one run)."""
    for offset in range(2000 + 200 * (os.getpid() % 50), 40000, 200):
        if offset in _used_offsets:
            continue
        ports = [GCS_REMOTE + offset]
        for i in range(n_vehicles):
            ports += [API_LOCAL + offset + i, API_REMOTE + offset + i, GCS_LOCAL + offset + i]
        lease = PortLease.take(f"offset-{offset}")
        if lease is None:
            continue
        if all(_free(p) for p in ports):
            _used_offsets.add(offset)
            _leases.append(lease)
            return offset
        lease.release()
    raise RuntimeError("no free block of UDP ports on loopback")


@dataclass
class SitlProcess:
    """A running ``sitl-sim``; ports follow PX4's scheme plus ``offset``."""

    proc: subprocess.Popen[bytes]
    offset: int
    n_vehicles: int
    out_path: Path
    err_path: Path
    connections: list[object] = field(default_factory=list)

    def api_port(self, i: int) -> int:
        """The port a client listens on for vehicle i's API link (14540 + i + offset)."""
        return API_REMOTE + self.offset + i

    def gcs_port(self) -> int:
        return GCS_REMOTE + self.offset

    def pymavlink(self, i: int = 0, **kw: object) -> object:
        """A pymavlink connection listening on vehicle i's API port (closed at teardown)."""
        from pymavlink import mavutil

        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.api_port(i)}", **kw)
        self.connections.append(conn)
        return conn

    def output(self) -> str:
        return self.out_path.read_text(errors="replace") + self.err_path.read_text(errors="replace")

    def stop(self) -> int | None:
        """Terminate (SIGINT, then SIGTERM, then SIGKILL) and return the exit status."""
        for conn in self.connections:
            with contextlib.suppress(Exception):
                conn.close()  # type: ignore[attr-defined]
        self.connections.clear()
        return stop_process(self.proc)


@pytest.fixture
def sitl_process(
    tmp_path: Path, request: pytest.FixtureRequest
) -> Iterator[Callable[..., SitlProcess]]:
    """Factory: start ``sitl-sim`` with extra arguments; every process is stopped afterwards."""
    started: list[SitlProcess] = []

    def start(
        *args: str, vehicles: int = 1, wait_s: float = 90.0, ignore_sigint: bool = False
    ) -> SitlProcess:
        offset = free_port_offset(vehicles)
        k = len(started)
        out, err = tmp_path / f"sitl{k}.out", tmp_path / f"sitl{k}.err"
        cmd = [
            sys.executable, "-m", "sitl_sim.cli", "--vehicles", str(vehicles),
            "--port-offset", str(offset), *args,
        ]  # fmt: skip
        with out.open("wb") as fo, err.open("wb") as fe:
            # ignore_sigint: started as a non-interactive shell's `&` starts its children
            pre = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None
            proc = subprocess.Popen(cmd, cwd=ROOT, stdout=fo, stderr=fe, preexec_fn=pre)
        sim = SitlProcess(proc, offset, vehicles, out, err)
        started.append(sim)
        # a cold numba cache (the first start after a clone) compiles for many seconds
        # before the SITL binds anything, more on a loaded machine: wait_s is generous
        deadline = time.monotonic() + wait_s
        # the endpoints bind vehicle by vehicle, API then GCS: the last one's last port
        last = [API_LOCAL + offset + vehicles - 1]
        if "--no-gcs-link" not in args:
            last.append(GCS_LOCAL + offset + vehicles - 1)
        while True:  # ready once the last vehicle's sockets are bound
            if proc.poll() is not None:
                raise RuntimeError(f"sitl-sim exited with {proc.returncode}:\n{sim.output()}")
            bound = udp_ports_bound_by(proc.pid)
            if bound is None:  # no /proc: probe by binding (racy, see the module doc)
                if not any(_free(p) for p in last):
                    return sim
            elif bound.issuperset(last):
                return sim
            if time.monotonic() > deadline:
                raise RuntimeError(f"sitl-sim did not bind ports {last} in {wait_s} s")
            time.sleep(0.05)

    yield start
    failed = request.node.rep_call.failed if hasattr(request.node, "rep_call") else False
    for sim in started:
        sim.stop()
        if failed:
            print(f"--- sitl-sim output (offset {sim.offset}) ---\n{sim.output()}")


def sitl_tlog(path: Path, *types: str) -> list[tuple[int, Any]]:
    """(simulated time [ms], message) of every message of ``types`` (all if none) in a
    ``--log-dir`` tlog, in order: what the SITL sent and received, stamped with its own
    simulated time (read it after the process has stopped: the tlog is buffered)."""
    from pymavlink import mavutil

    from sitl_sim.mavlink.telemetry import SIM_EPOCH_UNIX_S

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    try:
        while (m := conn.recv_match(type=list(types) or None)) is not None:
            if m.get_type() != "BAD_DATA":
                out.append((round(m._timestamp * 1000.0) - SIM_EPOCH_UNIX_S * 1000, m))
    finally:
        conn.close()
    return out


def sitl_events(folder: Path) -> list[dict[str, Any]]:
    """The records of a ``--log-dir``'s events.jsonl (``t_s`` is simulated time)."""
    return [json.loads(ln) for ln in (folder / "events.jsonl").read_text().splitlines()]


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)
