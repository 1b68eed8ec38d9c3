"""``World.set_pwm`` / ``World.step`` (steady wind filled in once, the copy without a
reshape) against the code they replaced (frozen copies below): the same state bits."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np

from sitl_sim.physics import layout as L
from sitl_sim.physics.dynamics import rk4_steps
from sitl_sim.physics.wind import Gust, Wind
from sitl_sim.physics.world import World
from uavcore.airframe import load_airframe

ROOT = Path(__file__).resolve().parents[2]


def _reference_set_pwm(w: World, pwm_us: np.ndarray) -> None:
    pwm = np.array(pwm_us, dtype=float).reshape(w.n, 4)
    if not math.isfinite(pwm.sum()):
        bad = ~np.isfinite(pwm)
        pwm[bad] = np.broadcast_to(w.params[:, [L.P_PWM_MIN]], pwm.shape)[bad]
    w.pwm_us = pwm


def _reference_step(w: World, rows: np.ndarray, n_steps: int) -> None:
    rows[:] = w.wind.at(w.time_s + 0.5 * n_steps * w.dt_s)
    rk4_steps(w.state, w.params, w.pwm_us, rows, w.dt_s, int(n_steps), w.ground_down_m,
              w.impact_speed_m_s, np.arange(w.n, dtype=np.int64))  # fmt: skip
    w.steps += n_steps
    w.time_s = w.steps * w.dt_s


_WINDS = [
    Wind(),
    Wind(constant_ned_m_s=(3.0, -1.0, 0.2)),
    Wind(constant_ned_m_s=(1.0, 0.0, 0.0), gusts=(Gust(0.1, 0.3, (4.0, 2.0, -1.0)),)),
]


def test_set_pwm_and_step_match_the_reference() -> None:
    af = load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
    rng = random.Random(4)
    for trial in range(12):
        n = rng.randint(1, 4)
        start = np.array([[rng.uniform(-5, 5), rng.uniform(-5, 5), 0.0] for _ in range(n)])
        wind = rng.choice(_WINDS)
        new = World((af,) * n, start, wind=wind)
        ref = World((af,) * n, start, wind=wind)
        rows = np.zeros((n, 3))
        for k in range(300):
            if rng.random() < 0.02:  # the wind may be swapped at any time
                new.wind = ref.wind = rng.choice(_WINDS)
            pwm = np.array([[rng.uniform(1000, 2000) for _ in range(4)] for _ in range(n)])
            if rng.random() < 0.1:
                pwm[rng.randrange(n), rng.randrange(4)] = rng.choice(
                    (math.nan, math.inf, -math.inf)
                )
            given = pwm.ravel() if rng.random() < 0.2 else pwm
            new.set_pwm(given)
            _reference_set_pwm(ref, given.copy())
            pwm[:] = 0.0  # the world keeps its own copy
            assert new.pwm_us.tobytes() == ref.pwm_us.tobytes(), (trial, k)
            steps = rng.choice((1, 4, 4))
            new.step(steps)
            _reference_step(ref, rows, steps)
            assert new.state.tobytes() == ref.state.tobytes(), (trial, k)
            assert new.time_s == ref.time_s
