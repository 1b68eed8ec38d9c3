"""The SITL's three clocks: real time, speed-up and lockstep.

Simulated time is the only time inside the SITL: physics, firmware timeouts
(offboard loss, auto-disarm, GUID_TIMEOUT), stream rates and every message
timestamp (``time_boot_ms``) follow it. A clock only decides how simulated
time relates to the wall (``time.monotonic()``):

``realtime``  simulated time = wall time since start (what QGC, MAVSDK, field use).
``speedup``   simulated time = S x wall time; the loop sleeps to hold the pace
              and, if the machine cannot keep up, runs as fast as it can and
              reports the achieved factor.
``lockstep``  simulated time advances only when every participating client
              has answered the latest state (below); no sleeping, so a run goes
              as fast as the slowest participant allows and is deterministic.

Lockstep contract (for our companions; external tools should use realtime or speedup)
---------------------------------------------------------------------------------
- The world advances in ticks of ``period_s`` (default 20 ms: the companion's
  50 Hz loop). After advancing to tick time ``T`` the SITL sends the telemetry
  that was due during the tick, each message stamped with its own frame's
  ``time_boot_ms <= T``, all at once: one datagram per link (a few if the tick's
  messages exceed a datagram), so a participant wakes once per tick.
- A participant answers tick ``T`` by sending, after any commands it has for
  that tick, one SET_ATTITUDE_TARGET with ``time_boot_ms >= T`` (the stamp of
  the newest telemetry it used). The setpoint is its last message of the tick.
- The SITL advances vehicle i to ``T + period_s`` once its participant's newest
  stamp is ``>= T`` and every other vehicle has reached ``T``: vehicles are never
  more than one tick apart, and a vehicle whose companion answered early is flown
  while the others still compute (sitl_sim/lockstep.py). So all messages a client
  sends for tick ``T`` are handled before its vehicle moves, in the order sent: the
  same run twice gives the same logs, and the same logs as a world that moves every
  vehicle at once.
- The SITL reads its sockets between vehicles' ticks, never while it computes a
  tick's frames. Anything arriving for a vehicle is handled at that vehicle's time
  (from a non-participant, say: stamped with the time its vehicle has reached), in
  the order received. Realtime and speedup read the sockets every frame.
- A contact (vehicle-vehicle, vehicle-obstacle) is checked on every frame once every
  vehicle has flown it; its STATUSTEXT goes out with the next tick's telemetry.
- Participants: every vehicle by default. The world does not start until
  each participant has sent its first setpoint (a companion streams idle
  setpoints from connection on, as PX4's offboard mode requires anyway).
- A participant that does not answer within ``timeout_s`` of wall time is
  dropped from lockstep (logged, STATUSTEXT); the world goes on and its vehicle
  meets the firmware's own offboard-loss failsafe in simulated time. It rejoins
  as soon as its stamp catches up with the current tick.
- A participant whose companion sent HEARTBEAT with MAV_STATE_POWEROFF (what the
  bundled companion sends as it ends) is dropped when it is next waited for,
  without the timeout (logged, an INFO STATUSTEXT, counted as ``lockstep_ended``).
  Once every participant has, the world stops advancing until one comes back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

ClockKind = Literal["realtime", "speedup", "lockstep"]
SPEEDUP_RANGE = (0.01, 10_000.0)
"""Allowed speed-up factors [simulated s per wall s]."""
LOCKSTEP_PERIOD_RANGE_S = (0.001, 1.0)
"""Allowed lockstep tick periods [s]."""


@dataclass(frozen=True)
class ClockConfig:
    """How simulated time relates to wall time."""

    kind: ClockKind = "realtime"
    speedup: float = 1.0
    """simulated seconds per wall second (speedup only)"""
    lockstep_period_s: float = 0.02
    lockstep_timeout_s: float = 5.0
    """wall seconds a participant may stay silent before it is dropped"""
    lockstep_start_timeout_s: float = 60.0
    """wall seconds to wait for every participant's first setpoint"""

    def __post_init__(self) -> None:
        if self.kind not in ("realtime", "speedup", "lockstep"):
            raise ValueError(f"kind: {self.kind!r} is not realtime, speedup or lockstep")
        lo, hi = SPEEDUP_RANGE
        if not (lo <= self.speedup <= hi):
            raise ValueError(f"speedup: {self.speedup} must be within {lo:g}..{hi:g}")
        lo, hi = LOCKSTEP_PERIOD_RANGE_S
        if not (lo <= self.lockstep_period_s <= hi):
            raise ValueError(
                f"lockstep_period_s: {self.lockstep_period_s} must be {lo:g}..{hi:g} s"
            )
        if self.lockstep_timeout_s <= 0.0 or self.lockstep_start_timeout_s <= 0.0:
            raise ValueError("lockstep_timeout_s: timeouts must be > 0")

    @property
    def factor(self) -> float:
        """Target simulated seconds per wall second (inf for lockstep: as fast as possible)."""
        if self.kind == "realtime":
            return 1.0
        if self.kind == "speedup":
            return self.speedup
        return float("inf")


class Pacer:
    """Holds a loop to a simulated-per-wall-second factor; measures what it achieved."""

    def __init__(self, factor: float) -> None:
        self.factor = factor
        self._wall0 = time.monotonic()
        self._sim0 = 0.0
        self.slept_s = 0.0
        self.lost_s = 0.0
        """simulated time [s] given up on by falling more than 1 s behind, in all"""

    def restart(self, sim_s: float) -> None:
        """Start pacing from simulated time ``sim_s`` now (after a pause, e.g. lockstep start)."""
        self._wall0 = time.monotonic()
        self._sim0 = sim_s

    def wait_until(self, sim_s: float) -> None:
        """Sleep until the wall clock reaches the moment that maps to ``sim_s``."""
        if self.factor == float("inf"):
            return
        target = self._wall0 + (sim_s - self._sim0) / self.factor
        delay = target - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
            self.slept_s += delay
        elif delay < -1.0:
            # More than a second behind: do not try to catch up in a burst later.
            self.lost_s += -delay * self.factor
            self.restart(sim_s)

    def achieved_factor(self, sim_s: float) -> float:
        """Simulated seconds per wall second since the last restart."""
        wall = time.monotonic() - self._wall0
        return (sim_s - self._sim0) / wall if wall > 0 else float("nan")
