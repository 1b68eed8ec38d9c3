"""The swarm link's MAVLink messages: ids and names, and the builders of each publish.

A publish is built as raw payloads of :mod:`companion.swarm.packets` (no pymavlink
objects: this runs at ``publish_hz`` for every member); replies and commands, which are
rare, as pymavlink message objects. Packing and signing are
:mod:`companion.swarm.framing`'s job; the field meanings are in :mod:`companion.swarm`
and docs/swarm.md.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.swarm.codes import pack_shape, pack_status
from companion.swarm.packets import (
    ATTITUDE,
    GLOBAL_POSITION_INT,
    HEARTBEAT,
    NAMED_VALUE_FLOAT,
    NAMED_VALUE_INT,
    MessageSpec,
)
from companion.swarm.sample import SwarmSample
from companion.swarm.wire import position_fields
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
_NAME_MISSION_T = NAME_MISSION_T.encode()
_NAME_FM_SPACING = NAME_FM_SPACING.encode()
_NAME_FM_STATUS = NAME_FM_STATUS.encode()
_NAME_FM_SHAPE = NAME_FM_SHAPE.encode()


def heartbeat_payload(s: SwarmSample) -> bytes:
    """HEARTBEAT of a member: custom_mode = fm_status, system_status = health."""
    return HEARTBEAT.payload.pack(
        pack_status(s.phase, s.slot, s.member, s.decision),
        MAV_TYPE_ONBOARD_CONTROLLER,
        MAV_AUTOPILOT_INVALID,
        MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        s.health,
        MAVLINK_VERSION,
    )


def state_payloads(s: SwarmSample, frame: NedFrame) -> list[tuple[MessageSpec, bytes]]:
    """The six messages of one publish as (message, full payload), in wire order
    (GLOBAL_POSITION_INT last); ValueError if the position does not fit the message."""
    stamp = int(s.stamp_ms)
    status = pack_status(s.phase, s.slot, s.member, s.decision)
    # a sample's arrays are (3,) floats: tolist() gives what float() of each element does
    g = position_fields(stamp, s.pos_ned_m.tolist(), s.vel_ned_m_s.tolist(), s.yaw_rad, frame)
    nvf = NAMED_VALUE_FLOAT.payload.pack
    nvi = NAMED_VALUE_INT.payload.pack
    return [
        (
            ATTITUDE,
            ATTITUDE.payload.pack(
                stamp, s.roll_rad, s.pitch_rad, s.yaw_rad, 0.0, 0.0, s.yaw_rate_rad_s
            ),
        ),
        (NAMED_VALUE_FLOAT, nvf(stamp, s.mission_t_s, _NAME_MISSION_T)),
        (NAMED_VALUE_FLOAT, nvf(stamp, s.spacing_m, _NAME_FM_SPACING)),
        (NAMED_VALUE_INT, nvi(stamp, status, _NAME_FM_STATUS)),
        (
            NAMED_VALUE_INT,
            nvi(stamp, pack_shape(s.shape_code, s.shape_generation), _NAME_FM_SHAPE),
        ),
        (GLOBAL_POSITION_INT, GLOBAL_POSITION_INT.payload.pack(*g)),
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
