"""Mission files: schema, cross-field rules, references in the mission frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from companion.control.references import PaperLeaderParams
from companion.mission import build_reference, load_mission
from uavcore.schema import ConfigError

from .helpers import CONFIGS, SHORT_MISSION, write


def test_paper_steps_is_the_papers_path_after_the_climb() -> None:
    m = load_mission(CONFIGS / "missions" / "paper_steps.toml")
    assert m.takeoff.altitude_m == 10.0
    ref, duration = build_reference(m, (0.0, 0.0, -10.0))
    paper = PaperLeaderParams()
    assert duration == pytest.approx(paper.end_time_s - 10.0 + 3.0)
    end = ref.sample(duration).pos_ned_m
    assert end == pytest.approx(np.array([70.0, 40.0, -15.0]))  # the paper's end point


def test_hover_test_loads() -> None:
    m = load_mission(CONFIGS / "missions" / "hover_test.toml")
    ref, duration = build_reference(m, (1.0, 2.0, -3.0))
    assert duration == 10.0 and ref.sample(5.0).pos_ned_m == pytest.approx([1.0, 2.0, -3.0])


def test_waypoints_are_offsets_from_the_takeoff_point(tmp_path: Path) -> None:
    text = SHORT_MISSION.split("[reference]")[0] + (
        "[reference]\nkind = 'waypoints'\n[reference.waypoints]\n"
        "points_m = [[5.0, 0.0, 0.0], [5.0, 5.0, -1.0]]\ncruise_speed_m_s = 1.0\n"
    )
    m = load_mission(write(tmp_path / "w.toml", text))
    ref, duration = build_reference(m, (10.0, 20.0, -3.0))
    assert ref.sample(0.0).pos_ned_m == pytest.approx([10.0, 20.0, -3.0])
    assert ref.sample(duration).pos_ned_m == pytest.approx([15.0, 25.0, -4.0])


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('kind = "paper"', 'kind = "circle"', "reference.kind"),
        ('kind = "paper"', 'kind = "hover"', "reference.paper"),  # table of another kind
        ("parabola_start_s = 11.0", "parabola_start_s = 5.0", "reference.paper.parabola_start_s"),
        ('axis = "x"', 'axis = "w"', "reference.paper.steps[0].axis"),
        ("handover_height_m = 1.0", "handover_height_m = 5.0", "landing.handover_height_m"),
        ("lat_deg = 47.397742", "lat_deg = 97.0", "origin.lat_deg"),
        ("[takeoff]", "[takeoff]\nspeed = 2", "takeoff.speed"),
    ],
)
def test_bad_mission(tmp_path: Path, old: str, new: str, key: str) -> None:
    assert old in SHORT_MISSION
    p = write(tmp_path / "m.toml", SHORT_MISSION.replace(old, new))
    with pytest.raises(ConfigError) as e:
        load_mission(p)
    assert e.value.key == key and str(p) in str(e.value)
