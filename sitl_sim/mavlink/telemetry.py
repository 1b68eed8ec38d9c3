"""Telemetry: the vehicle snapshot the server hands to the endpoint, and the encoders.

``TelemetrySnapshot`` is what the server loop passes to ``VehicleEndpoint.publish``:
the true vehicle state (perfect estimator) in the project's frames. The
``TelemetryEncoder`` turns it, plus what it reads from the firmware (heartbeat,
landed state, battery, last attitude target), into pymavlink message objects,
one builder per message id. Field conventions follow PX4's streams
(``src/modules/mavlink/streams/*.hpp``) and common.xml:

- ``time_boot_ms = round(now_s * 1000)`` everywhere; ``time_usec`` fields are
  simulated microseconds since boot (SERVO_OUTPUT_RAW's uint32 wraps, 7.1).
- GLOBAL_POSITION_INT / GPS_RAW_INT / HOME_POSITION come from the vehicle's home and
  its NED position through ``uavcore.geo`` (exact, ECEF); ``relative_alt`` is the
  height above home, ``alt`` is home altitude (AMSL) plus that height.
- SYSTEM_TIME ``time_unix_usec = (SIM_EPOCH_UNIX_S + now_s) * 1e6``: a fixed
  simulated epoch, so logs and lockstep runs are identical run to run.
- ACTUATOR_OUTPUT_STATUS carries the normalised motor outputs (0..1), SERVO_OUTPUT_RAW
  the PWM [us]; the first four channels are motors M1..M4.

Every integer field is clamped to its wire type and NaN becomes the field's
"unknown" value, so a diverged simulation never makes an encoder raise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.firmware.api import Firmware, Persona
from uavcore.geo import GeoPoint, NedFrame

SIM_EPOCH_UNIX_S = 1_735_689_600
"""Unix time [s] of simulated t = 0 (2025-01-01T00:00:00Z), for SYSTEM_TIME and tlogs."""

MAV_TYPE_QUADROTOR = 2
MAV_COMP_ID_AUTOPILOT1 = 1
MAVLINK_VERSION = 3

# MAV_SYS_STATUS_SENSOR bits reported present, enabled and healthy (checklist 5).
SENSOR_GYRO = 1
SENSOR_ACCEL = 2
SENSOR_MAG = 4
SENSOR_ABS_PRESSURE = 8
SENSOR_GPS = 32
SENSOR_ANGULAR_RATE_CONTROL = 1024
SENSOR_ATTITUDE_STABILIZATION = 2048
SENSOR_YAW_POSITION = 4096
SENSOR_Z_ALTITUDE_CONTROL = 8192
SENSOR_XY_POSITION_CONTROL = 16384
SENSOR_MOTOR_OUTPUTS = 32768
SENSOR_RC_RECEIVER = 65536
SENSOR_AHRS = 2097152
SENSOR_BATTERY = 33554432
SENSOR_PREARM_CHECK = 268435456
SYS_STATUS_SENSORS = (
    SENSOR_GYRO
    | SENSOR_ACCEL
    | SENSOR_MAG
    | SENSOR_ABS_PRESSURE
    | SENSOR_GPS
    | SENSOR_ANGULAR_RATE_CONTROL
    | SENSOR_ATTITUDE_STABILIZATION
    | SENSOR_YAW_POSITION
    | SENSOR_Z_ALTITUDE_CONTROL
    | SENSOR_XY_POSITION_CONTROL
    | SENSOR_MOTOR_OUTPUTS
    | SENSOR_AHRS
    | SENSOR_BATTERY
    | SENSOR_PREARM_CHECK
)
"""No RC receiver is simulated, so RC is not reported (as PX4 SITL without a joystick)."""
SENSOR_GEOFENCE = 1048576
"""MAV_SYS_STATUS_GEOFENCE (0x100000)."""
ARDUPILOT_SYS_STATUS_HEALTH = SYS_STATUS_SENSORS | SENSOR_GEOFENCE
"""ArduPilot's SYS_STATUS health: the geofence bit is set whenever the fence is not
breached, also with no fence (present and enabled stay clear): ArduPilot
``GCS_MAVLINK::update_sensor_status_flags`` sets it when ``!fence->sys_status_failed()``,
and ``AC_Fence::sys_status_failed()`` is false when no fence is present. MAVProxy's
fence module starts from "healthy" and says "fence breach" when the bit is clear.
PX4's SYS_STATUS stream never sets the geofence bits (``streams/SYS_STATUS.hpp``), so
the PX4 persona keeps SYS_STATUS_SENSORS in all three fields."""

# AUTOPILOT_VERSION (checklist 1.4), less SET_POSITION_TARGET_*: the SITL does not
# implement position/velocity set-points, and a client must not be told it does.
PX4_CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink2.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
# ArduPilot also advertises MAVLink FTP, which it implements (GCS_FTP.cpp) and this SITL
# serves read-only (ftp.py: @PARAM/param.pck); the checklist (1.4): "Add FTP only if you
# implement MAVLink FTP". The PX4 persona does not: it has no files to serve.
ARDUPILOT_CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_FTP
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink2.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
FIRMWARE_VERSION_TYPE_OFFICIAL = 255
PX4_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | FIRMWARE_VERSION_TYPE_OFFICIAL
"""Reported as PX4 v1.15.0 official (major << 24 | minor << 16 | patch << 8 | type)."""
ARDUPILOT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | FIRMWARE_VERSION_TYPE_OFFICIAL
"""Reported as ArduCopter V4.5.0 official."""

FloatArray = NDArray[np.float64]


def _vec(x: object, n: int) -> FloatArray:
    return np.asarray(x, dtype=float).reshape(n)


@dataclass(frozen=True)
class TelemetrySnapshot:
    """The vehicle's true state at ``time_s``, as the server loop hands it to ``publish``.

    Attributes:
        time_s: simulated time since start [s].
        pos_ned_m: position relative to the vehicle's own home, NED [m], (3,).
        vel_ned_m_s: velocity NED [m/s], (3,).
        q_frd_to_ned: attitude quaternion (w, x, y, z), body FRD to NED, (4,).
        rates_frd_rad_s: body angular rates (roll, pitch, yaw) FRD [rad/s], (3,).
        servo_pwm_us: motor PWM M1..M4 [us], (4,) (or more channels, up to 16).
        actuator_norm: normalised motor outputs M1..M4, 0..1, (4,) (up to 32).
        accel_frd_m_s2: specific force in body FRD [m/s^2], (3,), or None.
    """

    time_s: float
    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    q_frd_to_ned: FloatArray
    rates_frd_rad_s: FloatArray
    servo_pwm_us: FloatArray = field(default_factory=lambda: np.full(4, 1000.0))
    actuator_norm: FloatArray = field(default_factory=lambda: np.zeros(4))
    accel_frd_m_s2: FloatArray | None = None

    @staticmethod
    def at_rest(time_s: float = 0.0) -> TelemetrySnapshot:
        """A vehicle level and still at its home, motors at PWM min (before the first publish)."""
        return TelemetrySnapshot(
            time_s=time_s,
            pos_ned_m=np.zeros(3),
            vel_ned_m_s=np.zeros(3),
            q_frd_to_ned=np.array([1.0, 0.0, 0.0, 0.0]),
            rates_frd_rad_s=np.zeros(3),
        )


def _finite(x: float, default: float = 0.0) -> float:
    return x if math.isfinite(x) else default


def clamp_int(x: float, lo: int, hi: int, nan: int = 0) -> int:
    """Round ``x`` to the nearest int within [lo, hi]; NaN gives ``nan``, +-inf the bound.

    The comparisons with the bounds come before rounding (which raises on inf): since
    ``lo`` and ``hi`` are integers and rounding is monotonic, ``round(x)`` is within
    [lo, hi] exactly when ``lo < x < hi`` does not already decide it.
    """
    if x != x:
        return nan
    if x >= hi:
        return hi
    if x <= lo:
        return lo
    return round(x)


I32 = (-(2**31), 2**31 - 1)
I32_MIN, I32_MAX = I32
U16_MAX = 65535
U32_MAX = 2**32 - 1
U63_MAX = 2**63 - 1
_U32_MAX_F = float(U32_MAX)
_I32_MIN_F = float(I32_MIN)
_I32_MAX_F = float(I32_MAX)
_U63_MAX_F = float(U63_MAX)


def time_boot_ms(now_s: float) -> int:
    """MAVLink time_boot_ms (uint32) of simulated time ``now_s`` [s]."""
    return clamp_int(now_s * 1000.0, 0, U32_MAX)


def time_usec(now_s: float) -> int:
    """Simulated microseconds since boot (uint64)."""
    return clamp_int(now_s * 1e6, 0, U63_MAX)


_ASIN_1 = math.asin(1.0)
_ASIN_M1 = math.asin(-1.0)


def euler_zyx(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad], Z-Y-X, of the quaternion (w, x, y, z), FRD to NED.

    Pitch is NaN when its sine is not finite; the sine is clamped to [-1, 1] first.
    """
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    if -1.0 <= s <= 1.0:
        pitch = math.asin(s)
    elif s > 1.0:
        pitch = _ASIN_1 if s != math.inf else math.nan
    elif s < -1.0:
        pitch = _ASIN_M1 if s != -math.inf else math.nan
    else:
        pitch = math.nan
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_from_quat(q: FloatArray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad], Z-Y-X, of a (w, x, y, z) quaternion FRD to NED."""
    w, x, y, z = (float(v) for v in q)
    return euler_zyx(w, x, y, z)


_F64 = np.dtype(np.float64)


def _floats(x: object, n: int) -> list[float]:
    """``x`` as ``n`` Python floats (raises as ``_vec`` for a wrong size).

    A float64 array of shape (n,) (what the server passes) is converted directly.
    """
    if type(x) is np.ndarray and x.dtype is _F64 and x.shape == (n,):
        return x.tolist()
    return _vec(x, n).tolist()


class _Frame:
    """Quantities derived once per publish call and shared by the builders.

    The snapshot's vectors become Python floats, and the euler angles and geodetic
    position are computed, on first use only: a malformed snapshot then raises in the
    builders that read the bad field (the endpoint counts and skips those messages).
    """

    __slots__ = (
        "_euler",
        "_geo",
        "_geo_int",
        "_home",
        "_pos",
        "_q",
        "_rates",
        "_vel",
        "now_s",
        "snap",
        "time_boot_ms",
        "time_usec",
    )

    def __init__(self, now_s: float, snap: TelemetrySnapshot, home: NedFrame) -> None:
        self.now_s = now_s
        self.snap = snap
        ms, us = now_s * 1000.0, now_s * 1e6  # as time_boot_ms() and time_usec(), inlined
        self.time_boot_ms = round(ms) if 0.0 < ms < _U32_MAX_F else clamp_int(ms, 0, U32_MAX)
        """MAVLink time_boot_ms of ``now_s`` [ms]"""
        self.time_usec = round(us) if 0.0 < us < _U63_MAX_F else clamp_int(us, 0, U63_MAX)
        """simulated time since boot [us]"""
        self._home = home
        self._pos: list[float] | None = None
        self._vel: list[float] | None = None
        self._q: list[float] | None = None
        self._rates: list[float] | None = None
        self._geo: tuple[float, float, float] | None = None
        self._geo_int: tuple[int, int, int] | None = None
        self._euler: tuple[float, float, float] | None = None

    @property
    def pos_ned_m(self) -> list[float]:
        """The snapshot's NED position [m], 3 floats."""
        if self._pos is None:
            self._pos = _floats(self.snap.pos_ned_m, 3)
        return self._pos

    @property
    def vel_ned_m_s(self) -> list[float]:
        """The snapshot's NED velocity [m/s], 3 floats."""
        if self._vel is None:
            self._vel = _floats(self.snap.vel_ned_m_s, 3)
        return self._vel

    @property
    def q_frd_to_ned(self) -> list[float]:
        """The snapshot's attitude quaternion (w, x, y, z), 4 floats."""
        if self._q is None:
            self._q = _floats(self.snap.q_frd_to_ned, 4)
        return self._q

    @property
    def rates_frd_rad_s(self) -> list[float]:
        """The snapshot's body rates FRD [rad/s], 3 floats."""
        if self._rates is None:
            self._rates = _floats(self.snap.rates_frd_rad_s, 3)
        return self._rates

    @property
    def geo(self) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) of the vehicle."""
        if self._geo is None:
            n, e, d = self.pos_ned_m
            if math.isfinite(n) and math.isfinite(e) and math.isfinite(d):
                self._geo = self._home.geodetic(n, e, d)
            else:
                self._geo = (math.nan, math.nan, math.nan)
        return self._geo

    @property
    def geo_int(self) -> tuple[int, int, int]:
        """(lat [degE7], lon [degE7], alt [mm]) of the vehicle, clamped to int32."""
        if self._geo_int is None:
            lat, lon, alt = self.geo
            lat, lon, alt = lat * 1e7, lon * 1e7, alt * 1000.0
            lo, hi = _I32_MIN_F, _I32_MAX_F  # clamp_int(v, I32_MIN, I32_MAX), inlined
            self._geo_int = (
                round(lat) if lo < lat < hi else clamp_int(lat, I32_MIN, I32_MAX),
                round(lon) if lo < lon < hi else clamp_int(lon, I32_MIN, I32_MAX),
                round(alt) if lo < alt < hi else clamp_int(alt, I32_MIN, I32_MAX),
            )
        return self._geo_int

    @property
    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) [rad] of the attitude."""
        if self._euler is None:
            w, x, y, z = self.q_frd_to_ned
            self._euler = euler_zyx(w, x, y, z)
        return self._euler


