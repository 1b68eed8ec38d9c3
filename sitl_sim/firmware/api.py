"""The contract between the emulated firmware (pure) and the MAVLink layer (I/O).

The firmware (`sitl_sim/firmware/`) is the emulated autopilot's brain: modes,
arming, offboard handling, failsafes, parameters, its own take-off/hold/land
flying. It never imports pymavlink and never touches a socket or a clock: the
MAVLink layer (`sitl_sim/mavlink/`) decodes messages into the value types
below, calls the firmware with the simulated time, and encodes what comes
back. Numbers that are MAVLink's own (MAV_CMD ids, MAV_RESULT, MAV_STATE,
MAV_LANDED_STATE, MAV_SEVERITY) are kept as plain ints with the names below,
so both sides agree without sharing pymavlink.

Time: every call takes ``now_s``, simulated seconds since the SITL started
(``time_boot_ms = round(now_s * 1000)`` on the wire).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Protocol

import numpy as np

from companion.control.attitude import AttitudeSetpoint, RateSetpoint


class Persona(StrEnum):
    """Which autopilot the SITL impersonates on the wire."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class MavResult(IntEnum):
    """MAV_RESULT (common.xml)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


class MavState(IntEnum):
    """MAV_STATE for HEARTBEAT.system_status."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6


class LandedState(IntEnum):
    """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Severity(IntEnum):
    """MAV_SEVERITY for STATUSTEXT."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class Cmd(IntEnum):
    """MAV_CMD ids the firmware handles (the MAVLink layer handles 511, 512, 520 itself)."""

    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_FLIGHTTERMINATION = 185
    COMPONENT_ARM_DISARM = 400


MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128
ARM_FORCE_MAGIC = 21196.0
"""COMPONENT_ARM_DISARM param2 that forces arming / kills (disarms in the air)."""


@dataclass(frozen=True)
class CommandIn:
    """A COMMAND_LONG (or COMMAND_INT) addressed to this vehicle.

    Attributes:
        command: MAV_CMD id.
        params: param1..param7 (NaN where the sender left them unset; MAVSDK sends
            NaN to PX4 and 0 to ArduPilot).
        source_sysid, source_compid: the sender.
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_sysid: int
    source_compid: int


@dataclass(frozen=True)
class CommandOut:
    """The firmware's answer, sent back as COMMAND_ACK."""

    result: MavResult
    text: str = ""
    """why, for a STATUSTEXT when refused ("" when accepted)"""


TYPE_MASK_ROLL_RATE_IGNORE = 1
TYPE_MASK_PITCH_RATE_IGNORE = 2
TYPE_MASK_YAW_RATE_IGNORE = 4
TYPE_MASK_THRUST_BODY_SET = 32
TYPE_MASK_THROTTLE_IGNORE = 64
TYPE_MASK_ATTITUDE_IGNORE = 128


@dataclass(frozen=True)
class AttitudeTargetIn:
    """A SET_ATTITUDE_TARGET as received (not yet validated).

    Attributes:
        time_boot_ms: sender's timestamp; in lockstep, the simulated time of the
            telemetry the sender answered [ms].
        type_mask: ATTITUDE_TARGET_TYPEMASK bits (constants above).
        q: (w, x, y, z) as received, FRD to NED.
        body_rates_frd_rad_s: (roll, pitch, yaw) rates as received.
        thrust: as received (PX4: collective thrust 0..1; ArduPilot: climb-rate
            demand 0..1 by default, thrust -1..1 with GUID_OPTIONS bit 3).
        thrust_body: the thrust_body field (used only with THRUST_BODY_SET).
    """

    time_boot_ms: int
    type_mask: int
    q: tuple[float, float, float, float]
    body_rates_frd_rad_s: tuple[float, float, float]
    thrust: float
    thrust_body: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SetpointVerdict:
    """Whether an attitude target was taken; a rejected one leaves the last good one."""

    accepted: bool
    reason: str = ""
    """for a rate-limited STATUSTEXT warning when rejected"""


@dataclass(frozen=True)
class StatusText:
    severity: Severity
    text: str
    """at most 50 characters go into one STATUSTEXT"""


