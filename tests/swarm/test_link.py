"""Two SwarmLinks on loopback: samples, history, heartbeats, bad input, bind errors, tlog."""

from __future__ import annotations

import math
import struct
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.swarm.codes import pack_shape, pack_status
from companion.swarm.link import SwarmLink
from companion.swarm.wire import encode_position

from .conftest import FRAME, FakePeer, addr, free_port, make_sample, pump, settle


def test_two_links_exchange_samples(links) -> None:
    pa, pb = free_port(), free_port()
    a = links(pa, [pb], sysid=1)
    b = links(pb, [pa], sysid=2)
    sa = make_sample(1, 1000, spacing_m=15.0)
    sb = make_sample(2, 2000, pos_ned_m=np.array([-950.7, 1203.3, -120.0]), mission_t_s=-1.0)
    a.publish(sa)
    b.publish(sb)
    assert pump(b, lambda: b.latest(1) is not None)
    assert pump(a, lambda: a.latest(2) is not None)
    for got, sent in ((b.latest(1), sa), (a.latest(2), sb)):
        assert got is not None
        assert float(np.linalg.norm(got.pos_ned_m - sent.pos_ned_m)) < 0.02
        assert float(np.max(np.abs(got.vel_ned_m_s - sent.vel_ned_m_s))) <= 0.01
        assert got.stamp_ms == sent.stamp_ms and got.received_wall_s > 0.0
        for name in ("roll_rad", "pitch_rad", "yaw_rad", "yaw_rate_rad_s", "mission_t_s",
                     "spacing_m"):  # fmt: skip
            assert getattr(got, name) == pytest.approx(getattr(sent, name), abs=1e-6)
        for name in ("member", "slot", "phase", "decision", "shape_code", "shape_generation"):
            assert getattr(got, name) == getattr(sent, name)
        assert got.health == sent.health  # from the first publish's HEARTBEAT
    assert b.peer_ids() == [1] and a.peer_ids() == [2]
    assert b.counters["rx_samples"] == 1 and b.counters["rx_bad"] == 0
    assert a.counters["tx_messages"] == 7  # HEARTBEAT + the six
    age = b.age_s(1)
    assert age is not None and 0.0 <= age < 2.0


def test_publish_rate_and_history(links) -> None:
    pa, pb = free_port(), free_port()
    a = links(pa, [pb], sysid=1)
    b = links(pb, [pa], sysid=2, history=3)
    for k in range(5):
        a.publish(make_sample(1, 1000 + 100 * k, slot=k))
    assert pump(b, lambda: b.counters["rx_samples"] == 5)
    assert a.counters["tx_messages"] == 1 + 5 * 6  # one HEARTBEAT in the first second
    assert [s.stamp_ms for s in b.history(1)] == [1200, 1300, 1400]
    assert b.latest(1).slot == 4
    assert b.latest(1, before_stamp_ms=1400).stamp_ms == 1300
    assert b.latest(1, before_stamp_ms=1301).slot == 3
    assert b.latest(1, before_stamp_ms=1200) is None
    assert b.latest(7) is None


def test_heartbeat_fields(links, fake_peers) -> None:
    pa, pb = free_port(), free_port()
    a = links(pa, [pb], sysid=1)
    peer = fake_peers(pb)
    a.publish(make_sample(1, 1000, health=3, phase=6, slot=2, member=1, decision=1))
    parser = mavlink2.MAVLink(None)
    msgs = parser.parse_buffer(peer.recv())
    assert [m.get_type() for m in msgs] == [
        "HEARTBEAT", "ATTITUDE", "NAMED_VALUE_FLOAT", "NAMED_VALUE_FLOAT", "NAMED_VALUE_INT",
        "NAMED_VALUE_INT", "GLOBAL_POSITION_INT",
    ]  # fmt: skip
    hb = msgs[0]
    assert (hb.type, hb.autopilot, hb.base_mode, hb.system_status) == (18, 8, 1, 3)
    assert hb.custom_mode == pack_status(6, 2, 1, 1) == msgs[4].value
    assert {m.get_srcSystem() for m in msgs} == {1} and {m.get_srcComponent() for m in msgs} == {
        191
    }
    assert {m.time_boot_ms for m in msgs[1:]} == {1000}
    names = ("mission_t", "fm_spacing", "fm_status", "fm_shape")
    assert tuple(m.name for m in msgs[2:6]) == names
    assert msgs[0].get_msgbuf()[0] == 0xFD  # MAVLink 2


def _publish_frames(
    peer: FakePeer, stamp: int, *, roll: float = 0.0, lat_e7: int | None = None
) -> bytes:
    """The five frames of one publish from a fake peer, raw (values as given)."""
    g = encode_position(stamp, np.array([1.0, 2.0, -3.0]), np.zeros(3), 0.0, FRAME)
    return b"".join(
        [
            peer.pack(mavlink2.MAVLink_attitude_message(stamp, roll, 0.0, 0.5, 0.0, 0.0, 0.1)),
            peer.pack(mavlink2.MAVLink_named_value_float_message(stamp, b"mission_t", 3.0)),
            peer.pack(
                mavlink2.MAVLink_named_value_int_message(
                    stamp, b"fm_status", pack_status(7, 1, 2, 1)
                )
            ),
            peer.pack(
                mavlink2.MAVLink_named_value_int_message(stamp, b"fm_shape", pack_shape(0, 1))
            ),
            peer.pack(
                mavlink2.MAVLink_global_position_int_message(
                    stamp,
                    g.lat_e7 if lat_e7 is None else lat_e7,
                    g.lon_e7,
                    g.alt_mm,
                    g.relative_alt_mm,
                    0,
                    0,
                    0,
                    0,
                )
            ),
        ]
    )


