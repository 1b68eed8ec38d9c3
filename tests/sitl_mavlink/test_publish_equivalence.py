"""The telemetry output path gives the bytes of the code it replaced, exactly.

- ``framing.frame_parts`` + ``frame_of_parts`` against ``FrameEncoder`` (itself checked
  against pymavlink in ``test_framing``), for random payloads, every seq;
- ``TelemetryFrames.parts`` (the per-message packers) against
  ``FrameEncoder.frame_args(*TelemetryEncoder.build_args(msgid))``, which
  ``test_build_equivalence`` checks against the frozen reference encoder, for random
  and hostile states: same bytes, and raising exactly where it raises;
- ``VehicleEndpoint.publish`` against ``frozen_publish`` (the publish loop as it was:
  ``build_args`` then ``_send_built`` and ``_queue`` per message), two endpoints driven
  alike (random rates, time steps and jumps back, snapshots, statustexts, flushes,
  both links, both personas): the same datagrams, tlog, counters and return values;
- ``StreamSchedule.due`` against ``FrozenSchedule`` (the scheduler before its early
  return was moved up).
"""

from __future__ import annotations

import math
import socket
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sitl_sim.firmware.api import AttitudeTargetIn, Persona
from sitl_sim.mavlink import framing
from sitl_sim.mavlink.counters import Count
from sitl_sim.mavlink.endpoint import VehicleEndpoint, log
from sitl_sim.mavlink.framing import FrameEncoder, frame_of_parts, frame_parts
from sitl_sim.mavlink.streams import STREAMABLE, StreamSchedule
from sitl_sim.mavlink.telemetry import TelemetryEncoder, TelemetrySnapshot
from sitl_sim.mavlink.telemetry_frames import TelemetryFrames
from tests.sitl_mavlink import HOME, FakeFirmware, free_plan, mavlink2
from tests.sitl_mavlink.test_build_equivalence import (
    IDS,
    _firmware,
    _outcome,
    _snapshot,
    _value,
)
from uavcore.geo import GeoPoint

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # hostile values


# --- frame parts ---------------------------------------------------------------------------


def test_frame_parts_give_the_frame_encoders_bytes() -> None:
    rng = np.random.default_rng(5)
    classes = [mavlink2.mavlink_map[m] for m in sorted(STREAMABLE)]
    classes += [mavlink2.MAVLink_statustext_message, mavlink2.MAVLink_param_value_message]
    for cls in classes:
        lay = framing.layout(cls)
        for _ in range(60):
            size = lay.payload.size
            raw = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
            cut = int(rng.integers(0, size + 1))  # trailing zeros (all of them, sometimes)
            raw[cut:] = bytes(size - cut)
            sysid, compid = int(rng.integers(1, 256)), int(rng.integers(0, 256))
            parts = frame_parts(lay, bytes(raw), sysid, compid)
            enc = FrameEncoder(sysid, compid)
            for seq in range(256):
                assert frame_of_parts(parts, seq) == enc._frame(lay, bytes(raw), seq), (
                    cls.msgname,
                    seq,
                )


# --- telemetry frames vs build_args --------------------------------------------------------


