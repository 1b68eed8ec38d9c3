"""ArduPilot persona: ARMING_CHECK (ArduCopter 4.5's pre-arm bitmask, default 1 = all).

MAVProxy's arm module reads ARMING_CHECK (or ARMING_SKIPCHK) and says "Arming checks
disabled" on arming when neither exists; a real ArduCopter has ARMING_CHECK = 1. Bits
(AP_Arming.h): 0 all, 8 battery level; ``AP_Arming::check_enabled`` is "bit 0 or the
bit". Here the battery check (BATT_ARM_VOLT) follows it; the EKF/GPS check stays
mandatory, as ArduCopter's mandatory_checks.
"""

from __future__ import annotations

import pytest

from sitl_sim.firmware.api import MavResult

from .sim import Sim, make_firmware


def test_arming_check_is_served_with_default_1() -> None:
    fw = make_firmware("ardupilot")
    pv = fw.params.by_name("ARMING_CHECK")
    assert pv is not None and pv.value == 1 and pv.type == 6  # INT32
    assert pv.index == fw.params.count() - 1  # last: the other indices did not move
    assert make_firmware("px4").params.by_name("ARMING_CHECK") is None


@pytest.mark.parametrize(
    ("mask", "armed"), [(1, False), (256, False), (257, False), (0, True), (2, True)]
)
def test_battery_check_follows_arming_check(mask: int, armed: bool) -> None:
    fw = make_firmware("ardupilot", defaults={"SIM_EKF_READY_T": 0.0}, battery_remaining_frac=0.05)
    assert not isinstance(fw.params.set("ARMING_CHECK", mask), str)
    s = Sim(fw)
    s.set_mode_ap(20)
    out = s.arm()
    if armed:
        assert out.result == MavResult.ACCEPTED
    else:
        assert out.result == MavResult.FAILED and "voltage" in out.text


def test_ekf_check_stays_mandatory() -> None:
    fw = make_firmware("ardupilot", defaults={"SIM_EKF_READY_T": 30.0})
    assert not isinstance(fw.params.set("ARMING_CHECK", 0), str)
    s = Sim(fw)
    s.set_mode_ap(20)
    out = s.arm()
    assert out.result == MavResult.FAILED and "EKF" in out.text
