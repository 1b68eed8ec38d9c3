"""The only package of the companion that talks MAVLink.

- :mod:`.api`: the :class:`AutopilotLink` protocol every backend implements, and its
  value types (:class:`CommandResult`, :class:`AutopilotInfo`, :class:`AttitudeCommand`).
- :mod:`.profiles`: PX4 and ArduCopter differences (modes, sequence, thrust meaning).
- :mod:`.telemetry`: messages -> :class:`TelemetrySnapshot` -> state in the mission frame.
- :mod:`.commands`: COMMAND_LONG ACK matching and resends.
- :mod:`.pymavlink_link`: the pymavlink backend (default, every profile).
- :mod:`.mavsdk_link`: the MAVSDK backend (PX4 profile, Offboard plugin; real time only).
"""

from companion.link.api import AttitudeCommand, AutopilotInfo, AutopilotLink, CommandResult
from companion.link.telemetry import TelemetrySnapshot, VehicleState, state_in_mission_frame

__all__ = [
    "AttitudeCommand",
    "AutopilotInfo",
    "AutopilotLink",
    "CommandResult",
    "TelemetrySnapshot",
    "VehicleState",
    "state_in_mission_frame",
]
