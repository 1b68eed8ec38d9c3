"""Stream rates in simulated time: defaults, SET_MESSAGE_INTERVAL, ArduPilot requests."""

from __future__ import annotations

import itertools

import pytest

from sitl_sim.firmware.api import AttitudeTargetIn, Persona
from sitl_sim.mavlink.streams import (
    PX4_GCS_SITL_RATES_HZ,
    PX4_ONBOARD_RATES_HZ,
    StreamSchedule,
)
from tests.sitl_mavlink import FakeFirmware, Harness, counts_by_type, mavlink2

NAMES = {
    mid: mavlink2.mavlink_map[mid].msgname
    for mid in set(PX4_ONBOARD_RATES_HZ) | set(PX4_GCS_SITL_RATES_HZ)
}


def assert_rates(counts, rates_hz, seconds: float) -> None:
    for mid, rate in rates_hz.items():
        expected = rate * seconds
        got = counts.get(NAMES[mid], 0)
        assert abs(got - expected) <= max(0.2 * expected, 1.0), (NAMES[mid], got, expected)


# --- pure scheduler ------------------------------------------------------------------


def test_schedule_exact_rates_and_no_bursts() -> None:
    s = StreamSchedule({30: 100.0, 0: 1.0, 147: 0.5})
    counts = {30: 0, 0: 0, 147: 0}
    t = 0.0
    for _ in range(2500):  # 10 s at 250 Hz
        for m in s.due(t):
            counts[m] += 1
        t += 0.004
    assert counts == {30: 1000, 0: 10, 147: 5}
    # a slow caller gets at most one message per call, not a burst
    s2 = StreamSchedule({30: 100.0})
    assert s2.due(0.0) == [30]
    assert s2.due(5.0) == [30] and s2.due(5.001) == []


def test_schedule_set_interval_default_off() -> None:
    s = StreamSchedule({30: 100.0})
    s.set_interval_s(30, 0.5)
    assert s.interval_us(30) == 500000
    s.set_interval_s(30, None)
    assert s.interval_us(30) == 10000
    s.set_interval_s(30, 0.0)
    assert s.interval_us(30) == -1 and s.due(1.0) == []
    s.set_interval_s(31, None)  # no default: stays off
    assert s.interval_us(31) == -1


# --- over UDP ------------------------------------------------------------------------


@pytest.mark.sitl
def test_px4_default_rates_api_and_gcs() -> None:
    h = Harness(gcs_client=True)
    try:
        # ATTITUDE_TARGET streams only once there is a target, as PX4's does
        h.fw.accepted_target = AttitudeTargetIn(0, 7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)
        api: list = []
        gcs: list = []
        for _ in range(2000):  # 4 simulated s at 500 Hz
            h.tick(0.002)
            api += h.drain()
            gcs += h.drain(h.gcs)
        assert_rates(counts_by_type(api), PX4_ONBOARD_RATES_HZ, 4.0)
        assert_rates(counts_by_type(gcs), PX4_GCS_SITL_RATES_HZ, 4.0)
        att = [m for m in api if m.get_type() == "ATTITUDE"]
        assert all(b.time_boot_ms > a.time_boot_ms for a, b in itertools.pairwise(att))
    finally:
        h.close()


@pytest.mark.sitl
def test_set_message_interval_changes_rate() -> None:
    h = Harness()
    try:
        h.hello()
        acks = h.command(511, 30, 50_000)  # ATTITUDE at 20 Hz
        assert [a.result for a in acks] == [0]
        n = counts_by_type(h.run(3.0))["ATTITUDE"]
        assert 48 <= n <= 72
        assert [a.result for a in h.command(511, 30, -1)] == [0]
        assert counts_by_type(h.run(1.0))["ATTITUDE"] == 0
        assert [a.result for a in h.command(511, 30, 0)] == [0]
        assert 80 <= counts_by_type(h.run(1.0))["ATTITUDE"] <= 120
        assert [a.result for a in h.command(511, 12345, 1000)] == [3]  # UNSUPPORTED
        assert [a.result for a in h.command(511, 30, -5)] == [2]  # DENIED
    finally:
        h.close()


