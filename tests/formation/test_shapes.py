"""Formation shapes: separations, heading rotation, extent, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.formation.shapes import (
    formation_extent_m,
    slot_offsets_m,
    slot_positions_ned_m,
)


def test_paper_troop_each_follower_10m_in_x_and_y() -> None:
    off = slot_offsets_m("paper", None)
    assert off.shape == (3, 3)
    np.testing.assert_array_equal(off[0], [0.0, 0.0, 0.0])
    for k in (1, 2):
        assert abs(off[k, 0]) == pytest.approx(10.0)
        assert abs(off[k, 1]) == pytest.approx(10.0)
        assert off[k, 2] == 0.0
    # Followers behind the leader, one each side.
    assert off[1, 0] < 0 and off[2, 0] < 0
    assert off[1, 1] * off[2, 1] < 0
    np.testing.assert_allclose(off, [[0, 0, 0], [-10, 10, 0], [-10, -10, 0]])


def test_paper_requires_three() -> None:
    with pytest.raises(ValueError, match="3-vehicle"):
        slot_offsets_m("paper", 4)


@pytest.mark.parametrize(
    ("shape", "expected"),
    [
        ("line", [[0, 0], [0, 5], [0, -5], [0, 10]]),
        ("column", [[0, 0], [-5, 0], [-10, 0], [-15, 0]]),
        ("v", [[0, 0], [-5, 5], [-5, -5], [-10, 10]]),
        ("triangle", [[0, 0], [-5, 5], [-5, -5], [-10, 10]]),
        ("diamond", [[0, 0], [-5, 5], [-5, -5], [-10, 0]]),
    ],
)
def test_shapes_exact_offsets(shape: str, expected: list[list[float]]) -> None:
    off = slot_offsets_m(shape, 4, spacing_m=5.0)
    np.testing.assert_allclose(off[:, :2], expected)
    np.testing.assert_array_equal(off[:, 2], 0.0)


@pytest.mark.parametrize("shape", ["line", "column", "v", "triangle", "diamond"])
@pytest.mark.parametrize("n", [1, 2, 3, 5, 9, 10])
def test_shapes_leader_at_origin_and_slots_separated(shape: str, n: int) -> None:
    s = 7.0
    off = slot_offsets_m(shape, n, spacing_m=s)
    assert off.shape == (n, 3)
    np.testing.assert_array_equal(off[0], 0.0)
    for i in range(n):
        for j in range(i + 1, n):
            assert np.linalg.norm(off[i] - off[j]) >= s - 1e-9


def test_mission_frame_ignores_yaw() -> None:
    leader = [100.0, -50.0, -30.0]
    pos = slot_positions_ned_m("paper", 3, 10.0, leader, math.radians(73.0), "mission")
    np.testing.assert_allclose(pos - leader, slot_offsets_m("paper", 3))


def test_heading_frame_yaw_90_east() -> None:
    # Leader heading east: "behind" is west, "right" is south.
    pos = slot_positions_ned_m("column", 2, 10.0, [0.0, 0.0, -5.0], math.pi / 2, "heading")
    np.testing.assert_allclose(pos[1], [0.0, -10.0, -5.0], atol=1e-12)
    pos = slot_positions_ned_m("line", 2, 10.0, [0.0, 0.0, 0.0], math.pi / 2, "heading")
    np.testing.assert_allclose(pos[1], [-10.0, 0.0, 0.0], atol=1e-12)


@given(yaw=st.floats(-10.0, 10.0), shape=st.sampled_from(["line", "v", "diamond", "column"]))
def test_heading_rotation_preserves_distances_and_extent(yaw: float, shape: str) -> None:
    leader = np.array([3.0, 4.0, -10.0])
    pos = slot_positions_ned_m(shape, 6, 10.0, leader, yaw, "heading")
    off = slot_offsets_m(shape, 6, 10.0)
    np.testing.assert_allclose(pos[0], leader)
    d_pos = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    d_off = np.linalg.norm(off[:, None] - off[None], axis=2)
    np.testing.assert_allclose(d_pos, d_off, atol=1e-9)
    assert formation_extent_m(pos - leader) == pytest.approx(formation_extent_m(off))
    # The forward axis is the heading.
    fwd = (pos[1] - leader) if shape == "column" else None
    if fwd is not None:
        expected = -10.0 * np.array([math.cos(yaw), math.sin(yaw)])
        np.testing.assert_allclose(fwd[:2], expected, atol=1e-9)


def test_extent() -> None:
    assert formation_extent_m(slot_offsets_m("paper", 3)) == pytest.approx(10.0 * math.sqrt(2))
    assert formation_extent_m(slot_offsets_m("column", 4, 5.0)) == pytest.approx(15.0)
    assert formation_extent_m(slot_offsets_m("line", 1)) == 0.0
    # Plan view only: a down offset does not count.
    assert formation_extent_m([[0, 0, 0], [3, 4, 100]]) == pytest.approx(5.0)


def test_custom_valid_and_2d() -> None:
    off = slot_offsets_m("custom", None, custom_offsets_m=[[0, 0], [1, 2], [-3, 4]])
    np.testing.assert_allclose(off, [[0, 0, 0], [1, 2, 0], [-3, 4, 0]])


@pytest.mark.parametrize(
    ("offsets", "n", "match"),
    [
        ([[1, 0, 0], [0, 5, 0]], None, "origin"),
        ([[0, 0, 0], [0, 5, 0], [0, 5, 0]], None, "coincide"),
        ([[0, 0, 0], [0, 5, 0]], 3, "n = 3"),
        ([[0, 0, 0, 0]], None, "shape"),
        (None, 2, "needs custom_offsets_m"),
    ],
)
def test_custom_rejected(offsets: object, n: int | None, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        slot_offsets_m("custom", n, custom_offsets_m=offsets)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("shape", "n", "spacing", "match"),
    [
        ("line", 0, 10.0, "n must"),
        ("line", 3, 0.0, "spacing_m"),
        ("line", 3, -1.0, "spacing_m"),
        ("line", 3, float("nan"), "spacing_m"),
        ("hexagon", 3, 10.0, "unknown"),
    ],
)
def test_bad_arguments(shape: str, n: int, spacing: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        slot_offsets_m(shape, n, spacing)


def test_bad_frame() -> None:
    with pytest.raises(ValueError, match="frame"):
        slot_positions_ned_m("line", 2, 10.0, [0, 0, 0], 0.0, "body")
