"""The physics world: N quadrotors, ground, wind, one clock, stepped together.

Integrator and step size
------------------------
Classic RK4 at a fixed step (default 1 ms, 1 kHz). The fastest mode of the
model is the motor lag (time constant 12.5-20 ms for the shipped airframes,
eigenvalue -1/tau); RK4's stability limit on a real eigenvalue is
|lambda dt| < 2.78, so 1 ms is 35-55 times inside it, and the local error of
a fourth-order method at lambda dt = 0.08 is ~1e-7 per step. 1 kHz is also
the rate of PX4's and ArduPilot's SITL physics, and divides evenly into the
250-500 Hz attitude and 50-100 Hz position loops. tests/physics checks the
order of convergence and the hover drift at this step.

Inputs are held over a step (zero-order hold), as an ESC holds a PWM pulse
width between updates; wind is sampled once per ``step`` call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl_sim.physics import layout as L
from sitl_sim.physics.dynamics import rk4_steps
from sitl_sim.physics.wind import Wind
from uavcore.airframe import GRAVITY_M_S2, Airframe


@dataclass(frozen=True)
class VehicleState:
    """A copy of one vehicle's state at ``time_s``."""

    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    q_frd_to_ned: np.ndarray
    """unit quaternion (w, x, y, z)"""
    rates_frd_rad_s: np.ndarray
    rotor_speed_rad_s: np.ndarray
    on_ground: bool


