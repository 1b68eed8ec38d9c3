"""A run folder's logs on one time base: every member on a common grid, in mission time.

- **Common grid**: autopilot time [s] from the first to the last control tick of any
  member, at the smallest member tick period. Continuous values (position, velocity,
  reference) are interpolated (never past the member's last row); discrete ones (phase,
  troop mode, slot, shape) are the member's last row at or before the grid time. A grid
  time farther than :data:`STALE_TICKS` tick periods from the member's last row is
  invalid (NaN / "").
  In lockstep every member ticks on the same ``time_boot_ms``, so the grid *is* the ticks.
- **Mission time** [s] = autopilot time - the leader's mission start (the troop's
  ``mission_t_s`` runs from the leader's first mission tick); take-off is negative.
  Members on separate autopilot clocks (mission starts more than
  :data:`SHARED_CLOCK_TOL_S` apart) are shifted onto the leader's clock by their
  ``troop.csv`` mission time; the SITL's ground truth is then not used.
- **Initial leader**: the member whose initial slot is 0 (the leader's slot): its first
  ``troop.csv`` slot, else the ``[formation] slot`` of its companion config, else its
  member id. It is the leader even when the run stopped before anyone led.
- **Safety tracks**: positions for clearance and inter-vehicle distance, from the SITL's
  ground truth when the folder has it (member ``i`` = vehicle ``i``), else from
  ``loop.csv``. A vehicle is *airborne* when more than :data:`AIRBORNE_HEIGHT_M` above its
  first logged position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from companion.formation.shapes import rotate_offsets_ned_m
from fleet.report.logs import MemberLog, RunFolder, Table

AIRBORNE_HEIGHT_M = 0.5
"""Height above the first logged position from which a vehicle counts as airborne [m]."""
STALE_TICKS = 3.0
"""A member row older than this many grid periods is not used for a grid time."""
SHARED_CLOCK_TOL_S = 1.0
"""Members whose mission starts agree within this [s] share one clock (not shifted)."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MemberTrack:
    """One member on the common grid (k samples); invalid samples are NaN / "" / -1.

    Attributes:
        member: member id.
        valid: the member logged a tick near the grid time (k,).
        pos_ned_m, vel_ned_m_s, ref_ned_m: loop.csv state and reference (k, 3) [m, m/s, m].
        yaw_rad: yaw (k,) [rad].
        phase: companion phase name (k,).
        mode: troop mode (lead, follow, wait, hold, land, done; "" without troop.csv) (k,).
        slot, generation: troop slot and shape generation (k,), -1 unknown.
        shape: troop shape name (k,).
        spacing_m: troop spacing (k,) [m].
    """

    member: int
    valid: NDArray[np.bool_]
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    ref_ned_m: FloatArray
    yaw_rad: FloatArray
    phase: NDArray[np.str_]
    mode: NDArray[np.str_]
    slot: NDArray[np.int64]
    generation: NDArray[np.int64]
    shape: NDArray[np.str_]
    spacing_m: FloatArray


@dataclass(frozen=True)
class SafetyTracks:
    """Positions of every vehicle on one time base (m samples) for clearance and distance.

    Attributes:
        source: "SITL ground truth" or "companion loop.csv".
        t_s: autopilot time (m,) [s]; ``mission_t_s`` the same in mission time.
        pos_ned_m: (n, m, 3) [m], NaN where unknown; row i is member i.
        airborne: (n, m) bool.
    """

    source: str
    t_s: FloatArray
    mission_t_s: FloatArray
    pos_ned_m: FloatArray
    airborne: NDArray[np.bool_]


