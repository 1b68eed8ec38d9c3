"""A frozen copy of the companion's receive path at 7c72507 (before the fast path).

The oracle of tests/companion/test_receive_fast_path.py: :class:`FrozenTelemetry` is
``companion.link.telemetry.MavlinkTelemetry`` and :class:`FrozenLink` overrides
``PymavlinkLink``'s datagram receive methods with their code as it was then (pymavlink
decodes every message the telemetry reads). Do not edit it to follow the new code.
"""

# ruff: noqa

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

from companion.link import pymavlink_link as pl
from companion.link.telemetry import (
    MAV_AUTOPILOT_INVALID,
    MAV_TYPE_GCS,
    MAV_TYPE_ONBOARD_CONTROLLER,
    TelemetrySnapshot,
)
from companion.link.wire_layout import crc_ok, read_uint32
from uavcore.mavlink_frames import IFLAG_SIGNED, Frame, split_frames
from uavcore.rotation import quat_from_euler_zyx

mavutil = pl.mavutil
_LAYOUTS = pl._LAYOUTS
_LINK_MESSAGES = pl._LINK_MESSAGES
_NO_TELEMETRY: dict[str, Any] = vars(TelemetrySnapshot()).copy()


class FrozenTelemetry:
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
    def time_boot_ms(self) -> int | None:
        """``snapshot().time_boot_ms`` without building a snapshot [ms]."""
        t: int | None = self._f["time_boot_ms"]
        return t

    def needs_fields(self, name: str) -> bool:
        """True if :meth:`update` would read fields of a ``name`` message other than
        ``time_boot_ms`` now (ATTITUDE is not read once ATTITUDE_QUATERNION arrives);
        for any other message :meth:`touch` is the same update."""
        return name in _FROZEN_HANDLERS and not (name == "ATTITUDE" and self._have_quaternion)

    def _set(self, **kw: Any) -> None:
        self._f.update(kw)
        self._snap = None

    def touch(self, sysid: int, compid: int, stamp_ms: int | None, wall_s: float) -> bool:
        """Take a message whose only field read is its ``time_boot_ms`` (``stamp_ms``
        [ms], None if it has none), from (``sysid``, ``compid``), received at monotonic
        ``wall_s`` [s]; True if it was ours. Same as :meth:`update` for such messages."""
        if sysid != self.sysid or compid != 1:
            return False
        f = self._f
        newest = f["time_boot_ms"]
        if stamp_ms is not None and (newest is None or stamp_ms > newest):
            f["time_boot_ms"] = stamp_ms
        f["wall_rx_s"] = wall_s
        self._snap = None
        return True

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
        handler = _FROZEN_HANDLERS.get(msg.get_type())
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
        vel = (m.vx / 100.0, m.vy / 100.0, m.vz / 100.0)
        self._set(
            lat_deg=m.lat * 1e-7,
            lon_deg=m.lon * 1e-7,
            alt_amsl_m=m.alt / 1000.0,
            relative_alt_m=m.relative_alt / 1000.0,
            vel_ned_m_s=vel,
            position_time_boot_ms=int(m.time_boot_ms),
            position_wall_s=wall_s,
        )

    def _attitude_quaternion(self, m: Any, wall_s: float) -> None:
        q = (float(m.q1), float(m.q2), float(m.q3), float(m.q4))
        n = math.sqrt(sum(x * x for x in q))
        if math.isfinite(n) and n > 0.5:
            self._have_quaternion = True
            self._set(q_frd_to_ned=(q[0] / n, q[1] / n, q[2] / n, q[3] / n))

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

    def _sys_status(self, m: Any, wall_s: float) -> None:
        self._set(sensors_health=int(m.onboard_control_sensors_health))

    def _statustext(self, m: Any, wall_s: float) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        f = self._f
        texts = (*f["statustexts"], (int(f["time_boot_ms"] or 0), int(m.severity), text))
        self._set(statustexts=texts[-self.max_texts :], statustext_count=f["statustext_count"] + 1)


