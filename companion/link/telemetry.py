"""Telemetry: MAVLink messages -> a snapshot (SI units) -> vehicle state in the mission frame.

- :class:`TelemetrySnapshot` is what any backend fills: WGS84 position, NED velocity,
  attitude, heartbeat fields, home, landed state, each with the autopilot time
  (``time_boot_ms``) and the wall time (``time.monotonic()``) it arrived.
- :class:`MavlinkTelemetry` decodes pymavlink messages into it (GLOBAL_POSITION_INT,
  ATTITUDE_QUATERNION, ATTITUDE, HEARTBEAT, HOME_POSITION,
  EXTENDED_SYS_STATE, SYS_STATUS, STATUSTEXT).
- :func:`state_in_mission_frame` is the one place where the autopilot's position
  becomes the mission frame: NED [m] about the mission origin (a WGS84 point), through
  :mod:`uavcore.geo` (exact, via ECEF). Vehicles with different homes therefore share
  one frame, which LOCAL_POSITION_NED (relative to each vehicle's own home) cannot give.

Velocity comes from GLOBAL_POSITION_INT (cm/s NED, the same sample as the position;
its axes differ from the mission frame's only by the tangent-plane rotation between
the vehicle and the origin, under 1e-4 rad per km apart). LOCAL_POSITION_NED is not
used: it is relative to each vehicle's own home and arrives at a lower rate (30 Hz).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavcore.geo import NedFrame
from uavcore.rotation import FloatArray, euler_zyx_from_quat, quat_from_euler_zyx

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_MODE_FLAG_SAFETY_ARMED = 128
LANDED_STATE_NAMES = {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}


@dataclass(frozen=True)
class TelemetrySnapshot:
    """The newest telemetry of one vehicle. ``None``: not received yet.

    Attributes:
        time_boot_ms: newest autopilot time seen in any message [ms].
        wall_rx_s: monotonic wall time of the newest message [s].
        lat_deg, lon_deg, alt_amsl_m: GLOBAL_POSITION_INT position [deg, deg, m AMSL].
        relative_alt_m: GLOBAL_POSITION_INT height above home [m].
        vel_ned_m_s: velocity NED [m/s].
        position_time_boot_ms: autopilot time of that position [ms].
        position_wall_s: monotonic wall time the position arrived [s].
        q_frd_to_ned: attitude [w, x, y, z] (ATTITUDE_QUATERNION, else ATTITUDE).
        autopilot, vehicle_type, base_mode, custom_mode, system_status: autopilot HEARTBEAT.
        heartbeat_wall_s: monotonic wall time of the newest autopilot HEARTBEAT [s].
        heartbeat_count: autopilot HEARTBEATs received.
        mavlink_version: 1 or 2 (wire version of the autopilot's heartbeat).
        home_lat_deg, home_lon_deg, home_alt_amsl_m: HOME_POSITION [deg, deg, m].
        landed_state: EXTENDED_SYS_STATE landed_state (1 on ground, 2 in air, 3 take-off,
            4 landing).
        sensors_health: SYS_STATUS onboard_control_sensors_health bits.
        statustexts: (time_boot_ms, severity, text) of the autopilot, newest last.
        statustext_count: STATUSTEXTs received in all (``statustexts`` keeps the newest).
    """

    time_boot_ms: int | None = None
    wall_rx_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_amsl_m: float | None = None
    relative_alt_m: float | None = None
    vel_ned_m_s: tuple[float, float, float] | None = None
    position_time_boot_ms: int | None = None
    position_wall_s: float | None = None
    q_frd_to_ned: tuple[float, float, float, float] | None = None
    autopilot: int | None = None
    vehicle_type: int | None = None
    base_mode: int | None = None
    custom_mode: int | None = None
    system_status: int | None = None
    heartbeat_wall_s: float | None = None
    heartbeat_count: int = 0
    mavlink_version: int = 2
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_amsl_m: float | None = None
    landed_state: int | None = None
    sensors_health: int | None = None
    statustexts: tuple[tuple[int, int, str], ...] = ()
    statustext_count: int = 0

    @property
    def armed(self) -> bool:
        """HEARTBEAT base_mode armed bit (False before the first heartbeat)."""
        return bool((self.base_mode or 0) & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def has_position(self) -> bool:
        return self.lat_deg is not None and self.vel_ned_m_s is not None

    @property
    def has_home(self) -> bool:
        return self.home_lat_deg is not None


@dataclass(frozen=True)
class VehicleState:
    """Vehicle state in the mission frame (NED about the mission origin).

    Attributes:
        pos_ned_m: position [m].
        vel_ned_m_s: velocity [m/s].
        q_frd_to_ned: attitude [w, x, y, z] (level, yaw 0 when not received yet).
        euler_rad: (roll, pitch, yaw) Z-Y-X [rad].
        time_boot_ms: autopilot time of the position sample [ms].
    """

    pos_ned_m: FloatArray
    vel_ned_m_s: FloatArray
    q_frd_to_ned: FloatArray
    euler_rad: FloatArray
    time_boot_ms: int


def state_in_mission_frame(snap: TelemetrySnapshot, frame: NedFrame) -> VehicleState | None:
    """The vehicle's state in ``frame`` (the mission frame), or None without a position."""
    if (
        snap.lat_deg is None
        or snap.lon_deg is None
        or snap.alt_amsl_m is None
        or snap.vel_ned_m_s is None
    ):
        return None
    pos = np.array(frame.ned(snap.lat_deg, snap.lon_deg, snap.alt_amsl_m), dtype=float)
    q = np.array(snap.q_frd_to_ned if snap.q_frd_to_ned is not None else (1.0, 0.0, 0.0, 0.0))
    # what VehicleState(...) builds, without its 5 frozen-attribute stores (once per tick)
    state = object.__new__(VehicleState)
    state.__dict__.update(
        pos_ned_m=pos,
        vel_ned_m_s=np.array(snap.vel_ned_m_s, dtype=float),
        q_frd_to_ned=q,
        euler_rad=euler_zyx_from_quat(q),
        time_boot_ms=int(snap.position_time_boot_ms or 0),
    )
    return state


_NO_TELEMETRY: dict[str, Any] = vars(TelemetrySnapshot()).copy()
"""Every field of :class:`TelemetrySnapshot` at its "not received yet" default."""


class MavlinkTelemetry:
    """Decodes pymavlink messages of one autopilot (sysid, component 1) into a snapshot.

    The fields are kept mutable; :meth:`snapshot` builds the immutable
    :class:`TelemetrySnapshot` on demand and caches it until the next change, so taking
    a message costs a few dict stores and reading :attr:`time_boot_ms` between messages
    builds nothing.

    Args:
        sysid: the vehicle's system id; messages from other systems are ignored.
        max_texts: how many STATUSTEXTs to keep.
    """

    def __init__(self, sysid: int, max_texts: int = 50) -> None:
        self.sysid = sysid
        self.max_texts = max_texts
        self._f: dict[str, Any] = dict(_NO_TELEMETRY)
        self._snap: TelemetrySnapshot | None = None
        self._have_quaternion = False
        self.time_boot_ms: int | None = None
        """``snapshot().time_boot_ms`` without building a snapshot (a plain attribute:
        the lockstep clock reads it after every message) [ms]."""

    def snapshot(self) -> TelemetrySnapshot:
        """The newest telemetry (immutable; the same object until the next change)."""
        snap = self._snap
        if snap is None:
            # what TelemetrySnapshot(**self._f) builds (the fields are exactly the
            # dataclass's), without its 25 frozen-attribute stores: ~0.3 us, not ~3.5 us
            snap = object.__new__(TelemetrySnapshot)
            snap.__dict__.update(self._f)
            self._snap = snap
        return snap

    @property
    def reads_quaternion(self) -> bool:
        """True once an ATTITUDE_QUATERNION has given the attitude (ATTITUDE is unread)."""
        return self._have_quaternion

    def needs_fields(self, name: str) -> bool:
        """True if :meth:`update` would read fields of a ``name`` message other than
        ``time_boot_ms`` now (ATTITUDE is not read once ATTITUDE_QUATERNION arrives);
        for any other message :meth:`touch` is the same update."""
        return name in _HANDLERS and not (name == "ATTITUDE" and self._have_quaternion)

    def _set(self, **kw: Any) -> None:
        self._f.update(kw)
        self._snap = None

    def touch(self, sysid: int, compid: int, stamp_ms: int | None, wall_s: float) -> bool:
        """Take a message whose only field read is its ``time_boot_ms`` (``stamp_ms``
        [ms], None if it has none), from (``sysid``, ``compid``), received at monotonic
        ``wall_s`` [s]; True if it was ours. Same as :meth:`update` for such messages."""
        if sysid != self.sysid or compid != 1:
            return False
        self.take_time(stamp_ms, wall_s)
        return True

    def take_time(self, stamp_ms: int | None, wall_s: float) -> None:
        """:meth:`touch` of a message known to be ours (from (sysid, 1))."""
        f = self._f
        if stamp_ms is not None:
            newest = self.time_boot_ms
            if newest is None or stamp_ms > newest:
                f["time_boot_ms"] = self.time_boot_ms = stamp_ms
        f["wall_rx_s"] = wall_s
        self._snap = None

    def wire_taker(self, name: str) -> Callable[[tuple[Any, ...], float], None]:
        """For a message in :data:`WIRE_FIELDS`: the function that takes one of ours,
        given its :data:`WIRE_FIELDS` values as decoded (ints and floats, in that
        order) and its arrival time ``wall_s`` [s]: the same as :meth:`update` of the
        decoded message, without building it."""
        takers: dict[str, Callable[[tuple[Any, ...], float], None]] = {
            "GLOBAL_POSITION_INT": self._take_global_position,
            "ATTITUDE_QUATERNION": self._take_attitude_quaternion,
            "SYS_STATUS": self._take_sys_status,
            "EXTENDED_SYS_STATE": self._take_ext_state,
        }
        return takers[name]

    def update(self, msg: Any, wall_s: float) -> bool:
        """Take one message received at monotonic ``wall_s`` [s]; True if it was ours."""
        stamp = getattr(msg, "time_boot_ms", None)
        if not self.touch(
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            None if stamp is None else int(stamp),
            wall_s,
        ):
            return False
        handler = _HANDLERS.get(msg.get_type())
        if handler is not None:
            handler(self, msg, wall_s)
        return True

    # --- per message ----------------------------------------------------------------------

    def _heartbeat(self, m: Any, wall_s: float) -> None:
        if m.type in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER) or (
            m.autopilot == MAV_AUTOPILOT_INVALID
        ):
            return
        self._set(
            autopilot=int(m.autopilot),
            vehicle_type=int(m.type),
            base_mode=int(m.base_mode),
            custom_mode=int(m.custom_mode),
            system_status=int(m.system_status),
            heartbeat_wall_s=wall_s,
            heartbeat_count=self._f["heartbeat_count"] + 1,
            mavlink_version=1 if bytes(m.get_msgbuf()[:1]) == b"\xfe" else 2,
        )

    def _global_position(self, m: Any, wall_s: float) -> None:
        self._position(
            m.time_boot_ms, m.lat, m.lon, m.alt, m.relative_alt, m.vx, m.vy, m.vz, wall_s
        )

    def _position(
        self,
        time_boot_ms: int,
        lat: int,
        lon: int,
        alt: int,
        relative_alt: int,
        vx: int,
        vy: int,
        vz: int,
        wall_s: float,
    ) -> None:
        """GLOBAL_POSITION_INT's fields in wire units (degE7, mm, cm/s)."""
        f = self._f
        f["lat_deg"] = lat * 1e-7
        f["lon_deg"] = lon * 1e-7
        f["alt_amsl_m"] = alt / 1000.0
        f["relative_alt_m"] = relative_alt / 1000.0
        f["vel_ned_m_s"] = (vx / 100.0, vy / 100.0, vz / 100.0)
        f["position_time_boot_ms"] = int(time_boot_ms)
        f["position_wall_s"] = wall_s
        self._snap = None

    def _take_global_position(self, v: tuple[Any, ...], wall_s: float) -> None:
        """WIRE_FIELDS: time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz."""
        t, lat, lon, alt, relative_alt, vx, vy, vz = v
        self.take_time(t, wall_s)
        self._position(t, lat, lon, alt, relative_alt, vx, vy, vz, wall_s)

    def _attitude_quaternion(self, m: Any, wall_s: float) -> None:
        self._quaternion(m.q1, m.q2, m.q3, m.q4)

    def _quaternion(self, q1: float, q2: float, q3: float, q4: float) -> None:
        """ATTITUDE_QUATERNION's q (w, x, y, z), taken if its norm is finite and > 0.5."""
        w, x, y, z = float(q1), float(q2), float(q3), float(q4)
        n = math.sqrt(sum((w * w, x * x, y * y, z * z)))
        if math.isfinite(n) and n > 0.5:
            self._have_quaternion = True
            self._f["q_frd_to_ned"] = (w / n, x / n, y / n, z / n)
            self._snap = None

    def _take_attitude_quaternion(self, v: tuple[Any, ...], wall_s: float) -> None:
        """WIRE_FIELDS: time_boot_ms, q1, q2, q3, q4."""
        self.take_time(v[0], wall_s)
        self._quaternion(v[1], v[2], v[3], v[4])

    def _attitude(self, m: Any, wall_s: float) -> None:
        if self._have_quaternion:
            return  # ATTITUDE_QUATERNION is arriving: it is the source
        q = quat_from_euler_zyx(float(m.roll), float(m.pitch), float(m.yaw))
        self._set(q_frd_to_ned=(float(q[0]), float(q[1]), float(q[2]), float(q[3])))

    def _home(self, m: Any, wall_s: float) -> None:
        self._set(
            home_lat_deg=m.latitude * 1e-7,
            home_lon_deg=m.longitude * 1e-7,
            home_alt_amsl_m=m.altitude / 1000.0,
        )

    def _ext_state(self, m: Any, wall_s: float) -> None:
        self._set(landed_state=int(m.landed_state))

    def _take_ext_state(self, v: tuple[Any, ...], wall_s: float) -> None:
        """WIRE_FIELDS: landed_state."""
        self.take_time(None, wall_s)
        self._f["landed_state"] = int(v[0])

    def _sys_status(self, m: Any, wall_s: float) -> None:
        self._set(sensors_health=int(m.onboard_control_sensors_health))

    def _take_sys_status(self, v: tuple[Any, ...], wall_s: float) -> None:
        """WIRE_FIELDS: onboard_control_sensors_health."""
        self.take_time(None, wall_s)
        self._f["sensors_health"] = int(v[0])

    def _statustext(self, m: Any, wall_s: float) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        f = self._f
        texts = (*f["statustexts"], (int(f["time_boot_ms"] or 0), int(m.severity), text))
        self._set(statustexts=texts[-self.max_texts :], statustext_count=f["statustext_count"] + 1)


