"""TroopMember (companion/formation/member.py) with hand-made peer views: modes, the
follower reference, leader loss, shape changes and the end of the mission."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import pytest

from companion.formation.assignment import assign_slots
from companion.formation.member import MemberOutput, Mode, OwnState, PeerView, TroopMember
from companion.formation.plan import TroopPlan, troop_plan
from companion.formation.shapes import SHAPES
from companion.mission import MissionFile, load_mission
from tests.conftest import ROOT

MISSIONS = ROOT / "configs" / "missions"
ALT = -10.0


@pytest.fixture(scope="module")
def free_mission() -> MissionFile:
    return load_mission(MISSIONS / "paper_free.toml")


@pytest.fixture(scope="module")
def plan(free_mission: MissionFile) -> TroopPlan:
    return troop_plan(free_mission, MISSIONS / "paper_free.toml")


@pytest.fixture(scope="module")
def obstacle_plan() -> TroopPlan:
    path = MISSIONS / "paper_obstacles.toml"
    return troop_plan(load_mission(path), path)


def _plan_with(m: MissionFile, **formation: object) -> TroopPlan:
    assert m.formation is not None
    spec = dataclasses.replace(m.formation, **formation)  # type: ignore[arg-type]
    return troop_plan(dataclasses.replace(m, formation=spec))


def _v(x: float, y: float, z: float = ALT) -> np.ndarray:
    return np.array([x, y, z], dtype=float)


def _own(pos: np.ndarray, vel: np.ndarray | None = None) -> OwnState:
    return OwnState(pos, np.zeros(3) if vel is None else vel)


def _view(member: TroopMember | int, pos: np.ndarray, age_s: float = 0.05, *,
          vel: np.ndarray | None = None, mode: Mode | None = None,
          mission_t_s: float = -1.0) -> PeerView:  # fmt: skip
    """A peer's view; given a TroopMember, its published shape/slot/generation/mode."""
    if isinstance(member, TroopMember):
        return PeerView(
            member=member.member,
            pos_ned_m=pos,
            vel_ned_m_s=np.zeros(3) if vel is None else vel,
            age_s=age_s,
            slot=member.slot,
            mode=int(member.mode if mode is None else mode),
            shape_code=member.shape_code,
            generation=member.generation,
            spacing_m=member.spacing_m,
            mission_t_s=mission_t_s,
        )
    return PeerView(member=member, pos_ned_m=pos, vel_ned_m_s=np.zeros(3) if vel is None else vel,
                    age_s=age_s, slot=member, mode=int(mode or Mode.LEAD),
                    mission_t_s=mission_t_s)  # fmt: skip


def _slot_pos(plan: TroopPlan, leader_pos: np.ndarray, slot: int) -> np.ndarray:
    return leader_pos + plan.offsets(plan.spec.shape, plan.spec.spacing_m)[slot]


# --- WAIT and FOLLOW ---------------------------------------------------------------------


def test_follower_waits_for_the_leader_and_holds_its_entry_point(plan: TroopPlan) -> None:
    m = TroopMember(plan, 1)
    entry = _v(-15.0, 5.0)
    out = m.step(0.0, _own(entry), {})  # leader never heard yet
    assert out.mode is Mode.WAIT and out.mission_t_s < 0.0 and not out.finished
    np.testing.assert_allclose(out.reference.pos_ned_m, entry)
    # The leader is heard but has not started its mission: still waiting, at the entry point
    # even though the vehicle has drifted (within the approach distance).
    lead = _view(0, _v(0.0, 0.0), mission_t_s=-1.0)
    for t in (0.1, 0.5, 1.0):
        out = m.step(t, _own(entry + _v(0.8, -0.6, 0.2)), {0: lead})
        assert out.mode is Mode.WAIT
        np.testing.assert_allclose(out.reference.pos_ned_m, entry)
        np.testing.assert_allclose(out.reference.vel_ned_m_s, 0.0)
    # The leader starts: follow.
    out = m.step(1.1, _own(entry), {0: _view(0, _v(0.0, 0.0), mission_t_s=0.0)})
    assert out.mode is Mode.FOLLOW and out.leader == 0


