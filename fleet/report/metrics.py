"""The report's numbers, from an aligned flight (:mod:`fleet.report.flight`); no I/O.

Definitions (the thresholds are the mission's ``[criteria]``, :class:`CriteriaSpec`):

- **separation error** of a follower (every member that did not lead and is not the
  initial leader, :class:`Flight`; one that never followed, e.g. stopped before the
  mission, has None everywhere and fails): its offset
  from the leader (position difference, mission frame X = north, Y = east) minus the
  offset of the slot it held at that time
  (``troop.csv`` slot, shape, spacing -> :meth:`TroopPlan.offsets`, minus the leader's slot),
  per axis [m]. Used while the follower is in ``follow`` mode and someone leads, outside
  the shape-change windows (``transition_s`` after each change).
- **convergence time** [s, mission time]: the first time after which both axis errors stay
  within ``separation_error_max_m`` to the end of the mission phase; None if the last
  sample is outside the band.
- **steady-state error** per axis [m]: the largest error from ``t_ss`` on, where
  ``t_ss = min(convergence time, convergence_time_max_s)`` (after the deadline when the
  follower converged late or never, so that a late convergence shows as an error too).
- **velocity error** [m/s]: RMS of the horizontal follower-leader velocity difference over
  the same samples.
- **leader tracking RMSE** [m]: 3-D ``loop.csv`` position - reference of the leading
  member over its mission-phase ticks.
- **clearance** per obstacle [m]: plan-view distance of every member to the rectangle over
  the airborne flight (:func:`companion.formation.detour.path_clearance_m`), the minimum
  over members.
- **inter-vehicle distance** [m]: 3-D, between two vehicles both airborne.
- **mission flown** [s]: mission time from the first to the last tick some member led;
  ``mission_not_flown_s`` = path duration - mission flown (the troop path's end not
  reached), within ``mission_not_flown_tolerance_s`` = max(1 s, 5 grid periods).
- **run end, logs cut short**: :mod:`fleet.report.integrity`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.formation.detour import RectangleObstacle, path_clearance_m
from fleet.report.flight import Flight, FloatArray
from fleet.report.integrity import log_ends, run_end
from fleet.report.logs import RunFolder

BoolArray = NDArray[np.bool_]
MISSION_END_TOL_S = 1.0
"""The led span may fall short of the path duration by this much [s] (or 5 grid periods)."""


def _f(x: float | None, nd: int = 4) -> float | None:
    """JSON-friendly float: rounded, None for NaN / None."""
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), nd)


def convergence_time_s(
    t_s: FloatArray, err_m: FloatArray, usable: BoolArray, band_m: float
) -> float | None:
    """First time [s] after which every column of ``err_m`` (k, a) stays within ``band_m``
    [m] on the usable samples; None if the last usable sample is outside (or none is)."""
    idx = np.flatnonzero(usable & np.all(np.isfinite(err_m), axis=1))
    if len(idx) == 0:
        return None
    inside = np.all(np.abs(err_m[idx]) <= band_m, axis=1)
    if not inside[-1]:
        return None
    out = np.flatnonzero(~inside)
    first = 0 if len(out) == 0 else int(out[-1]) + 1
    return float(t_s[idx[first]])


def max_abs_from(t_s: FloatArray, x: FloatArray, usable: BoolArray, t0_s: float) -> float | None:
    """Largest |x| over usable samples at or after ``t0_s`` [s]; None if there is none."""
    sel = usable & (t_s >= t0_s - 1e-9) & np.isfinite(x)
    return float(np.max(np.abs(x[sel]))) if np.any(sel) else None


def rms_from(t_s: FloatArray, x: FloatArray, usable: BoolArray, t0_s: float) -> float | None:
    """RMS of the row norms of ``x`` (k, a) over usable samples at or after ``t0_s`` [s]."""
    sel = usable & (t_s >= t0_s - 1e-9) & np.all(np.isfinite(x), axis=1)
    if not np.any(sel):
        return None
    return float(np.sqrt(np.mean(np.sum(x[sel] ** 2, axis=1))))


def rect_distance_m(points_ne_m: FloatArray, obstacle: RectangleObstacle) -> FloatArray:
    """Plan-view distance [m] of each point (k, 2|3) to the rectangle (0 inside; NaN stays NaN)."""
    p = np.asarray(points_ne_m, dtype=float)
    dn = np.maximum.reduce(
        [obstacle.north_min_m - p[:, 0], np.zeros(len(p)), p[:, 0] - obstacle.north_max_m]
    )
    de = np.maximum.reduce(
        [obstacle.east_min_m - p[:, 1], np.zeros(len(p)), p[:, 1] - obstacle.east_max_m]
    )
    return np.asarray(np.hypot(dn, de), dtype=float)


def clearance_series_m(
    pos_ned_m: FloatArray, airborne: BoolArray, obstacle: RectangleObstacle
) -> tuple[FloatArray, FloatArray]:
    """Plan-view clearance [m] from ``obstacle`` over time: per vehicle (n, m), NaN unless
    airborne (the samples :func:`clearance_metrics` uses), and of the closest vehicle (m,)
    while every vehicle that flew is airborne (NaN elsewhere: during take-off and landing
    the closest one changes as vehicles leave or join the air, a step that is no change of
    distance; the per-vehicle series cover those samples)."""
    n, m = airborne.shape if len(pos_ned_m) else (0, 0)
    per = np.full((n, m), np.nan)
    for i in range(n):
        per[i] = np.where(airborne[i], rect_distance_m(pos_ned_m[i], obstacle), np.nan)
    flew = np.any(airborne, axis=1)
    if not np.any(flew):
        return per, np.full(m, np.nan)
    together = np.all(airborne[flew], axis=0)
    closest = np.where(together, np.min(np.where(together, per[flew], np.inf), axis=0), np.nan)
    return per, closest


def pair_distances_m(
    pos_ned_m: FloatArray, airborne: BoolArray
) -> dict[tuple[int, int], FloatArray]:
    """3-D distance [m] of every pair (i < j) over time (m,), NaN unless both airborne."""
    out: dict[tuple[int, int], FloatArray] = {}
    n = len(pos_ned_m)
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(pos_ned_m[i] - pos_ned_m[j], axis=1)
            out[(i, j)] = np.where(airborne[i] & airborne[j], d, np.nan)
    return out


def follower_errors(flight: Flight, i: int) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Separation error (k, 2) [m] and velocity difference (k, 2) [m/s] of member index
    ``i`` from the leader, and the usable mask (following, outside transitions)."""
    k = len(flight.t_s)
    li = np.maximum(flight.leader, 0)
    cols = np.arange(k)
    lpos = np.stack([m.pos_ned_m for m in flight.members])[li, cols]
    lvel = np.stack([m.vel_ned_m_s for m in flight.members])[li, cols]
    me = flight.members[i]
    sep = me.pos_ned_m - lpos
    err = (sep - flight.desired_ned_m[i])[:, :2]
    dv = (me.vel_ned_m_s - lvel)[:, :2]
    usable = np.all(np.isfinite(err), axis=1) & (flight.leader >= 0) & (flight.leader != i)
    for a, b in flight.transitions_s:
        usable &= ~((flight.mission_t_s >= a) & (flight.mission_t_s <= b))
    return err, dv, usable


