"""Benchmark of the real sitl-sim process over UDP: prints figures, asserts nothing.

    .venv/bin/python bench/sitl.py          (about 1-2 minutes on 2 cores)

Prints:
- speed-up clock, ``--speedup 1000`` asked: the achieved real-time factor (from the
  SITL's own end line: simulated s / wall s of its loop, start-up excluded) for 1, 3
  and 10 vehicles on the ground, disarmed, default streams, one receiver thread
  counting the API-link messages (the SITL packs each frame's messages into one
  datagram: the receiver walks the frames by their length bytes, no parsing);
- lockstep clock: the real-time factor for 1, 3 and 10 vehicles flown by
  ``tests/sitl/lockstep_client.py`` (ONE client thread for all vehicles, one socket
  per vehicle, pymavlink parsing every message, a fixed arm / OFFBOARD / thrust and
  attitude programme of 10 simulated seconds), and the messages per wall second it
  received;
- set-point-to-PWM latency in real time: armed on the ground in OFFBOARD, a 50 Hz
  SET_ATTITUDE_TARGET stream alternates thrust 0.10 / 0.30 every 150 ms;
  SERVO_OUTPUT_RAW raised to 250 Hz (SET_MESSAGE_INTERVAL 4000 us, one per 4 ms
  attitude frame). Latency = wall time from sending the step to reading the first
  SERVO_OUTPUT_RAW whose mean M1-M4 PWM is past the midpoint of the two levels. It
  includes the wait for the next frame's poll (0-4 ms) and both UDP hops; the PWM
  is the commanded output, so no motor lag is in it.
"""

from __future__ import annotations

import re
import select
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import machine_line, wait_bound  # noqa: E402
from _common import stop as stop_process  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from tests.sitl.conftest import free_port_offset  # noqa: E402
from tests.sitl.lockstep_client import (  # noqa: E402
    LockstepClient,
    Setpoint,
    VehicleLink,
    climb_and_tilt_script,
    links_for,
)

VEHICLES = (1, 3, 10)
SPEEDUP_SIM_S = {1: 40.0, 3: 20.0, 10: 8.0}
LOCKSTEP_SIM_S = 10.0


