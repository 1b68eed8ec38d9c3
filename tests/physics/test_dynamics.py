"""Physics of one vehicle checked against laws derived independently of the kernel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_sim.physics import layout as L
from sitl_sim.physics.dynamics import state_derivative
from sitl_sim.physics.mixer import Mixer
from sitl_sim.physics.wind import Gust, Wind
from sitl_sim.physics.world import World
from tests.physics.helpers import hovering_world, without_aero
from uavcore.airframe import GRAVITY_M_S2, Airframe, speed_to_pwm_us

G = GRAVITY_M_S2


def _rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix FRD->NED written from the textbook formula (independent of the kernel)."""
    w, x, y, z = q
    return np.array(
        [
            [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
        ]
    )


def test_hover_at_computed_pwm_drifts_under_1mm_in_10s(airframe: Airframe) -> None:
    w = hovering_world(airframe)
    w.step(10_000)
    s = w.vehicle(0)
    assert np.linalg.norm(s.pos_ned_m - np.array([0.0, 0.0, -10.0])) < 1e-3
    assert np.linalg.norm(s.vel_ned_m_s) < 1e-3


def test_hover_pwm_from_rest_in_air_settles_to_constant_velocity(airframe: Airframe) -> None:
    """From rotors stopped, the hover PWM spins them up to exactly the weight: v_dot -> 0."""
    w = World([airframe], start_pos_ned_m=np.array([[0.0, 0.0, -100.0]]))
    w.set_pwm(np.full((1, 4), airframe.hover_pwm_us))
    w.step(1000)
    v1 = w.vehicle(0).vel_ned_m_s.copy()
    w.step(500)
    v2 = w.vehicle(0).vel_ned_m_s
    assert v1[2] > 0.05  # it sank while the motors spun up
    assert abs(v2[2] - v1[2]) < 0.02 * abs(v1[2]) + 1e-3  # drag only (hover is balanced)


def test_free_fall_matches_g(airframe: Airframe) -> None:
    af = without_aero(airframe)
    w = World([af], start_pos_ned_m=np.array([[0.0, 0.0, -100.0]]))
    w.step(2000)  # 2 s, rotors stopped (PWM min)
    s = w.vehicle(0)
    assert s.vel_ned_m_s[2] == pytest.approx(2.0 * G, rel=1e-9)
    assert s.pos_ned_m[2] == pytest.approx(-100.0 + 0.5 * G * 4.0, rel=1e-9)
    assert np.allclose(s.vel_ned_m_s[:2], 0.0)


def test_quadratic_drag_gives_the_terminal_velocity(os4: Airframe) -> None:
    """m g = k v_t^2 with k = 0.5 rho A C_z: eq 7's corrected drag term."""
    w = World([os4], start_pos_ned_m=np.array([[0.0, 0.0, -5000.0]]))
    w.step(30_000)
    b = os4.body
    k = 0.5 * b.air_density_kg_m3 * b.drag_area_m2 * b.drag_coeff_z
    v_t = math.sqrt(b.mass_kg * G / k)
    assert w.vehicle(0).vel_ned_m_s[2] == pytest.approx(v_t, rel=1e-4)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_pure_moment_gives_a_pure_rotation(airframe: Airframe, axis: int) -> None:
    af = without_aero(airframe)
    moment = np.zeros(3)
    moment[axis] = 0.05 * af.body.mass_kg  # N m, modest
    mix = Mixer.from_airframe(af).mix(af.body.mass_kg * G, moment)
    assert not mix.saturated
    w = hovering_world(af)
    w.set_vehicle(0, rotor_speed_rad_s=mix.rotor_speed_rad_s)
    w.set_pwm(mix.pwm_us[None, :])
    dt = 0.05
    w.step(round(dt / w.dt_s))
    rates = w.vehicle(0).rates_frd_rad_s
    expected = moment[axis] / af.inertia_diag_kg_m2[axis] * dt
    assert rates[axis] == pytest.approx(expected, rel=0.01)
    others = [rates[i] for i in range(3) if i != axis]
    assert max(abs(o) for o in others) < 1e-3 * abs(expected)


def test_positive_roll_moment_rolls_right_side_down(os4: Airframe) -> None:
    mix = Mixer.from_airframe(os4).mix(os4.body.mass_kg * G, np.array([0.02, 0.0, 0.0]))
    w = hovering_world(os4)
    w.set_vehicle(0, rotor_speed_rad_s=mix.rotor_speed_rad_s)
    w.set_pwm(mix.pwm_us[None, :])
    w.step(300)
    R = _rot(w.vehicle(0).q_frd_to_ned)
    right_ned = R @ np.array([0.0, 1.0, 0.0])
    assert right_ned[2] > 0.0  # the right arm points down (NED z is down)


def _derivative_at_hover(af: Airframe, speeds: np.ndarray, rates: np.ndarray) -> np.ndarray:
    x = np.zeros(L.STATE_SIZE)
    x[6] = 1.0
    x[L.RATES] = rates
    x[L.ROTOR] = speeds
    p = L.pack_params(af, G)
    pwm = speed_to_pwm_us(af.motor, speeds)
    return state_derivative(x, p, pwm, np.zeros(3))


def test_gyroscopic_coupling_sign(os4: Airframe) -> None:
    """CCW-dominant rotors and a roll rate p pitch the body by -J_r Omega_r p / Iyy.

    With the rotors' momentum pointing up (-z FRD) and the body rolling right (+x),
    the rotor momentum is tipped towards +y: the reaction pitches the nose down.
    """
    hover = os4.hover_rotor_speed_rad_s
    delta = 20.0
    spin = os4.rotor_layout()[1]
    speeds = hover + delta * spin  # CCW rotors faster: Omega_r = 4 delta
    p_rate = 1.0
    d = _derivative_at_hover(os4, speeds, np.array([p_rate, 0.0, 0.0]))
    omega_r = float(np.sum(spin * speeds))
    assert omega_r == pytest.approx(4 * delta)
    expected_q_dot = -os4.rotor.inertia_kg_m2 * omega_r * p_rate / os4.body.inertia_yy_kg_m2
    assert d[11] == pytest.approx(expected_q_dot, rel=1e-9)
    assert d[11] < 0.0
    # and a pitch rate q gives +J_r Omega_r q in roll
    d = _derivative_at_hover(os4, speeds, np.array([0.0, p_rate, 0.0]))
    assert d[10] == pytest.approx(
        os4.rotor.inertia_kg_m2 * omega_r * p_rate / os4.body.inertia_xx_kg_m2, rel=1e-9
    )


def test_rotor_acceleration_reaction_yaws_with_the_spinning_up_pair(x500: Airframe) -> None:
    """Spinning up the CCW pair torques the body clockwise from above (+yaw) at once."""
    hover = x500.hover_rotor_speed_rad_s
    x = np.zeros(L.STATE_SIZE)
    x[6] = 1.0
    x[L.ROTOR] = hover
    p = L.pack_params(x500, G)
    spin = x500.rotor_layout()[1]
    cmd_speed = hover + 100.0 * (spin > 0)
    d = state_derivative(x, p, speed_to_pwm_us(x500.motor, cmd_speed), np.zeros(3))
    omega_dot = (cmd_speed - hover) / x500.motor.time_constant_s
    expected = (
        x500.rotor.inertia_kg_m2 * float(np.sum(spin * omega_dot)) / x500.body.inertia_zz_kg_m2
    )
    assert d[12] == pytest.approx(expected, rel=1e-6)
    assert d[12] > 0.0


@pytest.mark.parametrize("frame_file", ["os4", "x500"])
def test_angular_momentum_is_conserved_without_external_torques(
    frame_file: str, os4: Airframe, x500: Airframe
) -> None:
    """Body + rotor angular momentum R (I w + h) is constant when nothing torques the vehicle.

    Rotors keep constant, unequal speeds (CCW pair faster, so the gyroscopic term
    is active); equal speeds within each diagonal pair cancel the thrust moments;
    the rotor drag torque coefficient, drag, hub forces and rolling moments are zeroed.
    """
    af = without_aero(os4 if frame_file == "os4" else x500)
    w = World([af], start_pos_ned_m=np.array([[0.0, 0.0, -1.0e4]]))
    w.params[0, L.P_D] = 0.0
    spin = af.rotor_layout()[1]
    speeds = af.hover_rotor_speed_rad_s * (1.0 + 0.3 * spin)
    w.set_vehicle(0, rotor_speed_rad_s=speeds, rates_frd_rad_s=np.array([1.0, -0.5, 2.0]))
    w.set_pwm(speed_to_pwm_us(af.motor, speeds)[None, :])
    inertia = np.diag(af.inertia_diag_kg_m2)
    h = np.array([0.0, 0.0, -af.rotor.inertia_kg_m2 * float(np.sum(spin * speeds))])

    def momentum() -> np.ndarray:
        s = w.vehicle(0)
        return _rot(s.q_frd_to_ned) @ (inertia @ s.rates_frd_rad_s + h)

    l0 = momentum()
    for _ in range(10):
        w.step(500)
        assert np.linalg.norm(momentum() - l0) < 1e-7 * np.linalg.norm(l0)
    assert np.linalg.norm(w.vehicle(0).rates_frd_rad_s - [1.0, -0.5, 2.0]) > 0.1  # it tumbled


def test_motor_saturates_at_the_speed_limit(airframe: Airframe) -> None:
    w = World([airframe], start_pos_ned_m=np.array([[0.0, 0.0, -10.0]]))
    w.set_pwm(np.full((1, 4), 2600.0))  # beyond PWM max
    top = 0.0
    for _ in range(100):
        w.step(10)
        top = max(top, float(w.vehicle(0).rotor_speed_rad_s.max()))
    assert top <= airframe.motor.speed_at_pwm_max_rad_s * (1 + 1e-12)
    assert top > 0.99 * airframe.motor.speed_at_pwm_max_rad_s
    w.set_pwm(np.full((1, 4), 500.0))  # below PWM min: rotors stop, never spin backwards
    w.step(2000)
    assert np.all(w.vehicle(0).rotor_speed_rad_s >= 0.0)
    assert w.vehicle(0).rotor_speed_rad_s.max() < 1.0


def test_motor_is_a_first_order_lag(os4: Airframe) -> None:
    w = World([os4], start_pos_ned_m=np.array([[0.0, 0.0, -100.0]]))
    w.set_pwm(np.full((1, 4), 1500.0))
    tau = os4.motor.time_constant_s
    w.step(round(tau / w.dt_s))
    target = 0.5 * os4.motor.speed_at_pwm_max_rad_s
    assert w.vehicle(0).rotor_speed_rad_s[0] == pytest.approx(target * (1 - math.exp(-1)), rel=1e-6)


def test_nan_pwm_stops_the_rotors_and_never_poisons_the_state(os4: Airframe) -> None:
    w = hovering_world(os4)
    w.set_pwm(np.full((1, 4), np.nan))
    w.step(500)
    assert np.all(np.isfinite(w.state))
    assert w.vehicle(0).rotor_speed_rad_s.max() < 0.01 * os4.hover_rotor_speed_rad_s


def test_resting_on_the_ground_stays_there_and_lifts_off_with_thrust(airframe: Airframe) -> None:
    w = World([airframe])  # on the ground at the origin, rotors stopped
    below_hover = speed_to_pwm_us(airframe.motor, 0.95 * airframe.hover_rotor_speed_rad_s)
    w.set_pwm(np.full((1, 4), float(below_hover)))
    for _ in range(30):
        w.step(100)
        s = w.vehicle(0)
        assert s.pos_ned_m[2] == pytest.approx(0.0, abs=1e-12)  # never sinks, never hops
        assert s.on_ground
    above_hover = speed_to_pwm_us(airframe.motor, 1.1 * airframe.hover_rotor_speed_rad_s)
    w.set_pwm(np.full((1, 4), float(above_hover)))
    w.step(2000)
    s = w.vehicle(0)
    assert s.pos_ned_m[2] < -0.5
    assert not s.on_ground


def test_a_dropped_vehicle_lands_levelled_and_reports_its_impact_speed(x500: Airframe) -> None:
    af = without_aero(x500)
    w = World([af], start_pos_ned_m=np.array([[0.0, 0.0, -2.0]]))
    tilt = np.array([math.cos(0.1), math.sin(0.1), 0.0, 0.0])  # 11.5 deg of roll
    w.set_vehicle(0, q_frd_to_ned=tilt)
    worst = 0.0
    for _ in range(150):
        w.step(10)
        worst = max(worst, float(w.impact_speed_m_s[0]))
        assert w.vehicle(0).pos_ned_m[2] <= 1e-12
    assert worst == pytest.approx(math.sqrt(2 * G * 2.0), rel=0.01)
    s = w.vehicle(0)
    assert np.allclose(s.q_frd_to_ned, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    assert np.allclose(s.vel_ned_m_s, 0.0)


def test_rk4_converges_at_fourth_order(x500: Airframe) -> None:
    """Halving the step divides the error by ~16: evidence that 1 ms is well resolved."""

    def run(dt: float) -> np.ndarray:
        w = World([x500], start_pos_ned_m=np.array([[0.0, 0.0, -50.0]]), dt_s=dt)
        w.set_vehicle(
            0, rates_frd_rad_s=np.array([0.8, -0.4, 0.6]), vel_ned_m_s=np.array([3.0, -1.0, 0.5])
        )
        w.set_vehicle(0, rotor_speed_rad_s=np.array([700.0, 720.0, 760.0, 740.0]))
        w.set_pwm(np.array([[1780.0, 1720.0, 1760.0, 1700.0]]))
        w.step(round(0.4 / dt))
        return w.state[0].copy()

    ref = run(0.25e-3)
    errors = [np.linalg.norm(run(dt) - ref) for dt in (8e-3, 4e-3, 2e-3)]
    assert errors[0] / errors[1] > 12.0
    assert errors[1] / errors[2] > 12.0


def test_constant_wind_pushes_a_hovering_vehicle_downwind(os4: Airframe) -> None:
    wind = Wind(constant_ned_m_s=(4.0, 0.0, 0.0))
    af = without_aero(os4, drag=False)
    w = hovering_world(af, wind=wind)
    p = L.pack_params(af, G)
    d = state_derivative(w.state[0], p, w.pwm_us[0], np.array(wind.constant_ned_m_s))
    assert d[3] == pytest.approx(p[L.P_KDRAG_X] * 16.0 / af.body.mass_kg, rel=1e-9)
    w.step(20_000)
    v = w.vehicle(0).vel_ned_m_s
    assert 0.0 < v[0] <= 4.0
    assert v[0] > 2.0  # it has picked up most of the wind speed in 20 s


def test_gust_is_a_smooth_one_minus_cosine() -> None:
    wind = Wind(constant_ned_m_s=(1.0, 0.0, 0.0), gusts=(Gust(10.0, 2.0, (0.0, 6.0, 0.0)),))
    assert np.allclose(wind.at(9.99), [1.0, 0.0, 0.0])
    assert np.allclose(wind.at(11.0), [1.0, 6.0, 0.0])
    assert np.allclose(wind.at(10.5), [1.0, 3.0, 0.0])
    assert np.allclose(wind.at(12.01), [1.0, 0.0, 0.0])


def test_hub_forces_oppose_motion_and_pitch_the_nose_up(x500: Airframe) -> None:
    """Forward flight: rotor-plane drag above the CoM decelerates and pitches nose up."""
    af = without_aero(x500, hub=False)
    af_nohub = without_aero(x500)
    for a in (af, af_nohub):
        assert a.body.drag_area_m2 == 0.0
    speeds = np.full(4, af.hover_rotor_speed_rad_s)
    x = np.zeros(L.STATE_SIZE)
    x[6] = 1.0
    x[3] = 5.0  # 5 m/s north, level, heading north
    x[L.ROTOR] = speeds
    pwm = speed_to_pwm_us(af.motor, speeds)
    d = state_derivative(x, L.pack_params(af, G), pwm, np.zeros(3))
    c_h = af.rotor.hub_force_coeff_n_s2_rad_m
    expected = -4.0 * c_h * af.hover_rotor_speed_rad_s * 5.0 / af.body.mass_kg
    assert d[3] == pytest.approx(expected, rel=1e-9)
    assert d[11] > 0.0  # nose up
    d0 = state_derivative(x, L.pack_params(af_nohub, G), pwm, np.zeros(3))
    assert d0[3] == 0.0 and d0[11] == 0.0


def test_rolling_moment_follows_the_advancing_blade(x500: Airframe) -> None:
    """A CCW-dominant rotor set moving forward rolls the body left (negative roll)."""
    af = without_aero(x500, hub=False)
    spin = af.rotor_layout()[1]
    speeds = af.hover_rotor_speed_rad_s + 50.0 * spin
    x = np.zeros(L.STATE_SIZE)
    x[6] = 1.0
    x[3] = 5.0
    x[L.ROTOR] = speeds
    p = L.pack_params(af, G)
    p[L.P_CHUB] = 0.0  # isolate the rolling moment
    d = state_derivative(x, p, speed_to_pwm_us(af.motor, speeds), np.zeros(3))
    c_rm = af.rotor.rolling_moment_coeff_n_s2_rad
    expected = -c_rm * float(np.sum(spin * speeds)) * 5.0 / af.body.inertia_xx_kg_m2
    assert d[10] == pytest.approx(expected, rel=1e-9)
    assert d[10] < 0.0


def test_vehicles_in_one_world_are_independent(os4: Airframe, x500: Airframe) -> None:
    """Stepping N vehicles together equals stepping each alone (no cross-talk in the kernel)."""
    starts = np.array([[0.0, 0.0, -10.0], [5.0, 0.0, -20.0], [0.0, 7.0, -15.0]])
    afs = [os4, x500, os4]
    together = World(afs, start_pos_ned_m=starts)
    pwm = np.array([[1600.0, 1550, 1580, 1570], [1760, 1740, 1770, 1750], [1500, 1500, 1500, 1500]])
    together.set_pwm(pwm)
    together.step(700)
    for i, af in enumerate(afs):
        alone = World([af], start_pos_ned_m=starts[i : i + 1])
        alone.set_pwm(pwm[i : i + 1])
        alone.step(700)
        assert np.array_equal(alone.state[0], together.state[i])
