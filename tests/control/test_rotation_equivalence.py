"""quat_from_matrix and its float form quat_of_elements give the bits (and errors) of
the original quat_from_matrix, frozen below (do not optimise it)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uavcore.rotation import (
    quat_from_euler_zyx,
    quat_from_matrix,
    quat_of_elements,
    rotation_matrix,
)


def _frozen_quat_from_matrix(r: Any) -> np.ndarray:
    m = np.asarray(r, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"expected a 3x3 matrix, got shape {m.shape}")
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    tr = m00 + m11 + m22
    i, best = 0, tr
    for k, c in ((1, m00), (2, m11), (3, m22)):
        if c > best:
            i, best = k, c
    if i == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif i == 1:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif i == 2:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"cannot normalize quaternion {list(q)}")
    sign = -1.0 if q[0] < 0.0 else 1.0
    return np.array([sign * c / n for c in q])


def _outcome(fn: Any, *args: Any) -> Any:
    try:
        q = np.asarray(fn(*args), dtype=float)
    except (ValueError, ZeroDivisionError) as exc:
        return (type(exc).__name__, str(exc))
    return q.tobytes()


def _matrices(rng: np.random.Generator) -> list[Any]:
    out: list[Any] = []
    for k in range(6000):
        kind = k % 8
        if kind <= 2:  # rotations, some near 180 degrees about an axis
            q = rng.normal(size=4)
            if kind == 1:
                q[0] = rng.normal(scale=1e-6)
            m = rotation_matrix(q / np.linalg.norm(q))
        elif kind == 3:
            m = rotation_matrix(quat_from_euler_zyx(*rng.uniform(-math.pi, math.pi, size=3)))
        elif kind == 4:  # not a rotation
            m = rng.normal(scale=float(rng.choice([1e-9, 1.0, 1e3])), size=(3, 3))
        elif kind == 5:  # hostile entries
            m = rng.normal(size=(3, 3))
            m[int(rng.integers(3)), int(rng.integers(3))] = float(
                rng.choice([math.nan, math.inf, -math.inf, 1e308])
            )
        elif kind == 6:  # exact cases: identity, 180 degree turns, zero, trace -1
            m = [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
                 np.diag([-1.0, -1.0, 1.0]), np.zeros((3, 3)), np.diag([-1.0, 0.0, 0.0]),
                 -np.eye(3)][k // 8 % 7]  # fmt: skip
        else:
            m = rotation_matrix(rng.normal(size=4) / 2.0)  # not unit: scaled rotation
        out.append(m)
    return out


def test_quat_from_matrix_is_bitwise_the_original() -> None:
    rng = np.random.default_rng(11)
    errors = 0
    for m in _matrices(rng):
        want = _outcome(_frozen_quat_from_matrix, m)
        assert _outcome(quat_from_matrix, m) == want
        assert _outcome(quat_from_matrix, np.asarray(m).tolist()) == want
        e = np.asarray(m, dtype=float).ravel().tolist()
        assert _outcome(quat_of_elements, *e) == want
        errors += isinstance(want, tuple)
    assert errors > 10


def test_quat_from_matrix_shape_errors() -> None:
    for bad in (np.eye(2), np.zeros(9), [[1.0, 0.0, 0.0]]):
        assert _outcome(quat_from_matrix, bad) == _outcome(_frozen_quat_from_matrix, bad)
