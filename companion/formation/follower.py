"""Follower reference from the leader's state and the follower's slot offset.

A follower tracks the point rigidly attached to the leader at its slot offset ``r``
(formation frame: forward, right, down [m]; see :mod:`companion.formation.shapes`).
With ``frame="mission"`` the offset is fixed in NED; with ``frame="heading"`` it turns
with the leader's yaw ``psi`` about the down axis: ``r_ned = R(psi) r``. Then, with
``omega = (0, 0, psi_dot)`` [rad/s] and ``alpha = (0, 0, psi_ddot)`` [rad/s^2] in NED:

- position      p_f = p_l + r_ned                                           [m]
- velocity      v_f = v_l + omega x r_ned                                   [m/s]
- acceleration  a_f = a_l + alpha x r_ned + omega x (omega x r_ned)          [m/s^2]

For ``omega = (0, 0, w)``: ``omega x r = w (-r_e, r_n, 0)`` and
``omega x (omega x r) = -w^2 (r_n, r_e, 0)``. In the mission frame the rotational terms
vanish. The follower's yaw reference is the leader's yaw (the paper's troop flies with
a common heading). The leader's state is used as given (no filtering).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from companion.control.references import ReferenceSample
from companion.formation.shapes import Frame, rotate_offsets_ned_m
from uavcore.rotation import FloatArray, as_vector


def _zeros3() -> FloatArray:
    return np.zeros(3)


@dataclass(frozen=True)
class PeerState:
    """Last known state of a swarm member (the leader, for a follower).

    Attributes:
        pos_ned_m: position, NED mission frame [m].
        vel_ned_m_s: velocity [m/s].
        acc_ned_m_s2: acceleration [m/s^2] (zero when not known).
        yaw_rad: yaw [rad], 0 = north, positive towards east.
        yaw_rate_rad_s: yaw rate [rad/s] (zero when not known).
        yaw_acc_rad_s2: yaw acceleration [rad/s^2] (zero when not known).
        age_s: age of this state at the time of use [s], >= 0.
    """

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray = field(default_factory=_zeros3)
    acc_ned_m_s2: FloatArray = field(default_factory=_zeros3)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acc_rad_s2: float = 0.0
    age_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_ned_m", as_vector(self.pos_ned_m, 3, "pos_ned_m"))
        object.__setattr__(self, "vel_ned_m_s", as_vector(self.vel_ned_m_s, 3, "vel_ned_m_s"))
        object.__setattr__(self, "acc_ned_m_s2", as_vector(self.acc_ned_m_s2, 3, "acc_ned_m_s2"))
        for name in ("yaw_rad", "yaw_rate_rad_s", "yaw_acc_rad_s2"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: must be finite, got {getattr(self, name)!r}")
        if not (math.isfinite(self.age_s) and self.age_s >= 0.0):
            raise ValueError(f"age_s: must be finite and >= 0 s, got {self.age_s!r}")

    def is_fresh(self, timeout_s: float) -> bool:
        """True when ``age_s`` [s] is strictly below ``timeout_s`` [s]."""
        return self.age_s < timeout_s


def follower_reference(
    leader: PeerState, offset_m: ArrayLike, frame: Frame | str = "mission"
) -> ReferenceSample:
    """Reference of the follower at formation-frame ``offset_m`` (3,) [m] from ``leader``.

    ``frame`` is 'mission' (offset fixed in NED) or 'heading' (offset turns with the
    leader's yaw; the leader's yaw rate/acceleration feed the velocity/acceleration).
    Returns a :class:`ReferenceSample` (NED [m], [m/s], [m/s^2], yaw = leader yaw [rad]).
    """
    off = as_vector(offset_m, 3, "offset_m")
    r = rotate_offsets_ned_m(off[None, :], leader.yaw_rad, frame)[0]
    pos = leader.pos_ned_m + r
    vel = leader.vel_ned_m_s.copy()
    acc = leader.acc_ned_m_s2.copy()
    if frame == "heading":
        w = leader.yaw_rate_rad_s
        dw = leader.yaw_acc_rad_s2
        perp = np.array([-r[1], r[0], 0.0])  # (0, 0, 1) x r
        vel = vel + w * perp
        acc = acc + dw * perp - w * w * np.array([r[0], r[1], 0.0])
    return ReferenceSample(pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=acc, yaw_rad=leader.yaw_rad)
