"""SwarmSample's checks against a frozen copy of the old ones (sample.py at 7c72507).

Random fields, valid and not (NaN, inf, out of range, bools, numpy scalars, other
shapes and types): the new sample must raise exactly when the old one raises (same
type and message), and otherwise hold the same values (arrays bitwise, read-only).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import pytest

from companion.formation.shapes import SHAPES
from companion.swarm.sample import SwarmSample

from .test_packets import random_sample


def _old_vector3(name: str, value: Any) -> tuple[Any, float, float, float]:
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {np.shape(value)}")
    x, y, z = v.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be finite, got {v.tolist()}")
    v.setflags(write=False)
    return v, x, y, z


def _old_in_range(name: str, value: int, lo: int, hi: int) -> None:
    if type(value) is int and lo <= value <= hi:
        return
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer {lo}..{hi}, got {value!r}")


def _old_finite(name: str, value: float, limit: float) -> None:
    if not (math.isfinite(value) and abs(value) <= limit):
        raise ValueError(f"{name} must be finite and within +-{limit:g}, got {value!r}")


@dataclass(frozen=True, eq=False)
class OldSample:
    sysid: int
    stamp_ms: int
    pos_ned_m: Any
    vel_ned_m_s: Any
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_rad_s: float
    member: int
    slot: int
    phase: int
    decision: int
    shape_code: int
    shape_generation: int
    mission_t_s: float
    health: int
    received_wall_s: float = field(default=0.0)
    spacing_m: float = field(default=0.0)

    def __post_init__(self) -> None:
        _old_in_range("sysid", self.sysid, 0, 255)
        _old_in_range("stamp_ms", self.stamp_ms, 0, 0xFFFFFFFF)
        pos, n, e, d = _old_vector3("pos_ned_m", self.pos_ned_m)
        if math.hypot(n, e, d) > 100_000.0:
            raise ValueError(f"pos_ned_m is more than {100_000.0:g} m from the origin")
        vel, vn, ve, vd = _old_vector3("vel_ned_m_s", self.vel_ned_m_s)
        if max(abs(vn), abs(ve), abs(vd)) > 300.0:
            raise ValueError(f"vel_ned_m_s must be within +-{300.0:g} m/s per axis")
        object.__setattr__(self, "pos_ned_m", pos)
        object.__setattr__(self, "vel_ned_m_s", vel)
        _old_finite("roll_rad", self.roll_rad, 2.0 * math.pi)
        _old_finite("pitch_rad", self.pitch_rad, 2.0 * math.pi)
        _old_finite("yaw_rad", self.yaw_rad, 2.0 * math.pi)
        _old_finite("yaw_rate_rad_s", self.yaw_rate_rad_s, 100.0)
        _old_in_range("member", self.member, 0, 255)
        _old_in_range("slot", self.slot, 0, 255)
        _old_in_range("phase", self.phase, 0, 255)
        _old_in_range("decision", self.decision, 0, 127)
        _old_in_range("shape_code", self.shape_code, 0, len(SHAPES) - 1)
        _old_in_range("shape_generation", self.shape_generation, 0, 65535)
        t = self.mission_t_s
        if not (math.isfinite(t) and (t >= 0.0 or t == -1.0)):
            raise ValueError(f"mission_t_s must be >= 0 or -1.0 (outside the mission), got {t!r}")
        _old_in_range("health", self.health, 0, 8)
        if not (math.isfinite(self.spacing_m) and 0.0 <= self.spacing_m <= 1000.0):
            raise ValueError(f"spacing_m must be in 0..{1000.0:g} m, got {self.spacing_m!r}")
        if not math.isfinite(self.received_wall_s):
            raise ValueError("received_wall_s must be finite")


NAMES = [f.name for f in fields(SwarmSample)]
assert [f.name for f in fields(OldSample)] == NAMES

ODD_FLOATS = (math.nan, math.inf, -math.inf, 2.0 * math.pi, -2.0 * math.pi, 6.3, -6.3,
              100.0, 100.5, -1.0, -1.5, 0.0, -0.0, 1000.0, 1000.5, 1e300, 5e-324)  # fmt: skip
ODD_INTS = (-1, 0, 7, 8, 9, 127, 128, 255, 256, 65535, 65536, 0xFFFFFFFF, 2**32)


def _odd(rng: random.Random, name: str, value: Any) -> Any:
    """A hostile or unusual replacement for one field."""
    if name in ("pos_ned_m", "vel_ned_m_s"):
        return rng.choice((
            [rng.choice(ODD_FLOATS) for _ in range(3)],
            (1.0, 2.0),
            np.zeros((3, 1)),
            np.zeros((1, 3)),
            [1, 2, 3],
            (np.float32(1.5), 2.0, 3.0),
            np.array([60_000.0, 60_000.0, 60_000.0]),
            np.array([299.99, -300.0, 300.0]),
            np.array([300.01, 0.0, 0.0]),
            [1e200, 1e200, 1e200],
            "abc",
            [math.nan, math.inf, 1.0],
        ))  # fmt: skip
    if rng.random() < 0.5:
        return rng.choice(ODD_FLOATS + ODD_INTS)
    return rng.choice((
        True,
        False,
        np.int64(rng.choice(ODD_INTS)),
        np.float64(rng.choice(ODD_FLOATS)),
        np.float32(0.5),
        int(value) if isinstance(value, float) and math.isfinite(value) else value,
        float(value) if isinstance(value, int) else value,
        None,
        "1",
    ))  # fmt: skip


def _build(cls: type, kw: dict[str, Any]) -> tuple[Any, Any]:
    try:
        return cls(**kw), None
    except Exception as exc:  # the same type and message are asked for, whatever it is
        return None, (type(exc), str(exc))


def test_checks_are_the_old_ones() -> None:
    rng = random.Random(21)
    accepted = rejected = 0
    for k in range(20000):
        s = random_sample(rng, rng.randrange(256), rng.randrange(2**32))
        kw = {n: getattr(s, n) for n in NAMES}
        kw["received_wall_s"] = rng.uniform(0.0, 1e6)
        kw["pos_ned_m"] = rng.choice((tuple, list, np.array))(kw["pos_ned_m"].tolist())
        for _ in range(rng.choice((0, 0, 1, 1, 2, 3))):
            name = rng.choice(NAMES)
            kw[name] = _odd(rng, name, kw[name])
        with np.errstate(all="ignore"):
            new, new_err = _build(SwarmSample, kw)
            old, old_err = _build(OldSample, kw)
        assert new_err == old_err, (k, kw)
        if old is None:
            rejected += 1
            continue
        accepted += 1
        for name in NAMES:
            a, b = getattr(new, name), getattr(old, name)
            if isinstance(b, np.ndarray):
                assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
                assert not a.flags.writeable
            else:
                assert type(a) is type(b) and (a == b or (a != a and b != b)), name
    assert accepted > 1000 and rejected > 1000


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_positions_are_refused(value: float) -> None:
    s = random_sample(random.Random(22), 3, 1000)
    kw = {n: getattr(s, n) for n in NAMES}
    for i in range(3):
        pos = [1.0, 2.0, 3.0]
        pos[i] = value
        with pytest.raises(ValueError, match="must be finite"):
            SwarmSample(**{**kw, "pos_ned_m": pos})
