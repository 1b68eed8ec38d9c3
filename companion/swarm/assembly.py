"""Assembling received messages into :class:`SwarmSample` objects, per sender (pure).

A publish is ATTITUDE, NAMED_VALUE_FLOAT ``mission_t``, NAMED_VALUE_INT ``fm_status``,
NAMED_VALUE_INT ``fm_shape``, then GLOBAL_POSITION_INT, all with the same
``time_boot_ms``; the HEARTBEAT (1 Hz) gives the health. The arrival of
GLOBAL_POSITION_INT completes a sample with, for each other part, the one of the same
``time_boot_ms`` if it arrived, else the most recent good one. A part that failed its
checks is remembered as bad for its ``time_boot_ms``, so the sample of that time is not
built from an older value. Until the first HEARTBEAT the health is 0 (MAV_STATE_UNINIT).

Each ``on_*`` method checks its values and raises ValueError when they are non-finite or
out of range; :meth:`SampleAssembler.complete` raises :class:`IncompleteSampleError` when a
part is missing (or bad at that time), and ValueError when the sample fails its checks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Generic, NamedTuple, TypeVar, cast

from companion.swarm import datagram as dg
from companion.swarm.codes import FmShape, FmStatus, unpack_shape, unpack_status
from companion.swarm.sample import MAV_STATE_MAX, MAX_SPACING_M, FloatArray, SwarmSample
from companion.swarm.wire import GlobalPositionFields, decode_position, position_values
from uavcore.geo import NedFrame

PARTS_KEPT = 4
"""Parts of each kind kept per sender (a publish is 5 messages, so 4 is plenty)."""

T = TypeVar("T")


class IncompleteSampleError(Exception):
    """A GLOBAL_POSITION_INT arrived without the other parts of its sample."""


class AttitudePart(NamedTuple):
    """The ATTITUDE values a sample uses [rad, rad/s]."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_rad_s: float


class _Parts(Generic[T]):
    """The last few parts of one kind, (stamp_ms, value or None if it was bad)."""

    def __init__(self) -> None:
        self._items: deque[tuple[int, T | None]] = deque(maxlen=PARTS_KEPT)

    def add(self, stamp_ms: int, value: T | None) -> None:
        self._items.append((stamp_ms, value))

    def pick(self, stamp_ms: int, kind: str) -> T:
        for stamp, value in reversed(self._items):
            if stamp == stamp_ms:
                if value is None:
                    raise IncompleteSampleError(f"{kind} of time {stamp_ms} ms was bad")
                return value
        for _, value in reversed(self._items):
            if value is not None:
                return value
        raise IncompleteSampleError(f"no {kind} received yet")


@dataclass
class _Sender:
    attitude: _Parts[AttitudePart] = field(default_factory=_Parts)
    mission_t: _Parts[float] = field(default_factory=_Parts)
    spacing: _Parts[float] = field(default_factory=_Parts)
    status: _Parts[FmStatus] = field(default_factory=_Parts)
    shape: _Parts[FmShape] = field(default_factory=_Parts)
    health: int = 0


