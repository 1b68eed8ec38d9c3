"""Mission files (``configs/missions/*.toml``): origin, take-off, reference, landing.

A mission says where the mission frame is (its WGS84 origin; the frame is NED about
it, shared by every vehicle of a fleet), how high to take off, which reference to fly,
and how to land. Positions of the reference are offsets [m, NED] from the **take-off
point** (the start position at take-off height), so one mission flies from wherever the
vehicle stands. Loaded with :mod:`uavcore.schema`: a bad file is one ConfigError naming
the file, the dotted key, the value and what is allowed. Later issues add tables
(formation, obstacles) as new optional sections; unknown keys stay errors.

.. code-block:: toml

    [mission]   name, description
    [origin]    lat_deg, lon_deg, alt_amsl_m
    [takeoff]   altitude_m, climb_speed_m_s = 1.0, settle_s = 2.0, tolerance_m = 0.5
    [reference] kind = "paper" | "waypoints" | "hover", yaw_deg = 0.0
    [reference.paper]      optional overrides of PaperLeaderParams + hold_after_s
    [reference.waypoints]  points_m = [[n, e, d], ...], cruise_speed_m_s, max_accel_m_s2,
                           hold_after_s
    [reference.hover]      duration_s, offset_m = [n, e, d]
    [landing]   descent_speed_m_s = 0.5, handover_height_m = 1.0, tolerance_m = 0.5

Troop missions (docs/formation.md) add:

.. code-block:: toml

    [formation]   vehicles, shape, spacing_m, frame, custom_offsets_m, start_ne_m,
                  min_separation_m, separation_margin_m, leader_timeout_s, on_leader_loss,
                  leader_wait_s, transition_s, approach_speed_m_s, approach_distance_m,
                  far_peer_m, far_peer_every
    [[formation.events]]  t_s, shape, spacing_m     (shape changes at mission times)
    [[obstacle]]  name, north_min_m, north_max_m, east_min_m, east_max_m, height_m
                  (mission frame, as sitl-sim's world files)
    [avoidance]   safety_distance_m = 20, margin_m = 2, smooth_s = 2
    [criteria]    pass/fail thresholds of the mission report (CriteriaSpec)

In a troop mission the reference is flown in the mission frame: its positions are offsets
from the troop's start point ``(start_ne_m, -takeoff.altitude_m)``, not from each
vehicle's take-off point, so every member builds the same path (and the same obstacle
detour) from the file alone.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from companion.control.references import (
    HoverReference,
    LeaderStep,
    PaperLeaderParams,
    PaperLeaderReference,
    Reference,
    WaypointReference,
)
from companion.formation.far_peers import FAR_PEER_EXTRA_M
from companion.formation.shapes import SHAPES
from uavcore.geo import GeoPoint
from uavcore.obstacle import Obstacle
from uavcore.schema import ConfigError, build, read_toml, spec

_PAPER = PaperLeaderParams()

MAX_TROOP_VEHICLES = 64
"""Largest ``[formation] vehicles`` (and ``fleet run --vehicles``)."""


@dataclass(frozen=True)
class MissionInfo:
    """``[mission]``."""

    name: str = field(metadata=spec(doc="short mission name"))
    description: str = field(default="", metadata=spec(doc="what the mission flies"))


@dataclass(frozen=True)
class OriginSpec:
    """``[origin]``: the mission frame's origin (NED about it)."""

    lat_deg: float = field(metadata=spec(doc="latitude (WGS84)", unit="deg", ge=-90.0, le=90.0))
    lon_deg: float = field(metadata=spec(doc="longitude (WGS84)", unit="deg", ge=-180.0, le=180.0))
    alt_amsl_m: float = field(
        metadata=spec(doc="altitude AMSL of the origin", unit="m", ge=-500.0, le=9000.0)
    )

    def geo(self) -> GeoPoint:
        return GeoPoint(self.lat_deg, self.lon_deg, self.alt_amsl_m)


