"""Attitude controller: closed-loop convergence on a rigid body simulated in the test."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.control import attitude as att
from companion.control.backstepping import gains_from_poles
from companion.control.gains import attitude_params, load_gains
from uavcore import rotation as rot
from uavcore.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[2]


def os4_params() -> att.AttitudeParams:
    gains = load_gains(ROOT / "configs/gains/os4_plus.toml")
    return attitude_params(gains, load_airframe(ROOT / "configs/vehicles/os4_plus.toml"))


def rigid_body_rk4(
    q: np.ndarray, w: np.ndarray, tau: np.ndarray, inertia: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of q_dot = q * (0, w) / 2, I w_dot = tau - w x (I w) (torque held)."""

    def f(qq: np.ndarray, ww: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qd = 0.5 * np.array(
            [
                -qq[1] * ww[0] - qq[2] * ww[1] - qq[3] * ww[2],
                qq[0] * ww[0] + qq[2] * ww[2] - qq[3] * ww[1],
                qq[0] * ww[1] - qq[1] * ww[2] + qq[3] * ww[0],
                qq[0] * ww[2] + qq[1] * ww[1] - qq[2] * ww[0],
            ]
        )
        wd = (tau - np.cross(ww, inertia * ww)) / inertia
        return qd, wd

    k1q, k1w = f(q, w)
    k2q, k2w = f(q + 0.5 * dt * k1q, w + 0.5 * dt * k1w)
    k3q, k3w = f(q + 0.5 * dt * k2q, w + 0.5 * dt * k2w)
    k4q, k4w = f(q + dt * k3q, w + dt * k3w)
    q = q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
    w = w + dt / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    return q / np.linalg.norm(q), w


def fly(
    params: att.AttitudeParams,
    q0: np.ndarray,
    setpoint: att.AttitudeSetpoint | att.RateSetpoint,
    t_end: float,
    w0: np.ndarray | None = None,
    ctrl_dt: float = 1.0 / 250.0,
    substeps: int = 2,
    disturbance_n_m: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    q, w = np.array(q0, dtype=float), np.zeros(3) if w0 is None else np.array(w0, dtype=float)
    state = att.reset()
    inertia = params.inertia_diag_kg_m2
    dist = np.zeros(3) if disturbance_n_m is None else disturbance_n_m
    qs, ws, ms = [], [], []
    for _ in range(round(t_end / ctrl_dt)):
        out, state = att.step(params, state, att.AttitudeInput(q, w, setpoint), ctrl_dt)
        for _ in range(substeps):
            q, w = rigid_body_rk4(q, w, out.moments_frd_n_m + dist, inertia, ctrl_dt / substeps)
        qs.append(q)
        ws.append(w)
        ms.append(out.moments_frd_n_m)
    return {"q": np.array(qs), "w": np.array(ws), "m": np.array(ms)}


def quat_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    pairs = []
    for _ in range(12):
        a = rng.normal(size=4)
        b = rng.normal(size=4)
        pairs.append((a / np.linalg.norm(a), b / np.linalg.norm(b)))
    # near-opposite pairs (about 179 deg apart) about roll, pitch, yaw and a random axis
    for axis in (np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], np.array([1.0, -2.0, 0.5])):
        a = rot.quat_from_euler_zyx(0.2, -0.1, 1.0)
        b = rot.quat_multiply(a, rot.quat_from_axis_angle(axis, math.radians(179.0)))
        pairs.append((a, b))
    # exactly opposite (180 deg): either way is the short way
    pairs.append((rot.IDENTITY_QUAT.copy(), rot.quat_from_axis_angle([0.0, 1.0, 0.0], math.pi)))
    return pairs


@pytest.mark.parametrize("pair", quat_pairs(), ids=lambda p: "pair")
def test_converges_from_any_attitude(pair: tuple[np.ndarray, np.ndarray]) -> None:
    params = os4_params()
    q0, q_des = pair
    log = fly(params, q0, att.AttitudeSetpoint(q_des, 0.5), t_end=5.0)
    err = [rot.quat_angle_rad(q, q_des) for q in log["q"]]
    assert err[-1] < math.radians(0.5), math.degrees(err[-1])
    assert np.linalg.norm(log["w"][-1]) < 0.02
    # the moment limits were respected throughout
    assert np.all(np.abs(log["m"]) <= params.moment_limit_frd_n_m + 1e-12)


def test_yaw_wrap_goes_the_short_way() -> None:
    params = os4_params()
    q0 = rot.quat_from_euler_zyx(0.0, 0.0, math.radians(179.0))
    q_des = rot.quat_from_euler_zyx(0.0, 0.0, math.radians(-179.0))
    log = fly(params, q0, att.AttitudeSetpoint(q_des, 0.5), t_end=3.0)
    yaws = rot.euler_zyx_from_quat(log["q"])[:, 2]
    # the short way passes through +-180 deg, never through 0
    assert np.all(np.abs(yaws) > math.radians(175.0))
    assert rot.quat_angle_rad(log["q"][-1], q_des) < math.radians(0.1)
    assert log["w"][:50, 2].max() > 0.0  # turned with positive yaw rate (179 -> 181)


def test_small_step_response_matches_design_bandwidth() -> None:
    """A 5 deg roll step settles in about 4/(zeta wn) and overshoots modestly."""
    params = os4_params()
    q_des = rot.quat_from_euler_zyx(math.radians(5.0), 0.0, 0.0)
    log = fly(params, rot.IDENTITY_QUAT, att.AttitudeSetpoint(q_des, 0.5), t_end=2.0)
    roll = rot.euler_zyx_from_quat(log["q"])[:, 0]
    t = (np.arange(len(roll)) + 1) / 250.0
    assert roll.max() < math.radians(5.0) * 1.25
    outside = np.abs(roll - math.radians(5.0)) > 0.05 * math.radians(5.0)
    settle = t[np.nonzero(outside)[0][-1]]
    assert settle < 1.5  # poles at -9.6 +- 7.2j and -2 (integrator, small residue)


def test_gyroscopic_coupling_compensated_axes_decoupled() -> None:
    """With a strongly unequal inertia and fast rates on all axes, each axis of the rate
    loop still follows its own first-order law exp(-c2 t) and ends exactly on the
    set-point (the rate loop has no integrator: an uncompensated coupling term a would
    leave a steady error a / c2 of ~0.1-0.5 rad/s here)."""
    g = gains_from_poles(12.0, 0.8, 2.0)
    yaw_g = gains_from_poles(6.0, 0.9, 0.0)
    params = att.AttitudeParams(
        roll=g,
        pitch=g,
        yaw=yaw_g,
        inertia_diag_kg_m2=np.array([0.004, 0.012, 0.014]),
        moment_limit_frd_n_m=np.array([50.0, 50.0, 50.0]),
    )
    sp_rates = np.array([2.0, -3.0, 4.0])
    w0 = np.array([-1.0, 1.0, 6.0])
    dt = 1.0 / 1000.0
    log = fly(
        params,
        rot.IDENTITY_QUAT,
        att.RateSetpoint(sp_rates, 0.5),
        1.0,
        w0=w0,
        ctrl_dt=dt,
        substeps=1,
    )
    c2 = np.array([g.c2, g.c2, yaw_g.c2])
    for t_check in (0.05, 0.1, 0.2):
        k = round(t_check / dt) - 1
        want = sp_rates + (w0 - sp_rates) * np.exp(-c2 * t_check)
        np.testing.assert_allclose(log["w"][k], want, atol=0.02 * np.abs(w0 - sp_rates).max())
    np.testing.assert_allclose(log["w"][-1], sp_rates, atol=1e-3)


def test_coupling_terms_are_eulers_equations() -> None:
    inertia = np.array([0.01, 0.02, 0.04])
    w = np.array([0.3, -1.2, 2.0])
    # free rigid body: I w_dot = -w x (I w)
    w_dot = -np.cross(w, inertia * w) / inertia
    np.testing.assert_allclose(att.coupling_accel_frd_rad_s2(inertia, w), w_dot, atol=1e-12)


def test_rate_setpoint_tracks_rates_and_resets_integrators() -> None:
    params = os4_params()
    sp = att.RateSetpoint(np.array([1.0, -0.5, 0.3]), 0.4)
    log = fly(params, rot.IDENTITY_QUAT, sp, t_end=1.0)
    np.testing.assert_allclose(log["w"][-1], [1.0, -0.5, 0.3], atol=1e-3)
    # switching modes starts with fresh integrators
    st = att.AttitudeState(np.array([0.01, 0.02, 0.0]), "attitude")
    out, st2 = att.step(params, st, att.AttitudeInput(rot.IDENTITY_QUAT, np.zeros(3), sp), 0.004)
    assert out.mode == "rates" and st2.mode == "rates"
    np.testing.assert_array_equal(st2.integral_rad_x_s, np.zeros(3))
    np.testing.assert_allclose(out.rates_des_frd_rad_s, [1.0, -0.5, 0.3])
    att_sp = att.AttitudeSetpoint(rot.IDENTITY_QUAT, 0.4)
    _, st3 = att.step(params, st2, att.AttitudeInput(rot.IDENTITY_QUAT, np.zeros(3), att_sp), 0.004)
    np.testing.assert_array_equal(st3.integral_rad_x_s, np.zeros(3))


def test_integrator_rejects_constant_disturbance_moment() -> None:
    params = os4_params()
    dist = np.array([0.03, -0.03, 0.0])  # e.g. a CG offset: N m
    q_des = rot.quat_from_euler_zyx(0.0, 0.0, 0.5)
    log = fly(params, q_des, att.AttitudeSetpoint(q_des, 0.5), t_end=4.0, disturbance_n_m=dist)
    e = rot.quat_error_rotvec(log["q"][-1], q_des)
    assert np.all(np.abs(e[:2]) < math.radians(0.05))
    # The integral limit (10 rad/s^2 = 0.075 N m) covers 0.03 N m; the integrators did work
    np.testing.assert_allclose(log["m"][-1][:2], -dist[:2], atol=2e-3)


def test_moment_sign_and_pass_through() -> None:
    params = os4_params()
    q_des = rot.quat_from_euler_zyx(0.1, 0.0, 0.0)  # roll right wanted
    sp = att.AttitudeSetpoint(q_des, 0.37, thrust_n=4.2)
    out, _ = att.step(
        params, att.reset(), att.AttitudeInput(rot.IDENTITY_QUAT, np.zeros(3), sp), 0.004
    )
    assert out.moments_frd_n_m[0] > 0.0  # positive roll moment about +x (FRD)
    assert abs(out.moments_frd_n_m[1]) < 1e-9 and abs(out.moments_frd_n_m[2]) < 1e-9
    assert out.thrust_norm == 0.37 and out.thrust_n == 4.2
    np.testing.assert_allclose(out.error_frd_rad, [-0.1, 0.0, 0.0], atol=1e-12)


def test_setpoint_validation() -> None:
    with pytest.raises(ValueError, match="thrust_norm"):
        att.AttitudeSetpoint(rot.IDENTITY_QUAT, 1.5)
    with pytest.raises(ValueError, match="q_frd_to_ned"):
        att.AttitudeSetpoint(np.zeros(3), 0.5)
    with pytest.raises(ValueError, match="moment_limit"):
        g = gains_from_poles(10, 0.8, 1)
        att.AttitudeParams(g, g, g, np.ones(3), np.array([1.0, 0.0, 1.0]))
