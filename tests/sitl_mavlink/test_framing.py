"""The SITL's own MAVLink 2 framing gives exactly pymavlink's ``msg.pack`` bytes."""

from __future__ import annotations

import inspect
import math
import random
import struct
from typing import Any

import numpy as np
import pytest

from sitl_sim.firmware.api import AttitudeTargetIn, Persona
from sitl_sim.mavlink.framing import FrameEncoder
from sitl_sim.mavlink.streams import STREAMABLE
from sitl_sim.mavlink.telemetry import TelemetryEncoder, TelemetrySnapshot
from sitl_sim.mavlink.telemetry_frames import TelemetryFrames
from tests.sitl_mavlink import HOME, FakeFirmware, Harness, mavlink2
from uavcore.geo import GeoPoint

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
    "uint8_t_mavlink_version": (0, 2**8 - 1),
}


def _random_scalar(rng: random.Random, ftype: str, p_zero: float) -> Any:
    if rng.random() < p_zero:  # zeros exercise the trailing-zero truncation
        return 0.0 if ftype in ("float", "double") else 0
    if ftype == "float":
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e6, 1e6)))[0]
    if ftype == "double":
        return rng.choice([rng.uniform(-1e9, 1e9), math.inf, -0.0])
    lo, hi = _INT_RANGES[ftype]
    return rng.choice([lo, hi, rng.randint(lo, hi)])


def random_message(rng: random.Random, cls: type[Any], p_zero: float = 0.3) -> Any:
    """An instance of ``cls`` with random field values (arrays and strings too).

    Each number is zero with probability ``p_zero`` (1: an all-zero message).
    """
    return cls(*random_args(rng, cls, p_zero))


