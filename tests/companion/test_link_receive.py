"""PymavlinkLink's datagram receive path against pymavlink's recv_msg path, message by message.

Both paths get the same datagrams through a stand-in for pymavlink's ``mavudp`` (no
sockets): ``recv`` hands out the datagrams, ``recv_msg`` is ``mavudp.recv_msg``'s
parse of them. Before every message (``stop()``), the telemetry, counters and
parameters must be the same; afterwards the tlogs must hold the same frames.
"""

from __future__ import annotations

import dataclasses
import os
import random
from collections import deque
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from companion.link.profiles import PX4
from companion.link.pymavlink_link import PymavlinkLink
from companion.link.telemetry import TelemetrySnapshot
from companion.link.wire_layout import crc_ok, read_uint32, wire_layouts
from uavcore.mavlink_frames import split_frames
from uavcore.rotation import quat_from_euler_zyx

SYSID = 3


class FakeUdp:
    """The parts of pymavlink's ``mavudp`` the link uses, fed from a list of datagrams."""

    def __init__(self, datagrams: list[bytes]) -> None:
        self.datagrams = deque(datagrams)
        self.mav = mav2.MAVLink(self, srcSystem=SYSID, srcComponent=191)
        self.mav.robust_parsing = True
        self.first_byte = True
        self.written: list[bytes] = []

    def recv(self, n: int | None = None) -> bytes:
        return self.datagrams.popleft() if self.datagrams else b""

    def recv_msg(self) -> Any:
        return self.mav.parse_char(self.recv())  # as mavudp.recv_msg

    def auto_mavlink_version(self, buf: bytes) -> None:
        self.first_byte = False

    def select(self, timeout_s: float) -> bool:
        return False

    def write(self, buf: bytes) -> None:
        self.written.append(bytes(buf))

    def close(self) -> None:
        pass


def _packer(sysid: int = SYSID, compid: int = 1, signed: bool = False) -> mav2.MAVLink:
    m = mav2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if signed:
        m.signing.secret_key = bytes(32)
        m.signing.sign_outgoing = True
        m.signing.timestamp = 1000
    return m


def _pack(m: mav2.MAVLink, msg: Any, v1: bool = False) -> bytes:
    raw = bytes(msg.pack(m, force_mavlink1=v1))
    m.seq = (m.seq + 1) % 256
    return raw


def _tick_messages(m: mav2.MAVLink, t_ms: int, rng: random.Random) -> list[bytes]:
    """One tick of autopilot telemetry as the SITL streams it."""
    q = [float(x) for x in quat_from_euler_zyx(rng.uniform(-1, 1), rng.uniform(-1, 1), 1.0)]
    out = [
        _pack(m, mav2.MAVLink_attitude_message(t_ms, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0)),
        _pack(m, mav2.MAVLink_attitude_quaternion_message(t_ms, *q, 0, 0, 0)),
        _pack(m, mav2.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)),
        _pack(
            m,
            mav2.MAVLink_global_position_int_message(
                t_ms, 473977420 + rng.randint(-999, 999), 85455940, 498000, 10000, 12, -7, 3, 0
            ),
        ),
        _pack(m, mav2.MAVLink_attitude_target_message(t_ms + 1, 7, q, 0.0, 0.0, 0.0, 0.6)),
        _pack(m, mav2.MAVLink_servo_output_raw_message(t_ms * 1000, 0, *[1500] * 8)),
        _pack(m, mav2.MAVLink_timesync_message(0, t_ms * 1000)),
    ]
    if t_ms % 200 == 0:
        out += [
            _pack(m, mav2.MAVLink_heartbeat_message(2, 12, 129, 0x00060000, 4, 3)),
            _pack(m, mav2.MAVLink_sys_status_message(1, 1, 1 + t_ms, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)),
            _pack(m, mav2.MAVLink_extended_sys_state_message(0, 2)),
            _pack(m, mav2.MAVLink_system_time_message(1_700_000_000_000_000, t_ms + 5)),
            _pack(
                m,
                mav2.MAVLink_home_position_message(
                    473977420, 85455940, 488000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0
                ),
            ),
        ]
    return out


