"""Helpers for physics tests: airframe variants and hover set-up."""

from __future__ import annotations

import dataclasses

import numpy as np

from sitl_sim.physics.world import World
from uavcore.airframe import Airframe


def without_aero(af: Airframe, *, drag: bool = True, hub: bool = True) -> Airframe:
    """The airframe with translational drag and/or hub forces and rolling moments zeroed."""
    body = dataclasses.replace(af.body, drag_area_m2=0.0) if drag else af.body
    rotor = (
        dataclasses.replace(
            af.rotor, hub_force_coeff_n_s2_rad_m=0.0, rolling_moment_coeff_n_s2_rad=0.0
        )
        if hub
        else af.rotor
    )
    return dataclasses.replace(af, body=body, rotor=rotor)


def hovering_world(af: Airframe, altitude_m: float = 10.0, **kw: object) -> World:
    """A one-vehicle world at ``altitude_m``, rotors at hover speed, PWM at hover PWM."""
    w = World([af], start_pos_ned_m=np.array([[0.0, 0.0, -altitude_m]]), **kw)  # type: ignore[arg-type]
    w.set_vehicle(0, rotor_speed_rad_s=np.full(4, af.hover_rotor_speed_rad_s))
    w.set_pwm(np.full((1, 4), af.hover_pwm_us))
    return w
