"""The fast receive path (sitl_sim.mavlink.receive) against pymavlink's parser.

Three levels, on the same random and hostile datagrams: one frame of every message
type against ``MAVLink.decode``; whole datagrams against ``parse_buffer`` (the fast
path either gives the very same message objects or defers); and two endpoints, one
with the fast path and one forced onto pymavlink's, fed the same datagrams over
loopback: counters, handled counts, what the firmware was handed, the replies and
the tlog records must all be equal.
"""

from __future__ import annotations

import math
import random
import socket
import struct
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.mavlink import endpoint as endpoint_module
from sitl_sim.mavlink import receive
from sitl_sim.mavlink.receive import HOT_MSG_IDS, LAYOUTS, MessageLayout, decode_datagram
from sitl_sim.mavlink.signing import wall_timestamp
from tests.sitl_firmware.sim import make_firmware
from tests.sitl_mavlink import HOME, FakeFirmware, free_plan, raw_encoder
from uavcore.mavlink_frames import IFLAG_SIGNED, SIGNATURE_LEN, split_frames, x25_crc

SYSID = 1
"""the endpoint's (vehicle index 0)"""
KEY = bytes(range(100, 132))
"""the key a SETUP_SIGNING in the stream installs, and signed frames use"""


def _parse(data: bytes) -> tuple[list[Any], int]:
    """pymavlink's view of one datagram: its items (BAD_DATA included) and the bytes left."""
    p = mavlink2.MAVLink(None)
    p.robust_parsing = True
    return p.parse_buffer(data) or [], p.buf_len()


def _state(msg: Any) -> dict[str, str]:
    """Everything a message object carries, comparable (NaN == NaN through repr)."""
    d = {k: repr(v) for k, v in vars(msg).items() if k != "_header"}
    d["_header"] = repr(vars(msg.get_header()))
    d["class"] = type(msg).__name__
    return d


def _frame(
    msgid: int, payload: bytes, *, seq: int = 0, compat: int = 0, crc_ok: bool = True
) -> bytes:
    """An unsigned MAVLink 2 frame with exactly ``payload`` (any length <= 255)."""
    head = struct.pack(
        "<7BHB", 0xFD, len(payload), 0, compat, seq, 245, 190, msgid & 0xFFFF, msgid >> 16
    )
    extra = mavlink2.mavlink_map[msgid].crc_extra if msgid in mavlink2.mavlink_map else 0
    crc = x25_crc(head[1:] + payload + bytes((extra,)))
    if not crc_ok:
        crc ^= 0x0101
    return head + payload + struct.pack("<H", crc)


# --- one frame, every message type ------------------------------------------------------