def _start(offset: int, n: int, *args: str, quiet: bool = True) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "sitl_sim.cli", "--vehicles", str(n), "--port-offset", str(offset)]
    cmd += ["--quiet"] if quiet else []
    return subprocess.Popen(
        cmd + list(args), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def frames_in(data: bytes) -> int:
    """How many MAVLink frames one datagram holds (walked by their length bytes)."""
    count = i = 0
    while i + 3 <= len(data):
        if data[i] == 0xFD:  # MAVLink 2: 10-byte header, CRC, 13-byte signature if flagged
            i += 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif data[i] == 0xFE:  # MAVLink 1: 6-byte header, CRC
            i += 8 + data[i + 1]
        else:
            break
        count += 1
    return count


def bench_speedup(n: int) -> tuple[float, float]:
    """(achieved real-time factor, messages per wall second received) at --speedup 1000."""
    offset = free_port_offset(n)
    socks = []
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        s.bind(("127.0.0.1", 14540 + offset + i))
        s.setblocking(False)
        socks.append(s)
    count = [0]
    stop = threading.Event()

    def receive() -> None:
        while not stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                while True:
                    try:
                        data = s.recv(65535)
                    except (BlockingIOError, ConnectionRefusedError):
                        break
                    count[0] += frames_in(data)

    th = threading.Thread(target=receive, daemon=True)
    th.start()
    sim_s = SPEEDUP_SIM_S[n]
    proc = _start(offset, n, "--clock", "speedup", "--speedup", "1000", "--no-gcs-link",
                  "--duration", str(sim_s), quiet=False)  # fmt: skip
    try:
        out, _ = proc.communicate(timeout=120)
    finally:
        stop_process(proc)
        stop.set()
        th.join(timeout=2)
        for s in socks:
            s.close()
    m = re.search(r"stopped \(.*?\): ([\d.]+) s simulated in ([\d.]+) s wall", out)
    if m is None:
        raise RuntimeError(f"no end line from sitl-sim:\n{out}")
    sim, wall = float(m.group(1)), float(m.group(2))
    return sim / wall, count[0] / wall


def bench_lockstep(n: int) -> tuple[float, float]:
    """(real-time factor, messages per wall second parsed by the one client)."""
    offset = free_port_offset(n)
    proc = _start(offset, n, "--clock", "lockstep", "--no-gcs-link",
                  "--duration", str(LOCKSTEP_SIM_S))  # fmt: skip
    client = None
    try:
        wait_bound(14580 + offset + n - 1, proc)
        client = LockstepClient(links_for(offset, n), climb_and_tilt_script)
        rx0 = client.rx_messages
        t0 = time.monotonic()
        if not client.run(round(LOCKSTEP_SIM_S * 1000), wall_timeout_s=120.0):
            raise RuntimeError("lockstep run stalled")
        wall = time.monotonic() - t0
        return LOCKSTEP_SIM_S / wall, (client.rx_messages - rx0) / wall
    finally:
        if client is not None:
            client.close()
        stop_process(proc)


def bench_latency(steps: int = 60, step_s: float = 0.15) -> list[float]:
    """Set-point-to-PWM latencies [ms] in real time (see the module doc)."""
    offset = free_port_offset(1)
    proc = _start(offset, 1, "--no-gcs-link")
    link = None
    try:
        wait_bound(14580 + offset, proc)
        link = VehicleLink(14540 + offset, 14580 + offset, 1)
        mav = link.mav
        pwm_mean: list[float | None] = [None]

        def read(until_s: float, want: float | None = None, above: bool = True) -> float | None:
            """Read until ``until_s``; with ``want``, return the wall time the PWM crosses it."""
            while True:
                remaining = until_s - time.monotonic()
                if remaining <= 0:
                    return None
                ready, _, _ = select.select([link.sock], [], [], remaining)
                if not ready:
                    continue
                for m in link.read_one():
                    if m.get_type() == "SERVO_OUTPUT_RAW":
                        t = time.monotonic()
                        pwm = (m.servo1_raw + m.servo2_raw + m.servo3_raw + m.servo4_raw) / 4.0
                        pwm_mean[0] = pwm
                        if want is not None and (pwm > want if above else pwm < want):
                            return t

        def stream_for(wall_s: float, thrust: float) -> None:
            end = time.monotonic() + wall_s
            while time.monotonic() < end:
                link.setpoint(0, Setpoint(thrust))
                read(min(end, time.monotonic() + 0.02))

        stream_for(0.3, 0.1)  # the SITL now talks to us
        link.send(mav.param_set_encode(1, 1, b"COM_DISARM_PRFLT", 0.0, 9))  # no auto-disarm
        link.command(511, mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 4000)
        link.command(400, 1)
        stream_for(0.2, 0.1)
        link.command(176, 1, 6, 0)
        stream_for(0.5, 0.1)
        lo = pwm_mean[0]
        stream_for(0.5, 0.3)
        hi = pwm_mean[0]
        if lo is None or hi is None or hi - lo < 50:
            raise RuntimeError(f"thrust step not visible in PWM ({lo} -> {hi})")
        mid = (lo + hi) / 2.0
        out: list[float] = []
        thrust = 0.3
        for _ in range(steps):
            thrust = 0.1 if thrust == 0.3 else 0.3
            t_send = time.monotonic()
            link.setpoint(0, Setpoint(thrust))
            t_seen = read(t_send + 0.1, mid, above=thrust == 0.3)
            if t_seen is not None:
                out.append((t_seen - t_send) * 1000.0)
            stream_for(max(0.0, step_s - (time.monotonic() - t_send)), thrust)
        return out
    finally:
        if link is not None:
            link.close()
        stop_process(proc)


def _pct(xs: list[float], p: float) -> float:
    s = sorted(xs)
    k = min(len(s) - 1, max(0, round(p / 100.0 * (len(s) - 1))))
    return s[k]


def main() -> int:
    t_all = time.monotonic()
    print(f"machine: {machine_line()}")
    print("sitl-sim: x500_quadx, PX4 persona, physics 1 kHz, attitude 250 Hz, API link only")
    print()
    print(" clock      vehicles  sim s  real-time factor  msgs/s received  client")
    print("-" * 78)
    for n in VEHICLES:
        rtf, rate = bench_speedup(n)
        print(f" speedup    {n:>8}  {SPEEDUP_SIM_S[n]:>5.0f}  {rtf:>16.1f}  {rate:>15,.0f}  "
              "1 thread counting messages (x1000 asked, on the ground)")  # fmt: skip
    for n in VEHICLES:
        rtf, rate = bench_lockstep(n)
        print(f" lockstep   {n:>8}  {LOCKSTEP_SIM_S:>5.0f}  {rtf:>16.1f}  {rate:>15,.0f}  "
              "1 pymavlink thread, all vehicles (flying)")  # fmt: skip
    print()
    lat = bench_latency()
    print(
        f"set-point -> PWM latency (realtime, SERVO_OUTPUT_RAW at 250 Hz, {len(lat)} thrust "
        f"steps): median {statistics.median(lat):.2f} ms, p99 {_pct(lat, 99):.2f} ms, "
        f"min {min(lat):.2f} ms, max {max(lat):.2f} ms"
    )
    print(f"(whole run {time.monotonic() - t_all:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
