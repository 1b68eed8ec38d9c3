"""The SITL's run log: events (JSON lines) and per-vehicle state (CSV), in simulated time.

Layout of a log folder::

    events.jsonl          one JSON object per line: {"t_s", "vehicle", "kind", "text", ...}
    vehicle<i>.csv        state at ``state_hz`` of simulated time (world NED frame)
    vehicle<i>.tlog       every MAVLink message on the API link (written by the endpoint)

Everything is stamped with simulated time, so two lockstep runs write the
same files.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import IO, Any

import numpy as np

STATE_COLUMNS = (
    "t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
    "qw", "qx", "qy", "qz", "p_rad_s", "q_rad_s", "r_rad_s",
    "pwm1_us", "pwm2_us", "pwm3_us", "pwm4_us", "armed", "mode",
)  # fmt: skip
_ROW_TAIL = ",".join(["%.6g"] * 13 + ["%.1f"] * 4 + ["%d", "%s"]) + "\r\n"
"""one CSV row after its time column: what ``csv.writer`` makes of the formatted fields"""
_NEEDS_QUOTES = frozenset(',"\r\n')
"""characters that make ``csv.writer`` quote a field (a mode name with one takes its path)"""
_EVENT_RANK = {"collision": 0, "lockstep": 1}
"""where an event kind stands among the events of one time (``RunLog.event``); others 2"""
_TakenRows = tuple[float, list[list[float]], list[list[float]], list[bool], list[str]]
"""(t_s, state rows' first 13 values, PWM rows, armed, modes) of one ``take_state``"""


class RunLog:
    """Writes events and per-vehicle state rows; a no-op when ``folder`` is None."""

    def __init__(self, folder: Path | None, n_vehicles: int, state_hz: float = 50.0) -> None:
        self.folder = folder
        self.state_period_s = 1.0 / state_hz
        self._next_state_s = 0.0
        self._events: IO[str] | None = None
        self._files: list[IO[str]] = []
        self._writers: list[Any] = []
        self._taken: list[_TakenRows] = []
        """rows taken by ``take_state``, not written yet"""
        self._held: list[tuple[float, int, int, int, str]] | None = None
        """events held back by :meth:`hold_events` (sort key, then the line), or None"""
        if folder is None:
            return
        folder.mkdir(parents=True, exist_ok=True)
        self._events = (folder / "events.jsonl").open("w")
        for i in range(n_vehicles):
            fh = (folder / f"vehicle{i}.csv").open("w", newline="")
            w = csv.writer(fh)
            w.writerow(STATE_COLUMNS)
            self._files.append(fh)
            self._writers.append(w)

    def event(self, t_s: float, vehicle: int | None, kind: str, text: str, **extra: Any) -> None:
        """Record one event (mode change, failsafe, collision, lockstep drop-out...)."""
        if self._events is None:
            return
        rec = {"t_s": round(t_s, 6), "vehicle": vehicle, "kind": kind, "text": text, **extra}
        line = json.dumps(rec, sort_keys=True) + "\n"
        held = self._held
        if held is None:
            self._events.write(line)
            return
        # the one-step loop's order: a frame's contacts (stamped at its end), then the
        # lockstep's drop-outs at that tick boundary vehicle by vehicle (a companion that
        # ended is dropped when its goodbye arrives: in any order), then the next
        # frame's firmware events vehicle by vehicle; within one of those, the order
        # recorded
        rank = _EVENT_RANK.get(kind, 2)
        held.append((t_s, rank, (vehicle or 0) if rank != 0 else 0, len(held), line))

    def hold_events(self) -> None:
        """From now on keep events back until :meth:`release_events` (the pipelined
        lockstep steps the vehicles of one tick in an order that depends on wall time)."""
        if self._held is None:
            self._held = []

    def release_events(self) -> None:
        """Write the events held back, in the order the one-step loop records them."""
        held = self._held
        if not held or self._events is None:
            return
        held.sort()
        self._events.write("".join(h[-1] for h in held))
        held.clear()

    def state_due(self, t_s: float) -> bool:
        return self.folder is not None and t_s + 1e-9 >= self._next_state_s

    def plan_state_rows(self, times_s: list[float]) -> list[bool]:
        """Which of these frame times (ascending) the one-step loop would take a row at
        (``state_due``, then ``take_state``, frame by frame): advances the schedule as
        those calls would. The rows are then given with :meth:`add_rows`."""
        due = []
        for t_s in times_s:
            d = self.state_due(t_s)
            if d:
                self._advance_schedule(t_s)
            due.append(d)
        return due

    def state(
        self, t_s: float, state: np.ndarray, pwm_us: np.ndarray, armed: list[bool], modes: list[str]
    ) -> None:
        """Write one row per vehicle from the world state (N, 17) and PWM (N, 4)."""
        self.take_state(t_s, state, pwm_us, armed, modes)
        self.write_taken()

    def take_state(
        self, t_s: float, state: np.ndarray, pwm_us: np.ndarray, armed: list[bool], modes: list[str]
    ) -> None:
        """:meth:`state`'s rows as of now, written at the next :meth:`write_taken` (or close).

        The values are copied now, so the caller may go on changing ``state`` and ``pwm_us``;
        lockstep takes the rows inside a tick and writes them once its telemetry is out.
        """
        if not self._writers:
            return
        self._advance_schedule(t_s)
        n = len(self._writers)
        self._taken.append(
            (t_s, state[:n, :13].tolist(), pwm_us[:n].tolist(), list(armed), list(modes))
        )

    def add_rows(
        self,
        t_s: float,
        xs: list[list[float]],
        pwms: list[list[float]],
        armed: list[bool],
        modes: list[str],
    ) -> None:
        """Rows planned by :meth:`plan_state_rows`, one per vehicle: each one's first 13
        state values, its PWM [us], armed, mode; written at the next :meth:`write_taken`."""
        if self._writers:
            self._taken.append((t_s, xs, pwms, armed, modes))

    def _advance_schedule(self, t_s: float) -> None:
        self._next_state_s = (
            math.floor(t_s / self.state_period_s + 1e-9) + 1
        ) * self.state_period_s

    def write_taken(self) -> None:
        """Write the rows taken by :meth:`take_state` since the last call, in order."""
        taken = self._taken
        if not taken:
            return
        row_tail = _ROW_TAIL
        for t_s, xs, pwms, armed, modes in taken:
            head = f"{t_s:.4f},"
            for i, (fh, w) in enumerate(zip(self._files, self._writers, strict=True)):
                mode = modes[i]
                if isinstance(mode, str) and not _NEEDS_QUOTES.intersection(mode):
                    fh.write(head + row_tail % (*xs[i], *pwms[i], int(armed[i]), mode))
                else:  # the csv module's quoting (never for the shipped mode names)
                    w.writerow(
                        [f"{t_s:.4f}"]
                        + [f"{v:.6g}" for v in xs[i]]
                        + [f"{v:.1f}" for v in pwms[i]]
                        + [int(armed[i]), mode]
                    )
        taken.clear()

    def close(self) -> None:
        self.release_events()
        self.write_taken()
        if self._events is not None:
            self._events.close()
            self._events = None
        for fh in self._files:
            fh.close()
        self._files, self._writers = [], []
