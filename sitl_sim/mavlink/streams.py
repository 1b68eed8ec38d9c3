"""Telemetry stream rates and the per-link scheduler, driven by simulated time.

Default rates
-------------
- PX4 onboard (API) link: ``configure_streams_to_default`` MAVLINK_MODE_ONBOARD as
  listed in the checklist (section 5), plus ACTUATOR_OUTPUT_STATUS at 10 Hz (MAVSDK's
  actuator outputs come from it). No TIMESYNC requests are sent.
- PX4 GCS link (``GcsProfile.PX4_SITL``): MAVLINK_MODE_NORMAL rates, with the
  position, attitude, attitude target and servo streams raised to 50 Hz as
  PX4's ``px4-rc.mavlink`` does for SITL. ``GcsProfile.LIGHT`` keeps those at 5 Hz
  for large fleets on one ground station.
- ArduPilot persona: HEARTBEAT only until a client asks (REQUEST_DATA_STREAM or
  SET_MESSAGE_INTERVAL), as a real ArduCopter SITL (checklist 11); if the firmware
  says ``streams_by_default()``, the PX4 tables above are used.

Scheduling
----------
Each link keeps, per enabled message id, an interval and the next due time in
simulated seconds. ``due(now_s)`` returns the ids whose time has come and advances
each by one interval (so the average rate is exact when ``publish`` is called at
least as often as the fastest stream); a stream that fell more than one interval
behind (publish called more slowly, or a jump in time) restarts from ``now_s``
instead of bursting. ``due`` returns at once while ``now_s`` is before the
earliest due time, which keeps 50 vehicles x 2 links cheap.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import StrEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = mavlink2.MAVLINK_MSG_ID_SYS_STATUS
SYSTEM_TIME = mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME
GPS_RAW_INT = mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT
ATTITUDE = mavlink2.MAVLINK_MSG_ID_ATTITUDE
ATTITUDE_QUATERNION = mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
GLOBAL_POSITION_INT = mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
SERVO_OUTPUT_RAW = mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW
VFR_HUD = mavlink2.MAVLINK_MSG_ID_VFR_HUD
ATTITUDE_TARGET = mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET
BATTERY_STATUS = mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS
HOME_POSITION = mavlink2.MAVLINK_MSG_ID_HOME_POSITION
EXTENDED_SYS_STATE = mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
ACTUATOR_OUTPUT_STATUS = mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS
TIMESYNC = mavlink2.MAVLINK_MSG_ID_TIMESYNC

STREAMABLE = frozenset(
    {
        HEARTBEAT,
        TIMESYNC,
        SYS_STATUS,
        SYSTEM_TIME,
        GPS_RAW_INT,
        ATTITUDE,
        ATTITUDE_QUATERNION,
        LOCAL_POSITION_NED,
        GLOBAL_POSITION_INT,
        SERVO_OUTPUT_RAW,
        VFR_HUD,
        ATTITUDE_TARGET,
        BATTERY_STATUS,
        HOME_POSITION,
        EXTENDED_SYS_STATE,
        ACTUATOR_OUTPUT_STATUS,
    }
)
"""Message ids that SET_MESSAGE_INTERVAL may enable."""

PX4_ONBOARD_RATES_HZ: Mapping[int, float] = {
    HEARTBEAT: 1.0,
    ATTITUDE: 100.0,
    ATTITUDE_QUATERNION: 50.0,
    GLOBAL_POSITION_INT: 50.0,
    LOCAL_POSITION_NED: 30.0,
    GPS_RAW_INT: 10.0,
    EXTENDED_SYS_STATE: 5.0,
    SYS_STATUS: 5.0,
    ATTITUDE_TARGET: 10.0,
    SERVO_OUTPUT_RAW: 10.0,
    ACTUATOR_OUTPUT_STATUS: 10.0,
    SYSTEM_TIME: 1.0,
    BATTERY_STATUS: 0.5,
    HOME_POSITION: 0.5,
    TIMESYNC: 10.0,
}
"""PX4 MAVLINK_MODE_ONBOARD defaults (checklist 5; TIMESYNC requests per 10.2) [Hz]."""

_PX4_NORMAL_RATES_HZ: Mapping[int, float] = {
    HEARTBEAT: 1.0,
    SYS_STATUS: 1.0,
    EXTENDED_SYS_STATE: 1.0,
    GPS_RAW_INT: 1.0,
    SYSTEM_TIME: 1.0,
    BATTERY_STATUS: 0.5,
    HOME_POSITION: 0.5,
    VFR_HUD: 4.0,
}

PX4_GCS_SITL_RATES_HZ: Mapping[int, float] = {
    **_PX4_NORMAL_RATES_HZ,
    ATTITUDE: 50.0,
    ATTITUDE_QUATERNION: 50.0,
    ATTITUDE_TARGET: 50.0,
    LOCAL_POSITION_NED: 50.0,
    GLOBAL_POSITION_INT: 50.0,
    SERVO_OUTPUT_RAW: 50.0,
}
"""PX4 SITL GCS link: MAVLINK_MODE_NORMAL plus px4-rc.mavlink's 50 Hz streams [Hz]."""

PX4_GCS_LIGHT_RATES_HZ: Mapping[int, float] = {
    **_PX4_NORMAL_RATES_HZ,
    ATTITUDE: 5.0,
    ATTITUDE_QUATERNION: 5.0,
    ATTITUDE_TARGET: 2.0,
    LOCAL_POSITION_NED: 5.0,
    GLOBAL_POSITION_INT: 5.0,
    SERVO_OUTPUT_RAW: 2.0,
}
"""A lighter GCS link for many vehicles on one ground station [Hz]."""

