"""Fixtures of the swarm-link tests: a mission frame, free loopback ports, samples, links.

Every socket is on 127.0.0.1; every wait is bounded (``pump``); links and fake peers are
closed at teardown. ``sitl_process`` (tests/sitl/conftest.py) starts the SITL for the
one ``sitl``-marked test.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from companion.swarm.framing import Encoder
from companion.swarm.link import SwarmLink
from companion.swarm.sample import SwarmSample
from tests.sitl.conftest import sitl_process  # noqa: F401 (fixture for the sitl test)
from uavcore.geo import GeoPoint, NedFrame

ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)
"""The mission origin of these tests (PX4's default SITL home, Zurich) [deg, deg, m]."""
FRAME = NedFrame(ORIGIN)
KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def free_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def addr(port: int) -> str:
    return f"127.0.0.1:{port}"


def make_sample(sysid: int = 1, stamp_ms: int = 1000, **kw: Any) -> SwarmSample:
    """A valid sample; keyword arguments replace fields."""
    base = SwarmSample(
        sysid=sysid,
        stamp_ms=stamp_ms,
        pos_ned_m=np.array([12.345, -67.891, -25.432]),
        vel_ned_m_s=np.array([3.217, -1.004, 0.456]),
        roll_rad=0.05,
        pitch_rad=-0.12,
        yaw_rad=1.3,
        yaw_rate_rad_s=0.2,
        member=sysid,
        slot=max(sysid - 1, 0),
        phase=7,
        decision=1,
        shape_code=3,
        shape_generation=2,
        mission_t_s=12.5,
        health=4,
    )
    return replace(base, **kw)


def pump(link: SwarmLink, until: Callable[[], bool], timeout_s: float = 2.0) -> bool:
    """Receive on ``link`` until ``until()`` or ``timeout_s`` [s]; the last ``until()``."""
    deadline = time.monotonic() + timeout_s
    while not until():
        left = deadline - time.monotonic()
        if left <= 0.0:
            return until()
        link.wait(min(left, 0.05))
    return True


def settle(link: SwarmLink, s: float = 0.15) -> None:
    """Receive for ``s`` seconds (to show that something does *not* arrive)."""
    deadline = time.monotonic() + s
    while (left := deadline - time.monotonic()) > 0.0:
        link.wait(min(left, 0.05))


class FakePeer:
    """A raw UDP socket bound to a peer's address, sending hand-made frames."""

    def __init__(self, port: int, sysid: int = 2, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(2.0)
        self.encoder = Encoder(sysid, 191, key)

    def pack(self, msg: Any) -> bytes:
        return self.encoder.pack(msg)

    def send(self, data: bytes, to_port: int) -> None:
        self.sock.sendto(data, ("127.0.0.1", to_port))

    def recv(self) -> bytes:
        return self.sock.recvfrom(65535)[0]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def links() -> Iterator[Callable[..., SwarmLink]]:
    """Factory of opened SwarmLinks (closed at teardown)."""
    made: list[SwarmLink] = []

    def make(port: int, peers: list[int], sysid: int, **kw: Any) -> SwarmLink:
        link = SwarmLink(addr(port), [addr(p) for p in peers], sysid, FRAME, **kw)
        link.open()
        made.append(link)
        return link

    yield make
    for link in made:
        link.close()


@pytest.fixture
def fake_peers() -> Iterator[Callable[..., FakePeer]]:
    made: list[FakePeer] = []

    def make(port: int, sysid: int = 2, key: bytes | None = None) -> FakePeer:
        p = FakePeer(port, sysid, key)
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()
