"""What a SITL world holds besides its vehicles: obstacles, and contact (collision) detection.

Obstacles are rectangles in plan view (the paper's Figs 11-12), standing on the
ground up to a height, in the world's NED frame (origin = the world home, the
first vehicle's home). A world file is TOML::

    [[obstacle]]
    name = "block A"          # optional
    north_min_m = 40.0
    north_max_m = 60.0
    east_min_m = -10.0
    east_max_m = 10.0
    height_m = 50.0

Contact detection is pure geometry on the vehicles' centres: each vehicle is
a sphere of radius ``contact_radius_m`` (default 1.25 x arm length: the
propeller tips of the shipped airframes). The distances come from one numba
kernel per frame for all pairs (sitl_sim/physics/contact_kernel.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sitl_sim.physics.contact_kernel import (
    KIND_VEHICLE,
    contacts_kernel,
    max_contacts,
    pack_obstacles,
)
from uavcore.obstacle import Obstacle
from uavcore.schema import build, read_toml, spec


@dataclass(frozen=True)
class WorldFile:
    """A world file: its obstacles."""

    obstacle: tuple[Obstacle, ...] = field(default=(), metadata=spec(doc="box obstacles"))


def load_world(path: str | Path) -> WorldFile:
    """Load and validate a world file; raises uavcore.schema.ConfigError.

    A mission file (it has a ``[mission]`` table) is a world file too: its ``[[obstacle]]``
    tables (same keys) are the world's obstacles and everything else is ignored, so the
    SITL and the troop plan use the same obstacles.
    """
    data = read_toml(path)
    if "mission" in data:
        data = {"obstacle": data.get("obstacle", [])}
    return build(WorldFile, data, path)


@dataclass(frozen=True)
class Contact:
    """A contact that started: vehicles ``a`` and ``b``, or vehicle ``a`` and obstacle ``b``."""

    kind: str
    """"vehicle" or "obstacle\""""
    a: int
    b: int
    distance_m: float


class ContactMonitor:
    """Reports each contact once when it starts (and again only after it has ended)."""

    def __init__(self, radii_m: np.ndarray, obstacles: tuple[Obstacle, ...] = ()) -> None:
        self.radii_m = np.asarray(radii_m, dtype=float)
        self.obstacles = obstacles
        self._boxes = pack_obstacles(obstacles)
        size = max_contacts(len(self.radii_m), len(obstacles))
        self._kind = np.zeros(size, dtype=np.int64)
        self._a = np.zeros(size, dtype=np.int64)
        self._b = np.zeros(size, dtype=np.int64)
        self._dist_m = np.zeros(size)
        self._active: set[tuple[str, int, int]] = set()

    def update(self, pos_ned_m: np.ndarray) -> list[Contact]:
        """New contacts at these vehicle positions (N, 3) in the world frame."""
        pos = np.ascontiguousarray(pos_ned_m, dtype=float)
        if pos.shape != (len(self.radii_m), 3):
            raise ValueError(f"pos_ned_m: shape {pos.shape}, expected ({len(self.radii_m)}, 3)")
        count = contacts_kernel(pos, self.radii_m, self._boxes, self._kind, self._a, self._b,
                                self._dist_m)  # fmt: skip
        if count == 0 and not self._active:
            return []
        now: dict[tuple[str, int, int], float] = {}
        kinds, aa, bb = (v[:count].tolist() for v in (self._kind, self._a, self._b))
        for kind, a, b, d in zip(kinds, aa, bb, self._dist_m[:count].tolist(), strict=True):
            now[("vehicle" if kind == KIND_VEHICLE else "obstacle", a, b)] = d
        started = [
            Contact(kind, a, b, now[(kind, a, b)])
            for (kind, a, b) in now
            if (kind, a, b) not in self._active
        ]
        self._active = set(now)
        return started
