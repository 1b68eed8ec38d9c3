"""The troop in closed loop (sitl_sim/troop_loop.py, in process, no sockets): the paper's
Section IV results and the formation's failure handling, against stored thresholds.

Thresholds: tests/data/formation_thresholds.toml (measured, then given a margin; each
says what was measured). The paper missions fly on the 6-DOF physics plant; the many-run
property test on the point-mass plant. Spec limits (the 20 m safety distance, the 10 m
protected region, the paper's 0.5 m formation band) come from the missions and are not
loosened.
"""

from __future__ import annotations

import dataclasses
import tempfile
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st

from companion.control.gains import GainsFile, load_gains
from companion.formation.detour import path_clearance_m
from companion.formation.member import Mode
from companion.formation.plan import TroopPlan, troop_plan
from companion.mission import MissionFile, load_mission
from sitl_sim.troop_loop import ShapeCommandAt, TroopResult, simulate_troop
from tests.conftest import ROOT
from tests.troop_missions import straight_troop
from uavcore.airframe import Airframe, load_airframe
from uavcore.schema import ConfigError

MISSIONS = ROOT / "configs" / "missions"
TH = tomllib.loads((ROOT / "tests" / "data" / "formation_thresholds.toml").read_text())
BAND_M = TH["formation_band_m"]
ALT = -10.0
START_SETS = {
    # Followers on their own sides of the leader, off their slots.
    "side": [[0.0, 0.0, ALT], [-12.0, 5.0, ALT], [-3.0, -25.0, ALT]],
    # Each follower starts on the other's side: they must pass the leader and each other.
    "crossing": [[0.0, 0.0, ALT], [5.0, -15.0, ALT], [-20.0, 10.0, ALT]],
}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def x500() -> Airframe:  # module-scoped (conftest's x500 is per test)
    return load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")


@pytest.fixture(scope="module")
def gains() -> GainsFile:
    return load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")


def _mission(name: str) -> MissionFile:
    return load_mission(MISSIONS / f"{name}.toml")


def _with_loss_action(m: MissionFile, action: Literal["hold", "land", "promote"]) -> TroopPlan:
    assert m.formation is not None
    f = dataclasses.replace(m.formation, on_leader_loss=action)
    return troop_plan(dataclasses.replace(m, formation=f))


def _slot_starts(plan: TroopPlan) -> np.ndarray:
    """Every member hovering at its slot of the initial shape, the leader at the path start."""
    return plan.offsets(plan.spec.shape, plan.spec.spacing_m) + np.array([0.0, 0.0, ALT])


# --- metrics -------------------------------------------------------------------------------


def formation_error_m(res: TroopResult, shapes: Sequence[tuple[float, str, float]] = (),
                      leader: int = 0) -> np.ndarray:  # fmt: skip
    """(k, n) separation error per member [m]: the larger of |dX|, |dY| between its position
    relative to ``leader`` and its slot offset relative to the leader's slot. ``shapes``:
    (time [s], shape, spacing [m]) in force from that time (default: the initial shape)."""
    plan = res.plan
    sched = [(0.0, plan.spec.shape, plan.spec.spacing_m), *shapes]
    err = np.zeros(res.pos_ned_m.shape[:2])
    for k, t in enumerate(res.t_s):
        _, shape, spacing = [s for s in sched if s[0] <= t + 1e-9][-1]
        off = plan.offsets(shape, spacing)[res.slot[k]]
        rel = res.pos_ned_m[k, :, :2] - res.pos_ned_m[k, leader, :2]
        err[k] = np.max(np.abs(rel - (off[:, :2] - off[leader, :2])), axis=1)
    return err


def settled_from_s(t: np.ndarray, err: np.ndarray, band_m: float) -> float:
    """First time [s] from which ``err`` (k,) or (k, m) stays within ``band_m`` to the end."""
    e = err if err.ndim == 1 else np.max(err, axis=1)
    above = np.flatnonzero(e > band_m)
    if len(above) == 0:
        return float(t[0])
    assert above[-1] < len(t) - 1, (
        f"still outside the {band_m} m band at the end: {e[-1]:.2f} m; "
        f"{e[np.searchsorted(t, 0.5 * t[-1])]:.2f} m at {0.5 * t[-1]:.0f} s"
    )
    return float(t[above[-1] + 1])


def clearances_m(res: TroopResult) -> np.ndarray:
    """(n, obstacles) smallest plan-view distance of each member's track to each obstacle."""
    return np.array([[path_clearance_m(res.pos_ned_m[:, i, :], o) for o in res.plan.obstacles]
                     for i in range(res.plan.n)])  # fmt: skip


