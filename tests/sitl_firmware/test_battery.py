"""Battery model and its use by the firmware (arming threshold, warnings)."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_sim.firmware.api import MavResult
from sitl_sim.firmware.battery import (
    BatteryConfig,
    BatteryModel,
    fleet_rotor_shaft_power_w,
    rotor_shaft_power_w,
)
from uavcore.airframe import Airframe

from .sim import Sim, make_firmware


def test_open_circuit_voltage_range() -> None:
    b = BatteryModel(BatteryConfig())
    assert b.open_circuit_voltage_v() == pytest.approx(16.8)
    b.remaining_frac = 0.0
    assert b.open_circuit_voltage_v() == pytest.approx(14.0)
    b.remaining_frac = 0.5
    assert b.open_circuit_voltage_v() == pytest.approx(15.4)
    with pytest.raises(ValueError):
        b.remaining_frac = 1.5


def test_sag_and_consumption() -> None:
    b = BatteryModel(BatteryConfig(capacity_mah=5000.0, r_internal_ohm=0.02, efficiency=0.7))
    st = b.update(3600.0 / 100, 700.0)  # 36 s at 700 W shaft = 1000 W electric + avionics
    ocv = 16.8
    p = 1000.0 + ocv * 0.5
    assert st.voltage_v * st.current_a == pytest.approx(p, rel=1e-9)
    assert st.voltage_v == pytest.approx(ocv - st.current_a * 0.02, rel=1e-9)
    assert st.consumed_mah == pytest.approx(st.current_a * 36.0 / 3.6)
    assert st.remaining_frac == pytest.approx(1.0 - st.consumed_mah / 5000.0)


def test_hover_current_is_plausible(x500: Airframe) -> None:
    omega = np.full(4, x500.hover_rotor_speed_rad_s)
    p = rotor_shaft_power_w(x500.rotor.drag_torque_coeff_n_m_s2, omega)
    st = BatteryModel().update(0.01, p)
    assert 150.0 < p < 350.0  # shaft power of a 2 kg quad
    assert 15.0 < st.current_a < 35.0


def test_fleet_shaft_power_is_the_per_vehicle_power_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    for n in (1, 3, 7, 50):
        speeds = rng.uniform(-50.0, 1500.0, size=(n, 4))
        drag = rng.uniform(1e-7, 1e-5, size=n)
        fleet = fleet_rotor_shaft_power_w(drag, speeds)
        each = [rotor_shaft_power_w(float(drag[i]), speeds[i]) for i in range(n)]
        assert fleet.tolist() == each


def test_draw_is_update_without_the_state() -> None:
    a, b = BatteryModel(), BatteryModel()
    for p_w in (0.0, 240.0, 900.0):
        st = a.update(0.004, p_w)
        b.draw(0.004, p_w)
        assert b.state() == st


def test_px4_low_battery_refuses_arming_and_warns() -> None:
    fw = make_firmware("px4", battery_remaining_frac=0.12)
    s = Sim(fw)
    s.run(0.01)
    assert "Low battery level!" in s.texts()
    out = s.arm()
    assert out.result == MavResult.TEMPORARILY_REJECTED and "battery" in out.text
    assert s.arm(force=True).result == MavResult.ACCEPTED


def test_ardupilot_arm_voltage() -> None:
    fw = make_firmware("ardupilot", defaults={"SIM_EKF_READY_T": 0.0}, battery_remaining_frac=0.05)
    s = Sim(fw)
    s.set_mode_ap(20)
    out = s.arm()
    assert out.result == MavResult.FAILED and "voltage" in out.text
    assert not isinstance(fw.params.set("BATT_ARM_VOLT", 0.0), str)
    assert s.arm().result == MavResult.ACCEPTED


def test_battery_drains_in_flight() -> None:
    s = Sim(make_firmware("px4"))
    s.arm()
    s.cmd(22)
    s.run(6.0)
    st = s.fw.battery()
    assert st.cells == 4
    assert 15.0 < st.current_a < 35.0  # hovering
    assert st.voltage_v < 16.8 - 0.2  # sag under load
    assert 10.0 < st.consumed_mah < 60.0
