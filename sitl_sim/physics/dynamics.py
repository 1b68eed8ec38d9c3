"""Quadrotor rigid-body dynamics and the fixed-step RK4 integrator (compiled with numba).

The model is the paper's Newton-Euler body (eq 6) with the forces and moments
of eq 7, written with a quaternion instead of Euler angles so that it holds
at any attitude. Per vehicle, with R = R(q_frd_to_ned), v_a = v - wind:

    T_i = b Omega_i^2,  Q_i = d Omega_i^2                       (rotor thrust, drag torque)
    H_i = -c_h Omega_i (v_a,frd,x, v_a,frd,y, 0)                 (hub force, in the rotor plane)
    F_i = H_i + (0, 0, -T_i)                                     (FRD)
    m dv/dt = R sum F_i - k (.) v_a |v_a| + m g e_z              (NED; k = 0.5 rho A C per axis)
    I dw/dt = sum r_i x F_i + sum s_i Q_i e_z + sum R_m,i
              - w x I w - w x h + J_r (sum s_i dOmega_i/dt) e_z
    h = -J_r Omega_r e_z,  Omega_r = sum s_i Omega_i             (rotor angular momentum, FRD)
    R_m,i = s_i c_rm Omega_i (-v_a,frd,x, v_a,frd,y, 0)          (rolling moment)
    dq/dt = 0.5 q (x) (0, w)
    dOmega_i/dt = (Omega_cmd,i - Omega_i) / tau,  Omega_cmd = ESC(PWM) saturated

Departures from the printed eq 7 (see shared/reference/paper-notes.md):
- the left-hand sides are accelerations, and drag is quadratic, v|v|;
- z uses cos(phi) cos(theta) (here: the third row of R), not cos(phi) cos(psi);
- the gyroscopic term is -w x h. Written out it is +J_r Omega_r q in roll and
  -J_r Omega_r p in pitch; the paper prints a + in both. The sign here is the
  one that conserves the angular momentum I w + h of body plus rotors
  (tests/physics/test_dynamics.py checks that), and matches Bouabdallah's OS4
  model that the paper cites;
- the yaw rotor term is the reaction to rotor acceleration, J_r dOmega_r/dt;
- hub forces act at the rotor hubs r_i = (x_i, y_i, -h): their moments give
  the paper's h sum H and l (H_x2 - H_x4) terms without writing them apart.

The rolling moment's sign follows the advancing blade: a CCW rotor moving
forward lifts more on its right, which rolls the body left.
"""

from __future__ import annotations

import numba
import numpy as np

# Parameter columns (duplicated as literals so numba freezes them as constants).
from sitl_sim.physics.layout import (
    P_B,
    P_CHUB,
    P_CROLL,
    P_D,
    P_GRAVITY,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_JR,
    P_KDRAG_X,
    P_KDRAG_Y,
    P_KDRAG_Z,
    P_MASS,
    P_PWM_MAX,
    P_PWM_MIN,
    P_ROTOR_POS,
    P_SPEED_HI,
    P_SPEED_LO,
    P_SPIN,
    P_TAU,
    STATE_SIZE,
)

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def esc_speed_cmd(p: np.ndarray, pwm_us: float) -> float:
    """ESC map: PWM [us] to commanded rotor speed [rad/s], affine, saturated."""
    frac = (pwm_us - p[P_PWM_MIN]) / (p[P_PWM_MAX] - p[P_PWM_MIN])
    if frac < 0.0:
        frac = 0.0
    elif frac > 1.0:
        frac = 1.0
    return p[P_SPEED_LO] + frac * (p[P_SPEED_HI] - p[P_SPEED_LO])


@_jit
def derivative(
    x: np.ndarray, p: np.ndarray, speed_cmd: np.ndarray, wind_ned: np.ndarray, out: np.ndarray
) -> None:
    """Time derivative of one vehicle's state (STATE_SIZE,) into ``out``.

    Args:
        x: state row (layout.py), p: parameter row, speed_cmd: (4,) commanded
            rotor speeds [rad/s] (already saturated), wind_ned: (3,) [m/s].
    """
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    # Rotation FRD -> NED from the (unit) quaternion.
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

    van = x[3] - wind_ned[0]
    vae = x[4] - wind_ned[1]
    vad = x[5] - wind_ned[2]
    # Air-relative velocity in FRD: R^T v_a.
    vbx = r00 * van + r10 * vae + r20 * vad
    vby = r01 * van + r11 * vae + r21 * vad

    b = p[P_B]
    d = p[P_D]
    jr = p[P_JR]
    chub = p[P_CHUB]
    croll = p[P_CROLL]
    tau = p[P_TAU]

    fx = 0.0
    fy = 0.0
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    omega_r = 0.0
    omega_r_dot = 0.0
    for i in range(4):
        w = x[13 + i]
        s = p[P_SPIN + i]
        rx = p[P_ROTOR_POS + 3 * i]
        ry = p[P_ROTOR_POS + 3 * i + 1]
        rz = p[P_ROTOR_POS + 3 * i + 2]
        wdot = (speed_cmd[i] - w) / tau
        out[13 + i] = wdot
        thrust = b * w * w
        hx = -chub * w * vbx
        hy = -chub * w * vby
        hz = -thrust
        fx += hx
        fy += hy
        fz += hz
        # r x F
        mx += ry * hz - rz * hy
        my += rz * hx - rx * hz
        mz += rx * hy - ry * hx
        # drag torque reaction and rolling moment
        mz += s * d * w * w
        mx += -s * croll * w * vbx
        my += s * croll * w * vby
        omega_r += s * w
        omega_r_dot += s * wdot

    m = p[P_MASS]
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = (r00 * fx + r01 * fy + r02 * fz - p[P_KDRAG_X] * van * abs(van)) / m
    out[4] = (r10 * fx + r11 * fy + r12 * fz - p[P_KDRAG_Y] * vae * abs(vae)) / m
    out[5] = (r20 * fx + r21 * fy + r22 * fz - p[P_KDRAG_Z] * vad * abs(vad)) / m + p[P_GRAVITY]

    wx, wy, wz = x[10], x[11], x[12]
    ixx, iyy, izz = p[P_IXX], p[P_IYY], p[P_IZZ]
    # - w x (I w)
    mx += -(wy * izz * wz - wz * iyy * wy)
    my += -(wz * ixx * wx - wx * izz * wz)
    mz += -(wx * iyy * wy - wy * ixx * wx)
    # - w x h, h = (0, 0, -J_r Omega_r)
    mx += jr * omega_r * wy
    my += -jr * omega_r * wx
    # reaction to rotor acceleration
    mz += jr * omega_r_dot
    out[10] = mx / ixx
    out[11] = my / iyy
    out[12] = mz / izz

    # dq/dt = 0.5 q (x) (0, w)
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)


