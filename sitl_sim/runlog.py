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


class RunLog:
    """Writes events and per-vehicle state rows; a no-op when ``folder`` is None."""

    def __init__(self, folder: Path | None, n_vehicles: int, state_hz: float = 50.0) -> None:
        self.folder = folder
        self.state_period_s = 1.0 / state_hz
        self._next_state_s = 0.0
        self._events: IO[str] | None = None
        self._files: list[IO[str]] = []
        self._writers: list[Any] = []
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
        self._events.write(json.dumps(rec, sort_keys=True) + "\n")

    def state_due(self, t_s: float) -> bool:
        return self.folder is not None and t_s + 1e-9 >= self._next_state_s

    def state(
        self, t_s: float, state: np.ndarray, pwm_us: np.ndarray, armed: list[bool], modes: list[str]
    ) -> None:
        """Write one row per vehicle from the world state (N, 17) and PWM (N, 4)."""
        if not self._writers:
            return
        self._next_state_s = (
            math.floor(t_s / self.state_period_s + 1e-9) + 1
        ) * self.state_period_s
        for i, w in enumerate(self._writers):
            x = state[i]
            w.writerow(
                [f"{t_s:.4f}"]
                + [f"{v:.6g}" for v in x[:13]]
                + [f"{v:.1f}" for v in pwm_us[i]]
                + [int(armed[i]), modes[i]]
            )

    def close(self) -> None:
        if self._events is not None:
            self._events.close()
            self._events = None
        for fh in self._files:
            fh.close()
        self._files, self._writers = [], []
