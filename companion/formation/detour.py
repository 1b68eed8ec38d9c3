"""Obstacle detour for a troop in formation (paper Section IV-B, eqs 26-30, corrected).

Plan view only (the paper holds altitude constant during avoidance): points are
(north, east) [m] in the mission frame (``*_ne_m``). Arrays of shape (k, 3) NED are also
accepted; their down column passes through unchanged.

Geometry
--------
Rectangle obstacle ``north_min_m..north_max_m`` x ``east_min_m..east_max_m``:

- centre (eqs 26-27): ``n_c = (n_min + n_max)/2``, ``e_c = (e_min + e_max)/2``;
- circumscribed radius (eq 28): ``r_c = 0.5 sqrt((n_max - n_min)^2 + (e_max - e_min)^2)``;
- detour radius: ``R = r_c + s_d + extent`` with the safety distance ``s_d`` (paper: 20 m)
  and the formation's plan-view extent (:func:`~companion.formation.shapes.formation_extent_m`)
  so that every member, not only the leader, stays at least ``s_d`` from the rectangle.

Departure from the printed eqs 29-30
------------------------------------
As printed, ``x_n = x_c + (x - x_c) r_c / s_d`` scales *every* path point about the
centre by r_c/s_d: points far away move (the path is distorted everywhere), and when
r_c < s_d the path is pulled *towards* the obstacle, so nothing is guaranteed
(paper-notes.md, "Obstacle geometry"). The intent (Fig 11: a half-circle bypass, then
resume the original path) is implemented instead: a point closer than R to the centre is
pushed radially onto the circle of radius R,
``p_n = c + (p - c) R / |p - c|``, and points at or beyond R are unchanged. Since the
rectangle lies inside the disc of radius r_c, every detoured point is at least
``R - r_c = s_d + extent`` from the rectangle.

For a polyline (:func:`detour_path_ne_m`) a pure per-point radial push degenerates when
the path passes through (or very near) the centre: points before and after the centre
are thrown to opposite sides of the circle and the segment joining them crosses the
obstacle. So each run of consecutive points inside the circle is placed on the arc
between the run's entry and exit points on the circle, on the side of the chord where
the run lies (for a straight path not through the centre this is the same half-circle as
the radial push); points advance along the arc in proportion to their progress along the
entry-exit chord. A run whose chord passes through the centre goes round on the left of
the direction of travel (deterministic). The path is first resampled to at most
``max_step_m`` between points so that a sparse path (e.g. start and goal only) is
detoured too. Circles are applied one after the other; this is exact because
:func:`validate_mission` rejects overlapping detour circles (a point on one circle is
then outside every other).

Overlapping obstacles: rejected, not merged (simple and predictable). Two detour circles
that overlap (centre distance < R_i + R_j) raise ValueError naming both obstacle indices
and the numbers; the mission planner must then give one enclosing rectangle instead.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

DEFAULT_SAFETY_DISTANCE_M = 20.0
"""The paper's safety region radius s_d [m] (Section IV-B)."""

_CENTRE_TOL_M = 1e-9


@dataclass(frozen=True)
class RectangleObstacle:
    """Axis-aligned rectangle in plan view (mission frame north, east) [m]; min < max."""

    north_min_m: float
    north_max_m: float
    east_min_m: float
    east_max_m: float

    def __post_init__(self) -> None:
        vals = (self.north_min_m, self.north_max_m, self.east_min_m, self.east_max_m)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"obstacle bounds must be finite, got {vals}")
        if not (self.north_min_m < self.north_max_m and self.east_min_m < self.east_max_m):
            raise ValueError(
                f"obstacle needs north_min < north_max and east_min < east_max: {vals}"
            )

    @property
    def centre_ne_m(self) -> tuple[float, float]:
        """Centre (north, east) [m], eqs 26-27."""
        return (
            0.5 * (self.north_min_m + self.north_max_m),
            0.5 * (self.east_min_m + self.east_max_m),
        )

    @property
    def circumscribed_radius_m(self) -> float:
        """Radius r_c [m] of the circle through the four corners, eq 28."""
        return 0.5 * math.hypot(
            self.north_max_m - self.north_min_m, self.east_max_m - self.east_min_m
        )


@dataclass(frozen=True)
class DetourCircle:
    """Circle the path is pushed onto: centre (north, east) [m], radius R [m]."""

    centre_ne_m: tuple[float, float]
    radius_m: float
    obstacle_index: int = 0


