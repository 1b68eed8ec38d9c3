"""One MAVLink endpoint per simulated vehicle: two UDP links, PX4 SITL's port scheme.

The server loop owns the world and the clock; it calls, with simulated time:

- ``poll(now_s)``: read every pending datagram on both links, parse, filter
  (signing, target), dispatch (``handlers``), reply within the same call;
- ``publish(now_s, snap)``: send the telemetry streams that are due (``streams``),
  encoded from a ``TelemetrySnapshot`` and the firmware (``telemetry``);
- ``send_statustext(severity, text, now_s)``; ``flush()``; ``close()``.

Datagrams: as PX4's mavlink module on UDP, each link queues its outgoing frames and
sends them together, several frames per datagram, at the end of every ``poll`` and
``publish`` (or ``flush``, ``close``): so the telemetry due at a frame, with the
STATUSTEXTs and PARAM_VALUEs of that frame, goes out in order in one datagram,
split only where one would exceed ``MAX_DATAGRAM_BYTES``. The tlog still has one
record per frame, written when the frame is queued. Frames are encoded by
``framing.FrameEncoder`` (the bytes of pymavlink's ``msg.pack``), or by pymavlink
itself while signing is on. The streamed telemetry of an unsigned link is framed by
``telemetry_frames.TelemetryFrames`` from parts computed once per ``publish`` call and
shared by both links (only the seq differs), and each link's records of the call go
to the tlog in one write; the bytes are the same (``test_publish_equivalence``).

Links (checklist 1.6, 9.1): vehicle i's API link binds ``api_local_base + i``
(14580 + i) and sends to ``api_remote_base + i`` (14540 + i); its GCS link binds
``gcs_local_base + i`` (18570 + i) and sends to ``gcs_remote_port`` (14550). Each
link replies to whoever last contacted it with a valid (and, with signing, well
signed) MAVLink frame, as PX4 does, so MAVSDK's ``udpin://:14540`` and a client
that connects from any port both work. (PX4 caps the API remote port at 14549
beyond instance 9; this product keeps 14540 + i so every companion has its own
port. ``check_fleet_ports`` tells when a fleet's ports collide.)

Nothing received can raise out of ``poll``: garbage, bad CRC, truncated frames,
unknown ids, MAVLink 1 (accepted while signing is off), NaN fields, exceptions in
the firmware; each case is counted in ``counters`` (keys: ``Count``).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import socket
from collections import Counter as _Counter
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.firmware.api import Firmware, Persona, Severity
from sitl_sim.mavlink.counters import Count
from sitl_sim.mavlink.framing import FrameEncoder
from sitl_sim.mavlink.handlers import ClientInfo, MessageHandlers
from sitl_sim.mavlink.receive import decode_datagram, decode_set_attitude_target
from sitl_sim.mavlink.signing import SigningConfig, SigningState, Verdict
from sitl_sim.mavlink.streams import (
    GCS_PROFILES,
    HEARTBEAT_ONLY_RATES_HZ,
    PX4_ONBOARD_RATES_HZ,
    GcsProfile,
    StreamSchedule,
)
from sitl_sim.mavlink.telemetry import (
    MAV_COMP_ID_AUTOPILOT1,
    Built,
    TelemetryEncoder,
    TelemetrySnapshot,
)
from sitl_sim.mavlink.telemetry_frames import TelemetryFrames
from sitl_sim.mavlink.tlog import TlogWriter
from uavcore.geo import GeoPoint

log = logging.getLogger(__name__)

MAX_DATAGRAM_BYTES = 1400
"""Outgoing frames are packed into datagrams of at most this size (one larger frame alone)."""
MAX_DATAGRAMS_PER_POLL = 2000
"""Per link and poll call: bounds the time one poll can take under a flood."""
PARAM_BURST = 50
"""PARAM_VALUE messages sent per link per poll/publish call while a list is streaming."""
STATUSTEXT_LEN = 50
SOCKET_BUFFER_BYTES = 1 << 20


class LinkKind(IntEnum):
    """The two links of a vehicle; the value is the signing link_id."""

    API = 0
    GCS = 1


class PortInUseError(OSError):
    """A UDP port the endpoint must bind is taken (another SITL, PX4, a client)."""

    def __init__(self, port: int, host: str, vehicle_index: int, link: str) -> None:
        self.port = port
        self.host = host
        self.vehicle_index = vehicle_index
        self.link = link
        super().__init__(
            errno.EADDRINUSE,
            f"UDP port {host}:{port} ({link} link of vehicle {vehicle_index}, "
            f"sysid {vehicle_index + 1}) is already in use",
        )

    def __str__(self) -> str:
        return str(self.args[1])


@dataclass(frozen=True)
class PortPlan:
    """Port scheme (PX4 SITL defaults). All ports are UDP.

    Attributes:
        api_local_base: API link binds this + i.
        api_remote_base: API link sends to this + i (until a client contacts it).
        gcs_local_base: GCS link binds this + i.
        gcs_remote_port: GCS link sends here (shared by all vehicles).
        bind_host: address the links bind.
        remote_host: address the links send to by default.
        gcs_link: False for no GCS link (API link only).
    """

    api_local_base: int = 14580
    api_remote_base: int = 14540
    gcs_local_base: int = 18570
    gcs_remote_port: int = 14550
    bind_host: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"
    gcs_link: bool = True

    def api_local(self, i: int) -> int:
        return self.api_local_base + i

    def api_remote(self, i: int) -> int:
        return self.api_remote_base + i

    def gcs_local(self, i: int) -> int:
        return self.gcs_local_base + i


def check_fleet_ports(n_vehicles: int, plan: PortPlan) -> None:
    """Raise ValueError if, for ``n_vehicles``, any two links' ports collide.

    Checks local ports against each other, against every default destination, and
    that all ports are within 1..65535 (e.g. 14540 + i reaches 14550 at i = 10).
    """
    local: dict[int, str] = {}
    remote: dict[int, str] = {}
    for i in range(n_vehicles):
        ports = [(plan.api_local(i), f"vehicle {i} API local")]
        if plan.gcs_link:
            ports.append((plan.gcs_local(i), f"vehicle {i} GCS local"))
        for p, what in ports:
            if p in local:
                raise ValueError(f"port {p}: {what} collides with {local[p]}")
            local[p] = what
        remote.setdefault(plan.api_remote(i), f"vehicle {i} API remote")
    if plan.gcs_link:
        remote.setdefault(plan.gcs_remote_port, "GCS remote")
    for p, what in list(local.items()) + list(remote.items()):
        if not 1 <= p <= 65535:
            raise ValueError(f"port {p} ({what}) out of range")
    for p, what in remote.items():
        if p in local:
            raise ValueError(f"port {p}: {what} is also {local[p]}")
    api_remotes = [plan.api_remote(i) for i in range(n_vehicles)]
    if plan.gcs_link and plan.gcs_remote_port in api_remotes:
        i = api_remotes.index(plan.gcs_remote_port)
        raise ValueError(f"port {plan.gcs_remote_port}: vehicle {i} API remote is the GCS port")


class Link:
    """One UDP socket with its encoders, parser, peer, stream schedule and queues."""

    def __init__(
        self,
        kind: LinkKind,
        sock: socket.socket,
        default_peer: tuple[str, int],
        sysid: int,
        rates_hz: dict[int, float],
    ) -> None:
        self.kind = kind
        self.name = kind.name.lower()
        self.sock = sock
        self.local_port: int = sock.getsockname()[1]
        self.default_peer = default_peer
        self.peer = default_peer
        self.encoder = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=MAV_COMP_ID_AUTOPILOT1)
        """pymavlink's: holds the sequence number and the signing state; signs frames"""
        self.framer = FrameEncoder(sysid, MAV_COMP_ID_AUTOPILOT1)
        """encodes the unsigned frames"""
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.streams = StreamSchedule(rates_hz)
        self.param_queue: deque[int] = deque()
        self.tx_frames: list[bytes] = []
        """frames queued for the next datagram"""
        self.tx_bytes = 0
        """their total size [bytes]"""
        self.rx_messages = 0
        self.tx_messages = 0

    def reset_parser(self) -> None:
        """Forget partial input (each UDP datagram is parsed on its own)."""
        p = self.parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink2.HEADER_LEN_V1 + 2
        p.have_prefix_error = False


