"""``sitl-sim``: start one simulated world with N quadrotors, each a MAVLink autopilot.

Examples::

    sitl-sim                                   # one PX4-like vehicle, real time
    sitl-sim --vehicles 3 --spacing 10         # three, 10 m apart along east
    sitl-sim --persona ardupilot --ap-stream-default
    sitl-sim --vehicles 3 --clock lockstep --log-dir runs/x   # for our companions
    sitl-sim --speedup 10 --duration 120       # --speedup alone means --clock speedup
    python -m sitl_sim --help                  # the same command, without the console script

Vehicle i (0-based) is MAVLink system i+1, component 1. Its API/offboard link
sends from UDP 14580+i to 14540+i (MAVSDK: ``udpin://0.0.0.0:14540``), its GCS
link from 18570+i to 14550 (QGroundControl), as PX4's SITL does; a client that
contacts a link is answered at its own address.

Clock options: ``--clock`` defaults to realtime, or to speedup when ``--speedup`` is
given; ``--speedup`` with ``--clock realtime`` or ``--clock lockstep``, and
``--lockstep-period-ms`` / ``--lockstep-timeout`` with any clock but lockstep, are
errors (they would do nothing). Every user error (a bad option value, a file or
folder that cannot be read or created) is one ``sitl-sim: error:`` line and exit 2.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np

from companion.control.gains import load_gains
from sitl_sim.clock import LOCKSTEP_PERIOD_RANGE_S, SPEEDUP_RANGE, ClockConfig, ClockKind
from sitl_sim.closed_loop import LoopRates
from sitl_sim.firmware.api import Persona
from sitl_sim.mavlink.endpoint import PortInUseError, PortPlan
from sitl_sim.physics.wind import Wind
from sitl_sim.server import RunSummary, Sitl, SitlConfig
from sitl_sim.world_config import load_world
from uavcore.airframe import load_airframe
from uavcore.cli import EXIT_USAGE, run_cli
from uavcore.geo import GeoPoint
from uavcore.schema import ConfigError, load_file, spec

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_AIRFRAME = ROOT / "configs" / "vehicles" / "x500_quadx.toml"
PROG = "sitl-sim"
ARGS = "<arguments>"
"""ConfigError's "file" for command-line options"""
_PORTS, _CLOCK = PortPlan(), ClockConfig()
API_LOCAL, GCS_LOCAL, GCS_REMOTE = (
    _PORTS.api_local_base, _PORTS.gcs_local_base, _PORTS.gcs_remote_port)  # fmt: skip
