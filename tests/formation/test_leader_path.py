"""The troop path (companion/formation/leader_path.py): detour clearance for every member,
re-timing never faster than the original, and the original path resumed afterwards."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st

from companion.control.references import Reference
from companion.formation.detour import densify_path, path_clearance_m
from companion.formation.leader_path import V_FLOOR_M_S, TabulatedReference
from companion.formation.plan import TroopPlan, troop_plan
from companion.mission import MissionFile, ObstacleSpec, build_reference, load_mission
from tests.conftest import ROOT
from tests.troop_missions import straight_troop
from uavcore.schema import ConfigError

MISSIONS = ROOT / "configs" / "missions"
SPEED_TOL_M_S = 0.01
"""Central differences of the re-timed table against the original's analytic velocity."""


@pytest.fixture(scope="module")
def obstacle_mission() -> MissionFile:
    return load_mission(MISSIONS / "paper_obstacles.toml")


@pytest.fixture(scope="module")
def obstacle_plan(obstacle_mission: MissionFile) -> TroopPlan:
    return troop_plan(obstacle_mission)


def _original(m: MissionFile) -> tuple[Reference, float]:
    return build_reference(m, m.troop_anchor_ned_m)


def _table(plan: TroopPlan) -> TabulatedReference:
    ref = plan.path.reference
    assert isinstance(ref, TabulatedReference)
    return ref


