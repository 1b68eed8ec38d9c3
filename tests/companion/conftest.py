"""Companion tests: the ``sitl_process`` fixture of tests/sitl, and a companion launcher."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.sitl.conftest import pytest_runtest_makereport, sitl_process

from .helpers import Companion

__all__ = ["companion_process", "pytest_runtest_makereport", "sitl_process"]


@pytest.fixture
def companion_process(tmp_path: Path) -> Iterator[Callable[..., Companion]]:
    """Factory: start ``python -m companion ARGS``; every process is ended by PID afterwards."""
    started: list[Companion] = []

    def start(*args: str) -> Companion:
        c = Companion(list(args), tmp_path)
        started.append(c)
        return c

    yield start
    for c in started:
        c.stop()