"""PX4 SITL's port bases before --port-offset (PortPlan's); --api-remote-base is the fourth"""
SPEEDUP_MIN, SPEEDUP_MAX = SPEEDUP_RANGE
"""--speedup's range (sitl_sim.clock)"""
PERIOD_MIN_MS, PERIOD_MAX_MS = (1000.0 * x for x in LOCKSTEP_PERIOD_RANGE_S)
DEFAULT_PERIOD_MS = 1000.0 * _CLOCK.lockstep_period_s
"""--lockstep-period-ms's range and default (ClockConfig's, in ms)"""
DEFAULT_LOCKSTEP_TIMEOUT_S = _CLOCK.lockstep_timeout_s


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
    p.add_argument(
        "--clock",
        choices=["realtime", "speedup", "lockstep"],
        help="how simulated time follows the wall clock (default realtime; speedup if "
        "--speedup is given); lockstep waits for every client's first set-point",
    )
    p.add_argument(
        "--speedup",
        type=float,
        metavar="S",
        help=f"simulated s per wall s, {SPEEDUP_MIN:g}..{SPEEDUP_MAX:g}; implies --clock "
        "speedup (default 1 with --clock speedup; an error with another --clock)",
    )
    p.add_argument(
        "--lockstep-period-ms",
        type=float,
        metavar="MS",
        help=f"lockstep tick [ms], {PERIOD_MIN_MS:g}..{PERIOD_MAX_MS:g} and a whole number "
        f"of attitude-loop periods (default {DEFAULT_PERIOD_MS:g}; --clock lockstep only)",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        metavar="S",
        help="wall seconds > 0 a lockstep client may stay silent before it is dropped "
        f"(default {DEFAULT_LOCKSTEP_TIMEOUT_S:g}; --clock lockstep only)",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop after this many simulated seconds (> 0; default: until Ctrl-C)",
    )
    p.add_argument(
        "--physics-hz",
        type=float,
        default=1000.0,
        metavar="HZ",
        help="physics rate [Hz] > 0 (default 1000)",
    )
    p.add_argument(
        "--attitude-hz",
        type=float,
        default=250.0,
        metavar="HZ",
        help="firmware attitude-loop rate [Hz]: divides --physics-hz (default 250)",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="IPv4 address to bind and send to (default 127.0.0.1, loopback)",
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
    p.add_argument(
        "--quiet", "-q", action="store_true", help="no progress lines (nor the lockstep wait's)"
    )
    return p


def _bad(option: str, value: object, allowed: str) -> ConfigError:
    return ConfigError(ARGS, option, value, allowed)


def _clock_kind(args: argparse.Namespace) -> ClockKind:
    """The clock: --clock, else speedup if --speedup was given, else realtime.

    An option of another clock (it would be silently ignored) is a user error.
    """
    if args.speedup is not None and args.clock not in (None, "speedup"):
        raise _bad("--speedup", args.speedup, f"only applies to --clock speedup, not with "
                   f"--clock {args.clock} (drop --speedup; without --clock, --speedup alone "
                   "means --clock speedup)")  # fmt: skip
    kind = cast(ClockKind, args.clock or ("speedup" if args.speedup is not None else "realtime"))
    if kind != "lockstep":
        given = "" if args.clock else ", the default"
        for option, value in (
            ("--lockstep-period-ms", args.lockstep_period_ms),
            ("--lockstep-timeout", args.lockstep_timeout),
        ):
            if value is not None:
                raise _bad(option, value, f"only applies to --clock lockstep (the clock is "
                           f"{kind}{given})")  # fmt: skip
    return kind


def _check_numbers(args: argparse.Namespace, kind: ClockKind) -> None:
    """Range of every numeric option, before anything is built (one clear line each)."""
    n = args.vehicles
    if not 1 <= n <= 200:
        raise _bad("--vehicles", n, "must be 1..200")
    phys, att = args.physics_hz, args.attitude_hz
    if not (math.isfinite(phys) and phys > 0.0):
        raise _bad("--physics-hz", phys, "must be a number > 0 Hz")
    if not (math.isfinite(att) and att > 0.0):
        raise _bad("--attitude-hz", att, "must be a number > 0 Hz")
    ratio = phys / att
    if att > phys or abs(ratio - round(ratio)) > 1e-9:
        raise _bad("--attitude-hz", att, f"must divide --physics-hz {phys:g} (a whole number "
                   "of physics steps per attitude step, e.g. 250 or 500 for 1000)")  # fmt: skip
    # (_clock_kind allows --speedup with the speedup clock only); NaN fails the range too
    if args.speedup is not None and not SPEEDUP_MIN <= args.speedup <= SPEEDUP_MAX:
        raise _bad("--speedup", args.speedup, f"must be {SPEEDUP_MIN:g}..{SPEEDUP_MAX:g} "
                   "simulated s per wall s")  # fmt: skip
    if kind == "lockstep":
        period = args.lockstep_period_ms
        if period is not None and not PERIOD_MIN_MS <= period <= PERIOD_MAX_MS:
            raise _bad("--lockstep-period-ms", period, f"must be {PERIOD_MIN_MS:g}.."
                       f"{PERIOD_MAX_MS:g} ms")  # fmt: skip
        period = DEFAULT_PERIOD_MS if period is None else period
        frames = period / 1000.0 * att
        if round(frames) < 1 or abs(frames - round(frames)) > 1e-6:
            raise _bad("--lockstep-period-ms", period, f"must be a whole number of attitude-"
                       f"loop periods ({1e3 / att:g} ms at --attitude-hz {att:g})")  # fmt: skip
        timeout = args.lockstep_timeout
        if timeout is not None and not (math.isfinite(timeout) and timeout > 0.0):
            raise _bad("--lockstep-timeout", timeout, "must be a number > 0 s (wall time)")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise _bad("--duration", args.duration, "must be a number > 0 s (simulated time)")
    if args.start is None and not (args.spacing > 0.0 and math.isfinite(args.spacing)):
        raise _bad("--spacing", args.spacing, "must be a number > 0 m")
    if not 1 <= args.api_remote_base <= 65535:
        raise _bad("--api-remote-base", args.api_remote_base, "must be a UDP port 1..65535")
    # every port the plan uses, before the offset: API local/remote + i, GCS local + i, GCS
    bases = [API_LOCAL, API_LOCAL + n - 1, args.api_remote_base, args.api_remote_base + n - 1]
    if not args.no_gcs_link:
        bases += [GCS_LOCAL, GCS_LOCAL + n - 1, GCS_REMOTE]
    lo, hi = 1 - min(bases), 65535 - max(bases)
    if not lo <= args.port_offset <= hi:
        raise _bad("--port-offset", args.port_offset, f"must be {lo}..{hi} with --vehicles {n} "
                   "(every port within 1..65535)")  # fmt: skip


def _check_host(host: str) -> None:
    """--host must be an IPv4 address (or name) this machine can bind: checked with a
    throw-away socket on an ephemeral port, before the kernels' warm-up."""
    allowed = "expected an IPv4 address or host name of this machine (127.0.0.1, the default; "
    allowed += "0.0.0.0 for every interface)"
    if host and all(c.isdigit() or c == "." for c in host):
        try:  # a dotted number that is no address (999.1.1.1): no name look-up for it
            socket.inet_aton(host)
        except OSError:
            raise _bad("--host", host, f"not a valid IPv4 address; {allowed}") from None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, 0))
    except socket.gaierror:
        raise _bad("--host", host, f"does not resolve to an IPv4 address; {allowed}") from None
    except OSError as exc:
        raise _bad("--host", host, f"cannot bind it ({exc.strerror}); {allowed}") from None
    finally:
        sock.close()