@_jit
def _ground_contact(x: np.ndarray, ground_down_m: float) -> float:
    """Keep a vehicle on or above the ground plane; returns the impact speed [m/s] (0 if none).

    A vehicle at or below the ground with a downward velocity is put on the
    ground, stopped (no bounce, no sliding: friction of the landing gear),
    levelled to its yaw, and its body rates zeroed, as ArduPilot's SITL does.
    A vehicle on the ground whose thrust exceeds its weight gets an upward
    velocity from the integrator and leaves the ground on the next step.
    """
    if x[2] < ground_down_m:
        return 0.0
    impact = 0.0
    if x[5] > 0.0:
        impact = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5])
        x[3] = 0.0
        x[4] = 0.0
        x[5] = 0.0
        # level, keeping heading: yaw from the rotation matrix
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        x[6] = np.cos(0.5 * yaw)
        x[7] = 0.0
        x[8] = 0.0
        x[9] = np.sin(0.5 * yaw)
        x[10] = 0.0
        x[11] = 0.0
        x[12] = 0.0
    x[2] = ground_down_m
    return impact


@_jit
def rk4_steps(
    state: np.ndarray,
    params: np.ndarray,
    pwm_us: np.ndarray,
    wind_ned: np.ndarray,
    dt_s: float,
    n_steps: int,
    ground_down_m: float,
    impact_speed: np.ndarray,
    rows: np.ndarray,
) -> None:
    """Advance the vehicles ``rows`` by ``n_steps`` RK4 steps of ``dt_s`` in place.

    Args:
        state: (N, STATE_SIZE) in/out.
        params: (N, PARAM_SIZE).
        pwm_us: (N, 4) ESC inputs [us], held over the n_steps (zero-order hold).
        wind_ned: (N, 3) wind at each vehicle [m/s], held over the n_steps.
        dt_s: integration step [s].
        n_steps: number of steps.
        ground_down_m: ground plane height as a down coordinate [m].
        impact_speed: (N,) out: the largest touchdown speed seen in this call [m/s].
        rows: (M,) int64, the vehicles to advance (each one's arithmetic does not depend
            on the others; the rest of the arrays is left as it is).
    """
    k1 = np.empty(STATE_SIZE)
    k2 = np.empty(STATE_SIZE)
    k3 = np.empty(STATE_SIZE)
    k4 = np.empty(STATE_SIZE)
    tmp = np.empty(STATE_SIZE)
    cmd = np.empty(4)
    half = 0.5 * dt_s
    sixth = dt_s / 6.0
    for r in range(rows.shape[0]):
        v = rows[r]
        x = state[v]
        p = params[v]
        wind = wind_ned[v]
        for i in range(4):
            cmd[i] = esc_speed_cmd(p, pwm_us[v, i])
        impact_speed[v] = 0.0
        for _ in range(n_steps):
            derivative(x, p, cmd, wind, k1)
            for j in range(STATE_SIZE):
                tmp[j] = x[j] + half * k1[j]
            derivative(tmp, p, cmd, wind, k2)
            for j in range(STATE_SIZE):
                tmp[j] = x[j] + half * k2[j]
            derivative(tmp, p, cmd, wind, k3)
            for j in range(STATE_SIZE):
                tmp[j] = x[j] + dt_s * k3[j]
            derivative(tmp, p, cmd, wind, k4)
            for j in range(STATE_SIZE):
                x[j] += sixth * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            # renormalise the quaternion (RK4 drifts off the unit sphere slowly)
            qn = np.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
            for j in range(6, 10):
                x[j] /= qn
            hit = _ground_contact(x, ground_down_m)
            if hit > impact_speed[v]:
                impact_speed[v] = hit


def state_derivative(
    state_row: np.ndarray, params_row: np.ndarray, pwm_us: np.ndarray, wind_ned: np.ndarray
) -> np.ndarray:
    """Convenience for tests and analysis: d(state)/dt of one vehicle for given PWM [us]."""
    cmd = np.array([esc_speed_cmd(params_row, float(u)) for u in pwm_us])
    out = np.empty(STATE_SIZE)
    derivative(
        np.ascontiguousarray(state_row, dtype=float),
        params_row,
        cmd,
        np.asarray(wind_ned, float),
        out,
    )
    return out
