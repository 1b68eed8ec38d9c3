"""A simple LiPo battery: charge counting, linear open-circuit voltage, I*R sag.

Model (per update of ``dt_s``):

- electrical power ``P = P_rotor / efficiency + V * I_avionics``, with the rotor shaft
  power ``P_rotor = sum_i d * Omega_i^3`` (drag torque times speed, exact for the
  physics' rotor model ``Q = d Omega^2``); about 240 W shaft, 22 A, for the 2 kg
  X500-class quad in hover;
- open-circuit voltage linear in the state of charge, from ``cells * v_cell_full``
  (16.8 V for 4S) at full to ``cells * v_cell_empty`` (14.0 V) at empty;
- terminal voltage ``V = OCV - I R`` with ``I = P / V``, i.e. the larger root of
  ``V^2 - OCV V + P R = 0`` (when the pack cannot deliver P, V = OCV / 2);
- consumed charge integrates I; the state of charge is ``1 - consumed / capacity``,
  floored at 0.

Pure: no clock; the caller passes ``dt_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl_sim.firmware.api import BatteryState


@dataclass(frozen=True)
class BatteryConfig:
    """Battery figures.

    Attributes:
        cells: cells in series.
        capacity_mah: usable capacity [mAh].
        v_cell_full: cell open-circuit voltage when full [V].
        v_cell_empty: cell open-circuit voltage when empty [V].
        r_internal_ohm: pack internal resistance [Ohm].
        efficiency: shaft power / electrical power of motors + ESCs + propellers' losses
            not in the rotor model [0..1].
        avionics_current_a: constant draw of the electronics [A].
    """

    cells: int = 4
    capacity_mah: float = 5000.0
    v_cell_full: float = 4.2
    v_cell_empty: float = 3.5
    r_internal_ohm: float = 0.02
    efficiency: float = 0.7
    avionics_current_a: float = 0.5

    def __post_init__(self) -> None:
        if self.cells < 1 or self.capacity_mah <= 0.0:
            raise ValueError("cells and capacity_mah must be positive")
        if not 0.0 < self.v_cell_empty < self.v_cell_full:
            raise ValueError("need 0 < v_cell_empty < v_cell_full")
        if self.r_internal_ohm < 0.0 or not 0.0 < self.efficiency <= 1.0:
            raise ValueError("need r_internal_ohm >= 0 and efficiency in (0, 1]")


def rotor_shaft_power_w(drag_torque_coeff_n_m_s2: float, rotor_speed_rad_s: np.ndarray) -> float:
    """Total shaft power of the rotors ``sum d |Omega|^3`` [W]."""
    w = np.abs(np.asarray(rotor_speed_rad_s, dtype=float))
    return float(drag_torque_coeff_n_m_s2 * np.sum(w**3))


def fleet_rotor_shaft_power_w(
    drag_torque_coeff_n_m_s2: np.ndarray, rotor_speed_rad_s: np.ndarray
) -> np.ndarray:
    """:func:`rotor_shaft_power_w` of N vehicles at once (the same bits) [W], (N,).

    ``drag_torque_coeff_n_m_s2`` (N,) [N m s^2], ``rotor_speed_rad_s`` (N, rotors) [rad/s].
    """
    w = np.abs(np.asarray(rotor_speed_rad_s, dtype=float))
    return np.asarray(drag_torque_coeff_n_m_s2, dtype=float) * np.add.reduce(w**3, axis=1)


class BatteryModel:
    """One battery pack; mutable (consumed charge)."""

    def __init__(self, config: BatteryConfig | None = None, remaining_frac: float = 1.0) -> None:
        """A pack with ``remaining_frac`` [0..1] of its capacity left."""
        self.config = config or BatteryConfig()
        self.consumed_mah = 0.0
        self.remaining_frac = remaining_frac
        self._current_a = self.config.avionics_current_a
        self._voltage_v = self.open_circuit_voltage_v()

    @property
    def remaining_frac(self) -> float:
        """State of charge [0..1]."""
        return max(0.0, 1.0 - self.consumed_mah / self.config.capacity_mah)

    @remaining_frac.setter
    def remaining_frac(self, frac: float) -> None:
        if not 0.0 <= frac <= 1.0:
            raise ValueError(f"remaining_frac: must be in [0, 1], got {frac}")
        self.consumed_mah = (1.0 - frac) * self.config.capacity_mah

    def reconfigure(self, config: BatteryConfig) -> None:
        """New figures (parameters changed); keeps the state of charge."""
        frac = self.remaining_frac
        self.config = config
        self.remaining_frac = frac
        self._voltage_v = self.open_circuit_voltage_v()

    def open_circuit_voltage_v(self) -> float:
        """Open-circuit voltage at the current state of charge [V]."""
        c = self.config
        v_cell = c.v_cell_empty + (c.v_cell_full - c.v_cell_empty) * self.remaining_frac
        return c.cells * v_cell

    def update(self, dt_s: float, shaft_power_w: float) -> BatteryState:
        """Draw ``shaft_power_w`` [W] (plus avionics) for ``dt_s`` [s]; returns the new state."""
        self.draw(dt_s, shaft_power_w)
        return self.state()

    def draw(self, dt_s: float, shaft_power_w: float) -> None:
        """:meth:`update` without building the state (the firmware's per-step call).

        The same arithmetic as ``open_circuit_voltage_v`` and ``remaining_frac``,
        inlined (this runs per vehicle and frame).
        """
        c = self.config
        frac = 1.0 - self.consumed_mah / c.capacity_mah
        frac = frac if frac > 0.0 else 0.0  # max(0.0, frac), NaN included
        ocv = c.cells * (c.v_cell_empty + (c.v_cell_full - c.v_cell_empty) * frac)
        p_shaft = 0.0 if shaft_power_w < 0.0 else shaft_power_w  # max(shaft_power_w, 0.0)
        p_elec = p_shaft / c.efficiency + ocv * c.avionics_current_a
        r = c.r_internal_ohm
        disc = ocv * ocv - 4.0 * p_elec * r
        v = 0.5 * (ocv + math.sqrt(disc)) if disc > 0.0 else 0.5 * ocv
        i = p_elec / v if v > 0.0 else 0.0
        self._voltage_v, self._current_a = v, i
        if dt_s > 0.0:
            self.consumed_mah += i * dt_s / 3.6

    def state(self) -> BatteryState:
        """The last computed voltage and current, and the charge figures."""
        return BatteryState(
            voltage_v=self._voltage_v,
            current_a=self._current_a,
            remaining_frac=self.remaining_frac,
            cells=self.config.cells,
            consumed_mah=self.consumed_mah,
        )
