"""Memory layout of the vectorised physics: state and parameter columns.

The world keeps all vehicles in two float64 arrays so that one compiled
kernel steps them together:

``state`` (N, STATE_SIZE), per vehicle:
    pos_ned_m (3), vel_ned_m_s (3), q_frd_to_ned (4: w, x, y, z),
    rates_frd_rad_s (3), rotor_speed_rad_s (4, output-channel order).

``params`` (N, PARAM_SIZE), per vehicle, packed from an
:class:`uavcore.airframe.Airframe` by :func:`pack_params`.
"""

from __future__ import annotations

import numpy as np

from uavcore.airframe import Airframe

# --- state columns ---------------------------------------------------------------------------
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATES = slice(10, 13)
ROTOR = slice(13, 17)
STATE_SIZE = 17

# --- parameter columns -----------------------------------------------------------------------
P_MASS = 0  # kg
P_IXX = 1  # kg m^2
P_IYY = 2
P_IZZ = 3
P_B = 4  # thrust coefficient, N s^2
P_D = 5  # drag torque coefficient, N m s^2
P_JR = 6  # rotor inertia, kg m^2
P_CHUB = 7  # hub force coefficient, N s^2/(rad m)
P_CROLL = 8  # rolling moment coefficient, N s^2/rad
P_KDRAG_X = 9  # 0.5 rho A C_x, kg/m (drag force = -k v|v|)
P_KDRAG_Y = 10
P_KDRAG_Z = 11
P_TAU = 12  # motor time constant, s
P_SPEED_LO = 13  # rotor speed at PWM min, rad/s
P_SPEED_HI = 14  # rotor speed at PWM max, rad/s
P_PWM_MIN = 15  # us
P_PWM_MAX = 16  # us
P_ROTOR_POS = 17  # 12 values: rotor i at P_ROTOR_POS + 3 i (FRD, m)
P_SPIN = 29  # 4 values: +1 CCW, -1 CW
P_GRAVITY = 33  # m/s^2 (+ down)
PARAM_SIZE = 34


def pack_params(airframe: Airframe, gravity_m_s2: float) -> np.ndarray:
    """Pack an airframe into one parameter row (PARAM_SIZE,) for the kernel."""
    b, r, m = airframe.body, airframe.rotor, airframe.motor
    p = np.zeros(PARAM_SIZE)
    p[P_MASS] = b.mass_kg
    p[P_IXX], p[P_IYY], p[P_IZZ] = b.inertia_xx_kg_m2, b.inertia_yy_kg_m2, b.inertia_zz_kg_m2
    p[P_B] = r.thrust_coeff_n_s2
    p[P_D] = r.drag_torque_coeff_n_m_s2
    p[P_JR] = r.inertia_kg_m2
    p[P_CHUB] = r.hub_force_coeff_n_s2_rad_m
    p[P_CROLL] = r.rolling_moment_coeff_n_s2_rad
    half_rho_a = 0.5 * b.air_density_kg_m3 * b.drag_area_m2
    p[P_KDRAG_X] = half_rho_a * b.drag_coeff_x
    p[P_KDRAG_Y] = half_rho_a * b.drag_coeff_y
    p[P_KDRAG_Z] = half_rho_a * b.drag_coeff_z
    p[P_TAU] = m.time_constant_s
    p[P_SPEED_LO] = m.speed_at_pwm_min_rad_s
    p[P_SPEED_HI] = m.speed_at_pwm_max_rad_s
    p[P_PWM_MIN] = m.pwm_min_us
    p[P_PWM_MAX] = m.pwm_max_us
    pos_frd_m, spin = airframe.rotor_layout()
    p[P_ROTOR_POS : P_ROTOR_POS + 12] = pos_frd_m.reshape(-1)
    p[P_SPIN : P_SPIN + 4] = spin
    p[P_GRAVITY] = gravity_m_s2
    return p