def separation_metrics(flight: Flight, band_m: float, deadline_s: float) -> dict[str, Any]:
    """Per follower (keyed ``member<i>``): convergence time, steady-state errors, velocity
    error (see the module docstring)."""
    out: dict[str, Any] = {}
    tm = flight.mission_t_s
    for i, m in enumerate(flight.members):
        err, dv, usable = follower_errors(flight, i)
        if not np.any(usable):
            leader = np.any(flight.leader == i) or i == flight.initial_leader
            if len(flight.members) > 1 and not leader:
                out[f"member{m.member}"] = _never_followed()  # e.g. stopped before the mission
            continue
        conv = convergence_time_s(tm, err, usable, band_m)
        t_ss = min(conv if conv is not None else math.inf, deadline_s)
        slots = m.slot[usable]
        out[f"member{m.member}"] = {
            "slot_initial": int(slots[0]),
            "convergence_time_s": _f(conv),
            "steady_state_from_s": _f(t_ss),
            "steady_state_error_x_m": _f(max_abs_from(tm, err[:, 0], usable, t_ss)),
            "steady_state_error_y_m": _f(max_abs_from(tm, err[:, 1], usable, t_ss)),
            "steady_state_error_rms_m": _f(rms_from(tm, err, usable, t_ss)),
            "velocity_error_rms_m_s": _f(rms_from(tm, dv, usable, t_ss)),
            "samples_used": int(np.count_nonzero(usable)),
        }
    return out


def _never_followed() -> dict[str, Any]:
    keys = ("slot_initial", "convergence_time_s", "steady_state_from_s", "steady_state_error_x_m",
            "steady_state_error_y_m", "velocity_error_rms_m_s")  # fmt: skip
    return {**dict.fromkeys(keys), "samples_used": 0}