@pytest.mark.sitl
def test_ardupilot_heartbeat_only_until_requested() -> None:
    fw = FakeFirmware(persona=Persona.ARDUPILOT, by_default=False)
    h = Harness(fw)
    try:
        got = counts_by_type(h.run(3.0))
        assert set(got) == {"HEARTBEAT"} and 2 <= got["HEARTBEAT"] <= 4
        h.client.mav.heartbeat_send(6, 8, 0, 0, 0)
        h.client.mav.request_data_stream_send(1, 1, 0, 10, 1)  # ALL at 10 Hz
        got = counts_by_type(h.run(2.0))
        for name in ("ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "VFR_HUD"):
            assert 16 <= got[name] <= 24, (name, got)
        h.client.mav.request_data_stream_send(1, 1, 10, 0, 0)  # stop EXTRA1
        got = counts_by_type(h.run(1.0))
        assert got["ATTITUDE"] == 0 and got["GLOBAL_POSITION_INT"] >= 8
    finally:
        h.close()


@pytest.mark.sitl
def test_ardupilot_streams_by_default_and_px4_ignores_data_stream() -> None:
    h = Harness(FakeFirmware(persona=Persona.ARDUPILOT, by_default=True))
    try:
        got = counts_by_type(h.run(1.0))
        hb = next(m for m in h.run(1.0) if m.get_type() == "HEARTBEAT")
        assert hb.autopilot == 3 and got["ATTITUDE"] >= 80
    finally:
        h.close()
    h = Harness()
    try:
        h.hello()
        h.client.mav.request_data_stream_send(1, 1, 0, 1, 0)
        got = counts_by_type(h.run(1.0))
        assert got["ATTITUDE"] >= 80 and h.ep.counters["ignored"] == 1
    finally:
        h.close()


# --- the scheduler against a frozen copy of its first version -------------------------
class _ReferenceSchedule(StreamSchedule):
    """``StreamSchedule`` with ``due`` as it was before it touched only the due streams."""

    def due(self, now_s: float) -> list[int]:
        eps = 1e-9
        if now_s < self._last_now_s - eps:
            for m in self._next_s:
                self._next_s[m] = -1.0
            self._earliest_s = -1.0
        self._last_now_s = now_s
        if now_s + eps < self._earliest_s:
            return []
        out: list[int] = []
        earliest = float("inf")
        nxt = self._next_s
        for m, iv in self._interval_s.items():
            t = nxt[m]
            if t < 0.0:
                t = now_s
            if now_s + eps >= t:
                out.append(m)
                t += iv
                if t <= now_s + eps:
                    t = now_s + iv
            nxt[m] = t
            earliest = min(earliest, t)
        self._earliest_s = earliest
        return out


@pytest.mark.parametrize("seed", range(6))
def test_due_matches_the_reference_under_random_changes(seed: int) -> None:
    """Same ids, order and due times: rate changes, disables, resets, jumps back in time."""
    import random

    rng = random.Random(seed)
    new, old = StreamSchedule(PX4_ONBOARD_RATES_HZ), _ReferenceSchedule(PX4_ONBOARD_RATES_HZ)
    ids = [*PX4_ONBOARD_RATES_HZ, mavlink2.MAVLINK_MSG_ID_VFR_HUD]
    now = 0.0
    for _ in range(6000):
        r = rng.random()
        if r < 0.02:
            mid, hz = rng.choice(ids), rng.choice([0.0, 0.5, 4.0, 50.0, 250.0, 2000.0])
            new.set_rate_hz(mid, hz)
            old.set_rate_hz(mid, hz)
        elif r < 0.03:
            mid = rng.choice(ids)
            new.set_interval_s(mid, None)
            old.set_interval_s(mid, None)
        elif r < 0.032:
            new.reset_to(PX4_GCS_SITL_RATES_HZ)
            old.reset_to(PX4_GCS_SITL_RATES_HZ)
        if r > 0.998:
            now = max(0.0, now - rng.uniform(0.0, 5.0))  # restart: time goes back
        elif r > 0.99:
            now += rng.uniform(0.0, 3.0)  # a jump forward
        else:
            now = round(now + rng.choice([0.004, 0.004, 0.02, 0.001, 0.0]), 9)
        assert new.due(now) == old.due(now), now
        assert new._next_s == old._next_s and new._earliest_s == old._earliest_s
