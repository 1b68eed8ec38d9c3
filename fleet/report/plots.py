"""The report's figures (PNG, 150 dpi): the paper's Figs 2-10, 13-14 and two safety plots.

Conventions: time axes are **mission time** [s] (0 = the leader's first mission tick,
take-off negative); X = north, Y = east, altitude = -down (mission frame NED). Plan views
put north on the horizontal axis (the paper's X) and east on the vertical axis (its Y),
equal scale. The *safety region* drawn round an obstacle is the set of points within the
safety distance s_d of the rectangle (the rectangle grown by s_d, rounded corners): what
every member must stay out of. Detour circles (radius r_c + s_d + extent + margin) are
dashed.

Fleets of more than ``MANY_MEMBERS`` members: a legend naming every member would cover
the plot, and ten colours repeat. Member lines then take one colour each from a
sequential map, read on a colour bar ("member"); the legend keeps the line styles and
the leader; pair distances are drawn thin and grey, under their minimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from companion.formation.detour import RectangleObstacle
from fleet.report.flight import Flight, FloatArray
from fleet.report.logs import RunFolder
from fleet.report.metrics import clearance_series_m, pair_distances_m

DPI = 150
REF_DT_S = 0.1
"""Sampling of the planned troop path for the plots [s]."""
MIN_SPAN_M = 2.0
"""Figs 2-4 show at least this much of their axis [m] (a hover's constant X drew 1e-10 m
of rounding noise as a full-height square wave)."""
MANY_MEMBERS = 10
"""Above this many members no member is named in a legend (module docstring)."""
MANY_PAIRS = 15
"""Above this many pairs the distance figure names no pair."""
_MEMBER_CMAP = "viridis"


@dataclass(frozen=True)
class FigureFile:
    """A written figure: file, title (naming the paper figure) and a caption (how to read it)."""

    path: Path
    title: str
    caption: str


@dataclass(frozen=True)
class _Ref:
    """The planned troop path P(t) sampled in mission time."""

    t_s: FloatArray
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray


def _colour(k: int) -> Any:
    return plt.get_cmap("tab10")(k % 10)


def _many(flight: Flight) -> bool:
    return len(flight.members) > MANY_MEMBERS


def _member_colour(i: int, flight: Flight) -> Any:
    """Member index ``i``'s colour: tab10, or the sequential map for a large fleet."""
    if not _many(flight):
        return _colour(i)
    return plt.get_cmap(_MEMBER_CMAP)(i / max(len(flight.members) - 1, 1))


def _member_label(run: RunFolder, i: int, flight: Flight) -> str | None:
    """Member ``i``'s legend label; for a large fleet only the leader's (module doc)."""
    if _many(flight) and i != _main_leader(flight):
        return None
    return _name(run, i, flight)


def _member_colourbar(
    fig: Figure, ax: Any, run: RunFolder, flight: Flight, pad: float = 0.02
) -> None:
    """A large fleet's colour bar: which colour is which member (nothing otherwise);
    ``pad``: its gap from the axes (fraction of their width; 3-D axes need more)."""
    if not _many(flight):
        return
    n = len(flight.members)
    cmap = plt.get_cmap(_MEMBER_CMAP, n)
    mappable = ScalarMappable(norm=BoundaryNorm(np.arange(n + 1) - 0.5, n), cmap=cmap)
    step = max(1, math.ceil(n / 12))
    ticks = list(range(0, n, step))
    bar = fig.colorbar(mappable, ax=ax, ticks=ticks, shrink=0.8, pad=pad)
    bar.ax.set_yticklabels([str(run.members[i].member) for i in ticks])
    bar.set_label("member")


def _name(run: RunFolder, i: int, flight: Flight) -> str:
    m = run.members[i].member
    led = np.any(flight.leader == i) or not np.any(flight.leader >= 0)
    return f"member {m}" + (" (leader)" if led and i == _main_leader(flight) else "")


