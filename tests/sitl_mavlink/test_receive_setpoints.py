"""SET_ATTITUDE_TARGET decoding on floats against a frozen copy of the numpy version.

``decode_px4`` / ``decode_ardupilot`` check the quaternion with scalar math and build
the PX4 attitude set-point with ``AttitudeSetpoint.of_quaternion``; the reference below
is the code as it was (numpy arrays, ``np.linalg.norm``, the validating constructor).
Same verdicts, same reasons, bitwise the same set-points, on random and hostile input:
NaN, infinities, non-unit and nearly unit quaternions (lengths at the 1e-3 tolerance),
out-of-range thrust and rates, every type_mask.
"""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np

from companion.control.attitude import AttitudeSetpoint, RateSetpoint
from sitl_sim.firmware.api import (
    TYPE_MASK_ATTITUDE_IGNORE,
    TYPE_MASK_PITCH_RATE_IGNORE,
    TYPE_MASK_ROLL_RATE_IGNORE,
    TYPE_MASK_THROTTLE_IGNORE,
    TYPE_MASK_THRUST_BODY_SET,
    TYPE_MASK_YAW_RATE_IGNORE,
    AttitudeTargetIn,
)
from sitl_sim.firmware.setpoints import (
    MAX_BODY_RATE_RAD_S,
    QUAT_UNIT_TOL,
    Px4Decoded,
    climb_rate_from_thrust,
    decode_ardupilot,
    decode_px4,
)

_RATE_BITS = (TYPE_MASK_ROLL_RATE_IGNORE, TYPE_MASK_PITCH_RATE_IGNORE, TYPE_MASK_YAW_RATE_IGNORE)


# --- the reference: setpoints.py before the float path (frozen copy) ----------------------


def _ref_quat(msg: AttitudeTargetIn) -> tuple[np.ndarray | None, str]:
    q = np.array(msg.q, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return None, "quaternion not finite"
    with np.errstate(over="ignore"):  # hostile input: the norm of 1e300s overflows to inf
        norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUAT_UNIT_TOL:
        return None, "non-unit quaternion"
    return q, ""


def _ref_rates(msg: AttitudeTargetIn) -> tuple[np.ndarray | None, bool, str]:
    used = [not msg.type_mask & b for b in _RATE_BITS]
    if not any(used):
        return None, False, ""
    r = np.array(msg.body_rates_frd_rad_s, dtype=float)
    out = np.zeros(3)
    for i in range(3):
        if used[i]:
            if not math.isfinite(r[i]):
                return None, False, "body rate not finite"
            if abs(r[i]) > MAX_BODY_RATE_RAD_S:
                return None, False, "body rate beyond limit"
            out[i] = r[i]
    return out, all(used), ""


def _ref_raw_thrust(msg: AttitudeTargetIn) -> tuple[float | None, str]:
    if msg.type_mask & TYPE_MASK_THRUST_BODY_SET:
        tb = msg.thrust_body
        if not all(math.isfinite(v) for v in tb):
            return None, "thrust_body not finite"
        return -float(tb[2]), ""
    if not math.isfinite(msg.thrust):
        return None, "thrust not finite"
    return float(msg.thrust), ""


def _ref_decode_px4(msg: AttitudeTargetIn, last: float | None) -> tuple[Px4Decoded | None, str]:
    mask = msg.type_mask
    if mask & TYPE_MASK_THROTTLE_IGNORE:
        if last is None:
            return None, "throttle ignored, no previous thrust"
        thrust = last
    else:
        t, err = _ref_raw_thrust(msg)
        if t is None:
            return None, err
        if not 0.0 <= t <= 1.0:
            return None, f"thrust {t:.3g} outside [0, 1]"
        thrust = t
    rates, _, err = _ref_rates(msg)
    if err:
        return None, err
    if mask & TYPE_MASK_ATTITUDE_IGNORE:
        if rates is None:
            return None, "attitude and rates both ignored"
        return Px4Decoded(RateSetpoint(rates, thrust), thrust), ""
    q, err = _ref_quat(msg)
    if q is None:
        return None, err
    return Px4Decoded(AttitudeSetpoint(q, thrust, rates_ff_frd_rad_s=rates), thrust), ""


def _ref_decode_ardupilot(msg: AttitudeTargetIn, use_thrust: bool) -> tuple[Any, str]:
    mask = msg.type_mask
    if mask & TYPE_MASK_THROTTLE_IGNORE:
        return None, "throttle ignored"
    ignored = [bool(mask & b) for b in _RATE_BITS]
    if any(ignored) and not all(ignored):
        return None, "mixed rate bits"
    rates, _, err = _ref_rates(msg)
    if err:
        return None, err
    q = None
    if not mask & TYPE_MASK_ATTITUDE_IGNORE:
        q, err = _ref_quat(msg)
        if q is None:
            return None, err
    elif rates is None:
        return None, "attitude and rates both ignored"
    if not math.isfinite(msg.thrust):
        return None, "thrust not finite"
    r = np.zeros(3) if rates is None else rates
    if use_thrust:
        t = min(max(float(msg.thrust), -1.0), 1.0)
        return (q, r, True, 0.0, max(t, 0.0)), ""
    return (q, r, False, climb_rate_from_thrust(float(msg.thrust), 2.5, 1.5), 0.0), ""


# --- comparison -----------------------------------------------------------------------------


def _bits(x: Any) -> Any:
    """A value with its arrays as (dtype, shape, bytes, writeable): bitwise comparable."""
    if isinstance(x, np.ndarray):
        return (x.dtype.str, x.shape, x.tobytes(), x.flags.writeable)
    if isinstance(x, float):
        return x.hex()
    if isinstance(x, tuple | list):
        return tuple(_bits(v) for v in x)
    if x is None or isinstance(x, bool | int | str):
        return x
    return (type(x).__name__, _bits(tuple(vars(x).values())))


def _quat_near_unit(rng: random.Random) -> tuple[float, float, float, float]:
    a = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(v * v for v in a))
    scale = rng.choice(
        (1.0, 1.0, 1.0 + QUAT_UNIT_TOL, 1.0 - QUAT_UNIT_TOL, rng.uniform(0.99, 1.01))
    )
    scale *= 1.0 + rng.choice((0.0, 1e-15, -1e-15, 3e-16, -3e-16, 1e-13, -1e-13))
    q = [v / n * scale for v in a]
    return (q[0], q[1], q[2], q[3])


