"""One troop member's formation logic (pure): what to fly this tick, from what it knows.

Each member runs a :class:`TroopMember` with the same :class:`~companion.formation.plan.TroopPlan`
(built from the shared mission file). Inputs per tick: the loop time ``t_s``, the own
vehicle's state and the latest state of every peer heard on the swarm link
(:class:`PeerView`, with its age). Output: the position reference for the position law,
the member's mode, and whether the troop's mission is over. No I/O, no clocks.

Modes (published on the swarm link, ``decision`` field):

- ``WAIT``: a follower in its mission phase before the leader has started the mission:
  it holds the point where it entered the phase.
- ``LEAD``: flies the troop path ``P(t)`` plus its own slot offset (zero for slot 0).
  Mission time runs from the leader's first ``LEAD`` tick. It executes the mission's shape
  changes (``[[formation.events]]``) and commanded ones (:meth:`TroopMember.request_shape`),
  announcing each as a new ``(shape, spacing, generation)``.
- ``FOLLOW``: tracks the leader's state (extrapolated by its velocity over its age) plus
  the slot offset difference, with the leader's velocity as feed-forward
  (:func:`~companion.formation.follower.follower_reference`); the leader's acceleration,
  estimated from its last two samples' velocities, extrapolates the state over its age
  and feeds the acceleration forward. A follower adopts every new
  shape generation the leader announces; the new slots are assigned the same way by every
  member (:func:`~companion.formation.assignment.assign_slots` on the current slot offsets,
  the leader keeping slot 0), so the troop agrees without more messages.
- ``HOLD`` / ``LAND``: leader lost with ``on_leader_loss`` hold / land.
- ``DONE``: the troop's mission is over (the runtime lands).

Leader loss (:mod:`companion.formation.leader_loss`): the leader is the lowest-slot member
whose state is fresher than ``leader_timeout_s``; members found stale are dropped from
the election for good (sticky, so a flickering link cannot make leaders alternate).
``promote``: the elected member leads, flying ``P(t)`` from the lost leader's mission time
(every member knows the path), the others follow it.

Approach: when the target is farther than ``approach_distance_m`` (L) the reference is
put at most L from the vehicle towards the target (less as the approach speed ramps up
over the second L) with ``approach_speed_m_s`` added to the feed-forward velocity, so a
member far from its slot closes at that bounded speed instead of one huge step. Near a
peer (within the separation reach plus STEER_BAND_M) the part of the approach direction
that points at the peer is removed, so the member slides round it instead of pushing
against the separation term. The separation term
(:mod:`companion.formation.separation`) is added last, against every peer ever heard
(stale peers at their last position, at rest), so members keep the protected region even
while out of position or after a peer's companion has stopped. The leader's term acts
only within LEADER_MARGIN_M of the protected region: the followers give way.

Limitation: members keep their configured slots at the start (no re-assignment), so a
follower that starts on the far side of the formation goes round the others, which takes
longer (tests/data/formation_thresholds.toml, "crossing").
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from companion.control.references import ReferenceSample, min_jerk
from companion.formation.assignment import assign_slots
from companion.formation.follower import PeerState, follower_reference
from companion.formation.known_peers import KnownPeers
from companion.formation.leader_loss import LeaderLossAction, first_fresh_member
from companion.formation.peer_frame import PeerFrame
from companion.formation.plan import TroopPlan
from companion.formation.separation import separation_correction_rows
from companion.formation.shapes import SHAPES, rotate_offsets_ned_m
from uavcore.rotation import FloatArray, as_vector

LEADER_MARGIN_M = 1.0
"""The leader's separation term acts only this close to the protected region [m]: the
followers give way (their full margin), so the leader's path is not pushed about."""
SEPARATION_SURE_M = 1e-3
"""A peer farther than the separation reach plus this [m] (in a float distance that may
round differently from the separation's own) cannot push: far beyond any rounding, and
the separation term's own test has a margin of 1e-6 m, its weight none beyond the reach."""
STEER_BAND_M = 5.0
"""Beyond the separation reach, the approach steers round a peer over this band [m]."""


_F64 = np.dtype(float)


def _floats3(a: object) -> list[float] | None:
    """The three floats of a float64 array of shape (3,), None for anything else."""
    if type(a) is np.ndarray and a.dtype is _F64 and a.shape == (3,):
        return a.tolist()
    return None


