"""Frozen copy of the telemetry encoder before the per-frame build (the reference).

Compared bit for bit with ``sitl_sim.mavlink.telemetry`` by ``test_build_equivalence``:
do not edit (only imports and the class name differ from the original), except to follow
a deliberate change of what goes on the wire. One so far: the ArduPilot persona's
SYS_STATUS health carries MAV_SYS_STATUS_GEOFENCE (``ARDUPILOT_SYS_STATUS_HEALTH``, see
``test_sys_status_geofence``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.firmware.api import Firmware, Persona
from sitl_sim.mavlink.telemetry import (
    ARDUPILOT_CAPABILITIES,
    ARDUPILOT_SW_VERSION,
    ARDUPILOT_SYS_STATUS_HEALTH,
    MAV_TYPE_QUADROTOR,
    MAVLINK_VERSION,
    PX4_CAPABILITIES,
    PX4_SW_VERSION,
    SIM_EPOCH_UNIX_S,
    SYS_STATUS_SENSORS,
    FloatArray,
    TelemetrySnapshot,
)
from uavcore.geo import GeoPoint, NedFrame


def _vec(x: object, n: int) -> FloatArray:
    return np.asarray(x, dtype=float).reshape(n)


def _finite(x: float, default: float = 0.0) -> float:
    return x if math.isfinite(x) else default


def clamp_int(x: float, lo: int, hi: int, nan: int = 0) -> int:
    """Round ``x`` to the nearest int within [lo, hi]; NaN gives ``nan``."""
    if math.isnan(x):
        return nan
    if math.isinf(x):
        return hi if x > 0 else lo
    v = round(x)
    return lo if v < lo else hi if v > hi else int(v)


I32 = (-(2**31), 2**31 - 1)
U16_MAX = 65535


def time_boot_ms(now_s: float) -> int:
    """MAVLink time_boot_ms (uint32) of simulated time ``now_s`` [s]."""
    return clamp_int(now_s * 1000.0, 0, 2**32 - 1)


def time_usec(now_s: float) -> int:
    """Simulated microseconds since boot (uint64)."""
    return clamp_int(now_s * 1e6, 0, 2**63 - 1)


def euler_from_quat(q: FloatArray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad], Z-Y-X, of a (w, x, y, z) quaternion FRD to NED."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(max(-1.0, min(1.0, s))) if math.isfinite(s) else math.nan
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class _Frame:
    """Quantities derived once per publish call and shared by the builders."""

    __slots__ = ("_euler", "_geo", "_home", "now_s", "snap")

    def __init__(self, now_s: float, snap: TelemetrySnapshot, home: NedFrame) -> None:
        self.now_s = now_s
        self.snap = snap
        self._home = home
        self._geo: tuple[float, float, float] | None = None
        self._euler: tuple[float, float, float] | None = None

    @property
    def geo(self) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of the vehicle."""
        if self._geo is None:
            ned = _vec(self.snap.pos_ned_m, 3)
            n, e, d = float(ned[0]), float(ned[1]), float(ned[2])
            if math.isfinite(n) and math.isfinite(e) and math.isfinite(d):
                self._geo = self._home.geodetic(n, e, d)
            else:
                self._geo = (math.nan, math.nan, math.nan)
        return self._geo

    @property
    def euler(self) -> tuple[float, float, float]:
        if self._euler is None:
            self._euler = euler_from_quat(_vec(self.snap.q_frd_to_ned, 4))
        return self._euler


Builder = Callable[[_Frame], "mavlink2.MAVLink_message | None"]


