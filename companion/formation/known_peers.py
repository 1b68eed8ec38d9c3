"""What one troop member knows of its peers (pure): the last view of every peer it has
heard, in numpy arrays, and each peer's acceleration estimate.

:class:`KnownPeers` is the memory of :class:`companion.formation.member.TroopMember`.
Each tick it takes the tick's views (a ``{member: PeerView}`` mapping, or a
:class:`~companion.formation.peer_frame.PeerFrame` of which it reads only the rows that
changed) and keeps one row per peer ever heard, in the order first heard (within one
tick, the views' order): sums and searches over the peers run in that order, as they
did over the ``{member: last view}`` dict this replaces, so their floating-point
results are the same. Per row:

- whether the peer has a view this tick (``present``);
- the last view and its position, velocity and age [m, m/s, s] (a peer absent this tick
  keeps the age it had when last present);
- the acceleration estimate [m/s^2] from the velocities of its last two samples.

A tick in which no view changed costs a few numpy calls whatever the troop size; only
the rows whose view changed cost Python work.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from companion.formation.peer_frame import PeerFrame
from uavcore.rotation import FloatArray

if TYPE_CHECKING:
    from companion.formation.member import PeerView

ACC_ESTIMATE_LIMIT_M_S2 = 5.0
"""Bound of a peer's acceleration estimated from its last two velocities [m/s^2]."""
ACC_ESTIMATE_MAX_GAP_S = 0.5
"""Samples farther apart than this [s] give no acceleration estimate (zero)."""
NEW_SAMPLE_S = 1e-6
"""A view whose sample time (tick time minus age) is later than the last one used by
more than this [s] updates the acceleration estimate."""
FLOAT_PEERS = 8
"""Up to this many peers, :meth:`KnownPeers.all_farther_than` loops in floats (beyond,
its numpy-free loop would cost more than the caller's array path)."""
_max = np.maximum.reduce  # ndarray.max() without its Python wrapper (per-tick hot path)
_NEAR_TIE = 1e-9
"""Relative band within which squared distances (or norms against the bound) are
decided again with the exact per-row norm, so results match the per-peer code."""


