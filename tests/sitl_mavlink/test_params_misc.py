"""Parameters, PING, TIMESYNC, missions, SET_ATTITUDE_TARGET pass-through, over loopback UDP."""

from __future__ import annotations

import math
import struct

import pytest

from sitl_sim.firmware.api import ParamType, Persona
from sitl_sim.mavlink.handlers import payload_bytes
from tests.sitl_mavlink import (
    CLIENT_COMPID,
    CLIENT_SYSID,
    FakeFirmware,
    Harness,
    i32_as_f32,
)

pytestmark = pytest.mark.sitl


@pytest.fixture
def h():
    harness = Harness()
    try:
        harness.hello()
        yield harness
    finally:
        harness.close()


def raw_int(pv_msg) -> int:
    """The int32 carried bytewise in PARAM_VALUE.param_value (exact, from the payload)."""
    payload = payload_bytes(pv_msg).ljust(4, b"\x00")
    return int(struct.unpack("<i", payload[:4])[0])


def test_param_request_list_count_and_index(h: Harness) -> None:
    got = h.request(lambda mav: mav.param_request_list_send(1, 1), {"PARAM_VALUE"}, sim_s=0.05)
    n = h.fw.params.count()
    assert len(got) == n
    assert sorted(m.param_index for m in got) == list(range(n))
    assert {m.param_count for m in got} == {n}
    by_name = {m.param_id: m for m in got}
    assert by_name["MIS_TAKEOFF_ALT"].param_type == ParamType.REAL32
    assert by_name["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)
    autostart = by_name["SYS_AUTOSTART"]
    assert autostart.param_type == ParamType.INT32 and raw_int(autostart) == 4001
    assert raw_int(by_name["NEG_ONE_TEST"]) == -1


def test_param_read_by_name_and_index(h: Harness) -> None:
    got = h.request(
        lambda mav: mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1), {"PARAM_VALUE"}, 0.01
    )
    assert len(got) == 1
    assert (got[0].param_id, got[0].param_index, got[0].param_count) == (
        "COM_OF_LOSS_T",
        2,
        h.fw.params.count(),
    )
    got = h.request(lambda mav: mav.param_request_read_send(1, 1, b"", 4), {"PARAM_VALUE"}, 0.01)
    assert got[0].param_id == "SYS_AUTOSTART"
    got = h.request(
        lambda mav: mav.param_request_read_send(1, 1, b"NO_SUCH", -1), {"PARAM_VALUE"}, 0.01
    )
    assert got == [] and h.ep.counters["param_unknown"] == 1


def test_param_set_real_int_and_bad(h: Harness) -> None:
    got = h.request(
        lambda mav: mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 3.0, ParamType.REAL32),
        {"PARAM_VALUE"},
        0.01,
    )
    assert got[0].param_value == 3.0 and h.fw.params.by_name("COM_OF_LOSS_T").value == 3.0
    got = h.request(
        lambda mav: mav.param_set_send(1, 1, b"SYS_AUTOSTART", i32_as_f32(4002), ParamType.INT32),
        {"PARAM_VALUE"},
        0.01,
    )
    assert raw_int(got[0]) == 4002 and h.fw.params.by_name("SYS_AUTOSTART").value == 4002.0
    got = h.request(
        lambda mav: mav.param_set_send(1, 1, b"COM_OF_LOSS_T", math.nan, ParamType.REAL32),
        {"PARAM_VALUE"},
        0.01,
    )
    assert got[0].param_value == 3.0  # unchanged value echoed
    got = h.request(
        lambda mav: mav.param_set_send(9, 1, b"COM_OF_LOSS_T", 7.0, ParamType.REAL32),
        {"PARAM_VALUE"},
        0.01,
    )
    assert got == [] and h.fw.params.by_name("COM_OF_LOSS_T").value == 3.0


