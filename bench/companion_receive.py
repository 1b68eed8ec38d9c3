"""Benchmark of the companion's autopilot-link receive and send path, in process.

    .venv/bin/python bench/companion_receive.py      (about 20 s)

Prints figures, asserts nothing. A synthetic lockstep telemetry stream stands in for
the SITL: PX4's onboard stream rates (``sitl_sim.mavlink.streams.PX4_ONBOARD_RATES_HZ``)
scheduled on 250 Hz firmware frames, one datagram per 20 ms control tick holding the
messages of the tick's 5 frames (about 5.9 packets per datagram, as in the paper run).
A :class:`companion.link.pymavlink_link.PymavlinkLink` with its tlog on (a temporary
file) takes the datagrams from a stand-in for pymavlink's ``mavudp`` (no sockets: one
datagram per ``recv``, then one empty read, as a lockstep link) through
:class:`companion.runtime.clock.AutopilotTicker`, as the flight loop does.

Figures, in CPU microseconds (``time.process_time``; median of repeats):

- ``receive, per datagram``: one ticker ``wait`` per datagram (the poll with its
  ``stop()`` check before every message, the tlog records and the snapshot), over the
  whole stream with a fresh link each repeat, divided by the datagrams;
- ``receive, per message``: the same divided by the packets;
- ``send_attitude``: :meth:`PymavlinkLink.send_attitude` (pack, a dummy file's write
  instead of ``sendto``, the tlog record);
- ``receive + send, per tick``: the sum.

Run it with ``PYTHONPATH`` at another checkout to compare two versions (same machine,
same run of the shell loop: the machine is shared and noisy).
"""

from __future__ import annotations

import math
import random
import statistics
import sys
import tempfile
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import machine_line, per_call_us  # noqa: E402

from companion.link import pymavlink_link  # noqa: E402
from companion.link.api import AttitudeCommand  # noqa: E402
from companion.link.profiles import PX4  # noqa: E402
from companion.runtime.clock import AutopilotTicker  # noqa: E402
from sitl_sim.mavlink.streams import PX4_ONBOARD_RATES_HZ  # noqa: E402

mav2 = pymavlink_link.mavutil.mavlink
SYSID = 2
FRAME_MS = 4
"""Firmware frame period (250 Hz) [ms]."""
TICK_MS = 20
"""Control tick (50 Hz): one datagram per tick [ms]."""
DATAGRAMS = 1000
REPEATS = 7


class _FakeUdp:
    """The parts of pymavlink's ``mavudp`` the link's receive path uses."""

    def __init__(self, datagrams: list[bytes]) -> None:
        reads: list[bytes] = []
        for d in datagrams:
            reads += [d, b""]  # after each datagram the socket is empty until we answer
        self.reads = deque(reads[:-1])
        self.mav = mav2.MAVLink(self, srcSystem=SYSID, srcComponent=191)
        self.mav.robust_parsing = True
        self.first_byte = True

    def recv(self, n: int | None = None) -> bytes:
        return self.reads.popleft() if self.reads else b""

    def auto_mavlink_version(self, buf: bytes) -> None:
        self.first_byte = False

    def select(self, timeout_s: float) -> bool:
        return bool(self.reads)

    def write(self, buf: bytes) -> int:
        return len(buf)

    def close(self) -> None:
        pass


