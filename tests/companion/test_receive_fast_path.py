"""PymavlinkLink's fast receive path against the frozen receive path it replaced
(and state_in_mission_frame against its frozen copy).

Random streams of valid and hostile datagrams (every message of the dialect with
random payloads, truncated and over-long payloads, NaN and infinite floats, MAVLink 1,
signed packets, unknown incompat flags, bad CRCs, other senders, unknown ids, garbage,
truncated tails, socket errors, COMMAND_ACKs, PARAM_VALUEs, ...) go through the new
link and through :class:`tests.companion.frozen_receive.FrozenLink` (the code at
7c72507, pymavlink decoding every message the telemetry reads), polled with the same
random ``stop()`` schedule. Both read one fake clock each (a counter for
``time.monotonic`` and one for ``time.time``), so at every ``stop()`` check (between
datagrams) the telemetry snapshots must be equal field for field, wall times included
(tests/companion/test_link_receive.py compares message by message), and at the end the
counters, parameters, sent bytes and tlog bytes (stamps included).
"""

from __future__ import annotations

import math
import os
import random
import struct
from collections import deque
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from companion.link import pymavlink_link as pl
from companion.link.profiles import PX4
from companion.link.telemetry import (
    WIRE_FIELDS,
    TelemetrySnapshot,
    VehicleState,
    state_in_mission_frame,
)
from companion.link.wire_layout import fields_reader
from tests.companion.frozen_receive import FrozenLink
from uavcore.geo import GeoPoint, NedFrame
from uavcore.mavlink_frames import x25_crc
from uavcore.rotation import euler_zyx_from_quat, quat_from_euler_zyx

SYSID = 3
_KNOWN = sorted(mav2.mavlink_map)
_TIME_OFFSETS = {
    i: w.time_boot_ms_offset for i, w in pl._LAYOUTS.items() if w.time_boot_ms_offset is not None
}
_ODD_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-40, 3e38, 0.3, -0.7)


class FakeClock:
    """Stands in for the ``time`` module of :mod:`companion.link.pymavlink_link`."""

    def __init__(self) -> None:
        self.mono_s = 5000.0
        self.wall_s = 1.7e9

    def monotonic(self) -> float:
        self.mono_s += 0.000125
        return self.mono_s

    def time(self) -> float:
        self.wall_s += 0.0000371
        return self.wall_s

    def sleep(self, s: float) -> None:
        pass


class FakeUdp:
    """The parts of pymavlink's ``mavudp`` the link uses, reading ``datagrams`` in turn:
    ``b""`` is an empty socket, None raises OSError."""

    def __init__(self, datagrams: list[bytes | None]) -> None:
        self.datagrams = deque(datagrams)
        self.mav = mav2.MAVLink(self, srcSystem=SYSID, srcComponent=191)
        self.mav.robust_parsing = True
        self.first_byte = True
        self.written: list[bytes] = []

    def recv(self, n: int | None = None) -> bytes:
        if not self.datagrams:
            return b""
        data = self.datagrams.popleft()
        if data is None:
            raise OSError("connection refused")
        return data

    def auto_mavlink_version(self, buf: bytes) -> None:
        self.first_byte = False

    def select(self, timeout_s: float) -> bool:
        return False

    def write(self, buf: bytes) -> None:
        self.written.append(bytes(buf))

    def close(self) -> None:
        pass


# --- packets ------------------------------------------------------------------------------


def _raw(
    msgid: int,
    payload: bytes,
    *,
    sysid: int = SYSID,
    compid: int = 1,
    seq: int = 0,
    v1: bool = False,
    incompat: int = 0,
    compat: int = 0,
    bad_crc: bool = False,
) -> bytes:
    """A packet with any header and payload; the CRC is right unless ``bad_crc``."""
    extra = mav2.mavlink_map[msgid].crc_extra if msgid in mav2.mavlink_map else msgid & 0xFF
    if v1:
        head = bytes((0xFE, len(payload), seq, sysid, compid, msgid & 0xFF))
    else:
        head = bytes((0xFD, len(payload), incompat, compat, seq, sysid, compid))
        head += msgid.to_bytes(3, "little")
    crc = x25_crc(head[1:] + payload + bytes((extra,))) ^ (0x0100 if bad_crc else 0)
    packet = head + payload + struct.pack("<H", crc)
    if incompat & 0x01:
        packet += bytes(range(13))  # a signature nobody checks on this link
    return packet


