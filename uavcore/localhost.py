"""Loopback ports and child processes: shared by the launcher, the benchmarks and the tests."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess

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
