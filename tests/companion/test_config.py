"""Fleet config validation: every bad-config kind names file, key, value and what is allowed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from companion.config import load_config, parse_host_port, parse_url
from uavcore.schema import ConfigError

from .helpers import CONFIGS, ROOT, SHORT_MISSION, fleet_toml, write

SHIPPED = sorted((CONFIGS / "fleet").glob("**/member*.toml")) + sorted(
    (CONFIGS / "fleet").glob("*.toml")
)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_shipped_configs_load(path: Path) -> None:
    cfg = load_config(path)
    assert cfg.mission_path.is_file() and cfg.airframe.name == "x500_quadx"
    assert cfg.spec.vehicle.compid == 191


def test_relative_paths_resolve_against_the_config_folder(tmp_path: Path) -> None:
    cfg = load_config(CONFIGS / "fleet" / "sitl_px4.toml")
    assert cfg.airframe_path == (CONFIGS / "vehicles" / "x500_quadx.toml").resolve()
    assert cfg.log_dir == (ROOT / "runs" / "companion").resolve()


def _bad(tmp_path: Path, old: str, new: str, **kw: object) -> ConfigError:
    text = fleet_toml(**kw)  # type: ignore[arg-type]
    assert old in text, old
    p = write(tmp_path / "fleet.toml", text.replace(old, new))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    return e.value


@pytest.mark.parametrize(
    ("old", "new", "key", "value"),
    [
        ("sysid = 1\n", "", "vehicle.sysid", None),  # missing
        ("sysid = 1\n", "sysid = 1\ncolour = 'red'\n", "vehicle.colour", None),  # unknown
        ("sysid = 1\n", "sysid = 'one'\n", "vehicle.sysid", "one"),  # wrong type
        ("sysid = 1\n", "sysid = 300\n", "vehicle.sysid", 300),  # out of range
        ("rate_hz = 50.0", "rate_hz = 20.0", "control.rate_hz", 20.0),  # below 50 Hz
        ('profile = "px4"', 'profile = "inav"', "autopilot.profile", "inav"),  # not a choice
        ('clock = "wall"', 'clock = "gps"', "control.clock", "gps"),
        ("lockstep = false", "lockstep = true", "control.lockstep", True),  # needs autopilot
        ('mapping = "max_thrust"', 'mapping = "hover_thrust"', "thrust.hover_thrust", None),
        ('mapping = "max_thrust"', 'mapping = "max_thrust"\nhover_thrust = 0.5',
         "thrust.hover_thrust", 0.5),
        ("telemetry_stale_s = 1.0", "telemetry_stale_s = 0.0", "failsafe.telemetry_stale_s", 0.0),
        ("[log]", "[formation]\nrole = 'follower'\nslot = 0\n[log]", "formation.slot", 0),
        ("[log]", "[swarm]\npublish = 'nowhere'\n[log]", "swarm.publish", "nowhere"),
        ("[log]", "[swarm]\npeers = ['a:1', 'a:1']\n[log]", "swarm.peers", ["a:1", "a:1"]),
        ("[log]", "[weather]\nwind = 3\n[log]", "weather", None),  # unknown table
    ],
)  # fmt: skip
def test_bad_config_names_file_key_value(
    tmp_path: Path, old: str, new: str, key: str, value: object
) -> None:
    err = _bad(tmp_path, old, new)
    assert err.path.endswith("fleet.toml")
    assert err.key == key
    if value is not None:
        assert err.value == value
        assert repr(value) in str(err)
    assert err.allowed and key in str(err)


@pytest.mark.parametrize(
    "url",
    ["udp:127.0.0.1:14540", "udpin:127.0.0.1", "udpin:127.0.0.1:70000", "tcp::5760",
     "serial", "/dev/", "http://x:1", "udpout:host name:1"],
)  # fmt: skip
def test_bad_urls_are_refused(tmp_path: Path, url: str) -> None:
    err = _bad(tmp_path, 'url = "udpin:127.0.0.1:14540"', f'url = "{url}"')
    assert err.key == "autopilot.url" and err.value == url
    assert "udpin:HOST:PORT" in err.allowed


@pytest.mark.parametrize(
    ("url", "kind", "host", "port", "device"),
    [
        ("udpin:0.0.0.0:14540", "udpin", "0.0.0.0", 14540, ""),
        ("udpout:192.168.1.5:14580", "udpout", "192.168.1.5", 14580, ""),
        ("tcp:localhost:5760", "tcp", "localhost", 5760, ""),
        ("/dev/ttyTHS1", "serial", "", 0, "/dev/ttyTHS1"),
        ("/dev/serial/by-id/usb-Holybro_Pixhawk6C-if00", "serial", "", 0,
         "/dev/serial/by-id/usb-Holybro_Pixhawk6C-if00"),
        ("COM3", "serial", "", 0, "COM3"),
    ],
)  # fmt: skip
def test_url_forms(url: str, kind: str, host: str, port: int, device: str) -> None:
    u = parse_url(url)
    assert (u.kind, u.host, u.port, u.device) == (kind, host, port, device)


def test_host_port() -> None:
    assert parse_host_port("10.0.0.2:15001") == ("10.0.0.2", 15001)
    with pytest.raises(ValueError):
        parse_host_port("10.0.0.2")


def test_missing_referenced_file_names_the_config_key(tmp_path: Path) -> None:
    err = _bad(tmp_path, "\nfile = ", "\nfile = 'nope.toml' #")
    assert err.key == "mission.file" and "no such file" in err.allowed


def test_gains_of_another_airframe_is_non_physical(tmp_path: Path) -> None:
    text = fleet_toml().replace(
        str(CONFIGS / "gains" / "x500_quadx.toml"), str(CONFIGS / "gains" / "os4_plus.toml")
    )
    with pytest.raises(ConfigError) as e:
        load_config(write(tmp_path / "f.toml", text))
    assert e.value.key == "control.gains" and "os4_plus" in str(e.value)


def test_lockstep_rate_must_match_a_10ms_grid(tmp_path: Path) -> None:
    text = fleet_toml(clock="autopilot", lockstep=True).replace("rate_hz = 50.0", "rate_hz = 80.0")
    with pytest.raises(ConfigError) as e:
        load_config(write(tmp_path / "f.toml", text))
    assert e.value.key == "control.rate_hz"


def test_error_in_the_mission_file_names_the_mission(tmp_path: Path) -> None:
    m = write(tmp_path / "m.toml", SHORT_MISSION.replace("altitude_m = 3.0", "altitude_m = 0.5"))
    p = write(tmp_path / "f.toml", fleet_toml(mission=m))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.path == str(m) and e.value.key == "takeoff.altitude_m"


def test_cli_bad_config_is_one_line_exit_2(tmp_path: Path) -> None:
    p = write(tmp_path / "f.toml", fleet_toml().replace("sysid = 1", "sysid = 0"))
    r = subprocess.run(
        [sys.executable, "-m", "companion", "--config", str(p)],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert str(p) in lines[0] and "'vehicle.sysid' = 0" in lines[0] and ">= 1" in lines[0]
