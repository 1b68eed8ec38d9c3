"""Wiring: a fleet config -> link, clock, sequence, loop, logs -> an exit status.

``run_flight(config_path, check=False)`` is what ``companion --config FILE [--check]``
calls. Steps before the loop: load the config (ConfigError -> exit 2 in the CLI), make
the run folder, connect (udpout/tcp/serial speak first with our HEARTBEAT; in lockstep
also an idle setpoint stamped 0, which answers the SITL's tick 0), wait for the
autopilot's HEARTBEAT (``connect_timeout_s`` of wall time), identify it against the
profile, then run :class:`companion.runtime.loop.FlightLoop`. SIGINT/SIGTERM are turned
into the ``signal`` failsafe (a second one ends at once). The summary is written
whatever happens; an unexpected exception is logged with its traceback in
``events.log``, answered with a hold when flying, and gives exit status 1.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import time
import traceback
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from companion.config import LoadedConfig, load_config, mavsdk_url, parse_url
from companion.formation.plan import troop_plan
from companion.link.api import AttitudeCommand
from companion.link.profiles import PROFILES, autopilot_name
from companion.link.pymavlink_link import PymavlinkLink
from companion.link.telemetry import TelemetrySnapshot, VehicleState, state_in_mission_frame
from companion.runtime.clock import AutopilotTicker, Ticker, WallTicker
from companion.runtime.failsafe import ExitCode, FailsafeMonitor
from companion.runtime.guard import IDLE_Q, SetpointGuard
from companion.runtime.logs import RunLogs, make_run_dir
from companion.runtime.loop import ControlStep, FlightLoop
from companion.runtime.sequence import FlightSequence
from companion.runtime.troop import NullSwarmLink, TroopRuntime
from companion.swarm.link import SwarmLink
from uavcore.geo import NedFrame

if TYPE_CHECKING:
    from companion.link.mavsdk_link import MavsdkLink

GUARD_TILT_MARGIN_RAD = 0.09
"""The guard allows the gains' max tilt plus ~5 deg."""


def _connect_and_identify(
    cfg: LoadedConfig,
    link: PymavlinkLink | MavsdkLink,
    logs: RunLogs,
    monitor: FailsafeMonitor,
    ticker: Ticker,
) -> tuple[ExitCode, str] | None:
    """Connect, wait for the heartbeat, identify; None when all is well.

    In lockstep every tick seen while waiting is answered with the idle setpoint (the
    world does not advance to the next heartbeat otherwise)."""
    spec = cfg.spec
    url, profile = spec.autopilot.url, PROFILES[spec.autopilot.profile]
    logs.event(None, f"connecting to {url} as {spec.vehicle.sysid}/{spec.vehicle.compid}, "
               f"profile {profile.name}")  # fmt: skip
    try:
        link.connect()
    except ConnectionError as exc:
        return ExitCode.STEP_FAILED, f"step 'connect': {exc}"
    speaks_first = parse_url(url).kind != "udpin"
    if spec.control.lockstep and speaks_first:
        # answers tick 0 (udpin cannot speak first: it answers the SITL's t = 0 telemetry)
        link.send_heartbeat()
        link.send_attitude(AttitudeCommand(0, IDLE_Q, 0.0))
        if isinstance(ticker, AutopilotTicker):
            ticker.answered(0)
    deadline = time.monotonic() + spec.failsafe.connect_timeout_s
    info = None
    while info is None and time.monotonic() < deadline and monitor.signal_received is None:
        if spec.control.lockstep:
            tick = ticker.wait(link, 0.1)
            if tick is not None:
                link.send_attitude(AttitudeCommand(tick.stamp_ms, IDLE_Q, 0.0))
            info = link.autopilot_info()
            continue
        if speaks_first:
            link.send_heartbeat()
        info = link.wait_heartbeat(min(1.0, max(0.0, deadline - time.monotonic())))
    if monitor.signal_received is not None:
        return ExitCode.SIGINT if monitor.signal_received == signal.SIGINT else ExitCode.SIGTERM, (
            "interrupted while connecting"
        )
    if info is None:
        return ExitCode.STEP_FAILED, (
            f"step 'connect': no HEARTBEAT from the autopilot (sysid {spec.vehicle.sysid}, "
            f"component 1) at {url} within {spec.failsafe.connect_timeout_s:g} s"
        )
    snap = link.telemetry()
    logs.event(None, f"heartbeat: {autopilot_name(info.autopilot)} (autopilot {info.autopilot}), "
               f"type {info.vehicle_type}, MAVLink {info.mavlink_version}, "
               f"mode {profile.mode_name(snap.custom_mode)}")  # fmt: skip
    if info.autopilot != profile.mav_autopilot:
        return ExitCode.STEP_FAILED, (
            f"step 'identify': the autopilot is {autopilot_name(info.autopilot)} "
            f"(HEARTBEAT.autopilot {info.autopilot}) but the profile is '{profile.name}' "
            f"(expects {profile.mav_autopilot}); fix [autopilot] profile"
        )
    logs.info["autopilot"] = {
        "autopilot": info.autopilot,
        "type": info.vehicle_type,
        "mavlink": info.mavlink_version,
    }
    return None


