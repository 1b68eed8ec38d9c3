"""The flight sequence: a per-tick state machine, each step with a timeout and a log line.

Before the loop (:mod:`companion.runtime.process`): connect, wait for the autopilot's
HEARTBEAT (``connect_timeout_s``, wall time) and identify it (HEARTBEAT.autopilot 12
PX4 / 3 ArduPilot must match the profile; the sysid must match the config). Then, one
call of :meth:`FlightSequence.update` per loop iteration:

==========  =====================================================  ======================
phase       what happens                                           ends when (timeout)
==========  =====================================================  ======================
streams     ArduPilot: SET_MESSAGE_INTERVAL + REQUEST_DATA_STREAM  at once (before the
            (not in lockstep, see docs); read GUID_OPTIONS and     loop: ArduPilot sends
            WPNAV_SPEED_UP/DN (thrust meaning). PX4: nothing.     no timestamps before)
health      GLOBAL_POSITION_INT arriving, HOME_POSITION known      both (health_timeout_s)
            (REQUEST_MESSAGE 242 every 2 s), start point within
            2 km of the mission origin
prestream   PX4: idle setpoints (level, thrust 0) for 1 s          1 s
arm         COMPONENT_ARM_DISARM, retried every 1 s while refused  armed bit (arm_timeout_s)
offboard    DO_SET_MODE OFFBOARD (PX4, after arming) or            heartbeat shows it
            GUIDED_NOGPS (ArduPilot, before arming), retried       (mode_timeout_s)
takeoff     position loop: smooth climb to the take-off height     within tolerance, then
            above the start point, then ``settle_s`` of hover      settle (takeoff_timeout_s)
mission     position loop on the mission reference                 its duration
                                                                   (+ mission_margin_s)
land        position loop: descent at ``descent_speed_m_s`` to     within tolerance
            ``handover_height_m`` above the start point            (land_timeout_s)
autoland    the autopilot's LAND mode (PX4 AUTO.LAND, ArduPilot    disarmed: exit 0
            LAND) lands and disarms                                (disarm_timeout_s)
==========  =====================================================  ======================

A step that times out ends in a safe state and a non-zero exit (3), with a line saying
which step and why: not armed -> nothing to do; armed on the ground -> disarm; flying
-> hold (PX4 AUTO.LOITER, ArduPilot LOITER, LAND if LOITER is refused); during the
descent -> land. Failsafes (:mod:`companion.runtime.failsafe`) end the same way.
Flight-step timeouts run on the loop's clock (autopilot time in speed-up runs).
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from companion.config import FailsafeSpec
from companion.control.references import Reference, ReferenceSample, WaypointReference
from companion.link.api import AutopilotLink, CommandResult
from companion.link.profiles import (
    ARDUPILOT_STREAMS_HZ,
    MSG_HOME_POSITION,
    PX4_UNUSED_STREAMS,
    Profile,
    ThrustSemantics,
    ardupilot_thrust_semantics,
)
from companion.link.telemetry import TelemetrySnapshot, VehicleState
from companion.mission import MissionFile, build_reference
from companion.runtime.clock import Tick
from companion.runtime.failsafe import ExitCode, Failsafe, FailsafeKind, FailsafeMonitor
from companion.runtime.logs import RunLogs

if TYPE_CHECKING:
    from companion.runtime.troop import TroopRuntime

MAX_ORIGIN_DISTANCE_M = 2000.0
"""A start point farther than this from the mission origin is refused (wrong origin?)."""
RETRY_S = 1.0
"""Wait before re-sending a refused arm/mode command [s, loop clock]."""
CONFIRM_S = 2.0
"""Wait for the heartbeat to confirm an accepted command before re-sending it [s]."""
ENDING_WAIT_S = 3.0
"""Wall seconds to wait for the ACK of the safe-state command before exiting."""
POSITION_FRESH_S = 1.0
"""A position older than this (autopilot time) does not count as "arriving" [s]."""


class Phase(enum.StrEnum):
    STREAMS = "streams"
    HEALTH = "health"
    PRESTREAM = "prestream"
    ARM = "arm"
    OFFBOARD = "offboard"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    LAND = "land"
    AUTOLAND = "autoland"
    ENDING = "ending"
    MONITOR = "monitor"
    DONE = "done"


AIRBORNE = (Phase.TAKEOFF, Phase.MISSION, Phase.LAND)
SendMode = Literal["none", "idle", "control"]
SafeAction = Literal["none", "disarm", "hold", "land"]


@dataclass(frozen=True)
class TickPlan:
    """What the loop sends this tick: nothing, the idle setpoint, or the law's output on
    ``reference``."""

    send: SendMode
    reference: ReferenceSample | None = None


@dataclass(frozen=True)
class ThrustConfig:
    """The wire meaning of SET_ATTITUDE_TARGET thrust, found in the streams step.

    Attributes:
        semantics: "collective" (mapping from the config) or "climb_rate" (ArduCopter).
        speed_up_m_s, speed_dn_m_s: WPNAV_SPEED_UP / DN [m/s] for "climb_rate".
    """

    semantics: ThrustSemantics = "collective"
    speed_up_m_s: float = 2.5
    speed_dn_m_s: float = 1.5


_PHASE_HANDLERS = {
    Phase.HEALTH: "_health",
    Phase.PRESTREAM: "_prestream",
    Phase.ARM: "_arm",
    Phase.OFFBOARD: "_offboard",
    Phase.TAKEOFF: "_takeoff",
    Phase.MISSION: "_mission",
    Phase.LAND: "_land",
    Phase.AUTOLAND: "_autoland",
}
"""The :class:`FlightSequence` method that runs each phase's ticks (by name)."""