class VehicleEndpoint:
    """The MAVLink face of one simulated vehicle (PX4 or ArduPilot persona).

    Args:
        index: vehicle index i (0-based); selects the ports.
        persona: which autopilot to impersonate.
        firmware: the emulated firmware (``sitl_sim.firmware.api.Firmware``).
        home: (lat_deg, lon_deg, alt_m AMSL) or a GeoPoint; GLOBAL_POSITION_INT origin.
        sysid: MAVLink system id; default i + 1.
        ports: the port scheme (defaults: PX4 SITL's).
        signing: a SigningConfig (or a key file path) to sign and verify; None = off.
        tlog_path: write every frame sent and received here; None = no log.
        gcs_profile: default rates of the GCS link.

    Raises:
        PortInUseError: a port is taken (both sockets are closed first).
        OSError: another socket error (bad bind address).
    """

    def __init__(
        self,
        index: int,
        persona: Persona,
        firmware: Firmware,
        home: GeoPoint | tuple[float, float, float],
        *,
        sysid: int | None = None,
        ports: PortPlan | None = None,
        signing: SigningConfig | str | Path | None = None,
        tlog_path: str | Path | None = None,
        gcs_profile: GcsProfile = GcsProfile.PX4_SITL,
    ) -> None:
        self.index = index
        self.sysid = index + 1 if sysid is None else sysid
        if not 1 <= self.sysid <= 255:
            raise ValueError(f"sysid must be 1..255, got {self.sysid} (vehicle {index})")
        self.persona = Persona(persona)
        self.firmware = firmware
        self.before_command: Callable[[], None] | None = None
        """called before a command goes to the firmware (the server gives a firmware
        stepped only now and then its state now: sitl_sim/server.py)"""
        self.home = home if isinstance(home, GeoPoint) else GeoPoint(*map(float, home))
        self.ports = ports if ports is not None else PortPlan()
        self.gcs_profile = gcs_profile
        self._counters: _Counter[str] = _Counter()
        self.clients: dict[tuple[int, int], ClientInfo] = {}
        """(sysid, compid) -> last HEARTBEAT heard from that client"""
        self.last_setpoint_time_boot_ms: int | None = None
        """time_boot_ms of the newest SET_ATTITUDE_TARGET for us (lockstep) [ms]"""
        self.client_powered_off = False
        """the API link's last client HEARTBEAT said MAV_STATE_POWEROFF (a companion that
        ends says so: lockstep stops waiting for it at once)"""
        self.last_setpoint_wall_s: float | None = None
        """time.monotonic() when it arrived [s]"""
        self.last_setpoint_now_s: float | None = None
        """simulated time when it arrived [s]"""

        if isinstance(signing, str | Path):
            signing = SigningConfig.from_file(signing)
        self.signing = SigningState(signing)
        self.telemetry = TelemetryEncoder(self.sysid, self.persona, firmware, self.home)
        self._frames = TelemetryFrames(self.telemetry, self.sysid, MAV_COMP_ID_AUTOPILOT1)

        plan = self.ports
        self.links: list[Link] = []
        try:
            api_sock = self._bind(plan.bind_host, plan.api_local(index), "API")
            self.links.append(
                Link(
                    LinkKind.API,
                    api_sock,
                    (plan.remote_host, plan.api_remote(index)),
                    self.sysid,
                    self._default_rates(LinkKind.API),
                )
            )
            if plan.gcs_link:
                gcs_sock = self._bind(plan.bind_host, plan.gcs_local(index), "GCS")
                self.links.append(
                    Link(
                        LinkKind.GCS,
                        gcs_sock,
                        (plan.remote_host, plan.gcs_remote_port),
                        self.sysid,
                        self._default_rates(LinkKind.GCS),
                    )
                )
        except BaseException:
            for link in self.links:
                link.sock.close()
            raise
        for link in self.links:
            self.signing.attach(link.encoder, int(link.kind))
        self.tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        self.handlers = MessageHandlers(self)
        self._closed = False

    # --- construction helpers ---------------------------------------------------------

    def _bind(self, host: str, port: int, link: str) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
            for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
                with contextlib.suppress(OSError):
                    sock.setsockopt(socket.SOL_SOCKET, opt, SOCKET_BUFFER_BYTES)
            sock.bind((host, port))
            sock.setblocking(False)
        except OSError as e:
            sock.close()
            if e.errno == errno.EADDRINUSE:
                raise PortInUseError(port, host, self.index, link) from e
            raise
        return sock

    def _default_rates(self, kind: LinkKind) -> dict[int, float]:
        if self.persona == Persona.ARDUPILOT and not self._streams_by_default():
            return dict(HEARTBEAT_ONLY_RATES_HZ)
        if kind == LinkKind.API:
            return dict(PX4_ONBOARD_RATES_HZ)
        return dict(GCS_PROFILES[self.gcs_profile])

    def _streams_by_default(self) -> bool:
        try:
            return bool(self.firmware.streams_by_default())
        except Exception:
            log.exception("firmware.streams_by_default() failed; assuming False")
            return False

    # --- public API -------------------------------------------------------------------

    @property
    def counters(self) -> dict[str, int]:
        """A copy of the drop/reject/traffic counters (keys: ``Count``)."""
        return dict(self._counters)

    def count(self, key: Count, n: int = 1) -> None:
        """Increment counter ``key`` (used by the handlers)."""
        self._counters[key] += n

    def sockets(self) -> tuple[socket.socket, ...]:
        """The links' sockets (API first), for select()."""
        return tuple(link.sock for link in self.links)

    def link(self, kind: LinkKind) -> Link | None:
        """The link of ``kind`` (None when there is no GCS link)."""
        for link in self.links:
            if link.kind == kind:
                return link
        return None

    def poll(self, now_s: float) -> int:
        """Read and handle every pending datagram on both links; returns messages dispatched."""
        if self._closed:
            return 0
        handled = 0
        for link in self.links:
            handled += self._poll_link(link, now_s)
        # Queued PARAM_VALUEs go out in publish(), once per frame: how often poll() is
        # called depends on wall timing (lockstep waits), so draining them here would
        # make the outgoing stream, and the tlog, depend on it. Replies go out now.
        self.flush()
        return handled

    def publish(
        self,
        now_s: float,
        snap: TelemetrySnapshot | Callable[[], TelemetrySnapshot],
        flush: bool = True,
    ) -> int:
        """Send the streams due at ``now_s`` [s] on each link; returns messages sent.

        ``flush=False`` leaves them queued for a later ``flush`` (or ``poll``): lockstep
        sends a whole tick's telemetry, every frame's messages with their own stamps, in
        one datagram per link at the tick's end, when the participants read it anyway.

        ``snap`` is the vehicle's snapshot at ``now_s``, or a zero-argument callable
        returning it: called at most once, when some stream is due on some link (most
        frames have nothing due, and a snapshot costs the server a few copies) or, if
        nothing was due, when a request (REQUEST_MESSAGE) handled before the next
        ``publish`` needs it; so it must give the state as of ``now_s`` until then.
        """
        if self._closed:
            return 0
        links = self.links
        dues = [link.streams.due(now_s) for link in links]
        sent = 0
        if any(dues):
            self.telemetry.begin(now_s, snap() if callable(snap) else snap)
            self._frames.begin()
            for link, due in zip(links, dues, strict=True):
                if due:
                    if link.encoder.signing.sign_outgoing:
                        sent += self._send_signed(link, due, now_s)
                    else:
                        sent += self._send_unsigned(link, due, now_s)
                if link.param_queue:
                    sent += self._drain_params(link, now_s)
        else:
            self.telemetry.hold(snap)
            for link in links:
                if link.param_queue:
                    sent += self._drain_params(link, now_s)
        if flush:
            self.flush()
        return sent

    def send_statustext(self, severity: Severity | int, text: str, now_s: float) -> None:
        """Queue a STATUSTEXT on every link (see ``send``); over 50 bytes: chunks (id, seq)."""
        raw = text.encode("utf-8", errors="replace")
        chunks = [raw[i : i + STATUSTEXT_LEN] for i in range(0, max(len(raw), 1), STATUSTEXT_LEN)]
        if len(chunks) > 1 and len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # terminates a text that fills its last chunk exactly
        self._statustext_id = (getattr(self, "_statustext_id", 0) % 65535) + 1
        text_id = 0 if len(chunks) == 1 else self._statustext_id
        for seq, chunk in enumerate(chunks[:256]):
            msg = mavlink2.MAVLink_statustext_message(int(severity) & 0xFF, chunk, text_id, seq)
            for link in self.links:
                self.send(link, msg, now_s)

    def send(self, link: Link, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        """Encode (and sign) ``msg`` for ``link``, log it, queue it for the link's peer.

        The queue goes out at the end of the current ``poll`` or ``publish``, or at the
        next one, ``flush`` or ``close`` when called outside them.
        """
        enc = link.encoder
        try:
            signed = enc.signing.sign_outgoing
            frame = msg.pack(enc) if signed else link.framer.frame(msg, enc.seq)
        except Exception:
            log.exception("cannot pack %s", msg.get_type())
            self.count(Count.HANDLER_ERROR)
            return
        self._queue(link, frame, now_s)

    def _send_built(self, link: Link, built: Built, now_s: float) -> bool:
        """``send`` of the telemetry message ``built`` (class, constructor arguments).

        Unsigned, framed from the arguments; signed, packed by pymavlink from the object.
        Returns False (counted) when it cannot be packed.
        """
        enc = link.encoder
        try:
            if enc.signing.sign_outgoing:
                frame = built[0](*built[1]).pack(enc)
            else:
                frame = link.framer.frame_args(built[0], built[1], enc.seq)
        except Exception:
            log.exception("cannot pack %s", built[0].msgname)
            self.count(Count.HANDLER_ERROR)
            return False
        self._queue(link, frame, now_s)
        return True

    def _send_signed(self, link: Link, due: list[int], now_s: float) -> int:
        """Build, sign (pymavlink), log and queue the telemetry ``due`` on ``link``."""
        sent = 0
        for msgid in due:
            try:
                built = self.telemetry.build_args(msgid)
            except Exception:
                log.exception("building message %d failed", msgid)
                self.count(Count.HANDLER_ERROR)
                continue
            if built is not None and self._send_built(link, built, now_s):
                sent += 1
        return sent

    def _send_unsigned(self, link: Link, due: list[int], now_s: float) -> int:
        """Frame, log and queue the telemetry ``due`` on the unsigned ``link``; returns how many.

        ``_send_built`` of each message, from the frame parts the links share
        (``TelemetryFrames``), the tlog records of the call written in one go.
        """
        enc = link.encoder
        frames, enc.seq, failed = self._frames.frames(due, enc.seq)
        if failed:
            self.count(Count.HANDLER_ERROR, failed)
        if not frames:
            return 0
        if self.tlog is not None:
            self.tlog.write_frames(now_s, frames)
        size = sum(map(len, frames))
        if link.tx_bytes + size <= MAX_DATAGRAM_BYTES:  # all fit in the datagram being filled
            link.tx_frames += frames
            link.tx_bytes += size
        else:
            for frame in frames:  # as _queue
                n = len(frame)
                if link.tx_bytes + n > MAX_DATAGRAM_BYTES:
                    self._flush_link(link)
                link.tx_frames.append(frame)
                link.tx_bytes += n
        return len(frames)

    def _queue(self, link: Link, frame: bytes, now_s: float) -> None:
        """Log ``frame`` (the next of ``link``'s sequence) and queue it for the peer."""
        enc = link.encoder
        enc.seq = (enc.seq + 1) % 256
        if self.tlog is not None:
            self.tlog.write(now_s, frame)
        if link.tx_bytes + len(frame) > MAX_DATAGRAM_BYTES:
            self._flush_link(link)
        link.tx_frames.append(frame)
        link.tx_bytes += len(frame)

    def flush(self) -> None:
        """Send every link's queued frames now (one datagram per link, or a few)."""
        for link in self.links:
            if link.tx_frames:
                self._flush_link(link)

    def close(self) -> None:
        """Close both sockets and the tlog (idempotent)."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        for link in self.links:
            link.sock.close()
        if self.tlog is not None:
            self.tlog.close()

    def __enter__(self) -> VehicleEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _flush_link(self, link: Link) -> None:
        frames = link.tx_frames
        if not frames:
            return
        n = len(frames)
        data = frames[0] if n == 1 else b"".join(frames)
        frames.clear()
        link.tx_bytes = 0
        try:
            link.sock.sendto(data, link.peer)
        except OSError:
            self._counters[Count.SEND_ERROR] += n
        else:
            link.tx_messages += n
            self._counters[Count.TX_MESSAGES] += n

    # --- receive path -------------------------------------------------------------------

    def _poll_link(self, link: Link, now_s: float) -> int:
        handled = 0
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = link.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except ConnectionRefusedError:
                continue  # ICMP port unreachable from an earlier send: not an input
            except OSError:
                self.count(Count.RECV_ERROR)
                break
            self._counters[Count.RX_DATAGRAMS] += 1
            handled += self._handle_datagram(link, data, addr, now_s)
        return handled

    def _handle_datagram(self, link: Link, data: bytes, addr: tuple[str, int], now_s: float) -> int:
        # the lockstep set-point, one clean unsigned frame, signing off, not our own echo:
        # what the general path below does with it, without building a message object
        fields = decode_set_attitude_target(data) if self.signing.key is None else None
        if fields is not None and (data[5] != self.sysid or data[6] != MAV_COMP_ID_AUTOPILOT1):
            if addr != link.peer:
                self._flush_link(link)  # what was queued goes to whom it was for
                link.peer = addr
            link.rx_messages += 1
            self._counters[Count.RX_MESSAGES] += 1
            if self.tlog is not None:
                self.tlog.write(now_s, data)
            try:
                self.handlers.set_attitude_target_fields(link, fields, now_s)
            except Exception:
                log.exception("handling %s failed", "SET_ATTITUDE_TARGET")
                self.count(Count.HANDLER_ERROR)
            return 1
        # clean unsigned hot frames (the lockstep traffic) skip pymavlink's byte-wise parser
        msgs = decode_datagram(data)
        if msgs is None:
            link.reset_parser()
            try:
                msgs = link.parser.parse_buffer(data) or []
            except Exception:
                self.count(Count.BAD_FRAME)
                return 0
            if link.parser.buf_len() > 0:
                self.count(Count.TRUNCATED)
        handled = 0
        for msg in msgs:
            if self._accept(link, msg):
                if addr != link.peer:
                    self._flush_link(link)  # what was queued goes to whom it was for
                    link.peer = addr
                link.rx_messages += 1
                self._counters[Count.RX_MESSAGES] += 1
                if self.tlog is not None:
                    self.tlog.write(now_s, msg.get_msgbuf())
                try:
                    self.handlers.dispatch(link, msg, now_s)
                except Exception:
                    log.exception("handling %s failed", msg.get_type())
                    self.count(Count.HANDLER_ERROR)
                handled += 1
        return handled

    def _accept(self, link: Link, msg: mavlink2.MAVLink_message) -> bool:
        """Classify one parsed item; True if it is a message to dispatch."""
        msg_id = msg.get_msgId()
        if msg_id == mavlink2.MAVLINK_MSG_ID_BAD_DATA:
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                self.count(Count.BAD_CRC)
            elif "prefix" in reason:
                self.count(Count.BAD_PREFIX)
            elif "signature" in reason:
                self.count(Count.BAD_SIGNATURE)
            else:
                self.count(Count.BAD_FRAME)
            return False
        if msg_id == mavlink2.MAVLINK_MSG_ID_UNKNOWN or msg_id < 0:
            self.count(Count.UNKNOWN_ID)
            return False
        frame = msg.get_msgbuf()
        if frame[:1] == b"\xfe":
            self.count(Count.MAVLINK1)
        src_sys = msg.get_srcSystem()
        src_comp = msg.get_srcComponent()
        verdict = self.signing.check(frame, msg_id, src_sys, src_comp)
        if verdict is not Verdict.OFF:
            if not verdict.accepted:
                self.count(Count(verdict.value))
                return False
            if verdict is Verdict.UNSIGNED_ALLOWED:
                self.count(Count.UNSIGNED_ALLOWED)
        if src_sys == self.sysid and src_comp == MAV_COMP_ID_AUTOPILOT1:
            self.count(Count.OWN_ECHO)
            return False
        return True

    def _drain_params(self, link: Link, now_s: float) -> int:
        q = link.param_queue
        if not q:
            return 0
        sent = 0
        while q and sent < PARAM_BURST:
            index = q.popleft()
            if self.handlers.send_param_by_index(link, index, now_s):
                sent += 1
        return sent
