"""Throughput of the physics: World.step against RotorPy's Multirotor.step.

    python3 tasks.py bench            (installs the optional RotorPy, runs every bench/*.py)
    .venv/bin/python bench/physics.py

Prints vehicle-steps per second of ``World.step`` (RK4, dt 1 ms, trimmed hover
at 10 m so that neither the ground nor saturation is involved) for N = 1, 10,
100 and 1000 vehicles, once with one RK4 step per ``step()`` call (what a
lock-step SITL pays, Python call overhead included) and once with 10 steps per
call. When RotorPy imports, its ``Multirotor.step`` (Crazyflie parameters,
``cmd_motor_speeds``, t_step 2 ms: the reference setting) is timed in the same
run, and the ratios are printed beside the targets. Each figure is the median
of REPEATS timed runs of about REPEAT_S each, after the numba JIT warm-up.
"""

from __future__ import annotations

import importlib.metadata
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _common import machine_line

from sitl_sim.physics.mixer import Mixer
from sitl_sim.physics.world import World
from uavcore.airframe import GRAVITY_M_S2, load_airframe

ROOT = Path(__file__).resolve().parent.parent
AIRFRAME = ROOT / "configs" / "vehicles" / "os4_plus.toml"
DT_S = 1e-3
FLEET_SIZES = (1, 10, 100, 1000)
STEPS_PER_CALL = (1, 10)
REPEATS = 7
REPEAT_S = 0.25
"""Target wall time of one timed repeat [s]."""
ROTORPY_T_STEP_S = 0.002
"""RotorPy's step in the reference measurement (~1,065 steps/s on the dev machine)."""
TARGET_N1 = 10.0
"""ours / RotorPy, steps per second, one vehicle"""
TARGET_N100 = 300.0
"""ours / RotorPy, vehicle-steps per second, 100 vehicles"""


def time_rate(fn: Callable[[int], None], units_per_call: int) -> tuple[float, float]:
    """Median and relative spread of units/s over REPEATS runs of ``fn(calls)``.

    ``fn(calls)`` performs ``calls`` calls, each worth ``units_per_call``
    units (vehicle-steps). The number of calls per repeat is calibrated so
    that one repeat takes about REPEAT_S. Returns (median units/s,
    (max - min) / median).
    """
    calls = 1
    while True:  # calibrate
        t0 = time.perf_counter()
        fn(calls)
        elapsed = time.perf_counter() - t0
        if elapsed > 0.05:
            break
        calls *= 4
    calls = max(1, round(calls * REPEAT_S / elapsed))
    rates = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn(calls)
        rates.append(calls * units_per_call / (time.perf_counter() - t0))
    med = statistics.median(rates)
    return med, (max(rates) - min(rates)) / med


def hover_world(n: int) -> World:
    """N trimmed hovering vehicles at 10 m altitude, 5 m apart."""
    af = load_airframe(AIRFRAME)
    hover = Mixer.from_airframe(af).mix(af.body.mass_kg * GRAVITY_M_S2, np.zeros(3))
    start = np.zeros((n, 3))
    start[:, 0] = 5.0 * np.arange(n)
    start[:, 2] = -10.0
    world = World([af] * n, start_pos_ned_m=start, dt_s=DT_S)
    world.state[:, 13:17] = hover.rotor_speed_rad_s
    world.set_pwm(np.tile(hover.pwm_us, (n, 1)))
    return world


def bench_world() -> dict[tuple[int, int], tuple[float, float]]:
    """(N, steps per call) -> (vehicle-steps/s, spread)."""
    hover_world(2).step(1)  # JIT warm-up (compiles or loads the numba cache)
    results = {}
    for n in FLEET_SIZES:
        for k in STEPS_PER_CALL:
            world = hover_world(n)
            world.step(k)

            def run(calls: int, world: World = world, k: int = k) -> None:
                step = world.step
                for _ in range(calls):
                    step(k)

            results[(n, k)] = time_rate(run, n * k)
            if not np.all(np.isfinite(world.state)):
                raise RuntimeError(f"non-finite state after the N={n} run")
    return results


