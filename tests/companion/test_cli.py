"""The companion CLI: tune and the flight process coexist; unreachable autopilot is bounded."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from companion.cli import build_parser, main

from .helpers import fleet_toml, write


def test_tune_still_parses() -> None:
    argv = ["tune", "--airframe", "os4_plus", "--axis", "z", "--out", "x"]
    args = build_parser(argv).parse_args(argv)
    assert args.command == "tune" and args.config is None


def test_a_flight_does_not_import_the_tuner() -> None:
    """The flight parser never loads the tuner (scipy, numba, the simulator): ~90 MB less RSS."""
    import subprocess
    import sys

    code = (
        "import sys; from companion.cli import build_parser; "
        "build_parser(['--config', 'f.toml']).parse_args(['--config', 'f.toml']); "
        "print(any(m in sys.modules for m in ('companion.control.tuning', 'numba', 'scipy')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_config_and_check_parse() -> None:
    args = build_parser().parse_args(["--config", "f.toml", "--check"])
    assert args.command is None and args.check and args.config == Path("f.toml")


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["--check"],
        ["--config", "f.toml", "tune", "--airframe", "x", "--axis", "z", "--out", "o"],
    ],
)
def test_usage_errors_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("companion: error:")


def test_missing_config_file_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--config", str(tmp_path / "nope.toml")]) == 2
    assert "file not found" in capsys.readouterr().err


@pytest.mark.sitl
def test_check_unreachable_is_bounded(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a loopback port nothing sends to; connect_timeout_s 1.5 s
    cfg = write(
        tmp_path / "f.toml",
        fleet_toml(url="udpin:127.0.0.1:1", extra_failsafe="connect_timeout_s = 1.5")
        .replace("udpin:127.0.0.1:1", "udpin:127.0.0.1:39999"),
    )  # fmt: skip
    t0 = time.monotonic()
    code = main(["--config", str(cfg), "--check", "--run-dir", str(tmp_path / "run")])
    assert code == 3 and time.monotonic() - t0 < 12.0  # bounded (the 1.5 s, and start-up)
    err = capsys.readouterr().err
    assert "no HEARTBEAT" in err and "udpin:127.0.0.1:39999" in err
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["exit_code"] == 3 and "connect" in s["exit_reason"]


def test_the_flight_process_loads_no_heavy_module() -> None:
    """The flight process (pymavlink backend, troop runtime) loads neither MAVSDK's native
    library, scipy (only at a shape change), numba nor the simulator: ~50 MB less RSS."""
    import subprocess
    import sys

    code = (
        "import sys; import companion.runtime.process; "
        "heavy = ('mavsdk', 'scipy', 'numba', 'sitl_sim', 'matplotlib'); "
        "print(sorted({m.split('.')[0] for m in sys.modules} & set(heavy)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