def test_follower_tracks_leader_plus_offset_with_velocity_feed_forward(plan: TroopPlan) -> None:
    leader_pos, leader_vel, age = _v(10.0, 0.0), np.array([2.0, -0.5, 0.0]), 0.2
    for member in (1, 2):
        m = TroopMember(plan, member)
        # Where the leader is now (extrapolated over the sample's age) plus the slot offset.
        target = _slot_pos(plan, leader_pos + leader_vel * age, member)
        out = m.step(3.0, _own(target, leader_vel),
                     {0: _view(0, leader_pos, age, vel=leader_vel, mission_t_s=5.0)})  # fmt: skip
        assert out.mode is Mode.FOLLOW and out.leader == 0
        assert not out.approaching and not out.separation_active
        np.testing.assert_allclose(out.reference.pos_ned_m, target, atol=1e-12)
        np.testing.assert_allclose(out.reference.vel_ned_m_s, leader_vel, atol=1e-12)
        assert out.mission_t_s == pytest.approx(5.0 + age)


def test_follower_far_from_its_slot_approaches_at_bounded_speed(plan: TroopPlan) -> None:
    big_l, speed = plan.spec.approach_distance_m, plan.spec.approach_speed_m_s
    lead = _view(0, _v(0.0, 0.0), mission_t_s=1.0)
    slot = _slot_pos(plan, _v(0.0, 0.0), 2)
    for dist in (2.5 * big_l, 40.0):  # far from its slot, far from every peer
        m = TroopMember(plan, 2)
        u = np.array([0.6, 0.8, 0.0])  # from the far side, away from the leader
        own = slot - dist * u
        out = m.step(0.0, _own(own), {0: lead})
        assert out.mode is Mode.FOLLOW and out.approaching
        step = out.reference.pos_ned_m - own
        assert np.linalg.norm(step) <= big_l + 1e-12  # never more than L ahead ...
        assert (
            np.linalg.norm(np.cross(step, u)) <= 1e-9 and float(step @ u) >= 0.0
        )  # ... on the way
        # Closing at the approach speed (the leader is at rest).
        np.testing.assert_allclose(out.reference.vel_ned_m_s, speed * u, atol=1e-12)
    # Just outside L the reference is (nearly) the slot itself: no jump where approach begins.
    m = TroopMember(plan, 2)
    own = slot - (big_l + 1e-6) * np.array([1.0, 0.0, 0.0])
    out = m.step(0.0, _own(own), {0: lead})
    np.testing.assert_allclose(out.reference.pos_ned_m, slot, atol=1e-5)
    # A peer in the way (inside the separation reach, ahead): the approach no longer
    # heads at it; it slides round it (the part of the approach towards the peer goes).
    m = TroopMember(plan, 2)
    ahead = np.array([0.0, 1.0, 0.0])
    own = slot - 40.0 * ahead
    near = _view(1, own + 11.0 * ahead, mode=Mode.FOLLOW, mission_t_s=1.0)
    out = m.step(0.0, _own(own), {0: lead, 1: near})
    assert out.approaching and out.separation_active
    toward = float(out.reference.vel_ned_m_s @ ahead)
    assert toward <= 0.0  # pushed back by the separation term, not driven on
    assert np.linalg.norm(out.reference.vel_ned_m_s[:2]) > 0.5 * speed  # still moving
    # A peer beside the way does not slow the approach.
    m = TroopMember(plan, 2)
    beside = _view(1, own + _v(11.0, 0.0, 0.0), mode=Mode.FOLLOW, mission_t_s=1.0)
    out = m.step(0.0, _own(own), {0: lead, 1: beside})
    assert float(out.reference.vel_ned_m_s @ ahead) > 0.0


# --- leader loss ---------------------------------------------------------------------------


