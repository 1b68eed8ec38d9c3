"""Wind: a constant wind plus discrete "1 - cosine" gusts (deterministic, reproducible).

The 1-cosine gust is the discrete gust shape of the airworthiness standards
(e.g. CS-25 / MIL-F-8785C): it rises smoothly from zero to its peak and back
over its duration, so it has no step that would kick the integrator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from uavcore.schema import spec


@dataclass(frozen=True)
class Gust:
    """One discrete gust, the same at every vehicle."""

    start_s: float = field(metadata=spec(doc="gust start, simulated time", unit="s", ge=0.0))
    duration_s: float = field(metadata=spec(doc="rise-and-fall duration", unit="s", gt=0.0))
    peak_ned_m_s: tuple[float, ...] = field(
        metadata=spec(doc="peak gust velocity (north, east, down)", unit="m/s", length=3)
    )


@dataclass(frozen=True)
class Wind:
    """Wind field of the world: constant part plus gusts."""

    constant_ned_m_s: tuple[float, ...] = field(
        default=(0.0, 0.0, 0.0),
        metadata=spec(doc="steady wind velocity (north, east, down)", unit="m/s", length=3),
    )
    gusts: tuple[Gust, ...] = field(default=(), metadata=spec(doc="discrete 1-cosine gusts"))

    def at(self, t_s: float) -> np.ndarray:
        """Wind velocity (3,) NED [m/s] at simulated time ``t_s`` [s]."""
        w = np.array(self.constant_ned_m_s, dtype=float)
        for g in self.gusts:
            tau = (t_s - g.start_s) / g.duration_s
            if 0.0 <= tau <= 1.0:
                w += 0.5 * (1.0 - math.cos(2.0 * math.pi * tau)) * np.asarray(g.peak_ned_m_s)
        return w

    @property
    def is_calm(self) -> bool:
        return not self.gusts and not any(self.constant_ned_m_s)
