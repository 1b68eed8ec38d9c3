"""The endpoint's SET_ATTITUDE_TARGET fast path (no message object) against pymavlink's path.

``receive.decode_set_attitude_target`` must give exactly the values pymavlink's parser
puts into the message, for exactly the datagrams that are one clean unsigned MAVLink 2
SET_ATTITUDE_TARGET frame; and an endpoint using it must end up where an endpoint that
parses everything with pymavlink does (counters, firmware state, replies, tlog), on the
random and hostile datagrams of test_receive_equivalence.
"""

from __future__ import annotations

import random
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.mavlink import endpoint as endpoint_module
from sitl_sim.mavlink.receive import SAT_BASE_PAYLOAD_LEN, decode_set_attitude_target
from tests.sitl_mavlink.test_receive_equivalence import (
    SYSID,
    Frames,
    _clients,
    _firmware_view,
    _frame,
    _pair,
    _parse,
)

_FIELDS = (
    "time_boot_ms", "q", "body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust",
    "target_system", "target_component", "type_mask",
)  # fmt: skip
"""the message's fields in wire order (the order of the fast path's tuple)"""


class _MostlyUnsignedFrames(Frames):
    """Frames with fewer SETUP_SIGNING messages: signing, once on, hides the fast path."""

    def message(self) -> Any:
        msg = super().message()
        signing = mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING
        while msg.get_msgId() == signing and self.rng.random() > 0.002:
            msg = super().message()
        return msg


def _as_fields(msg: Any) -> str:
    """A pymavlink SET_ATTITUDE_TARGET as the fast path's tuple, comparable with NaN."""
    values: list[Any] = []
    for name in _FIELDS:
        v = getattr(msg, name)
        values += list(v) if name == "q" else [v]
    return repr(tuple(values))


def _is_clean_setpoint(data: bytes, items: list[Any], rest: int) -> bool:
    """pymavlink read exactly one unsigned MAVLink 2 SET_ATTITUDE_TARGET, nothing else."""
    return (
        rest == 0
        and len(items) == 1
        and items[0].get_msgId() == mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
        and data[:1] == b"\xfd"
        and data[2] == 0
        and len(items[0].get_msgbuf()) == len(data)
        and data[1] <= SAT_BASE_PAYLOAD_LEN  # thrust_body bytes: the general path reads them
    )


def test_fast_decode_gives_pymavlinks_values_or_defers() -> None:
    frames = Frames(random.Random(31))
    taken = 0
    for _ in range(20000):
        data = frames.datagram()
        fields = decode_set_attitude_target(data)
        items, rest = _parse(data)
        if fields is None:
            assert not _is_clean_setpoint(data, items, rest), data.hex()
            continue
        taken += 1
        assert _is_clean_setpoint(data, items, rest), data.hex()
        assert repr(fields) == _as_fields(items[0]), data.hex()
    assert taken > 3000


def test_fast_decode_pads_the_payload_as_pymavlink_and_defers_extensions() -> None:
    rng = random.Random(3)
    for _ in range(3000):
        n = rng.choice((1, 5, 20, 38, 39, 40, 60, 255, rng.randint(1, 255)))
        payload = rng.randbytes(n)
        data = _frame(mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, payload, seq=rng.randrange(256))
        fields = decode_set_attitude_target(data)
        (msg,), rest = _parse(data)
        assert rest == 0
        if n > SAT_BASE_PAYLOAD_LEN:  # the thrust_body extension: not the fast path's
            assert fields is None
            continue
        assert fields is not None
        assert repr(fields) == _as_fields(msg)
        bad = _frame(mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, payload, crc_ok=False)
        assert decode_set_attitude_target(bad) is None
        assert decode_set_attitude_target(data[:-1]) is None
        assert decode_set_attitude_target(data + data) is None


@pytest.mark.sitl
@pytest.mark.parametrize("firmware", ["fake", "px4"])
def test_fast_setpoint_endpoint_agrees_with_pymavlink(
    firmware: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    frames = _MostlyUnsignedFrames(random.Random(77 if firmware == "fake" else 78))
    fast_sat = endpoint_module.decode_set_attitude_target
    fast_datagram = endpoint_module.decode_datagram
    for fast, ref in _pair(firmware):
        taken = 0
        for i in range(2500):
            data = frames.datagram()
            now_s = 0.02 * (i + 1)
            taken += fast.ep.signing.key is None and fast_sat(data) is not None
            monkeypatch.setattr(endpoint_module, "decode_set_attitude_target", fast_sat)
            monkeypatch.setattr(endpoint_module, "decode_datagram", fast_datagram)
            n_fast = fast.feed(data, now_s)
            monkeypatch.setattr(endpoint_module, "decode_set_attitude_target", lambda _d: None)
            monkeypatch.setattr(endpoint_module, "decode_datagram", lambda _d: None)
            n_ref = ref.feed(data, now_s)
            assert n_fast == n_ref, (i, data.hex())
            assert fast.ep.counters == ref.ep.counters, (i, data.hex())
            assert _firmware_view(fast.fw) == _firmware_view(ref.fw), (i, data.hex())
            assert fast.ep.last_setpoint_time_boot_ms == ref.ep.last_setpoint_time_boot_ms
            assert fast.ep.last_setpoint_now_s == ref.ep.last_setpoint_now_s
        assert fast.replies == ref.replies
        assert fast.tlog.records == ref.tlog.records
        assert _clients(fast.ep) == _clients(ref.ep)
        assert fast.ep.signing.key == ref.ep.signing.key
        assert taken > 300, taken
        c = fast.ep.counters
        for key in ("own_echo", "other_target", "setpoint_rejected"):
            assert c.get(key, 0) > 0, key
        if firmware == "px4":
            assert fast.fw._px4_sp is not None


def test_sysid_of_the_test_endpoint() -> None:
    assert SYSID == 1  # the echo frames above are "from" the endpoint: own echoes
