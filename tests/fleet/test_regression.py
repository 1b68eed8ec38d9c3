"""SITL regression suite: whole missions through ``fleet run`` (lockstep), as users run them.

Each test starts the bundled SITL and one companion process per vehicle with the launcher,
exactly as ``fleet run MISSION --out DIR`` does, and checks the run folder: exit codes,
the report's ``metrics.json`` against the mission's ``[criteria]``, and independent checks
on the SITL's ground truth (every vehicle, also a crashed one):

- both paper missions (Section IV-A and IV-B) pass every criterion;
- a 5-vehicle troop changes shape in flight (V -> line -> V) and keeps its separation;
- a follower's companion crashes mid-flight: its autopilot fails safe (Hold) and the
  others keep clear of it and finish;
- the leader's companion crashes: the next member by slot is promoted, the troop finishes;
- lockstep runs repeat: two runs of the same mission give the same flight.

The crash and repeatability tests fly a short straight troop mission (75 m north).

Bounded: each run has a wall-time limit; the launcher stops every process it started.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.formation.detour import path_clearance_m
from companion.formation.plan import troop_plan
from companion.mission import load_mission
from fleet.cli import main as fleet_main
from tests.troop_missions import straight_troop

pytestmark = pytest.mark.sitl

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "configs" / "missions"


def fleet_run(out: Path, mission: str | Path, *extra: str, timeout_s: float = 600.0) -> int:
    """``fleet run`` in this process (it starts and always stops its children)."""
    path = mission if isinstance(mission, Path) else MISSIONS / f"{mission}.toml"
    return fleet_main(
        ["run", str(path), "--out", str(out), "--quiet", "--timeout", str(timeout_s), *extra]
    )


def short_troop(tmp_path: Path) -> Path:
    """A 3-vehicle paper troop flying 75 m north (about 30 s of mission): the crash tests."""
    p = tmp_path / "short_troop.toml"
    p.write_text(straight_troop("short_troop", north_m=75.0, cruise_speed_m_s=3.0))
    return p


def metrics(out: Path) -> dict[str, Any]:
    return json.loads((out / "report" / "metrics.json").read_text())


def truth(out: Path, n: int) -> tuple[np.ndarray, np.ndarray]:
    """SITL ground truth: times (k,) [s] and positions (k, n, 3) [m], while all airborne
    (more than 0.5 m up) or, for a held crashed vehicle, still in the air."""
    tracks = []
    for i in range(n):
        with (out / "sitl" / f"vehicle{i}.csv").open() as f:
            rows = [(float(r["t_s"]), float(r["north_m"]), float(r["east_m"]),
                     float(r["down_m"])) for r in csv.DictReader(f)]  # fmt: skip
        tracks.append(np.array(rows))
    k = min(len(t) for t in tracks)
    t = tracks[0][:k, 0]
    pos = np.stack([tr[:k, 1:] for tr in tracks], axis=1)
    up = np.all(-pos[:, :, 2] > 0.5, axis=1)
    return t[up], pos[up]


def min_distance_m(pos: np.ndarray) -> float:
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=3)
    idx = np.arange(pos.shape[1])
    d[:, idx, idx] = np.inf
    return float(np.min(d))


def collisions(out: Path) -> list[str]:
    p = out / "sitl" / "events.jsonl"
    return [ln for ln in p.read_text().splitlines() if '"collision"' in ln]


def test_paper_obstacles_passes_every_criterion(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert fleet_run(out, "paper_obstacles") == 0
    m = metrics(out)
    assert m["passed"], m["failures"]
    mission = load_mission(out / "mission.toml")
    plan = troop_plan(mission)
    _, pos = truth(out, 3)
    for k, o in enumerate(plan.obstacles):  # independent of the report: ground truth
        clear = min(path_clearance_m(pos[:, i, :2], o) for i in range(3))
        assert clear >= plan.safety_distance_m, (plan.obstacle_names[k], clear)
    assert min_distance_m(pos) >= plan.spec.min_separation_m
    assert not collisions(out)
    run = json.loads((out / "run.json").read_text())
    assert [mm["exit_code"] for mm in run["members"]] == [0, 0, 0]


def test_paper_free_passes_every_criterion(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert fleet_run(out, "paper_free") == 0
    m = metrics(out)
    assert m["passed"], m["failures"]
    _, pos = truth(out, 3)
    assert min_distance_m(pos) >= 10.0


def test_lockstep_runs_repeat(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    mission = short_troop(tmp_path)
    assert fleet_run(a, mission, "--no-report") == 0
    assert fleet_run(b, mission, "--no-report") == 0
    for i in range(3):  # the same flight: every control tick's state and set-point
        la = (a / f"member{i}" / "loop.csv").read_text().splitlines()
        lb = (b / f"member{i}" / "loop.csv").read_text().splitlines()
        assert len(la) == len(lb) and la == lb, f"member {i}: lockstep runs differ"
    ta, pa = truth(a, 3)
    tb, pb = truth(b, 3)
    assert np.array_equal(ta, tb) and np.array_equal(pa, pb)
    # to the end, after the companions said goodbye: the SITL's whole logs, byte for byte
    for name in ["events.jsonl"] + [
        f"vehicle{i}.{ext}" for i in range(3) for ext in ("csv", "tlog")
    ]:
        assert (a / "sitl" / name).read_bytes() == (b / "sitl" / name).read_bytes(), name


def test_five_vehicle_shape_change(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert fleet_run(out, "shape_change_5") == 0
    m = metrics(out)
    assert m["passed"], m["failures"]
    _, pos = truth(out, 5)
    assert min_distance_m(pos) >= 10.0
    gens = set()
    for i in range(5):
        with (out / f"member{i}" / "troop.csv").open() as f:
            gens |= {(r["generation"], r["shape"]) for r in csv.DictReader(f)}
    assert {("0", "v"), ("1", "line"), ("2", "v")} <= gens, gens


def test_follower_crash_others_keep_clear(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = fleet_run(out, short_troop(tmp_path), "--crash", "2@25")
    assert code == 1  # the crashed member fails the report
    run = json.loads((out / "run.json").read_text())
    assert [mm["exit_code"] for mm in run["members"]] == [0, 0, 9]
    assert run["faults"] == [{"member": 2, "exit_at_s": 25.0}]
    assert "member2's companion at 25 s loop time" in (out / "report" / "report.md").read_text()
    events = [json.loads(ln) for ln in (out / "sitl" / "events.jsonl").read_text().splitlines()]
    failsafe = [e for e in events if e.get("vehicle") == 2 and "offboard lost" in e["text"]]
    assert failsafe and failsafe[0]["t_s"] >= 25.0, "vehicle 2's autopilot did not fail safe"
    others = [e for e in events if e.get("vehicle") in (0, 1) and "offboard lost" in e["text"]]
    assert not others  # the others kept flying under their companions
    for m in (0, 1):  # they waited for the crashed peer's samples once, not at every tick
        summary = json.loads((out / f"member{m}" / "summary.json").read_text())
        assert 1 <= summary["troop"]["peer_waits_timed_out"] <= 3, summary["troop"]
        assert "(member 2)" in (out / f"member{m}" / "events.log").read_text()
    _, pos = truth(out, 3)
    assert min_distance_m(pos) >= 10.0
    assert not collisions(out)
    assert any("member2" in f and "exit" in f for f in metrics(out)["failures"])


def test_leader_crash_promotes_the_next_member(tmp_path: Path) -> None:
    out = tmp_path / "run"
    fleet_run(out, short_troop(tmp_path), "--crash", "0@25")
    run = json.loads((out / "run.json").read_text())
    assert [mm["exit_code"] for mm in run["members"]] == [9, 0, 0]
    log1 = (out / "member1" / "events.log").read_text()
    log2 = (out / "member2" / "events.log").read_text()
    assert "member 0 lost" in log1 and "follow -> lead" in log1
    assert "member 0 lost" in log2 and "now following member 1" in log2
    assert "troop mission over" in log1 and "troop mission over" in log2
    _, pos = truth(out, 3)
    assert min_distance_m(pos) >= 10.0
    assert not collisions(out)


def test_far_peers_at_a_lower_rate_repeat_and_keep_clear(tmp_path: Path) -> None:
    """Six members abreast (75 m wide), far peers (beyond 25 m) at 2 of 10 publishes a
    second: the run repeats to the bit, no member ever waited for a sample that was not
    sent, the far peers' traffic is cut, the troop keeps clear and passes."""
    mission = tmp_path / "far.toml"
    mission.write_text(straight_troop("far_peers", north_m=60.0, vehicles=6, shape="line",
                                      spacing_m=15.0, extra="far_peer_m = 25.0\n"))  # fmt: skip
    a, b = tmp_path / "a", tmp_path / "b"
    assert fleet_run(a, mission) == 0
    assert fleet_run(b, mission, "--no-report") == 0
    assert metrics(a)["passed"], metrics(a)["failures"]
    for i in range(6):
        la = (a / f"member{i}" / "loop.csv").read_text().splitlines()
        lb = (b / f"member{i}" / "loop.csv").read_text().splitlines()
        assert la == lb, f"member {i}: lockstep runs differ"
    received = []
    for i in range(6):
        troop = json.loads((a / f"member{i}" / "summary.json").read_text())["troop"]
        assert troop["peer_waits_timed_out"] == 0, i
        received.append(troop["link"]["rx_samples"] / (5 * troop["samples_sent"]))
    assert min(received) < 0.7  # an end member hears its far neighbours at 2 Hz only
    _, pos = truth(a, 6)
    assert min_distance_m(pos) >= 10.0
    assert not collisions(a)