def _stream(per_packet: bool = False) -> list[bytes]:
    """Datagrams: several packets each, with every case the parser tells apart (or, with
    ``per_packet``, the same packets one per datagram: ``poll``'s ``stop`` is checked
    between datagrams, so a trace of it is then one per message)."""
    rng = random.Random(7)
    m = _packer()
    other_vehicle, our_own, signer = _packer(sysid=9), _packer(compid=191), _packer(signed=True)
    datagrams: list[bytes] = []
    for k in range(1, 121):
        t_ms = 20 * k
        packets = _tick_messages(m, t_ms, rng)
        if k % 7 == 0:
            packets.insert(2, b"\x00garbage\x11")
        if k % 11 == 0:  # a bad CRC on a decoded and on a skipped message
            for i in (1, 4):
                bad = bytearray(packets[i])
                bad[-1] ^= 0x5A
                packets[i] = bytes(bad)
        if k % 13 == 0:  # unknown incompat flags
            bad = bytearray(packets[0])
            bad[2] |= 0x04
            packets[0] = bytes(bad)
        if k % 5 == 0:
            packets.append(
                _pack(other_vehicle, mav2.MAVLink_attitude_message(9 * t_ms, 0, 0, 0, 0, 0, 0))
            )
            packets.append(_pack(our_own, mav2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)))
            packets.append(_pack(m, mav2.MAVLink_heartbeat_message(2, 12, 1, 65536, 3, 3), v1=True))
            packets.append(
                _pack(signer, mav2.MAVLink_local_position_ned_message(t_ms + 3, 0, 0, 0, 0, 0, 0))
            )
        if k % 17 == 0:  # all-zero payloads: truncated to one byte on the wire
            packets.append(
                _pack(m, mav2.MAVLink_local_position_ned_message(t_ms + 2, 0, 0, 0, 0, 0, 0))
            )
            packets.append(
                bytes([0xFD, 1, 0, 0, 0, SYSID, 1, 0x56, 0x34, 0x12, 1, 0, 0])
            )  # unknown id
        if k == 30:
            packets.append(_pack(m, mav2.MAVLink_statustext_message(6, b"takeoff detected")))
            packets.append(_pack(m, mav2.MAVLink_command_ack_message(400, 0, 0, 0, SYSID, 191)))
            packets.append(
                _pack(m, mav2.MAVLink_param_value_message(b"MPC_XY_VEL_MAX", 12.0, 9, 300, 1))
            )
        if k == 40:  # a lone ATTITUDE once ATTITUDE_QUATERNION arrives: only its time is read
            packets = [packets[0]]
        if per_packet:
            datagrams += packets
        else:
            datagrams.append(b"".join(packets))
    return datagrams


def _comparable(s: TelemetrySnapshot) -> TelemetrySnapshot:
    """The snapshot without its wall-clock fields (each path reads the clock itself)."""
    return dataclasses.replace(s, wall_rx_s=None, position_wall_s=None, heartbeat_wall_s=None)


def _run(datagrams: list[bytes], fast: bool, tlog: Path) -> tuple[list[Any], PymavlinkLink]:
    link = PymavlinkLink("udpin:127.0.0.1:0", SYSID, PX4, tlog_path=tlog)
    conn = FakeUdp(datagrams)
    link._conn = conn
    link._tlog = tlog.open("wb")
    link._datagrams = fast
    conn.mav.set_send_callback(link._on_send)
    ack = link.arm()
    trace: list[Any] = []

    def stop() -> bool:
        state = (link.rx_messages, _comparable(link.telemetry()), link.time_boot_ms())
        if not trace or trace[-1] != state:
            trace.append(state)
        return False

    link.poll(0.0, stop)
    assert link._telemetry.time_boot_ms == link.telemetry().time_boot_ms
    trace.append((ack.done(), ack.result() if ack.done() else None, dict(link._params)))
    link.close()
    return trace, link


def _tlog_frames(path: Path) -> list[bytes]:
    raw = path.read_bytes()
    out, i = [], 0
    while i < len(raw):
        split = split_frames(raw[i + 8 :])
        frame = split.frames[0].data
        out.append(frame)
        i += 8 + len(frame)
    return out


@pytest.mark.parametrize("per_packet", [False, True], ids=["datagrams", "one_per_packet"])
def test_datagram_path_matches_recv_msg_message_by_message(
    tmp_path: Path, per_packet: bool
) -> None:
    """One packet per datagram: the same telemetry after every message. Several: the
    same at the end (the datagram path checks ``stop`` only between datagrams)."""
    datagrams = _stream(per_packet)
    slow, slow_link = _run(datagrams, fast=False, tlog=tmp_path / "slow.tlog")
    fast, fast_link = _run(datagrams, fast=True, tlog=tmp_path / "fast.tlog")
    if per_packet:
        assert len(slow) > 600  # the comparison is per message, not just at the end
        assert fast == slow
    else:
        assert len(fast) > 110  # about one state per datagram (120)
        assert fast[-2:] == slow[-2:]
    assert fast_link.rx_messages == slow_link.rx_messages > 0
    assert _tlog_frames(tmp_path / "fast.tlog") == _tlog_frames(tmp_path / "slow.tlog")
    last = slow[-2][1]
    assert last.statustext_count == 1 and last.landed_state == 2 and last.has_home
    assert slow[-1][0] and slow[-1][2] == {"MPC_XY_VEL_MAX": (12.0, 9)}