def _payload(rng: random.Random, msgid: int) -> bytes:
    """A random payload of message ``msgid``: full, truncated, over-long or empty,
    random bytes or odd floats."""
    size = mav2.mavlink_map[msgid].unpacker.size if msgid in mav2.mavlink_map else 20
    kind = rng.random()
    if kind < 0.15:
        length = rng.randrange(0, size + 1)  # truncated (MAVLink 2 trailing zeros cut)
    elif kind < 0.2:
        length = size + rng.randrange(1, 10)  # a newer dialect's extensions
    else:
        length = size
    length = min(length, 255)
    if rng.random() < 0.3 and length >= 4:
        floats = [rng.choice(_ODD_FLOATS) for _ in range(length // 4)]
        body = struct.pack(f"<{len(floats)}f", *floats)
        if rng.random() < 0.5:
            body = struct.pack("<I", rng.randrange(2**32)) + body[4:]
        return body + bytes(rng.randrange(256) for _ in range(length - len(body)))
    return bytes(rng.randrange(256) for _ in range(length))


def _packed(m: mav2.MAVLink, msg: Any) -> bytes:
    raw = bytes(msg.pack(m))
    m.seq = (m.seq + 1) % 256
    return raw


def _sitl_tick(m: mav2.MAVLink, t_ms: int, rng: random.Random) -> list[bytes]:
    """Telemetry of one 20 ms tick as the SITL streams it (valid values)."""
    yaw = rng.uniform(-3, 3)
    q = [float(x) for x in quat_from_euler_zyx(rng.uniform(-1, 1), rng.uniform(-1, 1), yaw)]
    out = [
        _packed(m, mav2.MAVLink_attitude_message(t_ms - 10, 0.1, -0.2, yaw, 0.0, 0.0, 0.0)),
        _packed(m, mav2.MAVLink_attitude_message(t_ms, 0.1, -0.2, yaw, 0.0, 0.0, 0.0)),
        _packed(m, mav2.MAVLink_attitude_quaternion_message(t_ms, *q, 0.1, 0, 0, [0.0] * 4)),
        _packed(
            m,
            mav2.MAVLink_global_position_int_message(
                t_ms,
                473977420 + rng.randint(-99999, 99999),
                85455940 + rng.randint(-99999, 99999),
                498000 + rng.randint(-9999, 9999),
                rng.randint(-5000, 20000),
                rng.randint(-999, 999),
                rng.randint(-999, 999),
                rng.randint(-999, 999),
                rng.choice([0, 1700, 65535]),
            ),
        ),
    ]
    if rng.random() < 0.6:
        out.append(
            _packed(m, mav2.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -3.0, 0, 0, 0))
        )
    if rng.random() < 0.2:
        out.append(_packed(m, mav2.MAVLink_timesync_message(0, t_ms * 1000)))
    if rng.random() < 0.1:
        out += [
            _packed(
                m,
                mav2.MAVLink_sys_status_message(
                    1, 1, rng.randrange(2**32), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
                ),
            ),
            _packed(m, mav2.MAVLink_extended_sys_state_message(0, rng.randrange(5))),
        ]
    if rng.random() < 0.03:
        out.append(_packed(m, mav2.MAVLink_heartbeat_message(2, 12, 129, 0x00060000, 4, 3)))
    return out


def _hostile(rng: random.Random, t_ms: int) -> bytes:
    """One odd packet (or garbage), mostly of our autopilot."""
    msgid = rng.choice(_KNOWN) if rng.random() < 0.8 else rng.choice([33, 31, 30, 1, 245, 0])
    kind = rng.randrange(12)
    payload = _payload(rng, msgid)
    seq = rng.randrange(256)
    if kind == 0:
        return _raw(msgid, payload, seq=seq, bad_crc=True)
    if kind == 1:
        return _raw(msgid, payload, seq=seq, incompat=rng.choice([1, 2, 3, 0x80]))
    if kind == 2:
        return _raw(msgid, payload, seq=seq, compat=rng.randrange(1, 256))
    if kind == 3:
        return _raw(msgid % 256, payload, seq=seq, v1=True, bad_crc=rng.random() < 0.2)
    if kind == 4:
        return _raw(msgid, payload, sysid=rng.choice([SYSID + 1, 255, 0]), seq=seq)
    if kind == 5:
        return _raw(msgid, payload, compid=rng.choice([0, 191, 2, 100]), seq=seq)
    if kind == 6:
        return _raw(rng.choice([0x123456, 3000, 77]), payload, seq=seq)  # unknown ids
    if kind == 7:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9)))  # garbage
    if kind == 8:
        return _raw(msgid, b"", seq=seq)
    if kind == 9 and msgid in _TIME_OFFSETS:  # cut inside or around time_boot_ms
        cut = _TIME_OFFSETS[msgid] + rng.randrange(-1, 6)
        return _raw(msgid, payload[: max(cut, 0)], seq=seq)
    return _raw(msgid, payload, seq=seq)  # a known message with random content


