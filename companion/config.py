"""Fleet configs (``configs/fleet/<vehicle>.toml``): one file per companion process.

Validated with :mod:`uavcore.schema`: a missing or unknown key, a wrong type, a value
out of range or a non-physical combination is one :class:`~uavcore.schema.ConfigError`
naming the file, the dotted key, the value and what is allowed (``companion`` prints it
on one line and exits 2). **Relative paths resolve against the config file's folder**
(so ``airframe = "../vehicles/x500_quadx.toml"`` from ``configs/fleet/``), whatever the
working directory.

Sections: ``[vehicle]``, ``[autopilot]``, ``[thrust]``, ``[control]``, ``[mission]``,
``[formation]``, ``[swarm]``, ``[log]``, ``[failsafe]``; every key, unit and default is
in docs/companion.md and in the ``spec(doc=...)`` of the fields below.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from companion.control.gains import GainsFile, load_gains, position_params
from companion.control.position import PositionParams, ThrustMapping
from companion.formation.far_peers import far_period_error
from companion.link.profiles import ProfileName
from companion.mission import MissionFile, load_mission
from uavcore.airframe import Airframe, load_airframe
from uavcore.schema import ConfigError, load_file, spec
from uavcore.signing import SigningError, load_key

UrlKind = Literal["udpin", "udpout", "tcp", "serial"]

_HOSTPORT = re.compile(r"^(?P<host>[A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>[0-9]{1,5})$")
_SERIAL = re.compile(r"^(/dev/[A-Za-z0-9_./\-]+|COM[0-9]+)$")
URL_FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device (/dev/ttyX)"


@dataclass(frozen=True)
class ConnectionUrl:
    """A parsed autopilot URL (pymavlink form)."""

    kind: UrlKind
    host: str = ""
    port: int = 0
    device: str = ""


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); ValueError with the reason."""
    m = _HOSTPORT.match(text)
    if m is None:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    port = int(m.group("port"))
    if not 1 <= port <= 65535:
        raise ValueError(f"port must be 1..65535, got {port}")
    return m.group("host"), port


def parse_url(url: str) -> ConnectionUrl:
    """Validate a pymavlink connection URL (see :data:`URL_FORMS`); ValueError if bad."""
    for kind in ("udpin", "udpout", "tcp"):
        if url.startswith(kind + ":"):
            try:
                host, port = parse_host_port(url[len(kind) + 1 :])
            except ValueError as exc:
                raise ValueError(f"{exc}; expected {URL_FORMS}") from None
            return ConnectionUrl(kind, host, port)
    if _SERIAL.match(url):
        return ConnectionUrl("serial", device=url)
    raise ValueError(f"expected {URL_FORMS}")


def mavsdk_url(url: str, baud: int = 921600) -> str:
    """The MAVSDK 4 form of a config URL (pymavlink form, see :data:`URL_FORMS`).

    ``udpin:H:P`` -> ``udpin://H:P``, ``udpout:H:P`` -> ``udpout://H:P``, ``tcp:H:P`` ->
    ``tcpout://H:P`` (MAVSDK's ``tcp://`` is deprecated), a serial device ``/dev/ttyX``
    -> ``serial:///dev/ttyX:BAUD`` (``COMn`` -> ``serial://COMn:BAUD``). ValueError if bad.
    """
    u = parse_url(url)
    if u.kind == "serial":
        return f"serial://{u.device}:{baud}"
    scheme = "tcpout" if u.kind == "tcp" else u.kind
    return f"{scheme}://{u.host}:{u.port}"


@dataclass(frozen=True)
class VehicleSpec:
    """``[vehicle]``."""

    name: str = field(metadata=spec(doc="vehicle name (log folder, progress lines)"))
    sysid: int = field(metadata=spec(doc="MAVLink system id of the vehicle", ge=1, le=255))
    compid: int = field(
        default=191, metadata=spec(doc="our component id (191 onboard computer)", ge=1, le=255)
    )

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9_.\-]{1,64}", self.name):
            raise ValueError("name: letters, digits, '_', '-', '.' only (1-64 characters)")
        if self.compid == 1:
            raise ValueError("compid: 1 is the autopilot's component id")


