"""The report's trust in its inputs (fleet/report/integrity.py and friends): logs cut short,
partial last rows, how the run ended, the leader of a run stopped before the mission, the
troop path flown to its end, and the two figures fixed with them (obstacle labels in
fig05, the clearance series at landing).

Synthetic run folders from :func:`tests.fleet.test_report.write_run` (3 members on the
planned path, 0.1 s ticks, mission time 0 at autopilot time 5 s), made realistic where
it matters (summary.json phases, SITL lockstep events) and then damaged like a full disk
or a killed process would. One ``sitl`` test checks the same on real runs.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest

from companion.formation.detour import RectangleObstacle
from fleet.report import analyse_run, build_report
from fleet.report.logs import LOOP_COLUMNS, read_table
from fleet.report.metrics import clearance_series_m, rect_distance_m
from fleet.report.plots import _obstacles_2d
from tests.fleet.test_report import T0_S, write_run

LOOP_NOTE = "member control logs (loop.csv) reach the member's end: files cut short"
TROOP_NOTE = "troop logs (troop.csv) reach the end of the mission phase: files cut short"
SITL_NOTE = "SITL ground truth (sitl/vehicle<i>.csv) reaches the SITL's end: files cut short"


def add_phases(root: Path, members: tuple[int, ...] = (0, 1, 2)) -> None:
    """Give each member's summary.json its phases (from loop.csv, as the companion
    writes them: autopilot time), so the report knows when each member stopped."""
    for m in members:
        d = root / f"member{m}"
        with (d / "loop.csv").open(newline="") as fh:
            rows = [(float(r["time_boot_ms"]) / 1000.0, r["phase"]) for r in csv.DictReader(fh)]
        phases: list[dict[str, Any]] = []
        for t, name in rows:
            if phases and phases[-1]["name"] == name:
                phases[-1]["end_s"] = t
            else:
                if phases:
                    phases[-1]["end_s"] = t
                phases.append({"name": name, "start_s": t, "end_s": t})
        summary = json.loads((d / "summary.json").read_text())
        summary.update(phases=phases, clock="autopilot")
        (d / "summary.json").write_text(json.dumps(summary))


def cut_csv(path: Path, t_s: float, col: str, scale: float, partial: bool = True) -> int:
    """Keep the header and the rows at or before ``t_s`` [s] (column ``col`` x ``scale``);
    with ``partial`` also the first half of the next row, without a line end (a writer
    cut off). Returns the number of whole data rows kept."""
    lines = path.read_text().splitlines(keepends=True)
    k = lines[0].rstrip("\r\n").split(",").index(col)
    keep = [lines[0]]
    for ln in lines[1:]:
        if float(ln.split(",")[k]) * scale > t_s:
            if partial:
                keep.append(ln[: len(ln) // 2])
            break
        keep.append(ln)
    path.write_text("".join(keep))
    return len(keep) - 1 - int(partial)


def cut_member(root: Path, m: int, t_s: float, partial: bool = False) -> None:
    """Member ``m``'s loop.csv and troop.csv stop at autopilot time ``t_s``."""
    cut_csv(root / f"member{m}" / "loop.csv", t_s, "time_boot_ms", 1e-3, partial)
    cut_csv(root / f"member{m}" / "troop.csv", t_s, "stamp_ms", 1e-3, partial)


def last_row_s(path: Path, col: str, scale: float) -> float:
    """Time [s] of the last row of a CSV (column ``col`` x ``scale``)."""
    with path.open(newline="") as fh:
        return float(list(csv.DictReader(fh))[-1][col]) * scale


def edit_json(path: Path, **changes: Any) -> None:
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


def set_exit_codes(root: Path, codes: dict[int, int]) -> None:
    info = json.loads((root / "run.json").read_text())
    for m in info["members"]:
        m["exit_code"] = codes.get(m["member"], m["exit_code"])
    (root / "run.json").write_text(json.dumps(info))