def _main_leader(flight: Flight) -> int:
    lead = flight.leader[flight.leader >= 0]
    return int(np.bincount(lead).argmax()) if len(lead) else flight.initial_leader


def _reference(run: RunFolder) -> _Ref | None:
    if run.plan is None:
        return None
    ref = run.plan.path.reference
    t = np.arange(0.0, run.plan.path.duration_s + REF_DT_S, REF_DT_S)
    samples = [ref.sample(float(x)) for x in t]
    return _Ref(
        t, np.array([s.pos_ned_m for s in samples]), np.array([s.vel_ned_m_s for s in samples])
    )


def _bypass_windows(run: RunFolder, ref: _Ref | None) -> list[tuple[float, float]]:
    """Mission-time intervals [s] where the planned path runs on a detour circle."""
    if ref is None or run.plan is None or not run.plan.path.circles:
        return []
    on = np.zeros(len(ref.t_s), dtype=bool)
    for c in run.plan.path.circles:
        d = np.hypot(ref.pos_ned_m[:, 0] - c.centre_ne_m[0], ref.pos_ned_m[:, 1] - c.centre_ne_m[1])
        on |= d <= c.radius_m + 0.5
    out: list[tuple[float, float]] = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        out.append((float(ref.t_s[a]), float(ref.t_s[b - 1])))
    return out


def _shade(ax: Axes, windows: list[tuple[float, float]], colour: str, label: str) -> None:
    for k, (a, b) in enumerate(windows):
        ax.axvspan(a, b, color=colour, alpha=0.15, lw=0, label=label if k == 0 else None)