def tracking_metrics(flight: Flight) -> dict[str, Any]:
    """Leader 3-D tracking RMSE [m] (leading ticks in the mission phase) and each member's
    own RMSE over its mission phase."""
    per: dict[str, float | None] = {}
    lead_sq: list[FloatArray] = []
    for i, m in enumerate(flight.members):
        e2 = np.sum((m.pos_ned_m - m.ref_ned_m) ** 2, axis=1)
        ok = (m.phase == "mission") & np.isfinite(e2)
        per[f"member{m.member}"] = _f(float(np.sqrt(np.mean(e2[ok])))) if np.any(ok) else None
        lead_sq.append(e2[ok & (flight.leader == i)])
    sq = np.concatenate(lead_sq) if lead_sq else np.zeros(0)
    lead = float(np.sqrt(np.mean(sq))) if len(sq) else None
    return {"leader_tracking_rmse_m": _f(lead), "tracking_rmse_m": per}


def clearance_metrics(run: RunFolder, flight: Flight) -> dict[str, Any]:
    """Minimum plan-view clearance [m] per obstacle (by name) over every airborne member."""
    plan = run.plan
    if plan is None or not plan.obstacles:
        return {"min_clearance_m": {}, "min_clearance_member": {}, "min_clearance_t_s": {}}
    s = flight.safety
    value: dict[str, float | None] = {}
    who: dict[str, int | None] = {}
    when: dict[str, float | None] = {}
    for obs, name in zip(plan.obstacles, plan.obstacle_names, strict=True):
        best, best_m, best_t = math.inf, None, None
        for row, m in enumerate(run.members):
            air = s.airborne[row]
            if not np.any(air):
                continue
            pts = s.pos_ned_m[row][air]
            c = path_clearance_m(pts, obs)
            if c < best:
                best, best_m = c, m.member
                k = int(np.argmin(rect_distance_m(pts, obs)))
                best_t = float(s.mission_t_s[air][k])
        value[name], who[name], when[name] = _f(best), best_m, _f(best_t, 2)
    return {"min_clearance_m": value, "min_clearance_member": who, "min_clearance_t_s": when}


def distance_metrics(run: RunFolder, flight: Flight) -> dict[str, Any]:
    """Minimum 3-D inter-vehicle distance [m] with both airborne, the pair and mission time."""
    s = flight.safety
    best, pair, when = math.inf, None, None
    for (i, j), d in pair_distances_m(s.pos_ned_m, s.airborne).items():
        if np.any(np.isfinite(d)):
            k = int(np.nanargmin(d))
            if d[k] < best:
                best = float(d[k])
                pair = [run.members[i].member, run.members[j].member]
                when = float(s.mission_t_s[k])
    return {
        "min_distance_m": _f(best),
        "min_distance_members": pair,
        "min_distance_t_s": _f(when, 2),
    }


def _faults(info: dict[str, Any]) -> list[dict[str, Any]]:
    """run.json ``faults``: the crashes injected on purpose (``fleet run --crash``), as
    ``{"member", "exit_at_s"}``; [] when none (or not recorded: an older run.json)."""
    faults = info.get("faults")
    if not isinstance(faults, list):
        return []
    return [
        {"member": int(f["member"]), "exit_at_s": float(f["exit_at_s"])}
        for f in faults
        if isinstance(f, dict)
        and isinstance(f.get("member"), int)
        and isinstance(f.get("exit_at_s"), int | float)
    ]


def run_metrics(run: RunFolder, flight: Flight, band_m: float, deadline_s: float) -> dict[str, Any]:
    """Every number of the report (keys carry their units); see the module docstring."""
    info = run.run_info or {}
    m = run.mission
    out: dict[str, Any] = {
        "mission_name": m.mission.name,
        "mission_description": m.mission.description,
        "vehicles": m.formation.vehicles if m.formation else 1,
        "members_found": len(run.members),
        "clock": info.get("clock") or _clock_from_summaries(run),
        "faults": _faults(info),
        "position_source": flight.safety.source,
        "mission_path_duration_s": _f(run.plan.path.duration_s, 3) if run.plan else None,
        "mission_flown_s": _f(_led_span_s(run, flight), 3),
    }
    out.update(_mission_shortfall(out["mission_path_duration_s"], out["mission_flown_s"], flight))
    out.update(_integrity(run, flight))
    out["followers"] = separation_metrics(flight, band_m, deadline_s)
    fol = list(out["followers"].values())

    def worst(key: str) -> float | None:
        vals = [f[key] for f in fol]
        return None if not vals or any(v is None for v in vals) else max(vals)

    out["convergence_time_worst_s"] = worst("convergence_time_s")
    out["steady_state_error_worst_m"] = (
        None
        if not fol
        else _max_or_none([worst("steady_state_error_x_m"), worst("steady_state_error_y_m")])
    )
    out["velocity_error_rms_worst_m_s"] = worst("velocity_error_rms_m_s")
    out.update(tracking_metrics(flight))
    out.update(clearance_metrics(run, flight))
    out.update(distance_metrics(run, flight))
    coll = run.sitl.collisions if run.sitl is not None else None
    out["collisions"] = None if coll is None else len(coll)
    out["collision_events"] = coll or []
    sim, wall = info.get("sim_time_s"), info.get("wall_time_s")
    rtf = float(sim) / float(wall) if sim and wall and float(wall) > 0 else None
    out["sim_time_s"] = _f(float(sim), 3) if sim is not None else None
    out["wall_time_s"] = _f(float(wall), 3) if wall is not None else None
    out["real_time_factor"] = _f(rtf, 3)
    codes = {mm.member: mm.exit_code for mm in run.members} | run.missing
    out["exit_codes"] = {f"member{k}": codes[k] for k in sorted(codes)}
    out["members_missing"] = [f"member{k}" for k in sorted(run.missing)]
    out["exit_reasons"] = {
        f"member{mm.member}": (mm.summary or {}).get("exit_reason") for mm in run.members
    } | {f"member{k}": "no loop.csv" for k in run.missing}
    out["shape_changes"] = _shape_changes(flight)
    out["transition_windows_s"] = [[_f(a, 3), _f(b, 3)] for a, b in flight.transitions_s]
    return out