@dataclass(frozen=True)
class TakeoffSpec:
    """``[takeoff]``: climb under the companion's own position loop."""

    altitude_m: float = field(
        metadata=spec(doc="take-off height above the start point", unit="m", ge=1.0, le=120.0)
    )
    climb_speed_m_s: float = field(
        default=1.0, metadata=spec(doc="cruise climb speed", unit="m/s", gt=0.0, le=5.0)
    )
    settle_s: float = field(
        default=2.0, metadata=spec(doc="hold at the top before the mission", unit="s", ge=0.0)
    )
    tolerance_m: float = field(
        default=0.5, metadata=spec(doc="distance to the top point that ends it", unit="m", gt=0.0)
    )


@dataclass(frozen=True)
class StepSpec:
    """One ``[[reference.paper.steps]]`` entry."""

    t_s: float = field(metadata=spec(doc="start time of the step", unit="s", ge=0.0))
    axis: Literal["x", "y", "z"] = field(metadata=spec(doc="NED axis"))
    delta_m: float = field(metadata=spec(doc="size of the step", unit="m", ge=-100.0, le=100.0))


@dataclass(frozen=True)
class PaperSpec:
    """``[reference.paper]``: overrides of the paper's leader path (defaults: PaperLeaderParams)."""

    steps: tuple[StepSpec, ...] = field(
        default=tuple(StepSpec(s.t_s, s.axis, s.delta_m) for s in _PAPER.steps),
        metadata=spec(doc="steps in time order"),
    )
    step_time_s: float = field(
        default=_PAPER.step_time_s, metadata=spec(doc="step transition", unit="s", gt=0.0)
    )
    parabola_start_s: float = field(
        default=_PAPER.parabola_start_s, metadata=spec(doc="parabola start", unit="s", ge=0.0)
    )
    parabola_length_x_m: float = field(
        default=_PAPER.parabola_length_x_m,
        metadata=spec(doc="north length of the parabola", unit="m", gt=0.0),
    )
    parabola_speed_x_m_s: float = field(
        default=_PAPER.parabola_speed_x_m_s,
        metadata=spec(doc="north speed on the parabola", unit="m/s", gt=0.0, le=10.0),
    )
    parabola_ramp_s: float = field(
        default=_PAPER.parabola_ramp_s, metadata=spec(doc="speed ramp", unit="s", gt=0.0)
    )
    parabola_b: float = field(
        default=_PAPER.parabola_b, metadata=spec(doc="linear coefficient b", ge=-5.0, le=5.0)
    )
    parabola_a_per_m: float = field(
        default=_PAPER.parabola_a_per_m,
        metadata=spec(doc="quadratic coefficient a", unit="1/m", ge=-1.0, le=1.0),
    )
    hold_after_s: float = field(
        default=3.0, metadata=spec(doc="hold the end point before landing", unit="s", ge=0.0)
    )

    def __post_init__(self) -> None:
        self.params((0.0, 0.0, 0.0), 0.0)  # PaperLeaderParams' own checks, as config errors

    def params(self, start_ned_m: tuple[float, float, float], yaw_rad: float) -> PaperLeaderParams:
        """The path's parameters, starting at ``start_ned_m`` [m]."""
        return PaperLeaderParams(
            start_ned_m=start_ned_m,
            steps=tuple(LeaderStep(s.t_s, s.axis, s.delta_m) for s in self.steps),
            step_time_s=self.step_time_s,
            parabola_start_s=self.parabola_start_s,
            parabola_length_x_m=self.parabola_length_x_m,
            parabola_speed_x_m_s=self.parabola_speed_x_m_s,
            parabola_ramp_s=self.parabola_ramp_s,
            parabola_b=self.parabola_b,
            parabola_a_per_m=self.parabola_a_per_m,
            yaw_rad=yaw_rad,
        )


