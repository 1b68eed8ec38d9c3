"""Tests of sitl_sim.mavlink, and their shared fakes.

This package's ``__init__`` holds the test support (no other file names were free):
``FakeFirmware`` (implements ``sitl_sim.firmware.api.Firmware`` and records every call),
``free_ports``, and ``Harness`` (one endpoint, a tiny server loop advancing simulated
time, and a pymavlink client on the API link's remote port, like MAVSDK's udpin).
"""

from __future__ import annotations

import math
import os
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # pymavlink clients speak MAVLink 2 from the start

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.firmware.api import (
    AttitudeTargetIn,
    BatteryState,
    CommandIn,
    CommandOut,
    FirmwareOutput,
    HeartbeatFields,
    LandedState,
    MavResult,
    MavState,
    ParamType,
    ParamValue,
    Persona,
    SetpointVerdict,
    VehicleSnapshot,
)
from sitl_sim.mavlink import PortPlan, TelemetrySnapshot, VehicleEndpoint
from uavcore.localhost import free_udp_ports

HOME = (47.397742, 8.545594, 488.0)
CLIENT_SYSID = 245
CLIENT_COMPID = 190


class FakeParams:
    """A small parameter table (REAL32 and INT32), validating like PX4."""

    def __init__(self) -> None:
        rows: list[tuple[str, float, ParamType]] = [
            ("MIS_TAKEOFF_ALT", 2.5, ParamType.REAL32),
            ("RTL_RETURN_ALT", 30.0, ParamType.REAL32),
            ("COM_OF_LOSS_T", 1.0, ParamType.REAL32),
            ("COM_OBL_RC_ACT", 0.0, ParamType.INT32),
            ("SYS_AUTOSTART", 4001.0, ParamType.INT32),
            ("NEG_ONE_TEST", -1.0, ParamType.INT32),
        ]
        rows += [(f"FILLER_{i:02d}", float(i), ParamType.REAL32) for i in range(30)]
        self._names = [r[0] for r in rows]
        self._values = {r[0]: r[1] for r in rows}
        self._types = {r[0]: r[2] for r in rows}
        self.sets: list[tuple[str, float]] = []

    def count(self) -> int:
        return len(self._names)

    def by_index(self, index: int) -> ParamValue | None:
        if not 0 <= index < len(self._names):
            return None
        name = self._names[index]
        return ParamValue(name, self._values[name], self._types[name], index, self.count())

    def by_name(self, name: str) -> ParamValue | None:
        if name not in self._values:
            return None
        return self.by_index(self._names.index(name))

    def set(self, name: str, value: float) -> ParamValue | str:
        if name not in self._values:
            return "unknown parameter"
        if not math.isfinite(value):
            return "not a finite number"
        if self._types[name] == ParamType.INT32 and value != round(value):
            return "not an integer"
        self._values[name] = value
        self.sets.append((name, value))
        pv = self.by_name(name)
        assert pv is not None
        return pv


@dataclass
class FakeFirmware:
    """Implements the Firmware protocol; records every call the endpoint makes."""

    persona: Persona = Persona.PX4
    by_default: bool = True
    armed: bool = False
    custom_mode: int = 0x03040000  # AUTO.LOITER
    commands: list[CommandIn] = field(default_factory=list)
    targets: list[AttitudeTargetIn] = field(default_factory=list)
    accepted_target: AttitudeTargetIn | None = None
    _params: FakeParams = field(default_factory=FakeParams)

    def handle_command(self, cmd: CommandIn, now_s: float) -> CommandOut | None:
        self.commands.append(cmd)
        if cmd.command == 400:
            if cmd.params[0] == 1.0:
                self.armed = True
            elif cmd.params[0] == 0.0:
                self.armed = False
            else:
                return CommandOut(MavResult.DENIED, "arm: param1 must be 0 or 1")
            return CommandOut(MavResult.ACCEPTED)
        if cmd.command == 176:
            if cmd.params[1] == 6.0 and self.accepted_target is None:
                return CommandOut(MavResult.TEMPORARILY_REJECTED, "no offboard signal")
            return CommandOut(MavResult.ACCEPTED)
        return None

    def handle_attitude_target(self, msg: AttitudeTargetIn, now_s: float) -> SetpointVerdict:
        self.targets.append(msg)
        values = (*msg.q, *msg.body_rates_frd_rad_s, msg.thrust)
        if not all(math.isfinite(v) for v in values):
            return SetpointVerdict(False, "setpoint has NaN")
        self.accepted_target = msg
        return SetpointVerdict(True)

    def step(self, now_s: float, state: VehicleSnapshot, dt_s: float) -> FirmwareOutput:
        return FirmwareOutput(None)

    def heartbeat(self) -> HeartbeatFields:
        px4 = self.persona == Persona.PX4
        return HeartbeatFields(
            autopilot=12 if px4 else 3,
            base_mode=1 | (128 if self.armed else 0),
            custom_mode=self.custom_mode,
            system_status=MavState.ACTIVE if self.armed else MavState.STANDBY,
            armed=self.armed,
            mode_name="AUTO.LOITER",
        )

    def landed_state(self) -> LandedState:
        return LandedState.ON_GROUND

    def in_offboard_control(self) -> bool:
        return False

    @property
    def params(self) -> FakeParams:
        return self._params

    def battery(self) -> BatteryState:
        return BatteryState(16.2, 12.5, 0.9, 4, 120.0)

    def last_attitude_target(self) -> AttitudeTargetIn | None:
        return self.accepted_target

    def streams_by_default(self) -> bool:
        return self.by_default

    def state(self) -> tuple[Any, ...]:
        """Everything a stray frame must not change."""
        return (self.armed, self.custom_mode, self.accepted_target, tuple(self._params.sets))


