"""The pymavlink backend of :class:`companion.link.api.AutopilotLink`.

- Connection by pymavlink URL (``udpin:HOST:PORT``, ``udpout:HOST:PORT``,
  ``tcp:HOST:PORT``, a serial device with ``baud``), MAVLink 2, ardupilotmega dialect.
- We are ``source_system`` = the vehicle's sysid, ``source_component`` = 191
  (MAV_COMP_ID_ONBOARD_COMPUTER); the autopilot is (sysid, 1).
- HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) when the runtime calls :meth:`send_heartbeat`
  (it does at 1 Hz of its clock, so lockstep runs stay deterministic).
- Commands: COMMAND_LONG with ACK matching and resends (:mod:`companion.link.commands`).
- Parameters: PARAM_REQUEST_READ / PARAM_SET, blocking, with retries; PX4 packs INT32
  values bytewise into the float field, ArduPilot casts (checklist 4.5).
- tlog: every message in and out, as pymavlink's own tlogs (8-byte big-endian Unix
  time in microseconds, then the frame), readable by mavlogdump and MAVExplorer.
- Signing (``signing_key``): every outgoing frame is signed (link_id 0, pymavlink's
  wall-clock timestamp), and pymavlink's own incoming check drops every frame that is
  not correctly signed, except RADIO_STATUS (as PX4 and ArduPilot accept it from
  radios); a dropped frame is BAD_DATA to us and counted by ``mav.signing``.

Receiving: over UDP without signing, :meth:`PymavlinkLink.poll` reads the datagrams
itself (through the connection's own ``recv``, which also learns ``udpin``'s peer),
splits them by their headers (a datagram may hold several packets) and accepts or
rejects each packet as pymavlink's parser does: unknown incompat flags and bad CRCs
are dropped (counted in ``mav.total_receive_errors``, with garbage runs and a
truncated tail), unknown message ids are accepted. The autopilot's packets go one of
two ways:

- fast (:meth:`PymavlinkLink._take_packet`): a datagram of nothing but complete
  MAVLink 2 packets (:func:`uavcore.mavlink_frames.v2_packets`), a packet without
  incompat flags of a known message of our autopilot (sysid, 1): the CRC is checked
  on the bytes; the frequent messages the telemetry reads
  (:data:`companion.link.telemetry.WIRE_FIELDS`) are read straight from the bytes
  into the telemetry (:class:`companion.link.wire_layout.FieldsReader`), those it
  does not read give their ``time_boot_ms`` from their bytes;
- general (:meth:`PymavlinkLink._take_frame`): everything else (other datagrams are
  split by :func:`uavcore.mavlink_frames.split_frames`; MAVLink 1, signed, other
  senders, unknown ids, HEARTBEAT, COMMAND_ACK, ...). The autopilot's messages that
  the telemetry or the link read are decoded by pymavlink, the others give their
  ``time_boot_ms`` from their bytes (:mod:`companion.link.wire_layout`).

Both ways give the same telemetry, counters and tlog (tests/companion/
test_receive_fast_path.py). Other transports and signed links use pymavlink's
``recv_msg``.

``poll``'s ``stop()`` is checked between datagrams on an unsigned UDP link, never inside
one: a datagram is one burst of the autopilot (the SITL's lockstep tick is one), and a
tick that started at the first message stamped at its time would miss the rest of that
frame (PX4 sends ATTITUDE before ATTITUDE_QUATERNION and GLOBAL_POSITION_INT, so the
tick would fly on a position one period old). pymavlink's ``recv_msg`` reads a datagram
per message and parses from its buffer, so on the general path ``stop()`` is checked
before every message.

Sending: SET_ATTITUDE_TARGET, once per control tick, is packed by
:func:`companion.link.attitude_packet.pack_attitude_target` (the bytes pymavlink would
send, with pymavlink's sequence number and counters) unless the link is signed; every
other message goes through pymavlink.

``udpin`` waits for the autopilot to speak first (as MAVSDK's ``udpin://``): writes
before the first received datagram go nowhere. ``udpout`` speaks first (our heartbeat
tells the autopilot where to send).
"""

from __future__ import annotations

import contextlib
import os
import struct
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

os.environ.setdefault("MAVLINK20", "1")  # pymavlink picks its wire version from this

import numpy as np
from pymavlink import mavutil

