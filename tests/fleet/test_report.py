"""The mission report (fleet/report): metrics against a synthetic run of known construction,
pass/fail from [criteria], the files written, and one clear error for a non-run folder.

The synthetic run: three members fly the planned troop path P(t) (a straight leg past one
obstacle, detoured) at their slot offsets plus a known error, sampled every 0.1 s:

- leader: position = P(t) + (0.1, 0, 0) m, reference = P(t): tracking RMSE 0.1 m;
- member 1: X error 3 exp(-t / 2 s) m, so its separation error from the (0.1 m ahead)
  leader is 3 exp(-t / 2) - 0.1 m: within 0.5 m from t = 2 ln 5 = 3.22 s, i.e. from the
  sample at 3.3 s, where it is 3 exp(-1.65) - 0.1 = 0.476 m;
- member 2: constant Y error 0.2 m: converged from the start, steady-state errors
  0.1 m (X, the leader's) and 0.2 m (Y).

The SITL ground truth equals the companions' positions.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.formation.plan import troop_plan
from companion.mission import load_mission
from fleet.report import ReportError, ReportResult, analyse_run, build_report

DT_S = 0.1
T0_S = 5.0  # autopilot time of mission time 0
SAMPLE_RUN = Path("/tmp/sample_troop_run")

MISSION = """
[mission]
name = "synthetic"
description = "report test: straight leg past one obstacle"

[origin]
lat_deg = 47.0
lon_deg = 8.0
alt_amsl_m = 400.0

[takeoff]
altitude_m = 10.0

[reference]
kind = "waypoints"

[reference.waypoints]
points_m = [[0.0, 0.0, 0.0], [150.0, 0.0, 0.0]]
cruise_speed_m_s = 4.0
hold_after_s = 1.0

