"""Pairwise separation: a bounded, smooth repulsive correction to a member's reference.

Keeps every pair of members at least ``min_separation_m`` apart (the paper's 10 m
protected region, Section IV-B) even when members are out of position, by correcting
the member's own reference; each member computes it alone from its peers' states.

Law, for own position ``p`` and each peer ``j`` at ``p_j`` (distance ``d_j`` [m]):

- unit vector away from the peer ``u_j = (p - p_j) / d_j``; a horizontal "keep right"
  unit vector ``t_j = (-u_j,e, u_j,n, 0) / |.|`` (right of the line of sight towards the
  peer; zero when the peer is straight above/below). Two members head-on both sidestep
  to their own right, so they pass instead of stalling on a line.
- weight ``w_j = S((d_act - d_j) / (d_act - d_min))`` with the smoothstep
  ``S(s) = 3 s^2 - 2 s^3`` for s in [0, 1], ``S = 0`` for s <= 0 (peer at or beyond the
  activation distance ``d_act = min_separation_m + margin_m``) and ``S = 1`` for s >= 1.
  ``S`` has zero slope at both ends, so ``w_j`` is C1 in ``d_j``: it is exactly zero
  beyond ``d_act``, grows smoothly, and saturates at 1 from ``d_min`` inwards.
  (``w_j`` is the normalised gradient magnitude of the potential ``integral of S``.)
- direction ``g_j = u_j + lateral_ratio * t_j``; closing speed
  ``c_j = max(0, -(v - v_j) . u_j)`` [m/s].

Correction (each term clipped to its bound, by norm):

- position offset  ``dp = max_offset_m * sum_j w_j g_j``             (|dp| <= max_offset_m)
- velocity push    ``dv = sum_j w_j c_j u_j``                        (|dv| <= max_push_speed_m_s)
  (the reference velocity stops asking for the closing speed towards a near peer)
- acceleration push ``da = max_push_acc_m_s2 * sum_j w_j g_j``     (|da| <= max_push_acc_m_s2)

All three are zero when every peer is at or beyond ``d_act``. The terms are added to the
member's reference (position, velocity feed-forward, acceleration feed-forward). The
guarantee needs the repulsion to dominate the tracking pull: the acceleration push
``max_push_acc_m_s2`` must exceed the position controller's (saturated) tracking
acceleration, and the margin must cover the stopping distance at the closing speeds the
controller allows; the tests check it with a saturated PD on double integrators.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from uavcore.rotation import FloatArray, as_vector

DEFAULT_MIN_SEPARATION_M = 10.0
"""The paper's protected region between members [m] (Section IV-B)."""

_COINCIDENT_M = 1e-9


@dataclass(frozen=True)
class SeparationParams:
    """Parameters of the separation law (see module docstring).

    Attributes:
        min_separation_m: protected distance between any two members [m] (> 0).
        margin_m: activation distance minus min_separation_m [m] (> 0).
        max_offset_m: bound of the position offset [m] (>= 0).
        max_push_speed_m_s: bound of the velocity push [m/s] (>= 0).
        max_push_acc_m_s2: bound of the acceleration push [m/s^2] (>= 0).
        lateral_ratio: weight of the keep-right sidestep relative to the radial push [1].
    """

    min_separation_m: float = DEFAULT_MIN_SEPARATION_M
    margin_m: float = 10.0
    max_offset_m: float = 10.0
    max_push_speed_m_s: float = 5.0
    max_push_acc_m_s2: float = 8.0
    lateral_ratio: float = 0.5

    def __post_init__(self) -> None:
        for name in ("min_separation_m", "margin_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        for name in ("max_offset_m", "max_push_speed_m_s", "max_push_acc_m_s2", "lateral_ratio"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")

    @property
    def activation_distance_m(self) -> float:
        """Distance [m] at and beyond which a peer causes no correction."""
        return self.min_separation_m + self.margin_m


@dataclass(frozen=True)
class SeparationCorrection:
    """Correction to add to the member's reference.

    Attributes:
        dpos_ned_m: position offset [m].
        dvel_ned_m_s: velocity feed-forward push [m/s].
        dacc_ned_m_s2: acceleration feed-forward push [m/s^2].
        active: True when at least one peer is inside the activation distance.
    """

    dpos_ned_m: FloatArray
    dvel_ned_m_s: FloatArray
    dacc_ned_m_s2: FloatArray
    active: bool

    @property
    def is_zero(self) -> bool:
        """True when all three terms are exactly zero."""
        return not (
            np.any(self.dpos_ned_m) or np.any(self.dvel_ned_m_s) or np.any(self.dacc_ned_m_s2)
        )


