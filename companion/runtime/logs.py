"""Run logs: one folder per run with the tlog, loop.csv, events.log and summary.json.

``<log_dir>/<vehicle>-<YYYYmmdd-HHMMSS>/`` (``-2``, ``-3``... if taken), or a folder given:

- ``mavlink.tlog``: every MAVLink message in and out (written by the link backend);
  ``mavlogdump.py mavlink.tlog`` reads it.
- ``loop.csv``: one row per control tick (columns in :data:`CSV_COLUMNS`): time, phase,
  state (mission frame), reference, setpoint, controller terms.
- ``events.log``: the progress lines printed to stdout (phase changes, status lines,
  failsafes, autopilot STATUSTEXTs), each with the loop time.
- ``summary.json``: phases with start/end times, tracking RMSE and max error during the
  mission phase, failsafes, setpoint counts, exit status and reason.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from uavcore.rotation import FloatArray

CSV_COLUMNS = (
    "t_s", "time_boot_ms", "phase",
    "pos_n_m", "pos_e_m", "pos_d_m", "vel_n_m_s", "vel_e_m_s", "vel_d_m_s",
    "roll_deg", "pitch_deg", "yaw_deg",
    "ref_n_m", "ref_e_m", "ref_d_m", "ref_vn_m_s", "ref_ve_m_s", "ref_vd_m_s",
    "q_w", "q_x", "q_y", "q_z", "thrust", "thrust_norm",
    "err_n_m", "err_e_m", "err_d_m", "vel_des_n_m_s", "vel_des_e_m_s", "vel_des_d_m_s",
    "chi1_n", "chi1_e", "chi1_d", "chi2_n", "chi2_e", "chi2_d", "sat_n", "sat_e", "sat_d",
    "guard",
)  # fmt: skip
"""loop.csv columns: NED mission frame [m, m/s], Euler Z-Y-X [deg], wire thrust [0..1]."""


def make_run_dir(log_dir: Path, vehicle: str, now: dt.datetime | None = None) -> Path:
    """Create ``<log_dir>/<vehicle>-<YYYYmmdd-HHMMSS>`` (suffixed if it exists)."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = log_dir / f"{vehicle}-{stamp}"
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{base.name}-{k}")
    path.mkdir(parents=True)
    return path


@dataclass
class PhaseRecord:
    name: str
    start_s: float
    end_s: float | None = None


@dataclass
class TrackingStats:
    """Position error statistics over the mission phase [m]."""

    n: int = 0
    sum_sq_m2: float = 0.0
    max_m: float = 0.0

    def add(self, error_m: float) -> None:
        self.n += 1
        self.sum_sq_m2 += error_m * error_m
        self.max_m = max(self.max_m, error_m)

    @property
    def rmse_m(self) -> float | None:
        return math.sqrt(self.sum_sq_m2 / self.n) if self.n else None


def _floats(a: Any) -> list[float]:
    """``a`` as a new list of Python floats (one numpy call instead of one per element)."""
    if type(a) is np.ndarray and a.dtype.char == "d":
        return a.tolist()
    return list(np.asarray(a, dtype=float).tolist())


_ROW_NUMBERS = 33
"""Numeric cells of a loop.csv row (``pos_n_m`` .. ``chi2_d``)."""
_ROW_FORMAT = ",".join(["%.5g"] * _ROW_NUMBERS)
"""Those cells as csv.writer writes ``f"{v:.5g}"`` strings: ``%.5g`` is the same format."""


def plain_csv_cell(text: str) -> bool:
    """csv.writer writes ``text`` as it is (no delimiter, quote or line break to quote)."""
    return type(text) is str and not ("," in text or '"' in text or "\n" in text or "\r" in text)


_NAN3 = [math.nan] * 3
_NAN4 = [math.nan] * 4
"""Empty cells of a missing 3- or 4-vector (copied into the row, never changed)."""


