"""The control loop: one iteration per tick of the configured clock.

Each tick: newest telemetry -> state in the mission frame
(:func:`companion.link.telemetry.state_in_mission_frame`) -> the sequence's plan (phase,
reference) -> the position backstepping-PID law (:mod:`companion.control.position`) ->
the wire thrust of the profile -> the setpoint guard -> SET_ATTITUDE_TARGET (type_mask 7,
``time_boot_ms`` = the telemetry time the tick used) -> one loop.csv row. Commands of a
tick go out before its setpoint, and the setpoint is the tick's last message (the
lockstep contract). Between ticks (no telemetry) only the failsafe checks run.

Wire thrust (:class:`ControlStep`):

- ``collective``: the law's collective thrust through the configured mapping
  (``max_thrust`` for the bundled SITL, ``hover_thrust`` for a real autopilot).
- ``climb_rate`` (ArduCopter without GUID_OPTIONS bit 3): ``0.5 + v_up / (2 WPNAV_SPEED_UP)``
  (or ``/ WPNAV_SPEED_DN`` below 0.5) with ``v_up = -vel_des_z``, the z component of the
  law's virtual control (eq 13: the desired velocity); ArduCopter's own vertical loop
  then flies that climb rate, while the attitude still comes from the law.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from companion.control import position
from companion.control.position import PositionOutput, PositionParams
from companion.control.references import ReferenceSample
from companion.link.api import AttitudeCommand, AutopilotLink
from companion.link.profiles import climb_rate_thrust
from companion.link.telemetry import TelemetrySnapshot, VehicleState
from companion.runtime.clock import Tick, Ticker
from companion.runtime.failsafe import (
    SETPOINT_REJECT_MAX,
    ExitCode,
    Failsafe,
    FailsafeKind,
    FailsafeMonitor,
)
from companion.runtime.guard import IDLE_Q, SetpointGuard
from companion.runtime.logs import RunLogs
from companion.runtime.sequence import AIRBORNE, FlightSequence, Phase, ThrustConfig
from companion.swarm.codes import PhaseCode

if TYPE_CHECKING:
    from companion.runtime.troop import TroopRuntime

STATUS_PERIOD_S = 5.0
"""A status line every this many seconds of loop time."""
FAULT_EXIT_CODE = 9
"""Exit status of ``--fault-exit-at`` (a simulated crash)."""
MAX_IDLE_WAIT_S = 0.1
"""Longest wall wait for a tick before the failsafe checks run again [s]."""


@dataclass(frozen=True)
class ControlResult:
    """One law step: attitude, wire thrust and the law's terms (for loop.csv)."""

    q_frd_to_ned: np.ndarray
    thrust: float
    output: PositionOutput


class ControlStep:
    """The position law with the profile's thrust meaning (module docstring).

    Args:
        params: position-loop parameters (gains, mass, limits, thrust mapping).
        period_s: nominal loop period [s] (dt is clipped to 0.25..4 periods).
    """

    def __init__(self, params: PositionParams, period_s: float) -> None:
        self.params = params
        self.period_s = period_s
        self.thrust = ThrustConfig()
        self.state = position.reset()

    def reset(self) -> None:
        """Zero the integrators (on entering the controlled phases)."""
        self.state = position.reset()

    def step(self, state: VehicleState, ref: ReferenceSample, dt_s: float) -> ControlResult:
        dt = min(max(dt_s, 0.25 * self.period_s), 4.0 * self.period_s)
        inp = position.PositionInput.of_arrays(state.pos_ned_m, state.vel_ned_m_s, ref)
        out, self.state = position.step(self.params, self.state, inp, dt)
        if self.thrust.semantics == "climb_rate":
            v_up = -float(out.vel_des_ned_m_s[2])
            thrust = climb_rate_thrust(v_up, self.thrust.speed_up_m_s, self.thrust.speed_dn_m_s)
            # ArduCopter's own vertical loop (with its integrator) flies the climb rate; an
            # integrator here too would wind up on that loop's lag and overshoot steps.
            integral = self.state.integral_ned_m_x_s.copy()
            integral[2] = 0.0
            self.state = position.PositionState(integral)
        else:
            thrust = out.setpoint.thrust_norm
        return ControlResult(np.asarray(out.setpoint.q_frd_to_ned), thrust, out)


