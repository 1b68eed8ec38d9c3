"""The swarm link (issue 6): every companion publishes its vehicle's state to its peers.

No central process: each member binds its own UDP ``publish`` address (config
``[swarm] publish``), sends its state to every address in ``[swarm] peers`` at
``publish_hz`` (>= 10 Hz), and keeps the latest states of every peer with their age.
Works on loopback and on a field network (IPv4). Signing as on the autopilot link.

Wire format (standard MAVLink 2 messages, ardupilotmega/common dialect), all from our
sysid (the vehicle's) and compid 191 (MAV_COMP_ID_ONBOARD_COMPUTER); one publish is one
UDP datagram holding, in this order, frames with the same ``time_boot_ms`` (= the
sample's ``stamp_ms``, the autopilot's time of the state):

1. ``ATTITUDE``: roll, pitch, yaw [rad], yawspeed [rad/s] (rollspeed, pitchspeed 0:
   not carried).
2. ``NAMED_VALUE_FLOAT`` ``"mission_t"``: mission time [s], -1.0 outside the mission;
   then ``NAMED_VALUE_FLOAT`` ``"fm_spacing"``: the formation spacing [m] (optional).
3. ``NAMED_VALUE_INT`` ``"fm_status"``: ``phase | slot << 8 | member << 16 |
   decision << 24`` (:mod:`companion.swarm.codes`).
4. ``NAMED_VALUE_INT`` ``"fm_shape"``: ``shape_code | generation << 8``.
5. ``GLOBAL_POSITION_INT``, last (its arrival completes a sample): lat/lon [1e-7 deg]
   and alt [mm] of the mission-frame position through :class:`uavcore.geo.NedFrame`,
   ``relative_alt`` [mm] above the mission origin, vx/vy/vz [cm/s] NED, hdg [cdeg]
   0..35999 from the yaw. Round trip within 1 cm (position) and 0.5 cm/s (velocity).

A ``HEARTBEAT`` goes first in the datagram once per second: type 18
(MAV_TYPE_ONBOARD_CONTROLLER), autopilot 8 (MAV_AUTOPILOT_INVALID), base_mode 1
(CUSTOM_MODE_ENABLED), custom_mode = the ``fm_status`` value, system_status = the
sample's health (a MAV_STATE).

Commands: ``COMMAND_LONG`` MAV_CMD_USER_1 (31010) to (our sysid or 0, 191 or 0):
param1 = shape code (index into :data:`companion.formation.shapes.SHAPES`), param2 =
spacing [m] (0 = keep). Bad params are answered DENIED (with a STATUSTEXT) at once,
other commands to us UNSUPPORTED; good ones are queued for the caller, who answers.
``companion formation`` (:mod:`companion.formation_command`) sends it.

Modules (import from them; this package imports nothing, so the pure ones stay free of
pymavlink): ``codes``, ``sample``, ``wire``, ``assembly``, ``peers``, ``packets``
(the state messages as raw MAVLink 2 packets) and ``datagram`` (a whole publish
datagram decoded in one go, the receive fast path) are pure; ``messages`` (the builders of
a publish, a reply, a command), ``framing`` (packing, parsing, signatures), ``tlog``
and ``link`` (the socket, :class:`companion.swarm.link.SwarmLink`) do I/O.
"""
