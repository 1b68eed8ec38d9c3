"""Shared fixtures: the repository root and the shipped airframes."""

from __future__ import annotations

from pathlib import Path

import pytest

from uavcore.airframe import Airframe, load_airframe

ROOT = Path(__file__).resolve().parents[1]
AIRFRAME_FILES = sorted((ROOT / "configs" / "vehicles").glob("*.toml"))


@pytest.fixture(params=AIRFRAME_FILES, ids=lambda p: p.stem)
def airframe(request: pytest.FixtureRequest) -> Airframe:
    """Each shipped airframe in turn."""
    return load_airframe(request.param)


@pytest.fixture
def os4() -> Airframe:
    return load_airframe(ROOT / "configs" / "vehicles" / "os4_plus.toml")


@pytest.fixture
def x500() -> Airframe:
    return load_airframe(ROOT / "configs" / "vehicles" / "x500_quadx.toml")