@dataclass
class RunLogs:
    """The files of one run and the figures of its summary.

    Args:
        run_dir: the run folder (created by the caller, e.g. :func:`make_run_dir`).
        vehicle: vehicle name (prefix of the progress lines).
        echo: also print progress lines to stdout.
    """

    run_dir: Path
    vehicle: str
    echo: bool = True
    phases: list[PhaseRecord] = field(default_factory=list)
    failsafes: list[dict[str, Any]] = field(default_factory=list)
    tracking: TrackingStats = field(default_factory=TrackingStats)
    info: dict[str, Any] = field(default_factory=dict)
    _csv_file: TextIO | None = None
    _csv: Any = None
    _events: TextIO | None = None

    def __post_init__(self) -> None:
        self._csv_file = (self.run_dir / "loop.csv").open("w", newline="", encoding="utf-8")
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(CSV_COLUMNS)
        self._events = (self.run_dir / "events.log").open("w", encoding="utf-8")

    @property
    def tlog_path(self) -> Path:
        return self.run_dir / "mavlink.tlog"

    def event(self, t_s: float | None, text: str) -> None:
        """A progress line: stdout (flushed) and events.log."""
        stamp = f"{t_s:8.2f} s" if t_s is not None else "       - s"
        line = f"[{self.vehicle}] {stamp}  {text}"
        if self.echo:
            print(line, flush=True)
        if self._events is not None:
            self._events.write(line + "\n")
            self._events.flush()

    def error(self, text: str) -> None:
        """An error line on stderr (and events.log)."""
        print(f"[{self.vehicle}] error: {text}", file=sys.stderr, flush=True)
        if self._events is not None:
            self._events.write(f"[{self.vehicle}] error: {text}\n")
            self._events.flush()

    def phase(self, name: str, t_s: float) -> None:
        """Close the current phase and open ``name`` at ``t_s`` [s]."""
        if self.phases and self.phases[-1].end_s is None:
            self.phases[-1].end_s = t_s
        self.phases.append(PhaseRecord(name, t_s))

    def failsafe(self, kind: str, reason: str, t_s: float | None, action: str) -> None:
        self.failsafes.append({"kind": kind, "reason": reason, "t_s": t_s, "action": action})

    def row(
        self,
        t_s: float,
        stamp_ms: int,
        phase: str,
        pos_ned_m: FloatArray,
        vel_ned_m_s: FloatArray,
        euler_rad: FloatArray,
        ref_pos_ned_m: FloatArray | None,
        ref_vel_ned_m_s: FloatArray | None,
        q: FloatArray | None,
        thrust: float | None,
        terms: dict[str, Any] | None,
        guard: str,
    ) -> None:
        """One loop.csv row (None fields, and NaN, become empty cells; numbers ``.5g``)."""
        t = terms or {}
        nums: list[Any] = _floats(pos_ned_m) + _floats(vel_ned_m_s)
        nums += [math.degrees(x) for x in _floats(euler_rad)]
        nums += _floats(ref_pos_ned_m) if ref_pos_ned_m is not None else _NAN3
        nums += _floats(ref_vel_ned_m_s) if ref_vel_ned_m_s is not None else _NAN3
        nums += _floats(q) if q is not None else _NAN4
        nums.append(math.nan if thrust is None else thrust)
        thrust_norm = t.get("thrust_norm")
        nums.append(math.nan if thrust_norm is None else thrust_norm)
        for k in ("error", "vel_des", "chi1", "chi2"):
            v = t.get(k)
            nums += _NAN3 if v is None else _floats(v)
        sat = t.get("saturation", ("", "", ""))
        total = sum(nums)  # NaN when a cell is NaN (or infinities cancel): the csv path
        if (
            total == total
            and len(nums) == _ROW_NUMBERS
            and type(stamp_ms) is int
            and type(thrust) is float
            and type(thrust_norm) is float
            and type(sat) is tuple
            and len(sat) == 3
            and type(sat[0]) is int
            and type(sat[1]) is int
            and type(sat[2]) is int
            and plain_csv_cell(phase)
            and plain_csv_cell(guard)
            and self._csv_file is not None
        ):
            # the usual control row: every cell a number or a plain word, so csv would
            # neither quote nor leave a cell empty; one format operation, one write
            s0, s1, s2 = sat
            self._csv_file.write(f"{t_s:.3f},{stamp_ms},{phase},{_ROW_FORMAT % tuple(nums)},"
                                 f"{s0},{s1},{s2},{guard}\r\n")  # fmt: skip
            return
        vals: list[Any] = [f"{t_s:.3f}", stamp_ms, phase]
        vals += [f"{v:.5g}" if v == v else "" for v in nums]  # v != v: NaN
        vals += list(sat)
        vals.append(guard)
        self._csv.writerow(vals)

    def track(self, pos_ned_m: FloatArray, ref_ned_m: FloatArray) -> None:
        """Add one mission-phase sample to the tracking statistics."""
        d = np.asarray(pos_ned_m, dtype=float) - np.asarray(ref_ned_m, dtype=float)
        self.tracking.add(math.sqrt(d.dot(d)))  # np.linalg.norm's dot and sqrt: same bits

    def write_summary(self, exit_code: int, reason: str, t_end_s: float | None) -> Path:
        """Close the last phase and write summary.json; returns its path."""
        if self.phases and self.phases[-1].end_s is None:
            self.phases[-1].end_s = t_end_s
        tr = self.tracking
        summary = {
            "vehicle": self.vehicle,
            "exit_code": int(exit_code),
            "exit_reason": reason,
            "phases": [
                {"name": p.name, "start_s": p.start_s, "end_s": p.end_s} for p in self.phases
            ],
            "tracking": {
                "phase": "mission",
                "samples": tr.n,
                "rmse_m": tr.rmse_m,
                "max_error_m": tr.max_m if tr.n else None,
            },
            "failsafes": self.failsafes,
            **self.info,
        }
        path = self.run_dir / "summary.json"
        path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        return path

    def close(self) -> None:
        for fh in (self._csv_file, self._events):
            if fh is not None:
                fh.close()
        self._csv_file = None
        self._events = None
