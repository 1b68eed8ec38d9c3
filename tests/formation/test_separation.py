"""Separation law: zero far away, C1 and bounded, and keeps members >= 10 m apart."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.formation.separation import (
    SeparationParams,
    separation_correction,
    smoothstep_weight,
)

P = SeparationParams()  # 10 m protected distance, active below 20 m
TOL_M = 0.5  # stated tolerance on the minimum separation in the closed-loop tests [m]

RefFn = Callable[[int, float], tuple[np.ndarray, np.ndarray]]


def simulate(
    p0: list[list[float]],
    ref: RefFn,
    params: SeparationParams | None = P,
    t_end_s: float = 50.0,
    dt_s: float = 0.02,
    kp: float = 1.0,
    kd: float = 1.8,
    a_track_max: float = 4.0,
) -> tuple[float, np.ndarray]:
    """Double integrators with a saturated PD on the (corrected) reference.

    a_i = sat(kp (r + dp - p) + kd (v_r + dv - v), a_track_max) + da. ``params=None``
    disables the separation term. Returns (minimum pairwise distance [m], final positions).
    """
    p = np.array(p0, dtype=float)
    v = np.zeros_like(p)
    n = len(p)
    d_min = math.inf
    for k in range(int(t_end_s / dt_s)):
        t = k * dt_s
        a = np.zeros_like(p)
        for i in range(n):
            rp, rv = ref(i, t)
            da = np.zeros(3)
            if params is not None:
                others = [j for j in range(n) if j != i]
                c = separation_correction(p[i], p[others], params, v[i], v[others])
                rp, rv, da = rp + c.dpos_ned_m, rv + c.dvel_ned_m_s, c.dacc_ned_m_s2
            tr = kp * (rp - p[i]) + kd * (rv - v[i])
            nt = float(np.linalg.norm(tr))
            if nt > a_track_max:
                tr *= a_track_max / nt
            a[i] = tr + da
        v += a * dt_s
        p += v * dt_s
        for i in range(n):
            for j in range(i + 1, n):
                d_min = min(d_min, float(np.linalg.norm(p[i] - p[j])))
    return d_min, p


def _ring(n: int, radius_m: float) -> list[list[float]]:
    return [
        [radius_m * math.cos(2 * math.pi * i / n), radius_m * math.sin(2 * math.pi * i / n), -10.0]
        for i in range(n)
    ]


def _swap_through_centre(n: int, radius_m: float, speed_m_s: float) -> RefFn:
    """Member i flies a straight line through the centre to the opposite ring point."""

    def ref(i: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        ang = 2 * math.pi * i / n
        u = np.array([math.cos(ang), math.sin(ang), 0.0])
        s = min(t * speed_m_s, 2 * radius_m)
        vel = speed_m_s if t * speed_m_s < 2 * radius_m else 0.0
        return radius_m * u - s * u + np.array([0.0, 0.0, -10.0]), -vel * u

    return ref


@pytest.mark.parametrize("n", [2, 3])
def test_members_commanded_to_same_point_stay_apart(n: int) -> None:
    target = np.array([0.0, 0.0, -10.0])

    def ref(i: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        return target, np.zeros(3)

    d_min, _ = simulate(_ring(n, 30.0), ref)
    assert d_min >= P.min_separation_m - TOL_M
    d_free, _ = simulate(_ring(n, 30.0), ref, params=None)  # the scenario does collide
    assert d_free < 1.0


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("speed_m_s", [1.0, 3.0, 5.0])
def test_crossing_paths_stay_apart(n: int, speed_m_s: float) -> None:
    ref = _swap_through_centre(n, 30.0, speed_m_s)
    t_end_s = 60.0 / speed_m_s + 25.0
    d_min, p_end = simulate(_ring(n, 30.0), ref, t_end_s=t_end_s)
    assert d_min >= P.min_separation_m - TOL_M
    # Everyone still arrives at the opposite point once clear of the others.
    for i in range(n):
        np.testing.assert_allclose(p_end[i], ref(i, 1e3)[0], atol=0.5)
    d_free, _ = simulate(_ring(n, 30.0), ref, params=None, t_end_s=t_end_s)
    assert d_free < P.min_separation_m / 2


def test_exactly_zero_when_peers_beyond_activation() -> None:
    own = np.array([1.0, 2.0, -10.0])
    d_act = P.activation_distance_m
    peers = own + np.array([[d_act, 0, 0], [0, -d_act - 5, 0], [30, 30, 0]])
    c = separation_correction(own, peers, P, [5, 0, 0], [[-5, 0, 0]] * 3)
    assert c.is_zero and not c.active
    assert separation_correction(own, np.empty((0, 3)), P).is_zero


def test_points_away_from_peer_and_bounded() -> None:
    own = np.zeros(3)
    c = separation_correction(own, [[5.0, 0.0, 0.0]], P, [3, 0, 0], [[-3, 0, 0]])
    assert c.active
    assert c.dpos_ned_m[0] < 0 and c.dacc_ned_m_s2[0] < 0 and c.dvel_ned_m_s[0] < 0
    # Three peers on top of the member: still bounded.
    c = separation_correction(own, [[1, 0, 0], [1, 0.1, 0], [1, -0.1, 0]], P, [9, 0, 0])
    assert np.linalg.norm(c.dpos_ned_m) <= P.max_offset_m + 1e-9
    assert np.linalg.norm(c.dvel_ned_m_s) <= P.max_push_speed_m_s + 1e-9
    assert np.linalg.norm(c.dacc_ned_m_s2) <= P.max_push_acc_m_s2 + 1e-9


def test_coincident_peer_has_deterministic_push() -> None:
    c = separation_correction([0, 0, 0], [[0, 0, 0]], P)
    assert c.dpos_ned_m[0] > 0


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 40.0))
def test_weight_is_c1_and_monotone(d: float) -> None:
    h = 1e-6
    w = smoothstep_weight(d, P)
    assert 0.0 <= w <= 1.0
    assert smoothstep_weight(d + h, P) <= w + 1e-12  # non-increasing in distance
    # C1: one-sided slopes agree (also at the kinks d_min and d_act).
    left = (w - smoothstep_weight(d - h, P)) / h
    right = (smoothstep_weight(d + h, P) - w) / h
    assert left == pytest.approx(right, abs=1e-4)
    assert abs(right) <= 1.5 / P.margin_m + 1e-6  # max slope of the smoothstep


def test_weight_endpoints() -> None:
    assert smoothstep_weight(P.activation_distance_m, P) == 0.0
    assert smoothstep_weight(P.min_separation_m, P) == 1.0
    assert smoothstep_weight(15.0, P) == pytest.approx(0.5)


def test_params_validated() -> None:
    with pytest.raises(ValueError):
        SeparationParams(min_separation_m=0.0)
    with pytest.raises(ValueError):
        SeparationParams(max_push_acc_m_s2=-1.0)
