"""Lockstep, pipelined: each vehicle is stepped as soon as its own answer is in.

The one-step loop (``Sitl.frame``, five frames per 20 ms tick for every vehicle, then
wait for every answer) makes the SITL and the companions take turns: while the SITL
computes a tick nobody else has work, and while the companions compute their answers
the SITL waits. Here a vehicle at tick ``T`` whose participant answered ``T`` (or that
has none: not a participant, or dropped) is flown through the tick's frames and sent
its telemetry while the other companions may still be computing, so the two sides
overlap on the cores.

Rules:

- A vehicle may be stepped only while no vehicle is a whole tick behind it (every
  vehicle is at the world's tick ``T`` or at ``T + 1``). When the last vehicle of tick
  ``T`` has been flown, the world finishes the tick: contacts are checked frame by frame
  on the positions recorded, the ground-truth rows are written, and the tick's events
  are written in the order the one-step loop records them (``RunLog.hold_events``).
- Each vehicle's messages are handled at its own time, before it moves, as before.
- A participant whose companion said it powers off (HEARTBEAT MAV_STATE_POWEROFF, what
  a companion sends as it ends) is dropped when it is waited for, without the timeout;
  once every participant has, the world flies the tick in flight for every vehicle
  (some ended ones may have flown it already: the end does not depend on when the
  goodbyes arrived) and stops advancing until one comes back (no free-running tail
  after a fleet has landed).

Each vehicle's flight is the one-step loop's, to the bit, and so are its tlog, the
ground-truth CSVs and events.jsonl (tests/sitl/test_lockstep_pipeline.py): inside the
SITL vehicles do not act on each other. One thing differs by design: a contact is known
only once every vehicle has flown the frame, so its STATUSTEXT reaches the vehicles with
the next tick's telemetry instead of this one's.

A tick in which no firmware of the group steps after its first frame (PX4 firmwares
step at the start of each 20 ms position-loop period and after a message: the lockstep
tick's frames when both are 20 ms; sitl_sim/server.py ``_step_firmwares``) is flown in
one numba call (sitl_sim/frames_kernel.py ``fly_frames``: the per-frame calls' bits),
and the telemetry and ground truth read each frame's recorded state. Otherwise, for
example with ArduCopter firmwares, which step every frame, the frames go one by one.

Letting vehicles run further ahead (up to the swarm's publish period) measured no faster
with 3 or 28 vehicles (bench/README.md), so one tick it is.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from sitl_sim.firmware.api import Severity
from sitl_sim.frames_kernel import fly_frames
from sitl_sim.physics import layout as L

if TYPE_CHECKING:
    from sitl_sim.server import Sitl


class Pipeline:
    """The pipelined lockstep loop of one :class:`~sitl_sim.server.Sitl` (module doc).

    Build it once the world has started (every participant answered tick 0), then
    :meth:`run`.
    """

    def __init__(self, sitl: Sitl, frames_per_tick: int) -> None:
        self.sitl = sitl
        self.frames = frames_per_tick
        n = sitl.cfg.n
        self.n = n
        self.ppa = sitl.rates.physics_per_attitude
        self.dt_s = sitl.world.dt_s
        self.tick_steps = frames_per_tick * self.ppa
        self.base_steps = sitl.world.steps
        """the world's integration steps at tick 0 of the pipeline"""
        self.ticks = [0] * n
        """ticks each vehicle has flown"""
        self.world_tick = 0
        """ticks every vehicle has flown (the world's clock)"""
        self._pos = np.empty((frames_per_tick, n, 3))
        """each frame's positions this tick, for the contact checks [m]"""
        self._pending: list[list[str]] = [[] for _ in range(n)]
        """contact STATUSTEXTs for each vehicle's next step"""
        self._due: list[bool] = []
        self._rows: dict[int, tuple[list, list, list, list]] = {}
        """the ground-truth rows due this tick, by frame: each vehicle's state values,
        PWM, armed, mode as it flies the frame"""
        self._xs = np.zeros((frames_per_tick, n, L.STATE_SIZE))
        self._pwm = np.zeros((frames_per_tick, n, 4))
        """each frame's end state and PWM of the vehicles flown in one call (fly_frames)"""
        self.split_ticks = 0
        """ticks the vehicles flew in more than one group (the overlap happened)"""
        self._groups_this_tick = 0
        self._plan_tick()
        sitl.log.hold_events()

    def _time_s(self, i: int) -> float:
        return (self.base_steps + self.ticks[i] * self.tick_steps) * self.dt_s

    def _plan_tick(self) -> None:
        """The ground-truth rows due in the world's current tick (one run of frames)."""
        s0 = self.base_steps + self.world_tick * self.tick_steps
        times = [(s0 + (f + 1) * self.ppa) * self.dt_s for f in range(self.frames)]
        self._due = self.sitl.log.plan_state_rows(times)
        n = self.n
        self._rows = {
            f: ([[]] * n, [[]] * n, [False] * n, [""] * n) for f, d in enumerate(self._due) if d
        }

    # --- stepping ----------------------------------------------------------------------

    def _one_call(self, frame0: int, group: list[int]) -> bool:
        """The tick from attitude frame ``frame0`` needs no firmware step of ``group``
        after its first frame (no position-loop period starts inside it, and no firmware
        wants every frame; no message is read during a step), so its frames can be
        flown in one call."""
        outer = self.sitl._outer_frames
        every = self.sitl._fw_every
        return all((frame0 + f) % outer for f in range(1, self.frames)) and not any(
            every[i] for i in group
        )

    def _frame_done(
        self,
        f: int,
        t: float,
        group: list[int],
        rows: np.ndarray,
        xs: np.ndarray,
        pwm_us: np.ndarray,
    ) -> None:
        """``group`` (``rows``) flew frame ``f`` of the tick, to ``t`` [s], ending at the
        states ``xs`` (N, STATE_SIZE) and PWM ``pwm_us`` (N, 4) (the world's arrays, or
        the frame's record from :func:`fly_frames`): the positions for the contact
        checks, each vehicle's telemetry due, the ground-truth rows due."""
        sitl = self.sitl
        endpoints, firmwares, telemetry = sitl.endpoints, sitl.firmwares, sitl._telemetry_from
        self._pos[f, rows] = xs[rows, L.POS]
        for i in group:
            endpoints[i].publish(t, partial(telemetry, i, t, xs, pwm_us), False)
        taken = self._rows.get(f)
        if taken is not None:
            xs_out, pwms, armed, modes = taken
            for i in group:
                xs_out[i] = xs[i, :13].tolist()
                pwms[i] = pwm_us[i].tolist()
                armed[i] = firmwares[i].armed
                modes[i] = firmwares[i].mode.name  # heartbeat().mode_name

    def step_group(self, group: list[int]) -> None:
        """Fly the vehicles ``group`` (all at the world's tick) through one tick."""
        sitl = self.sitl
        world, attitude, endpoints = sitl.world, sitl.attitude, sitl.endpoints
        rows = np.array(group, dtype=np.int64)
        state = world.state
        ppa, dt_s, dt_att = self.ppa, self.dt_s, sitl.dt_att
        s0 = self.base_steps + self.world_tick * self.tick_steps
        for i in group:  # contacts of the last tick: with this tick's telemetry
            for text in self._pending[i]:
                endpoints[i].send_statustext(Severity.CRITICAL, text, s0 * dt_s)
            self._pending[i].clear()
        if self._one_call(s0 // ppa, group):
            # no firmware step after the first frame: the tick's frames in one call
            sitl._step_firmwares(rows, s0 * dt_s, s0 // ppa)
            fly_frames(world, attitude, rows, s0, self.frames, ppa, dt_att, self._xs, self._pwm)
            for f in range(self.frames):
                self._frame_done(f, (s0 + (f + 1) * ppa) * dt_s, group, rows,
                                 self._xs[f], self._pwm[f])  # fmt: skip
        else:
            for f in range(self.frames):
                at = s0 + f * ppa
                sitl._step_firmwares(rows, at * dt_s, at // ppa)
                world.set_pwm(attitude.step(state, dt_att, rows))
                world.step_rows(rows, at, ppa)
                self._frame_done(f, (at + ppa) * dt_s, group, rows, state, world.pwm_us)
        for i in group:
            endpoints[i].flush()  # the tick's telemetry, one datagram per link
            self.ticks[i] += 1
        self._groups_this_tick += 1

    def finish_tick(self) -> None:
        """Every vehicle has flown the world's tick: contacts, rows, events, the clock."""
        sitl = self.sitl
        s0 = self.base_steps + self.world_tick * self.tick_steps
        for f in range(self.frames):
            sitl.now_s = (s0 + (f + 1) * self.ppa) * self.dt_s  # the frame's end
            for c in sitl.contacts.update(self._pos[f]):
                sitl._report_contact(c.kind, c.a, c.b, c.distance_m, self._pending)
            taken = self._rows.get(f)
            if taken is not None:
                sitl.log.add_rows(sitl.now_s, *taken)
        self.world_tick += 1
        self.split_ticks += self._groups_this_tick > 1
        self._groups_this_tick = 0
        sitl.world.set_clock(s0 + self.tick_steps)
        sitl.now_s = sitl.world.time_s
        sitl.summary.frames += self.frames
        sitl.log.release_events()
        sitl.log.write_taken()  # while the participants compute their answers
        self._plan_tick()

    # --- the loop ------------------------------------------------------------------------

    def run(
        self,
        timeout_s: float,
        progress: Callable[[Sitl], None] | None,
        progress_period_s: float,
        wall0: float,
    ) -> None:
        """Until ``duration_s``: step whoever can go, read the sockets, drop the silent;
        then, as the one-step loop did, read the answers to the last tick (or drop).

        Args:
            timeout_s: wall time the world waits for a silent participant [s].
            progress: called every ``progress_period_s`` of wall time [s], or None.
            wall0: the run's start, ``time.monotonic()`` [s] (for the summary).
        """
        sitl = self.sitl
        owner, socks, endpoints = sitl._owner, sitl._socks, sitl.endpoints
        participants, dropped = sitl.participants, sitl.dropped
        ticks = self.ticks
        duration_s = sitl.cfg.duration_s
        last_advance = time.monotonic()
        next_progress = last_advance + progress_period_s
        settled = False  # every companion ended, and the world flew its tick in flight
        while duration_s is None or sitl.now_s < duration_s - 1e-9:
            sitl._rejoin_returned()
            w = self.world_tick
            behind = [i for i in range(self.n) if ticks[i] == w]
            now_ms = round(self._time_s(behind[0]) * 1000.0)
            group = [
                i
                for i in behind
                if i not in participants
                or i in dropped
                or (
                    (stamp := endpoints[i].last_setpoint_time_boot_ms) is not None
                    and stamp >= now_ms
                )
            ]
            if len(group) < len(behind):  # a companion that said it ends is not waited for
                waiting = [i for i in behind if i not in group]
                if len(sitl._drop_powered_off(waiting)) < len(waiting):
                    group = [i for i in behind if i in dropped or i in group]
            timeout = 0.0
            if (
                participants
                and participants <= dropped
                and all(endpoints[i].client_powered_off for i in participants)
            ):  # every companion has ended: the world waits (for one to come back)
                if not settled:  # first the tick in flight, for every vehicle: the
                    # ended ones that flew it early do not make the end depend on timing
                    self.step_group(behind)
                    self.finish_tick()
                    settled = True
                for ep in endpoints:  # what is queued (the "ended" texts) goes out
                    ep.flush()
                timeout = 0.1
                last_advance = time.monotonic()
            elif group:
                settled = False
                self.step_group(group)
                if len(group) == len(behind):
                    self.finish_tick()
                    last_advance = time.monotonic()
            else:
                remaining = last_advance + timeout_s - time.monotonic()
                if remaining <= 0.0:  # everyone behind is a silent participant
                    for i in behind:
                        sitl._drop(i)
                    last_advance = time.monotonic()
                timeout = max(0.0, min(remaining, 0.1))
            ready = select.select(socks, [], [], timeout)[0]
            # only the endpoints that have data, each at its own vehicle's time
            for ep in dict.fromkeys(owner[s.fileno()] for s in ready):
                sitl.poll(ep, self._time_s(ep.index))
            if progress is not None and time.monotonic() >= next_progress:
                next_progress += progress_period_s
                sitl.summary.sim_time_s = sitl.now_s
                sitl.summary.wall_time_s = time.monotonic() - wall0
                progress(sitl)
        sitl._wait_for_answers(time.monotonic() + timeout_s)
