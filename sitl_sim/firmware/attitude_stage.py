"""The emulated autopilot's inner loop: attitude/rate set-point to PWM.

This is the half of the control chain that a real PX4 or ArduPilot replaces
with its own (shared/DESIGN.md): the paper's backstepping-PID attitude law
(companion.control.attitude) gives the moments U2..U4, the collective thrust
comes from the set-point's ``thrust_norm`` mapped through the airframe's
maximum thrust (the bundled SITL's thrust map: 1.0 = all rotors at full
speed), and the mixer (eqs 1-4) turns both into rotor PWM.

Pure apart from the controller memory it carries between calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.control import attitude as att
from sitl_sim.firmware.attitude_kernel import AttitudeKernel
from sitl_sim.physics.mixer import Mixer, MixOutput
from uavcore.airframe import Airframe


@dataclass(frozen=True)
class StageOutput:
    """One inner-loop step: the controller's output and the mixer's."""

    control: att.AttitudeOutput
    mix: MixOutput
    thrust_n: float
    """collective thrust requested from the mixer [N]"""


class AttitudeStage:
    """Attitude controller + mixer for one vehicle; holds the controller's integrators."""

    def __init__(self, airframe: Airframe, params: att.AttitudeParams) -> None:
        self.airframe = airframe
        self.mixer = Mixer.from_airframe(airframe)
        self.params = params
        self.state = att.reset()

    @property
    def params(self) -> att.AttitudeParams:
        """Gains and limits; setting them (parameters changed) keeps the integrators."""
        return self._params

    @params.setter
    def params(self, params: att.AttitudeParams) -> None:
        self._params = params
        self.kernel = AttitudeKernel(params)

    def reset(self) -> None:
        """Zero the integrators (arming, mode changes)."""
        self.state = att.reset()

    def thrust_n(self, thrust_norm: float) -> float:
        """The bundled SITL's thrust map: normalised thrust [0..1] to collective thrust [N]."""
        return float(min(max(thrust_norm, 0.0), 1.0)) * self.airframe.max_thrust_n

    def step(
        self,
        q_frd_to_ned: np.ndarray,
        rates_frd_rad_s: np.ndarray,
        setpoint: att.AttitudeSetpoint | att.RateSetpoint,
        dt_s: float,
    ) -> StageOutput:
        """One step at the attitude-loop rate; returns moments, mixer output and PWM."""
        if isinstance(setpoint, att.AttitudeSetpoint):  # the hot path: one numba call
            out, self.state = self.kernel.step(
                self.state, q_frd_to_ned, rates_frd_rad_s, setpoint, dt_s
            )
        else:
            out, self.state = att.step(
                self.params,
                self.state,
                att.AttitudeInput(q_frd_to_ned, rates_frd_rad_s, setpoint),
                dt_s,
            )
        thrust_n = self.thrust_n(setpoint.thrust_norm)
        mix = self.mixer.mix(thrust_n, out.moments_frd_n_m)
        return StageOutput(out, mix, thrust_n)
