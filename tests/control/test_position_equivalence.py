"""The scalar position step gives the same bits as the frozen array-based original."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.control import position as pc
from companion.control.attitude import AttitudeSetpoint
from companion.control.gains import load_gains, position_params
from companion.control.references import ReferenceSample
from tests.control import frozen_position
from uavcore.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[2]
CASES = 3000


def _params(name: str, mapping: pc.ThrustMapping) -> pc.PositionParams:
    gains = load_gains(ROOT / f"configs/gains/{name}.toml")
    return position_params(gains, load_airframe(ROOT / f"configs/vehicles/{name}.toml"), mapping)


def _random_case(
    rng: np.random.Generator,
) -> tuple[pc.PositionState, pc.PositionInput, float]:
    """State and input spanning hover, the error clamp, thrust and tilt limits, anti-windup."""
    scale = rng.choice([0.01, 0.5, 3.0, 20.0])
    ref = ReferenceSample(
        rng.normal(scale=20.0, size=3),
        rng.normal(scale=2.0, size=3),
        rng.normal(scale=rng.choice([0.1, 3.0, 15.0]), size=3),
        float(rng.uniform(-math.pi, math.pi)),
    )
    pos = ref.pos_ned_m + rng.normal(scale=scale, size=3)
    vel = rng.normal(scale=rng.choice([0.1, 2.0, 8.0]), size=3)
    state = pc.PositionState(rng.normal(scale=rng.choice([0.0, 0.3, 5.0]), size=3))
    return state, pc.PositionInput(pos, vel, ref), float(rng.choice([0.0, 0.005, 0.02, 0.08]))


def _fields(out: pc.PositionOutput) -> list[float]:
    sp = out.setpoint
    vals = [*sp.q_frd_to_ned.tolist(), sp.thrust_norm, sp.thrust_n or 0.0, out.tilt_rad]
    for a in (out.error_ned_m, out.force_cmd_ned_n, out.force_ned_n, out.vel_des_ned_m_s,
              out.chi1, out.chi2):  # fmt: skip
        vals += a.tolist()
    return vals + [float(s) for s in out.saturation]


@pytest.mark.parametrize("name", ["os4_plus", "x500_quadx"])
@pytest.mark.parametrize("mapping", ["max_thrust", "hover_thrust"])
def test_step_is_bitwise_the_original(name: str, mapping: pc.ThrustMapping) -> None:
    p = _params(name, mapping)
    rng = np.random.default_rng(20261215)
    limited = clamped = 0
    for _ in range(CASES):
        state, inp, dt = _random_case(rng)
        out, new = pc.step(p, state, inp, dt)
        ref_out, ref_new = frozen_position.step(p, state, inp, dt)
        got, want = _fields(out), _fields(ref_out)
        assert got == want  # bitwise (== on floats; no NaN can occur here)
        assert new.integral_ned_m_x_s.tolist() == ref_new.integral_ned_m_x_s.tolist()
        assert not new.integral_ned_m_x_s.flags.writeable
        assert not out.setpoint.q_frd_to_ned.flags.writeable
        assert out.setpoint.rates_ff_frd_rad_s is None
        limited += out.saturation != (0, 0, 0)
        clamped += bool(np.any(out.error_ned_m != inp.pos_ned_m - inp.reference.pos_ned_m))
    # the cases exercise the limits and the clamp, not only the unsaturated law
    assert limited > CASES // 10 and clamped > CASES // 10


def test_step_near_the_error_clamp_is_bitwise_the_original() -> None:
    """Horizontal errors within a few ulps of the clamp, where np.hypot decides."""
    p = _params("x500_quadx", "max_thrust")
    lim = p.error_limit_xy_m
    rng = np.random.default_rng(5)
    ref = ReferenceSample(np.zeros(3), np.zeros(3), np.zeros(3), 0.0)
    for _ in range(2000):
        a = rng.uniform(0.0, 2.0 * math.pi)
        r = lim * (1.0 + float(rng.choice([-1e-9, -1e-15, 0.0, 1e-16, 1e-12])))
        pos = np.array([r * math.cos(a), r * math.sin(a), 0.1])
        inp = pc.PositionInput(pos, np.zeros(3), ref)
        out, _ = pc.step(p, pc.reset(), inp, 0.02)
        ref_out, _ = frozen_position.step(p, pc.reset(), inp, 0.02)
        assert _fields(out) == _fields(ref_out)


def test_step_rejects_what_the_original_rejects() -> None:
    p = _params("x500_quadx", "max_thrust")
    ref = ReferenceSample(np.zeros(3), np.zeros(3), np.zeros(3), 0.0)
    inp = pc.PositionInput(np.zeros(3), np.zeros(3), ref)
    for dt in (-0.01, math.inf, math.nan):
        with pytest.raises(ValueError, match="dt_s"):
            frozen_position.step(p, pc.reset(), inp, dt)
        with pytest.raises(ValueError, match="dt_s"):
            pc.step(p, pc.reset(), inp, dt)


def test_of_quaternion_matches_the_validating_constructor() -> None:
    rng = np.random.default_rng(11)
    for _ in range(2000):
        q = (rng.normal(size=4) * rng.choice([1e-3, 1.0, 1e3])).tolist()
        t = float(rng.uniform(0.0, 1.0))
        fast = AttitudeSetpoint.of_quaternion(q, t, 12.5)
        slow = AttitudeSetpoint(np.array(q), t, None, 12.5)
        assert fast.q_frd_to_ned.tolist() == slow.q_frd_to_ned.tolist()
        assert not fast.q_frd_to_ned.flags.writeable
        assert (fast.thrust_norm, fast.rates_ff_frd_rad_s, fast.thrust_n) == (t, None, 12.5)
    for bad_q, bad_t, what in (
        ([math.nan, 0.0, 0.0, 1.0], 0.5, "finite"),
        ([0.0, 0.0, 0.0, 0.0], 0.5, "normalize"),
        ([1.0, 0.0, 0.0, 0.0], 1.5, "thrust_norm"),
    ):
        with pytest.raises(ValueError, match=what):
            AttitudeSetpoint(np.array(bad_q), bad_t)
        with pytest.raises(ValueError, match=what):
            AttitudeSetpoint.of_quaternion(bad_q, bad_t)
