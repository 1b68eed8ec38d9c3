"""The autopilot link interface: what the runtime needs from a MAVLink backend.

Two backends implement the :class:`AutopilotLink` protocol:
:mod:`companion.link.pymavlink_link` (default, every profile) and
:mod:`companion.link.mavsdk_link` (PX4 profile, through MAVSDK's Offboard plugin). The method
names follow MAVSDK's plugins where they exist (``arm``/``disarm``/``hold``/``land`` of
Action, ``set_attitude`` of Offboard, ``get_param_float``/``set_param_float`` of Param).

Design rules of the interface:

- **Single-threaded and poll-driven.** :meth:`AutopilotLink.poll` receives for at most
  ``timeout_s`` and returns early once ``stop()`` is true (checked between datagrams
  where the transport keeps them apart, so that a tick sees the whole burst; otherwise
  after each message).
  Everything else is non-blocking except parameter access. This is what lets the
  runtime follow the SITL's lockstep contract (answer each tick at once) and keep the
  setpoint stream going while commands are pending.
- **Commands return futures.** ``arm()``, ``set_offboard()``, ... return a
  :class:`concurrent.futures.Future` resolved with a :class:`CommandResult` when the
  autopilot's COMMAND_ACK arrives or the resend policy gives up. A MAVSDK backend can
  resolve the same futures from its asyncio thread.
- **Telemetry is a snapshot** (:class:`companion.link.telemetry.TelemetrySnapshot`) in
  SI units, in the autopilot's terms (WGS84 position, NED velocity, attitude); the
  conversion to the mission frame is :func:`companion.link.telemetry.state_in_mission_frame`.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Protocol

from companion.link.telemetry import TelemetrySnapshot
from uavcore.rotation import FloatArray


class CommandResult(enum.Enum):
    """Outcome of a command: MAV_RESULT values, plus TIMEOUT (no ACK after the resends)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6
    TIMEOUT = -1

    @property
    def ok(self) -> bool:
        """True for ACCEPTED."""
        return self is CommandResult.ACCEPTED


@dataclass(frozen=True)
class AutopilotInfo:
    """Who answered: from the autopilot's HEARTBEAT (component 1).

    Attributes:
        sysid: MAVLink system id of the vehicle.
        autopilot: MAV_AUTOPILOT (12 PX4, 3 ArduPilotMega).
        vehicle_type: MAV_TYPE (2 quadrotor).
        mavlink_version: 1 or 2, as seen on the wire.
    """

    sysid: int
    autopilot: int
    vehicle_type: int
    mavlink_version: int


@dataclass(frozen=True)
class AttitudeCommand:
    """One SET_ATTITUDE_TARGET with type_mask 7 (attitude quaternion + thrust).

    Attributes:
        time_boot_ms: stamp [ms]: the autopilot time of the telemetry the tick used.
        q_frd_to_ned: attitude [w, x, y, z], unit norm.
        thrust: the wire thrust [0..1] in the profile's meaning (normalised collective
            thrust, or ArduPilot's climb-rate demand).
    """

    time_boot_ms: int
    q_frd_to_ned: FloatArray
    thrust: float


class AutopilotLink(Protocol):
    """A connection to one vehicle's autopilot (see the module docstring)."""

    def connect(self) -> None:
        """Open the connection (no traffic needed yet); raises ConnectionError."""
        ...

    def poll(self, timeout_s: float, stop: Callable[[], bool] | None = None) -> int:
        """Receive for at most ``timeout_s`` [s] wall time, returning early once ``stop()``
        is true; updates the telemetry, resolves/resends commands. Returns messages read."""
        ...

    def wait_heartbeat(self, timeout_s: float) -> AutopilotInfo | None:
        """Block until the autopilot's first HEARTBEAT (or None after ``timeout_s``)."""
        ...

    def autopilot_info(self) -> AutopilotInfo | None:
        """The autopilot seen so far (None before its first HEARTBEAT)."""
        ...

    def request_streams(self, rates_hz: dict[int, float]) -> None:
        """Ask for message id -> rate [Hz] (ArduPilot; PX4 streams by default)."""
        ...

    def stop_streams(self, msgids: tuple[int, ...]) -> tuple[int, ...]:
        """Turn the streams ``msgids`` off (SET_MESSAGE_INTERVAL -1, not ACK-tracked);
        returns the ids asked for (ATTITUDE is kept while it is the attitude source)."""
        ...

    def request_message(self, msgid: int) -> Future[CommandResult]:
        """REQUEST_MESSAGE (512) for one message id (e.g. HOME_POSITION 242)."""
        ...

    def telemetry(self) -> TelemetrySnapshot:
        """The newest telemetry (a copy)."""
        ...

    def time_boot_ms(self) -> int | None:
        """``telemetry().time_boot_ms`` [ms], cheap enough to call after every message."""
        ...

    def arm(self) -> Future[CommandResult]: ...

    def disarm(self, force: bool = False) -> Future[CommandResult]: ...

    def set_offboard(self) -> Future[CommandResult]:
        """PX4 OFFBOARD, ArduPilot GUIDED_NOGPS (the profile's offboard mode)."""
        ...

    def hold(self) -> Future[CommandResult]:
        """The profile's hold mode (PX4 AUTO.LOITER, ArduPilot LOITER)."""
        ...

    def land(self) -> Future[CommandResult]:
        """The profile's land mode (PX4 AUTO.LAND, ArduPilot LAND)."""
        ...

    def set_mode(self, custom_mode: int) -> Future[CommandResult]:
        """DO_SET_MODE with a raw custom mode (the profile's encoding)."""
        ...

    def send_attitude(self, cmd: AttitudeCommand) -> None:
        """SET_ATTITUDE_TARGET (type_mask 7) to the autopilot."""
        ...

    def send_heartbeat(self) -> None:
        """Our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER); the runtime calls it at 1 Hz."""
        ...

    def send_poweroff(self) -> None:
        """Our last HEARTBEAT, MAV_STATE_POWEROFF: the companion is ending (a lockstep SITL
        stops waiting for its set-points at once; an autopilot only notes it)."""
        ...

    def get_param(self, name: str, timeout_s: float = 3.0) -> float | None:
        """Read a parameter (blocking; None when it does not answer)."""
        ...

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> bool:
        """Write a parameter (blocking); True once the autopilot echoes the value."""
        ...

    def close(self) -> None: ...
