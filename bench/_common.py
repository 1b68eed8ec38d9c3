"""Helpers shared by the bench scripts: the machine line, and process handling for SITL runs."""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np


def machine_line() -> str:
    """CPU model, cores (usable), OS and Python/NumPy versions, for every printed table."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 0
    return (
        f"{cpu}, {os.cpu_count()} logical cores ({usable} usable); "
        f"{platform.system()} {platform.release()}; python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )


def wait_bound(port: int, proc: subprocess.Popen[Any], timeout_s: float = 20.0) -> None:
    """Return once ``proc`` has bound UDP ``port`` on loopback; raise if it exits or times out."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"process exited with {proc.returncode} before binding {port}")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return
        time.sleep(0.05)
    raise RuntimeError(f"port {port} not bound within {timeout_s} s")


def stop(proc: subprocess.Popen[Any] | None, sig: int = 15, wait_s: float = 10.0) -> None:
    """Signal a process we started (by its PID), wait bounded, then kill it."""
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(sig)
    try:
        proc.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