def _fly_troop(
    plan: TroopPlan, t_end: float, dt: float = 0.1, dead: Mapping[int, float] | None = None
) -> list[dict[int, MemberOutput]]:
    """Step a troop in lockstep from its slots, each member at its reference (a perfect
    position loop) and seeing the others' samples of the previous tick; a member in ``dead``
    stops publishing at that time (its last sample ages). Returns every tick's outputs."""
    dead = dict(dead or {})
    members = [TroopMember(plan, i) for i in range(plan.n)]
    pos = {i: _slot_pos(plan, _v(0.0, 0.0), i) for i in range(plan.n)}
    last: dict[int, tuple[float, PeerView]] = {}
    ticks: list[dict[int, MemberOutput]] = []
    for k in range(round(t_end / dt) + 1):
        t = k * dt
        snapshot = dict(last)
        outs: dict[int, MemberOutput] = {}
        for i, mem in enumerate(members):
            if i in dead and t >= dead[i]:
                continue
            peers = {j: dataclasses.replace(v, age_s=t - s) for j, (s, v) in snapshot.items()
                     if j != i}  # fmt: skip
            out = mem.step(t, _own(pos[i]), peers)
            outs[i] = out
            pos[i] = np.array(out.reference.pos_ned_m)
            vel = np.array(out.reference.vel_ned_m_s)
            last[i] = (t, _view(mem, pos[i], 0.0, vel=vel, mission_t_s=out.mission_t_s))
        ticks.append(outs)
    return ticks


def test_leader_loss_promote_lowest_slot_leads_and_continues_mission_time(
    plan: TroopPlan,
) -> None:
    kill_t, timeout, dt = 5.0, plan.spec.leader_timeout_s, 0.1
    ticks = _fly_troop(plan, t_end=kill_t + timeout + 2.0, dt=dt, dead={0: kill_t})
    o1, o2 = ticks[-1][1], ticks[-1][2]
    assert o1.mode is Mode.LEAD and o1.leader == 1
    assert o2.mode is Mode.FOLLOW and o2.leader == 1
    # The promotion happens when the leader's last sample reaches the timeout.
    first_lead = next(k for k, outs in enumerate(ticks) if outs[1].mode is Mode.LEAD)
    assert first_lead * dt == pytest.approx(kill_t - dt + timeout)
    # The mission clock neither restarts nor loses time: the lost leader started at loop
    # time 0, so the promoted member's mission time is loop time on every tick.
    mt1 = np.array([outs[1].mission_t_s for outs in ticks[1:]])
    np.testing.assert_allclose(mt1, dt * np.arange(1, len(ticks)), atol=1e-9)
    assert o2.mission_t_s == pytest.approx(o1.mission_t_s, abs=1e-9)
    # The promoted leader flies the troop path at its own slot offset; the other follows
    # it at the offset difference.
    path = plan.path.reference.sample(o1.mission_t_s).pos_ned_m
    np.testing.assert_allclose(o1.reference.pos_ned_m, _slot_pos(plan, path, 1), atol=1e-9)
    off = plan.offsets(plan.spec.shape, plan.spec.spacing_m)
    np.testing.assert_allclose(o2.reference.pos_ned_m - o1.reference.pos_ned_m,
                               off[2] - off[1], atol=1e-9)  # fmt: skip


@pytest.mark.parametrize("action", ["hold", "land"])
def test_leader_loss_hold_or_land(free_mission: MissionFile, action: str) -> None:
    plan = _plan_with(free_mission, on_leader_loss=action)
    m = TroopMember(plan, 1)
    here = _slot_pos(plan, _v(5.0, 0.0), 1)
    out = m.step(0.0, _own(here), {0: _view(0, _v(5.0, 0.0), 0.05, mission_t_s=3.0)})
    assert out.mode is Mode.FOLLOW
    moved = here + _v(0.3, 0.2, 0.0)
    out = m.step(2.0, _own(moved), {0: _view(0, _v(5.0, 0.0), 2.05, mission_t_s=3.0)})
    want = Mode.HOLD if action == "hold" else Mode.LAND
    assert out.mode is want and out.leader is None
    assert out.land_now is (action == "land")
    assert not out.finished
    assert any("member 0 lost" in line for line in out.notes)
    if action == "hold":  # holds where it was (on land_now the runtime lands from here)
        np.testing.assert_allclose(out.reference.pos_ned_m, moved)
        np.testing.assert_allclose(out.reference.vel_ned_m_s, 0.0)
    # Sticky: the leader coming back does not undo it.
    out = m.step(2.5, _own(moved + 0.1), {0: _view(0, _v(6.0, 0.0), 0.05, mission_t_s=5.5)})
    assert out.mode is want and out.land_now is (action == "land")
    if action == "hold":
        np.testing.assert_allclose(out.reference.pos_ned_m, moved)