@dataclass(frozen=True)
class AutopilotSpec:
    """``[autopilot]``: how to reach the autopilot and which profile it follows."""

    url: str = field(metadata=spec(doc=f"connection URL: {URL_FORMS}"))
    profile: ProfileName = field(metadata=spec(doc="autopilot profile: px4 or ardupilot"))
    baud: int = field(
        default=921600, metadata=spec(doc="serial baud rate (serial URLs)", unit="bit/s",
                                      ge=9600, le=3_000_000)
    )  # fmt: skip
    backend: Literal["pymavlink", "mavsdk"] = field(
        default="pymavlink",
        metadata=spec(doc="link backend: pymavlink (every profile) or mavsdk (px4 only)"),
    )
    signing_key_file: str = field(
        default="",
        metadata=spec(doc="MAVLink 2 signing key file ('' = unsigned; 64 hex chars or a "
                      "passphrase, as sitl-sim --signing-key); pymavlink backend only"),
    )  # fmt: skip
    unused_streams: Literal["keep", "off"] = field(
        default="keep",
        metadata=spec(doc="keep: leave the autopilot's streams as they are; off: turn off "
                      "the PX4 onboard streams the companion does not read, for a link no "
                      "other program shares (px4 profile, pymavlink backend)"),
    )  # fmt: skip

    def __post_init__(self) -> None:
        try:
            parse_url(self.url)
        except ValueError as exc:
            raise ValueError(f"url: {exc}") from None
        if self.backend == "mavsdk" and self.profile != "px4":
            raise ValueError(
                "backend: 'mavsdk' flies through MAVSDK's Offboard plugin, PX4 only; "
                f"use backend = 'pymavlink' with profile '{self.profile}'"
            )
        if self.unused_streams == "off" and self.profile != "px4":
            raise ValueError(
                "unused_streams: 'off' is for profile 'px4' (the ardupilot profile asks for "
                "the streams it reads and no others); use 'keep'"
            )
        if self.unused_streams == "off" and self.backend == "mavsdk":
            raise ValueError(
                "unused_streams: 'off' needs backend = 'pymavlink' (MAVSDK's plugins read "
                "streams of their own); use 'keep'"
            )


@dataclass(frozen=True)
class ThrustSpec:
    """``[thrust]``: the airframe and how newtons become ``thrust_norm``."""

    airframe: str = field(metadata=spec(doc="airframe TOML (mass, max thrust)"))
    mapping: Literal["max_thrust", "hover_thrust"] = field(
        metadata=spec(doc="max_thrust (bundled SITL) or hover_thrust (real autopilot)")
    )
    hover_thrust: float = field(
        default=0.0,
        metadata=spec(doc="hover throttle (e.g. PX4 MPC_THR_HOVER), mapping hover_thrust only",
                      ge=0.0, lt=1.0),
    )  # fmt: skip

    def __post_init__(self) -> None:
        if self.mapping == "hover_thrust" and not 0.05 <= self.hover_thrust <= 0.95:
            raise ValueError(
                "hover_thrust: mapping 'hover_thrust' needs hover_thrust in 0.05..0.95 "
                "(the autopilot's hover throttle, e.g. MPC_THR_HOVER)"
            )
        if self.mapping == "max_thrust" and self.hover_thrust != 0.0:
            raise ValueError(
                "hover_thrust: only with mapping = 'hover_thrust' (max_thrust uses the airframe)"
            )


@dataclass(frozen=True)
class ControlSpec:
    """``[control]``: gains, loop rate and clock."""

    gains: str = field(metadata=spec(doc="gains TOML of the position loop"))
    rate_hz: float = field(
        default=50.0, metadata=spec(doc="control loop rate", unit="Hz", ge=50.0, le=400.0)
    )
    clock: Literal["wall", "autopilot"] = field(
        default="wall",
        metadata=spec(doc="wall (time.monotonic) or autopilot (telemetry time_boot_ms)"),
    )
    lockstep: bool = field(
        default=False, metadata=spec(doc="follow the bundled SITL's lockstep contract")
    )

    def __post_init__(self) -> None:
        if self.lockstep and self.clock != "autopilot":
            raise ValueError("lockstep: lockstep = true needs clock = 'autopilot'")
        if self.lockstep:
            period_ms = 1000.0 / self.rate_hz
            if abs(period_ms - round(period_ms)) > 1e-9 or round(period_ms) % 10:
                raise ValueError(
                    "rate_hz: lockstep needs a period that is a multiple of 10 ms (50 or 100 Hz),"
                    " equal to sitl-sim's --lockstep-period-ms"
                )


@dataclass(frozen=True)
class MissionRefSpec:
    """``[mission]``."""

    file: str = field(metadata=spec(doc="mission TOML"))


@dataclass(frozen=True)
class FormationSpec:
    """``[formation]``: this vehicle's place in the troop (the shape is in the mission)."""

    role: Literal["leader", "follower"] = field(
        default="leader", metadata=spec(doc="leader or follower")
    )
    slot: int = field(default=0, metadata=spec(doc="formation slot (0 = leader)", ge=0, le=255))

    def __post_init__(self) -> None:
        if self.role == "leader" and self.slot != 0:
            raise ValueError("slot: the leader has slot 0")
        if self.role == "follower" and self.slot == 0:
            raise ValueError("slot: a follower needs a slot >= 1")


