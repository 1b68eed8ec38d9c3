"""Obstacle detour: eqs 26-28, radial push, clearance property, mission rejection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from companion.formation.detour import (
    DetourCircle,
    RectangleObstacle,
    densify_path,
    detour_circle,
    detour_path_ne_m,
    detour_point_ne_m,
    path_clearance_m,
    validate_mission,
)
from companion.formation.shapes import formation_extent_m, slot_offsets_m

OBS = RectangleObstacle(north_min_m=100.0, north_max_m=140.0, east_min_m=-15.0, east_max_m=15.0)


def test_centre_and_circumscribed_radius() -> None:
    assert OBS.centre_ne_m == (120.0, 0.0)  # eqs 26-27
    assert OBS.circumscribed_radius_m == pytest.approx(25.0)  # eq 28: 0.5*sqrt(40^2+30^2)
    c = detour_circle(OBS, 20.0, 10.0 * math.sqrt(2))
    assert c.radius_m == pytest.approx(25.0 + 20.0 + 10.0 * math.sqrt(2))
    assert c.centre_ne_m == (120.0, 0.0)


def test_rectangle_validation() -> None:
    with pytest.raises(ValueError, match="north_min < north_max"):
        RectangleObstacle(10.0, 10.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        RectangleObstacle(0.0, math.inf, 0.0, 1.0)
    with pytest.raises(ValueError, match="safety_distance_m"):
        detour_circle(OBS, -1.0)


def test_point_push() -> None:
    c = DetourCircle((0.0, 0.0), 50.0)
    np.testing.assert_allclose(detour_point_ne_m([3.0, 4.0], c), [30.0, 40.0])
    # NED: down passes through.
    np.testing.assert_allclose(detour_point_ne_m([3.0, 4.0, -7.0], c), [30.0, 40.0, -7.0])
    # Outside or on the circle: unchanged.
    np.testing.assert_array_equal(detour_point_ne_m([60.0, 0.0], c), [60.0, 0.0])
    np.testing.assert_array_equal(detour_point_ne_m([0.0, 50.0], c), [0.0, 50.0])
    # Exactly at the centre: pushed east.
    np.testing.assert_allclose(detour_point_ne_m([0.0, 0.0], c), [0.0, 50.0])


def test_printed_eq29_would_fail_and_ours_does_not() -> None:
    # The printed eq 29 scales by r_c/s_d = 25/20: a point 10 m from the centre lands at
    # 12.5 m, still inside the rectangle's circumscribed circle; ours reaches R.
    c = detour_circle(OBS, 20.0)
    p = np.array([130.0, 0.0])
    printed = np.array(OBS.centre_ne_m) + (p - OBS.centre_ne_m) * 25.0 / 20.0
    assert path_clearance_m(printed, OBS) == 0.0
    ours = detour_point_ne_m(p, c)
    assert path_clearance_m(ours, OBS) >= 20.0


def _straight(n0: float, e0: float, n1: float, e1: float) -> np.ndarray:
    return densify_path([[n0, e0, -10.0], [n1, e1, -10.0]], 0.5)


def test_straight_path_through_centre_half_circle_left() -> None:
    c = detour_circle(OBS, 20.0)
    path = _straight(0.0, 0.0, 240.0, 0.0)  # northbound through the centre
    out = detour_path_ne_m(path, c)
    r = np.hypot(out[:, 0] - 120.0, out[:, 1])
    assert np.all(r >= c.radius_m - 1e-9)
    # Left of a northbound track is west (east < 0); no point crosses to the east.
    assert np.min(out[:, 1]) == pytest.approx(-c.radius_m, abs=0.05)
    assert np.max(out[:, 1]) <= 1e-9
    # Consecutive points stay close: a continuous half circle, no jump across.
    step = np.linalg.norm(np.diff(out[:, :2], axis=0), axis=1)
    assert np.max(step) < 1.0
    np.testing.assert_array_equal(out[:, 2], -10.0)
    assert path_clearance_m(out, OBS) >= 20.0 - 1e-9


def test_straight_path_offset_goes_round_its_own_side() -> None:
    c = detour_circle(OBS, 20.0)
    out = detour_path_ne_m(_straight(0.0, 5.0, 240.0, 5.0), c)
    assert np.min(out[:, 1]) >= 5.0 - 1e-9  # east side, matching the radial push
    assert np.max(out[:, 1]) == pytest.approx(c.radius_m, abs=0.05)


def test_points_outside_unchanged_and_sparse_path_detoured() -> None:
    c = detour_circle(OBS, 20.0)
    path = np.array([[0.0, 0.0], [240.0, 0.0]])
    out = detour_path_ne_m(path, c, max_step_m=1.0)
    np.testing.assert_array_equal(out[0], path[0])
    np.testing.assert_array_equal(out[-1], path[1])
    assert path_clearance_m(out, OBS) >= 20.0 - 1e-9
    # Without resampling, the two points are outside: unchanged (documented limitation).
    np.testing.assert_array_equal(detour_path_ne_m(path, c, max_step_m=None), path)


def test_path_starting_inside_rejected() -> None:
    c = detour_circle(OBS, 20.0)
    with pytest.raises(ValueError, match="starts inside the detour circle of obstacle 0"):
        detour_path_ne_m(_straight(120.0, 0.0, 300.0, 0.0), c)


def test_path_clearance() -> None:
    assert path_clearance_m([[120.0, 0.0]], OBS) == 0.0
    assert path_clearance_m([[90.0, 0.0], [120.0, 30.0]], OBS) == pytest.approx(10.0)
    assert path_clearance_m([[143.0, 19.0]], OBS) == pytest.approx(5.0)


@settings(max_examples=200, deadline=None)
@given(
    nmin=st.floats(-200.0, 200.0),
    emin=st.floats(-200.0, 200.0),
    dn=st.floats(0.5, 80.0),
    de=st.floats(0.5, 80.0),
    frac=st.floats(0.0, 1.0),
    bearing=st.floats(0.0, 2.0 * math.pi),
    shape=st.sampled_from(["paper", "column", "line"]),
    sd=st.floats(1.0, 40.0),
)
def test_clearance_property_straight_paths_through_rectangle(
    nmin: float,
    emin: float,
    dn: float,
    de: float,
    frac: float,
    bearing: float,
    shape: str,
    sd: float,
) -> None:
    obs = RectangleObstacle(nmin, nmin + dn, emin, emin + de)
    extent = formation_extent_m(slot_offsets_m(shape, 3, 10.0))
    circle = detour_circle(obs, sd, extent)
    # A straight path through a point of the rectangle's diagonal, any bearing, starting
    # and ending well outside the circle.
    through = np.array([nmin + frac * dn, emin + frac * de])
    u = np.array([math.cos(bearing), math.sin(bearing)])
    half = circle.radius_m * 2.5
    a, b = through - half * u, through + half * u
    path = np.array([a, b])
    validate_mission(a, b, [obs], sd, extent)
    out = detour_path_ne_m(path, circle, max_step_m=0.5)
    assume(len(out) > 2)
    centre = np.array(obs.centre_ne_m)
    r = np.hypot(*(out - centre).T)
    assert np.all(r >= circle.radius_m - 1e-9)
    assert path_clearance_m(out, obs) >= sd + extent - 1e-9
    # Points of the resampled path beyond R are unchanged.
    dense = densify_path(path, 0.5)
    far = np.hypot(*(dense - centre).T) >= circle.radius_m
    np.testing.assert_array_equal(out[far], dense[far])
    # The detour is continuous (no jump across the obstacle between samples).
    step = np.linalg.norm(np.diff(out, axis=0), axis=1)
    # Arc spacing <= step * (half-circle / diameter) = 0.5 * pi / 2 m.
    assert np.max(step) <= 0.5 * math.pi / 2 + 1e-6


def test_mission_start_or_goal_inside_rejected() -> None:
    with pytest.raises(ValueError, match=r"start .* obstacle 0: distance 20\.000 m < R = 45"):
        validate_mission([100.0, 0.0], [300.0, 0.0], [OBS], 20.0)
    with pytest.raises(ValueError, match=r"goal .* obstacle 1"):
        far = RectangleObstacle(1000.0, 1010.0, 0.0, 10.0)
        validate_mission([0.0, 0.0], [1005.0, 30.0], [OBS, far], 20.0, 5.0)


def test_mission_overlapping_circles_rejected() -> None:
    other = RectangleObstacle(180.0, 220.0, -15.0, 15.0)  # centre 80 m north; R = 45 each
    with pytest.raises(ValueError, match=r"obstacles 0 and 1 overlap: centre distance 80\.000"):
        validate_mission([0.0, 0.0], [400.0, 0.0], [OBS, other], 20.0)
    # Moving it to 90 m (= 45 + 45) touches but does not overlap: accepted.
    apart = RectangleObstacle(190.0, 230.0, -15.0, 15.0)
    circles = validate_mission([0.0, 0.0], [400.0, 0.0], [OBS, apart], 20.0)
    assert [c.obstacle_index for c in circles] == [0, 1]
    out = detour_path_ne_m([[0.0, 0.0], [400.0, 0.0]], circles)
    assert min(path_clearance_m(out, o) for o in (OBS, apart)) >= 20.0 - 1e-9


def test_mission_formation_extent_enlarges_circle() -> None:
    # 50 m from the centre is clear for the leader alone (R = 45) but not for the troop.
    validate_mission([70.0, 0.0], [300.0, 0.0], [OBS], 20.0, 0.0)
    with pytest.raises(ValueError, match="start"):
        validate_mission([70.0, 0.0], [300.0, 0.0], [OBS], 20.0, 10.0 * math.sqrt(2))
