"""When the SITL steps each vehicle's firmware (sitl_sim/server.py ``_step_firmwares``).

A PX4 firmware steps at the first frame of each of its position-loop periods (every 5th
250 Hz frame) and at a frame before which a MAVLink message for the vehicle was
handled; an ArduCopter firmware steps every frame. A command handled between steps
sees the world as it is then (``VehicleEndpoint.before_command``)."""

from __future__ import annotations

import select
import socket
import time
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl_sim.clock import ClockConfig
from sitl_sim.firmware.api import FirmwareOutput, Persona, VehicleSnapshot
from sitl_sim.physics import layout as L
from sitl_sim.server import Sitl
from tests.sitl.in_process import in_process_sitl

pytestmark = pytest.mark.sitl  # binds loopback UDP ports


def _sitl(n: int, persona: str = "px4") -> tuple[Sitl, int]:
    """n PX4 (or ArduCopter) vehicles on a 100x speed-up clock, the sockets read in frame()."""
    return in_process_sitl(n, persona=Persona(persona), clock=ClockConfig("speedup", speedup=100.0))


def _count_steps(sitl: Sitl) -> list[list[tuple[int, float]]]:
    """Wrap every firmware's ``step``: per vehicle, (frame, dt_s) of each call."""
    calls: list[list[tuple[int, float]]] = [[] for _ in sitl.firmwares]
    ppa = sitl.rates.physics_per_attitude
    for i, fw in enumerate(sitl.firmwares):
        inner = fw.step

        def step(
            now_s: float, state: VehicleSnapshot, dt_s: float, _i: int = i, _inner: Any = inner
        ) -> FirmwareOutput:
            calls[_i].append((sitl.world.steps // ppa, dt_s))
            return _inner(now_s, state, dt_s)

        fw.step = step  # type: ignore[method-assign]
    return calls


def _heartbeat_bytes() -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)  # a GCS
    return bytes(msg.pack(mav))


def _wait_readable(sock: socket.socket, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not select.select([sock], [], [], 0.05)[0]:
        assert time.monotonic() < deadline, "the datagram never arrived"


def test_px4_firmware_steps_once_per_position_period() -> None:
    sitl, _ = _sitl(2)
    try:
        calls = _count_steps(sitl)
        for _ in range(23):
            sitl.frame()
        for per_vehicle in calls:
            assert [f for f, _ in per_vehicle] == [0, 5, 10, 15, 20]
            # the first step is one frame's worth, then the period since the last step
            assert per_vehicle[0][1] == pytest.approx(sitl.dt_att)
            assert all(dt == pytest.approx(0.02) for _, dt in per_vehicle[1:])
    finally:
        sitl.close()


def test_ardupilot_firmware_steps_every_frame() -> None:
    sitl, _ = _sitl(2, persona="ardupilot")
    try:
        calls = _count_steps(sitl)
        for _ in range(12):
            sitl.frame()
        for per_vehicle in calls:
            assert [f for f, _ in per_vehicle] == list(range(12))
            assert all(dt == pytest.approx(sitl.dt_att) for _, dt in per_vehicle)
    finally:
        sitl.close()


def test_a_message_makes_only_its_vehicle_step_at_the_next_frame() -> None:
    """A datagram for vehicle 1 handled before frame 7: vehicle 1 steps at 7 (with the
    time since its step at 5), vehicle 0 waits for frame 10."""
    sitl, offset = _sitl(2)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        calls = _count_steps(sitl)
        for _ in range(7):
            sitl.frame()  # frames 0..6
        sock = sitl.endpoints[1].sockets()[0]
        client.sendto(_heartbeat_bytes(), ("127.0.0.1", 14580 + offset + 1))
        _wait_readable(sock)
        for _ in range(4):
            sitl.frame()  # frames 7..10: the message is read at the start of 7
        assert [f for f, _ in calls[0]] == [0, 5, 10]
        assert [f for f, _ in calls[1]] == [0, 5, 7, 10]
        assert calls[1][2][1] == pytest.approx(2 * sitl.dt_att)
        assert calls[1][3][1] == pytest.approx(3 * sitl.dt_att)
    finally:
        client.close()
        sitl.close()


def test_a_command_sees_the_world_as_it_is_then() -> None:
    """Between steps the firmware's state is the last step's; a COMMAND_LONG first gives
    it the world now (its mode entries and take-offs start from there)."""
    sitl, offset = _sitl(1)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(7):
            sitl.frame()  # last step at frame 5
        fw = sitl.firmwares[0]
        sitl.world.state[0, L.POS] = [12.0, -3.0, -4.0]  # the world moved since
        assert not np.allclose(fw._snap.pos_ned_m, [12.0, -3.0, -4.0])
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        # MAV_CMD_REQUEST_MESSAGE is answered by the link itself; a firmware command:
        # MAV_CMD_COMPONENT_ARM_DISARM (400) disarm, harmless on the ground
        cmd = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
        client.sendto(bytes(cmd.pack(mav)), ("127.0.0.1", 14580 + offset))
        sock = sitl.endpoints[0].sockets()[0]
        _wait_readable(sock)
        sitl.poll(sitl.endpoints[0], sitl.now_s)
        np.testing.assert_array_equal(fw._snap.pos_ned_m, [12.0, -3.0, -4.0])
    finally:
        client.close()
        sitl.close()
