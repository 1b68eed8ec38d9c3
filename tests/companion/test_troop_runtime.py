"""The companion's formation runtime with a fake swarm link (no sockets): shape commands
are answered, samples are published on the lockstep grid, peers' views use the samples
stamped before the tick."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.formation.member import Mode
from companion.formation.plan import troop_plan
from companion.formation.shapes import SHAPES
from companion.link.telemetry import VehicleState
from companion.mission import load_mission
from companion.runtime import troop
from companion.runtime.clock import Tick
from companion.runtime.logs import RunLogs
from companion.runtime.troop import MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, TroopRuntime
from companion.swarm.sample import ShapeCommand, SwarmSample
from uavcore.geo import GeoPoint, NedFrame

ROOT = Path(__file__).resolve().parents[2]


class FakeLink:
    """Records what the runtime sends; serves the samples and commands the test gives."""

    def __init__(self) -> None:
        self.counters: dict[str, int] = {}
        self.published: list[SwarmSample] = []
        self.answers: list[tuple[ShapeCommand, int, str]] = []
        self.samples: dict[int, list[SwarmSample]] = {}
        self.commands: list[ShapeCommand] = []
        self.waits = 0
        """calls of ``wait``: the runtime waits for a peer's sample only through it"""

    def open(self) -> None: ...
    def close(self) -> None: ...
    def poll(self, now_wall_s: float | None = None) -> int:
        return 0

    def wait(self, timeout_s: float) -> None:
        self.waits += 1

    def publish(self, s: SwarmSample, skip: frozenset[int] = frozenset(),
                heartbeat: bool = True) -> None:  # fmt: skip
        self.published.append(s)

    def peer_ids(self) -> list[int]:
        return sorted(self.samples)

    def newest(self) -> list[SwarmSample]:
        return [s for i in self.peer_ids() if (s := self.latest(i)) is not None]

    def latest(self, sysid: int, before_stamp_ms: int | None = None) -> SwarmSample | None:
        cands = [s for s in self.samples.get(sysid, [])
                 if before_stamp_ms is None or s.stamp_ms < before_stamp_ms]  # fmt: skip
        return max(cands, key=lambda s: s.stamp_ms) if cands else None

    def take_commands(self) -> list[ShapeCommand]:
        out, self.commands = self.commands, []
        return out

    def answer(self, cmd: ShapeCommand, result: int, text: str = "") -> None:
        self.answers.append((cmd, result, text))


def _state(pos: list[float], t_ms: int) -> VehicleState:
    return VehicleState(np.array(pos, float), np.zeros(3), np.array([1.0, 0, 0, 0]),
                        np.zeros(3), t_ms)  # fmt: skip


def _sample(member: int, stamp_ms: int, pos: list[float], mission_t: float) -> SwarmSample:
    return SwarmSample(
        sysid=member + 1, stamp_ms=stamp_ms, pos_ned_m=np.array(pos, float),
        vel_ned_m_s=np.zeros(3), roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0,
        yaw_rate_rad_s=0.0, member=member, slot=member, phase=6, decision=int(Mode.LEAD),
        shape_code=SHAPES.index("paper"), shape_generation=0, mission_t_s=mission_t, health=4,
    )  # fmt: skip


@pytest.fixture
def runtime(tmp_path: Path) -> Iterator[tuple[TroopRuntime, FakeLink]]:
    plan = troop_plan(load_mission(ROOT / "configs" / "missions" / "paper_free.toml"))
    link = FakeLink()
    logs = RunLogs(tmp_path, "m0")
    rt = TroopRuntime(plan, 0, link, logs, stamp_ages=True, lockstep=True,  # type: ignore[arg-type]
                      publish_hz=10.0)  # fmt: skip
    rt.open(tmp_path)
    yield rt, link
    rt.close()
    logs.close()


def _tick(t_ms: int, k: int) -> Tick:
    return Tick(t_ms / 1000.0, 0.02, t_ms, k)


