#!/usr/bin/env python3
"""Project tasks: the README's commands, runnable on a machine with only Python 3.11 and pip.

    python3 tasks.py demo     the main job: the paper's obstacle mission, 3 vehicles, and its report
    python3 tasks.py test     the whole test suite (what CI runs)
    python3 tasks.py bench    the benchmarks in bench/ (installs the optional RotorPy)
    python3 tasks.py lint     ruff and mypy

Each creates or reuses `.venv/` beside this file and (re)installs the project
into it when pyproject.toml has changed since the last install. Only the
standard library is used here, because nothing else exists before set-up.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
STAMP = VENV / ".installed"
# MAVProxy is a real client in tests/sitl/test_mavproxy_client.py. It is installed with
# --no-deps: its declared dependencies pull its GUI/map stack (opencv-python, vtk,
# quantized-mesh-tile, ...; a fresh venv with `pip install MAVProxy` is about 1.3 GB),
# while its console core with the default modules imports only pymavlink, pyserial,
# numpy and Pillow, and the project brings all but pyserial. Reinstalled only when these
# pins change.
MAVPROXY_PINS = ("MAVProxy==1.8.75", "pyserial==3.5")


def _venv_python() -> Path:
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def _run(cmd: list[str], **kw: object) -> int:
    print("+ " + " ".join(str(c) for c in cmd), flush=True)
    return subprocess.call([str(c) for c in cmd], cwd=ROOT, **kw)  # type: ignore[arg-type]


def _create_venv() -> None:
    if _venv_python().exists():
        return
    print(f"creating virtual environment in {VENV}", flush=True)
    if _run([sys.executable, "-m", "venv", VENV]) == 0 and _venv_python().exists():
        return
    # Some Debian-style Pythons ship without ensurepip; virtualenv does not need it.
    print("python -m venv failed; trying virtualenv", flush=True)
    if _run([sys.executable, "-m", "pip", "install", "--user", "virtualenv"]) != 0:
        sys.exit("error: cannot create a virtual environment (no venv module, no virtualenv)")
    if _run([sys.executable, "-m", "virtualenv", VENV]) != 0:
        sys.exit("error: virtualenv failed to create .venv")


def _ensure_installed(extras: str) -> Path:
    """Create the venv and install the project with `extras` when anything changed."""
    _create_venv()
    py = _venv_python()
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes() + extras.encode()).hexdigest()
    have = STAMP.read_text().split() if STAMP.exists() else []
    if digest not in have:
        print(f"installing the project into .venv (extras: {extras})", flush=True)
        if _run([py, "-m", "pip", "install", "--quiet", "--upgrade", "pip"]) != 0:
            print("warning: could not upgrade pip; continuing with the one in .venv")
        if _run([py, "-m", "pip", "install", "--quiet", "-e", f".[{extras}]"]) != 0:
            sys.exit("error: pip install failed (see the messages above)")
        have = [*have, digest]
        STAMP.write_text(" ".join(have))
    if "test" in extras.split(","):
        pins = hashlib.sha256(" ".join(MAVPROXY_PINS).encode()).hexdigest()
        if f"mavproxy-{pins}" not in have:
            print("installing MAVProxy (console core only) into .venv", flush=True)
            if _run([py, "-m", "pip", "install", "--quiet", "--no-deps", *MAVPROXY_PINS]) != 0:
                sys.exit("error: pip install of MAVProxy failed (see the messages above)")
            STAMP.write_text(" ".join([*have, f"mavproxy-{pins}"]))
    return py


def main(argv: list[str]) -> int:
    usage = "usage: python3 tasks.py {demo|test|bench|lint} [args...]"
    if not argv or argv[0] in {"-h", "--help"}:
        print(__doc__)
        return 0 if argv else 2
    task, rest = argv[0], argv[1:]
    if task == "demo":
        py = _ensure_installed("test")
        args = rest or [str(ROOT / "configs" / "missions" / "paper_obstacles.toml"),
                        "--out", str(ROOT / "runs" / "demo")]  # fmt: skip
        return _run([py, "-m", "fleet", "run", *args])
    if task == "test":
        py = _ensure_installed("test")
        return _run([py, "-m", "pytest", *rest])
    if task == "bench":
        py = _ensure_installed("test,bench")
        rc = 0
        scripts = rest or sorted(str(p.relative_to(ROOT)) for p in (ROOT / "bench").glob("*.py"))
        for script in scripts:
            rc |= _run([py, script])
        return rc
    if task == "lint":
        py = _ensure_installed("test")
        rc = _run([py, "-m", "ruff", "check", "."])
        rc |= _run([py, "-m", "ruff", "format", "--check", "."])
        rc |= _run([py, "-m", "mypy"])
        return rc
    print(f"unknown task {task!r}\n{usage}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