class World:
    """N vehicles in one world. Mutable: it owns the state arrays and the sim clock."""

    def __init__(
        self,
        airframes: Sequence[Airframe],
        start_pos_ned_m: np.ndarray | None = None,
        start_yaw_rad: Sequence[float] | None = None,
        *,
        wind: Wind | None = None,
        dt_s: float = 1e-3,
        ground_down_m: float = 0.0,
        gravity_m_s2: float = GRAVITY_M_S2,
    ) -> None:
        """Create the world with every vehicle at rest, level, rotors stopped.

        Args:
            airframes: one airframe per vehicle (they may differ).
            start_pos_ned_m: (N, 3) start positions [m]; default all at the origin
                on the ground.
            start_yaw_rad: (N,) start headings [rad]; default 0 (north).
            wind: wind field; default calm.
            dt_s: integration step [s] (see the module doc for the choice).
            ground_down_m: down coordinate of the flat ground [m].
            gravity_m_s2: gravity [m/s^2].
        """
        n = len(airframes)
        if n == 0:
            raise ValueError("a world needs at least one vehicle")
        if not (0.0 < dt_s <= 0.01):
            raise ValueError(f"dt_s = {dt_s}: must be in (0, 0.01] s")
        self.airframes = tuple(airframes)
        self.dt_s = float(dt_s)
        self.ground_down_m = float(ground_down_m)
        self.wind = wind or Wind()
        self.time_s = 0.0
        self.steps = 0
        self.params = np.stack([L.pack_params(a, gravity_m_s2) for a in airframes])
        self.state = np.zeros((n, L.STATE_SIZE))
        pos = np.zeros((n, 3)) if start_pos_ned_m is None else np.asarray(start_pos_ned_m, float)
        if pos.shape != (n, 3):
            raise ValueError(f"start_pos_ned_m has shape {pos.shape}, expected ({n}, 3)")
        yaw = np.zeros(n) if start_yaw_rad is None else np.asarray(start_yaw_rad, float)
        self.state[:, L.POS] = pos
        self.state[:, 6] = np.cos(0.5 * yaw)
        self.state[:, 9] = np.sin(0.5 * yaw)
        self.pwm_us = np.tile(self.params[:, [L.P_PWM_MIN]], (1, 4))
        self.impact_speed_m_s = np.zeros(n)
        self._wind_rows = np.zeros((n, 3))
        self._all_rows = np.arange(n, dtype=np.int64)
        self._steady_wind: Wind | None = None
        """the gust-free wind whose (constant) velocity ``_wind_rows`` holds, if any"""

    @property
    def n(self) -> int:
        return self.state.shape[0]

    def set_pwm(self, pwm_us: np.ndarray) -> None:
        """Set the ESC inputs (N, 4) [us] held from now on; NaN is treated as PWM min."""
        pwm = np.array(pwm_us, dtype=float)  # a copy: the caller may reuse its array
        if pwm.shape != self.pwm_us.shape:
            pwm = pwm.reshape(self.n, 4)
        # finite unless some entry is NaN or inf (np.add.reduce: ndarray.sum's own call)
        if not math.isfinite(np.add.reduce(pwm, axis=None)):
            bad = ~np.isfinite(pwm)
            pwm[bad] = np.broadcast_to(self.params[:, [L.P_PWM_MIN]], pwm.shape)[bad]
        self.pwm_us = pwm

    def step(self, n_steps: int = 1) -> None:
        """Advance the world by ``n_steps`` integration steps with the current PWM."""
        self._integrate(self._all_rows, self.time_s, n_steps)
        self.steps += n_steps
        self.time_s = self.steps * self.dt_s

    def step_rows(self, rows: np.ndarray, at_steps: int, n_steps: int) -> None:
        """Advance only the vehicles ``rows`` (int64 indices), all of them at integration
        step ``at_steps``, by ``n_steps`` steps with the current PWM.

        The world clock (``steps``, ``time_s``) is left to the caller, who keeps each
        vehicle's own (the SITL's pipelined lockstep, sitl_sim/server.py). A vehicle gets
        the same bits as from :meth:`step` at the same time.
        """
        self._integrate(rows, at_steps * self.dt_s, n_steps)

    def set_clock(self, steps: int) -> None:
        """Set the world clock to ``steps`` integration steps (see :meth:`step_rows`)."""
        self.steps = int(steps)
        self.time_s = self.steps * self.dt_s

    def prepare_wind(self, at_steps: int, n_steps: int) -> None:
        """Fill in the wind rows for ``n_steps`` integration steps from step ``at_steps``,
        as :meth:`step_rows` does before integrating (sitl_sim/frames_kernel.py)."""
        self._fill_wind(at_steps * self.dt_s, n_steps)

    def _fill_wind(self, time_s: float, n_steps: int) -> None:
        wind = self.wind
        if wind is not self._steady_wind:  # a steady wind's rows stay filled in
            self._wind_rows[:] = wind.at(time_s + 0.5 * n_steps * self.dt_s)
            self._steady_wind = None if wind.gusts else wind

    def _integrate(self, rows: np.ndarray, time_s: float, n_steps: int) -> None:
        self._fill_wind(time_s, n_steps)
        rk4_steps(
            self.state,
            self.params,
            self.pwm_us,
            self._wind_rows,
            self.dt_s,
            int(n_steps),
            self.ground_down_m,
            self.impact_speed_m_s,
            rows,
        )

    def vehicle(self, i: int) -> VehicleState:
        """A copy of vehicle i's state."""
        x = self.state[i]
        return VehicleState(
            time_s=self.time_s,
            pos_ned_m=x[L.POS].copy(),
            vel_ned_m_s=x[L.VEL].copy(),
            q_frd_to_ned=x[L.QUAT].copy(),
            rates_frd_rad_s=x[L.RATES].copy(),
            rotor_speed_rad_s=x[L.ROTOR].copy(),
            on_ground=bool(x[2] >= self.ground_down_m - 1e-9),
        )

    def set_vehicle(
        self,
        i: int,
        *,
        pos_ned_m: np.ndarray | None = None,
        vel_ned_m_s: np.ndarray | None = None,
        q_frd_to_ned: np.ndarray | None = None,
        rates_frd_rad_s: np.ndarray | None = None,
        rotor_speed_rad_s: np.ndarray | None = None,
    ) -> None:
        """Overwrite parts of vehicle i's state (initial conditions, tests)."""
        x = self.state[i]
        if pos_ned_m is not None:
            x[L.POS] = pos_ned_m
        if vel_ned_m_s is not None:
            x[L.VEL] = vel_ned_m_s
        if q_frd_to_ned is not None:
            q = np.asarray(q_frd_to_ned, dtype=float)
            x[L.QUAT] = q / np.linalg.norm(q)
        if rates_frd_rad_s is not None:
            x[L.RATES] = rates_frd_rad_s
        if rotor_speed_rad_s is not None:
            x[L.ROTOR] = rotor_speed_rad_s
