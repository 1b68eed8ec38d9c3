"""``autopilot.unused_streams``: the config key, the link's SET_MESSAGE_INTERVAL -1
requests, and a lockstep flight in which the SITL stops the streams the companion does
not read (and keeps sending the ones it flies on)."""

from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from companion.config import load_config
from companion.link.profiles import MSG_ATTITUDE, PX4, PX4_UNUSED_STREAMS
from companion.link.pymavlink_link import PymavlinkLink
from fleet.cli import main as fleet_main
from uavcore.schema import ConfigError

from .helpers import CONFIGS, fleet_toml, write
from .test_link_receive import SYSID, FakeUdp, _pack, _packer


def _config(tmp_path: Path, extra: str, **kw: object) -> Path:
    text = fleet_toml(**kw)  # type: ignore[arg-type]
    profile = f'profile = "{kw.get("profile", "px4")}"\n'
    assert profile in text
    return write(tmp_path / "fleet.toml", text.replace(profile, profile + extra))


def test_streams_are_kept_by_default(tmp_path: Path) -> None:
    cfg = load_config(_config(tmp_path, ""))
    assert cfg.spec.autopilot.unused_streams == "keep"
    off = load_config(_config(tmp_path, 'unused_streams = "off"\n'))
    assert off.spec.autopilot.unused_streams == "off"


@pytest.mark.parametrize(
    ("extra", "profile", "words"),
    [
        ('unused_streams = "off"\n', "ardupilot", "profile 'px4'"),
        ('unused_streams = "off"\nbackend = "mavsdk"\n', "px4", "backend = 'pymavlink'"),
        ('unused_streams = "none"\n', "px4", "'keep'"),
    ],
)
def test_off_is_refused_where_it_cannot_work(
    tmp_path: Path, extra: str, profile: str, words: str
) -> None:
    with pytest.raises(ConfigError) as e:
        load_config(_config(tmp_path, extra, profile=profile))
    assert e.value.key == "autopilot.unused_streams" and e.value.path.endswith("fleet.toml")
    assert words in str(e.value)


def _sent_intervals(conn: FakeUdp) -> list[tuple[int, float]]:
    parser = mav2.MAVLink(None)
    out = []
    for raw in conn.written:
        for m in parser.parse_buffer(raw) or []:
            if m.get_type() == "COMMAND_LONG" and m.command == 511:
                assert m.target_system == SYSID and m.target_component == 1
                out.append((int(m.param1), m.param2))
    return out


def test_the_link_keeps_attitude_until_a_quaternion_arrives() -> None:
    """Before ATTITUDE_QUATERNION, ATTITUDE is the attitude source: not stopped."""
    m = _packer()
    quaternion = _pack(m, mav2.MAVLink_attitude_quaternion_message(20, 1, 0, 0, 0, 0, 0, 0))
    conn = FakeUdp([quaternion])
    link = PymavlinkLink("udpin:127.0.0.1:0", SYSID, PX4)
    link._conn, link._datagrams = conn, True
    first = link.stop_streams(PX4_UNUSED_STREAMS)
    assert MSG_ATTITUDE not in first and set(first) == set(PX4_UNUSED_STREAMS) - {MSG_ATTITUDE}
    assert _sent_intervals(conn) == [(i, -1.0) for i in first]
    link.poll(0.0)
    assert link.stop_streams((MSG_ATTITUDE,)) == (MSG_ATTITUDE,)
    assert _sent_intervals(conn)[-1] == (MSG_ATTITUDE, -1.0)


@pytest.mark.sitl
def test_a_lockstep_flight_stops_the_streams_it_does_not_read(tmp_path: Path) -> None:
    """``fleet run`` writes ``unused_streams = "off"``: after the streams step the SITL
    sends no ATTITUDE, LOCAL_POSITION_NED, ... on the companion's link, and the flight
    (on GLOBAL_POSITION_INT and ATTITUDE_QUATERNION) goes on to the end."""
    out = tmp_path / "run"
    mission = CONFIGS / "missions" / "hover_test.toml"
    code = fleet_main(["run", str(mission), "--out", str(out), "--quiet", "--no-report",
                       "--timeout", "300"])  # fmt: skip
    assert code == 0
    assert 'unused_streams = "off"' in (out / "member0.toml").read_text()
    events = (out / "member0" / "events.log").read_text()
    asked = [line for line in events.splitlines() if "unused_streams = off" in line]
    assert len(asked) == 1, events
    t_asked_ms = round(float(asked[0].split()[1]) * 1000)
    last: dict[str, int] = {}
    acks: list[int] = []
    after_acks: dict[str, int] = {}
    tlog = mavutil.mavlink_connection(str(out / "sitl" / "vehicle0.tlog"))
    while (msg := tlog.recv_match()) is not None:
        kind = msg.get_type()
        if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            continue  # what the companion sent
        if kind == "COMMAND_ACK" and msg.command == 511:
            acks.append(msg.result)
        elif len(acks) == len(PX4_UNUSED_STREAMS):
            after_acks[kind] = after_acks.get(kind, 0) + 1
        stamp = getattr(msg, "time_boot_ms", None)
        if stamp is not None:
            last[kind] = max(last.get(kind, 0), stamp)
    assert acks == [0] * len(PX4_UNUSED_STREAMS)  # each accepted
    end_ms = last["GLOBAL_POSITION_INT"]
    assert end_ms > t_asked_ms + 20_000 and last["ATTITUDE_QUATERNION"] == end_ms
    for name in ("ATTITUDE", "LOCAL_POSITION_NED", "ATTITUDE_TARGET"):
        assert t_asked_ms - 1000 < last[name] <= t_asked_ms + 20, (name, last[name])
    assert after_acks["GLOBAL_POSITION_INT"] > 1000
    stopped = {"ATTITUDE", "LOCAL_POSITION_NED", "GPS_RAW_INT", "ATTITUDE_TARGET",
               "SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS"}  # fmt: skip
    assert not stopped & set(after_acks), after_acks
