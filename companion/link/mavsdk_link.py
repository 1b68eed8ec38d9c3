"""The MAVSDK backend of :class:`companion.link.api.AutopilotLink` (PX4 profile only).

MAVSDK 4's native binding (``pip install mavsdk`` >= 4: ctypes over libcmavsdk, not the
old gRPC API; see docs/mavsdk.md). One :class:`mavsdk.Mavsdk` per link, configured as a
companion computer with our ids (the vehicle's sysid, component 191), one connection in
MAVSDK's URL form (:func:`companion.config.mavsdk_url`), and the plugins of the vehicle's
autopilot:

==============  ==========================================================================
plugin          used for
==============  ==========================================================================
Telemetry       the snapshot, from subscriptions (callbacks on MAVSDK's thread): position
                and NED velocity (both from GLOBAL_POSITION_INT), attitude quaternion (its
                ``timestamp_us`` is the autopilot time), armed, flight mode, landed state,
                home, status texts
Action          ``arm``, ``disarm`` (``kill`` when forced), ``hold`` (AUTO.LOITER), ``land``
                (MAV_CMD_NAV_LAND -> AUTO.LAND)
Offboard        ``set_attitude`` (roll/pitch/yaw [deg] + thrust 0..1; MAVSDK sends
                SET_ATTITUDE_TARGET type_mask 7 at once and resends the newest setpoint
                at 20 Hz), ``start`` (OFFBOARD; needs one setpoint first)
Param           ``get/set_param_float``, ``_int`` (chosen by the parameter's type)
MavlinkDirect   REQUEST_MESSAGE and DO_SET_MODE for other modes (COMMAND_LONG with ACK), and
                the incoming-message log (``mavlink_in.jsonl``)
==============  ==========================================================================

Threads: the runtime is single-threaded and poll-driven; MAVSDK runs its own threads.
Commands use the plugins' ``*_async`` calls and return a :class:`~concurrent.futures.Future`
resolved from MAVSDK's callback, so the loop never waits for an ACK. :meth:`MavsdkLink.poll`
waits on a condition that every telemetry callback notifies. Parameter calls block in
MAVSDK; they run on a worker thread and give up after ``timeout_s``.

What differs from the pymavlink backend:

- **Time.** MAVSDK exposes no GLOBAL_POSITION_INT ``time_boot_ms``; ``time_boot_ms`` is the
  newest ATTITUDE_QUATERNION time (``timestamp_us``), and a position is stamped with the
  autopilot time when it arrived (within one attitude period, 20 ms). Setpoints carry
  MAVSDK's own stamp. MAVSDK's timeouts and setpoint resends run on the wall clock, so the
  config allows only ``clock = "wall"`` (no speed-up, no lockstep).
- **Heartbeat fields.** ``custom_mode`` is the PX4 encoding of MAVSDK's ``FlightMode``
  (:data:`PX4_CUSTOM_MODE_OF_FLIGHT_MODE`), ``base_mode`` carries only the armed and
  custom-mode bits, and the heartbeat count is the flight-mode updates (one per HEARTBEAT).
  MAVSDK sends our HEARTBEAT (1 Hz, also first on ``udpout``): :meth:`send_heartbeat` is
  a no-op.
- **Logs.** MAVSDK has no raw-frame logging on an ordinary connection, so there is no
  tlog: every received message goes to ``mavlink_in.jsonl`` (one JSON object a line:
  wall time, source ids, MavlinkDirect's fields), MAVSDK's own log to ``mavsdk.log``;
  what we send is in loop.csv. ``tx_messages`` counts the setpoints and commands handed
  to MAVSDK, not its heartbeats and resends.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, InvalidStateError, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import replace
from pathlib import Path
from typing import Any, TextIO

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk, System
from mavsdk import logging as mavsdk_logging
from mavsdk.autopilot import Autopilot
from mavsdk.plugins.action import Action, ActionResult
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectResult, MavlinkMessage
from mavsdk.plugins.offboard import Attitude, Offboard, OffboardResult
from mavsdk.plugins.param import Param, ParamError, ParamResult
from mavsdk.plugins.telemetry import FlightMode, Telemetry
from mavsdk.vehicle import Vehicle

from companion.link.api import AttitudeCommand, AutopilotInfo, CommandResult
from companion.link.profiles import (
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    Profile,
    px4_custom_mode,
)
from companion.link.telemetry import TelemetrySnapshot
from uavcore.rotation import euler_zyx_from_quat

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_REQUEST_MESSAGE = 512
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_GENERIC = 0
WAIT_CHUNK_S = 0.5
"""Longest single blocking wait in MAVSDK, so a signal is handled within this [s]."""
MAX_TEXTS = 50

PX4_CUSTOM_MODE_OF_FLIGHT_MODE: dict[FlightMode, int] = {
    FlightMode.READY: px4_custom_mode(4, 1),
    FlightMode.TAKEOFF: px4_custom_mode(4, 2),
    FlightMode.HOLD: px4_custom_mode(4, 3),
    FlightMode.MISSION: px4_custom_mode(4, 4),
    FlightMode.RETURN_TO_LAUNCH: px4_custom_mode(4, 5),
    FlightMode.LAND: px4_custom_mode(4, 6),
    FlightMode.FOLLOW_ME: px4_custom_mode(4, 8),
    FlightMode.OFFBOARD: px4_custom_mode(6),
    FlightMode.MANUAL: px4_custom_mode(1),
    FlightMode.ALTCTL: px4_custom_mode(2),
    FlightMode.POSCTL: px4_custom_mode(3),
    FlightMode.ACRO: px4_custom_mode(5),
    FlightMode.STABILIZED: px4_custom_mode(7),
    FlightMode.RATTITUDE: px4_custom_mode(8),
}
"""MAVSDK FlightMode -> PX4 HEARTBEAT custom_mode (main mode bits 16-23, sub mode 24-31);
UNKNOWN (and anything else) -> 0, which is no mode the companion uses."""

_ACTION_RESULTS: dict[ActionResult, CommandResult] = {
    ActionResult.SUCCESS: CommandResult.ACCEPTED,
    ActionResult.BUSY: CommandResult.TEMPORARILY_REJECTED,
    ActionResult.COMMAND_DENIED: CommandResult.DENIED,
    ActionResult.COMMAND_DENIED_LANDED_STATE_UNKNOWN: CommandResult.DENIED,
    ActionResult.COMMAND_DENIED_NOT_LANDED: CommandResult.DENIED,
    ActionResult.TIMEOUT: CommandResult.TIMEOUT,
    ActionResult.UNSUPPORTED: CommandResult.UNSUPPORTED,
}
_OFFBOARD_RESULTS: dict[OffboardResult, CommandResult] = {
    OffboardResult.SUCCESS: CommandResult.ACCEPTED,
    OffboardResult.BUSY: CommandResult.TEMPORARILY_REJECTED,
    OffboardResult.NO_SETPOINT_SET: CommandResult.TEMPORARILY_REJECTED,
    OffboardResult.COMMAND_DENIED: CommandResult.DENIED,
    OffboardResult.TIMEOUT: CommandResult.TIMEOUT,
}


def command_result_of(result: Any) -> CommandResult:
    """An Action or Offboard result as a :class:`CommandResult` (FAILED when unmapped)."""
    if isinstance(result, ActionResult):
        return _ACTION_RESULTS.get(result, CommandResult.FAILED)
    if isinstance(result, OffboardResult):
        return _OFFBOARD_RESULTS.get(result, CommandResult.FAILED)
    return CommandResult.FAILED


def px4_custom_mode_of(mode: FlightMode) -> int:
    """PX4 custom_mode of a MAVSDK flight mode (0 for UNKNOWN)."""
    return PX4_CUSTOM_MODE_OF_FLIGHT_MODE.get(mode, 0)


def attitude_of(cmd: AttitudeCommand) -> Attitude:
    """MAVSDK's Offboard ``Attitude`` (Z-Y-X Euler angles [deg], thrust 0..1) of a command.

    MAVSDK turns the angles back into the same quaternion (Z-Y-X) for SET_ATTITUDE_TARGET.
    """
    roll, pitch, yaw = (math.degrees(float(a)) for a in euler_zyx_from_quat(cmd.q_frd_to_ned))
    return Attitude(roll, pitch, yaw, float(cmd.thrust))


def _resolve(fut: Future[CommandResult], result: CommandResult) -> None:
    with contextlib.suppress(InvalidStateError):  # resolved already (late callback, close())
        fut.set_result(result)


def _resolved(result: CommandResult) -> Future[CommandResult]:
    fut: Future[CommandResult] = Future()
    fut.set_running_or_notify_cancel()
    fut.set_result(result)
    return fut


class MavsdkLink:
    """One PX4 autopilot over MAVSDK (see the module docstring).

    Args:
        url: MAVSDK connection URL (``udpin://H:P``, ``udpout://H:P``, ``tcpout://H:P``,
            ``serial:///dev/ttyX:BAUD``; :func:`companion.config.mavsdk_url` makes it).
        sysid: the vehicle's system id (the autopilot's, and our own).
        profile: the autopilot profile (PX4: mode numbers).
        compid: our component id (191).
        log_dir: write ``mavlink_in.jsonl`` and ``mavsdk.log`` here (None: no logs).
    """

    def __init__(
        self,
        url: str,
        sysid: int,
        profile: Profile,
        *,
        compid: int = 191,
        log_dir: Path | None = None,
    ) -> None:
        self.url = url
        self.sysid = sysid
        self.compid = compid
        self.profile = profile
        self.log_dir = log_dir
        self.rx_messages = 0
        self.tx_messages = 0
        self.setpoints_sent = 0
        self.setpoint_errors = 0
        self._mavsdk: Mavsdk | None = None
        self._system: System | None = None
        self._telemetry: Telemetry | None = None
        self._action: Action | None = None
        self._offboard: Offboard | None = None
        self._param: Param | None = None
        self._direct: MavlinkDirect | None = None
        self._cond = threading.Condition()
        self._s = TelemetrySnapshot()
        self._updates = 0
        self._t0_wall = time.monotonic()
        self._pending: set[Future[CommandResult]] = set()
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mavsdk-param")
        self._msg_log: TextIO | None = None
        self._sdk_log: TextIO | None = None
        self._log_lock = threading.Lock()

    # --- connection -------------------------------------------------------------------

    def connect(self) -> None:
        """Create the MAVSDK instance and add the connection; raises ConnectionError."""
        if self.log_dir is not None:
            self._sdk_log = (self.log_dir / "mavsdk.log").open("w", encoding="utf-8")
            mavsdk_logging.log_subscribe(self._on_sdk_log)
        config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        config.system_id = self.sysid
        config.component_id = self.compid
        self._mavsdk = Mavsdk(config)
        result = self._mavsdk.add_any_connection(self.url)
        if result != ConnectionResult.SUCCESS:
            self.close()
            raise ConnectionError(f"cannot open {self.url}: MAVSDK says {result.name}")
        self._t0_wall = time.monotonic()

    def close(self) -> None:
        """Resolve pending commands CANCELLED, destroy the MAVSDK instance (its threads,
        sockets and setpoint stream stop at once), close the logs. Idempotent."""
        for fut in list(self._pending):
            _resolve(fut, CommandResult.CANCELLED)
        self._pending.clear()
        self._worker.shutdown(wait=True, cancel_futures=True)  # no MAVSDK call in flight
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        self._system = self._telemetry = self._action = self._offboard = None
        self._param = self._direct = None
        if self._sdk_log is not None:
            mavsdk_logging.log_unsubscribe()
        with self._log_lock:
            for f in (self._msg_log, self._sdk_log):
                if f is not None:
                    f.close()
            self._msg_log = self._sdk_log = None

    def _on_sdk_log(self, level: Any, message: str, file: str | None, line: int) -> bool:
        with self._log_lock:
            if self._sdk_log is not None:
                self._sdk_log.write(f"{time.time():.3f} {level.name} {message} ({file}:{line})\n")
                self._sdk_log.flush()
        return True  # not on the console: the progress lines are ours

    def _find_system(self) -> System | None:
        assert self._mavsdk is not None
        for s in self._mavsdk.get_systems():
            if s.get_system_id() == self.sysid and s.has_autopilot() and s.is_connected():
                return s
        return None

    def wait_heartbeat(self, timeout_s: float) -> AutopilotInfo | None:
        """Wait (at most ``timeout_s``) for the autopilot (sysid, component 1), then attach
        the plugins and subscriptions."""
        if self._mavsdk is None:
            raise ConnectionError("not connected")
        if self._system is None:
            deadline = time.monotonic() + max(timeout_s, 0.0)
            while True:
                system = self._find_system()
                if system is not None:
                    self._attach(system)
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    break
                self._mavsdk.first_autopilot(min(remaining, WAIT_CHUNK_S))
        return self.autopilot_info()

    def _attach(self, system: System) -> None:
        self._system = system
        tel = self._telemetry = Telemetry(system)
        self._action = Action(system)
        self._offboard = Offboard(system)
        self._param = Param(system)
        direct = self._direct = MavlinkDirect(system)
        autopilot = {Autopilot.PX4: MAV_AUTOPILOT_PX4,
                     Autopilot.ARDUPILOT: MAV_AUTOPILOT_ARDUPILOTMEGA}.get(
            system.autopilot_type(), MAV_AUTOPILOT_GENERIC)  # fmt: skip
        vehicle = MAV_TYPE_QUADROTOR if system.vehicle_type() == Vehicle.MULTICOPTER else 0
        mode, armed = FlightMode.UNKNOWN, False
        with contextlib.suppress(Exception):  # cached values; else the subscriptions fill them
            mode, armed = tel.flight_mode(), bool(tel.armed())
        self._update(autopilot=autopilot, vehicle_type=vehicle, mavlink_version=2,
                     custom_mode=px4_custom_mode_of(mode), base_mode=self._base_mode(armed),
                     heartbeat_wall_s=time.monotonic(), heartbeat_count=1)  # fmt: skip
        tel.subscribe_position(self._on_position)
        tel.subscribe_velocity_ned(self._on_velocity)
        tel.subscribe_attitude_quaternion(self._on_attitude)
        tel.subscribe_armed(self._on_armed)
        tel.subscribe_flight_mode(self._on_flight_mode)
        tel.subscribe_landed_state(self._on_landed_state)
        tel.subscribe_home(self._on_home)
        tel.subscribe_status_text(self._on_status_text)
        if self.log_dir is not None:
            self._msg_log = (self.log_dir / "mavlink_in.jsonl").open("w", encoding="utf-8")
            direct.subscribe_message("", self._on_message)

    def autopilot_info(self) -> AutopilotInfo | None:
        s = self.telemetry()
        if s.autopilot is None or s.vehicle_type is None:
            return None
        return AutopilotInfo(self.sysid, s.autopilot, s.vehicle_type, s.mavlink_version)

    # --- telemetry (callbacks on MAVSDK's thread) ----------------------------------------

    @staticmethod
    def _base_mode(armed: bool) -> int:
        return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)

    def _update(self, count: bool = True, **kw: Any) -> None:
        """Replace snapshot fields and wake :meth:`poll` (any thread)."""
        with self._cond:
            self._s = replace(self._s, wall_rx_s=time.monotonic(), **kw)
            if count:
                self._updates += 1
                if self._msg_log is None:
                    self.rx_messages += 1
            self._cond.notify_all()

    def _now_ms(self) -> int:
        """Autopilot time [ms]: the newest attitude stamp, else wall time since connect."""
        t = self._s.time_boot_ms
        return t if t is not None else int((time.monotonic() - self._t0_wall) * 1000.0)

    def _on_position(self, p: Any, _ud: Any = None) -> None:
        with self._cond:  # reentrant: _now_ms and _update see one snapshot
            self._update(lat_deg=float(p.latitude_deg), lon_deg=float(p.longitude_deg),
                         alt_amsl_m=float(p.absolute_altitude_m),
                         relative_alt_m=float(p.relative_altitude_m),
                         position_time_boot_ms=self._now_ms(),
                         position_wall_s=time.monotonic())  # fmt: skip

    def _on_velocity(self, v: Any, _ud: Any = None) -> None:
        self._update(vel_ned_m_s=(float(v.north_m_s), float(v.east_m_s), float(v.down_m_s)))

    def _on_attitude(self, q: Any, _ud: Any = None) -> None:
        w, x, y, z = float(q.w), float(q.x), float(q.y), float(q.z)
        n = math.sqrt(w * w + x * x + y * y + z * z)
        kw: dict[str, Any] = {}
        if math.isfinite(n) and n > 0.5:
            kw["q_frd_to_ned"] = (w / n, x / n, y / n, z / n)
        stamp = int(q.timestamp_us) // 1000
        with self._cond:
            if stamp > 0 and stamp > (self._s.time_boot_ms or 0):
                kw["time_boot_ms"] = stamp
            self._update(**kw)

    def _on_armed(self, armed: Any, _ud: Any = None) -> None:
        self._update(base_mode=self._base_mode(bool(armed)))

    def _on_flight_mode(self, mode: Any, _ud: Any = None) -> None:
        with self._cond:
            self._update(custom_mode=px4_custom_mode_of(FlightMode(int(mode))),
                         heartbeat_wall_s=time.monotonic(),
                         heartbeat_count=self._s.heartbeat_count + 1)  # fmt: skip

    def _on_landed_state(self, state: Any, _ud: Any = None) -> None:
        self._update(landed_state=int(state))  # MAVSDK's LandedState has MAVLink's numbers

    def _on_home(self, h: Any, _ud: Any = None) -> None:
        self._update(home_lat_deg=float(h.latitude_deg), home_lon_deg=float(h.longitude_deg),
                     home_alt_amsl_m=float(h.absolute_altitude_m))  # fmt: skip

    def _on_status_text(self, st: Any, _ud: Any = None) -> None:
        severity = 7 - int(st.type)  # MAVSDK: DEBUG 0 .. EMERGENCY 7; MAV_SEVERITY reversed
        with self._cond:
            text = (self._now_ms(), severity, str(st.text))
            texts = (*self._s.statustexts, text)[-MAX_TEXTS:]
            self._update(statustexts=texts, statustext_count=self._s.statustext_count + 1)

    def _on_message(self, msg: Any, _ud: Any = None) -> None:
        line = (f'{{"t_unix_s": {time.time():.6f}, "src": [{msg.system_id}, '
                f'{msg.component_id}], "msg": {msg.fields_json or "{}"}}}\n')  # fmt: skip
        with self._log_lock:
            self.rx_messages += 1
            if self._msg_log is not None:
                self._msg_log.write(line)

    def telemetry(self) -> TelemetrySnapshot:
        with self._cond:
            return self._s

    def time_boot_ms(self) -> int | None:
        with self._cond:
            return self._s.time_boot_ms

    def poll(self, timeout_s: float, stop: Callable[[], bool] | None = None) -> int:
        """Wait at most ``timeout_s`` [s] for telemetry updates, returning early once
        ``stop()`` is true (checked after each update). Returns the updates seen."""
        if self._mavsdk is None:
            raise ConnectionError("not connected")
        deadline = time.monotonic() + max(timeout_s, 0.0)
        with self._cond:
            start = seen = self._updates
        while True:
            if stop is not None and stop():
                break
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            with self._cond:
                if self._updates == seen:
                    self._cond.wait(min(remaining, WAIT_CHUNK_S))
                seen = self._updates
        return seen - start

    def request_streams(self, rates_hz: dict[int, float]) -> None:
        """Nothing: PX4 streams on an onboard link by default (the only profile here)."""

    def stop_streams(self, msgids: tuple[int, ...]) -> tuple[int, ...]:
        """Not with MAVSDK, whose plugins read streams of their own: the config refuses
        ``unused_streams = "off"`` with this backend (companion/config.py)."""
        raise NotImplementedError("unused_streams = 'off' needs the pymavlink backend")

    # --- commands (futures resolved from MAVSDK's callbacks) ------------------------------

    def _async(self, start: Callable[[Callable[..., None]], None]) -> Future[CommandResult]:
        """Run one ``*_async`` plugin call; its callback resolves the returned future."""
        fut: Future[CommandResult] = Future()
        fut.set_running_or_notify_cancel()
        self._pending.add(fut)
        fut.add_done_callback(self._pending.discard)

        def done(result: Any, _ud: Any = None) -> None:
            _resolve(fut, command_result_of(result))

        try:
            start(done)
            self.tx_messages += 1
        except Exception:  # no system, or the plugin is gone
            _resolve(fut, CommandResult.FAILED)
        return fut

    def _command_long(self, command: int, *params: float) -> Future[CommandResult]:
        """COMMAND_LONG to (sysid, 1) through MavlinkDirect, resolved with the ACK's result."""
        if self._direct is None:
            return _resolved(CommandResult.FAILED)
        fields: dict[str, float | int] = {
            "target_system": self.sysid, "target_component": 1, "command": command,
            "confirmation": 0,
        }  # fmt: skip
        fields.update({f"param{i + 1}": float(v) for i, v in enumerate(params)})
        msg = MavlinkMessage("COMMAND_LONG", self.sysid, self.compid, self.sysid, 1,
                             json.dumps(fields))  # fmt: skip
        direct = self._direct

        def start(cb: Callable[..., None]) -> None:
            def on_ack(result: Any, ack: Any, _ud: Any = None) -> None:
                if result != MavlinkDirectResult.SUCCESS:
                    res = CommandResult.TIMEOUT if result == MavlinkDirectResult.TIMEOUT else (
                        CommandResult.FAILED)  # fmt: skip
                else:
                    try:
                        res = CommandResult(int(json.loads(ack.fields_json)["result"]))
                    except (ValueError, KeyError, TypeError):
                        res = CommandResult.FAILED
                cb(res)

            direct.send_command_async(msg, on_ack)

        fut = self._async(start)
        return fut

    def request_message(self, msgid: int) -> Future[CommandResult]:
        return self._command_long(MAV_CMD_REQUEST_MESSAGE, float(msgid))

    def arm(self) -> Future[CommandResult]:
        if self._action is None:
            return _resolved(CommandResult.FAILED)
        return self._async(self._action.arm_async)

    def disarm(self, force: bool = False) -> Future[CommandResult]:
        """Disarm; ``force``: Action.kill (COMPONENT_ARM_DISARM with 21196, in the air too)."""
        if self._action is None:
            return _resolved(CommandResult.FAILED)
        return self._async(self._action.kill_async if force else self._action.disarm_async)

    def set_offboard(self) -> Future[CommandResult]:
        """Offboard.start (DO_SET_MODE OFFBOARD); the runtime has streamed setpoints first."""
        if self._offboard is None:
            return _resolved(CommandResult.FAILED)
        return self._async(self._offboard.start_async)

    def hold(self) -> Future[CommandResult]:
        """Action.hold: AUTO.LOITER."""
        if self._action is None:
            return _resolved(CommandResult.FAILED)
        return self._async(self._action.hold_async)

    def land(self) -> Future[CommandResult]:
        """Action.land: MAV_CMD_NAV_LAND (PX4 switches to AUTO.LAND)."""
        if self._action is None:
            return _resolved(CommandResult.FAILED)
        return self._async(self._action.land_async)

    def set_mode(self, custom_mode: int) -> Future[CommandResult]:
        """The plugin call for offboard / hold / land, else DO_SET_MODE via MavlinkDirect."""
        p = self.profile
        if p.is_offboard(custom_mode):
            return self.set_offboard()
        if p.is_mode(custom_mode, p.hold_mode):
            return self.hold()
        if p.is_mode(custom_mode, p.land_mode):
            return self.land()
        params = p.set_mode_params(custom_mode, self.telemetry().armed)
        return self._command_long(MAV_CMD_DO_SET_MODE, *params)

    def send_attitude(self, cmd: AttitudeCommand) -> None:
        """Offboard.set_attitude (sent at once; MAVSDK resends it at 20 Hz until the next).

        ``cmd.time_boot_ms`` is not used: MAVSDK stamps the message itself."""
        if self._offboard is None:
            return
        try:
            self._offboard.set_attitude(attitude_of(cmd))
        except Exception:  # OffboardError (no system, connection): counted, loop goes on
            self.setpoint_errors += 1
            return
        self.setpoints_sent += 1
        self.tx_messages += 1

    def send_heartbeat(self) -> None:
        """Nothing: MAVSDK sends our HEARTBEAT at 1 Hz (and first, on ``udpout``)."""

    def send_poweroff(self) -> None:
        """Nothing: MAVSDK owns our HEARTBEAT (a lockstep SITL drops us on its timeout)."""

    # --- parameters (blocking in MAVSDK: on the worker, bounded) ------------------------

    def _blocking(self, fn: Callable[[], Any], timeout_s: float) -> Any:
        try:
            return self._worker.submit(fn).result(timeout=max(timeout_s, 0.0))
        except (FutureTimeout, RuntimeError):  # slow answer, or closed
            return None

    def _read(self, name: str) -> tuple[float, bool] | None:
        """(value, is_int) of a parameter, or None (no answer / no such parameter)."""
        param = self._param
        if param is None:
            return None
        try:
            return float(param.get_param_float(name)), False
        except ParamError as exc:
            if exc.result != ParamResult.WRONG_TYPE:
                return None
        try:
            return float(param.get_param_int(name)), True
        except ParamError:
            return None

    def get_param(self, name: str, timeout_s: float = 3.0) -> float | None:
        got = self._blocking(lambda: self._read(name), timeout_s)
        return None if got is None else float(got[0])

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> bool:
        def write() -> bool:
            param, got = self._param, self._read(name)
            if param is None or got is None:
                return False
            try:
                if got[1]:
                    param.set_param_int(name, round(value))
                else:
                    param.set_param_float(name, float(value))
            except ParamError:
                return False
            return True  # MAVSDK checked the echoed PARAM_VALUE

        return bool(self._blocking(write, timeout_s))
