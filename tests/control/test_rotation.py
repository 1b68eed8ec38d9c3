"""uavcore.rotation against scipy's Rotation (an independent implementation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from uavcore import rotation as rot

angles = st.floats(-math.pi, math.pi, allow_nan=False)
pitches = st.floats(-1.5, 1.5, allow_nan=False)


def scipy_quat(q_wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]])


def random_quats(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@given(angles, pitches, angles)
@example(2.0, 1.5, -math.pi)  # yaw -pi comes back as +pi: the same rotation, -q
def test_euler_zyx_matches_scipy(roll: float, pitch: float, yaw: float) -> None:
    q = rot.quat_from_euler_zyx(roll, pitch, yaw)
    r_ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(rot.rotation_matrix(q), r_ref, atol=1e-12)
    back = rot.euler_zyx_from_quat(q)
    q_back = rot.quat_from_euler_zyx(*back)
    if float(np.dot(q_back, q)) < 0.0:  # q and -q are one rotation
        q_back = -q_back
    np.testing.assert_allclose(q_back, q, atol=1e-9)


def test_rotation_matrix_and_multiply_match_scipy() -> None:
    qs = random_quats(50)
    ps = random_quats(50, seed=2)
    np.testing.assert_allclose(
        rot.rotation_matrix(qs), np.array([scipy_quat(q).as_matrix() for q in qs]), atol=1e-12
    )
    prod = rot.quat_multiply(ps, qs)
    for p, q, pq in zip(ps, qs, prod, strict=True):
        ref = (scipy_quat(p) * scipy_quat(q)).as_matrix()
        np.testing.assert_allclose(rot.rotation_matrix(pq), ref, atol=1e-12)


def test_frd_to_ned_meaning() -> None:
    # Yaw 90 deg: the nose (FRD x) points east (NED y).
    q = rot.quat_from_euler_zyx(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(rot.rotate_vector(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)
    # Pitch up 90 deg: the nose points up (NED -z).
    q = rot.quat_from_euler_zyx(0.0, math.pi / 2, 0.0)
    np.testing.assert_allclose(rot.rotate_vector(q, [1.0, 0.0, 0.0]), [0.0, 0.0, -1.0], atol=1e-12)
    # Roll right 90 deg: the right wing points down.
    q = rot.quat_from_euler_zyx(math.pi / 2, 0.0, 0.0)
    np.testing.assert_allclose(rot.rotate_vector(q, [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0], atol=1e-12)


def test_quat_from_matrix_robust_near_pi() -> None:
    qs = list(random_quats(200, seed=3))
    for axis in np.eye(3):
        for ang in (math.pi, math.pi - 1e-9, 1e-10, 0.0):
            qs.append(rot.quat_from_axis_angle(axis, ang))
    for q in qs:
        r = rot.rotation_matrix(q)
        q2 = rot.quat_from_matrix(r)
        assert abs(np.linalg.norm(q2) - 1.0) < 1e-12
        assert q2[0] >= 0.0
        np.testing.assert_allclose(rot.rotation_matrix(q2), r, atol=1e-12)


def test_rotvec_matches_scipy_and_is_shortest() -> None:
    for q in random_quats(200, seed=4):
        rv = rot.rotvec_from_quat(q)
        np.testing.assert_allclose(rv, scipy_quat(q).as_rotvec(), atol=1e-9)
        assert np.linalg.norm(rv) <= math.pi + 1e-12
        np.testing.assert_allclose(rot.rotvec_from_quat(-q), rv, atol=1e-12)
        np.testing.assert_allclose(
            rot.rotation_matrix(rot.quat_from_rotvec(rv)), rot.rotation_matrix(q), atol=1e-9
        )


def test_error_rotvec_across_yaw_wrap() -> None:
    q = rot.quat_from_euler_zyx(0.0, 0.0, math.radians(179.0))
    q_des = rot.quat_from_euler_zyx(0.0, 0.0, math.radians(-179.0))
    e = rot.quat_error_rotvec(q, q_des)
    # current is 2 deg "behind" the target going the short way (through 180): e_z = -2 deg
    np.testing.assert_allclose(e, [0.0, 0.0, math.radians(-2.0)], atol=1e-12)


@settings(max_examples=50)
@given(angles, pitches, angles, angles, pitches, angles)
def test_error_rotvec_recomposes(
    r1: float, p1: float, y1: float, r2: float, p2: float, y2: float
) -> None:
    q = rot.quat_from_euler_zyx(r1, p1, y1)
    qd = rot.quat_from_euler_zyx(r2, p2, y2)
    e = rot.quat_error_rotvec(q, qd)
    # q = q_des * exp(e): the error rotation applied in the body frame gives q back
    q_back = rot.quat_multiply(qd, rot.quat_from_rotvec(e))
    assert rot.quat_angle_rad(q_back, q) < 1e-7
    assert abs(np.linalg.norm(e) - rot.quat_angle_rad(q, qd)) < 1e-7


def test_normalize_rejects_zero() -> None:
    with pytest.raises(ValueError):
        rot.quat_normalize(np.zeros(4))


def test_as_vector_is_readonly_and_checked() -> None:
    v = rot.as_vector([1, 2, 3], 3, "pos_ned_m")
    with pytest.raises(ValueError):
        v[0] = 5.0
    with pytest.raises(ValueError, match="pos_ned_m"):
        rot.as_vector([1, 2], 3, "pos_ned_m")
    with pytest.raises(ValueError, match="finite"):
        rot.as_vector([1, 2, math.nan], 3, "pos_ned_m")


def test_single_quaternion_fast_paths_match_the_broadcast_paths() -> None:
    """One (4,) quaternion takes scalar math; a (k, 4) stack takes numpy: same results."""
    rng = np.random.default_rng(7)
    q = rng.normal(size=(500, 4)) * rng.uniform(0.1, 10.0, size=(500, 1))
    unit = rot.quat_normalize(q)  # the stack path
    euler = rot.euler_zyx_from_quat(unit)
    for i in range(len(q)):
        np.testing.assert_array_equal(rot.quat_normalize(q[i]), unit[i])
        np.testing.assert_allclose(rot.euler_zyx_from_quat(unit[i]), euler[i], atol=1e-15)
        back = rot.quat_from_matrix(rot.rotation_matrix(unit[i]))
        np.testing.assert_allclose(back, rot.quat_canonical(unit[i]), atol=1e-14)
    for bad in ([0.0, 0.0, 0.0, 0.0], [math.nan, 1.0, 0.0, 0.0], [math.inf, 0.0, 0.0, 0.0]):
        with pytest.raises(ValueError):
            rot.quat_normalize(bad)
    with pytest.raises(ValueError):
        rot.as_vector([1.0, math.nan, 0.0], 3)
