"""Contact geometry of every vehicle pair and vehicle-obstacle pair, as one numba kernel.

The distances are exactly those of the NumPy formulation it replaces (and that
tests/sitl/test_world_config.py keeps as the reference): ``np.linalg.norm`` of the
centre difference for vehicle pairs, :meth:`uavcore.obstacle.Obstacle.distance_m` for
obstacles, the same operations in the same order, so the same bits in the event log.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from uavcore.obstacle import Obstacle

KIND_VEHICLE = 0
"""a contact between vehicles ``a`` and ``b``"""
KIND_OBSTACLE = 1
"""a contact between vehicle ``a`` and obstacle ``b``"""


def pack_obstacles(obstacles: Sequence[Obstacle]) -> np.ndarray:
    """(K, 5) rows of north_min, north_max, east_min, east_max, height [m]."""
    rows = [(o.north_min_m, o.north_max_m, o.east_min_m, o.east_max_m, o.height_m)
            for o in obstacles]  # fmt: skip
    return np.array(rows, dtype=float).reshape(len(rows), 5)


def max_contacts(n_vehicles: int, n_obstacles: int) -> int:
    """Size of the output arrays :func:`contacts_kernel` needs."""
    return n_vehicles * (n_vehicles - 1) // 2 + n_vehicles * n_obstacles


@njit(cache=True)
def contacts_kernel(
    pos_ned_m: np.ndarray,
    radii_m: np.ndarray,
    boxes: np.ndarray,
    kind: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    dist_m: np.ndarray,
) -> int:
    """Current contacts at positions (N, 3) [m] for spheres of ``radii_m`` (N,) [m].

    Vehicle pairs ``a < b`` with centre distance below the sum of radii, in row-major
    order, then vehicle-obstacle pairs (obstacle by obstacle, vehicles in order) with
    the distance to the box (``boxes`` from :func:`pack_obstacles`) below the vehicle's
    radius. Writes them into ``kind``, ``a``, ``b``, ``dist_m`` (at least
    :func:`max_contacts` long) and returns how many there are.
    """
    n = pos_ned_m.shape[0]
    count = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = pos_ned_m[i, 0] - pos_ned_m[j, 0]
            dy = pos_ned_m[i, 1] - pos_ned_m[j, 1]
            dz = pos_ned_m[i, 2] - pos_ned_m[j, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            if d < radii_m[i] + radii_m[j]:
                kind[count], a[count], b[count], dist_m[count] = KIND_VEHICLE, i, j, d
                count += 1
    for k in range(boxes.shape[0]):
        n_min, n_max = boxes[k, 0], boxes[k, 1]
        e_min, e_max, height = boxes[k, 2], boxes[k, 3], boxes[k, 4]
        for i in range(n):
            dn = max(max(n_min - pos_ned_m[i, 0], 0.0), pos_ned_m[i, 0] - n_max)
            de = max(max(e_min - pos_ned_m[i, 1], 0.0), pos_ned_m[i, 1] - e_max)
            up = -pos_ned_m[i, 2]  # height above ground
            du = max(up - height, 0.0) + max(-up, 0.0)
            d = math.sqrt(dn * dn + de * de + du * du)
            if d < radii_m[i]:
                kind[count], a[count], b[count], dist_m[count] = KIND_OBSTACLE, i, k, d
                count += 1
    return count
