"""Troop mission planning (companion/formation/plan.py via companion.mission.load_mission):
the paper missions plan; what cannot be flown is a ConfigError naming file, key and why."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.formation.plan import troop_plan
from companion.formation.shapes import formation_extent_m
from companion.mission import load_mission
from tests.conftest import ROOT
from uavcore.schema import ConfigError

MISSIONS = ROOT / "configs" / "missions"
FREE = (MISSIONS / "paper_free.toml").read_text()
OBSTACLES = (MISSIONS / "paper_obstacles.toml").read_text()


def _obstacle(name: str, n0: float, n1: float, e0: float, e1: float) -> str:
    return (f'\n[[obstacle]]\nname = "{name}"\nnorth_min_m = {n0}\nnorth_max_m = {n1}\n'
            f"east_min_m = {e0}\neast_max_m = {e1}\n")  # fmt: skip


def _events(*events: tuple[float, str, float]) -> str:
    return "".join(f'\n[[formation.events]]\nt_s = {t}\nshape = "{shape}"\nspacing_m = {sp}\n'
                   for t, shape, sp in events)  # fmt: skip


def _with_events(text: str, block: str) -> str:
    """``text`` with ``block`` appended to its [formation] table (before [landing])."""
    assert text.count("\n[landing]") == 1
    return text.replace("\n[landing]", block + "\n[landing]")


def _write(tmp_path: Path, text: str, name: str = "mission.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _rejected(tmp_path: Path, text: str) -> tuple[Path, ConfigError]:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    err = info.value
    assert err.path == str(path)
    assert str(path) in str(err)
    return path, err


# --- the paper missions -----------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper_free", "paper_obstacles"])
def test_paper_missions_load_and_plan(name: str) -> None:
    path = MISSIONS / f"{name}.toml"
    m = load_mission(path)
    assert m.formation is not None and m.formation.vehicles == 3
    plan = troop_plan(m, path)
    assert plan.n == 3 and plan.spec.shape == "paper"
    off = plan.offsets("paper", 10.0)
    np.testing.assert_allclose(off[:, :2], [[0, 0], [-10, 10], [-10, -10]])
    assert plan.extent_m == pytest.approx(10.0 * math.sqrt(2.0))
    assert plan.shape_problem("paper", 10.0) is None
    assert plan.separation.activation_distance_m == pytest.approx(
        m.formation.min_separation_m + m.formation.separation_margin_m
    )
    if name == "paper_free":
        assert plan.obstacles == () and plan.path.circles == () and plan.path.extra_time_s == 0
    else:
        assert len(plan.obstacles) == 2 and plan.obstacle_names == ("block A", "block B")
        assert len(plan.path.circles) == 2 and plan.path.extra_time_s > 0.0
        for o, c in zip(plan.obstacles, plan.path.circles, strict=True):
            # R = r_c + safety distance + the formation's extent + margin.
            want = o.circumscribed_radius_m + 20.0 + plan.extent_m + m.avoidance.margin_m
            assert c.radius_m == pytest.approx(want)


# --- rejections -------------------------------------------------------------------------


def test_obstacle_covering_the_start_is_rejected(tmp_path: Path) -> None:
    _, err = _rejected(tmp_path, FREE + _obstacle("on start", -5.0, 5.0, -5.0, 5.0))
    assert err.key == "obstacle"
    assert "mission start" in err.allowed and "'on start'" in err.allowed
    assert "detour circle" in err.allowed and "start_ne_m" in err.allowed


def test_obstacle_covering_the_goal_is_rejected(tmp_path: Path) -> None:
    # paper_free ends at (70, 40) m: an obstacle 10 m east of it.
    _, err = _rejected(tmp_path, FREE + _obstacle("on goal", 65.0, 75.0, 45.0, 55.0))
    assert err.key == "obstacle"
    assert "mission goal" in err.allowed and "'on goal'" in err.allowed
    assert "R = " in err.allowed


def test_overlapping_detour_circles_are_rejected(tmp_path: Path) -> None:
    # Block B moved next to block A: their detour circles (R about 43 m each) overlap.
    text = OBSTACLES.replace("north_min_m = 162.0\nnorth_max_m = 178.0",
                             "north_min_m = 100.0\nnorth_max_m = 110.0")  # fmt: skip
    assert text != OBSTACLES
    _, err = _rejected(tmp_path, text)
    assert err.key == "obstacle"
    assert "obstacles 0 ('block A') and 1 ('block B') overlap" in err.allowed
    assert "no way round" in err.allowed


def test_rejection_names_the_right_obstacle_among_many(tmp_path: Path) -> None:
    # Ten harmless obstacles far west of the path, the eleventh on the goal: the message
    # names 'o10' (and not 'o1', whose index is a prefix of 10).
    far = "".join(_obstacle(f"o{k}", 0.0, 2.0, -1000.0 - 100.0 * k, -998.0 - 100.0 * k)
                  for k in range(10))  # fmt: skip
    _, err = _rejected(tmp_path, FREE + far + _obstacle("o10", 65.0, 75.0, 45.0, 55.0))
    assert "obstacle 10 ('o10')" in err.allowed and "'o1'" not in err.allowed


def test_shape_inside_the_separation_reach_is_rejected(tmp_path: Path) -> None:
    text = FREE.replace('shape = "paper"', 'shape = "line"')
    assert text != FREE
    _, err = _rejected(tmp_path, text)  # line at 10 m: slots 10 m apart < 10 + 3 m
    assert err.key == "formation.shape" and err.value == "line"
    assert "10.00 m apart" in err.allowed and "13 m" in err.allowed
    assert "raise spacing_m or lower min_separation_m" in err.allowed
    # The same line at 15 m plans.
    ok = _write(tmp_path, text.replace("spacing_m = 10.0", "spacing_m = 15.0"), "ok.toml")
    assert load_mission(ok).formation.shape == "line"  # type: ignore[union-attr]


def test_event_shape_inside_the_separation_reach_is_rejected(tmp_path: Path) -> None:
    text = _with_events(FREE, _events((20.0, "line", 15.0), (40.0, "column", 12.0)))
    _, err = _rejected(tmp_path, text)
    assert err.key == "formation.events[1].shape" and err.value == "column"
    assert "12.00 m apart" in err.allowed


def test_custom_shape_with_the_wrong_number_of_offsets_is_rejected(tmp_path: Path) -> None:
    custom = 'shape = "custom"\ncustom_offsets_m = [[0, 0, 0], [-15, 15, 0]]'
    text = FREE.replace('shape = "paper"', custom)
    _, err = _rejected(tmp_path, text)
    assert err.key == "formation.custom_offsets_m"
    assert "needs 3 offsets" in err.allowed and "got 2" in err.allowed


@pytest.mark.parametrize(
    ("events", "message"),
    [
        (((30.0, "line", 15.0), (20.0, "v", 15.0)), "must be in time order"),
        (((20.0, "line", 15.0), (25.0, "v", 15.0)), "closer than transition_s = 8 s"),
    ],
)
def test_events_out_of_order_or_too_close_are_rejected(
    tmp_path: Path, events: tuple[tuple[float, str, float], ...], message: str
) -> None:
    _, err = _rejected(tmp_path, _with_events(FREE, _events(*events)))
    assert err.key == "formation.events"
    assert message in err.allowed


def test_events_exactly_transition_s_apart_plan(tmp_path: Path) -> None:
    """Short slot moves (a 1 m spacing change) take transition_s: 8 s apart is enough.
    (Paper -> line at 15 m takes longer, 10.5 s: see the next test.)"""
    events = _events((20.0, "paper", 11.0), (28.0, "paper", 10.0))
    path = _write(tmp_path, _with_events(FREE, events))
    m = load_mission(path)
    assert [e.t_s for e in m.formation.events] == [20.0, 28.0]  # type: ignore[union-attr]


def test_obstacles_without_formation_are_rejected(tmp_path: Path) -> None:
    start, end = FREE.index("[formation]"), FREE.index("[landing]")
    text = FREE[:start] + FREE[end:] + _obstacle("far", 100.0, 110.0, -5.0, 5.0)
    _, err = _rejected(tmp_path, text)
    assert err.key == "obstacle"
    assert "need a [formation] table" in err.allowed


@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        (FREE.replace('shape = "paper"', 'shape = "hexagon"'), "formation.shape", "hexagon"),
        (_with_events(FREE, '\n[[formation.events]]\nt_s = 20.0\nshape = "pentagon"\n'),
         "formation.events[0].shape", "pentagon"),
    ],
)  # fmt: skip
def test_unknown_shape_is_rejected(tmp_path: Path, text: str, key: str, value: str) -> None:
    _, err = _rejected(tmp_path, text)
    assert err.key == key and err.value == value
    assert "is not one of" in err.allowed and "paper" in err.allowed


def test_troop_plan_needs_a_formation(tmp_path: Path) -> None:
    start, end = FREE.index("[formation]"), FREE.index("[landing]")
    path = _write(tmp_path, FREE[:start] + FREE[end:])
    m = load_mission(path)  # a single-vehicle mission: not planned
    with pytest.raises(ConfigError) as info:
        troop_plan(m, path)
    assert info.value.key == "formation" and info.value.path == str(path)


# --- shape_problem ------------------------------------------------------------------------


def test_shape_problem_refuses_wider_shapes_only_with_obstacles() -> None:
    free = troop_plan(load_mission(MISSIONS / "paper_free.toml"))
    obst = troop_plan(load_mission(MISSIONS / "paper_obstacles.toml"))
    assert obst.extent_m == pytest.approx(10.0 * math.sqrt(2.0))
    for shape, spacing in (("line", 15.0), ("column", 15.0), ("v", 15.0)):
        ext = formation_extent_m(obst.offsets(shape, spacing))
        assert ext > obst.extent_m
        why = obst.shape_problem(shape, spacing)
        assert why is not None and "extent" in why and f"{ext:.2f}" in why
        assert free.shape_problem(shape, spacing) is None  # no obstacles: any extent
    # Not wider than planned: allowed with obstacles too.
    assert obst.shape_problem("line", 14.0) is None
    assert obst.shape_problem("paper", 10.0) is None
    # The separation check applies everywhere; unknown shapes are named.
    for plan in (free, obst):
        why = plan.shape_problem("line", 12.0)
        assert why is not None and "separation" in why
        why = plan.shape_problem("hexagon", 15.0)
        assert why is not None and "unknown shape" in why
        why = plan.shape_problem("custom", 15.0)  # the paper missions give no offsets
        assert why is not None and "custom_offsets_m" in why


def test_event_during_the_change_before_it_is_rejected(tmp_path: Path) -> None:
    """transition_s apart is not enough when the slots move far: a change lasts until its
    longest slot move is flown at approach_speed_m_s, and a member skips an event that
    comes before (16 vehicles: diamond -> line took 60 s; the event 43 s later was lost)."""
    text = _with_events(FREE, _events((20.0, "line", 15.0), (28.0, "v", 15.0)))
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_mission(path)  # it plans the troop
    err = info.value
    assert err.key == "formation.events[1].t_s" and err.value == 28.0
    assert "would skip it" in str(err) and "Move it to t_s >= 30.5" in str(err), str(err)
    later = _write(tmp_path, _with_events(FREE, _events((20.0, "line", 15.0), (30.5, "v", 15.0))),
                   "later.toml")  # fmt: skip
    plan = troop_plan(load_mission(later), source=later)
    assert [e.t_s for e in plan.spec.events] == [20.0, 30.5]


def test_overlap_message_says_what_makes_the_detour_radius(tmp_path: Path) -> None:
    """The troop's own width is part of R: a user scaling the obstacle mission up is told
    so, and not told where the path starts (that is about a start inside a circle)."""
    text = OBSTACLES.replace('shape = "paper"', 'shape = "v"').replace(
        "vehicles = 3", "vehicles = 5"
    )
    _, err = _rejected(tmp_path, text)
    msg = str(err)
    assert "overlap" in msg and "the troop's extent" in msg and "5 vehicles" in msg, msg
    assert "start_ne_m" not in msg
