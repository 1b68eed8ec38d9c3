"""The ``companion`` console script.

    companion --config configs/fleet/sitl_px4.toml            # fly (one vehicle)
    companion --config configs/fleet/sitl_px4.toml --check    # validate, reach, never arm
    companion tune --airframe os4_plus --axis all --out configs/gains/os4_plus_tuned.toml

The flight process is the top-level options (``--config``, ``--check``, ``--run-dir``),
handled when no subcommand is given; subcommands live in :data:`COMMANDS` (name ->
(add-arguments, run)). Giving both, or neither, is a usage error. User errors (bad
arguments, missing or invalid files, an output that exists) are one line on stderr and
exit status 2, through :func:`uavcore.cli.run_cli`; the flight's exit statuses are in
:class:`companion.runtime.failsafe.ExitCode` (docs/companion.md).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from uavcore.cli import run_cli
from uavcore.schema import ConfigError

PROG = "companion"


class _Parser(argparse.ArgumentParser):
    """argparse whose errors become ConfigError (printed as one line, exit 2)."""

    def error(self, message: str) -> NoReturn:
        raise ConfigError("", "", None, f"{message} (see '{self.prog} --help')")


COMMANDS: dict[str, tuple[str, str]] = {
    "tune": (
        "optimise gains over the nonlinear closed loop and write a gains TOML",
        "companion.tune_command",
    ),
    "formation": (
        "ask a troop member to change its formation shape (COMMAND_LONG over the swarm link)",
        "companion.formation_command",
    ),
}
"""Subcommand name -> (help, module). The module defines ``add_arguments(parser)`` and
``run(args) -> int``; it is imported only when its command is on the command line, so a
flight never loads the tuner (scipy, numba, the simulator)."""


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The ``companion`` argument parser (one subparser per entry of COMMANDS).

    Only the commands named in ``argv`` get their full arguments (their module is imported);
    the others are listed with their help line.
    """
    parser = _Parser(
        prog=PROG,
        description="Companion flight controller of the quadswarm project: "
        "'companion --config FILE' flies one vehicle; 'companion COMMAND ...' runs a tool.",
    )
    parser.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="fleet config TOML (configs/fleet/*.toml): fly this vehicle's mission",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="with --config: validate everything, reach the autopilot, identify it and "
        "report its health; never arms (exit 0 ok, non-zero with the reason)",
    )
    parser.add_argument(
        "--run-dir",
        type=Path,
        metavar="DIR",
        help="with --config: write the logs here instead of <log dir>/<vehicle>-<time>/",
    )
    parser.add_argument(
        "--fault-exit-at",
        type=float,
        metavar="T",
        help="fault injection for regression tests: at loop time T [s] (autopilot time with "
        "clock 'autopilot') exit at once with status 9 and no safe-state command, as a "
        "crashed companion would (logs are flushed first)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_, module_name) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name in argv:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(run=module.run)
    return parser


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    if args.command is None:
        if args.config is None:
            parser.error(f"give --config FILE (fly) or a command: {', '.join(COMMANDS)}")
        from companion.runtime.process import run_flight  # pymavlink only for flights

        return run_flight(args.config, check=args.check, run_dir=args.run_dir,
                          fault_exit_at_s=args.fault_exit_at)  # fmt: skip
    if args.config is not None or args.check or args.run_dir is not None:
        parser.error(f"--config/--check/--run-dir do not go with '{args.command}'")
    args.argv = argv
    run: Callable[[argparse.Namespace], int] = args.run
    return run(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``companion``; returns the exit status (0 ok, 2 user error)."""
    return run_cli(lambda: _main(argv), PROG)