def test_datagram_path_stops_between_datagrams_only() -> None:
    """A tick must see its whole frame: ``stop`` is not checked inside a datagram, so a
    tick due at the first message stamped at its time still gets the rest (PX4 sends
    ATTITUDE before ATTITUDE_QUATERNION and GLOBAL_POSITION_INT)."""
    datagrams = _stream()
    link = PymavlinkLink("udpin:127.0.0.1:0", SYSID, PX4)
    link._conn, link._datagrams = FakeUdp(datagrams), True
    seen: list[int] = []

    def due() -> bool:  # AutopilotTicker's test: stop at the first time >= 1000 ms
        t = link.time_boot_ms()
        seen.append(link.rx_messages)
        return t is not None and t >= 1000

    link.poll(0.0, due)
    snap = link.telemetry()
    assert (snap.time_boot_ms or 0) >= 1000 and snap.position_time_boot_ms == 1000
    # GLOBAL_POSITION_INT (and the quaternion) of the 1000 ms frame were taken too,
    # although its ATTITUDE came first; and the next datagram was not read
    assert link._pending == deque() and len(link._conn.datagrams) == len(datagrams) - 50
    assert len(seen) == 51  # once before each datagram read, and the last time


def test_bad_packets_are_counted_and_truncated_tails_dropped(tmp_path: Path) -> None:
    m = _packer()
    good = _pack(m, mav2.MAVLink_attitude_message(100, 0, 0, 0, 0, 0, 0))
    bad_crc = bytearray(_pack(m, mav2.MAVLink_attitude_message(200, 0, 0, 0, 0, 0, 0)))
    bad_crc[-2] ^= 1
    tail = _pack(m, mav2.MAVLink_attitude_message(300, 0, 0, 0, 0, 0, 0))[:-3]
    link = PymavlinkLink("udpin:127.0.0.1:0", SYSID, PX4)
    conn = FakeUdp([b"xx" + good + bytes(bad_crc) + tail, good[5:]])
    link._conn, link._datagrams = conn, True
    assert link.poll(0.0) == 4  # garbage run, good, bad CRC, the second datagram's garbage
    assert link.rx_messages == 1 and link.time_boot_ms() == 100
    assert conn.mav.total_receive_errors == 4  # garbage x2, bad CRC, truncated tail


def test_wire_layout_time_boot_ms_matches_pymavlink_decode() -> None:
    """Every message with a time_boot_ms: read from the bytes as decode reads it, also
    from MAVLink 2 payloads truncated into or before the field."""
    rng = random.Random(1)
    layouts = wire_layouts(mav2.mavlink_map)
    with_time = [i for i, w in layouts.items() if w.time_boot_ms_offset is not None]
    assert len(with_time) > 30
    parser = mav2.MAVLink(None)
    for msgid in with_time:
        msgtype = mav2.mavlink_map[msgid]
        size = msgtype.unpacker.size
        for length in sorted({size, max(1, size // 2), 1, 3, 6}):
            payload = bytes(rng.randrange(1, 256) for _ in range(length))
            header = bytes([0xFD, length, 0, 0, 0, 1, 1]) + msgid.to_bytes(3, "little")
            crc = mav2.x25crc(header[1:] + payload + bytes([layouts[msgid].crc_extra])).crc
            frame = header + payload + crc.to_bytes(2, "little")
            assert crc_ok(frame, layouts[msgid].crc_extra)
            offset = layouts[msgid].time_boot_ms_offset
            assert offset is not None
            msg = parser.decode(bytearray(frame))
            assert read_uint32(frame, offset) == msg.time_boot_ms, msgtype.msgname
    assert layouts[mav2.MAVLINK_MSG_ID_SYSTEM_TIME].time_boot_ms_offset == 8


@pytest.mark.parametrize("signed", [False, True])
def test_crc_ok_rejects_any_flipped_bit(signed: bool) -> None:
    frame = _pack(_packer(signed=signed), mav2.MAVLink_attitude_message(5, 1, 2, 3, 4, 5, 6))
    extra = mav2.MAVLink_attitude_message.crc_extra
    assert crc_ok(frame, extra)
    end = len(frame) - (13 if signed else 0)
    for i in range(1, end):
        flipped = bytearray(frame)
        flipped[i] ^= 0x10
        assert not crc_ok(bytes(flipped), extra), i