def _make_folder(option: str, path: Path) -> None:
    """Create an output folder now (the run would at start), or one clear error."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise _bad(option, str(path), "exists and is not a folder") from None
    except OSError as exc:
        raise _bad(option, str(path), f"cannot create this folder ({exc.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise _bad(option, str(path), "folder is not writable")


def _config(args: argparse.Namespace) -> SitlConfig:
    kind = _clock_kind(args)
    _check_numbers(args, kind)
    _check_host(args.host)
    n = args.vehicles
    airframe = load_airframe(args.airframe)
    gains_path = args.gains or ROOT / "configs" / "gains" / f"{airframe.name}.toml"
    gains = load_gains(gains_path)
    try:
        home = GeoPoint(*_floats(args.home, 3, "--home"))
        wind = Wind(constant_ned_m_s=tuple(_floats(args.wind, 3, "--wind")))
    except argparse.ArgumentTypeError as exc:
        raise ConfigError(ARGS, str(exc).split(":")[0], None, str(exc)) from None
    if not (-90.0 <= home.lat_deg <= 90.0 and -180.0 <= home.lon_deg <= 180.0):
        raise _bad("--home", args.home, "latitude -90..90, longitude -180..180")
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
        start = np.array([[0.0, i * args.spacing, 0.0] for i in range(n)])
        yaw = np.zeros(n)
    try:
        clock = ClockConfig(
            kind,
            speedup=1.0 if args.speedup is None else args.speedup,
            lockstep_period_s=(
                DEFAULT_PERIOD_MS if args.lockstep_period_ms is None else args.lockstep_period_ms
            )
            / 1000.0,
            lockstep_timeout_s=(
                DEFAULT_LOCKSTEP_TIMEOUT_S
                if args.lockstep_timeout is None
                else args.lockstep_timeout
            ),
        )
        rates = LoopRates(args.physics_hz, args.attitude_hz, args.attitude_hz)
    except ValueError as exc:  # a fallback: _check_numbers checks these first
        raise ConfigError(ARGS, "", None, str(exc)) from None
    off = args.port_offset
    ports = PortPlan(
        api_local_base=API_LOCAL + off, api_remote_base=args.api_remote_base + off,
        gcs_local_base=GCS_LOCAL + off,
        gcs_remote_port=GCS_REMOTE + off, bind_host=args.host, remote_host=args.host,
        gcs_link=not args.no_gcs_link,
    )  # fmt: skip
    obstacles = load_world(args.world).obstacle if args.world else ()
    if args.signing_key is not None and not args.signing_key.is_file():
        raise ConfigError(args.signing_key, "", None, "signing key file not found")
    # last, so that a bad option does not leave folders behind
    if args.log_dir is not None:
        _make_folder("--log-dir", args.log_dir)
    if args.param_dir is not None:
        _make_folder("--param-dir", args.param_dir)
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


def _waiting_line(cfg: SitlConfig) -> str:
    """Said once before a lockstep run: the world waits for its clients' first set-points
    (server.py: ``lockstep_start_timeout_s``, then it starts without the silent ones)."""
    first = cfg.ports.api_local(0)
    ports = f"port {first}" if cfg.n == 1 else f"ports {first}-{cfg.ports.api_local(cfg.n - 1)}"
    who = "the lockstep client" if cfg.n == 1 else f"each of the {cfg.n} lockstep clients"
    return (
        f"{PROG}: lockstep: waiting for {who} to send its first set-point "
        f"(SET_ATTITUDE_TARGET) to API UDP {ports}; the world starts once "
        f"{'it has' if cfg.n == 1 else 'all have'}, or after "
        f"{cfg.clock.lockstep_start_timeout_s:g} s of wall time without the silent ones"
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
    except OSError as exc:  # a log file that cannot be written, a socket error
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    p = cfg.ports
    if not args.quiet:
        pace = f" x{cfg.clock.speedup:g}" if cfg.clock.kind == "speedup" else ""
        print(
            f"{PROG}: {cfg.n} x {cfg.airframes[0].name}, persona {cfg.persona.value}, clock "
            f"{cfg.clock.kind}{pace}; vehicle i: API UDP {p.api_local_base}+i -> "
            f"{p.api_remote_base}+i"
            + (f", GCS {p.gcs_local_base}+i -> {p.gcs_remote_port}" if p.gcs_link else ""),
            flush=True,
        )
        if cfg.clock.kind == "lockstep":
            print(_waiting_line(cfg), flush=True)
    t0 = time.monotonic()
    stop = _StopOnSignal()
    try:
        stop.install()
        summary = sitl.run(None if args.quiet else _progress)
    except KeyboardInterrupt:
        summary = sitl.summary
        summary.reason = f"interrupted by {stop.name}" if stop.name else "interrupted"
    finally:
        stop.closing()
        try:
            sitl.close()  # the logs are written out here
        finally:
            stop.restore()
    if not args.quiet:
        wall = time.monotonic() - t0
        print(
            f"{PROG}: stopped ({summary.reason or 'interrupted'}): "
            f"{summary.sim_time_s:.2f} s simulated in {wall:.2f} s wall "
            f"(x{summary.sim_time_s / max(wall, 1e-9):.1f}), "
            f"{summary.contacts} collisions, {summary.lockstep_dropouts} lockstep drop-outs"
            + (f", {summary.lockstep_ended} companions ended" if summary.lockstep_ended else "")
            + _flight_phrase(cfg.clock.kind, summary)
            + (
                f"; CPU {summary.cpu_ms_per_sim_s:.1f} ms per simulated s"
                if summary.sim_time_s > summary.start_sim_s
                else ""
            ),
            flush=True,
        )
    return 0


class _StopOnSignal:
    """SIGINT and SIGTERM end the run as Ctrl-C does: the loop stops, the logs are
    written out (``Sitl.close``) and the end line printed.

    Installed explicitly, so that SIGINT works also when the SITL was started with it
    ignored (a child of a non-interactive shell's ``&``): Python keeps an inherited
    "ignore". SIGTERM (what the launcher sends if SIGINT did not end it, and what a dying
    launcher's PDEATHSIG sends) would otherwise kill the process with the tlogs and
    ground truth still in their buffers. A second signal while the logs are being
    written is ignored; SIGKILL remains the hard stop.
    """

    def __init__(self) -> None:
        self.name = ""
        self._closing = False
        self._old: dict[int, object] = {}

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, _frame: object) -> None:
        if self._closing or self.name:
            return  # already stopping: let the logs be written
        self.name = signal.Signals(signum).name
        raise KeyboardInterrupt

    def closing(self) -> None:
        self._closing = True

    def restore(self) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]
        self._old.clear()


def _flight_phrase(kind: str, summary: RunSummary) -> str:
    """The end line's account of the flight, the companions' start-up left out (the
    in-flight factor bench/fleet.py reads), and of time a paced clock gave up on."""
    text = ""
    if summary.start_wait_s > 0.0:
        if kind == "lockstep":
            text = (
                f"; the world started after {summary.start_wait_s:.2f} s of waiting for every "
                f"first set-point, then flew at x{summary.flight_factor:.2f}"
            )
        else:
            text = (
                f"; every vehicle had its first set-point after {summary.start_wait_s:.2f} s "
                f"(t={summary.start_sim_s:.2f} s), then the world flew at "
                f"x{summary.flight_factor:.2f}"
            )
    if summary.paced_lost_s > 0.0:
        text += (
            f"; it fell more than 1 s behind its clock and gave up, in all, "
            f"{summary.paced_lost_s:.2f} s of simulated time"
        )
    return text


def main(argv: list[str] | None = None) -> int:
    return run_cli(lambda: _main(argv), PROG)


if __name__ == "__main__":
    sys.exit(main())