@dataclass(frozen=True)
class SwarmSpec:
    """``[swarm]``: the swarm link (docs/swarm.md): UDP to every peer, own sysid, compid 191."""

    publish: str = field(default="", metadata=spec(doc="own HOST:PORT ('' = no swarm link)"))
    peers: tuple[str, ...] = field(default=(), metadata=spec(doc="peers' HOST:PORT"))
    publish_hz: float = field(
        default=10.0, metadata=spec(doc="state publish rate", unit="Hz", ge=10.0, le=100.0)
    )
    signing_key_file: str = field(
        default="",
        metadata=spec(doc="MAVLink 2 signing key file for the swarm link ('' = unsigned)"),
    )

    def __post_init__(self) -> None:
        if self.publish:
            try:
                parse_host_port(self.publish)
            except ValueError as exc:
                raise ValueError(f"publish: {exc}") from None
        for i, p in enumerate(self.peers):
            try:
                parse_host_port(p)
            except ValueError as exc:
                raise ValueError(f"peers: entry {i}: {exc}") from None
        if self.publish and self.publish in self.peers:
            raise ValueError("peers: must not contain our own publish address")
        if len(set(self.peers)) != len(self.peers):
            raise ValueError("peers: duplicate addresses")


@dataclass(frozen=True)
class LogSpec:
    """``[log]``."""

    dir: str = field(
        default="runs", metadata=spec(doc="folder of the run folders (<vehicle>-<time>/)")
    )


@dataclass(frozen=True)
class FailsafeSpec:
    """``[failsafe]``: limits and step timeouts (flight steps in the loop's clock)."""

    telemetry_stale_s: float = field(
        default=1.0,
        metadata=spec(doc="no position for this long (wall time) = stale", unit="s",
                      ge=0.1, le=10.0),
    )  # fmt: skip
    on_signal: Literal["hold", "land"] = field(
        default="hold", metadata=spec(doc="action on SIGINT/SIGTERM in flight")
    )
    connect_timeout_s: float = field(
        default=10.0, metadata=spec(doc="first heartbeat (wall time)", unit="s", gt=0.0, le=600.0)
    )
    health_timeout_s: float = field(
        default=60.0, metadata=spec(doc="streams, position, home", unit="s", gt=0.0, le=600.0)
    )
    arm_timeout_s: float = field(
        default=15.0, metadata=spec(doc="arming (retried)", unit="s", gt=0.0, le=600.0)
    )
    mode_timeout_s: float = field(
        default=5.0, metadata=spec(doc="offboard/guided switch", unit="s", gt=0.0, le=60.0)
    )
    takeoff_timeout_s: float = field(
        default=60.0, metadata=spec(doc="take-off", unit="s", gt=0.0, le=600.0)
    )
    mission_margin_s: float = field(
        default=30.0,
        metadata=spec(doc="mission phase: reference duration + this", unit="s", ge=0.0),
    )
    land_timeout_s: float = field(
        default=120.0, metadata=spec(doc="descent and autopilot landing", unit="s", gt=0.0)
    )
    disarm_timeout_s: float = field(
        default=30.0, metadata=spec(doc="wait for the disarm after landing", unit="s", gt=0.0)
    )
    takeover_monitor_s: float = field(
        default=60.0,
        metadata=spec(doc="monitor after a takeover until disarmed", unit="s", ge=0.0),
    )


@dataclass(frozen=True)
class FleetConfig:
    """A complete fleet config (one vehicle's companion)."""

    vehicle: VehicleSpec
    autopilot: AutopilotSpec
    thrust: ThrustSpec
    control: ControlSpec
    mission: MissionRefSpec
    formation: FormationSpec = field(default_factory=FormationSpec)
    swarm: SwarmSpec = field(default_factory=SwarmSpec)
    log: LogSpec = field(default_factory=LogSpec)
    failsafe: FailsafeSpec = field(default_factory=FailsafeSpec)

    def __post_init__(self) -> None:
        if self.failsafe.telemetry_stale_s < 3.0 / self.control.rate_hz:
            raise ValueError("failsafe.telemetry_stale_s: must be at least 3 loop periods")
        if self.autopilot.backend == "mavsdk" and self.control.clock != "wall":
            raise ValueError(
                "control.clock: backend 'mavsdk' needs clock = 'wall' (MAVSDK resends "
                "setpoints and times out on the wall clock; no speed-up, no lockstep)"
            )


@dataclass(frozen=True)
class LoadedConfig:
    """A fleet config with its files loaded and its paths resolved."""

    path: Path
    spec: FleetConfig
    airframe: Airframe
    gains: GainsFile
    mission: MissionFile
    position_params: PositionParams
    airframe_path: Path
    gains_path: Path
    mission_path: Path
    log_dir: Path
    autopilot_signing_key: bytes | None = None
    swarm_signing_key: bytes | None = None


