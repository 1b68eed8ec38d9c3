"""summary.json's ``loop_cpu`` arithmetic: CPU per tick and per loop second, ticks kept."""

from __future__ import annotations

import pytest

from companion.runtime.clock import Tick, WallTicker
from companion.runtime.loop import FlightLoop


def _loop_after(ticks: int, first_s: float, last_s: float, cpu_s: float) -> FlightLoop:
    """A FlightLoop as its run leaves it: only what ``cpu_summary`` reads is set."""
    loop = object.__new__(FlightLoop)
    loop.ticker = WallTicker(0.02)
    loop.ticks = ticks
    loop._first_tick = Tick(first_s, 0.02, 0, 0)
    loop.last_tick = Tick(last_s, 0.02, 0, ticks - 1)
    loop.loop_cpu_s = cpu_s
    return loop


def test_every_tick_kept() -> None:
    s = _loop_after(501, 1.0, 11.0, 0.5).cpu_summary()
    assert s == {"ticks": 501, "cpu_s": 0.5, "cpu_ms_per_tick": pytest.approx(0.998, abs=1e-3),
                 "cpu_ms_per_loop_s": 50.0, "span_s": 10.0, "ticks_kept": 1.0}  # fmt: skip


def test_missed_ticks_show_in_ticks_kept() -> None:
    """A wall-clock loop that skipped 10 of 501 ticks over 10 s kept 98 % of them."""
    s = _loop_after(491, 1.0, 11.0, 0.5).cpu_summary()
    assert s is not None and s["ticks_kept"] == pytest.approx(491 / 501, abs=1e-4)


def test_no_summary_without_a_tick() -> None:
    loop = _loop_after(1, 0.0, 0.0, 0.0)
    loop.ticks, loop._first_tick = 0, None
    assert loop.cpu_summary() is None
