"""The receive fast path for whole publishes (companion.swarm.datagram) against the old one.

The reference is a frozen copy of the link's receive path before the fast path
(``old_on_datagram``, ``old_decode_frames`` below: split, ``state_fields`` per frame,
signature check, then the link's per-message ``_on_state``/``_on_other``). Two links,
one on each path, get the same datagrams: valid random publishes (most take the fast
path, which is counted so that a test cannot pass by never taking it), publishes with
one field or header byte made hostile and re-packed with a good CRC (and signature),
and raw damage (flips, cuts, garbage). After every datagram the return values,
counters, stored samples (bitwise), the assembler's parts, the signature streams, the
signing time and the tlog bytes (with a fixed clock) must be the same.
"""

from __future__ import annotations

import math
import random
import struct
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from companion.swarm import datagram as dg
from companion.swarm import tlog as tlog_module
from companion.swarm.datagram import parse_publish
from companion.swarm.framing import Address, DecodedFrames, Decoder, Encoder, Received
from companion.swarm.link import SwarmLink
from companion.swarm.messages import heartbeat_payload, state_payloads
from companion.swarm.packets import (
    ATTITUDE,
    GLOBAL_POSITION_INT,
    HEARTBEAT,
    NAMED_VALUE_FLOAT,
    NAMED_VALUE_INT,
    STATE_SPECS,
    MessageSpec,
    build_packet,
    state_fields,
)
from companion.swarm.tlog import TlogFile
from companion.swarm.wire import GlobalPositionFields, decode_position
from uavcore.geo import NedFrame
from uavcore.mavlink_frames import split_frames, x25_crc
from uavcore.signing import is_signed, signature_timestamp

from .conftest import FRAME, KEY, OTHER_KEY, make_sample
from .test_packets import random_sample

PEERS = [("127.0.0.1", 40002), ("127.0.0.1", 40003), ("127.0.0.1", 40004)]
STRANGER = ("127.0.0.1", 40009)
FAR_TIMESTAMP = 1 << 47


# --- the frozen old receive path (companion/swarm/link.py and framing.py at 7c72507) -------


def old_decode_states(dec: Decoder, data: bytes, now_timestamp: int) -> DecodedFrames | None:
    split = split_frames(data)
    if split.garbage_runs or split.rest != len(data) or not split.frames:
        return None
    parsed = []
    for f in split.frames:
        fields = state_fields(f.data, f.msgid, f.incompat_flags)
        if fields is None:
            return None
        parsed.append(Received(f.data, f.msgid, f.sysid, f.compid, fields, None))
    if dec.verifier.key is None:
        return DecodedFrames(parsed)
    out = DecodedFrames()
    check = dec.verifier.check
    for r in parsed:
        verdict = check(r.frame, r.msgid, r.sysid, r.compid, now_timestamp)
        if verdict.accepted:
            out.frames.append(r)
        else:
            out.rejected.append(verdict)
    return out


def old_decode_frames(
    dec: Decoder, data: bytes, addr: Address, now_timestamp: int
) -> DecodedFrames:
    fast = old_decode_states(dec, data, now_timestamp)
    if fast is not None:
        return fast
    d = dec.decode(data, addr, now_timestamp)
    out = DecodedFrames(bad=d.bad, rejected=d.rejected)
    for msg in d.messages:
        msgid = msg.get_msgId()
        spec = STATE_SPECS.get(msgid)
        fields = None if spec is None else tuple(getattr(msg, n) for n in spec.field_names)
        out.frames.append(
            Received(
                msg.get_msgbuf(),
                msgid,
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                fields,
                None if spec is not None else msg,
            )
        )
    return out


def old_on_datagram(link: SwarmLink, data: bytes, addr: Address, now: float) -> int:
    encoder = link._encoder
    d = old_decode_frames(link._decoder, data, addr, encoder.timestamp())
    c = link.counters
    c["rx_bad"] += d.bad
    for verdict in d.rejected:
        c["rx_bad_signature"] += 1
        c[f"sig_{verdict.value}"] = c.get(f"sig_{verdict.value}", 0) + 1
    signing = encoder.signing
    tlog = link._tlog
    n = 0
    for r in d.frames:
        frame = r.frame
        if signing and is_signed(frame):
            encoder.advance(signature_timestamp(frame))
        if tlog is not None:
            tlog.write(frame)
        c["rx_messages"] += 1
        try:
            if r.fields is not None:
                n += link._on_state(r, addr, now)
            else:
                link._on_other(r.message, addr)
        except Exception:
            c["rx_bad"] += 1
    return n


