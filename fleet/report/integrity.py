"""Whether the run folder can be trusted: how the run ended, and logs that stop early.

- **Run end** (``run.json`` ``reason`` and ``interrupted``, written by the launcher): the
  run ended normally when every companion exited by itself (reason "all companions
  exited", not interrupted). Otherwise (Ctrl-C, wall-time limit, the SITL died) the
  report says so at the top and the check ``run_end`` fails. Without run.json the end is
  not known (a note).
- **Logs cut short**: each log is written up to the end of the process that writes it,
  so a log whose last row is more than the tolerance before that end was cut (a full
  disk, a killed process, a copy cut short) and its metrics would silently cover only
  part of the run. The expected end of each file, in the file's own time [s]:

  - ``member<i>/loop.csv``: the latest record that the member was still running: its
    ``summary.json`` (the end of its last phase, written when it exits) and, on the
    shared clock, the SITL's ``lockstep`` events for its vehicle (the companion ended,
    went silent or rejoined). Without either, for a member that exited with 0 only: the
    latest such end (else last tick) of the other members that exited with 0, with the
    larger :data:`PEER_END_TOL_S` (members land and exit together, within seconds). A
    member that crashed or was stopped leaves no summary: with no record of its end
    nothing is expected of its log (its exit code fails the run anyway).
  - ``member<i>/troop.csv`` (written in the mission phase only): the end of the
    member's mission phase, from ``summary.json`` (phase ``mission``) and from its
    ``loop.csv`` (last ``mission`` tick).
  - ``sitl/vehicle<i>.csv`` of the run's members (every vehicle is simulated until the
    SITL stops, crashed companion or not): the SITL's end, the latest of run.json
    ``sim_time_s``, the simulated time in ``sitl.out``, the other vehicles' last rows,
    the last event in ``events.jsonl`` and, on the shared clock, the members' last
    ticks. A ``vehicle<i>.csv`` of no member (left by an earlier run in a reused
    folder) is not used.

  Tolerance: :data:`LOG_END_TOL_S` or :data:`TOL_TICKS` of the file's row period,
  whichever is larger (a wall clock at a high speed-up ticks sparsely in simulated time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleet.launch import NORMAL_END
from fleet.report.logs import MemberLog, RunFolder, Table
from fleet.report.logs import rel_path as _rel

LOG_END_TOL_S = 2.0
"""A log may end this much [s] before its expected end (the writer's last tick)."""
TOL_TICKS = 5.0
"""... or this many of its row periods, whichever is larger."""
PEER_END_TOL_S = 10.0
"""Tolerance [s] when only the other members' ends are known (they exit within seconds)."""


@dataclass(frozen=True)
class RunEnd:
    """How the run ended, from run.json.

    Attributes:
        reason: run.json ``reason`` (None without run.json or without the key).
        interrupted: run.json ``interrupted`` (None if not recorded).
        sitl_exit_code: run.json ``sitl_exit_code`` (None if not recorded).
        normal: every companion exited by itself; None when run.json is absent.
    """

    reason: str | None
    interrupted: bool | None
    sitl_exit_code: int | None
    normal: bool | None

    def headline(self) -> str | None:
        """The line the report shows first when the run did not end normally, else None."""
        if self.normal is not False:
            return None
        what = self.reason or ("interrupted" if self.interrupted else "reason not recorded")
        sitl = (
            f"; the SITL exited with code {self.sitl_exit_code}"
            if self.sitl_exit_code not in (None, 0)
            else ""
        )
        return (
            f"The run did not end normally: {what}{sitl} (run.json). The logs cover only "
            "the part flown; the numbers below are for that part."
        )


@dataclass(frozen=True)
class LogEnd:
    """One log file's last row against the end of the process that wrote it.

    Attributes:
        file: the file, relative to the run folder.
        kind: "loop.csv", "troop.csv" or "vehicle csv" (SITL ground truth).
        last_row_s: time of its last data row [s], None if it has none.
        expected_end_s: when its writer was last running [s] (module docstring).
        end_from: where ``expected_end_s`` comes from.
        tolerance_s: how much earlier the last row may be [s].
        start_s: time [s] from which rows were expected (used when there is no row).
    """

    file: str
    kind: str
    last_row_s: float | None
    expected_end_s: float
    end_from: str
    tolerance_s: float
    start_s: float = 0.0

    @property
    def gap_s(self) -> float:
        """How long before its expected end the file stops [s] (negative: after it)."""
        last = self.last_row_s if self.last_row_s is not None else self.start_s
        return self.expected_end_s - last

    @property
    def cut_short(self) -> bool:
        """The file stops more than the tolerance before its expected end."""
        return self.gap_s > self.tolerance_s

    def describe(self) -> str:
        """One phrase for the failure line, e.g. ``member1/loop.csv: last row at 103.76 s,
        105.24 s before its end at 209.00 s (member1/summary.json)``."""
        if self.last_row_s is None:
            return (
                f"{self.file}: no data row, its writer ran to {self.expected_end_s:.2f} s "
                f"({self.end_from})"
            )
        return (
            f"{self.file}: last row at {self.last_row_s:.2f} s, {self.gap_s:.2f} s before "
            f"its end at {self.expected_end_s:.2f} s ({self.end_from})"
        )

    def as_dict(self) -> dict[str, Any]:
        """metrics.json form."""
        return {
            "file": self.file,
            "kind": self.kind,
            "last_row_s": None if self.last_row_s is None else round(self.last_row_s, 3),
            "expected_end_s": round(self.expected_end_s, 3),
            "end_from": self.end_from,
            "gap_s": round(self.gap_s, 3),
            "tolerance_s": round(self.tolerance_s, 3),
            "text": self.describe(),
        }


def run_end(run: RunFolder) -> RunEnd:
    """How the run ended (module docstring)."""
    info = run.run_info
    if info is None:
        return RunEnd(None, None, None, None)
    reason = info.get("reason")
    reason = None if reason is None else str(reason)
    inter = info.get("interrupted")
    interrupted = None if inter is None else bool(inter)
    code = info.get("sitl_exit_code")
    sitl_code = None if code is None else int(code)
    if reason is None and interrupted is None:
        return RunEnd(None, None, sitl_code, None)  # an older run.json: not recorded
    normal = not interrupted and (reason is None or reason.startswith(NORMAL_END))
    return RunEnd(reason, interrupted, sitl_code, normal)


def run_end_notes(end: RunEnd) -> list[str]:
    """Notes about the run's end: the headline, or that it is not known."""
    if end.normal is None:
        return ["how the run ended is not recorded (no run.json reason): truncated logs "
                "are found from the members' and the SITL's own records only"]  # fmt: skip
    head = end.headline()
    if head is not None:
        return [head]
    if end.sitl_exit_code not in (None, 0):
        return [f"the SITL exited with code {end.sitl_exit_code} (run.json)"]
    return []


def _time(x: tuple[float, str]) -> float:
    """Sort key of a (time, source) record: the time only (ties: the first source listed)."""
    return x[0]


def _times(t: Table, col: str, scale: float = 1.0) -> np.ndarray:
    v = t.num(col) * scale
    return v[np.isfinite(v)]


def _tolerance(t_s: np.ndarray, floor_s: float = LOG_END_TOL_S) -> float:
    period = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    return max(floor_s, TOL_TICKS * period)


def _last(t_s: np.ndarray) -> float | None:
    return float(t_s[-1]) if len(t_s) else None


def _phases(m: MemberLog) -> list[dict[str, Any]]:
    """summary.json phases, when timed on the autopilot clock (the logs' time base)."""
    s = m.summary or {}
    ph = s.get("phases")
    if s.get("clock", "autopilot") != "autopilot" or not isinstance(ph, list):
        return []
    return [p for p in ph if isinstance(p, dict)]


def _num(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _own_end(run: RunFolder, m: MemberLog, shared: bool) -> tuple[float, str] | None:
    """The latest record [s, source] that member ``m`` was still running, if any."""
    found: list[tuple[float, str]] = []
    phases = _phases(m)
    if phases:
        end = _num(phases[-1].get("end_s"))
        if end is not None:
            found.append((end, _rel(m.dir / "summary.json", run.run_dir)))
    if shared and run.sitl is not None and run.sitl.events:
        src = _rel(run.sitl.dir / "events.jsonl", run.run_dir) + " (lockstep)"
        for e in run.sitl.events:
            t = _num(e.get("t_s"))
            if e.get("kind") == "lockstep" and e.get("vehicle") == m.member and t is not None:
                found.append((t, src))
    return max(found, key=_time) if found else None


def _loop_ends(run: RunFolder, shared: bool) -> list[LogEnd]:
    out: list[LogEnd] = []
    own = {m.member: _own_end(run, m, shared) for m in run.members}
    for m in run.members:
        t = _times(m.loop, "time_boot_ms", 1e-3)
        file = _rel(m.loop.path, run.run_dir)
        ref = own[m.member]
        if ref is not None:
            out.append(LogEnd(file, "loop.csv", _last(t), ref[0], ref[1], _tolerance(t)))
            continue
        if not shared or m.exit_code != 0:
            continue  # crashed or stopped: no record of when, nothing expected
        peers = []
        for p in run.members:
            if p is m or p.exit_code != 0:
                continue
            pr = own[p.member]
            pt = _last(_times(p.loop, "time_boot_ms", 1e-3))
            end = pr[0] if pr is not None else pt
            if end is not None:
                peers.append((end, f"member {p.member}, which also exited with 0"))
        if peers:
            end, src = max(peers, key=_time)
            tol = _tolerance(t, PEER_END_TOL_S)
            out.append(LogEnd(file, "loop.csv", _last(t), end, src, tol))
    return out


def _troop_ends(run: RunFolder) -> list[LogEnd]:
    out: list[LogEnd] = []
    for m in run.members:
        if m.troop is None:
            continue
        found: list[tuple[float, str]] = []
        start: float | None = None
        for ph in _phases(m):
            if ph.get("name") == "mission":
                end, start = _num(ph.get("end_s")), _num(ph.get("start_s"))
                if end is not None:
                    found.append(
                        (end, _rel(m.dir / "summary.json", run.run_dir) + ", phase mission")
                    )
        lt = m.loop.num("time_boot_ms") / 1000.0
        mission = (m.loop.text("phase") == "mission") & np.isfinite(lt)
        if np.any(mission):
            src = _rel(m.loop.path, run.run_dir) + ", last mission tick"
            found.append((float(lt[mission][-1]), src))
            start = float(lt[mission][0]) if start is None else start
        if not found:
            continue
        end, src = max(found, key=_time)
        t = _times(m.troop, "stamp_ms", 1e-3)
        file = _rel(m.troop.path, run.run_dir)
        tol = _tolerance(t)
        out.append(LogEnd(file, "troop.csv", _last(t), end, src, tol, start or 0.0))
    return out


def _vehicle_ends(run: RunFolder, shared: bool) -> list[LogEnd]:
    sitl = run.sitl
    if sitl is None or not sitl.vehicles:
        return []
    found: list[tuple[float, str]] = []
    sim = _num((run.run_info or {}).get("sim_time_s"))
    if sim is not None:
        found.append((sim, "run.json sim_time_s"))
    if sitl.simulated_s is not None:
        found.append((sitl.simulated_s, "sitl.out, the SITL's summary"))
    ids = {m.member for m in run.members} | set(run.missing)
    vehicles = {k: v for k, v in sitl.vehicles.items() if k in ids}  # not a stale file
    ends = {k: _last(_times(v, "t_s")) for k, v in vehicles.items()}
    for k, last in ends.items():
        if last is not None:
            found.append((last, _rel(sitl.vehicles[k].path, run.run_dir)))
    for ev in sitl.events or []:
        t = _num(ev.get("t_s"))
        if t is not None:
            found.append((t, _rel(sitl.dir / "events.jsonl", run.run_dir)))
    if shared:
        for m in run.members:
            last = _last(_times(m.loop, "time_boot_ms", 1e-3))
            if last is not None:
                found.append((last, _rel(m.loop.path, run.run_dir)))
    if not found:
        return []
    end, src = max(found, key=_time)
    out = []
    for k, v in sorted(vehicles.items()):
        file = _rel(v.path, run.run_dir)
        tol = _tolerance(_times(v, "t_s"))
        out.append(LogEnd(file, "vehicle csv", ends[k], end, src, tol))
    return out


def log_ends(run: RunFolder, shared_clock: bool) -> list[LogEnd]:
    """Every log whose expected end is known, against it (module docstring).
    ``shared_clock``: the members and the SITL share one clock (:class:`Flight`)."""
    return _loop_ends(run, shared_clock) + _troop_ends(run) + _vehicle_ends(run, shared_clock)