@pytest.mark.parametrize("persona", [Persona.PX4, Persona.ARDUPILOT])
@pytest.mark.parametrize("p_hostile", [0.0, 0.3])
def test_telemetry_frames_match_build_args_bit_for_bit(persona: Persona, p_hostile: float) -> None:
    rng = np.random.default_rng(29 + int(persona == Persona.PX4) + int(p_hostile * 10))
    framer = FrameEncoder(7, 1)
    compared = raised = 0
    for frame in range(500):
        home = GeoPoint(float(rng.uniform(-89, 89)), float(rng.uniform(-179, 179)), 500.0)
        if frame % 50 == 0:
            home = GeoPoint(*HOME)
        fw = _firmware(rng, persona, p_hostile)
        old = TelemetryEncoder(7, persona, fw, home)  # type: ignore[arg-type]
        new = TelemetryEncoder(7, persona, fw, home)  # type: ignore[arg-type]
        frames = TelemetryFrames(new, 7, 1)
        fused = TelemetryEncoder(7, persona, fw, home)  # type: ignore[arg-type]
        fused_frames = TelemetryFrames(fused, 7, 1)  # frames() only, first sight of each id
        t = float(rng.uniform(0.0, 3e4)) if rng.random() > p_hostile else _value(rng, 1e13, 1.0)
        snap = _snapshot(rng, t, p_hostile)
        old.begin(t, snap)
        new.begin(t, snap)
        frames.begin()
        fused.begin(t, snap)
        fused_frames.begin()
        for msgid in [*rng.permutation(IDS), *IDS]:  # twice: the cache must not change them
            mid, seq = int(msgid), int(rng.integers(256))

            def want_frame(
                mid: int = mid, seq: int = seq, old: TelemetryEncoder = old
            ) -> bytes | None:
                built = old.build_args(mid)
                return None if built is None else framer.frame_args(built[0], built[1], seq)

            def got_frame(
                mid: int = mid, seq: int = seq, frames: TelemetryFrames = frames
            ) -> bytes | None:
                parts = frames.parts(mid)
                return None if parts is None else frame_of_parts(parts, seq)

            want, got = _outcome(want_frame), _outcome(got_frame)
            # the endpoint counts and skips any exception: raising or not is what must agree
            assert want[0] == got[0], (mid, want, got)
            # and frames(), as the endpoint calls it: the same frame (or none), failures counted
            out, next_seq, failed = fused_frames.frames([mid], seq)
            if want[0] == "ok":
                assert got[1] == want[1], (mid, want[1], got[1])
                assert out == ([] if want[1] is None else [want[1]]), mid
                assert next_seq == (seq if want[1] is None else (seq + 1) % 256)
                assert failed == 0
                compared += want[1] is not None
            else:
                assert (out, next_seq, failed) == ([], seq, 1), mid
                raised += 1
    assert compared > 5000
    if p_hostile:
        assert raised > 100  # the hostile states do reach the error paths


# --- publish vs the frozen publish loop ----------------------------------------------------


def frozen_publish(
    ep: VehicleEndpoint,
    now_s: float,
    snap: TelemetrySnapshot | Callable[[], TelemetrySnapshot],
    flush: bool = True,
) -> int:
    """``VehicleEndpoint.publish`` as it was before the frame parts (frozen copy)."""
    if ep._closed:
        return 0
    links = ep.links
    dues = [link.streams.due(now_s) for link in links]
    sent = 0
    telemetry = ep.telemetry
    if any(dues):
        telemetry.begin(now_s, snap() if callable(snap) else snap)
    else:
        telemetry.hold(snap)
    for link, due in zip(links, dues, strict=True):
        for msgid in due:
            try:
                built = telemetry.build_args(msgid)
            except Exception:
                log.exception("building message %d failed", msgid)
                ep.count(Count.HANDLER_ERROR)
                continue
            if built is not None and ep._send_built(link, built, now_s):
                sent += 1
        if link.param_queue:
            sent += ep._drain_params(link, now_s)
    if flush:
        ep.flush()
    return sent


class _Side:
    """One endpoint, its fake firmware and receivers on both links' remote ports."""

    def __init__(self, persona: Persona, tlog: Path, publish: Callable[..., int]) -> None:
        self.plan = free_plan(gcs_link=True)
        self.fw = FakeFirmware(persona=persona)
        self.ep = VehicleEndpoint(0, persona, self.fw, HOME, ports=self.plan, tlog_path=tlog)
        self.publish = publish
        self.rx: list[socket.socket] = []
        for port in (self.plan.api_remote(0), self.plan.gcs_remote_port):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", port))
            s.setblocking(False)
            self.rx.append(s)

    def datagrams(self) -> list[list[bytes]]:
        out: list[list[bytes]] = []
        for s in self.rx:
            got: list[bytes] = []
            while True:
                try:
                    got.append(s.recv(65535))
                except BlockingIOError:
                    break
            out.append(got)
        return out

    def close(self) -> None:
        self.ep.close()
        for s in self.rx:
            s.close()


def _rates(rng: np.random.Generator) -> dict[int, float]:
    ids = [m for m in sorted(STREAMABLE) if rng.random() < 0.6]
    return {m: float(rng.choice([0.5, 1.0, 10.0, 50.0, 100.0, 250.0, 400.0])) for m in ids}


