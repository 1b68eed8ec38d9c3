"""A minimal scripted lockstep client for ``sitl-sim --clock lockstep`` (tests and bench).

It follows the contract in ``sitl_sim/clock.py``:

- vehicle i's API link is a plain UDP socket bound to ``14540 + i + offset`` that
  sends to ``14580 + i + offset`` (``VehicleLink``); it speaks first (an idle
  set-point stamped 0 answers tick 0: the world does not start before);
- tick ``T`` is over when a message stamped ``time_boot_ms >= T`` arrives (the
  SITL publishes the telemetry due at ``T`` after the last frame of the tick, and
  ATTITUDE at 100 Hz is due at every multiple of 10 ms, so ``period_ms`` must be a
  multiple of 10 and of the SITL's attitude period, 4 ms by default: 20, 40, ...);
- the client answers tick ``T`` once, at once, with the script's commands and
  then one SET_ATTITUDE_TARGET stamped ``T`` (the newest telemetry time).

Determinism: datagrams are read one at a time and the answer goes out as soon as
the datagram holding the first message stamped ``T`` is read, so the telemetry a
script sees for tick ``T`` (``Tick.latest``: every message up to the end of that
datagram) is the same in every run: the SITL sends it in a fixed order on one
socket, each frame's telemetry (with that frame's STATUSTEXTs and PARAM_VALUEs) in
one datagram, split only above 1400 bytes. The client sends no HEARTBEAT (it would
be wall-timed) and reads no clock except for its bounded waits.

    links = [VehicleLink(sim.api_port(i), sim.api_port(i) + 40, sysid=i + 1) for i in ...]
    client = LockstepClient(links, script, period_ms=20)
    client.run(until_ms=10_000, wall_timeout_s=60)
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

API_LOCAL_BASE = 14580
API_REMOTE_BASE = 14540
MASK_ATTITUDE_THRUST = 7
"""type_mask: ignore the three body rates (attitude + thrust)"""
MASK_RATES_THRUST = 128
"""type_mask: ignore the attitude (body rates + thrust)"""


def quat_from_euler_deg(roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[float]:
    """Z-Y-X Euler angles [deg] -> quaternion w, x, y, z (as MAVSDK's set_attitude)."""
    r, p, y = (math.radians(v) / 2.0 for v in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


LEVEL_Q = [1.0, 0.0, 0.0, 0.0]


@dataclass(frozen=True)
class Setpoint:
    """One SET_ATTITUDE_TARGET (the time stamp and targets are filled in by the client)."""

    thrust: float = 0.0
    q: Sequence[float] = tuple(LEVEL_Q)
    type_mask: int = MASK_ATTITUDE_THRUST
    body_rates_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Answer:
    """What a script sends for one tick: commands first, then the set-point."""

    setpoint: Setpoint = field(default_factory=Setpoint)
    commands: tuple[tuple[int, tuple[float, ...]], ...] = ()
    """(command id, up to 7 params) sent as COMMAND_LONG to (sysid, 1)"""
    messages: tuple[mavlink2.MAVLink_message, ...] = ()
    """other messages, sent after the commands (e.g. PARAM_REQUEST_LIST)"""


@dataclass
class Tick:
    """What a script gets: the vehicle, the tick time and the newest message of each type."""

    vehicle: int
    time_ms: int
    latest: dict[str, mavlink2.MAVLink_message]


Script = Callable[[Tick], Answer]


class VehicleLink:
    """Vehicle i's API link as a plain UDP socket (the client speaks first).

    Args:
        listen_port: the port the SITL sends to (14540 + i + offset); bound here.
        sitl_port: the SITL's API port (14580 + i + offset).
        sysid: the vehicle's MAVLink system id (i + 1).
        key: a 32-byte signing key to sign our frames, or None.
    """

    def __init__(
        self,
        listen_port: int,
        sitl_port: int,
        sysid: int,
        *,
        host: str = "127.0.0.1",
        src_system: int = 255,
        src_component: int = 190,
        key: bytes | None = None,
    ) -> None:
        self.sysid = sysid
        self.peer = (host, sitl_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind((host, listen_port))
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
        self.rx_messages = 0
        self.tx_messages = 0

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.tx_messages += 1
        return bytes(frame)

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        self.sock.sendto(self.pack(msg), self.peer)

    def send_frames(self, frames: Sequence[bytes]) -> None:
        """Several packed frames in one datagram."""
        self.sock.sendto(b"".join(frames), self.peer)

    def command_msg(self, command: int, *params: float) -> mavlink2.MAVLink_message:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return self.mav.command_long_encode(self.sysid, 1, command, 0, *p)

    def command(self, command: int, *params: float) -> None:
        self.send(self.command_msg(command, *params))

    def setpoint_msg(self, time_boot_ms: int, sp: Setpoint) -> mavlink2.MAVLink_message:
        rr, pr, yr = sp.body_rates_rad_s
        return self.mav.set_attitude_target_encode(
            time_boot_ms, self.sysid, 1, sp.type_mask, list(sp.q), rr, pr, yr, sp.thrust
        )

    def setpoint(self, time_boot_ms: int, sp: Setpoint) -> None:
        self.send(self.setpoint_msg(time_boot_ms, sp))

    def read_one(self) -> list[mavlink2.MAVLink_message]:
        """The messages of one pending datagram ([] when none is pending)."""
        try:
            data = self.sock.recv(65535)
        except (BlockingIOError, ConnectionRefusedError):
            return []
        out = []
        for m in self.mav.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                out.append(m)
        self.rx_messages += len(out)
        return out

    def close(self) -> None:
        self.sock.close()


@dataclass
class VehicleState:
    """Per-vehicle bookkeeping of the client."""

    link: VehicleLink
    index: int
    next_tick_ms: int = 0
    newest_ms: int = -1
    answered_ms: int = -1
    latest: dict[str, mavlink2.MAVLink_message] = field(default_factory=dict)
    acks: list[mavlink2.MAVLink_message] = field(default_factory=list)
    texts: list[tuple[int, str]] = field(default_factory=list)
    """(newest time_boot_ms when received, text)"""
    heartbeats: list[tuple[int, mavlink2.MAVLink_message]] = field(default_factory=list)


class LockstepClient:
    """Answers every tick of every vehicle in one thread (one socket per vehicle).

    Args:
        links: one VehicleLink per vehicle (index = position in the list).
        script: called once per vehicle and tick; returns that tick's Answer.
        period_ms: the SITL's ``--lockstep-period-ms`` (a multiple of 20 by default).
        one_datagram: send a tick's answer (commands, messages, set-point) as one datagram
            instead of one datagram per message.
        gap_s: wall time to wait between the other messages and the set-point (a slow
            client, still within the contract); 0 by default.
    """

    def __init__(
        self,
        links: Sequence[VehicleLink],
        script: Script,
        period_ms: int = 20,
        *,
        one_datagram: bool = False,
        gap_s: float = 0.0,
    ) -> None:
        self.one_datagram = one_datagram
        self.gap_s = gap_s
        if period_ms <= 0 or period_ms % 10:
            raise ValueError("period_ms must be a positive multiple of 10 ms")
        self.period_ms = period_ms
        self.script = script
        self.vehicles = [VehicleState(link, i) for i, link in enumerate(links)]
        self._by_sock = {v.link.sock: v for v in self.vehicles}
        self.started = False

    # --- the loop ----------------------------------------------------------------------

    def _answer(self, v: VehicleState, t_ms: int) -> None:
        ans = self.script(Tick(v.index, t_ms, v.latest))
        link = v.link
        msgs = [link.command_msg(c, *p) for c, p in ans.commands] + list(ans.messages)
        sp = link.setpoint_msg(t_ms, ans.setpoint)
        if self.one_datagram:
            link.send_frames([link.pack(m) for m in [*msgs, sp]])
        else:
            for m in msgs:
                link.send(m)
            if msgs and self.gap_s > 0:
                time.sleep(self.gap_s)
            link.send(sp)
        v.answered_ms = t_ms
        v.next_tick_ms = (t_ms // self.period_ms + 1) * self.period_ms

    def _take(self, v: VehicleState, m: mavlink2.MAVLink_message) -> None:
        name = m.get_type()
        v.latest[name] = m
        stamp = getattr(m, "time_boot_ms", None)
        if stamp is not None:
            v.newest_ms = max(v.newest_ms, int(stamp))
        if name == "COMMAND_ACK":
            v.acks.append(m)
        elif name == "STATUSTEXT":
            v.texts.append((v.newest_ms, m.text))
        elif name == "HEARTBEAT":
            v.heartbeats.append((v.newest_ms, m))

    def start(self) -> None:
        """Answer tick 0 for every vehicle (the world waits for it)."""
        for v in self.vehicles:
            self._answer(v, 0)
        self.started = True

    def pump(
        self,
        wall_s: float,
        answer: bool = True,
        until_ms: int | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> bool:
        """Receive (and answer ticks if ``answer``) for at most ``wall_s`` of wall time.

        Returns True once every vehicle has answered ``until_ms``, or once ``stop()`` is
        true (checked after every datagram); False at the end of ``wall_s``.

        A tick whose telemetry an earlier call read without answering it (``answer``
        False, or beyond its ``until_ms``) is answered first: the world waits for that
        answer, so no further datagram would come to prompt it.
        """
        if answer and not self.started:
            self.start()
        if answer:
            for v in self.vehicles:
                if v.newest_ms >= v.next_tick_ms and (until_ms is None or v.answered_ms < until_ms):
                    self._answer(v, v.newest_ms)
        deadline = time.monotonic() + wall_s
        socks = list(self._by_sock)
        while True:
            if until_ms is not None and all(v.answered_ms >= until_ms for v in self.vehicles):
                return True
            if stop is not None and stop():
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            ready, _, _ = select.select(socks, [], [], min(remaining, 0.05))
            for s in ready:
                v = self._by_sock[s]
                while True:  # one datagram at a time: answer as soon as the tick is over
                    msgs = v.link.read_one()
                    if not msgs:
                        break
                    for m in msgs:
                        self._take(v, m)
                    if (
                        answer
                        and v.newest_ms >= v.next_tick_ms
                        and (until_ms is None or v.answered_ms < until_ms)
                    ):
                        self._answer(v, v.newest_ms)
                    if stop is not None and stop():
                        return True

    def run(self, until_ms: int, wall_timeout_s: float) -> bool:
        """Answer ticks until every vehicle answered ``until_ms``; False on the wall timeout."""
        return self.pump(wall_timeout_s, answer=True, until_ms=until_ms)

    # --- results -----------------------------------------------------------------------

    @property
    def rx_messages(self) -> int:
        return sum(v.link.rx_messages for v in self.vehicles)

    def close(self) -> None:
        for v in self.vehicles:
            v.link.close()


def links_for(offset: int, n_vehicles: int, key: bytes | None = None) -> list[VehicleLink]:
    """VehicleLinks for a SITL started with ``--port-offset offset`` and ``n_vehicles``."""
    return [
        VehicleLink(API_REMOTE_BASE + offset + i, API_LOCAL_BASE + offset + i, i + 1, key=key)
        for i in range(n_vehicles)
    ]


# --- a fixed flight script -------------------------------------------------------------------

CMD_ARM = 400
CMD_DO_SET_MODE = 176
PX4_OFFBOARD = (1.0, 6.0, 0.0)
HOVER_THRUST_GUESS = 0.5


def climb_and_tilt_script(t: Tick) -> Answer:
    """Arm at 20 ms, OFFBOARD at 40 ms, then a fixed thrust/attitude programme (PX4 persona).

    0-0.04 s idle (thrust 0); 0.04-1.5 s thrust 0.7 level; then thrust 0.55 with
    5 deg roll until 3 s, -5 deg pitch until 5 s, 30 deg yaw until 8 s, level 0.5 after.
    Uses no telemetry, so the flight depends on the SITL alone.
    """
    s = t.time_ms / 1000.0
    cmds: tuple[tuple[int, tuple[float, ...]], ...] = ()
    if t.time_ms == 20:
        cmds = ((CMD_ARM, (1.0,)),)
    elif t.time_ms == 40:
        cmds = ((CMD_DO_SET_MODE, PX4_OFFBOARD),)
    if s < 0.04:
        sp = Setpoint(0.0)
    elif s < 1.5:
        sp = Setpoint(0.7)
    elif s < 3.0:
        sp = Setpoint(0.55, quat_from_euler_deg(5.0, 0.0, 0.0))
    elif s < 5.0:
        sp = Setpoint(0.55, quat_from_euler_deg(0.0, -5.0, 0.0))
    elif s < 8.0:
        sp = Setpoint(0.55, quat_from_euler_deg(0.0, 0.0, 30.0))
    else:
        sp = Setpoint(HOVER_THRUST_GUESS)
    return Answer(sp, cmds)


def altitude_hold_script(target_alt_m: float = 3.0, hover_thrust: float = 0.5) -> Script:
    """Arm, OFFBOARD, then a PD altitude hold on LOCAL_POSITION_NED (uses telemetry)."""

    def script(t: Tick) -> Answer:
        cmds: tuple[tuple[int, tuple[float, ...]], ...] = ()
        if t.time_ms == 20:
            cmds = ((CMD_ARM, (1.0,)),)
        elif t.time_ms == 40:
            cmds = ((CMD_DO_SET_MODE, PX4_OFFBOARD),)
        lp = t.latest.get("LOCAL_POSITION_NED")
        if t.time_ms < 40 or lp is None:
            return Answer(Setpoint(0.0 if t.time_ms < 40 else hover_thrust), cmds)
        err = target_alt_m + float(lp.z)  # up error [m]
        thrust = hover_thrust + 0.08 * err + 0.1 * float(lp.vz)
        return Answer(Setpoint(min(max(thrust, 0.1), 0.9)), cmds)

    return script


# --- the same kind of client for the realtime and speed-up clocks ----------------------------


class StreamClient:
    """A pymavlink (mavutil) connection with bookkeeping in simulated time, for tests.

    Every wait is bounded in wall time. ``newest_ms`` is the newest ``time_boot_ms``
    seen; messages without one (HEARTBEAT, STATUSTEXT, ACKs) are stamped with it.
    While ``setpoint`` is set, it is re-sent every ``setpoint_period_ms`` of simulated
    time (20 Hz by default, as MAVSDK's 50 ms), so the stream keeps its simulated
    rate at any speed-up.
    """

    def __init__(self, conn: object, sysid: int = 1, setpoint_period_ms: int = 50) -> None:
        self.conn = conn
        self.sysid = sysid
        self.setpoint_period_ms = setpoint_period_ms
        self.setpoint: Setpoint | None = None
        self.newest_ms = -1
        self._last_sp_ms = -(10**9)
        self.last_setpoint_sent_ms = -1
        self.latest: dict[str, object] = {}
        self.acks: list[object] = []
        self.texts: list[tuple[int, str]] = []
        self.heartbeats: list[tuple[int, object]] = []
        self.stamped: list[tuple[int, str]] = []
        """(newest time_boot_ms at receipt, message type) of every message"""
        self.keep_log = False

    @property
    def mav(self) -> mavlink2.MAVLink:
        return self.conn.mav  # type: ignore[attr-defined]

    def send_setpoint(self, sp: Setpoint) -> None:
        rr, pr, yr = sp.body_rates_rad_s
        self.mav.set_attitude_target_send(
            max(self.newest_ms, 0), self.sysid, 1, sp.type_mask, list(sp.q), rr, pr, yr, sp.thrust
        )
        self._last_sp_ms = self.newest_ms
        self.last_setpoint_sent_ms = self.newest_ms

    def stream(self, sp: Setpoint | None) -> None:
        """Start (or change, or with None stop) the set-point stream; sends at once."""
        self.setpoint = sp
        if sp is not None:
            self.send_setpoint(sp)

    def step(self, timeout_s: float = 0.05) -> object | None:
        """Receive one message (or None after ``timeout_s``), keep the stream going."""
        m = self.conn.recv_match(blocking=True, timeout=timeout_s)  # type: ignore[attr-defined]
        if m is not None:
            name = m.get_type()
            stamp = getattr(m, "time_boot_ms", None)
            if stamp is not None and name != "SET_ATTITUDE_TARGET":
                self.newest_ms = max(self.newest_ms, int(stamp))
            self.latest[name] = m
            if self.keep_log:
                self.stamped.append((self.newest_ms, name))
            if name == "COMMAND_ACK":
                self.acks.append(m)
            elif name == "STATUSTEXT":
                self.texts.append((self.newest_ms, m.text))
            elif name == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.heartbeats.append((self.newest_ms, m))
        sp = self.setpoint
        if sp is not None and self.newest_ms - self._last_sp_ms >= self.setpoint_period_ms:
            self.send_setpoint(sp)
        return m

    def pump(
        self,
        sim_s: float | None = None,
        until: Callable[[object], bool] | None = None,
        wall_s: float = 10.0,
    ) -> object | None:
        """Receive until ``sim_s`` of simulated time passed or ``until(msg)``; bounded by wall_s.

        Returns the message that satisfied ``until`` (or True-ish the last one for sim_s);
        None on the wall timeout.
        """
        end_ms = None if sim_s is None else max(self.newest_ms, 0) + round(sim_s * 1000)
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            m = self.step()
            if m is not None and until is not None and until(m):
                return m
            if end_ms is not None and self.newest_ms >= end_ms:
                return m if m is not None else True
        return None

    def wait(
        self, type_: str, cond: Callable[[object], bool] | None = None, wall_s: float = 5.0
    ) -> object:
        """The next message of ``type_`` (meeting ``cond``); AssertionError after ``wall_s``."""
        m = self.pump(
            until=lambda m: m.get_type() == type_ and (cond is None or cond(m)), wall_s=wall_s
        )
        assert m is not None, f"no {type_} within {wall_s} s of wall time"
        return m

    def command(
        self, command: int, *params: float, target_system: int | None = None, wall_s: float = 3.0
    ) -> object:
        """Send COMMAND_LONG and return its COMMAND_ACK (asserting one comes)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        tgt = self.sysid if target_system is None else target_system
        self.mav.command_long_send(tgt, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda a: a.command == command, wall_s=wall_s)

    def heartbeat(
        self, cond: Callable[[object], bool] | None = None, wall_s: float = 5.0
    ) -> object:
        return self.wait(
            "HEARTBEAT", lambda h: h.get_srcComponent() == 1 and (cond is None or cond(h)), wall_s
        )
