"""``sitl-sim``: start one simulated world with N quadrotors, each a MAVLink autopilot.

Examples::

    sitl-sim                                   # one PX4-like vehicle, real time
    sitl-sim --vehicles 3 --spacing 10         # three, 10 m apart along east
    sitl-sim --persona ardupilot --ap-stream-default
    sitl-sim --vehicles 3 --clock lockstep --log-dir runs/x   # for our companions
    sitl-sim --clock speedup --speedup 10 --duration 120

Vehicle i (0-based) is MAVLink system i+1, component 1. Its API/offboard link
sends from UDP 14580+i to 14540+i (MAVSDK: ``udpin://0.0.0.0:14540``), its GCS
link from 18570+i to 14550 (QGroundControl), as PX4's SITL does; a client that
contacts a link is answered at its own address.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.control.gains import load_gains
from sitl_sim.clock import ClockConfig
from sitl_sim.closed_loop import LoopRates
from sitl_sim.firmware.api import Persona
from sitl_sim.mavlink.endpoint import PortInUseError, PortPlan
from sitl_sim.physics.wind import Wind
from sitl_sim.server import Sitl, SitlConfig
from sitl_sim.world_config import load_world
from uavcore.airframe import load_airframe
from uavcore.cli import EXIT_USAGE, run_cli
from uavcore.geo import GeoPoint
from uavcore.schema import ConfigError, load_file, spec

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_AIRFRAME = ROOT / "configs" / "vehicles" / "x500_quadx.toml"
PROG = "sitl-sim"


@dataclass(frozen=True)
class StartPoint:
    """One vehicle's start in the world frame (origin = --home)."""

    north_m: float = field(metadata=spec(doc="start north of the world home", unit="m"))
    east_m: float = field(metadata=spec(doc="start east of the world home", unit="m"))
    yaw_deg: float = field(default=0.0, metadata=spec(doc="start heading", unit="deg"))


@dataclass(frozen=True)
class StartFile:
    """A --start file: one [[vehicle]] table per vehicle, in order."""

    vehicle: tuple[StartPoint, ...] = field(metadata=spec(doc="start points"))


def _floats(text: str, n: int, what: str) -> list[float]:
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(
            f"{what}: expected {n} comma-separated numbers, got {text!r}"
        )
    return vals


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Bundled SITL: N simulated quadrotors, each a PX4-like (or ArduCopter-like) "
        "MAVLink autopilot on PX4 SITL's ports.",
        epilog="Stop with Ctrl-C. Ports: API 14580+i -> 14540+i, GCS 18570+i -> 14550.",
    )
    p.add_argument(
        "--airframe", type=Path, default=DEFAULT_AIRFRAME, help="airframe TOML (default x500_quadx)"
    )
    p.add_argument(
        "--gains",
        type=Path,
        help="firmware attitude gains TOML (default configs/gains/<airframe>.toml)",
    )
    p.add_argument("--vehicles", "-n", type=int, default=1, help="number of vehicles (default 1)")
    p.add_argument(
        "--home",
        default="47.397742,8.545594,488.0",
        help="world home LAT,LON,ALT (deg, deg, m AMSL); default PX4's Zurich home",
    )
    p.add_argument(
        "--spacing",
        type=float,
        default=5.0,
        help="distance between vehicles along east [m] (default 5)",
    )
    p.add_argument(
        "--start", type=Path, help="TOML with one [[vehicle]] north_m/east_m/yaw_deg per vehicle"
    )
    p.add_argument("--persona", choices=[x.value for x in Persona], default="px4")
    p.add_argument(
        "--ap-stream-default",
        action="store_true",
        help="ArduPilot persona: stream telemetry without being asked (MAVSDK needs it)",
    )
    p.add_argument("--clock", choices=["realtime", "speedup", "lockstep"], default="realtime")
    p.add_argument(
        "--speedup", type=float, default=1.0, help="simulated s per wall s with --clock speedup"
    )
    p.add_argument(
        "--lockstep-period-ms", type=float, default=20.0, help="lockstep tick [ms] (default 20)"
    )
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=5.0,
        help="wall seconds a lockstep client may stay silent before it is dropped",
    )
    p.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    p.add_argument("--physics-hz", type=float, default=1000.0)
    p.add_argument("--attitude-hz", type=float, default=250.0)
    p.add_argument(
        "--host", default="127.0.0.1", help="address to bind and send to (default loopback)"
    )
    p.add_argument(
        "--port-offset",
        type=int,
        default=0,
        help="add this to every port (run several SITLs side by side)",
    )
    p.add_argument(
        "--api-remote-base",
        type=int,
        default=14540,
        metavar="PORT",
        help="vehicle i's API link sends to PORT + i until a client contacts it (default "
        "14540, PX4's; more than 40 vehicles need another, as 14540 + 40 is 14580)",
    )
    p.add_argument("--no-gcs-link", action="store_true", help="API links only")
    p.add_argument(
        "--signing-key", type=Path, help="MAVLink 2 signing key file (64 hex chars or a passphrase)"
    )
    p.add_argument("--world", type=Path, help="world TOML with [[obstacle]] boxes")
    p.add_argument("--wind", default="0,0,0", help="steady wind N,E,D [m/s]")
    p.add_argument("--log-dir", type=Path, help="write events, state CSV and tlogs here")
    p.add_argument("--param-dir", type=Path, help="persist each vehicle's parameters here")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
    return p