def random_args(rng: random.Random, cls: type[Any], p_zero: float = 0.3) -> list[Any]:
    """Random constructor arguments of ``cls`` (see ``random_message``)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args: list[Any] = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = lengths[name]
        if ftype == "char":
            size = 0 if p_zero >= 1.0 else rng.randint(0, n)
            args.append(bytes(rng.randint(32, 126) for _ in range(size)))
        elif n:
            args.append([_random_scalar(rng, ftype, p_zero) for _ in range(n)])
        else:
            args.append(_random_scalar(rng, ftype, p_zero))
    return args


def pymavlink_frame(msg: Any, sysid: int, compid: int, seq: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return bytes(msg.pack(mav))


@pytest.mark.parametrize("msgid", sorted(mavlink2.mavlink_map))
def test_every_dialect_message_matches_pymavlink(msgid: int) -> None:
    cls = mavlink2.mavlink_map[msgid]
    rng = random.Random(msgid)
    enc = FrameEncoder(rng.randint(1, 255), rng.randint(0, 255))
    n_required = sum(
        p.default is inspect.Parameter.empty
        for p in list(inspect.signature(cls.__init__).parameters.values())[1:]
    )
    for k in range(20):
        args = random_args(rng, cls)
        msg = cls(*args)
        seq = (250 + k) % 256  # wraps
        want = pymavlink_frame(msg, enc.sysid, enc.compid, seq)
        assert enc.frame(msg, seq) == want, (cls.msgname, k)
        assert enc.frame_args(cls, args, seq) == want, (cls.msgname, k)
        short = args[: rng.randint(n_required, len(args))]  # extensions left to defaults
        want_short = pymavlink_frame(cls(*short), enc.sysid, enc.compid, seq)
        assert enc.frame_args(cls, tuple(short), seq) == want_short, (cls.msgname, k)
    zeros = random_message(rng, cls, p_zero=1.0)  # an all-zero payload keeps one byte
    assert enc.frame(zeros, 0) == pymavlink_frame(zeros, enc.sysid, enc.compid, 0)
    with pytest.raises(TypeError):
        enc.frame_args(cls, [*random_args(rng, cls), 0], 0)  # one too many
    if n_required:
        with pytest.raises(TypeError):
            enc.frame_args(cls, random_args(rng, cls)[: n_required - 1], 0)


def test_out_of_range_value_raises_like_pymavlink() -> None:
    msg = mavlink2.MAVLink_heartbeat_message(2, 12, 300, 0, 3, 3)  # base_mode > 255
    with pytest.raises(struct.error):
        msg.pack(mavlink2.MAVLink(None))
    with pytest.raises(struct.error):
        FrameEncoder(1, 1).frame(msg, 0)
    with pytest.raises(struct.error):
        FrameEncoder(1, 1).frame_args(type(msg), (2, 12, 300, 0, 3, 3), 0)
    att = mavlink2.MAVLink_attitude_target_message
    with pytest.raises(struct.error):  # a 5-element quaternion: as frame(), not packed
        FrameEncoder(1, 1).frame_args(att, (0, 0, [1.0, 0.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5), 0)


def _random_snapshot(rng: np.random.Generator, t: float) -> TelemetrySnapshot:
    q = rng.normal(size=4)
    return TelemetrySnapshot(
        time_s=t,
        pos_ned_m=rng.uniform(-500.0, 500.0, 3),
        vel_ned_m_s=rng.uniform(-20.0, 20.0, 3),
        q_frd_to_ned=q / np.linalg.norm(q),
        rates_frd_rad_s=rng.uniform(-3.0, 3.0, 3),
        servo_pwm_us=rng.uniform(900.0, 2100.0, 4),
        actuator_norm=rng.uniform(0.0, 1.0, 4),
    )


@pytest.mark.parametrize("persona", [Persona.PX4, Persona.ARDUPILOT])
def test_streamed_messages_match_pymavlink(persona: Persona) -> None:
    """Every message the SITL streams, from random states, over a seq wrap."""
    rng = np.random.default_rng(int(persona == Persona.PX4))
    fw = FakeFirmware(persona=persona)
    fw.accepted_target = AttitudeTargetIn(7, 4, (0.9, 0.1, -0.2, 0.3), (0.1, -0.2, 0.3), 0.6)
    tel = TelemetryEncoder(42, persona, fw, GeoPoint(*HOME))
    enc = FrameEncoder(42, 1)
    ids = sorted(STREAMABLE | {mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION})
    seq = 200
    for step in range(40):
        t = 0.004 * step + float(rng.uniform(0.0, 5000.0))
        tel.begin(t, _random_snapshot(rng, t))
        for msgid in ids:
            msg = tel.build(msgid)
            assert msg is not None, msgid
            want = pymavlink_frame(msg, 42, 1, seq)
            assert enc.frame(msg, seq) == want, (msg.get_type(), seq)
            built = tel.build_args(msgid)
            assert built is not None and built[0] is type(msg)
            assert enc.frame_args(built[0], built[1], seq) == want, (msg.get_type(), seq)
            seq = (seq + 1) % 256


def test_endpoint_frames_are_pymavlink_frames(monkeypatch: pytest.MonkeyPatch) -> None:
    """Everything an endpoint sends unsigned (streams, replies, texts) packs as pymavlink."""
    checked: list[str] = []
    fast = FrameEncoder.frame
    fast_args = FrameEncoder.frame_args

    def both(self: FrameEncoder, msg: Any, seq: int) -> bytes:
        out = fast(self, msg, seq)
        assert out == pymavlink_frame(msg, self.sysid, self.compid, seq), msg.get_type()
        checked.append(msg.get_type())
        return out

    def both_args(self: FrameEncoder, cls: Any, args: Any, seq: int) -> bytes:
        out = fast_args(self, cls, args, seq)
        msg = cls(*args)
        assert out == pymavlink_frame(msg, self.sysid, self.compid, seq), msg.get_type()
        checked.append(msg.get_type())
        return out

    telemetry_frames = TelemetryFrames.frames

    def both_frames(self: TelemetryFrames, due: Any, seq: int) -> Any:
        out = telemetry_frames(self, due, seq)
        for frame in out[0]:  # the telemetry: pymavlink decodes each frame and packs it again
            msg = mavlink2.MAVLink(None).decode(bytearray(frame))
            assert frame == pymavlink_frame(msg, frame[5], frame[6], frame[4]), msg.get_type()
            checked.append(msg.get_type())
        return out

    monkeypatch.setattr(FrameEncoder, "frame", both)
    monkeypatch.setattr(FrameEncoder, "frame_args", both_args)
    monkeypatch.setattr(TelemetryFrames, "frames", both_frames)
    h = Harness()
    try:
        h.hello()
        h.client.mav.param_request_list_send(1, 1)
        h.command(400, 1.0)
        h.ep.send_statustext(4, "x" * 70, h.now_s)
        h.run(1.2)
    finally:
        h.close()
    assert {"PARAM_VALUE", "COMMAND_ACK", "STATUSTEXT", "ATTITUDE", "HEARTBEAT"} <= set(checked)
    assert len(checked) > 300  # a seq wrap
