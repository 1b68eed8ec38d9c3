"""Leader loss: silent agreement on the new leader and the configured action."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.formation.leader_loss import (
    LeaderLossAction,
    MemberDecision,
    decide_on_leader_loss,
    elect_leader,
    fresh_members,
)

ORDER = ["a", "b", "c", "d", "e"]
TIMEOUT_S = 1.0


def _ages(alive: list[bool]) -> dict[str, float]:
    return {m: (0.1 if ok else 5.0) for m, ok in zip(ORDER, alive, strict=True)}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.booleans(), min_size=5, max_size=5), st.sampled_from(list(LeaderLossAction)))
def test_all_fresh_members_agree(alive: list[bool], action: LeaderLossAction) -> None:
    """Members seeing the same pattern (each fresh to the others) elect the same leader."""
    ages = _ages(alive)
    alive_ids = [m for m, ok in zip(ORDER, alive, strict=True) if ok]
    leaders = {elect_leader(ORDER, m, ages, TIMEOUT_S) for m in alive_ids}
    assert len(leaders) <= 1
    if alive_ids:
        assert leaders == {alive_ids[0]}
        decisions = [decide_on_leader_loss(ORDER, m, ages, TIMEOUT_S, action) for m in alive_ids]
        assert len({d.leader_id for d in decisions}) == 1
        if action is LeaderLossAction.PROMOTE:
            leads = [d for d in decisions if d.decision is MemberDecision.LEAD]
            assert len(leads) == 1  # exactly one member flies the mission


def test_promotion_order() -> None:
    ages = {"a": 9.0, "b": 0.0, "c": 0.0, "d": 0.0, "e": 0.0}
    assert elect_leader(ORDER, "e", ages, TIMEOUT_S) == "b"
    ages["b"] = 9.0
    assert elect_leader(ORDER, "e", ages, TIMEOUT_S) == "c"
    ages["c"] = ages["d"] = 9.0
    assert elect_leader(ORDER, "e", ages, TIMEOUT_S) == "e"  # alone: leads itself
    assert fresh_members(ORDER, "e", {}, TIMEOUT_S) == ["e"]  # never heard = stale


@given(st.dictionaries(st.sampled_from(ORDER), st.floats(0.0, 10.0)))
def test_leader_never_considers_itself_lost(ages: dict[str, float]) -> None:
    for action in LeaderLossAction:
        d = decide_on_leader_loss(ORDER, "a", ages, TIMEOUT_S, action)
        assert d.decision is MemberDecision.LEAD and not d.leader_lost and d.leader_id == "a"


def test_actions_on_loss() -> None:
    ages = {"a": 3.0, "b": 0.0, "c": 0.0}  # exactly at/over timeout counts as stale
    order = ["a", "b", "c"]
    hold = decide_on_leader_loss(order, "c", ages, TIMEOUT_S, LeaderLossAction.HOLD)
    assert hold.decision is MemberDecision.HOLD and hold.leader_lost
    land = decide_on_leader_loss(order, "b", ages, TIMEOUT_S, LeaderLossAction.LAND)
    assert land.decision is MemberDecision.LAND
    pb = decide_on_leader_loss(order, "b", ages, TIMEOUT_S, LeaderLossAction.PROMOTE)
    pc = decide_on_leader_loss(order, "c", ages, TIMEOUT_S, LeaderLossAction.PROMOTE)
    assert (pb.decision, pc.decision) == (MemberDecision.LEAD, MemberDecision.FOLLOW)
    assert pb.leader_id == pc.leader_id == "b"
    ok = decide_on_leader_loss(order, "c", {"a": 0.99}, TIMEOUT_S, LeaderLossAction.LAND)
    assert ok.decision is MemberDecision.FOLLOW and not ok.leader_lost


def test_timeout_boundary_and_validation() -> None:
    assert fresh_members(["a", "b"], "b", {"a": 1.0}, 1.0) == ["b"]  # age == timeout: stale
    with pytest.raises(ValueError):
        fresh_members(["a", "a"], "a", {}, 1.0)
    with pytest.raises(ValueError):
        decide_on_leader_loss(["a"], "z", {}, 1.0, LeaderLossAction.HOLD)
    with pytest.raises(ValueError):
        fresh_members(["a"], "a", {}, 0.0)