def lockstep_events(root: Path, ends: dict[int, tuple[float, str]]) -> None:
    """Append the SITL's lockstep records: vehicle -> (t_s, "ended" | "silent")."""
    text = {"ended": "Lockstep: companion ended, no longer waited for",
            "silent": "Lockstep: companion silent, continuing without it"}  # fmt: skip
    with (root / "sitl" / "events.jsonl").open("a") as fh:
        for v, (t, kind) in sorted(ends.items()):
            rec = {"kind": "lockstep", "t_s": t, "text": text[kind], "vehicle": v}
            fh.write(json.dumps(rec) + "\n")


@pytest.fixture
def run(tmp_path: Path) -> Path:
    """A nominal synthetic run with summary phases (passes every criterion)."""
    root = tmp_path / "run"
    write_run(root)
    add_phases(root)
    return root


def _fails(root: Path) -> list[str]:
    m = analyse_run(root).metrics
    assert m["passed"] is False
    return list(m["failures"])


# --- logs cut short --------------------------------------------------------------------


def test_the_nominal_run_has_every_log_checked_and_passes(run: Path) -> None:
    m = analyse_run(run).metrics
    assert m["passed"], m["failures"]
    assert m["logs_checked"] == {"loop.csv": 3, "troop.csv": 3, "vehicle csv": 3}
    assert m["logs_cut_short"] == [] and m["notes"] == []
    assert m["run_end"]["normal"] is True and m["run_end"]["headline"] is None
    md = (build_report(run).files[0].parent / "report.md").read_text()
    assert "Warning" not in md and "| **run ended** | all companions exited |" in md


@pytest.mark.parametrize("record", ["summary", "lockstep", "peers"])
def test_loop_csv_cut_short_fails(run: Path, record: str) -> None:
    """(a) of the audit: member 1's loop.csv stops half way, on a partial line. Known from
    its summary.json, else the SITL's lockstep record, else the other members' ends."""
    if record != "summary":
        edit_json(run / "member1" / "summary.json", phases=[])
    if record == "lockstep":
        ends = {v: last_row_s(run / f"member{v}" / "loop.csv", "time_boot_ms", 1e-3) + 0.02
                for v in range(3)}  # fmt: skip
        lockstep_events(run, {v: (t, "ended") for v, t in ends.items()})
    cut_csv(run / "member1" / "loop.csv", 20.0, "time_boot_ms", 1e-3)
    fails = _fails(run)
    assert len(fails) == 1, fails
    assert fails[0].startswith(f"{LOOP_NOTE}: 1 (member1/loop.csv: last row at 20.00 s"), fails
    source = {"summary": "member1/summary.json", "lockstep": "sitl/events.jsonl (lockstep)",
              "peers": "member 0, which also exited with 0"}[record]  # fmt: skip
    assert f"({source})" in fails[0], fails
    notes = analyse_run(run).metrics["notes"]
    assert any(n.startswith("member1/loop.csv: ends in a partial last row") for n in notes)


def test_troop_csv_cut_short_fails_and_the_path_is_not_flown(run: Path) -> None:
    """(b) of the audit: the leader's troop.csv cut to a third; the report used to show
    'mission flown 15 s of a 44 s path' and pass."""
    cut_csv(run / "member0" / "troop.csv", T0_S + 15.0, "stamp_ms", 1e-3)
    fails = _fails(run)
    assert any(f.startswith(f"{TROOP_NOTE}: 1 (member0/troop.csv: last row at 20.00 s")
               and "(member0/summary.json, phase mission)" in f for f in fails), fails  # fmt: skip
    flown = analyse_run(run).metrics["mission_flown_s"]
    assert flown == pytest.approx(15.0, abs=0.31)  # its last mode held for 3 ticks at most
    assert any(f.startswith("troop path not flown (path duration - mission flown)")
               and f"{flown:.2f} s flown of a" in f for f in fails), fails  # fmt: skip