def test_bad_input_is_counted_never_raised(links, fake_peers) -> None:
    pb, p_peer, p_stranger = free_port(), free_port(), free_port()
    b = links(pb, [p_peer], sysid=2)
    peer = fake_peers(p_peer, sysid=3)
    c = b.counters

    def sent(data: bytes, who: FakePeer = peer) -> None:
        who.send(data, pb)
        settle(b, 0.1)

    good = _publish_frames(peer, 100)
    sent(good)
    assert c["rx_samples"] == 1 and b.peer_ids() == [3]

    sent(b"\x00\x01garbage\xff" * 20)  # garbage bytes
    sent(bytes(range(256)))
    sent(b"\xfd\x09\x00")  # a header and nothing else
    sent(good[:-7])  # the GPI cut short
    assert c["rx_bad"] >= 4 and c["rx_samples"] == 1
    flipped = bytearray(_publish_frames(peer, 150))
    flipped[-5] ^= 0xFF  # bad CRC of the GPI
    sent(bytes(flipped))
    assert c["rx_samples"] == 1

    bad_before = c["rx_bad"]
    sent(_publish_frames(peer, 200, roll=math.nan))  # NaN field: no sample of that time
    assert c["rx_bad"] == bad_before + 1 and c["rx_incomplete"] == 1
    sent(_publish_frames(peer, 300, lat_e7=950_000_000))  # latitude 95 deg
    assert c["rx_bad"] == bad_before + 2
    assert b.latest(3).stamp_ms == 100

    peer.encoder.mav.srcSystem = 2  # a configured address claiming our own sysid
    sent(_publish_frames(peer, 400))
    assert c["rx_own_sysid"] == 5
    peer.encoder.mav.srcSystem = 0  # not a valid sender
    sent(_publish_frames(peer, 450))
    assert c["rx_bad"] == bad_before + 7
    peer.encoder.mav.srcSystem = 3

    stranger = fake_peers(p_stranger, sysid=4)  # not in peers
    sent(_publish_frames(stranger, 500), stranger)
    assert c["rx_unknown_sender"] == 5 and 4 not in b.peer_ids()

    sent(_publish_frames(peer, 600))  # still working
    assert c["rx_samples"] == 2 and b.latest(3).stamp_ms == 600


def test_open_errors_and_close(links) -> None:
    port = free_port()
    links(port, [], sysid=1)
    other = SwarmLink(addr(port), [], 2, FRAME)
    with pytest.raises(ConnectionError, match=rf"cannot bind 127\.0\.0\.1:{port}: address in use"):
        other.open()
    with pytest.raises(ConnectionError, match="cannot resolve"):
        SwarmLink(addr(free_port()), ["no.such.host.invalid:1"], 2, FRAME).open()
    other.close()
    other.close()  # idempotent
    assert other.poll() == 0
    with pytest.raises(ConnectionError, match="not open"):
        other.publish(make_sample(2))
    with pytest.raises(ValueError, match="sysid"):
        links(free_port(), [], sysid=1).publish(make_sample(2))


def test_tlog_has_every_frame(links, tmp_path: Path) -> None:
    pa, pb = free_port(), free_port()
    tlog = tmp_path / "swarm.tlog"
    a = links(pa, [pb], sysid=1, tlog_path=tlog)
    b = links(pb, [pa], sysid=2)
    a.publish(make_sample(0, 1000, member=1))  # sysid 0: "ours", sent as sysid 1
    b.publish(make_sample(2, 1000))
    assert pump(a, lambda: a.counters["rx_samples"] == 1)
    assert pump(b, lambda: b.latest(1) is not None)
    a.close()
    data = tlog.read_bytes()
    parser = mavlink2.MAVLink(None)
    n, i, times = 0, 0, []
    while i < len(data):
        times.append(struct.unpack(">Q", data[i : i + 8])[0])
        length = data[i + 9] + 12  # MAVLink 2 frame: header 10 + payload + CRC 2
        msg = parser.decode(bytearray(data[i + 8 : i + 8 + length]))
        assert msg.get_srcSystem() in (1, 2)
        i += 8 + length
        n += 1
    assert n == 14 and all(t > 1.6e15 for t in times)  # 7 sent, 7 received; Unix us


def test_sample_received_time_is_the_poll_time(links) -> None:
    pa, pb = free_port(), free_port()
    a = links(pa, [pb], sysid=1)
    b = links(pb, [pa], sysid=2)
    a.publish(replace(make_sample(1, 1000), received_wall_s=0.0))
    deadline = time.monotonic() + 2.0
    while b.poll(now_wall_s=1234.5) == 0 and time.monotonic() < deadline:
        time.sleep(0.002)  # bounded; wait() would poll with its own clock
    assert b.latest(1).received_wall_s == 1234.5
    assert b.age_s(1, now_wall_s=1236.0) == pytest.approx(1.5)
