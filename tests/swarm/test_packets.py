"""Raw state packets against pymavlink: layouts, CRC, packing, and the fast receive path.

The reference is pymavlink itself: its message classes for the layouts, its ``pack`` for
the bytes a publish must be, and its parser (the link's fallback path) for what a
datagram means. Random samples and hand-made bad datagrams go through both receive
paths of two otherwise identical links; samples and counters must be the same.
"""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.swarm.codes import pack_shape, pack_status
from companion.swarm.framing import Decoder, Encoder
from companion.swarm.link import SwarmLink
from companion.swarm.messages import heartbeat_payload, state_payloads
from companion.swarm.packets import (
    HEARTBEAT,
    STATE_SPECS,
    build_packet,
    state_fields,
)
from companion.swarm.sample import SwarmSample
from companion.swarm.wire import encode_position
from uavcore.geo import NedFrame

from .conftest import FRAME, KEY, OTHER_KEY, make_sample

PYMAVLINK_CLASSES = {
    0: mavlink2.MAVLink_heartbeat_message,
    30: mavlink2.MAVLink_attitude_message,
    33: mavlink2.MAVLink_global_position_int_message,
    251: mavlink2.MAVLink_named_value_float_message,
    252: mavlink2.MAVLink_named_value_int_message,
}
PEER = ("127.0.0.1", 40002)
STRANGER = ("127.0.0.1", 40009)
FAR_TIMESTAMP = 1 << 47
"""A signing timestamp far beyond the wall clock, so two encoders sign alike [10 us]."""


def reference_messages(s: SwarmSample, frame: NedFrame, heartbeat: bool) -> list[Any]:
    """A publish as pymavlink message objects: the link's builders before the raw path."""
    stamp = int(s.stamp_ms)
    status = pack_status(s.phase, s.slot, s.member, s.decision)
    g = encode_position(stamp, s.pos_ned_m, s.vel_ned_m_s, s.yaw_rad, frame)
    out = [
        mavlink2.MAVLink_attitude_message(
            stamp, s.roll_rad, s.pitch_rad, s.yaw_rad, 0.0, 0.0, s.yaw_rate_rad_s
        ),
        mavlink2.MAVLink_named_value_float_message(stamp, b"mission_t", s.mission_t_s),
        mavlink2.MAVLink_named_value_float_message(stamp, b"fm_spacing", s.spacing_m),
        mavlink2.MAVLink_named_value_int_message(stamp, b"fm_status", status),
        mavlink2.MAVLink_named_value_int_message(
            stamp, b"fm_shape", pack_shape(s.shape_code, s.shape_generation)
        ),
        mavlink2.MAVLink_global_position_int_message(
            g.time_boot_ms, g.lat_e7, g.lon_e7, g.alt_mm, g.relative_alt_mm,
            g.vx_cm_s, g.vy_cm_s, g.vz_cm_s, g.hdg_cdeg,
        ),
    ]  # fmt: skip
    if heartbeat:
        out.insert(0, mavlink2.MAVLink_heartbeat_message(18, 8, 1, status, s.health, 3))
    return out


def random_sample(rng: random.Random, sysid: int, stamp_ms: int) -> SwarmSample:
    """A valid sample with every field random; zeros are common (they are cut on the wire)."""

    def maybe_zero(v: float) -> float:
        return 0.0 if rng.random() < 0.2 else v

    return SwarmSample(
        sysid=sysid,
        stamp_ms=stamp_ms,
        pos_ned_m=np.array([maybe_zero(rng.uniform(-5e3, 5e3)) for _ in range(3)]),
        vel_ned_m_s=np.array([maybe_zero(rng.uniform(-60.0, 60.0)) for _ in range(3)]),
        roll_rad=maybe_zero(rng.uniform(-1.0, 1.0)),
        pitch_rad=maybe_zero(rng.uniform(-1.0, 1.0)),
        yaw_rad=maybe_zero(rng.uniform(-math.pi, math.pi)),
        yaw_rate_rad_s=maybe_zero(rng.uniform(-3.0, 3.0)),
        member=rng.randrange(256),
        slot=rng.choice((0, rng.randrange(256))),
        phase=rng.randrange(256),
        decision=rng.randrange(128),
        shape_code=rng.randrange(7),
        shape_generation=rng.choice((0, rng.randrange(65536))),
        mission_t_s=rng.choice((-1.0, 0.0, rng.uniform(0.0, 3000.0))),
        health=rng.randrange(9),
        spacing_m=rng.choice((0.0, rng.uniform(0.0, 1000.0))),
    )


