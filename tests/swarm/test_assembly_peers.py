"""Pure parts: assembling parts into samples per sender, and the per-peer history."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from companion.swarm.assembly import IncompleteSampleError, SampleAssembler
from companion.swarm.codes import pack_shape, pack_status
from companion.swarm.peers import REBOOT_GAP_MS, PeerTable
from companion.swarm.sample import SwarmSample
from companion.swarm.wire import GlobalPositionFields, encode_position

from .conftest import FRAME, make_sample


def _feed(asm: SampleAssembler, sysid: int, stamp: int, yaw: float, t: float, slot: int) -> None:
    asm.on_attitude(sysid, stamp, 0.0, 0.0, yaw, 0.1)
    asm.on_mission_t(sysid, stamp, t)
    asm.on_status(sysid, stamp, pack_status(7, slot, 3, 1))
    asm.on_shape(sysid, stamp, pack_shape(2, 9))


def _gpi(stamp: int) -> GlobalPositionFields:
    return encode_position(stamp, np.array([1.0, 2.0, -3.0]), np.zeros(3), 0.0, FRAME)


def test_parts_of_the_same_stamp_are_used() -> None:
    asm = SampleAssembler(FRAME)
    _feed(asm, 2, 100, yaw=0.1, t=1.0, slot=1)
    _feed(asm, 2, 200, yaw=0.2, t=2.0, slot=2)  # the next publish's parts came first
    s = asm.complete(2, _gpi(100), 5.0)
    assert (s.stamp_ms, s.yaw_rad, s.mission_t_s, s.slot) == (100, 0.1, 1.0, 1)
    assert (s.member, s.phase, s.decision, s.shape_code, s.shape_generation) == (3, 7, 1, 2, 9)
    assert s.health == 0 and s.received_wall_s == 5.0  # no HEARTBEAT yet: UNINIT
    asm.on_heartbeat(2, 4)
    # no parts with stamp 300: the most recent ones (stamp 200)
    s = asm.complete(2, _gpi(300), 6.0)
    assert (s.stamp_ms, s.yaw_rad, s.slot, s.health) == (300, 0.2, 2, 4)


def test_missing_or_bad_parts() -> None:
    asm = SampleAssembler(FRAME)
    with pytest.raises(IncompleteSampleError):
        asm.complete(2, _gpi(100), 0.0)
    _feed(asm, 2, 100, yaw=0.1, t=1.0, slot=1)
    with pytest.raises(ValueError):
        asm.on_attitude(2, 200, math.nan, 0.0, 0.0, 0.0)
    with pytest.raises(IncompleteSampleError, match="bad"):
        asm.complete(2, _gpi(200), 0.0)
    for call in (
        lambda: asm.on_mission_t(2, 300, -0.5),
        lambda: asm.on_status(2, 300, -5),
        lambda: asm.on_shape(2, 300, 1 << 30),
        lambda: asm.on_heartbeat(2, 9),
    ):
        with pytest.raises(ValueError):
            call()
    assert asm.complete(2, _gpi(400), 0.0).yaw_rad == 0.1
    with pytest.raises(IncompleteSampleError):
        asm.complete(3, _gpi(100), 0.0)  # other sender: nothing


def _stamp(s: SwarmSample | None) -> int:
    assert s is not None
    return s.stamp_ms


def test_history_latest_before_and_depth() -> None:
    t = PeerTable(depth=4)
    assert t.latest(2) is None and t.peer_ids() == []
    assert t.add(make_sample(2, 100, received_wall_s=1.0))
    for stamp in (300, 200, 400, 500):  # 200 arrives late
        assert not t.add(make_sample(2, stamp, received_wall_s=stamp / 100))
    assert [s.stamp_ms for s in t.history(2)] == [200, 300, 400, 500]
    assert _stamp(t.latest(2)) == 500
    assert _stamp(t.latest(2, before_stamp_ms=500)) == 400
    assert _stamp(t.latest(2, before_stamp_ms=350)) == 300
    assert t.latest(2, before_stamp_ms=200) is None
    assert t.age_s(2, 7.5) == pytest.approx(2.5) and t.age_s(9, 7.5) is None
    dup = make_sample(2, 400, yaw_rad=0.7)
    t.add(dup)
    assert t.latest(2, before_stamp_ms=500) is dup and len(t.history(2)) == 4
    t.add(make_sample(3, 10))
    assert t.peer_ids() == [2, 3]
    ids = t.peer_ids()
    ids.append(9)  # the caller's copy
    assert t.peer_ids() == [2, 3]


def test_history_matches_a_plain_model() -> None:
    """Random arrivals (in order, late, repeated, restarts) against a sorted-dict model."""
    rng = random.Random(6)
    depth = 5
    t = PeerTable(depth=depth)
    model: dict[int, int] = {}  # stamp -> arrival number
    newest = None
    for k in range(3000):
        r = rng.random()
        if newest is None or r < 0.6:
            stamp = (newest or 0) + rng.randrange(1, 300)
        elif r < 0.9:
            stamp = max(0, newest - rng.randrange(0, 1200))  # late or repeated
        else:
            stamp = max(0, newest - REBOOT_GAP_MS - rng.randrange(1, 5000))  # a restart
        if newest is not None and stamp + REBOOT_GAP_MS < newest:
            model.clear()
        model[stamp] = k
        for old in sorted(model)[:-depth]:
            del model[old]
        newest = max(model)
        t.add(make_sample(2, stamp, received_wall_s=float(k)))
        got = [(s.stamp_ms, s.received_wall_s) for s in t.history(2)]
        assert got == [(st, float(model[st])) for st in sorted(model)]
        before = rng.randrange(0, newest + 2)
        below = [st for st in sorted(model) if st < before]
        want = below[-1] if below else None
        latest = t.latest(2, before_stamp_ms=before)
        assert (latest.stamp_ms if latest is not None else None) == want


def test_history_restart_clears() -> None:
    t = PeerTable()
    t.add(make_sample(2, 50_000))
    t.add(make_sample(2, 50_000 - REBOOT_GAP_MS - 1))  # time_boot_ms went back: a restart
    assert [s.stamp_ms for s in t.history(2)] == [50_000 - REBOOT_GAP_MS - 1]
    with pytest.raises(ValueError):
        PeerTable(depth=0)
