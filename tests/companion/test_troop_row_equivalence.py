"""TroopRuntime.write_row (one format operation and one write) gives the troop.csv
bytes of the csv.writer row it replaced, frozen below (do not optimise it): random
member outputs and states, and odd cells (a shape name csv must quote, numpy scalars,
no leader, negative zero, large values)."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from companion.control.references import ReferenceSample
from companion.formation.member import MemberOutput, Mode
from companion.formation.plan import troop_plan
from companion.mission import load_mission
from companion.runtime.clock import Tick
from companion.runtime.logs import RunLogs
from companion.runtime.troop import TroopRuntime
from tests.companion.test_troop_runtime import FakeLink

ROOT = Path(__file__).resolve().parents[2]


def _frozen_row(rt: TroopRuntime, tick: Tick, out: MemberOutput, phase_code: int) -> list[Any]:
    m = rt.member
    r = out.reference.pos_ned_m
    f = rt.frame
    fresh = int(np.count_nonzero(f.age_s[f.order_idx] < rt.plan.spec.leader_timeout_s))
    return [
        f"{tick.t_s:.3f}", tick.stamp_ms, phase_code, out.mode.name.lower(),
        "" if out.leader is None else out.leader, f"{out.mission_t_s:.3f}", m.slot,
        m.shape, m.generation, f"{m.spacing_m:g}", fresh, int(out.separation_active),
        int(out.approaching), int(m.in_transition(tick.t_s)), f"{r[0]:.3f}",
        f"{r[1]:.3f}", f"{r[2]:.3f}",
    ]  # fmt: skip


def test_write_row_matches_the_original(tmp_path: Path) -> None:
    path = ROOT / "configs" / "missions" / "paper_free.toml"
    plan = troop_plan(load_mission(path), path)
    logs = RunLogs(tmp_path, "m1", echo=False)
    rt = TroopRuntime(plan, 1, FakeLink(), logs, stamp_ages=True, lockstep=True,  # type: ignore[arg-type]
                      publish_hz=10.0)  # fmt: skip
    rt.open(tmp_path)
    want = io.StringIO(newline="")
    w = csv.writer(want)
    rng = np.random.default_rng(21)
    for i in range(3000):
        stamp: Any = int(rng.integers(0, 2**31))
        if i % 50 == 7:
            stamp = np.int64(stamp)
        tick = Tick(float(rng.uniform(0.0, 1e4)), 0.02, stamp, i)
        rt._tick = tick
        pos = rng.normal(scale=float(rng.choice([1e-4, 10.0, 1e7])), size=3)
        if i % 40 == 3:
            pos[0] = -0.0
        ref = ReferenceSample(pos, np.zeros(3), np.zeros(3))
        out = MemberOutput(
            reference=ref, mode=Mode(int(rng.integers(0, 6))),
            leader=None if rng.random() < 0.2 else int(rng.integers(0, 3)),
            mission_t_s=float(rng.choice([-1.0, rng.uniform(0.0, 300.0)])), finished=False,
            land_now=False, separation_active=bool(rng.random() < 0.3),
            approaching=bool(rng.random() < 0.3), notes=(),
        )  # fmt: skip
        m = rt.member
        m.shape = str(rng.choice(["line", "diamond", "odd, name", 'q"uote', "wedge"]))
        m.generation = int(rng.integers(0, 65536))
        m.spacing_m = float(rng.choice([10.0, 12.5, 1e-7, 3e6]))
        if i % 30 == 5:
            m.spacing_m = np.float64(m.spacing_m)  # type: ignore[assignment]
        rt.frame.age_s[:3] = rng.uniform(0.0, 6.0, size=3)
        rt.frame.order_idx = np.array([0, 2][: int(rng.integers(0, 3))], dtype=np.intp)
        rt.last = out
        phase_code = int(rng.choice([6, 7, 255]))
        w.writerow(_frozen_row(rt, tick, out, phase_code))
        rt._row_phase = phase_code  # what publish_tick leaves for the row
        rt.write_row()
        assert rt.last is None
    rt.close()
    logs.close()
    got = (tmp_path / "troop.csv").read_bytes().decode("utf-8").split("\r\n", 1)[1]
    assert got == want.getvalue()