def _mission_shortfall(
    duration_s: float | None, flown_s: float | None, flight: Flight
) -> dict[str, Any]:
    """Path duration - mission flown [s] and its tolerance (module docstring)."""
    dt = float(np.median(np.diff(flight.t_s))) if len(flight.t_s) > 1 else 0.0
    short = None if duration_s is None or flown_s is None else max(0.0, duration_s - flown_s)
    return {
        "mission_not_flown_s": _f(short, 3),
        "mission_not_flown_tolerance_s": _f(max(MISSION_END_TOL_S, 5.0 * dt), 3),
    }


def _integrity(run: RunFolder, flight: Flight) -> dict[str, Any]:
    """How the run ended and the logs that stop early (:mod:`fleet.report.integrity`)."""
    end = run_end(run)
    ends = log_ends(run, flight.shared_clock)
    checked: dict[str, int] = {}
    for e in ends:
        checked[e.kind] = checked.get(e.kind, 0) + 1
    return {
        "run_end": {
            "reason": end.reason,
            "interrupted": end.interrupted,
            "normal": end.normal,
            "sitl_exit_code": end.sitl_exit_code,
            "headline": end.headline(),
        },
        "logs_checked": checked,
        "logs_cut_short": [e.as_dict() for e in ends if e.cut_short],
    }


def _led_span_s(run: RunFolder, flight: Flight) -> float | None:
    """Mission time [s] from the first to the last tick some member led: from the leaders'
    own troop.csv mission time, which runs on their loop clock (with the real-time clock,
    the wall: a SITL that fell behind and gave up time shortened the autopilot-time grid
    while the leader flew the whole path); else from the grid."""
    led: list[float] = []
    for m in run.members:
        if m.troop is not None and m.troop.rows:
            mt, mode = m.troop.num("mission_t_s"), m.troop.text("mode")
            ok = (mode == "lead") & np.isfinite(mt) & (mt >= 0.0)
            if np.any(ok):
                led += [float(np.min(mt[ok])), float(np.max(mt[ok]))]
    if led:
        return max(led) - min(led)
    t = flight.mission_t_s[flight.leader >= 0]
    return float(t[-1] - t[0]) if len(t) else None


def _max_or_none(vals: list[float | None]) -> float | None:
    return None if any(v is None for v in vals) else max(v for v in vals if v is not None)


def _clock_from_summaries(run: RunFolder) -> str | None:
    for mm in run.members:
        s = mm.summary or {}
        if "lockstep" in s:
            return "lockstep" if s["lockstep"] else str(s.get("clock", "wall"))
    return None


def _shape_changes(flight: Flight) -> list[dict[str, Any]]:
    """Generation steps seen on the grid (the first member that shows each one)."""
    seen: dict[int, dict[str, Any]] = {}
    for m in flight.members:
        g = m.generation
        step = np.flatnonzero((g[1:] > g[:-1]) & (g[:-1] >= 0)) + 1
        for k in step:
            gen = int(g[k])
            t = float(flight.mission_t_s[k])
            if gen not in seen or t < seen[gen]["mission_t_s"]:
                seen[gen] = {
                    "generation": gen,
                    "mission_t_s": round(t, 3),
                    "shape": str(m.shape[k]),
                    "spacing_m": float(m.spacing_m[k]),
                }
    return [seen[g] for g in sorted(seen)]