def test_ardupilot_casts_int_params() -> None:
    h = Harness(FakeFirmware(persona=Persona.ARDUPILOT))
    try:
        h.hello()
        got = h.request(
            lambda mav: mav.param_request_read_send(1, 1, b"NEG_ONE_TEST", -1),
            {"PARAM_VALUE"},
            0.01,
        )
        assert got[0].param_value == -1.0 and got[0].param_type == ParamType.INT32
        got = h.request(
            lambda mav: mav.param_set_send(1, 1, b"SYS_AUTOSTART", 10.0, ParamType.INT32),
            {"PARAM_VALUE"},
            0.01,
        )
        assert got[0].param_value == 10.0
    finally:
        h.close()


def test_ping_echo(h: Harness) -> None:
    got = h.request(lambda mav: mav.ping_send(123456789, 42, 0, 0), {"PING"}, 0.01)
    assert len(got) == 1
    p = got[0]
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (
        123456789,
        42,
        CLIENT_SYSID,
        CLIENT_COMPID,
    )
    assert h.request(lambda mav: mav.ping_send(1, 1, 1, 1), {"PING"}, 0.01) == []  # a reply


def test_timesync_reply(h: Harness) -> None:
    got = h.request(lambda mav: mav.timesync_send(0, 987654321), {"TIMESYNC"}, 0.01)
    assert len(got) == 1
    assert got[0].ts1 == 987654321 and got[0].tc1 > 0
    assert got[0].tc1 == pytest.approx(h.now_s * 1e9, abs=0.02e9)


@pytest.mark.parametrize("mission_type", [0, 1, 2])
def test_mission_count_zero(h: Harness, mission_type: int) -> None:
    got = h.request(
        lambda mav: mav.mission_request_list_send(1, 1, mission_type), {"MISSION_COUNT"}, 0.01
    )
    assert len(got) == 1
    m = got[0]
    assert (m.count, m.mission_type, m.target_system, m.target_component) == (
        0,
        mission_type,
        CLIENT_SYSID,
        CLIENT_COMPID,
    )


def test_set_attitude_target_passes_nan_and_records_lockstep(h: Harness) -> None:
    q = [1.0, 0.0, 0.0, 0.0]
    h.client.mav.set_attitude_target_send(1234, 1, 1, 7, q, 0, 0, 0, 0.6)
    h.tick()
    assert h.fw.targets[-1].thrust == pytest.approx(0.6) and h.fw.targets[-1].type_mask == 7
    assert h.ep.last_setpoint_time_boot_ms == 1234 and h.ep.last_setpoint_wall_s is not None
    good = h.fw.accepted_target
    h.client.mav.set_attitude_target_send(1250, 1, 1, 7, [math.nan, 0, 0, 0], 0, 0, 0, math.nan)
    h.client.mav.set_attitude_target_send(1260, 5, 1, 7, q, 0, 0, 0, 0.9)  # other vehicle
    got = h.run(0.01)
    assert math.isnan(h.fw.targets[-1].q[0]) and math.isnan(h.fw.targets[-1].thrust)
    assert h.fw.accepted_target is good
    assert h.ep.last_setpoint_time_boot_ms == 1250
    assert h.ep.counters["setpoint_rejected"] == 1 and h.ep.counters["other_target"] == 1
    # The warning STATUSTEXT is the firmware's job (a rate-limited step event), so the
    # endpoint itself sends none: one warning per rejection, not two.
    assert not any(m.get_type() == "STATUSTEXT" for m in got)
    targets = [m for m in h.run(0.3) if m.get_type() == "ATTITUDE_TARGET"]
    assert targets and targets[-1].thrust == pytest.approx(0.6)


def test_statustext_chunked(h: Harness) -> None:
    text = "x" * 120
    h.ep.send_statustext(4, text, h.now_s)
    h.ep.flush()  # queued until then (or the next poll / publish)
    got = [m for m in h.drain() if m.get_type() == "STATUSTEXT"]
    assert [m.chunk_seq for m in got] == [0, 1, 2]
    assert len({m.id for m in got}) == 1 and got[0].id != 0
    assert "".join(m.text for m in got) == text