class ReferenceEncoder:
    """The encoder as it was before build_args (frozen copy, do not edit)."""

    def __init__(self, sysid: int, persona: Persona, firmware: Firmware, home: GeoPoint) -> None:
        self.sysid = sysid
        self.persona = persona
        self.firmware = firmware
        self.home = home
        self._ned_frame = NedFrame(home)
        self._frame = _Frame(0.0, TelemetrySnapshot.at_rest(), self._ned_frame)
        self._cache: dict[int, mavlink2.MAVLink_message | None] = {}
        self.last_snapshot = self._frame.snap
        self._held: Callable[[], TelemetrySnapshot] | None = None
        self._builders: dict[int, Builder] = {
            mavlink2.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink2.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            mavlink2.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mavlink2.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            mavlink2.MAVLINK_MSG_ID_TIMESYNC: self._timesync_request,
        }

    def known(self, msgid: int) -> bool:
        """Whether ``msgid`` can be built (streamed or sent on request)."""
        return msgid in self._builders

    def begin(self, now_s: float, snap: TelemetrySnapshot | None = None) -> None:
        """Start a publish call at ``now_s`` [s]; ``snap`` None reuses the latest snapshot.

        The latest snapshot is the last one given here or to ``hold`` (a held source
        is called now, once).
        """
        if snap is None and self._held is not None:
            snap = self._held()
        if snap is not None:
            self.last_snapshot = snap
            self._held = None
        self._frame = _Frame(now_s, self.last_snapshot, self._ned_frame)
        self._cache.clear()

    def hold(self, snap: TelemetrySnapshot | Callable[[], TelemetrySnapshot]) -> None:
        """Make ``snap`` the latest snapshot without building anything (nothing was due).

        A callable is not called here: only if a request (``begin(now_s)``) needs it
        before the next ``begin`` or ``hold``, so it must stay valid until then.
        """
        if callable(snap):
            self._held = snap
        else:
            self.last_snapshot = snap
            self._held = None

    def build(self, msgid: int) -> mavlink2.MAVLink_message | None:
        """The message ``msgid`` for the current frame, or None (unknown, or nothing to say)."""
        if msgid in self._cache:
            return self._cache[msgid]
        builder = self._builders.get(msgid)
        msg = builder(self._frame) if builder is not None else None
        self._cache[msgid] = msg
        return msg

    # --- builders -------------------------------------------------------------------

    def _heartbeat(self, f: _Frame) -> mavlink2.MAVLink_message:
        hb = self.firmware.heartbeat()
        return mavlink2.MAVLink_heartbeat_message(
            MAV_TYPE_QUADROTOR,
            int(hb.autopilot) & 0xFF,
            int(hb.base_mode) & 0xFF,
            int(hb.custom_mode) & 0xFFFFFFFF,
            int(hb.system_status) & 0xFF,
            MAVLINK_VERSION,
        )

    def _timesync_request(self, f: _Frame) -> mavlink2.MAVLink_message:
        """A TIMESYNC request as PX4's onboard link sends (10.2): tc1 = 0, ts1 = our ns."""
        return mavlink2.MAVLink_timesync_message(0, max(1, round(f.now_s * 1e9)))

    def _sys_status(self, f: _Frame) -> mavlink2.MAVLink_message:
        bat = self.firmware.battery()
        return mavlink2.MAVLink_sys_status_message(
            SYS_STATUS_SENSORS,
            SYS_STATUS_SENSORS,
            ARDUPILOT_SYS_STATUS_HEALTH
            if self.persona == Persona.ARDUPILOT
            else SYS_STATUS_SENSORS,
            100,  # load [per mille]
            clamp_int(bat.voltage_v * 1000.0, 0, 65534, nan=65535),
            clamp_int(bat.current_a * 100.0, -1, 32767, nan=-1),
            clamp_int(bat.remaining_frac * 100.0, 0, 100, nan=-1),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _system_time(self, f: _Frame) -> mavlink2.MAVLink_message:
        unix_us = clamp_int((SIM_EPOCH_UNIX_S + f.now_s) * 1e6, 0, 2**63 - 1)
        return mavlink2.MAVLink_system_time_message(unix_us, time_boot_ms(f.now_s))

    def _gps_raw_int(self, f: _Frame) -> mavlink2.MAVLink_message:
        lat, lon, alt = f.geo
        v = _vec(f.snap.vel_ned_m_s, 3)
        ground_speed = math.hypot(float(v[0]), float(v[1]))
        cog = math.degrees(math.atan2(float(v[1]), float(v[0]))) % 360.0
        return mavlink2.MAVLink_gps_raw_int_message(
            time_usec(f.now_s),
            3,  # GPS_FIX_TYPE_3D_FIX
            clamp_int(lat * 1e7, *I32),
            clamp_int(lon * 1e7, *I32),
            clamp_int(alt * 1000.0, *I32),
            70,  # eph (HDOP x 100)
            100,  # epv (VDOP x 100)
            clamp_int(ground_speed * 100.0, 0, 65534, nan=U16_MAX),
            clamp_int(cog * 100.0, 0, 35999, nan=U16_MAX) if ground_speed > 0.1 else U16_MAX,
            12,  # satellites visible
            clamp_int(alt * 1000.0, *I32),  # alt_ellipsoid (geo treats alt as ellipsoidal)
            500,  # h_acc [mm]
            800,  # v_acc [mm]
            150,  # vel_acc [mm/s]
            0,
            0,
        )

    def _attitude(self, f: _Frame) -> mavlink2.MAVLink_message:
        r, p, y = f.euler
        w = _vec(f.snap.rates_frd_rad_s, 3)
        return mavlink2.MAVLink_attitude_message(
            time_boot_ms(f.now_s), r, p, y, float(w[0]), float(w[1]), float(w[2])
        )

    def _attitude_quaternion(self, f: _Frame) -> mavlink2.MAVLink_message:
        q = _vec(f.snap.q_frd_to_ned, 4)
        w = _vec(f.snap.rates_frd_rad_s, 3)
        return mavlink2.MAVLink_attitude_quaternion_message(
            time_boot_ms(f.now_s),
            float(q[0]),
            float(q[1]),
            float(q[2]),
            float(q[3]),
            float(w[0]),
            float(w[1]),
            float(w[2]),
            (0.0, 0.0, 0.0, 0.0),
        )

    def _local_position_ned(self, f: _Frame) -> mavlink2.MAVLink_message:
        p = _vec(f.snap.pos_ned_m, 3)
        v = _vec(f.snap.vel_ned_m_s, 3)
        return mavlink2.MAVLink_local_position_ned_message(
            time_boot_ms(f.now_s),
            float(p[0]),
            float(p[1]),
            float(p[2]),
            float(v[0]),
            float(v[1]),
            float(v[2]),
        )

    def _global_position_int(self, f: _Frame) -> mavlink2.MAVLink_message:
        lat, lon, alt = f.geo
        p = _vec(f.snap.pos_ned_m, 3)
        v = _vec(f.snap.vel_ned_m_s, 3)
        yaw_deg = math.degrees(f.euler[2]) % 360.0 if math.isfinite(f.euler[2]) else math.nan
        return mavlink2.MAVLink_global_position_int_message(
            time_boot_ms(f.now_s),
            clamp_int(lat * 1e7, *I32),
            clamp_int(lon * 1e7, *I32),
            clamp_int(alt * 1000.0, *I32),
            clamp_int(-float(p[2]) * 1000.0, *I32),
            clamp_int(float(v[0]) * 100.0, -32768, 32767),
            clamp_int(float(v[1]) * 100.0, -32768, 32767),
            clamp_int(float(v[2]) * 100.0, -32768, 32767),
            clamp_int(yaw_deg * 100.0, 0, 35999, nan=U16_MAX),
        )

    def _servo_output_raw(self, f: _Frame) -> mavlink2.MAVLink_message:
        pwm = np.asarray(f.snap.servo_pwm_us, dtype=float).ravel()[:16]
        raw = [clamp_int(float(x), 0, 65535) for x in pwm] + [0] * (16 - pwm.size)
        return mavlink2.MAVLink_servo_output_raw_message(time_usec(f.now_s) & 0xFFFFFFFF, 0, *raw)

    def _vfr_hud(self, f: _Frame) -> mavlink2.MAVLink_message:
        v = _vec(f.snap.vel_ned_m_s, 3)
        gs = math.hypot(float(v[0]), float(v[1]))
        yaw_deg = math.degrees(f.euler[2]) % 360.0 if math.isfinite(f.euler[2]) else 0.0
        act = np.asarray(f.snap.actuator_norm, dtype=float).ravel()
        throttle = float(np.mean(act[:4])) * 100.0 if act.size else 0.0
        return mavlink2.MAVLink_vfr_hud_message(
            _finite(gs),
            _finite(gs),
            clamp_int(yaw_deg, 0, 359),
            clamp_int(throttle, 0, 100),
            _finite(f.geo[2]),
            _finite(-float(v[2])),
        )

    def _attitude_target(self, f: _Frame) -> mavlink2.MAVLink_message | None:
        t = self.firmware.last_attitude_target()
        if t is None:
            return None
        return mavlink2.MAVLink_attitude_target_message(
            time_boot_ms(f.now_s),
            int(t.type_mask) & 0xFF,
            [float(x) for x in t.q],
            float(t.body_rates_frd_rad_s[0]),
            float(t.body_rates_frd_rad_s[1]),
            float(t.body_rates_frd_rad_s[2]),
            float(t.thrust),
        )

    def _battery_status(self, f: _Frame) -> mavlink2.MAVLink_message:
        bat = self.firmware.battery()
        cells = max(1, min(14, int(bat.cells))) if bat.cells > 0 else 1
        cell_mv = clamp_int(bat.voltage_v / cells * 1000.0, 0, 65534, nan=65535)
        volts = [cell_mv if i < cells else U16_MAX for i in range(10)]
        ext = [cell_mv if 10 + i < cells else 0 for i in range(4)]
        return mavlink2.MAVLink_battery_status_message(
            0,
            1,  # MAV_BATTERY_FUNCTION_ALL
            1,  # MAV_BATTERY_TYPE_LIPO
            32767,  # temperature unknown (INT16_MAX)
            volts,
            clamp_int(bat.current_a * 100.0, -1, 32767, nan=-1),
            clamp_int(bat.consumed_mah, -1, 2**31 - 1, nan=-1),
            -1,  # energy consumed unknown
            clamp_int(bat.remaining_frac * 100.0, 0, 100, nan=-1),
            0,
            1,  # MAV_BATTERY_CHARGE_STATE_OK
            ext,
            0,
            0,
        )

    def _home_position(self, f: _Frame) -> mavlink2.MAVLink_message:
        h = self.home
        return mavlink2.MAVLink_home_position_message(
            clamp_int(h.lat_deg * 1e7, *I32),
            clamp_int(h.lon_deg * 1e7, *I32),
            clamp_int(h.alt_m * 1000.0, *I32),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            time_usec(f.now_s),
        )

    def _extended_sys_state(self, f: _Frame) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_extended_sys_state_message(
            0,  # MAV_VTOL_STATE_UNDEFINED (multicopter)
            int(self.firmware.landed_state()) & 0xFF,
        )

    def _actuator_output_status(self, f: _Frame) -> mavlink2.MAVLink_message:
        act = np.asarray(f.snap.actuator_norm, dtype=float).ravel()[:32]
        values = [float(x) for x in act] + [0.0] * (32 - act.size)
        return mavlink2.MAVLink_actuator_output_status_message(
            time_usec(f.now_s), (1 << act.size) - 1, values
        )

    def _autopilot_version(self, f: _Frame) -> mavlink2.MAVLink_message:
        px4 = self.persona == Persona.PX4
        uid = 0x5157_0000_0000_0000 | self.sysid  # "QW" + sysid: unique per vehicle
        return mavlink2.MAVLink_autopilot_version_message(
            PX4_CAPABILITIES if px4 else ARDUPILOT_CAPABILITIES,
            PX4_SW_VERSION if px4 else ARDUPILOT_SW_VERSION,
            0,
            0,
            0,
            list(b"sitlsim\x00"),
            [0] * 8,
            [0] * 8,
            0,
            0,
            uid,
            [0] * 18,
        )
