"""Incoming message handling for one vehicle endpoint (what PX4's mavlink_receiver does).

``MessageHandlers.dispatch(link, msg, now_s)`` is called by the endpoint for every
frame that passed parsing and signing. Replies go out on the link the request came
from, within the same ``poll`` call:

- COMMAND_LONG / COMMAND_INT for our sysid (or 0) and component 1 (or 0): exactly
  one COMMAND_ACK each (from compid 1, target = sender), duplicates included.
  Handled here: REQUEST_MESSAGE (512), REQUEST_AUTOPILOT_CAPABILITIES (520),
  SET_MESSAGE_INTERVAL (511), GET_MESSAGE_INTERVAL (510), GET_HOME_POSITION (410);
  everything else goes to ``firmware.handle_command``; None -> UNSUPPORTED. The
  message a command asks for follows its ACK. A refusal's text goes out as
  STATUSTEXT (WARNING).
- SET_ATTITUDE_TARGET -> ``firmware.handle_attitude_target`` with the raw fields
  (NaN passes through as NaN); its arrival time is recorded for lockstep.
- PARAM_REQUEST_LIST (paced by the endpoint), PARAM_REQUEST_READ, PARAM_SET. The
  PX4 persona packs INT32 values bytewise into the float field
  (PARAM_ENCODE_BYTEWISE), ArduPilot casts (checklist 4.5). A changed value is
  announced on every link, like PX4's parameter-update broadcast.
- PING request (target 0/0) echoed with target = sender; TIMESYNC request
  (tc1 = 0) answered with tc1 = simulated ns (>= 1) and ts1 echoed.
- REQUEST_DATA_STREAM: ArduPilot persona only (PX4 ignores it, as PX4 does).
- MISSION_REQUEST_LIST -> MISSION_COUNT 0 (types 0/1/2); MISSION_CLEAR_ALL -> ACK;
  a MISSION_COUNT upload -> MISSION_ACK (accepted for 0 items, NO_SPACE otherwise).
- SETUP_SIGNING (256) for us: new key, or all-zero key and timestamp = off.
- FILE_TRANSFER_PROTOCOL (110) for us: MAVLink FTP, read-only (``ftp.FtpServer``:
  ArduPilot's ``@PARAM/param.pck``; the PX4 persona has no files). Replies go to the
  sender's sysid and compid.
- HEARTBEAT: client bookkeeping; MAV_STATE_POWEROFF on the API link marks the companion
  as ending (``client_powered_off``: lockstep stops waiting for it).
"""

from __future__ import annotations

import logging
import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.firmware.api import (
    AttitudeTargetIn,
    CommandIn,
    CommandOut,
    MavResult,
    ParamType,
    ParamValue,
    Persona,
    Severity,
)
from sitl_sim.mavlink.counters import Count
from sitl_sim.mavlink.ftp import FtpServer
from sitl_sim.mavlink.receive import set_attitude_target_thrust_body
from sitl_sim.mavlink.streams import STREAMABLE, ap_group_members
from sitl_sim.mavlink.telemetry import MAV_COMP_ID_AUTOPILOT1

if TYPE_CHECKING:
    from sitl_sim.mavlink.endpoint import Link, VehicleEndpoint

log = logging.getLogger(__name__)

"""At most one STATUSTEXT per this many simulated seconds for rejected setpoints."""

_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
"""MAV_FRAME values whose COMMAND_INT x/y are lat/lon * 1e7."""
_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")


