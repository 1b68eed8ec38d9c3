"""World files, obstacle geometry, contact detection and the clock's pacing arithmetic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_sim.clock import ClockConfig
from sitl_sim.physics.contact_kernel import (
    KIND_VEHICLE,
    contacts_kernel,
    max_contacts,
    pack_obstacles,
)
from sitl_sim.world_config import ContactMonitor, Obstacle, load_world
from uavcore.schema import ConfigError


def test_world_file_loads_obstacles(tmp_path: Path) -> None:
    p = tmp_path / "w.toml"
    p.write_text(
        "[[obstacle]]\nnorth_min_m = 40.0\nnorth_max_m = 60.0\neast_min_m = -10.0\n"
        'east_max_m = 10.0\nheight_m = 30.0\nname = "A"\n'
        "[[obstacle]]\nnorth_min_m = 0\nnorth_max_m = 1\neast_min_m = 0\neast_max_m = 1\n"
    )
    w = load_world(p)
    assert len(w.obstacle) == 2 and w.obstacle[0].name == "A" and w.obstacle[1].height_m == 1.0e4


def test_world_file_errors_name_the_obstacle_and_key(tmp_path: Path) -> None:
    p = tmp_path / "w.toml"
    p.write_text(
        "[[obstacle]]\nnorth_min_m = 40.0\nnorth_max_m = 30.0\neast_min_m = 0\neast_max_m = 1\n"
    )
    with pytest.raises(ConfigError) as info:
        load_world(p)
    assert info.value.key == "obstacle[0].north_max_m"


def test_obstacle_distance() -> None:
    box = Obstacle(0.0, 10.0, 0.0, 10.0, height_m=5.0)
    pts = np.array([[5.0, 5.0, -1.0], [13.0, 14.0, -1.0], [5.0, 5.0, -8.0], [-1.0, 5.0, 0.0]])
    assert np.allclose(box.distance_m(pts), [0.0, 5.0, 3.0, 1.0])


def test_contacts_are_reported_once_when_they_start() -> None:
    mon = ContactMonitor(np.array([0.3, 0.3, 0.3]), (Obstacle(10.0, 12.0, -1.0, 1.0, 5.0),))
    far = np.array([[0.0, 0.0, -5.0], [5.0, 0.0, -5.0], [0.0, 5.0, -5.0]])
    assert mon.update(far) == []
    close = far.copy()
    close[1] = [0.5, 0.0, -5.0]  # 0.5 m < 0.6 m
    started = mon.update(close)
    assert [(c.kind, c.a, c.b) for c in started] == [("vehicle", 0, 1)]
    assert mon.update(close) == []  # still touching: not reported again
    hit = close.copy()
    hit[2] = [10.1, 0.0, -2.0]
    assert [(c.kind, c.a, c.b) for c in mon.update(hit)] == [("obstacle", 2, 0)]
    assert mon.update(far) == []
    assert len(mon.update(close)) == 1  # a new contact after separating


def _reference_contacts(
    pos: np.ndarray, radii: np.ndarray, obstacles: tuple[Obstacle, ...]
) -> list[tuple[str, int, int, float]]:
    """The NumPy formulation the kernel replaced (same order of results)."""
    found = []
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    reach = radii[:, None] + radii[None, :]
    ii, jj = np.nonzero(np.triu(d < reach, k=1))
    for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
        found.append(("vehicle", i, j, float(d[i, j])))
    for k, obs in enumerate(obstacles):
        dist = obs.distance_m(pos)
        for i in np.nonzero(dist < radii)[0].tolist():
            found.append(("obstacle", i, k, float(dist[i])))
    return found


coord = st.floats(-30.0, 30.0)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(coord, coord, st.floats(-30.0, 2.0)), min_size=1, max_size=8),
    st.floats(0.5, 12.0),
    st.lists(
        st.tuples(coord, st.floats(0.5, 20.0), coord, st.floats(0.5, 20.0), st.floats(0.5, 40.0)),
        max_size=3,
    ),
)
def test_contact_kernel_matches_the_numpy_formulation(points, radius, boxes) -> None:  # type: ignore[no-untyped-def]
    pos = np.array(points)
    radii = radius * (0.5 + np.arange(len(points)) / len(points))
    obstacles = tuple(Obstacle(n0, n0 + dn, e0, e0 + de, h) for n0, dn, e0, de, h in boxes)
    size = max_contacts(len(pos), len(obstacles))
    kind, a, b = (np.zeros(size, dtype=np.int64) for _ in range(3))
    dist = np.zeros(size)
    count = contacts_kernel(pos, radii, pack_obstacles(obstacles), kind, a, b, dist)
    got = [("vehicle" if kind[c] == KIND_VEHICLE else "obstacle", int(a[c]), int(b[c]),
            float(dist[c])) for c in range(count)]  # fmt: skip
    assert got == _reference_contacts(pos, radii, obstacles)  # distances bit for bit


def test_clock_config_validation() -> None:
    assert ClockConfig("speedup", speedup=10.0).factor == 10.0
    assert ClockConfig("lockstep").factor == float("inf")
    with pytest.raises(ValueError, match="kind"):
        ClockConfig("warp")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="speedup"):
        ClockConfig("speedup", speedup=0.0)