def test_vehicle_csv_cut_short_fails(run: Path) -> None:
    """(c) of the audit: sitl/vehicle2.csv cut in half."""
    cut_csv(run / "sitl" / "vehicle2.csv", 25.0, "t_s", 1.0)
    fails = _fails(run)
    assert len(fails) == 1, fails
    assert fails[0].startswith(f"{SITL_NOTE}: 1 (sitl/vehicle2.csv: last row at 25.00 s")
    assert "(run.json sim_time_s)" in fails[0]


def test_the_sitl_end_is_known_without_run_json(tmp_path: Path) -> None:
    root = tmp_path / "run"
    write_run(root, run_json=False)
    end = last_row_s(root / "sitl" / "vehicle0.csv", "t_s", 1.0)
    (root / "sitl.out").write_text(f"sitl-sim: stopped (interrupted): {end:.2f} s simulated "
                                   "in 4.1 s wall (x12.8), 0 collisions\n")  # fmt: skip
    cut_csv(root / "sitl" / "vehicle0.csv", 25.0, "t_s", 1.0, partial=False)
    fails = _fails(root)
    assert any(f.startswith(SITL_NOTE) and "(sitl.out, the SITL's summary)" in f
               for f in fails), fails  # fmt: skip


def test_crashed_follower_fails_on_its_exit_code_only(run: Path) -> None:
    """A companion crashed on purpose (fleet run --crash 2@T): no summary.json, exit code
    9, the SITL records it went silent; its vehicle is simulated to the end. Its short
    logs are expected: only the exit code fails."""
    cut_member(run, 2, T0_S + 20.0)
    (run / "member2" / "summary.json").unlink()
    set_exit_codes(run, {2: 9})
    lockstep_events(run, {2: (T0_S + 20.02, "silent")})
    fails = _fails(run)
    assert fails == ["exit code, member2: 9; must be == 0 (every member exits with 0)"], fails
    m = analyse_run(run).metrics
    assert m["logs_checked"] == {"loop.csv": 3, "troop.csv": 3, "vehicle csv": 3}


def test_a_crashed_member_without_any_record_is_not_checked(run: Path) -> None:
    cut_member(run, 2, T0_S + 20.0)
    (run / "member2" / "summary.json").unlink()
    set_exit_codes(run, {2: -9})
    m = analyse_run(run).metrics
    assert m["logs_checked"]["loop.csv"] == 2  # nothing expected of member 2's loop.csv
    assert not any("cut short" in f for f in m["failures"]), m["failures"]


def test_a_stale_vehicle_file_of_an_earlier_run_is_not_used(run: Path) -> None:
    """A reused run folder: an earlier, longer run left sitl/vehicle3.csv behind. It is no
    vehicle of this run: it neither makes the others look cut short nor is checked."""
    text = (run / "sitl" / "vehicle2.csv").read_text().splitlines(keepends=True)
    longer = [f"{float(ln.split(',')[0]) + 100.0:.4f},{ln.split(',', 1)[1]}" for ln in text[1:]]
    (run / "sitl" / "vehicle3.csv").write_text(text[0] + "".join(longer))
    m = analyse_run(run).metrics
    assert m["passed"], m["failures"]
    assert m["logs_checked"]["vehicle csv"] == 3
    assert m["notes"] == ["sitl/vehicle3.csv: vehicle 3 is no member of this run (left by an "
                          "earlier run?); not used"]  # fmt: skip


# --- partial and short rows ------------------------------------------------------------


def test_partial_last_row_is_not_used_even_with_every_field(tmp_path: Path) -> None:
    """A row cut inside its last field has the header's field count: only the missing line
    end tells. The number it holds is not used, and it is noted."""
    p = tmp_path / "loop.csv"
    head = ",".join(LOOP_COLUMNS)
    row = "1000,mission,1,2,3,0,0,0,0,0,0,0"
    p.write_text(f"{head}\r\n{row}\r\n2000,mission,1,2,3,0,0,0,0,0,0,-1")  # "-1" of "-10.5"
    t = read_table(p, LOOP_COLUMNS, "test")
    assert t.rows == 1 and t.partial_last_row and t.short_row is None
    assert list(t.num("time_boot_ms")) == [1000.0]
    p.write_text(f"{head}\r\n{row}\r\n2000,missi")
    t = read_table(p, LOOP_COLUMNS, "test")
    assert t.rows == 1 and t.partial_last_row
    p.write_text(f"{head}\r\n{row}\r\n2000,mission\r\n{row}\r\n")  # a short row mid-file
    t = read_table(p, LOOP_COLUMNS, "test")
    assert t.rows == 1 and not t.partial_last_row and t.short_row == 2


