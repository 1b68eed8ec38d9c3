"""Several attitude frames of a group of vehicles in one numba call (the lockstep tick).

Per frame the SITL runs, for the vehicles ``rows``: the attitude law and mixer
(:meth:`FleetAttitude.step <sitl_sim.firmware.fleet_attitude.FleetAttitude.step>`), the
ESC inputs (:meth:`World.set_pwm <sitl_sim.physics.world.World.set_pwm>`: a copy, with a
non-finite entry replaced by the vehicle's PWM min) and ``ppa`` RK4 steps
(:meth:`World.step_rows <sitl_sim.physics.world.World.step_rows>`). Three Python calls
and their numpy glue cost more than the compiled work inside them. When nothing else
happens between frames (no firmware step: sitl_sim/lockstep.py), :func:`fly_frames`
does a run of frames in one call of :func:`frames_kernel`: the same kernels in the same
order on the same arrays, so the same bits (tests/sitl_firmware/test_frames_kernel.py), and it
records each frame's end state and PWM for the telemetry and the ground truth.

A vehicle whose measured attitude is not finite takes the reference attitude path
(``FleetAttitude._reference_step``), which is Python: the kernel stops after that
frame's attitude step, :func:`fly_frames` finishes the frame with the per-frame calls and
goes on from the next one. A gusty wind changes with time, so its rows are computed per
frame as ``World`` does, one frame per kernel call.

numba's on-disk cache (``cache=True``) is keyed on this file only: after editing the
kernels it calls (sitl_sim/firmware/fleet_attitude.py and what that calls,
sitl_sim/physics/dynamics.py), a stale compiled copy may live on in
:func:`frames_kernel` until this file changes too (or the ``__pycache__`` entries go);
the bit-for-bit tests fail if it does.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sitl_sim.firmware.fleet_attitude import FleetAttitude, fleet_attitude_kernel
from sitl_sim.physics import layout as L
from sitl_sim.physics.dynamics import rk4_steps
from sitl_sim.physics.world import World

_P_PWM_MIN = L.P_PWM_MIN


@njit(cache=True)
def frames_kernel(
    law: tuple,
    dt_att_s: float,
    att_pwm_us: np.ndarray,
    deferred: np.ndarray,
    rows: np.ndarray,
    params: np.ndarray,
    world_pwm_us: np.ndarray,
    wind_rows: np.ndarray,
    dt_s: float,
    ppa: int,
    ground_down_m: float,
    impact_speed: np.ndarray,
    first: int,
    stop: int,
    states_out: np.ndarray,
    pwm_out: np.ndarray,
) -> int:
    """Frames ``first`` .. ``stop - 1``: per frame the attitude kernel for ``rows``
    (``law``: ``FleetAttitude.kernel_arrays(state)``), then (unless it deferred a
    vehicle) every vehicle's ESC inputs from its output as ``World.set_pwm`` sets them,
    ``ppa`` RK4 steps of ``rows`` and the record of their state and PWM in
    ``states_out[f]``, ``pwm_out[f]``.

    Returns ``stop``, or the frame whose attitude step deferred a vehicle (the rest of
    that frame not done).
    """
    state = law[1]
    n = state.shape[0]
    for f in range(first, stop):
        n_deferred = fleet_attitude_kernel(*law, dt_att_s, att_pwm_us, deferred, rows)  # type: ignore[call-arg]
        if n_deferred:
            return f
        for v in range(n):
            for k in range(4):
                u = att_pwm_us[v, k]
                world_pwm_us[v, k] = u if np.isfinite(u) else params[v, _P_PWM_MIN]
        rk4_steps(state, params, world_pwm_us, wind_rows, dt_s, ppa, ground_down_m,
                  impact_speed, rows)  # fmt: skip
        for r in range(rows.shape[0]):
            v = rows[r]
            states_out[f, v, :] = state[v, :]
            pwm_out[f, v, :] = world_pwm_us[v, :]
    return stop


def fly_frames(
    world: World,
    attitude: FleetAttitude,
    rows: np.ndarray,
    at_steps: int,
    frames: int,
    ppa: int,
    dt_att_s: float,
    states_out: np.ndarray,
    pwm_out: np.ndarray,
) -> None:
    """Fly ``rows`` (int64) through ``frames`` attitude frames from integration step
    ``at_steps``, the set-points held, as ``frames`` rounds of ``attitude.step(state,
    dt_att_s, rows)``, ``world.set_pwm(...)``, ``world.step_rows(rows, at, ppa)`` would:
    the same bits. ``states_out[f, rows]`` (frames, N, STATE_SIZE) and ``pwm_out[f,
    rows]`` (frames, N, 4) get the state and PWM at the end of each frame ``f``.

    ``world.pwm_us`` is written in place (``set_pwm`` would put a new array there).
    """
    if world.pwm_us.shape != attitude.pwm_us.shape or not world.pwm_us.flags.writeable:
        world.pwm_us = np.array(world.pwm_us, dtype=float)
    gusts = world.wind.gusts
    law = attitude.kernel_arrays(world.state)
    f = 0
    while f < frames:
        stop = f + 1 if gusts else frames
        world.prepare_wind(at_steps + f * ppa, ppa)
        done = frames_kernel(
            law, float(dt_att_s), attitude.pwm_us, attitude._deferred, rows, world.params,
            world.pwm_us, world._wind_rows, world.dt_s, int(ppa), world.ground_down_m,
            world.impact_speed_m_s, f, stop, states_out, pwm_out,
        )  # fmt: skip
        if done == stop:
            f = stop
            continue
        state = world.state  # frame `done`: the deferred vehicles' reference path, then on
        for i in rows[attitude._deferred[rows]].tolist():
            attitude._reference_step(i, state[i], dt_att_s)
        world.set_pwm(attitude.pwm_us)
        world.step_rows(rows, at_steps + done * ppa, ppa)
        states_out[done, rows] = state[rows]
        pwm_out[done, rows] = world.pwm_us[rows]
        f = done + 1
