"""References: continuity, derivatives against numerical differentiation, paper path shape."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import references as refs


def sample_arrays(ref: refs.Reference, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = [ref.sample(float(x)) for x in t]
    return (
        np.array([x.pos_ned_m for x in s]),
        np.array([x.vel_ned_m_s for x in s]),
        np.array([x.acc_ned_m_s2 for x in s]),
    )


def check_derivatives(ref: refs.Reference, t0: float, t1: float, dt: float = 1e-3) -> None:
    t = np.arange(t0, t1, dt)
    p, v, a = sample_arrays(ref, t)
    # continuity: no jumps larger than what the bounded derivative allows
    assert np.max(np.abs(np.diff(p, axis=0))) <= np.max(np.abs(v)) * dt * 1.01 + 1e-12
    assert np.max(np.abs(np.diff(v, axis=0))) <= np.max(np.abs(a)) * dt * 1.01 + 1e-12
    # derivatives consistent with central differences
    dp = np.gradient(p, dt, axis=0)
    dv = np.gradient(v, dt, axis=0)
    sl = slice(1, -1)
    np.testing.assert_allclose(dp[sl], v[sl], atol=1e-4 * max(1.0, np.abs(v).max()))
    np.testing.assert_allclose(dv[sl], a[sl], atol=2e-3 * max(1.0, np.abs(a).max()))


def test_hover() -> None:
    h = refs.HoverReference((1.0, 2.0, -3.0), 0.5)
    s = h.sample(123.0)
    np.testing.assert_array_equal(s.pos_ned_m, [1.0, 2.0, -3.0])
    np.testing.assert_array_equal(s.vel_ned_m_s, np.zeros(3))
    assert s.yaw_rad == 0.5


def test_min_jerk_endpoints_and_peaks() -> None:
    assert refs.min_jerk(-1.0, 2.0) == (0.0, 0.0, 0.0)
    assert refs.min_jerk(5.0, 2.0) == (1.0, 0.0, 0.0)
    s, sd, sdd = refs.min_jerk(1.0, 2.0)
    assert (
        s == pytest.approx(0.5) and sd == pytest.approx(1.875 / 2.0) and sdd == pytest.approx(0.0)
    )


@settings(max_examples=25, deadline=None)
@given(st.floats(1.0, 100.0), st.floats(0.5, 10.0), st.floats(0.2, 5.0))
def test_smooth_trapezoid_reaches_length_and_speed(
    length: float, speed: float, ramp: float
) -> None:
    if length < speed * ramp:
        with pytest.raises(ValueError):
            refs.smooth_trapezoid(0.1, length, speed, ramp)
        return
    total = length / speed + ramp
    assert refs.smooth_trapezoid(total + 1.0, length, speed, ramp)[0] == pytest.approx(length)
    ts = np.linspace(0.0, total, 2001)
    vals = np.array([refs.smooth_trapezoid(float(t), length, speed, ramp) for t in ts])
    assert vals[:, 1].max() == pytest.approx(speed, rel=1e-6)
    assert np.all(vals[:, 1] >= -1e-12) and np.all(np.diff(vals[:, 0]) >= -1e-12)
    assert np.abs(vals[:, 2]).max() <= 1.5 * speed / ramp * (1 + 1e-9)
    s_num = np.concatenate([[0.0], np.cumsum(0.5 * (vals[1:, 1] + vals[:-1, 1]) * np.diff(ts))])
    np.testing.assert_allclose(s_num, vals[:, 0], atol=1e-4 * length)


def test_waypoints_smooth_and_reach_each_point() -> None:
    pts = ((0.0, 0.0, -10.0), (20.0, 0.0, -10.0), (20.0, 1.0, -12.0), (0.0, 0.0, -10.0))
    w = refs.WaypointReference(pts, cruise_speed_m_s=3.0, max_accel_m_s2=1.5, yaw_rad=0.2)
    check_derivatives(w, -1.0, w.duration_s + 2.0)
    t = np.arange(0.0, w.duration_s, 0.01)
    _, v, a = sample_arrays(w, t)
    assert np.linalg.norm(v, axis=1).max() <= 3.0 + 1e-9
    assert np.linalg.norm(a, axis=1).max() <= 1.5 + 1e-9
    end = w.sample(w.duration_s + 5.0)
    np.testing.assert_allclose(end.pos_ned_m, pts[-1])
    assert end.yaw_rad == 0.2
    # passes through every waypoint, at rest
    for i, (t0, _, _, _) in enumerate(w._segments):
        s = w.sample(t0)
        np.testing.assert_allclose(s.pos_ned_m, pts[i], atol=1e-9)
        np.testing.assert_allclose(s.vel_ned_m_s, 0.0, atol=1e-9)


def test_paper_leader_path_shape() -> None:
    leader = refs.PaperLeaderReference()
    p = leader.params
    check_derivatives(leader, -1.0, p.end_time_s + 2.0)
    np.testing.assert_allclose(leader.sample(0.0).pos_ned_m, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(leader.sample(9.0).pos_ned_m, [0.0, 0.0, -10.0])
    np.testing.assert_allclose(leader.sample(19.0).pos_ned_m, [10.0, 0.0, -10.0])
    np.testing.assert_allclose(leader.sample(29.0).pos_ned_m, [10.0, 10.0, -10.0])
    np.testing.assert_allclose(leader.sample(39.0).pos_ned_m, [10.0, 10.0, -15.0])
    np.testing.assert_allclose(leader.sample(p.end_time_s + 1).pos_ned_m, [70.0, 40.0, -15.0])
    # on the parabola: y - y0 = b u + a u^2 exactly, at constant altitude
    for t in np.linspace(40.0, p.end_time_s, 30):
        s = leader.sample(float(t))
        u = s.pos_ned_m[0] - 10.0
        assert s.pos_ned_m[1] - 10.0 == pytest.approx(0.2 * u + 0.005 * u * u, abs=1e-9)
        assert s.pos_ned_m[2] == -15.0
    # cruise along the parabola at 2 m/s north
    assert leader.sample(55.0).vel_ned_m_s[0] == pytest.approx(2.0)
    # the steps ask for bounded acceleration (5.77 d / T^2)
    t = np.arange(0.0, p.end_time_s, 0.01)
    _, _, a = sample_arrays(leader, t)
    assert np.abs(a).max() <= 5.7735 * 10.0 / 16.0 + 1e-6


def test_paper_leader_params_validation() -> None:
    with pytest.raises(ValueError, match="parabola_start_s"):
        refs.PaperLeaderParams(parabola_start_s=31.0)
    with pytest.raises(ValueError, match="step_time_s"):
        refs.PaperLeaderParams(step_time_s=0.0)
    with pytest.raises(ValueError, match="yaw_rad"):
        refs.ReferenceSample(np.zeros(3), np.zeros(3), np.zeros(3), math.nan)