def test_partial_last_row_alone_is_a_note_not_a_failure(run: Path) -> None:
    path = run / "member2" / "loop.csv"
    text = path.read_text()
    path.write_text(text[: len(text) - 5])  # the last row loses its end
    m = analyse_run(run).metrics
    assert m["passed"], m["failures"]
    assert m["notes"] == ["member2/loop.csv: ends in a partial last row (cut off while being "
                          "written); that row is not used"]  # fmt: skip


# --- how the run ended -----------------------------------------------------------------


def _interrupt(root: Path, reason: str, interrupted: bool, stop_s: float, code: int) -> None:
    """Every log stops at autopilot time ``stop_s``; run.json says how the run ended."""
    for m in range(3):
        cut_member(root, m, stop_s)
        edit_json(root / f"member{m}" / "summary.json", exit_code=code)
        cut_csv(root / "sitl" / f"vehicle{m}.csv", stop_s + 0.2, "t_s", 1.0, partial=False)
    add_phases(root)
    edit_json(root / "run.json", reason=reason, interrupted=interrupted, sim_time_s=stop_s + 0.2,
              sitl_exit_code=0)  # fmt: skip
    set_exit_codes(root, dict.fromkeys(range(3), code))


def test_ctrl_c_during_take_off_is_said_first_and_the_leader_is_no_follower(run: Path) -> None:
    """The audit's early Ctrl-C: 13 failures, three for member 0 (the leader) as a
    follower, nothing saying the run was interrupted."""
    _interrupt(run, "interrupted (Ctrl-C): companions asked to land", True, 3.0, 130)
    r = build_report(run)
    m = r.metrics
    assert m["run_end"] == {"reason": "interrupted (Ctrl-C): companions asked to land",
                            "interrupted": True, "normal": False, "sitl_exit_code": 0,
                            "headline": m["run_end"]["headline"]}  # fmt: skip
    assert m["notes"][0].startswith("The run did not end normally: interrupted (Ctrl-C)")
    assert "member0" not in m["followers"] and set(m["followers"]) == {"member1", "member2"}
    assert not any("member0" in f and "exit code" not in f for f in r.failures), r.failures
    assert r.failures[0].startswith("how the run ended: interrupted (Ctrl-C): companions "
                                    "asked to land; expected 'all companions exited'")  # fmt: skip
    assert [f.split(":")[0] for f in r.failures[1:]] == [
        "exit code, member0", "exit code, member1", "exit code, member2"]  # fmt: skip
    md = (run / "report" / "report.md").read_text().splitlines()
    assert md[2].startswith("> **Warning: The run did not end normally: interrupted (Ctrl-C)")
    assert ("| how the run ended | interrupted (Ctrl-C): companions asked to land | expected "
            "'all companions exited' | run.json reason | FAIL |") in md  # fmt: skip
    page = (run / "report" / "report.html").read_text()
    assert '<p class="banner">Warning: The run did not end normally' in page


@pytest.mark.parametrize(
    "reason", ["timeout: still running after 600 s of wall time", "sitl-sim exited (-9)"]
)
def test_a_run_that_broke_mid_mission_says_how(run: Path, reason: str) -> None:
    _interrupt(run, reason, False, T0_S + 20.0, 130)
    m = analyse_run(run).metrics
    assert m["notes"][0].startswith(f"The run did not end normally: {reason}")
    assert m["failures"][0].startswith(f"how the run ended: {reason};")
    # the path not flown is a note then (the run's end already fails), no log is cut short
    assert any(n.startswith("mission flown 20.0 s of a") for n in m["notes"]), m["notes"]
    assert not any("not flown" in f or "cut short" in f for f in m["failures"]), m["failures"]
    # what was measured is still checked: the followers flew 20 s in formation
    assert m["followers"]["member2"]["steady_state_error_y_m"] == pytest.approx(0.2, abs=1e-4)