def detour_circle(
    obstacle: RectangleObstacle,
    safety_distance_m: float = DEFAULT_SAFETY_DISTANCE_M,
    formation_extent_m: float = 0.0,
    obstacle_index: int = 0,
) -> DetourCircle:
    """Detour circle of ``obstacle``: R = r_c + safety_distance_m + formation_extent_m [m]."""
    if not (math.isfinite(safety_distance_m) and safety_distance_m >= 0.0):
        raise ValueError(f"safety_distance_m must be finite and >= 0, got {safety_distance_m}")
    if not (math.isfinite(formation_extent_m) and formation_extent_m >= 0.0):
        raise ValueError(f"formation_extent_m must be finite and >= 0, got {formation_extent_m}")
    return DetourCircle(
        centre_ne_m=obstacle.centre_ne_m,
        radius_m=obstacle.circumscribed_radius_m + safety_distance_m + formation_extent_m,
        obstacle_index=obstacle_index,
    )


def _as_points(points: ArrayLike) -> NDArray[np.float64]:
    p = np.array(points, dtype=float)
    if p.ndim == 1:
        p = p.reshape(1, -1)
    if p.ndim != 2 or p.shape[1] not in (2, 3) or p.shape[0] < 1:
        raise ValueError(
            f"points must have shape (k, 2) (north, east) or (k, 3) NED, got {p.shape}"
        )
    if not np.all(np.isfinite(p)):
        raise ValueError("points must be finite")
    return p


def detour_point_ne_m(point_ne_m: ArrayLike, circle: DetourCircle) -> NDArray[np.float64]:
    """Radial push of one point (2,) or (3,) [m] onto ``circle`` if inside (corrected eqs 29-30).

    A point exactly at the centre is pushed towards east (+e), an arbitrary fixed choice.
    Returns a new array of the input's shape.
    """
    p = np.array(point_ne_m, dtype=float)
    q = _as_points(p)[0]
    c = np.array(circle.centre_ne_m)
    v = q[:2] - c
    d = float(np.hypot(v[0], v[1]))
    if d >= circle.radius_m:
        return q.reshape(p.shape)
    u = v / d if d > _CENTRE_TOL_M else np.array([0.0, 1.0])
    out = q.copy()
    out[:2] = c + circle.radius_m * u
    return out.reshape(p.shape)


def densify_path(points: ArrayLike, max_step_m: float) -> NDArray[np.float64]:
    """Resample a polyline (k, 2|3) [m] so consecutive points are <= max_step_m apart.

    Original vertices are kept; points are added evenly on each segment (all columns
    interpolated linearly).
    """
    p = _as_points(points)
    if not (math.isfinite(max_step_m) and max_step_m > 0.0):
        raise ValueError(f"max_step_m must be finite and > 0, got {max_step_m}")
    out = [p[:1]]
    for a, b in itertools.pairwise(p):
        seg = float(np.linalg.norm(b[:2] - a[:2]))
        m = max(1, math.ceil(seg / max_step_m))
        t = np.arange(1, m + 1)[:, None] / m
        out.append(a + t * (b - a))
    return np.vstack(out)


def _segment_circle_entry(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], r: float
) -> NDArray[np.float64]:
    """Point on segment a->b (plan view) where it crosses the circle (a outside, b inside)."""
    d = b - a
    f = a - c
    aa = float(d @ d)
    bb = 2.0 * float(f @ d)
    cc = float(f @ f) - r * r
    disc = max(bb * bb - 4.0 * aa * cc, 0.0)
    t = (-bb - math.sqrt(disc)) / (2.0 * aa)
    t = min(max(t, 0.0), 1.0)
    return a + t * d


def _detour_one(p: NDArray[np.float64], circle: DetourCircle) -> NDArray[np.float64]:
    c = np.array(circle.centre_ne_m)
    r = circle.radius_m
    ne = p[:, :2]
    inside = np.hypot(ne[:, 0] - c[0], ne[:, 1] - c[1]) < r
    out = p.copy()
    k = p.shape[0]
    i = 0
    while i < k:
        if not inside[i]:
            i += 1
            continue
        j = i
        while j + 1 < k and inside[j + 1]:
            j += 1
        if i == 0 or j == k - 1:
            raise ValueError(
                f"path {'starts' if i == 0 else 'ends'} inside the detour circle of obstacle "
                f"{circle.obstacle_index} (centre {circle.centre_ne_m}, R = {r:.3f} m)"
            )
        entry = _segment_circle_entry(ne[i - 1], ne[i], c, r)
        exit_ = _segment_circle_entry(ne[j + 1], ne[j], c, r)
        chord = exit_ - entry
        chord_len2 = float(chord @ chord)
        a0 = math.atan2(entry[1] - c[1], entry[0] - c[0])
        a1 = math.atan2(exit_[1] - c[1], exit_[0] - c[0])
        # Which side to go round. cross(chord, v) = chord_n v_e - chord_e v_n is > 0 when v
        # is on the right of travel (north = 0 rad, east = +pi/2 rad for atan2(e, n)).
        # The run's own side wins; a run on the chord (a straight path) goes round on the
        # side away from the centre; a chord through the centre goes round on the left.
        rel = ne[i : j + 1] - entry
        side = float(np.sum(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]))
        if abs(side) <= 1e-9 * max(chord_len2, 1.0) * len(rel):
            centre_side = float(chord[0] * (c[1] - entry[1]) - chord[1] * (c[0] - entry[0]))
            tol = 1e-9 * max(chord_len2, 1.0)
            side = -centre_side if abs(centre_side) > tol else -1.0
        da = a1 - a0
        if side > 0.0:  # round on the right: the angle decreases
            while da > 0.0:
                da -= 2.0 * math.pi
        else:  # round on the left: the angle increases
            while da < 0.0:
                da += 2.0 * math.pi
        for m in range(i, j + 1):
            s = float((ne[m] - entry) @ chord) / chord_len2 if chord_len2 > 0.0 else 0.5
            s = min(max(s, 0.0), 1.0)
            ang = a0 + s * da
            out[m, 0] = c[0] + r * math.cos(ang)
            out[m, 1] = c[1] + r * math.sin(ang)
        i = j + 1
    return out


