"""MAVLink endpoints of the bundled SITL: one per simulated vehicle (see docs/sitl_mavlink.md).

The server loop owns the world and the simulated clock and calls, per vehicle,
``VehicleEndpoint.poll(now_s)`` and ``VehicleEndpoint.publish(now_s, snapshot)``.
"""

from sitl_sim.mavlink.counters import Count
from sitl_sim.mavlink.endpoint import (
    LinkKind,
    PortInUseError,
    PortPlan,
    VehicleEndpoint,
    check_fleet_ports,
)
from sitl_sim.mavlink.signing import SigningConfig, SigningError
from sitl_sim.mavlink.streams import GcsProfile
from sitl_sim.mavlink.telemetry import SIM_EPOCH_UNIX_S, TelemetrySnapshot

__all__ = [
    "SIM_EPOCH_UNIX_S",
    "Count",
    "GcsProfile",
    "LinkKind",
    "PortInUseError",
    "PortPlan",
    "SigningConfig",
    "SigningError",
    "TelemetrySnapshot",
    "VehicleEndpoint",
    "check_fleet_ports",
]