def test_members_with_the_same_views_elect_the_same_leader(free_mission: MissionFile) -> None:
    plan = _plan_with(free_mission, vehicles=5, shape="line", spacing_m=15.0)
    off = plan.offsets("line", 15.0)
    pos = {i: _v(0.0, 0.0) + off[i] for i in range(5)}
    members = [TroopMember(plan, i) for i in range(5)]
    fresh = {i: _view(i, pos[i], 0.05, mode=Mode.LEAD if i == 0 else Mode.FOLLOW,
                      mission_t_s=2.0) for i in range(5)}  # fmt: skip
    for i, m in enumerate(members):
        out = m.step(0.0, _own(pos[i]), {j: v for j, v in fresh.items() if j != i})
        assert out.mode is (Mode.LEAD if i == 0 else Mode.FOLLOW)
    # Members 0 and 1 go silent: 2 is elected by 2, 3 and 4 alike.
    stale = {j: dataclasses.replace(v, age_s=3.0) if j in (0, 1) else v for j, v in fresh.items()}
    leaders = {}
    for i in (2, 3, 4):
        out = members[i].step(1.0, _own(pos[i]), {j: v for j, v in stale.items() if j != i})
        leaders[i] = out.leader
        assert out.mode is (Mode.LEAD if i == 2 else Mode.FOLLOW)
    assert set(leaders.values()) == {2}


# --- shape changes ------------------------------------------------------------------------


def _troop_at_t0(plan: TroopPlan) -> tuple[list[TroopMember], dict[int, np.ndarray]]:
    members = [TroopMember(plan, i) for i in range(plan.n)]
    pos = {i: _slot_pos(plan, _v(0.0, 0.0), i) for i in range(plan.n)}
    members[0].step(0.0, _own(pos[0]), {})
    lead = _view(members[0], pos[0], mission_t_s=0.0)
    for i in range(1, plan.n):
        assert members[i].step(0.0, _own(pos[i]), {0: lead}).mode is Mode.FOLLOW
    return members, pos


def test_request_shape_accepted_and_refused(plan: TroopPlan) -> None:
    members, pos = _troop_at_t0(plan)
    leader = members[0]
    assert leader.mode is Mode.LEAD
    # Not leading.
    why = members[1].request_shape("line", 15.0, 1.0)
    assert why is not None and "not leading" in why
    # Inside the protected region: line at 10 m puts slots 10 m apart < 10 + 3 m.
    why = leader.request_shape("line", 10.0, 1.0)
    assert why is not None and "separation" in why and "13" in why
    assert leader.generation == 0 and leader.shape == "paper"
    why = leader.request_shape("hexagon", 15.0, 1.0)
    assert why is not None and "unknown shape" in why
    # Accepted.
    assert leader.request_shape("line", 15.0, 1.0) is None
    assert (leader.shape, leader.spacing_m, leader.generation) == ("line", 15.0, 1)
    assert leader.in_transition(1.0 + 0.5 * plan.spec.transition_s)
    why = leader.request_shape("v", 0.0, 2.0)
    assert why is not None and "in progress" in why
    # The accepted change is logged on the next tick.
    out = leader.step(1.02, _own(pos[0]), {})
    assert any("line (15 m)" in line for line in out.notes), out.notes
    # The change lasts transition_s, stretched so no slot moves faster than the approach
    # speed (paper -> line at 15 m: the longest slot move, min-jerk peak 1.875 D / T).
    old_off = plan.offsets("paper", 10.0)
    new_off = plan.offsets("line", 15.0)[list(leader.slot_of_member)]
    travel = float(np.max(np.linalg.norm(new_off - old_off, axis=1)))
    duration = max(plan.spec.transition_s, 1.875 * travel / plan.spec.approach_speed_m_s)
    assert duration > plan.spec.transition_s  # stretched here
    assert leader.in_transition(1.0 + duration - 0.01)
    # After the transition another change is accepted (spacing 0 keeps 15 m).
    assert not leader.in_transition(1.0 + duration + 0.01)
    assert leader.request_shape("v", 0.0, 1.0 + duration + 0.02) is None
    assert (leader.shape, leader.spacing_m, leader.generation) == ("v", 15.0, 2)