@dataclass(frozen=True)
class WaypointsSpec:
    """``[reference.waypoints]``: rest-to-rest legs through points (from the take-off point)."""

    points_m: tuple[tuple[float, ...], ...] = field(
        metadata=spec(doc="waypoints [north, east, down] from the take-off point", unit="m")
    )
    cruise_speed_m_s: float = field(
        default=2.0, metadata=spec(doc="cruise speed", unit="m/s", gt=0.0, le=15.0)
    )
    max_accel_m_s2: float = field(
        default=1.5, metadata=spec(doc="peak acceleration", unit="m/s^2", gt=0.0, le=8.0)
    )
    hold_after_s: float = field(
        default=3.0, metadata=spec(doc="hold the last point before landing", unit="s", ge=0.0)
    )

    def __post_init__(self) -> None:
        if not self.points_m:
            raise ValueError("points_m: need at least one waypoint")
        for p in self.points_m:
            if len(p) != 3 or not all(math.isfinite(x) and abs(x) <= 10_000.0 for x in p):
                raise ValueError(f"points_m: each point is [north, east, down] in m, got {p}")


@dataclass(frozen=True)
class HoverSpec:
    """``[reference.hover]``: hold a point (offset from the take-off point)."""

    duration_s: float = field(metadata=spec(doc="hover time", unit="s", gt=0.0, le=3600.0))
    offset_m: tuple[float, ...] = field(
        default=(0.0, 0.0, 0.0),
        metadata=spec(doc="[north, east, down] from the take-off point", unit="m", length=3),
    )


ReferenceKind = Literal["paper", "waypoints", "hover"]


@dataclass(frozen=True)
class ReferenceSpec:
    """``[reference]``: which reference the mission phase flies."""

    kind: ReferenceKind = field(metadata=spec(doc="paper, waypoints or hover"))
    yaw_deg: float = field(
        default=0.0, metadata=spec(doc="constant yaw", unit="deg", ge=-180.0, le=180.0)
    )
    paper: PaperSpec | None = field(default=None, metadata=spec(doc="paper path overrides"))
    waypoints: WaypointsSpec | None = field(default=None, metadata=spec(doc="waypoint legs"))
    hover: HoverSpec | None = field(default=None, metadata=spec(doc="hover point and time"))

    def __post_init__(self) -> None:
        for name in ("paper", "waypoints", "hover"):
            if name != self.kind and getattr(self, name) is not None:
                raise ValueError(f"{name}: this table is only allowed with kind = '{name}'")
        if self.kind == "waypoints" and self.waypoints is None:
            raise ValueError("waypoints: kind = 'waypoints' needs a [reference.waypoints] table")
        if self.kind == "hover" and self.hover is None:
            raise ValueError("hover: kind = 'hover' needs a [reference.hover] table")


@dataclass(frozen=True)
class LandingSpec:
    """``[landing]``: descend under the companion's loop, then the autopilot's LAND."""

    descent_speed_m_s: float = field(
        default=0.5, metadata=spec(doc="descent speed", unit="m/s", gt=0.0, le=3.0)
    )
    handover_height_m: float = field(
        default=1.0,
        metadata=spec(doc="height above the start point where LAND takes over", unit="m",
                      ge=0.3, le=20.0),
    )  # fmt: skip
    tolerance_m: float = field(
        default=0.5, metadata=spec(doc="distance to the handover point", unit="m", gt=0.0)
    )


@dataclass(frozen=True)
class FormationEventSpec:
    """One ``[[formation.events]]`` entry: change shape at a mission time."""

    t_s: float = field(metadata=spec(doc="mission time of the change", unit="s", ge=0.0))
    shape: str = field(metadata=spec(doc=f"new shape: one of {', '.join(SHAPES)}"))
    spacing_m: float = field(
        default=0.0, metadata=spec(doc="new spacing (0 = keep)", unit="m", ge=0.0, le=500.0)
    )

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"shape: '{self.shape}' is not one of {', '.join(SHAPES)}")