def test_shape_commands_are_answered(runtime: tuple[TroopRuntime, FakeLink]) -> None:
    rt, link = runtime
    here = [0.0, 0.0, -10.0]
    rt.begin_tick(_tick(1000, 0))
    rt.step(_state(here, 1000))  # leading from now on
    rt.end_tick(_state(here, 1000), 6, 4)
    line = SHAPES.index("line")
    link.commands = [
        ShapeCommand(line, 15.0, 255, 190, ("127.0.0.1", 9)),  # accepted
        ShapeCommand(line, 10.0, 255, 190, ("127.0.0.1", 9)),  # inside the protected region
    ]
    rt.begin_tick(_tick(1020, 1))
    (_, r1, t1), (_, r2, t2) = link.answers
    assert r1 == MAV_RESULT_ACCEPTED and "line" in t1
    assert r2 == MAV_RESULT_DENIED and "apart" in t2  # slots 10 m apart: refused, with why
    assert rt.member.shape == "line" and rt.member.generation == 1
    out = rt.step(_state(here, 1020))
    rt.end_tick(_state(here, 1020), 6, 4)
    assert out.mode is Mode.LEAD
    assert rt.commands_accepted == 1 and rt.commands_refused == 1
    # the next publish announces the new shape, its generation and spacing
    rt.begin_tick(_tick(1100, 2))
    rt.step(_state(here, 1100))
    rt.end_tick(_state(here, 1100), 6, 4)
    s = link.published[-1]
    assert (s.shape_code, s.shape_generation, s.spacing_m) == (line, 1, 15.0)


def test_publishes_on_the_lockstep_grid_and_views_use_earlier_samples(
    runtime: tuple[TroopRuntime, FakeLink],
) -> None:
    rt, link = runtime
    link.samples = {2: [_sample(1, 900, [-10.0, 10.0, -10.0], -1.0),
                        _sample(1, 1000, [-10.0, 10.0, -10.0], -1.0)]}  # fmt: skip
    for k, t in enumerate(range(900, 1120, 20)):
        rt.begin_tick(_tick(t, k))
        if t == 1000:
            # the peer's sample stamped 1000 is this tick's own: not used yet (lockstep)
            assert rt.views[1].age_s == pytest.approx(0.1)
        rt.end_tick(_state([0.0, 0.0, -10.0], t), 6, 4)
    assert [s.stamp_ms for s in link.published] == [900, 1000, 1100]
    rt.begin_tick(_tick(1120, 99))
    assert rt.views[1].age_s == pytest.approx(0.12)  # stamped 1000, seen at 1120


class CountingLink(FakeLink):
    """A FakeLink that counts the samples it stores in ``rx_samples``, as SwarmLink does
    (with it the runtime looks the peers up only after a change), and its look-ups."""

    def __init__(self, counted: bool) -> None:
        super().__init__()
        if counted:
            self.counters["rx_samples"] = 0
        self.lookups = 0

    def add(self, s: SwarmSample) -> None:
        self.samples.setdefault(s.sysid, []).append(s)
        if "rx_samples" in self.counters:
            self.counters["rx_samples"] += 1

    def latest(self, sysid: int, before_stamp_ms: int | None = None) -> SwarmSample | None:
        self.lookups += 1
        return super().latest(sysid, before_stamp_ms)


Output = tuple[bytes, bytes, Mode, tuple[str, ...]]


def _fly_tick(rt: TroopRuntime, t: int, k: int) -> Output:
    """One lockstep tick of member 1, held at (-9, -8, -10) m: its reference and notes."""
    rt.begin_tick(_tick(t, k))
    out = rt.step(_state([-9.0, -8.0, -10.0], t))
    r = out.reference
    taken = (r.pos_ned_m.tobytes(), r.vel_ned_m_s.tobytes(), out.mode, out.notes)
    rt.end_tick(_state([-9.0, -8.0, -10.0], t), 6, 4)
    return taken


def _member1(plan: Any, link: FakeLink, tmp_path: Path) -> tuple[TroopRuntime, RunLogs]:
    """Member 1's lockstep runtime on ``link`` (logs and troop.csv in ``tmp_path``)."""
    logs = RunLogs(tmp_path, "m1", echo=False)
    rt = TroopRuntime(plan, 1, link, logs, stamp_ages=True, lockstep=True,  # type: ignore[arg-type]
                      publish_hz=10.0)  # fmt: skip
    rt.open(tmp_path)
    return rt, logs


