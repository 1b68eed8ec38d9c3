"""Autopilot profiles: mode encodings (checklist 2, 6) and the thrust meanings."""

from __future__ import annotations

import pytest

from companion.link.profiles import (
    ARDUPILOT,
    PX4,
    ardupilot_thrust_semantics,
    climb_rate_from_thrust,
    climb_rate_thrust,
    px4_custom_mode,
)


def test_px4_modes() -> None:
    assert PX4.offboard_mode == 0x00060000 == 393216
    assert PX4.hold_mode == 0x03040000 and PX4.land_mode == 0x06040000
    assert px4_custom_mode(4, 2) == 0x02040000
    assert PX4.mav_autopilot == 12
    assert PX4.set_mode_params(PX4.offboard_mode, armed=False) == (1.0, 6.0, 0.0)
    assert PX4.set_mode_params(PX4.offboard_mode, armed=True) == (129.0, 6.0, 0.0)
    assert PX4.set_mode_params(PX4.hold_mode, armed=True) == (129.0, 4.0, 3.0)
    assert PX4.mode_name(0x03040000) == "AUTO.LOITER" and PX4.mode_name(393216) == "OFFBOARD"
    assert PX4.is_offboard(393216) and not PX4.is_offboard(0x03040000)
    assert not PX4.is_mode(0x02040000, PX4.land_mode)  # AUTO.TAKEOFF is not AUTO.LAND
    assert PX4.arm_before_offboard and PX4.prestream_s >= 1.0 and not PX4.request_streams


def test_ardupilot_modes() -> None:
    assert ARDUPILOT.mav_autopilot == 3
    assert ARDUPILOT.offboard_mode == 20 and ARDUPILOT.mode_name(20) == "GUIDED_NOGPS"
    assert ARDUPILOT.hold_mode == 5 and ARDUPILOT.hold_fallback_mode == 9
    assert ARDUPILOT.land_mode == 9
    assert ARDUPILOT.set_mode_params(20, armed=True) == (1.0, 20.0, 0.0)
    assert not ARDUPILOT.arm_before_offboard and ARDUPILOT.request_streams


def test_guid_options_bit_3() -> None:
    assert ardupilot_thrust_semantics(0) == "climb_rate"
    assert ardupilot_thrust_semantics(8) == "collective"
    assert ardupilot_thrust_semantics(1 | 8 | 64) == "collective"
    assert ardupilot_thrust_semantics(1 | 64) == "climb_rate"


@pytest.mark.parametrize(
    ("v_up", "thrust"),
    [(0.0, 0.5), (2.5, 1.0), (1.25, 0.75), (-1.5, 0.0), (-0.75, 0.25), (10.0, 1.0), (-9.0, 0.0)],
)
def test_climb_rate_thrust(v_up: float, thrust: float) -> None:
    assert climb_rate_thrust(v_up, 2.5, 1.5) == pytest.approx(thrust)


def test_climb_rate_round_trip_matches_the_checklist() -> None:
    # checklist 11: 0.6 climbed at 0.50 m/s, 0.3 sank at 0.60 m/s (SPEED_UP 2.5, DN 1.5)
    assert climb_rate_from_thrust(0.6, 2.5, 1.5) == pytest.approx(0.5)
    assert climb_rate_from_thrust(0.3, 2.5, 1.5) == pytest.approx(-0.6)
    for v in (-1.4, -0.3, 0.0, 0.7, 2.4):
        assert climb_rate_from_thrust(climb_rate_thrust(v, 2.5, 1.5), 2.5, 1.5) == pytest.approx(v)
    with pytest.raises(ValueError):
        climb_rate_thrust(1.0, 0.0, 1.5)
