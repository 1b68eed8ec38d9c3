"""What a fleet run needs on disk: the mission copy, start points, ports, member configs.

Pure file generation (no processes): :func:`prepare_run` writes into the run folder

- ``mission.toml``: the mission flown (with ``[formation] vehicles`` changed when
  ``--vehicles`` asks for another troop size);
- ``start.toml``: the SITL's start points (``--start``, or
  ``configs/fleet/<mission>/start.toml`` when it exists for that size, else the initial
  slots spread out, see :func:`slot_starts`);
- ``member<i>.toml``: one companion config per vehicle (PX4 profile, the shipped x500
  airframe and gains unless told otherwise, absolute paths, its ports);

and returns a :class:`RunPlan` with the commands to start.
"""

from __future__ import annotations

import re
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.config import flyable_params
from companion.control.gains import load_gains
from companion.formation.detour import path_clearance_m
from companion.formation.plan import TroopPlan, troop_plan
from companion.mission import MAX_TROOP_VEHICLES, MissionFile, load_mission, load_mission_text
from uavcore.airframe import load_airframe
from uavcore.localhost import PortLease, free_udp_ports, udp_port_free
from uavcore.schema import ConfigError

ROOT = Path(__file__).resolve().parents[1]
API_LOCAL, API_REMOTE, GCS_LOCAL, GCS_REMOTE = 14580, 14540, 18570, 14550
LOCKSTEP_DROP_S = 1.0
"""sitl-sim --lockstep-timeout: a silent (crashed) companion is dropped after this [s wall]."""
LOCKSTEP_STALE_S = 3.0
"""The members' telemetry_stale_s off real time: above LOCKSTEP_DROP_S, so the world's
pause while a crashed member is dropped does not trip the others' stale failsafe."""
CONNECT_S_PER_MEMBER = 1.0
"""The members' connect_timeout_s is 10 s plus this per member [s wall]: every process
starts at once and a lockstep world waits for the last one, so on 2 cores the first
companion of a 50-vehicle fleet waits ~20 s for its first heartbeat."""
PORT_BLOCK = 200
"""Port offsets are multiples of this (a run of up to 200 vehicles per block)."""


@dataclass(frozen=True)
class ClockChoice:
    """How the world runs: ``lockstep``, ``speedup`` (with ``factor``) or ``realtime``."""

    kind: str
    factor: float = 1.0


@dataclass(frozen=True)
class RunPlan:
    """Everything :mod:`fleet.launch` starts."""

    out: Path
    mission: MissionFile
    mission_path: Path
    vehicles: int
    clock: ClockChoice
    port_offset: int
    sitl_cmd: list[str]
    member_cmds: list[list[str]]
    member_dirs: list[Path]
    path_duration_s: float
    port_lease: PortLease | None = field(default=None, compare=False)
    """Held from planning to the end of the run (see :func:`lease_port_offset`)."""
    replaced: bool = False
    """``out`` held an earlier run, which was removed (:func:`claim_run_folder`)."""
    fault_exits: tuple[tuple[int, float], ...] = ()
    """Injected companion crashes: (member, loop time [s]) (``fleet run --crash``)."""


def free_port_offset(n: int, first: int = 0) -> int:
    """The first ``--port-offset`` (multiple of PORT_BLOCK) whose ports are all free now
    and that no other launcher holds (the lease is given back at once: for probes and
    tests; a launcher uses :func:`lease_port_offset`)."""
    offset, lease = lease_port_offset(n, first)
    lease.release()
    return offset


def api_remote_base(n: int) -> int:
    """Where vehicle i's API link sends until its companion contacts it: PX4's 14540 + i
    up to 40 vehicles; beyond, 14540 + 40 would be vehicle 0's 14580, so the ports right
    after the API local ones (14580 + n + i; a mission has at most 64 vehicles, so they
    stay inside the block)."""
    return API_REMOTE if n <= 40 else API_LOCAL + n


def lease_port_offset(n: int, first: int = 0) -> tuple[int, PortLease]:
    """The first ``--port-offset`` (multiple of PORT_BLOCK) whose ports are all free now,
    with its lease held, so that a second launcher planning at the same moment takes
    the next block.

    Vehicle i uses API 14580+i (SITL), 14540+i (companion side; beyond 40 vehicles
    :func:`api_remote_base`), GCS 18570+i; one GCS port 14550. With more than 10
    vehicles 14540 + i would reach 14550, so the GCS link is turned off for such fleets
    (see :func:`prepare_run`).
    """
    remote = api_remote_base(n)
    for offset in range(first, 50000 - 20000, PORT_BLOCK):
        ports = [GCS_REMOTE + offset]
        for i in range(n):
            ports += [API_LOCAL + offset + i, remote + offset + i, GCS_LOCAL + offset + i]
        if max(ports) >= 65536:
            break
        lease = PortLease.take(f"offset-{offset}")
        if lease is None:
            continue  # another launcher has planned on this block
        if all(udp_port_free(p) for p in ports):
            return offset, lease
        lease.release()
    raise ConfigError("<ports>", "", None, f"no free block of UDP ports for {n} vehicles")