@pytest.mark.parametrize("persona", [Persona.PX4, Persona.ARDUPILOT])
@pytest.mark.parametrize("p_hostile", [0.0, 0.1])
def test_publish_matches_the_frozen_publish(
    tmp_path: Path, persona: Persona, p_hostile: float
) -> None:
    rng = np.random.default_rng(101 + int(persona == Persona.PX4) + int(p_hostile * 10))
    old = _Side(persona, tmp_path / "old.tlog", frozen_publish)
    new = _Side(persona, tmp_path / "new.tlog", VehicleEndpoint.publish)
    sides = (old, new)
    try:
        now = 0.0
        datagrams = 0
        for step in range(3000):
            if step % 400 == 0:  # new rates (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM)
                for li in range(2):
                    rates = _rates(rng)
                    for side in sides:
                        side.ep.links[li].streams.reset_to(rates)
            if rng.random() < 0.01:  # one stream changed, as SET_MESSAGE_INTERVAL does
                li, mid = int(rng.integers(2)), int(rng.choice(sorted(STREAMABLE)))
                iv = float(rng.choice([-1.0, 0.0, 0.001, 0.02, 0.3]))
                for side in sides:
                    side.ep.links[li].streams.set_interval_s(mid, None if iv < 0 else iv)
            now += 0.004 if rng.random() > 0.01 else float(rng.uniform(-0.5, 2.0))
            snap = _snapshot(rng, now, p_hostile)
            target = None
            if rng.random() < 0.9:
                target = AttitudeTargetIn(
                    1, int(rng.integers(0, 256)), (1.0, 0.0, 0.0, 0.0), (0.1, -0.2, 0.3), 0.5
                )
            as_callable = rng.random() < 0.5
            flush = rng.random() < 0.3
            text = "x" * int(rng.integers(1, 120)) if rng.random() < 0.02 else None
            results = []
            for side in sides:
                side.fw.accepted_target = target
                side.fw.armed = step % 700 > 350
                if text is not None:
                    side.ep.send_statustext(4, text, now)
                arg: Any = (lambda s=snap: s) if as_callable else snap
                results.append(side.publish(side.ep, now, arg, flush))
            assert results[0] == results[1], step
            if step % 5 == 4 or flush:
                for side in sides:
                    side.ep.flush()
                got = [side.datagrams() for side in sides]
                assert got[0] == got[1], step
                datagrams += sum(len(d) for d in got[0])
        assert old.ep.counters == new.ep.counters
        assert datagrams > 500
    finally:
        for side in sides:
            side.close()
    tlog_old, tlog_new = (tmp_path / "old.tlog").read_bytes(), (tmp_path / "new.tlog").read_bytes()
    assert len(tlog_old) > 100_000 and tlog_new == tlog_old


# --- the scheduler's due -------------------------------------------------------------------

_EPS_S = 1e-9


class FrozenSchedule(StreamSchedule):
    """``StreamSchedule`` with ``due`` as it was (frozen copy)."""

    def due(self, now_s: float) -> list[int]:
        if now_s < self._last_now_s - _EPS_S:
            for m in self._next_s:
                self._next_s[m] = -1.0
            self._earliest_s = -1.0
        self._last_now_s = now_s
        limit = now_s + _EPS_S
        if limit < self._earliest_s:
            return []
        out: list[int] = []
        earliest = math.inf
        nxt = self._next_s
        interval = self._interval_s
        for m, t in nxt.items():
            if t < 0.0:
                t = now_s
            if limit >= t:
                out.append(m)
                t += interval[m]
                if t <= limit:
                    t = now_s + interval[m]
                nxt[m] = t
            elif t != t:
                nxt[m] = t
            if t < earliest:
                earliest = t
        self._earliest_s = earliest
        return out


def test_due_matches_the_frozen_due() -> None:
    rng = np.random.default_rng(8)
    for _ in range(30):
        rates = _rates(rng)
        old, new = FrozenSchedule(rates), StreamSchedule(rates)
        now = float(rng.uniform(-2.0, 2.0))
        for _ in range(2000):
            r = rng.random()
            if r < 0.9:
                now += float(rng.choice([0.004, 0.001, 1e-10, 0.0, 0.02]))
            elif r < 0.95:
                now += float(rng.uniform(-1.0, 0.0))  # backwards (restart) and tiny steps
            elif r < 0.97:
                now = float(rng.choice([math.nan, math.inf, -1.5, 1e12]))
            else:
                mid = int(rng.choice(sorted(STREAMABLE)))
                iv = float(rng.choice([-1.0, 0.0, 0.0005, 0.01, math.nan]))
                for s in (old, new):
                    s.set_interval_s(mid, None if iv < 0 else iv)
            assert new.due(now) == old.due(now)
            assert new._next_s == old._next_s or struct.pack(
                f"{len(old._next_s)}d", *old._next_s.values()
            ) == struct.pack(f"{len(new._next_s)}d", *new._next_s.values())