def bench_rotorpy() -> tuple[str, tuple[float, float]] | None:
    """(version, (steps/s, spread)) of RotorPy's Multirotor.step, or None if it is missing."""
    try:
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    # RotorPy's default initial state, commanding its own rotor speeds (1788.53 rad/s, within
    # 0.01 % of hover). Not an exact equilibrium on purpose: there, solve_ivp's first-step
    # guess collapses to ~1e-6 s and RK45 needs ~5 internal steps per 2 ms call (4x slower).
    vehicle = Multirotor(quad_params, control_abstraction="cmd_motor_speeds")
    state0 = dict(vehicle.initial_state)
    speeds = np.asarray(state0["rotor_speeds"], dtype=float).copy()
    control = {"cmd_motor_speeds": speeds}
    box = [dict(state0)]

    def run(calls: int) -> None:
        s = box[0]
        for _ in range(calls):
            s = vehicle.step(s, control, ROTORPY_T_STEP_S)
        box[0] = s

    run(10)  # warm-up
    return importlib.metadata.version("rotorpy"), time_rate(run, 1)


def main() -> int:
    t_start = time.perf_counter()
    import numba

    print(f"machine: {machine_line()}, numba {numba.__version__}")
    print(
        f"physics: World.step, RK4, dt {1e3 * DT_S:g} ms, {AIRFRAME.stem}, trimmed hover; "
        f"median of {REPEATS} repeats of ~{REPEAT_S:g} s\n",
        flush=True,
    )
    ours = bench_world()
    head = f"{'N':>6}  {'steps/call':>10}  {'vehicle-steps/s':>15}  {'us/vehicle-step':>15}"
    head += f"  {'world steps/s':>13}  {'spread':>6}"
    print(head)
    print("-" * len(head))
    for (n, k), (rate, spread) in ours.items():
        print(
            f"{n:>6}  {k:>10}  {rate:>15,.0f}  {1e6 / rate:>15.3f}  {rate / n:>13,.0f}"
            f"  {100 * spread:>5.1f}%"
        )
    print(flush=True)

    rp = bench_rotorpy()
    if rp is None:
        print("RotorPy: not installed, so no comparison. Install it with `python3 tasks.py bench`")
        print("  (installs the project's `bench` extra) or `.venv/bin/pip install rotorpy`.")
    else:
        version, (rp_rate, rp_spread) = rp
        print(
            f"RotorPy {version}: Multirotor.step, crazyflie quad_params, cmd_motor_speeds, "
            f"t_step {1e3 * ROTORPY_T_STEP_S:g} ms (scipy RK45), near hover: "
            f"{rp_rate:,.0f} steps/s (spread {100 * rp_spread:.1f}%)\n"
        )
        rows = [
            ("per step, N = 1", 1, TARGET_N1),
            ("per vehicle-step, N = 100", 100, TARGET_N100),
        ]
        print(f"{'ours / RotorPy':<27}  {'1 step/call':>11}  {'10 steps/call':>13}  target")
        print("-" * 68)
        for label, n, target in rows:
            r1 = ours[(n, 1)][0] / rp_rate
            r10 = ours[(n, 10)][0] / rp_rate
            verdict = "met" if r1 >= target else "NOT met"
            print(f"{label:<27}  {r1:>10,.0f}x  {r10:>12,.0f}x  >= {target:g}x: {verdict}")
        print(
            f"(targets judged on 1 step/call; RotorPy advances {1e3 * ROTORPY_T_STEP_S:g} ms per "
            f"step, ours {1e3 * DT_S:g} ms, so per simulated second divide by "
            f"{ROTORPY_T_STEP_S / DT_S:g})"
        )
    print(f"\ntotal bench time {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