def _config(args: argparse.Namespace) -> SitlConfig:
    n = args.vehicles
    if not 1 <= n <= 200:
        raise ConfigError("<arguments>", "--vehicles", n, "must be 1..200")
    airframe = load_airframe(args.airframe)
    gains_path = args.gains or ROOT / "configs" / "gains" / f"{airframe.name}.toml"
    gains = load_gains(gains_path)
    try:
        home = GeoPoint(*_floats(args.home, 3, "--home"))
        wind = Wind(constant_ned_m_s=tuple(_floats(args.wind, 3, "--wind")))
    except argparse.ArgumentTypeError as exc:
        raise ConfigError("<arguments>", str(exc).split(":")[0], None, str(exc)) from None
    if not (-90.0 <= home.lat_deg <= 90.0 and -180.0 <= home.lon_deg <= 180.0):
        raise ConfigError(
            "<arguments>", "--home", args.home, "latitude -90..90, longitude -180..180"
        )
    if args.start is not None:
        sf = load_file(StartFile, args.start)
        if len(sf.vehicle) != n:
            raise ConfigError(
                args.start,
                "vehicle",
                len(sf.vehicle),
                f"needs {n} [[vehicle]] tables (--vehicles {n})",
            )
        start = np.array([[v.north_m, v.east_m, 0.0] for v in sf.vehicle])
        yaw = np.radians([v.yaw_deg for v in sf.vehicle])
    else:
        if not (args.spacing > 0.0 and math.isfinite(args.spacing)):
            raise ConfigError("<arguments>", "--spacing", args.spacing, "must be > 0 m")
        start = np.array([[0.0, i * args.spacing, 0.0] for i in range(n)])
        yaw = np.zeros(n)
    try:
        clock = ClockConfig(
            args.clock,
            speedup=args.speedup,
            lockstep_period_s=args.lockstep_period_ms / 1000.0,
            lockstep_timeout_s=args.lockstep_timeout,
        )
        rates = LoopRates(args.physics_hz, args.attitude_hz, args.attitude_hz)
    except ValueError as exc:
        raise ConfigError("<arguments>", "", None, str(exc)) from None
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("<arguments>", "--duration", args.duration, "must be > 0 s")
    off = args.port_offset
    ports = PortPlan(
        api_local_base=14580 + off, api_remote_base=args.api_remote_base + off,
        gcs_local_base=18570 + off,
        gcs_remote_port=14550 + off, bind_host=args.host, remote_host=args.host,
        gcs_link=not args.no_gcs_link,
    )  # fmt: skip
    obstacles = load_world(args.world).obstacle if args.world else ()
    if args.signing_key is not None and not args.signing_key.is_file():
        raise ConfigError(args.signing_key, "", None, "signing key file not found")
    return SitlConfig(
        airframes=(airframe,) * n,
        gains=(gains,) * n,
        start_ned_m=start,
        start_yaw_rad=yaw,
        home=home,
        persona=Persona(args.persona),
        clock=clock,
        rates=rates,
        ports=ports,
        signing_key=args.signing_key,
        log_dir=args.log_dir,
        param_dir=args.param_dir,
        obstacles=obstacles,
        wind=wind,
        duration_s=args.duration,
        ap_stream_default=args.ap_stream_default,
    )


def _progress(sitl: Sitl) -> None:
    s = sitl.summary
    parts = []
    for i, fw in enumerate(sitl.firmwares[:6]):
        alt = -float(sitl.world.state[i, 2])
        hb = fw.heartbeat()
        parts.append(f"#{i + 1} {hb.mode_name}{'*' if fw.armed else ''} {alt:5.1f}m")
    more = f" (+{sitl.cfg.n - 6} more)" if sitl.cfg.n > 6 else ""
    print(
        f"t={s.sim_time_s:8.2f}s x{s.real_time_factor:5.1f}  " + "  ".join(parts) + more, flush=True
    )


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    cfg = _config(args)
    try:
        sitl = Sitl(cfg)
    except PortInUseError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as exc:  # port plan collisions
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    p = cfg.ports
    if not args.quiet:
        print(
            f"{PROG}: {cfg.n} x {cfg.airframes[0].name}, persona {cfg.persona.value}, clock "
            f"{cfg.clock.kind}; vehicle i: API UDP {p.api_local_base}+i -> {p.api_remote_base}+i"
            + (f", GCS {p.gcs_local_base}+i -> {p.gcs_remote_port}" if p.gcs_link else ""),
            flush=True,
        )
    t0 = time.monotonic()
    try:
        summary = sitl.run(None if args.quiet else _progress)
    except KeyboardInterrupt:
        summary = sitl.summary
        summary.reason = "interrupted"
    finally:
        sitl.close()
    if not args.quiet:
        wall = time.monotonic() - t0
        print(
            f"{PROG}: stopped ({summary.reason or 'interrupted'}): "
            f"{summary.sim_time_s:.2f} s simulated in {wall:.2f} s wall "
            f"(x{summary.sim_time_s / max(wall, 1e-9):.1f}), "
            f"{summary.contacts} collisions, {summary.lockstep_dropouts} lockstep drop-outs"
            + (f", {summary.lockstep_ended} companions ended" if summary.lockstep_ended else "")
            + (
                f"; the world started after {summary.start_wait_s:.2f} s of waiting for every "
                f"first set-point, then flew at x{summary.flight_factor:.2f}"
                if cfg.clock.kind == "lockstep" and summary.start_wait_s > 0.0
                else ""
            )
            + (
                f"; CPU {summary.cpu_ms_per_sim_s:.1f} ms per simulated s"
                if summary.sim_time_s > summary.start_sim_s
                else ""
            ),
            flush=True,
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(lambda: _main(argv), PROG)


if __name__ == "__main__":
    sys.exit(main())