def _message(msgid: int, t_ms: int, rng: random.Random) -> Any:
    """A plausible message of id ``msgid`` at autopilot time ``t_ms``."""
    s = t_ms / 1000.0
    roll, pitch, yaw = 0.05 * math.sin(s), 0.04 * math.cos(s), 0.3 + 0.01 * s
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    q = [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
    g = rng.gauss
    m = mav2
    makers = {
        m.MAVLINK_MSG_ID_HEARTBEAT: lambda: m.MAVLink_heartbeat_message(
            2, 12, 157, 0x06040000, 4, 3
        ),
        m.MAVLINK_MSG_ID_ATTITUDE: lambda: m.MAVLink_attitude_message(
            t_ms, roll, pitch, yaw, g(0, 0.1), g(0, 0.1), g(0, 0.1)
        ),
        m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda: m.MAVLink_attitude_quaternion_message(
            t_ms, *q, g(0, 0.1), g(0, 0.1), g(0, 0.1), [0.0] * 4
        ),
        m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: m.MAVLink_global_position_int_message(
            t_ms,
            473977420 + int(300 * s),
            85455940 + int(200 * s),
            498000 + int(g(0, 50)),
            10000,
            int(g(120, 20)),
            int(g(80, 20)),
            int(g(0, 10)),
            1700,
        ),
        m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: m.MAVLink_local_position_ned_message(
            t_ms, 3.0 * s, 2.0 * s, -10.0, 1.2, 0.8, g(0, 0.1)
        ),
        m.MAVLINK_MSG_ID_GPS_RAW_INT: lambda: m.MAVLink_gps_raw_int_message(
            t_ms * 1000, 3, 473977420, 85455940, 498000, 70, 120, 144, 1700, 12
        ),
        m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda: m.MAVLink_extended_sys_state_message(0, 2),
        m.MAVLINK_MSG_ID_SYS_STATUS: lambda: m.MAVLink_sys_status_message(
            0x3FFFFF, 0x3FFFFF, 0x3FFFFF, 200, 16000, -1, 80, 0, 0, 0, 0, 0, 0
        ),
        m.MAVLINK_MSG_ID_ATTITUDE_TARGET: lambda: m.MAVLink_attitude_target_message(
            t_ms, 7, q, 0.0, 0.0, 0.0, 0.55
        ),
        m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: lambda: m.MAVLink_servo_output_raw_message(
            t_ms * 1000, 0, 1520, 1530, 1510, 1540, 0, 0, 0, 0
        ),
        m.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: lambda: m.MAVLink_actuator_output_status_message(
            t_ms * 1000, 4, [0.52, 0.53, 0.51, 0.54] + [0.0] * 28
        ),
        m.MAVLINK_MSG_ID_SYSTEM_TIME: lambda: m.MAVLink_system_time_message(
            1_700_000_000_000_000 + t_ms * 1000, t_ms
        ),
        m.MAVLINK_MSG_ID_BATTERY_STATUS: lambda: m.MAVLink_battery_status_message(
            0, 1, 1, 2500, [16000] + [65535] * 9, -1, -1, -1, 80
        ),
        m.MAVLINK_MSG_ID_HOME_POSITION: lambda: m.MAVLink_home_position_message(
            473977420, 85455940, 488000, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0
        ),
        m.MAVLINK_MSG_ID_TIMESYNC: lambda: m.MAVLink_timesync_message(0, t_ms * 1_000_000),
    }
    return makers[msgid]()


def stream(n_datagrams: int = DATAGRAMS) -> tuple[list[bytes], int]:
    """The datagrams (see the module docstring) and the packets in them."""
    rng = random.Random(7)
    packer = mav2.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    rates = dict(PX4_ONBOARD_RATES_HZ)
    next_ms = dict.fromkeys(rates, 0.0)
    datagrams: list[bytes] = []
    packets = 0
    t_ms = 0
    for _ in range(n_datagrams):
        parts = []
        for _ in range(TICK_MS // FRAME_MS):
            t_ms += FRAME_MS
            for msgid, hz in rates.items():
                if t_ms >= next_ms[msgid]:
                    next_ms[msgid] += 1000.0 / hz
                    parts.append(bytes(_message(msgid, t_ms, rng).pack(packer)))
                    packer.seq = (packer.seq + 1) % 256
                    packets += 1
        datagrams.append(b"".join(parts))
    return datagrams, packets


def _link(folder: Path, datagrams: list[bytes]) -> pymavlink_link.PymavlinkLink:
    link = pymavlink_link.PymavlinkLink(
        "udpout:127.0.0.1:9", SYSID, PX4, tlog_path=folder / "bench.tlog"
    )
    conn = _FakeUdp(datagrams)
    link._conn = conn
    link._datagrams = True
    conn.mav.set_send_callback(link._on_send)
    link._tlog = (folder / "bench.tlog").open("wb")
    return link


def receive_us(folder: Path, datagrams: list[bytes]) -> float:
    """CPU time of taking the whole stream through the ticker [us]."""
    link = _link(folder, datagrams)
    ticker = AutopilotTicker(TICK_MS / 1000.0)
    reads = link._conn.reads
    ticks = 0
    t0 = time.process_time()
    while reads:  # the last datagram's tail stays pending
        ticks += ticker.wait(link, 1.0) is not None
    el = time.process_time() - t0
    link.close()
    if ticks < len(datagrams):
        raise RuntimeError(f"only {ticks} ticks from {len(datagrams)} datagrams")
    return el * 1e6


def main() -> int:
    datagrams, packets = stream()
    with tempfile.TemporaryDirectory(prefix="bench_receive_") as tmp:
        folder = Path(tmp)
        receive_us(folder, datagrams)  # warm-up
        total = statistics.median(receive_us(folder, datagrams) for _ in range(REPEATS))
        link = _link(folder, [])
        q = np.array([0.99, 0.01, -0.02, 0.1])  # the flight loop sends the guard's array
        cmds = [AttitudeCommand(20 * k, q, 0.55 + 1e-4 * k) for k in range(500)]
        state = {"i": 0}

        def send() -> None:
            i = state["i"]
            state["i"] = (i + 1) % len(cmds)
            link.send_attitude(cmds[i])

        send_us = per_call_us(send, repeats=REPEATS, clock=time.process_time)
        link.close()
    per_datagram = total / len(datagrams)
    print(f"machine: {machine_line()}")
    print(
        f"companion receive: {len(datagrams)} datagrams, {packets / len(datagrams):.2f} "
        f"packets each; CPU us, median of {REPEATS} repeats"
    )
    print(f"{'part':<32} {'CPU us':>10}")
    print("-" * 43)
    print(f"{'receive, per datagram':<32} {per_datagram:>10.2f}")
    print(f"{'receive, per message':<32} {total / packets:>10.2f}")
    print(f"{'send_attitude':<32} {send_us:>10.2f}")
    print(f"{'receive + send, per tick':<32} {per_datagram + send_us:>10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