def test_request_shape_wider_than_the_detour_is_refused(obstacle_plan: TroopPlan) -> None:
    members, _ = _troop_at_t0(obstacle_plan)
    why = members[0].request_shape("line", 15.0, 1.0)  # extent 15 m > 14.14 m planned
    assert why is not None and "extent" in why and "14.14" in why
    assert members[0].generation == 0
    # No wider than planned: fine (line at 14 m: extent 14 m).
    assert members[0].request_shape("line", 14.0, 1.0) is None


@pytest.mark.parametrize(
    ("n", "shape", "spacing", "custom"),
    [
        (3, "custom", 0.0, ((0.0, 0.0, 0.0), (-15.0, -15.0, 0.0), (-15.0, 15.0, 0.0))),
        (5, "line", 15.0, ()),
        (5, "column", 15.0, ()),
    ],
)
def test_followers_compute_the_leaders_slot_assignment(
    free_mission: MissionFile, n: int, shape: str, spacing: float,
    custom: tuple[tuple[float, ...], ...],
) -> None:  # fmt: skip
    extra: dict[str, object] = {"custom_offsets_m": custom} if custom else {}
    if n != 3:
        extra |= {"vehicles": n, "shape": "v"}
    plan = _plan_with(free_mission, **extra)
    members, pos = _troop_at_t0(plan)
    leader = members[0]
    before = plan.offsets(plan.spec.shape, plan.spec.spacing_m)
    assert leader.request_shape(shape, spacing, 1.0) is None
    expected = assign_slots(before, plan.offsets(shape, leader.spacing_m), leader_member=0)
    assert tuple(leader.slot_of_member) == expected.slot_of_member
    lead_view = _view(leader, pos[0], mission_t_s=1.1)
    assert lead_view.shape_code == SHAPES.index(shape) and lead_view.generation == 1
    for m in members[1:]:
        m.step(1.1, _own(pos[m.member]), {0: lead_view})
        assert m.generation == 1 and m.shape == shape
        assert m.slot_of_member == leader.slot_of_member
    if shape == "custom":  # the mirrored custom shape swaps the two followers' slots
        assert tuple(leader.slot_of_member) == (0, 2, 1)
    # After the transition each follower targets the leader plus its new slot offset.
    t_end = 1.1 + plan.spec.transition_s + 0.1
    new = plan.offsets(shape, leader.spacing_m)
    lead_view = _view(leader, pos[0], 0.0, mission_t_s=t_end)
    for m in members[1:]:
        target = pos[0] + new[m.slot]
        out = m.step(t_end, _own(target), {0: lead_view})
        np.testing.assert_allclose(out.reference.pos_ned_m, target, atol=1e-9)


# --- end of the mission ---------------------------------------------------------------


def test_mission_end_finishes_every_member(plan: TroopPlan) -> None:
    members, pos = _troop_at_t0(plan)
    end = plan.path.duration_s
    out = members[0].step(end - 0.5, _own(pos[0]), {})
    assert not out.finished and out.mode is Mode.LEAD
    out = members[0].step(end + 0.01, _own(pos[0]), {})
    assert out.finished and out.mode is Mode.DONE
    assert any("mission over" in line for line in out.notes)
    # A follower finishes when its leader reports DONE ...
    done = _view(members[0], pos[0], mission_t_s=end + 0.01)
    assert done.mode == Mode.DONE
    out1 = members[1].step(end + 0.05, _own(pos[1]), {0: done})
    assert out1.finished and out1.mode is Mode.DONE
    # ... or when its own mission time reaches the end of the path.
    late = _view(0, pos[0], mode=Mode.LEAD, mission_t_s=end + 0.5)
    out2 = members[2].step(end + 0.6, _own(pos[2]), {0: late})
    assert out2.finished
