"""The latest samples of every peer, with their history and age (pure).

Each peer keeps its last ``depth`` samples sorted by ``stamp_ms``; a sample with a stamp
already held replaces it (a duplicate). A sample more than ``REBOOT_GAP_MS`` older than
the peer's newest means its autopilot restarted (time_boot_ms went back): the history is
cleared and starts again from it. Ages use the receiver's monotonic clock
(``received_wall_s``), never the peers' clocks.
"""

from __future__ import annotations

import bisect

from companion.swarm.sample import SwarmSample

REBOOT_GAP_MS = 10_000
"""A stamp this far behind the newest one is a restart, not a late datagram [ms]."""


class PeerTable:
    """Per-sysid sample history.

    Args:
        depth: samples kept per peer (>= 1).
    """

    def __init__(self, depth: int = 8) -> None:
        if depth < 1:
            raise ValueError(f"history depth must be >= 1, got {depth}")
        self.depth = depth
        self._history: dict[int, list[SwarmSample]] = {}
        self._ids: list[int] | None = None
        """:meth:`peer_ids` until a new peer appears."""

    def add(self, sample: SwarmSample) -> bool:
        """Store a sample; True if it is the first of a new peer."""
        hist = self._history.get(sample.sysid)
        if hist is None:
            self._history[sample.sysid] = [sample]
            self._ids = None
            return True
        if sample.stamp_ms > hist[-1].stamp_ms:  # the usual case: newer than all kept
            hist.append(sample)
            if len(hist) > self.depth:
                del hist[0]
            return False
        if sample.stamp_ms + REBOOT_GAP_MS < hist[-1].stamp_ms:
            hist.clear()
        stamps = [s.stamp_ms for s in hist]
        i = bisect.bisect_left(stamps, sample.stamp_ms)
        if i < len(hist) and hist[i].stamp_ms == sample.stamp_ms:
            hist[i] = sample
        else:
            hist.insert(i, sample)
        del hist[: max(0, len(hist) - self.depth)]
        return False

    def latest(self, sysid: int, before_stamp_ms: int | None = None) -> SwarmSample | None:
        """Newest sample of ``sysid``; with ``before_stamp_ms``, newest with a smaller stamp."""
        hist = self._history.get(sysid)
        if not hist:
            return None
        if before_stamp_ms is None:
            return hist[-1]
        for s in reversed(hist):  # sorted by stamp: the first one below is the newest
            if s.stamp_ms < before_stamp_ms:
                return s
        return None

    def history(self, sysid: int) -> list[SwarmSample]:
        """The samples kept for ``sysid``, oldest first."""
        return list(self._history.get(sysid, ()))

    def age_s(self, sysid: int, now_wall_s: float) -> float | None:
        """Seconds since the newest sample of ``sysid`` arrived (None if never heard)."""
        s = self.latest(sysid)
        return None if s is None else now_wall_s - s.received_wall_s

    def newest(self) -> list[SwarmSample]:
        """The newest sample of every peer, in sysid order (one call instead of
        ``latest`` per peer)."""
        if self._ids is None:
            self._ids = sorted(self._history)
        history = self._history
        return [history[i][-1] for i in self._ids if history[i]]

    def peer_ids(self) -> list[int]:
        """Sysids with at least one sample, sorted (a new list each call)."""
        if self._ids is None:
            self._ids = sorted(self._history)
        return list(self._ids)