class _BytewiseParamValue(mavlink2.MAVLink_param_value_message):
    """PARAM_VALUE whose float field carries an int32's bytes exactly (PX4 INT32 params).

    pymavlink packs ``param_value`` through a Python float; a signalling-NaN bit
    pattern would not survive that, so the field is packed as int32 instead.
    """

    _UNPACKER_I = struct.Struct("<iHH16sB")

    def __init__(self, param_id: bytes, int_value: int, count: int, index: int) -> None:
        bits = _I32.pack(int_value)
        super().__init__(param_id, _F32.unpack(bits)[0], ParamType.INT32, count, index)
        self._int_value = int_value

    def pack(self, mav: mavlink2.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = self._UNPACKER_I.pack(
            self._int_value, self.param_count, self.param_index, self._param_id_raw, self.param_type
        )
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def _int32(x: float) -> int:
    v = round(x) if math.isfinite(x) else 0
    return max(-(2**31), min(2**31 - 1, int(v)))


def param_value_message(pv: ParamValue, persona: Persona) -> mavlink2.MAVLink_message:
    """PARAM_VALUE for ``pv`` in the persona's INT32 encoding."""
    name = pv.name.encode("ascii", errors="replace")[:16]
    count = max(0, min(65535, int(pv.count)))
    index = max(0, min(65535, int(pv.index)))
    if pv.type == ParamType.INT32 and persona == Persona.PX4:
        return _BytewiseParamValue(name, _int32(pv.value), count, index)
    return mavlink2.MAVLink_param_value_message(name, float(pv.value), int(pv.type), count, index)


_NO_THRUST_BODY = (0.0, 0.0, 0.0)


def _thrust_body(msg: mavlink2.MAVLink_message) -> tuple[float, float, float]:
    """SET_ATTITUDE_TARGET.thrust_body (a MAVLink 2 extension; zeros when absent).

    A dialect with the field has it on the message; ours does not, so it is read from
    the frame's bytes (the CRC covers them: CRC_EXTRA does not depend on extensions).
    """
    tb = getattr(msg, "thrust_body", None)
    if tb is None:
        return set_attitude_target_thrust_body(msg.get_msgbuf())
    if len(tb) != 3:
        return (0.0, 0.0, 0.0)
    return (float(tb[0]), float(tb[1]), float(tb[2]))


@dataclass
class ClientInfo:
    """A client heard on a link (from its HEARTBEATs).

    Attributes:
        link: "api" or "gcs".
        mav_type, autopilot: from its HEARTBEAT.
        last_heard_s: simulated time of its last HEARTBEAT [s].
        last_heard_wall_s: time.monotonic() of its last HEARTBEAT [s].
    """

    link: str
    mav_type: int
    autopilot: int
    last_heard_s: float
    last_heard_wall_s: float


def payload_bytes(msg: mavlink2.MAVLink_message) -> bytes:
    """The frame's payload as received (MAVLink 2 may truncate trailing zeros).

    Not ``get_payload()``: pymavlink slices that at the MAVLink 1 header length.
    """
    buf = bytes(msg.get_msgbuf())
    header = 10 if buf[:1] == b"\xfd" else 6
    return buf[header : header + buf[1]] if len(buf) > 1 else b""


def _param_name(raw: object) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(raw)


MAV_STATE_POWEROFF = mavlink2.MAV_STATE_POWEROFF
"""HEARTBEAT.system_status of a client that is shutting down (7)."""


class MessageHandlers:
    """Dispatch table from message id to handler, bound to one endpoint."""

    def __init__(self, ep: VehicleEndpoint) -> None:
        self.ep = ep
        self._table: dict[int, Callable[[Link, mavlink2.MAVLink_message, float], None]] = {
            mavlink2.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: self._command_long,
            mavlink2.MAVLINK_MSG_ID_COMMAND_INT: self._command_int,
            mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._set_attitude_target,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._param_request_list,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._param_request_read,
            mavlink2.MAVLINK_MSG_ID_PARAM_SET: self._param_set,
            mavlink2.MAVLINK_MSG_ID_PING: self._ping,
            mavlink2.MAVLINK_MSG_ID_TIMESYNC: self._timesync,
            mavlink2.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._request_data_stream,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._mission_request_list,
            mavlink2.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._mission_clear_all,
            mavlink2.MAVLINK_MSG_ID_MISSION_COUNT: self._mission_count,
            mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING: self._setup_signing,
            mavlink2.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: self._file_transfer_protocol,
        }
        self._ftp: FtpServer | None = None

    def dispatch(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        """Handle one accepted message (unhandled types are ignored)."""
        handler = self._table.get(msg.get_msgId())
        if handler is not None:
            handler(link, msg, now_s)

    # --- helpers ----------------------------------------------------------------------

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        """True if addressed to our sysid (or 0) and, when given, component 1 (or 0)."""
        ok = target_system in (0, self.ep.sysid) and (
            target_component is None or target_component in (0, MAV_COMP_ID_AUTOPILOT1)
        )
        if not ok:
            self.ep.count(Count.OTHER_TARGET)
        return ok

    def _count(self, key: Count) -> None:
        self.ep.count(key)

    # --- messages ---------------------------------------------------------------------

    def _heartbeat(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        self.ep.clients[key] = ClientInfo(
            link.name, int(msg.type), int(msg.autopilot), now_s, time.monotonic()
        )
        if link.name == "api":  # the companion's link: is it ending?
            self.ep.client_powered_off = int(msg.system_status) == MAV_STATE_POWEROFF

    def _command_long(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        params = (
            float(msg.param1),
            float(msg.param2),
            float(msg.param3),
            float(msg.param4),
            float(msg.param5),
            float(msg.param6),
            float(msg.param7),
        )
        self._command(link, msg, int(msg.command), params, now_s)

    def _command_int(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        scale = 1e-7 if int(msg.frame) in _GLOBAL_FRAMES else 1.0
        params = (
            float(msg.param1),
            float(msg.param2),
            float(msg.param3),
            float(msg.param4),
            float(msg.x) * scale,
            float(msg.y) * scale,
            float(msg.z),
        )
        self._command(link, msg, int(msg.command), params, now_s)

    def _command(
        self,
        link: Link,
        msg: mavlink2.MAVLink_message,
        command: int,
        params: tuple[float, float, float, float, float, float, float],
        now_s: float,
    ) -> None:
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        followups: list[mavlink2.MAVLink_message] = []
        text = ""
        try:
            local = self._local_command(link, command, params, now_s, followups)
            if local is not None:
                result = local
            else:
                cmd = CommandIn(command, params, src_sys, src_comp)
                if self.ep.before_command is not None:
                    self.ep.before_command()
                out: CommandOut | None = self.ep.firmware.handle_command(cmd, now_s)
                result = MavResult.UNSUPPORTED if out is None else MavResult(out.result)
                text = "" if out is None else out.text
        except Exception:
            log.exception("command %d failed", command)
            self._count(Count.HANDLER_ERROR)
            result, followups = MavResult.FAILED, []
        ack = mavlink2.MAVLink_command_ack_message(
            command & 0xFFFF, int(result), 0, 0, src_sys, src_comp
        )
        self.ep.send(link, ack, now_s)
        for m in followups:
            self.ep.send(link, m, now_s)
        if text and result != MavResult.ACCEPTED:
            self.ep.send_statustext(Severity.WARNING, text, now_s)

    def _local_command(
        self,
        link: Link,
        command: int,
        p: tuple[float, float, float, float, float, float, float],
        now_s: float,
        followups: list[mavlink2.MAVLink_message],
    ) -> MavResult | None:
        """Commands the MAVLink layer answers itself; None hands the command to the firmware."""
        enc = self.ep.telemetry
        if command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            msgid = self._msgid(p[0])
            if msgid is None:
                return MavResult.DENIED
            if not enc.known(msgid):
                return MavResult.UNSUPPORTED
            enc.begin(now_s)
            m = enc.build(msgid)
            if m is None:
                return MavResult.FAILED
            followups.append(m)
            return MavResult.ACCEPTED
        if command == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            enc.begin(now_s)
            m = enc.build(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            if m is not None:
                followups.append(m)
            return MavResult.ACCEPTED
        if command == mavlink2.MAV_CMD_GET_HOME_POSITION:
            enc.begin(now_s)
            m = enc.build(mavlink2.MAVLINK_MSG_ID_HOME_POSITION)
            if m is not None:
                followups.append(m)
            return MavResult.ACCEPTED
        if command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid = self._msgid(p[0])
            interval_us = p[1]
            if msgid is None or not math.isfinite(interval_us):
                return MavResult.DENIED
            if msgid not in STREAMABLE:
                return MavResult.UNSUPPORTED
            if interval_us == -1.0:
                link.streams.set_interval_s(msgid, 0.0)
            elif interval_us == 0.0:
                link.streams.set_interval_s(msgid, None)
            elif interval_us > 0.0:
                link.streams.set_interval_s(msgid, interval_us * 1e-6)
            else:
                self._count(Count.BAD_VALUE)
                return MavResult.DENIED
            return MavResult.ACCEPTED
        if command == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            msgid = self._msgid(p[0])
            if msgid is None:
                return MavResult.DENIED
            interval = link.streams.interval_us(msgid) if msgid in STREAMABLE else 0
            followups.append(mavlink2.MAVLink_message_interval_message(msgid, interval))
            return MavResult.ACCEPTED
        return None

    def _msgid(self, x: float) -> int | None:
        if not math.isfinite(x) or x < 0 or x > 2**24 - 1 or x != math.floor(x):
            self._count(Count.BAD_VALUE)
            return None
        return int(x)

    def _set_attitude_target(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        q = msg.q
        target = AttitudeTargetIn(
            time_boot_ms=int(msg.time_boot_ms),
            type_mask=int(msg.type_mask),
            q=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            body_rates_frd_rad_s=(
                float(msg.body_roll_rate),
                float(msg.body_pitch_rate),
                float(msg.body_yaw_rate),
            ),
            thrust=float(msg.thrust),
            thrust_body=_thrust_body(msg),
        )
        self._attitude_target(target, now_s)

    def set_attitude_target_fields(self, link: Link, f: tuple[Any, ...], now_s: float) -> None:
        """SET_ATTITUDE_TARGET from its unpacked payload ``f`` (the endpoint's fast path).

        ``f`` as :func:`sitl_sim.mavlink.receive.decode_set_attitude_target` gives it (the
        values pymavlink's message would carry): what dispatching the message does.
        """
        if not self._for_us(f[9], f[10]):
            return
        target = AttitudeTargetIn(
            time_boot_ms=f[0],
            type_mask=f[11],
            q=(f[1], f[2], f[3], f[4]),
            body_rates_frd_rad_s=(f[5], f[6], f[7]),
            thrust=f[8],
            thrust_body=_NO_THRUST_BODY,  # the fast path takes only payloads without it
        )
        self._attitude_target(target, now_s)

    def _attitude_target(self, target: AttitudeTargetIn, now_s: float) -> None:
        ep = self.ep
        ep.last_setpoint_time_boot_ms = target.time_boot_ms
        ep.last_setpoint_wall_s = time.monotonic()
        ep.last_setpoint_now_s = now_s
        verdict = ep.firmware.handle_attitude_target(target, now_s)
        if not verdict.accepted:
            # The firmware queues the (rate-limited) STATUSTEXT warning as a step event.
            self._count(Count.SETPOINT_REJECTED)

    # --- parameters -------------------------------------------------------------------

    def send_param_by_index(self, link: Link, index: int, now_s: float) -> bool:
        """Send PARAM_VALUE of parameter ``index`` on ``link``; False if there is none."""
        pv = self.ep.firmware.params.by_index(index)
        if pv is None:
            return False
        self.ep.send(link, param_value_message(pv, self.ep.persona), now_s)
        return True

    def _param_request_list(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        n = int(self.ep.firmware.params.count())
        link.param_queue.clear()
        link.param_queue.extend(range(max(0, n)))

    def _param_request_read(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        params = self.ep.firmware.params
        index = int(msg.param_index)
        pv = params.by_name(_param_name(msg.param_id)) if index < 0 else params.by_index(index)
        if pv is None:
            self._count(Count.PARAM_UNKNOWN)
            return
        self.ep.send(link, param_value_message(pv, self.ep.persona), now_s)

    def _param_set(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        ep = self.ep
        params = ep.firmware.params
        name = _param_name(msg.param_id)
        current = params.by_name(name)
        if current is None:
            self._count(Count.PARAM_UNKNOWN)
            return
        if current.type == ParamType.INT32 and ep.persona == Persona.PX4:
            value = float(_I32.unpack(payload_bytes(msg)[:4].ljust(4, b"\x00"))[0])
        else:
            value = float(msg.param_value)
        result = params.set(name, value)
        if isinstance(result, str):
            self._count(Count.BAD_VALUE)
            ep.send(link, param_value_message(current, ep.persona), now_s)
            ep.send_statustext(Severity.WARNING, f"{name}: {result}", now_s)
            return
        reply = param_value_message(result, ep.persona)
        for each in ep.links:
            ep.send(each, reply, now_s)

    # --- ping, time -------------------------------------------------------------------

    def _ping(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if msg.target_system != 0 or msg.target_component != 0:
            return  # a reply to someone's ping (we send none): nothing to do
        reply = mavlink2.MAVLink_ping_message(
            int(msg.time_usec), int(msg.seq), msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.ep.send(link, reply, now_s)

    def _timesync(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if int(msg.tc1) != 0:
            return  # a reply to a request we did not send
        now_ns = max(1, round(now_s * 1e9))
        self.ep.send(link, mavlink2.MAVLink_timesync_message(now_ns, int(msg.ts1)), now_s)

    # --- streams ----------------------------------------------------------------------

    def _request_data_stream(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system):
            return
        if self.ep.persona != Persona.ARDUPILOT:
            self._count(Count.IGNORED)
            return
        members = ap_group_members(int(msg.req_stream_id))
        if members is None:
            self._count(Count.IGNORED)
            return
        if int(msg.start_stop) == 0:
            rate = 0.0
        elif int(msg.req_message_rate) != 0:
            rate = float(msg.req_message_rate)
        else:
            return  # ArduPilot: start with rate 0 leaves the rates alone
        for m in members:
            link.streams.set_rate_hz(m, rate)

    # --- missions ---------------------------------------------------------------------

    def _mission_request_list(
        self, link: Link, msg: mavlink2.MAVLink_message, now_s: float
    ) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if mtype in (0, 1, 2):
            reply: mavlink2.MAVLink_message = mavlink2.MAVLink_mission_count_message(
                src[0], src[1], 0, mtype
            )
        else:
            reply = mavlink2.MAVLink_mission_ack_message(
                src[0], src[1], mavlink2.MAV_MISSION_UNSUPPORTED, mtype
            )
        self.ep.send(link, reply, now_s)

    def _mission_clear_all(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        reply = mavlink2.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), mavlink2.MAV_MISSION_ACCEPTED, mtype
        )
        self.ep.send(link, reply, now_s)

    def _mission_count(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        result = (
            mavlink2.MAV_MISSION_ACCEPTED
            if int(msg.count) == 0
            else (mavlink2.MAV_MISSION_NO_SPACE)
        )
        reply = mavlink2.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, mtype
        )
        self.ep.send(link, reply, now_s)

    # --- signing ----------------------------------------------------------------------

    def _setup_signing(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        key = bytes(int(b) & 0xFF for b in msg.secret_key)
        ts = int(msg.initial_timestamp)
        self._count(Count.SIGNING_SETUP)
        if len(key) != 32:
            self._count(Count.BAD_VALUE)
            return
        if not any(key) and ts == 0:
            self.ep.signing.set_key(None)
        else:
            self.ep.signing.set_key(key, ts)

    # --- MAVLink FTP ------------------------------------------------------------------

    def ftp_server(self) -> FtpServer:
        """The vehicle's FTP server (made on first use)."""
        if self._ftp is None:
            params = self.ep.firmware.params
            spec = getattr(params, "spec", None)
            names = getattr(params, "names", None)
            defaults = (
                {n: float(spec(n).default) for n in names()}
                if callable(spec) and callable(names)
                else None
            )
            self._ftp = FtpServer(self.ep.persona, params, defaults)
        return self._ftp

    def _file_transfer_protocol(
        self, link: Link, msg: mavlink2.MAVLink_message, now_s: float
    ) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        replies = self.ftp_server().handle(
            bytes(int(b) & 0xFF for b in msg.payload), link.name, src_sys, src_comp, now_s
        )
        for payload in replies:
            reply = mavlink2.MAVLink_file_transfer_protocol_message(
                0, src_sys, src_comp, list(payload)
            )
            self.ep.send(link, reply, now_s)