# --- two links side by side ---------------------------------------------------------------


class Pair:
    """A link on the new path (``fast``) and one on the frozen old path (``ref``)."""

    def __init__(self, key: bytes | None, tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        monkeypatch.setattr(tlog_module, "time", SimpleNamespace(time=lambda: 1234.5))
        self.notes: dict[str, list[str]] = {"fast": [], "ref": []}
        self.fast = self._link(key, tmp / "fast.tlog", self.notes["fast"])
        self.ref = self._link(key, tmp / "ref.tlog", self.notes["ref"])
        # Each encoder starts signing at the wall clock of its creation; the two were made
        # tens of microseconds apart. Start them equal, so that the comparison of signing
        # times after each datagram sees only what the receive paths did to them.
        self.fast._encoder.mav.signing.timestamp = self.ref._encoder.mav.signing.timestamp
        self.taken = 0
        parse = parse_publish

        def counting(data: bytes) -> dg.PublishDatagram | None:
            p = parse(data)
            self.taken += p is not None
            return p

        self.fast._parse_publish = counting
        self.ref._parse_publish = lambda data: None  # never used by old_on_datagram
        self.tmp = tmp

    @staticmethod
    def _link(key: bytes | None, path: Path, notes: list[str]) -> SwarmLink:
        link = SwarmLink("127.0.0.1:1", [], 1, FRAME, signing_key=key, log=notes.append)
        link._peer_set = frozenset(PEERS)
        link._tlog = TlogFile(path)
        return link

    def feed(self, data: bytes, addr: Address = PEERS[0], now: float = 5.0) -> None:
        assert self.fast._on_datagram(data, addr, now) == old_on_datagram(self.ref, data, addr, now)
        self.same()

    def same(self) -> None:
        fast, ref = self.fast, self.ref
        assert fast.counters == ref.counters
        assert self.notes["fast"] == self.notes["ref"]
        assert fast.peer_ids() == ref.peer_ids()
        for sysid in ref.peer_ids():
            ha, hb = fast.history(sysid), ref.history(sysid)
            assert len(ha) == len(hb)
            for a, b in zip(ha, hb, strict=True):
                for name, vb in vars(b).items():
                    va = getattr(a, name)
                    if isinstance(vb, np.ndarray):
                        assert va.tobytes() == vb.tobytes() and not va.flags.writeable
                    else:
                        assert va == vb and type(va) is type(vb), name
        assert _parts(fast) == _parts(ref)
        assert fast._decoder.verifier._streams == ref._decoder.verifier._streams
        assert fast._encoder.mav.signing.timestamp == ref._encoder.mav.signing.timestamp
        assert fast._tlog is not None and ref._tlog is not None
        assert fast._tlog.frames == ref._tlog.frames
        fast._tlog._f.flush()  # type: ignore[union-attr]
        ref._tlog._f.flush()  # type: ignore[union-attr]
        assert (self.tmp / "fast.tlog").read_bytes() == (self.tmp / "ref.tlog").read_bytes()


def _parts(link: SwarmLink) -> dict[int, Any]:
    """The assembler's state per sender, comparable (NaN-safe through repr)."""
    out = {}
    for sysid, s in link._assembler._senders.items():
        out[sysid] = repr(
            (
                [list(p._items) for p in (s.attitude, s.mission_t, s.spacing, s.status, s.shape)],
                s.health,
            )
        )
    return out


@pytest.fixture(params=[None, KEY], ids=["unsigned", "signed"])
def pair(request: pytest.FixtureRequest, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Pair:
    return Pair(request.param, tmp_path, monkeypatch)


def _encoder(sysid: int, key: bytes | None, compid: int = 191) -> Encoder:
    enc = Encoder(sysid, compid, key)
    return enc


def _payloads(s: Any, heartbeat: bool) -> list[tuple[MessageSpec, bytes]]:
    payloads = state_payloads(s, FRAME)
    if heartbeat:
        payloads.insert(0, (HEARTBEAT, heartbeat_payload(s)))
    return payloads


def _pack(enc: Encoder, payloads: list[tuple[MessageSpec, bytes]]) -> bytes:
    return b"".join(enc.pack_payload(spec, p) for spec, p in payloads)


# --- valid publishes ----------------------------------------------------------------------


def test_random_publishes_take_the_fast_path_with_the_same_result(pair: Pair) -> None:
    key = pair.fast._decoder.verifier.key
    rng = random.Random(11)
    senders = {sysid: _encoder(sysid, key) for sysid in (2, 3, 4)}
    stamps = dict.fromkeys(senders, 1000)
    n = 400
    for _ in range(n):
        sysid = rng.choice((2, 3, 4))
        stamps[sysid] += rng.choice((100, 100, 100, 0, -100, -20_000))  # dup, late, reboot
        stamps[sysid] = max(stamps[sysid], 0)
        s = random_sample(rng, sysid, stamps[sysid])
        data = _pack(senders[sysid], _payloads(s, rng.random() < 0.2))
        pair.feed(data, PEERS[sysid - 2], now=rng.uniform(0.0, 1e4))
    assert pair.taken == n
    assert pair.fast.counters["rx_samples"] == n and pair.fast.counters["rx_bad"] == 0


def test_parse_publish_reads_what_state_fields_reads() -> None:
    rng = random.Random(12)
    for key in (None, KEY):
        enc = _encoder(5, key)
        for k in range(200):
            hb = k % 3 == 0
            s = random_sample(rng, 5, 100 * k)
            data = _pack(enc, _payloads(s, hb))
            p = parse_publish(data)
            assert p is not None
            frames = [f.data for f in split_frames(data).frames]
            assert p.frames(data) == frames
            assert (p.sysid, p.compid) == (5, 191)
            fields = [state_fields(f, f[7], f[2]) for f in frames]
            assert p.msgids == tuple(f[7] for f in frames)
            if hb:
                assert p.system_status == fields.pop(0)[4] == s.health  # type: ignore[index]
            else:
                assert p.system_status is None
            flat = []
            for f in fields:
                assert f is not None
                flat.extend(f)
            for i, name in zip(
                (9, 12, 15, 18), ("mission_t", "fm_spacing", "fm_status", "fm_shape"), strict=True
            ):
                assert flat[i] == name and p.values[i] == name.encode().ljust(10, b"\0")
                flat[i] = p.values[i]
            assert tuple(flat) == p.values


# --- hostile publishes: one thing changed, CRC (and signature) good -----------------------

HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 7.0, -7.0, 101.0, 1001.0, -1.5, -1.0)
HOSTILE_INTS = {
    "I": (0, 1, 0xFFFFFFFF),
    "i": (-1, -(2**31), 2**31 - 1, 950_000_000, -1_850_000_000, 2**24, 0x7F000000, 300),
    "h": (-32767, 32767, 30_001, -30_001, 0),
    "H": (0, 36000, 35999, 65535, 65534),
    "B": (0, 8, 9, 255),
}
HOSTILE_NAMES = (b"mission_t", b"fm_spacing", b"fm_status", b"fm_shape", b"fm_shape\x00X",
                 b"mission_x", b"", b"fm_st\xffus")  # fmt: skip


def _field_codes(spec: MessageSpec) -> list[str]:
    out = []
    for c in spec.payload.format.lstrip("<"):
        if c.isdigit():
            continue
        out.append(c)
    return out


def _hostile_value(rng: random.Random, code: str) -> Any:
    if code == "f":
        return rng.choice(HOSTILE_FLOATS)
    if code == "s":
        return rng.choice(HOSTILE_NAMES)
    return rng.choice(HOSTILE_INTS[code])


def _changed(
    rng: random.Random, payloads: list[tuple[MessageSpec, bytes]]
) -> list[tuple[MessageSpec, bytes]]:
    """``payloads`` with one to three hostile changes."""
    out = list(payloads)
    for _ in range(rng.randint(1, 3)):
        what = rng.random()
        if what < 0.6:  # one field
            k = rng.randrange(len(out))
            spec, payload = out[k]
            fields = list(spec.payload.unpack(payload))
            j = rng.randrange(len(fields))
            fields[j] = _hostile_value(rng, _field_codes(spec)[j])
            out[k] = (spec, spec.payload.pack(*fields))
        elif what < 0.7 and len(out) > 1:  # one message dropped
            del out[rng.randrange(len(out))]
        elif what < 0.8:  # two swapped
            i, j = rng.randrange(len(out)), rng.randrange(len(out))
            out[i], out[j] = out[j], out[i]
        elif what < 0.9:  # one repeated
            out.insert(rng.randrange(len(out) + 1), out[rng.randrange(len(out))])
        else:  # a stamp changed
            k = rng.randrange(len(out))
            spec, payload = out[k]
            if spec is not HEARTBEAT:
                fields = list(spec.payload.unpack(payload))
                fields[0] = (fields[0] + rng.choice((1, -1, 100))) % 2**32
                out[k] = (spec, spec.payload.pack(*fields))
    return out


def _raw_packet(
    spec: MessageSpec, body: bytes, sysid: int, compid: int, flags: int = 0, msgid: int = -1
) -> bytes:
    """A MAVLink 2 packet with any body (not cut), incompat flags and id, good CRC."""
    mid = spec.msgid if msgid < 0 else msgid
    head = struct.pack(
        "<7BHB", 0xFD, len(body), flags, 0, 0, sysid, compid, mid & 0xFFFF, mid >> 16
    )
    crc = x25_crc(head[1:] + body + bytes((spec.crc_extra,)))
    trailer = bytes(13) if flags & 0x01 else b""
    return head + body + struct.pack("<H", crc) + trailer


def test_hostile_publishes_are_treated_alike(pair: Pair) -> None:
    key = pair.fast._decoder.verifier.key
    rng = random.Random(13)
    senders = {sysid: _encoder(sysid, key) for sysid in (2, 3, 4)}
    for enc in senders.values():
        enc.advance(FAR_TIMESTAMP)
    stamp = 1000
    for k in range(1500):
        stamp += 100
        sysid = rng.choice((2, 3, 4))
        s = random_sample(rng, sysid, stamp)
        payloads = _payloads(s, rng.random() < 0.3)
        if rng.random() < 0.8:
            payloads = _changed(rng, payloads)
        enc = senders[sysid]
        what = rng.random()
        if what < 0.05:  # another sender's encoder: own sysid, sysid 0, other component
            sid, cid = rng.choice(((1, 191), (0, 191), (sysid, 190), (9, 191)))
            enc = _encoder(sid, key, cid)
            enc.advance(FAR_TIMESTAMP + 100 * k)  # not stale, not a replay
        elif what < 0.08:
            enc = _encoder(sysid, rng.choice((None, OTHER_KEY)))  # unsigned, other key
            enc.advance(FAR_TIMESTAMP + 100 * k)
        data = _pack(enc, payloads)
        addr = PEERS[sysid - 2] if rng.random() < 0.95 else STRANGER
        pair.feed(data, addr, now=rng.choice((5.0, math.nan, math.inf, 1e300)) if k % 50 == 7
                  else 5.0)  # fmt: skip
        if rng.random() < 0.05:
            pair.feed(data, addr)  # a replay (when signed), a duplicate (when not)
    c = pair.fast.counters
    assert c["rx_samples"] > 100 and c["rx_bad"] > 100 and c["rx_incomplete"] > 10
    assert c["rx_own_sysid"] and c["rx_unknown_sender"] and c["rx_ignored"]
    if key is not None:
        assert c["sig_replay"] and c["sig_bad_signature"] and c["sig_unsigned"]
    assert 100 < pair.taken < 1500


def test_hostile_headers_are_treated_alike(pair: Pair) -> None:
    """Header fields the fast path checks: lengths (longer or cut payloads), incompat
    flags, ids, senders per packet, MAVLink 1, garbage, cuts, flips."""
    key = pair.fast._decoder.verifier.key
    rng = random.Random(14)
    enc = _encoder(3, key)
    stamp = 1000
    for k in range(800):
        stamp += 100
        payloads = _payloads(make_sample(3, stamp, yaw_rate_rad_s=0.0), k % 4 == 0)
        frames = [enc.pack_payload(spec, p) for spec, p in payloads]
        i = rng.randrange(len(frames))
        spec, payload = payloads[i]
        what = rng.randrange(10)
        if what == 0:  # a longer payload than the message's
            frames[i] = _raw_packet(spec, payload + bytes(rng.randint(1, 5)) + b"\x01", 3, 191)
        elif what == 1:  # a full payload, not cut
            frames[i] = _raw_packet(spec, payload, 3, 191)
        elif what == 2:  # unknown incompat flags (signed flag with a zero trailer, or 0x02)
            frames[i] = _raw_packet(spec, payload.rstrip(b"\0"), 3, 191, rng.choice((1, 2, 3)))
        elif what == 3:  # another id with the same CRC_EXTRA seed
            frames[i] = _raw_packet(spec, payload.rstrip(b"\0"), 3, 191, 0,
                                    spec.msgid + rng.choice((256, 65536)))  # fmt: skip
        elif what == 4:  # another sender in the middle
            sid, cid = rng.choice(((4, 191), (0, 191), (3, 190), (4, 1)))
            frames[i] = _encoder(sid, key, cid).pack_payload(spec, payload)
        elif what == 5:  # an empty payload
            frames[i] = _raw_packet(spec, b"", 3, 191)
        elif what == 9:  # another magic byte (the CRC does not cover it)
            frames[i] = bytes((rng.choice((0xFE, 0x00, 0xFC)),)) + frames[i][1:]
        data = b"".join(frames)
        if what == 6:  # raw damage
            b = bytearray(data)
            for _ in range(rng.randint(1, 3)):
                b[rng.randrange(len(b))] = rng.randrange(256)
            data = bytes(b)
        elif what == 7:
            data = rng.choice((data[: rng.randrange(len(data))], data + bytes([0xFD, 3]),
                               b"\x00" + data, data[:9], b"", b"\xfd"))  # fmt: skip
        elif what == 8:
            data = data + data  # two publishes in one datagram
        pair.feed(data)
    assert pair.fast.counters["rx_samples"] > 50 and pair.fast.counters["rx_bad"] > 50


def test_hostile_values_never_raise_out_of_parse() -> None:
    rng = random.Random(15)
    enc = _encoder(3, None)
    base = _pack(enc, _payloads(make_sample(3, 1000), True))
    for _ in range(3000):
        b = bytearray(base[: rng.randrange(len(base) + 1)])
        for _ in range(rng.randint(0, 4)):
            if b:
                b[rng.randrange(len(b))] = rng.randrange(256)
        parse_publish(bytes(b))
    for n in range(40):
        parse_publish(bytes(rng.randrange(256) for _ in range(n)))


@pytest.mark.parametrize(
    "spec",
    [ATTITUDE, NAMED_VALUE_FLOAT, NAMED_VALUE_INT, GLOBAL_POSITION_INT],
    ids=lambda s: s.name,
)
def test_a_bad_crc_in_any_packet_is_the_general_paths(spec: MessageSpec) -> None:
    enc = _encoder(3, None)
    payloads = _payloads(make_sample(3, 1000), True)
    frames = [enc.pack_payload(sp, p) for sp, p in payloads]
    assert parse_publish(b"".join(frames)) is not None
    for i, (sp, _) in enumerate(payloads):
        if sp is spec:
            bad = bytearray(frames[i])
            bad[-1] ^= 0x40
            assert parse_publish(b"".join([*frames[:i], bytes(bad), *frames[i + 1 :]])) is None
    payload = build_packet(HEARTBEAT, bytes(9), 0, 3, 191)
    assert parse_publish(payload) is None  # a HEARTBEAT alone


def old_decode_position(f: GlobalPositionFields, frame: NedFrame) -> tuple[Any, Any]:
    """companion/swarm/wire.py's decode_position at 7c72507."""
    if not -900_000_000 <= f.lat_e7 <= 900_000_000:
        raise ValueError(f"latitude {f.lat_e7 / 1e7} deg out of range")
    if not -1_800_000_000 <= f.lon_e7 <= 1_800_000_000:
        raise ValueError(f"longitude {f.lon_e7 / 1e7} deg out of range")
    if not (0 <= f.hdg_cdeg <= 35999 or f.hdg_cdeg == 65535):
        raise ValueError(f"heading {f.hdg_cdeg} cdeg out of range")
    pos = np.array(frame.ned(f.lat_e7 / 1e7, f.lon_e7 / 1e7, f.alt_mm / 1000.0))
    vel = np.array([f.vx_cm_s, f.vy_cm_s, f.vz_cm_s], dtype=float) / 100.0
    return pos, vel


def test_decode_position_is_the_old_one() -> None:
    rng = random.Random(16)
    lats = (-900_000_001, -900_000_000, 0, 473_977_420, 900_000_000, 900_000_001)
    lons = (-1_800_000_001, -1_800_000_000, 85_455_940, 1_800_000_000, 1_800_000_001)
    hdgs = (0, 35999, 36000, 65534, 65535, -1)
    for _ in range(3000):
        f = GlobalPositionFields(
            rng.randrange(2**32),
            rng.choice(
                (
                    *lats,
                    rng.randint(-(2**31), 2**31 - 1),
                    473_977_420 + rng.randint(-900_000, 900_000),
                )
            ),
            rng.choice(
                (
                    *lons,
                    rng.randint(-(2**31), 2**31 - 1),
                    85_455_940 + rng.randint(-900_000, 900_000),
                )
            ),
            rng.randint(-(2**31), 2**31 - 1),
            rng.randint(-(2**31), 2**31 - 1),
            *(rng.randint(-32768, 32767) for _ in range(3)),
            rng.choice((*hdgs, rng.randrange(65536))),
        )
        try:
            want = old_decode_position(f, FRAME)
        except ValueError as e:
            with pytest.raises(ValueError, match=str(e).split(" ")[0]):
                decode_position(f, FRAME)
            continue
        got = decode_position(f, FRAME)
        for a, b in zip(got, want, strict=True):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