def smoothstep_weight(distance_m: float, params: SeparationParams) -> float:
    """The C1 weight ``w(d)`` [1] in [0, 1]: 0 at/beyond d_act, 1 at/inside d_min."""
    s = (params.activation_distance_m - distance_m) / params.margin_m
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return s * s * (3.0 - 2.0 * s)


def _clip_norm(v: FloatArray, bound: float) -> FloatArray:
    n = float(np.linalg.norm(v))
    return v * (bound / n) if n > bound else v


def separation_correction(
    own_pos_ned_m: ArrayLike,
    peer_pos_ned_m: Sequence[ArrayLike] | ArrayLike,
    params: SeparationParams | None = None,
    own_vel_ned_m_s: ArrayLike | None = None,
    peer_vel_ned_m_s: Sequence[ArrayLike] | ArrayLike | None = None,
) -> SeparationCorrection:
    """Separation correction for one member from its peers (module docstring has the law).

    ``peer_pos_ned_m``: (k, 3) peer positions [m] (k may be 0). Velocities [m/s] are
    optional (zero when omitted); they only feed the velocity push. A peer exactly at the
    member's position pushes it north (a deterministic, documented fallback).
    """
    p = params if params is not None else SeparationParams()
    pos = as_vector(own_pos_ned_m, 3, "own_pos_ned_m")
    peers = np.array(peer_pos_ned_m, dtype=float).reshape(-1, 3)
    vel = np.zeros(3) if own_vel_ned_m_s is None else as_vector(own_vel_ned_m_s, 3, "own_vel")
    if peer_vel_ned_m_s is None:
        pvel = np.zeros_like(peers)
    else:
        pvel = np.array(peer_vel_ned_m_s, dtype=float).reshape(-1, 3)
        if pvel.shape != peers.shape:
            raise ValueError(f"peer velocities {pvel.shape} do not match positions {peers.shape}")
    if not (np.all(np.isfinite(peers)) and np.all(np.isfinite(pvel))):
        raise ValueError("peer positions and velocities must be finite")
    return separation_correction_rows(pos, peers, p, vel, pvel)


def separation_correction_rows(
    pos: FloatArray,
    peers: FloatArray,
    p: SeparationParams,
    vel: FloatArray,
    pvel: FloatArray,
) -> SeparationCorrection:
    """:func:`separation_correction` on arrays the caller has checked: own position
    ``pos`` [m] and velocity ``vel`` [m/s] (3,), peer positions ``peers`` [m] and
    velocities ``pvel`` [m/s] (k, 3), all float64 and finite (nothing is copied or
    checked here), parameters ``p``."""
    # only peers near the activation distance can push (w = 0 beyond it): one vectorised
    # distance test first, so a large fleet costs one numpy call, not one loop pass per peer
    off = peers - pos
    near = np.add.reduce(off * off, axis=1) < (p.activation_distance_m + 1e-6) ** 2
    # the usual case, and exactly the zeros the loop below would give (near.any() without
    # its Python wrapper)
    if not np.logical_or.reduce(near):
        return SeparationCorrection(np.zeros(3), np.zeros(3), np.zeros(3), active=False)
    push = np.zeros(3)
    vpush = np.zeros(3)
    active = False
    for pj, vj in zip(peers[near], pvel[near], strict=True):
        rel = pos - pj
        d = float(np.linalg.norm(rel))
        w = smoothstep_weight(d, p)
        if w == 0.0:
            continue
        active = True
        u = rel / d if d > _COINCIDENT_M else np.array([1.0, 0.0, 0.0])
        h = math.hypot(u[0], u[1])
        t = np.array([-u[1] / h, u[0] / h, 0.0]) if h > 1e-9 else np.zeros(3)
        push += w * (u + p.lateral_ratio * t)
        closing = max(0.0, -float(np.dot(vel - vj, u)))
        vpush += w * closing * u
    return SeparationCorrection(
        dpos_ned_m=_clip_norm(p.max_offset_m * push, p.max_offset_m),
        dvel_ned_m_s=_clip_norm(vpush, p.max_push_speed_m_s),
        dacc_ned_m_s2=_clip_norm(p.max_push_acc_m_s2 * push, p.max_push_acc_m_s2),
        active=active,
    )
