"""uavcore.mavlink_frames: header-only splitting, checked against pymavlink's own parser."""

from __future__ import annotations

import os
import random

os.environ.setdefault("MAVLINK20", "1")

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav2

from uavcore.mavlink_frames import (
    IFLAG_SIGNED,
    Frame,
    crc_field,
    frame_of,
    split_frames,
    unsigned_crc_ok,
    v2_packets,
    x25_crc,
)

KEY = bytes(range(32))


def _mav(sysid: int = 1, compid: int = 1, signed: bool = False) -> mav2.MAVLink:
    m = mav2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if signed:
        m.signing.secret_key = KEY
        m.signing.sign_outgoing = True
        m.signing.link_id = 3
        m.signing.timestamp = 1_000_000
    return m


def _heartbeat(m: mav2.MAVLink, v1: bool = False) -> bytes:
    msg = mav2.MAVLink_heartbeat_message(2, 12, 129, 393216, 4, 3)
    return bytes(msg.pack(m, force_mavlink1=v1))


def _attitude(m: mav2.MAVLink, t_ms: int = 1234) -> bytes:
    return bytes(mav2.MAVLink_attitude_message(t_ms, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0).pack(m))


def _gpi(m: mav2.MAVLink) -> bytes:
    msg = mav2.MAVLink_global_position_int_message(5, 473977420, 85455940, 488000, 0, 1, 2, 3, 0)
    return bytes(msg.pack(m))


def test_several_packets_in_one_datagram() -> None:
    m = _mav(sysid=7, compid=1)
    packets = []
    for pack in (_heartbeat, _attitude, _gpi):
        packets.append(pack(m))
        m.seq += 1  # as MAVLink.send does
    split = split_frames(b"".join(packets))
    assert [f.data for f in split.frames] == packets
    assert [f.msgid for f in split.frames] == [0, 30, 33]
    assert [f.seq for f in split.frames] == [0, 1, 2]
    assert all(f.sysid == 7 and f.compid == 1 for f in split.frames)
    assert all(f.version == 2 and not f.signed for f in split.frames)
    assert (split.garbage_bytes, split.garbage_runs, split.rest) == (0, 0, len(b"".join(packets)))


def test_mavlink1_and_2_mixed() -> None:
    m = _mav(sysid=3, compid=191)
    v1, v2 = _heartbeat(m, v1=True), _attitude(m)
    split = split_frames(v1 + v2 + v1)
    assert [(f.version, f.msgid, f.incompat_flags) for f in split.frames] == [
        (1, 0, 0),
        (2, 30, 0),
        (1, 0, 0),
    ]
    assert split.frames[0].data == v1 and split.frames[1].data == v2
    assert split.frames[0].sysid == 3 and split.frames[0].compid == 191


def test_signed_packet_includes_its_signature() -> None:
    m = _mav(signed=True)
    signed = _attitude(m)
    plain = _gpi(_mav())
    split = split_frames(signed + plain)
    assert [f.data for f in split.frames] == [signed, plain]
    first = split.frames[0]
    assert first.signed and first.incompat_flags & IFLAG_SIGNED
    assert first.data[-13] == 3  # link id: the 13-byte trailer is in the frame
    assert not split.frames[1].signed


def test_24_bit_msgid() -> None:
    m = _mav()
    ext = bytes(mav2.MAVLink_extended_sys_state_message(0, 2).pack(m))  # 245
    aoa = bytes(mav2.MAVLink_aoa_ssa_message(1, 0.1, 0.2).pack(m))  # 11020
    made_up = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0x56, 0x34, 0x12, 0, 0, 0])  # 0x123456
    split = split_frames(ext + aoa + made_up)
    assert [f.msgid for f in split.frames] == [245, 11020, 0x123456]


def test_garbage_around_and_between_packets_is_skipped_and_counted() -> None:
    m = _mav()
    a, b = _attitude(m), _gpi(m)
    split = split_frames(b"\x00\x01\x02" + a + b"xyz\x10" + b + b"\x55")
    assert [f.data for f in split.frames] == [a, b]
    assert (split.garbage_bytes, split.garbage_runs) == (3 + 4 + 1, 3)
    assert split.rest == len(b"\x00\x01\x02" + a + b"xyz\x10" + b + b"\x55")


def test_truncated_trailing_packet_is_left_for_the_caller() -> None:
    m = _mav()
    a, b = _attitude(m), _gpi(m)
    for cut in (1, 2, 3, 9, 10, len(b) - 1):
        split = split_frames(a + b[:cut])
        assert [f.data for f in split.frames] == [a]
        assert split.rest == len(a)
        assert split.garbage_bytes == 0
    signed = _attitude(_mav(signed=True))
    split = split_frames(signed[:-1])
    assert split.frames == [] and split.rest == 0


def test_zero_length_inputs() -> None:
    assert split_frames(b"") == ([], 0, 0, 0)
    # a MAVLink 2 packet whose payload is all zeros is truncated to 1 byte on the wire
    m = _mav()
    zero = bytes(mav2.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(m))
    assert zero[1] == 1
    split = split_frames(zero)
    assert split.frames[0].data == zero and split.frames[0].msgid == 30
    # a hand-made packet with no payload at all (len 0): header and CRC only
    empty = bytes([0xFD, 0, 0, 0, 9, 1, 1, 30, 0, 0, 0xAB, 0xCD])
    split = split_frames(empty)
    assert split.frames == [Frame(30, 1, 1, 0, 9, empty)]


def test_bytearray_and_memoryview_inputs_give_bytes_frames() -> None:
    a = _attitude(_mav())
    for data in (bytearray(a), memoryview(a)):
        frames = split_frames(data).frames
        assert frames[0].data == a and isinstance(frames[0].data, bytes)