HEARTBEAT_ONLY_RATES_HZ: Mapping[int, float] = {HEARTBEAT: 1.0}
"""ArduPilot before any stream request."""


class GcsProfile(StrEnum):
    """Which default rates the GCS link uses."""

    PX4_SITL = "px4_sitl"
    LIGHT = "light"


GCS_PROFILES: Mapping[GcsProfile, Mapping[int, float]] = {
    GcsProfile.PX4_SITL: PX4_GCS_SITL_RATES_HZ,
    GcsProfile.LIGHT: PX4_GCS_LIGHT_RATES_HZ,
}

# ArduPilot REQUEST_DATA_STREAM groups (MAV_DATA_STREAM ids), limited to what we send;
# after ArduCopter's GCS_MAVLink_Copter.cpp STREAM_* lists.
MAV_DATA_STREAM_ALL = 0
AP_STREAM_GROUPS: Mapping[int, tuple[int, ...]] = {
    1: (),  # RAW_SENSORS (RAW_IMU, SCALED_PRESSURE: not simulated)
    2: (SYS_STATUS, GPS_RAW_INT, EXTENDED_SYS_STATE),  # EXTENDED_STATUS
    3: (SERVO_OUTPUT_RAW,),  # RC_CHANNELS
    4: (),  # RAW_CONTROLLER
    6: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),  # POSITION
    10: (ATTITUDE, ATTITUDE_QUATERNION),  # EXTRA1
    11: (VFR_HUD,),  # EXTRA2
    12: (SYSTEM_TIME, BATTERY_STATUS),  # EXTRA3
}


def ap_group_members(stream_id: int) -> tuple[int, ...] | None:
    """Message ids of an ArduPilot stream group (ALL = every group); None if unknown."""
    if stream_id == MAV_DATA_STREAM_ALL:
        return tuple(m for ids in AP_STREAM_GROUPS.values() for m in ids)
    return AP_STREAM_GROUPS.get(stream_id)


_EPS_S = 1e-9


class StreamSchedule:
    """Per-link stream intervals and due times, in simulated seconds."""

    MIN_INTERVAL_S = 0.001
    """Fastest allowed stream (1 kHz); faster requests are clamped."""

    def __init__(self, defaults_hz: Mapping[int, float]) -> None:
        self._defaults_hz = dict(defaults_hz)
        self._interval_s: dict[int, float] = {}
        self._next_s: dict[int, float] = {}
        self._earliest_s = -1.0
        self._last_now_s = -1.0
        self.reset_to(defaults_hz)

    def reset_to(self, rates_hz: Mapping[int, float]) -> None:
        """Replace the current rates (and the defaults used by "0 = default") with ``rates_hz``."""
        self._defaults_hz = dict(rates_hz)
        self._interval_s = {m: 1.0 / r for m, r in rates_hz.items() if r > 0.0}
        self._next_s = {m: -1.0 for m in self._interval_s}
        self._earliest_s = -1.0

    def interval_us(self, msgid: int) -> int:
        """Current interval [us] of ``msgid``; -1 when disabled (MESSAGE_INTERVAL convention)."""
        iv = self._interval_s.get(msgid)
        return -1 if iv is None else round(iv * 1e6)

    def rates_hz(self) -> dict[int, float]:
        """Current rates [Hz] by message id (enabled streams only)."""
        return {m: 1.0 / iv for m, iv in self._interval_s.items()}

    def set_interval_s(self, msgid: int, interval_s: float | None) -> None:
        """Set a stream: ``interval_s`` > 0 [s]; 0 or negative disables; None restores default."""
        if interval_s is None:
            rate = self._defaults_hz.get(msgid, 0.0)
            interval_s = 1.0 / rate if rate > 0.0 else 0.0
        if interval_s <= 0.0:
            self._interval_s.pop(msgid, None)
            self._next_s.pop(msgid, None)
            return
        self._interval_s[msgid] = max(interval_s, self.MIN_INTERVAL_S)
        self._next_s[msgid] = -1.0  # due at the next call
        self._earliest_s = -1.0

    def set_rate_hz(self, msgid: int, rate_hz: float) -> None:
        """Set a stream's rate [Hz]; 0 disables."""
        self.set_interval_s(msgid, 1.0 / rate_hz if rate_hz > 0.0 else 0.0)

    def due(self, now_s: float) -> list[int]:
        """Message ids due at ``now_s`` [s]; advances their schedule.

        Only the due streams are touched; the others just take part in the next
        earliest due time. The ids come in the order the streams were enabled.
        """
        limit = now_s + _EPS_S
        if limit < self._earliest_s and now_s >= self._last_now_s - _EPS_S:
            self._last_now_s = now_s  # the common case: nothing due yet (as below, sooner)
            return []
        if now_s < self._last_now_s - _EPS_S:  # time went backwards (restart): resync
            for m in self._next_s:
                self._next_s[m] = -1.0
            self._earliest_s = -1.0
        self._last_now_s = now_s
        if limit < self._earliest_s:
            return []
        out: list[int] = []
        earliest = math.inf
        nxt = self._next_s
        interval = self._interval_s
        for m, t in nxt.items():  # same keys, same order as _interval_s
            if t < 0.0:
                t = now_s
            if limit >= t:
                out.append(m)
                t += interval[m]
                if t <= limit:
                    t = now_s + interval[m]
                nxt[m] = t
            elif t != t:
                nxt[m] = t
            if t < earliest:
                earliest = t
        self._earliest_s = earliest
        return out