def _paper_step_mask(m: MissionFile, mission_t: np.ndarray) -> np.ndarray:
    """Samples inside a step transition of the paper path (plus the stored allowance)."""
    assert m.reference.paper is not None
    p = m.reference.paper
    extra = TH["paper_free"]["step_window_extra_s"]
    mask = np.zeros(len(mission_t), dtype=bool)
    for s in p.steps:
        mask |= (mission_t >= s.t_s) & (mission_t < s.t_s + p.step_time_s + extra)
    return mask


# --- paper Section IV-A: obstacle-free -----------------------------------------------


@pytest.fixture(scope="module", params=sorted(START_SETS))
def free_run(request: pytest.FixtureRequest, x500: Airframe, gains: GainsFile,
             ) -> tuple[str, MissionFile, TroopResult]:  # fmt: skip
    m = _mission("paper_free")
    starts = np.array(START_SETS[request.param])
    d = np.linalg.norm(starts[:, None] - starts[None], axis=2)
    assert np.min(d[~np.eye(3, dtype=bool)]) >= 10.0
    res = simulate_troop(troop_plan(m), x500, gains, starts, plant="physics")
    return request.param, m, res


def test_paper_free_converges_to_the_formation_and_keeps_it(
    free_run: tuple[str, MissionFile, TroopResult],
) -> None:
    name, _, res = free_run
    plan = res.plan
    # Every member finishes, together, at the end of the path.
    assert np.all(np.isfinite(res.finished_at_s))
    assert np.ptp(res.finished_at_s) <= 0.1
    assert res.mission_t_s[-1, 0] >= plan.path.duration_s
    err = formation_error_m(res)[:, 1:]
    t_conv = settled_from_s(res.t_s, err, BAND_M)
    assert t_conv <= TH["paper_free"][name]["convergence_time_max_s"], t_conv
    lim = TH["paper_free"]
    after = res.t_s >= t_conv
    rms = float(np.sqrt(np.mean(err[after] ** 2)))
    assert rms <= lim["separation_error_rms_max_m"], rms
    steady = res.t_s >= t_conv + lim["steady_after_s"]
    assert float(np.max(err[steady])) <= lim["steady_error_max_m"]
    # The 10 m protected region holds throughout, also while the followers converge.
    assert res.min_distance_m() >= plan.spec.min_separation_m


def test_paper_free_velocities_converge_to_the_leaders(
    free_run: tuple[str, MissionFile, TroopResult],
) -> None:
    """Figs 9-10: Vx, Vy of the followers converge to the leader's."""
    _, m, res = free_run
    err = formation_error_m(res)[:, 1:]
    t_conv = settled_from_s(res.t_s, err, BAND_M)
    done = np.nanmin(res.finished_at_s)
    after = (res.t_s >= t_conv) & (res.t_s < done)
    dv = np.linalg.norm(res.vel_ned_m_s[:, 1:, :2] - res.vel_ned_m_s[:, :1, :2], axis=2)
    lim = TH["paper_free"]
    settled = after & (res.t_s >= t_conv + lim["velocity_settle_s"])
    steady = settled & ~_paper_step_mask(m, res.mission_t_s[:, 0])
    assert steady.sum() > 0.5 * after.sum()
    assert float(np.max(dv[steady])) <= lim["velocity_diff_max_m_s"]
    assert float(np.sqrt(np.mean(dv[after] ** 2))) <= lim["velocity_diff_rms_max_m_s"]


# --- paper Section IV-B: obstacles -----------------------------------------------------


@pytest.fixture(scope="module")
def obstacle_run(x500: Airframe, gains: GainsFile) -> TroopResult:
    plan = troop_plan(_mission("paper_obstacles"))
    return simulate_troop(plan, x500, gains, START_SETS["side"], plant="physics")


def test_paper_obstacles_every_member_keeps_the_safety_distance(obstacle_run: TroopResult) -> None:
    res = obstacle_run
    plan = res.plan
    assert plan.safety_distance_m == 20.0 and len(plan.obstacles) == 2
    clear = clearances_m(res)
    assert float(np.min(clear)) >= plan.safety_distance_m, clear
    assert res.min_distance_m() >= plan.spec.min_separation_m
    assert np.all(np.isfinite(res.finished_at_s))
    assert np.min(res.finished_at_s) >= plan.path.duration_s - 0.1  # bypasses take time