_HANDLERS = {
    "HEARTBEAT": MavlinkTelemetry._heartbeat,
    "GLOBAL_POSITION_INT": MavlinkTelemetry._global_position,
    "ATTITUDE_QUATERNION": MavlinkTelemetry._attitude_quaternion,
    "ATTITUDE": MavlinkTelemetry._attitude,
    "HOME_POSITION": MavlinkTelemetry._home,
    "EXTENDED_SYS_STATE": MavlinkTelemetry._ext_state,
    "SYS_STATUS": MavlinkTelemetry._sys_status,
    "STATUSTEXT": MavlinkTelemetry._statustext,
}
DECODED_MESSAGES = frozenset(_HANDLERS)
"""Message names whose fields :meth:`MavlinkTelemetry.update` reads beyond ``time_boot_ms``."""
WIRE_FIELDS: dict[str, tuple[str, ...]] = {
    "GLOBAL_POSITION_INT": ("time_boot_ms", "lat", "lon", "alt", "relative_alt", "vx", "vy", "vz"),
    "ATTITUDE_QUATERNION": ("time_boot_ms", "q1", "q2", "q3", "q4"),
    "SYS_STATUS": ("onboard_control_sensors_health",),
    "EXTENDED_SYS_STATE": ("landed_state",),
}
"""The frequent messages that :meth:`MavlinkTelemetry.wire_taker` takes as plain values:
the fields it needs, by name, in the order it wants them (the others are rare)."""
