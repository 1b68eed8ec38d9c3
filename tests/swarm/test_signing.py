"""Signed swarm links: unsigned, wrongly signed and replayed frames are dropped and counted."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.swarm.framing import Encoder
from uavcore.signing import FrameVerifier, Verdict, wall_timestamp

from .conftest import KEY, OTHER_KEY, free_port, make_sample, pump, settle
from .test_link import _publish_frames


def test_signed_links_exchange_samples(links) -> None:
    pa, pb = free_port(), free_port()
    a = links(pa, [pb], sysid=1, signing_key=KEY)
    b = links(pb, [pa], sysid=2, signing_key=KEY)
    for k in range(3):
        a.publish(make_sample(1, 1000 + 100 * k))
    assert pump(b, lambda: b.counters["rx_samples"] == 3)
    assert b.counters["rx_bad_signature"] == 0


def test_signed_link_rejects_unsigned_wrong_key_and_replay(links, fake_peers) -> None:
    pb, p_peer = free_port(), free_port()
    b = links(pb, [p_peer], sysid=2, signing_key=KEY)
    c = b.counters

    unsigned = fake_peers(p_peer, sysid=3)
    unsigned.send(_publish_frames(unsigned, 100), pb)
    settle(b)
    assert c["rx_samples"] == 0 and c["sig_unsigned"] == 5
    unsigned.close()

    wrong = fake_peers(p_peer, sysid=3, key=OTHER_KEY)
    wrong.send(_publish_frames(wrong, 200), pb)
    settle(b)
    assert c["rx_samples"] == 0 and c["sig_bad_signature"] == 5
    wrong.close()

    good = fake_peers(p_peer, sysid=3, key=KEY)
    frames = _publish_frames(good, 300)
    good.send(frames, pb)
    assert pump(b, lambda: c["rx_samples"] == 1)
    good.send(frames, pb)  # the same signed frames again
    settle(b)
    assert c["rx_samples"] == 1 and c["sig_replay"] == 5
    assert c["rx_bad_signature"] == 15 and c["rx_bad"] == 0
    good.send(_publish_frames(good, 400), pb)  # new timestamps: accepted
    assert pump(b, lambda: c["rx_samples"] == 2)


def test_outgoing_frames_are_signed_and_verify() -> None:
    enc = Encoder(5, 191, KEY)
    hb = mavlink2.MAVLink_heartbeat_message(18, 8, 1, 0, 4, 3)
    f1, f2 = enc.pack(hb), enc.pack(hb)
    assert f1[2] & 0x01 and f1[-13] == 0  # signed flag, link_id 0
    v = FrameVerifier(KEY)
    now = wall_timestamp()
    assert v.check(f1, 0, 5, 191, now) is Verdict.GOOD
    assert v.check(f2, 0, 5, 191, now) is Verdict.GOOD
    assert v.check(f1, 0, 5, 191, now) is Verdict.REPLAY
    assert FrameVerifier(OTHER_KEY).check(f1, 0, 5, 191, now) is Verdict.BAD_SIGNATURE
    assert FrameVerifier(KEY).check(f1, 0, 5, 191, now + 7_000_000) is Verdict.STALE
    assert FrameVerifier(None).check(f1, 0, 5, 191, now) is Verdict.OFF
    unsigned = Encoder(5, 191).pack(hb)
    assert FrameVerifier(KEY).check(unsigned, 0, 5, 191, now) is Verdict.UNSIGNED
    assert FrameVerifier(KEY, frozenset({0})).check(unsigned, 0, 5, 191, now).accepted