def test_paper_obstacles_keeps_the_formation_through_the_bypasses(
    obstacle_run: TroopResult,
) -> None:
    res = obstacle_run
    err = formation_error_m(res)[:, 1:]
    t_conv = settled_from_s(res.t_s, err, BAND_M)
    lim = TH["paper_obstacles"]
    assert t_conv <= lim["convergence_time_max_s"], t_conv
    after = res.t_s >= t_conv  # within the band from here on, bypasses included
    assert float(np.sqrt(np.mean(err[after] ** 2))) <= lim["separation_error_rms_max_m"]
    steady = res.t_s >= t_conv + lim["steady_after_s"]
    assert float(np.max(err[steady])) <= lim["steady_error_max_m"]


# --- reconfiguration -----------------------------------------------------------------------

RECONFIG = straight_troop(
    "reconfig",
    north_m=220.0,
    cruise_speed_m_s=2.0,
    max_accel_m_s2=1.0,
    hold_after_s=2.0,
    vehicles=5,
    shape="v",
    description="5 vehicles: v -> line -> custom (mirrored v, slots swap) -> column (commanded)",
    extra="""transition_s = 8.0
approach_speed_m_s = 4.0
custom_offsets_m = [[0, 0, 0], [-15, -15, 0], [-15, 15, 0], [-30, -30, 0], [-30, 30, 0]]

[[formation.events]]
t_s = 8.0
shape = "line"
spacing_m = 15.0

[[formation.events]]
t_s = 26.0
shape = "custom"
""",
)
RECONFIG_SHAPES = [(8.0, "line", 15.0), (26.0, "custom", 15.0), (44.0, "column", 15.0)]
RECONFIG_COMMANDS = [
    ShapeCommandAt(44.0, "column", 15.0),  # accepted
    ShapeCommandAt(45.0, "v", 15.0),  # refused: the change to column is running
    ShapeCommandAt(46.0, "line", 10.0),  # refused: inside the separation term's reach
]


@pytest.fixture(scope="module")
def reconfig_run(tmp_path_factory: pytest.TempPathFactory, x500: Airframe, gains: GainsFile,
                 ) -> TroopResult:  # fmt: skip
    path = tmp_path_factory.mktemp("reconfig") / "reconfig.toml"
    path.write_text(RECONFIG)
    plan = troop_plan(load_mission(path), path)
    return simulate_troop(plan, x500, gains, _slot_starts(plan), plant="physics",
                          commands=RECONFIG_COMMANDS)  # fmt: skip


def test_reconfiguration_reaches_every_new_shape(reconfig_run: TroopResult) -> None:
    res = reconfig_run
    plan = res.plan
    assert np.all(np.isfinite(res.finished_at_s))
    # Mission time is loop time here (the leader starts at once): events fire on schedule.
    np.testing.assert_allclose(res.mission_t_s[:, 0], res.t_s, atol=1e-9)
    err = formation_error_m(res, RECONFIG_SHAPES)
    settle = TH["reconfiguration"]["settle_after_transition_max_s"]
    ends = [t for t, _, _ in RECONFIG_SHAPES[1:]] + [float(np.nanmin(res.finished_at_s))]
    busy = np.any(res.in_transition, axis=1)
    for (t0, shape, _), t_next in zip(RECONFIG_SHAPES, ends, strict=True):
        # the change lasts transition_s or longer (stretched to the approach speed)
        during = np.flatnonzero(busy & (res.t_s >= t0) & (res.t_s < t_next))
        assert len(during) > 0, shape
        t_done = float(res.t_s[during[-1]])
        assert t_done - t0 >= plan.spec.transition_s - 0.05
        window = (res.t_s >= t_done + settle) & (res.t_s < t_next)
        assert window.sum() > 0
        worst = float(np.max(err[window]))
        assert worst <= BAND_M, (shape, worst)
    # Every member agreed on the slots: the mirrored custom shape swaps 1 <-> 2 and 3 <-> 4.
    k_custom = int(np.searchsorted(res.t_s, 26.0 + 0.5 * plan.spec.transition_s))
    assert tuple(res.slot[k_custom]) == (0, 2, 1, 4, 3)
    for k in range(len(res.t_s)):
        assert sorted(res.slot[k]) == [0, 1, 2, 3, 4]


def test_reconfiguration_keeps_the_protected_region(reconfig_run: TroopResult) -> None:
    assert reconfig_run.min_distance_m() >= reconfig_run.plan.spec.min_separation_m