from companion.link.api import AttitudeCommand, AutopilotInfo, CommandResult
from companion.link.attitude_packet import pack_attitude_target
from companion.link.commands import CommandTracker
from companion.link.profiles import ARDUPILOT_DATA_STREAMS_HZ, MSG_ATTITUDE, Profile
from companion.link.telemetry import (
    DECODED_MESSAGES,
    WIRE_FIELDS,
    MavlinkTelemetry,
    TelemetrySnapshot,
)
from companion.link.wire_layout import (
    FieldsReader,
    crc_ok,
    fields_reader,
    read_uint32,
    wire_layouts,
)
from uavcore.mavlink_frames import (
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V2,
    Frame,
    frame_of,
    split_frames,
    unsigned_crc_ok,
    v2_packets,
)

mavutil.set_dialect("ardupilotmega")
_LAYOUTS = wire_layouts(mavutil.mavlink.mavlink_map)
_LINK_MESSAGES = frozenset(("COMMAND_ACK", "PARAM_VALUE"))
"""Messages the link itself reads (beyond what :class:`MavlinkTelemetry` reads)."""
_READERS = {
    name: fields_reader(mavutil.mavlink.mavlink_map[msgid], WIRE_FIELDS[name])
    for msgid, layout in _LAYOUTS.items()
    if (name := layout.name) in WIRE_FIELDS
}
_U32 = struct.Struct("<I")

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_NAV_LAND = 21
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_STATE_POWEROFF = 7
MAVLINK_MSG_ID_RADIO_STATUS = 109
SIGNING_LINK_ID = 0
MAV_PARAM_TYPE_INT32 = 6
ATTITUDE_TYPE_MASK = 7
"""SET_ATTITUDE_TARGET type_mask: ignore the body rates (attitude quaternion + thrust)."""
FORCE_DISARM_MAGIC = 21196.0
_MAVLINK2 = mavutil.mavlink.MAVLink
"""pymavlink's MAVLink 2 ardupilotmega sender, the one :func:`pack_attitude_target` mimics."""
_NO_RATES = (0.0, 0.0, 0.0)
"""Body rates of SET_ATTITUDE_TARGET (ignored: type_mask 7) [rad/s]."""
_TLOG_STAMP = struct.Struct(">Q")


def _allow_unsigned(mav: Any, msgid: int) -> bool:
    """pymavlink's callback for frames without a valid signature: only RADIO_STATUS."""
    return msgid == MAVLINK_MSG_ID_RADIO_STATUS


@dataclass(frozen=True, slots=True)
class _Route:
    """How :meth:`PymavlinkLink._take_packet` takes our autopilot's messages of one id.

    Attributes:
        crc_extra: the message's CRC extra byte.
        reader, taker: for a :data:`WIRE_FIELDS` message: its fields from the bytes,
            and the telemetry's function that takes them (else None).
        time_at: offset of ``time_boot_ms`` in the packet when it is not read by
            ``reader`` (None: no such field) [bytes].
        time_end: payload length that holds the whole ``time_boot_ms`` [bytes].
        sometimes: a message the telemetry decodes only sometimes (ATTITUDE until
            ATTITUDE_QUATERNION arrives, HEARTBEAT always): while its
            ``needs_fields`` is true the packet takes the general path.
    """

    crc_extra: int
    reader: FieldsReader | None
    taker: Callable[[tuple[Any, ...], float], None] | None
    time_at: int | None
    time_end: int
    sometimes: str | None


def _routes(telemetry: MavlinkTelemetry, sysid: int) -> dict[bytes, _Route]:
    """The fast routes by packet bytes 5..9 (sysid, compid 1, msgid 24-bit little
    endian) of every known message of our autopilot but those the link reads (none
    for a sysid that no packet can carry)."""
    out: dict[bytes, _Route] = {}
    if not 0 <= sysid <= 255:
        return out
    for msgid, layout in _LAYOUTS.items():
        name = layout.name
        if name in _LINK_MESSAGES:
            continue
        key = bytes((sysid, 1)) + msgid.to_bytes(3, "little")
        off = layout.time_boot_ms_offset
        if name in WIRE_FIELDS:
            route = _Route(
                layout.crc_extra, _READERS[name], telemetry.wire_taker(name), None, 0, None
            )
        else:
            route = _Route(
                layout.crc_extra,
                None,
                None,
                None if off is None else HEADER_LEN_V2 + off,
                0 if off is None else off + 4,
                name if name in DECODED_MESSAGES else None,
            )
        out[key] = route
    return out