@dataclass(frozen=True)
class TroopSpec:
    """``[formation]``: the troop's shape and rules (docs/formation.md)."""

    vehicles: int = field(metadata=spec(doc="number of troop members", ge=1, le=MAX_TROOP_VEHICLES))
    shape: str = field(default="paper", metadata=spec(doc=f"one of {', '.join(SHAPES)}"))
    spacing_m: float = field(
        default=10.0, metadata=spec(doc="slot spacing", unit="m", gt=0.0, le=500.0)
    )
    frame: Literal["mission", "heading"] = field(
        default="mission", metadata=spec(doc="offsets fixed in NED or turning with the leader")
    )
    custom_offsets_m: tuple[tuple[float, ...], ...] = field(
        default=(), metadata=spec(doc="slot offsets [forward, right, down] for shape custom",
                                  unit="m"),
    )  # fmt: skip
    start_ne_m: tuple[float, ...] = field(
        default=(0.0, 0.0),
        metadata=spec(doc="the troop path starts above this point", unit="m", length=2),
    )
    min_separation_m: float = field(
        default=10.0, metadata=spec(doc="protected region between members", unit="m", gt=0.0)
    )
    separation_margin_m: float = field(
        default=3.0,
        metadata=spec(doc="the separation term acts from min_separation_m + this", unit="m",
                      gt=0.0, le=50.0),
    )  # fmt: skip
    leader_timeout_s: float = field(
        default=1.0, metadata=spec(doc="leader state older than this: leader lost", unit="s",
                                   gt=0.0, le=60.0),
    )  # fmt: skip
    on_leader_loss: Literal["hold", "land", "promote"] = field(
        default="promote", metadata=spec(doc="followers hold, land, or promote the next slot")
    )
    leader_wait_s: float = field(
        default=60.0,
        metadata=spec(doc="a follower waits this long for the leader to start", unit="s",
                      gt=0.0),
    )  # fmt: skip
    transition_s: float = field(
        default=8.0, metadata=spec(doc="duration of a shape change", unit="s", gt=0.0, le=120.0)
    )
    approach_speed_m_s: float = field(
        default=2.0,
        metadata=spec(doc="speed towards the slot when far from it", unit="m/s", gt=0.0,
                      le=10.0),
    )  # fmt: skip
    approach_distance_m: float = field(
        default=2.0,
        metadata=spec(doc="farther than this from the slot: approach mode", unit="m", gt=0.0),
    )
    far_peer_m: float = field(
        default=0.0,
        metadata=spec(doc="peers farther than this get every far_peer_every-th publish only "
                      "(0 = every publish to every peer; docs/swarm.md)", unit="m", ge=0.0,
                      le=10_000.0),
    )  # fmt: skip
    far_peer_every: int = field(
        default=5, metadata=spec(doc="publishes per far peer period", ge=2, le=100)
    )
    events: tuple[FormationEventSpec, ...] = field(
        default=(), metadata=spec(doc="shape changes at mission times")
    )

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"shape: '{self.shape}' is not one of {', '.join(SHAPES)}")
        uses_custom = self.shape == "custom" or any(e.shape == "custom" for e in self.events)
        if uses_custom and len(self.custom_offsets_m) != self.vehicles:
            raise ValueError(
                f"custom_offsets_m: shape 'custom' needs {self.vehicles} offsets (one per "
                f"vehicle, the first [0, 0, 0]), got {len(self.custom_offsets_m)}"
            )
        reach_m = self.min_separation_m + self.separation_margin_m + FAR_PEER_EXTRA_M
        if 0.0 < self.far_peer_m < reach_m:
            raise ValueError(
                f"far_peer_m: {self.far_peer_m:g} m is inside what the separation term and "
                f"the approach's steering act on; use 0 (off) or at least min_separation_m "
                f"+ separation_margin_m + {FAR_PEER_EXTRA_M:g} m = {reach_m:g} m"
            )
        times = [e.t_s for e in self.events]
        if times != sorted(times):
            raise ValueError("events: must be in time order")
        for a, b in itertools.pairwise(times):
            if b - a < self.transition_s:
                raise ValueError(
                    f"events: changes at {a:g} s and {b:g} s are closer than "
                    f"transition_s = {self.transition_s:g} s"
                )


