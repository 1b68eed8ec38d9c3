"""The SITL's batched inner loop agrees bit for bit with the per-vehicle reference.

The mixer kernel against :meth:`Mixer.mix`, and :class:`FleetAttitude` (law + mixer for
N vehicles in one call) against N :class:`AttitudeStage` objects, over several steps so
that the integrators and mode changes carry over.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import attitude as att
from companion.control.gains import attitude_params, load_gains
from sitl_sim.firmware.attitude_stage import AttitudeStage
from sitl_sim.firmware.fleet_attitude import FleetAttitude
from sitl_sim.physics import layout as L
from sitl_sim.physics.mixer import Mixer
from sitl_sim.physics.mixer_kernel import mix_pwm_kernel, pack_mix_params
from uavcore.airframe import load_airframe
from uavcore.rotation import quat_from_euler_zyx

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("x500_quadx", "os4_plus")
AIRFRAMES = {n: load_airframe(ROOT / "configs" / "vehicles" / f"{n}.toml") for n in NAMES}
GAINS = {n: load_gains(ROOT / "configs" / "gains" / f"{n}.toml") for n in NAMES}
PARAMS = {n: attitude_params(GAINS[n], AIRFRAMES[n], strict=False) for n in NAMES}


@settings(max_examples=400, deadline=None)
@given(
    st.sampled_from(NAMES),
    st.floats(-0.5, 1.5),
    st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-1.0, 1.0)),
)
def test_mixer_kernel_matches_the_mixer(name: str, thrust_frac: float, m_frac) -> None:  # type: ignore[no-untyped-def]
    af = AIRFRAMES[name]
    mixer = Mixer.from_airframe(af)
    thrust_n = thrust_frac * af.max_thrust_n
    moments = np.array(m_frac) * af.max_rotor_thrust_n * af.body.arm_length_m
    ref = mixer.mix(thrust_n, moments)
    pwm = np.empty(4)
    saturated = mix_pwm_kernel(pack_mix_params(mixer), thrust_n, *moments.tolist(), pwm)
    np.testing.assert_array_equal(pwm, ref.pwm_us)
    assert saturated == ref.saturated


angle = st.floats(-3.1, 3.1)
rate = st.floats(-6.0, 6.0)
setpoint = st.one_of(
    st.none(),
    st.tuples(
        st.just("attitude"),
        st.tuples(angle, st.floats(-1.5, 1.5), angle),
        st.floats(0.0, 1.0),
        st.one_of(st.none(), st.tuples(rate, rate, rate)),
    ),
    st.tuples(st.just("rates"), st.tuples(rate, rate, rate), st.floats(0.0, 1.0)),
)
vehicle_step = st.tuples(
    st.tuples(angle, st.floats(-1.5, 1.5), angle), st.tuples(rate, rate, rate), setpoint
)


def _setpoint(spec) -> att.AttitudeSetpoint | att.RateSetpoint | None:  # type: ignore[no-untyped-def]
    if spec is None:
        return None
    if spec[0] == "attitude":
        _, eul, thrust, ff = spec
        return att.AttitudeSetpoint(quat_from_euler_zyx(*eul), thrust,
                                    None if ff is None else np.array(ff))  # fmt: skip
    return att.RateSetpoint(np.array(spec[1]), spec[2])


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.sampled_from(NAMES), min_size=1, max_size=4),
    st.lists(st.lists(vehicle_step, min_size=4, max_size=4), min_size=1, max_size=6),
    st.floats(0.001, 0.01),
    st.integers(0, 3),
)
def test_fleet_attitude_matches_one_stage_per_vehicle(names, steps, dt_s, repeat) -> None:  # type: ignore[no-untyped-def]
    afs = [AIRFRAMES[n] for n in names]
    stages = [AttitudeStage(AIRFRAMES[n], PARAMS[n]) for n in names]
    fleet = FleetAttitude(afs, [PARAMS[n] for n in names])
    state = np.zeros((len(names), L.STATE_SIZE))
    for frame in steps:
        sps = [_setpoint(spec) for _, _, spec in frame]
        for _ in range(1 + repeat):  # the same set-point objects again (as between messages)
            for i in range(len(names)):
                eul, w, _ = frame[i]
                state[i, L.QUAT] = quat_from_euler_zyx(*eul) * 1.0001  # both normalise
                state[i, L.RATES] = w
            ref = np.empty((len(names), 4))
            for i, stage in enumerate(stages):
                sp = sps[i]
                if sp is None:
                    stage.reset()
                    ref[i] = afs[i].motor.pwm_min_us
                else:
                    x = state[i]
                    ref[i] = stage.step(x[L.QUAT], x[L.RATES], sp, dt_s).mix.pwm_us
                fleet.set_setpoint(i, sp)
            pwm = fleet.step(state, dt_s)
            np.testing.assert_array_equal(pwm, ref)
            for i, stage in enumerate(stages):
                got = fleet.controller_state(i)
                np.testing.assert_array_equal(got.integral_rad_x_s, stage.state.integral_rad_x_s)
                assert got.mode == stage.state.mode


def test_a_bad_measurement_raises_as_the_reference_does() -> None:
    af = AIRFRAMES["x500_quadx"]
    fleet = FleetAttitude([af, af], [PARAMS["x500_quadx"]] * 2)
    state = np.zeros((2, L.STATE_SIZE))
    state[:, 6] = 1.0
    state[1, 11] = np.nan
    for i in range(2):
        fleet.set_setpoint(i, att.AttitudeSetpoint(np.array([1.0, 0.0, 0.0, 0.0]), 0.5))
    with pytest.raises(ValueError, match="finite"):
        fleet.step(state, 0.004)


def test_new_params_take_effect_and_keep_the_integrators() -> None:
    af, p = AIRFRAMES["x500_quadx"], PARAMS["x500_quadx"]
    fleets = [FleetAttitude([af], [p]), FleetAttitude([af], [p])]
    stage = AttitudeStage(af, p)
    state = np.zeros((1, L.STATE_SIZE))
    state[0, L.QUAT] = quat_from_euler_zyx(0.1, -0.05, 0.2)
    sp = att.AttitudeSetpoint(np.array([1.0, 0.0, 0.0, 0.0]), 0.5)
    for _ in range(3):
        for fleet in fleets:
            fleet.set_setpoint(0, sp)
            fleet.step(state, 0.004)
        stage.step(state[0, L.QUAT], state[0, L.RATES], sp, 0.004)
    g = p.roll
    stiffer = att.AttitudeParams(type(g)(2 * g.k1, g.k2, g.c1, g.c2), p.pitch, p.yaw,
                                 p.inertia_diag_kg_m2, p.moment_limit_frd_n_m,
                                 p.integral_limit_rad_x_s)  # fmt: skip
    fleets[0].set_params(0, stiffer)
    stage.params = stiffer
    new, old = (f.step(state, 0.004).copy() for f in fleets)
    ref = stage.step(state[0, L.QUAT], state[0, L.RATES], sp, 0.004)
    np.testing.assert_array_equal(new[0], ref.mix.pwm_us)
    assert not np.array_equal(new, old)
