"""Reading a troop run folder (the launcher's output) into arrays.

Layout (``fleet run``; ``docs/report.md``)::

    RUN_DIR/
        mission.toml          the mission flown
        run.json              optional: vehicles, clock, wall/sim time, members, sitl_dir
        member<i>/            one companion run folder per member: loop.csv, troop.csv,
                              summary.json, events.log
        member<i>.toml        optional: the companion's config ([formation] slot)
        sitl/                 vehicle<i>.csv (ground truth, mission frame NED), events.jsonl
        sitl.out              optional: the SITL's output (its last "N s simulated")

Member ``i`` flies SITL vehicle ``i``. Every time here is **autopilot time** [s]
(``time_boot_ms`` / 1000 in the companion logs, simulated time in the SITL logs: the
bundled SITL stamps both with the same clock). A folder that is not a run folder raises
one :class:`ReportError` naming the file and what is missing. A CSV that ends in a
partial row (cut off mid-write) is read without that row (:attr:`Table.partial_last_row`,
a note in the report).
"""

from __future__ import annotations

import csv
import io
import json
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.formation.plan import TroopPlan, troop_plan
from companion.mission import MissionFile, load_mission
from uavcore.schema import ConfigError

LOOP_COLUMNS = (
    "time_boot_ms",
    "phase",
    "pos_n_m",
    "pos_e_m",
    "pos_d_m",
    "vel_n_m_s",
    "vel_e_m_s",
    "vel_d_m_s",
    "yaw_deg",
    "ref_n_m",
    "ref_e_m",
    "ref_d_m",
)
"""Columns of ``loop.csv`` the report needs."""
TROOP_COLUMNS = (
    "stamp_ms",
    "mode",
    "leader",
    "mission_t_s",
    "slot",
    "shape",
    "generation",
    "spacing_m",
)
"""Columns of ``troop.csv`` the report needs."""
SITL_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s")
"""Columns of ``sitl/vehicle<i>.csv`` the report needs."""

_MEMBER_DIR = re.compile(r"^member(\d+)$")


class ReportError(ValueError):
    """The folder is not a (readable) run folder; the message names the file and the gap."""


@dataclass
class Table:
    """A CSV file as columns of text; :meth:`num` converts one column to floats (cached).

    Attributes:
        path: the file read.
        header: column names in file order.
        rows: number of data rows used.
        partial_last_row: the file ended in a partial row (no line end, or fewer fields
            than the header: the writer was cut off); that row is not used.
        short_row: 1-based number of a data row before the last with fewer fields than
            the header, None if none; that row and every row after it are not used.
    """

    path: Path
    header: tuple[str, ...]
    rows: int
    _text: dict[str, tuple[str, ...]]
    _num: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    partial_last_row: bool = False
    short_row: int | None = None

    def has(self, name: str) -> bool:
        """Whether the file has column ``name``."""
        return name in self._text

    def text(self, name: str) -> NDArray[np.str_]:
        """Column ``name`` as strings."""
        return np.array(self._text[name], dtype=str)

    def num(self, name: str) -> NDArray[np.float64]:
        """Column ``name`` as floats; empty cells are NaN. ReportError on a bad number."""
        if name not in self._num:
            col = np.array(self._text[name], dtype=object)
            col[col == ""] = "nan"
            try:
                self._num[name] = col.astype(np.float64)
            except ValueError:
                bad = next(i for i, v in enumerate(col) if not _is_float(str(v)))
                raise ReportError(
                    f"{self.path}: column '{name}', data row {bad + 1}: "
                    f"{col[bad]!r} is not a number"
                ) from None
        return self._num[name]


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_table(path: Path, required: Sequence[str], what: str) -> Table:
    """Read the CSV ``path``; ReportError naming it when absent, empty or missing a column
    of ``required`` (``what`` says which file it should be, for the message)."""
    if not path.is_file():
        raise ReportError(f"{path}: missing ({what})")
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            raw = fh.read()
        data = list(csv.reader(io.StringIO(raw, newline="")))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise ReportError(f"{path}: cannot read ({what}): {exc}") from None
    if not data:
        raise ReportError(f"{path}: empty, no header row ({what})")
    header = tuple(h.strip() for h in data[0])
    missing = [c for c in required if c not in header]
    if missing:
        raise ReportError(f"{path}: missing column(s) {', '.join(missing)} ({what})")
    body = [r for r in data[1:] if r]
    # every writer ends each row with a line end: a last row without one was cut off
    # mid-write (full disk, killed process), even when its field count looks right
    partial = bool(body) and not raw.endswith(("\n", "\r"))
    if partial:
        body = body[:-1]
    short_row = None
    short = next((k for k, r in enumerate(body) if len(r) < len(header)), None)
    if short is not None:
        if short == len(body) - 1:
            partial = True
        else:
            short_row = short + 1
        body = body[:short]
    cols = list(zip(*body, strict=False)) if body else [() for _ in header]
    text = {h: tuple(c) for h, c in zip(header, cols, strict=False)}
    for h in header:
        text.setdefault(h, ())
    return Table(path, header, len(body), text, partial_last_row=partial, short_row=short_row)


