"""The SITL's numba attitude kernel agrees with the reference Python law."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import attitude as att
from companion.control.gains import attitude_params, load_gains
from sitl_sim.firmware.attitude_kernel import AttitudeKernel
from uavcore.airframe import load_airframe
from uavcore.rotation import quat_from_euler_zyx

ROOT = Path(__file__).resolve().parents[2]
AF = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
GAINS = load_gains(ROOT / "configs" / "gains" / "x500_quadx.toml")
PARAMS = attitude_params(GAINS, AF, strict=False)
KERNEL = AttitudeKernel(PARAMS)

angle = st.floats(-3.1, 3.1)
rate = st.floats(-8.0, 8.0)


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(angle, st.floats(-1.5, 1.5), angle),
    st.tuples(angle, st.floats(-1.5, 1.5), angle),
    st.tuples(rate, rate, rate),
    st.one_of(st.none(), st.tuples(rate, rate, rate)),
    st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    st.sampled_from(["attitude", "none", "rates"]),
    st.floats(0.0005, 0.02),
    st.floats(0.0, 1.0),
)
def test_kernel_matches_the_python_law(eul, eul_sp, w, ff, integ, mode, dt, thrust) -> None:
    q = quat_from_euler_zyx(*eul) * 1.0001  # not exactly unit: both normalise
    sp = att.AttitudeSetpoint(quat_from_euler_zyx(*eul_sp), thrust,
                              None if ff is None else np.array(ff))  # fmt: skip
    state = att.AttitudeState(np.array(integ), mode)  # type: ignore[arg-type]
    ref_out, ref_state = att.step(PARAMS, state, att.AttitudeInput(q, np.array(w), sp), dt)
    out, new_state = KERNEL.step(state, q, np.array(w), sp, dt)
    for name in ("moments_frd_n_m", "error_frd_rad", "rates_des_frd_rad_s", "chi1", "chi2"):
        np.testing.assert_allclose(getattr(out, name), getattr(ref_out, name),
                                   rtol=1e-9, atol=1e-9, err_msg=name)  # fmt: skip
    assert out.saturation == ref_out.saturation
    assert (out.thrust_norm, out.thrust_n, out.mode) == (
        ref_out.thrust_norm, ref_out.thrust_n, ref_out.mode)  # fmt: skip
    np.testing.assert_allclose(new_state.integral_rad_x_s, ref_state.integral_rad_x_s,
                               rtol=1e-9, atol=1e-12)  # fmt: skip
    assert new_state.mode == ref_state.mode