def test_the_leader_of_a_run_stopped_early_is_found_from_the_configs(run: Path) -> None:
    """No troop.csv row yet: the initial slots come from member<i>.toml (here member 1
    holds slot 0), else the member ids."""
    _interrupt(run, "interrupted (Ctrl-C): stopped", True, 3.0, 130)
    for m, slot in ((0, 1), (1, 0), (2, 2)):
        (run / f"member{m}.toml").write_text(f'[formation]\nrole = "x"\nslot = {slot}\n')
    assert set(analyse_run(run).metrics["followers"]) == {"member0", "member2"}


def test_without_run_json_the_end_is_a_note(tmp_path: Path) -> None:
    root = tmp_path / "run"
    write_run(root, run_json=False)
    m = analyse_run(root).metrics
    assert m["passed"], m["failures"]
    assert m["run_end"]["normal"] is None
    assert m["notes"][0].startswith("how the run ended is not recorded")


def test_a_normal_end_short_of_the_path_fails(run: Path) -> None:
    """Every log complete and consistent, but the troop stopped leading at mission time
    25 s (e.g. commanded to land): the metrics cover 25 s of the path, a failure."""
    for m in range(3):
        path = run / f"member{m}" / "troop.csv"
        rows = list(csv.reader(path.open(newline="")))
        k = rows[0].index("mode")
        for r in rows[1:]:
            if float(r[rows[0].index("mission_t_s")]) > 25.0:
                r[k] = "done"
        with path.open("w", newline="") as fh:
            csv.writer(fh).writerows(rows)
    fails = _fails(run)
    assert len(fails) == 1 and fails[0].startswith(
        "troop path not flown (path duration - mission flown): "
    ), fails
    assert "(25.00 s flown of a" in fails[0] and "must be <= 1 s" in fails[0]


# --- figures ---------------------------------------------------------------------------


def test_obstacle_labels_sit_outside_their_box(run: Path) -> None:
    a = analyse_run(run)
    fig, ax = plt.subplots(figsize=(10, 6))
    _obstacles_2d(ax, a.run)
    ax.set_xlim(-20.0, 170.0)
    ax.set_ylim(-40.0, 60.0)
    ax.set_aspect("equal", adjustable="datalim")
    fig.canvas.draw()
    box = next(p for p in ax.patches if p.get_label() == "obstacle").get_window_extent()
    (label,) = ax.texts
    ext = label.get_window_extent()
    plt.close(fig)
    assert label.get_text() == "box"
    assert ext.y0 >= box.y1 - 0.5  # above the box (east is up), not over it
    assert abs(0.5 * (ext.x0 + ext.x1) - 0.5 * (box.x0 + box.x1)) < 1.0  # centred on it


def test_clearance_closest_member_series_has_no_landing_step() -> None:
    """Two vehicles 10 m and 30 m from a box; the closer one lands first. The closest
    airborne vehicle then jumps from 10 m to 30 m (what clearance.png drew); the closest
    series stops at the first landing, the per-vehicle series keep every sample the
    minimum clearance is computed over."""
    box = RectangleObstacle(0.0, 10.0, 0.0, 10.0)
    m = 50
    pos = np.zeros((2, m, 3))
    pos[0, :, 0], pos[1, :, 0] = 20.0, 40.0  # 10 m and 30 m north of the box
    air = np.ones((2, m), dtype=bool)
    air[0, 40:] = False  # vehicle 0 lands at sample 40, vehicle 1 at 45
    air[1, 45:] = False
    per, closest = clearance_series_m(pos, air, box)
    old = np.min(np.where(air, [rect_distance_m(p, box) for p in pos], np.inf), axis=0)
    assert old[39] == pytest.approx(10.0) and old[40] == pytest.approx(30.0)  # the step
    assert np.allclose(closest[:40], 10.0) and np.all(np.isnan(closest[40:]))
    assert np.allclose(per[1, :45], 30.0) and np.all(np.isnan(per[1, 45:]))
    assert np.nanmin(per) == pytest.approx(10.0)  # the metric's samples are all there


