"""Formation shapes: slot offsets about the leader and their placement in the mission frame.

Formation frame: x forward, y right, z down [m], origin at the leader (slot 0). With
``frame="mission"`` the formation frame *is* the mission NED frame (x = north, y = east),
so the shape keeps its orientation whatever the leader's heading. With
``frame="heading"`` the offsets are rotated about the down axis by the leader's yaw
(``yaw_rad``, 0 = north, positive towards east), so "behind" means behind the leader.

Shapes (``s`` = spacing [m], k = slot index, slot 0 = leader at the origin):

- ``line``: abreast, alternating right/left: (0, +s), (0, -s), (0, +2s), (0, -2s), ...
- ``column``: in trail: (-k s, 0).
- ``triangle`` / ``v``: a V behind the leader, rank r = (k+1)//2, odd k right, even k
  left: (-r s, +r s), (-r s, -r s), ...
- ``diamond``: points of the 45-degree lattice (-(i+j) s, (i-j) s), i, j = 0..m-1 with
  m = ceil(sqrt(n)), front rows first; n = 4 gives the classic diamond
  (0, 0), (-s, +s), (-s, -s), (-2s, 0).
- ``paper``: the paper's troop (Section IV-A, Figs 7-8): exactly 3 vehicles, each
  follower 10 m from the leader in X *and* in Y: slots (0, 0), (-10, +10), (-10, -10)
  with the default spacing. The paper plots |dX| = |dY| = 10 m but does not print the
  signs; both followers behind, one on each side, is the only layout with both
  separations 10 m that keeps the followers 20 m apart (the paper's 20 m safety region)
  and symmetric about the leader's track. It is the ``v`` shape with n = 3.
- ``custom``: offsets given by the caller, shape (n, 3) (or (n, 2): down offset 0).

All offsets have zero down component except ``custom``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Shape = Literal["line", "column", "triangle", "v", "diamond", "paper", "custom"]
Frame = Literal["mission", "heading"]

SHAPES: tuple[str, ...] = ("line", "column", "triangle", "v", "diamond", "paper", "custom")
DEFAULT_SPACING_M = 10.0
"""The paper's separation from the leader in X and in Y [m] (Figs 7-8)."""

_ORIGIN_TOL_M = 1e-9
_UNIQUE_TOL_M = 1e-6


def _validate_n_spacing(n: int, spacing_m: float) -> None:
    if int(n) != n or n < 1:
        raise ValueError(f"formation size n must be an integer >= 1, got {n!r}")
    if not (math.isfinite(spacing_m) and spacing_m > 0.0):
        raise ValueError(f"spacing_m must be finite and > 0 m, got {spacing_m!r}")


def _custom_offsets(custom_offsets_m: ArrayLike | None, n: int | None) -> NDArray[np.float64]:
    if custom_offsets_m is None:
        raise ValueError("shape 'custom' needs custom_offsets_m (n x 3 offsets, m)")
    off = np.array(custom_offsets_m, dtype=float)
    if off.ndim != 2 or off.shape[1] not in (2, 3) or off.shape[0] < 1:
        raise ValueError(f"custom_offsets_m must have shape (n, 3) or (n, 2), got {off.shape}")
    if off.shape[1] == 2:
        off = np.hstack([off, np.zeros((off.shape[0], 1))])
    if n is not None and off.shape[0] != n:
        raise ValueError(f"custom_offsets_m has {off.shape[0]} slots but n = {n}")
    if not np.all(np.isfinite(off)):
        raise ValueError("custom_offsets_m must be finite")
    if float(np.linalg.norm(off[0])) > _ORIGIN_TOL_M:
        raise ValueError(f"custom slot 0 (the leader) must be at the origin, got {off[0].tolist()}")
    for i in range(off.shape[0]):
        for j in range(i + 1, off.shape[0]):
            d = float(np.linalg.norm(off[i] - off[j]))
            if d <= _UNIQUE_TOL_M:
                raise ValueError(f"custom slots {i} and {j} coincide ({d:.3g} m apart)")
    return off