START_SCALE = 1.5
"""Generated start points are the initial slots scaled by this about the troop start..."""
START_PUSH_MAX_SPACINGS = 2.0
"""... but no slot is pushed out by more than this many spacings: at 48 vehicles in a
15 m diamond the farthest member started 83 m from its slot, 41 s at the approach speed,
and 20 followers failed the 30 s convergence deadline without any flight fault."""


def slot_starts(plan: TroopPlan) -> np.ndarray:
    """Start points (n, 2) [m]: the initial shape's slots pushed out from the troop start,
    each by half its distance (``START_SCALE``) but at most ``START_PUSH_MAX_SPACINGS``
    spacings, so members start apart from their slots ("different operating points") and
    converge without crossing each other's way (the push grows with the distance: the
    map only moves points apart)."""
    f = plan.spec
    off = plan.offsets(f.shape, f.spacing_m)[:, :2]
    r = np.linalg.norm(off, axis=1)
    push = np.minimum(r * (START_SCALE - 1.0), START_PUSH_MAX_SPACINGS * f.spacing_m)
    unit = np.divide(off, r[:, None], out=np.zeros_like(off), where=r[:, None] > 0.0)
    return off + unit * push[:, None] + np.array([float(f.start_ne_m[0]), float(f.start_ne_m[1])])


def _mission_with_vehicles(text: str, n: int) -> str:
    """The mission text with ``[formation] vehicles = n``."""
    out, in_formation, done = [], False, False
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("["):
            in_formation = s == "[formation]"
        if in_formation and not done and re.match(r"vehicles\s*=", s):
            line = f"vehicles = {n}"
            done = True
        out.append(line)
    return "\n".join(out) + "\n"


def _starts_toml(pts: np.ndarray) -> str:
    lines = ["# start points of this run (sitl-sim --start), mission frame [m]"]
    for n_m, e_m in pts:
        lines += ["[[vehicle]]", f"north_m = {n_m:.3f}", f"east_m = {e_m:.3f}", ""]
    return "\n".join(lines)


def _member_toml(i: int, n: int, run: str, clock: ClockChoice, offset: int, swarm: list[int],
                 airframe: Path, gains: Path, mission: Path) -> str:  # fmt: skip
    peers = ", ".join(f'"127.0.0.1:{p}"' for j, p in enumerate(swarm) if j != i)
    control_clock = "wall" if clock.kind == "realtime" else "autopilot"
    lockstep = "true" if clock.kind == "lockstep" else "false"
    publish = f'"127.0.0.1:{swarm[i]}"' if n > 1 else '""'
    return f"""# generated by `fleet run` for member {i} of {n} ({run})
[vehicle]
name = "member{i}"
sysid = {i + 1}
compid = 191

[autopilot]
url = "udpout:127.0.0.1:{API_LOCAL + offset + i}"
profile = "px4"
unused_streams = "off"  # the SITL link is this companion's alone

[thrust]
airframe = "{airframe}"
mapping = "max_thrust"

[control]
gains = "{gains}"
rate_hz = 50.0
clock = "{control_clock}"
lockstep = {lockstep}

[mission]
file = "{mission}"

[formation]
role = "{"leader" if i == 0 else "follower"}"
slot = {i}

[swarm]
publish = {publish}
peers = [{peers}]

[failsafe]
telemetry_stale_s = {1.0 if clock.kind == "realtime" else LOCKSTEP_STALE_S}
connect_timeout_s = {10.0 + CONNECT_S_PER_MEMBER * n:g}
on_signal = "land"
"""


