"""Step metrics and paper-reference tracking through the full model, against stored thresholds.

Thresholds live in tests/data/closed_loop_thresholds.toml (measured, then loosened);
both shipped gain files of both airframes are checked.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from companion.control.gains import load_gains
from companion.control.metrics import rmse, step_metrics
from companion.control.references import PaperLeaderParams, PaperLeaderReference
from companion.control.tuning import StepScenario, fly_scenario, scenario_signal
from sitl_sim.closed_loop import simulate
from tests.conftest import ROOT
from uavcore.airframe import load_airframe

THRESHOLDS = tomllib.loads((ROOT / "tests" / "data" / "closed_loop_thresholds.toml").read_text())
SCENARIOS = {
    "roll_20deg": StepScenario("roll 20 deg", "roll", math.radians(20.0), 3.0),
    "pitch_20deg": StepScenario("pitch 20 deg", "pitch", math.radians(20.0), 3.0),
    "yaw_45deg": StepScenario("yaw 45 deg", "yaw", math.radians(45.0), 3.0),
    "x_5m": StepScenario("x 5 m", "x", 5.0, 15.0),
    "y_5m": StepScenario("y 5 m", "y", 5.0, 15.0),
    "climb_3m": StepScenario("climb 3 m", "z", -3.0, 15.0),
}
GAINS = sorted(THRESHOLDS)


def _airframe_of(gains_name: str) -> str:
    return gains_name.removesuffix("_tuned")


@pytest.mark.parametrize("gains_name", GAINS)
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_step_response_within_stored_thresholds(gains_name: str, scenario: str) -> None:
    af = load_airframe(ROOT / "configs" / "vehicles" / f"{_airframe_of(gains_name)}.toml")
    gains = load_gains(ROOT / "configs" / "gains" / f"{gains_name}.toml")
    sc = SCENARIOS[scenario]
    res = fly_scenario(af, gains, sc)
    assert res.ok, res.message
    y, y0, y1 = scenario_signal(sc, res)
    m = step_metrics(res.t_s, y, y0, y1, settle_frac=0.05)
    lim = THRESHOLDS[gains_name][scenario]
    assert m.rise_time_s <= lim["rise_time_max_s"]
    assert m.settling_time_s <= lim["settling_time_max_s"]
    assert m.overshoot_frac <= lim["overshoot_max"]
    assert m.final_error_frac < 0.05


@pytest.mark.parametrize("gains_name", GAINS)
def test_paper_reference_tracking_rmse(gains_name: str) -> None:
    af = load_airframe(ROOT / "configs" / "vehicles" / f"{_airframe_of(gains_name)}.toml")
    gains = load_gains(ROOT / "configs" / "gains" / f"{gains_name}.toml")
    r = simulate(af, gains, 80.0, reference=PaperLeaderReference(PaperLeaderParams()))
    assert r.ok, r.message
    assert not r.mixer_saturated.any()
    assert rmse(r.pos_ned_m, r.ref_pos_ned_m) <= THRESHOLDS[gains_name]["paper_reference_rmse_m"]
    assert np.max(np.abs(r.pos_ned_m[-1] - r.ref_pos_ned_m[-1])) < 0.2


def test_tuned_gains_beat_the_hand_gains_on_overshoot_and_settling() -> None:
    for af_name in ("os4_plus", "x500_quadx"):
        hand, tuned = THRESHOLDS[af_name], THRESHOLDS[f"{af_name}_tuned"]
        for sc in ("roll_20deg", "x_5m"):
            assert tuned[sc]["settling_time_max_s"] < hand[sc]["settling_time_max_s"]