def _original_samples(m: MissionFile, plan: TroopPlan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The original reference at the table's sample times before re-timing: (t, p, v)."""
    base, duration = _original(m)
    t = np.linspace(0.0, duration, len(_table(plan).t_s))
    p = np.array([base.sample(float(x)).pos_ned_m for x in t])
    v = np.array([base.sample(float(x)).vel_ned_m_s for x in t])
    return t, p, v


def _member_tracks(plan: TroopPlan, path_ned_m: np.ndarray) -> list[np.ndarray]:
    off = plan.offsets(plan.spec.shape, plan.spec.spacing_m)
    return [path_ned_m + o for o in off]


def test_path_points_stay_on_or_outside_every_detour_circle(obstacle_plan: TroopPlan) -> None:
    q = _table(obstacle_plan).pos_ned_m
    assert obstacle_plan.path.circles
    for c in obstacle_plan.path.circles:
        r = np.hypot(q[:, 0] - c.centre_ne_m[0], q[:, 1] - c.centre_ne_m[1])
        assert float(np.min(r)) >= c.radius_m - 1e-6
        assert float(np.min(r)) <= c.radius_m + 1e-6  # the path does go round it


def test_every_member_keeps_the_safety_distance_along_the_path(
    obstacle_mission: MissionFile, obstacle_plan: TroopPlan
) -> None:
    plan = obstacle_plan
    q = densify_path(_table(plan).pos_ned_m, 0.1)
    s_d, margin = plan.safety_distance_m, obstacle_mission.avoidance.margin_m
    assert s_d == 20.0
    for o in plan.obstacles:
        # The leader keeps safety distance + extent + margin ...
        assert path_clearance_m(q, o) >= s_d + plan.extent_m + margin - 1e-3
        # ... so every slot (within the extent of the leader) keeps the safety distance.
        for track in _member_tracks(plan, q):
            assert path_clearance_m(track, o) >= s_d + margin - 1e-3
    # The original path would not have: the detour is needed.
    _, p, _ = _original_samples(obstacle_mission, plan)
    assert min(path_clearance_m(p, o) for o in plan.obstacles) < s_d


def test_retimed_path_is_never_faster_than_the_original(
    obstacle_mission: MissionFile, obstacle_plan: TroopPlan
) -> None:
    tab = _table(obstacle_plan)
    t, p, v = _original_samples(obstacle_mission, obstacle_plan)
    # Step by step: plan length over re-timed duration vs the original's speed (where the
    # original stands still the detour is flown at the documented floor speed).
    dq = np.linalg.norm(np.diff(tab.pos_ned_m, axis=0), axis=1)
    dtau = np.diff(tab.t_s)
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert np.all(dtau >= np.diff(t) - 1e-12)  # time only stretches
    allowed = np.maximum(dp / np.diff(t), V_FLOOR_M_S)
    assert np.all(dq / dtau <= allowed + 1e-9)
    # The velocity the leader is fed forward, sample by sample.
    speed = np.linalg.norm(tab.vel_ned_m_s, axis=1)
    assert np.all(speed <= np.maximum(np.linalg.norm(v, axis=1), V_FLOOR_M_S) + SPEED_TOL_M_S)
    # The bypass makes the mission longer, not shorter.
    assert obstacle_plan.path.extra_time_s > 0.0
    base_duration = _original(obstacle_mission)[1]
    assert obstacle_plan.path.duration_s == pytest.approx(
        base_duration + obstacle_plan.path.extra_time_s
    )


def test_outside_the_detours_the_path_is_the_original_shifted_in_time(
    obstacle_mission: MissionFile, obstacle_plan: TroopPlan
) -> None:
    tab = _table(obstacle_plan)
    t, p, _ = _original_samples(obstacle_mission, obstacle_plan)
    moved = np.any(np.abs(tab.pos_ned_m - p) > 1e-9, axis=1)
    assert moved.any() and not moved[0] and not moved[-1]
    shift = tab.t_s - t
    # Between detour regions the shift is constant; it grows region by region.
    runs = np.flatnonzero(np.diff(moved.astype(int)))  # edges of the moved regions
    assert len(runs) == 2 * len(obstacle_plan.path.circles)  # one region per obstacle
    edges = [0, *(runs + 1).tolist(), len(t)]
    shifts = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):  # unmoved stretches
        seg = shift[a:b]
        np.testing.assert_allclose(seg, seg[0], atol=1e-9)
        shifts.append(float(seg[0]))
    assert shifts[0] == 0.0 and all(np.diff(shifts) > 0.0)
    assert shifts[-1] == pytest.approx(obstacle_plan.path.extra_time_s)
    # It resumes the original path: same end point, and the same positions at the same
    # progress after the last bypass.
    base, duration = _original(obstacle_mission)
    ref = obstacle_plan.path.reference
    np.testing.assert_allclose(ref.sample(obstacle_plan.path.duration_s).pos_ned_m,
                               base.sample(duration).pos_ned_m, atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(tab.pos_ned_m[-1], p[-1], atol=1e-9)
    last_moved = int(np.flatnonzero(moved)[-1])
    for x in np.linspace(t[last_moved + 1], duration, 25):
        np.testing.assert_allclose(ref.sample(x + shifts[-1]).pos_ned_m,
                                   base.sample(x).pos_ned_m, atol=1e-3)  # fmt: skip
    first_moved = int(np.flatnonzero(moved)[0])
    for x in np.linspace(0.0, t[first_moved - 1], 25):  # before the first bypass: unchanged
        np.testing.assert_allclose(ref.sample(x).pos_ned_m, base.sample(x).pos_ned_m, atol=1e-3)
    # The altitude is held through the bypasses (the paper's constant-altitude avoidance).
    np.testing.assert_allclose(tab.pos_ned_m[moved, 2], p[moved, 2], atol=1e-9)


def test_without_obstacles_the_path_is_the_mission_reference() -> None:
    m = load_mission(MISSIONS / "paper_free.toml")
    plan = troop_plan(m)
    base, duration = _original(m)
    assert plan.path.circles == () and plan.path.extra_time_s == 0.0
    assert plan.path.duration_s == duration
    assert type(plan.path.reference) is type(base) and plan.path.reference == base
    for x in np.linspace(0.0, duration, 50):
        a, b = plan.path.reference.sample(float(x)), base.sample(float(x))
        np.testing.assert_array_equal(a.pos_ned_m, b.pos_ned_m)
        np.testing.assert_array_equal(a.vel_ned_m_s, b.vel_ned_m_s)


# --- random single obstacles on a straight waypoint mission -----------------------------

STRAIGHT = straight_troop(north_m=150.0)


@pytest.fixture(scope="module")
def straight(tmp_path_factory: pytest.TempPathFactory) -> MissionFile:
    path = tmp_path_factory.mktemp("straight") / "straight.toml"
    path.write_text(STRAIGHT)
    return load_mission(path)


@settings(max_examples=40, deadline=None)
@given(
    cn=st.floats(20.0, 130.0),
    ce=st.floats(-45.0, 45.0),
    hn=st.floats(0.5, 15.0),
    he=st.floats(0.5, 15.0),
    safety=st.sampled_from([5.0, 20.0, 30.0]),
)
def test_random_obstacle_detour_keeps_the_clearance(
    straight: MissionFile, cn: float, ce: float, hn: float, he: float, safety: float
) -> None:
    obstacle = ObstacleSpec(north_min_m=cn - hn, north_max_m=cn + hn, east_min_m=ce - he,
                            east_max_m=ce + he, name="box")  # fmt: skip
    m = dataclasses.replace(straight, obstacle=(obstacle,),
                            avoidance=dataclasses.replace(straight.avoidance,
                                                          safety_distance_m=safety))  # fmt: skip
    try:
        plan = troop_plan(m, "<straight>")
    except ConfigError as exc:
        assert exc.key == "obstacle" and "'box'" in exc.allowed
        reject()
    (o,) = plan.obstacles
    q = densify_path(_table(plan).pos_ned_m, 0.25)
    assert path_clearance_m(q, o) >= safety + plan.extent_m - 1e-6
    for track in _member_tracks(plan, q):
        assert path_clearance_m(track, o) >= safety - 1e-6
    # Re-timing: never faster than the original, and the end point is the original's.
    tab = _table(plan)
    base, duration = _original(m)
    dq = np.linalg.norm(np.diff(tab.pos_ned_m, axis=0), axis=1)
    t = np.linspace(0.0, duration, len(tab.t_s))
    p = np.array([base.sample(float(x)).pos_ned_m for x in t])
    dp = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert np.all(dq / np.diff(tab.t_s) <= np.maximum(dp / np.diff(t), V_FLOOR_M_S) + 1e-9)
    np.testing.assert_allclose(tab.pos_ned_m[-1], base.sample(duration).pos_ned_m, atol=1e-9)
    # A detour (and extra time) exactly when the original path entered the detour circle.
    (c,) = plan.path.circles
    d_min = float(np.min(np.hypot(p[:, 0] - c.centre_ne_m[0], p[:, 1] - c.centre_ne_m[1])))
    if d_min >= c.radius_m:
        assert plan.path.extra_time_s == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(tab.pos_ned_m, p, atol=1e-9)
    else:
        assert plan.path.extra_time_s > 0.0
