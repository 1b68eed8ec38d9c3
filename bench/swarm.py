"""Micro benchmark of the swarm link in one process: prints figures only.

    .venv/bin/python bench/swarm.py [--repeats 5]        (about 30 s)

For a troop of N members (N = 3, 12, 50) on loopback, with the link's own sockets:

- *receive*: one :class:`companion.swarm.link.SwarmLink` (sysid 1) with N - 1 peers;
  N - 1 other SwarmLinks (sysids 2..N), each bound to its peer address, publish rounds
  of samples to it (one datagram per sample, stamps 100 ms apart, every field varying).
  Timed: only the receiver's :meth:`SwarmLink.poll` draining a batch of datagrams
  (``recvfrom``, the whole-publish decode of :mod:`companion.swarm.datagram`: layout,
  CRCs, signatures, one unpack, assembly, history), so the figure is CPU microseconds
  per complete sample stored; *with tlog* also writes the receiver's swarm.tlog, as in
  flight. The senders' CPU is outside the window.
- *publish*: one SwarmLink with N - 1 peer addresses (sink sockets that are never
  read: the kernel drops what overflows, ``sendto`` still succeeds) publishing samples;
  CPU microseconds per :meth:`SwarmLink.publish` (one datagram to each of the N - 1
  peers). A HEARTBEAT goes into the first publish of every wall second, as in flight.

CPU is ``time.process_time()`` (this process, user + system); each figure is the median
of ``--repeats`` repeats. *per s at 10 Hz* is one member's CPU for the swarm link at the
fleet rate: (N - 1) x 10 samples received plus 10 publishes per second, in % of one core.
"""

from __future__ import annotations

import argparse
import math
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import machine_line  # noqa: E402

from companion.swarm.link import SwarmLink  # noqa: E402
from companion.swarm.sample import SwarmSample  # noqa: E402
from uavcore.geo import GeoPoint, NedFrame  # noqa: E402

FRAME = NedFrame(GeoPoint(47.397742, 8.545594, 488.0))
SIZES = (3, 12, 50)
PUBLISH_HZ = 10.0
RX_SAMPLES = 2000
"""Samples received per repeat (batches of at most RX_BATCH datagrams)."""
RX_BATCH = 400
"""Datagrams in flight per poll (well inside the link's 1 MiB receive buffer)."""
TX_PUBLISHES = 400
"""Publishes per repeat."""


def _free_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [int(s.getsockname()[1]) for s in socks]
    for s in socks:
        s.close()
    return ports


def _sample(sysid: int, k: int) -> SwarmSample:
    """Sample ``k`` of member ``sysid``: a circle at 8 m/s, every field varying."""
    a = 0.05 * k + sysid
    return SwarmSample(
        sysid=sysid,
        stamp_ms=1000 + 100 * k,
        pos_ned_m=np.array([40.0 * math.cos(a), 40.0 * math.sin(a), -10.0 - sysid]),
        vel_ned_m_s=np.array([-8.0 * math.sin(a), 8.0 * math.cos(a), 0.1]),
        roll_rad=0.05 * math.sin(a),
        pitch_rad=-0.04 * math.cos(a),
        yaw_rad=(a + math.pi) % (2.0 * math.pi) - math.pi,
        yaw_rate_rad_s=0.2,
        member=sysid,
        slot=sysid - 1,
        phase=7,
        decision=1,
        shape_code=5,
        shape_generation=k % 3,
        mission_t_s=0.1 * k,
        health=4,
        spacing_m=15.0,
    )


def _addr(port: int) -> str:
    return f"127.0.0.1:{port}"


def bench_receive(n: int, key: bytes | None, tlog_dir: Path | None = None) -> float:
    """CPU us per complete sample received by one member of a troop of ``n`` (writing
    its swarm.tlog in ``tlog_dir`` when given, as a companion does in flight)."""
    ports = _free_ports(n)
    tlog = None if tlog_dir is None else tlog_dir / "swarm.tlog"
    rx = SwarmLink(
        _addr(ports[0]), [_addr(p) for p in ports[1:]], 1, FRAME, signing_key=key, tlog_path=tlog
    )
    senders = [
        SwarmLink(_addr(p), [_addr(ports[0])], i + 2, FRAME, signing_key=key)
        for i, p in enumerate(ports[1:])
    ]
    rx.open()
    for s in senders:
        s.open()
    try:
        samples = [
            [_sample(i + 2, k) for k in range(RX_SAMPLES // (n - 1) + 1)] for i in range(n - 1)
        ]
        cpu = 0.0
        got = 0
        k = 0
        while got < RX_SAMPLES:
            sent = 0
            while sent + (n - 1) <= max(RX_BATCH, n - 1) and got + sent < RX_SAMPLES:
                for i, s in enumerate(senders):
                    s.publish(samples[i][k])
                sent += n - 1
                k += 1
            t0 = time.process_time()
            done = 0
            deadline = time.monotonic() + 5.0
            while done < sent and time.monotonic() < deadline:
                done += rx.poll(1.0)
            cpu += time.process_time() - t0
            if done < sent:
                raise RuntimeError(f"receive bench: {sent - done} samples lost")
            got += done
        if rx.counters["rx_bad"] or rx.counters["rx_bad_signature"]:
            raise RuntimeError(f"receive bench: bad input {rx.counters}")
        return cpu / got * 1e6
    finally:
        rx.close()
        for s in senders:
            s.close()


def bench_publish(n: int, key: bytes | None) -> float:
    """CPU us per publish of one member to its ``n - 1`` peers."""
    ports = _free_ports(n)
    sinks = []
    for p in ports[1:]:
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.bind(("127.0.0.1", p))
        sinks.append(sink)
    tx = SwarmLink(_addr(ports[0]), [_addr(p) for p in ports[1:]], 1, FRAME, signing_key=key)
    tx.open()
    try:
        samples = [_sample(1, k) for k in range(TX_PUBLISHES)]
        t0 = time.process_time()
        for sample in samples:
            tx.publish(sample)
        cpu = time.process_time() - t0
        if tx.counters["tx_errors"]:
            raise RuntimeError(f"publish bench: {tx.counters['tx_errors']} send errors")
        return cpu / TX_PUBLISHES * 1e6
    finally:
        tx.close()
        for sink in sinks:
            sink.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    t_start = time.monotonic()
    print(f"machine: {machine_line()}")
    print(
        "swarm link: loopback UDP, one process; CPU (time.process_time) per received sample "
        f"and per publish; median of {args.repeats} repeats"
    )
    print()
    print(
        "     N  signing  us/sample rx  (with tlog)  us/publish (N-1 peers)  "
        "per s at 10 Hz (% of a core)  samples rx/s"
    )
    print("-" * 109)
    with tempfile.TemporaryDirectory() as tmp:
        for n in SIZES:
            for key in (None, bytes(range(32))):
                rx = statistics.median(bench_receive(n, key) for _ in range(args.repeats))
                rx_tlog = statistics.median(
                    bench_receive(n, key, Path(tmp)) for _ in range(args.repeats)
                )
                tx = statistics.median(bench_publish(n, key) for _ in range(args.repeats))
                per_s = ((n - 1) * PUBLISH_HZ * rx + PUBLISH_HZ * tx) / 1e6
                print(
                    f"{n:6d}  {'on' if key else 'off':>7}  {rx:12.1f}  {rx_tlog:11.1f}  "
                    f"{tx:22.1f}  {100.0 * per_s:28.2f}  {(n - 1) * PUBLISH_HZ:12,.0f}"
                )
    print()
    print(f"(whole run {time.monotonic() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
