"""Mode encodings, DO_SET_MODE decoding and HEARTBEAT fields per persona (checklist 1.2, 2, 6)."""

from __future__ import annotations

import math

import pytest

from sitl_sim.firmware import modes as M
from sitl_sim.firmware.api import Cmd, MavResult, MavState, Persona

from .sim import NAN, Sim, attitude_target, make_firmware


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("OFFBOARD", 0x00060000),
        ("AUTO.TAKEOFF", 0x02040000),
        ("AUTO.LOITER", 0x03040000),
        ("AUTO.LAND", 0x06040000),
        ("AUTO.RTL", 0x05040000),
        ("AUTO.MISSION", 0x04040000),
        ("POSCTL", 0x00030000),
        ("MANUAL", 0x00010000),
        ("STABILIZED", 0x00070000),
    ],
)
def test_px4_custom_mode_values(name: str, value: int) -> None:
    m = M.mode_for(Persona.PX4, name)
    assert m.custom_mode == value
    assert value & 0xFFFF == 0
    assert M.mode_by_custom(Persona.PX4, value) is m


@pytest.mark.parametrize(
    ("name", "number"),
    [("STABILIZE", 0), ("ALT_HOLD", 2), ("GUIDED", 4), ("LOITER", 5), ("RTL", 6), ("LAND", 9),
     ("BRAKE", 17), ("GUIDED_NOGPS", 20), ("TURTLE", 28)],
)  # fmt: skip
def test_copter_mode_numbers(name: str, number: int) -> None:
    assert M.mode_for(Persona.ARDUPILOT, name).custom_mode == number


def test_decode_set_mode_px4_mavsdk_style() -> None:
    # MAVSDK: param1 = 1 (+128 armed), param2 = main, param3 = sub
    assert M.decode_set_mode(Persona.PX4, 1, 6, 0).mode == M.mode_for(Persona.PX4, "OFFBOARD")
    assert M.decode_set_mode(Persona.PX4, 129, 4, 3).mode == M.mode_for(Persona.PX4, "AUTO.LOITER")
    # sub mode is ignored outside AUTO, NaN accepted there
    assert M.decode_set_mode(Persona.PX4, 1, 6, NAN).mode == M.mode_for(Persona.PX4, "OFFBOARD")
    bad = M.decode_set_mode(Persona.PX4, 1, 42, 0)
    assert bad.mode is None and not bad.unsupported
    nocustom = M.decode_set_mode(Persona.PX4, 0, 6, 0)
    assert nocustom.mode is None and nocustom.unsupported


def test_decode_set_mode_ardupilot() -> None:
    assert M.decode_set_mode(Persona.ARDUPILOT, 1, 20, 0).mode == M.mode_for(
        Persona.ARDUPILOT, "GUIDED_NOGPS"
    )
    assert M.decode_set_mode(Persona.ARDUPILOT, 1, 8, 0).mode is None  # 8 is not a mode
    assert M.decode_set_mode(Persona.ARDUPILOT, 1, 4.5, 0).mode is None


def test_heartbeat_px4_boot_armed_failsafe() -> None:
    fw = make_firmware("px4")
    hb = fw.heartbeat()
    assert (hb.autopilot, hb.custom_mode, hb.system_status) == (12, 0x03040000, MavState.STANDBY)
    assert hb.base_mode == 29 and not hb.armed  # CUSTOM|AUTO|GUIDED|STABILIZE, as PX4 SITL
    assert fw.streams_by_default()
    s = Sim(fw)
    assert s.arm().result == MavResult.ACCEPTED
    hb = fw.heartbeat()
    assert hb.base_mode == 157 and hb.armed and hb.system_status == MavState.ACTIVE


def test_heartbeat_ardupilot() -> None:
    fw = make_firmware("ardupilot", defaults={"SIM_EKF_READY_T": 0.0})
    hb = fw.heartbeat()
    assert (hb.autopilot, hb.custom_mode, hb.base_mode) == (3, 0, 81)
    assert hb.system_status == MavState.STANDBY and hb.mode_name == "STABILIZE"
    assert not fw.streams_by_default()
    assert make_firmware("ardupilot", stream_by_default=True).streams_by_default()
    s = Sim(fw)
    assert s.set_mode_ap(20).result == MavResult.ACCEPTED
    assert fw.heartbeat().custom_mode == 20
    assert s.arm().result == MavResult.ACCEPTED
    hb = fw.heartbeat()
    # armed on the ground: ArduCopter reports STANDBY while land_complete
    assert hb.base_mode == 81 + 128 and hb.system_status == MavState.STANDBY
    s.stream = attitude_target(thrust=0.8)
    s.run(1.5)
    assert fw.heartbeat().system_status == MavState.ACTIVE


def test_px4_manual_modes_rejected_without_rc() -> None:
    s = Sim(make_firmware("px4"))
    for main in (M.Px4MainMode.MANUAL, M.Px4MainMode.POSCTL, M.Px4MainMode.ALTCTL,
                 M.Px4MainMode.STABILIZED, M.Px4MainMode.ACRO):  # fmt: skip
        out = s.set_mode_px4(main)
        assert out.result == MavResult.TEMPORARILY_REJECTED
        assert out.text.startswith("Switching to") and len(out.text) <= 50
    assert s.set_mode_px4(4, 4).result == MavResult.TEMPORARILY_REJECTED  # no mission
    assert s.set_mode_px4(42).result == MavResult.DENIED
    assert s.cmd(Cmd.DO_SET_MODE, 0.0, 6.0, 0.0).result == MavResult.UNSUPPORTED
    assert s.fw.heartbeat().custom_mode == 0x03040000


def test_ardupilot_refusals() -> None:
    s = Sim(make_firmware("ardupilot", defaults={"SIM_EKF_READY_T": 5.0}))
    out = s.set_mode_ap(4)  # GUIDED needs a position estimate
    assert out.result == MavResult.FAILED and "GUIDED" in out.text
    assert s.set_mode_ap(20).result == MavResult.ACCEPTED  # GUIDED_NOGPS does not
    assert s.set_mode_ap(2).result == MavResult.FAILED  # ALT_HOLD needs RC
    assert s.set_mode_ap(8).result == MavResult.FAILED  # no such mode
    assert s.cmd(Cmd.DO_SET_MODE, 0.0, 4.0).result == MavResult.UNSUPPORTED
    s.run(5.0)
    assert s.set_mode_ap(4).result == MavResult.ACCEPTED
    assert s.fw.heartbeat().mode_name == "GUIDED"


def test_mode_change_is_announced_and_idempotent() -> None:
    s = Sim(make_firmware("px4"))
    assert s.set_mode_px4(4, 2).result == MavResult.ACCEPTED
    s.run(0.01)
    assert "Mode: Takeoff" in s.texts()
    n = len(s.texts())
    assert s.set_mode_px4(4, 2).result == MavResult.ACCEPTED
    s.run(0.01)
    assert len(s.texts()) == n
    assert not math.isnan(s.fw.heartbeat().custom_mode)
