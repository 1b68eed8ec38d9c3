"""Quaternion and rotation helpers (numpy), in the project's conventions.

Conventions
-----------
- Quaternions are numpy arrays ``[w, x, y, z]`` (scalar first, Hamilton product).
- ``q_frd_to_ned`` rotates body FRD vectors into world NED: ``v_ned = R(q) @ v_frd``,
  with ``R = rotation_matrix(q)``.
- Euler angles follow the Z-Y-X (yaw, then pitch, then roll) sequence, in radians,
  and are passed and returned in the order ``roll, pitch, yaw`` as MAVLink ATTITUDE does:
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
- Functions taking quaternions accept one ``(4,)`` array or a stack ``(..., 4)`` where
  that is cheap (multiply, conjugate, normalize, rotation matrix, Euler conversions).

Only numpy; no I/O. Used by ``companion.control`` and by tests.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])
"""The identity rotation ``[w, x, y, z]``."""


def as_vector(x: ArrayLike, n: int, name: str = "vector") -> FloatArray:
    """A read-only float copy of ``x`` with shape ``(n,)``; ValueError names ``name`` otherwise.

    Used by the frozen dataclasses of ``companion.control`` so that their arrays
    cannot be mutated after construction.
    """
    a = np.array(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} numbers, got shape {np.shape(x)}")
    if not all(map(math.isfinite, a.tolist())):  # 3x faster than np.isfinite for n <= 4
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")
    a.setflags(write=False)
    return a


def wrap_pi(angle_rad: ArrayLike) -> FloatArray:
    """Wrap an angle (or array of angles) [rad] into [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=float)
    return np.asarray((a + math.pi) % (2.0 * math.pi) - math.pi)


def quat_multiply(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product ``p * q`` (apply ``q`` first, then ``p``); broadcasts over ``(..., 4)``."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate ``[w, -x, -y, -z]`` (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return np.asarray(q * np.array([1.0, -1.0, -1.0, -1.0]))


def quat_normalize(q: ArrayLike) -> FloatArray:
    """Unit quaternion along ``q``; ValueError for a zero or non-finite quaternion."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):  # one quaternion: scalar math, same sum order as the norm below
        w, x, y, z = q.tolist()
        s = math.sqrt(w * w + x * x + y * y + z * z)
        if not math.isfinite(s) or s < 1e-12:
            raise ValueError(f"cannot normalize quaternion {q.tolist()}")
        return np.array([w / s, x / s, y / s, z / s])
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n < 1e-12):
        raise ValueError(f"cannot normalize quaternion {q.tolist()}")
    return np.asarray(q / n)


def quat_canonical(q: ArrayLike) -> FloatArray:
    """``q`` or ``-q`` (same rotation), whichever has ``w >= 0``."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0.0, -q, q)


def rotation_matrix(q_frd_to_ned: ArrayLike) -> FloatArray:
    """Direction cosine matrix ``R`` (FRD to NED: ``v_ned = R @ v_frd``) of a unit quaternion.

    Broadcasts: ``(..., 4)`` gives ``(..., 3, 3)``.
    """
    q = np.asarray(q_frd_to_ned, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )
    return np.asarray(r)


def rotate_vector(q_frd_to_ned: ArrayLike, v_frd: ArrayLike) -> FloatArray:
    """``R(q) @ v``: a body FRD vector expressed in NED (same units as ``v_frd``)."""
    r = rotation_matrix(q_frd_to_ned)
    return np.asarray(np.einsum("...ij,...j->...i", r, np.asarray(v_frd, dtype=float)))


def quat_from_matrix(r: ArrayLike) -> FloatArray:
    """Unit quaternion (``w >= 0``) of a rotation matrix; robust for any angle (Shepperd).

    The largest of ``w, x, y, z`` is computed from the diagonal, the others from the
    off-diagonal terms, so precision does not degrade near 180 degrees.
    """
    m = np.asarray(r, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"expected a 3x3 matrix, got shape {m.shape}")
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    return np.array(quat_of_elements(m00, m01, m02, m10, m11, m12, m20, m21, m22))


def quat_of_elements(
    m00: float, m01: float, m02: float,
    m10: float, m11: float, m12: float,
    m20: float, m21: float, m22: float,
) -> tuple[float, float, float, float]:  # fmt: skip
    """:func:`quat_from_matrix` of the matrix with rows ``(m00, m01, m02)``, ... given as
    floats, as four floats ``(w, x, y, z)`` (the same operations: the same bits)."""
    tr = m00 + m11 + m22
    i, best = 0, tr  # the first largest of (tr, m00, m11, m22), as argmax picks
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
    qw, qx, qy, qz = q
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"cannot normalize quaternion {list(q)}")
    sign = -1.0 if qw < 0.0 else 1.0
    return (sign * qw / n, sign * qx / n, sign * qy / n, sign * qz / n)


