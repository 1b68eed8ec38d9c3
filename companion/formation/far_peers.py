"""Far peers at a lower rate: which peers get which publish (pure, no I/O).

With ``[formation] far_peer_m = 0`` (the default) every publish goes to every peer, so
each member receives ``(N - 1) x publish_hz`` samples a second: the swarm's traffic is
O(N^2). With ``far_peer_m > 0`` the publishes are grouped in *periods* of
``far_peer_every`` publishes. The first publish of a period (its *boundary*) goes to
every peer; the others go only to the *near* peers. Which peers are near is decided
once per period, at its boundary, from the two members' states published at that
boundary:

- near when either of the two was leading (``decision`` LEAD): the followers track the
  leader and the leader sees every follower at the full rate;
- near when either boundary state is missing (a member that just started, or a sample
  lost on the way): nothing is saved where nothing is known;
- else near when the distance between the two is at most
  ``far_peer_m + 2 x far_period_s x (|v_a| + |v_b|)``.

Why that bound is safe. A far peer's view is at most one period old. Over the period the
two close at most ``(|v_a| + |v_b|) x far_period_s`` (plus what they gain by
accelerating, which the ``FAR_PEER_EXTRA_M`` margin of the config check covers), so
both the true distance and the distance to the old view stay beyond ``far_peer_m``.
The config requires ``far_peer_m`` beyond the separation term's reach plus its steering
band plus that margin, so a far peer can never be one the separation term or the
approach's steering acts on. The far period must be at most half of
``leader_timeout_s``, so a far peer never looks stale.

Why the same answer on both sides. Sender and receiver evaluate :func:`is_near` on the
same two states: each member's own state *as the wire carries it* (decoded from the
integers it sent, :func:`companion.swarm.wire.wire_state`) and the peer's sample, in
sysid order. The floats are the same on both sides, so the decisions are too, and in
lockstep the receiver waits for exactly the samples the sender sends (the runtime's
``_wait_for_peers``): a lockstep run still repeats.
"""

from __future__ import annotations

import math
from typing import NamedTuple

FAR_PEER_EXTRA_M = 7.0
"""``far_peer_m`` must exceed the separation reach by at least this [m]: the approach's
steering band (``companion.formation.member.STEER_BAND_M``, 5 m) plus 2 m for what two
members can gain by accelerating over one far period (2 x 4 m/s^2 x 0.5 s^2 / 2)."""


class BoundaryState(NamedTuple):
    """A member's state published at a period's boundary, as the wire carries it.

    Attributes:
        sysid: the member's MAVLink system id (orders the pair).
        pos_ned_m: mission-frame position [m].
        vel_ned_m_s: velocity [m/s].
        leads: its decision was LEAD.
    """

    sysid: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    leads: bool


def period_start_ms(stamp_ms: int, far_period_ms: int) -> int:
    """The boundary stamp of the period that holds ``stamp_ms`` [ms] (lockstep grid)."""
    return (stamp_ms // far_period_ms) * far_period_ms


def is_near(
    a: BoundaryState | None, b: BoundaryState | None, far_peer_m: float, far_period_s: float
) -> bool:
    """Does the pair exchange every publish of this period? (module doc; symmetric in
    ``a`` and ``b`` to the bit: evaluated in sysid order)."""
    if a is None or b is None or a.leads or b.leads:
        return True
    if b.sysid < a.sysid:
        a, b = b, a
    (an, ae, ad), (bn, be, bd) = a.pos_ned_m, b.pos_ned_m
    (avn, ave, avd), (bvn, bve, bvd) = a.vel_ned_m_s, b.vel_ned_m_s
    speeds = math.sqrt(avn * avn + ave * ave + avd * avd) + math.sqrt(
        bvn * bvn + bve * bve + bvd * bvd
    )
    reach = far_peer_m + 2.0 * far_period_s * speeds
    dn, de, dd = an - bn, ae - be, ad - bd
    return dn * dn + de * de + dd * dd <= reach * reach


def far_period_error(every: int, publish_hz: float, leader_timeout_s: float) -> str | None:
    """Why ``every`` publishes per far period at ``publish_hz`` [Hz] is not allowed with
    ``leader_timeout_s`` [s] (the period must be at most half of it), or None."""
    period_s = every * max(1, round(1000.0 / publish_hz)) / 1000.0
    if period_s <= leader_timeout_s / 2.0:
        return None
    return (
        f"{every} publishes at [swarm] publish_hz {publish_hz:g} Hz make a far period of "
        f"{period_s:g} s; it must be at most [formation] leader_timeout_s / 2 = "
        f"{leader_timeout_s / 2.0:g} s, so a far peer never looks stale (fewer publishes "
        "per period, or a higher publish_hz)"
    )
