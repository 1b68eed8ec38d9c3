"""In-process troop closed loop: N vehicles, each with the companion's formation logic and
position law, exchanging swarm samples as the swarm link does; no sockets.

Per position tick (``rates.position_hz``), for every member: the own state and the peers'
latest samples (stamped strictly before this tick, published at ``publish_hz``: exactly
what a member sees in a lockstep run) -> :class:`companion.formation.member.TroopMember`
-> the position backstepping-PID law -> the attitude set-point. Two plants:

- ``physics``: the SITL's 6-DOF model (:class:`sitl_sim.physics.world.World`, RK4 at
  ``rates.physics_hz``) with the emulated autopilot attitude loop and mixer
  (:class:`sitl_sim.firmware.attitude_stage.AttitudeStage`), as :mod:`sitl_sim.closed_loop`;
- ``point_mass``: thrust-vector dynamics, the commanded acceleration reached through a
  first-order lag of ``lag_s`` (fast, for property tests with many runs).

Members start hovering at their start positions (take-off is not part of this loop) and
the run ends when every member's troop mission is over (or at ``duration_s``). Scripted
disturbances: ``kill`` (a member's companion stops at a time: it publishes nothing more
and its vehicle holds where it is, as its autopilot's offboard-loss failsafe does) and
``commands`` (shape changes sent to the leader). Used by tests/formation and the
mission report.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from companion.control import position as pos
from companion.control.gains import GainsFile, attitude_params, position_params
from companion.control.references import ReferenceSample
from companion.formation.far_peers import BoundaryState, is_near
from companion.formation.member import Mode, OwnState, PeerView, TroopMember
from companion.formation.plan import TroopPlan
from companion.formation.shapes import SHAPES
from sitl_sim.closed_loop import LoopRates
from sitl_sim.firmware.attitude_stage import AttitudeStage
from sitl_sim.physics import layout as L
from sitl_sim.physics.world import World
from uavcore.airframe import GRAVITY_M_S2, Airframe
from uavcore.rotation import rotation_matrix, yaw_from_quat

Plant = Literal["physics", "point_mass"]


@dataclass(frozen=True)
class ShapeCommandAt:
    """A shape change sent to the leading member at simulated time ``t_s`` [s]."""

    t_s: float
    shape: str
    spacing_m: float = 0.0


@dataclass
class TroopResult:
    """Recorded run, one row per position tick.

    Attributes:
        t_s: (k,) [s]; pos_ned_m, vel_ned_m_s, ref_pos_ned_m: (k, n, 3) [m, m/s, m];
        mode: (k, n) Mode ints; mission_t_s: (k, n) [s]; slot: (k, n);
        in_transition: (k, n) a shape change is running for that member.
        notes: (t_s, member, text) log lines.
        commands: (t_s, shape, refusal or None).
        finished_at_s: per member, the time its mission ended (nan if it did not).
        plan: the troop plan flown.
        samples_delivered: samples the members received (far peers get fewer, see
            companion.formation.far_peers).
    """

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    ref_pos_ned_m: np.ndarray
    mode: np.ndarray
    mission_t_s: np.ndarray
    slot: np.ndarray
    in_transition: np.ndarray
    notes: list[tuple[float, int, str]]
    commands: list[tuple[float, str, str | None]]
    finished_at_s: np.ndarray
    plan: TroopPlan
    killed: dict[int, float] = field(default_factory=dict)
    samples_delivered: int = 0

    def pair_distances_m(self) -> np.ndarray:
        """(k, n, n) distances between members [m] (inf on the diagonal)."""
        d = np.linalg.norm(self.pos_ned_m[:, :, None, :] - self.pos_ned_m[:, None, :, :], axis=3)
        idx = np.arange(d.shape[1])
        d[:, idx, idx] = np.inf
        return d

    def min_distance_m(self) -> float:
        """Smallest distance between any two members over the run [m]."""
        return float(np.min(self.pair_distances_m()))


def simulate_troop(
    plan: TroopPlan,
    airframe: Airframe,
    gains: GainsFile,
    start_ned_m: Sequence[Sequence[float]] | np.ndarray,
    *,
    duration_s: float | None = None,
    plant: Plant = "physics",
    rates: LoopRates | None = None,
    publish_hz: float = 10.0,
    kill: Mapping[int, float] | None = None,
    commands: Sequence[ShapeCommandAt] = (),
    lag_s: float = 0.15,
    progress: bool = False,
) -> TroopResult:
    """Fly the troop of ``plan`` from ``start_ned_m`` (n, 3) [m], hovering (module doc).

    ``duration_s`` defaults to the path's duration plus 30 s (the run stops earlier when
    every member is done). ``kill`` maps member -> time [s] its companion stops.
    """
    rates = rates or LoopRates()
    n = plan.n
    start = np.array(start_ned_m, dtype=float).reshape(n, 3)
    duration = duration_s if duration_s is not None else plan.path.duration_s + 30.0
    kill = dict(kill or {})
    pos_params = position_params(gains, airframe, "max_thrust", strict=False)
    members = [TroopMember(plan, i) for i in range(n)]
    pstates = [pos.reset() for _ in range(n)]
    dt_pos = 1.0 / rates.position_hz
    n_ticks = round(duration / dt_pos)
    publish_every = max(1, round(rates.position_hz / publish_hz))
    world: World | None = None
    stages: list[AttitudeStage] = []
    if plant == "physics":
        world = World([airframe] * n, start, [plan.yaw_rad] * n, dt_s=1.0 / rates.physics_hz)
        for i in range(n):
            world.set_vehicle(i, rotor_speed_rad_s=np.full(4, airframe.hover_rotor_speed_rad_s))
        att_params = attitude_params(gains, airframe, strict=False)
        stages = [AttitudeStage(airframe, att_params) for _ in range(n)]
    elif plant != "point_mass":
        raise ValueError(f"plant must be 'physics' or 'point_mass', got {plant!r}")
    p = start.copy()
    v = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    g = np.array([0.0, 0.0, GRAVITY_M_S2])
    # per sender: (t, view, far period index, first of its period)
    inbox: list[list[tuple[float, PeerView, int, bool]]] = [[] for _ in range(n)]
    spec = plan.spec
    far_every = spec.far_peer_every if spec.far_peer_m > 0.0 else 1
    far_period_s = far_every * publish_every * dt_pos
    at_boundary: dict[int, dict[int, BoundaryState]] = {}  # period -> member -> state
    rec_p = np.full((n_ticks, n, 3), np.nan)
    rec_v = np.full((n_ticks, n, 3), np.nan)
    rec_r = np.full((n_ticks, n, 3), np.nan)
    rec_mode = np.zeros((n_ticks, n), dtype=int)
    rec_mt = np.full((n_ticks, n), -1.0)
    rec_slot = np.zeros((n_ticks, n), dtype=int)
    rec_tr = np.zeros((n_ticks, n), dtype=bool)
    notes: list[tuple[float, int, str]] = []
    cmd_log: list[tuple[float, str, str | None]] = []
    finished = np.full(n, np.nan)
    hold_ref: dict[int, ReferenceSample] = {}
    pending = sorted(commands, key=lambda c: c.t_s)
    setpoints: list[object] = [None] * n
    k_att = rates.attitude_per_position
    k_phys = rates.physics_per_attitude
    dt_att = 1.0 / rates.attitude_hz
    next_progress = 0.0
    delivered = 0
    k = 0
    for k in range(n_ticks):
        t = k * dt_pos
        if world is not None:
            p = world.state[:, L.POS].copy()
            v = world.state[:, L.VEL].copy()
        if not np.all(np.isfinite(p)):
            raise FloatingPointError(f"troop state became non-finite at t = {t:.2f} s")
        yaw = np.zeros(n)
        if world is not None:
            for i in range(n):
                yaw[i] = yaw_from_quat(world.state[i, L.QUAT])
        while pending and pending[0].t_s <= t:
            c = pending.pop(0)
            lead = [i for i in range(n) if members[i].mode is Mode.LEAD and i not in _dead(kill, t)]
            why = (
                "no member is leading"
                if not lead
                else members[lead[0]].request_shape(c.shape, c.spacing_m, t)
            )
            cmd_log.append((t, c.shape, why))
        all_done = True
        for i in range(n):
            dead = i in kill and t >= kill[i]
            if dead:
                ref = hold_ref.setdefault(i, ReferenceSample(p[i].copy(), np.zeros(3), np.zeros(3),
                                                             plan.yaw_rad))  # fmt: skip
                rec_mode[k, i] = -1
            else:
                views = {}
                for j in range(n):
                    if j == i:
                        continue
                    for stamp, view, q, first in reversed(inbox[j]):  # published before t
                        if stamp < t - 1e-9 and (
                            first
                            or is_near(
                                at_boundary.get(q, {}).get(j),
                                at_boundary.get(q, {}).get(i),
                                spec.far_peer_m,
                                far_period_s,
                            )
                        ):  # sent to i (far peers get only the first of each far period)
                            views[j] = replace(view, age_s=t - stamp)
                            break
                out = members[i].step(t, OwnState(p[i], v[i], yaw[i]), views)
                for line in out.notes:
                    notes.append((t, i, line))
                ref = out.reference
                rec_mode[k, i] = int(out.mode)
                rec_mt[k, i] = out.mission_t_s
                if out.finished and np.isnan(finished[i]):
                    finished[i] = t
                if out.finished or out.land_now:
                    here = ReferenceSample(p[i].copy(), np.zeros(3), np.zeros(3), plan.yaw_rad)
                    ref = hold_ref.setdefault(i, here)
                else:
                    all_done = False
                if k % publish_every == 0:
                    m = members[i]
                    q, r = divmod(k // publish_every, far_every)
                    if r == 0 and far_every > 1:
                        at_boundary.setdefault(q, {})[i] = BoundaryState(
                            i, tuple(p[i].tolist()), tuple(v[i].tolist()),
                            out.mode is Mode.LEAD,
                        )  # fmt: skip
                        at_boundary.pop(q - 9, None)  # older than any inbox entry
                    delivered += sum(
                        1
                        for j in range(n)
                        if j != i
                        and (r == 0 or is_near(at_boundary.get(q, {}).get(i),
                                               at_boundary.get(q, {}).get(j),
                                               spec.far_peer_m, far_period_s))
                    )  # fmt: skip
                    inbox[i].append((t, PeerView(
                        member=i, pos_ned_m=p[i].copy(), vel_ned_m_s=v[i].copy(), age_s=0.0,
                        yaw_rad=float(yaw[i]), slot=m.slot, mode=int(out.mode),
                        shape_code=SHAPES.index(m.shape), generation=m.generation,
                        spacing_m=m.spacing_m, mission_t_s=out.mission_t_s,
                    ), q, r == 0))  # fmt: skip
                    if len(inbox[i]) > 8:
                        del inbox[i][0]
            rec_p[k, i], rec_v[k, i], rec_r[k, i] = p[i], v[i], ref.pos_ned_m
            rec_slot[k, i] = members[i].slot
            rec_tr[k, i] = members[i].in_transition(t)
            o, pstates[i] = pos.step(pos_params, pstates[i], pos.PositionInput(p[i], v[i], ref),
                                     dt_pos)  # fmt: skip
            setpoints[i] = o.setpoint
        if all_done:
            k += 1
            break
        if progress and t >= next_progress:
            next_progress = t + 20.0
            print(f"  t = {t:6.1f} s, mission time {np.max(rec_mt[k]):6.1f} s", flush=True)
        if world is not None:
            for _ in range(k_att):
                pwm = np.zeros((n, 4))
                for i in range(n):
                    x = world.state[i]
                    so = stages[i].step(x[L.QUAT], x[L.RATES], setpoints[i], dt_att)  # type: ignore[arg-type]
                    pwm[i] = so.mix.pwm_us
                world.set_pwm(pwm)
                world.step(k_phys)
        else:
            for i in range(n):
                sp = setpoints[i]
                rot = rotation_matrix(sp.q_frd_to_ned)  # type: ignore[attr-defined]
                thrust_n = sp.thrust_norm * pos_params.vehicle_max_thrust_n  # type: ignore[attr-defined]
                a_cmd = rot @ np.array([0.0, 0.0, -thrust_n / pos_params.mass_kg]) + g
                alpha = dt_pos / (lag_s + dt_pos)
                acc[i] = acc[i] + alpha * (a_cmd - acc[i])
                p[i] = p[i] + v[i] * dt_pos + 0.5 * acc[i] * dt_pos**2
                v[i] = v[i] + acc[i] * dt_pos
    else:
        k = n_ticks
    return TroopResult(
        t_s=np.arange(k) * dt_pos,
        pos_ned_m=rec_p[:k],
        vel_ned_m_s=rec_v[:k],
        ref_pos_ned_m=rec_r[:k],
        mode=rec_mode[:k],
        mission_t_s=rec_mt[:k],
        slot=rec_slot[:k],
        in_transition=rec_tr[:k],
        notes=notes,
        commands=cmd_log,
        finished_at_s=finished,
        plan=plan,
        killed=kill,
        samples_delivered=delivered,
    )


def _dead(kill: Mapping[int, float], t: float) -> set[int]:
    return {i for i, tk in kill.items() if t >= tk}
