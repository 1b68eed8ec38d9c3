"""Failsafe detection: stale telemetry, takeover, signals, bad setpoints.

:class:`FailsafeMonitor` only detects; the flight sequence acts:

==================  ==========================================  ==============================
failsafe            detected when                               action (sequence), exit status
==================  ==========================================  ==============================
``stale``           no GLOBAL_POSITION_INT for                  stop commanding, ask the
                    ``telemetry_stale_s`` of wall time          autopilot to hold, exit 4
``takeover``        while the companion flies, the heartbeat    stop commanding at once, never
                    leaves the offboard mode (a pilot, a GCS    switch back, monitor until
                    or the autopilot's own failsafe) or shows   disarmed (or the monitor
                    disarmed                                    timeout), exit 5
``signal``          SIGINT / SIGTERM                            in flight: hold or land (config),
                                                                then exit 130 / 143
``setpoint``        the guard rejected ``SETPOINT_REJECT_MAX``  hold, exit 6
                    setpoints in a row
==================  ==========================================  ==============================

Stale detection uses wall time on purpose: when the autopilot (or the SITL) dies, its
clock stops, so only the wall clock can tell. In lockstep, a SITL waiting for another
participant pauses too; keep ``telemetry_stale_s`` above sitl-sim's
``--lockstep-timeout`` for fleets in lockstep.
"""

from __future__ import annotations

import enum
import signal
from dataclasses import dataclass

from companion.link.profiles import Profile
from companion.link.telemetry import TelemetrySnapshot

SETPOINT_REJECT_MAX = 25
"""Rejected setpoints in a row (0.5 s at 50 Hz) before the setpoint failsafe."""


class ExitCode(enum.IntEnum):
    """Exit status of ``companion --config`` (also in docs/companion.md)."""

    OK = 0
    ERROR = 1
    CONFIG = 2
    STEP_FAILED = 3
    STALE = 4
    TAKEOVER = 5
    SETPOINT = 6
    SIGINT = 130
    SIGTERM = 143


class FailsafeKind(enum.StrEnum):
    STALE = "stale"
    TAKEOVER = "takeover"
    SIGNAL = "signal"
    SETPOINT = "setpoint"


@dataclass(frozen=True)
class Failsafe:
    """A detected failsafe: kind, one-line reason, and the exit status it leads to."""

    kind: FailsafeKind
    reason: str
    exit_code: ExitCode


class FailsafeMonitor:
    """Checks telemetry freshness and mode ownership each tick (and between ticks).

    Args:
        profile: the autopilot profile (which mode is "ours").
        stale_s: telemetry stale limit [s] (wall time).
    """

    def __init__(self, profile: Profile, stale_s: float) -> None:
        self.profile = profile
        self.stale_s = stale_s
        self.signal_received: int | None = None

    def on_signal(self, signum: int) -> None:
        """Record SIGINT/SIGTERM (called from the signal handler; the loop acts)."""
        if self.signal_received is None:
            self.signal_received = signum

    def check(
        self,
        snap: TelemetrySnapshot,
        wall_now_s: float,
        in_control: bool,
        expect_armed: bool = True,
    ) -> Failsafe | None:
        """The failsafe to take now, if any.

        Args:
            snap: newest telemetry.
            wall_now_s: ``time.monotonic()`` [s].
            in_control: the companion owns the offboard mode (confirmed by heartbeat and
                not handed over to the autopilot's LAND).
            expect_armed: the vehicle should be armed now (a disarm is a takeover).
        """
        if self.signal_received is not None:
            name = signal.Signals(self.signal_received).name
            code = ExitCode.SIGTERM if self.signal_received == signal.SIGTERM else ExitCode.SIGINT
            return Failsafe(FailsafeKind.SIGNAL, f"{name} received", code)
        if snap.position_wall_s is not None:
            age = wall_now_s - snap.position_wall_s
            if age > self.stale_s:
                return Failsafe(
                    FailsafeKind.STALE,
                    f"telemetry stale: no GLOBAL_POSITION_INT for {age:.1f} s "
                    f"(limit {self.stale_s:g} s)",
                    ExitCode.STALE,
                )
        if in_control:
            if not self.profile.is_offboard(snap.custom_mode):
                mode = self.profile.mode_name(snap.custom_mode)
                return Failsafe(
                    FailsafeKind.TAKEOVER,
                    f"autopilot left {self.profile.mode_name(self.profile.offboard_mode)} "
                    f"for {mode} (pilot, GCS or autopilot failsafe took over)",
                    ExitCode.TAKEOVER,
                )
            if expect_armed and not snap.armed:
                return Failsafe(
                    FailsafeKind.TAKEOVER, "vehicle disarmed by someone else", ExitCode.TAKEOVER
                )
        return None
