"""The scalar setpoint guard and loop.csv row give what the array-based originals gave.

The originals (before the per-tick CPU work) are frozen below; do not optimise them.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from companion.runtime import guard as g
from companion.runtime.logs import RunLogs

MAX_TILT = math.radians(33.0)


def _frozen_check(q_frd_to_ned: Any, thrust: float, max_tilt_rad: float) -> str | None:
    q = np.asarray(q_frd_to_ned, dtype=float)
    if q.shape != (4,):
        return f"quaternion has shape {q.shape}"
    if not (np.all(np.isfinite(q)) and math.isfinite(thrust)):
        return "non-finite value"
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > g.QUAT_NORM_TOL:
        return f"quaternion norm {norm:.6f} is not 1"
    if not 0.0 <= thrust <= 1.0:
        return f"thrust {thrust:.4g} outside 0..1"
    tilt = g.tilt_rad(q / norm)
    if tilt > max_tilt_rad:
        return f"tilt {math.degrees(tilt):.1f} deg above {math.degrees(max_tilt_rad):.1f} deg"
    return None


def _frozen_row(
    t_s: float, stamp_ms: int, phase: str, pos: Any, vel: Any, euler: Any, ref_pos: Any,
    ref_vel: Any, q: Any, thrust: Any, terms: dict[str, Any] | None, guard: str,
) -> list[Any]:  # fmt: skip
    nan3 = (math.nan,) * 3

    def f(v: Any) -> Any:
        return "" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.5g}"

    def fs(a: Any) -> list[Any]:
        return [f(x) for x in np.asarray(a, dtype=float).tolist()]

    t = terms or {}
    vals: list[Any] = [f"{t_s:.3f}", stamp_ms, phase]
    vals += fs(pos) + fs(vel) + [f(math.degrees(x)) for x in np.asarray(euler).tolist()]
    vals += fs(ref_pos if ref_pos is not None else nan3)
    vals += fs(ref_vel if ref_vel is not None else nan3)
    vals += fs(q if q is not None else (math.nan,) * 4)
    vals += [f(thrust), f(t.get("thrust_norm"))]
    for k in ("error", "vel_des", "chi1", "chi2"):
        vals += fs(t.get(k, nan3))
    vals += list(t.get("saturation", ("", "", "")))
    vals.append(guard)
    return vals


def _quaternions(rng: np.random.Generator) -> list[Any]:
    out: list[Any] = []
    for _ in range(4000):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        kind = int(rng.integers(6))
        if kind == 1:
            q = q * (1.0 + float(rng.choice([-2e-3, -1e-3, 9e-4, 1e-3, 5e-2])))
        elif kind == 2:
            q = np.array([1.0, *rng.normal(scale=0.2, size=3)])
            q /= np.linalg.norm(q)
        elif kind == 3:
            q[int(rng.integers(4))] = float(rng.choice([math.nan, math.inf, -math.inf]))
        elif kind == 4:
            q = q[:3] if rng.integers(2) else list(q)
        out.append(q)
    return out


def test_guard_filter_matches_the_original() -> None:
    rng = np.random.default_rng(4)
    new = g.SetpointGuard(MAX_TILT)
    rejected = accepted = 0
    for q in _quaternions(rng):
        thrust = float(rng.choice([float(rng.uniform()), -0.01, 1.2, math.nan, 0.0, 1.0]))
        want = _frozen_check(q, thrust, MAX_TILT)
        assert g.check(q, thrust, MAX_TILT) == want
        sp, reason = new.filter(q, thrust)
        assert reason == want
        if want is None:
            qa = np.asarray(q, dtype=float)
            assert sp.q_frd_to_ned.tolist() == (qa / float(np.linalg.norm(qa))).tolist()
            assert sp.thrust == thrust
            accepted += 1
        else:
            rejected += 1
    assert accepted > 200 and rejected > 500


def _random_row(rng: np.random.Generator, i: int) -> tuple[Any, ...]:
    def v(n: int = 3) -> np.ndarray:
        a = rng.normal(scale=float(rng.choice([1e-6, 1.0, 1e5])), size=n)
        if rng.integers(20) == 0:
            a[int(rng.integers(n))] = math.nan
        return a

    control = i % 3 != 0
    terms = (
        {"thrust_norm": float(rng.uniform()), "error": v(), "vel_des": v(), "chi1": v(),
         "chi2": v(), "saturation": (int(rng.integers(-1, 2)), 0, 1)}
        if control else None
    )  # fmt: skip
    return (
        float(rng.uniform(0, 300)), int(rng.integers(0, 2**32)), "mission", v(), v(), v(),
        v() if control else None, v() if control else None, v(4) if i % 5 else None,
        float(rng.uniform()) if i % 5 else None, terms,
        "ok" if i % 4 else "quaternion has shape (3,)",  # a comma: quoted by csv
    )  # fmt: skip


def _hostile_row(rng: np.random.Generator, i: int) -> tuple[Any, ...]:
    """A control row (the fast path's case) with one odd cell: infinities, NaN, numpy or
    int scalars, lists, words csv must quote, a short vector."""
    row = list(_random_row(rng, 1))
    terms = dict(row[10])
    kind = i % 12
    if kind == 0:
        row[3] = np.array([math.inf, -math.inf, 1.0])
    elif kind == 1:
        row[4] = np.array([math.inf, 2.0, 3.0])  # one infinity: no NaN in the sum
    elif kind == 2:
        row[9] = np.float32(0.5)
    elif kind == 3:
        row[9] = 1
    elif kind == 4:
        row[1] = np.int64(12345)
    elif kind == 5:
        terms["saturation"] = (np.int64(1), 0, -1)
    elif kind == 6:
        row[2] = 'a "quoted" phase'
    elif kind == 7:
        row[11] = "line\nbreak"
    elif kind == 8:
        row[3] = [1.0, 2, 3.5]
    elif kind == 9:
        terms["thrust_norm"] = np.float64(0.25)
    elif kind == 10:
        row[3] = np.array([1.0, 2.0])  # short: 36 numbers
    else:
        row[0] = 1e300
    row[10] = terms
    return tuple(row)


def test_row_matches_the_original(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    logs = RunLogs(tmp_path, "t", echo=False)
    want = io.StringIO(newline="")
    w = csv.writer(want)
    w.writerow(("header",))
    for i in range(3000):
        row = _random_row(rng, i) if i < 2000 else _hostile_row(rng, i)
        logs.row(*row)
        w.writerow(_frozen_row(*row))
    logs.close()
    got = (tmp_path / "loop.csv").read_bytes().decode("utf-8").split("\r\n", 1)[1]
    assert got == want.getvalue().split("\r\n", 1)[1]
