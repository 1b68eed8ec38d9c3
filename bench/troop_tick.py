"""Micro benchmark of one companion's formation tick against the troop size: figures only.

    .venv/bin/python bench/troop_tick.py [--repeats 5] [--ticks 500]      (about 15 s)

In one process, no sockets: a :class:`companion.runtime.troop.TroopRuntime` (lockstep,
autopilot stamps, 10 Hz publish, as in a fleet run) with a fake swarm link that serves
the samples of N - 1 peers from a :class:`companion.swarm.peers.PeerTable`. The troop
is the paper_free mission with ``vehicles = N`` in a ``diamond`` at 10 m (N = 3 is the
paper's layout: followers 14.1 m from the leader, 20 m apart). Each peer publishes a
sample every 100 ms on the lockstep grid, flying its slot on the troop path (position,
velocity, mission time). Every 20 ms tick, before the timed part, the fake link is
given the samples stamped before that tick, counted in its ``rx_samples`` as the swarm
link does (receiving them is the link's cost, see bench/swarm.py). Timed, with
``time.process_time()``: ``begin_tick`` + ``step`` + ``publish_tick`` + ``write_row``
(views, loss detection, mode, reference, separation, the own sample published every 5th
tick to the fake link, the ``troop.csv`` row). *after set-point* is the part of the follower-in-slot
figure the loop runs after the tick's SET_ATTITUDE_TARGET (:meth:`TroopRuntime.write_row`,
the ``troop.csv`` row): it is off the lockstep critical path.

Cases (the own vehicle's state):

- *follower in slot*: member 1 in its slot (plus a 0.3 m wobble), the usual tick;
- *follower 15 m off*: member 1 at (-6, +14, 0) m from its slot, 5.7 m from slot 4's
  member for N >= 6: the approach mode, the nearest-peer steering and (N >= 6) the
  separation term are on;
- *leader*: member 0 on the path.

Each figure is CPU microseconds per tick, the median over ``--repeats`` repeats of
``--ticks`` ticks (each repeat a fresh runtime, after 100 untimed ticks). *fleet cores*
is N processes x 50 ticks/s x the follower-in-slot figure, in cores: the formation
tick's share of the fleet target (N companions at 1x real time).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import machine_line  # noqa: E402

from companion.formation.member import Mode  # noqa: E402
from companion.formation.plan import TroopPlan, troop_plan  # noqa: E402
from companion.formation.shapes import SHAPES  # noqa: E402
from companion.link.telemetry import VehicleState  # noqa: E402
from companion.mission import load_mission  # noqa: E402
from companion.runtime.clock import Tick  # noqa: E402
from companion.runtime.logs import RunLogs  # noqa: E402
from companion.runtime.troop import TroopRuntime  # noqa: E402
from companion.swarm.peers import PeerTable  # noqa: E402
from companion.swarm.sample import ShapeCommand, SwarmSample  # noqa: E402

SIZES = (3, 12, 24, 50)
TICK_MS = 20
PUBLISH_MS = 100
START_MS = 10_000
"""Stamp of the first tick; the mission (mission time 0) starts here [ms]."""
WARMUP_TICKS = 100
CASES = ("follower in slot", "follower 15 m off", "leader")


class BenchLink:
    """The swarm link's interface over a PeerTable; samples arrive by :meth:`deliver`."""

    def __init__(self, pending: list[SwarmSample]) -> None:
        self.counters: dict[str, int] = {"rx_samples": 0}  # as SwarmLink counts them
        self.published = 0
        self._table = PeerTable(8)
        self._pending = pending  # sorted by stamp
        self._next = 0

    def deliver(self, up_to_stamp_ms: int) -> None:
        """Store the pending samples stamped at or before ``up_to_stamp_ms`` [ms]."""
        pending = self._pending
        while self._next < len(pending) and pending[self._next].stamp_ms <= up_to_stamp_ms:
            self._table.add(pending[self._next])
            self._next += 1
            self.counters["rx_samples"] += 1

    def open(self) -> None: ...
    def close(self) -> None: ...
    def poll(self, now_wall_s: float | None = None) -> int:
        return 0

    def wait(self, timeout_s: float) -> None: ...
    def publish(
        self, s: SwarmSample, skip: frozenset[int] = frozenset(), heartbeat: bool = True
    ) -> None:
        self.published += 1

    def peer_ids(self) -> list[int]:
        return self._table.peer_ids()

    def newest(self) -> list[SwarmSample]:
        return self._table.newest()

    def latest(self, sysid: int, before_stamp_ms: int | None = None) -> SwarmSample | None:
        return self._table.latest(sysid, before_stamp_ms)

    def take_commands(self) -> list[ShapeCommand]:
        return []

    def answer(self, cmd: ShapeCommand, result: int, text: str = "") -> None: ...


def bench_plan(n: int) -> TroopPlan:
    """The paper_free mission flown by ``n`` members in a 10 m diamond."""
    m = load_mission(ROOT / "configs" / "missions" / "paper_free.toml")
    assert m.formation is not None
    spec = dataclasses.replace(m.formation, vehicles=n, shape="diamond", spacing_m=10.0)
    return troop_plan(dataclasses.replace(m, formation=spec))


