"""SwarmLink.publish with ``skip`` (far peers between boundaries) and held-back heartbeats."""

from __future__ import annotations

import time

from .conftest import free_port, make_sample, pump


def test_skipped_peers_get_nothing_the_others_everything(links) -> None:
    pa, pb, pc = free_port(), free_port(), free_port()
    a = links(pa, [pb, pc], sysid=1)
    b = links(pb, [pa, pc], sysid=2)
    c = links(pc, [pa, pb], sysid=3)
    b.publish(make_sample(2, 900))  # a learns b's address from its sample; c is not heard
    assert pump(a, lambda: a.latest(2) is not None)
    a.publish(make_sample(1, 1000))  # to every peer
    a.publish(make_sample(1, 1100), skip=frozenset({2}), heartbeat=False)
    a.publish(make_sample(1, 1200), skip=frozenset({2, 3}), heartbeat=False)
    assert pump(c, lambda: len(c.history(1)) == 3)  # 3 was never heard: sent to
    assert pump(b, lambda: len(b.history(1)) >= 1)
    time.sleep(0.1)
    b.poll()
    assert [s.stamp_ms for s in b.history(1)] == [1000]
    assert [s.stamp_ms for s in c.history(1)] == [1000, 1100, 1200]
    assert a.counters["tx_messages"] == 7 * 2 + 6 + 6  # (HEARTBEAT + 6) to both, 6 to c twice


def test_a_held_back_heartbeat_goes_with_the_next_publish_to_all(links) -> None:
    pa, pb = free_port(), free_port()
    a = links(pa, [pb], sysid=1)
    b = links(pb, [pa], sysid=2)
    a.publish(make_sample(1, 1000), heartbeat=False)  # due (the first), held back
    assert pump(b, lambda: b.counters["rx_samples"] == 1)
    assert b.counters["rx_messages"] == 6
    a.publish(make_sample(1, 1100))
    assert pump(b, lambda: b.counters["rx_samples"] == 2)
    assert b.counters["rx_messages"] == 6 + 7


def test_a_peer_that_moves_is_skipped_at_its_new_address(links) -> None:
    pa, pb, pb2 = free_port(), free_port(), free_port()
    a = links(pa, [pb, pb2], sysid=1)
    b = links(pb, [pa], sysid=2)
    b.publish(make_sample(2, 900))
    assert pump(a, lambda: a.latest(2) is not None)
    skip = frozenset({2})
    a.publish(make_sample(1, 1000), skip=skip)
    b.close()  # sysid 2 comes back on the other port (a restarted companion)
    b2 = links(pb2, [pa], sysid=2)
    b2.publish(make_sample(2, 1900))
    assert pump(a, lambda: a.latest(2).stamp_ms == 1900)
    a.publish(make_sample(1, 1100), skip=skip)  # the same set object: the cache is redone
    time.sleep(0.1)
    b2.poll()
    assert b2.counters["rx_samples"] == 0
