"""Shared fixtures: the repository root and the shipped airframes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from uavcore.airframe import Airframe, load_airframe

# CI runs the property tests on a fixed set of examples so that a run cannot fail by
# chance; developers get fresh random examples (and hypothesis' failure database).
# Neither has a deadline, CI set or not: an example's wall time on a loaded machine
# (numba's first compile, a shared runner) is no property of the code.
settings.register_profile("ci", derandomize=True, deadline=None)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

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