[formation]
vehicles = {vehicles}
shape = "{shape}"
spacing_m = {spacing}
min_separation_m = 10.0
transition_s = 8.0
{events}
{obstacles}
[criteria]
separation_error_max_m = 0.5
convergence_time_max_s = 30.0
"""
OBSTACLE = """
[[obstacle]]
name = "box"
north_min_m = 70.0
north_max_m = 80.0
east_min_m = 30.0
east_max_m = 40.0
height_m = 30.0
"""
SHAPE_EVENT = """
[[formation.events]]
t_s = 30.0
shape = "line"
spacing_m = 15.0
"""

LOOP_HEADER = [
    "t_s", "time_boot_ms", "phase", "pos_n_m", "pos_e_m", "pos_d_m", "vel_n_m_s", "vel_e_m_s",
    "vel_d_m_s", "roll_deg", "pitch_deg", "yaw_deg", "ref_n_m", "ref_e_m", "ref_d_m",
    "ref_vn_m_s", "ref_ve_m_s", "ref_vd_m_s",
]  # fmt: skip
TROOP_HEADER = [
    "t_s", "stamp_ms", "phase", "mode", "leader", "mission_t_s", "slot", "shape",
    "generation", "spacing_m", "peers_fresh", "separation_active", "approaching",
    "ref_n_m", "ref_e_m", "ref_d_m",
]  # fmt: skip
SITL_HEADER = ["t_s", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s", "armed", "mode"]

Built = tuple[Path, dict[str, Any]]
"""A synthetic run folder and what :func:`write_run` built into it."""
Error = Callable[[float], np.ndarray]
"""Known position error (3,) [m] of a member at mission time t [s]."""


def _leader_err(t: float) -> np.ndarray:
    return np.array([0.1, 0.0, 0.0])


def _f1_err(t: float) -> np.ndarray:
    return np.array([3.0 * math.exp(-t / 2.0), 0.0, 0.0])


def _f2_err(t: float) -> np.ndarray:
    return np.array([0.0, 0.2, 0.0])


def _zero(t: float) -> np.ndarray:
    return np.zeros(3)


def write_run(
    root: Path,
    obstacles: bool = True,
    shape_change: bool = False,
    errors: tuple[Error, ...] = (_zero, _f1_err, _f2_err),
    exit_codes: tuple[int, ...] | None = None,
    events: list[dict[str, object]] | None = None,
    run_json: bool = True,
    clock_offset_s: float = 0.0,
    crash_member2_s: float | None = None,
) -> dict[str, Any]:
    """Write a synthetic run folder into ``root``; returns what was built (positions...).

    Member k's loop ``pos`` is P(t) + slot offset + errors[k](t) (+0.1 m X for the leader,
    whose reference is P(t)); ``shape_change`` switches to line at 15 m at t = 30 s, with
    the offsets blended and a 3 m X error during the 8 s transition. ``clock_offset_s``
    puts member 2 on its own autopilot clock; ``crash_member2_s`` cuts member 2's logs
    at that autopilot time. One member per entry of ``errors``: three fly the paper's
    triangle, more a line at 10 m (no ``obstacles`` then: the detour is planned for the
    paper's troop).
    """
    n = len(errors)
    exit_codes = exit_codes or (0,) * n
    shape, spacing = ("paper", 10.0) if n == 3 else ("line", 15.0)
    text = MISSION.format(events=SHAPE_EVENT if shape_change else "", vehicles=n, shape=shape,
                          spacing=spacing, obstacles=OBSTACLE if obstacles else "")  # fmt: skip
    root.mkdir(parents=True, exist_ok=True)
    (root / "mission.toml").write_text(text)
    mission = load_mission(root / "mission.toml")
    plan = troop_plan(mission)
    ref = plan.path.reference
    dur = plan.path.duration_s
    paper, line = plan.offsets(shape, spacing), plan.offsets("line", 15.0)
    t_ap = np.round(np.arange(0.5, T0_S + dur + 4.0, DT_S), 6)
    k = len(t_ap)
    pos = np.zeros((n, k, 3))
    vel = np.zeros((n, k, 3))
    refs = np.full((n, k, 3), np.nan)
    phase = np.empty(k, dtype=object)
    start = [
        ref.sample(0.0).pos_ned_m + paper[m] + errors[m](0.0) + (m == 0) * _leader_err(0.0)
        for m in range(n)
    ]

    def offset(m: int, tm: float) -> np.ndarray:
        if not shape_change or tm < 30.0:
            return paper[m]
        if tm < 38.0:  # linear blend plus a transition error the report must skip
            w = (tm - 30.0) / 8.0
            return (1 - w) * paper[m] + w * line[m] + (m > 0) * np.array([3.0, 0.0, 0.0])
        return line[m]

    for j, t in enumerate(t_ap):
        tm = t - T0_S
        if tm < 0.0:
            h = min(max((t - 1.0) / 3.0, 0.0), 1.0) * 10.0
            phase[j] = "arm" if t < 1.0 else "takeoff"
            for m in range(n):
                pos[m, j] = [start[m][0], start[m][1], -h]
        elif tm <= dur:
            phase[j] = "mission"
            s = ref.sample(tm)
            for m in range(n):
                e = errors[m](tm) + (m == 0) * _leader_err(tm)
                de = (errors[m](tm + 1e-4) - errors[m](tm - 1e-4)) / 2e-4
                pos[m, j] = s.pos_ned_m + offset(m, tm) + e
                vel[m, j] = s.vel_ned_m_s + de
                refs[m, j] = s.pos_ned_m + offset(m, tm) + (m > 0) * e
        else:
            phase[j] = "land"
            h = max(0.0, 10.0 - (tm - dur) * 4.0)
            for m in range(n):
                last = pos[m, j - 1]
                pos[m, j] = [last[0], last[1], -h]
    for m in range(n):
        d = root / f"member{m}"
        d.mkdir(exist_ok=True)
        shift = clock_offset_s if m == 2 else 0.0
        cut = crash_member2_s if m == 2 and crash_member2_s is not None else math.inf
        with (d / "loop.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(LOOP_HEADER)
            for j, t0 in enumerate(t_ap):
                if t0 > cut:
                    break
                t = t0 + shift
                r = ["" if math.isnan(x) else f"{x:.6f}" for x in refs[m, j]]
                w.writerow([f"{t:.3f}", round(t * 1000), phase[j], *(f"{x:.6f}" for x in pos[m, j]),
                            *(f"{x:.6f}" for x in vel[m, j]), 0, 0, 0, *r, "", "", ""])  # fmt: skip
        with (d / "troop.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(TROOP_HEADER)
            for j, t0 in enumerate(t_ap):
                if phase[j] != "mission" or t0 > cut:
                    continue
                t, tm = t0 + shift, t0 - T0_S
                late = shape_change and tm >= 30.0
                w.writerow([f"{t:.3f}", round(t * 1000), 6, "lead" if m == 0 else "follow", 0,
                            f"{tm:.3f}", m, "line" if late else shape, int(late),
                            15 if late else spacing, 2, 0, 0, 0, 0, -10])  # fmt: skip
        summary = {"exit_code": exit_codes[m], "exit_reason": "mission complete"}
        (d / "summary.json").write_text(json.dumps(summary))
    sitl = root / "sitl"
    sitl.mkdir(exist_ok=True)
    for m in range(n):
        with (sitl / f"vehicle{m}.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(SITL_HEADER)
            for j, t in enumerate(t_ap):
                w.writerow([f"{t:.4f}", *(f"{x:.6f}" for x in pos[m, j]),
                            *(f"{x:.6f}" for x in vel[m, j]), 1, "OFFBOARD"])  # fmt: skip
    lines = [json.dumps(e) for e in (events or [])]
    (sitl / "events.jsonl").write_text("".join(line + "\n" for line in lines))
    if run_json:
        info = {"mission": "mission.toml", "vehicles": n, "clock": "lockstep",
                "wall_time_s": 20.0, "sim_time_s": float(t_ap[-1]), "sitl_dir": "sitl",
                "reason": "all companions exited", "interrupted": False, "sitl_exit_code": 0,
                "members": [{"member": m, "dir": f"member{m}", "exit_code": exit_codes[m]}
                            for m in range(n)]}  # fmt: skip
        (root / "run.json").write_text(json.dumps(info))
    return {"t_s": t_ap, "pos": pos, "plan": plan, "duration_s": dur}


def _airborne(pos: np.ndarray) -> np.ndarray:
    return -pos[:, :, 2] > 0.5


def _rect_clearance(p: np.ndarray, n0: float, n1: float, e0: float, e1: float) -> np.ndarray:
    dn = np.maximum(np.maximum(n0 - p[:, 0], 0.0), p[:, 0] - n1)
    de = np.maximum(np.maximum(e0 - p[:, 1], 0.0), p[:, 1] - e1)
    return np.hypot(dn, de)


@pytest.fixture(scope="module")
def nominal(tmp_path_factory: pytest.TempPathFactory) -> Built:
    root = tmp_path_factory.mktemp("nominal") / "run"
    return root, write_run(root)


@pytest.fixture(scope="module")
def nominal_report(nominal: Built) -> ReportResult:
    root, _ = nominal
    return build_report(root)


def test_separation_metrics_match_the_construction(nominal: Built) -> None:
    root, _ = nominal
    m = analyse_run(root).metrics
    f1, f2 = m["followers"]["member1"], m["followers"]["member2"]
    t_conv = 2.0 * math.log(5.0)
    first = math.ceil(t_conv / DT_S - 1e-9) * DT_S
    assert f1["convergence_time_s"] == pytest.approx(first, abs=1e-6)
    assert f1["steady_state_error_x_m"] == pytest.approx(3.0 * math.exp(-first / 2.0) - 0.1,
                                                         abs=1e-3)  # fmt: skip
    assert f1["steady_state_error_y_m"] == pytest.approx(0.0, abs=1e-4)
    assert f2["convergence_time_s"] == pytest.approx(0.0, abs=1e-6)
    assert f2["steady_state_error_x_m"] == pytest.approx(0.1, abs=1e-4)
    assert f2["steady_state_error_y_m"] == pytest.approx(0.2, abs=1e-4)
    # velocity error of member 1: d/dt of its error, RMS from convergence on
    tm = np.arange(first, 200.0, DT_S)
    tm = tm[tm <= m["mission_path_duration_s"] + 1e-9]
    expect = math.sqrt(np.mean((1.5 * np.exp(-tm / 2.0)) ** 2))
    assert f1["velocity_error_rms_m_s"] == pytest.approx(expect, rel=0.05, abs=1e-3)
    assert f2["velocity_error_rms_m_s"] == pytest.approx(0.0, abs=1e-3)
    assert m["leader_tracking_rmse_m"] == pytest.approx(0.1, abs=1e-4)
    assert m["convergence_time_worst_s"] == pytest.approx(first, abs=1e-6)


def test_safety_metrics_match_the_construction(nominal: Built) -> None:
    root, built = nominal
    m = analyse_run(root).metrics
    pos, air = built["pos"], _airborne(built["pos"])
    # min distance: leader (+0.1 m X) - member 1 at the start, (-10 + 3 - 0.1, 10) m apart
    assert m["min_distance_m"] == pytest.approx(math.hypot(7.1, 10.0), abs=1e-3)
    assert m["min_distance_members"] == [0, 1]
    expect = min(float(_rect_clearance(pos[k][air[k]], 70, 80, 30, 40).min()) for k in range(3))
    assert m["min_clearance_m"]["box"] == pytest.approx(expect, abs=1e-3)
    assert m["min_clearance_m"]["box"] >= 20.0  # the plan's detour keeps the safety distance
    assert m["collisions"] == 0
    assert m["real_time_factor"] == pytest.approx(built["t_s"][-1] / 20.0, rel=1e-3)
    assert m["exit_codes"] == {"member0": 0, "member1": 0, "member2": 0}
    assert m["position_source"] == "SITL ground truth"


def test_nominal_run_passes_and_writes_every_file(
    nominal: Built, nominal_report: ReportResult
) -> None:
    root, _ = nominal
    r = nominal_report
    assert r.passed, r.failures
    assert r.failures == []
    out = root / "report"
    names = {p.name for p in r.files}
    for name in ("metrics.json", "report.md", "report.html", "fig02_leader_x.png",
                 "fig03_leader_y.png", "fig04_leader_z.png", "fig05_paths_2d.png",
                 "fig06_paths_3d.png", "fig07_separation_x.png", "fig08_separation_y.png",
                 "fig09_velocity_x.png", "fig10_velocity_y.png", "min_distance.png",
                 "clearance.png"):  # fmt: skip
        assert name in names
    for p in r.files:
        assert p.parent == out and p.stat().st_size > 0
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((out / "metrics.json").read_text())
    assert saved == r.metrics
    assert saved["passed"] is True and saved["failures"] == []
    md = (out / "report.md").read_text()
    page = (out / "report.html").read_text()
    assert "synthetic" in md and "lockstep" in md and "PASSED" in md
    for p in r.files:
        if p.suffix == ".png":
            assert f"]({p.name})" in md
            assert f'src="{p.name}"' in page
    assert "<table>" in page and "convergence time, member1" in page


def test_out_dir_is_used(nominal: Built, tmp_path: Path) -> None:
    root, _ = nominal
    # Analysis only would not write; build_report writes where it is told.
    from fleet.report.document import write_documents

    a = analyse_run(root)
    files = write_documents(a.metrics, a.checks, [], tmp_path)
    assert {p.name for p in files} == {"report.md", "report.html"}
    assert all(p.parent == tmp_path for p in files)


def _failures(root: Path) -> list[str]:
    a = analyse_run(root)
    assert a.metrics["passed"] is False
    return list(a.metrics["failures"])


def test_member_too_close_fails(tmp_path: Path) -> None:
    def close(t: float) -> np.ndarray:  # member 2 cuts towards the leader at 20-24 s
        bump = math.sin(math.pi * (t - 20.0) / 4.0) ** 2 if 20.0 <= t <= 24.0 else 0.0
        return _f2_err(t) + bump * np.array([6.0, 6.0, 0.0])

    write_run(tmp_path / "run", errors=(_zero, _f1_err, close))
    fails = _failures(tmp_path / "run")
    assert any(f.startswith("minimum inter-vehicle distance") and "members 0 and 2" in f
               and ">= 10 m" in f for f in fails), fails  # fmt: skip


def test_collision_event_fails(tmp_path: Path) -> None:
    contact = {"kind": "collision", "t_s": 30.0, "vehicle": 1, "text": "Collision with vehicle 3",
               "other": 2, "with_": "vehicle", "distance_m": 0.4}  # fmt: skip
    write_run(tmp_path / "run", events=[contact])
    fails = _failures(tmp_path / "run")
    assert len(fails) == 1 and fails[0].startswith("contacts reported by the SITL: 1"), fails
    assert "Collision with vehicle 3" in fails[0]


def test_nonzero_exit_code_fails(tmp_path: Path) -> None:
    write_run(tmp_path / "run", exit_codes=(0, 0, 3))
    fails = _failures(tmp_path / "run")
    assert len(fails) == 1 and fails[0].startswith("exit code, member2: 3"), fails


def test_exit_code_from_summary_without_run_json(tmp_path: Path) -> None:
    write_run(tmp_path / "run", exit_codes=(0, 2, 0), run_json=False)
    a = analyse_run(tmp_path / "run")
    assert a.metrics["exit_codes"] == {"member0": 0, "member1": 2, "member2": 0}
    assert a.metrics["real_time_factor"] is None
    assert any(f.startswith("exit code, member1: 2") for f in a.metrics["failures"])


def test_slow_convergence_fails(tmp_path: Path) -> None:
    def slow(t: float) -> np.ndarray:
        return np.array([3.0 * math.exp(-t / 20.0), 0.0, 0.0])  # in the band after 35.8 s

    write_run(tmp_path / "run", errors=(_zero, slow, _f2_err))
    fails = _failures(tmp_path / "run")
    assert any(f.startswith("convergence time, member1") and "<= 30 s" in f for f in fails)
    assert any(f.startswith("steady-state separation error, member1") for f in fails)


def test_never_converged_follower_is_said_so_not_sampleless(tmp_path: Path) -> None:
    """A follower that never stays in the band is judged from the convergence deadline
    on; a run that ends before it has no steady-state sample, and the failure says why
    (it used to say "no sample while following", for a member that had followed)."""
    write_run(tmp_path / "run", errors=(_zero, lambda t: np.array([3.0, 0.0, 0.0]), _f2_err))
    mission = tmp_path / "run" / "mission.toml"
    text = mission.read_text()
    assert "convergence_time_max_s = 30.0" in text
    mission.write_text(
        text.replace("convergence_time_max_s = 30.0", "convergence_time_max_s = 900.0")
    )
    fails = _failures(tmp_path / "run")
    (ss,) = [f for f in fails if f.startswith("steady-state separation error, member1")]
    assert "from mission time 900.00 s on (it never stayed in the band" in ss, ss
    assert any(f.startswith("convergence time, member1") and "never stayed" in f for f in fails)


def test_shape_change_uses_the_held_slot_and_skips_the_transition(tmp_path: Path) -> None:
    write_run(tmp_path / "run", obstacles=False, shape_change=True)
    a = analyse_run(tmp_path / "run")
    m = a.metrics
    assert m["transition_windows_s"] == [[30.0, 38.0]]
    assert m["shape_changes"][0]["shape"] == "line"
    assert m["shape_changes"][0]["mission_t_s"] == pytest.approx(30.0, abs=1e-6)
    f2 = m["followers"]["member2"]
    assert f2["steady_state_error_y_m"] == pytest.approx(0.2, abs=1e-4)
    assert f2["steady_state_error_x_m"] == pytest.approx(0.1, abs=1e-4)  # the leader's error
    assert m["passed"], m["failures"]
    # after the change the desired offset is the line slot (0, -15) m
    fl = a.flight
    late = fl.mission_t_s > 40.0
    des = a.flight.desired_ned_m[2][late & np.isfinite(a.flight.desired_ned_m[2][:, 0])]
    assert np.allclose(des[:, :2], [0.0, -15.0])


def test_member_stopped_before_the_mission_fails(tmp_path: Path) -> None:
    write_run(tmp_path / "run", exit_codes=(0, 0, 1), crash_member2_s=3.0)
    a = analyse_run(tmp_path / "run")
    assert a.metrics["followers"]["member2"]["samples_used"] == 0
    fails = a.metrics["failures"]
    assert any(f.startswith("convergence time, member2: not measured") for f in fails), fails
    assert any(f.startswith("exit code, member2: 1") for f in fails)


def test_separate_member_clocks_are_aligned_on_mission_time(tmp_path: Path) -> None:
    write_run(tmp_path / "run", clock_offset_s=250.0)
    a = analyse_run(tmp_path / "run")
    m = a.metrics
    assert any("clocks differ" in note for note in m["notes"])
    assert m["position_source"] == "companion loop.csv"
    assert m["followers"]["member2"]["steady_state_error_y_m"] == pytest.approx(0.2, abs=1e-3)
    assert m["min_distance_m"] == pytest.approx(math.hypot(7.1, 10.0), abs=1e-3)
    assert m["passed"], m["failures"]


def test_member_without_logs_is_a_failure_not_an_error(tmp_path: Path) -> None:
    write_run(tmp_path / "run", exit_codes=(0, 0, 1))
    (tmp_path / "run" / "member2" / "loop.csv").unlink()
    a = analyse_run(tmp_path / "run")
    fails = a.metrics["failures"]
    assert a.metrics["members_missing"] == ["member2"]
    assert any(f.startswith("exit code, member2: 1") for f in fails), fails
    assert any(f.startswith("members with logs: 2") and "member2" in f for f in fails), fails


@pytest.mark.parametrize("case", ["empty", "no_members", "bad_loop", "missing", "bad_mission"])
def test_not_a_run_folder_is_one_clear_error(tmp_path: Path, case: str) -> None:
    root = tmp_path / "run"
    root.mkdir()
    expect = "mission.toml"
    if case in ("no_members", "bad_loop"):
        (root / "mission.toml").write_text(
            MISSION.format(events="", obstacles="", vehicles=3, shape="paper", spacing=10.0)
        )
        expect = "member"
    if case == "bad_loop":
        (root / "member0").mkdir()
        (root / "member0" / "loop.csv").write_text("t_s,time_boot_ms,phase\n1.0,1000,health\n")
        expect = "loop.csv: missing column(s) pos_n_m"
    if case == "missing":
        root = tmp_path / "nowhere"
        expect = "not a folder"
    if case == "bad_mission":
        (root / "mission.toml").write_text("[mission]\nname = 3\n")
        expect = "mission.toml"
    with pytest.raises(ReportError) as info:
        build_report(root)
    assert expect in str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


@pytest.mark.skipif(not SAMPLE_RUN.is_dir(), reason="no sample run at /tmp/sample_troop_run")
def test_sample_troop_run(tmp_path: Path) -> None:
    r = build_report(SAMPLE_RUN, tmp_path / "report")
    m = r.metrics
    assert r.passed, r.failures
    assert m["vehicles"] == 3 and m["collisions"] == 0
    assert all(v >= 20.0 for v in m["min_clearance_m"].values())
    assert m["min_distance_m"] >= 10.0
    assert m["leader_tracking_rmse_m"] < 0.5
    assert m["convergence_time_worst_s"] < 30.0
    assert all(p.is_file() for p in r.files)


def test_a_large_fleet_gets_legible_figures(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Twelve members: no legend names every member (36 did cover the plots), colours
    come from a colour bar, and the 66 pair distances are one legend entry."""
    from fleet.report import plots

    write_run(tmp_path / "run", obstacles=False, errors=(_zero,) * 12)
    legends: dict[str, list[str]] = {}
    bars: dict[str, int] = {}
    save = plots._save

    def spy(fig: Any, path: Path) -> None:
        texts = [
            t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()
        ]
        legends[path.name] = texts
        bars[path.name] = sum(ax.get_label() == "<colorbar>" for ax in fig.axes)
        save(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    result = build_report(tmp_path / "run")
    assert result.metrics["passed"], result.metrics["failures"]
    for name in ("fig05_paths_2d.png", "fig06_paths_3d.png", "fig07_separation_x.png",
                 "fig09_velocity_x.png"):  # fmt: skip
        assert len(legends[name]) <= 6, (name, legends[name])
        assert bars[name] == 1, name
    assert "member 0 (leader)" in legends["fig05_paths_2d.png"]
    assert "each pair (66)" in legends["min_distance.png"]
    assert len(legends["min_distance.png"]) <= 3


def test_a_small_fleet_names_every_member(nominal: Built, monkeypatch: pytest.MonkeyPatch) -> None:
    from fleet.report import plots

    legends: dict[str, list[str]] = {}
    save = plots._save

    def spy(fig: Any, path: Path) -> None:
        legends[path.name] = [t.get_text() for ax in fig.axes if ax.get_legend()
                              for t in ax.get_legend().get_texts()]  # fmt: skip
        save(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    root, _ = nominal
    build_report(root, out_dir=root.parent / "small_report")
    assert {"member 0 (leader)", "member 1", "member 2"} <= set(legends["fig05_paths_2d.png"])
    assert "members 1-2" in legends["min_distance.png"]


def test_a_constant_leader_axis_is_not_drawn_as_noise(
    nominal: Built, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The leader flies due north: its Y is constant, and Fig 3 shows at least 2 m of
    axis (a hover drew 1e-10 m of rounding noise as a full-height square wave)."""
    from fleet.report import plots

    spans: dict[str, float] = {}
    save = plots._save

    def spy(fig: Any, path: Path) -> None:
        lo, hi = fig.axes[0].get_ylim()
        spans[path.name] = hi - lo
        save(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    root, _ = nominal
    build_report(root, out_dir=root.parent / "span_report")
    assert spans["fig03_leader_y.png"] >= plots.MIN_SPAN_M - 1e-9
    assert spans["fig02_leader_x.png"] > 100.0  # the 150 m leg keeps its own scale
