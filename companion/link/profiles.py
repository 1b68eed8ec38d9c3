"""Autopilot profiles: everything that differs between PX4 and ArduCopter, in one place.

A :class:`Profile` holds the MAV_AUTOPILOT id the HEARTBEAT must carry, the custom-mode
numbers of the modes the companion uses (offboard, hold, land) and how DO_SET_MODE
encodes them, the order of arming and mode switch, whether telemetry streams must be
requested, and what SET_ATTITUDE_TARGET's thrust means (checklist sections 2, 3, 6).

=====================  ==================================  ===================================
                       PX4 (``px4``)                       ArduCopter (``ardupilot``)
=====================  ==================================  ===================================
HEARTBEAT.autopilot    12 (MAV_AUTOPILOT_PX4)              3 (MAV_AUTOPILOT_ARDUPILOTMEGA)
offboard mode          OFFBOARD (main 6: 0x00060000)       GUIDED_NOGPS (20)
hold mode              AUTO.LOITER (4/3: 0x03040000)       LOITER (5); LAND (9) if refused
land mode              AUTO.LAND (4/6: 0x06040000)         LAND (9)
DO_SET_MODE params     (1 [+128 armed], main, sub)         (1, mode number, 0)
sequence               stream setpoints, arm, OFFBOARD     GUIDED_NOGPS, arm (retried until
                       (PX4 needs the stream first)        the EKF is ready)
telemetry              streams by default                  ask (SET_MESSAGE_INTERVAL and
                                                           REQUEST_DATA_STREAM)
thrust                 collective thrust 0..1 (mapping     GUID_OPTIONS bit 3 (8) set: the
                       ``max_thrust`` for the bundled      same; unset (default): a climb-rate
                       SITL, ``hover_thrust`` otherwise)   demand, 0.5 = hold altitude
=====================  ==================================  ===================================

ArduCopter's climb-rate thrust (GUID_OPTIONS without bit 3): ``t = 0.5 + v_up /
(2 WPNAV_SPEED_UP)`` for a climb and ``t = 0.5 - v_down / (2 WPNAV_SPEED_DN)`` for a
descent, clipped to 0..1 (:func:`climb_rate_thrust`); the companion derives ``v_up``
from its position law's desired velocity (eq 13 virtual control, z axis).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

ProfileName = Literal["px4", "ardupilot"]
ThrustSemantics = Literal["collective", "climb_rate"]

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
GUID_OPTIONS_SET_ATTITUDE_TARGET_THRUST = 8
"""ArduCopter GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not climb rate."""

# MAVLink message ids the companion needs.
MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_ATTITUDE = 30
MSG_ATTITUDE_QUATERNION = 31
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_HOME_POSITION = 242
MSG_EXTENDED_SYS_STATE = 245
MSG_GPS_RAW_INT = 24
MSG_SERVO_OUTPUT_RAW = 36
MSG_ATTITUDE_TARGET = 83
MSG_ACTUATOR_OUTPUT_STATUS = 375

PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
                  7: "STABILIZED", 8: "RATTITUDE"}  # fmt: skip
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                      8: "FOLLOW_TARGET", 9: "PRECLAND"}  # fmt: skip
ARDUCOPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED",
                    5: "LOITER", 6: "RTL", 7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT",
                    14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
                    19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
                    23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE",
                    27: "AUTO_RTL", 28: "TURTLE"}  # fmt: skip


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


def px4_main_sub(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


@dataclass(frozen=True)
class Profile:
    """What the companion must do differently per autopilot (see the module table).

    Attributes:
        name: "px4" or "ardupilot".
        mav_autopilot: the HEARTBEAT.autopilot value this profile expects.
        offboard_mode: custom_mode of the mode SET_ATTITUDE_TARGET flies in.
        hold_mode: custom_mode of the position hold used as the safe state.
        hold_fallback_mode: custom_mode tried when hold is refused (None: none).
        land_mode: custom_mode of the autopilot's own landing.
        arm_before_offboard: arm first, then switch (PX4); else switch, then arm.
        prestream_s: seconds of setpoint stream before asking for the offboard mode [s].
        request_streams: ask for telemetry streams (ArduPilot).
    """

    name: ProfileName
    mav_autopilot: int
    offboard_mode: int
    hold_mode: int
    hold_fallback_mode: int | None
    land_mode: int
    arm_before_offboard: bool
    prestream_s: float
    request_streams: bool

    def set_mode_params(self, custom_mode: int, armed: bool) -> tuple[float, float, float]:
        """DO_SET_MODE (176) params 1-3 for ``custom_mode`` (as MAVSDK sends them)."""
        if self.name == "px4":
            main, sub = px4_main_sub(custom_mode)
            base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            return float(base), float(main), float(sub)
        return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode), 0.0

    def mode_name(self, custom_mode: int | None) -> str:
        """Readable name of a HEARTBEAT custom_mode (e.g. "OFFBOARD", "AUTO.LOITER")."""
        if custom_mode is None:
            return "?"
        if self.name == "px4":
            main, sub = px4_main_sub(custom_mode)
            name = PX4_MAIN_MODES.get(main, f"MAIN{main}")
            if main == 4:
                return f"AUTO.{PX4_AUTO_SUB_MODES.get(sub, f'SUB{sub}')}"
            return name
        return ARDUCOPTER_MODES.get(custom_mode, f"MODE{custom_mode}")

    def is_mode(self, custom_mode: int | None, wanted: int) -> bool:
        """True when a HEARTBEAT custom_mode is ``wanted`` (PX4: main and sub mode match)."""
        if custom_mode is None:
            return False
        if self.name == "px4":
            main, sub = px4_main_sub(custom_mode)
            w_main, w_sub = px4_main_sub(wanted)
            return main == w_main and (w_main != 4 or sub == w_sub)
        return custom_mode == wanted

    def is_offboard(self, custom_mode: int | None) -> bool:
        """True while the autopilot is in the mode the companion flies."""
        return self.is_mode(custom_mode, self.offboard_mode)


PX4 = Profile(
    name="px4",
    mav_autopilot=MAV_AUTOPILOT_PX4,
    offboard_mode=px4_custom_mode(6),
    hold_mode=px4_custom_mode(4, 3),
    hold_fallback_mode=None,
    land_mode=px4_custom_mode(4, 6),
    arm_before_offboard=True,
    prestream_s=1.0,
    request_streams=False,
)
ARDUPILOT = Profile(
    name="ardupilot",
    mav_autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    offboard_mode=20,
    hold_mode=5,
    hold_fallback_mode=9,
    land_mode=9,
    arm_before_offboard=False,
    prestream_s=0.0,
    request_streams=True,
)
PROFILES: dict[str, Profile] = {"px4": PX4, "ardupilot": ARDUPILOT}

ARDUPILOT_STREAMS_HZ: dict[int, float] = {
    MSG_GLOBAL_POSITION_INT: 50.0,
    MSG_ATTITUDE_QUATERNION: 50.0,
    MSG_ATTITUDE: 50.0,
    MSG_LOCAL_POSITION_NED: 10.0,
    MSG_EXTENDED_SYS_STATE: 5.0,
    MSG_SYS_STATUS: 2.0,
    MSG_HOME_POSITION: 0.5,
}
"""What the ArduPilot profile asks for [Hz] (the loop needs position and attitude at its rate)."""

ARDUPILOT_DATA_STREAMS_HZ: dict[int, int] = {2: 2, 6: 50, 10: 50}
"""REQUEST_DATA_STREAM groups (EXTENDED_STATUS, POSITION, EXTRA1) -> Hz, for older firmware."""


def autopilot_name(mav_autopilot: int | None) -> str:
    """Readable MAV_AUTOPILOT."""
    return {MAV_AUTOPILOT_PX4: "PX4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}.get(
        mav_autopilot or -1, f"autopilot {mav_autopilot}"
    )


def ardupilot_thrust_semantics(guid_options: int) -> ThrustSemantics:
    """ArduCopter's SET_ATTITUDE_TARGET thrust meaning for a GUID_OPTIONS value."""
    return "collective" if guid_options & GUID_OPTIONS_SET_ATTITUDE_TARGET_THRUST else "climb_rate"