ObstacleSpec = Obstacle
"""One ``[[obstacle]]``: a plan-view rectangle (mission frame) up to ``height_m``."""


def obstacle_label(k: int, o: ObstacleSpec) -> str:
    """The label of the mission's ``k``-th obstacle (0 first) in logs, plots and the
    report's metrics: its ``name``, else ``obstacle k``."""
    return o.name or f"obstacle {k}"


@dataclass(frozen=True)
class AvoidanceSpec:
    """``[avoidance]``: the safety region and the bypass (paper Section IV-B)."""

    safety_distance_m: float = field(
        default=20.0, metadata=spec(doc="clearance kept from every obstacle by every member",
                                    unit="m", ge=0.0, le=500.0),
    )  # fmt: skip
    margin_m: float = field(
        default=2.0, metadata=spec(doc="added to the detour radius for tracking errors",
                                   unit="m", ge=0.0, le=100.0),
    )  # fmt: skip
    smooth_s: float = field(
        default=2.0, metadata=spec(doc="rounding of the bypass corners", unit="s", ge=0.0,
                                   le=20.0),
    )  # fmt: skip


@dataclass(frozen=True)
class CriteriaSpec:
    """``[criteria]``: pass/fail thresholds of the mission report (``fleet report``).

    A threshold left out (or 0 where 0 means "not checked") is not checked, except those
    with a default. Separation errors are per axis (X, Y) of each follower's offset from
    the leader against its slot; "converged" is the first time after which the error
    stays within ``separation_error_max_m`` to the end of the mission phase.
    """

    separation_error_max_m: float = field(
        default=0.5, metadata=spec(doc="steady separation error per axis", unit="m", gt=0.0)
    )
    convergence_time_max_s: float = field(
        default=30.0, metadata=spec(doc="time to converge into the separation band", unit="s",
                                    gt=0.0),
    )  # fmt: skip
    velocity_error_max_m_s: float = field(
        default=0.0, metadata=spec(doc="RMS follower-leader horizontal velocity difference "
                                   "after convergence (0 = not checked)", unit="m/s", ge=0.0),
    )  # fmt: skip
    tracking_rmse_max_m: float = field(
        default=0.0, metadata=spec(doc="leader's 3-D tracking RMSE in the mission phase "
                                   "(0 = not checked)", unit="m", ge=0.0),
    )  # fmt: skip
    min_clearance_m: float = field(
        default=-1.0, metadata=spec(doc="smallest clearance from any obstacle (-1 = the "
                                    "[avoidance] safety distance)", unit="m", ge=-1.0),
    )  # fmt: skip
    min_distance_m: float = field(
        default=-1.0, metadata=spec(doc="smallest inter-vehicle distance airborne (-1 = "
                                    "[formation] min_separation_m)", unit="m", ge=-1.0),
    )  # fmt: skip
    collisions_max: int = field(default=0, metadata=spec(doc="contacts the SITL may report", ge=0))
    real_time_factor_min: float = field(
        default=0.0, metadata=spec(doc="simulated / wall time (0 = not checked)", ge=0.0)
    )