class PymavlinkLink:
    """One autopilot over pymavlink (see the module docstring).

    Args:
        url: pymavlink connection URL (validated by :mod:`companion.config`).
        sysid: the vehicle's system id (target, and our own source_system).
        profile: the autopilot profile (mode numbers, parameter encoding).
        baud: serial baud rate [bit/s] (serial URLs only).
        compid: our component id (191).
        tlog_path: write the tlog here (None: no tlog).
        signing_key: 32-byte MAVLink 2 signing key (sign and verify), or None (unsigned).
    """

    def __init__(
        self,
        url: str,
        sysid: int,
        profile: Profile,
        *,
        baud: int = 921600,
        compid: int = 191,
        tlog_path: Path | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(signing_key)}")
        self.url = url
        self.sysid = sysid
        self.compid = compid
        self.profile = profile
        self.baud = baud
        self.tlog_path = tlog_path
        self.signing_key = signing_key
        self._conn: Any = None
        self._tlog: BinaryIO | None = None
        self._telemetry = MavlinkTelemetry(sysid)
        self._commands = CommandTracker(self._send_command_long)
        self._params: dict[str, tuple[float, int]] = {}
        self.rx_messages = 0
        self.tx_messages = 0
        self.setpoints_sent = 0
        self.rx_errors = 0
        self._datagrams = False
        self._pending: deque[bytes] = deque()
        self._routes = _routes(self._telemetry, sysid)

    # --- connection -------------------------------------------------------------------

    def connect(self) -> None:
        """Open the URL; raises ConnectionError with the reason."""
        try:
            self._conn = mavutil.mavlink_connection(
                self.url,
                baud=self.baud,
                source_system=self.sysid,
                source_component=self.compid,
                dialect="ardupilotmega",
                autoreconnect=True,
                retries=1,
            )
        except Exception as exc:  # pymavlink raises OSError, SerialException, ...
            raise ConnectionError(f"cannot open {self.url}: {exc}") from None
        self._conn.mav.robust_parsing = True
        self._datagrams = isinstance(self._conn, mavutil.mavudp) and self.signing_key is None
        if self.signing_key is not None:
            self._conn.setup_signing(
                self.signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=_allow_unsigned,
                link_id=SIGNING_LINK_ID,
            )
        self._conn.mav.set_send_callback(self._on_send)
        if self.tlog_path is not None:
            self._tlog = self.tlog_path.open("wb")

    def close(self) -> None:
        self._commands.cancel_all()
        self._pending.clear()
        if self._conn is not None:
            with contextlib.suppress(Exception):
                self._conn.close()
            self._conn = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def _log(self, frame: bytes) -> None:
        """One tlog record: the Unix time [us] (low 2 bits cleared, as pymavlink's tlogs),
        8 bytes big endian, then the frame."""
        if self._tlog is not None:
            self._tlog.write(_TLOG_STAMP.pack(int(time.time() * 1e6) & ~3) + frame)

    def _on_send(self, msg: Any) -> None:
        self.tx_messages += 1
        self._log(bytes(msg.get_msgbuf()))

    # --- receiving --------------------------------------------------------------------

    def poll(self, timeout_s: float, stop: Callable[[], bool] | None = None) -> int:
        """Receive for at most ``timeout_s`` [s], returning early once ``stop()`` is true
        (checked between datagrams of an unsigned UDP link, otherwise before every
        message: module docstring). Returns the packets taken, rejected ones included."""
        conn = self._conn
        if conn is None:
            raise ConnectionError("not connected")
        if self._datagrams:
            return self._poll_datagrams(conn, timeout_s, stop)
        n = 0
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            if stop is not None and stop():
                return n
            try:
                msg = conn.recv_msg()
            except OSError:
                self.rx_errors += 1
                msg = None
            now = time.monotonic()
            if msg is None:
                self._commands.tick(now)
                remaining = deadline - now
                if remaining <= 0.0:
                    return n
                conn.select(min(remaining, 0.02))
                continue
            n += 1
            if msg.get_type() != "BAD_DATA":
                self._handle(msg, now)

    def _poll_datagrams(self, conn: Any, timeout_s: float, stop: Callable[[], bool] | None) -> int:
        """:meth:`poll` of an unsigned UDP link: datagrams split by their headers, each
        packet taken by :meth:`_take_packet` (module docstring)."""
        pending = self._pending
        n = 0
        deadline = time.monotonic() + max(timeout_s, 0.0)
        while True:
            if pending:  # the rest of the datagram first: stop() between datagrams
                n += 1
                self._take_packet(pending.popleft(), time.monotonic())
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
                packets = v2_packets(data) if type(data) is bytes else None
                if packets is not None:  # the usual datagram: no garbage, no tail
                    pending.extend(packets)
                    continue
                split = split_frames(data)
                pending.extend([f.data for f in split.frames])
                n += split.garbage_runs
                conn.mav.total_receive_errors += split.garbage_runs + (split.rest < len(data))
                continue
            now = time.monotonic()
            self._commands.tick(now)
            remaining = deadline - now
            if remaining <= 0.0:
                return n
            conn.select(min(remaining, 0.02))

    def _take_packet(self, packet: bytes, now: float) -> None:
        """One packet of an unsigned link: our autopilot's usual MAVLink 2 messages by
        their :class:`_Route` straight from the bytes, everything else by
        :meth:`_take_frame` (the same result either way)."""
        route = self._routes.get(packet[5:10]) if packet[0] == MAGIC_V2 and packet[2] == 0 else None
        if route is None or (
            route.sometimes is not None and self._telemetry.needs_fields(route.sometimes)
        ):
            self._take_frame(frame_of(packet), now)
            return
        if not unsigned_crc_ok(packet, route.crc_extra):
            self._conn.mav.total_receive_errors += 1
            return
        self.rx_messages += 1
        tlog = self._tlog
        if tlog is not None:
            tlog.write(_TLOG_STAMP.pack(int(time.time() * 1e6) & ~3) + packet)
        if route.taker is not None and route.reader is not None:
            route.taker(route.reader.read(packet), now)
            return
        at = route.time_at
        if at is None:
            stamp = None
        elif packet[1] >= route.time_end:
            stamp = _U32.unpack_from(packet, at)[0]
        else:
            stamp = read_uint32(packet, at - HEADER_LEN_V2)
        self._telemetry.take_time(stamp, now)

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

    def wait_heartbeat(self, timeout_s: float) -> AutopilotInfo | None:
        self.poll(timeout_s, lambda: self._telemetry.snapshot().heartbeat_count > 0)
        return self.autopilot_info()

    def autopilot_info(self) -> AutopilotInfo | None:
        s = self._telemetry.snapshot()
        if s.autopilot is None or s.vehicle_type is None:
            return None
        return AutopilotInfo(self.sysid, s.autopilot, s.vehicle_type, s.mavlink_version)

    def telemetry(self) -> TelemetrySnapshot:
        return self._telemetry.snapshot()

    def time_boot_ms(self) -> int | None:
        return self._telemetry.time_boot_ms

    # --- sending ----------------------------------------------------------------------

    def _mav(self) -> Any:
        if self._conn is None:
            raise ConnectionError("not connected")
        return self._conn.mav

    def _send_command_long(
        self, command: int, params: tuple[float, ...], confirmation: int
    ) -> None:
        self._mav().command_long_send(self.sysid, 1, command, confirmation, *params)

    def _command(self, command: int, *params: float) -> Future[CommandResult]:
        return self._commands.submit(command, params, time.monotonic())

    def send_heartbeat(self) -> None:
        self._mav().heartbeat_send(
            MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
        )

    def send_poweroff(self) -> None:
        """HEARTBEAT with MAV_STATE_POWEROFF (see AutopilotLink.send_poweroff)."""
        self._mav().heartbeat_send(
            MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_POWEROFF
        )

    def send_attitude(self, cmd: AttitudeCommand) -> None:
        """SET_ATTITUDE_TARGET (type_mask 7). Unsigned MAVLink 2 (every link but a signed
        one) is packed by :func:`pack_attitude_target` and written as pymavlink's
        ``MAVLink.send`` does (same bytes, sequence number and counters, then what the
        send callback does); a signed link goes through pymavlink."""
        mav = self._mav()
        q = np.asarray(cmd.q_frd_to_ned, dtype=float).tolist()
        stamp = int(cmd.time_boot_ms) & 0xFFFFFFFF
        thrust = float(cmd.thrust)
        if type(mav) is not _MAVLINK2 or mav.signing.sign_outgoing:
            mav.set_attitude_target_send(
                stamp, self.sysid, 1, ATTITUDE_TYPE_MASK, q, 0.0, 0.0, 0.0, thrust
            )
        else:
            packet = pack_attitude_target(
                mav.seq, mav.srcSystem, mav.srcComponent, stamp, self.sysid, 1,
                ATTITUDE_TYPE_MASK, q, _NO_RATES, thrust,
            )  # fmt: skip
            mav.file.write(packet)
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(packet)
            self.tx_messages += 1  # what _on_send does with pymavlink's message
            self._log(packet)
        self.setpoints_sent += 1

    def request_streams(self, rates_hz: dict[int, float]) -> None:
        """SET_MESSAGE_INTERVAL per message (not ACK-tracked: the runtime watches the
        streams arrive), and REQUEST_DATA_STREAM groups for firmware without it."""
        mav = self._mav()
        for msgid, hz in rates_hz.items():
            interval_us = round(1e6 / hz) if hz > 0.0 else -1
            mav.command_long_send(
                self.sysid, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, interval_us, 0, 0, 0, 0, 0
            )
        for stream_id, hz in ARDUPILOT_DATA_STREAMS_HZ.items():
            mav.request_data_stream_send(self.sysid, 1, stream_id, hz, 1)

    def stop_streams(self, msgids: tuple[int, ...]) -> tuple[int, ...]:
        """SET_MESSAGE_INTERVAL -1 (off) for each of ``msgids``; ATTITUDE (30) only once
        ATTITUDE_QUATERNION has arrived (before that ATTITUDE is the attitude source).
        Not ACK-tracked: a lost command leaves a stream on, which costs only link load.
        Returns the ids asked for."""
        mav = self._mav()
        asked = tuple(m for m in msgids if m != MSG_ATTITUDE or self._telemetry.reads_quaternion)
        for msgid in asked:
            mav.command_long_send(
                self.sysid, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, -1, 0, 0, 0, 0, 0
            )
        return asked

    def request_message(self, msgid: int) -> Future[CommandResult]:
        return self._command(MAV_CMD_REQUEST_MESSAGE, float(msgid))

    def arm(self) -> Future[CommandResult]:
        return self._command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def disarm(self, force: bool = False) -> Future[CommandResult]:
        return self._command(
            MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC if force else 0.0
        )

    def set_mode(self, custom_mode: int) -> Future[CommandResult]:
        armed = self._telemetry.snapshot().armed
        return self._command(MAV_CMD_DO_SET_MODE, *self.profile.set_mode_params(custom_mode, armed))

    def set_offboard(self) -> Future[CommandResult]:
        return self.set_mode(self.profile.offboard_mode)

    def hold(self) -> Future[CommandResult]:
        return self.set_mode(self.profile.hold_mode)

    def land(self) -> Future[CommandResult]:
        return self.set_mode(self.profile.land_mode)

    # --- parameters -------------------------------------------------------------------

    def _decode(self, raw: float, ptype: int) -> float:
        if ptype == MAV_PARAM_TYPE_INT32 and self.profile.name == "px4":
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return raw

    def _encode(self, value: float, ptype: int) -> float:
        if ptype == MAV_PARAM_TYPE_INT32 and self.profile.name == "px4":
            return float(struct.unpack("<f", struct.pack("<i", round(value)))[0])
        return float(value)

    def _read_raw(self, name: str, timeout_s: float) -> tuple[float, int] | None:
        self._params.pop(name, None)
        tries = max(1, int(timeout_s / 0.5))
        for _ in range(tries):
            self._mav().param_request_read_send(self.sysid, 1, name.encode("ascii"), -1)
            self.poll(0.5, lambda: name in self._params)
            if name in self._params:
                return self._params[name]
        return None

    def get_param(self, name: str, timeout_s: float = 3.0) -> float | None:
        raw = self._read_raw(name, timeout_s)
        return None if raw is None else self._decode(*raw)

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> bool:
        current = self._read_raw(name, timeout_s)
        if current is None:
            return False
        ptype = current[1]
        encoded = self._encode(value, ptype)
        tries = max(1, int(timeout_s / 0.5))
        for _ in range(tries):
            self._params.pop(name, None)
            self._mav().param_set_send(self.sysid, 1, name.encode("ascii"), encoded, ptype)
            self.poll(0.5, lambda: name in self._params)
            got = self._params.get(name)
            if got is not None:
                return abs(self._decode(*got) - value) <= 1e-6 * max(1.0, abs(value))
        return False
