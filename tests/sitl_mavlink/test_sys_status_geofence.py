"""SYS_STATUS geofence bit: ArduPilot reports it healthy (not breached) with no fence.

ArduPilot's ``GCS_MAVLINK::update_sensor_status_flags`` (GCS_Common.cpp) sets
MAV_SYS_STATUS_GEOFENCE in onboard_control_sensors_health when
``!fence->sys_status_failed()``, and ``AC_Fence::sys_status_failed()`` is false when no
fence is present; present/enabled stay clear without a fence. MAVProxy's fence module
(mavproxy_fence.py ``handle_sys_status``) starts from healthy and says "fence breach"
when the health bit is clear, so a SYS_STATUS without it made MAVProxy announce a breach
that a real ArduCopter never causes. PX4's SYS_STATUS stream (streams/SYS_STATUS.hpp)
fills no geofence bit, so the PX4 persona keeps all three clear.
"""

from __future__ import annotations

import pytest

from sitl_sim.firmware.api import Persona
from sitl_sim.mavlink.telemetry import TelemetryEncoder
from tests.sitl_mavlink import HOME, FakeFirmware, Harness, hover_snapshot, mavlink2
from uavcore.geo import GeoPoint

GEOFENCE = mavlink2.MAV_SYS_STATUS_GEOFENCE  # 0x100000


def _mavproxy_says_breach(msgs: list[object]) -> bool:
    """MAVProxy 1.8.75's fence module rule: healthy starts True; a clear bit is a breach."""
    healthy = True
    for m in msgs:
        now = (m.onboard_control_sensors_health & GEOFENCE) == GEOFENCE  # type: ignore[attr-defined]
        if healthy and not now:
            return True
        healthy = now
    return False


@pytest.mark.parametrize("persona", [Persona.ARDUPILOT, Persona.PX4])
def test_sys_status_geofence_bits(persona: Persona) -> None:
    fw = FakeFirmware(persona=persona)
    enc = TelemetryEncoder(1, persona, fw, GeoPoint(*HOME))  # type: ignore[arg-type]
    enc.begin(1.0, hover_snapshot(1.0))
    s = enc.build(mavlink2.MAVLINK_MSG_ID_SYS_STATUS)
    assert not s.onboard_control_sensors_present & GEOFENCE  # no fence
    assert not s.onboard_control_sensors_enabled & GEOFENCE
    if persona == Persona.ARDUPILOT:
        assert s.onboard_control_sensors_health & GEOFENCE  # not breached
        assert not _mavproxy_says_breach([s])
    else:
        assert not s.onboard_control_sensors_health & GEOFENCE  # as PX4
    # every other bit as before: present = enabled = health
    others = s.onboard_control_sensors_health & ~GEOFENCE
    assert others == s.onboard_control_sensors_present == s.onboard_control_sensors_enabled


@pytest.mark.sitl
def test_sys_status_on_the_wire_ardupilot() -> None:
    """Through the endpoint (its unsigned fast path frames SYS_STATUS itself)."""
    h = Harness(FakeFirmware(persona=Persona.ARDUPILOT, by_default=False))
    try:
        h.hello()
        h.client.mav.request_data_stream_send(1, 1, 2, 10, 1)  # EXTENDED_STATUS at 10 Hz
        got = [m for m in h.run(0.5) if m.get_type() == "SYS_STATUS"]
        assert len(got) >= 3
        assert all(m.onboard_control_sensors_health & GEOFENCE for m in got)
        assert not any(m.onboard_control_sensors_present & GEOFENCE for m in got)
        assert not _mavproxy_says_breach(got)
    finally:
        h.close()