class FlightLoop:
    """Runs a :class:`FlightSequence` to its end (see the module docstring).

    Args:
        link, ticker, sequence, control, guard, monitor, logs: the parts (process.py).
        lockstep: heartbeats on the loop clock (deterministic) instead of wall time.
        frame_of: snapshot -> state in the mission frame.
    """

    def __init__(
        self,
        link: AutopilotLink,
        ticker: Ticker,
        sequence: FlightSequence,
        control: ControlStep,
        guard: SetpointGuard,
        monitor: FailsafeMonitor,
        logs: RunLogs,
        frame_of: object,
        *,
        lockstep: bool = False,
        silent_limit_s: float = 10.0,
        troop: TroopRuntime | None = None,
        fault_exit_at_s: float | None = None,
    ) -> None:
        self.link = link
        self.ticker = ticker
        self.seq = sequence
        self.control = control
        self.guard = guard
        self.monitor = monitor
        self.logs = logs
        self.frame_of = frame_of
        self.lockstep = lockstep
        self.silent_limit_s = silent_limit_s
        self.troop = troop
        self.fault_exit_at_s = fault_exit_at_s
        self.last_tick: Tick | None = None
        self.ticks = 0
        """control ticks run"""
        self._first_tick: Tick | None = None
        self._cpu_first_s = 0.0  # time.process_time() at the first tick [s]
        self.loop_cpu_s: float | None = None
        """this process's CPU time (user + system) from the first tick to the loop's end
        [s]; None before the loop ended or without a tick"""
        self._next_hb = -math.inf
        self._next_status = 0.0
        self._mode_seen: tuple[int | None, bool] | None = None
        self._texts_seen = 0

    def _crash(self, tick: Tick) -> NoReturn:
        """``--fault-exit-at``: exit like a crashed process (no safe state, no summary)."""
        self.logs.error(f"fault injection: exiting with status {FAULT_EXIT_CODE} at "
                        f"{tick.t_s:.2f} s, as a crash would (nothing commanded)")  # fmt: skip
        self.logs.close()
        if self.troop is not None:
            self.troop.close()
        os._exit(FAULT_EXIT_CODE)

    def _heartbeat(self, tick: Tick | None) -> None:
        if self.lockstep and tick is None:
            return  # lockstep: heartbeats on the loop clock, only at ticks
        now = tick.t_s if tick is not None and self.lockstep else time.monotonic()
        if now >= self._next_hb:
            self.link.send_heartbeat()
            self._next_hb = now + 1.0

    def _report(self, snap: TelemetrySnapshot, t_s: float | None) -> None:
        mode = (snap.custom_mode, snap.armed)
        if snap.heartbeat_count and mode != self._mode_seen:
            self._mode_seen = mode
            name = self.seq.profile.mode_name(snap.custom_mode)
            self.logs.event(t_s, f"autopilot: {name}, {'armed' if snap.armed else 'disarmed'}")
        new = snap.statustext_count - self._texts_seen
        if new > 0:
            for _, sev, text in snap.statustexts[-new:]:
                self.logs.event(t_s, f"autopilot says ({sev}): {text}")
            self._texts_seen = snap.statustext_count

    def run(self) -> ExitCode:
        """Iterate until the sequence is done; returns its exit status."""
        seq = self.seq
        last_tick_wall = time.monotonic()
        while not seq.finished:
            tick = self.ticker.wait(self.link, MAX_IDLE_WAIT_S)
            snap = self.link.telemetry()
            if tick is not None:
                if self._first_tick is None:
                    self._first_tick, self._cpu_first_s = tick, time.process_time()
                self.ticks += 1
                self.last_tick = tick
                last_tick_wall = time.monotonic()
                if self.fault_exit_at_s is not None and tick.t_s >= self.fault_exit_at_s:
                    self._crash(tick)
            elif snap.position_wall_s is None:  # stale detection needs a first position
                seq.silent(time.monotonic() - last_tick_wall, self.silent_limit_s)
            t_now = (
                tick.t_s if tick is not None else (self.last_tick.t_s if self.last_tick else 0.0)
            )
            self._report(snap, t_now)
            self._heartbeat(tick)
            fs = self.monitor.check(snap, time.monotonic(), seq.in_control, seq.expect_armed)
            if fs is not None:
                seq.take_failsafe(fs, snap)
                if fs.kind is FailsafeKind.SIGNAL:
                    self.monitor.signal_received = None  # handled; a second one forces exit
            if self.troop is not None and tick is not None:
                self.troop.begin_tick(tick)
            plan = seq.update(tick, snap)
            self.control.thrust = seq.thrust  # found by the streams step
            if tick is None:
                continue
            troop = self.troop
            if troop is not None:  # the swarm sample goes out before the set-point
                troop.publish_tick(self.frame_of(snap), _phase_code(seq.phase), _health(seq))  # type: ignore[operator]
            try:
                if plan.send != "none":
                    self._send(tick, snap, plan.send, plan.reference)
            finally:
                if troop is not None:  # the troop.csv row after it (the SITL waits for it)
                    troop.write_row()
        if self._first_tick is not None:
            self.loop_cpu_s = time.process_time() - self._cpu_first_s
        assert seq.exit_code is not None
        return seq.exit_code

    def cpu_summary(self) -> dict[str, object] | None:
        """summary.json's ``loop_cpu``: the CPU this process used from its first control
        tick to the loop's end (time.process_time(), every thread: user + system) per
        tick [ms] and per second of loop time [ms/s] (autopilot time; simulated time
        with a SITL), so start-up and the logs' closing are left out. ``ticks_kept``: the
        ticks run per tick due over that span (1 at the loop's rate; below when ticks were
        missed: a wall-clock loop that fell a period behind skips to the next one). None
        when the loop did not end or ran no tick."""
        first, last, cpu_s = self._first_tick, self.last_tick, self.loop_cpu_s
        if first is None or last is None or cpu_s is None or self.ticks == 0:
            return None
        span_s = last.t_s - first.t_s
        due = span_s / self.ticker.period_s + 1.0
        return {
            "ticks": self.ticks,
            "cpu_s": round(cpu_s, 6),
            "cpu_ms_per_tick": round(1000.0 * cpu_s / self.ticks, 4),
            "cpu_ms_per_loop_s": round(1000.0 * cpu_s / span_s, 2) if span_s > 0 else None,
            "span_s": round(span_s, 3),
            "ticks_kept": round(self.ticks / due, 4),
        }

    def _send(
        self, tick: Tick, snap: TelemetrySnapshot, send: str, ref: ReferenceSample | None
    ) -> None:
        state = self.frame_of(snap)  # type: ignore[operator]
        phase = self.seq.phase.value if self.seq.phase else "-"
        if send == "control" and ref is not None and state is not None:
            res = self.control.step(state, ref, tick.dt_s)
            sp, reason = self.guard.filter(res.q_frd_to_ned, res.thrust)
            if reason is not None:
                self.logs.event(
                    tick.t_s, f"setpoint rejected ({reason}): holding the last good one"
                )
                if self.guard.consecutive >= SETPOINT_REJECT_MAX:
                    self.seq.take_failsafe(
                        Failsafe(FailsafeKind.SETPOINT, f"{self.guard.consecutive} setpoints "
                                 f"rejected in a row ({reason})", ExitCode.SETPOINT), snap,
                    )  # fmt: skip
                    return
            self.link.send_attitude(AttitudeCommand(tick.stamp_ms, sp.q_frd_to_ned, sp.thrust))
            o = res.output
            terms = {
                "thrust_norm": o.setpoint.thrust_norm,
                "error": o.error_ned_m,
                "vel_des": o.vel_des_ned_m_s,
                "chi1": o.chi1,
                "chi2": o.chi2,
                "saturation": o.saturation,
            }
            if self.seq.phase is Phase.MISSION:
                self.logs.track(state.pos_ned_m, ref.pos_ned_m)
            self.logs.row(tick.t_s, tick.stamp_ms, phase, state.pos_ned_m, state.vel_ned_m_s,
                          state.euler_rad, ref.pos_ned_m, ref.vel_ned_m_s, sp.q_frd_to_ned,
                          sp.thrust, terms, reason or "ok")  # fmt: skip
            self._status(tick, state, ref)
            return
        # idle (or control without a position: the last good setpoint)
        if send == "control" and self.guard.last_good is not None:
            q, thrust, note = (
                self.guard.last_good.q_frd_to_ned,
                self.guard.last_good.thrust,
                "nopos",
            )
        else:
            q, thrust, note = IDLE_Q, 0.0, "idle"
        self.link.send_attitude(AttitudeCommand(tick.stamp_ms, q, thrust))
        if state is not None:
            self.logs.row(tick.t_s, tick.stamp_ms, phase, state.pos_ned_m, state.vel_ned_m_s,
                          state.euler_rad, None, None, q, thrust, None, note)  # fmt: skip
            self._status(tick, state, None)

    def _status(self, tick: Tick, state: VehicleState, ref: ReferenceSample | None) -> None:
        if tick.t_s < self._next_status:
            return
        self._next_status = tick.t_s + STATUS_PERIOD_S
        p = state.pos_ned_m
        err = f", error {np.linalg.norm(p - ref.pos_ned_m):.2f} m" if ref is not None else ""
        phase = self.seq.phase.value if self.seq.phase else "-"
        self.logs.event(tick.t_s, f"{phase}: pos ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m{err}")


_PHASE_CODES: dict[Phase | None, int] = {phase: int(PhaseCode.of(phase.value)) for phase in Phase}
_PHASE_CODES[None] = int(PhaseCode.UNKNOWN)


def _phase_code(phase: Phase | None) -> int:
    """The phase's :class:`~companion.swarm.codes.PhaseCode` (the swarm link's ``phase``
    and troop.csv's), UNKNOWN (0) before any."""
    return _PHASE_CODES[phase]


def _health(seq: FlightSequence) -> int:
    """MAV_STATE of this member: standby on the ground, active flying, critical ending."""
    if seq.phase in (Phase.ENDING, Phase.MONITOR) or seq.exit_code not in (None, ExitCode.OK):
        return 5  # MAV_STATE_CRITICAL
    return 4 if seq.phase in AIRBORNE or seq.phase is Phase.AUTOLAND else 3
