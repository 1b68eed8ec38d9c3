"""Telemetry decoding and the mission frame: GLOBAL_POSITION_INT + origin -> NED."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from companion.link.telemetry import MavlinkTelemetry, state_in_mission_frame
from uavcore.geo import GeoPoint, NedFrame, geodetic_from_ned
from uavcore.rotation import quat_from_euler_zyx

ORIGIN = GeoPoint(47.397742, 8.545594, 488.0)


def _encode(msg: mav2.MAVLink_message, sysid: int = 1, compid: int = 1) -> mav2.MAVLink_message:
    """Pack and parse, so the message carries its header (source ids) as received."""
    m = mav2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    parsed = mav2.MAVLink(None).parse_char(msg.pack(m))
    assert parsed is not None
    return parsed


def _gpi(lat: float, lon: float, alt_m: float, vel=(0.0, 0.0, 0.0), t_ms: int = 1000):  # type: ignore[no-untyped-def]
    return mav2.MAVLink_global_position_int_message(
        t_ms, round(lat * 1e7), round(lon * 1e7), round(alt_m * 1000), 0,
        round(vel[0] * 100), round(vel[1] * 100), round(vel[2] * 100), 0,
    )  # fmt: skip


def test_position_in_the_mission_frame() -> None:
    tel = MavlinkTelemetry(sysid=1)
    lat, lon, alt = geodetic_from_ned(np.array([30.0, -20.0, -15.0]), ORIGIN)
    assert tel.update(_encode(_gpi(float(lat), float(lon), float(alt), (1.5, -0.5, 0.2))), 1.0)
    st = state_in_mission_frame(tel.snapshot(), NedFrame(ORIGIN))
    assert st is not None
    # 1e-7 deg ~ 1.1 cm, 1 mm altitude: the wire's resolution
    assert st.pos_ned_m == pytest.approx([30.0, -20.0, -15.0], abs=0.02)
    assert st.vel_ned_m_s == pytest.approx([1.5, -0.5, 0.2])
    assert st.time_boot_ms == 1000


def test_two_vehicles_with_different_homes_share_one_frame() -> None:
    frame = NedFrame(ORIGIN)
    # vehicle 2 stands 40 m east of vehicle 1, each GPS-reported; their homes differ
    states = []
    for east in (0.0, 40.0):
        lat, lon, alt = geodetic_from_ned(np.array([5.0, east, -2.0]), ORIGIN)
        tel = MavlinkTelemetry(sysid=1)
        tel.update(_encode(_gpi(float(lat), float(lon), float(alt))), 0.0)
        st = state_in_mission_frame(tel.snapshot(), frame)
        assert st is not None
        states.append(st.pos_ned_m)
    assert states[1] - states[0] == pytest.approx([0.0, 40.0, 0.0], abs=0.02)
    assert states[0] == pytest.approx([5.0, 0.0, -2.0], abs=0.02)


def test_far_from_the_origin_is_exact() -> None:
    lat, lon, alt = geodetic_from_ned(np.array([1500.0, 900.0, -50.0]), ORIGIN)
    tel = MavlinkTelemetry(sysid=1)
    tel.update(_encode(_gpi(float(lat), float(lon), float(alt))), 0.0)
    st = state_in_mission_frame(tel.snapshot(), NedFrame(ORIGIN))
    assert st is not None and st.pos_ned_m == pytest.approx([1500.0, 900.0, -50.0], abs=0.02)


def test_attitude_heartbeat_home_and_filtering() -> None:
    tel = MavlinkTelemetry(sysid=3)
    q = quat_from_euler_zyx(0.1, -0.2, 1.0)
    aq = mav2.MAVLink_attitude_quaternion_message(1200, *[float(x) for x in q], 0, 0, 0)
    assert tel.update(_encode(aq, sysid=3), 1.0)
    assert not tel.update(_encode(aq, sysid=4), 1.0)  # another vehicle
    assert not tel.update(_encode(aq, sysid=3, compid=191), 1.0)  # not the autopilot
    hb = mav2.MAVLink_heartbeat_message(2, 12, 29 | 128, 0x00060000, 4, 3)
    tel.update(_encode(hb, sysid=3), 2.0)
    home = mav2.MAVLink_home_position_message(
        round(47.1 * 1e7), round(8.2 * 1e7), 500_000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
    )
    tel.update(_encode(home, sysid=3), 2.0)
    s = tel.snapshot()
    assert s.q_frd_to_ned == pytest.approx(tuple(q))
    assert s.armed and s.custom_mode == 0x00060000 and s.autopilot == 12
    assert s.heartbeat_count == 1 and s.heartbeat_wall_s == 2.0
    assert s.home_lat_deg == pytest.approx(47.1) and s.home_alt_amsl_m == pytest.approx(500.0)
    assert s.time_boot_ms == 1200 and not s.has_position
    assert state_in_mission_frame(s, NedFrame(ORIGIN)) is None


def test_gcs_heartbeats_are_not_the_autopilot() -> None:
    tel = MavlinkTelemetry(sysid=1)
    tel.update(_encode(mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), 0.0)
    assert tel.snapshot().heartbeat_count == 0


def test_statustexts_are_counted() -> None:
    tel = MavlinkTelemetry(sysid=1, max_texts=2)
    for i in range(3):
        tel.update(_encode(mav2.MAVLink_statustext_message(6, f"text {i}".encode())), 0.0)
    s = tel.snapshot()
    assert s.statustext_count == 3 and [t[2] for t in s.statustexts] == ["text 1", "text 2"]
    assert not math.isnan(s.statustexts[0][0])


def test_snapshot_is_cached_until_the_next_message_and_equals_the_constructor() -> None:
    import dataclasses

    from companion.link.telemetry import TelemetrySnapshot

    tel = MavlinkTelemetry(sysid=1)
    assert tel.snapshot() == TelemetrySnapshot() and tel.time_boot_ms is None
    tel.update(_encode(_gpi(47.4, 8.5, 500.0, t_ms=1500)), 2.0)
    tel.update(_encode(mav2.MAVLink_heartbeat_message(2, 12, 129, 7, 4, 3)), 2.5)
    s = tel.snapshot()
    assert tel.snapshot() is s  # nothing changed: no rebuild
    fields = {f.name: getattr(s, f.name) for f in dataclasses.fields(TelemetrySnapshot)}
    assert s == TelemetrySnapshot(**fields) and vars(s) == fields
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.time_boot_ms = 0  # type: ignore[misc]
    assert tel.time_boot_ms == s.time_boot_ms == 1500 and s.heartbeat_count == 1
    # an older stamp does not move time back; the wall time still advances
    assert tel.touch(1, 1, 1400, 3.0) and tel.time_boot_ms == 1500
    s2 = tel.snapshot()
    assert s2 is not s and s2.wall_rx_s == 3.0 and s.wall_rx_s == 2.5  # old one unchanged
    assert not tel.touch(2, 1, 9999, 4.0) and not tel.touch(1, 191, 9999, 4.0)
    assert tel.snapshot() is s2 and tel.time_boot_ms == 1500
    assert tel.touch(1, 1, 1600, 5.0) and tel.snapshot().time_boot_ms == 1600


def test_attitude_fields_are_needed_only_until_the_quaternion_arrives() -> None:
    tel = MavlinkTelemetry(sysid=1)
    assert tel.needs_fields("ATTITUDE") and tel.needs_fields("GLOBAL_POSITION_INT")
    assert not tel.needs_fields("LOCAL_POSITION_NED") and not tel.needs_fields("COMMAND_ACK")
    q = quat_from_euler_zyx(0.0, 0.0, 0.5)
    tel.update(_encode(mav2.MAVLink_attitude_quaternion_message(10, *map(float, q), 0, 0, 0)), 0)
    assert not tel.needs_fields("ATTITUDE") and tel.needs_fields("ATTITUDE_QUATERNION")
    before = tel.snapshot().q_frd_to_ned
    tel.update(_encode(mav2.MAVLink_attitude_message(20, 1.0, 0.0, 0.0, 0, 0, 0)), 0.0)
    assert tel.snapshot().q_frd_to_ned == before and tel.time_boot_ms == 20
