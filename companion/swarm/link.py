"""The swarm link: UDP between companions, standard MAVLink 2 messages, no central process.

See :mod:`companion.swarm` (and docs/swarm.md) for the wire format. This module is the
I/O: one UDP socket bound to our ``publish`` address; every publish goes to each peer
address as one datagram; every datagram received is parsed, signature-checked,
filtered and assembled into samples (:mod:`companion.swarm.assembly`) kept per peer
(:mod:`companion.swarm.peers`).

Filters, each counted in :attr:`SwarmLink.counters`:

- ``rx_bad``: undecodable input (garbage, bad CRC, truncated, unknown ids), and messages
  whose values are non-finite or out of range (the sample of that time is not built);
- ``rx_bad_signature``: with a key, frames unsigned, wrongly signed, replayed or of a
  stale new stream (also split into ``sig_unsigned``, ``sig_bad_signature``,
  ``sig_replay``, ``sig_stale``);
- ``rx_unknown_sender``: state messages from an address that is not one of ``peers``
  (each member sends from its bound publish socket, so its source address is its
  publish address);
- ``rx_own_sysid``: state messages claiming our own sysid;
- ``rx_ignored``: other messages, other components than ours, other NAMED_VALUE names;
- ``rx_incomplete``: a GLOBAL_POSITION_INT without the other parts of its sample;
- ``rx_other_target``: commands for another system or component.

Commands (COMMAND_LONG) are accepted from any address: signing protects them when it is
on. Nothing received can raise out of :meth:`SwarmLink.poll`.
"""

from __future__ import annotations

import contextlib
import errno
import select
import socket
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from companion.config import parse_host_port
from companion.swarm.assembly import IncompleteSampleError, SampleAssembler
from companion.swarm.datagram import PublishDatagram, parse_publish
from companion.swarm.framing import (
    Address,
    DecodedFrames,
    Decoder,
    Encoder,
    Received,
    sort_by_verdict,
    state_frames,
)
from companion.swarm.messages import (  # noqa: F401 (MAV_RESULT_* re-exported for callers)
    MAV_CMD_USER_1,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
    NAME_FM_SHAPE,
    NAME_FM_SPACING,
    NAME_FM_STATUS,
    NAME_MISSION_T,
    heartbeat_payload,
    reply_messages,
    state_payloads,
)
from companion.swarm.packets import (
    ATTITUDE,
    GLOBAL_POSITION_INT,
    HEARTBEAT,
    NAMED_VALUE_FLOAT,
    NAMED_VALUE_INT,
)
from companion.swarm.peers import PeerTable
from companion.swarm.sample import ShapeCommand, SwarmSample, shape_params_error
from companion.swarm.tlog import TlogFile
from companion.swarm.wire import GlobalPositionFields
from uavcore.geo import NedFrame
from uavcore.signing import is_signed, signature_timestamp

HEARTBEAT_PERIOD_S = 1.0
"""HEARTBEAT period [s, monotonic wall clock]."""
MAX_DATAGRAMS_PER_POLL = 1000
"""Bounds the time one poll can take under a flood."""
MAX_QUEUED_COMMANDS = 32
"""Commands kept until :meth:`SwarmLink.take_commands` (older ones are dropped)."""
SOCKET_BUFFER_BYTES = 1 << 20

COUNTERS = (
    "rx_samples",
    "rx_messages",
    "rx_bad",
    "rx_unknown_sender",
    "rx_own_sysid",
    "rx_bad_signature",
    "sig_unsigned",
    "sig_bad_signature",
    "sig_replay",
    "sig_stale",
    "rx_ignored",
    "rx_incomplete",
    "rx_other_target",
    "rx_errors",
    "tx_messages",
    "tx_errors",
    "commands",
    "commands_denied",
    "commands_unsupported",
    "commands_dropped",
)
"""Keys of :attr:`SwarmLink.counters` (see the module doc)."""

_ATTITUDE_ID = ATTITUDE.msgid
_GLOBAL_POSITION_INT_ID = GLOBAL_POSITION_INT.msgid
_HEARTBEAT_ID = HEARTBEAT.msgid
_NAMED_VALUE_FLOAT_ID = NAMED_VALUE_FLOAT.msgid
_NAMED_VALUE_INT_ID = NAMED_VALUE_INT.msgid