def _checked3(a: object, name: str) -> FloatArray:
    """``as_vector(a, 3, name)`` for read-only use: a finite float64 array of shape (3,)
    is returned as it is (not copied); anything else goes through as_vector."""
    v = _floats3(a)
    if v is not None and math.isfinite(v[0] + v[1] + v[2]):
        return a  # type: ignore[return-value]
    return as_vector(a, 3, name)  # type: ignore[arg-type]


def _all_finite(a: FloatArray) -> bool:
    """Every element of ``a`` is finite: a finite sum says so (NaN and infinities make it
    non-finite); only a non-finite sum (or an overflow) takes the element-wise test."""
    return math.isfinite(np.add.reduce(a, axis=None)) or bool(np.isfinite(a).all())


def _lead_target(
    p: ReferenceSample, off: FloatArray, rate: FloatArray, heading: bool
) -> ReferenceSample:
    """The LEAD branch of :meth:`TroopMember._target` in floats: the path sample ``p``
    plus the own offset [m] and its rate [m/s] (turned by the path's yaw when
    ``heading``), the same operations as the array code, so the same bits."""
    ox, oy, oz = off.tolist()
    rx, ry, rz = rate.tolist()
    if heading:  # rotate_offsets_ned_m of both rows (p.yaw_rad is finite: a sample's)
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        ox, oy = c * ox - s * oy, s * ox + c * oy
        rx, ry = c * rx - s * ry, s * rx + c * ry
    px, py, pz = p.pos_ned_m.tolist()
    vx, vy, vz = p.vel_ned_m_s.tolist()
    return ReferenceSample.of_floats((px + ox, py + oy, pz + oz), (vx + rx, vy + ry, vz + rz),
                                     p.acc_ned_m_s2.tolist(), p.yaw_rad)  # fmt: skip


MIN_JERK_PEAK_SPEED = 1.875
"""Peak speed of a minimum-jerk move of length D over T: 1.875 D / T."""


def transition_duration_s(travel_m: float, min_duration_s: float, speed_m_s: float) -> float:
    """Duration [s] of a shape change whose longest slot move is ``travel_m`` [m]: at least
    ``min_duration_s``, and long enough that the slot never moves faster than the approach
    speed ``speed_m_s`` [m/s] (so members track it instead of falling behind)."""
    return max(min_duration_s, MIN_JERK_PEAK_SPEED * travel_m / speed_m_s)


class Mode(enum.IntEnum):
    """A member's mode (module docstring); the int is the swarm link's ``decision``."""

    WAIT = 0
    LEAD = 1
    FOLLOW = 2
    HOLD = 3
    LAND = 4
    DONE = 5


@dataclass(frozen=True)
class PeerView:
    """What a member knows of one peer (from its last swarm sample).

    Attributes:
        member: the peer's identity (its config slot).
        pos_ned_m, vel_ned_m_s: state at the sample's time, mission frame [m, m/s].
        yaw_rad, yaw_rate_rad_s: heading [rad] and its rate [rad/s].
        age_s: age of the sample now [s].
        slot: its current formation slot.
        mode: its :class:`Mode` (int).
        shape_code, generation, spacing_m: the shape it flies (index into SHAPES),
            that shape's generation counter and spacing [m].
        mission_t_s: its mission time at the sample [s] (-1 before the mission).
    """

    member: int
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    age_s: float
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    slot: int = 0
    mode: int = Mode.WAIT
    shape_code: int = 0
    generation: int = 0
    spacing_m: float = 0.0
    mission_t_s: float = -1.0


@dataclass(frozen=True)
class OwnState:
    """The own vehicle: position [m], velocity [m/s] (mission frame NED), yaw [rad]."""

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class MemberOutput:
    """One tick's result.

    Attributes:
        reference: position reference for the position law.
        mode: the member's mode.
        leader: member id of the leader it follows (itself when leading), None if none.
        mission_t_s: the troop's mission time as this member sees it [s] (-1 before).
        finished: the troop mission is over: land.
        land_now: leader lost with ``on_leader_loss = "land"``: land now.
        separation_active: the separation term is acting.
        approaching: the approach mode is on (far from the target).
        notes: event lines for the log (mode changes, shape changes).
    """

    reference: ReferenceSample
    mode: Mode
    leader: int | None
    mission_t_s: float
    finished: bool
    land_now: bool
    separation_active: bool
    approaching: bool
    notes: tuple[str, ...]


