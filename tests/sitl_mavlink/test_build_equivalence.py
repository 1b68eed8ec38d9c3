"""The per-frame telemetry build gives the frozen reference encoder's bytes exactly.

``test_build_reference.ReferenceEncoder`` is the encoder as it was before the
derived values were shared per frame and messages were framed from their
constructor arguments. For random and hostile vehicle states (NaN, inf, huge
values, float32 and list inputs, wrong sizes), random battery and attitude-target
states and both personas, every message must pack to the same bytes, through both
``build`` + pymavlink and ``build_args`` + ``FrameEncoder.frame_args``, and raise
exactly where the reference raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from sitl_sim.firmware.api import (
    AttitudeTargetIn,
    BatteryState,
    HeartbeatFields,
    LandedState,
    MavState,
    Persona,
)
from sitl_sim.mavlink.framing import FrameEncoder
from sitl_sim.mavlink.streams import STREAMABLE
from sitl_sim.mavlink.telemetry import (
    TelemetryEncoder,
    TelemetrySnapshot,
    clamp_int,
    euler_from_quat,
)
from tests.sitl_mavlink import HOME, mavlink2
from tests.sitl_mavlink import test_build_reference as ref
from uavcore.geo import GeoPoint

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # hostile values

IDS = sorted(STREAMABLE | {mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 12345})
HOSTILE = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e12, -1e12, 0.0, -0.0, 2.5, -2.5]


@dataclass
class StubFirmware:
    """The firmware calls the encoder makes, with values the test sets."""

    persona: Persona
    hb: HeartbeatFields
    bat: BatteryState
    landed: LandedState
    target: AttitudeTargetIn | None

    def heartbeat(self) -> HeartbeatFields:
        return self.hb

    def battery(self) -> BatteryState:
        return self.bat

    def landed_state(self) -> LandedState:
        return self.landed

    def last_attitude_target(self) -> AttitudeTargetIn | None:
        return self.target


def _value(rng: np.random.Generator, scale: float, p_hostile: float) -> float:
    if rng.random() < p_hostile:
        return float(HOSTILE[rng.integers(len(HOSTILE))])
    return float(rng.uniform(-scale, scale))


def _vector(rng: np.random.Generator, n: int, scale: float, p_hostile: float) -> Any:
    """``n`` values as float64 array (mostly), float32 array, list or (1, n) array."""
    v = np.array([_value(rng, scale, p_hostile) for _ in range(n)])
    kind = rng.integers(10)
    if kind == 0:
        return v.astype(np.float32)
    if kind == 1:
        return v.tolist()
    if kind == 2:
        return v.reshape(1, n)
    if kind == 3 and rng.random() < p_hostile:
        return v[: n - 1]  # wrong size: the builders that read it raise
    return v


def _snapshot(rng: np.random.Generator, t: float, p_hostile: float) -> TelemetrySnapshot:
    q = rng.normal(size=4)
    q = q / np.linalg.norm(q)
    if rng.random() < p_hostile:
        q[rng.integers(4)] = HOSTILE[rng.integers(len(HOSTILE))]
    if rng.random() < 0.05:  # gimbal lock: |sin(pitch)| at or just past 1
        q = np.array([1.0, 0.0, 1.0, 0.0]) / math.sqrt(2.0) * float(rng.uniform(0.999, 1.001))
    n_pwm, n_act = int(rng.integers(0, 20)), int(rng.integers(0, 36))
    return TelemetrySnapshot(
        time_s=t,
        pos_ned_m=_vector(rng, 3, 5000.0, p_hostile),
        vel_ned_m_s=_vector(rng, 3, 40.0, p_hostile),
        q_frd_to_ned=q if rng.random() > p_hostile else _vector(rng, 4, 1.0, p_hostile),
        rates_frd_rad_s=_vector(rng, 3, 5.0, p_hostile),
        servo_pwm_us=(
            rng.uniform(800.0, 2200.0, 4)
            if rng.random() > p_hostile
            else np.array([_value(rng, 1e5, 0.5) for _ in range(n_pwm)])
        ),
        actuator_norm=(
            rng.uniform(0.0, 1.0, 4)
            if rng.random() > p_hostile
            else np.array([_value(rng, 2.0, 0.5) for _ in range(n_act)])
        ),
    )


def _firmware(rng: np.random.Generator, persona: Persona, p_hostile: float) -> StubFirmware:
    target = None
    if rng.random() < 0.8:
        target = AttitudeTargetIn(
            int(rng.integers(0, 300)),
            int(rng.integers(0, 256)),
            tuple(_value(rng, 1.0, p_hostile) for _ in range(4)),  # type: ignore[arg-type]
            tuple(_value(rng, 3.0, p_hostile) for _ in range(3)),  # type: ignore[arg-type]
            _value(rng, 1.0, p_hostile),
        )
    return StubFirmware(
        persona,
        HeartbeatFields(
            autopilot=12 if persona == Persona.PX4 else 3,
            base_mode=int(rng.integers(0, 1024)),
            custom_mode=int(rng.integers(0, 2**40)),
            system_status=list(MavState)[int(rng.integers(len(MavState)))],
            armed=bool(rng.integers(2)),
            mode_name="X",
        ),
        BatteryState(
            voltage_v=_value(rng, 30.0, p_hostile),
            current_a=_value(rng, 400.0, p_hostile),
            remaining_frac=_value(rng, 1.2, p_hostile),
            cells=int(rng.integers(-2, 20)),
            consumed_mah=_value(rng, 1e4, p_hostile),
        ),
        list(LandedState)[int(rng.integers(len(LandedState)))],
        target,
    )


def _pack(msg: Any, seq: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    mav.seq = seq
    return bytes(msg.pack(mav))


def _outcome(fn: Any) -> tuple[str, Any]:
    try:
        return "ok", fn()
    except Exception as exc:  # the endpoint catches these: they must match
        return "raised", type(exc).__name__


@pytest.mark.parametrize("persona", [Persona.PX4, Persona.ARDUPILOT])
@pytest.mark.parametrize("p_hostile", [0.0, 0.3])
def test_messages_match_the_reference_bit_for_bit(persona: Persona, p_hostile: float) -> None:
    rng = np.random.default_rng(17 + int(persona == Persona.PX4) + int(p_hostile * 10))
    framer = FrameEncoder(7, 1)
    compared = raised = 0
    for frame in range(400):
        home = GeoPoint(float(rng.uniform(-89, 89)), float(rng.uniform(-179, 179)), 500.0)
        if frame % 50 == 0:
            home = GeoPoint(*HOME)
        fw = _firmware(rng, persona, p_hostile)
        old = ref.ReferenceEncoder(7, persona, fw, home)  # type: ignore[arg-type]
        new = TelemetryEncoder(7, persona, fw, home)  # type: ignore[arg-type]
        t = float(rng.uniform(0.0, 3e4)) if rng.random() > p_hostile else _value(rng, 1e13, 1.0)
        snap = _snapshot(rng, t, p_hostile)
        old.begin(t, snap)
        new.begin(t, snap)
        for msgid in [*rng.permutation(IDS), *IDS]:  # twice: the cache must not change them
            seq = int(rng.integers(256))
            want = _outcome(lambda mid=int(msgid), e=old: e.build(mid))
            got = _outcome(lambda mid=int(msgid), e=new: e.build_args(mid))
            got_msg = _outcome(lambda mid=int(msgid), e=new: e.build(mid))
            assert want[0] == got[0] == got_msg[0], (msgid, want, got)
            if want[0] == "raised" or want[1] is None:
                assert got[1] == want[1] and got_msg[1] == want[1], msgid
                raised += want[0] == "raised"
                continue
            cls, args = got[1]
            assert cls is type(want[1]) is type(got_msg[1])
            want_frame = _outcome(lambda m=want[1], s=seq: _pack(m, s))
            assert (
                _outcome(lambda c=cls, a=args, s=seq: framer.frame_args(c, a, s))[0]
                == (want_frame[0])
            ), msgid
            assert _outcome(lambda m=got_msg[1], s=seq: _pack(m, s)) == want_frame, msgid
            if want_frame[0] == "ok":
                assert framer.frame_args(cls, args, seq) == want_frame[1], (cls.msgname, args)
                compared += 1
    assert compared > 5000
    if p_hostile:
        assert raised > 50  # the hostile states do reach the error paths


def test_clamp_int_matches_the_reference() -> None:
    rng = np.random.default_rng(3)
    bounds = [(0, 65534), (-1, 32767), (0, 100), (-(2**31), 2**31 - 1), (0, 2**63 - 1)]
    bounds += [(0, 2**32 - 1), (0, 35999), (0, 359), (-32768, 32767)]
    values = [*HOSTILE, 0.5, 1.5, -0.5, -1.5, 65534.5, 65534.4, 65535.0, 2.0**63, 2.0**63 - 1024]
    values += [2.0**31 - 0.5, 2.0**31 - 1.5, -(2.0**31) - 0.5, 35999.5, 359.5, 100.5, -1.5, -0.6]
    values += [float(x) for x in rng.uniform(-1e5, 1e5, 2000)]
    values += [float(x) for x in rng.uniform(-3e9, 3e9, 2000)]
    values += [float(np.float32(x)) for x in rng.uniform(-100, 100, 500)]
    for lo, hi in bounds:
        for x in [*values, float(lo), float(hi), lo - 0.5, hi + 0.5, lo + 0.5, hi - 0.5]:
            for nan in (0, -1, 65535):
                want = ref.clamp_int(x, lo, hi, nan)
                got = clamp_int(x, lo, hi, nan)
                assert got == want and type(got) is int, (x, lo, hi)
    assert clamp_int(np.float64(2.5), 0, 10) == 2 and clamp_int(7, 0, 5) == 5


def _same_float(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (
        a == b and math.copysign(1, a) == math.copysign(1, b)
    )


def test_euler_matches_the_reference() -> None:
    rng = np.random.default_rng(5)
    qs = [rng.normal(size=4) for _ in range(3000)]
    qs = [q / np.linalg.norm(q) for q in qs]
    qs += [q * 1.01 for q in qs[:500]] + [q * 0.99 for q in qs[:500]]
    qs += [np.array([1.0, 0.0, 1.0, 0.0]) / math.sqrt(2.0) * s for s in (0.999, 1.0, 1.001)]
    qs += [np.array([1.0, 0.0, -1.0, 0.0]) / math.sqrt(2.0) * s for s in (0.999, 1.0, 1.001)]
    for v in HOSTILE:
        for i in range(4):
            q = np.array([0.7, 0.1, 0.5, -0.3])
            q[i] = v
            qs.append(q)
    for q in qs:
        want, got = ref.euler_from_quat(q), euler_from_quat(q)
        assert all(_same_float(a, b) for a, b in zip(want, got, strict=True)), (q, want, got)
