"""SET_ATTITUDE_TARGET's ``thrust_body`` extension reaches the PX4 persona's firmware.

The pymavlink dialect in use has no ``thrust_body`` field, so its message drops the
extension's bytes. Before this was read from the frame, a target with THRUST_BODY_SET
(type_mask bit 5) was flown at zero thrust whatever it asked for. These tests build the
frames by hand (base payload, then float[3]) and check what the firmware flies, on the
endpoint's fast path (which defers such frames) and on the pymavlink path alike.
"""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_sim.firmware.api import TYPE_MASK_THRUST_BODY_SET
from sitl_sim.mavlink import endpoint as endpoint_module
from sitl_sim.mavlink.receive import (
    SAT_BASE_PAYLOAD_LEN,
    decode_set_attitude_target,
    set_attitude_target_thrust_body,
)
from tests.sitl_firmware.sim import make_firmware
from tests.sitl_mavlink.test_receive_equivalence import Side, _frame
from uavcore.mavlink_frames import SIGNATURE_LEN

SAT = mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
RATES_IGNORED = 7


def _payload(type_mask: int, thrust: float, thrust_body: tuple[float, float, float]) -> bytes:
    """SET_ATTITUDE_TARGET's payload with the extension, trailing zeros trimmed (MAVLink 2)."""
    base = struct.pack(
        "<I4fffffBBB", 1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, thrust, 1, 1, type_mask
    )
    assert len(base) == SAT_BASE_PAYLOAD_LEN
    return (base + struct.pack("<3f", *thrust_body)).rstrip(b"\x00")


def test_thrust_body_is_read_from_the_frame() -> None:
    tb = (0.25, -0.5, -0.625)  # exact in float32
    frame = _frame(SAT, _payload(RATES_IGNORED | TYPE_MASK_THRUST_BODY_SET, 0.0, tb))
    assert set_attitude_target_thrust_body(frame) == tb
    # the signature block after the CRC is not part of the payload
    signed = frame + bytes(SIGNATURE_LEN)
    assert set_attitude_target_thrust_body(signed) == tb


@pytest.mark.parametrize("cut", [0, 1, 4, 8, 11])
def test_a_cut_extension_reads_as_zeros(cut: int) -> None:
    full = _payload(RATES_IGNORED, 0.5, (0.0, 0.0, 0.0)).ljust(SAT_BASE_PAYLOAD_LEN, b"\0")
    ext = struct.pack("<3f", 1.0, 2.0, 3.0)
    frame = _frame(SAT, full + ext[:cut])
    want = struct.unpack("<3f", ext[:cut] + bytes(12 - cut))
    assert set_attitude_target_thrust_body(frame) == want


def test_mavlink1_and_short_frames_have_no_extension() -> None:
    v1 = b"\xfe" + bytes(40)
    assert set_attitude_target_thrust_body(v1) == (0.0, 0.0, 0.0)
    assert set_attitude_target_thrust_body(b"\xfd\x05") == (0.0, 0.0, 0.0)


def test_the_fast_path_defers_frames_with_the_extension() -> None:
    with_ext = _frame(SAT, _payload(RATES_IGNORED | 32, 0.0, (0.0, 0.0, -0.5)))
    without = _frame(SAT, _payload(RATES_IGNORED, 0.5, (0.0, 0.0, 0.0)))
    assert decode_set_attitude_target(with_ext) is None
    assert decode_set_attitude_target(without) is not None


@pytest.mark.sitl
@pytest.mark.parametrize("fast", [True, False])
def test_px4_flies_thrust_body_with_thrust_body_set(
    fast: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    if not fast:
        monkeypatch.setattr(endpoint_module, "decode_set_attitude_target", lambda _d: None)
        monkeypatch.setattr(endpoint_module, "decode_datagram", lambda _d: None)
    side = Side(make_firmware("px4"))
    try:
        # thrust says 0.9; THRUST_BODY_SET says fly -thrust_body[2] = 0.625 instead
        mask = RATES_IGNORED | TYPE_MASK_THRUST_BODY_SET
        side.feed(_frame(SAT, _payload(mask, 0.9, (0.0, 0.0, -0.625))), 1.0)
        sp = side.fw._px4_sp
        assert sp is not None and sp.thrust_norm == 0.625
        # without the bit, the thrust field counts and thrust_body is ignored
        side.feed(_frame(SAT, _payload(RATES_IGNORED, 0.4, (0.0, 0.0, -0.625))), 1.02)
        assert side.fw._px4_sp.thrust_norm == pytest.approx(0.4)
        # a thrust_body out of range or not finite is rejected, the last target kept
        rejected = side.ep.counters.get("setpoint_rejected", 0)
        for bad in ((0.0, 0.0, 0.5), (0.0, 0.0, math.nan), (math.inf, 0.0, -0.5)):
            side.feed(_frame(SAT, _payload(mask, 0.4, bad)), 1.04)
        assert side.ep.counters.get("setpoint_rejected", 0) == rejected + 3
        assert side.fw._px4_sp.thrust_norm == pytest.approx(0.4)
    finally:
        side.close()
