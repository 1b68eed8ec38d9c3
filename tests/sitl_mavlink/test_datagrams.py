"""Outgoing datagrams: one per link per frame (split above 1400 bytes), frames in order;
``publish`` with a snapshot callable."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from typing import Any

import pytest

from sitl_sim.mavlink import PortPlan, TelemetrySnapshot, VehicleEndpoint
from sitl_sim.mavlink.endpoint import MAX_DATAGRAM_BYTES
from tests.sitl_mavlink import HOME, FakeFirmware, free_plan, hover_snapshot, mavlink2, raw_encoder

DT_S = 0.004


class RawClient:
    """A plain UDP socket on the API link's remote port: sees datagram boundaries."""

    def __init__(self, plan: PortPlan) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", plan.api_remote(0)))
        self.sock.settimeout(0.5)
        self.ep_addr = ("127.0.0.1", plan.api_local(0))
        self.enc = raw_encoder()

    def datagrams(self) -> list[bytes]:
        """Every datagram waiting (the endpoint sent them before we look)."""
        out = []
        self.sock.setblocking(False)
        try:
            while True:
                out.append(self.sock.recv(65535))
        except BlockingIOError:
            return out
        finally:
            self.sock.settimeout(0.5)

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.enc), self.ep_addr)


def parse(data: bytes) -> list[Any]:
    msgs = mavlink2.MAVLink(None).parse_buffer(data) or []
    assert all(m.get_type() != "BAD_DATA" for m in msgs)
    assert sum(len(m.get_msgbuf()) for m in msgs) == len(data)  # nothing but whole frames
    return msgs


@pytest.fixture
def setup() -> Iterator[tuple[VehicleEndpoint, RawClient]]:
    plan = free_plan(gcs_link=False)
    fw = FakeFirmware()
    ep = VehicleEndpoint(0, fw.persona, fw, HOME, ports=plan)
    client = RawClient(plan)
    try:
        yield ep, client
    finally:
        ep.close()
        client.sock.close()


def test_one_datagram_per_frame_in_due_order(setup: tuple[VehicleEndpoint, RawClient]) -> None:
    ep, client = setup
    link = ep.links[0]
    frames_with_data = 0
    seqs: list[int] = []
    for k in range(1, 501):  # 2 s
        now = k * DT_S
        sent = ep.publish(now, hover_snapshot(now))
        got = client.datagrams()
        if not sent:
            assert got == []
            continue
        frames_with_data += 1
        assert len(got) == 1, (now, sent, len(got))
        msgs = parse(got[0])
        assert len(msgs) == sent
        assert len({m.get_type() for m in msgs}) == sent  # each stream once per frame
        seqs += [m.get_seq() for m in msgs]
    assert frames_with_data >= 200  # ATTITUDE at 100 Hz alone
    assert seqs == [i % 256 for i in range(len(seqs))] and len(seqs) > 256
    assert link.tx_messages == len(seqs) == ep.counters["tx_messages"]


def test_statustext_of_a_frame_goes_first_in_its_datagram(
    setup: tuple[VehicleEndpoint, RawClient],
) -> None:
    ep, client = setup
    ep.publish(0.0, hover_snapshot(0.0))
    client.datagrams()
    ep.poll(DT_S)
    ep.send_statustext(4, "x" * 60, DT_S)  # two chunks, queued until publish
    assert client.datagrams() == []
    ep.publish(0.01, hover_snapshot(0.01))  # ATTITUDE is due
    got = client.datagrams()
    assert len(got) == 1
    names = [m.get_type() for m in parse(got[0])]
    assert names[:2] == ["STATUSTEXT", "STATUSTEXT"] and "ATTITUDE" in names[2:]