def table_notes(t: Table, run_dir: Path) -> list[str]:
    """Notes for the report about rows of ``t`` that were not used (partial or short)."""
    name = rel_path(t.path, run_dir)
    out = []
    if t.partial_last_row:
        out.append(
            f"{name}: ends in a partial last row (cut off while being written); that row "
            "is not used"
        )
    if t.short_row is not None:
        out.append(
            f"{name}: data row {t.short_row} has fewer fields than the header; it and "
            "every row after it are not used"
        )
    return out


def rel_path(p: Path, base: Path) -> str:
    """``p`` relative to ``base`` when inside it (for messages), else ``p``."""
    try:
        return p.relative_to(base).as_posix()
    except ValueError:
        return str(p)


def read_json(path: Path, what: str) -> Any:
    """Parsed JSON of ``path``; ReportError naming it when unreadable."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path}: not valid JSON ({what}): {exc}") from None


@dataclass(frozen=True)
class MemberLog:
    """One member's companion logs.

    Attributes:
        member: member id (= its SITL vehicle index).
        dir: the member's run folder.
        loop: ``loop.csv`` (one row per control tick).
        troop: ``troop.csv`` (mission phase), None if the file is absent.
        summary: ``summary.json`` content, None if absent.
        exit_code: the companion's exit code (run.json, else summary.json), None if unknown.
        config_slot: ``[formation] slot`` of the member's companion config (run.json
            ``config``, else ``member<i>.toml`` in the run folder), None if not found.
    """

    member: int
    dir: Path
    loop: Table
    troop: Table | None
    summary: dict[str, Any] | None
    exit_code: int | None
    config_slot: int | None = None

    @property
    def t_s(self) -> NDArray[np.float64]:
        """Autopilot time of each loop tick [s]."""
        return self.loop.num("time_boot_ms") / 1000.0


@dataclass(frozen=True)
class SitlLog:
    """The SITL's logs: ground truth per vehicle index and events.

    Attributes:
        dir: the SITL log folder.
        vehicles: ``vehicle<i>.csv`` by vehicle index (absent files left out).
        events: ``events.jsonl`` records; None when the file is absent (contacts unknown).
        simulated_s: simulated time [s] the SITL reported when it stopped (the last
            ``N s simulated`` in ``sitl.out``), None if not found.
    """

    dir: Path
    vehicles: dict[int, Table]
    events: list[dict[str, Any]] | None
    simulated_s: float | None = None

    @property
    def collisions(self) -> list[dict[str, Any]] | None:
        """The ``"kind": "collision"`` events (contacts); None when events are unknown."""
        if self.events is None:
            return None
        return [e for e in self.events if e.get("kind") == "collision"]


@dataclass(frozen=True)
class RunFolder:
    """A troop run folder, read.

    Attributes:
        run_dir: the folder.
        mission_path: the mission file flown.
        mission: the mission, loaded.
        plan: the troop plan (None for a mission without ``[formation]``).
        run_info: ``run.json`` content, None if absent.
        members: member logs by member id order.
        sitl: SITL logs, None if the folder has none.
        notes: what was missing but could be worked round (shown in the report).
        missing: members listed (run.json) or found (``member<i>/``) without a loop.csv:
            member id -> exit code from run.json (None if unknown). Reported as failures.
    """

    run_dir: Path
    mission_path: Path
    mission: MissionFile
    plan: TroopPlan | None
    run_info: dict[str, Any] | None
    members: list[MemberLog]
    sitl: SitlLog | None
    notes: list[str]
    missing: dict[int, int | None] = field(default_factory=dict)


def load_run(run_dir: Path) -> RunFolder:
    """Read the run folder ``run_dir``; ReportError when it is not one."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir}: not a folder (expected a troop run folder)")
    notes: list[str] = []
    info = _run_info(run_dir)
    mission_path = run_dir / str(info.get("mission", "mission.toml") if info else "mission.toml")
    if not mission_path.is_file():
        raise ReportError(
            f"{mission_path}: missing; {run_dir} is not a run folder (a run folder holds "
            "mission.toml, member<i>/loop.csv and sitl/)"
        )
    try:
        mission = load_mission(mission_path)
        plan = troop_plan(mission, source=mission_path) if mission.formation else None
    except ConfigError as exc:
        raise ReportError(f"mission file: {exc}") from None
    members: list[MemberLog] = []
    missing: dict[int, int | None] = {}
    for k, d in _member_dirs(run_dir, info):
        if (d / "loop.csv").is_file():
            members.append(_member(run_dir, k, d, info, notes))
        else:
            missing[k] = _listed_exit_code(info, k)
            notes.append(f"member {k}: {d / 'loop.csv'} missing (the member left no log)")
    if not members:
        raise ReportError(
            f"{run_dir}: no member folder with a loop.csv (member0/loop.csv, ...); not a run folder"
        )
    if all(m.loop.rows == 0 for m in members):
        raise ReportError(
            f"{run_dir}: every member's loop.csv is empty (no control tick logged); "
            "nothing to report"
        )
    sitl = _sitl(run_dir, info, notes)
    if sitl is not None:
        for k in sorted(set(sitl.vehicles) - {m.member for m in members} - set(missing)):
            notes.append(
                f"{rel_path(sitl.vehicles[k].path, run_dir)}: vehicle {k} is no member of "
                "this run (left by an earlier run?); not used"
            )
    return RunFolder(run_dir, mission_path, mission, plan, info, members, sitl, notes, missing)


