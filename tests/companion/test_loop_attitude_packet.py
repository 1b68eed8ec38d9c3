"""SET_ATTITUDE_TARGET packed without pymavlink: the same bytes, sequence numbers and tlog."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np

from companion.link import pymavlink_link as pl
from companion.link.api import AttitudeCommand
from companion.link.attitude_packet import pack_attitude_target
from companion.link.profiles import PX4

MAVLink = pl.mavutil.mavlink.MAVLink


class _Capture:
    """A pymavlink "file" that keeps what is written."""

    def __init__(self) -> None:
        self.writes: list[bytes] = []

    def write(self, data: bytes) -> int:
        self.writes.append(bytes(data))
        return len(data)


class _Conn:
    """What PymavlinkLink needs of a connection to send: ``mav``, whose file is a capture."""

    def __init__(self, sysid: int) -> None:
        self.file = _Capture()
        self.mav = MAVLink(self.file, srcSystem=sysid, srcComponent=191)


def _link(tmp_path: Path, name: str, sysid: int = 3) -> tuple[pl.PymavlinkLink, _Conn]:
    link = pl.PymavlinkLink("udpout:127.0.0.1:9", sysid, PX4, tlog_path=tmp_path / name)
    conn = _Conn(sysid)
    conn.mav.set_send_callback(link._on_send)
    link._conn = conn
    link._tlog = (tmp_path / name).open("wb")
    return link, conn


def _tlog_frames(path: Path) -> list[bytes]:
    """The frames of a tlog written by the link (8-byte stamp, then one frame)."""
    data = path.read_bytes()
    frames, i = [], 0
    while i < len(data):
        i += 8
        n = data[i + 1] + 12 + (13 if data[i + 2] & 1 else 0)
        frames.append(data[i : i + n])
        i += n
    return frames


def _random_q(rng: np.random.Generator) -> list[float]:
    kind = rng.integers(4)
    if kind == 0:
        return [1.0, 0.0, 0.0, 0.0]
    if kind == 1:
        return [0.0, 0.0, 0.0, 0.0]  # payload of zeros after the stamp: cut by pymavlink
    q = rng.normal(size=4)
    return (q / np.linalg.norm(q)).tolist()


def test_packet_is_pymavlink_bytes_for_random_values_and_seq_wrap() -> None:
    rng = np.random.default_rng(82)
    cap = _Capture()
    mav = MAVLink(cap, srcSystem=1, srcComponent=191)
    for i in range(700):  # the sequence number wraps twice
        sysid, compid = int(rng.integers(1, 256)), int(rng.integers(0, 256))
        mav.srcSystem, mav.srcComponent = sysid, compid
        stamp = int(rng.choice([0, 1, 2**32 - 1, int(rng.integers(0, 2**32))]))
        target = (int(rng.integers(0, 256)), int(rng.integers(0, 256)))
        mask = int(rng.choice([0, 7, int(rng.integers(0, 256))]))
        q = _random_q(rng)
        rates = (0.0, 0.0, 0.0) if i % 3 else tuple(rng.normal(size=3).tolist())
        thrust = float(rng.choice([0.0, 1.0, float(rng.uniform())]))
        seq = mav.seq
        mav.set_attitude_target_send(stamp, *target, mask, q, *rates, thrust)
        got = pack_attitude_target(seq, sysid, compid, stamp, *target, mask, q, rates, thrust)
        assert got == cap.writes[-1], (i, seq)
    assert mav.seq == 700 % 256


def test_link_send_matches_pymavlink_send(tmp_path: Path) -> None:
    """send_attitude (packed here) interleaved with heartbeats, against pymavlink doing all."""
    fast, fast_conn = _link(tmp_path, "fast.tlog")
    ref, ref_conn = _link(tmp_path, "ref.tlog")
    rng = np.random.default_rng(3)
    for i in range(300):
        if i % 50 == 0:
            fast.send_heartbeat()
            ref.send_heartbeat()
        q = np.array(_random_q(rng)) if i % 7 else np.array([1.0, 0.0, 0.0, 0.0])
        thrust = float(rng.uniform()) if i % 5 else 0.0
        stamp = int(rng.integers(0, 2**33))  # wraps to 32 bits
        fast.send_attitude(AttitudeCommand(stamp, q, thrust))
        ref_conn.mav.set_attitude_target_send(
            stamp & 0xFFFFFFFF, 3, 1, 7, [float(x) for x in q], 0.0, 0.0, 0.0, thrust
        )
    assert fast_conn.file.writes == ref_conn.file.writes
    for attr in ("seq", "total_packets_sent", "total_bytes_sent"):
        assert getattr(fast_conn.mav, attr) == getattr(ref_conn.mav, attr), attr
    assert fast.tx_messages == ref.tx_messages == 306
    assert fast.setpoints_sent == 300
    fast.close()
    ref.close()
    assert _tlog_frames(tmp_path / "fast.tlog") == _tlog_frames(tmp_path / "ref.tlog")
    assert _tlog_frames(tmp_path / "fast.tlog") == fast_conn.file.writes


def test_signed_link_goes_through_pymavlink(tmp_path: Path) -> None:
    link, conn = _link(tmp_path, "signed.tlog")
    conn.mav.signing.secret_key = bytes(range(32))
    conn.mav.signing.sign_outgoing = True
    conn.mav.signing.link_id = 0
    conn.mav.signing.timestamp = 1
    link.send_attitude(AttitudeCommand(1234, np.array([1.0, 0.0, 0.0, 0.0]), 0.5))
    (packet,) = conn.file.writes
    assert packet[2] & 0x01 and len(packet) == 10 + packet[1] + 2 + 13  # signed
    rx = MAVLink(None)
    rx.signing.secret_key = bytes(range(32))
    msg = rx.decode(bytearray(packet))  # checks the CRC and the signature
    assert msg.get_type() == "SET_ATTITUDE_TARGET" and msg.thrust == 0.5
    link.close()
    assert _tlog_frames(tmp_path / "signed.tlog") == [packet]


def test_packet_float32_rounding_as_pymavlink() -> None:
    """Values that are not float32 round as pymavlink's struct packing rounds them."""
    cap = _Capture()
    mav = MAVLink(cap, srcSystem=1, srcComponent=191)
    q = [math.sqrt(0.5), 1e-40, -math.sqrt(0.5) * (1 + 1e-12), 1.0 / 3.0]
    mav.set_attitude_target_send(5, 1, 1, 7, q, 0.0, 0.0, 0.0, 0.1)
    got = pack_attitude_target(0, 1, 191, 5, 1, 1, 7, q, (0.0, 0.0, 0.0), 0.1)
    assert got == cap.writes[0]
    assert struct.unpack_from("<4f", got, 14)[3] == np.float32(1.0 / 3.0)