class FlightSequence:
    """The flight (or ``--check``) sequence of one vehicle (see the module docstring).

    Args:
        link: the autopilot link.
        profile: the autopilot profile.
        mission: the mission file.
        frame_of: snapshot -> state in the mission frame (None without a position).
        failsafe_spec: limits and step timeouts.
        monitor: failsafe detection.
        logs: progress lines, phases, summary figures.
        check_only: stop after the health step (``companion --check``).
        lockstep: the SITL's lockstep contract (idle setpoints on every tick).
        on_control_start: called when the position loop (re)starts (resets integrators).
    """

    def __init__(
        self,
        link: AutopilotLink,
        profile: Profile,
        mission: MissionFile,
        frame_of: Callable[[TelemetrySnapshot], VehicleState | None],
        failsafe_spec: FailsafeSpec,
        monitor: FailsafeMonitor,
        logs: RunLogs,
        *,
        check_only: bool = False,
        lockstep: bool = False,
        on_control_start: Callable[[], None] = lambda: None,
        troop: TroopRuntime | None = None,
        unused_streams: Literal["keep", "off"] = "keep",
    ) -> None:
        self.link = link
        self.profile = profile
        self.mission = mission
        self.frame_of = frame_of
        self.fs = failsafe_spec
        self.monitor = monitor
        self.logs = logs
        self.check_only = check_only
        self.lockstep = lockstep
        self.on_control_start = on_control_start
        self.troop = troop
        self.unused_streams = unused_streams
        self._streams_to_stop: tuple[int, ...] = ()
        """PX4_UNUSED_STREAMS not yet turned off (ATTITUDE, until ATTITUDE_QUATERNION)"""
        self.thrust = ThrustConfig()
        self.phase: Phase | None = None
        self.in_control = False
        self.exit_code: ExitCode | None = None
        self.exit_reason = ""
        self.start_ned_m: np.ndarray | None = None
        self.last_ref: ReferenceSample | None = None
        self.check_report: dict[str, object] = {}
        self._t = 0.0
        self._phase_t0 = 0.0
        self._fut: Future[CommandResult] | None = None
        self._retry_at = 0.0
        self._ref: Reference | None = None
        self._ref_duration_s = 0.0
        self._target_ned_m: np.ndarray | None = None
        self._reached_at: float | None = None
        self._anchor: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._home_request_at = -math.inf
        self._stream_request_at = -math.inf
        self._ending_wall0 = 0.0
        self._ending_action: SafeAction = "none"
        self._ending_tried_fallback = False
        self._monitor_t0_wall = 0.0

    # --- bookkeeping ------------------------------------------------------------------

    @property
    def expect_armed(self) -> bool:
        """The vehicle should be armed now: flying, or in offboard after arming (PX4)."""
        return self.phase in AIRBORNE or (
            self.phase is Phase.OFFBOARD and self.profile.arm_before_offboard
        )

    @property
    def finished(self) -> bool:
        return self.phase is Phase.DONE

    def _enter(self, phase: Phase, note: str = "") -> None:
        self.phase = phase
        self._phase_t0 = self._t
        self._fut = None
        self._retry_at = self._t
        self.logs.phase(phase.value, self._t)
        self.logs.event(self._t, f"phase {phase.value}" + (f": {note}" if note else ""))

    def _elapsed(self) -> float:
        return self._t - self._phase_t0

    def _finish(self, code: ExitCode, reason: str) -> None:
        if self.exit_code is None:
            self.exit_code = code
            self.exit_reason = reason
        if self.phase is not Phase.DONE:
            self.phase = Phase.DONE
            self.logs.phase(Phase.DONE.value, self._t)
            line = f"exit {int(code)}: {reason}"
            if code == ExitCode.OK:
                self.logs.event(self._t, line)
            else:
                self.logs.error(line)

    def start(self, t_s: float, snap: TelemetrySnapshot) -> None:
        """Run the streams step (blocking: it must work before timestamped telemetry
        flows, which ArduPilot sends only once asked) and enter the health step."""
        self._t = t_s
        self._enter(Phase.STREAMS)
        self._streams(snap)

    # --- the safe state ---------------------------------------------------------------

    def _safe_action(self, snap: TelemetrySnapshot, preferred: SafeAction) -> SafeAction:
        if not snap.armed:
            return "none"
        if self.phase in AIRBORNE or self.phase is Phase.ENDING:
            return preferred
        if self.phase is Phase.AUTOLAND:
            return "none"  # the autopilot is landing already
        return "disarm"  # armed on the ground

    def silent(self, silent_s: float, limit_s: float) -> None:
        """No tick for ``silent_s`` wall seconds: before the flight steps' own clocks run
        (no timestamped telemetry yet), give up after ``limit_s``."""
        if self.phase in (Phase.ENDING, Phase.MONITOR, Phase.DONE) or silent_s <= limit_s:
            return
        reason = (f"step '{self.phase}': no timestamped telemetry for {silent_s:.1f} s "
                  "(streams not arriving?)")  # fmt: skip
        self._end(ExitCode.STEP_FAILED, reason, "none", "timeout")

    def _end(self, code: ExitCode, reason: str, action: SafeAction, kind: str) -> None:
        """Stop commanding, command ``action`` (bounded wait for its ACK), then exit."""
        self.in_control = False
        self.logs.failsafe(kind, reason, self._t, action)
        self.exit_code, self.exit_reason = code, reason
        self.logs.error(f"{reason}; safe state: {action}")
        self._ending_action = action
        self._ending_wall0 = time.monotonic()
        self._enter(Phase.ENDING, f"{action} commanded" if action != "none" else "nothing to do")
        self._fut = self._issue_safe(action)

    def _issue_safe(self, action: SafeAction) -> Future[CommandResult] | None:
        if action == "hold":
            return self.link.hold()
        if action == "land":
            return self.link.land()
        if action == "disarm":
            return self.link.disarm()
        return None

    def _ending(self) -> None:
        fut = self._fut
        if fut is not None and fut.done():
            res = fut.result()
            self.logs.event(self._t, f"{self._ending_action}: {res.name}")
            fb = self.profile.hold_fallback_mode
            if (
                not res.ok
                and self._ending_action == "hold"
                and fb is not None
                and not self._ending_tried_fallback
            ):
                self._ending_tried_fallback = True
                self.logs.event(self._t, f"hold refused: {self.profile.mode_name(fb)} instead")
                self._fut = self.link.set_mode(fb)
                self._ending_wall0 = time.monotonic()
                return
            self._fut = None
        if self._fut is None or time.monotonic() - self._ending_wall0 > ENDING_WAIT_S:
            assert self.exit_code is not None
            self._finish(self.exit_code, self.exit_reason)

    def take_failsafe(self, f: Failsafe, snap: TelemetrySnapshot) -> None:
        """Act on a detected failsafe (see :mod:`companion.runtime.failsafe`)."""
        if self.phase in (Phase.ENDING, Phase.MONITOR, Phase.DONE):
            if f.kind is FailsafeKind.SIGNAL and self.phase is not Phase.DONE:
                self._finish(self.exit_code or f.exit_code, self.exit_reason + "; " + f.reason)
            return
        if f.kind is FailsafeKind.TAKEOVER:
            self.in_control = False
            self.logs.failsafe(f.kind.value, f.reason, self._t, "stop commanding, monitor")
            self.exit_code, self.exit_reason = f.exit_code, f.reason
            self.logs.error(f"{f.reason}; stopped commanding, monitoring until disarmed")
            self._monitor_t0_wall = time.monotonic()
            self._enter(Phase.MONITOR)
            return
        if f.kind is FailsafeKind.SIGNAL:
            action = self._safe_action(snap, self.fs.on_signal)
        else:
            action = self._safe_action(snap, "hold")
        self._end(f.exit_code, f.reason, action, f.kind.value)

    def _timeout(self, snap: TelemetrySnapshot, limit_s: float, what: str) -> bool:
        if self._elapsed() <= limit_s:
            return False
        preferred: SafeAction = "land" if self.phase is Phase.LAND else "hold"
        reason = f"step '{self.phase}' timed out after {limit_s:g} s: {what}"
        self._end(ExitCode.STEP_FAILED, reason, self._safe_action(snap, preferred), "timeout")
        return True

    def fail(self, snap: TelemetrySnapshot, reason: str) -> None:
        """End on an error of the current step (safe state as for a timeout)."""
        self._end(ExitCode.STEP_FAILED, reason, self._safe_action(snap, "hold"), "error")

    # --- commands with retries ----------------------------------------------------------

    def _drive(
        self, issue: Callable[[], Future[CommandResult]], confirmed: bool, what: str
    ) -> None:
        """Send a command until the heartbeat confirms it (retry refused / unconfirmed)."""
        if confirmed:
            return
        fut = self._fut
        if fut is None:
            if self._t >= self._retry_at:
                self._fut = issue()
            return
        if not fut.done():
            return
        res = fut.result()
        self._fut = None
        if res.ok:
            self._retry_at = self._t + CONFIRM_S
        else:
            self.logs.event(self._t, f"{what}: {res.name}, retrying")
            self._retry_at = self._t + RETRY_S

    # --- per tick ---------------------------------------------------------------------

    def update(self, tick: Tick | None, snap: TelemetrySnapshot) -> TickPlan:
        """Advance the sequence; returns what to send this tick (meaningful with a tick)."""
        if tick is not None:
            self._t = tick.t_s
        if self.phase is Phase.ENDING:
            self._ending()
            return TickPlan("none")
        if self.phase is Phase.MONITOR:
            return self._monitor(snap)
        if self.phase is Phase.DONE or tick is None:
            return TickPlan("none")
        plan: TickPlan = getattr(self, _PHASE_HANDLERS[self.phase])(snap)  # type: ignore[index]
        quiet = (Phase.ENDING, Phase.MONITOR, Phase.DONE)
        if plan.send == "none" and self.lockstep and self.phase not in quiet:
            return TickPlan("idle")  # lockstep: every tick is answered until the end
        return plan

    def _idle(self) -> TickPlan:
        return TickPlan("none" if self.check_only and not self.lockstep else "idle")

    def _streams(self, snap: TelemetrySnapshot) -> None:
        if self.profile.name == "ardupilot":
            if self.lockstep:
                self.logs.event(self._t, "lockstep: not requesting streams (sitl-sim needs "
                                "--ap-stream-default)")  # fmt: skip
            else:
                self.link.request_streams(ARDUPILOT_STREAMS_HZ)
                self._stream_request_at = self._t
            values = {}
            for name in ("GUID_OPTIONS", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "GUID_TIMEOUT"):
                v = self.link.get_param(name)
                if v is None and name != "GUID_TIMEOUT":
                    self.fail(snap, f"step 'streams': no answer for parameter {name}")
                    return
                values[name] = v
            sem = ardupilot_thrust_semantics(int(values["GUID_OPTIONS"] or 0))
            self.thrust = ThrustConfig(
                sem, float(values["WPNAV_SPEED_UP"] or 250.0) / 100.0,
                float(values["WPNAV_SPEED_DN"] or 150.0) / 100.0,
            )  # fmt: skip
            self.check_report["params"] = values
            self.logs.event(
                self._t,
                f"GUID_OPTIONS {int(values['GUID_OPTIONS'] or 0)}: thrust is "
                + ("collective thrust" if sem == "collective" else
                   f"a climb rate (up {self.thrust.speed_up_m_s:g} m/s, "
                   f"down {self.thrust.speed_dn_m_s:g} m/s)"),
            )  # fmt: skip
        elif self.unused_streams == "off" and not self.check_only:  # --check changes nothing
            # asked at the first health tick, not here: a tick's commands go out before its
            # set-point, so a lockstep SITL applies them at a tick boundary known in
            # advance (here, after the connect step answered its last tick, they would
            # reach it at whatever point of its next tick the wall clock decides)
            self._streams_to_stop = PX4_UNUSED_STREAMS
        self.check_report["thrust_semantics"] = self.thrust.semantics
        self._enter(Phase.HEALTH)

    def _stop_unused_streams(self) -> None:
        """``unused_streams = "off"``: ask the autopilot to stop the streams left in
        ``_streams_to_stop`` (the link keeps ATTITUDE while it is the attitude source)."""
        asked = self.link.stop_streams(self._streams_to_stop)
        if asked:
            self._streams_to_stop = tuple(m for m in self._streams_to_stop if m not in asked)
            self.logs.event(
                self._t,
                "unused_streams = off: asked the autopilot to stop message ids "
                + ", ".join(str(m) for m in asked),
            )

    def _health(self, snap: TelemetrySnapshot) -> TickPlan:
        now_ms = snap.time_boot_ms or 0
        if self._streams_to_stop:
            self._stop_unused_streams()
        pos_ok = (
            snap.position_time_boot_ms is not None
            and now_ms - snap.position_time_boot_ms <= POSITION_FRESH_S * 1000.0
        )
        if not snap.has_home and self._t - self._home_request_at >= 2.0:
            self.link.request_message(MSG_HOME_POSITION)
            self._home_request_at = self._t
        if (
            self.profile.request_streams
            and not self.lockstep
            and not pos_ok
            and self._t - self._stream_request_at >= 3.0
        ):
            self.link.request_streams(ARDUPILOT_STREAMS_HZ)
            self._stream_request_at = self._t
        state = self.frame_of(snap) if pos_ok else None
        if state is not None and snap.has_home:
            dist = float(np.linalg.norm(state.pos_ned_m[:2]))
            self.check_report.update(
                position_ned_m=[round(float(x), 3) for x in state.pos_ned_m],
                home=[snap.home_lat_deg, snap.home_lon_deg, snap.home_alt_amsl_m],
                distance_to_origin_m=round(dist, 2),
            )
            if dist > MAX_ORIGIN_DISTANCE_M:
                self.fail(
                    snap,
                    f"step 'health': the vehicle is {dist:.0f} m from the mission origin "
                    f"(limit {MAX_ORIGIN_DISTANCE_M:.0f} m): wrong [origin] in the mission?",
                )
                return TickPlan("none")
            p = state.pos_ned_m
            self.logs.event(
                self._t,
                f"healthy: position ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m NED in the mission "
                f"frame, home {snap.home_lat_deg:.7f}, {snap.home_lon_deg:.7f}, "
                f"{snap.home_alt_amsl_m:.2f} m AMSL",
            )
            if self.check_only:
                self._finish(ExitCode.OK, "check passed")
                return self._idle()
            self.start_ned_m = p.copy()
            self._enter(Phase.PRESTREAM if self.profile.prestream_s > 0 else self._after_health())
            return self._idle()
        missing = [n for n, ok in (("position", pos_ok), ("home", snap.has_home)) if not ok]
        self._timeout(snap, self.fs.health_timeout_s, f"no {' and no '.join(missing)}")
        return self._idle()

    def _after_health(self) -> Phase:
        return Phase.ARM if self.profile.arm_before_offboard else Phase.OFFBOARD

    def _prestream(self, snap: TelemetrySnapshot) -> TickPlan:
        if self._elapsed() >= self.profile.prestream_s:
            self._enter(self._after_health())
        return TickPlan("idle")

    def _arm(self, snap: TelemetrySnapshot) -> TickPlan:
        self._drive(self.link.arm, snap.armed, "arm")
        if snap.armed:
            self.logs.event(self._t, "armed")
            if self.profile.arm_before_offboard:
                self._enter(Phase.OFFBOARD)
            else:
                self._begin_takeoff(snap)
            return TickPlan("idle")
        self._timeout(snap, self.fs.arm_timeout_s, "the autopilot did not arm")
        return TickPlan("idle")

    def _offboard(self, snap: TelemetrySnapshot) -> TickPlan:
        on = self.profile.is_offboard(snap.custom_mode)
        self._drive(self.link.set_offboard, on, "offboard")
        if on:
            self.in_control = True
            self.logs.event(self._t, f"in {self.profile.mode_name(snap.custom_mode)}")
            if self.profile.arm_before_offboard:
                self._begin_takeoff(snap)
            else:
                self._enter(Phase.ARM)
            return TickPlan("idle")
        mode = self.profile.mode_name(self.profile.offboard_mode)
        self._timeout(snap, self.fs.mode_timeout_s, f"the autopilot did not switch to {mode}")
        return TickPlan("idle")

    def _begin_takeoff(self, snap: TelemetrySnapshot) -> None:
        state = self.frame_of(snap)
        start = state.pos_ned_m if state is not None else self.start_ned_m
        assert start is not None
        self.start_ned_m = np.array(start, dtype=float)
        top = self.start_ned_m + np.array([0.0, 0.0, -self.mission.takeoff.altitude_m])
        t = self.mission.takeoff
        self._set_ref(
            WaypointReference((tuple(self.start_ned_m), tuple(top)), t.climb_speed_m_s, 1.0),
            top,
        )
        self._anchor = (float(top[0]), float(top[1]), float(top[2]))
        self.on_control_start()
        self._enter(Phase.TAKEOFF, f"to {t.altitude_m:g} m above the start point")

    def _set_ref(self, ref: WaypointReference, target: np.ndarray) -> None:
        self._ref = ref
        self._ref_duration_s = ref.duration_s
        self._target_ned_m = np.asarray(target, dtype=float)
        self._reached_at = None

    def _sample(self) -> ReferenceSample:
        assert self._ref is not None
        self.last_ref = self._ref.sample(self._elapsed())
        return self.last_ref

    def _reached(self, snap: TelemetrySnapshot, tol_m: float) -> bool:
        state = self.frame_of(snap)
        if state is None or self._target_ned_m is None or self._elapsed() < self._ref_duration_s:
            return False
        return float(np.linalg.norm(state.pos_ned_m - self._target_ned_m)) <= tol_m

    def _takeoff(self, snap: TelemetrySnapshot) -> TickPlan:
        t = self.mission.takeoff
        ref = self._sample()
        if self._reached_at is None and self._reached(snap, t.tolerance_m):
            self._reached_at = self._t
            self.logs.event(self._t, f"take-off height reached; settling {t.settle_s:g} s")
        if self._reached_at is not None and self._t - self._reached_at >= t.settle_s:
            if self.troop is not None:
                plan = self.troop.plan
                self._ref_duration_s = plan.path.duration_s + plan.spec.leader_wait_s
                self._enter(Phase.MISSION, f"troop member {self.troop.member_id} of {plan.n}, "
                            f"path {plan.path.duration_s:.1f} s")  # fmt: skip
                return self._troop_mission(snap)
            ref_m, duration = build_reference(self.mission, self._anchor)
            self._ref, self._ref_duration_s = ref_m, duration
            self._enter(Phase.MISSION, f"{self.mission.reference.kind} reference, {duration:.1f} s")
            return TickPlan("control", self._sample())
        limit = self.fs.takeoff_timeout_s + self._ref_duration_s
        if self._timeout(snap, limit, "take-off height not reached"):
            return TickPlan("none")
        return TickPlan("control", ref)

    def _begin_landing(self, end: np.ndarray) -> TickPlan:
        """Descend from ``end`` [m] to the handover height above the start point."""
        assert self.start_ned_m is not None
        lnd = self.mission.landing
        handover = np.array([end[0], end[1], self.start_ned_m[2] - lnd.handover_height_m])
        self._set_ref(
            WaypointReference((tuple(end), tuple(handover)), lnd.descent_speed_m_s, 0.5),
            handover,
        )
        self._enter(Phase.LAND, f"descent at {lnd.descent_speed_m_s:g} m/s")
        return TickPlan("control", self._sample())

    def _troop_mission(self, snap: TelemetrySnapshot) -> TickPlan:
        assert self.troop is not None
        state = self.frame_of(snap)
        if state is None:
            return TickPlan("control", self.last_ref)
        out = self.troop.step(state)
        if out.finished or out.land_now:
            why = "troop mission over" if out.finished else "leader lost: landing"
            self.logs.event(self._t, why)
            return self._begin_landing(state.pos_ned_m.copy())
        limit = self._ref_duration_s + self.fs.mission_margin_s
        if self._timeout(snap, limit, "troop mission not finished"):
            return TickPlan("none")
        self.last_ref = out.reference
        return TickPlan("control", out.reference)

    def _mission(self, snap: TelemetrySnapshot) -> TickPlan:
        if self.troop is not None:
            return self._troop_mission(snap)
        ref = self._sample()
        if self._elapsed() >= self._ref_duration_s:
            return self._begin_landing(ref.pos_ned_m)
        limit = self._ref_duration_s + self.fs.mission_margin_s
        if self._timeout(snap, limit, "mission not finished"):
            return TickPlan("none")
        return TickPlan("control", ref)

    def _land(self, snap: TelemetrySnapshot) -> TickPlan:
        ref = self._sample()
        if self._reached(snap, self.mission.landing.tolerance_m):
            self.in_control = False  # the mode change to LAND is ours, not a takeover
            self._enter(Phase.AUTOLAND, f"{self.profile.mode_name(self.profile.land_mode)}")
            self._fut = self.link.land()
            return TickPlan("none")
        limit = self.fs.land_timeout_s + self._ref_duration_s
        if self._timeout(snap, limit, "handover height not reached"):
            return TickPlan("none")
        return TickPlan("control", ref)

    def _autoland(self, snap: TelemetrySnapshot) -> TickPlan:
        landing = self.profile.is_mode(snap.custom_mode, self.profile.land_mode)
        if snap.armed:
            self._drive(self.link.land, landing, "land")
        if not snap.armed:
            self.logs.event(self._t, "landed and disarmed")
            self._finish(ExitCode.OK, "mission complete")
            return TickPlan("none")
        self._timeout(snap, self.fs.disarm_timeout_s, "still armed (landing not finished)")
        return TickPlan("none")

    def _monitor(self, snap: TelemetrySnapshot) -> TickPlan:
        assert self.exit_code is not None
        if not snap.armed:
            self.logs.event(self._t, "disarmed (after the takeover)")
            self._finish(self.exit_code, self.exit_reason)
        elif time.monotonic() - self._monitor_t0_wall > self.fs.takeover_monitor_s:
            self._finish(self.exit_code, self.exit_reason + "; still armed at the monitor timeout")
        return TickPlan("none")