def quat_from_euler_zyx(
    roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike
) -> FloatArray:
    """Quaternion of Z-Y-X Euler angles [rad]: ``R = Rz(yaw) Ry(pitch) Rx(roll)``. Broadcasts."""
    hr = 0.5 * np.asarray(roll_rad, dtype=float)
    hp = 0.5 * np.asarray(pitch_rad, dtype=float)
    hy = 0.5 * np.asarray(yaw_rad, dtype=float)
    cr, sr = np.cos(hr), np.sin(hr)
    cp, sp = np.cos(hp), np.sin(hp)
    cy, sy = np.cos(hy), np.sin(hy)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def euler_zyx_from_quat(q_frd_to_ned: ArrayLike) -> FloatArray:
    """Z-Y-X Euler angles ``[roll, pitch, yaw]`` [rad] of a unit quaternion. Broadcasts.

    Pitch is in [-pi/2, pi/2]; roll and yaw in [-pi, pi]. At pitch = +-90 deg
    (gimbal lock) roll and yaw are not unique; the result is still a valid pair.
    """
    q = np.asarray(q_frd_to_ned, dtype=float)
    if q.shape == (4,):  # one quaternion: scalar math (a tenth of the numpy call overhead)
        return np.array(_euler_zyx_scalar(*q.tolist()))
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def _euler_zyx_scalar(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """:func:`euler_zyx_from_quat` of one quaternion, in floats: (roll, pitch, yaw) [rad]."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def yaw_from_quat(q_frd_to_ned: ArrayLike) -> float:
    """Z-Y-X yaw [rad] of one unit quaternion, in [-pi, pi]."""
    return float(euler_zyx_from_quat(q_frd_to_ned)[..., 2])


def quat_from_axis_angle(axis: ArrayLike, angle_rad: float) -> FloatArray:
    """Rotation by ``angle_rad`` about unit-normalised ``axis`` (right-hand rule)."""
    a = np.asarray(axis, dtype=float)
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        if abs(angle_rad) < 1e-12:
            return IDENTITY_QUAT.copy()
        raise ValueError("zero rotation axis with a non-zero angle")
    h = 0.5 * angle_rad
    return np.concatenate([[math.cos(h)], math.sin(h) * a / n])


def quat_from_rotvec(rotvec_rad: ArrayLike) -> FloatArray:
    """Quaternion of a rotation vector (axis times angle [rad])."""
    v = np.asarray(rotvec_rad, dtype=float)
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return quat_normalize(np.concatenate([[1.0], 0.5 * v]))
    return quat_from_axis_angle(v, angle)


def rotvec_from_quat(q: ArrayLike) -> FloatArray:
    """Rotation vector (axis times angle [rad], angle in [0, pi]) of a unit quaternion.

    Shortest path: ``q`` and ``-q`` give the same result (the sign is flipped when
    ``w < 0``), so the angle never exceeds pi.
    """
    qc = quat_canonical(np.asarray(q, dtype=float))
    w = float(np.clip(qc[0], -1.0, 1.0))
    v = qc[1:]
    s = float(np.linalg.norm(v))
    if s < 1e-9:
        # small angle: angle/sin(angle/2) -> 2 (+ angle^2/12 correction)
        return np.asarray(2.0 * v / max(w, 1e-12))
    angle = 2.0 * math.atan2(s, w)
    return np.asarray(v * (angle / s))


def quat_error_rotvec(q_frd_to_ned: ArrayLike, q_des_frd_to_ned: ArrayLike) -> FloatArray:
    """Attitude error ``e = q - q_des`` as a body-frame rotation vector [rad], shortest path.

    ``e = rotvec(conj(q_des) * q)``: the rotation that takes the desired body frame to
    the current one. Its axis has the same components in the desired and the current
    body frames (a rotation leaves its own axis unchanged), so ``e`` is a body FRD
    vector in either; ``|e|`` is the angle between the two attitudes, at most pi.
    For small errors ``e ~ (roll - roll_des, pitch - pitch_des, yaw - yaw_des)`` about
    the body axes, without any Euler wrap problems.
    """
    q_err = quat_multiply(quat_conjugate(q_des_frd_to_ned), q_frd_to_ned)
    return rotvec_from_quat(q_err)


def quat_angle_rad(p: ArrayLike, q: ArrayLike) -> float:
    """Angle [rad] of the rotation between attitudes ``p`` and ``q`` (in [0, pi])."""
    d = abs(float(np.dot(quat_normalize(p), quat_normalize(q))))
    return 2.0 * math.acos(min(d, 1.0))


def quat_derivative(q: ArrayLike, rates_frd_rad_s: ArrayLike) -> FloatArray:
    """Time derivative of ``q_frd_to_ned`` for body rates ``rates_frd_rad_s`` [1/s]."""
    w = np.asarray(rates_frd_rad_s, dtype=float)
    return 0.5 * quat_multiply(q, np.concatenate([[0.0], w]))