_FROZEN_HANDLERS = {
    "HEARTBEAT": FrozenTelemetry._heartbeat,
    "GLOBAL_POSITION_INT": FrozenTelemetry._global_position,
    "ATTITUDE_QUATERNION": FrozenTelemetry._attitude_quaternion,
    "ATTITUDE": FrozenTelemetry._attitude,
    "HOME_POSITION": FrozenTelemetry._home,
    "EXTENDED_SYS_STATE": FrozenTelemetry._ext_state,
    "SYS_STATUS": FrozenTelemetry._sys_status,
    "STATUSTEXT": FrozenTelemetry._statustext,
}


class FrozenLink(pl.PymavlinkLink):
    """``PymavlinkLink`` with the frozen receive path and telemetry."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._telemetry = FrozenTelemetry(self.sysid)  # type: ignore[assignment]
        self._pending = deque()  # type: ignore[assignment]

    def _log(self, frame: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(pl._TLOG_STAMP.pack(int(pl.time.time() * 1e6) & ~3) + frame)

    def _poll_datagrams(self, conn: Any, timeout_s: float, stop: Callable[[], bool] | None) -> int:
        """:meth:`poll` of an unsigned UDP link: datagrams split by their headers, only
        the messages we read decoded (see :meth:`_take_frame`)."""
        pending = self._pending
        n = 0
        deadline = pl.time.monotonic() + max(timeout_s, 0.0)
        while True:
            # stop() between datagrams, as PymavlinkLink.poll checks it since the tick
            # must see its whole frame (changed here on purpose; the rest is as frozen)
            if pending:
                n += 1
                self._take_frame(pending.popleft(), pl.time.monotonic())
                continue
            if stop is not None and stop():
                return n
            try:
                data = conn.recv()  # mavudp.recv: recvfrom, and learns udpin's peer
            except OSError:
                self.rx_errors += 1
                data = b""
            if data:
                if conn.first_byte:
                    conn.auto_mavlink_version(data)
                split = split_frames(data)
                pending.extend(split.frames)
                n += split.garbage_runs
                conn.mav.total_receive_errors += split.garbage_runs + (split.rest < len(data))
                continue
            now = pl.time.monotonic()
            self._commands.tick(now)
            remaining = deadline - now
            if remaining <= 0.0:
                return n
            conn.select(min(remaining, 0.02))

    def _take_frame(self, frame: Frame, now: float) -> None:
        """One packet of an unsigned link, accepted or rejected as pymavlink's parser does
        (incompat flags, CRC; unknown ids unchecked); the autopilot's messages that
        :class:`MavlinkTelemetry` or the link read are decoded, the others only give
        their ``time_boot_ms``."""
        data = frame.data
        if frame.incompat_flags & ~IFLAG_SIGNED or (
            (layout := _LAYOUTS.get(frame.msgid)) is not None and not crc_ok(data, layout.crc_extra)
        ):
            self._conn.mav.total_receive_errors += 1
            return
        ours = frame.sysid == self.sysid and frame.compid == 1
        if (
            ours
            and layout is not None
            and (layout.name in _LINK_MESSAGES or self._telemetry.needs_fields(layout.name))
        ):
            try:
                msg = self._conn.mav.decode(bytearray(data))
            except mavutil.mavlink.MAVError:
                self._conn.mav.total_receive_errors += 1
                return
            self._handle(msg, now)
            return
        self.rx_messages += 1
        self._log(data)
        if ours:
            offset = None if layout is None else layout.time_boot_ms_offset
            stamp = None if offset is None else read_uint32(data, offset)
            self._telemetry.touch(frame.sysid, frame.compid, stamp, now)

    def _handle(self, msg: Any, now: float) -> None:
        """One decoded message (not BAD_DATA): count, tlog, telemetry, ACKs, parameters."""
        self.rx_messages += 1
        self._log(bytes(msg.get_msgbuf()))
        if not self._telemetry.update(msg, now):
            return
        name = msg.get_type()
        if name == "COMMAND_ACK":
            if getattr(msg, "target_system", 0) in (0, self.sysid):
                self._commands.on_ack(int(msg.command), int(msg.result), now)
        elif name == "PARAM_VALUE":
            pid = msg.param_id
            if isinstance(pid, bytes):
                pid = pid.decode("ascii", "replace")
            self._params[pid.rstrip("\x00")] = (float(msg.param_value), int(msg.param_type))