def _check_lines(cfg: LoadedConfig, seq: FlightSequence, snap: TelemetrySnapshot) -> list[str]:
    spec = cfg.spec
    profile = PROFILES[spec.autopilot.profile]
    o = cfg.mission.origin
    r = seq.check_report
    lines = [
        f"check {spec.vehicle.name} (sysid {spec.vehicle.sysid}) via {spec.autopilot.url}",
        f"  autopilot: {autopilot_name(snap.autopilot)} (HEARTBEAT.autopilot {snap.autopilot}) "
        f"matches profile '{profile.name}'; mode {profile.mode_name(snap.custom_mode)}, "
        f"{'armed' if snap.armed else 'disarmed'}",
    ]
    if "position_ned_m" in r:
        lines.append(
            f"  position: {r['position_ned_m']} m NED in the mission frame (origin "
            f"{o.lat_deg}, {o.lon_deg}, {o.alt_amsl_m} m AMSL), "
            f"{r['distance_to_origin_m']} m from the origin"
        )
        lines.append(f"  home: {r['home']}")
    thrust = r.get("thrust_semantics", "collective")
    mapping = spec.thrust.mapping + (
        f" (hover {spec.thrust.hover_thrust:g})" if spec.thrust.mapping == "hover_thrust" else ""
    )
    lines.append(f"  thrust: {thrust}" + (f", mapping {mapping}" if thrust == "collective" else ""))
    if "params" in r:
        lines.append(f"  params: {r['params']}")
    lines.append(f"  result: {seq.exit_reason or 'not finished'} (never armed)")
    return lines


def _troop(cfg: LoadedConfig, frame: NedFrame, logs: RunLogs, run_dir: Path) -> TroopRuntime:
    """The formation runtime of a troop mission (swarm link not opened yet)."""
    spec = cfg.spec
    plan = troop_plan(cfg.mission, cfg.mission_path)
    swarm: SwarmLink | NullSwarmLink
    if spec.swarm.publish:
        swarm = SwarmLink(
            spec.swarm.publish, spec.swarm.peers, spec.vehicle.sysid, frame,
            compid=spec.vehicle.compid, signing_key=cfg.swarm_signing_key,
            tlog_path=run_dir / "swarm.tlog", log=lambda text: logs.event(None, text),
        )  # fmt: skip
    else:
        swarm = NullSwarmLink()
    return TroopRuntime(
        plan, spec.formation.slot, swarm, logs,  # type: ignore[arg-type]
        stamp_ages=spec.control.clock != "wall", lockstep=spec.control.lockstep,
        publish_hz=spec.swarm.publish_hz,
    )  # fmt: skip