# --- equivalence with pymavlink's robust parser on arbitrary input ----------------------


def _pymavlink_view(data: bytes) -> tuple[list[bytes], int, int]:
    """(packets consumed, bad-prefix runs, bytes left) as pymavlink's parser sees ``data``."""
    parser = mav2.MAVLink(None)
    parser.robust_parsing = True
    packets: list[bytes] = []
    runs = 0
    msg = parser.parse_char(data)
    while msg is not None:
        if msg.get_type() == "BAD_DATA" and msg.reason == "Bad prefix":
            runs += 1
        elif msg.get_type() == "BAD_DATA":
            packets.append(bytes(msg.data))  # CRC or flags failure: consumed as a packet
        else:
            packets.append(bytes(msg.get_msgbuf()))
        msg = parser.parse_char(b"")
    return packets, runs, parser.buf_len()


_good = st.sampled_from(
    [
        _heartbeat(_mav()),
        _heartbeat(_mav(), v1=True),
        _attitude(_mav()),
        _gpi(_mav(sysid=4)),
        _attitude(_mav(signed=True)),
    ]
)
_noise = st.binary(max_size=12)
_corrupt = st.tuples(_good, st.integers(0, 400), st.integers(0, 255)).map(
    lambda t: t[0][: t[1] % len(t[0])] + bytes([t[2]]) + t[0][t[1] % len(t[0]) + 1 :]
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(_good, _noise, _corrupt), max_size=8))
def test_same_split_as_pymavlink(parts: list[bytes]) -> None:
    data = b"".join(parts)
    split = split_frames(data)
    packets, runs, left = _pymavlink_view(data)
    assert [f.data for f in split.frames] == packets
    assert split.garbage_runs == runs
    assert len(data) - split.rest == left


def test_x25_crc_is_pymavlinks() -> None:
    rng = random.Random(1)
    for n in [0, 1, 2, 255, *(rng.randrange(300) for _ in range(300))]:
        data = rng.randbytes(n)
        assert x25_crc(data) == mav2.x25crc(data).crc


# --- the fast first look at a datagram, one packet's header, the unsigned CRC check ------


@settings(max_examples=400, deadline=None)
@given(st.lists(st.one_of(_good, _good, _noise, _corrupt), max_size=8), st.integers(0, 30))
def test_v2_packets_is_split_frames_of_clean_buffers(parts: list[bytes], cut: int) -> None:
    """v2_packets gives split_frames' packets when the buffer is nothing but complete
    MAVLink 2 packets, and None for everything else (also with a tail cut off)."""
    for data in (b"".join(parts), b"".join(parts)[: max(0, len(b"".join(parts)) - cut)]):
        split = split_frames(data)
        clean = (
            bool(split.frames)
            and split.garbage_bytes == 0
            and split.rest == len(data)
            and all(f.version == 2 for f in split.frames)
        )
        got = v2_packets(data)
        if clean:
            assert got == [f.data for f in split.frames]
        else:
            assert got is None


def test_v2_packets_of_plain_and_signed_packets() -> None:
    m, signer = _mav(), _mav(signed=True)
    packets = [_attitude(m), _attitude(signer), _gpi(m), _heartbeat(m)]
    assert v2_packets(b"".join(packets)) == packets
    assert v2_packets(b"") is None
    assert v2_packets(_heartbeat(m, v1=True)) is None
    assert v2_packets(b"".join(packets) + b"\xfd\x05") is None  # a short tail
    assert v2_packets(b"".join(packets)[:-1]) is None


def test_frame_of_is_split_frames_frame() -> None:
    rng = random.Random(3)
    for _ in range(200):
        m = _mav(sysid=rng.randrange(256), compid=rng.randrange(256), signed=rng.random() < 0.3)
        m.seq = rng.randrange(256)
        packet = rng.choice([_attitude, _gpi, _heartbeat])(m)
        assert frame_of(packet) == split_frames(packet).frames[0]
        v1 = _heartbeat(m, v1=True)
        assert frame_of(v1) == split_frames(v1).frames[0]
    made_up = bytes([0xFD, 1, 0, 0, 7, 1, 1, 0x56, 0x34, 0x12, 0, 0, 0])  # msgid 0x123456
    assert frame_of(made_up) == split_frames(made_up).frames[0] == (0x123456, 1, 1, 0, 7, made_up)


def test_unsigned_crc_ok_matches_x25_crc_on_random_packets() -> None:
    rng = random.Random(4)
    for _ in range(3000):
        extra = rng.randrange(256)
        body = rng.randbytes(rng.randrange(5, 270))
        crc = x25_crc(body[1:] + bytes((extra,)))
        if rng.random() < 0.5:
            crc ^= 1 << rng.randrange(16)
        packet = body + crc.to_bytes(2, "little")
        assert unsigned_crc_ok(packet, extra) == (x25_crc(body[1:] + bytes((extra,))) == crc)
    good = _attitude(_mav())
    assert unsigned_crc_ok(good, mav2.MAVLink_attitude_message.crc_extra)
    for i in range(1, len(good)):
        bad = bytearray(good)
        bad[i] ^= 0x04
        assert not unsigned_crc_ok(bytes(bad), mav2.MAVLink_attitude_message.crc_extra), i


def test_crc_field_is_the_packed_x25_crc() -> None:
    rng = random.Random(6)
    for n in [1, 2, 11, *(rng.randrange(1, 300) for _ in range(500))]:
        unsigned = rng.randbytes(n)
        extra = rng.randrange(256)
        want = x25_crc(unsigned[1:] + bytes((extra,))).to_bytes(2, "little")
        assert crc_field(unsigned, extra) == want
