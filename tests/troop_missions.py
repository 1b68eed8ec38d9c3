"""Troop mission files for tests: one builder instead of the same TOML in every test file."""

from __future__ import annotations

HEAD = """
[mission]
name = "{name}"
description = "{description}"

[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_amsl_m = 488.0

[takeoff]
altitude_m = 10.0
"""


def straight_troop(
    name: str = "straight",
    north_m: float = 150.0,
    cruise_speed_m_s: float = 3.0,
    vehicles: int = 3,
    shape: str = "paper",
    spacing_m: float = 10.0,
    extra: str = "",
    description: str = "",
    max_accel_m_s2: float = 1.5,
    hold_after_s: float = 1.0,
) -> str:
    """A troop flying ``north_m`` [m] north on waypoints, then ``extra`` TOML appended
    (more [formation] keys first, then other tables)."""
    return (
        HEAD.format(name=name, description=description)
        + f"""
[reference]
kind = "waypoints"

[reference.waypoints]
points_m = [[{north_m}, 0.0, 0.0]]
cruise_speed_m_s = {cruise_speed_m_s}
max_accel_m_s2 = {max_accel_m_s2}
hold_after_s = {hold_after_s}

[formation]
vehicles = {vehicles}
shape = "{shape}"
spacing_m = {spacing_m}
min_separation_m = 10.0
{extra}"""
    )