def run_flight(
    config_path: str | Path,
    check: bool = False,
    run_dir: Path | None = None,
    fault_exit_at_s: float | None = None,
) -> int:
    """Fly (or ``check``) with the config at ``config_path``; returns the exit status.

    Raises :class:`uavcore.schema.ConfigError` for a bad config (before any traffic).
    """
    cfg = load_config(config_path)
    spec = cfg.spec
    profile = PROFILES[spec.autopilot.profile]
    if run_dir is None:
        run_dir = make_run_dir(cfg.log_dir, spec.vehicle.name + ("-check" if check else ""))
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
    logs = RunLogs(run_dir, spec.vehicle.name)
    period_s = 1.0 / spec.control.rate_hz
    logs.info.update(
        config=str(cfg.path), profile=profile.name, url=spec.autopilot.url,
        backend=spec.autopilot.backend,
        clock=spec.control.clock, lockstep=spec.control.lockstep, rate_hz=spec.control.rate_hz,
        mission=str(cfg.mission_path), run_dir=str(run_dir), check=check,
    )  # fmt: skip
    link: PymavlinkLink | MavsdkLink
    if spec.autopilot.backend == "mavsdk":  # no tlog: mavlink_in.jsonl (incoming) instead
        from companion.link.mavsdk_link import MavsdkLink  # native MAVSDK: only when used

        link = MavsdkLink(
            mavsdk_url(spec.autopilot.url, spec.autopilot.baud),
            spec.vehicle.sysid,
            profile,
            compid=spec.vehicle.compid,
            log_dir=run_dir,
        )
        link_log = "mavlink_in.jsonl"
    else:
        link = PymavlinkLink(
            spec.autopilot.url,
            spec.vehicle.sysid,
            profile,
            baud=spec.autopilot.baud,
            compid=spec.vehicle.compid,
            tlog_path=logs.tlog_path,
            signing_key=cfg.autopilot_signing_key,
        )
        link_log = "mavlink.tlog"
    monitor = FailsafeMonitor(profile, spec.failsafe.telemetry_stale_s)
    frame = NedFrame(cfg.mission.origin.geo())

    last: list[tuple[TelemetrySnapshot, VehicleState | None]] = []

    def frame_of(snap: TelemetrySnapshot) -> VehicleState | None:
        # a tick asks several times for the same (immutable) snapshot: convert it once
        if last and last[0][0] is snap:
            return last[0][1]
        state = state_in_mission_frame(snap, frame)
        last[:] = [(snap, state)]
        return state

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        monitor.on_signal(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    control = ControlStep(cfg.position_params, period_s)
    troop = _troop(cfg, frame, logs, run_dir) if cfg.mission.formation is not None else None
    seq = FlightSequence(
        link, profile, cfg.mission, frame_of, spec.failsafe, monitor, logs,
        check_only=check, lockstep=spec.control.lockstep, on_control_start=control.reset,
        troop=troop, unused_streams=spec.autopilot.unused_streams,
    )  # fmt: skip
    code, reason = ExitCode.ERROR, "not started"
    t_end: float | None = None
    guard = SetpointGuard(cfg.position_params.max_tilt_rad + GUARD_TILT_MARGIN_RAD)
    ticker: Ticker = (
        WallTicker(period_s) if spec.control.clock == "wall" else AutopilotTicker(period_s)
    )
    loop: FlightLoop | None = None
    try:
        failed = None
        if troop is not None:
            try:
                troop.open(run_dir)
                logs.event(None, f"swarm link: {spec.swarm.publish or 'none'} -> "
                           f"{', '.join(spec.swarm.peers) or 'no peers'}")  # fmt: skip
            except ConnectionError as exc:
                failed = ExitCode.STEP_FAILED, f"step 'swarm': {exc}"
        if failed is None:
            failed = _connect_and_identify(cfg, link, logs, monitor, ticker)
        if failed is not None:
            code, reason = failed
            logs.error(f"exit {int(code)}: {reason}")
        else:
            t0 = (
                (link.telemetry().time_boot_ms or 0) / 1000.0
                if spec.control.clock != "wall"
                else 0.0
            )
            seq.start(t0, link.telemetry())
            loop = FlightLoop(link, ticker, seq, control, guard, monitor, logs, frame_of,
                              lockstep=spec.control.lockstep,
                              silent_limit_s=spec.failsafe.connect_timeout_s,
                              troop=troop, fault_exit_at_s=fault_exit_at_s)  # fmt: skip
            code = loop.run()
            reason = seq.exit_reason
            t_end = loop.last_tick.t_s if loop.last_tick else None
            if check:
                for line in _check_lines(cfg, seq, link.telemetry()):
                    print(line, flush=True)
    except Exception as exc:
        code, reason = ExitCode.ERROR, f"internal error: {type(exc).__name__}: {exc}"
        logs.error(reason + f" (traceback in {run_dir / 'events.log'})")
        logs.event(None, traceback.format_exc())
        try:
            if link.telemetry().armed and seq.in_control:
                link.hold()
                link.poll(1.0)
        except Exception:
            pass
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        logs.info.update(
            setpoints_sent=link.setpoints_sent,
            setpoints_rejected=guard.rejected,
            messages_in=link.rx_messages,
            messages_out=link.tx_messages,
            thrust_semantics=seq.thrust.semantics,
        )
        if loop is not None and (cpu := loop.cpu_summary()) is not None:
            logs.info["loop_cpu"] = cpu
        if check:
            logs.info["check_report"] = seq.check_report
        if troop is not None:
            troop.leave()
            logs.info["troop"] = troop.summary()
            troop.close()
        with contextlib.suppress(Exception):  # not connected, or gone: nobody to tell
            link.send_poweroff()
        link.close()
        summary = logs.write_summary(int(code), reason, t_end)
        logs.event(None, f"logs: {run_dir} ({summary.name}, loop.csv, {link_log})")
        logs.close()
    sys.stdout.flush()
    return int(code)