def _save(fig: Figure, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _finish(
    fig: Figure,
    ax: Axes,
    path: Path,
    title: str,
    xlabel: str,
    ylabel: str,
    caption: str,
    legend_outside: bool = False,
) -> FigureFile:
    """Labels, title, grid and legend (right of the axes with ``legend_outside``) of a
    2-D figure; save it; its FigureFile."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if legend_outside:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    else:
        ax.legend(loc="best", fontsize=8)
    _save(fig, path)
    return FigureFile(path, title, caption)


def _leader_series(flight: Flight, axis: int) -> FloatArray:
    k = len(flight.t_s)
    li = np.maximum(flight.leader, 0)
    v = np.stack([m.pos_ned_m[:, axis] for m in flight.members])[li, np.arange(k)]
    return np.where(flight.leader >= 0, v, np.nan)


def _leader_axes(run: RunFolder, flight: Flight, ref: _Ref | None, out: Path) -> list[FigureFile]:
    files = []
    specs = [
        (0, 2, "X (north)", "X north [m]", 1.0),
        (1, 3, "Y (east)", "Y east [m]", 1.0),
        (2, 4, "Z (altitude)", "altitude Z = -down [m]", -1.0),
    ]
    mission = flight.leader >= 0
    tm = flight.mission_t_s
    handovers = tm[1:][
        (np.diff(flight.leader) != 0) & (flight.leader[1:] >= 0) & (flight.leader[:-1] >= 0)
    ]
    for axis, fig_no, what, ylabel, sign in specs:
        fig, ax = plt.subplots(figsize=(8, 4))
        if ref is not None:
            ax.plot(
                ref.t_s,
                sign * ref.pos_ned_m[:, axis],
                "k--",
                lw=1.0,
                zorder=3,
                label="troop path P(t) (reference)",
            )
        y = _leader_series(flight, axis)
        ax.plot(tm[mission], sign * y[mission], color=_colour(0), lw=2.2, label="leader (flown)")
        for k, t in enumerate(handovers):
            ax.axvline(t, color="r", ls=":", label="leader change" if k == 0 else None)
        lo, hi = ax.get_ylim()
        if hi - lo < MIN_SPAN_M:  # a hover: rounding noise must not fill the axis
            mid = 0.5 * (lo + hi)
            ax.set_ylim(mid - 0.5 * MIN_SPAN_M, mid + 0.5 * MIN_SPAN_M)
        name = f"fig{fig_no:02d}_leader_{'xyz'[axis]}.png"
        note = " Z is the altitude, -down in the NED mission frame." if axis == 2 else ""
        files.append(
            _finish(
                fig, ax, out / name, f"Fig {fig_no}: leader {what} against the reference",
                "mission time [s]", ylabel,
                f"The leader's {what} position (solid) and the planned troop path "
                f"(dashed) over mission time.{note} The paper shows the leader "
                "following the step inputs, then the parabolic path, with a small "
                "lag at the steps; the two curves should overlap except for that "
                "lag.",
            )
        )  # fmt: skip
    return files


def _safety_polygon(o: RectangleObstacle, sd: float, n: int = 16) -> FloatArray:
    """The rectangle grown by ``sd`` [m] (rounded corners) as (north, east) vertices."""
    pts = []
    corners = [
        (o.north_max_m, o.east_max_m, 0.0),
        (o.north_min_m, o.east_max_m, 90.0),
        (o.north_min_m, o.east_min_m, 180.0),
        (o.north_max_m, o.east_min_m, 270.0),
    ]
    for cn, ce, a0 in corners:
        for a in np.radians(np.linspace(a0, a0 + 90.0, n)):
            pts.append((cn + sd * math.cos(a), ce + sd * math.sin(a)))
    return np.array(pts)


def _obstacle_label(ax: Axes, o: RectangleObstacle, name: str) -> None:
    """The obstacle's name just above its rectangle (east is up in the plan view): a
    label inside a small box would overflow it."""
    ax.annotate(
        name,
        (0.5 * (o.north_min_m + o.north_max_m), o.east_max_m),
        xytext=(0.0, 3.0),
        textcoords="offset points",
        ha="center",
        va="bottom",
        color="k",
        fontsize=7,
        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        zorder=5,
    )


def _obstacles_2d(ax: Axes, run: RunFolder) -> None:
    plan = run.plan
    if plan is None:
        return
    sd = plan.safety_distance_m
    for k, (o, name) in enumerate(zip(plan.obstacles, plan.obstacle_names, strict=True)):
        first = k == 0
        poly = _safety_polygon(o, sd)
        ax.add_patch(
            Polygon(
                poly,
                closed=True,
                fc="orange",
                alpha=0.15,
                ec="orange",
                label=f"safety region (obstacle + s_d = {sd:g} m)" if first else None,
            )
        )
        ax.add_patch(
            Rectangle(
                (o.north_min_m, o.east_min_m),
                o.north_max_m - o.north_min_m,
                o.east_max_m - o.east_min_m,
                fc="0.35",
                ec="k",
                label="obstacle" if first else None,
            )
        )
        _obstacle_label(ax, o, name)
    for k, c in enumerate(plan.path.circles):
        ax.add_patch(
            Circle(
                c.centre_ne_m,
                c.radius_m,
                fill=False,
                ls="--",
                ec="tab:red",
                label="detour circle" if k == 0 else None,
            )
        )


def _paths_2d(run: RunFolder, flight: Flight, ref: _Ref | None, out: Path) -> FigureFile:
    s = flight.safety
    fig, ax = plt.subplots(figsize=(10, 6))
    _obstacles_2d(ax, run)
    if ref is not None:
        ax.plot(ref.pos_ned_m[:, 0], ref.pos_ned_m[:, 1], "k:", lw=1.2, label="troop path P(t)")
    for i in range(len(s.pos_ned_m)):
        p = np.where(s.airborne[i][:, None], s.pos_ned_m[i], np.nan)
        c = _member_colour(i, flight)
        ax.plot(p[:, 0], p[:, 1], color=c, lw=1.3, label=_member_label(run, i, flight))
        good = np.flatnonzero(s.airborne[i])
        if len(good):
            ax.plot(*p[good[0], :2], "o", color=c, ms=5)
            ax.plot(*p[good[-1], :2], "x", color=c, ms=6)
    _formation_snapshots(ax, flight)
    ax.set_aspect("equal", adjustable="datalim")
    _member_colourbar(fig, ax, run, flight)
    return _finish(
        fig, ax, out / "fig05_paths_2d.png",
        "Fig 5 (and Fig 13 in plan view): troop paths in 2-D", "X north [m]", "Y east [m]",
        "Plan view, north on the horizontal axis (the paper's X) and east vertical "
        "(Y), equal scale; o marks take-off, x landing, grey triangles the troop "
        "every 20 s of mission time. Obstacles are filled, their safety regions "
        "(points within s_d of the rectangle) shaded and the detour circles "
        "dashed. The paper's troop follows the path in formation and bypasses "
        "each obstacle on a half circle, every member outside the safety regions.",
    )  # fmt: skip


def _formation_snapshots(ax: Axes, flight: Flight, every_s: float = 20.0) -> None:
    s = flight.safety
    if len(s.pos_ned_m) < 3:
        return
    tm = s.mission_t_s
    lead = flight.leader >= 0
    if not np.any(lead):
        return
    end = float(flight.mission_t_s[lead][-1])
    for k, t in enumerate(np.arange(0.0, end, every_s)):
        j = int(np.argmin(np.abs(tm - t)))
        if not np.all(s.airborne[:, j]):
            continue
        p = s.pos_ned_m[:, j, :2]
        label = "troop every 20 s" if k == 0 else None
        if _many(flight):  # a polygon through many members in their order is a zigzag
            ax.plot(p[:, 0], p[:, 1], "^", color="0.5", ms=3, label=label)
            continue
        ax.add_patch(Polygon(p, closed=True, fill=False, ec="0.5", lw=0.8, label=label))


def _box(o: RectangleObstacle, top_m: float) -> list[list[tuple[float, float, float]]]:
    n0, n1, e0, e1 = o.north_min_m, o.north_max_m, o.east_min_m, o.east_max_m
    c = [(n0, e0), (n1, e0), (n1, e1), (n0, e1)]
    faces = [[(n, e, 0.0) for n, e in c], [(n, e, top_m) for n, e in c]]
    for a, b in zip(c, c[1:] + c[:1], strict=True):
        faces.append(
            [(a[0], a[1], 0.0), (b[0], b[1], 0.0), (b[0], b[1], top_m), (a[0], a[1], top_m)]
        )
    return faces


def _box_aspect_3d(ax: Any) -> None:
    """Equal north and east scale; altitude stretched to 40 % of the larger plan range."""
    (x0, x1), (y0, y1) = ax.get_xlim3d(), ax.get_ylim3d()
    dx, dy = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
    ax.set_box_aspect((dx, dy, 0.4 * max(dx, dy)))


def _paths_3d(run: RunFolder, flight: Flight, ref: _Ref | None, out: Path) -> FigureFile:
    s = flight.safety
    fig = plt.figure(figsize=(9, 7))
    ax: Any = fig.add_subplot(projection="3d")
    if run.plan is not None:
        for o, spec in zip(run.plan.obstacles, run.mission.obstacle, strict=True):
            ax.add_collection3d(
                Poly3DCollection(
                    _box(o, min(spec.height_m, 200.0)), fc="0.4", ec="k", alpha=0.35, lw=0.5
                )
            )
        if ref is not None and len(ref.pos_ned_m):
            z = float(-np.median(ref.pos_ned_m[:, 2]))
            a = np.linspace(0.0, 2 * math.pi, 120)
            for k, c in enumerate(run.plan.path.circles):
                ax.plot(
                    c.centre_ne_m[0] + c.radius_m * np.cos(a),
                    c.centre_ne_m[1] + c.radius_m * np.sin(a),
                    z,
                    "--",
                    color="tab:red",
                    lw=0.8,
                    label="detour circle" if k == 0 else None,
                )
    if ref is not None:
        ax.plot(
            ref.pos_ned_m[:, 0],
            ref.pos_ned_m[:, 1],
            -ref.pos_ned_m[:, 2],
            "k:",
            lw=1.0,
            label="troop path P(t)",
        )
    for i in range(len(s.pos_ned_m)):
        p = np.where(s.airborne[i][:, None], s.pos_ned_m[i], np.nan)
        ax.plot(p[:, 0], p[:, 1], -p[:, 2], color=_member_colour(i, flight), lw=1.2,
                label=_member_label(run, i, flight))  # fmt: skip
    if run.plan is not None and run.plan.obstacles:
        ax.plot([], [], "s", color="0.4", alpha=0.6, label="obstacle (up to its height)")
    _box_aspect_3d(ax)
    ax.set_xlabel("X north [m]")
    ax.set_ylabel("Y east [m]")
    ax.set_zlabel("altitude -down [m]")
    has_obs = run.plan is not None and bool(run.plan.obstacles)
    title = "Fig 6 / Fig 13: troop paths in 3-D" if has_obs else "Fig 6: troop paths in 3-D"
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    _member_colourbar(fig, ax, run, flight, pad=0.12)
    path = out / "fig06_paths_3d.png"
    _save(fig, path)
    return FigureFile(
        path,
        title,
        "The members' flown paths in 3-D (X north, Y east, altitude = -down), with "
        "the obstacles as boxes up to their height and the detour circles dashed at "
        "the path's altitude. The paper (Figs 6 and 13) shows the troop climbing to "
        "the path and keeping its triangle while it flies round the obstacles at "
        "constant altitude.",
    )


def _separation(
    run: RunFolder, flight: Flight, band_m: float, metrics: dict[str, Any], out: Path
) -> list[FigureFile]:
    files = []
    tm = flight.mission_t_s
    k = len(tm)
    li = np.maximum(flight.leader, 0)
    lpos = np.stack([m.pos_ned_m for m in flight.members])[li, np.arange(k)]
    many = _many(flight)
    for axis, fig_no, what in ((0, 7, "X (north)"), (1, 8, "Y (east)")):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for i, m in enumerate(flight.members):
            follow = np.isfinite(flight.desired_ned_m[i][:, axis])
            if not np.any(follow):
                continue
            sep = np.where(follow, m.pos_ned_m[:, axis] - lpos[:, axis], np.nan)
            des = flight.desired_ned_m[i][:, axis]
            c = _member_colour(i, flight)
            ax.plot(tm, sep, color=c, lw=1.3, label=None if many else f"member {m.member} - leader")
            ax.plot(tm, des, color=c, ls="--", lw=1.0,
                    label=None if many else f"member {m.member} desired (slot offset)")  # fmt: skip
            ax.fill_between(tm, des - band_m, des + band_m, color=c, alpha=0.15, lw=0,
                            label=None if many else f"desired ± {band_m:g} m")  # fmt: skip
        if many:  # the line styles, once: the colour bar tells the members apart
            ax.plot([], [], color="0.3", lw=1.3, label="member - leader")
            ax.plot([], [], color="0.3", ls="--", lw=1.0, label="desired (slot offset)")
            ax.fill_between([], [], [], color="0.3", alpha=0.15, lw=0,
                            label=f"desired ± {band_m:g} m")  # fmt: skip
            _member_colourbar(fig, ax, run, flight)
        for i, m in enumerate(flight.members):
            c = _member_colour(i, flight)
            conv = metrics["followers"].get(f"member{m.member}", {}).get("convergence_time_s")
            if conv is not None:
                ax.axvline(conv, color=c, ls=":", lw=1.0)
        _shade(ax, flight.transitions_s, "tab:purple", "shape change (skipped)")
        name = f"fig{fig_no:02d}_separation_{'xy'[axis]}.png"
        files.append(
            _finish(
                fig, ax, out / name, f"Fig {fig_no}: leader-follower separation in {what}",
                "mission time [s]", f"separation in {what} [m]",
                f"Each follower's position minus the leader's in {what} (solid), "
                "its slot offset (dashed, 10 m in magnitude for the paper's "
                f"troop) and the ± {band_m:g} m band of "
                "criteria.separation_error_max_m; dotted verticals mark the "
                "convergence times. The paper shows both followers converging "
                "to the 10 m separation and keeping it.",
            )
        )  # fmt: skip
    return files


def _velocities(run: RunFolder, flight: Flight, ref: _Ref | None, out: Path) -> list[FigureFile]:
    files = []
    tm = flight.mission_t_s
    bypass = _bypass_windows(run, ref)
    air = flight.safety
    for axis, fig_no, what in ((0, 9, "Vx (north)"), (1, 10, "Vy (east)")):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        _shade(ax, bypass, "tab:orange", "path on a detour circle")
        if ref is not None:
            ax.plot(
                ref.t_s,
                ref.vel_ned_m_s[:, axis],
                "k--",
                lw=0.9,
                zorder=3,
                label="troop path velocity",
            )
        for i, m in enumerate(flight.members):
            up = np.interp(flight.t_s, air.t_s, air.airborne[i].astype(float)) > 0.5
            v = np.where(up, m.vel_ned_m_s[:, axis], np.nan)
            ax.plot(tm, v, color=_member_colour(i, flight), lw=1.1,
                    label=_member_label(run, i, flight))  # fmt: skip
        _member_colourbar(fig, ax, run, flight)
        name = f"fig{fig_no:02d}_velocity_{'xy'[axis]}.png"
        files.append(
            _finish(
                fig, ax, out / name, f"Fig {fig_no} (and Fig 14): velocity {what} of every member",
                "mission time [s]", f"{what} [m/s]",
                f"Every member's {what} over the airborne flight, with the planned "
                "path's velocity dashed and the obstacle bypasses shaded. The "
                "paper shows the followers' velocities converging to the leader's "
                "(Figs 9-10) and settling back after each bypass (Fig 14).",
            )
        )  # fmt: skip
    return files


def _distance(
    run: RunFolder, flight: Flight, limit_m: float | None, out: Path
) -> FigureFile | None:
    s = flight.safety
    pairs = pair_distances_m(s.pos_ned_m, s.airborne)
    if not pairs:
        return None
    fig, ax = plt.subplots(figsize=(8, 4.5))
    stack = np.stack(list(pairs.values()))
    with np.errstate(all="ignore"):
        low = np.where(
            np.all(np.isnan(stack), axis=0),
            np.nan,
            np.nanmin(np.where(np.isnan(stack), np.inf, stack), axis=0),
        )
    if len(pairs) > MANY_PAIRS:  # thin and grey: the minimum is what the figure is for
        for k, d in enumerate(pairs.values()):
            ax.plot(s.mission_t_s, d, color="0.6", lw=0.5, alpha=0.35,
                    label=f"each pair ({len(pairs)})" if k == 0 else None)  # fmt: skip
    else:
        for (i, j), d in pairs.items():
            ax.plot(
                s.mission_t_s,
                d,
                lw=0.8,
                alpha=0.6,
                label=f"members {run.members[i].member}-{run.members[j].member}",
            )
    ax.plot(s.mission_t_s, low, "k", lw=1.5, label="minimum over pairs")
    if limit_m is not None:
        ax.axhline(limit_m, color="r", ls="--", label=f"protected region {limit_m:g} m")
    ax.set_ylim(bottom=0.0)
    return _finish(
        fig, ax, out / "min_distance.png", "Minimum inter-vehicle distance (protected region)",
        "mission time [s]", "inter-vehicle distance (3-D) [m]",
        f"3-D distance between every pair of members while both are airborne "
        f"({s.source}); the black curve is the smallest. It must stay above the "
        "red protected-region line (the paper's 10 m between followers and "
        "leader).",
    )  # fmt: skip


def _clearance(
    run: RunFolder, flight: Flight, metrics: dict[str, Any], limit_m: float, out: Path
) -> FigureFile | None:
    plan = run.plan
    if plan is None or not plan.obstacles:
        return None
    s = flight.safety
    fig, ax = plt.subplots(figsize=(11, 4.5))
    lead = flight.mission_t_s[flight.leader >= 0]
    if len(lead) and np.any(np.isfinite(s.mission_t_s)):
        t0, t1 = float(np.nanmin(s.mission_t_s)), float(np.nanmax(s.mission_t_s))
        _shade(ax, [(t0, float(lead[0])), (float(lead[-1]), t1)], "0.6",
               "take-off / landing (airborne samples count)")  # fmt: skip
    for k, (o, name) in enumerate(zip(plan.obstacles, plan.obstacle_names, strict=True)):
        per, closest = clearance_series_m(s.pos_ned_m, s.airborne, o)
        c = _colour(k)
        for i, row in enumerate(per):
            ax.plot(s.mission_t_s, row, color=c, lw=0.7, alpha=0.45,
                    label=f"{name}: each member" if i == 0 else None)  # fmt: skip
        ax.plot(s.mission_t_s, closest, color=c, lw=1.6,
                label=f"{name}: closest member (all airborne)")  # fmt: skip
        v = metrics.get("min_clearance_m", {}).get(name)
        t = metrics.get("min_clearance_t_s", {}).get(name)
        if v is not None and t is not None:
            ax.plot(t, v, "v", color=c, ms=7, mec="k",
                    label=f"{name}: minimum {v:.1f} m (metrics.json)")  # fmt: skip
    ax.axhline(limit_m, color="r", ls="--", label=f"safety distance {limit_m:g} m")
    ax.set_ylim(0.0, max(4.0 * limit_m, 10.0))
    return _finish(
        fig, ax, out / "clearance.png", "Clearance from each obstacle (safety region)",
        "mission time [s]", "plan-view clearance [m]",
        "Plan-view distance from each obstacle's rectangle to every airborne member "
        "(thin), to the closest one while all are airborne (bold), and the minimum "
        "the report checks (triangle; over every member's airborne flight, take-off "
        "and landing included, grey). The bold curve stops at the first landing: "
        "after it the closest member changes as members touch down, a step that is "
        "no change of distance. Axis cut at four times the safety distance. It must "
        "stay above the red line: the paper's 20 m safety region, kept by every "
        "member during the bypass.",
        legend_outside=True,
    )  # fmt: skip


def write_figures(
    run: RunFolder, flight: Flight, metrics: dict[str, Any], limits: dict[str, Any], out: Path
) -> list[FigureFile]:
    """Write every figure into ``out``; ``limits`` are the resolved thresholds
    (:func:`fleet.report.checks.thresholds`)."""
    out.mkdir(parents=True, exist_ok=True)
    ref = _reference(run)
    files = _leader_axes(run, flight, ref, out)
    files.append(_paths_2d(run, flight, ref, out))
    files.append(_paths_3d(run, flight, ref, out))
    band = float(limits["separation_error_max_m"])
    if any(np.any(np.isfinite(d[:, 0])) for d in flight.desired_ned_m):
        files.extend(_separation(run, flight, band, metrics, out))
    files.extend(_velocities(run, flight, ref, out))
    extra = [
        _distance(run, flight, limits["min_distance_m"] or None, out),
        _clearance(run, flight, metrics, float(limits["min_clearance_m"]), out),
    ]
    files.extend(f for f in extra if f is not None)
    return files
