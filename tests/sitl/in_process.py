"""An in-process :class:`~sitl_sim.server.Sitl` for tests that drive its loop by hand."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from companion.control.gains import load_gains
from sitl_sim.mavlink.endpoint import PortPlan
from sitl_sim.server import Sitl, SitlConfig
from tests.sitl.conftest import free_port_offset
from uavcore.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[2]


def in_process_sitl(n: int, **config: Any) -> tuple[Sitl, int]:
    """n X500s 5 m apart on the ground, on free loopback ports without a GCS link, and
    the port offset (API link of vehicle i: 14580 + offset + i); ``config`` sets any other
    :class:`SitlConfig` field."""
    offset = free_port_offset(n)
    af = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
    gains = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
    ports = PortPlan(14580 + offset, 14540 + offset, 18570 + offset, 14550 + offset,
                     gcs_link=False)  # fmt: skip
    fields: dict[str, Any] = {
        "airframes": (af,) * n,
        "gains": (gains,) * n,
        "start_ned_m": np.array([[5.0 * i, 0.0, 0.0] for i in range(n)]),
        "start_yaw_rad": np.zeros(n),
        "ports": ports,
    }
    fields.update(config)
    return Sitl(SitlConfig(**fields)), offset
