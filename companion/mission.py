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
"""

from __future__ import annotations

import math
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
from uavcore.geo import GeoPoint
from uavcore.schema import load_file, spec

_PAPER = PaperLeaderParams()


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
class MissionFile:
    """A complete mission file."""

    mission: MissionInfo
    origin: OriginSpec
    takeoff: TakeoffSpec
    reference: ReferenceSpec
    landing: LandingSpec = field(default_factory=LandingSpec)

    def __post_init__(self) -> None:
        if self.landing.handover_height_m >= self.takeoff.altitude_m:
            raise ValueError(
                f"landing.handover_height_m: must be below takeoff.altitude_m "
                f"({self.takeoff.altitude_m} m)"
            )


def load_mission(path: str | Path) -> MissionFile:
    """Load and validate a mission file; raises :class:`uavcore.schema.ConfigError`."""
    return load_file(MissionFile, path)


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
