"""Three companion processes and the bundled SITL fly a troop mission over MAVLink.

The acceptance flight of the formation issue: ``sitl-sim`` with three vehicles in
lockstep (the obstacles of the mission in its world), and one ``companion`` per vehicle
with the shipped fleet configs of ``configs/fleet/<mission>/`` (ports moved to a free
block), talking to each other only over the swarm link. Checked from the companions'
own logs (``loop.csv``: every member's state at the same autopilot times):

- every companion exits 0 (took off, flew the troop mission, landed);
- separation error from the slot (X and Y, relative to the leader) within the stored
  bound once converged, to the end of the mission phase;
- every member's clearance from every obstacle at least the safety distance;
- inter-vehicle distance never below the protected region while airborne;
- no contact reported by the SITL.
"""

from __future__ import annotations

import csv
import re
import socket
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.formation.detour import path_clearance_m
from companion.formation.plan import troop_plan
from companion.mission import load_mission

from .helpers import ROOT, Companion, summary

pytestmark = pytest.mark.sitl

THRESHOLDS = tomllib.loads((ROOT / "tests" / "data" / "companion_thresholds.toml").read_text())
AIRBORNE = ("takeoff", "mission", "land")


def _free_udp_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def member_configs(mission: str, out: Path, api_offset: int) -> list[Path]:
    """The shipped member configs of ``mission`` with free ports and absolute paths."""
    src = ROOT / "configs" / "fleet" / mission
    ports = _free_udp_ports(3)
    paths = []
    for i in range(3):
        text = (src / f"member{i}.toml").read_text()
        text = text.replace('"../../', f'"{ROOT / "configs"}/')
        text = re.sub(
            r"udpout:127\.0\.0\.1:(\d+)",
            lambda m: f"udpout:127.0.0.1:{int(m.group(1)) + api_offset}",
            text,
        )
        for j in range(3):
            text = text.replace(f"127.0.0.1:{15000 + j}", f"127.0.0.1:{ports[j]}")
        text = re.sub(r'dir = "[^"]*"', f'dir = "{out}"', text)
        p = out / f"member{i}.toml"
        p.write_text(text)
        paths.append(p)
    return paths


def read_loop(run: Path) -> dict[int, tuple[str, np.ndarray]]:
    """time_boot_ms -> (phase, position NED) from a loop.csv."""
    rows: dict[int, tuple[str, np.ndarray]] = {}
    with (run / "loop.csv").open() as f:
        for r in csv.DictReader(f):
            rows[int(r["time_boot_ms"])] = (
                r["phase"],
                np.array([float(r["pos_n_m"]), float(r["pos_e_m"]), float(r["pos_d_m"])]),
            )
    return rows


def fly_troop(mission: str, tmp_path: Path, sitl_process: Callable[..., Any]) -> dict[str, Any]:
    mission_path = ROOT / "configs" / "missions" / f"{mission}.toml"
    sim = sitl_process(
        "--clock", "lockstep", "--start", str(ROOT / "configs" / "fleet" / mission / "start.toml"),
        "--world", str(mission_path), "--log-dir", str(tmp_path / "sitl"), vehicles=3,
    )  # fmt: skip
    cfgs = member_configs(mission, tmp_path, sim.offset)
    comps: list[Companion] = []
    runs = []
    try:
        for i, cfg in enumerate(cfgs):
            d = tmp_path / f"m{i}"
            d.mkdir()
            runs.append(d / "run")
            comps.append(Companion(["--config", str(cfg), "--run-dir", str(runs[-1])], d))
        codes = [c.wait(400.0) for c in comps]
    finally:
        for c in comps:
            c.stop()
    outputs = "\n".join(f"--- member {i}\n{c.output()[-3000:]}" for i, c in enumerate(comps))
    assert codes == [0, 0, 0], outputs
    loops = [read_loop(r) for r in runs]
    return {"sim": sim, "loops": loops, "runs": runs, "mission": load_mission(mission_path),
            "outputs": outputs, "sitl_log": tmp_path / "sitl"}  # fmt: skip


def check_troop(res: dict[str, Any], lim: dict[str, float]) -> dict[str, float]:
    loops = res["loops"]
    plan = troop_plan(res["mission"])
    common = sorted(set(loops[0]) & set(loops[1]) & set(loops[2]))
    airborne = [t for t in common if all(lp[t][0] in AIRBORNE for lp in loops)]
    assert len(airborne) > 1000, "members were not airborne together"
    pos = np.array([[lp[t][1] for lp in loops] for t in airborne])  # (k, 3, 3)
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=3)
    d[:, range(3), range(3)] = np.inf
    min_dist = float(np.min(d))
    mission_t = [t for t in airborne if all(lp[t][0] == "mission" for lp in loops)]
    mpos = np.array([[lp[t][1] for lp in loops] for t in mission_t])
    t_s = (np.array(mission_t) - mission_t[0]) / 1000.0
    off = plan.offsets(plan.spec.shape, plan.spec.spacing_m)
    err = np.zeros(len(mission_t))
    for i in (1, 2):
        e = mpos[:, i, :2] - mpos[:, 0, :2] - off[i, :2]
        err = np.maximum(err, np.max(np.abs(e), axis=1))
    bad = np.flatnonzero(err > lim["separation_error_max_m"])
    converged_at = float(t_s[bad[-1]]) if len(bad) else 0.0
    figures = {"min_distance_m": min_dist, "converged_at_s": converged_at,
               "separation_error_p95_after_m": float(np.percentile(err[t_s > converged_at], 95)),
               "separation_error_end_m": float(err[-1])}  # fmt: skip
    for k, o in enumerate(plan.obstacles):
        clear = min(path_clearance_m(pos[:, i, :2], o) for i in range(3))
        figures[f"clearance_{k}_m"] = clear
        assert clear >= plan.safety_distance_m, (plan.obstacle_names[k], figures)
    assert min_dist >= plan.spec.min_separation_m, figures
    assert converged_at <= lim["convergence_time_max_s"], figures
    events = res["sitl_log"].glob("**/events.jsonl")
    collisions = [ln for f in events for ln in f.read_text().splitlines() if '"collision"' in ln]
    assert not collisions, collisions
    for r in res["runs"]:
        s = summary(r)
        assert s["exit_code"] == 0, s
        assert s["troop"]["link"]["rx_samples"] > 100, s["troop"]
    return figures


def test_paper_obstacles_three_companions_lockstep(
    tmp_path: Path, sitl_process: Callable[..., Any]
) -> None:
    res = fly_troop("paper_obstacles", tmp_path, sitl_process)
    figures = check_troop(res, THRESHOLDS["troop_obstacles_lockstep"])
    print("troop figures:", figures)
