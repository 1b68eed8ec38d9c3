"""The SITL server: one physics world, N emulated autopilots, N MAVLink endpoints, one clock.

One frame of the loop is one attitude-loop period (default 4 ms, 250 Hz),
read top to bottom like ArduPilot's ``SIM_Multicopter::update``:

1. every endpoint reads its sockets (commands, set-points, params) into its firmware
   (realtime, speedup; lockstep reads them between ticks, see ``_wait_for_answers``);
2. every firmware steps its state machine and picks a set-point;
3. the attitude law and mixer of all vehicles turn the set-points into PWM (one
   numba call, sitl_sim/firmware/fleet_attitude.py);
4. the world integrates ``physics_per_attitude`` RK4 steps with that PWM held;
5. contacts (vehicle-vehicle, vehicle-obstacle) are checked and reported;
6. every endpoint publishes the telemetry that is due at the new time.

The clock (sitl_sim/clock.py) then paces the loop: sleep to wall time (realtime,
speedup). Lockstep runs the same steps vehicle by vehicle instead, each vehicle as soon
as its own companion has answered (sitl_sim/lockstep.py).
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from companion.control.attitude import AttitudeParams, AttitudeSetpoint
from companion.control.gains import GainsFile
from sitl_sim.clock import ClockConfig, Pacer
from sitl_sim.closed_loop import LoopRates
from sitl_sim.firmware.api import Persona, Severity, VehicleSnapshot
from sitl_sim.firmware.battery import fleet_rotor_shaft_power_w
from sitl_sim.firmware.commander import VehicleFirmware
from sitl_sim.firmware.fleet_attitude import FleetAttitude
from sitl_sim.firmware.params import ParamStore
from sitl_sim.frames_kernel import fly_frames
from sitl_sim.lockstep import Pipeline
from sitl_sim.mavlink.endpoint import PortPlan, VehicleEndpoint, check_fleet_ports
from sitl_sim.mavlink.telemetry import TelemetrySnapshot
from sitl_sim.physics import layout as L
from sitl_sim.physics.wind import Wind
from sitl_sim.physics.world import World
from sitl_sim.runlog import RunLog
from sitl_sim.world_config import ContactMonitor, Obstacle
from uavcore.airframe import Airframe
from uavcore.geo import GeoPoint, geodetic_from_ned

_ZEROS_4, _ONES_4 = np.zeros(4), np.ones(4)
"""the actuator range's bounds, one per rotor (array-array ufuncs are faster)"""


START_CHECK_FRAMES = 25
"""Real time, speed-up: every this many frames (0.1 s at 250 Hz) the loop looks whether
every vehicle has had its first set-point (``RunSummary.start_wait_s``), not every frame:
a vehicle that never gets one (a GCS-only vehicle) would make it an O(N) scan per frame
for the whole run."""


@dataclass(frozen=True)
class SitlConfig:
    """Everything a SITL run needs (the CLI builds it from arguments).

    Attributes:
        airframes: one per vehicle.
        gains: one per vehicle (the firmware's attitude gains, BS_* params' defaults).
        start_ned_m: (N, 3) start positions in the world frame (origin = ``home``) [m].
        start_yaw_rad: (N,) start headings [rad].
        home: the world home (vehicle i's own home is its start point on the ground).
        persona: "px4" or "ardupilot".
        clock: real time / speed-up / lockstep.
        rates: physics and attitude-loop rates (position_hz unused here).
        ports: the UDP port scheme.
        signing_key: key file for MAVLink 2 signing (all vehicles), or None.
        log_dir: run log folder (events, state CSV, one tlog per vehicle), or None.
        param_dir: folder for persisted parameters (vehicle<i>.json), or None.
        obstacles: box obstacles of the world.
        wind: the wind field.
        duration_s: stop after this much simulated time (None: until interrupted).
        ap_stream_default: ArduPilot persona streams without being asked (for MAVSDK).
        lockstep_vehicles: indices taking part in lockstep (None: all).
    """

    airframes: tuple[Airframe, ...]
    gains: tuple[GainsFile, ...]
    start_ned_m: np.ndarray
    start_yaw_rad: np.ndarray
    home: GeoPoint = field(default_factory=lambda: GeoPoint(47.397742, 8.545594, 488.0))
    persona: Persona = Persona.PX4
    clock: ClockConfig = field(default_factory=ClockConfig)
    rates: LoopRates = field(default_factory=LoopRates)
    ports: PortPlan = field(default_factory=PortPlan)
    signing_key: Path | None = None
    log_dir: Path | None = None
    param_dir: Path | None = None
    obstacles: tuple[Obstacle, ...] = ()
    wind: Wind = field(default_factory=Wind)
    duration_s: float | None = None
    ap_stream_default: bool = False
    lockstep_vehicles: tuple[int, ...] | None = None

    @property
    def n(self) -> int:
        return len(self.airframes)