# --- real runs -------------------------------------------------------------------------


@pytest.mark.sitl
def test_real_runs_cut_short_fail_and_a_crash_does_not_look_cut(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    """A real 3-vehicle troop run (about 7 s in lockstep) damaged like the audit's copies;
    and a real leader crash (promotion): no truncation or path failure added."""
    from tests.fleet.test_regression import fleet_run, short_troop

    tmp = tmp_path_factory.mktemp("real")
    good = tmp / "good"
    assert fleet_run(good, short_troop(tmp), "--no-report", timeout_s=180.0) == 0
    assert analyse_run(good).metrics["passed"]
    cases = {"loop": ("member1/loop.csv", "time_boot_ms", 1e-3, LOOP_NOTE),
             "troop": ("member0/troop.csv", "stamp_ms", 1e-3, TROOP_NOTE),
             "vehicle": ("sitl/vehicle2.csv", "t_s", 1.0, SITL_NOTE)}  # fmt: skip
    for name, (file, col, scale, label) in cases.items():
        copy = tmp / name
        shutil.copytree(good, copy)
        cut_csv(copy / file, 30.0, col, scale)
        m = analyse_run(copy).metrics
        assert not m["passed"] and any(f.startswith(label) for f in m["failures"]), m
        assert any(n.startswith(f"{file}: ends in a partial last row") for n in m["notes"])
    crash = tmp / "crash0"
    assert fleet_run(crash, short_troop(tmp), "--crash", "0@25", "--no-report",
                     timeout_s=180.0) == 1  # fmt: skip
    m = analyse_run(crash).metrics
    assert m["failures"] == ["exit code, member0: 9; must be == 0 (every member exits with 0)"]
    assert m["mission_not_flown_s"] <= m["mission_not_flown_tolerance_s"]


def _compress_autopilot_time(root: Path, start_s: float, factor: float) -> None:
    """Rewrite the run's autopilot stamps after ``start_s`` [s] to advance ``factor`` as
    fast (a real-time SITL that fell behind and gave up time), keeping the companions'
    own loop and mission times (their wall clock)."""

    def squeeze(t: float) -> float:
        return t if t <= start_s else start_s + (t - start_s) * factor

    def rewrite(path: Path, column: str, scale: float) -> None:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
        k = rows[0].index(column)
        for r in rows[1:]:
            r[k] = f"{squeeze(float(r[k]) / scale) * scale:.6f}"
        with path.open("w", newline="") as fh:
            csv.writer(fh).writerows(rows)

    for d in sorted(root.glob("member*")):
        rewrite(d / "loop.csv", "time_boot_ms", 1000.0)
        rewrite(d / "troop.csv", "stamp_ms", 1000.0)
    for f in sorted((root / "sitl").glob("vehicle*.csv")):
        rewrite(f, "t_s", 1.0)


def test_real_time_sitl_that_gave_up_time_is_no_path_not_flown(tmp_path: Path) -> None:
    """With the real-time clock a SITL that fell more than 1 s behind gives the lag up:
    the autopilot time of the run is shorter than the leader's own mission time, which
    runs on the wall. The path flown is the leader's troop.csv mission time (36 vehicles:
    "troop path not flown ... 42.32 s flown of a 45.00 s path" for a complete flight)."""
    root = tmp_path / "run"
    write_run(root)
    _compress_autopilot_time(root, start_s=10.0, factor=0.93)
    a = analyse_run(root)
    m = a.metrics
    assert m["mission_not_flown_s"] <= m["mission_not_flown_tolerance_s"], m["mission_flown_s"]
    assert not any("troop path not flown" in f for f in m["failures"]), m["failures"]
