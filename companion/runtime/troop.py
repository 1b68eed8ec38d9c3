"""The formation part of one companion's loop: the swarm link plus the member's logic.

Per tick, in this order (the loop calls them):

1. :meth:`TroopRuntime.begin_tick`: drain the swarm link, answer shape commands, and
   build the peers' views (:class:`companion.formation.member.PeerView`).
2. :meth:`TroopRuntime.step` (from the flight sequence's mission phase): the member's
   reference and mode.
3. :meth:`TroopRuntime.end_tick`: publish the own state when due (every phase with a
   position, so peers know this member is alive), one ``troop.csv`` row.

Ages and determinism. With ``clock = "autopilot"`` the peers' samples carry the
autopilot time of the state (one simulated clock for the whole SITL world), so a view
uses the newest sample stamped *before* this tick and its age is ``tick - stamp``; in
lockstep each member publishes at ticks that are multiples of the publish period, and
before answering a tick it waits (up to ``LOCKSTEP_WAIT_S`` of wall time) for the
samples every live peer published before that tick. A peer publishes before its
set-point, and the SITL does not start the next tick before every set-point is in, so
the wait is only for the loopback delivery: every member sees the same samples at the
same ticks and a lockstep run repeats. A member whose companion ends repeats its last
sample with phase DONE (:meth:`TroopRuntime.leave`); a peer whose newest sample says
DONE is not waited for (before, each of the last ticks waited the whole
``LOCKSTEP_WAIT_S`` for it until it was ``leader_timeout_s`` old). A peer that a wait
timed out on (a crashed companion says no goodbye) is not waited for again until it
publishes a newer sample (``_stall``). Far peers
(companion.formation.far_peers) are waited for only at their periods' boundaries. With
``clock = "wall"`` (the field: separate autopilot clocks) the newest sample is used and
its age is measured on the receive time (``time.monotonic()``).

Cost per tick. The peers' views are kept from tick to tick in a
:class:`~companion.formation.peer_frame.PeerFrame`: the link's peers are looked up
again only when it has stored a sample since the last look (its ``rx_samples``
counter; a link without that counter is looked up every tick) or when a sample held
back as stamped at or after the tick may have become usable; a view is built only for
a peer whose sample changed; the ages of all the views and the lockstep wait's test
are a few numpy operations. A tick without a new sample thus costs nearly the same
whatever the troop size.
"""

from __future__ import annotations

import bisect
import contextlib
import csv
import math
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import TextIO

import numpy as np

from companion.formation.far_peers import (
    BoundaryState,
    far_period_error,
    is_near,
    period_start_ms,
)
from companion.formation.member import MemberOutput, Mode, OwnState, PeerView, TroopMember
from companion.formation.peer_frame import MEMBER_IDS, PeerFrame
from companion.formation.plan import TroopPlan
from companion.formation.shapes import SHAPES
from companion.link.telemetry import VehicleState
from companion.runtime.clock import Tick
from companion.runtime.logs import RunLogs
from companion.swarm.codes import PhaseCode
from companion.swarm.link import SwarmLink
from companion.swarm.sample import ShapeCommand, SwarmSample
from companion.swarm.wire import wire_state

LOCKSTEP_WAIT_S = 0.25
"""Longest wall wait for a live peer's sample in lockstep [s]."""
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5

_DONE = int(PhaseCode.DONE)
"""the phase of a peer's last sample when it left (:meth:`TroopRuntime.leave`)"""
_MODE_NAMES = {mode: mode.name.lower() for mode in Mode}
"""troop.csv's ``mode`` of each mode."""


_CSV_FIELDS = (
    "t_s", "stamp_ms", "phase", "mode", "leader", "mission_t_s", "slot", "shape",
    "generation", "spacing_m", "peers_fresh", "separation_active", "approaching", "transition",
    "ref_n_m", "ref_e_m", "ref_d_m",
)  # fmt: skip


class NullSwarmLink:
    """The swarm link of a troop of one (no ``[swarm] publish``): sends and hears nothing."""

    def __init__(self) -> None:
        self.counters: dict[str, int] = {}

    def open(self) -> None: ...
    def close(self) -> None: ...
    def poll(self, now_wall_s: float | None = None) -> int:
        return 0

    def wait(self, timeout_s: float) -> None: ...
    def publish(
        self, s: SwarmSample, skip: frozenset[int] = frozenset(), heartbeat: bool = True
    ) -> None: ...
    def peer_ids(self) -> list[int]:
        return []

    def newest(self) -> list[SwarmSample]:
        return []

    def latest(self, sysid: int, before_stamp_ms: int | None = None) -> SwarmSample | None:
        return None

    def take_commands(self) -> list[ShapeCommand]:
        return []

    def answer(self, cmd: ShapeCommand, result: int, text: str = "") -> None: ...


