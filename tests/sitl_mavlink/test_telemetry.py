"""Telemetry encoding (pure: no sockets): units, frames, NaN safety."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_sim.mavlink.streams import STREAMABLE
from sitl_sim.mavlink.telemetry import (
    SIM_EPOCH_UNIX_S,
    TelemetryEncoder,
    TelemetrySnapshot,
    euler_from_quat,
)
from tests.sitl_mavlink import HOME, FakeFirmware, hover_snapshot, mavlink2, raw_encoder
from uavcore.geo import GeoPoint, geodetic_from_ned
from uavcore.rotation import quat_from_euler_zyx


def encoder(fw: FakeFirmware | None = None) -> TelemetryEncoder:
    fw = fw or FakeFirmware()
    return TelemetryEncoder(1, fw.persona, fw, GeoPoint(*HOME))


def test_global_position_from_home_and_ned() -> None:
    enc = encoder()
    snap = hover_snapshot(12.345)
    enc.begin(12.345, snap)
    m = enc.build(mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    lat, lon, alt = geodetic_from_ned(snap.pos_ned_m, GeoPoint(*HOME))
    assert m.time_boot_ms == 12345
    assert (m.lat, m.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert m.alt == round(alt * 1000) and m.relative_alt == 20000
    assert (m.vx, m.vy, m.vz) == (100, 200, -50)
    lp = enc.build(mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert (lp.x, lp.y, lp.z) == (10.0, -5.0, -20.0)
    st = enc.build(mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME)
    assert st.time_unix_usec == (SIM_EPOCH_UNIX_S * 1_000_000) + 12_345_000


def test_attitude_euler_and_quaternion_agree() -> None:
    q = quat_from_euler_zyx(math.radians(10), math.radians(-5), math.radians(90))
    r, p, y = euler_from_quat(q)
    assert (math.degrees(r), math.degrees(p), math.degrees(y)) == pytest.approx((10, -5, 90))
    enc = encoder()
    snap = TelemetrySnapshot(
        1.0, np.zeros(3), np.zeros(3), q, np.array([0.1, 0.2, 0.3]), np.full(4, 1200.0)
    )
    enc.begin(1.0, snap)
    aq = enc.build(mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
    assert [aq.q1, aq.q2, aq.q3, aq.q4] == pytest.approx(list(q))
    hdg = enc.build(mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT).hdg
    assert hdg == 9000


def test_servo_and_actuator_outputs() -> None:
    enc = encoder()
    enc.begin(5000.0, hover_snapshot(5000.0))  # time_usec wraps in SERVO_OUTPUT_RAW
    s = enc.build(mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
    assert (s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw) == (1500, 1510, 1490, 1505)
    assert s.time_usec == (5_000_000_000 & 0xFFFFFFFF)
    a = enc.build(mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)
    assert a.active == 0b1111 and a.actuator[:4] == pytest.approx([0.5, 0.51, 0.49, 0.505])


def test_sys_status_health_and_battery() -> None:
    enc = encoder()
    enc.begin(1.0, hover_snapshot(1.0))
    s = enc.build(mavlink2.MAVLINK_MSG_ID_SYS_STATUS)
    for bit in (1, 2, 4, 32, 268435456):
        assert s.onboard_control_sensors_health & bit and s.onboard_control_sensors_present & bit
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (16200, 1250, 90)
    b = enc.build(mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert b.voltages[:5] == [4050, 4050, 4050, 4050, 65535]


def test_diverged_state_never_raises() -> None:
    nan = math.nan
    snap = TelemetrySnapshot(
        3.0,
        np.array([nan, 1e12, -np.inf]),
        np.array([nan, np.inf, 1e9]),
        np.array([nan, nan, nan, nan]),
        np.array([nan, 0.0, 0.0]),
        np.array([nan, 1e9, -5.0, 1500.0]),
        np.array([nan, 2.0, -1.0, 0.5]),
    )
    enc = encoder()
    enc.begin(3.0, snap)
    mav = raw_encoder(1, 1)
    for mid in sorted(STREAMABLE | {mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION}):
        m = enc.build(mid)
        if m is not None:
            m.pack(mav)