def prepare_run(
    mission_path: Path,
    out: Path,
    clock: ClockChoice,
    vehicles: int | None = None,
    airframe: Path | None = None,
    gains: Path | None = None,
    start_file: Path | None = None,
    gcs: bool = False,
    fault_exits: Sequence[tuple[int, float]] = (),
) -> RunPlan:
    """Write the run folder's files (module docstring).

    Everything is checked before anything is written, so a rejected run leaves no
    folder behind; ConfigError for a bad mission, a troop size its shapes cannot take, a
    ``start_file`` that is not one start point per vehicle, start points too near an
    obstacle, airframe or gains files that cannot fly, a ``fault_exits`` member (index,
    loop time [s]) outside the troop, or an ``out`` that is not a new, empty or earlier
    run folder (an earlier run's folder is replaced: ``RunPlan.replaced``).
    """
    mission_path = Path(mission_path)
    base = load_mission(mission_path)
    if vehicles is None:  # not given (0 is given, and refused below)
        n = base.formation.vehicles if base.formation is not None else 1
    else:
        n = vehicles
    if not 1 <= n <= MAX_TROOP_VEHICLES:
        raise ConfigError("<arguments>", "--vehicles", n, f"must be in 1..{MAX_TROOP_VEHICLES}")
    if base.formation is None and n != 1:
        why = f"--vehicles {n}: no [formation] table (a one-vehicle mission)"
        raise ConfigError(mission_path, "formation", None, why)
    text = mission_path.read_text(encoding="utf-8")
    if base.formation is not None and n != base.formation.vehicles:
        text = _mission_with_vehicles(text, n)
        try:
            mission = load_mission_text(text, mission_path)
        except ConfigError as exc:
            raise ConfigError(mission_path, exc.key, exc.value,
                              f"with --vehicles {n}: {exc.allowed}") from None  # fmt: skip
    else:
        mission = base
    plan = troop_plan(mission, mission_path) if mission.formation is not None else None
    pts, start_src = _start_points(start_file, mission_path, n, plan)
    if plan is not None:
        for k, o in enumerate(plan.obstacles):
            c = path_clearance_m(pts, o)
            if c < plan.safety_distance_m:
                where = start_src or "the generated start points"
                raise ConfigError(where, "vehicle", None,
                                  f"a start point is {c:.1f} m from {plan.obstacle_names[k]} "
                                  f"(safety distance {plan.safety_distance_m:g} m); give "
                                  "--start with other points")  # fmt: skip
    for member, _t in fault_exits:
        if not 0 <= member < n:
            raise ConfigError("<arguments>", "--crash", f"{member}@{_t:g}",
                              f"members are 0..{n - 1}")  # fmt: skip
    airframe, gains = check_vehicle_files(airframe, gains)
    offset, lease = lease_port_offset(n)
    try:
        replaced = claim_run_folder(out)
    except ConfigError:
        lease.release()
        raise
    run_mission = out / "mission.toml"
    run_mission.write_text(text, encoding="utf-8")
    if start_src is not None:
        shutil.copyfile(start_src, out / "start.toml")
    else:
        (out / "start.toml").write_text(_starts_toml(pts), encoding="utf-8")
    swarm = free_udp_ports(n) if n > 1 else [0]
    exits = dict(fault_exits)
    member_cmds, member_dirs = [], []
    for i in range(n):
        cfg = out / f"member{i}.toml"
        cfg.write_text(_member_toml(i, n, out.name, clock, offset, swarm, airframe, gains,
                                    run_mission.resolve()), encoding="utf-8")  # fmt: skip
        d = out / f"member{i}"
        member_dirs.append(d)
        member_cmds.append([sys.executable, "-m", "companion", "--config", str(cfg),
                            "--run-dir", str(d)])  # fmt: skip
        if i in exits:
            member_cmds[-1] += ["--fault-exit-at", f"{exits[i]:g}"]
    sitl_cmd = [
        sys.executable, "-m", "sitl_sim.cli", "--vehicles", str(n), "--port-offset", str(offset),
        "--airframe", str(airframe), "--start", str(out / "start.toml"),
        "--log-dir", str(out / "sitl"), "--clock", clock.kind,
    ]  # fmt: skip
    if mission.obstacle:
        sitl_cmd += ["--world", str(run_mission)]
    if clock.kind == "speedup":
        sitl_cmd += ["--speedup", f"{clock.factor:g}"]
    if clock.kind == "lockstep":
        sitl_cmd += ["--lockstep-timeout", f"{LOCKSTEP_DROP_S:g}"]
    if api_remote_base(n) != API_REMOTE:
        sitl_cmd += ["--api-remote-base", str(api_remote_base(n))]
    if n > 10 or not gcs:
        # no GCS listens in a fleet run unless asked (--gcs): half the telemetry to encode;
        # beyond 10 vehicles 14540 + i would reach the GCS port 14550 anyway
        sitl_cmd.append("--no-gcs-link")
    home = mission.origin
    sitl_cmd += ["--home", f"{home.lat_deg},{home.lon_deg},{home.alt_amsl_m}"]
    duration = plan.path.duration_s if plan is not None else 120.0
    return RunPlan(out, mission, run_mission, n, clock, offset, sitl_cmd, member_cmds,
                   member_dirs, duration, lease, replaced, tuple(fault_exits))  # fmt: skip