def test_layout_decodes_every_message_type_as_pymavlink() -> None:
    rng = random.Random(7)
    for msgid, cls in mavlink2.mavlink_map.items():
        layout = MessageLayout.of(cls)
        size = cls.unpacker.size
        for n in (size, 1, rng.randint(1, size), min(255, size + rng.randint(1, 20)), 255):
            payload = rng.randbytes(n)
            if rng.random() < 0.5:  # strings and arrays with trailing NULs
                payload = payload[: n // 2] + bytes(n - n // 2)
            data = _frame(msgid, payload, seq=rng.randrange(256), compat=rng.randrange(256))
            (ref,), rest = _parse(data)
            assert rest == 0
            f = split_frames(data).frames[0]
            got = receive.decode_frame(layout, f.data, f.msgid, f.sysid, f.compid, f.seq)
            assert got is not None
            assert _state(got) == _state(ref), (cls.msgname, n)
        bad = _frame(msgid, rng.randbytes(size), crc_ok=False)
        f = split_frames(bad).frames[0]
        assert receive.decode_frame(layout, f.data, f.msgid, f.sysid, f.compid, f.seq) is None


def test_hot_ids_have_layouts() -> None:
    assert set(LAYOUTS) == set(HOT_MSG_IDS)
    assert mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET in HOT_MSG_IDS


# --- datagrams ----------------------------------------------------------------------------


class Frames:
    """Random frames of the hot and other types, good and hostile, from one encoder."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.enc = raw_encoder()
        self.signer = raw_encoder()
        self.signer.signing.secret_key = KEY
        self.signer.signing.sign_outgoing = True
        self.signer.signing.link_id = 0
        self.signer.signing.timestamp = wall_timestamp()
        self.echo = raw_encoder(SYSID, 1)

    def _num(self) -> float:
        r = self.rng.random()
        if r < 0.05:
            return math.nan
        if r < 0.08:
            return self.rng.choice((math.inf, -math.inf, 3e38, -1e-40))
        return self.rng.uniform(-1.5, 1.5)

    def _target(self) -> int:
        return self.rng.choice((SYSID, SYSID, SYSID, 0, 2, 255))

    def set_attitude_target(self) -> Any:
        """Unit, nearly unit, off-unit and non-finite quaternions; any mask, thrust, rates."""
        rng = self.rng
        if rng.random() < 0.6:
            a = [rng.gauss(0, 1) for _ in range(4)]
            n = math.sqrt(sum(x * x for x in a)) or 1.0
            q = [x / n * rng.choice((1.0, 1.0, 1.0005, 1.01)) for x in a]
        else:
            q = [self._num() for _ in range(4)]
        mask = rng.choice((7, 7, 7, 0, 1, 6, 128, 135, 64, 71, 255, rng.randrange(256)))
        thrust = rng.choice((rng.random(), rng.random(), self._num(), 1.2, -0.1, 0.0))
        rates = [rng.choice((0.0, self._num(), 25.0)) for _ in range(3)]
        target = (self._target(), rng.choice((1, 1, 0, 2)))
        return self.enc.set_attitude_target_encode(
            rng.randrange(2**32), *target, mask, q, *rates, thrust
        )

    def message(self) -> Any:
        """Mostly SET_ATTITUDE_TARGET, then the other hot types, then a few others."""
        rng = self.rng
        kind = rng.randrange(40)
        enc = self.enc
        if kind == 0:
            return enc.heartbeat_encode(rng.randrange(40), rng.randrange(20), 0, 0, 0)
        if kind == 1:
            cmd = rng.choice((400, 176, 511, 510, 520, 31000, 21))
            p = [rng.choice((0.0, 1.0, 6.0, 1e6, self._num())) for _ in range(7)]
            return enc.command_long_encode(self._target(), rng.choice((1, 0, 3)), cmd, 0, *p)
        if kind == 2:
            values = [self._num() for _ in range(11)]
            return enc.set_position_target_local_ned_encode(
                rng.randrange(2**32), self._target(), 1, 1, rng.randrange(4096), *values
            )
        if kind == 3:
            return enc.param_request_read_encode(self._target(), 1, b"COM_OF_LOSS_T", -1)
        if kind == 4:
            return enc.timesync_encode(rng.choice((0, 5)), rng.randrange(2**40))
        if kind == 5:
            return enc.ping_encode(rng.randrange(2**40), rng.randrange(2**16), 0, 0)
        if kind == 6:  # signing on, or (all-zero key and timestamp) off
            if rng.random() < 0.5:
                return enc.setup_signing_encode(self._target(), 1, list(KEY), wall_timestamp())
            return enc.setup_signing_encode(self._target(), 1, [0] * 32, 0)
        return self.set_attitude_target()

    def frame(self) -> bytes:
        rng = self.rng
        msg = self.message()
        r = rng.random()
        if r < 0.6:
            return bytes(msg.pack(self.enc))
        if r < 0.66:
            return bytes(msg.pack(self.signer))
        if r < 0.7 and msg.id < 256:
            return bytes(msg.pack(self.enc, force_mavlink1=True))
        if r < 0.73:
            return bytes(msg.pack(self.echo))
        good = bytearray(msg.pack(self.enc))
        if r < 0.8:  # bad CRC
            good[-1 - rng.randrange(2)] ^= rng.randint(1, 255)
            return bytes(good)
        if r < 0.86:  # payload cut shorter or made longer, with a valid CRC
            payload = bytes(good[10:-2])
            payload = (
                payload[: rng.randrange(1, len(payload) + 1)]
                if rng.random() < 0.5
                else payload + rng.randbytes(rng.randint(1, 30))
            )
            return _frame(msg.id, payload, seq=good[4])
        if r < 0.9:  # an incompat flag other than signed, valid CRC
            good[2] = rng.choice((0x02, 0x80))
            crc = x25_crc(bytes(good[1:-2]) + bytes((msg.crc_extra,)))
            return bytes(good[:-2]) + struct.pack("<H", crc)
        if r < 0.94:  # unknown message id, valid CRC for crc_extra 0
            return _frame(rng.choice((9999, 77777)), rng.randbytes(10))
        return bytes(good)

    def datagram(self) -> bytes:
        rng = self.rng
        frames = [self.frame() for _ in range(rng.choice((1, 1, 1, 2, 3, 5)))]
        r = rng.random()
        if r < 0.05:
            return rng.randbytes(rng.randint(0, 60))
        if r < 0.1:
            frames.insert(rng.randrange(len(frames) + 1), rng.randbytes(rng.randint(1, 8)))
        data = b"".join(frames)
        if r > 0.95:  # datagram ends inside a frame
            data = data[: rng.randrange(1, len(data))]
        return data


def test_decode_datagram_gives_parse_buffers_messages_or_defers() -> None:
    frames = Frames(random.Random(11))
    taken = 0
    for _ in range(4000):
        data = frames.datagram()
        fast = decode_datagram(data)
        if fast is None:
            continue
        taken += 1
        ref, rest = _parse(data)
        assert rest == 0
        assert [_state(m) for m in fast] == [_state(m) for m in ref]
        assert all(m.get_msgId() in HOT_MSG_IDS for m in fast)
    assert taken > 800


def test_decode_datagram_defers_everything_odd() -> None:
    enc = raw_encoder()
    sat = enc.set_attitude_target_encode(1, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5)
    good = bytes(sat.pack(enc))
    assert decode_datagram(good) is not None
    assert decode_datagram(good * 3) is not None
    signer = Frames(random.Random(1)).signer
    bad_crc = good[:-1] + bytes((good[-1] ^ 1,))
    odd = [
        b"",
        b"\x00" + good,
        good + b"\x00",
        good[:-1],
        bad_crc,
        good + bad_crc,
        good + good[:-3],
        bytes(sat.pack(enc, force_mavlink1=True)),
        bytes(sat.pack(signer)),
        bytes(enc.param_request_list_encode(1, 1).pack(enc)),
        good[:2] + b"\x02" + good[3:],
    ]
    for data in odd:
        assert decode_datagram(data) is None, data


# --- two endpoints: fast path and pymavlink's ----------------------------------------------


class Recorder:
    """Stands in for the tlog: keeps (now_s, frame) of every record."""

    def __init__(self) -> None:
        self.records: list[tuple[float, bytes]] = []

    def write(self, now_s: float, frame: bytes | bytearray) -> None:
        self.records.append((now_s, _unsigned(bytes(frame))))

    def close(self) -> None:
        pass


def _unsigned(frame: bytes) -> bytes:
    """A frame without its signature block (whose timestamp follows the wall clock)."""
    if frame[:1] == b"\xfd" and frame[2] & IFLAG_SIGNED:
        return frame[:-SIGNATURE_LEN]
    return frame


class Side:
    """One endpoint and the client socket that feeds it."""

    def __init__(self, firmware: Any) -> None:
        self.fw = firmware
        self.plan = free_plan()
        self.ep = endpoint_module.VehicleEndpoint(
            0, firmware.persona, firmware, HOME, ports=self.plan
        )
        self.tlog = Recorder()
        self.ep.tlog = self.tlog  # type: ignore[assignment]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.replies: list[bytes] = []

    def feed(self, data: bytes, now_s: float) -> int:
        self.sock.sendto(data, ("127.0.0.1", self.plan.api_local(0)))
        handled = self.ep.poll(now_s)
        while True:
            try:
                reply = self.sock.recv(65535)
            except BlockingIOError:
                break
            self.replies += [_unsigned(f.data) for f in split_frames(reply).frames]
        return handled

    def close(self) -> None:
        self.ep.close()
        self.sock.close()


def _firmware_view(fw: Any) -> Any:
    if isinstance(fw, FakeFirmware):
        return repr((fw.targets, fw.commands, fw.state()))
    sp = fw._px4_sp
    if sp is None:
        return None
    s = sp.setpoint
    arrays = [np.asarray(v).tobytes() for v in vars(s).values() if isinstance(v, np.ndarray)]
    return (type(s).__name__, sp.thrust_norm, arrays, repr(fw.last_attitude_target()))


def _clients(ep: Any) -> Any:
    return sorted(
        (k, c.link, c.mav_type, c.autopilot, c.last_heard_s) for k, c in ep.clients.items()
    )


def _pair(firmware: str) -> Iterator[tuple[Side, Side]]:
    def make() -> Any:
        return FakeFirmware() if firmware == "fake" else make_firmware("px4")

    fast, ref = Side(make()), Side(make())
    try:
        yield fast, ref
    finally:
        fast.close()
        ref.close()


@pytest.mark.sitl
@pytest.mark.parametrize("firmware", ["fake", "px4"])
def test_fast_and_reference_endpoints_agree(firmware: str, monkeypatch: pytest.MonkeyPatch) -> None:
    frames = Frames(random.Random(20260802 if firmware == "fake" else 5))
    for fast, ref in _pair(firmware):
        fast_decode = endpoint_module.decode_datagram
        taken = 0
        for i in range(2500):
            data = frames.datagram()
            now_s = 0.02 * (i + 1)
            taken += decode_datagram(data) is not None
            monkeypatch.setattr(endpoint_module, "decode_datagram", fast_decode)
            n_fast = fast.feed(data, now_s)
            monkeypatch.setattr(endpoint_module, "decode_datagram", lambda _data: None)
            n_ref = ref.feed(data, now_s)
            assert n_fast == n_ref, (i, data.hex())
            assert fast.ep.counters == ref.ep.counters, (i, data.hex())
            assert _firmware_view(fast.fw) == _firmware_view(ref.fw), (i, data.hex())
            assert fast.ep.last_setpoint_time_boot_ms == ref.ep.last_setpoint_time_boot_ms
        assert fast.replies == ref.replies
        assert fast.tlog.records == ref.tlog.records
        assert _clients(fast.ep) == _clients(ref.ep)
        assert fast.ep.signing.key == ref.ep.signing.key
        assert taken > 400
        c = fast.ep.counters
        for key in (
            "bad_crc",
            "bad_prefix",
            "truncated",
            "unknown_id",
            "mavlink1",
            "other_target",
            "own_echo",
            "setpoint_rejected",
            "bad_frame",
        ):
            assert c.get(key, 0) > 0, key
        if firmware == "px4":
            assert fast.fw._px4_sp is not None
