"""``Sitl._wait_for_answers`` on entry: endpoints with data are polled, the others only
flushed (what their poll did with nothing to read): a tick's queued telemetry still goes
out to a vehicle that has not sent anything, and the answers are read."""

from __future__ import annotations

import select
import time
from pathlib import Path

import numpy as np

from companion.control.gains import load_gains
from sitl_sim.clock import ClockConfig
from sitl_sim.mavlink.endpoint import PortPlan
from sitl_sim.server import Sitl, SitlConfig
from tests.sitl.conftest import free_port_offset
from tests.sitl.lockstep_client import Setpoint, links_for
from uavcore.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[2]


def _sitl(n: int, participants: tuple[int, ...]) -> tuple[Sitl, int]:
    offset = free_port_offset(n)
    af = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    ports = PortPlan(14580 + offset, 14540 + offset, 18570 + offset, 14550 + offset,
                     gcs_link=False)  # fmt: skip
    cfg = SitlConfig(
        airframes=(af,) * n,
        gains=(gains,) * n,
        start_ned_m=np.array([[0.0, 5.0 * i, 0.0] for i in range(n)]),
        start_yaw_rad=np.zeros(n),
        clock=ClockConfig("lockstep"),
        ports=ports,
        lockstep_vehicles=participants,
    )
    return Sitl(cfg), offset


def _drain(sock: object) -> int:
    count = 0
    while select.select([sock], [], [], 0.2)[0]:
        sock.recv(65535)  # type: ignore[attr-defined]
        count += 1
    return count


def test_silent_vehicle_gets_its_ticks_telemetry_and_the_answer_is_read() -> None:
    sitl, offset = _sitl(3, participants=(0,))
    links = links_for(offset, 3)
    try:
        for link in links:
            _drain(link.sock)  # the at-rest picture of start-up
        for _ in range(5):  # one tick: its telemetry is queued, not sent (lockstep)
            sitl.frame()
        for link in links:
            assert not select.select([link.sock], [], [], 0.05)[0]
        links[0].setpoint(20, Setpoint(thrust=0.0))
        assert select.select(sitl.endpoints[0].sockets(), [], [], 2.0)[0]
        sitl._wait_for_answers(time.monotonic() + 2.0)
        assert sitl.endpoints[0].last_setpoint_time_boot_ms == 20
        assert sitl.summary.lockstep_dropouts == 0
        for i, link in enumerate(links):  # the polled one and the flushed ones alike
            assert _drain(link.sock) >= 1, i
    finally:
        for link in links:
            link.close()
        sitl.close()
