"""The firmware step's battery: the inlined draw and the cached warning thresholds."""

from __future__ import annotations

import math
import random

from sitl_sim.firmware.battery import BatteryConfig, BatteryModel

from .sim import Sim, make_firmware


def _reference_draw(m: BatteryModel, dt_s: float, shaft_power_w: float) -> None:
    """``BatteryModel.draw`` as it was, through the public methods (frozen copy)."""
    c = m.config
    ocv = m.open_circuit_voltage_v()
    p_elec = max(shaft_power_w, 0.0) / c.efficiency + ocv * c.avionics_current_a
    r = c.r_internal_ohm
    disc = ocv * ocv - 4.0 * p_elec * r
    v = 0.5 * (ocv + math.sqrt(disc)) if disc > 0.0 else 0.5 * ocv
    i = p_elec / v if v > 0.0 else 0.0
    m._voltage_v, m._current_a = v, i
    if dt_s > 0.0:
        m.consumed_mah += i * dt_s / 3.6


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (
        a == b and math.copysign(1, a) == math.copysign(1, b)
    )


def test_draw_matches_the_reference_bit_for_bit() -> None:
    rng = random.Random(8)
    hostile = [math.nan, math.inf, -math.inf, -0.0, 0.0, -5.0, 1e9, 1e-300]
    for _ in range(300):
        cfg = BatteryConfig(
            cells=rng.randint(1, 14),
            capacity_mah=rng.uniform(100.0, 20000.0),
            v_cell_full=rng.uniform(3.6, 4.35),
            v_cell_empty=rng.uniform(2.8, 3.5),
            r_internal_ohm=rng.choice([0.0, rng.uniform(0.001, 2.0)]),
            efficiency=rng.uniform(0.2, 1.0),
            avionics_current_a=rng.uniform(0.0, 3.0),
        )
        frac = rng.uniform(0.0, 1.0)
        new, old = BatteryModel(cfg, frac), BatteryModel(cfg, frac)
        for _ in range(200):  # well past empty with the large powers
            p = rng.choice(hostile) if rng.random() < 0.1 else rng.uniform(0.0, 5000.0)
            dt = rng.choice([0.004, 0.004, 0.0, -0.004, 1.0, 60.0])
            new.draw(dt, p)
            _reference_draw(old, dt, p)
            a, b = new.state(), old.state()
            for x, y in zip(
                (a.voltage_v, a.current_a, a.remaining_frac, a.consumed_mah),
                (b.voltage_v, b.current_a, b.remaining_frac, b.consumed_mah),
                strict=True,
            ):
                assert _same(x, y), (cfg, p, dt, a, b)
            if math.isnan(new.consumed_mah):
                break


def test_changed_warning_threshold_applies_at_the_next_step() -> None:
    """The thresholds are cached per parameter version: a set takes effect at once."""
    for persona, name, value in (
        ("px4", "BAT_LOW_THR", 0.45),  # state of charge 0.4
        ("ardupilot", "BATT_LOW_VOLT", 16.0),  # OCV about 15.3 V at 0.4 (4S)
    ):
        s = Sim(make_firmware(persona, battery_remaining_frac=0.4))
        s.run(0.1)
        assert not any("low" in t.lower() for t in s.texts())
        assert not isinstance(s.fw.params.set(name, value), str)
        s.run(0.02)
        assert any("low" in t.lower() for t in s.texts()), (persona, s.texts())
