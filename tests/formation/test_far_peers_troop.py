"""Far peers at a lower rate in the troop's closed loop (sitl_sim/troop_loop.py, point
mass): with far peers at 2 Hz the members receive far fewer samples, yet shape changes
that make members cross fly exactly as at the full rate (what a far peer says cannot
move a member: it is beyond everything that acts on it), and a leader loss still
promotes the next member, keeping the protected region."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.control.gains import GainsFile, load_gains
from companion.formation.member import Mode
from companion.formation.plan import TroopPlan, troop_plan
from companion.mission import load_mission
from sitl_sim.troop_loop import TroopResult, simulate_troop
from tests.conftest import ROOT
from tests.troop_missions import straight_troop
from uavcore.airframe import Airframe, load_airframe

EVENTS = """approach_speed_m_s = 4.0
[[formation.events]]
t_s = 5.0
shape = "column"
[[formation.events]]
t_s = 57.0
shape = "diamond"
"""
"""Line -> column -> diamond, each change flown: with 8 members at 15 m the slots move up
to ~105 m, 51 s at 4 m/s (at 30 s, as this test had it, the second change came while
the first still ran and was skipped: the mission plan now refuses that)."""


@pytest.fixture(scope="module")
def x500() -> Airframe:
    return load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")


@pytest.fixture(scope="module")
def gains() -> GainsFile:
    return load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")


def _plan(tmp_path: Path, far_peer_m: float, extra: str = EVENTS) -> TroopPlan:
    far = f"far_peer_m = {far_peer_m}\n" if far_peer_m else ""
    text = straight_troop("far", north_m=300.0, cruise_speed_m_s=3.0, vehicles=8,
                          shape="line", spacing_m=15.0, extra=far + extra)  # fmt: skip
    p = tmp_path / f"far{far_peer_m}.toml"
    p.write_text(text)
    return troop_plan(load_mission(p))


def _fly(plan: TroopPlan, x500: Airframe, gains: GainsFile, **kw: object) -> TroopResult:
    starts = plan.offsets(plan.spec.shape, plan.spec.spacing_m) + np.array([0.0, 0.0, -10.0])
    return simulate_troop(plan, x500, gains, starts, plant="point_mass", **kw)  # type: ignore[arg-type]


def _airborne_min_distance_m(res: TroopResult, alive: list[int] | None = None) -> float:
    p = res.pos_ned_m if alive is None else res.pos_ned_m[:, alive]
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)
    idx = np.arange(p.shape[1])
    d[:, idx, idx] = np.inf
    return float(np.min(d))


def test_crossing_shape_changes_keep_the_protected_region(
    tmp_path: Path, x500: Airframe, gains: GainsFile
) -> None:
    full = _fly(_plan(tmp_path, 0.0), x500, gains)
    plan_far = _plan(tmp_path, 25.0)
    far = _fly(plan_far, x500, gains)
    # far peers held back: 70 % of the samples are delivered on this path (the compact
    # diamond, flown since the second change, has more peers near)
    assert far.samples_delivered < 0.75 * full.samples_delivered
    assert full.samples_delivered == 7 * 8 * len(range(0, len(full.t_s), 5))
    # the same flight to the bit: no member ever used what a far peer did not send
    assert np.array_equal(full.pos_ned_m, far.pos_ned_m)
    assert np.array_equal(full.mode, far.mode) and np.array_equal(full.slot, far.slot)
    assert _airborne_min_distance_m(far) >= 10.0
    assert np.all(np.isfinite(far.finished_at_s))  # every member finished the mission
    # both changes flown: before landing the troop holds the diamond (the last shape)
    j = int(np.searchsorted(far.t_s, float(np.min(far.finished_at_s)) - 2.0))
    rel = far.pos_ned_m[j, :, :2] - far.pos_ned_m[j, 0, :2]
    diamond = plan_far.offsets("diamond", 15.0)[:, :2]
    gap = np.linalg.norm(rel[:, None, :] - diamond[None, :, :], axis=2).min(axis=1)
    assert np.all(gap < 2.0), gap


def test_leader_loss_promotes_with_far_peers(
    tmp_path: Path, x500: Airframe, gains: GainsFile
) -> None:
    plan = _plan(tmp_path, 25.0, extra="")
    res = _fly(plan, x500, gains, kill={0: 10.0})
    after = res.t_s > 12.0
    assert np.all(res.mode[after, 0] == -1)
    assert np.any(res.mode[after, 1:] == int(Mode.LEAD))  # a member was promoted
    assert _airborne_min_distance_m(res) >= 10.0
    assert np.all(np.isfinite(res.finished_at_s[1:]))