def _landed(rt: TroopRuntime, logs: RunLogs, tmp_path: Path) -> bytes:
    """Close the runtime and its logs; the troop.csv it wrote."""
    rt.close()
    logs.close()
    return (tmp_path / "troop.csv").read_bytes()


def _fly(tmp_path: Path, counted: bool) -> tuple[bytes, list[Output], int]:
    """Member 1 following a leader and a third member (whose companion stops at 3 s),
    samples arriving early (stamped at the tick: held back) and late."""
    plan = troop_plan(load_mission(ROOT / "configs" / "missions" / "paper_free.toml"))
    link = CountingLink(counted)
    rt, logs = _member1(plan, link, tmp_path)
    outs: list[Output] = []
    for k, t in enumerate(range(1000, 7000, 20)):
        for m, ahead in ((0, 0), (2, 20)):  # member 2's samples come a tick early
            stamp = t + ahead
            if stamp % 100 == 0 and not (m == 2 and stamp > 3000):
                x = 0.002 * (stamp - 1000)
                link.add(_sample(m, stamp, [x - 10.0 * m, 10.0 * (m - 1), -10.0], x / 2.0))
        outs.append(_fly_tick(rt, t, k))
    return _landed(rt, logs, tmp_path), outs, link.lookups


def test_peers_are_looked_up_only_after_a_change_with_the_same_result(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(troop, "LOCKSTEP_WAIT_S", 0.0)  # the fake link never delivers late
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    csv_every, outs_every, lookups_every = _fly(tmp_path / "a", counted=False)
    csv_changed, outs_changed, lookups_changed = _fly(tmp_path / "b", counted=True)
    assert outs_changed == outs_every
    assert csv_changed == csv_every
    assert any("member 2 lost" in line for o in outs_every for line in o[3])
    assert lookups_changed < lookups_every / 2  # the look-ups were skipped


class NewestCountingLink(CountingLink):
    """A CountingLink that also counts ``newest()``: what a lockstep wait scans."""

    def __init__(self, counted: bool) -> None:
        super().__init__(counted)
        self.scans = 0
        self.sysid = 2
        self.frame = NedFrame(GeoPoint(47.397742, 8.545594, 488.0))  # its far-peer states

    def newest(self) -> list[SwarmSample]:
        self.scans += 1
        return super().newest()


def _fly_far(tmp_path: Path, counted: bool) -> tuple[bytes, list[Output], int]:
    """Member 1 with a near leader (10 Hz) and a far member 2 (200 m off, publishing
    only at the 2 Hz boundaries): the lockstep wait's between-boundary scan. (Until
    member 1 has its own boundary state member 2 counts as near: those waits time out,
    LOCKSTEP_WAIT_S 0, and stall on it; the last output says how many.)"""
    text = (ROOT / "configs" / "missions" / "paper_free.toml").read_text()
    old = "leader_timeout_s = 1.0\n"
    assert old in text
    mission = tmp_path / "far.toml"
    mission.write_text(text.replace(old, old + "far_peer_m = 30.0\n"))
    link = NewestCountingLink(counted)
    rt, logs = _member1(troop_plan(load_mission(mission)), link, tmp_path)
    outs: list[Output] = []
    for k, t in enumerate(range(1000, 5000, 20)):
        if t % 100 == 0:
            link.add(_sample(0, t, [0.002 * (t - 1000), 0.0, -10.0], 0.001 * (t - 1000)))
        if t % 500 == 0:
            link.add(_sample(2, t, [-10.0, 200.0, -10.0], 0.001 * (t - 1000)))
        outs.append(_fly_tick(rt, t, k))
    outs.append((b"", b"", Mode.LEAD, (f"timed out {rt.peer_waits_timed_out}",)))
    return _landed(rt, logs, tmp_path), outs, link.scans


def test_a_lockstep_wait_with_nothing_new_to_wait_for_is_skipped_with_the_same_result(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Between two publishes no sample arrives, and a wait that found every due sample in
    finds them in again: with the link's rx_samples count the scan is skipped."""
    monkeypatch.setattr(troop, "LOCKSTEP_WAIT_S", 0.0)  # the fake link never delivers late
    checks = [0]
    is_missing = troop.TroopRuntime._is_missing

    def counting(self: TroopRuntime, *args: object) -> bool:
        checks[0] += 1
        return is_missing(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(troop.TroopRuntime, "_is_missing", counting)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    csv_every, outs_every, _ = _fly_far(tmp_path / "a", counted=False)
    checks_every, checks[0] = checks[0], 0
    csv_skip, outs_skip, _ = _fly_far(tmp_path / "b", counted=True)
    assert outs_skip == outs_every
    assert csv_skip == csv_every
    # the wait's per-peer checks (the look-ups are skipped either way with the count)
    assert checks_every > 150 and checks[0] < checks_every / 2, (checks_every, checks[0])


def test_leaving_repeats_the_last_sample_with_phase_done(
    runtime: tuple[TroopRuntime, FakeLink],
) -> None:
    rt, link = runtime
    rt.leave()
    assert link.published == []  # nothing sent yet: nothing to repeat
    for k, t in enumerate((1000, 1020)):
        rt.begin_tick(_tick(t, k))
        rt.end_tick(_state([0.0, 0.0, -10.0], t), 7, 4)
    rt.leave()
    rt.leave()
    assert [(s.stamp_ms, s.phase) for s in link.published] == [(1000, 7), (1000, 12)]
    last, done = link.published
    for f in dataclasses.fields(last):  # everything but the phase, as it was
        a, b = getattr(last, f.name), getattr(done, f.name)
        assert f.name == "phase" or np.array_equal(a, b), f.name


@pytest.mark.parametrize(("phase", "timed_out"), [(12, 0), (7, 1)])
def test_a_peer_that_left_is_not_waited_for(
    runtime: tuple[TroopRuntime, FakeLink], phase: int, timed_out: int
) -> None:
    rt, link = runtime
    s = dataclasses.replace(_sample(1, 1000, [-10.0, 10.0, -10.0], 5.0), phase=phase)
    link.samples = {2: [s]}
    t0 = time.monotonic()
    rt.begin_tick(_tick(1120, 0))  # expects the peer's sample of 1100
    waited_s = time.monotonic() - t0
    assert rt.peer_waits_timed_out == timed_out
    if timed_out:  # waited the whole LOCKSTEP_WAIT_S for the sample
        assert link.waits > 0 and waited_s >= troop.LOCKSTEP_WAIT_S
    else:  # not waited for at all
        assert link.waits == 0


def test_a_peer_a_wait_timed_out_on_is_waited_for_again_only_when_it_publishes(
    runtime: tuple[TroopRuntime, FakeLink], tmp_path: Path
) -> None:
    rt, link = runtime
    link.samples = {2: [_sample(1, 1000, [-10.0, 10.0, -10.0], 5.0)]}  # then silent
    waited_s: list[float] = []
    waits: list[int] = []
    for k, t in enumerate((1120, 1140, 1160)):  # each expects the peer's sample of 1100
        t0, n0 = time.monotonic(), link.waits
        rt.begin_tick(_tick(t, k))
        waited_s.append(time.monotonic() - t0)
        waits.append(link.waits - n0)
    assert rt.peer_waits_timed_out == 1
    # the first tick waited the whole LOCKSTEP_WAIT_S, the next two not at all
    assert waited_s[0] >= troop.LOCKSTEP_WAIT_S and waits[0] > 0, (waited_s, waits)
    assert waits[1:] == [0, 0], waits
    link.samples[2].append(_sample(1, 1100, [-10.0, 10.0, -10.0], 5.1))  # it is back
    rt.begin_tick(_tick(1180, 3))
    assert rt.peer_waits_timed_out == 1  # its sample of 1100 is in
    rt.begin_tick(_tick(1220, 4))  # expects the sample of 1200: waited for again
    assert rt.peer_waits_timed_out == 2
    rt.logs.close()
    events = (tmp_path / "events.log").read_text()
    assert events.count("swarm: no sample from sysid 2 (member 1) newer than 1000 ms") == 1
    assert "swarm: sysid 2 publishes again" in events
