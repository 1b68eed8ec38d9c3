"""The shipped paper mission (configs/missions/paper_steps.toml), flown end to end in lockstep.

The issue's acceptance flight: one companion flies one SITL vehicle (PX4 persona) through
take-off, the paper's step reference and parabola, and landing; the tracking error of the
mission phase must stay under the stored threshold. Lockstep makes it deterministic and
fast (~106 s simulated in ~12 s wall here).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from .helpers import ROOT, Companion, fleet_toml, summary, write

pytestmark = pytest.mark.sitl

THRESHOLDS = tomllib.loads((ROOT / "tests" / "data" / "companion_thresholds.toml").read_text())


def test_paper_mission_px4_lockstep(
    tmp_path: Path, sitl_process: Callable[..., Any], companion_process: Callable[..., Companion]
) -> None:
    sim = sitl_process("--clock", "lockstep")
    mission = ROOT / "configs" / "missions" / "paper_steps.toml"
    cfg = write(
        tmp_path / "fleet.toml",
        fleet_toml(url=f"udpout:127.0.0.1:{14580 + sim.offset}", profile="px4", mission=mission,
                   clock="autopilot", lockstep=True, extra_failsafe=""),
    )  # fmt: skip
    run = tmp_path / "run"
    c = companion_process("--config", str(cfg), "--run-dir", str(run))
    assert c.wait(180.0) == 0, c.output()
    s = summary(run)
    assert s["exit_code"] == 0, s
    mission_phase = next(p for p in s["phases"] if p["name"] == "mission")
    assert mission_phase["end_s"] - mission_phase["start_s"] > 60.0  # the whole reference flown
    tr, lim = s["tracking"], THRESHOLDS["paper_px4_lockstep"]
    assert tr["rmse_m"] < lim["rmse_max_m"], tr
    assert tr["max_error_m"] < lim["max_error_max_m"], tr