Built = tuple[type[mavlink2.MAVLink_message], tuple[Any, ...]]
"""A message as its class and its constructor arguments (``cls(*args)`` builds it)."""
Builder = Callable[[_Frame], Built | None]


class TelemetryEncoder:
    """Builds telemetry messages for one vehicle from a snapshot and its firmware.

    Usage per publish: ``begin(now_s, snap)`` then, for each due id, ``build(msgid)``
    for the pymavlink message, or ``build_args(msgid)`` for its class and constructor
    arguments (``FrameEncoder.frame_args`` frames them without building the object).
    Both are cached per call, so both links share one build per id.
    """

    def __init__(self, sysid: int, persona: Persona, firmware: Firmware, home: GeoPoint) -> None:
        self.sysid = sysid
        self.persona = persona
        self.firmware = firmware
        self.home = home
        self._health = (
            ARDUPILOT_SYS_STATUS_HEALTH if persona == Persona.ARDUPILOT else SYS_STATUS_SENSORS
        )
        """SYS_STATUS onboard_control_sensors_health for the persona"""
        self._ned_frame = NedFrame(home)
        self._frame = _Frame(0.0, TelemetrySnapshot.at_rest(), self._ned_frame)
        self._cache: dict[int, mavlink2.MAVLink_message | None] = {}
        self._args_cache: dict[int, Built | None] = {}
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

    @property
    def current(self) -> _Frame:
        """The values shared by the builders in the current publish call (``begin``)."""
        return self._frame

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
        self._args_cache.clear()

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
        built = self.build_args(msgid)
        msg = None if built is None else built[0](*built[1])
        self._cache[msgid] = msg
        return msg

    def build_args(self, msgid: int) -> Built | None:
        """``build(msgid)`` as (message class, constructor arguments), or None."""
        cache = self._args_cache
        if msgid in cache:
            return cache[msgid]
        builder = self._builders.get(msgid)
        built = builder(self._frame) if builder is not None else None
        cache[msgid] = built
        return built

    # --- builders -------------------------------------------------------------------

    def _heartbeat(self, f: _Frame) -> Built:
        hb = self.firmware.heartbeat()
        return mavlink2.MAVLink_heartbeat_message, (
            MAV_TYPE_QUADROTOR,
            int(hb.autopilot) & 0xFF,
            int(hb.base_mode) & 0xFF,
            int(hb.custom_mode) & 0xFFFFFFFF,
            int(hb.system_status) & 0xFF,
            MAVLINK_VERSION,
        )

    def _timesync_request(self, f: _Frame) -> Built:
        """A TIMESYNC request as PX4's onboard link sends (10.2): tc1 = 0, ts1 = our ns."""
        return mavlink2.MAVLink_timesync_message, (
            0,
            max(1, round(f.now_s * 1e9)),
        )

    def _sys_status(self, f: _Frame) -> Built:
        bat = self.firmware.battery()
        return mavlink2.MAVLink_sys_status_message, (
            SYS_STATUS_SENSORS,
            SYS_STATUS_SENSORS,
            self._health,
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

    def _system_time(self, f: _Frame) -> Built:
        unix_us = clamp_int((SIM_EPOCH_UNIX_S + f.now_s) * 1e6, 0, U63_MAX)
        return mavlink2.MAVLink_system_time_message, (
            unix_us,
            f.time_boot_ms,
        )

    def _gps_raw_int(self, f: _Frame) -> Built:
        lat, lon, alt = f.geo_int
        vn, ve, _ = f.vel_ned_m_s
        ground_speed = math.hypot(vn, ve)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0
        return mavlink2.MAVLink_gps_raw_int_message, (
            f.time_usec,
            3,  # GPS_FIX_TYPE_3D_FIX
            lat,
            lon,
            alt,
            70,  # eph (HDOP x 100)
            100,  # epv (VDOP x 100)
            clamp_int(ground_speed * 100.0, 0, 65534, nan=U16_MAX),
            clamp_int(cog * 100.0, 0, 35999, nan=U16_MAX) if ground_speed > 0.1 else U16_MAX,
            12,  # satellites visible
            alt,  # alt_ellipsoid (geo treats alt as ellipsoidal)
            500,  # h_acc [mm]
            800,  # v_acc [mm]
            150,  # vel_acc [mm/s]
            0,
            0,
        )

    def _attitude(self, f: _Frame) -> Built:
        r, p, y = f.euler
        w = f.rates_frd_rad_s
        return mavlink2.MAVLink_attitude_message, (
            f.time_boot_ms,
            r,
            p,
            y,
            w[0],
            w[1],
            w[2],
        )

    def _attitude_quaternion(self, f: _Frame) -> Built:
        q = f.q_frd_to_ned
        w = f.rates_frd_rad_s
        return mavlink2.MAVLink_attitude_quaternion_message, (
            f.time_boot_ms,
            q[0],
            q[1],
            q[2],
            q[3],
            w[0],
            w[1],
            w[2],
            (0.0, 0.0, 0.0, 0.0),
        )

    def _local_position_ned(self, f: _Frame) -> Built:
        p = f.pos_ned_m
        v = f.vel_ned_m_s
        return mavlink2.MAVLink_local_position_ned_message, (
            f.time_boot_ms,
            p[0],
            p[1],
            p[2],
            v[0],
            v[1],
            v[2],
        )

    def _global_position_int(self, f: _Frame) -> Built:
        lat, lon, alt = f.geo_int
        down = f.pos_ned_m[2]
        vn, ve, vd = f.vel_ned_m_s
        yaw = f.euler[2]
        yaw_deg = math.degrees(yaw) % 360.0 if math.isfinite(yaw) else math.nan
        return mavlink2.MAVLink_global_position_int_message, (
            f.time_boot_ms,
            lat,
            lon,
            alt,
            clamp_int(-down * 1000.0, I32_MIN, I32_MAX),
            clamp_int(vn * 100.0, -32768, 32767),
            clamp_int(ve * 100.0, -32768, 32767),
            clamp_int(vd * 100.0, -32768, 32767),
            clamp_int(yaw_deg * 100.0, 0, 35999, nan=U16_MAX),
        )

    def _servo_output_raw(self, f: _Frame) -> Built:
        pwm: list[float] = np.asarray(f.snap.servo_pwm_us, dtype=float).ravel()[:16].tolist()
        raw = [clamp_int(x, 0, 65535) for x in pwm] + [0] * (16 - len(pwm))
        return mavlink2.MAVLink_servo_output_raw_message, (
            f.time_usec & 0xFFFFFFFF,
            0,
            *raw,
        )

    def _vfr_hud(self, f: _Frame) -> Built:
        vn, ve, vd = f.vel_ned_m_s
        gs = math.hypot(vn, ve)
        yaw_deg = math.degrees(f.euler[2]) % 360.0 if math.isfinite(f.euler[2]) else 0.0
        act = np.asarray(f.snap.actuator_norm, dtype=float).ravel()
        throttle = float(np.mean(act[:4])) * 100.0 if act.size else 0.0
        return mavlink2.MAVLink_vfr_hud_message, (
            _finite(gs),
            _finite(gs),
            clamp_int(yaw_deg, 0, 359),
            clamp_int(throttle, 0, 100),
            _finite(f.geo[2]),
            _finite(-vd),
        )

    def _attitude_target(self, f: _Frame) -> Built | None:
        t = self.firmware.last_attitude_target()
        if t is None:
            return None
        return mavlink2.MAVLink_attitude_target_message, (
            f.time_boot_ms,
            int(t.type_mask) & 0xFF,
            [float(x) for x in t.q],
            float(t.body_rates_frd_rad_s[0]),
            float(t.body_rates_frd_rad_s[1]),
            float(t.body_rates_frd_rad_s[2]),
            float(t.thrust),
        )

    def _battery_status(self, f: _Frame) -> Built:
        bat = self.firmware.battery()
        cells = max(1, min(14, int(bat.cells))) if bat.cells > 0 else 1
        cell_mv = clamp_int(bat.voltage_v / cells * 1000.0, 0, 65534, nan=65535)
        volts = [cell_mv if i < cells else U16_MAX for i in range(10)]
        ext = [cell_mv if 10 + i < cells else 0 for i in range(4)]
        return mavlink2.MAVLink_battery_status_message, (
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

    def _home_position(self, f: _Frame) -> Built:
        h = self.home
        return mavlink2.MAVLink_home_position_message, (
            clamp_int(h.lat_deg * 1e7, I32_MIN, I32_MAX),
            clamp_int(h.lon_deg * 1e7, I32_MIN, I32_MAX),
            clamp_int(h.alt_m * 1000.0, I32_MIN, I32_MAX),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            f.time_usec,
        )

    def _extended_sys_state(self, f: _Frame) -> Built:
        return mavlink2.MAVLink_extended_sys_state_message, (
            0,  # MAV_VTOL_STATE_UNDEFINED (multicopter)
            int(self.firmware.landed_state()) & 0xFF,
        )

    def _actuator_output_status(self, f: _Frame) -> Built:
        act: list[float] = np.asarray(f.snap.actuator_norm, dtype=float).ravel()[:32].tolist()
        values = act + [0.0] * (32 - len(act))
        return mavlink2.MAVLink_actuator_output_status_message, (
            f.time_usec,
            (1 << len(act)) - 1,
            values,
        )

    def _autopilot_version(self, f: _Frame) -> Built:
        px4 = self.persona == Persona.PX4
        uid = 0x5157_0000_0000_0000 | self.sysid  # "QW" + sysid: unique per vehicle
        return mavlink2.MAVLink_autopilot_version_message, (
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