@dataclass(frozen=True)
class FirmwareOutput:
    """What the firmware wants this inner-loop step.

    Attributes:
        setpoint: attitude or rate set-point for the attitude stage (mixer and PWM
            follow), or None to hold the motors at PWM min (disarmed, killed).
        events: STATUSTEXT messages to send (mode changes, failsafes, refusals).
    """

    setpoint: AttitudeSetpoint | RateSetpoint | None
    events: tuple[StatusText, ...] = ()


@dataclass(frozen=True)
class VehicleSnapshot:
    """The true vehicle state the firmware sees (perfect estimator), NED relative to home."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    q_frd_to_ned: np.ndarray
    rates_frd_rad_s: np.ndarray
    on_ground: bool

    @classmethod
    def of(
        cls,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        q_frd_to_ned: np.ndarray,
        rates_frd_rad_s: np.ndarray,
        on_ground: bool,
    ) -> VehicleSnapshot:
        """``VehicleSnapshot(...)`` (the same object) without the frozen ``__init__``'s
        one ``object.__setattr__`` per field: the server builds one per vehicle and frame."""
        snap = object.__new__(cls)
        snap.__dict__.update(
            pos_ned_m=pos_ned_m,
            vel_ned_m_s=vel_ned_m_s,
            q_frd_to_ned=q_frd_to_ned,
            rates_frd_rad_s=rates_frd_rad_s,
            on_ground=on_ground,
        )
        return snap


@dataclass(frozen=True)
class HeartbeatFields:
    """What HEARTBEAT (and the telemetry) needs from the firmware state."""

    autopilot: int
    """MAV_AUTOPILOT: 12 PX4, 3 ArduPilot"""
    base_mode: int
    custom_mode: int
    system_status: MavState
    armed: bool
    mode_name: str
    """human-readable, e.g. "OFFBOARD", "AUTO.LOITER", "GUIDED" (logs, STATUSTEXT)"""


class ParamType(IntEnum):
    """MAV_PARAM_TYPE of the values served (PX4 serves INT32 and REAL32 only)."""

    INT32 = 6
    REAL32 = 9


@dataclass(frozen=True)
class ParamValue:
    """One parameter as PARAM_VALUE reports it."""

    name: str
    """at most 16 characters"""
    value: float
    """the value (an integral float for INT32)"""
    type: ParamType
    index: int
    count: int


class Params(Protocol):
    """The vehicle's parameter table (order fixed, so indices are stable)."""

    def count(self) -> int: ...

    def by_index(self, index: int) -> ParamValue | None: ...

    def by_name(self, name: str) -> ParamValue | None: ...

    def set(self, name: str, value: float) -> ParamValue | str:
        """Set and return the new value, or an error text (unknown name, out of range, NaN)."""
        ...


@dataclass(frozen=True)
class BatteryState:
    """A simple battery model's output (BATTERY_STATUS / SYS_STATUS)."""

    voltage_v: float
    current_a: float
    remaining_frac: float
    """0..1"""
    cells: int
    consumed_mah: float


class Firmware(Protocol):
    """What the MAVLink layer and the server loop call on each vehicle's firmware."""

    def handle_command(self, cmd: CommandIn, now_s: float) -> CommandOut | None:
        """Handle a command; None when the firmware does not know it (layer ACKs UNSUPPORTED)."""
        ...

    def handle_attitude_target(self, msg: AttitudeTargetIn, now_s: float) -> SetpointVerdict:
        """Validate and store a SET_ATTITUDE_TARGET (proof of life for offboard/guided)."""
        ...

    def step(self, now_s: float, state: VehicleSnapshot, dt_s: float) -> FirmwareOutput:
        """Advance the state machine (failsafes, auto modes, auto-disarm) and pick the set-point."""
        ...

    def heartbeat(self) -> HeartbeatFields: ...

    def landed_state(self) -> LandedState: ...

    def in_offboard_control(self) -> bool:
        """True while an external set-point stream is flying the vehicle (OFFBOARD/GUIDED*)."""
        ...

    @property
    def params(self) -> Params: ...

    def battery(self) -> BatteryState: ...

    def last_attitude_target(self) -> AttitudeTargetIn | None:
        """The last accepted SET_ATTITUDE_TARGET (for the ATTITUDE_TARGET stream)."""
        ...

    def streams_by_default(self) -> bool:
        """PX4: telemetry streams from boot. ArduPilot persona: see the persona's docs."""
        ...