def check_vehicle_files(airframe: Path | None, gains: Path | None) -> tuple[Path, Path]:
    """The airframe and gains files every member flies (default: the shipped x500), as
    absolute paths, once both load and the gains fit the airframe (ConfigError naming
    ``--airframe`` or ``--gains`` if not), so that no process starts with them broken."""
    af_path = (airframe or ROOT / "configs" / "vehicles" / "x500_quadx.toml").resolve()
    gains_path = (gains or ROOT / "configs" / "gains" / "x500_quadx.toml").resolve()
    for option, given, path in (("--airframe", airframe, af_path), ("--gains", gains, gains_path)):
        if not path.is_file():
            what = "is a folder" if path.is_dir() else "no such file"
            raise ConfigError("<arguments>", option, str(given or path), f"{what} (a TOML file)")
    af = load_airframe(af_path)
    g = load_gains(gains_path)
    try:
        flyable_params(g, af, "max_thrust", None)
    except ValueError as exc:
        hint = "" if gains else "; give --gains for this airframe"
        raise ConfigError("<arguments>", "--gains", str(gains or gains_path),
                          f"{exc} (--airframe {af_path}){hint}") from None  # fmt: skip
    return af_path, gains_path


RUN_FOLDER_MARKS = ("mission.toml", "start.toml")
"""Files every run folder has from its start (:func:`prepare_run` writes them first)."""


def claim_run_folder(out: Path) -> bool:
    """Make ``out`` an empty folder for a new run; True when it held an earlier run,
    which is removed (a folder with both :data:`RUN_FOLDER_MARKS`). Any other non-empty
    folder, a file, or a folder that cannot be made is a ConfigError on ``--out``."""
    if out.exists() and not out.is_dir():
        raise ConfigError("<arguments>", "--out", str(out), "is a file; give a folder")
    replaced = False
    if out.is_dir() and any(out.iterdir()):
        if not all((out / f).is_file() for f in RUN_FOLDER_MARKS):
            raise ConfigError("<arguments>", "--out", str(out),
                              "holds other files (not an earlier run's folder); give a new "
                              "or empty folder")  # fmt: skip
        try:
            shutil.rmtree(out)
        except OSError as exc:
            why = f"cannot remove the earlier run in it ({exc.strerror})"
            raise ConfigError("<arguments>", "--out", str(out), why) from None
        replaced = True
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        why = f"cannot write a run folder there ({exc.strerror})"
        raise ConfigError("<arguments>", "--out", str(out), why) from None
    return replaced


def _start_points(
    start_file: Path | None, mission_path: Path, n: int, plan: TroopPlan | None
) -> tuple[np.ndarray, Path | None]:
    """The start points (n, 2) [m] and the file they come from (None: generated).

    An explicit ``start_file`` must hold one ``[[vehicle]]`` per vehicle (ConfigError on
    ``--start`` if not); the shipped ``configs/fleet/<mission>/start.toml`` is used only
    when it has exactly ``n``, else the slots are spread (:func:`slot_starts`)."""
    if start_file is not None:
        try:
            pts = _read_starts(start_file)
        except FileNotFoundError:
            raise ConfigError("<arguments>", "--start", str(start_file), "no such file") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            why = f"not a start file ({type(exc).__name__}: {exc})"
            raise ConfigError(start_file, "vehicle", None,
                              f"{why}; expected [[vehicle]] tables with north_m and east_m "
                              "(sitl-sim --start)") from None  # fmt: skip
        if len(pts) != n:
            raise ConfigError(start_file, "vehicle", None,
                              f"{len(pts)} start point(s) for {n} vehicles: give one "
                              "[[vehicle]] per vehicle")  # fmt: skip
        return pts, start_file
    shipped = ROOT / "configs" / "fleet" / mission_path.stem / "start.toml"
    if shipped.is_file() and _count_vehicles(shipped) == n:
        return _read_starts(shipped), shipped
    return (slot_starts(plan) if plan is not None else np.zeros((1, 2))), None


def _read_starts(path: Path) -> np.ndarray:
    import tomllib

    data = tomllib.loads(path.read_text(encoding="utf-8"))
    return np.array([[float(v["north_m"]), float(v["east_m"])] for v in data.get("vehicle", [])])


def _count_vehicles(path: Path) -> int:
    try:
        return len(_read_starts(path))
    except (OSError, ValueError, KeyError):
        return -1