def test_layouts_are_pymavlinks() -> None:
    for msgid, spec in STATE_SPECS.items():
        cls = PYMAVLINK_CLASSES[msgid]
        assert (spec.msgid, spec.name, spec.crc_extra) == (cls.id, cls.msgname, cls.crc_extra)
        assert spec.payload.format == cls.unpacker.format
        assert list(spec.field_names) == cls.ordered_fieldnames


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_publish_bytes_are_pymavlinks(key: bytes | None) -> None:
    """A publish packed from raw payloads is byte for byte what pymavlink packs."""
    rng = random.Random(2)
    ours, ref = Encoder(7, 191, key), Encoder(7, 191, key)
    if key is not None:  # both sign from the same timestamp, far ahead of the wall clock
        ours.advance(FAR_TIMESTAMP)
        ref.advance(FAR_TIMESTAMP)
    for k in range(300):  # > 256: the sequence number wraps
        s = random_sample(rng, 7, 100 * k)
        hb = k % 10 == 0
        payloads = state_payloads(s, FRAME)
        if hb:
            payloads.insert(0, (HEARTBEAT, heartbeat_payload(s)))
        got = [ours.pack_payload(spec, p) for spec, p in payloads]
        want = [ref.pack(m) for m in reference_messages(s, FRAME, hb)]
        assert got == want
        if k % 7 == 0:  # a reply packed by pymavlink in between shares seq and timestamp
            ack = mavlink2.MAVLink_command_ack_message(31010, 0, 0, 0, 3, 190)
            assert ours.pack(ack) == ref.pack(ack)
    assert ours.mav.seq == ref.mav.seq


def test_all_zero_payload_keeps_one_byte() -> None:
    p = build_packet(HEARTBEAT, bytes(9), 0, 1, 191)
    assert p == Encoder(1, 191).pack(mavlink2.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0))
    assert p[1] == 1 and len(p) == 10 + 1 + 2


def test_fields_are_pymavlinks() -> None:
    """state_fields of every packet of random publishes: pymavlink's values, padded
    truncated payloads included; MAVLink 1, bad CRCs and other messages are not ours."""
    rng = random.Random(3)
    enc = Encoder(4, 191)
    parser = mavlink2.MAVLink(None)
    for k in range(200):
        msgs = reference_messages(random_sample(rng, 4, 100 * k), FRAME, heartbeat=True)
        for m in msgs:
            frame = enc.pack(m)
            decoded = parser.decode(bytearray(frame))
            want = tuple(getattr(decoded, n) for n in STATE_SPECS[m.id].field_names)
            got = state_fields(frame, m.id, frame[2])
            assert got == want and all(type(a) is type(b) for a, b in zip(got, want, strict=True))
            bad = bytearray(frame)
            bad[-1] ^= 0x01
            assert state_fields(bytes(bad), m.id, frame[2]) is None
    v1 = mavlink2.MAVLink(None, 4, 191)
    attitude = mavlink2.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.4)
    assert state_fields(attitude.pack(v1, force_mavlink1=True), 30, 0) is None
    ack = enc.pack(mavlink2.MAVLink_command_ack_message(31010, 0, 0, 0, 3, 190))
    assert state_fields(ack, 77, 0) is None
    weird = bytearray(enc.pack(attitude))
    weird[2] = 0x02  # an incompat flag we do not know
    assert state_fields(bytes(weird), 30, 0x02) is None
    named = mavlink2.MAVLink_named_value_int_message(5, b"fm_st\xffus\x00x", 3)
    frame = enc.pack(named)
    want = parser.decode(bytearray(frame)).name
    assert state_fields(frame, 252, 0) == (5, 3, want) and want == "fm_st\ufffdus"


def test_a_publish_takes_the_fast_path_and_pymavlink_reads_it() -> None:
    enc = Encoder(2, 191, KEY)
    s = make_sample(2, 1000)
    data = b"".join(
        enc.pack_payload(spec, p)
        for spec, p in [(HEARTBEAT, heartbeat_payload(s)), *state_payloads(s, FRAME)]
    )
    dec = Decoder(KEY)
    fast = dec._decode_states(data, enc.timestamp())
    assert fast is not None and len(fast.frames) == 7 and not fast.rejected
    assert [r.msgid for r in fast.frames] == [0, 30, 251, 251, 252, 252, 33]
    msgs = mavlink2.MAVLink(None).parse_buffer(data)
    assert [m.get_type() for m in msgs][-1] == "GLOBAL_POSITION_INT" and len(msgs) == 7
    for cut in (data[:-3], b"\x00" + data, data + b"\x00"):
        assert dec._decode_states(cut, enc.timestamp()) is None  # the pymavlink path's
    ack = enc.pack(mavlink2.MAVLink_command_ack_message(31010, 0, 0, 0, 3, 190))
    assert dec._decode_states(data + ack, enc.timestamp()) is None


# --- both receive paths, side by side ----------------------------------------------------


def _pair(key: bytes | None) -> tuple[SwarmLink, SwarmLink]:
    """Two links (sysid 1, peer PEER) that are never opened: the fast one (whole publishes
    in one go, other state datagrams split), and one that always takes the pymavlink path."""
    fast = SwarmLink("127.0.0.1:1", [], 1, FRAME, signing_key=key)
    ref = SwarmLink("127.0.0.1:1", [], 1, FRAME, signing_key=key)
    for link in (fast, ref):
        link._peer_set = frozenset({PEER})
    ref._decoder._decode_states = lambda data, now_timestamp: None  # type: ignore[method-assign]
    ref._parse_publish = lambda data: None  # nor the whole-publish path
    return fast, ref


