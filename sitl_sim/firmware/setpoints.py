"""SET_ATTITUDE_TARGET validation and decoding, per persona (checklist 3.2, 3.3, 6.3).

Nothing that fails here may move the vehicle: the firmware keeps the last good target,
does not count a rejected message as offboard proof of life, and warns (rate-limited).

Fields are checked only where the type_mask says they are used:

- quaternion (ATTITUDE_IGNORE clear): finite and ``| |q| - 1 | <= 1e-3`` (ArduPilot's
  own test, applied to PX4 too; PX4 itself would normalise silently, but a non-unit
  quaternion is a sender bug this SITL reports);
- body rates (any rate bit clear): finite and ``|rate| <= MAX_BODY_RATE_RAD_S`` (20 rad/s,
  far beyond any real rate limit; PX4's MC_*RATE_MAX are 3.5-3.8 rad/s);
- thrust (THROTTLE_IGNORE clear): finite; PX4 persona: within [0, 1] (``-thrust_body[2]``
  with THRUST_BODY_SET), out of range is rejected rather than clamped; ArduPilot
  persona: clamped, as ArduCopter does (climb-rate demand 0..1, or thrust -1..1 with
  GUID_OPTIONS bit 3, negative thrust then flies as 0).

PX4 persona: THROTTLE_IGNORE keeps the previous thrust (rejected when there is none);
attitude with some rates gives an attitude set-point with those rates as feed-forward
(ignored axes 0); ATTITUDE_IGNORE gives a body-rate set-point (ignored axes 0); both
ignored is rejected.

ArduPilot persona (``handle_message_set_attitude_target``): rejected when the throttle
is ignored, the rate bits are mixed (some but not all ignored) or the quaternion is not
unit length. Thrust is a climb rate by default: ``(t - 0.5) * 2 * WPNAV_SPEED_UP`` above
0.5, ``-(0.5 - t) * 2 * WPNAV_SPEED_DN`` below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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

MAX_BODY_RATE_RAD_S = 20.0
"""largest accepted body-rate component [rad/s]"""
QUAT_UNIT_TOL = 1e-3
"""accepted | |q| - 1 |"""
_RATE_BITS = (TYPE_MASK_ROLL_RATE_IGNORE, TYPE_MASK_PITCH_RATE_IGNORE, TYPE_MASK_YAW_RATE_IGNORE)
_ALL_RATE_BITS = (
    TYPE_MASK_ROLL_RATE_IGNORE | TYPE_MASK_PITCH_RATE_IGNORE | TYPE_MASK_YAW_RATE_IGNORE
)
_NORM_TIE_TOL = 1e-12
"""| |q| - 1 | this close to QUAT_UNIT_TOL is decided with numpy's norm, as it always was"""


def _unit_quat(msg: AttitudeTargetIn) -> tuple[tuple[float, float, float, float] | None, str]:
    """The quaternion (w, x, y, z) if finite and of unit length (QUAT_UNIT_TOL), else None.

    Scalar math (a 4-float norm through numpy costs microseconds); numpy's norm may sum
    in another order, so a length within ``_NORM_TIE_TOL`` of the tolerance is decided
    by ``np.linalg.norm`` itself: every quaternion gets the verdict it always got.
    """
    q = msg.q
    if len(q) != 4:
        return None, "quaternion not finite"
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    if not (math.isfinite(w) and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return None, "quaternion not finite"
    off_unit = abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0)
    if abs(off_unit - QUAT_UNIT_TOL) <= _NORM_TIE_TOL:
        off_unit = abs(float(np.linalg.norm(np.array((w, x, y, z)))) - 1.0)
    if off_unit > QUAT_UNIT_TOL:
        return None, "non-unit quaternion"
    return (w, x, y, z), ""


def _quat(msg: AttitudeTargetIn) -> tuple[np.ndarray | None, str]:
    """``_unit_quat`` as an array (the ArduPilot target keeps one)."""
    q, err = _unit_quat(msg)
    return (None, err) if q is None else (np.array(q), "")


def _rates(msg: AttitudeTargetIn) -> tuple[np.ndarray | None, bool, str]:
    """(rates with ignored axes 0 or None when all ignored, all_used, error)."""
    if msg.type_mask & _ALL_RATE_BITS == _ALL_RATE_BITS:
        return None, False, ""
    used = [not msg.type_mask & b for b in _RATE_BITS]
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


def _raw_thrust(msg: AttitudeTargetIn) -> tuple[float | None, str]:
    """The thrust the message carries (PX4: -thrust_body[2] with THRUST_BODY_SET)."""
    if msg.type_mask & TYPE_MASK_THRUST_BODY_SET:
        tb = msg.thrust_body
        if not all(math.isfinite(v) for v in tb):
            return None, "thrust_body not finite"
        return -float(tb[2]), ""
    if not math.isfinite(msg.thrust):
        return None, "thrust not finite"
    return float(msg.thrust), ""