def test_param_burst_is_split_below_the_datagram_limit(
    setup: tuple[VehicleEndpoint, RawClient],
) -> None:
    ep, client = setup
    ep.publish(0.0, hover_snapshot(0.0))
    client.datagrams()
    client.send(mavlink2.MAVLink_param_request_list_message(1, 1))
    time.sleep(0.05)
    ep.poll(DT_S)
    ep.send_statustext(4, "y" * 400, DT_S)  # 9 chunks, then 36 PARAM_VALUEs
    sent = 9 + ep.publish(DT_S, hover_snapshot(DT_S))
    got = client.datagrams()
    assert len(got) >= 2 and all(len(d) <= MAX_DATAGRAM_BYTES for d in got)
    msgs = [m for d in got for m in parse(d)]
    assert len(msgs) == sent
    assert [m.get_seq() for m in msgs] == [(msgs[0].get_seq() + i) % 256 for i in range(sent)]
    index = [m.param_index for m in msgs if m.get_type() == "PARAM_VALUE"]
    assert index == list(range(len(index))) and len(index) == 36  # FakeParams: all in one frame
    assert sum(len(d) for d in got) > MAX_DATAGRAM_BYTES  # really needed splitting


def test_replies_go_out_at_the_end_of_poll(setup: tuple[VehicleEndpoint, RawClient]) -> None:
    ep, client = setup
    ep.publish(0.0, hover_snapshot(0.0))
    client.datagrams()
    for seq in range(3):
        client.send(mavlink2.MAVLink_ping_message(1000 + seq, seq, 0, 0))
    client.send(mavlink2.MAVLink_command_long_message(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0))
    time.sleep(0.05)
    ep.poll(DT_S)
    got = client.datagrams()
    assert len(got) == 1
    names = [m.get_type() for m in parse(got[0])]
    assert names == ["PING", "PING", "PING", "COMMAND_ACK", "AUTOPILOT_VERSION"]


class CountingSource:
    """A snapshot callable that counts its calls."""

    def __init__(self, snap: TelemetrySnapshot) -> None:
        self.snap = snap
        self.calls = 0

    def __call__(self) -> TelemetrySnapshot:
        self.calls += 1
        return self.snap


def test_publish_calls_a_snapshot_source_once_and_only_when_due(
    setup: tuple[VehicleEndpoint, RawClient],
) -> None:
    ep, _ = setup
    idle = busy = 0
    for k in range(250):
        now = k * DT_S
        src = CountingSource(hover_snapshot(now))
        sent = ep.publish(now, src)
        assert src.calls == (1 if sent else 0)
        idle += not sent
        busy += bool(sent)
    assert idle > 0 and busy > 0


def test_snapshot_source_and_plain_snapshot_send_the_same_bytes() -> None:
    out = []
    for as_callable in (False, True):
        plan = free_plan(gcs_link=False)
        fw = FakeFirmware()
        ep = VehicleEndpoint(0, fw.persona, fw, HOME, ports=plan)
        client = RawClient(plan)
        try:
            for k in range(300):
                now = k * DT_S
                snap = hover_snapshot(now)
                ep.publish(now, CountingSource(snap) if as_callable else snap)
            out.append(client.datagrams())
        finally:
            ep.close()
            client.sock.close()
    assert out[0] == out[1] and len(out[0]) > 100


def test_request_after_an_idle_frame_uses_the_held_source(
    setup: tuple[VehicleEndpoint, RawClient],
) -> None:
    ep, client = setup
    ep.publish(0.0, hover_snapshot(0.0))
    client.datagrams()
    moved = hover_snapshot(DT_S)
    moved.pos_ned_m[:] = (1.0, 2.0, -3.0)
    src = CountingSource(moved)
    assert ep.publish(DT_S, src) == 0  # nothing due 4 ms after t = 0
    assert src.calls == 0
    # REQUEST_MESSAGE LOCAL_POSITION_NED (32), answered from the state of that frame
    client.send(mavlink2.MAVLink_command_long_message(1, 1, 512, 0, 32, 0, 0, 0, 0, 0, 0))
    time.sleep(0.05)
    ep.poll(DT_S)
    msgs = [m for d in client.datagrams() for m in parse(d)]
    lp = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert src.calls == 1 and len(lp) == 1
    assert (lp[0].x, lp[0].y, lp[0].z) == (1.0, 2.0, -3.0)