def resolve_address(text: str) -> Address:
    """``HOST:PORT`` -> (IPv4 address, port) as ``recvfrom`` reports it; ValueError if bad."""
    host, port = parse_host_port(text)
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise ValueError(f"cannot resolve {text!r}: {exc}") from None
    ip, p = infos[0][4][:2]
    return str(ip), int(p)


class SwarmLink:
    """One member's end of the swarm link (see the module docstring).

    Args:
        publish: our ``HOST:PORT``; the socket binds it and sends from it.
        peers: the other members' ``HOST:PORT`` (their publish addresses).
        sysid: our system id (the vehicle's), 1..255.
        frame: the mission frame (NED about the mission origin) for positions.
        compid: our component id (191, MAV_COMP_ID_ONBOARD_COMPUTER); states are
            accepted from peers' components with the same id.
        signing_key: 32-byte MAVLink 2 signing key (sign everything, accept only frames
            signed with it), or None.
        history: samples kept per peer.
        tlog_path: write every frame sent and received (after the signature check) here.
        log: receives one-line notes (link opened, new peer, commands), or None.
    """

    def __init__(
        self,
        publish: str,
        peers: Sequence[str],
        sysid: int,
        frame: NedFrame,
        *,
        compid: int = MAV_COMP_ID_ONBOARD_COMPUTER,
        signing_key: bytes | None = None,
        history: int = 8,
        tlog_path: Path | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be 1..255, got {sysid}")
        self.publish_address = publish
        self.peer_addresses = tuple(peers)
        self.sysid = sysid
        self.compid = compid
        self.frame = frame
        self.tlog_path = tlog_path
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self._log = log
        self._encoder = Encoder(sysid, compid, signing_key)
        self._decoder = Decoder(signing_key)
        self._assembler = SampleAssembler(frame)
        self._peers = PeerTable(history)
        self._commands: list[ShapeCommand] = []
        self._sock: socket.socket | None = None
        self._peer_set: frozenset[Address] = frozenset()
        self._peer_list: tuple[Address, ...] = ()
        self._tlog: TlogFile | None = None
        self._last_heartbeat_s: float | None = None
        self._address_of: dict[int, Address] = {}
        """each peer's source address by sysid (its last sample's): where to skip it"""
        self._skip_key: frozenset[int] | None = None
        self._skip_addresses: tuple[Address, ...] = ()
        self._parse_publish: Callable[[bytes], PublishDatagram | None] = parse_publish
        """The receive fast path's parser (a test sets one that always says None)."""

    # --- lifetime ---------------------------------------------------------------------

    def open(self) -> None:
        """Bind the publish socket and resolve the peers; ConnectionError says why not."""
        if self._sock is not None:
            return
        try:
            bind = resolve_address(self.publish_address)
            peer_list = tuple(resolve_address(p) for p in self.peer_addresses)
        except ValueError as exc:
            raise ConnectionError(f"swarm link: {exc}") from None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(bind)
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                why = "address in use (another companion or program has this port)"
            elif exc.errno == errno.EADDRNOTAVAIL:
                why = "address not available on this machine"
            else:
                why = exc.strerror or str(exc)
            raise ConnectionError(
                f"swarm link: cannot bind {self.publish_address}: {why}"
            ) from None
        sock.setblocking(False)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER_BYTES)
        self._sock = sock
        self._peer_list = peer_list
        self._peer_set = frozenset(peer_list)
        if self.tlog_path is not None:
            self._tlog = TlogFile(self.tlog_path)
        self._note(
            f"swarm link: sysid {self.sysid} on {self.publish_address} -> "
            f"{len(peer_list)} peer(s), {'signed' if self._encoder.signing else 'unsigned'}"
        )

    def close(self) -> None:
        """Close the socket and the tlog (idempotent)."""
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def __enter__(self) -> SwarmLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def bound_address(self) -> Address | None:
        """The (host, port) the socket is bound to, None when closed."""
        if self._sock is None:
            return None
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def _note(self, line: str) -> None:
        if self._log is not None:
            self._log(line)

    # --- sending ----------------------------------------------------------------------

    def _require_socket(self) -> socket.socket:
        if self._sock is None:
            raise ConnectionError("swarm link: not open")
        return self._sock

    def _send(self, frames: list[bytes], addresses: Sequence[Address]) -> None:
        """One datagram of ``frames`` to each address (built once), then the tlog."""
        sock = self._require_socket()
        datagram = b"".join(frames)
        sendto = sock.sendto
        errors = 0
        for addr in addresses:
            try:
                sendto(datagram, addr)
            except OSError:  # no route, ICMP refused, buffer full: the next publish retries
                errors += 1
        c = self.counters
        c["tx_errors"] += errors
        c["tx_messages"] += len(frames) * (len(addresses) - errors)
        if self._tlog is not None:
            self._tlog.write_frames(frames)

    def publish(
        self, s: SwarmSample, skip: frozenset[int] = frozenset(), heartbeat: bool = True
    ) -> None:
        """Send our state to every peer (see the wire format); HEARTBEAT at 1 Hz.

        ``skip``: sysids not to send this one to (far peers between their periods'
        boundaries, companion.formation.far_peers); a sysid not heard yet has no known
        address and is sent to. ``heartbeat=False`` holds a due HEARTBEAT back for the
        next publish that allows it (one that goes to every peer).

        The frames carry our sysid; ``s.sysid`` must be ours or 0. Raises ValueError if it
        is another's and ConnectionError if the link is not open; network errors are
        counted (``tx_errors``), not raised. The tlog gets the frames once.
        """
        if s.sysid not in (0, self.sysid):
            raise ValueError(f"publish: sample of sysid {s.sysid}, link is sysid {self.sysid}")
        self._require_socket()
        payloads = state_payloads(s, self.frame)
        now = time.monotonic()
        if heartbeat and (
            self._last_heartbeat_s is None or now - self._last_heartbeat_s >= HEARTBEAT_PERIOD_S
        ):
            self._last_heartbeat_s = now
            payloads.insert(0, (HEARTBEAT, heartbeat_payload(s)))
        addresses = self._peer_list
        if skip:
            if skip is not self._skip_key:  # the same set object for a whole period
                drop = {self._address_of[i] for i in skip if i in self._address_of}
                self._skip_key = skip
                self._skip_addresses = tuple(a for a in addresses if a not in drop)
            addresses = self._skip_addresses
        self._send(self._encoder.pack_payloads(payloads), addresses)

    def answer(self, cmd: ShapeCommand, result: int, text: str = "") -> None:
        """COMMAND_ACK (MAV_CMD_USER_1, ``result`` a MAV_RESULT) to the command's sender.

        With ``text``, a STATUSTEXT (at most 50 characters; INFO when accepted, else
        WARNING) goes first, so the sender has it when the ACK arrives.
        """
        self._reply(cmd.address, cmd.sender_sysid, cmd.sender_compid, MAV_CMD_USER_1, result, text)

    def _reply(
        self, addr: Address, sysid: int, compid: int, command: int, result: int, text: str = ""
    ) -> None:
        frames = [
            self._encoder.pack(m) for m in reply_messages(sysid, compid, command, result, text)
        ]
        self._send(frames, (addr,))

    # --- receiving --------------------------------------------------------------------

    def poll(self, now_wall_s: float | None = None) -> int:
        """Drain the socket without blocking; the number of complete samples received.

        ``now_wall_s`` is the receipt time stored in the samples (default
        ``time.monotonic()``) [s].
        """
        sock = self._sock
        if sock is None:
            return 0
        now = time.monotonic() if now_wall_s is None else now_wall_s
        n = 0
        recvfrom = sock.recvfrom
        on_datagram = self._on_datagram
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue  # ICMP unreachable from an earlier send: not input
            except OSError:
                self.counters["rx_errors"] += 1
                break
            n += on_datagram(data, addr, now)  # an AF_INET address is (str, int) already
        return n

    def wait(self, timeout_s: float) -> None:
        """Block up to ``timeout_s`` [s] for data, then :meth:`poll`."""
        sock = self._sock
        if sock is None:
            return
        with contextlib.suppress(OSError, ValueError):
            select.select([sock], [], [], max(0.0, timeout_s))
        self.poll()

    def _on_datagram(self, data: bytes, addr: Address, now: float) -> int:
        """One datagram: a whole publish of a peer takes :meth:`_on_publish`, the rest
        (and a publish that does not pass every check there) :meth:`_on_frames`."""
        p = self._parse_publish(data)
        if p is None:
            return self._on_frames(
                self._decoder.decode_frames(data, addr, self._encoder.timestamp()), addr, now
            )
        return self._on_publish(p, data, addr, now)

    def _on_publish(self, p: PublishDatagram, data: bytes, addr: Address, now: float) -> int:
        """A datagram that is exactly one publish: the sample built in one go, with the
        same effects as its frames one by one through :meth:`_on_frames` (signature
        checks, signing time, tlog, counters, stored parts, sample); any frame that those
        would reject or count otherwise sends the datagram there instead."""
        frames = p.frames(data)
        key = self._decoder.verifier.key
        verdicts = None
        accepted = True
        if key is not None:
            check = self._decoder.verifier.check
            now_ts = self._encoder.timestamp()
            sysid, compid = p.sysid, p.compid
            verdicts = [
                check(f, msgid, sysid, compid, now_ts)
                for f, msgid in zip(frames, p.msgids, strict=True)
            ]
            accepted = all(v.accepted for v in verdicts)
        sample = None
        if (
            accepted
            and addr in self._peer_set
            and p.sysid not in (0, self.sysid)
            and p.compid == self.compid
        ):
            sample = self._assembler.complete_publish(p.sysid, p, now)
        if sample is None:  # the frames one by one (their signatures are checked above)
            parsed = state_frames(data)
            assert parsed is not None  # a publish is whole state packets with good CRCs
            d = DecodedFrames(parsed) if verdicts is None else sort_by_verdict(parsed, verdicts)
            return self._on_frames(d, addr, now)
        encoder = self._encoder
        if encoder.signing:
            for f in frames:
                if is_signed(f):
                    encoder.advance(signature_timestamp(f))
        if self._tlog is not None:
            self._tlog.write_frames(frames)
        c = self.counters
        c["rx_messages"] += len(frames)
        if self._peers.add(sample):
            self._note(f"swarm link: heard sysid {p.sysid} from {addr[0]}:{addr[1]}")
        if self._address_of.get(p.sysid) != addr:
            self._address_of[p.sysid] = addr
            self._skip_key = None
        c["rx_samples"] += 1
        return 1

    def _on_frames(self, d: DecodedFrames, addr: Address, now: float) -> int:
        """The frames of one datagram, one by one (the general path)."""
        encoder = self._encoder
        c = self.counters
        c["rx_bad"] += d.bad
        for verdict in d.rejected:
            c["rx_bad_signature"] += 1
            c[f"sig_{verdict.value}"] = c.get(f"sig_{verdict.value}", 0) + 1
        signing = encoder.signing
        tlog = self._tlog
        n = 0
        for r in d.frames:
            frame = r.frame
            if signing and is_signed(frame):
                encoder.advance(signature_timestamp(frame))
            if tlog is not None:
                tlog.write(frame)
            c["rx_messages"] += 1
            try:
                if r.fields is not None:
                    n += self._on_state(r, addr, now)
                else:
                    self._on_other(r.message, addr)
            except Exception:  # a field of an unexpected type: bad input, never an exit
                c["rx_bad"] += 1
        return n

    def _on_other(self, msg: Any, addr: Address) -> None:
        """A message that is not a state message: a command, or ignored."""
        if msg.get_type() == "COMMAND_LONG":
            self._on_command(msg, addr)
        else:
            self.counters["rx_ignored"] += 1

    def _on_state(self, r: Received, addr: Address, now: float) -> int:
        """A state message (its fields in wire order, see companion.swarm.packets)."""
        c = self.counters
        if addr not in self._peer_set:
            c["rx_unknown_sender"] += 1
            return 0
        sysid = r.sysid
        if sysid == 0:  # not a valid sender
            c["rx_bad"] += 1
            return 0
        if sysid == self.sysid:
            c["rx_own_sysid"] += 1
            return 0
        if r.compid != self.compid:
            c["rx_ignored"] += 1
            return 0
        f = r.fields
        assert f is not None
        msgid = r.msgid
        asm = self._assembler
        try:
            if msgid == _GLOBAL_POSITION_INT_ID:
                return self._on_position(sysid, f, addr, now)
            if msgid == _ATTITUDE_ID:  # time_boot_ms, roll, pitch, yaw, _, _, yawspeed
                asm.on_attitude(sysid, f[0], f[1], f[2], f[3], f[6])
            elif msgid == _HEARTBEAT_ID:  # custom_mode, type, autopilot, base_mode, status
                asm.on_heartbeat(sysid, f[4])
            elif msgid == _NAMED_VALUE_FLOAT_ID:  # time_boot_ms, value, name
                if f[2] == NAME_MISSION_T:
                    asm.on_mission_t(sysid, f[0], f[1])
                elif f[2] == NAME_FM_SPACING:
                    asm.on_spacing(sysid, f[0], f[1])
                else:
                    c["rx_ignored"] += 1
            elif msgid == _NAMED_VALUE_INT_ID:
                if f[2] == NAME_FM_STATUS:
                    asm.on_status(sysid, f[0], f[1])
                elif f[2] == NAME_FM_SHAPE:
                    asm.on_shape(sysid, f[0], f[1])
                else:
                    c["rx_ignored"] += 1
        except ValueError:
            c["rx_bad"] += 1
        return 0

    def _on_position(self, sysid: int, f: tuple[Any, ...], addr: Address, now: float) -> int:
        """GLOBAL_POSITION_INT (time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz, hdg)."""
        try:
            sample = self._assembler.complete(sysid, GlobalPositionFields(*f), now)
        except IncompleteSampleError:
            self.counters["rx_incomplete"] += 1
            return 0
        if self._peers.add(sample):
            self._note(f"swarm link: heard sysid {sysid} from {addr[0]}:{addr[1]}")
        if self._address_of.get(sysid) != addr:
            self._address_of[sysid] = addr
            self._skip_key = None
        self.counters["rx_samples"] += 1
        return 1

    def _on_command(self, msg: Any, addr: Address) -> None:
        c = self.counters
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
            0,
            self.compid,
        ):
            c["rx_other_target"] += 1
            return
        sysid, compid = int(msg.get_srcSystem()), int(msg.get_srcComponent())
        command = int(msg.command)
        if command != MAV_CMD_USER_1:
            c["commands_unsupported"] += 1
            self._reply(addr, sysid, compid, command, MAV_RESULT_UNSUPPORTED)
            return
        p1, p2 = float(msg.param1), float(msg.param2)
        err = shape_params_error(p1, p2)
        if err is not None:
            c["commands_denied"] += 1
            self._reply(addr, sysid, compid, command, MAV_RESULT_DENIED, err)
            return
        cmd = ShapeCommand(int(p1), p2, sysid, compid, addr)
        if len(self._commands) >= MAX_QUEUED_COMMANDS:
            self._commands.pop(0)
            c["commands_dropped"] += 1
        self._commands.append(cmd)
        c["commands"] += 1
        spacing = "current spacing" if p2 == 0.0 else f"spacing {p2:g} m"
        self._note(
            f"swarm link: command formation '{cmd.shape}' ({spacing}) from sysid {sysid} "
            f"at {addr[0]}:{addr[1]}"
        )

    # --- state ------------------------------------------------------------------------

    def latest(self, sysid: int, before_stamp_ms: int | None = None) -> SwarmSample | None:
        """Newest sample of ``sysid``; with ``before_stamp_ms`` [ms], the newest older one."""
        return self._peers.latest(sysid, before_stamp_ms)

    def history(self, sysid: int) -> list[SwarmSample]:
        """The samples kept for ``sysid``, oldest first."""
        return self._peers.history(sysid)

    def age_s(self, sysid: int, now_wall_s: float | None = None) -> float | None:
        """Seconds since ``sysid``'s newest sample arrived (None if never heard) [s]."""
        now = time.monotonic() if now_wall_s is None else now_wall_s
        return self._peers.age_s(sysid, now)

    def newest(self) -> list[SwarmSample]:
        """The newest sample of every peer heard, in sysid order."""
        return self._peers.newest()

    def peer_ids(self) -> list[int]:
        """Sysids with at least one complete sample so far, sorted."""
        return self._peers.peer_ids()

    def take_commands(self) -> list[ShapeCommand]:
        """Reconfiguration commands received since the last call, oldest first."""
        out, self._commands = self._commands, []
        return out