@dataclass(frozen=True)
class Px4Decoded:
    """An accepted PX4 target: the attitude-stage set-point it flies."""

    setpoint: AttitudeSetpoint | RateSetpoint
    thrust_norm: float
    """collective thrust [0..1] (kept when a later message ignores the throttle)"""


def decode_px4(
    msg: AttitudeTargetIn, last_thrust_norm: float | None
) -> tuple[Px4Decoded | None, str]:
    """Validate and decode for the PX4 persona: (decoded, "") or (None, reason)."""
    mask = msg.type_mask
    if mask == _ALL_RATE_BITS:  # the usual target (attitude + thrust), valid: at once
        raw = msg.thrust
        if math.isfinite(raw) and 0.0 <= raw <= 1.0:
            q, _ = _unit_quat(msg)
            if q is not None:
                thrust = float(raw)
                return Px4Decoded(AttitudeSetpoint.of_quaternion(list(q), thrust), thrust), ""
        # otherwise the general path below gives the reason
    if mask & TYPE_MASK_THROTTLE_IGNORE:
        if last_thrust_norm is None:
            return None, "throttle ignored, no previous thrust"
        thrust = last_thrust_norm
    else:
        t, err = _raw_thrust(msg)
        if t is None:
            return None, err
        if not 0.0 <= t <= 1.0:
            return None, f"thrust {t:.3g} outside [0, 1]"
        thrust = t
    rates, _, err = _rates(msg)
    if err:
        return None, err
    if mask & TYPE_MASK_ATTITUDE_IGNORE:
        if rates is None:
            return None, "attitude and rates both ignored"
        return Px4Decoded(RateSetpoint(rates, thrust), thrust), ""
    q, err = _unit_quat(msg)
    if q is None:
        return None, err
    if rates is None:
        return Px4Decoded(AttitudeSetpoint.of_quaternion(list(q), thrust), thrust), ""
    return Px4Decoded(AttitudeSetpoint(np.array(q), thrust, rates_ff_frd_rad_s=rates), thrust), ""


@dataclass(frozen=True)
class GuidedAngleTarget:
    """An accepted ArduPilot guided-angle target (``ModeGuided::set_angle``).

    Attributes:
        q_frd_to_ned: desired attitude, or None when the attitude is ignored (rates only).
        rates_frd_rad_s: body rates [rad/s] (zeros when all ignored): feed-forward with
            an attitude, the rate demand without one.
        use_thrust: True when ``thrust_norm`` is collective thrust (GUID_OPTIONS bit 3).
        climb_rate_m_s: climb-rate demand, up positive [m/s] (when not use_thrust).
        thrust_norm: collective thrust [0..1] (when use_thrust).
    """

    q_frd_to_ned: np.ndarray | None
    rates_frd_rad_s: np.ndarray
    use_thrust: bool
    climb_rate_m_s: float = 0.0
    thrust_norm: float = 0.0


def climb_rate_from_thrust(thrust: float, speed_up_m_s: float, speed_dn_m_s: float) -> float:
    """ArduCopter's climb-rate reading of the thrust field (clamped to 0..1) [m/s, up +]."""
    t = min(max(thrust, 0.0), 1.0)
    if t > 0.5:
        return (t - 0.5) * 2.0 * speed_up_m_s
    if t < 0.5:
        return -(0.5 - t) * 2.0 * speed_dn_m_s
    return 0.0


def decode_ardupilot(
    msg: AttitudeTargetIn, use_thrust: bool, speed_up_m_s: float, speed_dn_m_s: float
) -> tuple[GuidedAngleTarget | None, str]:
    """Validate and decode for the ArduPilot persona: (target, "") or (None, reason).

    Args:
        msg: the message.
        use_thrust: GUID_OPTIONS bit 3 set.
        speed_up_m_s, speed_dn_m_s: WPNAV_SPEED_UP / WPNAV_SPEED_DN [m/s].
    """
    mask = msg.type_mask
    if mask & TYPE_MASK_THROTTLE_IGNORE:
        return None, "throttle ignored"
    ignored = [bool(mask & b) for b in _RATE_BITS]
    if any(ignored) and not all(ignored):
        return None, "mixed rate bits"
    rates, _, err = _rates(msg)
    if err:
        return None, err
    q = None
    if not mask & TYPE_MASK_ATTITUDE_IGNORE:
        q, err = _quat(msg)
        if q is None:
            return None, err
    elif rates is None:
        return None, "attitude and rates both ignored"
    if not math.isfinite(msg.thrust):
        return None, "thrust not finite"
    r = np.zeros(3) if rates is None else rates
    if use_thrust:
        t = min(max(float(msg.thrust), -1.0), 1.0)
        return GuidedAngleTarget(q, r, True, thrust_norm=max(t, 0.0)), ""
    climb = climb_rate_from_thrust(float(msg.thrust), speed_up_m_s, speed_dn_m_s)
    return GuidedAngleTarget(q, r, False, climb_rate_m_s=climb), ""
