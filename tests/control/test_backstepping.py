"""The per-axis backstepping-PID law: eq 23, Hurwitz, Lyapunov, saturation and anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import backstepping as bs

pos = st.floats(0.05, 50.0, allow_nan=False)
nonneg = st.floats(0.0, 50.0, allow_nan=False)


def closed_loop_row(k1: float, k2: float, c1: float, c2: float) -> np.ndarray:
    """e_ddot as a row over (int e, e, e_dot), derived from the chi definitions only.

    chi1 = a . z and chi2 = b . z with z = (I, e, e_dot); d/dt z = (e, e_dot, e_ddot).
    Requiring d(chi2)/dt = -c2 chi2 - k1 chi1 gives
    b0 e + b1 e_dot + b2 e_ddot = (-c2 b - k1 a) . z.
    """
    a = np.array([k2, k1, 0.0])  # chi1 = k1 e + k2 I
    # chi2 = rate - rate_des = e_dot + (k2/k1) e + (c1/k1) chi1
    b = np.array([0.0, k2 / k1, 1.0]) + (c1 / k1) * a
    rhs = -c2 * b - k1 * a
    # b0 * e + b1 * e_dot moves to the right-hand side: shift by one state slot
    rhs = rhs - np.array([0.0, b[0], b[1]])
    return rhs / b[2]


@given(pos, nonneg, pos, pos)
def test_eq23_identity(k1: float, k2: float, c1: float, c2: float) -> None:
    g = bs.AxisGains(k1, k2, c1, c2)
    row = closed_loop_row(k1, k2, c1, c2)
    np.testing.assert_allclose(row, [-g.ki, -g.kp, -g.kd], rtol=1e-9, atol=1e-9)


@given(pos, st.floats(0.05, 50.0), pos, pos)
def test_characteristic_polynomial_is_hurwitz(k1: float, k2: float, c1: float, c2: float) -> None:
    g = bs.AxisGains(k1, k2, c1, c2)
    roots = np.roots([1.0, g.kd, g.kp, g.ki])
    assert np.all(roots.real < 0.0), roots
    # Routh-Hurwitz for a cubic, independently of root finding
    assert g.kd > 0 and g.ki > 0 and g.kd * g.kp > g.ki


@settings(max_examples=50)
@given(st.floats(0.5, 30.0), st.floats(0.3, 2.0), st.floats(0.0, 5.0))
def test_gains_from_poles_places_poles(wn: float, zeta: float, p: float) -> None:
    """eq 23's polynomial equals the wanted one, (s^2 + 2 zeta wn s + wn^2)(s + p).

    Coefficients are compared rather than sorted roots: root order is ill-defined when
    two roots share a real part up to rounding.
    """
    g = bs.gains_from_poles(wn, zeta, p)
    if p > 0:
        want = [2 * zeta * wn + p, wn * wn + 2 * zeta * wn * p, wn * wn * p]
        # atol: a subnormal p (hypothesis draws 5e-324) rounds ki by a whole ulp
        np.testing.assert_allclose([g.kd, g.kp, g.ki], want, rtol=1e-9, atol=1e-300)
    else:
        np.testing.assert_allclose(
            [g.kd, g.kp, g.ki], [2 * zeta * wn, wn * wn, 0.0], rtol=1e-9, atol=1e-12
        )


@settings(max_examples=50)
@given(pos, st.floats(0.05, 20.0), pos, pos)
def test_gains_from_pid_round_trip(k1: float, k2: float, c1: float, c2: float) -> None:
    g = bs.AxisGains(k1, k2, c1, c2)
    h = bs.gains_from_pid(g.kp, g.ki, g.kd)
    np.testing.assert_allclose([h.kp, h.ki, h.kd], [g.kp, g.ki, g.kd], rtol=1e-6)


def test_gains_from_pid_rejects_unstable() -> None:
    with pytest.raises(ValueError, match="not Hurwitz"):
        bs.gains_from_pid(1.0, 10.0, 1.0, axis="roll")  # kd*kp < ki


@pytest.mark.parametrize(
    ("field", "value"), [("k1", 0.0), ("k1", -1.0), ("k2", -0.1), ("c1", 0.0), ("c2", -2.0)]
)
def test_invalid_gains_rejected_naming_axis_and_value(field: str, value: float) -> None:
    kw = {"k1": 1.0, "k2": 0.5, "c1": 1.0, "c2": 1.0, field: value}
    with pytest.raises(ValueError) as exc:
        bs.AxisGains(**kw, axis="pitch")
    msg = str(exc.value)
    assert msg.startswith(f"{field}: ")
    assert "pitch" in msg and repr(value) in msg


def test_pd_when_k2_zero() -> None:
    g = bs.AxisGains(2.0, 0.0, 1.0, 3.0)
    assert g.is_pd and g.ki == 0.0
    assert g.kp == pytest.approx(4.0 + 3.0) and g.kd == pytest.approx(4.0)
    s = bs.integrate(g, bs.AxisState(0.0), 1.0, 0.1)
    assert s.integral == 0.0


def test_virtual_control_eq13() -> None:
    g = bs.AxisGains(2.0, 1.0, 3.0, 4.0)
    st_ = bs.AxisState(0.5)
    t = bs.law(g, st_, bs.AxisInput(error=0.2, rate=0.7, rate_ff=0.3))
    chi1 = 2.0 * 0.2 + 1.0 * 0.5
    assert t.chi1 == pytest.approx(chi1)
    assert t.rate_des == pytest.approx(0.3 - 0.5 * 0.2 - 1.5 * chi1)
    assert t.chi2 == pytest.approx(0.7 - t.rate_des)


def test_derivative_on_measured_rate_no_kick() -> None:
    """A set-point step changes e but not e_dot: the D term does not spike."""
    g = bs.AxisGains(2.0, 0.0, 1.0, 1.0)
    a = bs.law(g, bs.AxisState(), bs.AxisInput(error=0.0, rate=0.0))
    b = bs.law(g, bs.AxisState(), bs.AxisInput(error=-1.0, rate=0.0))  # step of +1 in x_des
    assert b.accel_cmd - a.accel_cmd == pytest.approx(g.kp)


def simulate_axis(
    params: bs.AxisParams,
    x0: float,
    target: float,
    t_end: float,
    dt: float = 1e-3,
    mass: float = 1.5,
    coupling: float = 0.0,
) -> dict[str, np.ndarray]:
    """Double integrator m x_ddot = u + m*coupling, exact ZOH integration of u."""
    x, v = x0, 0.0
    state = bs.reset()
    log: dict[str, list[float]] = {k: [] for k in ("t", "x", "chi1", "chi2", "I", "u", "sat")}
    for k in range(round(t_end / dt)):
        inp = bs.AxisInput(error=x - target, rate=v, coupling=coupling, inertia=mass)
        out, state = bs.step(params, state, inp, dt)
        a = out.u / mass + coupling
        x += v * dt + 0.5 * a * dt * dt
        v += a * dt
        for key, val in (
            ("t", k * dt),
            ("x", x),
            ("chi1", out.terms.chi1),
            ("chi2", out.terms.chi2),
            ("I", state.integral),
            ("u", out.u),
            ("sat", out.saturation),
        ):
            log[key].append(val)
    return {k: np.array(v_) for k, v_ in log.items()}


def test_lyapunov_derivative_identity_on_double_integrator() -> None:
    g = bs.AxisGains(k1=3.0, k2=2.0, c1=2.0, c2=4.0)
    params = bs.AxisParams(g)
    dt = 1e-4
    log = simulate_axis(params, x0=1.0, target=0.0, t_end=2.0, dt=dt, coupling=-9.8)
    chi1, chi2 = log["chi1"], log["chi2"]
    v2 = np.array([bs.lyapunov_v2(a, b) for a, b in zip(chi1, chi2, strict=True)])
    v2_dot_num = np.gradient(v2, dt)
    v2_dot = np.array([bs.lyapunov_v2_dot(g, a, b) for a, b in zip(chi1, chi2, strict=True)])
    sl = slice(5, -5)
    np.testing.assert_allclose(v2_dot_num[sl], v2_dot[sl], atol=2e-3 * np.max(np.abs(v2_dot)))
    assert np.all(v2_dot <= 0.0)
    assert v2[-1] < 1e-3 * v2[0]
    # chi dynamics: d(chi2)/dt = -c2 chi2 - k1 chi1
    d_chi2 = np.gradient(chi2, dt)
    want = np.array([bs.chi_derivatives(g, a, b)[1] for a, b in zip(chi1, chi2, strict=True)])
    np.testing.assert_allclose(d_chi2[sl], want[sl], atol=2e-3 * np.max(np.abs(want)))


def _sim_disturbed(g: bs.AxisGains, t_end: float, disturbance: float) -> float:
    x, v, state, dt, m = 0.0, 0.0, bs.reset(), 1e-3, 1.0
    params = bs.AxisParams(g)
    for _ in range(int(t_end / dt)):
        out, state = bs.step(params, state, bs.AxisInput(error=x - 1.0, rate=v, inertia=m), dt)
        a = out.u / m + disturbance  # the law does not know the disturbance
        x += v * dt + 0.5 * a * dt * dt
        v += a * dt
    return x


def test_integral_action_rejects_unknown_disturbance_pd_does_not() -> None:
    pid = bs.gains_from_poles(4.0, 0.8, 1.0)
    pd = bs.gains_from_poles(4.0, 0.8, 0.0)
    assert abs(_sim_disturbed(pid, 15.0, 0.5) - 1.0) < 1e-3
    # PD: steady offset d / KP
    assert _sim_disturbed(pd, 15.0, 0.5) - 1.0 == pytest.approx(0.5 / pd.kp, rel=1e-2)


def test_output_saturation_and_conditional_integration() -> None:
    g = bs.gains_from_poles(3.0, 0.8, 1.0)
    lim = bs.AxisLimits(-2.0, 2.0)
    params = bs.AxisParams(g, lim)
    # Far below target: e < 0 -> u high and saturated; integrating e < 0 would push u higher.
    s0 = bs.AxisState(0.1)
    out, s1 = bs.step(params, s0, bs.AxisInput(error=-10.0, rate=0.0), 0.01)
    assert out.u == 2.0 and out.saturation == 1
    assert s1.integral == 0.1  # frozen
    # Saturated high by a wound-up integrator; e > 0 unwinds it, so it is integrated
    out, s2 = bs.step(params, bs.AxisState(-50.0), bs.AxisInput(error=0.5, rate=0.0), 0.01)
    assert out.saturation == 1
    assert s2.integral == pytest.approx(-50.0 + 0.005)
    # Unsaturated: integrates
    out, s3 = bs.step(params, bs.AxisState(0.0), bs.AxisInput(error=-0.01, rate=0.0), 0.01)
    assert out.saturation == 0 and s3.integral == pytest.approx(-1e-4)
    # Saturated low with e > 0 (would push u lower still): frozen
    out, s4 = bs.step(params, bs.AxisState(0.2), bs.AxisInput(error=10.0, rate=0.0), 0.01)
    assert out.u == -2.0 and out.saturation == -1 and s4.integral == 0.2
    # Saturated low with e > 0 (would push u lower still): frozen
    out, s4 = bs.step(params, bs.AxisState(0.2), bs.AxisInput(error=10.0, rate=0.0), 0.01)
    assert out.u == -2.0 and out.saturation == -1 and s4.integral == 0.2


def test_integral_clamp_respected() -> None:
    g = bs.gains_from_poles(3.0, 0.8, 1.0)
    params = bs.AxisParams(g, bs.AxisLimits(integral_limit=0.25))
    state = bs.reset()
    for _ in range(1000):
        _, state = bs.step(params, state, bs.AxisInput(error=1.0, rate=0.0), 0.01)
        assert abs(state.integral) <= 0.25
    assert state.integral == 0.25


def _naive_peak(g: bs.AxisGains, limit: float, target: float, t_end: float) -> float:
    """Peak of the same loop with a plain integrator (no freezing, no clamp)."""
    x = v = integral = peak = 0.0
    dt = 1e-3
    for _ in range(int(t_end / dt)):
        u = min(max(-(g.kp * (x - target) + g.ki * integral + g.kd * v), -limit), limit)
        integral += (x - target) * dt
        x += v * dt + 0.5 * u * dt * dt
        v += u * dt
        peak = max(peak, x)
    return peak


def test_recovers_from_saturation_without_big_overshoot() -> None:
    g = bs.gains_from_poles(1.0, 0.8, 0.5)
    target = 3.0
    saturated = simulate_axis(
        bs.AxisParams(g, bs.AxisLimits(-1.0, 1.0)), 0.0, target, 40.0, mass=1.0
    )
    linear = simulate_axis(bs.AxisParams(g), 0.0, target, 40.0, mass=1.0)
    assert np.count_nonzero(saturated["sat"]) * 1e-3 > 0.5  # saturated for over 0.5 s
    overshoot = saturated["x"].max() - target
    # no worse than the unsaturated loop's own overshoot (integral pole), and settles
    assert overshoot <= linear["x"].max() - target
    assert overshoot < 0.2 * target
    assert abs(saturated["x"][-1] - target) < 1e-3
    # without anti-windup the same loop overshoots far more: the test can tell them apart
    assert _naive_peak(g, 1.0, target, 40.0) - target > 2.0 * overshoot


def test_limits_validation() -> None:
    with pytest.raises(ValueError, match="output_max"):
        bs.AxisLimits(1.0, -1.0)
    with pytest.raises(ValueError, match="integral_limit"):
        bs.AxisLimits(integral_limit=-1.0)
    with pytest.raises(ValueError, match="dt_s"):
        bs.integrate(bs.AxisGains(1, 1, 1, 1), bs.AxisState(), 1.0, -0.1)


def test_reset_gives_zero_state() -> None:
    assert bs.reset().integral == 0.0
    assert math.isinf(bs.AxisLimits().integral_limit)