@dataclass(frozen=True)
class MissionFile:
    """A complete mission file."""

    mission: MissionInfo
    origin: OriginSpec
    takeoff: TakeoffSpec
    reference: ReferenceSpec
    landing: LandingSpec = field(default_factory=LandingSpec)
    formation: TroopSpec | None = field(default=None, metadata=spec(doc="troop missions"))
    obstacle: tuple[ObstacleSpec, ...] = field(
        default=(), metadata=spec(doc="obstacles (need a [formation] table)")
    )
    avoidance: AvoidanceSpec = field(default_factory=AvoidanceSpec)
    criteria: CriteriaSpec = field(default_factory=CriteriaSpec)

    def __post_init__(self) -> None:
        if self.landing.handover_height_m >= self.takeoff.altitude_m:
            raise ValueError(
                f"landing.handover_height_m: must be below takeoff.altitude_m "
                f"({self.takeoff.altitude_m} m)"
            )
        if self.obstacle and self.formation is None:
            raise ValueError(
                "obstacle: obstacles need a [formation] table (the troop path is flown in "
                "the mission frame; a single vehicle is a troop of vehicles = 1)"
            )
        names = [obstacle_label(k, o) for k, o in enumerate(self.obstacle)]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:  # the report keys each obstacle's clearance by its name
            raise ValueError(
                f"obstacle: the name {twice[0]!r} is given to {names.count(twice[0])} "
                "obstacles; every [[obstacle]] needs its own name (the report checks each "
                "one's clearance under it)"
            )

    @property
    def troop_anchor_ned_m(self) -> tuple[float, float, float]:
        """Start of the troop path [m]: ``(start_ne_m, -takeoff.altitude_m)``."""
        assert self.formation is not None
        n, e = self.formation.start_ne_m
        return (float(n), float(e), -self.takeoff.altitude_m)


def load_mission(path: str | Path) -> MissionFile:
    """Load and validate a mission file; raises :class:`uavcore.schema.ConfigError`.

    A troop mission is also planned (:func:`companion.formation.plan.troop_plan`): shapes
    inside the protected region, obstacles over the start or the goal, and obstacles with
    no way between them are rejected here, before any vehicle takes off.
    """
    table = read_toml(path)
    if {"vehicle", "autopilot"} <= set(table):  # not mission keys: a common mix-up
        why = "is a companion config ([vehicle], [autopilot]), not a mission (configs/missions/)"
        raise ConfigError(path, "", None, why)
    return _planned(build(MissionFile, table, path), path)


def load_mission_text(text: str, source: str | Path) -> MissionFile:
    """:func:`load_mission` of the TOML ``text``; ``source`` names it in errors (the file
    it will be written to, or where it came from)."""
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "", None, f"not valid TOML ({exc})") from None
    return _planned(build(MissionFile, table, source), source)


def _planned(m: MissionFile, source: str | Path) -> MissionFile:
    """``m``, after the troop planner accepted it (ConfigError naming ``source`` if not)."""
    if m.formation is not None:
        from companion.formation.plan import troop_plan  # the planner imports this module

        troop_plan(m, source=source)
    return m


def build_reference(
    m: MissionFile, anchor_ned_m: tuple[float, float, float]
) -> tuple[Reference, float]:
    """The mission-phase reference in the mission frame and its duration [s].

    ``anchor_ned_m`` is the take-off point [m] in the mission frame; the reference's
    positions are offsets from it.
    """
    r = m.reference
    yaw = math.radians(r.yaw_deg)
    a = np.asarray(anchor_ned_m, dtype=float)
    if r.kind == "paper":
        paper = r.paper or PaperSpec()
        p = paper.params((float(a[0]), float(a[1]), float(a[2])), yaw)
        return PaperLeaderReference(p), p.end_time_s + paper.hold_after_s
    if r.kind == "waypoints":
        assert r.waypoints is not None
        w = r.waypoints
        pts = tuple(tuple(float(x) for x in a + np.asarray(pt, dtype=float)) for pt in w.points_m)
        pts = ((float(a[0]), float(a[1]), float(a[2])), *pts)
        ref = WaypointReference(pts, w.cruise_speed_m_s, w.max_accel_m_s2, yaw)  # type: ignore[arg-type]
        return ref, ref.duration_s + w.hold_after_s
    assert r.hover is not None
    h = r.hover
    pos = a + np.asarray(h.offset_m, dtype=float)
    return HoverReference((float(pos[0]), float(pos[1]), float(pos[2])), yaw), h.duration_s
