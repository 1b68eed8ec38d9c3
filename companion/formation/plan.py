"""A troop mission planned once, the same way by every member: shapes, path, obstacles.

:func:`troop_plan` turns a mission file's ``[formation]``, ``[[obstacle]]`` and
``[avoidance]`` tables into a :class:`TroopPlan`, and rejects what cannot be flown:

- a shape whose slots lie inside the separation term's reach (``min_separation_m +
  separation_margin_m``): the troop could not settle in it;
- an obstacle whose detour circle covers the start or the goal of the troop path, or two
  obstacles whose detour circles overlap (no way round between them).

The detour radius covers the largest extent of every shape the mission uses (initial
shape and events) plus ``[avoidance] margin_m``; a shape change commanded in flight that
is wider is refused (:meth:`TroopPlan.shape_problem`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from companion.formation.detour import RectangleObstacle, validate_mission
from companion.formation.leader_path import TroopPath, build_troop_path
from companion.formation.separation import SeparationParams
from companion.formation.shapes import SHAPES, formation_extent_m, slot_offsets_m
from companion.mission import MissionFile, TroopSpec, build_reference, obstacle_label
from uavcore.schema import ConfigError


@dataclass(frozen=True)
class TroopPlan:
    """Everything a member needs to fly its part of a troop mission.

    Attributes:
        spec: the mission's ``[formation]`` table.
        n: troop size.
        path: the troop path (the leader's reference, detoured and re-timed).
        obstacles: the rectangles, in mission order; ``obstacle_names`` their labels.
        safety_distance_m: clearance every member keeps from every obstacle [m].
        extent_m: the largest plan-view extent the detour radius allows for [m].
        separation: parameters of the separation term.
        yaw_rad: the mission's yaw [rad].
    """

    spec: TroopSpec
    n: int
    path: TroopPath
    obstacles: tuple[RectangleObstacle, ...]
    obstacle_names: tuple[str, ...]
    safety_distance_m: float
    extent_m: float
    separation: SeparationParams
    yaw_rad: float

    def offsets(self, shape: str, spacing_m: float) -> NDArray[np.float64]:
        """Slot offsets (n, 3) [m] of ``shape`` at ``spacing_m`` (custom: the mission's)."""
        custom = self.spec.custom_offsets_m if shape == "custom" else None
        return slot_offsets_m(shape, self.n, spacing_m, custom)

    def shape_problem(self, shape: str, spacing_m: float) -> str | None:
        """Why ``shape`` at ``spacing_m`` [m] cannot be flown now, or None if it can."""
        if shape not in SHAPES:
            return f"unknown shape '{shape}' (one of {', '.join(SHAPES)})"
        try:
            off = self.offsets(shape, spacing_m)
        except ValueError as exc:
            return str(exc)
        return _separation_problem(off, self.separation) or _extent_problem(
            off, self.extent_m, bool(self.obstacles)
        )


def _separation_problem(off: NDArray[np.float64], sep: SeparationParams) -> str | None:
    reach = sep.activation_distance_m
    n = len(off)
    for i in range(n):
        for j in range(i + 1, n):
            d = float(np.linalg.norm(off[i] - off[j]))
            if d < reach:
                return (
                    f"slots {i} and {j} are {d:.2f} m apart, inside the separation term's "
                    f"reach min_separation_m + separation_margin_m = {reach:g} m"
                )
    return None


def _extent_problem(off: NDArray[np.float64], extent_m: float, has_obstacles: bool) -> str | None:
    ext = formation_extent_m(off)
    if has_obstacles and ext > extent_m + 1e-9:
        return (
            f"its extent {ext:.2f} m exceeds the {extent_m:.2f} m the obstacle detour was "
            "planned for"
        )
    return None


def _check_event_overlap(f: TroopSpec, source: str | Path) -> None:
    """ConfigError when a planned shape change starts while the one before it still runs:
    a member skips it (companion/formation/member.py ``_run_events``), so the troop would
    never fly it. The changes are replayed as the members begin them (the planned leader,
    member 0, keeps slot 0; each change's duration from its longest slot move)."""
    from companion.formation.assignment import assign_slots
    from companion.formation.member import transition_duration_s

    def offsets(shape: str, spacing_m: float) -> NDArray[np.float64]:
        custom = f.custom_offsets_m if shape == "custom" else None
        return slot_offsets_m(shape, f.vehicles, spacing_m, custom)

    cur = offsets(f.shape, f.spacing_m)
    spacing, shape = f.spacing_m, f.shape
    ends_s = -math.inf
    for k, e in enumerate(f.events):
        if e.t_s < ends_s - 1e-9:
            ready_s = math.ceil(ends_s * 10.0 - 1e-6) / 10.0
            raise ConfigError(
                source, f"formation.events[{k}].t_s", e.t_s,
                f"starts while the shape change before it (to {shape}, {spacing:g} m) still "
                f"runs, until mission time {ready_s:g} s with {f.vehicles} vehicles: the "
                f"members would skip it. Move it to t_s >= {ready_s:g}, or raise [formation] "
                f"approach_speed_m_s ({f.approach_speed_m_s:g} m/s)",
            )  # fmt: skip
        spacing = e.spacing_m or spacing
        shape = e.shape
        slots = offsets(shape, spacing)
        a = assign_slots(cur, slots, leader_member=0)
        new = slots[np.array(a.slot_of_member)]
        travel = float(np.max(np.linalg.norm(new - cur, axis=1)))
        ends_s = e.t_s + transition_duration_s(travel, f.transition_s, f.approach_speed_m_s)
        cur = new


def troop_plan(m: MissionFile, source: str | Path = "<mission>") -> TroopPlan:
    """Plan the troop mission ``m`` (see the module docstring); ConfigError naming
    ``source`` and the key when it cannot be flown."""
    if m.formation is None:
        raise ConfigError(source, "formation", None, "a troop mission needs a [formation] table")
    f = m.formation
    sep = SeparationParams(min_separation_m=f.min_separation_m, margin_m=f.separation_margin_m)
    shapes = [("formation.shape", f.shape, f.spacing_m)]
    spacing = f.spacing_m
    for k, e in enumerate(f.events):
        spacing = e.spacing_m or spacing
        shapes.append((f"formation.events[{k}].shape", e.shape, spacing))
    extent = 0.0
    for key, shape, sp in shapes:
        custom = f.custom_offsets_m if shape == "custom" else None
        try:
            off = slot_offsets_m(shape, f.vehicles, sp, custom)
        except ValueError as exc:
            raise ConfigError(source, key, shape, str(exc)) from None
        problem = _separation_problem(off, sep)
        if problem is not None:
            raise ConfigError(source, key, shape, f"at spacing {sp:g} m {problem}: raise "
                              "spacing_m or lower min_separation_m")  # fmt: skip
        extent = max(extent, formation_extent_m(off))
    _check_event_overlap(f, source)
    base, duration = build_reference(m, m.troop_anchor_ned_m)
    obstacles = []
    for o in m.obstacle:
        obstacles.append(RectangleObstacle(o.north_min_m, o.north_max_m, o.east_min_m,
                                           o.east_max_m))  # fmt: skip
    a = m.avoidance
    circles: tuple = ()
    if obstacles:
        start = base.sample(0.0).pos_ned_m[:2]
        goal = base.sample(duration).pos_ned_m[:2]
        try:
            circles = validate_mission(start, goal, obstacles, a.safety_distance_m,
                                       extent + a.margin_m)  # fmt: skip
        except ValueError as exc:
            raise ConfigError(source, "obstacle", None, _named(str(exc), m, extent)) from None
    yaw = math.radians(m.reference.yaw_deg)
    path = build_troop_path(base, duration, circles, yaw, smooth_s=a.smooth_s)
    return TroopPlan(
        spec=f,
        n=f.vehicles,
        path=path,
        obstacles=tuple(obstacles),
        obstacle_names=tuple(obstacle_label(k, o) for k, o in enumerate(m.obstacle)),
        safety_distance_m=a.safety_distance_m,
        extent_m=extent,
        separation=sep,
        yaw_rad=yaw,
    )


def _named(msg: str, m: MissionFile, extent_m: float) -> str:
    """validate_mission's message with the obstacles' names, where the start is, and
    what makes a detour radius R (the troop's own width is part of it)."""

    def label(k: int) -> str:
        name = m.obstacle[k].name if k < len(m.obstacle) else ""
        return f"{k} ('{name}')" if name else str(k)

    msg = re.sub(r"\bobstacles (\d+) and (\d+)\b",
                 lambda g: f"obstacles {label(int(g[1]))} and {label(int(g[2]))}", msg)  # fmt: skip
    msg = re.sub(r"\bobstacle (\d+)\b", lambda g: f"obstacle {label(int(g[1]))}", msg)
    if "mission start" in msg:
        msg += " (the troop path starts at [formation] start_ne_m, take-off height)"
    a = m.avoidance
    return msg + (
        f". R = the obstacle's half-diagonal + [avoidance] safety_distance_m "
        f"({a.safety_distance_m:g} m) + the troop's extent ({extent_m:.1f} m for "
        f"{m.formation.vehicles if m.formation else 1} vehicles in its widest shape) + "
        f"[avoidance] margin_m ({a.margin_m:g} m): a narrower shape or fewer vehicles "
        "shrink it"
    )