@dataclass(frozen=True)
class Flight:
    """The whole run on the common grid.

    Attributes:
        t_s: autopilot time of the grid (k,) [s].
        mission_t_s: mission time of the grid (k,) [s].
        mission_start_s: autopilot time of mission time 0 [s].
        members: one track per member, in member order (index = position in this list).
        leader: index into ``members`` of the member leading at each grid time, -1 none (k,).
        desired_ned_m: per member, its slot's offset from the leader's slot (k, 3) [m] in
            the mission frame (heading frame rotated by the leader's yaw); NaN where the
            member is not following.
        transitions_s: shape-change windows [start, end] in mission time [s].
        safety: positions for clearance and inter-vehicle distance.
        shared_clock: every member (and the SITL) on one autopilot clock (not shifted).
        initial_leader: index into ``members`` of the member whose initial slot is 0
            (-1 if none is).
    """

    t_s: FloatArray
    mission_t_s: FloatArray
    mission_start_s: float
    members: list[MemberTrack]
    leader: NDArray[np.int64]
    desired_ned_m: list[FloatArray]
    transitions_s: list[tuple[float, float]]
    safety: SafetyTracks
    shared_clock: bool = True
    initial_leader: int = -1

    def mission_mask(self) -> NDArray[np.bool_]:
        """Grid times at which some member leads the mission (k,)."""
        return self.leader >= 0


def _prev_index(src_t: FloatArray, grid: FloatArray, tol_s: float) -> NDArray[np.int64]:
    """Index of the last ``src_t`` at or before each grid time; -1 if none within tol_s."""
    if len(src_t) == 0:
        return np.full(len(grid), -1, dtype=np.int64)
    idx = np.searchsorted(src_t, grid + 1e-6, side="right").astype(np.int64) - 1
    ok = idx >= 0
    age = np.where(ok, grid - src_t[np.maximum(idx, 0)], np.inf)
    return np.where(ok & (age <= tol_s), idx, -1)


def _interp(
    src_t: FloatArray, v: FloatArray, grid: FloatArray, idx: NDArray[np.int64]
) -> FloatArray:
    """``v`` at the grid times, linear between rows; NaN where ``idx`` is -1 and after the
    last finite row (not held: a member whose log stops does not stand still there)."""
    good = np.isfinite(v)
    if good.sum() < 1:
        return np.full(len(grid), np.nan)
    out = np.interp(grid, src_t[good], v[good])
    return np.where((idx >= 0) & (grid <= src_t[good][-1] + 1e-6), out, np.nan)


def _pick(values: NDArray[Any], idx: NDArray[np.int64], fill: Any) -> NDArray[Any]:
    if len(values) == 0:
        return np.full(len(idx), fill, dtype=np.asarray([fill]).dtype)
    out = values[np.maximum(idx, 0)]
    return np.where(idx >= 0, out, fill)


def _vec(
    t: Table,
    cols: tuple[str, str, str],
    src_t: FloatArray,
    grid: FloatArray,
    idx: NDArray[np.int64],
) -> FloatArray:
    return np.column_stack([_interp(src_t, t.num(c), grid, idx) for c in cols])


def _int_col(t: Table, name: str) -> NDArray[np.int64]:
    v = t.num(name)
    return np.where(np.isfinite(v), v, -1).astype(np.int64)


def _troop_t(m: MemberLog, shift_s: float) -> FloatArray:
    assert m.troop is not None
    return m.troop.num("stamp_ms") / 1000.0 + shift_s


def _clock_shifts(run: RunFolder) -> dict[int, float]:
    """Per member, the time [s] to add to its autopilot clock to reach the leader's.

    Every member's troop.csv counts the same mission time, so ``stamp - mission_t_s`` is
    the member's clock at mission time 0. Within :data:`SHARED_CLOCK_TOL_S` of each other
    the clocks are taken as shared (the bundled SITL: one simulated clock) and nothing is
    shifted; otherwise (separate autopilots) each member is shifted onto the leader's.
    """
    zero: dict[int, float] = {}
    lead_zero: float | None = None
    for m in run.members:
        if m.troop is None or not m.troop.rows:
            continue
        mt = m.troop.num("mission_t_s")
        mode = m.troop.text("mode")
        ok = (mt >= 0.0) & np.isin(mode, ("lead", "follow"))
        if np.any(ok):
            zero[m.member] = float(np.median(_troop_t(m, 0.0)[ok] - mt[ok]))
            if lead_zero is None and np.any(ok & (mode == "lead")):
                lead_zero = zero[m.member]
    if not zero:
        return {}
    ref = lead_zero if lead_zero is not None else min(zero.values())
    if max(abs(z - ref) for z in zero.values()) <= SHARED_CLOCK_TOL_S:
        return {}
    run.notes.append(
        "member clocks differ by more than "
        f"{SHARED_CLOCK_TOL_S:g} s; members aligned on troop.csv mission time"
    )
    return {k: ref - z for k, z in zero.items()}