class TroopRuntime:
    """Swarm link + :class:`TroopMember` for one companion (see the module docstring).

    Args:
        plan: the troop plan (from the shared mission file).
        member: this member's identity (the config's ``[formation] slot``).
        link: the swarm link (opened by :meth:`open`).
        logs: the run's logs (events; ``troop.csv`` goes in their folder).
        stamp_ages: ages from the peers' autopilot stamps (clock "autopilot").
        lockstep: wait for live peers' samples before each tick (see module docstring).
        publish_hz: publish rate [Hz].
    """

    def __init__(
        self,
        plan: TroopPlan,
        member: int,
        link: SwarmLink,
        logs: RunLogs,
        *,
        stamp_ages: bool,
        lockstep: bool,
        publish_hz: float,
    ) -> None:
        self.plan = plan
        self.member = TroopMember(plan, member)
        self.member_id = member
        self.link = link
        self.logs = logs
        self.stamp_ages = stamp_ages
        self.lockstep = lockstep
        self.period_ms = max(1, round(1000.0 / publish_hz))
        spec = plan.spec
        self.far_peer_m = spec.far_peer_m
        """far peers get only each period's first publish beyond this (0: off) [m]"""
        far = spec.far_peer_m > 0.0 and not isinstance(link, NullSwarmLink)
        self.far_every = spec.far_peer_every if far else 1
        self.far_period_ms = self.period_ms * self.far_every
        self._far_period_s = self.far_period_ms / 1000.0
        why = far_period_error(self.far_every, publish_hz, spec.leader_timeout_s)
        if self.far_every > 1 and why is not None:
            raise ValueError(f"far_peer_every: {why}")
        self._boundary: int | None = None
        """the stamp of the current period's boundary publish, or None (not published at
        one yet) [ms]"""
        self._own_boundary: dict[int, BoundaryState] = {}
        """our own state at the last boundaries, as the wire carries it, by stamp [ms]"""
        self._skip: frozenset[int] = frozenset()
        self._skip_of: int | None = None  # the boundary the skip set is for
        self._near: dict[int, bool] = {}  # sysid -> near, this period (receiving side)
        self._near_of: int | None = None  # the boundary of those decisions
        self._publishes = 0  # wall clock: counts publishes for the periods
        self._last_far_slot: int | None = None
        self.frame = PeerFrame()
        """The peers' views (by member id), kept from tick to tick."""
        self.last: MemberOutput | None = None
        self._tick: Tick | None = None
        self._next_publish_wall = -math.inf
        self._last_slot: int | None = None
        self._csv_file: TextIO | None = None
        self._csv: csv.writer | None = None  # type: ignore[valid-type]
        self.commands_accepted = 0
        self.commands_refused = 0
        self.samples_sent = 0
        self.peer_waits_timed_out = 0
        """lockstep ticks that went on without a live peer's sample (LOCKSTEP_WAIT_S)"""
        self._stalled: dict[int, int] = {}
        """sysid -> the newest stamp [ms] of a peer whose sample a wait timed out on; not
        waited for again until it publishes a newer one (``_wait_for_peers``)"""
        self._peers_in: tuple[int, int, int | None] | None = None
        """(expected, boundary, rx_samples) of the last wait that found every due sample
        in: a later tick with the same three has nothing to wait for (``_wait_for_peers``)"""
        self._last_sent: SwarmSample | None = None
        self._view_sample: dict[int, SwarmSample] = {}  # member -> sample of its view
        self._view_time = np.zeros(MEMBER_IDS)  # stamp_ms, or received_wall_s (wall clock)
        self._newest_ms: list[int] = []  # the peers' newest stamps [ms], sorted
        self._scanned_rx: int | None = None  # the link's rx_samples at the last look-up
        self._scanned_ms: int | None = None  # the tick stamp of that look-up [ms]
        self._held_back = False  # a sample stamped at/after that tick (not usable then)
        self._row_phase: int | None = None  # phase code of the row publish_tick left

    @property
    def views(self) -> Mapping[int, PeerView]:
        """This tick's views ``{member: view}`` (current ages; built on access)."""
        return self.frame.mapping()

    def open(self, run_dir: Path) -> None:
        """Bind the swarm link (ConnectionError with the address when it cannot)."""
        self.link.open()
        self._csv_file = open(run_dir / "troop.csv", "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(_CSV_FIELDS)

    def leave(self) -> None:
        """Tell the peers we publish no more (the companion is ending): our last sample
        once more, to every peer, with the same stamp and phase DONE. A peer in lockstep
        then stops waiting for our samples at once (``_wait_for_peers``) instead of for
        ``leader_timeout_s``; the repeated stamp replaces the sample it had, and nothing
        but the phase changes. Not on a crash (nobody says goodbye then)."""
        last = self._last_sent
        if last is None or last.phase == int(PhaseCode.DONE):
            return
        # a closed link, or a state that did not fit: nothing to repeat
        with contextlib.suppress(ConnectionError, ValueError):
            self.link.publish(replace(last, phase=int(PhaseCode.DONE)), heartbeat=False)
        self._last_sent = replace(last, phase=int(PhaseCode.DONE))

    def close(self) -> None:
        self.link.close()
        if self._csv_file is not None:
            self._csv_file.close()
            self._csv_file = None

    # --- per tick -------------------------------------------------------------------------

    def begin_tick(self, tick: Tick) -> None:
        """Receive, answer commands, and update the peers' views for ``tick``."""
        self._tick = tick
        self.link.poll(time.monotonic())
        if self.lockstep:
            self._wait_for_peers(tick)
        for cmd in self.link.take_commands():
            self._command(cmd, tick)
        self._look_up(tick)
        now = time.monotonic()
        f = self.frame
        if self.stamp_ages:
            np.maximum(0.0, (tick.stamp_ms - self._view_time) / 1000.0, out=f.age_s)
        else:
            np.maximum(0.0, now - self._view_time, out=f.age_s)

    def _wait_for_peers(self, tick: Tick) -> None:
        """Wait (up to LOCKSTEP_WAIT_S) until every live peer's newest sample is stamped
        at or after the last publish time before ``tick``."""
        expected = ((tick.stamp_ms - 1) // self.period_ms) * self.period_ms
        boundary = period_start_ms(expected, self.far_period_ms)
        counters = self.link.counters
        rx = counters.get("rx_samples")  # None: a link that does not count (never skip)
        if rx is not None and self._peers_in == (expected, boundary, rx):
            # every sample due was in at an earlier tick, and none came since: still in
            # (a later tick can only make a peer not live, never missing again)
            self._look_up(tick)
            return
        timeout_ms = self.plan.spec.leader_timeout_s * 1000.0
        deadline = time.monotonic() + LOCKSTEP_WAIT_S
        while True:
            rx = counters.get("rx_samples")  # samples arrive in link.poll / link.wait only
            self._look_up(tick)
            if expected != boundary:  # far peers sent only the boundary's
                missing = self._far_missing(tick.stamp_ms, expected, boundary, timeout_ms)
            else:
                # the newest stamp below `expected` is the live one if any is (the youngest)
                newest = self._newest_ms
                i = bisect.bisect_left(newest, expected)
                missing = i > 0 and tick.stamp_ms - newest[i - 1] < timeout_ms
            remaining = deadline - time.monotonic()
            if not missing:
                self._peers_in = None if rx is None else (expected, boundary, rx)
                return
            if remaining <= 0.0:
                self.peer_waits_timed_out += 1
                self._stall(tick, expected, boundary, timeout_ms)
                return
            self.link.wait(min(remaining, 0.02))

    def _stall(self, tick: Tick, expected: int, boundary: int, timeout_ms: float) -> None:
        """A wait timed out: the live peers still missing (``_is_missing``) are not waited
        for again until they publish a newer sample. A crashed companion says no goodbye,
        and would otherwise cost ``LOCKSTEP_WAIT_S`` at every tick until its samples are
        ``leader_timeout_s`` old (up to 12 s of wall time per member); a peer that was
        only slow is waited for again from its next sample on (``_look_up``)."""
        for s in self.link.newest():
            if self._is_missing(s, tick.stamp_ms, expected, boundary, timeout_ms):
                self._stalled[s.sysid] = s.stamp_ms
                self.logs.event(
                    tick.t_s,
                    f"swarm: no sample from sysid {s.sysid} (member {s.member}) newer than "
                    f"{s.stamp_ms} ms after {LOCKSTEP_WAIT_S:.2f} s of waiting; not waited "
                    f"for until it publishes again",
                )
        self._scanned_rx = None  # the next look-up leaves the stalled peers out

    def _far_missing(self, stamp_ms: int, expected: int, boundary: int, timeout_ms: float) -> bool:
        """Between boundaries: is a live peer's sample missing (``_is_missing``)?"""
        return any(
            self._is_missing(s, stamp_ms, expected, boundary, timeout_ms)
            for s in self.link.newest()
        )

    def _is_missing(
        self, s: SwarmSample, stamp_ms: int, expected: int, boundary: int, timeout_ms: float
    ) -> bool:
        """Is a sample of the peer whose newest is ``s`` due before tick ``stamp_ms`` and not
        in? Not when ``s`` is stamped at or after ``expected``, is ``timeout_ms`` old (not
        live), says DONE (left) or is the one a wait stalled on (``_stall``). Between
        boundaries a near peer's is due at ``expected``, a far one's at ``boundary`` [ms]
        (companion.formation.far_peers; near decided once per period)."""
        if s.stamp_ms >= expected or stamp_ms - s.stamp_ms >= timeout_ms or s.phase == _DONE:
            return False
        if self._stalled and self._stalled.get(s.sysid) == s.stamp_ms:
            return False
        if expected == boundary:
            return True
        if self._near_of != boundary:
            self._near, self._near_of = {}, boundary
        near = self._near.get(s.sysid)
        if near is None:
            near = self._near[s.sysid] = self._is_near(s.sysid, boundary)
        return s.stamp_ms < (expected if near else boundary)

    def _is_near(self, sysid: int, boundary: int) -> bool:
        """Do we and peer ``sysid`` exchange every publish of the period that starts at
        ``boundary`` [ms]? From both states at the boundary (lockstep: exactly those
        stamped ``boundary``, so both sides decide alike; else the peer's newest)."""
        own = self._own_boundary.get(boundary)
        if self.lockstep:
            s = self.link.latest(sysid, boundary + 1)
            if s is not None and s.stamp_ms != boundary:
                s = None
        else:
            s = self.link.latest(sysid)
        peer = None if s is None else _boundary_state(s)
        return is_near(own, peer, self.far_peer_m, self._far_period_s)

    def _look_up(self, tick: Tick) -> None:
        """Look the peers up in the link when their views may have changed (module
        docstring): each one's newest stamp, and the sample of its view (the newest
        stamped before ``tick`` with autopilot stamps, else the newest). A sample that
        changed rewrites its member's row of the frame (the view is built from it when
        asked for)."""
        rx = self.link.counters.get("rx_samples")
        last_ms = self._scanned_ms
        due = (
            rx is None
            or rx != self._scanned_rx
            or last_ms is None
            or (self.stamp_ages and tick.stamp_ms != last_ms
                and (self._held_back or tick.stamp_ms < last_ms))
        )  # fmt: skip
        if not due:
            return
        link = self.link
        before = tick.stamp_ms if self.stamp_ages else None
        claims: dict[int, SwarmSample] = {}  # member -> sample, in sysid order (the views')
        held_back = False
        newest = []
        stalled = self._stalled
        for s in link.newest():
            if stalled and stalled.get(s.sysid, s.stamp_ms) != s.stamp_ms:
                del stalled[s.sysid]  # a stalled peer publishes again: waited for again
                self.logs.event(tick.t_s, f"swarm: sysid {s.sysid} publishes again")
            if s.phase != _DONE and not (stalled and s.sysid in stalled):
                newest.append(s.stamp_ms)  # left (DONE) or stalled: not waited for
            if before is not None and s.stamp_ms >= before:
                held_back = True
                older = link.latest(s.sysid, before)
                if older is None:
                    continue
                s = older
            claims[s.member] = s
        newest.sort()
        self._newest_ms = newest
        f = self.frame
        for member, s in claims.items():
            if self._view_sample.get(member) is not s:
                self._view_sample[member] = s
                self._view_time[member] = s.stamp_ms if self.stamp_ages else s.received_wall_s
                f.put_source(member, s.pos_ned_m, s.vel_ned_m_s, s, _view)
        f.set_present(list(claims))
        self._scanned_rx, self._scanned_ms, self._held_back = rx, tick.stamp_ms, held_back

    def _command(self, cmd: ShapeCommand, tick: Tick) -> None:
        code, spacing = cmd.shape_code, cmd.spacing_m
        if not 0 <= code < len(SHAPES):
            why: str | None = f"unknown shape code {code}"
        else:
            why = self.member.request_shape(SHAPES[code], spacing, tick.t_s)
        name = SHAPES[code] if 0 <= code < len(SHAPES) else str(code)
        if why is None:
            self.commands_accepted += 1
            self.link.answer(cmd, MAV_RESULT_ACCEPTED, f"formation: {name} accepted")
            self.logs.event(tick.t_s, f"shape command accepted: {name}")
        else:
            self.commands_refused += 1
            self.link.answer(cmd, MAV_RESULT_DENIED, f"formation: {why}")  # the link cuts
            self.logs.event(tick.t_s, f"shape command refused ({name}): {why}")

    def step(self, state: VehicleState) -> MemberOutput:
        """The member's output for the current tick (mission phase only)."""
        assert self._tick is not None
        own = OwnState(state.pos_ned_m, state.vel_ned_m_s, float(state.euler_rad[2]))
        out = self.member.step_frame(self._tick.t_s, own, self.frame)
        for line in out.notes:
            self.logs.event(self._tick.t_s, line)
        self.last = out
        return out

    def end_tick(self, state: VehicleState | None, phase_code: int, health: int) -> None:
        """Publish the own state when due and write the ``troop.csv`` row
        (:meth:`publish_tick`, then :meth:`write_row`)."""
        self.publish_tick(state, phase_code, health)
        self.write_row()

    def publish_tick(self, state: VehicleState | None, phase_code: int, health: int) -> None:
        """Publish the own state when due. The loop calls it before the tick's set-point
        (peers in lockstep rely on it); the ``troop.csv`` row of the tick,
        :meth:`write_row`, may come after the set-point."""
        tick = self._tick
        self._row_phase = None
        if tick is None or state is None:
            return
        self._row_phase = phase_code
        due = self._due(tick)
        out = self.last
        m = self.member
        mission_t = out.mission_t_s if out is not None and out.mission_t_s >= 0.0 else -1.0
        if due:
            sample = SwarmSample(
                sysid=0,  # filled in by the link
                stamp_ms=int(tick.stamp_ms),  # the tick time: peers wait on this grid
                pos_ned_m=np.asarray(state.pos_ned_m, dtype=float),
                vel_ned_m_s=np.asarray(state.vel_ned_m_s, dtype=float),
                roll_rad=float(state.euler_rad[0]),
                pitch_rad=float(state.euler_rad[1]),
                yaw_rad=float(state.euler_rad[2]),
                yaw_rate_rad_s=0.0,
                member=self.member_id,
                slot=m.slot,
                phase=phase_code,
                decision=int(m.mode) if out is not None else int(Mode.WAIT),
                shape_code=m.shape_code,
                shape_generation=m.generation,
                mission_t_s=mission_t,
                health=health,
                spacing_m=float(m.spacing_m),
            )
            self._last_sent = sample
            if self.far_every == 1:
                self.link.publish(sample)
            else:
                skip = self._far_skip(tick, sample)
                self.link.publish(sample, skip, heartbeat=not skip)
            self.samples_sent += 1

    def _far_skip(self, tick: Tick, sample: SwarmSample) -> frozenset[int]:
        """The far peers' sysids not to send ``sample`` to: none at a period's boundary
        (whose state is then kept), else those :func:`is_near` says are far, decided
        once per period (companion.formation.far_peers)."""
        if self._is_boundary(tick):
            b = self._boundary = int(tick.stamp_ms)
            try:
                pos, vel = wire_state(
                    sample.pos_ned_m.tolist(), sample.vel_ned_m_s.tolist(), sample.yaw_rad,
                    self.link.frame,
                )  # fmt: skip
            except ValueError:  # does not fit the message: the publish will say so
                return frozenset()
            own = self._own_boundary
            own[b] = BoundaryState(self.link.sysid, pos, vel, sample.decision == int(Mode.LEAD))
            for old in [k for k in own if k < b - self.far_period_ms]:
                del own[old]
            return frozenset()
        cur = self._boundary
        if cur is None or (
            self.lockstep and cur != period_start_ms(tick.stamp_ms, self.far_period_ms)
        ):  # not published at this period's boundary: nothing is far
            return frozenset()
        if self._skip_of != cur:
            self._skip_of = cur
            self._skip = frozenset(
                sysid for sysid in self.link.peer_ids() if not self._is_near(sysid, cur)
            )
        return self._skip

    def _is_boundary(self, tick: Tick) -> bool:
        """Is this publish the first of a far period? Lockstep: on the far grid;
        speed-up: the first in a new far slot of autopilot time; wall clock: every
        ``far_every``-th publish."""
        if self.stamp_ages:
            first, self._last_far_slot = _first_in_slot(
                tick.stamp_ms, self.far_period_ms, self.lockstep, self._last_far_slot
            )
            return first
        self._publishes += 1
        return (self._publishes - 1) % self.far_every == 0

    def write_row(self) -> None:
        """The ``troop.csv`` row of the tick :meth:`publish_tick` published for (none when
        it had no state, or the member no output this tick)."""
        phase_code, self._row_phase = self._row_phase, None
        tick = self._tick
        out = self.last
        if phase_code is None or tick is None or self._csv is None or out is None:
            return
        m = self.member
        rn, re, rd = out.reference.pos_ned_m.tolist()
        f = self.frame
        fresh = int(np.count_nonzero(f.age_s[f.order_idx] < self.plan.spec.leader_timeout_s))
        cells = (
            f"{tick.t_s:.3f}", tick.stamp_ms, phase_code, _MODE_NAMES[out.mode],
            "" if out.leader is None else out.leader, f"{out.mission_t_s:.3f}", m.slot,
            m.shape, m.generation, f"{m.spacing_m:g}", fresh, int(out.separation_active),
            int(out.approaching), int(m.in_transition(tick.t_s)), f"{rn:.3f}", f"{re:.3f}",
            f"{rd:.3f}",
        )  # fmt: skip
        self._csv.writerow(cells)
        self.last = None

    def _due(self, tick: Tick) -> bool:
        """Publish now? Lockstep: at stamps on the period grid; speed-up: once per period
        of autopilot time; wall clock: once per period of wall time."""
        if self.stamp_ages:
            first, self._last_slot = _first_in_slot(
                tick.stamp_ms, self.period_ms, self.lockstep, self._last_slot
            )
            return first
        now = time.monotonic()
        if now < self._next_publish_wall:
            return False
        self._next_publish_wall = max(now, self._next_publish_wall + self.period_ms / 1000.0)
        return True

    def summary(self) -> dict[str, object]:
        m = self.member
        return {
            "member": self.member_id,
            "mode": m.mode.name.lower(),
            "slot": m.slot,
            "shape": m.shape,
            "generation": m.generation,
            "samples_sent": self.samples_sent,
            "peer_waits_timed_out": self.peer_waits_timed_out,
            "commands_accepted": self.commands_accepted,
            "commands_refused": self.commands_refused,
            "link": dict(self.link.counters),
        }


def _first_in_slot(
    stamp_ms: int, period_ms: int, lockstep: bool, last_slot: int | None
) -> tuple[bool, int | None]:
    """(is the tick at ``stamp_ms`` the first of its ``period_ms`` slot of autopilot
    time?, the slot to remember). Lockstep: a tick on the grid (every member alike);
    speed-up: the first tick seen in a new slot."""
    if lockstep:
        return stamp_ms % period_ms == 0, last_slot
    slot = stamp_ms // period_ms
    return slot != last_slot, slot


def _boundary_state(s: SwarmSample) -> BoundaryState:
    """A peer's sample as :func:`is_near` takes it."""
    return BoundaryState(
        s.sysid,
        tuple(s.pos_ned_m.tolist()),
        tuple(s.vel_ned_m_s.tolist()),
        s.decision == int(Mode.LEAD),
    )


def _view(s: SwarmSample, age_s: float) -> PeerView:
    """The member's view of sample ``s``, ``age_s`` [s] old."""
    return PeerView(
        member=s.member,
        pos_ned_m=np.asarray(s.pos_ned_m, dtype=float),
        vel_ned_m_s=np.asarray(s.vel_ned_m_s, dtype=float),
        age_s=age_s,
        yaw_rad=s.yaw_rad,
        yaw_rate_rad_s=s.yaw_rate_rad_s,
        slot=s.slot,
        mode=s.decision,
        shape_code=s.shape_code,
        generation=s.shape_generation,
        spacing_m=s.spacing_m,
        mission_t_s=s.mission_t_s,
    )
