"""Helpers shared by the bench scripts: the machine line, and process handling for SITL runs."""

from __future__ import annotations

import os
import platform
import socket
import statistics
import subprocess
import time
from collections.abc import Callable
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


def per_call_us(
    fn: Callable[[], object],
    repeats: int = 7,
    min_time_s: float = 0.2,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Median over ``repeats`` of the mean time of one call of ``fn`` [us], by ``clock``
    (``time.perf_counter``: wall; ``time.process_time``: this process's CPU). The batch
    is calibrated so that one repeat lasts about ``min_time_s``; one warm-up call first."""
    fn()
    n = 1
    while True:
        t0 = clock()
        for _ in range(n):
            fn()
        el = clock() - t0
        if el >= min_time_s / 4:
            break
        n *= 4
    n = max(1, int(n * min_time_s / max(el, 1e-9)))
    samples = []
    for _ in range(repeats):
        t0 = clock()
        for _ in range(n):
            fn()
        samples.append((clock() - t0) / n * 1e6)
    return statistics.median(samples)
