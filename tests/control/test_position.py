"""Position controller: thrust vector, limits, yaw, hover, thrust mapping, anti-windup."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import position as pc
from companion.control.gains import load_gains, position_params
from companion.control.references import HoverReference, ReferenceSample
from uavcore import rotation as rot
from uavcore.airframe import GRAVITY_M_S2, Airframe, load_airframe

ROOT = Path(__file__).resolve().parents[2]


def airframe(name: str = "os4_plus") -> Airframe:
    return load_airframe(ROOT / f"configs/vehicles/{name}.toml")


def params(name: str = "os4_plus", mapping: pc.ThrustMapping = "max_thrust") -> pc.PositionParams:
    return position_params(load_gains(ROOT / f"configs/gains/{name}.toml"), airframe(name), mapping)


def ref_at(pos: tuple[float, float, float], yaw: float = 0.0) -> ReferenceSample:
    return ReferenceSample(np.array(pos), np.zeros(3), np.zeros(3), yaw)


def one_step(
    p: pc.PositionParams,
    pos: tuple[float, float, float],
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ref: ReferenceSample | None = None,
    state: pc.PositionState | None = None,
) -> tuple[pc.PositionOutput, pc.PositionState]:
    ref = ref_at((0.0, 0.0, -10.0)) if ref is None else ref
    inp = pc.PositionInput(np.array(pos), np.array(vel), ref)
    return pc.step(p, pc.reset() if state is None else state, inp, 0.01)


def thrust_axis_ned(q: np.ndarray) -> np.ndarray:
    """Direction of the rotor thrust (body -z) in NED."""
    return rot.rotate_vector(q, [0.0, 0.0, -1.0])


@pytest.mark.parametrize("name", ["os4_plus", "x500_quadx"])
@pytest.mark.parametrize("mapping", ["max_thrust", "hover_thrust"])
def test_hover_gives_hover_thrust(name: str, mapping: pc.ThrustMapping) -> None:
    p = params(name, mapping)
    out, state = one_step(p, (0.0, 0.0, -10.0))
    af = airframe(name)
    assert out.setpoint.thrust_n == pytest.approx(af.body.mass_kg * GRAVITY_M_S2, rel=1e-12)
    assert out.setpoint.thrust_norm == pytest.approx(af.hover_thrust_norm, rel=1e-12)
    assert rot.quat_angle_rad(out.setpoint.q_frd_to_ned, rot.IDENTITY_QUAT) < 1e-12
    assert out.saturation == (0, 0, 0)
    np.testing.assert_array_equal(state.integral_ned_m_x_s, np.zeros(3))


def test_hover_thrust_mapping_uses_given_hover_value() -> None:
    gains = load_gains(ROOT / "configs/gains/x500_quadx.toml")
    p = position_params(gains, airframe("x500_quadx"), "hover_thrust", hover_thrust_norm=0.42)
    out, _ = one_step(p, (0.0, 0.0, -10.0))
    assert out.setpoint.thrust_norm == pytest.approx(0.42)
    # twice the weight maps to twice the hover throttle in this mapping
    assert pc.thrust_norm_from_newtons(p, 2 * p.mass_kg * GRAVITY_M_S2) == pytest.approx(0.84)
    pm = params("x500_quadx", "max_thrust")
    assert pc.thrust_norm_from_newtons(pm, 10.0) == pytest.approx(
        10.0 / airframe("x500_quadx").max_thrust_n
    )


def test_thrust_direction_and_magnitude_small_error() -> None:
    p = params()
    # 0.5 m south of and 0.2 m below the target: must accelerate north and up
    out, _ = one_step(p, (-0.5, 0.0, -9.8))
    f = out.force_ned_n
    m, g = p.mass_kg, GRAVITY_M_S2
    np.testing.assert_allclose(f, [m * p.x.kp * 0.5, 0.0, -m * (g + p.z.kp * 0.2)], rtol=1e-12)
    np.testing.assert_allclose(
        thrust_axis_ned(out.setpoint.q_frd_to_ned), f / np.linalg.norm(f), atol=1e-12
    )
    assert out.setpoint.thrust_n == pytest.approx(float(np.linalg.norm(f)))
    roll, pitch, yaw = rot.euler_zyx_from_quat(out.setpoint.q_frd_to_ned)
    assert pitch < 0.0 and abs(roll) < 1e-12 and abs(yaw) < 1e-12  # nose down to go north


def test_reference_feed_forward() -> None:
    p = params()
    ref = ReferenceSample(
        np.array([0.0, 0.0, -10.0]), np.array([0.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.0
    )
    out, _ = one_step(p, (0.0, 0.0, -10.0), vel=(0.0, 2.0, 0.0), ref=ref)
    # on the reference: force = m (a_ref - g e_z)
    np.testing.assert_allclose(
        out.force_ned_n, p.mass_kg * np.array([0.0, 1.0, -GRAVITY_M_S2]), atol=1e-12
    )
    roll = rot.euler_zyx_from_quat(out.setpoint.q_frd_to_ned)[0]
    assert roll == pytest.approx(math.atan2(1.0, GRAVITY_M_S2), abs=1e-12)  # right wing down


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(*[st.floats(-200.0, 200.0)] * 3),
    st.tuples(*[st.floats(-30.0, 30.0)] * 3),
    st.floats(-math.pi, math.pi),
    st.sampled_from(["os4_plus", "x500_quadx"]),
)
def test_limits_and_yaw_always_respected(
    pos: tuple[float, float, float], vel: tuple[float, float, float], yaw: float, name: str
) -> None:
    p = params(name)
    out, _ = one_step(p, pos, vel, ref_at((0.0, 0.0, -10.0), yaw))
    q = out.setpoint.q_frd_to_ned
    axis = thrust_axis_ned(q)
    tilt = math.acos(min(1.0, -axis[2]))
    assert tilt <= p.max_tilt_rad + 1e-9
    assert out.tilt_rad == pytest.approx(tilt, abs=1e-7)
    t = out.setpoint.thrust_n
    assert t is not None and p.thrust_min_n - 1e-9 <= t <= p.thrust_max_n + 1e-9
    assert 0.0 <= out.setpoint.thrust_norm <= 1.0
    assert abs(rot.wrap_pi(rot.yaw_from_quat(q) - yaw)) < 1e-9
    np.testing.assert_allclose(axis * t, out.force_ned_n, atol=1e-9 * max(1.0, t))


def test_far_horizontal_error_saturates_tilt_but_keeps_altitude_force() -> None:
    p = params()
    out, _ = one_step(p, (-100.0, -50.0, -10.0))
    assert out.tilt_rad == pytest.approx(p.max_tilt_rad)
    assert -out.force_ned_n[2] == pytest.approx(p.mass_kg * GRAVITY_M_S2)  # vertical first
    h = out.force_ned_n[:2]
    np.testing.assert_allclose(h / np.linalg.norm(h), np.array([2.0, 1.0]) / math.sqrt(5.0))
    assert out.saturation[:2] == (1, 1) and out.saturation[2] == 0


def test_climb_and_fall_saturate_thrust() -> None:
    p = params()
    out, _ = one_step(p, (0.0, 0.0, 100.0), vel=(0.0, 0.0, 10.0))  # far below, sinking
    assert out.setpoint.thrust_n == pytest.approx(p.thrust_max_n)
    assert out.saturation[2] == -1  # z force clipped above the (negative) command
    out, _ = one_step(p, (0.0, 0.0, -200.0), vel=(0.0, 0.0, -10.0))  # far above, rising
    assert out.setpoint.thrust_n == pytest.approx(p.thrust_min_n)
    assert out.saturation[2] == 1


def test_error_clamp() -> None:
    p = params()
    out, _ = one_step(p, (-30.0, 40.0, 90.0))
    np.testing.assert_allclose(out.error_ned_m, [-30.0 * 4 / 50, 40.0 * 4 / 50, 2.5])
    out, _ = one_step(p, (-1.0, 2.0, -9.0))
    np.testing.assert_allclose(out.error_ned_m, [-1.0, 2.0, 1.0])


def test_integrator_frozen_while_saturated_and_clamped() -> None:
    p = params()
    st0 = pc.PositionState(np.array([0.5, -0.5, 0.0]))
    # far south-west: x, y tilt-saturated toward north-east with e < 0: integrating
    # would grow the command further, so both are frozen
    out, st1 = one_step(p, (-100.0, -100.0, -10.0), state=st0)
    assert out.saturation[:2] == (1, 1)
    np.testing.assert_array_equal(st1.integral_ned_m_x_s, [0.5, -0.5, 0.0])
    # saturated north by a fast southward velocity while north of the target (e > 0):
    # integrating e lowers the command, so it is integrated
    out, st2 = one_step(p, (1.0, 0.0, -10.0), vel=(-50.0, 0.0, 0.0), state=st0)
    assert out.saturation[0] == 1
    assert st2.integral_ned_m_x_s[0] == pytest.approx(0.5 + 0.01)
    # unsaturated small error integrates, and the clamp holds
    st = pc.reset()
    for _ in range(5000):
        _, st = one_step(p, (-0.5, 0.0, -10.0), state=st)
    assert st.integral_ned_m_x_s[0] == pytest.approx(-p.integral_limit_m_x_s[0])


def simulate_point_mass(
    p: pc.PositionParams,
    target: tuple[float, float, float],
    t_end: float,
    disturbance_m_s2: np.ndarray | None = None,
) -> np.ndarray:
    """Point mass driven by the commanded thrust vector (ideal attitude loop), 100 Hz."""
    x = np.array([0.0, 0.0, -10.0])
    v = np.zeros(3)
    state = pc.reset()
    dist = np.zeros(3) if disturbance_m_s2 is None else disturbance_m_s2
    dt = 0.01
    ref = ref_at(target)
    xs = []
    for _ in range(int(t_end / dt)):
        out, state = pc.step(p, state, pc.PositionInput(x, v, ref), dt)
        a = out.force_ned_n / p.mass_kg + np.array([0.0, 0.0, GRAVITY_M_S2]) + dist
        x = x + v * dt + 0.5 * a * dt * dt
        v = v + a * dt
        xs.append(x)
    return np.array(xs)


def test_large_step_recovers_without_big_overshoot() -> None:
    p = params()
    xs = simulate_point_mass(p, (40.0, 0.0, -10.0), 40.0)
    assert xs[:, 0].max() - 40.0 < 1.5  # < 4 % of the step (error clamp + anti-windup)
    assert abs(xs[-1, 0] - 40.0) < 0.05
    assert np.abs(xs[:, 2] + 10.0).max() < 0.5  # altitude held while tilted


def test_integrator_removes_wind_offset() -> None:
    p = params()
    wind = np.array([0.8, -0.5, 0.0])  # m/s^2 unknown to the controller
    xs = simulate_point_mass(p, (0.0, 0.0, -10.0), 60.0, disturbance_m_s2=wind)
    np.testing.assert_allclose(xs[-1, :2], [0.0, 0.0], atol=0.02)


def test_hover_reference_holds() -> None:
    p = params()
    out, _ = one_step(p, (1.0, 2.0, -5.0), ref=HoverReference((1.0, 2.0, -5.0), 0.3).sample(7.0))
    assert rot.yaw_from_quat(out.setpoint.q_frd_to_ned) == pytest.approx(0.3)
    assert out.setpoint.thrust_n == pytest.approx(p.mass_kg * GRAVITY_M_S2)


def test_params_validation() -> None:
    p = params()
    with pytest.raises(ValueError, match="max_tilt_rad"):
        pc.PositionParams(p.x, p.y, p.z, 1.0, 2.0, 1.0, 20.0, 20.0, 0.5)
    with pytest.raises(ValueError, match="thrust_min_n"):
        pc.PositionParams(p.x, p.y, p.z, 1.0, 0.5, 0.0, 20.0, 20.0, 0.5)
    with pytest.raises(ValueError, match="force_ned_n"):
        pc.attitude_from_thrust(np.array([1.0, 0.0, 1.0]), 0.0)