def _slot_state(plan: TroopPlan, member: int, stamp_ms: int) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and velocity [m/s] of ``member``'s slot at ``stamp_ms`` [ms]."""
    off = plan.offsets(plan.spec.shape, plan.spec.spacing_m)
    p = plan.path.reference.sample(max(0.0, (stamp_ms - START_MS) / 1000.0))
    return p.pos_ned_m + off[member], np.array(p.vel_ned_m_s, dtype=float)


def peer_samples(plan: TroopPlan, own: int, last_ms: int) -> list[SwarmSample]:
    """Every peer's samples on the 100 ms grid up to ``last_ms`` [ms], sorted by stamp."""
    out = []
    shape = SHAPES.index(plan.spec.shape)
    for stamp in range(START_MS - 10 * PUBLISH_MS, last_ms + 1, PUBLISH_MS):
        for j in range(plan.n):
            if j == own:
                continue
            pos, vel = _slot_state(plan, j, stamp)
            out.append(SwarmSample(
                sysid=j + 1, stamp_ms=stamp, pos_ned_m=pos, vel_ned_m_s=vel, roll_rad=0.0,
                pitch_rad=0.0, yaw_rad=0.0, yaw_rate_rad_s=0.0, member=j, slot=j, phase=6,
                decision=int(Mode.LEAD if j == 0 else Mode.FOLLOW), shape_code=shape,
                shape_generation=0, mission_t_s=max(0.0, (stamp - START_MS) / 1000.0),
                health=4, spacing_m=plan.spec.spacing_m,
            ))  # fmt: skip
    return out


def run_case(plan: TroopPlan, case: str, ticks: int) -> tuple[float, float]:
    """CPU us per tick of one fresh runtime: the whole tick (begin_tick + step +
    publish_tick + write_row, the loop's calls) and its write_row part."""
    own = 0 if case == "leader" else 1
    off_m = np.array([-6.0, 14.0, 0.0]) if case == "follower 15 m off" else np.zeros(3)
    last_ms = START_MS + (WARMUP_TICKS + ticks) * TICK_MS
    link = BenchLink(peer_samples(plan, own, last_ms))
    with tempfile.TemporaryDirectory(prefix="troop_tick_") as tmp:
        logs = RunLogs(Path(tmp), f"m{own}", echo=False)
        rt = TroopRuntime(plan, own, link, logs, stamp_ages=True, lockstep=True,  # type: ignore[arg-type]
                          publish_hz=1000.0 / PUBLISH_MS)  # fmt: skip
        rt.open(Path(tmp))
        cpu = after = 0.0
        try:
            for k in range(WARMUP_TICKS + ticks):
                stamp = START_MS + k * TICK_MS
                link.deliver(stamp - 1)  # published at earlier ticks
                pos, vel = _slot_state(plan, own, stamp)
                wobble = 0.3 * math.sin(0.7 * stamp / 1000.0)
                state = VehicleState(pos + off_m + wobble, vel, np.array([1.0, 0, 0, 0]),
                                     np.zeros(3), stamp)  # fmt: skip
                tick = Tick(stamp / 1000.0, TICK_MS / 1000.0, stamp, k)
                t0 = time.process_time()
                rt.begin_tick(tick)
                rt.step(state)
                rt.publish_tick(state, 6, 4)
                t1 = time.process_time()
                rt.write_row()
                t2 = time.process_time()
                if k >= WARMUP_TICKS:
                    cpu += t2 - t0
                    after += t2 - t1
        finally:
            rt.close()
            logs.close()
    if link.published == 0:
        raise RuntimeError("troop tick bench: the runtime published nothing")
    return cpu / ticks * 1e6, after / ticks * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=500)
    ap.add_argument("--sizes", type=int, nargs="*", default=list(SIZES))
    args = ap.parse_args()
    t_start = time.monotonic()
    print(f"machine: {machine_line()}")
    print(
        "troop tick: TroopRuntime begin_tick + step + publish_tick + write_row, fake link, "
        "lockstep, diamond 10 m; CPU us per tick (time.process_time), "
        f"median of {args.repeats} x {args.ticks}"
    )
    print()
    print(f"     N  {CASES[0]:>17}  {'after set-point':>15}  {CASES[1]:>17}  {CASES[2]:>17}"
          "  fleet cores (N x 50 Hz)")  # fmt: skip
    print("-" * 105)
    for n in args.sizes:
        plan = bench_plan(n)
        runs = [[run_case(plan, case, args.ticks) for _ in range(args.repeats)] for case in CASES]
        us = [statistics.median(r[0] for r in case_runs) for case_runs in runs]
        after = statistics.median(r[1] for r in runs[0])
        cores = n * 50.0 * us[0] / 1e6
        print(f"{n:6d}  {us[0]:17.1f}  {after:15.1f}  {us[1]:17.1f}  {us[2]:17.1f}  "
              f"{cores:23.2f}")  # fmt: skip
    print()
    print(f"(whole run {time.monotonic() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
