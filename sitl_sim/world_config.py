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
propeller tips of the shipped airframes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
        self._active: set[tuple[str, int, int]] = set()

    def update(self, pos_ned_m: np.ndarray) -> list[Contact]:
        """New contacts at these vehicle positions (N, 3) in the world frame."""
        n = len(pos_ned_m)
        now: dict[tuple[str, int, int], float] = {}
        if n > 1:
            d = np.linalg.norm(pos_ned_m[:, None, :] - pos_ned_m[None, :, :], axis=-1)
            reach = self.radii_m[:, None] + self.radii_m[None, :]
            ii, jj = np.nonzero(np.triu(d < reach, k=1))
            for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
                now[("vehicle", i, j)] = float(d[i, j])
        for k, obs in enumerate(self.obstacles):
            dist = obs.distance_m(pos_ned_m)
            for i in np.nonzero(dist < self.radii_m)[0].tolist():
                now[("obstacle", i, k)] = float(dist[i])
        started = [
            Contact(kind, a, b, now[(kind, a, b)])
            for (kind, a, b) in now
            if (kind, a, b) not in self._active
        ]
        self._active = set(now)
        return started
