"""Discovery, COMMAND_ACK rules and on-request messages, over loopback UDP."""

from __future__ import annotations

import math

import pytest

from sitl_sim.firmware.api import MavResult
from sitl_sim.mavlink import PortInUseError, PortPlan, VehicleEndpoint, check_fleet_ports
from sitl_sim.mavlink.telemetry import PX4_CAPABILITIES
from tests.sitl_mavlink import CLIENT_COMPID, CLIENT_SYSID, HOME, FakeFirmware, Harness

pytestmark = pytest.mark.sitl


@pytest.fixture
def h():
    harness = Harness(gcs_client=True)
    try:
        yield harness
    finally:
        harness.close()


def test_heartbeat_discovery_on_both_links(h: Harness) -> None:
    api = h.run(1.5)
    gcs = h.drain(h.gcs)  # drained after; the GCS socket buffer holds 1.5 s easily
    for msgs in (api, gcs):
        hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
        assert len(hbs) >= 1
        hb = hbs[0]
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.autopilot == 12 and hb.type == 2
        assert hb.base_mode & 1 and hb.custom_mode == 0x03040000
        assert hb.get_header().incompat_flags == 0  # unsigned MAVLink 2
        assert hb.get_msgbuf()[0] == 0xFD


def test_autopilot_version_ack_first(h: Harness) -> None:
    h.hello()
    got = h.request(
        lambda mav: mav.command_long_send(1, 1, 512, 0, 148, *([math.nan] * 6)),
        {"COMMAND_ACK", "AUTOPILOT_VERSION"},
        sim_s=0.01,
    )
    assert [m.get_type() for m in got] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    ack, ver = got
    assert ack.command == 512 and ack.result == MavResult.ACCEPTED
    assert (ack.target_system, ack.target_component) == (CLIENT_SYSID, CLIENT_COMPID)
    assert ack.get_srcComponent() == 1
    assert ver.capabilities == PX4_CAPABILITIES
    assert ver.capabilities & 4 and ver.capabilities & 16 and ver.capabilities & 8192
    assert not ver.capabilities & 32  # no FTP
    assert ver.flight_sw_version >> 24 == 1 and ver.uid != 0


def test_request_autopilot_capabilities_520(h: Harness) -> None:
    h.hello()
    got = h.request(
        lambda mav: mav.command_long_send(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0),
        {"COMMAND_ACK", "AUTOPILOT_VERSION"},
        sim_s=0.01,
    )
    assert [m.get_type() for m in got] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert got[0].result == MavResult.ACCEPTED


def test_every_command_acked_unknown_unsupported(h: Harness) -> None:
    h.hello()
    for cmd, expect in [(31337, MavResult.UNSUPPORTED), (400, MavResult.ACCEPTED)]:
        acks = h.command(cmd, 1.0)
        assert len(acks) == 1, acks
        assert acks[0].command == cmd and acks[0].result == expect
    assert h.fw.armed
    acks = h.command(512, 99999)  # unknown message id
    assert [a.result for a in acks] == [MavResult.UNSUPPORTED]
    acks = h.command(512, math.nan)
    assert [a.result for a in acks] == [MavResult.DENIED]


def test_duplicate_commands_reacked(h: Harness) -> None:
    h.hello()
    for _ in range(3):
        h.client.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    acks = [m for m in h.run(0.05) if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [MavResult.ACCEPTED] * 3
    assert len(h.fw.commands) == 3


def test_refusal_gets_ack_and_statustext(h: Harness) -> None:
    h.hello()
    got = h.request(
        lambda mav: mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0),
        {"COMMAND_ACK", "STATUSTEXT"},
    )
    assert got[0].get_type() == "COMMAND_ACK"
    assert got[0].result == MavResult.TEMPORARILY_REJECTED
    assert any("no offboard" in m.text for m in got[1:])


def test_commands_for_others_ignored(h: Harness) -> None:
    h.hello()
    assert h.command(400, 1.0, target=7) == []
    got = h.request(
        lambda mav: mav.command_long_send(1, 50, 400, 0, 1, 0, 0, 0, 0, 0, 0), {"COMMAND_ACK"}
    )
    assert got == []
    assert h.fw.commands == [] and not h.fw.armed
    assert h.ep.counters["other_target"] == 2
    # broadcast is for us
    acks = h.command(400, 1.0, target=0)
    assert [a.result for a in acks] == [MavResult.ACCEPTED]


def test_command_int_and_nan_params(h: Harness) -> None:
    h.hello()
    got = h.request(
        lambda mav: mav.command_int_send(
            1, 1, 6, 400, 0, 0, 1, math.nan, 0, 0, 473977420, 85455940, 10
        ),
        {"COMMAND_ACK"},
    )
    assert [a.result for a in got] == [MavResult.ACCEPTED]
    cmd = h.fw.commands[-1]
    assert math.isnan(cmd.params[1])
    assert cmd.params[4] == pytest.approx(47.397742) and cmd.params[5] == pytest.approx(8.545594)


def test_home_position_and_message_intervals(h: Harness) -> None:
    h.hello()
    got = h.request(
        lambda mav: mav.command_long_send(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0),
        {"COMMAND_ACK", "HOME_POSITION"},
        sim_s=0.003,
    )
    assert [m.get_type() for m in got] == ["COMMAND_ACK", "HOME_POSITION"]
    home = got[1]
    assert home.latitude == round(HOME[0] * 1e7) and home.altitude == round(HOME[2] * 1000)
    got = h.request(
        lambda mav: mav.command_long_send(1, 1, 510, 0, 30, 0, 0, 0, 0, 0, 0),
        {"COMMAND_ACK", "MESSAGE_INTERVAL"},
        sim_s=0.003,
    )
    assert got[1].message_id == 30 and got[1].interval_us == 10000


def test_port_in_use_error_names_port_and_vehicle() -> None:
    h = Harness()
    try:
        with pytest.raises(PortInUseError) as e:
            VehicleEndpoint(0, h.fw.persona, FakeFirmware(), HOME, ports=h.plan)
        assert e.value.port == h.plan.api_local(0)
        assert str(h.plan.api_local(0)) in str(e.value) and "vehicle 0" in str(e.value)
        # GCS port taken, API free: the API socket must be released again
        plan = PortPlan(
            api_local_base=0,  # any free port
            api_remote_base=h.plan.api_remote_base,
            gcs_local_base=h.plan.gcs_local_base,
            gcs_remote_port=h.plan.gcs_remote_port,
        )
        with pytest.raises(PortInUseError) as e2:
            VehicleEndpoint(0, h.fw.persona, FakeFirmware(), HOME, ports=plan)
        assert "GCS" in str(e2.value)
    finally:
        h.close()


def test_check_fleet_ports() -> None:
    check_fleet_ports(10, PortPlan())
    with pytest.raises(ValueError, match="14550"):
        check_fleet_ports(11, PortPlan())
    with pytest.raises(ValueError):
        check_fleet_ports(2, PortPlan(api_local_base=18570, gcs_local_base=18571))
