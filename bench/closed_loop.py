"""Benchmark of the in-process closed loop: prints figures, asserts nothing.

    python3 tasks.py bench bench/closed_loop.py     (or .venv/bin/python bench/closed_loop.py)

Prints, for each shipped airframe:
- simulated seconds per wall second of sitl_sim.closed_loop.simulate flying the
  paper's leader reference (physics 1 kHz, attitude 250 Hz, position 50 Hz), median
  of several runs;
- the cost of one attitude-controller step, one mixer call, one position-controller
  step and one physics step of 4 ms (4 RK4 steps) in microseconds, medians of repeats.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import machine_line, per_call_us  # noqa: E402

from companion.control import attitude as att  # noqa: E402
from companion.control import position as pos  # noqa: E402
from companion.control.gains import attitude_params, load_gains, position_params  # noqa: E402
from companion.control.references import PaperLeaderParams, PaperLeaderReference  # noqa: E402
from sitl_sim.closed_loop import simulate  # noqa: E402
from sitl_sim.physics.mixer import Mixer  # noqa: E402
from sitl_sim.physics.world import World  # noqa: E402
from uavcore.airframe import load_airframe  # noqa: E402
from uavcore.rotation import quat_from_euler_zyx  # noqa: E402

AIRFRAMES = ("os4_plus", "x500_quadx")


def _row(name: str) -> str:
    """One table row: the figures of one airframe."""
    af = load_airframe(ROOT / "configs" / "vehicles" / f"{name}.toml")
    gains = load_gains(ROOT / "configs" / "gains" / f"{name}.toml")
    ref = PaperLeaderReference(PaperLeaderParams())
    simulate(af, gains, 1.0, reference=ref)  # JIT warm-up
    rtf = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = simulate(af, gains, 20.0, reference=ref)
        rtf.append(res.t_s[-1] / (time.perf_counter() - t0))
    ap = attitude_params(gains, af, strict=False)
    pp = position_params(gains, af, strict=False)
    q = quat_from_euler_zyx(0.05, -0.03, 0.2)
    sp = att.AttitudeSetpoint(quat_from_euler_zyx(0.1, 0.0, 0.0), af.hover_thrust_norm)
    a_in = att.AttitudeInput(q, np.array([0.1, -0.2, 0.05]), sp)
    a_state = att.reset()
    mixer = Mixer.from_airframe(af)
    moments = np.array([0.01, -0.01, 0.002])
    p_in = pos.PositionInput(np.array([1.0, 2.0, -10.0]), np.zeros(3), ref.sample(45.0))
    p_state = pos.reset()
    world = World([af], start_pos_ned_m=np.array([[0.0, 0.0, -10.0]]))
    world.set_pwm(np.full((1, 4), af.hover_pwm_us))
    t_att = per_call_us(lambda: att.step(ap, a_state, a_in, 0.004))
    t_mix = per_call_us(lambda: mixer.mix(af.body.mass_kg * 9.8, moments))
    t_pos = per_call_us(lambda: pos.step(pp, p_state, p_in, 0.02))
    t_phys = per_call_us(lambda: world.step(4))
    return (
        f"{name:<12} {statistics.median(rtf):>15.1f} {t_att:>11.1f} us {t_mix:>5.1f} us "
        f"{t_pos:>11.1f} us {t_phys:>10.1f} us"
    )


def main() -> int:
    print(f"machine: {machine_line()}")
    print("closed loop: physics 1 kHz RK4, attitude 250 Hz, position 50 Hz, paper leader reference")
    print()
    header = (
        f"{'airframe':<12} {'sim s / wall s':>15} {'attitude step':>14} {'mixer':>8} "
        f"{'position step':>14} {'physics 4 ms':>13}"
    )
    print(header)
    print("-" * len(header))
    for name in AIRFRAMES:
        print(_row(name))
    print()
    print("(medians; the machine is shared, so compare figures from one run only)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