def climb_rate_thrust(v_up_m_s: float, speed_up_m_s: float, speed_dn_m_s: float) -> float:
    """ArduCopter's climb-rate "thrust" [0..1] for a climb rate ``v_up_m_s`` [m/s, up > 0].

    ``0.5 + v_up / (2 speed_up)`` when climbing, ``0.5 + v_up / (2 speed_dn)`` when
    descending (``v_up < 0``), clipped to 0..1. ``speed_up_m_s`` / ``speed_dn_m_s`` are
    WPNAV_SPEED_UP / WPNAV_SPEED_DN converted to m/s (both > 0).
    """
    if not (speed_up_m_s > 0.0 and speed_dn_m_s > 0.0):
        raise ValueError(f"speed_up_m_s: speeds must be > 0, got {speed_up_m_s}, {speed_dn_m_s}")
    scale = speed_up_m_s if v_up_m_s >= 0.0 else speed_dn_m_s
    return min(max(0.5 + v_up_m_s / (2.0 * scale), 0.0), 1.0)


def climb_rate_from_thrust(thrust: float, speed_up_m_s: float, speed_dn_m_s: float) -> float:
    """Inverse of :func:`climb_rate_thrust` (what ArduCopter flies) [m/s, up > 0]."""
    t = min(max(thrust, 0.0), 1.0)
    return (t - 0.5) * 2.0 * (speed_up_m_s if t >= 0.5 else speed_dn_m_s)


PX4_UNUSED_STREAMS: tuple[int, ...] = (
    MSG_ATTITUDE,
    MSG_LOCAL_POSITION_NED,
    MSG_GPS_RAW_INT,
    MSG_ATTITUDE_TARGET,
    MSG_SERVO_OUTPUT_RAW,
    MSG_ACTUATOR_OUTPUT_STATUS,
)
"""PX4 onboard streams (MAVLINK_MODE_ONBOARD: ATTITUDE 100 Hz, LOCAL_POSITION_NED 30 Hz,
the others 10 Hz; checklist 5) that the companion does not read: ``autopilot.unused_streams
= "off"`` turns them off (SET_MESSAGE_INTERVAL -1, checklist 4.6). ATTITUDE is the
attitude source only while no ATTITUDE_QUATERNION has arrived, so the link keeps it then."""