def _stream(seed: int, n: int = 250) -> list[bytes | None]:
    """The datagrams (and empty reads, and socket errors) of one random stream."""
    rng = random.Random(seed)
    m = mav2.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    datagrams: list[bytes | None] = []
    attitude_first = rng.random() < 0.5  # ATTITUDE decoded until a quaternion arrives
    for k in range(2, n + 2):
        t_ms = 20 * k + rng.randrange(-10, 5)
        if k < 20 and attitude_first:
            packets = [_packed(m, mav2.MAVLink_attitude_message(t_ms, 0.2, 0.1, 1.0, 0, 0, 0))]
        else:
            packets = _sitl_tick(m, t_ms, rng)
        for _ in range(rng.choice([0, 0, 0, 1, 1, 2, 4])):
            packets.insert(rng.randrange(len(packets) + 1), _hostile(rng, t_ms))
        if k == n // 3:
            packets.append(_packed(m, mav2.MAVLink_command_ack_message(400, 0, 0, 0, SYSID, 191)))
            packets.append(_packed(m, mav2.MAVLink_statustext_message(6, b"takeoff detected")))
            packets.append(
                _packed(m, mav2.MAVLink_param_value_message(b"MPC_XY_VEL_MAX", 12.0, 9, 300, 1))
            )
        data = b"".join(packets)
        roll = rng.random()
        if roll < 0.03:
            data = data[: rng.randrange(len(data))]  # a truncated tail (or nothing)
        elif roll < 0.05:
            datagrams.append(None)  # the socket raises
        if data:
            datagrams.append(data)
        if rng.random() < 0.8:
            datagrams.append(b"")  # the socket is empty for a while (poll returns)
    return datagrams


# --- the comparison -------------------------------------------------------------------------