def _listed_exit_code(info: dict[str, Any] | None, member: int) -> int | None:
    """The member's exit code in run.json, None if not there."""
    for m in (info or {}).get("members", []) or []:
        if isinstance(m, dict) and int(m.get("member", -1)) == member:
            code = m.get("exit_code")
            return None if code is None else int(code)
    return None


def _run_info(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / "run.json"
    if not path.is_file():
        return None
    info = read_json(path, "the launcher's run description")
    if not isinstance(info, dict):
        raise ReportError(f"{path}: expected a JSON object")
    return info


def _member_dirs(run_dir: Path, info: dict[str, Any] | None) -> list[tuple[int, Path]]:
    if info and isinstance(info.get("members"), list) and info["members"]:
        out = []
        for k, m in enumerate(info["members"]):
            if not isinstance(m, dict):
                raise ReportError(f"{run_dir / 'run.json'}: members[{k}] is not an object")
            out.append((int(m.get("member", k)), run_dir / str(m.get("dir", f"member{k}"))))
        return sorted(out)
    found = []
    for p in run_dir.iterdir():
        match = _MEMBER_DIR.match(p.name)
        if match and p.is_dir():
            found.append((int(match[1]), p))
    return sorted(found)


def _member(
    run_dir: Path, member: int, d: Path, info: dict[str, Any] | None, notes: list[str]
) -> MemberLog:
    loop = read_table(d / "loop.csv", LOOP_COLUMNS, f"member {member}'s control loop log")
    notes.extend(table_notes(loop, run_dir))
    troop_path = d / "troop.csv"
    troop = None
    if troop_path.is_file():
        troop = read_table(troop_path, TROOP_COLUMNS, f"member {member}'s troop log")
        notes.extend(table_notes(troop, run_dir))
    else:
        notes.append(f"member {member}: no troop.csv; slot {member} of the initial shape assumed")
    summary_path = d / "summary.json"
    summary = None
    if summary_path.is_file():
        s = read_json(summary_path, f"member {member}'s summary")
        summary = s if isinstance(s, dict) else None
    code = _listed_exit_code(info, member)
    if code is None and summary is not None and summary.get("exit_code") is not None:
        code = int(summary["exit_code"])
    return MemberLog(member, d, loop, troop, summary, code, _config_slot(run_dir, member, info))


def _config_slot(run_dir: Path, member: int, info: dict[str, Any] | None) -> int | None:
    """``[formation] slot`` of the member's companion config, None if not readable."""
    name = f"member{member}.toml"
    for m in (info or {}).get("members", []) or []:
        if isinstance(m, dict) and m.get("member") == member and m.get("config"):
            name = str(m["config"])
    try:
        slot = tomllib.loads((run_dir / name).read_text(encoding="utf-8"))["formation"]["slot"]
        return int(slot)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, KeyError, TypeError,
            ValueError):  # fmt: skip
        return None


def _sitl(run_dir: Path, info: dict[str, Any] | None, notes: list[str]) -> SitlLog | None:
    d = run_dir / str((info or {}).get("sitl_dir") or "sitl")
    if not d.is_dir():
        notes.append(f"{d}: no SITL logs; positions from the companions' loop.csv, no contacts")
        return None
    vehicles: dict[int, Table] = {}
    for p in sorted(d.glob("vehicle*.csv")):
        match = re.fullmatch(r"vehicle(\d+)\.csv", p.name)
        if match:
            vehicles[int(match[1])] = read_table(p, SITL_COLUMNS, "SITL ground truth")
            notes.extend(table_notes(vehicles[int(match[1])], run_dir))
    events: list[dict[str, Any]] | None = None
    ev_path = d / "events.jsonl"
    if ev_path.is_file():
        events = []
        for k, line in enumerate(ev_path.read_text(encoding="utf-8").splitlines()):
            if not line.strip():
                continue
            try:
                e = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ReportError(f"{ev_path}: line {k + 1} is not JSON: {exc}") from None
            if isinstance(e, dict):
                events.append(e)
    else:
        notes.append(f"{ev_path}: missing; contacts not counted")
    return SitlLog(d, vehicles, events, _sitl_simulated_s(run_dir / "sitl.out"))


_SIMULATED = re.compile(r"([\d.]+) s simulated")


def _sitl_simulated_s(path: Path) -> float | None:
    """The simulated time [s] in the SITL's last summary line of ``sitl.out``, if any."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return None
    found = _SIMULATED.findall(text)
    try:
        return float(found[-1]) if found else None
    except ValueError:
        return None