def slot_offsets_m(
    shape: Shape | str,
    n: int | None,
    spacing_m: float = DEFAULT_SPACING_M,
    custom_offsets_m: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Slot offsets in the formation frame (forward, right, down) [m], shape (n, 3).

    Row k is slot k; row 0 (the leader) is the origin. ``n`` may be None only for
    ``custom`` (taken from the offsets) and ``paper`` (3). ``spacing_m`` [m] > 0 scales
    every built-in shape (``custom`` ignores it). Raises ValueError on bad arguments.
    """
    if shape == "custom":
        return _custom_offsets(custom_offsets_m, n)
    if shape == "paper":
        n = 3 if n is None else n
        if n != 3:
            raise ValueError(
                f"shape 'paper' is the paper's 3-vehicle troop, got n = {n}; shape 'v' is the "
                "same wedge for any n"
            )
        shape = "v"
    if n is None:
        raise ValueError(f"shape {shape!r} needs n")
    _validate_n_spacing(n, spacing_m)
    s = float(spacing_m)
    off = np.zeros((n, 3))
    if shape == "line":
        for k in range(1, n):
            r = (k + 1) // 2
            off[k, 1] = r * s if k % 2 == 1 else -r * s
    elif shape == "column":
        off[:, 0] = -s * np.arange(n)
    elif shape in ("triangle", "v"):
        for k in range(1, n):
            r = (k + 1) // 2
            off[k, 0] = -r * s
            off[k, 1] = r * s if k % 2 == 1 else -r * s
    elif shape == "diamond":
        m = math.isqrt(n - 1) + 1  # smallest m with m*m >= n
        pts = [(i + j, abs(i - j), 0 if i >= j else 1, i, j) for i in range(m) for j in range(m)]
        pts.sort()
        for k, (_, _, _, i, j) in enumerate(pts[:n]):
            off[k, 0] = -(i + j) * s
            off[k, 1] = (i - j) * s
    else:
        raise ValueError(f"unknown formation shape {shape!r}; expected one of {SHAPES}")
    return off


def rotate_offsets_ned_m(
    offsets_m: ArrayLike, leader_yaw_rad: float, frame: Frame | str
) -> NDArray[np.float64]:
    """Formation-frame offsets (n, 3) [m] -> NED offsets [m] for ``frame`` 'mission'/'heading'.

    'heading': rotation about down by ``leader_yaw_rad`` [rad]:
    north = x cos(yaw) - y sin(yaw), east = x sin(yaw) + y cos(yaw), down = z.
    """
    off = np.array(offsets_m, dtype=float)
    if frame == "mission":
        return off
    if frame != "heading":
        raise ValueError(f"frame must be 'mission' or 'heading', got {frame!r}")
    if not math.isfinite(leader_yaw_rad):
        raise ValueError(f"leader_yaw_rad must be finite, got {leader_yaw_rad!r}")
    c, s = math.cos(leader_yaw_rad), math.sin(leader_yaw_rad)
    out = off.copy()
    out[:, 0] = c * off[:, 0] - s * off[:, 1]
    out[:, 1] = s * off[:, 0] + c * off[:, 1]
    return out


def slot_positions_ned_m(
    shape: Shape | str,
    n: int | None,
    spacing_m: float,
    leader_pos_ned_m: ArrayLike,
    leader_yaw_rad: float,
    frame: Frame | str,
    custom_offsets_m: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Slot positions in the mission NED frame [m], shape (n, 3); row 0 = leader's position.

    ``leader_pos_ned_m`` (3,) [m]; ``leader_yaw_rad`` [rad] is used only when
    ``frame == 'heading'``. See :func:`slot_offsets_m` for the shapes.
    """
    leader = np.array(leader_pos_ned_m, dtype=float).reshape(-1)
    if leader.shape != (3,) or not np.all(np.isfinite(leader)):
        raise ValueError(f"leader_pos_ned_m must be 3 finite values, got {leader.tolist()}")
    off = slot_offsets_m(shape, n, spacing_m, custom_offsets_m)
    return leader + rotate_offsets_ned_m(off, leader_yaw_rad, frame)


def formation_extent_m(offsets_m: ArrayLike) -> float:
    """Plan-view extent [m]: radius of the smallest circle about the leader containing all slots.

    Uses the horizontal (first two) components of the offsets (n, 2|3) [m]; invariant
    under the heading rotation. This is the margin the obstacle detour adds so that every
    member, not only the leader, keeps the safety distance.
    """
    off = np.array(offsets_m, dtype=float)
    if off.ndim != 2 or off.shape[1] < 2 or off.shape[0] < 1:
        raise ValueError(f"offsets_m must have shape (n, 2) or (n, 3), got {off.shape}")
    return float(np.max(np.hypot(off[:, 0], off[:, 1])))
