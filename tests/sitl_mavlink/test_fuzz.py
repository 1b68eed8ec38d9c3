"""Thousands of random and mutated frames: poll never raises and the firmware is untouched."""

from __future__ import annotations

import math
import random
import socket

import pytest

from tests.sitl_mavlink import Harness, raw_encoder

pytestmark = pytest.mark.sitl


def valid_frames(enc, sysid: int) -> list[bytes]:
    """Frames that would act on the vehicle if delivered intact to it."""
    nan = math.nan
    q = [1.0, 0.0, 0.0, 0.0]
    msgs = [
        enc.command_long_encode(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        enc.command_long_encode(sysid, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0),
        enc.command_int_encode(sysid, 1, 6, 400, 0, 0, 1, 0, 0, 0, 0, 0, 0),
        enc.set_attitude_target_encode(100, sysid, 1, 7, q, 0, 0, 0, 0.7),
        enc.param_set_encode(sysid, 1, b"COM_OF_LOSS_T", 9.0, 9),
        enc.param_set_encode(sysid, 1, b"SYS_AUTOSTART", 1e-40, 6),
        enc.setup_signing_encode(sysid, 1, list(range(32)), 1),
        enc.command_long_encode(sysid, 1, 511, 0, 30, -1, 0, 0, 0, 0, 0),
        enc.param_request_list_encode(sysid, 1),
        enc.ping_encode(1, 2, 0, 0),
        enc.timesync_encode(0, 5),
        enc.heartbeat_encode(6, 8, 0, 0, 0, 3),
        enc.command_long_encode(sysid, 1, 400, 0, nan, nan, nan, nan, nan, nan, nan),
    ]
    return [m.pack(enc) for m in msgs]


def harmless_valid_frames(enc, sysid: int) -> list[bytes]:
    """Valid frames that must not change the firmware: other targets, NaN setpoints."""
    nan = math.nan
    q = [1.0, 0.0, 0.0, 0.0]
    msgs = [
        enc.command_long_encode(sysid + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        enc.command_long_encode(sysid, 2, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        enc.set_attitude_target_encode(100, sysid + 3, 1, 7, q, 0, 0, 0, 0.7),
        enc.set_attitude_target_encode(100, sysid, 1, 7, [nan, nan, nan, nan], nan, nan, nan, nan),
        enc.set_attitude_target_encode(100, 0, 0, 255, q, nan, 0, 0, math.inf),
        enc.param_set_encode(sysid, 1, b"COM_OF_LOSS_T", nan, 9),
        enc.param_set_encode(sysid, 1, b"\xff\xfe\x00garbage", 1.0, 9),
        enc.param_set_encode(sysid + 1, 1, b"COM_OF_LOSS_T", 9.0, 9),
        enc.command_long_encode(sysid, 1, 31000, 0, nan, nan, nan, nan, nan, nan, nan),
        enc.command_long_encode(sysid, 1, 512, 0, nan, 0, 0, 0, 0, 0, 0),
        enc.command_long_encode(sysid, 1, 511, 0, 1e30, nan, 0, 0, 0, 0, 0),
        enc.mission_request_list_encode(sysid, 1, 77),
        enc.setup_signing_encode(sysid + 1, 1, list(range(32)), 1),
    ]
    return [m.pack(enc) for m in msgs]


def mutate(rng: random.Random, frame: bytes) -> bytes:
    b = bytearray(frame)
    kind = rng.randrange(4)
    if kind == 0:  # 1-3 bit flips (CRC-16/X.25 detects every such error)
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == 1:  # truncated
        return bytes(b[: rng.randrange(1, len(b))])
    if kind == 2:  # a valid frame with a corrupted CRC byte
        b[-1 - rng.randrange(2)] ^= rng.randint(1, 255)
        return bytes(b)
    # a random-byte prefix glued to a truncated frame
    return rng.randbytes(rng.randint(1, 20)) + bytes(b[: max(1, len(b) - 3)])


def test_fuzz_never_raises_and_never_moves_the_vehicle() -> None:
    rng = random.Random(20260801)
    h = Harness()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        h.hello()
        before = h.fw.state()
        enc = raw_encoder()
        good = valid_frames(enc, h.ep.sysid)
        harmless = harmless_valid_frames(enc, h.ep.sysid)
        mavlink1 = bytes([0xFE, 9, 0, 245, 190, 0]) + bytes(9) + b"\x00\x00"
        target = ("127.0.0.1", h.plan.api_local(0))
        for i in range(6000):
            r = rng.random()
            if r < 0.2:
                data = rng.randbytes(rng.randint(0, 300))
            elif r < 0.25:
                data = bytes([0xFD]) + rng.randbytes(rng.randint(0, 280))
            elif r < 0.3:
                data = mavlink1 if rng.random() < 0.5 else mavlink1[:-1] + b"\x01"
            elif r < 0.85:
                data = mutate(rng, rng.choice(good))
            else:
                data = rng.choice(harmless)
            sock.sendto(data, target)
            if i % 40 == 39:
                h.tick()
                h.drain()
        h.tick()
        h.drain()
        assert h.fw.state() == before
        for t in h.fw.targets:  # only the NaN/inf setpoints reached the firmware
            assert not all(math.isfinite(v) for v in (*t.q, t.thrust, *t.body_rates_frd_rad_s))
        assert {c.command for c in h.fw.commands} <= {31000}
        c = h.ep.counters
        assert c["rx_datagrams"] >= 5000
        for key in ("bad_crc", "bad_prefix", "truncated", "other_target", "setpoint_rejected"):
            assert c[key] > 0, key
        assert c.get("handler_error", 0) == 0
        assert not h.ep.signing.enabled
        # still alive and correct afterwards
        acks = h.command(400, 1.0)
        assert [a.result for a in acks] == [0] and h.fw.armed
    finally:
        sock.close()
        h.close()