def _same(fast: SwarmLink, ref: SwarmLink) -> None:
    assert fast.counters == ref.counters
    assert fast.peer_ids() == ref.peer_ids()
    for sysid in ref.peer_ids():
        for a, b in zip(fast.history(sysid), ref.history(sysid), strict=True):
            assert vars(a).keys() == vars(b).keys()
            for name, va in vars(a).items():
                vb = getattr(b, name)
                if isinstance(va, np.ndarray):
                    assert np.array_equal(va, vb)  # bitwise, not approximately
                else:
                    assert va == vb and type(va) is type(vb), name


def _feed(fast: SwarmLink, ref: SwarmLink, data: bytes, addr: tuple[str, int] = PEER) -> None:
    assert fast._on_datagram(data, addr, 5.0) == ref._on_datagram(data, addr, 5.0)
    _same(fast, ref)


def _raw(enc: Encoder, msgs: list[Any]) -> bytes:
    return b"".join(enc.pack(m) for m in msgs)


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_random_publishes_give_the_same_samples(key: bytes | None) -> None:
    rng = random.Random(4 if key is None else 5)
    fast, ref = _pair(key)
    senders = {sysid: Encoder(sysid, 191, key) for sysid in (2, 3, 4)}
    for k in range(150):
        sysid = rng.choice((2, 3, 4))
        s = random_sample(rng, sysid, 1000 + 100 * k)
        payloads = state_payloads(s, FRAME)
        if rng.random() < 0.2:
            payloads.insert(0, (HEARTBEAT, heartbeat_payload(s)))
        enc = senders[sysid]
        _feed(fast, ref, b"".join(enc.pack_payload(spec, p) for spec, p in payloads))
    assert fast.counters["rx_samples"] == 150 and fast.counters["rx_bad"] == 0


@pytest.mark.parametrize("key", [None, KEY], ids=["unsigned", "signed"])
def test_every_rejection_is_the_same(key: bytes | None) -> None:
    fast, ref = _pair(key)
    peer = Encoder(3, 191, key)
    stamp = [1000]

    def publish(**change: Any) -> list[Any]:
        stamp[0] += 100
        return reference_messages(make_sample(3, stamp[0], **change), FRAME, heartbeat=True)

    _feed(fast, ref, _raw(peer, publish()))
    att = publish()
    att[1] = mavlink2.MAVLink_attitude_message(stamp[0], math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
    _feed(fast, ref, _raw(peer, att))  # NaN: no sample of that time
    far = publish()
    g = far[-1]
    far[-1] = mavlink2.MAVLink_global_position_int_message(
        g.time_boot_ms, 950_000_000, g.lon, g.alt, g.relative_alt, 0, 0, 0, 0
    )
    _feed(fast, ref, _raw(peer, far))  # latitude 95 deg
    odd = publish()
    odd[2] = mavlink2.MAVLink_named_value_float_message(stamp[0], b"mission_x", 1.0)
    odd[4] = mavlink2.MAVLink_named_value_int_message(stamp[0], b"fm_status", -5)
    odd[0] = mavlink2.MAVLink_heartbeat_message(18, 8, 1, 0, 9, 3)  # system_status 9
    _feed(fast, ref, _raw(peer, odd))
    for sysid, compid in ((1, 191), (0, 191), (3, 190)):  # own sysid, sysid 0, other comp
        _feed(fast, ref, _raw(Encoder(sysid, compid, key), publish()))
    _feed(fast, ref, _raw(peer, publish()), STRANGER)  # not one of the peers
    good = _raw(peer, publish())
    _feed(fast, ref, good)
    _feed(fast, ref, good)  # the same frames again: replays when signed
    _feed(fast, ref, _raw(Encoder(3, 191, None), publish()))  # unsigned
    _feed(fast, ref, _raw(Encoder(3, 191, OTHER_KEY), publish()))  # other key
    flipped = bytearray(_raw(peer, publish()))
    flipped[-20] ^= 0xFF  # in the GLOBAL_POSITION_INT: bad CRC
    _feed(fast, ref, bytes(flipped))
    _feed(fast, ref, good[:-5])  # cut
    _feed(fast, ref, b"\x00\x01garbage" + _raw(peer, publish()))
    cmd = mavlink2.MAVLink_command_long_message(9, 191, 31010, 0, 1.0, 0, 0, 0, 0, 0, 0)
    _feed(fast, ref, _raw(peer, [*publish(), cmd]))  # a command (for sysid 9) in a publish
    _feed(fast, ref, _raw(peer, publish()))  # still working
    c = fast.counters
    assert c["rx_own_sysid"] and c["rx_unknown_sender"] and c["rx_ignored"] and c["rx_bad"]
    assert c["rx_incomplete"] and c["rx_other_target"] == 1
    if key is not None:
        assert c["sig_replay"] and c["sig_unsigned"] and c["sig_bad_signature"]
    last = fast.latest(3)
    assert last is not None and last.stamp_ms == stamp[0]