class KnownPeers:
    """The peers of member ``own`` of a troop of ``n`` (module docstring); a view is
    fresh when present and younger than ``timeout_s`` [s].

    Feed it with one of :meth:`ingest_views` / :meth:`ingest_frame` per tick.
    """

    def __init__(self, n: int, own: int, timeout_s: float) -> None:
        self.n = n
        self.own = own
        self.timeout_s = timeout_s
        self.order: list[int] = []
        """Members heard, first heard first (row r is member ``order[r]``)."""
        self._row = [-1] * n  # member -> row (-1: never heard)
        self._unheard = np.ones(n, dtype=bool)  # by member id (the own id: False)
        self._unheard[own] = False
        self._idx = np.zeros(0, dtype=np.intp)  # row -> member
        self._h = 0  # rows in use
        self._views: list[PeerView | None] = []  # by row, fed by ingest_views
        self._frame: PeerFrame | None = None  # the frame fed by ingest_frame
        self._pos = np.zeros((n, 3))
        self._vel = np.zeros((n, 3))
        self._age = np.zeros(n)
        self._present = np.zeros(n, dtype=bool)
        self._all_present = True  # every heard row is present this tick
        self._live: NDArray[np.bool_] | None = None  # (h,) younger than timeout_s; None: all
        self._frame_revision = -1  # revision of the frame read last (-1: none)
        self._frame_version = np.full(n, -1, dtype=np.int64)  # per row, the version read
        self._acc_stamp_s = np.zeros(n)
        self._acc_vel = np.zeros((n, 3))
        self._acc = np.zeros((n, 3))

    # --- input ----------------------------------------------------------------------

    def ingest_views(self, t_s: float, peers: Mapping[int, PeerView]) -> None:
        """This tick's views at loop time ``t_s`` [s] (keys outside 0..n-1 and the own id
        are ignored)."""
        present = np.zeros(self.n, dtype=bool)
        new = []
        for k, v in peers.items():
            if k == self.own or not 0 <= k < self.n:
                continue
            r = self._row[k]
            if r < 0:
                r = self._add(k)
                new.append(r)
            self._views[r] = v
            self._pos[r] = v.pos_ned_m
            self._vel[r] = v.vel_ned_m_s
            present[r] = True
            self._age[r] = v.age_s
        self._frame = None
        self._frame_revision = -1  # a frame read next is read in full
        self._frame_version[:] = -1
        self._present = present
        self._all_present = bool(present[: self._h].all())
        self._finish(t_s, new)

    def ingest_frame(self, t_s: float, frame: PeerFrame) -> None:
        """This tick's views from ``frame`` at loop time ``t_s`` [s]. When the frame's
        views or presence changed (its ``revision``), the changed rows are read one by
        one; otherwise only the ages, in one step."""
        new = []
        self._frame = frame
        if frame.revision != self._frame_revision:
            new = self._sync(frame)
        h = self._h
        if self._all_present:
            self._age[:h] = frame.age_s[self._idx]
        else:
            np.copyto(self._age[:h], frame.age_s[self._idx], where=self._present[:h])
        self._finish(t_s, new)

    def _sync(self, frame: PeerFrame) -> list[int]:
        """Rows for new members (in the frame's order), rows that changed, presence."""
        n = self.n
        new = []
        fp = frame.present[:n]
        if (fp & self._unheard).any():
            for k in frame.order:
                if 0 <= k < n and k != self.own and self._row[k] < 0 and fp[k]:
                    new.append(self._add(k))
        h = self._h
        idx = self._idx
        present = fp[idx]
        version = frame.version[idx]
        rows = np.flatnonzero(present & (version != self._frame_version[:h]))
        if rows.size:  # absent rows keep their last state until present again
            members = idx[rows]
            self._pos[rows] = frame.pos_ned_m[members]
            self._vel[rows] = frame.vel_ned_m_s[members]
            self._frame_version[rows] = version[rows]
        self._present[:h] = present
        self._all_present = bool(present.all())
        self._frame_revision = frame.revision
        return new

    def _add(self, member: int) -> int:
        """A row for ``member`` (first heard now)."""
        r = self._h
        self._h += 1
        self._row[member] = r
        self._unheard[member] = False
        self.order.append(member)
        self._idx = np.array(self.order, dtype=np.intp)
        self._views.append(None)
        self._frame_version[r] = -1
        return r

    def _finish(self, t_s: float, new: list[int]) -> None:
        """Liveness, and the acceleration estimates (``new``: rows added this tick).

        The usual tick (every view present, younger than the timeout, none newer than
        its estimate's) takes four numpy reductions and subtractions; NaN ages fail the
        quick tests and take the full ones."""
        h = self._h
        if h == 0:
            return
        age = self._age[:h]
        self._live = None if _max(age) < self.timeout_s else age < self.timeout_s
        if new:  # first sample of a peer: its time and velocity, no estimate yet
            self._acc_stamp_s[new] = t_s - self._age[new]
            self._acc_vel[new] = self._vel[new]
            self._acc[new] = 0.0
        stamp = t_s - age
        dt = stamp - self._acc_stamp_s[:h]
        if self._all_present and _max(dt) <= NEW_SAMPLE_S:
            return
        upd = ~(dt <= NEW_SAMPLE_S)
        if not self._all_present:
            upd &= self._present[:h]
        if upd.any():
            self._update_acc(np.flatnonzero(upd), stamp, dt)

    def _update_acc(self, rows: NDArray[np.intp], stamp: FloatArray, dt: FloatArray) -> None:
        """Acceleration [m/s^2] of ``rows`` whose sample is newer: (v - v_prev) / dt, zero
        when dt > ACC_ESTIMATE_MAX_GAP_S, bounded by ACC_ESTIMATE_LIMIT_M_S2 (by norm)."""
        dt = dt[rows]
        v = self._vel[rows]
        a = (v - self._acc_vel[rows]) / dt[:, None]
        a[~(dt <= ACC_ESTIMATE_MAX_GAP_S)] = 0.0
        sq = np.sum(a * a, axis=1)
        for i in np.flatnonzero(~(sq <= (ACC_ESTIMATE_LIMIT_M_S2 * (1.0 - _NEAR_TIE)) ** 2)):
            norm = float(np.linalg.norm(a[i]))  # near or over the bound: the exact norm
            if norm > ACC_ESTIMATE_LIMIT_M_S2:
                a[i] = a[i] * (ACC_ESTIMATE_LIMIT_M_S2 / norm)
        self._acc_stamp_s[rows] = stamp[rows]
        self._acc_vel[rows] = v
        self._acc[rows] = a

    # --- queries ----------------------------------------------------------------------

    def heard(self, member: int) -> bool:
        """``member`` had a view at some tick."""
        return 0 <= member < self.n and self._row[member] >= 0

    def view(self, member: int) -> PeerView | None:
        """The view of ``member`` this tick, None when absent. Its ``age_s`` may be that
        of an earlier tick: the age now is :meth:`age_s`."""
        r = self._row[member] if 0 <= member < self.n else -1
        if r < 0 or not self._present[r]:
            return None
        if self._frame is not None:
            return self._frame.stored_view(member)
        return self._views[r]

    def age_s(self, member: int) -> float:
        """Age [s] of the last view of heard ``member`` (now, when present)."""
        return float(self._age[self._row[member]])

    def is_fresh(self, member: int) -> bool:
        """``member`` is present with a view younger than the timeout."""
        r = self._row[member] if 0 <= member < self.n else -1
        return r >= 0 and bool(self._present[r] and (self._live is None or self._live[r]))

    def newly_stale(self, lost: NDArray[np.bool_]) -> list[int]:
        """The heard members not fresh this tick and not ``lost`` ((n,) bool by member
        id), first heard first."""
        if self._all_present and self._live is None:
            return []
        present = self._present[: self._h]
        fresh = present if self._live is None else self._live & present
        return [self.order[r] for r in np.flatnonzero(~fresh & ~lost[self._idx]).tolist()]

    def acc_of(self, member: int) -> FloatArray:
        """The acceleration estimate of ``member`` [m/s^2] (a copy; zero when none)."""
        r = self._row[member] if 0 <= member < self.n else -1
        return self._acc[r].copy() if r >= 0 else np.zeros(3)

    def acc_list(self, member: int) -> list[float]:
        """:meth:`acc_of` as a new list of three floats [m/s^2]."""
        r = self._row[member] if 0 <= member < self.n else -1
        return self._acc[r].tolist() if r >= 0 else [0.0, 0.0, 0.0]

    def pos_of(self, member: int) -> FloatArray:
        """Position [m] of the last view of heard ``member`` (read-only use)."""
        return self._pos[self._row[member]]

    def extrapolated(self) -> tuple[FloatArray, FloatArray]:
        """Every heard peer (k, 3), first heard first: positions [m] and velocities
        [m/s] now. A last view younger than the timeout is moved on by its velocity over
        its age; an older one stays at its position, at rest."""
        h = self._h
        age, pos, vel = self._age[:h], self._pos[:h], self._vel[:h]
        live = self._live
        if live is None:
            return pos + vel * age[:, None], vel
        out = pos.copy()
        out[live] += vel[live] * age[live, None]
        return out, np.where(live[:, None], vel, 0.0)

    def all_farther_than(self, x: float, y: float, z: float, radius_m: float) -> bool:
        """Every heard peer's position now (as :meth:`extrapolated` gives it) is farther
        than ``radius_m`` [m] from ``(x, y, z)`` [m], and its position and velocity are
        finite. In floats, for at most FLOAT_PEERS peers; False when not so, when unsure
        (more peers, NaN) or when the float distance is within rounding of the radius, so
        that the caller then takes its array path."""
        h = self._h
        if h > FLOAT_PEERS:
            return False
        pos = self._pos[:h].tolist()
        vel = self._vel[:h].tolist()
        age = self._age[:h].tolist()
        live = None if self._live is None else self._live.tolist()
        r2 = radius_m * radius_m
        for i in range(h):
            px, py, pz = pos[i]
            vx, vy, vz = vel[i]
            if live is None or live[i]:
                a = age[i]
                px, py, pz = px + vx * a, py + vy * a, pz + vz * a
            dx, dy, dz = px - x, py - y, pz - z
            d2 = dx * dx + dy * dy + dz * dz
            if not (d2 > r2 and math.isfinite(d2 + vx + vy + vz)):
                return False
        return True

    def nearest(self, p_ned_m: FloatArray) -> int | None:
        """The heard peer whose last position is nearest ``p_ned_m`` [m] (None if none);
        on a tie the first heard."""
        h = self._h
        if h == 0:
            return None
        off = self._pos[:h] - p_ned_m
        d2 = np.add.reduce(off * off, axis=1)
        i = int(d2.argmin())
        near = d2 <= d2[i] * (1.0 + _NEAR_TIE) + 1e-300
        if np.count_nonzero(near) == 1:
            return self.order[i]
        band = np.flatnonzero(near).tolist()
        r = min(band, key=lambda r: float(np.linalg.norm(self._pos[r] - p_ned_m)))
        return self.order[r]
