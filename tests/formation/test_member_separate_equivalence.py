"""TroopMember._separate with its float pre-test (no peer within reach: nothing to do)
gives what the array code it skips gave, frozen below (do not optimise it): the same
reference bits, the same ``active`` flag, the same errors. Random troops of 2 to 12
members near and far, present, absent and stale peers, hostile values."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from companion.control.references import ReferenceSample
from companion.formation.member import Mode, OwnState, PeerView, TroopMember
from companion.formation.plan import TroopPlan, troop_plan
from companion.formation.separation import separation_correction_rows
from companion.mission import load_mission
from tests.conftest import ROOT

MISSION = ROOT / "configs" / "missions" / "paper_free.toml"


def _frozen_as_vector(x: Any, n: int, name: str) -> np.ndarray:
    a = np.array(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} numbers, got shape {np.shape(x)}")
    if not all(map(math.isfinite, a.tolist())):
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")
    a.setflags(write=False)
    return a


def _frozen_separate(m: TroopMember, own: OwnState, ref: ReferenceSample) -> Any:
    if not m._known.order:
        return ref, False
    own_pos = _frozen_as_vector(own.pos_ned_m, 3, "own_pos_ned_m")
    own_vel = _frozen_as_vector(own.vel_ned_m_s, 3, "own_vel")
    pos, vel = m._known.extrapolated()
    if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
        raise ValueError("peer positions and velocities must be finite")
    params = m._leader_separation if m._mode is Mode.LEAD else m.plan.separation
    c = separation_correction_rows(own_pos, pos, params, own_vel, vel)
    if not c.active:
        return ref, False
    return ReferenceSample(ref.pos_ned_m + c.dpos_ned_m, ref.vel_ned_m_s + c.dvel_ned_m_s,
                           ref.acc_ned_m_s2 + c.dacc_ned_m_s2, ref.yaw_rad), True  # fmt: skip


def _plan(n: int) -> TroopPlan:
    m = load_mission(MISSION)
    assert m.formation is not None
    spec = dataclasses.replace(m.formation, vehicles=n, shape="line", spacing_m=20.0)
    return troop_plan(dataclasses.replace(m, formation=spec))


def _odd(rng: np.random.Generator) -> float:
    return float(rng.choice([math.nan, math.inf, -math.inf]))


def _case(rng: np.random.Generator, plan: TroopPlan) -> tuple[TroopMember, OwnState]:
    m = TroopMember(plan, int(rng.integers(0, plan.n)))
    m._mode = Mode.LEAD if rng.random() < 0.3 else Mode.FOLLOW
    own_pos = rng.normal(scale=20.0, size=3)
    reach = plan.separation.activation_distance_m
    hostile = rng.random() < 0.1
    for tick in range(int(rng.integers(1, 3))):
        views = {}
        for k in range(plan.n):
            if k == m.member or (tick and rng.random() < 0.3):
                continue  # absent this tick
            d = float(rng.choice([0.5, reach - 1.0, reach, reach + 1e-6, reach + 1.0, 40.0]))
            u = rng.normal(size=3)
            pos = own_pos + d * u / np.linalg.norm(u)
            vel = rng.normal(scale=float(rng.choice([0.0, 1.0, 5.0])), size=3)
            age = float(rng.choice([0.0, 0.05, rng.uniform(0.0, 2.0 * plan.spec.leader_timeout_s)]))
            if hostile and rng.random() < 0.3:
                [pos, vel][int(rng.integers(2))][int(rng.integers(3))] = _odd(rng)
            views[k] = PeerView(member=k, pos_ned_m=pos, vel_ned_m_s=vel, age_s=age)
        m._known.ingest_views(10.0 + tick * 0.02, views)
    vel = rng.normal(size=3)
    pos_arg: Any = own_pos
    if hostile and rng.random() < 0.3:
        (own_pos if rng.random() < 0.5 else vel)[int(rng.integers(3))] = _odd(rng)
    if rng.random() < 0.05:
        pos_arg = own_pos.tolist()
    return m, OwnState(pos_arg, vel)


def _outcome(fn: Any, *args: Any) -> Any:
    try:
        ref, active = fn(*args)
    except ValueError as exc:
        return ("raised", str(exc))
    return (active, ref.pos_ned_m.tobytes(), ref.vel_ned_m_s.tobytes(),
            ref.acc_ned_m_s2.tobytes(), ref.yaw_rad)  # fmt: skip


@pytest.mark.parametrize("n", [2, 3, 6, 12])
def test_separate_is_the_original(n: int) -> None:
    plan = _plan(n)
    rng = np.random.default_rng(100 + n)
    ref = ReferenceSample(np.array([1.0, 2.0, -10.0]), np.array([0.5, 0.0, 0.0]), np.zeros(3))
    seen = {"active": 0, "inactive": 0, "raised": 0}
    for _ in range(1500):
        m, own = _case(rng, plan)
        got = _outcome(m._separate, own, ref)
        assert got == _outcome(_frozen_separate, m, own, ref)
        seen["raised" if got[0] == "raised" else "active" if got[0] else "inactive"] += 1
    assert min(seen.values()) > 0, seen