def test_commanded_changes_are_reported(reconfig_run: TroopResult) -> None:
    cmds = reconfig_run.commands
    assert [(t, shape) for t, shape, _ in cmds] == [(44.0, "column"), (45.0, "v"), (46.0, "line")]
    assert cmds[0][2] is None
    assert cmds[1][2] is not None and "in progress" in cmds[1][2]
    assert cmds[2][2] is not None and "separation" in cmds[2][2]
    # The accepted one is logged by the leader and adopted by every follower.
    lines = [(i, text) for t, i, text in reconfig_run.notes if 44.0 <= t < 45.0]
    for i in range(5):
        assert any(j == i and "-> column (15 m)" in text for j, text in lines), lines


# --- leader loss -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def promote_run(x500: Airframe, gains: GainsFile) -> TroopResult:
    plan = _with_loss_action(_mission("paper_free"), "promote")
    kill_t = TH["leader_loss"]["kill_at_s"]
    return simulate_troop(plan, x500, gains, _slot_starts(plan), plant="physics",
                          kill={0: kill_t})  # fmt: skip


def test_leader_loss_promote(promote_run: TroopResult) -> None:
    res = promote_run
    plan = res.plan
    kill_t = res.killed[0]
    t_lost = kill_t + plan.spec.leader_timeout_s + 0.1  # last sample's age + a publish period
    after = res.t_s >= t_lost
    assert np.all(res.mode[res.t_s >= kill_t, 0] == -1)
    live = after & (res.mode[:, 1] != Mode.DONE)
    assert np.all(res.mode[live, 1] == Mode.LEAD)
    assert np.all(res.mode[live & (res.mode[:, 2] != Mode.DONE), 2] == Mode.FOLLOW)
    assert any(i == 1 and "follow -> lead" in text for _, i, text in res.notes)
    # The promoted member continues the lost leader's mission time and finishes the mission.
    mt = res.mission_t_s[:, 1]
    assert np.all(np.diff(mt[res.t_s > 1.0]) > 0.0)
    np.testing.assert_allclose(mt[res.t_s > 0.1], res.t_s[res.t_s > 0.1], atol=0.05)
    assert np.isnan(res.finished_at_s[0]) and np.all(np.isfinite(res.finished_at_s[1:]))
    assert res.finished_at_s[1] == pytest.approx(plan.path.duration_s, abs=0.2)
    # Member 2 follows member 1 at the offset difference, once past the dead leader.
    err = formation_error_m(res, leader=1)[:, 2]
    sel = res.t_s >= kill_t
    t_ok = settled_from_s(res.t_s[sel], err[sel], BAND_M)
    assert t_ok - kill_t <= TH["leader_loss"]["promote_reconverge_max_s"], t_ok - kill_t
    # Member 1 flies the path at its own slot (the troop keeps its geometry).
    off = plan.offsets(plan.spec.shape, plan.spec.spacing_m)
    late = res.t_s >= t_ok
    path = np.array([plan.path.reference.sample(x).pos_ned_m for x in mt[late]])
    e1 = np.max(np.abs(res.pos_ned_m[late, 1, :2] - path[:, :2] - off[1, :2]), axis=1)
    assert float(np.max(e1)) <= BAND_M
    # The protected region holds, also against the dead leader holding where it was.
    assert res.min_distance_m() >= plan.spec.min_separation_m
    held = res.pos_ned_m[res.t_s >= kill_t + TH["leader_loss"]["dead_settle_s"], 0]
    assert float(np.max(np.ptp(held, axis=0))) <= TH["leader_loss"]["dead_drift_max_m"]


def test_leader_loss_hold(x500: Airframe, gains: GainsFile) -> None:
    plan = _with_loss_action(_mission("paper_free"), "hold")
    kill_t = TH["leader_loss"]["kill_at_s"]
    res = simulate_troop(plan, x500, gains, _slot_starts(plan), plant="physics",
                         kill={0: kill_t}, duration_s=kill_t + 15.0)  # fmt: skip
    t_lost = kill_t + plan.spec.leader_timeout_s + 0.1
    assert np.all(res.mode[res.t_s >= t_lost, 1:] == Mode.HOLD)
    assert np.all(res.mode[(res.t_s > 0.1) & (res.t_s < kill_t), 1:] == Mode.FOLLOW)
    # They stop and hold: no mission progress, no motion.
    late = res.t_s >= t_lost + TH["leader_loss"]["hold_settle_s"]
    speed = np.linalg.norm(res.vel_ned_m_s[late, 1:], axis=2)
    assert float(np.max(speed)) <= TH["leader_loss"]["hold_speed_max_m_s"]
    drift = np.ptp(res.pos_ned_m[late, 1:], axis=0)
    assert float(np.max(drift)) <= TH["leader_loss"]["hold_drift_max_m"]
    assert np.all(np.isnan(res.finished_at_s))
    assert res.min_distance_m() >= plan.spec.min_separation_m


