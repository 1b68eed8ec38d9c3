"""Loopback ports and child processes: shared by the launcher, the benchmarks and the tests."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import tempfile
from pathlib import Path
from typing import IO

try:
    import fcntl
except ImportError:  # not on Windows: leases are then always granted
    fcntl = None  # type: ignore[assignment]

STOP_SEQUENCE = ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))
"""Signals sent to stop a child, each followed by a wait of this many seconds."""


def udp_port_free(port: int, host: str = "127.0.0.1") -> bool:
    """True when UDP ``port`` on ``host`` can be bound now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


class PortLease:
    """An exclusive claim on a block of loopback ports, between processes of this user.

    Probing that a port is free and binding it are two steps: two launchers that plan
    within the same few seconds (the SITL compiles or loads its kernels before it binds)
    would both find a block free and share it, and their vehicles would then answer each
    other's telemetry. A lease is an ``flock`` on a small file named for the block in the
    temp folder; the OS drops it when the holder exits, also on a crash or SIGKILL.
    Processes that bind ports without a lease (a ``sitl-sim`` started by hand) are still
    caught by the port probe.
    """

    def __init__(self, fh: IO[str] | None, name: str) -> None:
        self._fh = fh
        self.name = name

    @classmethod
    def take(cls, name: str) -> PortLease | None:
        """The lease called ``name``, or None when another process holds it."""
        if fcntl is None:
            return cls(None, name)
        d = Path(tempfile.gettempdir()) / f"quadswarm-ports-{os.getuid()}"
        d.mkdir(exist_ok=True)
        fh = (d / f"{name}.lock").open("a")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            return None
        return cls(fh, name)

    def release(self) -> None:
        """Give the block back (idempotent)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def free_udp_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct UDP ports on ``host`` that are free right now (the OS picks them)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def stop_process(
    proc: subprocess.Popen[bytes] | subprocess.Popen[str], first_wait_s: float | None = None
) -> int | None:
    """Stop a child by its PID: SIGINT, SIGTERM, SIGKILL, each with a bounded wait
    (``first_wait_s`` replaces the SIGINT wait); returns its exit status."""
    if proc.poll() is None:
        for k, (sig, wait_s) in enumerate(STOP_SEQUENCE):
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, sig)
            try:
                proc.wait(timeout=first_wait_s if k == 0 and first_wait_s is not None else wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
    return proc.returncode
