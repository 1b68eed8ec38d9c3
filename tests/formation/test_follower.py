"""Follower reference: slot placement and velocity/acceleration feed-forward."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.formation.follower import PeerState, follower_reference
from companion.formation.shapes import slot_offsets_m


def test_mission_frame_paper_troop() -> None:
    off = slot_offsets_m("paper", None)
    leader = PeerState([10, 20, -15], [2, 1, 0], [0.5, 0, 0], yaw_rad=1.0, yaw_rate_rad_s=0.3)
    for k in (1, 2):
        r = follower_reference(leader, off[k], "mission")
        np.testing.assert_allclose(r.pos_ned_m - leader.pos_ned_m, off[k])
        np.testing.assert_allclose(r.vel_ned_m_s, [2, 1, 0])  # no rotation term
        np.testing.assert_allclose(r.acc_ned_m_s2, [0.5, 0, 0])
        assert r.yaw_rad == 1.0


def test_heading_frame_rotates_offset() -> None:
    leader = PeerState([0, 0, -10], yaw_rad=math.pi / 2)  # facing east
    r = follower_reference(leader, [-10, 10, 0], "heading")  # behind-right
    np.testing.assert_allclose(r.pos_ned_m, [-10, -10, -10], atol=1e-12)  # south-west


def _leader_at(t: float) -> PeerState:
    """Leader on a curved, accelerating, yawing path (analytic derivatives)."""
    pos = [3 * t + 0.2 * t**2, math.sin(t), -10 - 0.1 * t**2]
    vel = [3 + 0.4 * t, math.cos(t), -0.2 * t]
    acc = [0.4, -math.sin(t), -0.2]
    yaw = 0.3 + 0.5 * t + 0.1 * t**2
    return PeerState(pos, vel, acc, yaw, 0.5 + 0.2 * t, 0.2)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(0.0, 10.0),
    st.lists(st.floats(-30.0, 30.0), min_size=3, max_size=3),
    st.sampled_from(["mission", "heading"]),
)
def test_feed_forward_is_derivative_of_position(t: float, off: list[float], frame: str) -> None:
    h = 1e-4
    r = follower_reference(_leader_at(t), off, frame)
    rp = follower_reference(_leader_at(t + h), off, frame)
    rm = follower_reference(_leader_at(t - h), off, frame)
    vel_fd = (rp.pos_ned_m - rm.pos_ned_m) / (2 * h)
    acc_fd = (rp.vel_ned_m_s - rm.vel_ned_m_s) / (2 * h)
    np.testing.assert_allclose(r.vel_ned_m_s, vel_fd, atol=1e-5)
    np.testing.assert_allclose(r.acc_ned_m_s2, acc_fd, atol=1e-4)


def test_peer_state_validation_and_freshness() -> None:
    s = PeerState([0, 0, 0], age_s=0.4)
    assert s.is_fresh(0.5) and not s.is_fresh(0.4)
    with pytest.raises(ValueError):
        PeerState([0, 0, 0], age_s=-1.0)
    with pytest.raises(ValueError):
        PeerState([0, 0])
    with pytest.raises(ValueError):
        follower_reference(s, [1, 0, 0], "body")
