"""A box obstacle in the mission (= SITL world) frame, as mission and world files give it.

Shared by the companion's troop missions (``[[obstacle]]`` in a mission file: the plan
view drives the detour) and the SITL's world files (``sitl-sim --world``: contacts), so
one file can serve both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uavcore.schema import spec


@dataclass(frozen=True)
class Obstacle:
    """A box obstacle: a plan-view rectangle from the ground up to ``height_m``."""

    north_min_m: float = field(metadata=spec(doc="south edge (north coordinate)", unit="m"))
    north_max_m: float = field(metadata=spec(doc="north edge", unit="m"))
    east_min_m: float = field(metadata=spec(doc="west edge (east coordinate)", unit="m"))
    east_max_m: float = field(metadata=spec(doc="east edge", unit="m"))
    height_m: float = field(default=1.0e4, metadata=spec(doc="top above ground", unit="m", gt=0))
    name: str = field(default="", metadata=spec(doc="label for logs and plots"))

    def __post_init__(self) -> None:
        if self.north_max_m <= self.north_min_m:
            raise ValueError(f"north_max_m: must exceed north_min_m ({self.north_min_m})")
        if self.east_max_m <= self.east_min_m:
            raise ValueError(f"east_max_m: must exceed east_min_m ({self.east_min_m})")

    def distance_m(self, pos_ned_m: np.ndarray) -> np.ndarray:
        """Distance [m] from each point (K, 3) to the box (0 inside)."""
        p = np.atleast_2d(pos_ned_m)
        dn = np.maximum.reduce(
            [self.north_min_m - p[:, 0], np.zeros(len(p)), p[:, 0] - self.north_max_m]
        )
        de = np.maximum.reduce(
            [self.east_min_m - p[:, 1], np.zeros(len(p)), p[:, 1] - self.east_max_m]
        )
        up = -p[:, 2]  # height above ground
        du = np.maximum(up - self.height_m, 0.0) + np.maximum(-up, 0.0)
        return np.sqrt(dn * dn + de * de + du * du)