@dataclass
class RunSummary:
    """How a run went (printed by the CLI, asserted by tests)."""

    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    frames: int = 0
    contacts: int = 0
    lockstep_dropouts: int = 0
    lockstep_ended: int = 0
    """participants no longer waited for because their companion said it powers off"""
    reason: str = ""
    start_wait_s: float = 0.0
    """wall time [s] of ``wall_time_s`` before every vehicle had its first set-point (the
    companions' start-up). Lockstep: the world waited for them before its first tick.
    Real time, speed-up: the world ran meanwhile; 0 while some vehicle has none."""
    start_sim_s: float = 0.0
    """the simulated time [s] at that moment (lockstep: when the world started)"""
    paced_lost_s: float = 0.0
    """real time, speed-up: simulated time [s] the clock gave up on, in all, each time it
    fell more than a second behind its pace (``Pacer.lost_s``)"""
    loop_cpu_s: float = 0.0
    """this process's CPU time (user + system) from ``start_wait_s`` (every vehicle has
    had its first set-point; before it, if none ever has) to the loop's end [s]"""

    @property
    def cpu_ms_per_sim_s(self) -> float:
        """``loop_cpu_s`` per simulated second flown since the world started [ms/s]."""
        sim_s = self.sim_time_s - self.start_sim_s
        return 1000.0 * self.loop_cpu_s / sim_s if sim_s > 0 else float("nan")

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("nan")

    @property
    def flight_factor(self) -> float:
        """Simulated s per wall s since every vehicle had its first set-point: the
        real-time factor without the companions' start-up (``real_time_factor`` if no
        vehicle ever had one). Lockstep: since the world started. Real time: 1.00 when
        the world kept up with the wall clock in flight (a little more if it was under
        a second behind then and caught up; it does not run ahead)."""
        wall_s = self.wall_time_s - self.start_wait_s
        return (self.sim_time_s - self.start_sim_s) / wall_s if wall_s > 0 else float("nan")


def _warm_up_kernels(cfg: SitlConfig, params: AttitudeParams) -> None:
    """One call of each of the frame's numba kernels (attitude + mixer, RK4, contacts;
    in lockstep also a tick's frames in one call) on a throwaway one-vehicle copy, so
    they are compiled or loaded from the cache now."""
    af = cfg.airframes[0]
    world = World((af,), np.zeros((1, 3)), [0.0], wind=cfg.wind, dt_s=1.0 / cfg.rates.physics_hz)
    attitude = FleetAttitude((af,), [params])
    attitude.set_setpoint(0, AttitudeSetpoint(np.array([1.0, 0.0, 0.0, 0.0]), 0.5))
    world.set_pwm(attitude.step(world.state, 1.0 / cfg.rates.attitude_hz))
    world.step(cfg.rates.physics_per_attitude)
    if cfg.clock.kind == "lockstep":  # its ticks only (first compile about 3 s, then 0.2 s)
        ppa, rows = cfg.rates.physics_per_attitude, np.zeros(1, dtype=np.int64)
        fly_frames(world, attitude, rows, world.steps, 1, ppa, 1.0 / cfg.rates.attitude_hz,
                   np.zeros((1, 1, L.STATE_SIZE)), np.zeros((1, 1, 4)))  # fmt: skip
    radii = np.full(2, 1.25 * af.body.arm_length_m)  # a pair, so the pair test runs too
    ContactMonitor(radii, cfg.obstacles).update(np.array([[0.0, 0.0, -5.0], [0.0, 50.0, -5.0]]))


