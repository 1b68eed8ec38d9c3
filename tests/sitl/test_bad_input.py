"""Bad input against the running process: a fuzz storm while a vehicle hovers in OFFBOARD.

Random bytes, bit flips of valid frames, truncated frames, bad CRCs, MAVLink 1, unknown
message ids, SET_ATTITUDE_TARGET with NaN / inf / out-of-range fields and non-unit
quaternions, and harmful commands for other system ids, interleaved with a good 20 Hz
set-point stream. The process must stay up and answering, the vehicle must not move,
and the rejected set-points must raise a STATUSTEXT warning.
"""

from __future__ import annotations

import math
import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.sitl.conftest import SitlProcess
from tests.sitl.lockstep_client import MASK_RATES_THRUST, Setpoint, StreamClient

pytestmark = pytest.mark.sitl

OFFBOARD = 0x00060000
HOLD_ALT_M = 2.5
INF, NAN = float("inf"), float("nan")


def _encoder(sysid: int = 255, compid: int = 190, v1: bool = False) -> mavlink2.MAVLink:
    enc = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if v1:
        enc.WIRE_PROTOCOL_VERSION = "1.0"
    return enc


def _bad_setpoints(enc: mavlink2.MAVLink) -> list[bytes]:
    """Well-formed SET_ATTITUDE_TARGET frames for us that the firmware must reject."""
    q = [1.0, 0.0, 0.0, 0.0]
    bad = [
        (7, [NAN, 0.0, 0.0, 0.0], 0.5, (0, 0, 0)),
        (7, [INF, 0.0, 0.0, 0.0], 0.5, (0, 0, 0)),
        (7, [2.0, 0.0, 0.0, 0.0], 0.5, (0, 0, 0)),  # non-unit
        (7, [0.5, 0.5, 0.5, 0.1], 0.5, (0, 0, 0)),  # non-unit
        (7, [0.0, 0.0, 0.0, 0.0], 0.5, (0, 0, 0)),
        (7, [0.0, 0.7071, 0.0, 0.7071], NAN, (0, 0, 0)),  # would flip it, thrust NaN
        (7, q, INF, (0, 0, 0)),
        (7, q, 5.0, (0, 0, 0)),  # thrust out of range
        (7, q, -1.0, (0, 0, 0)),
        (MASK_RATES_THRUST, q, 0.5, (NAN, 0, 0)),
        (MASK_RATES_THRUST, q, 0.5, (0, INF, 0)),
        (MASK_RATES_THRUST, q, 0.5, (0, 0, 1e6)),  # beyond any rate limit
        (MASK_RATES_THRUST | 7, q, 0.5, (0, 0, 0)),  # attitude and rates both ignored
    ]
    return [
        enc.set_attitude_target_encode(0, 1, 1, mask, qq, *r, t).pack(enc) for mask, qq, t, r in bad
    ]