@dataclass
class _Transition:
    t0_s: float
    old_m: FloatArray  # (n, 3) offsets per member at the start
    new_m: FloatArray  # (n, 3) offsets per member at the end
    duration_s: float


class TroopMember:
    """The formation logic of member ``member`` of ``plan`` (module docstring).

    Args:
        plan: the troop plan (same for every member).
        member: this member's identity, its config slot in 0..n-1 (0 = mission leader).
    """

    def __init__(self, plan: TroopPlan, member: int) -> None:
        if not 0 <= member < plan.n:
            raise ValueError(f"member {member} is not in 0..{plan.n - 1}")
        self.plan = plan
        sep = plan.separation
        self._leader_separation = replace(sep, margin_m=min(sep.margin_m, LEADER_MARGIN_M))
        self.member = member
        self.shape = plan.spec.shape
        self.spacing_m = plan.spec.spacing_m
        self.generation = 0
        self.slot_of_member = list(range(plan.n))
        self._slot_order = list(range(plan.n))  # members by slot (slot_of_member sorted)
        self._member_off = plan.offsets(self.shape, self.spacing_m).copy()  # per member
        self._zero_rate = np.zeros_like(self._member_off)  # the rates outside transitions
        self._zero_rate.setflags(write=False)
        self._transition: _Transition | None = None
        self._mode = Mode.WAIT if member != 0 else Mode.LEAD
        self._t0: float | None = None  # loop time of the first step
        self._mission_t0: float | None = None  # loop time at mission time 0 (leading)
        self._mission_t = -1.0
        self._mission_t_at: float | None = None  # loop time of the last estimate
        self._hold_ned_m: FloatArray | None = None
        self._lost = np.zeros(plan.n, dtype=bool)  # dropped from the election for good
        self._known = KnownPeers(plan.n, member, plan.spec.leader_timeout_s)  # every peer heard
        self._next_event = 0
        self._leader: int | None = 0
        self._notes: list[str] = []

    # --- shapes -------------------------------------------------------------------------

    @property
    def shape_code(self) -> int:
        return SHAPES.index(self.shape)

    @property
    def slot(self) -> int:
        return self.slot_of_member[self.member]

    @property
    def mode(self) -> Mode:
        return self._mode

    def _offsets_at(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """Per-member offsets (n, 3) [m] and their rates [m/s] at loop time ``t_s``."""
        tr = self._transition
        if tr is None:
            return self._member_off, self._zero_rate  # read-only: shared from tick to tick
        s, ds, _ = min_jerk(t_s - tr.t0_s, tr.duration_s)
        if s >= 1.0:
            self._member_off = tr.new_m
            self._transition = None
            return self._member_off, self._zero_rate
        return tr.old_m + s * (tr.new_m - tr.old_m), ds * (tr.new_m - tr.old_m)

    def in_transition(self, t_s: float) -> bool:
        if self._transition is not None:
            self._offsets_at(t_s)  # ends it when its time is up
        return self._transition is not None

    def _begin_shape(self, t_s: float, shape: str, spacing_m: float, generation: int) -> None:
        cur, _ = self._offsets_at(t_s)
        slots = self.plan.offsets(shape, spacing_m)
        leader = self._leader if self._leader is not None else self.member
        a = assign_slots(cur, slots, leader_member=leader)
        self.slot_of_member = list(a.slot_of_member)
        self._slot_order = sorted(range(self.plan.n), key=lambda m: self.slot_of_member[m])
        new = slots[np.array(a.slot_of_member)]
        travel = float(np.max(np.linalg.norm(new - cur, axis=1)))
        duration = transition_duration_s(travel, self.plan.spec.transition_s,
                                         self.plan.spec.approach_speed_m_s)  # fmt: skip
        self._transition = _Transition(t_s, cur.copy(), new, duration)
        old = (self.shape, self.spacing_m)
        self.shape, self.spacing_m, self.generation = shape, spacing_m, generation
        self._notes.append(
            f"formation: {old[0]} ({old[1]:g} m) -> {shape} ({spacing_m:g} m), generation "
            f"{generation}, own slot {self.slot}, travel {a.total_distance_m:.1f} m in all, "
            f"{duration:.1f} s"
        )

    def request_shape(self, shape: str, spacing_m: float, t_s: float) -> str | None:
        """A commanded shape change (``spacing_m`` 0 = keep). None when accepted, else why not."""
        if self._mode is not Mode.LEAD:
            return f"member {self.member} is not leading ({self._mode.name.lower()})"
        spacing = spacing_m or self.spacing_m
        problem = self.plan.shape_problem(shape, spacing)
        if problem is not None:
            return problem
        if self.in_transition(t_s):
            return "a shape change is still in progress"
        self._begin_shape(t_s, shape, spacing, (self.generation + 1) % 65536)
        return None

    # --- mission time -------------------------------------------------------------------

    def _update_mission_time(self, t_s: float, leader: PeerView | None, age_s: float) -> None:
        """Mission time [s] at loop time ``t_s`` [s]; ``leader``'s view is ``age_s`` old."""
        if self._mode is Mode.LEAD and self._mission_t0 is not None:
            self._mission_t = t_s - self._mission_t0
        elif leader is not None and leader.mission_t_s >= 0.0:
            self._mission_t = leader.mission_t_s + age_s
        elif self._mission_t >= 0.0 and self._mission_t_at is not None:
            self._mission_t += t_s - self._mission_t_at
        self._mission_t_at = t_s

    # --- per tick -----------------------------------------------------------------------

    def step(self, t_s: float, own: OwnState, peers: Mapping[int, PeerView]) -> MemberOutput:
        """This tick's reference and mode (see the module docstring) from the peers'
        views ``{member: view}`` (the own id and ids outside the troop are ignored)."""
        self._known.ingest_views(t_s, peers)
        return self._step(t_s, own)

    def step_frame(self, t_s: float, own: OwnState, frame: PeerFrame) -> MemberOutput:
        """:meth:`step` with the views as a :class:`PeerFrame` kept by the caller from tick
        to tick: only the rows that changed since the last step are read one by one, so
        a tick costs nearly the same whatever the troop size. Same result as :meth:`step`
        given ``frame.mapping()``."""
        self._known.ingest_frame(t_s, frame)
        return self._step(t_s, own)

    def _step(self, t_s: float, own: OwnState) -> MemberOutput:
        if self._t0 is None:
            self._t0 = t_s
            self._hold_ned_m = np.array(own.pos_ned_m, dtype=float)
        known = self._known
        spec = self.plan.spec
        for k in known.newly_stale(self._lost):  # heard before, silent now: lost for good
            self._lost[k] = True
            self._notes.append(f"member {k} lost (state {known.age_s(k):.1f} s old)")
        order = self._slot_order
        slot0 = order[0]
        waited = t_s - self._t0
        never = slot0 != self.member and not known.heard(slot0)
        if never and waited > spec.leader_wait_s and not self._lost[slot0]:
            self._lost[slot0] = True
            self._notes.append(f"leader member {slot0} never heard in {waited:.0f} s")
        slot0_view = known.view(slot0)
        mode = self._mode
        leader_id: int | None = slot0
        if mode in (Mode.HOLD, Mode.LAND, Mode.DONE):
            leader_id = None  # sticky
        elif slot0 == self.member:
            mode = Mode.LEAD
        elif self._lost[slot0]:
            action = LeaderLossAction(spec.on_leader_loss)
            if action is LeaderLossAction.PROMOTE:
                lost = self._lost
                rest = (m for m in order if not lost[m])
                leader_id = first_fresh_member(rest, self.member, known.is_fresh)
                mode = Mode.LEAD if leader_id == self.member else Mode.FOLLOW
            else:
                mode = Mode.HOLD if action is LeaderLossAction.HOLD else Mode.LAND
                leader_id = None
        elif slot0_view is None or (slot0_view.mission_t_s < 0.0 and mode is Mode.WAIT):
            mode = Mode.WAIT
        else:
            mode = Mode.FOLLOW
        leader_view = None
        leader_age_s = 0.0  # its age now (the view's own may be an earlier tick's)
        if leader_id is not None:
            leader_view = slot0_view if leader_id == slot0 else known.view(leader_id)
            if leader_view is not None:
                leader_age_s = known.age_s(leader_id)
        if mode is Mode.FOLLOW and leader_view is None:
            mode = Mode.WAIT if self._mode is Mode.WAIT else Mode.HOLD
        if mode is not self._mode:
            self._notes.append(f"mode {self._mode.name.lower()} -> {mode.name.lower()}"
                               + (f" (leader member {leader_id})" if leader_id is not None
                                  else ""))  # fmt: skip
            if mode is Mode.HOLD:
                self._hold_ned_m = np.array(own.pos_ned_m, dtype=float)
            if mode is Mode.LEAD and self._mission_t0 is None:
                start = 0.0
                if self._mission_t >= 0.0 and self._mission_t_at is not None:
                    start = self._mission_t + (t_s - self._mission_t_at)  # up to now
                self._mission_t0 = t_s - start
            self._mode = mode
        if self._mode is Mode.LEAD and self._mission_t0 is None:
            self._mission_t0 = t_s
        new_leader = leader_id if self._mode in (Mode.LEAD, Mode.FOLLOW) else None
        if new_leader != self._leader and self._mode is Mode.FOLLOW and mode is self._mode:
            self._notes.append(f"now following member {new_leader}")
        self._leader = new_leader
        self._update_mission_time(t_s, leader_view if self._mode is not Mode.LEAD else None,
                                  leader_age_s)  # fmt: skip
        if self._mode is Mode.LEAD:
            self._run_events(t_s)
        elif self._mode is Mode.FOLLOW and leader_view is not None:
            self._adopt_shape(t_s, leader_view)
        target = self._target(t_s, own, leader_view, leader_age_s)
        ref, approaching = self._approach(own, target)
        ref, active = self._separate(own, ref)
        finished = self._finished(leader_view)
        if finished and self._mode is not Mode.DONE:
            self._notes.append(f"troop mission over at mission time {self._mission_t:.1f} s")
            self._mode = Mode.DONE
        notes, self._notes = tuple(self._notes), []  # and request_shape's since the last tick
        return MemberOutput(
            reference=ref,
            mode=self._mode,
            leader=self._leader,
            mission_t_s=self._mission_t,
            finished=finished,
            land_now=self._mode is Mode.LAND,
            separation_active=active,
            approaching=approaching,
            notes=notes,
        )

    def _run_events(self, t_s: float) -> None:
        events = self.plan.spec.events
        while self._next_event < len(events) and events[self._next_event].t_s <= self._mission_t:
            e = events[self._next_event]
            self._next_event += 1
            if self.in_transition(t_s):
                self._notes.append(f"event at {e.t_s:g} s skipped: a shape change is running")
                continue
            self._begin_shape(t_s, e.shape, e.spacing_m or self.spacing_m,
                              (self.generation + 1) % 65536)  # fmt: skip

    def _adopt_shape(self, t_s: float, leader: PeerView) -> None:
        if leader.generation == self.generation:
            return
        if not 0 <= leader.shape_code < len(SHAPES):
            return
        shape = SHAPES[leader.shape_code]
        spacing = leader.spacing_m if leader.spacing_m > 0.0 else self.spacing_m
        if self.plan.shape_problem(shape, spacing) is not None:
            return  # a shape this member cannot fly safely: keep the current one
        self._begin_shape(t_s, shape, spacing, leader.generation)
        events = self.plan.spec.events
        while self._next_event < len(events) and events[self._next_event].t_s <= self._mission_t:
            self._next_event += 1

    def _own_offset(self, t_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Own offset, own offset rate and the leader's offset [m, m/s, m] (formation frame)."""
        off, rate = self._offsets_at(t_s)
        lead = self._leader if self._leader is not None else self.member
        return off[self.member], rate[self.member], off[lead]

    def _target(
        self, t_s: float, own: OwnState, leader: PeerView | None, age_s: float
    ) -> ReferenceSample:
        """The reference before approach and separation; ``leader``'s view is ``age_s``
        [s] old."""
        frame = self.plan.spec.frame
        yaw = self.plan.yaw_rad
        if self._mode is Mode.LEAD:
            off, rate, _ = self._own_offset(t_s)
            p = self.plan.path.reference.sample(max(self._mission_t, 0.0))
            if frame in ("mission", "heading"):
                return _lead_target(p, off, rate, frame == "heading")
            r = rotate_offsets_ned_m(np.vstack([off, rate]), p.yaw_rad, frame)
            return ReferenceSample(p.pos_ned_m + r[0], p.vel_ned_m_s + r[1], p.acc_ned_m_s2,
                                   p.yaw_rad)  # fmt: skip
        if self._mode is Mode.FOLLOW and leader is not None:
            fast = self._follow_target(t_s, leader, age_s)
            if fast is not None:
                return fast
            off, rate, lead_off = self._own_offset(t_s)
            age = age_s
            a = self._known.acc_of(leader.member)
            pos = leader.pos_ned_m + leader.vel_ned_m_s * age + 0.5 * a * age * age
            yaw_l = leader.yaw_rad + leader.yaw_rate_rad_s * age
            state = PeerState(pos, leader.vel_ned_m_s + a * age, a, yaw_rad=yaw_l,
                              yaw_rate_rad_s=leader.yaw_rate_rad_s)  # fmt: skip
            ref = follower_reference(state, off - lead_off, frame)
            dv = rotate_offsets_ned_m(rate[None, :], yaw_l, frame)[0]
            return ReferenceSample(ref.pos_ned_m, ref.vel_ned_m_s + dv, ref.acc_ned_m_s2, yaw)
        assert self._hold_ned_m is not None
        return ReferenceSample(self._hold_ned_m, np.zeros(3), np.zeros(3), yaw)

    def _follow_target(self, t_s: float, leader: PeerView, age_s: float) -> ReferenceSample | None:
        """The FOLLOW branch of :meth:`_target` in floats: the same operations in the same
        order as the array code below it, so the same bits
        (tests/formation/test_member_target_equivalence.py). None when anything is
        unusual (not float arrays of 3, a frame other than mission/heading, a value
        that is not finite): then the array code runs, with its checks and errors."""
        frame = self.plan.spec.frame
        heading = frame == "heading"
        if not (heading or frame == "mission"):
            return None
        lp = _floats3(leader.pos_ned_m)
        lv = _floats3(leader.vel_ned_m_s)
        if lp is None or lv is None:
            return None
        off, rate, lead_off = self._own_offset(t_s)
        ox, oy, oz = off.tolist()
        lx, ly, lz = lead_off.tolist()
        rx, ry, rz = rate.tolist()
        px, py, pz = lp
        vx, vy, vz = lv
        ax, ay, az = self._known.acc_list(leader.member)
        age = age_s
        w = leader.yaw_rate_rad_s
        # the leader's state over its age (PeerState)
        px, py, pz = (px + vx * age + 0.5 * ax * age * age, py + vy * age + 0.5 * ay * age * age,
                      pz + vz * age + 0.5 * az * age * age)  # fmt: skip
        yaw_l = leader.yaw_rad + w * age
        vx, vy, vz = vx + ax * age, vy + ay * age, vz + az * age
        # follower_reference at the offset difference, then the offset rate (NED)
        dx, dy, dz = ox - lx, oy - ly, oz - lz
        if heading:
            if not math.isfinite(yaw_l):
                return None
            c, s = math.cos(yaw_l), math.sin(yaw_l)
            dx, dy = c * dx - s * dy, s * dx + c * dy
            rx, ry = c * rx - s * ry, s * rx + c * ry
            dw = 0.0  # PeerState's yaw acceleration
            fvx, fvy, fvz = vx + w * -dy, vy + w * dx, vz + w * 0.0
            ax, ay, az = (ax + dw * -dy - w * w * dx, ay + dw * dx - w * w * dy,
                          az + dw * 0.0 - w * w * 0.0)  # fmt: skip
        else:
            fvx, fvy, fvz = vx, vy, vz
        qx, qy, qz = px + dx, py + dy, pz + dz
        qvx, qvy, qvz = fvx + rx, fvy + ry, fvz + rz
        checked = (px + py + pz + vx + vy + vz + yaw_l + w + dx + dy + dz
                   + fvx + fvy + fvz + qx + qy + qz + qvx + qvy + qvz + ax + ay + az)  # fmt: skip
        if not math.isfinite(checked):  # (or an overflowing sum of finite values)
            return None
        return ReferenceSample.of_floats(
            (qx, qy, qz), (qvx, qvy, qvz), (ax, ay, az), self.plan.yaw_rad
        )

    def _approach(self, own: OwnState, target: ReferenceSample) -> tuple[ReferenceSample, bool]:
        spec = self.plan.spec
        e = target.pos_ned_m - np.asarray(own.pos_ned_m, dtype=float)
        d = math.sqrt(e.dot(e))  # np.linalg.norm's dot and square root: the same bits
        big_l = spec.approach_distance_m
        if d <= big_l:
            return target, False
        ramp = min(1.0, (d - big_l) / big_l)
        u = e / d
        steered = (1.0 - ramp) * u + ramp * self._around_peers(own, u)  # exact at d = L
        u = steered / max(float(np.linalg.norm(steered)), 1e-9)
        # the lead shrinks as the approach speed grows, so the law's own pull on the
        # position error does not add to it: far from the target the closing speed is
        # approach_speed_m_s (relative to the target's motion), and the reference is
        # continuous where the approach mode begins (d = L: exactly the target)
        pos = np.asarray(own.pos_ned_m, dtype=float) + big_l * (1.0 - ramp) * u
        vel = target.vel_ned_m_s + spec.approach_speed_m_s * ramp * u
        return ReferenceSample(pos, vel, np.zeros(3), target.yaw_rad), True

    def _around_peers(self, own: OwnState, u: FloatArray) -> FloatArray:
        """Approach direction ``u`` (unit) steered round the nearest peer near the
        separation reach: the part of ``u`` towards the peer is removed, fully from the
        reach inwards and fading out over STEER_BAND_M beyond it, so a member whose slot
        lies beyond a peer slides round it (keeping right when it heads straight at it)
        instead of stalling against the separation term or closing on the peer."""
        p = np.asarray(own.pos_ned_m, dtype=float)
        near = self._known.nearest(p)
        if near is None:
            return u
        rel = self._known.pos_of(near) - p
        dist = float(np.linalg.norm(rel))
        reach = self.plan.separation.activation_distance_m
        x = (reach + STEER_BAND_M - dist) / STEER_BAND_M  # 0 at reach + band, 1 at reach
        w = 1.0 if x >= 1.0 else (0.0 if x <= 0.0 else x * x * (3.0 - 2.0 * x))
        if w == 0.0 or dist < 1e-9:
            return u
        n = rel / dist
        towards = float(u @ n)
        if towards <= 0.0:
            return u
        v = u - w * towards * n
        norm = float(np.linalg.norm(v))
        if norm < 0.3:  # straight at the peer: go round on the right of the line of sight
            right = np.array([-n[1], n[0], 0.0])
            v = v + (0.3 - norm) * (right / max(float(np.linalg.norm(right)), 1e-9))
            norm = float(np.linalg.norm(v))
        return v / norm

    def _separate(self, own: OwnState, ref: ReferenceSample) -> tuple[ReferenceSample, bool]:
        if not self._known.order:
            return ref, False
        # the followers give way; the leader only at the limit
        params = self._leader_separation if self._mode is Mode.LEAD else self.plan.separation
        op, ov = _floats3(own.pos_ned_m), _floats3(own.vel_ned_m_s)
        if (
            op is not None
            and ov is not None
            and math.isfinite(op[0] + op[1] + op[2] + ov[0] + ov[1] + ov[2])
            and self._known.all_farther_than(
                op[0], op[1], op[2], params.activation_distance_m + SEPARATION_SURE_M
            )
        ):
            return ref, False  # no peer within reach: the term below is zero, inactive
        own_pos = _checked3(own.pos_ned_m, "own_pos_ned_m")
        own_vel = _checked3(own.vel_ned_m_s, "own_vel")
        pos, vel = self._known.extrapolated()
        if not (_all_finite(pos) and _all_finite(vel)):
            raise ValueError("peer positions and velocities must be finite")
        c = separation_correction_rows(own_pos, pos, params, own_vel, vel)
        if not c.active:
            return ref, False
        return ReferenceSample(ref.pos_ned_m + c.dpos_ned_m, ref.vel_ned_m_s + c.dvel_ned_m_s,
                               ref.acc_ned_m_s2 + c.dacc_ned_m_s2, ref.yaw_rad), True  # fmt: skip

    def _finished(self, leader: PeerView | None) -> bool:
        if self._mode is Mode.DONE:
            return True
        if self._mode is Mode.LAND or self._mission_t < 0.0:
            return False
        if leader is not None and leader.mode == Mode.DONE and self._mode is Mode.FOLLOW:
            return True
        return self._mission_t >= self.plan.path.duration_s