def detour_path_ne_m(
    points: ArrayLike,
    circles: DetourCircle | tuple[DetourCircle, ...] | list[DetourCircle],
    max_step_m: float | None = 1.0,
) -> NDArray[np.float64]:
    """Detour a polyline (k, 2) (north, east) or (k, 3) NED [m] round every circle.

    Resamples to ``max_step_m`` [m] first (None: keep the points as given; then a segment
    with both ends outside a circle is not detoured). Every output point is at least R
    from each circle's centre; points outside all circles are unchanged. Raises
    ValueError if the path starts or ends inside a circle. See the module docstring.
    """
    p = _as_points(points) if max_step_m is None else densify_path(points, max_step_m)
    cs = (circles,) if isinstance(circles, DetourCircle) else tuple(circles)
    for circle in cs:
        p = _detour_one(p, circle)
    return p


def path_clearance_m(points: ArrayLike, obstacle: RectangleObstacle) -> float:
    """Minimum plan-view distance [m] from the path's points (k, 2|3) to the rectangle.

    0 for a point on or inside the rectangle. Measured at the points (resample with
    :func:`densify_path` for a fine measure between them).
    """
    p = _as_points(points)
    dn = np.maximum.reduce(
        [obstacle.north_min_m - p[:, 0], np.zeros(len(p)), p[:, 0] - obstacle.north_max_m]
    )
    de = np.maximum.reduce(
        [obstacle.east_min_m - p[:, 1], np.zeros(len(p)), p[:, 1] - obstacle.east_max_m]
    )
    return float(np.min(np.hypot(dn, de)))


def validate_mission(
    start_ne_m: ArrayLike,
    goal_ne_m: ArrayLike,
    obstacles: tuple[RectangleObstacle, ...] | list[RectangleObstacle],
    safety_distance_m: float = DEFAULT_SAFETY_DISTANCE_M,
    formation_extent_m: float = 0.0,
) -> tuple[DetourCircle, ...]:
    """Check a mission against its obstacles and return their detour circles (in order).

    Raises ValueError naming the obstacle index and the numbers when the start or the goal
    (north, east) [m] is inside an obstacle's detour circle (distance < R), or when two
    detour circles overlap (centre distance < R_i + R_j; rejected, not merged).
    """
    start = _as_points(start_ne_m)[0, :2]
    goal = _as_points(goal_ne_m)[0, :2]
    circles = tuple(
        detour_circle(o, safety_distance_m, formation_extent_m, obstacle_index=k)
        for k, o in enumerate(obstacles)
    )
    for circle in circles:
        c = np.array(circle.centre_ne_m)
        for name, pt in (("start", start), ("goal", goal)):
            d = float(np.linalg.norm(pt - c))
            if d < circle.radius_m:
                raise ValueError(
                    f"mission {name} {pt.tolist()} is inside the detour circle of obstacle "
                    f"{circle.obstacle_index}: distance {d:.3f} m < R = {circle.radius_m:.3f} m "
                    f"(centre {list(circle.centre_ne_m)})"
                )
    for a in range(len(circles)):
        for b in range(a + 1, len(circles)):
            ca, cb = circles[a], circles[b]
            d = math.dist(ca.centre_ne_m, cb.centre_ne_m)
            if d < ca.radius_m + cb.radius_m:
                raise ValueError(
                    f"detour circles of obstacles {a} and {b} overlap: centre distance "
                    f"{d:.3f} m < R_{a} + R_{b} = {ca.radius_m:.3f} + {cb.radius_m:.3f} m; "
                    "no way round between them (give one enclosing obstacle instead)"
                )
    return circles