def _harmful_for_others(enc: mavlink2.MAVLink) -> list[bytes]:
    """Valid frames that would move or kill a vehicle, addressed to other systems."""
    out = []
    for sysid in (2, 3, 200):
        out += [
            enc.command_long_encode(sysid, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(enc),
            enc.command_long_encode(sysid, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0).pack(enc),
            enc.command_long_encode(sysid, 1, 185, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc),
            enc.set_attitude_target_encode(0, sysid, 1, 7, [0.0, 1.0, 0.0, 0.0], 0, 0, 0, 1.0).pack(
                enc
            ),
            enc.param_set_encode(sysid, 1, b"COM_OF_LOSS_T", 0.0, 9).pack(enc),
        ]
    # our sysid but another component: not for the autopilot
    out.append(enc.command_long_encode(1, 42, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(enc))
    return out


def _valid_harmless(enc: mavlink2.MAVLink) -> list[bytes]:
    return [
        enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc),
        enc.ping_encode(1, 2, 1, 1).pack(enc),  # a "reply": ignored
        enc.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1).pack(enc),
        enc.command_long_encode(1, 1, 31999, 0, NAN, INF, -INF, 0, 0, 0, 0).pack(enc),
        enc.command_long_encode(1, 1, 512, 0, NAN, 0, 0, 0, 0, 0, 0).pack(enc),
        enc.command_long_encode(1, 1, 511, 0, 30, NAN, 0, 0, 0, 0, 0).pack(enc),
        enc.statustext_encode(4, b"hello from the fuzzer").pack(enc),
    ]


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    b = bytearray(frame)
    kind = rng.randrange(5)
    if kind == 0:  # bit flips
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif kind == 1:  # truncated
        b = b[: rng.randrange(1, len(b))]
    elif kind == 2:  # bad CRC
        b[-1] ^= 0xFF
    elif kind == 3:  # unknown message id (MAVLink 2 header bytes 7..9)
        if b[0] == 0xFD and len(b) > 10:
            b[7:10] = rng.randrange(60000, 1 << 24).to_bytes(3, "little")
    else:  # two frames glued, the first cut
        b = b[: len(b) // 2] + b
    return bytes(b)


def _storm(rng: random.Random) -> list[bytes]:
    v2, v1 = _encoder(), _encoder(v1=True)
    bad_sp = _bad_setpoints(v2)
    valid = _valid_harmless(v2) + _valid_harmless(v1) + _harmful_for_others(v2)
    valid += _harmful_for_others(v1)
    pool = bad_sp + valid
    frames: list[bytes] = []
    for _ in range(3000):
        r = rng.random()
        if r < 0.15:
            frames.append(rng.randbytes(rng.randint(1, 300)))
        elif r < 0.55:
            frames.append(_mutate(rng, rng.choice(pool)))
        elif r < 0.8:
            frames.append(rng.choice(bad_sp))
        else:
            frames.append(rng.choice(valid))
    return frames


def test_fuzz_storm_does_not_stop_or_move_a_hovering_vehicle(sitl_process) -> None:  # type: ignore[no-untyped-def]
    sim: SitlProcess = sitl_process("--quiet")  # real time: the storm is paced in wall time
    c = StreamClient(sim.pymavlink(0))
    c.heartbeat()
    hover = [0.55]  # integrator of the altitude hold

    def hold(m: object) -> bool:
        if m.get_type() == "LOCAL_POSITION_NED":
            err = HOLD_ALT_M + m.z
            hover[0] = min(max(hover[0] + 0.002 * err, 0.3), 0.8)
            c.setpoint = Setpoint(min(max(hover[0] + 0.1 * err + 0.15 * m.vz, 0.1), 0.9))
        return False

    c.stream(Setpoint(0.7))
    c.pump(sim_s=0.3)
    assert c.command(400, 1).result == 0
    assert c.command(176, 1, 6, 0).result == 0
    c.pump(until=lambda m: m.get_type() == "LOCAL_POSITION_NED" and -m.z > 1.5, wall_s=5)
    c.pump(sim_s=5.0, until=hold, wall_s=8)  # settle the hover
    lp0, hb0 = c.wait("LOCAL_POSITION_NED"), c.heartbeat()
    assert hb0.custom_mode == OFFBOARD and abs(-lp0.z - HOLD_ALT_M) < 0.3, lp0

    frames = _storm(random.Random(20261214))
    n_texts, n_hb = len(c.texts), len(c.heartbeats)
    worst = {"tilt_deg": 0.0, "dxy_m": 0.0, "dz_m": 0.0}

    def watch(m: object) -> bool:
        hold(m)
        if m.get_type() == "ATTITUDE":
            tilt = math.degrees(max(abs(m.roll), abs(m.pitch)))
            worst["tilt_deg"] = max(worst["tilt_deg"], tilt)
        elif m.get_type() == "LOCAL_POSITION_NED":
            worst["dxy_m"] = max(worst["dxy_m"], math.hypot(m.x - lp0.x, m.y - lp0.y))
            worst["dz_m"] = max(worst["dz_m"], abs(m.z - lp0.z))
        return False

    # heartbeats and the warnings' rate limit follow simulated time: judged over the
    # simulated span of the storm (a loaded machine's real-time world may lag the wall)
    sim0_ms = c.newest_ms
    for k in range(0, len(frames), 25):  # 3000 frames in 120 bursts over ~3 s
        for f in frames[k : k + 25]:
            c.conn.write(f)
        c.pump(sim_s=0.025, until=watch, wall_s=1.0)
    c.pump(sim_s=1.0, until=watch, wall_s=3.0)
    storm_s = (c.newest_ms - sim0_ms) / 1000.0
    assert storm_s > 2.0, f"the storm lasted only {storm_s:.2f} s of simulated time"

    assert sim.proc.poll() is None, sim.output()
    assert len(c.heartbeats) - n_hb >= math.floor(storm_s) - 1, "HEARTBEAT stopped"
    hb = c.heartbeat()
    assert hb.custom_mode == OFFBOARD and hb.base_mode & 128 and hb.system_status == 4
    assert worst["tilt_deg"] < 3.0 and worst["dxy_m"] < 0.3 and worst["dz_m"] < 0.3, worst
    warnings = [t for _, t in c.texts[n_texts:] if t.startswith("Setpoint rejected")]
    assert warnings, c.texts[n_texts:]
    assert len(warnings) <= storm_s + 2  # rate-limited: at most one per second
    # still answering
    c.mav.ping_send(777, 9, 0, 0)
    assert c.wait("PING", lambda p: p.seq == 9).time_usec == 777
    assert c.command(512, 148).result == 0
