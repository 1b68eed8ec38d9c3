"""Leader loss: every member elects the same new leader without talking.

Rule: the leader is the member with the lowest slot index among the *fresh* members,
where a peer is fresh when its last state is younger than ``timeout_s`` [s] and the
member's own vehicle always counts as fresh. Members that see the same freshness
pattern therefore agree; a member whose own slot is the lowest fresh one is the
leader and never considers the leader lost.

On leader loss each member applies the configured :class:`LeaderLossAction`:

- ``HOLD``: hover where it is (no new leader flies the mission);
- ``LAND``: land where it is;
- ``PROMOTE``: the elected member takes over the leader's mission (``LEAD``), the others
  follow it in their slots (``FOLLOW``).
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TypeVar

M = TypeVar("M", int, str)
"""A member id: an int (member index) or a str."""


class LeaderLossAction(enum.Enum):
    """Configured reaction of the swarm to the loss of its leader."""

    HOLD = "hold"
    LAND = "land"
    PROMOTE = "promote"


class MemberDecision(enum.Enum):
    """What this member does now."""

    FOLLOW = "follow"
    """Follow ``Decision.leader_id`` in its slot (normal flight, or after promotion)."""
    LEAD = "lead"
    """Fly the mission as the leader (it is the leader, or it was promoted)."""
    HOLD = "hold"
    LAND = "land"


@dataclass(frozen=True)
class Decision:
    """Result of :func:`decide_on_leader_loss`.

    Attributes:
        decision: what this member does.
        leader_id: the elected leader (lowest fresh slot), or None if no member is fresh.
        leader_lost: True when the original leader (slot 0 of ``slot_order``) is not fresh.
    """

    decision: MemberDecision
    leader_id: str | None
    leader_lost: bool


def fresh_members(
    slot_order: Sequence[M], own_id: M, peer_ages_s: Mapping[M, float], timeout_s: float
) -> list[M]:
    """Members of ``slot_order`` that are fresh, in slot order.

    ``peer_ages_s`` maps member id to the age [s] of its last state (missing = never heard
    = stale); a peer is fresh when its age < ``timeout_s`` [s]. ``own_id`` is always fresh.
    """
    if timeout_s <= 0.0:
        raise ValueError(f"timeout_s must be > 0 s, got {timeout_s!r}")
    if len(set(slot_order)) != len(slot_order):
        raise ValueError(f"slot_order has duplicate ids: {list(slot_order)!r}")
    out = []
    for m in slot_order:
        if m == own_id:
            out.append(m)
            continue
        age = peer_ages_s.get(m)
        if age is not None and age < timeout_s:
            out.append(m)
    return out


def elect_leader(
    slot_order: Sequence[M], own_id: M, peer_ages_s: Mapping[M, float], timeout_s: float
) -> M | None:
    """The lowest-slot fresh member (see :func:`fresh_members`), or None if none is fresh.

    Returns ``own_id``'s slot at worst when ``own_id`` is in ``slot_order``.
    """
    fresh = fresh_members(slot_order, own_id, peer_ages_s, timeout_s)
    return fresh[0] if fresh else None


def first_fresh_member(
    slot_order: Iterable[M], own_id: M, is_fresh: Callable[[M], bool]
) -> M | None:
    """:func:`elect_leader` that stops at the first fresh member: the first of
    ``slot_order`` (ids without duplicates) that is ``own_id`` or for which
    ``is_fresh(id)`` (its state younger than the timeout), or None. Costs O(position of
    the leader in the order), not O(troop size)."""
    for m in slot_order:
        if m == own_id or is_fresh(m):
            return m
    return None


def decide_on_leader_loss(
    slot_order: Sequence[str],
    own_id: str,
    peer_ages_s: Mapping[str, float],
    timeout_s: float,
    action: LeaderLossAction,
) -> Decision:
    """What ``own_id`` does given the freshness of its peers and the configured ``action``.

    ``slot_order[0]`` is the mission leader. If it is fresh (or is ``own_id``), nothing is
    lost: the leader leads and the others follow. Otherwise ``action`` applies: HOLD / LAND
    for every member, or PROMOTE: the elected member (lowest fresh slot) leads and the
    rest follow it. ``own_id`` must be in ``slot_order``.
    """
    if own_id not in slot_order:
        raise ValueError(f"own_id {own_id!r} is not in slot_order {list(slot_order)!r}")
    leader = elect_leader(slot_order, own_id, peer_ages_s, timeout_s)
    assert leader is not None  # own_id is always fresh
    lost = leader != slot_order[0]
    if not lost:
        d = MemberDecision.LEAD if own_id == leader else MemberDecision.FOLLOW
        return Decision(d, leader, False)
    if action is LeaderLossAction.HOLD:
        return Decision(MemberDecision.HOLD, leader, True)
    if action is LeaderLossAction.LAND:
        return Decision(MemberDecision.LAND, leader, True)
    d = MemberDecision.LEAD if own_id == leader else MemberDecision.FOLLOW
    return Decision(d, leader, True)