class SampleAssembler:
    """Builds samples from the parts each sender's messages carry.

    Args:
        frame: the mission frame (GLOBAL_POSITION_INT -> NED).
    """

    def __init__(self, frame: NedFrame) -> None:
        self.frame = frame
        self._senders: dict[int, _Sender] = {}

    def _sender(self, sysid: int) -> _Sender:
        s = self._senders.get(sysid)
        if s is None:
            s = self._senders[sysid] = _Sender()
        return s

    def on_attitude(
        self, sysid: int, stamp_ms: int, roll: float, pitch: float, yaw: float, yawspeed: float
    ) -> None:
        """ATTITUDE angles [rad] and yaw rate [rad/s] (roll/pitch rates are not used)."""
        parts = self._sender(sysid).attitude
        isfinite = math.isfinite
        if not (isfinite(roll) and isfinite(pitch) and isfinite(yaw) and isfinite(yawspeed)):
            parts.add(stamp_ms, None)
            raise ValueError("ATTITUDE has non-finite values")
        parts.add(stamp_ms, AttitudePart(roll, pitch, yaw, yawspeed))

    def on_mission_t(self, sysid: int, stamp_ms: int, value: float) -> None:
        """NAMED_VALUE_FLOAT ``mission_t`` [s]: >= 0, or -1.0 outside the mission."""
        parts = self._sender(sysid).mission_t
        if not (math.isfinite(value) and (value >= 0.0 or value == -1.0)):
            parts.add(stamp_ms, None)
            raise ValueError(f"mission_t = {value!r} is neither >= 0 nor -1")
        parts.add(stamp_ms, value)

    def on_spacing(self, sysid: int, stamp_ms: int, value: float) -> None:
        """NAMED_VALUE_FLOAT ``fm_spacing`` [m]: the formation spacing, 0..MAX_SPACING_M."""
        parts = self._sender(sysid).spacing
        if not (math.isfinite(value) and 0.0 <= value <= MAX_SPACING_M):
            parts.add(stamp_ms, None)
            raise ValueError(f"fm_spacing = {value!r} is not in 0..{MAX_SPACING_M:g} m")
        parts.add(stamp_ms, value)

    def on_status(self, sysid: int, stamp_ms: int, value: int) -> None:
        """NAMED_VALUE_INT ``fm_status``."""
        parts = self._sender(sysid).status
        try:
            parts.add(stamp_ms, unpack_status(value))
        except ValueError:
            parts.add(stamp_ms, None)
            raise

    def on_shape(self, sysid: int, stamp_ms: int, value: int) -> None:
        """NAMED_VALUE_INT ``fm_shape``."""
        parts = self._sender(sysid).shape
        try:
            parts.add(stamp_ms, unpack_shape(value))
        except ValueError:
            parts.add(stamp_ms, None)
            raise

    def on_heartbeat(self, sysid: int, system_status: int) -> None:
        """HEARTBEAT ``system_status`` (a MAV_STATE value, 0..8)."""
        if not 0 <= system_status <= MAV_STATE_MAX:
            raise ValueError(f"system_status {system_status} is not a MAV_STATE")
        self._sender(sysid).health = system_status

    def complete(
        self, sysid: int, gpi: GlobalPositionFields, received_wall_s: float
    ) -> SwarmSample:
        """The sample completed by a GLOBAL_POSITION_INT (see the module doc for errors)."""
        s = self._sender(sysid)
        stamp = gpi.time_boot_ms
        att = s.attitude.pick(stamp, "ATTITUDE")
        mission_t = s.mission_t.pick(stamp, "mission_t")
        status = s.status.pick(stamp, "fm_status")
        shape = s.shape.pick(stamp, "fm_shape")
        try:
            spacing = s.spacing.pick(stamp, "fm_spacing")
        except IncompleteSampleError:
            spacing = 0.0  # optional: a sender that does not send it flies the mission's
        pos, vel = decode_position(gpi, self.frame)
        return SwarmSample(
            sysid=sysid,
            stamp_ms=stamp,
            pos_ned_m=pos,
            vel_ned_m_s=vel,
            roll_rad=att.roll_rad,
            pitch_rad=att.pitch_rad,
            yaw_rad=att.yaw_rad,
            yaw_rate_rad_s=att.yaw_rate_rad_s,
            member=status.member,
            slot=status.slot,
            phase=status.phase,
            decision=status.decision,
            shape_code=shape.shape_code,
            shape_generation=shape.generation,
            mission_t_s=mission_t,
            health=s.health,
            received_wall_s=received_wall_s,
            spacing_m=spacing,
        )

    def complete_publish(
        self, sysid: int, p: dg.PublishDatagram, received_wall_s: float
    ) -> SwarmSample | None:
        """The sample of one whole publish (:func:`companion.swarm.datagram.parse_publish`)
        from ``sysid``, its parts stored as the ``on_*`` methods then :meth:`complete`
        store them, message by message; None, with nothing stored, if any part or the
        sample fails a check (the caller then takes that path, which decides)."""
        v = p.values
        stamp = v[dg.ATT_STAMP]
        hb = p.system_status
        sender = self._senders.get(sysid)
        try:  # (a HEARTBEAT's system_status out of range fails the sample's health check)
            status = unpack_status(v[dg.STATUS])
            shape = unpack_shape(v[dg.SHAPE])
            pos, vel = position_values(
                v[dg.GPI_LAT], v[dg.GPI_LON], v[dg.GPI_ALT],
                v[dg.GPI_VX], v[dg.GPI_VY], v[dg.GPI_VZ], v[dg.GPI_HDG],
                self.frame,
            )  # fmt: skip
            sample = SwarmSample(
                sysid=sysid,
                stamp_ms=stamp,
                pos_ned_m=cast("FloatArray", pos),  # the sample makes its arrays of them
                vel_ned_m_s=cast("FloatArray", vel),
                roll_rad=v[dg.ATT_ROLL],
                pitch_rad=v[dg.ATT_PITCH],
                yaw_rad=v[dg.ATT_YAW],
                yaw_rate_rad_s=v[dg.ATT_YAWSPEED],
                member=status.member,
                slot=status.slot,
                phase=status.phase,
                decision=status.decision,
                shape_code=shape.shape_code,
                shape_generation=shape.generation,
                mission_t_s=v[dg.MISSION_T],
                health=hb if hb is not None else 0 if sender is None else sender.health,
                received_wall_s=received_wall_s,
                spacing_m=v[dg.SPACING],
            )
        except (ValueError, ArithmeticError):
            return None
        # every check passed (the sample's cover those of the on_* methods): store
        if sender is None:
            sender = self._senders[sysid] = _Sender()
        if hb is not None:
            sender.health = hb
        att = AttitudePart(sample.roll_rad, sample.pitch_rad, sample.yaw_rad, sample.yaw_rate_rad_s)
        sender.attitude._items.append((stamp, att))  # _Parts.add, without the calls
        sender.mission_t._items.append((stamp, sample.mission_t_s))
        sender.spacing._items.append((stamp, sample.spacing_m))
        sender.status._items.append((stamp, status))
        sender.shape._items.append((stamp, shape))
        return sample
