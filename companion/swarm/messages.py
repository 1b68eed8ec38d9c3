"""The swarm link's MAVLink messages: ids and names, and the builders of each publish.

Builds pymavlink message objects (packing and signing are :mod:`companion.swarm.framing`'s
job); the field meanings are in :mod:`companion.swarm` and docs/swarm.md.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.swarm.codes import pack_shape, pack_status
from companion.swarm.sample import SwarmSample
from companion.swarm.wire import GlobalPositionFields, encode_position
from uavcore.geo import NedFrame

MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_CMD_USER_1 = 31010
"""The formation reconfiguration command (param1 shape code, param2 spacing [m])."""
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAVLINK_VERSION = 3
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6
STATUSTEXT_LEN = 50
NAME_MISSION_T = "mission_t"
NAME_FM_SPACING = "fm_spacing"
NAME_FM_STATUS = "fm_status"
NAME_FM_SHAPE = "fm_shape"


def heartbeat(s: SwarmSample) -> Any:
    """HEARTBEAT of a member: custom_mode = fm_status, system_status = health."""
    return mavlink2.MAVLink_heartbeat_message(
        MAV_TYPE_ONBOARD_CONTROLLER,
        MAV_AUTOPILOT_INVALID,
        MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        pack_status(s.phase, s.slot, s.member, s.decision),
        s.health,
        MAVLINK_VERSION,
    )


def global_position(f: GlobalPositionFields) -> Any:
    """GLOBAL_POSITION_INT of its integer fields."""
    return mavlink2.MAVLink_global_position_int_message(
        f.time_boot_ms,
        f.lat_e7,
        f.lon_e7,
        f.alt_mm,
        f.relative_alt_mm,
        f.vx_cm_s,
        f.vy_cm_s,
        f.vz_cm_s,
        f.hdg_cdeg,
    )


def state_messages(s: SwarmSample, frame: NedFrame) -> list[Any]:
    """The six messages of one publish, in wire order (GLOBAL_POSITION_INT last)."""
    stamp = int(s.stamp_ms)
    status = pack_status(s.phase, s.slot, s.member, s.decision)
    gpi = encode_position(stamp, s.pos_ned_m, s.vel_ned_m_s, s.yaw_rad, frame)
    return [
        mavlink2.MAVLink_attitude_message(
            stamp, s.roll_rad, s.pitch_rad, s.yaw_rad, 0.0, 0.0, s.yaw_rate_rad_s
        ),
        mavlink2.MAVLink_named_value_float_message(stamp, NAME_MISSION_T.encode(), s.mission_t_s),
        mavlink2.MAVLink_named_value_float_message(stamp, NAME_FM_SPACING.encode(), s.spacing_m),
        mavlink2.MAVLink_named_value_int_message(stamp, NAME_FM_STATUS.encode(), status),
        mavlink2.MAVLink_named_value_int_message(
            stamp, NAME_FM_SHAPE.encode(), pack_shape(s.shape_code, s.shape_generation)
        ),
        global_position(gpi),
    ]


def reply_messages(sysid: int, compid: int, command: int, result: int, text: str = "") -> list[Any]:
    """STATUSTEXT (when ``text``; INFO if accepted, else WARNING) then COMMAND_ACK."""
    out: list[Any] = []
    if text:
        severity = MAV_SEVERITY_INFO if result == MAV_RESULT_ACCEPTED else MAV_SEVERITY_WARNING
        raw = text.encode("ascii", "replace")[:STATUSTEXT_LEN]
        out.append(mavlink2.MAVLink_statustext_message(severity, raw, 0, 0))
    out.append(mavlink2.MAVLink_command_ack_message(command, result, 0, 0, sysid, compid))
    return out


def command_long(
    target_system: int, target_component: int, confirmation: int, p1: float, p2: float
) -> Any:
    """COMMAND_LONG MAV_CMD_USER_1 with param1 = shape code, param2 = spacing [m]."""
    return mavlink2.MAVLink_command_long_message(
        target_system, target_component, MAV_CMD_USER_1, confirmation, p1, p2, 0, 0, 0, 0, 0
    )