def _track(
    m: MemberLog, grid: FloatArray, tol_s: float, run: RunFolder, shift_s: float
) -> MemberTrack:
    loop = m.loop
    t = m.t_s + shift_s
    idx = _prev_index(t, grid, tol_s)
    pos = _vec(loop, ("pos_n_m", "pos_e_m", "pos_d_m"), t, grid, idx)
    vel = _vec(loop, ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s"), t, grid, idx)
    ref = _vec(loop, ("ref_n_m", "ref_e_m", "ref_d_m"), t, grid, idx)
    yaw_src = np.radians(np.nan_to_num(loop.num("yaw_deg")))
    yaw = _interp(t, np.unwrap(yaw_src), grid, idx)
    phase = _pick(loop.text("phase"), idx, "")
    k = len(grid)
    if m.troop is not None and m.troop.rows:
        tr = m.troop
        ti = _prev_index(_troop_t(m, shift_s), grid, tol_s)
        mode = _pick(tr.text("mode"), ti, "")
        slot = _pick(_int_col(tr, "slot"), ti, -1)
        gen = _pick(_int_col(tr, "generation"), ti, -1)
        shape = _pick(tr.text("shape"), ti, "")
        spacing = _pick(tr.num("spacing_m"), ti, np.nan)
    else:  # no troop log: the initial slot, leading/following through the mission phase
        in_mission = phase == "mission"
        lead = "lead" if m.member == 0 else "follow"
        mode = np.where(in_mission, lead, "")
        slot = np.where(in_mission, m.member, -1)
        gen = np.where(in_mission, 0, -1)
        spec = run.plan.spec if run.plan is not None else None
        shape = np.where(in_mission, spec.shape if spec else "", "")
        spacing = np.where(in_mission, spec.spacing_m if spec else np.nan, np.nan)
    return MemberTrack(
        member=m.member,
        valid=idx >= 0,
        pos_ned_m=pos,
        vel_ned_m_s=vel,
        ref_ned_m=ref,
        yaw_rad=np.asarray(yaw, dtype=float),
        phase=np.asarray(phase, dtype=str),
        mode=np.asarray(mode, dtype=str),
        slot=np.asarray(slot, dtype=np.int64).reshape(k),
        generation=np.asarray(gen, dtype=np.int64).reshape(k),
        shape=np.asarray(shape, dtype=str),
        spacing_m=np.asarray(spacing, dtype=float),
    )


def _mission_start(run: RunFolder, shifts: dict[int, float]) -> float:
    """Autopilot time [s] of mission time 0: the leader's rows, else the first mission tick."""
    starts: list[float] = []
    for m in run.members:
        if m.troop is None or not m.troop.rows:
            continue
        mt = m.troop.num("mission_t_s")
        lead = (m.troop.text("mode") == "lead") & (mt >= 0.0)
        if np.any(lead):
            d = _troop_t(m, shifts.get(m.member, 0.0))[lead] - mt[lead]
            starts.append(float(np.median(d)))
    if starts:
        return min(starts)
    for m in run.members:
        in_mission = m.loop.text("phase") == "mission"
        if np.any(in_mission):
            starts.append(float(m.t_s[in_mission][0]) + shifts.get(m.member, 0.0))
    return min(starts) if starts else 0.0


def _grid(run: RunFolder, shifts: dict[int, float]) -> tuple[FloatArray, float]:
    periods, lo, hi = [], math.inf, -math.inf
    for m in run.members:
        t = m.t_s[np.isfinite(m.t_s)] + shifts.get(m.member, 0.0)
        if len(t) == 0:
            continue
        lo, hi = min(lo, float(t[0])), max(hi, float(t[-1]))
        if len(t) > 1:
            periods.append(float(np.median(np.diff(t))))
    if not math.isfinite(lo):
        return np.zeros(0), 0.02
    dt = min(periods) if periods else 0.02
    dt = dt if dt > 0 else 0.02
    n = round((hi - lo) / dt) + 1
    return lo + dt * np.arange(n, dtype=np.float64), dt


def initial_slot(m: MemberLog) -> int:
    """The member's slot at its start: first troop.csv slot, else its config's, else its id."""
    if m.troop is not None and m.troop.rows:
        slots = _int_col(m.troop, "slot")
        known = slots[slots >= 0]
        if len(known):
            return int(known[0])
    return m.config_slot if m.config_slot is not None else m.member


def _initial_leader(run: RunFolder) -> int:
    return next((i for i, m in enumerate(run.members) if initial_slot(m) == 0), -1)


def _leaders(tracks: list[MemberTrack], k: int) -> NDArray[np.int64]:
    leader = np.full(k, -1, dtype=np.int64)
    for i in reversed(range(len(tracks))):  # lowest member wins if two claim the lead
        leader = np.where(tracks[i].mode == "lead", i, leader)
    return leader


def _desired(
    run: RunFolder, tracks: list[MemberTrack], leader: NDArray[np.int64]
) -> list[FloatArray]:
    """Each member's slot offset from the leader's slot (k, 3) [m] while it follows."""
    plan = run.plan
    k = len(leader)
    out = [np.full((k, 3), np.nan) for _ in tracks]
    if plan is None:
        return out
    cache: dict[tuple[str, float], FloatArray | None] = {}

    def offsets(shape: str, spacing: float) -> FloatArray | None:
        key = (shape, round(float(spacing), 6))
        if key not in cache:
            try:
                cache[key] = plan.offsets(shape, spacing)
            except ValueError:
                cache[key] = None
        return cache[key]

    has_lead = leader >= 0
    li = np.maximum(leader, 0)
    cols = np.arange(k)
    lslot = np.stack([t.slot for t in tracks])[li, cols]
    lyaw = np.stack([t.yaw_rad for t in tracks])[li, cols]
    for i, tr in enumerate(tracks):
        follow = (tr.mode == "follow") & has_lead & (leader != i) & (tr.slot >= 0) & (lslot >= 0)
        if not np.any(follow):
            continue
        combos = {
            (str(s), float(sp))
            for s, sp in zip(tr.shape[follow], tr.spacing_m[follow], strict=True)
        }
        for shape, spacing in combos:
            off = offsets(shape, spacing)
            if off is None:
                continue
            sel = follow & (tr.shape == shape) & np.isclose(tr.spacing_m, spacing)
            sel &= (tr.slot < len(off)) & (lslot < len(off))
            rel = off[tr.slot[sel]] - off[lslot[sel]]
            if plan.spec.frame == "heading":
                for j, (r, y) in enumerate(zip(rel, lyaw[sel], strict=True)):
                    rel[j] = rotate_offsets_ned_m(r[None, :], float(y), "heading")[0]
            out[i][sel] = rel
    return out


def _transitions(
    run: RunFolder, start_s: float, shifts: dict[int, float]
) -> list[tuple[float, float]]:
    """Shape-change windows [mission s]: generation steps in any troop.csv, and the
    mission's ``[[formation.events]]``, each lasting ``transition_s``; merged."""
    if run.plan is None:
        return []
    dur = run.plan.spec.transition_s
    logged = _logged_transitions(run, start_s, shifts)
    if logged is not None:
        return logged
    starts = [float(e.t_s) for e in run.plan.spec.events]
    for m in run.members:
        if m.troop is None or m.troop.rows < 2:
            continue
        g = _int_col(m.troop, "generation")
        step = np.flatnonzero(np.diff(g) > 0) + 1
        starts.extend((_troop_t(m, shifts.get(m.member, 0.0))[step] - start_s).tolist())
    windows: list[tuple[float, float]] = []
    for a in sorted(starts):
        if windows and a <= windows[-1][1]:
            windows[-1] = (windows[-1][0], max(windows[-1][1], a + dur))
        else:
            windows.append((a, a + dur))
    return windows


def _logged_transitions(
    run: RunFolder, start_s: float, shifts: dict[int, float]
) -> list[tuple[float, float]] | None:
    """Windows [mission s] where any member's troop.csv says a shape change is running
    (its ``transition`` column: the member's own, possibly stretched, duration); None
    when no troop.csv has that column (older logs: fall back to ``transition_s``)."""
    spans: list[tuple[float, float]] = []
    found = False
    for m in run.members:
        if m.troop is None or m.troop.rows < 2 or not m.troop.has("transition"):
            continue
        found = True
        flag = _int_col(m.troop, "transition") > 0
        t = _troop_t(m, shifts.get(m.member, 0.0)) - start_s
        edges = np.flatnonzero(np.diff(np.concatenate([[0], flag.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            spans.append((float(t[a]), float(t[min(b, len(t) - 1)])))
    if not found:
        return None
    windows: list[tuple[float, float]] = []
    for a, b in sorted(spans):
        if windows and a <= windows[-1][1]:
            windows[-1] = (windows[-1][0], max(windows[-1][1], b))
        else:
            windows.append((a, b))
    return windows


def _airborne(pos: FloatArray) -> NDArray[np.bool_]:
    good = np.isfinite(pos[:, 2])
    if not np.any(good):
        return np.zeros(len(pos), dtype=bool)
    ground = pos[np.flatnonzero(good)[0], 2]
    with np.errstate(invalid="ignore"):
        return good & (ground - pos[:, 2] > AIRBORNE_HEIGHT_M)


def _safety(
    run: RunFolder, grid: FloatArray, tracks: list[MemberTrack], start_s: float, shared: bool
) -> SafetyTracks:
    """SITL ground truth when the members share the SITL's clock, else loop.csv."""
    sitl = run.sitl
    ids = [m.member for m in run.members]
    usable = sitl is not None and all(i in sitl.vehicles and sitl.vehicles[i].rows > 1 for i in ids)
    if shared and sitl is not None and usable:
        base = sitl.vehicles[ids[0]]
        t = base.num("t_s")
        pos = np.full((len(ids), len(t), 3), np.nan)
        for row, i in enumerate(ids):
            v = sitl.vehicles[i]
            vt = v.num("t_s")
            same = len(vt) == len(t) and np.allclose(vt, t)
            for c, col in enumerate(("north_m", "east_m", "down_m")):
                x = v.num(col)
                pos[row, :, c] = x if same else np.interp(t, vt, x, left=np.nan, right=np.nan)
        source = "SITL ground truth"
    else:
        t = grid
        pos = np.stack([tr.pos_ned_m for tr in tracks]) if tracks else np.zeros((0, len(t), 3))
        source = "companion loop.csv"
    air = np.stack([_airborne(p) for p in pos]) if len(pos) else np.zeros((0, len(t)), bool)
    return SafetyTracks(source, t, t - start_s, pos, air)


def build_flight(run: RunFolder) -> Flight:
    """Align the run's logs (see the module docstring)."""
    shifts = _clock_shifts(run)
    grid, dt = _grid(run, shifts)
    tol = STALE_TICKS * dt + 1e-6
    tracks = [_track(m, grid, tol, run, shifts.get(m.member, 0.0)) for m in run.members]
    start = _mission_start(run, shifts)
    leader = _leaders(tracks, len(grid))
    return Flight(
        t_s=grid,
        mission_t_s=grid - start,
        mission_start_s=start,
        members=tracks,
        leader=leader,
        desired_ned_m=_desired(run, tracks, leader),
        transitions_s=_transitions(run, start, shifts),
        safety=_safety(run, grid, tracks, start, shared=not shifts),
        shared_clock=not shifts,
        initial_leader=_initial_leader(run),
    )
