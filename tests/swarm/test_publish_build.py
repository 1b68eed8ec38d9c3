"""The publish path's builders against frozen copies of the old ones (7c72507).

``state_payloads`` (and the ``encode_position``, ``pack_status``, ``pack_shape`` it
used), and the per-frame ``Encoder.pack_payload`` loop the link ran: the new code must
give the same bytes, or raise the same error, for random valid and hostile input.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import random
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from companion.swarm.codes import (
    FmShape,
    FmStatus,
    pack_shape,
    pack_status,
    unpack_shape,
    unpack_status,
)
from companion.swarm.framing import Encoder
from companion.swarm.link import SwarmLink
from companion.swarm.messages import (
    _NAME_FM_SHAPE,
    _NAME_FM_SPACING,
    _NAME_FM_STATUS,
    _NAME_MISSION_T,
    heartbeat_payload,
    state_payloads,
)
from companion.swarm.packets import (
    ATTITUDE,
    GLOBAL_POSITION_INT,
    HEARTBEAT,
    NAMED_VALUE_FLOAT,
    NAMED_VALUE_INT,
    STATE_SPECS,
    MessageSpec,
)
from companion.swarm.sample import SwarmSample
from companion.swarm.tlog import TlogFile
from companion.swarm.wire import encode_position, position_fields

from .conftest import FRAME, KEY
from .test_packets import FAR_TIMESTAMP, random_sample


def _old_check(name: str, value: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= hi:
        raise ValueError(f"{name} must be an integer 0..{hi}, got {value!r}")


def old_pack_status(phase: int, slot: int, member: int, decision: int) -> int:
    _old_check("phase", phase, 255)
    _old_check("slot", slot, 255)
    _old_check("member", member, 255)
    _old_check("decision", decision, 127)
    return phase | slot << 8 | member << 16 | decision << 24


def old_pack_shape(shape_code: int, generation: int) -> int:
    _old_check("shape_code", shape_code, 255)
    _old_check("generation", generation, 65535)
    return shape_code | generation << 8


def old_state_payloads(s: SwarmSample, frame: Any) -> list[tuple[MessageSpec, bytes]]:
    stamp = int(s.stamp_ms)
    status = old_pack_status(s.phase, s.slot, s.member, s.decision)
    g = encode_position(stamp, s.pos_ned_m, s.vel_ned_m_s, s.yaw_rad, frame)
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
            nvi(stamp, old_pack_shape(s.shape_code, s.shape_generation), _NAME_FM_SHAPE),
        ),
        (
            GLOBAL_POSITION_INT,
            GLOBAL_POSITION_INT.payload.pack(
                g.time_boot_ms, g.lat_e7, g.lon_e7, g.alt_mm, g.relative_alt_mm,
                g.vx_cm_s, g.vy_cm_s, g.vz_cm_s, g.hdg_cdeg,
            ),
        ),
    ]  # fmt: skip


def old_unpack_status(value: int) -> FmStatus:
    _old_check("fm_status", value, (127 << 24) | 0xFFFFFF)
    return FmStatus(value & 0xFF, (value >> 8) & 0xFF, (value >> 16) & 0xFF, value >> 24)


def old_unpack_shape(value: int) -> FmShape:
    _old_check("fm_shape", value, (65535 << 8) | 0xFF)
    return FmShape(value & 0xFF, value >> 8)


def _outcome(f: Any, *args: Any) -> Any:
    try:
        return ("ok", f(*args))
    except Exception as exc:
        return ("raised", type(exc), str(exc))


class _Code(enum.IntEnum):
    SEVEN = 7


ODD_CODES = (-1, 0, 1, 127, 128, 255, 256, 65535, 65536, True, False, np.int64(3),
             np.uint8(9), _Code.SEVEN, 2.0, None)  # fmt: skip


def test_status_and_shape_codes_are_the_old_ones() -> None:
    rng = random.Random(31)
    for _ in range(20000):
        args = [rng.choice((rng.randrange(256), rng.choice(ODD_CODES))) for _ in range(4)]
        assert _outcome(pack_status, *args) == _outcome(old_pack_status, *args)
        assert _outcome(pack_shape, *args[:2]) == _outcome(old_pack_shape, *args[:2])
        g = rng.choice((rng.randrange(65536), rng.choice(ODD_CODES)))
        assert _outcome(pack_shape, args[0], g) == _outcome(old_pack_shape, args[0], g)
        v = rng.choice((
            rng.randint(-(2**31), 2**31 - 1),
            rng.randrange(2**24),
            rng.choice((0, 2**24 - 1, 2**24, 2**31 - 1, 2**31, -1, 0x7F000000)),
            rng.choice(ODD_CODES),
        ))  # fmt: skip
        for new, old in ((unpack_status, old_unpack_status), (unpack_shape, old_unpack_shape)):
            got, want = _outcome(new, v), _outcome(old, v)
            assert got == want
            if got[0] == "ok":
                assert all(type(a) is type(b) for a, b in zip(got[1], want[1], strict=True))


def _encoded(stamp: int, pos: list[float], vel: list[float], yaw: float) -> tuple[Any, ...]:
    return dataclasses.astuple(encode_position(stamp, np.array(pos), np.array(vel), yaw, FRAME))


def test_position_fields_are_encode_positions() -> None:
    rng = random.Random(32)
    big = (1e4, 1e5, 3e6, 2.2e6, 1e12)
    speeds = (327.67, -327.675, 327.68, -327.68, 0.0)
    yaws = (0.0, -0.0, math.pi, -math.pi, 1e-12, -1e-12)
    for _ in range(5000):
        pos = [rng.choice((rng.uniform(-5e3, 5e3), rng.choice(big) * rng.choice((1, -1)), 0.0))
               for _ in range(3)]  # fmt: skip
        vel = [rng.choice((rng.uniform(-60, 60), rng.uniform(-330, 330), *speeds))
               for _ in range(3)]  # fmt: skip
        yaw = rng.choice((rng.uniform(-7, 7), *yaws))
        stamp = rng.randrange(2**32)
        want = _outcome(_encoded, stamp, pos, vel, yaw)
        assert _outcome(position_fields, stamp, pos, vel, yaw, FRAME) == want


def test_state_payloads_are_the_old_ones() -> None:
    rng = random.Random(33)
    n_ok = 0
    for k in range(3000):
        s = random_sample(rng, rng.randrange(1, 256), rng.randrange(2**32))
        if k % 3 == 0:  # far, fast, or odd fields a sample accepts
            change = rng.choice((
                {"pos_ned_m": np.array([rng.uniform(-1e5, 1e5) / 1.8 for _ in range(3)])},
                {"vel_ned_m_s": np.array([rng.uniform(-300, 300) for _ in range(3)])},
                {"phase": np.int64(5)},
                {"member": np.uint8(3)},
                {"shape_generation": np.int32(7)},
                {"pos_ned_m": np.array([0.0, 0.0, -2.2e4])},
            ))  # fmt: skip
            s = dataclasses.replace(s, **change)
        got = _outcome(state_payloads, s, FRAME)
        assert got == _outcome(old_state_payloads, s, FRAME)
        n_ok += got[0] == "ok"
    assert 1000 < n_ok < 3000


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_pack_payloads_is_the_pack_payload_loop(key: bytes | None) -> None:
    rng = random.Random(34)
    new, old = Encoder(9, 191, key), Encoder(9, 191, key)
    if key is not None:
        new.advance(FAR_TIMESTAMP)
        old.advance(FAR_TIMESTAMP)
    specs = list(STATE_SPECS.values())
    for k in range(600):  # seq wraps
        payloads = []
        for _ in range(rng.randint(1, 8)):
            spec = rng.choice(specs)
            n = spec.payload.size
            raw = bytes(rng.choice((0, rng.randrange(256))) for _ in range(n))
            payloads.append((spec, rng.choice((raw, bytes(n), raw[:-1] + b"\x00"))))
        if k % 2:
            s = random_sample(rng, 9, 100 * k)
            payloads = [(HEARTBEAT, heartbeat_payload(s)), *state_payloads(s, FRAME)]
        got = new.pack_payloads(payloads)
        want = [old.pack_payload(spec, p) for spec, p in payloads]
        assert got == want  # signed: both sign from FAR_TIMESTAMP on, ahead of the wall clock
        assert new.mav.seq == old.mav.seq


def old_send(link: SwarmLink, frames: list[bytes], addresses: Any) -> None:
    """SwarmLink._send at 7c72507."""
    sock = link._require_socket()
    datagram = b"".join(frames)
    for addr in addresses:
        try:
            sock.sendto(datagram, addr)
        except OSError:
            link.counters["tx_errors"] += 1
            continue
        link.counters["tx_messages"] += len(frames)
    if link._tlog is not None:
        for f in frames:
            link._tlog.write(f)


class _Socket:
    """Records what is sent; refuses the addresses in ``refused``."""

    def __init__(self, refused: set[Any]) -> None:
        self.refused = refused
        self.sent: list[tuple[bytes, Any]] = []

    def sendto(self, data: bytes, addr: Any) -> int:
        if addr in self.refused:
            raise OSError("refused")
        self.sent.append((data, addr))
        return len(data)


def test_send_is_the_old_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from companion.swarm import tlog as tlog_module

    monkeypatch.setattr(tlog_module, "time", SimpleNamespace(time=lambda: 99.25))
    rng = random.Random(35)
    links = []
    for name in ("new", "old"):
        link = SwarmLink("127.0.0.1:1", [], 2, FRAME)
        link._sock = _Socket({("h", 3), ("h", 5)})  # type: ignore[assignment]
        link._tlog = TlogFile(tmp_path / f"{name}.tlog")
        links.append(link)
    new, old = links
    for _ in range(300):
        frames = [bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
                  for _ in range(rng.randint(1, 7))]  # fmt: skip
        addresses = [("h", rng.randrange(8)) for _ in range(rng.randint(0, 6))]
        new._send(frames, addresses)
        old_send(old, frames, tuple(addresses))
        assert new.counters == old.counters
        assert new._sock.sent == old._sock.sent  # type: ignore[union-attr]
    for link in links:
        link._tlog.close()  # type: ignore[union-attr]
    assert new.counters["tx_errors"] > 0 and new.counters["tx_messages"] > 0
    assert (tmp_path / "new.tlog").read_bytes() == (tmp_path / "old.tlog").read_bytes()