def test_leader_loss_land(x500: Airframe, gains: GainsFile) -> None:
    plan = _with_loss_action(_mission("paper_free"), "land")
    kill_t = TH["leader_loss"]["kill_at_s"]
    res = simulate_troop(plan, x500, gains, _slot_starts(plan), plant="physics",
                         kill={0: kill_t}, duration_s=kill_t + 15.0)  # fmt: skip
    # Both followers report LAND (land_now); the loop then has nothing left to fly.
    assert np.all(res.mode[-1, 1:] == Mode.LAND)
    assert res.t_s[-1] <= kill_t + plan.spec.leader_timeout_s + 0.2
    for i in (1, 2):
        assert any(j == i and "follow -> land" in text for _, j, text in res.notes)
    assert np.all(np.isnan(res.finished_at_s))
    assert res.min_distance_m() >= plan.spec.min_separation_m


def test_follower_killed_the_others_keep_clear_and_finish(x500: Airframe, gains: GainsFile,
                                                        ) -> None:  # fmt: skip
    # Member 1 (right, behind) stops just before the leader's +10 m east step: the leader
    # steps to 10 m from where the dead follower holds, then the troop flies on.
    plan = troop_plan(_mission("paper_free"))
    kill_t = TH["follower_loss"]["kill_at_s"]
    res = simulate_troop(plan, x500, gains, _slot_starts(plan), plant="physics",
                         kill={1: kill_t})  # fmt: skip
    d = res.pair_distances_m()
    assert float(np.min(d[:, 1, :])) >= plan.spec.min_separation_m
    assert res.min_distance_m() >= plan.spec.min_separation_m
    assert np.isnan(res.finished_at_s[1])
    assert np.all(np.isfinite(res.finished_at_s[[0, 2]]))
    live = (res.t_s >= kill_t) & (res.mode[:, 0] != Mode.DONE)
    assert np.all(res.mode[live, 0] == Mode.LEAD)
    # The remaining follower is back in its slot once clear of the dead vehicle.
    err = formation_error_m(res)[:, 2]
    sel = res.t_s >= kill_t
    t_ok = settled_from_s(res.t_s[sel], err[sel], BAND_M)
    assert t_ok - kill_t <= TH["follower_loss"]["reconverge_max_s"], t_ok - kill_t


# --- property: random obstacles on a straight troop mission (point mass) -----------------

STRAIGHT = straight_troop(
    north_m=140.0,
    extra="""
[avoidance]
safety_distance_m = 20.0
margin_m = 2.0

[[obstacle]]
name = "box"
north_min_m = {n0}
north_max_m = {n1}
east_min_m = {e0}
east_max_m = {e1}
""",
)


@settings(max_examples=TH["property"]["examples"], deadline=None)
@given(
    # The detour radius is 36.1 m + r_c (r_c <= 14.2 m here): most centres 45-95 m north
    # keep start and goal outside it (the others are rejected by the planner and skipped);
    # |east| up to 45 m sometimes misses the path (no detour).
    cn=st.floats(45.0, 95.0),
    ce=st.floats(-45.0, 45.0),
    hn=st.floats(1.0, 10.0),
    he=st.floats(1.0, 10.0),
)
def test_random_obstacles_never_break_clearance_or_separation(
    x500: Airframe, gains: GainsFile, cn: float, ce: float, hn: float, he: float
) -> None:
    text = STRAIGHT.format(n0=cn - hn, n1=cn + hn, e0=ce - he, e1=ce + he)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "straight.toml"
        path.write_text(text)
        try:
            plan = troop_plan(load_mission(path), path)
        except ConfigError as exc:
            assert exc.key == "obstacle" and "'box'" in exc.allowed
            reject()
    res = simulate_troop(plan, x500, gains, _slot_starts(plan), plant="point_mass")
    assert np.all(np.isfinite(res.finished_at_s))
    clear = clearances_m(res)
    assert float(np.min(clear)) >= plan.safety_distance_m, clear
    assert res.min_distance_m() >= plan.spec.min_separation_m
