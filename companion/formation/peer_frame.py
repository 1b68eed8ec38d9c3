"""This tick's views of the peers as rows by member id (pure): what a runtime hands a member.

A :class:`PeerFrame` is kept by the runtime from tick to tick. Row ``k`` is member id
``k`` (0..255, the swarm link's range). A row is rewritten (and its ``version`` counted
up) only when that peer's sample changes: its position and velocity go into arrays,
and its :class:`~companion.formation.member.PeerView` is built only when someone asks
for it (usually the leader's alone). The ages of all rows are refreshed every tick at
once (``age_s``, an array), so a tick with no new sample costs no per-peer Python work.
:class:`companion.formation.member.TroopMember` reads a frame with ``step_frame``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from companion.formation.member import PeerView

MEMBER_IDS = 256
"""Member ids a frame can hold: 0..255 (one byte on the swarm link)."""

ViewBuilder = Callable[[Any, float], "PeerView"]
"""Builds the view of a row from its source (e.g. a swarm sample) and its age [s]."""


class PeerFrame:
    """The peers' views of one tick, by member id (see the module docstring).

    Attributes:
        present: (256,) bool: the member has a view this tick.
        age_s: (256,) age of each present member's view now [s] (other rows: stale).
        pos_ned_m, vel_ned_m_s: (256, 3) each row's position [m] and velocity [m/s]
            (mission frame NED), those of its view.
        version: (256,) int: counts the replacements of each row, so a reader finds
            the changed rows by comparing with the versions it has read.
        revision: counts the changes of rows and presence (:meth:`put`,
            :meth:`put_source`, :meth:`set_present`): a reader that has read this
            revision needs only the ages.
        order: the present member ids in the order of the views (the peers' sysid
            order; a member's position is that of the lowest sysid giving it), and
            ``order_idx`` the same as an index array.
    """

    def __init__(self) -> None:
        self.present = np.zeros(MEMBER_IDS, dtype=bool)
        self.age_s = np.zeros(MEMBER_IDS)
        self.pos_ned_m = np.zeros((MEMBER_IDS, 3))
        self.vel_ned_m_s = np.zeros((MEMBER_IDS, 3))
        self.version = np.zeros(MEMBER_IDS, dtype=np.int64)
        self.revision = 0
        self.order: list[int] = []
        self.order_idx = np.zeros(0, dtype=np.intp)
        self._views: list[PeerView | None] = [None] * MEMBER_IDS
        self._sources: list[tuple[Any, ViewBuilder] | None] = [None] * MEMBER_IDS

    def put(self, member: int, view: PeerView) -> None:
        """A new view for ``member`` (0..255); presence: :meth:`set_present`."""
        self._set(member, view.pos_ned_m, view.vel_ned_m_s)
        self._views[member] = view
        self._sources[member] = None

    def put_source(
        self, member: int, pos_ned_m: ArrayLike, vel_ned_m_s: ArrayLike, source: Any,
        build: ViewBuilder,
    ) -> None:  # fmt: skip
        """A new row for ``member``: its position [m] and velocity [m/s] now, its view
        later, when asked for, as ``build(source, age_s)``."""
        self._set(member, pos_ned_m, vel_ned_m_s)
        self._views[member] = None
        self._sources[member] = (source, build)

    def _set(self, member: int, pos_ned_m: ArrayLike, vel_ned_m_s: ArrayLike) -> None:
        self.pos_ned_m[member] = pos_ned_m
        self.vel_ned_m_s[member] = vel_ned_m_s
        self.version[member] += 1
        self.revision += 1

    def set_present(self, order: list[int]) -> None:
        """The members with a view this tick (each put before), in the views' order."""
        if order != self.order:
            self.present[:] = False
            self.present[order] = True
            self.order = order
            self.order_idx = np.array(order, dtype=np.intp)
            self.revision += 1

    def stored_view(self, member: int) -> PeerView:
        """The view of ``member``'s row (put before), built now if not yet: its
        ``age_s`` is the age when it was built (the age now is ``age_s[member]``)."""
        v = self._views[member]
        if v is None:
            src = self._sources[member]
            assert src is not None, f"member {member} has no row"
            v = src[1](src[0], float(self.age_s[member]))
            self._views[member] = v
        return v

    def view(self, member: int) -> PeerView:
        """The view of present ``member`` with its current age [s]."""
        assert self.present[member]
        v = self.stored_view(member)
        age = float(self.age_s[member])
        return v if v.age_s == age else replace(v, age_s=age)

    def mapping(self) -> Mapping[int, PeerView]:
        """The frame as ``{member: view}`` (current ages, built on access), in ``order``."""
        return _FrameViews(self)


class _FrameViews(Mapping[int, "PeerView"]):
    """Read-only ``{member: view}`` over a frame; views with their current age."""

    def __init__(self, frame: PeerFrame) -> None:
        self._frame = frame

    def __getitem__(self, member: int) -> PeerView:
        f = self._frame
        if not (isinstance(member, int) and 0 <= member < MEMBER_IDS and f.present[member]):
            raise KeyError(member)
        return f.view(member)

    def __iter__(self) -> Iterator[int]:
        return iter(self._frame.order)

    def __len__(self) -> int:
        return len(self._frame.order)