def _drive(
    cls: type[pl.PymavlinkLink],
    datagrams: list[bytes | None],
    seed: int,
    tlog: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> tuple[list[Any], bytes, list[bytes]]:
    monkeypatch.setattr(pl, "time", FakeClock())
    link = cls("udpin:127.0.0.1:0", SYSID, PX4, tlog_path=tlog)
    conn = FakeUdp(datagrams)
    link._conn = conn
    link._tlog = tlog.open("wb")
    link._datagrams = True
    conn.mav.set_send_callback(link._on_send)
    ack = link.arm()
    rng = random.Random(seed)
    trace: list[Any] = []

    def state() -> tuple[Any, ...]:
        snap = link.telemetry()
        return (
            link.rx_messages,
            link.rx_errors,
            conn.mav.total_receive_errors,
            conn.mav.signing.sig_count,
            link.time_boot_ms(),
            repr(vars(snap)),  # repr: NaN fields compare equal
        )

    def stop() -> bool:
        trace.append(state())
        return rng.random() < 0.2

    while conn.datagrams or link._pending:
        trace.append(("poll", link.poll(0.0, stop if rng.random() < 0.9 else None)))
    trace.append(state())
    trace.append((ack.done(), ack.result() if ack.done() else None, dict(link._params)))
    link.close()
    return trace, tlog.read_bytes(), conn.written


@pytest.mark.parametrize("seed", range(8))
def test_fast_path_equals_frozen_path_on_random_hostile_streams(
    seed: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    datagrams = _stream(seed)
    old, old_tlog, old_sent = _drive(FrozenLink, datagrams, seed, tmp_path / "old", monkeypatch)
    new, new_tlog, new_sent = _drive(
        pl.PymavlinkLink, datagrams, seed, tmp_path / "new", monkeypatch
    )
    assert len(old) > 600  # compared at every stop() check, not just at the end
    for i, (a, b) in enumerate(zip(old, new, strict=False)):
        assert a == b, f"step {i}"
    assert len(old) == len(new)
    assert new_tlog == old_tlog and len(old_tlog) > 20_000
    assert new_sent == old_sent
    final = old[-2]
    assert final[0] > 1000 and final[2] > 10  # messages taken, packets rejected


def test_the_streams_reach_every_route(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The random streams exercise the fast decoders, the time-only route, the general
    path and ATTITUDE before and after ATTITUDE_QUATERNION."""
    calls: dict[str, int] = {"fast": 0, "general": 0}
    take_frame = pl.PymavlinkLink._take_frame
    read = pl.FieldsReader.read

    def counting_take_frame(self: Any, frame: Any, now: float) -> None:
        calls["general"] += 1
        take_frame(self, frame, now)

    def counting_read(self: Any, packet: bytes) -> tuple[Any, ...]:
        calls["fast"] += 1
        return read(self, packet)

    monkeypatch.setattr(pl.PymavlinkLink, "_take_frame", counting_take_frame)
    monkeypatch.setattr(pl.FieldsReader, "read", counting_read)
    for seed in (0, 1):
        _drive(pl.PymavlinkLink, _stream(seed), seed, tmp_path / f"t{seed}", monkeypatch)
    assert calls["fast"] > 500 and calls["general"] > 100


def test_fields_reader_matches_pymavlink_decode() -> None:
    """Every WIRE_FIELDS field, and every scalar field of every message, read from
    random full, truncated and over-long payloads as pymavlink's decode gives it."""
    rng = random.Random(5)
    parser = mav2.MAVLink(None)
    cases = [(name, fields) for name, fields in WIRE_FIELDS.items()]
    for msgid in _KNOWN:
        cls = mav2.mavlink_map[msgid]
        sample = parser.decode(bytearray(_raw(msgid, bytes(cls.unpacker.size))))
        scalar = [f for f in cls.fieldnames if type(getattr(sample, f)) in (int, float)]
        if scalar:
            cases.append((cls.msgname, tuple(rng.sample(scalar, min(len(scalar), 3)))))
    by_name = {mav2.mavlink_map[i].msgname: i for i in _KNOWN}
    for name, fields in cases:
        msgid = by_name[name]
        reader = fields_reader(mav2.mavlink_map[msgid], fields)
        for _ in range(12):
            packet = _raw(msgid, _payload(rng, msgid))
            msg = parser.decode(bytearray(packet))
            want = tuple(getattr(msg, f) for f in fields)
            got = reader.read(packet)
            assert repr(got) == repr(want), (name, fields)
            assert [type(x) for x in got] == [type(x) for x in want]


def test_fields_reader_refuses_arrays_and_strings() -> None:
    with pytest.raises(ValueError):
        fields_reader(mav2.MAVLink_attitude_target_message, ("q",))
    with pytest.raises(ValueError):
        fields_reader(mav2.MAVLink_statustext_message, ("text",))


def _frozen_state_in_mission_frame(snap: Any, frame: Any) -> VehicleState | None:
    """companion.link.telemetry.state_in_mission_frame at 7c72507."""
    if (
        snap.lat_deg is None
        or snap.lon_deg is None
        or snap.alt_amsl_m is None
        or snap.vel_ned_m_s is None
    ):
        return None
    pos = np.array(frame.ned(snap.lat_deg, snap.lon_deg, snap.alt_amsl_m), dtype=float)
    q = np.array(snap.q_frd_to_ned if snap.q_frd_to_ned is not None else (1.0, 0.0, 0.0, 0.0))
    return VehicleState(
        pos_ned_m=pos,
        vel_ned_m_s=np.array(snap.vel_ned_m_s, dtype=float),
        q_frd_to_ned=q,
        euler_rad=euler_zyx_from_quat(q),
        time_boot_ms=int(snap.position_time_boot_ms or 0),
    )


def test_state_in_mission_frame_equals_the_frozen_one() -> None:
    rng = random.Random(9)
    frame = NedFrame(GeoPoint(47.397742, 8.545594, 488.0))

    def maybe(value: Any) -> Any:
        return None if rng.random() < 0.1 else value

    for _ in range(2000):
        q = tuple(rng.choice([rng.gauss(0, 1), *_ODD_FLOATS]) for _ in range(4))
        snap = TelemetrySnapshot(
            lat_deg=maybe(47.3977 + rng.gauss(0, 0.01)),
            lon_deg=maybe(8.5456 + rng.gauss(0, 0.01)),
            alt_amsl_m=maybe(rng.uniform(400, 600)),
            vel_ned_m_s=maybe((rng.gauss(0, 3), rng.gauss(0, 3), rng.gauss(0, 1))),
            q_frd_to_ned=maybe(q),
            position_time_boot_ms=maybe(rng.randrange(2**32)),
        )
        want = _frozen_state_in_mission_frame(snap, frame)
        got = state_in_mission_frame(snap, frame)
        if want is None:
            assert got is None
            continue
        assert got is not None and type(got) is VehicleState
        assert vars(got).keys() == vars(want).keys()
        for name, value in vars(want).items():
            other = getattr(got, name)
            if isinstance(value, np.ndarray):
                assert other.dtype == value.dtype and other.shape == value.shape
                assert other.tobytes() == value.tobytes(), name
            else:
                assert type(other) is type(value) and other == value, name
        with pytest.raises(AttributeError):
            got.time_boot_ms = 1  # type: ignore[misc]  # still frozen
