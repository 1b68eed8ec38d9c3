"""Mixer (eqs 1-4): allocation, its inverse, desaturation and the PWM map."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_sim.physics.mixer import Mixer
from tests.conftest import AIRFRAME_FILES
from uavcore.airframe import (
    GRAVITY_M_S2,
    Airframe,
    load_airframe,
    pwm_to_speed_rad_s,
    speed_to_pwm_us,
)

AIRFRAMES = {p.stem: load_airframe(p) for p in AIRFRAME_FILES}


@settings(max_examples=200, deadline=None)
@given(
    name=st.sampled_from(sorted(AIRFRAMES)),
    fractions=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
)
def test_mixing_a_feasible_wrench_then_allocating_is_the_identity(
    name: str, fractions: list[float]
) -> None:
    """Any rotor thrusts in range -> wrench -> mix gives back the same thrusts and wrench."""
    af = AIRFRAMES[name]
    mixer = Mixer.from_airframe(af)
    lo, hi = mixer.rotor_thrust_min_n, mixer.rotor_thrust_max_n
    thrusts = lo + np.array(fractions) * (hi - lo)
    u = mixer.wrench(thrusts)
    out = mixer.mix(u[0], u[1:])
    assert not out.saturated
    assert np.allclose(out.rotor_thrust_n, thrusts, atol=1e-9 * hi)
    assert np.allclose(mixer.wrench(out.rotor_thrust_n), u, atol=1e-9 * hi)
    # and PWM -> steady-state wrench closes the loop through the ESC map
    assert np.allclose(mixer.unmix_pwm(out.pwm_us), u, atol=1e-6 * hi)


def test_plus_frame_matches_the_papers_equations_1_to_4(os4: Airframe) -> None:
    mixer = Mixer.from_airframe(os4)
    t = np.array([1.1, 1.3, 1.7, 1.2])  # t1..t4 in the paper's numbering
    d = os4.body.arm_length_m
    q = os4.rotor.drag_torque_coeff_n_m_s2 / os4.rotor.thrust_coeff_n_s2 * t
    u = mixer.wrench(t)
    assert u[0] == pytest.approx(t.sum())  # eq 1
    assert u[1] == pytest.approx(d * (t[2] - t[3]))  # eq 2
    assert u[2] == pytest.approx(d * (t[0] - t[1]))  # eq 3
    assert u[3] == pytest.approx(q[0] + q[1] - q[2] - q[3])  # eq 4


def test_quad_x_yaw_command_raises_the_ccw_pair(x500: Airframe) -> None:
    """mavlink-checklist 7.3: a yaw-right command raises M1/M2 (CCW) relative to M3/M4."""
    mixer = Mixer.from_airframe(x500)
    hover = x500.body.mass_kg * GRAVITY_M_S2
    base = mixer.mix(hover, np.zeros(3)).pwm_us
    yawed = mixer.mix(hover, np.array([0.0, 0.0, 0.2])).pwm_us
    assert yawed[0] > base[0] and yawed[1] > base[1]
    assert yawed[2] < base[2] and yawed[3] < base[3]


def test_quad_x_roll_and_pitch_use_the_px4_motor_positions(x500: Airframe) -> None:
    mixer = Mixer.from_airframe(x500)
    hover = x500.body.mass_kg * GRAVITY_M_S2
    base = mixer.mix(hover, np.zeros(3)).rotor_thrust_n
    roll = mixer.mix(hover, np.array([0.3, 0.0, 0.0])).rotor_thrust_n - base
    pitch = mixer.mix(hover, np.array([0.0, 0.3, 0.0])).rotor_thrust_n - base
    # roll right: left motors (M2 rear-left, M3 front-left) up
    assert roll[1] > 0 and roll[2] > 0 and roll[0] < 0 and roll[3] < 0
    # nose up: front motors (M1 front-right, M3 front-left) up
    assert pitch[0] > 0 and pitch[2] > 0 and pitch[1] < 0 and pitch[3] < 0


def test_saturation_keeps_roll_pitch_then_thrust_then_yaw(x500: Airframe) -> None:
    mixer = Mixer.from_airframe(x500)
    hi = mixer.rotor_thrust_max_n
    # Near full thrust with a roll request and a big yaw request: roll kept, yaw cut.
    out = mixer.mix(3.6 * hi, np.array([0.4, 0.0, 1.0]))
    assert out.saturated
    assert np.all(out.rotor_thrust_n <= hi + 1e-12) and np.all(out.rotor_thrust_n >= 0.0)
    u = mixer.wrench(out.rotor_thrust_n)
    assert u[1] == pytest.approx(0.4, rel=1e-9)
    assert u[3] < 1.0
    # Roll/pitch beyond what the rotors can give at all: scaled, still the same direction.
    out = mixer.mix(2.0 * hi, np.array([50.0, 0.0, 0.0]))
    u = mixer.wrench(out.rotor_thrust_n)
    assert out.saturated and u[1] > 0 and abs(u[2]) < 1e-9


def test_esc_map_is_affine_and_saturates(os4: Airframe) -> None:
    m = os4.motor
    assert pwm_to_speed_rad_s(m, np.array(1500.0)) == pytest.approx(0.5 * m.speed_at_pwm_max_rad_s)
    assert pwm_to_speed_rad_s(m, np.array(2200.0)) == pytest.approx(m.speed_at_pwm_max_rad_s)
    assert pwm_to_speed_rad_s(m, np.array(800.0)) == pytest.approx(m.speed_at_pwm_min_rad_s)
    speeds = np.linspace(0.0, m.speed_at_pwm_max_rad_s, 7)
    assert np.allclose(pwm_to_speed_rad_s(m, speed_to_pwm_us(m, speeds)), speeds)