free_ports = free_udp_ports


def free_plan(gcs_link: bool = True) -> PortPlan:
    p = free_ports(4)
    return PortPlan(
        api_local_base=p[0],
        api_remote_base=p[1],
        gcs_local_base=p[2],
        gcs_remote_port=p[3],
        gcs_link=gcs_link,
    )


def hover_snapshot(t: float) -> TelemetrySnapshot:
    import numpy as np

    return TelemetrySnapshot(
        time_s=t,
        pos_ned_m=np.array([10.0, -5.0, -20.0]),
        vel_ned_m_s=np.array([1.0, 2.0, -0.5]),
        q_frd_to_ned=np.array([1.0, 0.0, 0.0, 0.0]),
        rates_frd_rad_s=np.array([0.01, 0.02, 0.03]),
        servo_pwm_us=np.array([1500.0, 1510.0, 1490.0, 1505.0]),
        actuator_norm=np.array([0.5, 0.51, 0.49, 0.505]),
    )


class Harness:
    """One endpoint + a fake server loop + a pymavlink client (udpin on the API remote port)."""

    def __init__(
        self,
        firmware: FakeFirmware | None = None,
        *,
        gcs_client: bool = False,
        signing: Any = None,
        tlog_path: Path | None = None,
        client_key: bytes | None = None,
        index: int = 0,
    ) -> None:
        self.fw = firmware if firmware is not None else FakeFirmware()
        self.plan = free_plan()
        self.now_s = 0.0
        self.ep = VehicleEndpoint(
            index,
            self.fw.persona,
            self.fw,
            HOME,
            ports=self.plan,
            signing=signing,
            tlog_path=tlog_path,
        )
        self.clients: list[Any] = []
        try:
            self.client = self._connect(self.plan.api_remote(index))
            self.gcs = self._connect(self.plan.gcs_remote_port) if gcs_client else None
            if client_key is not None:
                self.client.setup_signing(client_key, sign_outgoing=True)
        except BaseException:
            self.close()
            raise

    def _connect(self, port: int) -> Any:
        c = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}",
            source_system=CLIENT_SYSID,
            source_component=CLIENT_COMPID,
            dialect="ardupilotmega",
        )
        self.clients.append(c)
        return c

    def close(self) -> None:
        self.ep.close()
        for c in self.clients:
            c.close()

    def tick(self, dt_s: float = 0.002) -> None:
        """One server-loop step: advance simulated time, poll, publish."""
        self.now_s += dt_s
        self.ep.poll(self.now_s)
        self.ep.publish(self.now_s, hover_snapshot(self.now_s))

    def drain(self, conn: Any | None = None) -> list[Any]:
        """Every message waiting at a client (non-blocking)."""
        conn = self.client if conn is None else conn
        out = []
        while True:
            m = conn.recv_msg()
            if m is None:
                # recv_msg returns None per empty read; check once more for queued data
                m = conn.recv_msg()
                if m is None:
                    return out
            if m.get_type() != "BAD_DATA":
                out.append(m)

    def run(self, sim_s: float, dt_s: float = 0.002, conn: Any | None = None) -> list[Any]:
        """Run the loop ``sim_s`` simulated seconds, collecting the client's messages."""
        got: list[Any] = []
        for _ in range(round(sim_s / dt_s)):
            self.tick(dt_s)
            got += self.drain(conn)
        return got

    def hello(self) -> None:
        """Make the client known (so the endpoint replies to its address), as MAVSDK does."""
        self.tick()
        self.drain()
        self.client.mav.heartbeat_send(6, 8, 0, 0, 0)
        self.tick()

    def request(self, send: Any, want: set[str], sim_s: float = 0.2) -> list[Any]:
        """Send with ``send(mav)``, poll ``sim_s``; return messages of a type in ``want``."""
        send(self.client.mav)
        got = self.run(sim_s)
        return [m for m in got if m.get_type() in want]

    def command(self, command: int, *params: float, target: int | None = None) -> list[Any]:
        p = list(params) + [0.0] * (7 - len(params))
        ts = self.ep.sysid if target is None else target
        return self.request(
            lambda mav: mav.command_long_send(ts, 1, command, 0, *p),
            {"COMMAND_ACK"},
        )


def counts_by_type(msgs: list[Any]) -> Counter[str]:
    return Counter(m.get_type() for m in msgs)


def f32_bits_as_i32(x: float) -> int:
    return int(struct.unpack("<i", struct.pack("<f", x))[0])


def i32_as_f32(x: int) -> float:
    return float(struct.unpack("<f", struct.pack("<i", x))[0])


def raw_encoder(sysid: int = CLIENT_SYSID, compid: int = CLIENT_COMPID) -> mavlink2.MAVLink:
    """A pymavlink encoder for hand-built frames (``msg.pack(enc)``)."""
    return mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