class Sitl:
    """A running SITL world. Build, then :meth:`run` (or drive :meth:`frame` in tests)."""

    def __init__(self, cfg: SitlConfig) -> None:
        if cfg.n < 1:
            raise ValueError("vehicles: need at least 1")
        check_fleet_ports(cfg.n, cfg.ports)
        frames = cfg.clock.lockstep_period_s * cfg.rates.attitude_hz
        if cfg.clock.kind == "lockstep" and abs(frames - round(frames)) > 1e-6:
            raise ValueError(
                f"lockstep period {cfg.clock.lockstep_period_s * 1e3:g} ms must be a whole number "
                f"of attitude-loop periods ({1e3 / cfg.rates.attitude_hz:g} ms)"
            )
        self.cfg = cfg
        self.rates = cfg.rates
        self.dt_att = 1.0 / cfg.rates.attitude_hz
        self.world = World(
            cfg.airframes,
            np.asarray(cfg.start_ned_m, dtype=float),
            list(cfg.start_yaw_rad),
            wind=cfg.wind,
            dt_s=1.0 / cfg.rates.physics_hz,
        )
        # each vehicle's home is its start point on the ground
        self.home_offset_ned_m = np.asarray(cfg.start_ned_m, dtype=float).copy()
        self.home_offset_ned_m[:, 2] = 0.0
        self.log = RunLog(cfg.log_dir, cfg.n)
        self.firmwares: list[VehicleFirmware] = []
        self.endpoints: list[VehicleEndpoint] = []
        self._params_version: list[int] = []
        self.now_s = 0.0
        try:
            for i in range(cfg.n):
                home_i = GeoPoint(*geodetic_from_ned(self.home_offset_ned_m[i], cfg.home))
                persist = cfg.param_dir / f"vehicle{i}.json" if cfg.param_dir else None
                params = ParamStore(cfg.persona, cfg.gains[i], sysid=i + 1, persist_path=persist)
                fw = VehicleFirmware(
                    cfg.persona,
                    cfg.airframes[i],
                    cfg.gains[i],
                    params,
                    sysid=i + 1,
                    stream_by_default=True if cfg.ap_stream_default else None,
                    home_alt_amsl_m=home_i.alt_m,
                )
                self.firmwares.append(fw)
                self._params_version.append(fw.params_version)
            # compile (or load) the numba kernels before any socket is bound: a launcher
            # waits for the ports, so a cold cache (first run after a clone: seconds) is
            # not spent inside the clients' connect timeouts, at the first frame
            _warm_up_kernels(cfg, self.firmwares[0].attitude_params())
            for i, fw in enumerate(self.firmwares):
                home_i = GeoPoint(*geodetic_from_ned(self.home_offset_ned_m[i], cfg.home))
                tlog = cfg.log_dir / f"vehicle{i}.tlog" if cfg.log_dir else None
                self.endpoints.append(
                    VehicleEndpoint(
                        i,
                        cfg.persona,
                        fw,
                        home_i,
                        sysid=i + 1,
                        ports=cfg.ports,
                        signing=cfg.signing_key,
                        tlog_path=tlog,
                    )
                )
            self.attitude = FleetAttitude(
                cfg.airframes, [fw.attitude_params() for fw in self.firmwares]
            )
            """every vehicle's attitude law and mixer, stepped in one call per frame"""
        except BaseException:
            self.close()
            raise
        self._drag_n_m_s2 = np.array([a.rotor.drag_torque_coeff_n_m_s2 for a in cfg.airframes])
        motors = [a.motor for a in cfg.airframes]
        self._pwm_min_us = [np.full(4, m.pwm_min_us) for m in motors]
        self._pwm_range_us = [np.full(4, m.pwm_max_us - m.pwm_min_us) for m in motors]
        """per vehicle, PWM min and max - min as arrays [us] (array-array ufuncs are faster)"""
        self._lockstep = cfg.clock.kind == "lockstep"
        outer = round(self.firmwares[0].position_period_s * cfg.rates.attitude_hz)
        self._outer_frames = max(1, outer)
        """attitude frames per period of the firmware's position loop (50 Hz: 5 at 250 Hz):
        every firmware steps at the first frame of each"""
        self._fw_every = [fw.step_every_frame for fw in self.firmwares]
        self._fw_input = [True] * cfg.n
        """per vehicle: a MAVLink message was handled since its firmware's last step"""
        self._fw_last_s: list[float | None] = [None] * cfg.n
        """per vehicle: the time of its firmware's last step [s]"""
        for i, ep in enumerate(self.endpoints):
            ep.before_command = partial(self._observe, i)
        self._telemetry_of = [partial(self._telemetry, i) for i in range(cfg.n)]
        self._socks = [sock for ep in self.endpoints for sock in ep.sockets()]
        self._owner = {sock.fileno(): ep for ep in self.endpoints for sock in ep.sockets()}
        """each socket's endpoint, by file descriptor (select tells which have data)"""
        radii = np.array([1.25 * a.body.arm_length_m for a in cfg.airframes])
        self.contacts = ContactMonitor(radii, cfg.obstacles)
        self.summary = RunSummary()
        self.participants = (
            set(range(cfg.n)) if cfg.lockstep_vehicles is None else set(cfg.lockstep_vehicles)
        )
        self.pipeline: Pipeline | None = None
        """the lockstep loop, once :meth:`run` has started it (sitl_sim/lockstep.py)"""
        self.dropped: set[int] = set()
        self._drop_stamp: dict[int, int] = {}
        for ep in self.endpoints:  # an at-rest picture at t = 0 (heartbeat first)
            ep.publish(0.0, self._telemetry(ep.index))

    # --- one frame -------------------------------------------------------------------------

    def _snapshot(self, i: int) -> VehicleSnapshot:
        x = self.world.state[i].copy()  # one private copy; the fields are views of it
        return VehicleSnapshot(
            pos_ned_m=x[L.POS] - self.home_offset_ned_m[i],
            vel_ned_m_s=x[L.VEL],
            q_frd_to_ned=x[L.QUAT],
            rates_frd_rad_s=x[L.RATES],
            on_ground=float(x[2]) >= self.world.ground_down_m - 1e-6,
        )

    def _snapshots(self, rows: np.ndarray | None = None) -> list[VehicleSnapshot]:
        """``_snapshot(i)`` of every vehicle (or of ``rows``, in that order), from one copy
        of the world state.

        The same values; each vehicle's fields are views of its own rows of that copy
        (a firmware keeps its last snapshot: it must not change with the world).
        """
        if rows is None:
            x = self.world.state.copy()
            pos = x[:, L.POS] - self.home_offset_ned_m
        else:
            x = self.world.state[rows]  # a copy
            pos = x[:, L.POS] - self.home_offset_ned_m[rows]
        ground_m = self.world.ground_down_m - 1e-6
        ground = [d >= ground_m for d in x[:, 2].tolist()]  # Python floats: as _snapshot
        vel, quat, rates = x[:, L.VEL], x[:, L.QUAT], x[:, L.RATES]
        return [
            VehicleSnapshot.of(pos[i], vel[i], quat[i], rates[i], ground[i])
            for i in range(len(ground))
        ]

    def _step_firmwares(self, rows: np.ndarray | None, now: float, frame: int) -> None:
        """Step the firmware of every vehicle (or of ``rows``) due in attitude frame
        ``frame`` (the world's frame count) at ``now`` [s] on the world state as it is:
        new parameters to the attitude law, shaft power, the state machine, its
        STATUSTEXTs (sent and logged), the set-point for the attitude law.

        Due: every vehicle at a frame that starts a position-loop period; otherwise only
        a firmware that wants every frame (``step_every_frame``) or that was given a
        MAVLink message since its last step (``_fw_input``). The others' attitude law
        keeps its set-point (sitl_sim/firmware/commander.py module doc)."""
        every = self._fw_every
        if frame % self._outer_frames == 0:
            if rows is None:
                order: range | list[int] = range(len(self.firmwares))
            else:
                order = rows.tolist()
        else:
            due = self._fw_input
            order = [i for i in (range(len(every)) if rows is None else rows.tolist())
                     if every[i] or due[i]]  # fmt: skip
            if not order:
                return
            if rows is not None or len(order) < len(every):
                rows = np.array(order, dtype=np.int64)
        state = self.world.state
        if rows is None:
            shaft = fleet_rotor_shaft_power_w(self._drag_n_m_s2, state[:, L.ROTOR])
        else:
            shaft = fleet_rotor_shaft_power_w(self._drag_n_m_s2[rows], state[rows, L.ROTOR])
        shaft_power_w = shaft.tolist()
        snaps = self._snapshots(rows)
        attitude, versions = self.attitude, self._params_version
        last_s, fw_input, dt_att = self._fw_last_s, self._fw_input, self.dt_att
        for k, i in enumerate(order):
            fw = self.firmwares[i]
            if fw.params_version != versions[i]:
                attitude.set_params(i, fw.attitude_params())
                versions[i] = fw.params_version
            fw.set_shaft_power_w(shaft_power_w[k])
            last = last_s[i]
            last_s[i] = now
            fw_input[i] = False
            out = fw.step(now, snaps[k], dt_att if last is None else now - last)
            for ev in out.events:
                self.endpoints[i].send_statustext(ev.severity, ev.text, now)
                self.log.event(now, i, "statustext", ev.text, severity=int(ev.severity))
            attitude.set_setpoint(i, out.setpoint)

    def _observe(self, i: int) -> None:
        """Vehicle i's firmware sees the world now (a command is about to be handled)."""
        self.firmwares[i].observe(self._snapshot(i))

    def poll(self, ep: VehicleEndpoint, now_s: float) -> None:
        """``ep.poll(now_s)``; a message handled makes its firmware step at the next frame."""
        if ep.poll(now_s):
            self._fw_input[ep.index] = True

    def _telemetry(self, i: int, t_s: float | None = None) -> TelemetrySnapshot:
        """Vehicle i's telemetry snapshot, stamped ``t_s`` [s] (default: the world time)."""
        return self._telemetry_from(i, t_s, self.world.state, self.world.pwm_us)

    def _telemetry_from(
        self, i: int, t_s: float | None, state: np.ndarray, pwm_us: np.ndarray
    ) -> TelemetrySnapshot:
        """:meth:`_telemetry` from ``state`` (N, STATE_SIZE) and ``pwm_us`` (N, 4) instead
        of the world's (a frame recorded by sitl_sim/frames_kernel.py)."""
        x = state[i].copy()  # one private copy; the fields are views of it
        pwm = pwm_us[i].copy()
        pwm_min_us, pwm_range_us = self._pwm_min_us[i], self._pwm_range_us[i]
        norm = (pwm - pwm_min_us) / pwm_range_us  # elementwise: as with the scalars
        np.maximum(norm, _ZEROS_4, out=norm)  # np.clip, without its overhead
        np.minimum(norm, _ONES_4, out=norm)
        return TelemetrySnapshot(
            time_s=self.now_s if t_s is None else t_s,
            pos_ned_m=x[L.POS] - self.home_offset_ned_m[i],
            vel_ned_m_s=x[L.VEL],
            q_frd_to_ned=x[L.QUAT],
            rates_frd_rad_s=x[L.RATES],
            servo_pwm_us=pwm,
            actuator_norm=norm,
        )

    def frame(self) -> None:
        """Advance the world by one attitude period (see the module doc).

        In lockstep the sockets are read at tick boundaries only (``_wait_for_answers``):
        the participants are waiting for the tick's telemetry then, and whatever else
        arrives during a tick is handled at its end, in the order received.
        """
        now = self.now_s
        if not self._lockstep:  # only the endpoints with data (one select, not N reads)
            ready = select.select(self._socks, [], [], 0.0)[0]
            for ep in dict.fromkeys(self._owner[s.fileno()] for s in ready):
                self.poll(ep, now)
        state = self.world.state
        attitude = self.attitude
        self._step_firmwares(None, now, self.world.steps // self.rates.physics_per_attitude)
        self.world.set_pwm(attitude.step(state, self.dt_att))
        self.world.step(self.rates.physics_per_attitude)
        self.now_s = self.world.time_s
        self.summary.frames += 1
        for c in self.contacts.update(self.world.state[:, L.POS]):
            self._report_contact(c.kind, c.a, c.b, c.distance_m)
        flush = not self._lockstep  # lockstep: the whole tick goes out at its end (run)
        for ep, snap in zip(self.endpoints, self._telemetry_of, strict=True):
            ep.publish(self.now_s, snap, flush)
        if self.log.state_due(self.now_s):
            # taken now, written after the tick's telemetry in lockstep (run), else at once
            self.log.take_state(
                self.now_s,
                self.world.state,
                self.world.pwm_us,
                [fw.armed for fw in self.firmwares],
                [fw.mode.name for fw in self.firmwares],  # heartbeat().mode_name
            )
            if not self._lockstep:
                self.log.write_taken()

    def _report_contact(
        self, kind: str, a: int, b: int, dist: float, pending: list[list[str]] | None = None
    ) -> None:
        """Count and log a contact that started now (``now_s``) and tell the vehicles:
        at once, or, given ``pending`` (per vehicle), at their next step (pipelined)."""
        self.summary.contacts += 1
        if kind == "vehicle":
            texts = {a: f"Collision with vehicle {b + 1}", b: f"Collision with vehicle {a + 1}"}
        else:
            name = self.cfg.obstacles[b].name or f"obstacle {b}"
            texts = {a: f"Collision with {name}"}
        for i, text in texts.items():
            if pending is None:
                self.endpoints[i].send_statustext(Severity.CRITICAL, text, self.now_s)
            else:
                pending[i].append(text)
        self.log.event(self.now_s, a, "collision", texts[a], other=b, with_=kind, distance_m=dist)

    # --- lockstep --------------------------------------------------------------------------

    def _answered(self, i: int) -> bool:
        stamp = self.endpoints[i].last_setpoint_time_boot_ms
        return stamp is not None and stamp >= round(self.now_s * 1000.0)

    def _wait_for_answers(self, deadline_s: float) -> None:
        """Lockstep: poll until every participant answered the current tick (or drop it).

        A dropped participant rejoins as soon as it sends a set-point newer than the
        last one it had sent when it was dropped; the next tick then waits for it again.
        (Requiring it to catch up with the current tick would never happen: while it is
        out, nothing paces the world.)

        This is where lockstep reads the sockets (``frame`` does not): once on entry,
        for everybody, participants or not (every endpoint with data is polled, every
        other one flushed: what its poll would do), then whenever data arrives until
        the answers are in.
        """
        owner, socks, endpoints = self._owner, self._socks, self.endpoints
        # every endpoint's poll, for those with nothing to read only its flush: one select
        # instead of N reads that find nothing (the lockstep usual: answers come later)
        with_data = dict.fromkeys(owner[s.fileno()] for s in select.select(socks, [], [], 0.0)[0])
        for ep in self.endpoints:
            if ep in with_data:
                self.poll(ep, self.now_s)
            else:
                ep.flush()
        now_ms = round(self.now_s * 1000.0)  # _answered's threshold
        while True:
            self._rejoin_returned()
            dropped = self.dropped
            waiting = [
                i
                for i in sorted(self.participants)
                if i not in dropped
                and not (
                    (stamp := endpoints[i].last_setpoint_time_boot_ms) is not None
                    and stamp >= now_ms
                )
            ]
            waiting = self._drop_powered_off(waiting)
            if not waiting:
                return
            remaining = deadline_s - time.monotonic()
            if remaining <= 0.0:
                for i in waiting:
                    self._drop(i)
                return
            ready, _, _ = select.select(socks, [], [], min(remaining, 0.1))
            # only the endpoints that have data: with N vehicles, N answers each waking
            # the loop would otherwise cost N x N empty reads per tick
            for ep in dict.fromkeys(owner[s.fileno()] for s in ready):
                self.poll(ep, self.now_s)

    def _drop(self, i: int) -> None:
        """Participant i was silent for the lockstep timeout, or said it powers off: the
        world goes on without it."""
        self.dropped.add(i)
        ep = self.endpoints[i]
        stamp = ep.last_setpoint_time_boot_ms
        self._drop_stamp[i] = -1 if stamp is None else stamp
        if ep.client_powered_off:  # it said goodbye: the usual end, not a fault
            self.summary.lockstep_ended += 1
            severity, text = Severity.INFO, "Lockstep: companion ended, no longer waited for"
        else:
            self.summary.lockstep_dropouts += 1
            severity, text = Severity.WARNING, "Lockstep: companion silent, continuing without it"
        ep.send_statustext(severity, text, self.now_s)
        self.log.event(self.now_s, i, "lockstep", text)

    def _drop_powered_off(self, waiting: list[int]) -> list[int]:
        """Drop the participants of ``waiting`` whose companion said it powers off (no
        timeout for them: they will not answer); the others, still waited for."""
        still = []
        for i in waiting:
            if self.endpoints[i].client_powered_off:
                self._drop(i)
            else:
                still.append(i)
        return still

    def _rejoin_returned(self) -> None:
        """Dropped participants that sent a set-point newer than their last one when
        dropped take part again (the world waits for them from their next tick on)."""
        for i in list(self.dropped):
            stamp = self.endpoints[i].last_setpoint_time_boot_ms
            if stamp is not None and stamp > self._drop_stamp.get(i, -1):
                self.dropped.discard(i)
                self.log.event(self.now_s, i, "lockstep", "rejoined lockstep")

    # --- the run ---------------------------------------------------------------------------

    def run(
        self, progress: Callable[[Sitl], None] | None = None, progress_period_s: float = 2.0
    ) -> RunSummary:
        """Run until ``duration_s`` of simulated time (or KeyboardInterrupt from the caller)."""
        clock = self.cfg.clock
        lockstep = clock.kind == "lockstep"
        wall0 = time.monotonic()
        next_progress = wall0 + progress_period_s
        frames_per_tick = max(1, round(clock.lockstep_period_s * self.rates.attitude_hz))
        pacer = Pacer(clock.factor)
        pacer.restart(self.now_s)
        cpu0 = time.process_time()
        try:
            if lockstep:
                self._wait_for_answers(time.monotonic() + clock.lockstep_start_timeout_s)
                self.summary.start_wait_s = time.monotonic() - wall0
                self.summary.start_sim_s = self.now_s
                cpu0 = time.process_time()
                self.pipeline = Pipeline(self, frames_per_tick)
                self.pipeline.run(clock.lockstep_timeout_s, progress, progress_period_s, wall0)
            else:
                endpoints = self.endpoints
                started = False
                while self.cfg.duration_s is None or self.now_s < self.cfg.duration_s - 1e-9:
                    self.frame()
                    if (
                        not started
                        and self.summary.frames % START_CHECK_FRAMES == 0
                        and all(ep.last_setpoint_time_boot_ms is not None for ep in endpoints)
                    ):  # every vehicle's companion flies it: the flight from here on
                        started = True
                        self.summary.start_wait_s = time.monotonic() - wall0
                        self.summary.start_sim_s = self.now_s
                        cpu0 = time.process_time()
                    pacer.wait_until(self.now_s)
                    if progress is not None and time.monotonic() >= next_progress:
                        next_progress += progress_period_s
                        self.summary.sim_time_s = self.now_s
                        self.summary.wall_time_s = time.monotonic() - wall0
                        progress(self)
            self.summary.reason = "duration reached"
        finally:
            self.summary.sim_time_s = self.now_s
            self.summary.wall_time_s = time.monotonic() - wall0
            self.summary.loop_cpu_s = time.process_time() - cpu0
            self.summary.paced_lost_s = pacer.lost_s
        return self.summary

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
        self.log.close()
