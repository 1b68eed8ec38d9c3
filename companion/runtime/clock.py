"""Tick sources of the control loop: wall time, or the autopilot's time from telemetry.

``WallTicker`` (``clock = "wall"``, the field): ticks every ``period_s`` of
``time.monotonic()``; it sleeps to the tick and then takes all telemetry received since
the last one (one wake-up per tick, not one per datagram); the setpoint is stamped with
the newest telemetry ``time_boot_ms``.

``AutopilotTicker`` (``clock = "autopilot"``, speed-up and lockstep runs): simulated time
is the autopilot's ``time_boot_ms``. A tick is due when telemetry stamped at or after
the next tick time has arrived (with the rest of its datagram: ``AutopilotLink.poll``);
the loop is driven by telemetry arrival (blocking reads with
a timeout), never by sleeping. Tick times are multiples of the period: after answering
a tick stamped ``t`` the next is due at ``(t // period + 1) * period``. This is the
SITL's lockstep contract (``sitl_sim/clock.py``) when the period equals sitl-sim's
``--lockstep-period-ms``: every world tick gets exactly one answer, stamped with the
newest telemetry time, at once (so a run is deterministic).

Both return ``None`` from :meth:`wait` when no tick came within ``max_wall_s``, so the
caller can run its wall-time checks (stale telemetry) while the autopilot is silent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

from companion.link.api import AutopilotLink


@dataclass(frozen=True)
class Tick:
    """One control tick.

    Attributes:
        t_s: time of the tick on the loop's clock [s] (wall since start, or autopilot time).
        dt_s: time since the previous tick on that clock [s].
        stamp_ms: ``time_boot_ms`` for the setpoint: the newest telemetry time [ms].
        index: tick counter (0 first).
    """

    t_s: float
    dt_s: float
    stamp_ms: int
    index: int


class Ticker(Protocol):
    period_s: float

    def wait(self, link: AutopilotLink, max_wall_s: float) -> Tick | None:
        """Receive until the next tick (None if none within ``max_wall_s`` wall seconds)."""
        ...


class WallTicker:
    """Fixed-rate ticks on ``time.monotonic()`` (see the module docstring)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._t0 = time.monotonic()
        self._next = self._t0
        self._last: float | None = None
        self._index = 0

    def wait(self, link: AutopilotLink, max_wall_s: float) -> Tick | None:
        remaining = self._next - time.monotonic()
        if remaining > max_wall_s:
            link.poll(max_wall_s)
            return None
        if remaining > 0.0:
            # sleep to the tick, then take what came meanwhile at once: at the tick the
            # newest telemetry is the same, but the process wakes once per tick instead of
            # once per datagram (250 per second from a 250 Hz autopilot loop)
            time.sleep(remaining)
        link.poll(0.0)
        now = time.monotonic()
        dt = self.period_s if self._last is None else now - self._last
        self._last = now
        self._next += self.period_s
        if self._next < now:  # fell behind by more than a period: resynchronise
            self._next = now + self.period_s
        tick = Tick(now - self._t0, dt, int(link.telemetry().time_boot_ms or 0), self._index)
        self._index += 1
        return tick


class AutopilotTicker:
    """Ticks on the autopilot's time, driven by telemetry arrival (module docstring)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.period_ms = max(1, round(period_s * 1000.0))
        self.next_ms = 0
        self._last_ms: int | None = None
        self._index = 0

    def answered(self, t_ms: int) -> None:
        """A setpoint stamped ``t_ms`` went out outside :meth:`wait` (the lockstep hello)."""
        self.next_ms = max(self.next_ms, (t_ms // self.period_ms + 1) * self.period_ms)

    def wait(self, link: AutopilotLink, max_wall_s: float) -> Tick | None:
        def due() -> bool:
            t = link.time_boot_ms()  # between datagrams (or messages): the cheap read
            return t is not None and t >= self.next_ms

        link.poll(max_wall_s, due)
        t_ms = link.telemetry().time_boot_ms
        if t_ms is None or t_ms < self.next_ms:
            return None
        dt = self.period_s if self._last_ms is None else (t_ms - self._last_ms) / 1000.0
        self._last_ms = t_ms
        self.next_ms = (t_ms // self.period_ms + 1) * self.period_ms
        tick = Tick(t_ms / 1000.0, dt, t_ms, self._index)
        self._index += 1
        return tick