def _hostile(rng: random.Random) -> float:
    return rng.choice((math.nan, math.inf, -math.inf, 1e300, -0.0, 5e-324, 3.4e38))


def _targets(rng: random.Random, n: int) -> list[AttitudeTargetIn]:
    out = []
    for _ in range(n):
        if rng.random() < 0.8:
            q = _quat_near_unit(rng)
        else:
            q = tuple(rng.choice((_hostile(rng), rng.uniform(-1, 1))) for _ in range(4))  # type: ignore[assignment]
        mask = rng.choice((7, 7, 0, 1, 2, 4, 3, 5, 6, 32, 39, 64, 71, 128, 135, 160, 255))
        mask = mask if rng.random() < 0.9 else rng.randrange(256)

        def num() -> float:
            return _hostile(rng) if rng.random() < 0.1 else rng.uniform(-1.2, 1.2)

        rates = tuple(rng.choice((0.0, num(), rng.uniform(-25, 25))) for _ in range(3))
        thrust = rng.choice((rng.random(), num(), 1.0, 0.0, 1.0000001, -1e-9))
        body = tuple(rng.choice((0.0, num(), -rng.random())) for _ in range(3))
        out.append(AttitudeTargetIn(rng.randrange(2**32), mask, q, rates, thrust, body))  # type: ignore[arg-type]
    return out


def test_decode_px4_matches_the_numpy_reference() -> None:
    rng = random.Random(424242)
    verdicts = set()
    for msg in _targets(rng, 20000):
        last = rng.choice((None, 0.4, rng.random()))
        got = decode_px4(msg, last)
        ref = _ref_decode_px4(msg, last)
        assert _bits(got) == _bits(ref), msg
        verdicts.add(got[1].split(" ")[0] if got[1] else "ok")
    assert {"ok", "non-unit", "quaternion", "thrust", "body", "attitude"} <= verdicts


def test_decode_ardupilot_matches_the_numpy_reference() -> None:
    rng = random.Random(99)
    for msg in _targets(rng, 20000):
        use_thrust = rng.random() < 0.5
        tgt, err = decode_ardupilot(msg, use_thrust, 2.5, 1.5)
        ref, ref_err = _ref_decode_ardupilot(msg, use_thrust)
        assert err == ref_err, msg
        if ref is None:
            assert tgt is None
            continue
        assert tgt is not None
        fields = (tgt.q_frd_to_ned, tgt.rates_frd_rad_s, tgt.use_thrust)
        fields += (tgt.climb_rate_m_s, tgt.thrust_norm)
        assert _bits(fields) == _bits(ref), msg


def test_unit_tolerance_boundary_is_numpys_verdict() -> None:
    """Lengths a few ulps either side of 1 +- QUAT_UNIT_TOL get np.linalg.norm's verdict."""
    rng = random.Random(3)
    for _ in range(5000):
        a = [rng.gauss(0, 1) for _ in range(4)]
        n = math.sqrt(sum(v * v for v in a))
        edge = rng.choice((1.0 + QUAT_UNIT_TOL, 1.0 - QUAT_UNIT_TOL))
        scale = edge * (1.0 + rng.randint(-8, 8) * 2.2e-16)
        q = tuple(v / n * scale for v in a)
        msg = AttitudeTargetIn(0, 7, q, (0.0, 0.0, 0.0), 0.5)  # type: ignore[arg-type]
        ok_ref = abs(float(np.linalg.norm(np.array(q))) - 1.0) <= QUAT_UNIT_TOL
        dec, err = decode_px4(msg, None)
        assert (dec is not None) == ok_ref, (q, err)
