"""The emulated autopilot: modes, arming, offboard/guided handling, failsafes, auto flight.

:class:`VehicleFirmware` implements :class:`sitl_sim.firmware.api.Firmware` for one
vehicle in one persona (PX4 or ArduCopter). It is pure: no pymavlink, no sockets, no
clock; every call gets the simulated time ``now_s``. The server calls, per vehicle and
per inner-loop tick (250 Hz):

1. ``set_rotor_speeds(world.vehicle(i).rotor_speed_rad_s)`` (battery model; optional),
2. ``step(now_s, snapshot, dt_s)`` -> set-point for the attitude stage (None: motors off),
   ``dt_s`` being the time since the vehicle's last step,
3. ``AttitudeStage.step(...)`` with that set-point,

except that, where ``step_every_frame`` is False (PX4), step 2 runs only at the
frames that start a position-loop period (50 Hz) and at a frame before which a MAVLink
message for the vehicle was handled; in the other frames the attitude stage keeps the
last set-point. That is PX4's structure: its commander checks at 100 Hz, its land
detector at 50 Hz, its position controller on the estimator's output, and an offboard
attitude set-point reaches the attitude controller when it arrives. Here failsafe
timers (offboard loss, auto-disarm), the land detector and the battery advance at those
steps (the battery's power held from the last one), so their timing resolves to 20 ms.
The one-step and the pipelined lockstep loops apply the same rule (sitl_sim/server.py).

and the MAVLink layer calls ``handle_command`` / ``handle_attitude_target`` as messages
arrive, reads ``heartbeat()``, ``landed_state()``, ``battery()``, ``params`` for the
telemetry, and sends the STATUSTEXT ``events`` of each step and the ``text`` of
refused commands.

What it flies by itself (take-off, hold, land, return) uses the project's own position
controller (companion.control.position, the airframe's gains file, "max_thrust" thrust
map) on a reference shaped by :class:`sitl_sim.firmware.trajectory.TargetShaper`.
The behaviour chosen for each persona, and what is left out, is in docs/sitl_firmware.md.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from companion.control import position as pos
from companion.control.attitude import AttitudeParams, AttitudeSetpoint, RateSetpoint
from companion.control.gains import AxisGainsSpec, GainsFile, attitude_params, position_params
from sitl_sim.firmware import modes as M
from sitl_sim.firmware.api import (
    ARM_FORCE_MAGIC,
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    AttitudeTargetIn,
    BatteryState,
    Cmd,
    CommandIn,
    CommandOut,
    FirmwareOutput,
    HeartbeatFields,
    LandedState,
    MavResult,
    MavState,
    Persona,
    SetpointVerdict,
    Severity,
    StatusText,
    VehicleSnapshot,
)
from sitl_sim.firmware.battery import BatteryConfig, BatteryModel, rotor_shaft_power_w
from sitl_sim.firmware.modes import Behaviour, ModeSpec
from sitl_sim.firmware.params import GAIN_AXES_ATTITUDE, GAIN_AXES_POSITION, ParamStore, gain_name
from sitl_sim.firmware.setpoints import (
    GuidedAngleTarget,
    Px4Decoded,
    decode_ardupilot,
    decode_px4,
)
from sitl_sim.firmware.trajectory import ShaperLimits, TargetShaper, VerticalController
from uavcore.airframe import Airframe
from uavcore.rotation import quat_from_euler_zyx, rotation_matrix, yaw_from_quat

TAKEOFF_DETECT_S = 0.2
"""time off the ground before "Takeoff detected" [s]"""
LAND_DETECT_S = 1.0
"""time on the ground, at rest, with thrust below hover, before "Landing detected" [s]"""
LAND_THRUST_FRAC = 0.9
"""landed needs the commanded thrust below this fraction of the hover thrust"""
LAND_SPEED_MAX_M_S = 0.3
"""landed needs the speed below this [m/s]"""
SETPOINT_WARN_PERIOD_S = 1.0
"""at most one "Setpoint rejected" STATUSTEXT per this period [s]"""
ALT_REACHED_M = 0.3
"""take-off / RTL climb done when within this of the goal altitude [m]"""
HOME_REACHED_M = 0.5
"""RTL return done when within this horizontal distance of home [m]"""
STATUSTEXT_MAX = 50
ARMING_CHECK_ALL = 1
ARMING_CHECK_BATTERY = 256
"""ArduPilot ARMING_CHECK bits: 0 all, 8 battery level (AP_Arming.h ArmingChecks)."""
_ACCEPTED = SetpointVerdict(True)
"""the verdict of every accepted set-point (immutable, so one for all)"""


class VehicleFirmware:
    """One vehicle's emulated PX4 or ArduCopter (see the module docstring)."""

    def __init__(
        self,
        persona: Persona | str,
        airframe: Airframe,
        gains: GainsFile,
        params: ParamStore | None = None,
        *,
        sysid: int = 1,
        stream_by_default: bool | None = None,
        home_alt_amsl_m: float = 0.0,
        offboard_entry_min_rate_hz: float | None = None,
        battery_remaining_frac: float = 1.0,
        position_rate_hz: float = 50.0,
    ) -> None:
        """Build the firmware, disarmed, on the ground, in the persona's boot mode.

        Args:
            persona: "px4" or "ardupilot".
            airframe: the vehicle (mass, thrust, rotor drag for the battery).
            gains: the airframe's gains file (defaults of the BS_* parameters).
            params: the parameter store (e.g. with persistence); default a fresh one for
                ``persona`` and ``gains`` with ``sysid``.
            sysid: default MAV_SYS_ID / SYSID_THISMAV when ``params`` is None.
            stream_by_default: telemetry streams from boot; None: the persona's default
                (PX4 True; ArduPilot False, as a real ArduCopter that waits for
                REQUEST_DATA_STREAM / SET_MESSAGE_INTERVAL; pass True for MAVSDK, which
                never asks, checklist 6.5).
            home_alt_amsl_m: home altitude AMSL [m] (PX4 NAV_TAKEOFF param7 is AMSL).
            offboard_entry_min_rate_hz: None (default): OFFBOARD is accepted while the
                newest accepted setpoint is younger than COM_OF_LOSS_T, PX4's own rule
                (MAVSDK sends one setpoint and then asks for OFFBOARD at once). A number
                (e.g. 2.0) additionally requires at least that many setpoints per second
                over the last second (the PX4 docs' advice, checklist 2.3).
            battery_remaining_frac: initial state of charge [0..1].
            position_rate_hz: rate of the firmware's own position loop in automatic
                modes [Hz] (the set-point is held between its ticks).
        """
        self.persona = Persona(persona)
        self.airframe = airframe
        self.gains = gains
        self.params: ParamStore = (
            params if params is not None else ParamStore(self.persona, gains, sysid=sysid)
        )
        if self.params.persona != self.persona:
            raise ValueError(f"params are for {self.params.persona}, firmware is {self.persona}")
        self._stream_default = (
            self.persona == Persona.PX4 if stream_by_default is None else stream_by_default
        )
        self.home_alt_amsl_m = float(home_alt_amsl_m)
        self.offboard_entry_min_rate_hz = offboard_entry_min_rate_hz
        self.position_period_s = 1.0 / position_rate_hz
        self._px4 = self.persona == Persona.PX4
        self.step_every_frame = not self._px4
        """True: ``step`` wants every attitude frame (ArduCopter: its guided-angle climb-rate
        controller runs at the inner-loop rate, as ArduCopter's 400 Hz main loop does).
        False (PX4): between position-loop periods a step only changes the set-point when
        an input arrived, so the server may step it only then and at each period (see
        the module doc)."""

        self._mode: ModeSpec = M.boot_mode(self.persona)
        self._armed = False
        self._arm_time_s = 0.0
        self._took_off = False
        self._terminated = False
        self._landed = True
        self._landed_since_s = 0.0
        self._air_time_s = 0.0
        self._ground_time_s = 0.0
        self._failsafe = False
        self._failsafe_since_s = 0.0
        self._failsafe_acted = False

        self._last_target: AttitudeTargetIn | None = None
        self._last_target_time_s: float | None = None
        self._target_times: deque[float] = deque(maxlen=64)
        self._px4_sp: Px4Decoded | None = None
        self._guided: GuidedAngleTarget | None = None
        self._guided_time_s = 0.0
        self._guided_timed_out = False
        self._vert_fresh = True

        self._phase = "idle"
        self._goal = np.zeros(3)
        self._yaw_rad = 0.0
        self._shaper = TargetShaper()
        self._pstate = pos.reset()
        self._pos_sp: AttitudeSetpoint | None = None
        self._pos_sp_time_s = -math.inf
        self._snap = VehicleSnapshot(
            np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), True
        )
        self._now_s = 0.0

        self._events: list[StatusText] = []
        self._last_output = FirmwareOutput(None)
        """the last event-free ``step`` output (reused while its set-point is the same)"""
        self._last_warn_s = -math.inf
        self._last_thrust_norm = 0.0
        self._rotor_speed_rad_s: np.ndarray | None = None
        self._shaft_power_w: float | None = None
        self._bat_level = 0
        self._bat_thresholds: tuple[tuple[int, float], ...] = ()
        self._land_thrust_max_norm = LAND_THRUST_FRAC * airframe.hover_thrust_norm
        """landed needs the commanded thrust below this [0..1] (the airframe is frozen)"""
        self._cache_version = -1
        self._att_params: AttitudeParams | None = None
        self._pos_params: pos.PositionParams | None = None
        self._vert: VerticalController | None = None
        self.battery_model = BatteryModel(self._battery_config(), battery_remaining_frac)
        self._refresh_params()

    # ==== the Firmware protocol ================================================================
    def handle_command(self, cmd: CommandIn, now_s: float) -> CommandOut | None:
        """Handle a COMMAND_LONG/INT; None for commands the firmware does not know."""
        self._now_s = now_s
        p = cmd.params
        if cmd.command == Cmd.COMPONENT_ARM_DISARM:
            return self._cmd_arm(p[0], p[1], now_s)
        if cmd.command == Cmd.DO_SET_MODE:
            req = M.decode_set_mode(self.persona, p[0], p[1], p[2])
            if req.mode is None:
                if req.unsupported:
                    return CommandOut(MavResult.UNSUPPORTED, req.error)
                return CommandOut(MavResult.DENIED if self._px4 else MavResult.FAILED, req.error)
            return self._request_mode(req.mode, now_s)
        if cmd.command == Cmd.NAV_TAKEOFF:
            return self._cmd_takeoff(p[6], now_s)
        if cmd.command == Cmd.NAV_LAND:
            return self._request_mode(M.mode_for_behaviour(self.persona, Behaviour.LAND), now_s)
        if cmd.command == Cmd.NAV_RETURN_TO_LAUNCH:
            return self._request_mode(M.mode_for_behaviour(self.persona, Behaviour.RTL), now_s)
        if cmd.command == Cmd.DO_FLIGHTTERMINATION:
            if math.isfinite(p[0]) and p[0] > 0.5:
                self._terminate(now_s)
            return CommandOut(MavResult.ACCEPTED)
        return None

    def handle_attitude_target(self, msg: AttitudeTargetIn, now_s: float) -> SetpointVerdict:
        """Validate and store a SET_ATTITUDE_TARGET.

        PX4: every accepted message is offboard proof of life in any mode; it flies only
        in OFFBOARD. ArduPilot: taken only in GUIDED / GUIDED_NOGPS (elsewhere rejected
        without a warning, as ArduCopter ignores it). A rejected message changes nothing
        and queues a rate-limited "Setpoint rejected: <reason>" STATUSTEXT warning into
        the next ``step``'s events; the MAVLink layer need not send ``reason`` itself.
        """
        self._now_s = now_s
        if self._px4:
            last = None if self._px4_sp is None else self._px4_sp.thrust_norm
            dec, err = decode_px4(msg, last)
            if dec is None:
                return self._reject_setpoint(err, now_s)
            self._px4_sp = dec
        else:
            if self._mode.behaviour not in (Behaviour.GUIDED, Behaviour.GUIDED_NOGPS):
                return SetpointVerdict(False, "not in a guided mode")
            use_thrust = bool(int(self.params.get("GUID_OPTIONS")) & 8)
            tgt, err = decode_ardupilot(
                msg,
                use_thrust,
                self.params.get("WPNAV_SPEED_UP") / 100.0,
                self.params.get("WPNAV_SPEED_DN") / 100.0,
            )
            if tgt is None:
                return self._reject_setpoint(err, now_s)
            if self._guided is None or self._guided_timed_out or tgt.use_thrust:
                self._vert_fresh = True
            self._guided = tgt
            self._guided_time_s = now_s
            self._guided_timed_out = False
        self._last_target = msg
        self._last_target_time_s = now_s
        self._target_times.append(now_s)
        return _ACCEPTED

    def step(self, now_s: float, state: VehicleSnapshot, dt_s: float) -> FirmwareOutput:
        """Advance failsafes, auto modes, land detection, auto-disarm; pick the set-point.

        Runs per vehicle and frame: each check that has nothing to do in the usual state
        (flying, no failsafe) is skipped by its own first test, done here.
        """
        self._now_s = now_s
        self._snap = state
        if self._cache_version != self.params.version:
            self._refresh_params()
        self._update_battery(dt_s)
        self._update_land_detector(now_s, state, dt_s)
        if self._px4:
            if self._mode.behaviour == Behaviour.OFFBOARD:
                self._check_offboard_loss(now_s)
            if self._failsafe:
                self._check_failsafe_action(now_s)
        else:
            self._check_guided_timeout(now_s)
        if self._landed and self._armed:
            self._auto_disarm(now_s)
        armed = self._armed
        sp = self._setpoint(now_s, state, dt_s) if armed else None
        self._last_thrust_norm = 0.0 if sp is None else float(sp.thrust_norm)
        if self._events:
            events, self._events = tuple(self._events), []
            return FirmwareOutput(sp, events)
        out = self._last_output
        if out.setpoint is not sp or out.events:
            out = self._last_output = FirmwareOutput(sp)
        return out  # immutable: the same object while the set-point is

    def heartbeat(self) -> HeartbeatFields:
        """HEARTBEAT fields for the current state (checklist 1.2, 6.1)."""
        base = self._mode.base_flags
        if not self._px4 and self._armed and self._position_controlled():
            base |= MAV_MODE_FLAG_GUIDED_ENABLED
        if self._armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        if self._px4:
            if self._armed and self._failsafe:
                status = MavState.CRITICAL
            else:
                status = MavState.ACTIVE if self._armed else MavState.STANDBY
            autopilot = M.MAV_AUTOPILOT_PX4
        else:
            if self._failsafe or self._bat_level >= 1:
                status = MavState.CRITICAL
            else:
                status = MavState.STANDBY if self._landed else MavState.ACTIVE
            autopilot = M.MAV_AUTOPILOT_ARDUPILOTMEGA
        return HeartbeatFields(
            autopilot=autopilot,
            base_mode=base,
            custom_mode=self._mode.custom_mode,
            system_status=status,
            armed=self._armed,
            mode_name=self._mode.name,
        )

    def landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE landed_state: ON_GROUND / TAKEOFF / IN_AIR / LANDING."""
        if self._landed:
            return LandedState.ON_GROUND
        if self._phase == "takeoff" and self._auto_flying():
            return LandedState.TAKEOFF
        if self._phase == "land" and self._auto_flying():
            return LandedState.LANDING
        return LandedState.IN_AIR

    def in_offboard_control(self) -> bool:
        """PX4: in OFFBOARD. ArduPilot: in GUIDED* with a live (not timed out) attitude target."""
        if self._px4:
            return self._mode.behaviour == Behaviour.OFFBOARD
        return (
            self._mode.behaviour in (Behaviour.GUIDED, Behaviour.GUIDED_NOGPS)
            and self._guided is not None
            and not self._guided_timed_out
        )

    def battery(self) -> BatteryState:
        """The battery model's last state."""
        return self.battery_model.state()

    def last_attitude_target(self) -> AttitudeTargetIn | None:
        """The last accepted SET_ATTITUDE_TARGET."""
        return self._last_target

    def streams_by_default(self) -> bool:
        """True when telemetry streams from boot (see the constructor)."""
        return self._stream_default

    # ==== extras beyond the protocol ============================================================
    @property
    def armed(self) -> bool:
        """True while armed."""
        return self._armed

    @property
    def mode(self) -> ModeSpec:
        """The current flight mode."""
        return self._mode

    @property
    def failsafe(self) -> bool:
        """True from a failsafe until a mode is commanded."""
        return self._failsafe

    @property
    def phase(self) -> str:
        """The automatic flight phase: idle, takeoff, hold, land, climb (RTL), return (RTL)."""
        return self._phase

    @property
    def params_version(self) -> int:
        """Changes whenever a parameter changes (rebuild the AttitudeStage params then)."""
        return self.params.version

    def attitude_params(self) -> AttitudeParams:
        """The attitude controller's parameters from the current BS_ROLL/PITCH/YAW_* values.

        The server should set ``AttitudeStage.params = fw.attitude_params()`` whenever
        :attr:`params_version` changed (or subscribe with ``fw.params.subscribe``).
        """
        self._refresh_params()
        assert self._att_params is not None
        return self._att_params

    def position_params(self) -> pos.PositionParams:
        """The firmware's own position-loop parameters (BS_POSX/POSY/POSZ_*)."""
        self._refresh_params()
        assert self._pos_params is not None
        return self._pos_params

    def set_rotor_speeds(
        self, rotor_speed_rad_s: np.ndarray, shaft_power_w: float | None = None
    ) -> None:
        """Measured rotor speeds [rad/s] for the battery's power draw (call before ``step``).

        ``shaft_power_w``: their :func:`rotor_shaft_power_w` [W] when the caller has it
        already (the server computes it for all vehicles in one call). Without any call
        the battery uses the rotor speeds implied by the commanded thrust.
        """
        self._rotor_speed_rad_s = np.array(rotor_speed_rad_s, dtype=float)
        self._shaft_power_w = shaft_power_w

    def observe(self, state: VehicleSnapshot) -> None:
        """The vehicle's state now, for a command handled between steps (a mode entry's
        braking point, a take-off's start): without it, the last ``step``'s state."""
        self._snap = state

    def set_shaft_power_w(self, shaft_power_w: float) -> None:
        """The rotors' :func:`rotor_shaft_power_w` [W] for the battery (call before ``step``).

        :meth:`set_rotor_speeds` with the power given, without the speeds (which the
        battery reads only when no power is given): the server's per-frame call.
        """
        self._shaft_power_w = shaft_power_w

    def estimator_ready(self, now_s: float) -> bool:
        """ArduPilot persona: "EKF/GPS" ready (``now_s >= SIM_EKF_READY_T``); PX4 always.

        The MAVLink layer may withhold LOCAL_POSITION_NED until then (checklist 11).
        """
        if self._px4:
            return True
        return now_s >= self.params.get("SIM_EKF_READY_T")

    # ==== commands ==============================================================================
    def _refuse(self, text: str) -> CommandOut:
        result = MavResult.TEMPORARILY_REJECTED if self._px4 else MavResult.FAILED
        return CommandOut(result, text[:STATUSTEXT_MAX])

    def _cmd_arm(self, p1: float, p2: float, now_s: float) -> CommandOut:
        force = math.isfinite(p2) and abs(p2 - ARM_FORCE_MAGIC) < 0.5
        if not math.isfinite(p1) or round(p1) not in (0, 1) or abs(p1 - round(p1)) > 1e-3:
            return CommandOut(MavResult.DENIED, f"Unsupported ARM_DISARM param1 {p1}")
        if round(p1) == 1:
            if self._armed:
                return CommandOut(MavResult.ACCEPTED)
            if self._terminated:
                return self._refuse("Arming denied: flight termination active")
            if not force:
                why = self._prearm_failure(now_s)
                if why:
                    return self._refuse(why)
            self._arm(now_s, force)
            return CommandOut(MavResult.ACCEPTED)
        if not self._armed:
            return CommandOut(MavResult.ACCEPTED)
        if not force and not self._landed:
            return self._refuse(
                "Disarming denied: not landed" if self._px4 else "Disarm: vehicle not landed"
            )
        if force and not self._landed:
            self._disarm(now_s, "Kill: motors off in flight", Severity.CRITICAL)
        else:
            self._disarm(now_s, "Disarmed by external command" if self._px4 else "Disarming motors")
        return CommandOut(MavResult.ACCEPTED)

    def _prearm_failure(self, now_s: float) -> str:
        """Why arming is refused now ("" when it may arm)."""
        px4 = self._px4
        if not self.estimator_ready(now_s):
            return "PreArm: waiting for EKF/GPS"
        if not self._mode.can_arm:
            return (
                f"Arming denied: not possible in {self._mode.label}"
                if px4
                else "Arm: Mode not armable"
            )
        if px4 and self._mode.behaviour == Behaviour.OFFBOARD and not self._offboard_ok(now_s):
            return "Arming denied: no offboard signal"
        if not self._landed:
            return "Arming denied: vehicle not landed" if px4 else "Arm: vehicle not landed"
        if self._failsafe:
            return "Arming denied: failsafe, select a mode" if px4 else "PreArm: failsafe active"
        bat = self.battery_model
        if px4:
            if bat.remaining_frac < self.params.get("BAT_LOW_THR"):
                return "Arming denied: low battery"
        else:
            arm_v = self.params.get("BATT_ARM_VOLT")
            if (
                self._arming_check(ARMING_CHECK_BATTERY)
                and arm_v > 0.0
                and bat.open_circuit_voltage_v() < arm_v
            ):
                return "PreArm: Battery below minimum arming voltage"
        return ""

    def _arming_check(self, bit: int) -> bool:
        """ArduPilot's ``AP_Arming::check_enabled``: ARMING_CHECK has bit 0 (all) or ``bit``.

        The PX4 table has no ARMING_CHECK: everything is checked.
        """
        if not self.params.has("ARMING_CHECK"):
            return True
        return bool(int(self.params.get("ARMING_CHECK")) & (ARMING_CHECK_ALL | bit))

    def _arm(self, now_s: float, forced: bool) -> None:
        self._armed = True
        self._arm_time_s = now_s
        self._took_off = False
        self._restart_controllers()
        if self._phase == "takeoff":
            self._shaper.reset(self._snap.pos_ned_m)
        text = "Armed by external command" if self._px4 else "Arming motors"
        self._emit(Severity.INFO, ("Forced: " if forced else "") + text)

    def _disarm(self, now_s: float, text: str, severity: Severity = Severity.INFO) -> None:
        self._armed = False
        self._emit(severity, text)

    def _terminate(self, now_s: float) -> None:
        if self._px4:
            self._terminated = True
        if self._armed:
            self._disarm(
                now_s,
                "Flight termination active" if self._px4 else "Disarming motors",
                Severity.CRITICAL,
            )

    def _request_mode(self, mode: ModeSpec, now_s: float) -> CommandOut:
        """A commanded mode change: checks, then enter (idempotent for the current mode)."""
        if not mode.selectable:
            return self._refuse(mode.reject_text)
        if mode.behaviour == Behaviour.UNFLYABLE and self._armed:
            return self._refuse(f"Mode change to {mode.name} failed: requires RC")
        if mode.needs_position and not self.estimator_ready(now_s):
            return self._refuse(f"Mode change to {mode.name} failed: need position")
        if mode.behaviour == Behaviour.OFFBOARD and not self._offboard_ok(now_s, entering=True):
            return self._refuse("Switching to Offboard is not possible: no signal")
        self._failsafe = False
        if mode == self._mode:
            return CommandOut(MavResult.ACCEPTED)
        self._enter_mode(mode)
        return CommandOut(MavResult.ACCEPTED)

    def _cmd_takeoff(self, p7: float, now_s: float) -> CommandOut:
        if self._px4:
            # as PX4's navigator (Takeoff::set_takeoff_position): param7 is AMSL; NaN
            # climbs MIS_TAKEOFF_ALT above where the vehicle is; a target below it is
            # accepted and held where it is ("not descending")
            height_m = -float(self._snap.pos_ned_m[2])
            if math.isfinite(p7):
                alt = p7 - self.home_alt_amsl_m
            else:
                alt = height_m + self.params.get("MIS_TAKEOFF_ALT")
                self._emit(
                    Severity.INFO,
                    f"Using default takeoff altitude: {self.params.get('MIS_TAKEOFF_ALT'):.1f} m",
                )
            if alt < height_m:
                alt = height_m
                self._emit(Severity.CRITICAL, "Already higher than takeoff altitude")
            mode = M.mode_for_behaviour(self.persona, Behaviour.TAKEOFF)
            self._failsafe = False
            if self._mode != mode:
                self._enter_mode(mode)
            self._start_takeoff(alt)
            return CommandOut(MavResult.ACCEPTED)
        if self._mode.behaviour != Behaviour.GUIDED:
            return self._refuse("Takeoff: mode is not GUIDED")
        if not self._armed:
            return self._refuse("Takeoff: not armed")
        if not self._landed:
            return self._refuse("Takeoff: already flying")
        if not (math.isfinite(p7) and p7 > 0.0):
            return self._refuse("Takeoff: bad altitude")
        self._guided = None
        self._start_takeoff(float(p7))
        return CommandOut(MavResult.ACCEPTED)

    # ==== modes and phases =======================================================================
    def _enter_mode(
        self, mode: ModeSpec, hold_goal: np.ndarray | None = None, restart: bool = True
    ) -> None:
        """Switch to ``mode`` and set up its automatic phase (not a check: callers check).

        ``restart=False`` keeps the reference and the position loop's integrators (the
        PX4 take-off handing over to Hold at the take-off point).
        """
        self._mode = mode
        s = self._snap
        if restart:
            self._yaw_rad = yaw_from_quat(s.q_frd_to_ned)
            self._restart_controllers()
        b = mode.behaviour
        if b in (Behaviour.GUIDED, Behaviour.GUIDED_NOGPS):
            self._guided = None
            self._vert_fresh = True
        if b in (Behaviour.HOLD, Behaviour.GUIDED):
            self._phase = "hold"
            self._goal = self._braking_point() if hold_goal is None else np.array(hold_goal)
        elif b == Behaviour.TAKEOFF:
            self._start_takeoff(self.params.get("MIS_TAKEOFF_ALT"))
        elif b == Behaviour.LAND:
            self._phase = "land"
            self._goal = self._braking_point()
        elif b == Behaviour.RTL:
            self._phase = "climb"
            g = self._braking_point()
            g[2] = min(g[2], -self._rtl_alt_m())
            self._goal = g
        else:
            self._phase = "idle"
        self._emit(Severity.INFO, f"Mode: {mode.label}")

    def _start_takeoff(self, alt_m: float) -> None:
        s = self._snap
        self._phase = "takeoff"
        self._goal = np.array([s.pos_ned_m[0], s.pos_ned_m[1], min(s.pos_ned_m[2], -alt_m)])
        self._shaper.reset(s.pos_ned_m, s.vel_ned_m_s if not self._landed else None)
        self._pos_sp_time_s = -math.inf

    def _restart_controllers(self) -> None:
        s = self._snap
        self._pstate = pos.reset()
        self._shaper.reset(s.pos_ned_m, None if self._landed else s.vel_ned_m_s)
        self._pos_sp_time_s = -math.inf
        self._vert_fresh = True

    def _braking_point(self) -> np.ndarray:
        """Where the vehicle stops from its current velocity with the shaper's deceleration."""
        s = self._snap
        if self._landed:
            return np.array(s.pos_ned_m, dtype=float)
        lim = self._limits()
        v = np.asarray(s.vel_ned_m_s, dtype=float)
        a = np.array([lim.a_xy_m_s2, lim.a_xy_m_s2, lim.a_z_m_s2])
        return np.asarray(s.pos_ned_m, dtype=float) + v * np.abs(v) / (2.0 * a)

    def _rtl_alt_m(self) -> float:
        if self._px4:
            return self.params.get("RTL_RETURN_ALT")
        return self.params.get("RTL_ALT") / 100.0

    def _position_controlled(self) -> bool:
        """True while the firmware's horizontal position loop flies (not guided angle)."""
        b = self._mode.behaviour
        if b in (Behaviour.OFFBOARD, Behaviour.GUIDED_NOGPS, Behaviour.UNFLYABLE):
            return False
        if b == Behaviour.GUIDED and self._guided is not None:
            return False
        return not (self._landed and self._phase in ("hold", "land", "idle"))

    def _auto_flying(self) -> bool:
        """True when the current phase is flown by the firmware's position loop."""
        b = self._mode.behaviour
        if b == Behaviour.GUIDED:
            return self._guided is None
        return b in (Behaviour.TAKEOFF, Behaviour.HOLD, Behaviour.LAND, Behaviour.RTL)

    # ==== supervision =============================================================================
    def _offboard_ok(self, now_s: float, entering: bool = False) -> bool:
        """PX4 offboard signal present (checklist 2.3, 3.3)."""
        t = self._last_target_time_s
        if t is None or now_s - t > self.params.get("COM_OF_LOSS_T"):
            return False
        rate = self.offboard_entry_min_rate_hz
        if entering and rate is not None:
            recent = sum(1 for x in self._target_times if now_s - x <= 1.0)
            return recent >= math.ceil(rate)
        return True

    def _check_offboard_loss(self, now_s: float) -> None:
        if self._mode.behaviour != Behaviour.OFFBOARD or self._offboard_ok(now_s):
            return
        hold = M.mode_for_behaviour(self.persona, Behaviour.HOLD)
        if self._armed:
            self._failsafe = True
            self._failsafe_since_s = now_s
            self._failsafe_acted = False
            self._emit(Severity.CRITICAL, "Failsafe: offboard lost, holding")
        else:
            self._emit(Severity.WARNING, "Offboard lost: switching to Hold")
        self._enter_mode(hold)

    def _check_failsafe_action(self, now_s: float) -> None:
        if not (self._failsafe and self._armed and not self._failsafe_acted):
            return
        if now_s - self._failsafe_since_s < self.params.get("COM_FAIL_ACT_T"):
            return
        self._failsafe_acted = True
        act = int(self.params.get("COM_OBL_RC_ACT"))
        if act == 3:
            self._emit(Severity.CRITICAL, "Failsafe: offboard lost, returning")
            self._enter_mode(M.mode_for_behaviour(self.persona, Behaviour.RTL))
        elif act == 4:
            self._emit(Severity.CRITICAL, "Failsafe: offboard lost, landing")
            self._enter_mode(M.mode_for_behaviour(self.persona, Behaviour.LAND))
        elif act == 6:
            self._emit(Severity.EMERGENCY, "Failsafe: offboard lost, terminating")
            self._terminate(now_s)
        elif act == 7:
            self._emit(Severity.CRITICAL, "Failsafe: offboard lost, disarming")
            self._disarm(now_s, "Disarmed by failsafe", Severity.CRITICAL)
        # 0 Position, 1 Altitude, 2 Stabilized need RC: PX4 without RC falls back to Hold,
        # and 5 is Hold: keep holding.

    def _check_guided_timeout(self, now_s: float) -> None:
        g = self._guided
        if g is None or self._guided_timed_out:
            return
        if now_s - self._guided_time_s > self.params.get("GUID_TIMEOUT"):
            self._guided_timed_out = True
            self._vert_fresh = self._vert_fresh or g.use_thrust
            q = self._snap.q_frd_to_ned if g.q_frd_to_ned is None else g.q_frd_to_ned
            self._yaw_rad = yaw_from_quat(q)
            self._emit(Severity.NOTICE, "Guided: attitude target timed out, holding")

    def _update_land_detector(self, now_s: float, s: VehicleSnapshot, dt_s: float) -> None:
        if self._landed:
            self._air_time_s = 0.0 if s.on_ground else self._air_time_s + dt_s
            if self._air_time_s >= TAKEOFF_DETECT_S:
                self._landed = False
                self._ground_time_s = 0.0
                if self._armed:
                    self._took_off = True
                    self._emit(Severity.INFO, "Takeoff detected")
            return
        vn, ve, vd = s.vel_ned_m_s.tolist()
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        low = not self._armed or self._last_thrust_norm < self._land_thrust_max_norm
        if s.on_ground and low and speed < LAND_SPEED_MAX_M_S:
            self._ground_time_s += dt_s
        else:
            self._ground_time_s = 0.0
        if self._ground_time_s >= (LAND_DETECT_S if self._armed else TAKEOFF_DETECT_S):
            self._landed = True
            self._landed_since_s = now_s
            self._air_time_s = 0.0
            if self._armed:
                self._emit(Severity.INFO, "Landing detected")

    def _auto_disarm(self, now_s: float) -> None:
        if not (self._armed and self._landed):
            return
        if self._px4:
            if self._took_off:
                t, since = self.params.get("COM_DISARM_LAND"), self._landed_since_s
                text = "Disarmed by landing"
            else:
                t, since = self.params.get("COM_DISARM_PRFLT"), self._arm_time_s
                text = "Disarmed by auto preflight disarming"
            if t > 0.0 and now_s - since >= t:
                self._disarm(now_s, text)
            return
        if self._phase == "land":
            self._disarm(now_s, "Disarming motors")
            return
        d = self.params.get("DISARM_DELAY")
        since = max(self._arm_time_s, self._landed_since_s)
        if d > 0.0 and now_s - since >= d:
            self._disarm(now_s, "Disarming motors")

    def _reject_setpoint(self, reason: str, now_s: float) -> SetpointVerdict:
        if now_s - self._last_warn_s >= SETPOINT_WARN_PERIOD_S:
            self._last_warn_s = now_s
            self._emit(Severity.WARNING, f"Setpoint rejected: {reason}")
        return SetpointVerdict(False, reason)

    def _emit(self, severity: Severity, text: str) -> None:
        self._events.append(StatusText(severity, text[:STATUSTEXT_MAX]))

    # ==== parameters, battery ===================================================================
    def _battery_config(self) -> BatteryConfig:
        p = self.params
        if self._px4:
            return BatteryConfig(
                cells=int(p.get("BAT1_N_CELLS")),
                capacity_mah=p.get("BAT1_CAPACITY"),
                v_cell_full=p.get("BAT1_V_CHARGED"),
                v_cell_empty=p.get("BAT1_V_EMPTY"),
                r_internal_ohm=p.get("BAT1_R_INTERNAL"),
            )
        return BatteryConfig(capacity_mah=max(p.get("BATT_CAPACITY"), 1.0))

    def _gains_from_params(self) -> GainsFile:
        p = self.params
        if not p.has(gain_name("ROLL", "K1")):
            return self.gains

        def axis(name: str) -> AxisGainsSpec:
            return AxisGainsSpec(*(p.get(gain_name(name, t)) for t in ("K1", "K2", "C1", "C2")))

        r, pi, y = (axis(a) for a in GAIN_AXES_ATTITUDE)
        x, yy, z = (axis(a) for a in GAIN_AXES_POSITION)
        g = self.gains
        return dataclasses.replace(
            g,
            attitude=dataclasses.replace(g.attitude, roll=r, pitch=pi, yaw=y),
            position=dataclasses.replace(g.position, x=x, y=yy, z=z),
        )

    def _refresh_params(self) -> None:
        if self._cache_version == self.params.version:
            return
        self._cache_version = self.params.version
        g = self._gains_from_params()
        self._att_params = attitude_params(g, self.airframe, strict=False)
        self._pos_params = position_params(g, self.airframe, "max_thrust", strict=False)
        vert = VerticalController(self._pos_params)
        if self._vert is not None:
            vert.z_ref_m, vert.vz_ref_m_s = self._vert.z_ref_m, self._vert.vz_ref_m_s
            vert.integral = self._vert.integral
        self._vert = vert
        cfg = self._battery_config()
        if hasattr(self, "battery_model") and cfg != self.battery_model.config:
            self.battery_model.reconfigure(cfg)
        names = (
            ((1, "BAT_LOW_THR"), (2, "BAT_CRIT_THR"), (3, "BAT_EMERGEN_THR"))
            if self._px4
            else ((1, "BATT_LOW_VOLT"), (2, "BATT_CRT_VOLT"))
        )
        self._bat_thresholds = tuple((lvl, self.params.get(name)) for lvl, name in names)
        """(level, threshold) of the battery warnings: PX4 state of charge, ArduPilot [V]"""

    def _update_battery(self, dt_s: float) -> None:
        if self._shaft_power_w is not None:
            p_w = self._shaft_power_w
        elif self._rotor_speed_rad_s is not None:
            d = self.airframe.rotor.drag_torque_coeff_n_m_s2
            p_w = rotor_shaft_power_w(d, self._rotor_speed_rad_s)
        else:
            d = self.airframe.rotor.drag_torque_coeff_n_m_s2
            t_rotor = self._last_thrust_norm * self.airframe.max_rotor_thrust_n
            omega = math.sqrt(max(t_rotor, 0.0) / self.airframe.rotor.thrust_coeff_n_s2)
            p_w = 4.0 * d * omega**3
        self.battery_model.draw(dt_s, p_w)
        level = 0
        if self._px4:
            frac = self.battery_model.remaining_frac
            for lvl, thr in self._bat_thresholds:
                if frac < thr:
                    level = lvl
        else:
            v = self.battery_model.open_circuit_voltage_v()
            for lvl, thr in self._bat_thresholds:
                if thr > 0.0 and v < thr:
                    level = lvl
        if level > self._bat_level:
            texts = (
                {
                    1: "Low battery level!",
                    2: "Critical battery level!",
                    3: "Emergency battery level!",
                }
                if self._px4
                else {1: "Battery 1 is low", 2: "Battery 1 is critical"}
            )
            sev = {1: Severity.WARNING, 2: Severity.CRITICAL, 3: Severity.EMERGENCY}[level]
            self._emit(sev, texts[level])
        self._bat_level = level

    # ==== set-points ============================================================================
    def _limits(self, landing: bool = False) -> ShaperLimits:
        p = self.params
        alt = -float(self._shaper.pos_ned_m[2])
        if self._px4:
            v_dn = p.get("MPC_Z_V_AUTO_DN")
            if landing:
                a1, a2 = p.get("MPC_LAND_ALT1"), p.get("MPC_LAND_ALT2")
                v_land = p.get("MPC_LAND_SPEED")
                if alt <= a2:
                    v_dn = v_land
                elif alt < a1 and a1 > a2:
                    v_dn = v_land + (v_dn - v_land) * (alt - a2) / (a1 - a2)
            v_up = p.get("MPC_TKO_SPEED") if self._phase == "takeoff" else p.get("MPC_Z_V_AUTO_UP")
            return ShaperLimits(
                p.get("MPC_XY_CRUISE"), v_up, v_dn, p.get("MPC_ACC_HOR"), p.get("MPC_ACC_UP_MAX")
            )
        v_dn = p.get("WPNAV_SPEED_DN") / 100.0
        if landing:
            high = p.get("LAND_SPEED_HIGH") / 100.0
            v_dn = (
                p.get("LAND_SPEED") / 100.0
                if alt <= p.get("LAND_ALT_LOW") / 100.0
                else (high if high > 0.0 else v_dn)
            )
        v_xy = p.get("WPNAV_SPEED") / 100.0
        if self._mode.behaviour == Behaviour.RTL and p.get("RTL_SPEED") > 0.0:
            v_xy = p.get("RTL_SPEED") / 100.0
        return ShaperLimits(
            v_xy,
            p.get("WPNAV_SPEED_UP") / 100.0,
            v_dn,
            p.get("WPNAV_ACCEL") / 100.0,
            p.get("WPNAV_ACCEL_Z") / 100.0,
        )

    def _idle(self) -> RateSetpoint:
        """Armed on the ground: rotors at minimum, no attitude loop (no integrator wind-up)."""
        self._restart_controllers()
        return RateSetpoint(np.zeros(3), 0.0)

    def _setpoint(
        self, now_s: float, s: VehicleSnapshot, dt_s: float
    ) -> AttitudeSetpoint | RateSetpoint:
        b = self._mode.behaviour
        if b == Behaviour.OFFBOARD:
            return self._idle() if self._px4_sp is None else self._px4_sp.setpoint
        if b == Behaviour.GUIDED_NOGPS or (b == Behaviour.GUIDED and self._guided is not None):
            return self._guided_angle(s, dt_s)
        if b == Behaviour.UNFLYABLE:
            return self._idle()
        return self._auto(now_s, s, dt_s)

    def _auto(
        self, now_s: float, s: VehicleSnapshot, dt_s: float
    ) -> AttitudeSetpoint | RateSetpoint:
        if self._landed and self._phase in ("hold", "land", "idle"):
            return self._idle()
        if self._phase == "takeoff":
            if (
                self._shaper.at_goal(self._goal)
                and abs(s.pos_ned_m[2] - self._goal[2]) < ALT_REACHED_M
            ):
                if self._px4:
                    self._enter_mode(
                        M.mode_for_behaviour(self.persona, Behaviour.HOLD),
                        hold_goal=self._goal,
                        restart=False,
                    )
                else:
                    self._phase = "hold"
        elif self._phase == "climb":
            if (
                self._shaper.at_goal(self._goal)
                and abs(s.pos_ned_m[2] - self._goal[2]) < 2 * ALT_REACHED_M
            ):
                self._phase = "return"
                self._goal = np.array([0.0, 0.0, self._goal[2]])
        elif self._phase == "return":
            home_dist = float(np.hypot(s.pos_ned_m[0], s.pos_ned_m[1]))
            if self._shaper.at_goal(self._goal) and home_dist < HOME_REACHED_M:
                self._phase = "land"
                self._goal = np.array([0.0, 0.0, self._goal[2]])
        due = now_s - self._pos_sp_time_s >= self.position_period_s - 1e-9
        if self._pos_sp is None or due:
            # reference and position loop run together at the position-loop rate
            dt_pos = now_s - self._pos_sp_time_s if math.isfinite(self._pos_sp_time_s) else dt_s
            dt_pos = min(max(dt_pos, dt_s), 4.0 * self.position_period_s)
            landing = self._phase == "land"
            goal = self._goal
            if landing:  # descend until the land detector says landed
                goal = np.array([goal[0], goal[1], self._shaper.pos_ned_m[2] + 10.0])
            ref = self._shaper.step(goal, self._limits(landing), dt_pos, self._yaw_rad)
            out, self._pstate = pos.step(
                self.position_params(),
                self._pstate,
                pos.PositionInput(s.pos_ned_m, s.vel_ned_m_s, ref),
                dt_pos,
            )
            self._pos_sp = out.setpoint
            self._pos_sp_time_s = now_s
        assert self._pos_sp is not None
        return self._pos_sp

    def _guided_angle(self, s: VehicleSnapshot, dt_s: float) -> AttitudeSetpoint | RateSetpoint:
        """ArduCopter guided angle control (GUIDED with a target, or GUIDED_NOGPS)."""
        g = self._guided
        if g is None or self._guided_timed_out:
            # no target yet (GUIDED_NOGPS entry) or timed out: level, hold altitude
            q_level = quat_from_euler_zyx(0.0, 0.0, self._yaw_rad)
            g = GuidedAngleTarget(q_level, np.zeros(3), False)
        if g.use_thrust:
            thrust_norm = min(max(g.thrust_norm, 0.0), 1.0)
            self._vert_fresh = True
        else:
            vert = self._vert
            assert vert is not None
            if self._landed and g.climb_rate_m_s <= 0.0:
                self._vert_fresh = True
                return self._idle()
            if self._vert_fresh:
                vert.reset(float(s.pos_ned_m[2]), 0.0 if self._landed else float(s.vel_ned_m_s[2]))
                self._vert_fresh = False
            cos_tilt = float(rotation_matrix(s.q_frd_to_ned)[2, 2])
            thrust_n = vert.step(
                g.climb_rate_m_s,
                self.params.get("WPNAV_ACCEL_Z") / 100.0,
                float(s.pos_ned_m[2]),
                float(s.vel_ned_m_s[2]),
                cos_tilt,
                dt_s,
            )
            thrust_norm = min(max(thrust_n / self.airframe.max_thrust_n, 0.0), 1.0)
        rates = g.rates_frd_rad_s
        if g.q_frd_to_ned is None:
            return RateSetpoint(rates, thrust_norm)
        ff = rates if np.any(rates != 0.0) else None
        return AttitudeSetpoint(g.q_frd_to_ned, thrust_norm, rates_ff_frd_rad_s=ff)