def resolve(config_path: Path, value: str) -> Path:
    """A path from a config: absolute, or relative to the config file's folder."""
    p = Path(value).expanduser()
    return p if p.is_absolute() else (config_path.parent / p).resolve()


def _existing(config_path: Path, key: str, value: str) -> Path:
    p = resolve(config_path, value)
    if not p.is_file():
        raise ConfigError(
            config_path,
            key,
            value,
            f"no such file: {p} (relative paths start at the config's folder)",
        )
    return p


def _signing_key(config_path: Path, key: str, value: str) -> bytes | None:
    if not value:
        return None
    p = _existing(config_path, key, value)
    try:
        return load_key(p)
    except SigningError as exc:
        raise ConfigError(config_path, key, value, str(exc)) from None


def _check_troop(cpath: Path, fc: FleetConfig, mission: MissionFile) -> None:
    """The config's [formation] and [swarm] must fit the mission's troop."""
    f = mission.formation
    if f is None:
        if fc.formation.slot != 0:
            raise ConfigError(cpath, "formation.slot", fc.formation.slot,
                              f"the mission {fc.mission.file} has no [formation] table (not a "
                              "troop mission): only slot 0 (leader) can fly it")  # fmt: skip
        return
    if fc.formation.slot >= f.vehicles:
        raise ConfigError(cpath, "formation.slot", fc.formation.slot,
                          f"the mission's troop has {f.vehicles} vehicles: slots 0.."
                          f"{f.vehicles - 1}")  # fmt: skip
    if len(fc.swarm.peers) != f.vehicles - 1:
        raise ConfigError(cpath, "swarm.peers", list(fc.swarm.peers),
                          f"the mission's troop has {f.vehicles} vehicles: list the other "
                          f"{f.vehicles - 1} members' HOST:PORT")  # fmt: skip
    if f.vehicles > 1 and not fc.swarm.publish:
        raise ConfigError(cpath, "swarm.publish", fc.swarm.publish,
                          "a troop member needs its own swarm HOST:PORT")  # fmt: skip
    why = far_period_error(f.far_peer_every, fc.swarm.publish_hz, f.leader_timeout_s)
    if f.far_peer_m > 0.0 and why is not None:
        raise ConfigError(cpath, "swarm.publish_hz", fc.swarm.publish_hz,
                          f"with the mission's far_peer_every = {f.far_peer_every} "
                          f"({fc.mission.file}): {why}")  # fmt: skip


def flyable_params(
    gains: GainsFile, airframe: Airframe, mapping: ThrustMapping, hover_thrust: float | None
) -> PositionParams:
    """The position loop's parameters for ``gains`` on ``airframe``; ValueError saying
    why not (gains tuned for another airframe, or gains this airframe cannot fly)."""
    if gains.info.airframe != airframe.name:
        raise ValueError(
            f"these gains are for airframe '{gains.info.airframe}', the airframe is "
            f"'{airframe.name}'"
        )
    return position_params(gains, airframe, mapping, hover_thrust)


def load_config(path: str | Path) -> LoadedConfig:
    """Load a fleet config and everything it names; raises ConfigError on any problem."""
    cpath = Path(path)
    fc = load_file(FleetConfig, cpath)
    af_path = _existing(cpath, "thrust.airframe", fc.thrust.airframe)
    gains_path = _existing(cpath, "control.gains", fc.control.gains)
    mission_path = _existing(cpath, "mission.file", fc.mission.file)
    airframe = load_airframe(af_path)
    gains = load_gains(gains_path)
    mission = load_mission(mission_path)
    _check_troop(cpath, fc, mission)
    hover = fc.thrust.hover_thrust if fc.thrust.mapping == "hover_thrust" else None
    try:
        pp = flyable_params(gains, airframe, fc.thrust.mapping, hover)
    except ValueError as exc:
        raise ConfigError(cpath, "control.gains", fc.control.gains,
                          f"{exc} ({fc.thrust.airframe})") from None  # fmt: skip
    return LoadedConfig(
        path=cpath,
        spec=fc,
        airframe=airframe,
        gains=gains,
        mission=mission,
        position_params=pp,
        airframe_path=af_path,
        gains_path=gains_path,
        mission_path=mission_path,
        log_dir=resolve(cpath, fc.log.dir),
        autopilot_signing_key=_signing_key(
            cpath, "autopilot.signing_key_file", fc.autopilot.signing_key_file
        ),
        swarm_signing_key=_signing_key(cpath, "swarm.signing_key_file", fc.swarm.signing_key_file),
    )
