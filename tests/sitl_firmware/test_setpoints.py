"""SET_ATTITUDE_TARGET validation and decoding (checklist 3.2, 3.3, 6.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.control.attitude import AttitudeSetpoint, RateSetpoint
from sitl_sim.firmware.api import AttitudeTargetIn
from sitl_sim.firmware.setpoints import (
    climb_rate_from_thrust,
    decode_ardupilot,
    decode_px4,
)

Q_LEVEL = (1.0, 0.0, 0.0, 0.0)


Q4 = tuple[float, float, float, float]
V3 = tuple[float, float, float]


def msg(
    mask: int = 7,
    q: Q4 = Q_LEVEL,
    rates: V3 = (0.0, 0.0, 0.0),
    thrust: float = 0.5,
    tb: V3 = (0.0, 0.0, 0.0),
) -> AttitudeTargetIn:
    """A SET_ATTITUDE_TARGET with the given fields."""
    return AttitudeTargetIn(0, mask, q, rates, thrust, tb)


def test_px4_mask7_attitude_thrust() -> None:
    dec, err = decode_px4(msg(7, thrust=0.6), None)
    assert dec is not None and err == ""
    assert isinstance(dec.setpoint, AttitudeSetpoint)
    assert dec.setpoint.thrust_norm == 0.6 and dec.setpoint.rates_ff_frd_rad_s is None


def test_px4_mask128_rates() -> None:
    dec, _ = decode_px4(msg(128, rates=(0.1, -0.2, 0.3), thrust=0.4), None)
    assert dec is not None and isinstance(dec.setpoint, RateSetpoint)
    assert np.allclose(dec.setpoint.rates_frd_rad_s, [0.1, -0.2, 0.3])
    dec, _ = decode_px4(msg(128 | 1, rates=(9.0, -0.2, 0.3), thrust=0.4), None)
    assert dec is not None and isinstance(dec.setpoint, RateSetpoint)
    assert np.allclose(dec.setpoint.rates_frd_rad_s, [0.0, -0.2, 0.3])


def test_px4_thrust_body_and_throttle_ignore() -> None:
    dec, _ = decode_px4(msg(7 | 32, thrust=math.nan, tb=(0.0, 0.0, -0.7)), None)
    assert dec is not None and dec.thrust_norm == pytest.approx(0.7)
    assert decode_px4(msg(7 | 64, thrust=math.nan), None)[0] is None  # nothing to keep
    dec, _ = decode_px4(msg(7 | 64, thrust=math.nan), 0.55)
    assert dec is not None and dec.thrust_norm == 0.55


@pytest.mark.parametrize(
    ("m", "needle"),
    [
        (msg(thrust=math.nan), "thrust"),
        (msg(thrust=1.2), "outside"),
        (msg(thrust=-0.1), "outside"),
        (msg(q=(1.0, 0.1, 0.0, 0.0)), "non-unit"),
        (msg(q=(math.nan, 0.0, 0.0, 0.0)), "quaternion"),
        (msg(0, rates=(math.inf, 0.0, 0.0)), "rate"),
        (msg(128, rates=(25.0, 0.0, 0.0)), "limit"),
        (msg(128 | 7), "both ignored"),
        (msg(7 | 32, tb=(0.0, 0.0, math.nan)), "thrust_body"),
    ],
)
def test_px4_rejections(m: AttitudeTargetIn, needle: str) -> None:
    dec, err = decode_px4(m, 0.5)
    assert dec is None and needle in err


def test_px4_unused_fields_may_be_garbage() -> None:
    # mask 7: rates unused (NaN fine); mask 128: quaternion unused
    assert decode_px4(msg(7, rates=(math.nan, math.nan, math.nan)), None)[0] is not None
    assert decode_px4(msg(128, q=(0.0, 0.0, 0.0, 0.0)), None)[0] is not None


def test_ardupilot_climb_rate_mapping() -> None:
    # checklist 11: 0.6 climbed at 0.50 m/s, 0.3 sank at 0.60 m/s
    assert climb_rate_from_thrust(0.6, 2.5, 1.5) == pytest.approx(0.5)
    assert climb_rate_from_thrust(0.3, 2.5, 1.5) == pytest.approx(-0.6)
    assert climb_rate_from_thrust(0.5, 2.5, 1.5) == 0.0
    assert climb_rate_from_thrust(7.0, 2.5, 1.5) == pytest.approx(2.5)  # clamped
    assert climb_rate_from_thrust(-1.0, 2.5, 1.5) == pytest.approx(-1.5)


def test_ardupilot_decode() -> None:
    t, _ = decode_ardupilot(msg(7, thrust=0.75), False, 2.5, 1.5)
    assert t is not None and not t.use_thrust and t.climb_rate_m_s == pytest.approx(1.25)
    t, _ = decode_ardupilot(msg(7, thrust=-0.4), True, 2.5, 1.5)
    assert t is not None and t.use_thrust and t.thrust_norm == 0.0
    t, _ = decode_ardupilot(msg(7, thrust=0.36), True, 2.5, 1.5)
    assert t is not None and t.thrust_norm == pytest.approx(0.36)
    t, _ = decode_ardupilot(msg(128, rates=(0.0, 0.0, 0.5)), False, 2.5, 1.5)
    assert t is not None and t.q_frd_to_ned is None


@pytest.mark.parametrize(
    ("m", "needle"),
    [
        (msg(7 | 64), "throttle ignored"),
        (msg(1 | 2), "mixed rate bits"),
        (msg(4), "mixed rate bits"),
        (msg(7, q=(0.99, 0.0, 0.0, 0.0)), "non-unit"),
        (msg(7, thrust=math.nan), "thrust"),
    ],
)
def test_ardupilot_rejections(m: AttitudeTargetIn, needle: str) -> None:
    t, err = decode_ardupilot(m, False, 2.5, 1.5)
    assert t is None and needle in err


finite = st.floats(-2.0, 2.0, allow_nan=False)
bad = st.sampled_from([math.nan, math.inf, -math.inf])


@given(
    field=st.sampled_from(["q", "rate", "thrust"]),
    index=st.integers(0, 3),
    value=bad,
    mask=st.sampled_from([0, 7, 128]),
)
def test_non_finite_used_field_always_rejected(
    field: str, index: int, value: float, mask: int
) -> None:
    q = list(Q_LEVEL)
    rates = [0.0, 0.0, 0.0]
    thrust = 0.5
    if field == "q":
        if mask & 128:
            return  # unused
        q[index] = value
    elif field == "rate":
        if mask == 7:
            return  # unused
        rates[index % 3] = value
    else:
        thrust = value
    m = msg(mask, (q[0], q[1], q[2], q[3]), (rates[0], rates[1], rates[2]), thrust)
    assert decode_px4(m, 0.5)[0] is None
    assert decode_ardupilot(m, False, 2.5, 1.5)[0] is None


@given(roll=finite, pitch=finite, yaw=st.floats(-3.2, 3.2), thrust=st.floats(0.0, 1.0))
def test_valid_attitudes_accepted(roll: float, pitch: float, yaw: float, thrust: float) -> None:
    from uavcore.rotation import quat_from_euler_zyx

    q = quat_from_euler_zyx(roll, pitch, yaw).astype(np.float32).astype(float)  # float32 wire
    m = msg(7, (q[0], q[1], q[2], q[3]), thrust=thrust)
    dec, err = decode_px4(m, None)
    assert dec is not None, err
    assert decode_ardupilot(m, False, 2.5, 1.5)[0] is not None
