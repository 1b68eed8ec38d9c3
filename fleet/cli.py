"""The ``fleet`` console script: fly a whole mission with one command, and its report.

    fleet run configs/missions/paper_obstacles.toml                  # lockstep, 3 vehicles
    fleet run configs/missions/paper_free.toml --speedup 5 --out runs/free
    fleet run configs/missions/paper_free.toml --vehicles 5          # needs a shape for 5
    fleet report runs/paper_obstacles-20261214-221500                # rebuild the report

``fleet run`` writes a run folder (default ``runs/<mission>-<time>``): the mission copy,
start points, one config per member (fleet/setup.py), the SITL's and each companion's
logs, ``run.json``, and the report (``report/``: PNG figures, ``report.md``,
``report.html``, ``metrics.json``). Exit status: 0 when every companion exited 0 and
the report passed its ``[criteria]``; 1 when the report failed or a companion did not
exit 0; 2 for user errors (bad mission, arguments); 3 when the run itself broke (SITL
died, timeout); 130 when interrupted (Ctrl-C; 143 for SIGTERM).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

from uavcore.cli import run_cli
from uavcore.schema import ConfigError

if TYPE_CHECKING:
    from fleet.setup import RunPlan

PROG = "fleet"
EXIT_FAILED = 1
EXIT_BROKEN = 3


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise ConfigError("", "", None, f"{message} (see '{self.prog} --help')")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description=__doc__.split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="start the SITL and one companion per vehicle, then report")
    r.add_argument("mission", type=Path, help="mission TOML (configs/missions/...)")
    r.add_argument("--vehicles", "-n", type=int, help="troop size (default: the mission's)")
    clock = r.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="lockstep (default)")
    clock.add_argument("--speedup", type=float, metavar="S", help="S simulated s per wall s")
    clock.add_argument("--realtime", action="store_true", help="wall-clock time (as in the field)")
    r.add_argument("--out", type=Path, help="run folder (default runs/<mission>-<time>)")
    r.add_argument("--airframe", type=Path, help="airframe TOML (default x500_quadx)")
    r.add_argument("--gains", type=Path, help="gains TOML (default for the airframe)")
    r.add_argument("--start", type=Path, help="sitl-sim --start file (default: shipped or grid)")
    r.add_argument(
        "--gcs",
        action="store_true",
        help="keep the SITL's GCS links (QGroundControl on UDP 14550 + offset)",
    )
    r.add_argument("--timeout", type=float, help="wall-time limit [s] (default from the mission)")
    r.add_argument("--crash", action="append", default=[], metavar="MEMBER@T",
                   help="fault injection: member MEMBER's companion crashes at its loop time "
                   "T [s] (companion --fault-exit-at); repeatable")  # fmt: skip
    r.add_argument("--no-report", action="store_true", help="skip the report")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress lines")
    rep = sub.add_parser("report", help="(re)build the report of a run folder")
    rep.add_argument("run_dir", type=Path)
    return p


def _report(run_dir: Path) -> int:
    from fleet.report import ReportError, build_report

    try:
        res = build_report(run_dir)
    except ReportError as exc:  # its message names the file
        raise ConfigError("", "", None, str(exc)) from None
    out = res.files[0].parent if res.files else run_dir / "report"
    print(f"report: {out / 'report.md'} ({len(res.files)} files)")
    if res.passed:
        print("report: every criterion passed")
        return 0
    for f in res.failures[:SHOWN_REPORT_FAILURES]:
        print(f"report: FAILED {f}")
    if len(res.failures) > SHOWN_REPORT_FAILURES:
        more = len(res.failures) - SHOWN_REPORT_FAILURES
        print(f"report: ... and {more} more failure(s): {out / 'report.md'}")
    return EXIT_FAILED


SHOWN_REPORT_FAILURES = 12
"""Report failures printed (a 48-vehicle run that fails printed 40); report.md has all."""
SHOWN_EXIT_CODES = 10
"""Up to this many members the exit codes are printed as a list; beyond, summarised."""


def exit_codes_text(codes: list[int | None]) -> str:
    """The end line's exit codes: the list, or for a large fleet "all 0 (48 members)" /
    "0 except member3: 5, member9: None (48 members)"."""
    if len(codes) <= SHOWN_EXIT_CODES:
        return str(codes)
    odd = [f"member{i}: {c}" for i, c in enumerate(codes) if c != 0]
    if not odd:
        return f"all 0 ({len(codes)} members)"
    shown = ", ".join(odd[:SHOWN_EXIT_CODES])
    rest = f" and {len(odd) - SHOWN_EXIT_CODES} more" if len(odd) > SHOWN_EXIT_CODES else ""
    return f"0 except {shown}{rest} ({len(codes)} members)"


def _crash_arg(text: str) -> tuple[int, float]:
    """``MEMBER@T`` of ``--crash``: (member index, loop time [s])."""
    try:
        member, t = text.split("@")
        m, t_s = int(member), float(t)
    except ValueError:
        why = "expected MEMBER@T, e.g. 2@60 (member index, loop time in s)"
        raise ConfigError("<arguments>", "--crash", text, why) from None
    if m < 0:
        raise ConfigError("<arguments>", "--crash", text, "MEMBER must be >= 0")
    if not 0.0 <= t_s < math.inf:
        raise ConfigError("<arguments>", "--crash", text, "T must be a time >= 0 s")
    return m, t_s


def _mission_arg(path: Path) -> Path:
    """The mission file, or a ConfigError saying what ``fleet run`` expects instead."""
    if path.is_dir():
        why = "is a folder; give a mission TOML file (configs/missions/*.toml)"
        raise ConfigError(path, "", None, why)
    if not path.is_file():
        raise ConfigError(path, "", None, "no such mission file (configs/missions/*.toml)")
    return path


def _run(args: argparse.Namespace) -> int:
    from fleet.launch import NORMAL_END, run_fleet
    from fleet.setup import ClockChoice, prepare_run

    mission = _mission_arg(args.mission)
    if args.speedup is not None:
        if not 0.0 < args.speedup <= 1000.0:
            raise ConfigError("<arguments>", "--speedup", args.speedup, "must be in (0, 1000]")
        clock = ClockChoice("speedup", args.speedup)
    elif args.realtime:
        clock = ClockChoice("realtime")
    else:
        clock = ClockChoice("lockstep")
    if args.timeout is not None and not 0.0 < args.timeout < math.inf:
        raise ConfigError("<arguments>", "--timeout", args.timeout, "must be a time > 0 s")
    crashes = [_crash_arg(c) for c in args.crash]
    out = args.out or Path("runs") / f"{mission.stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    plan = prepare_run(mission, out, clock, args.vehicles, args.airframe, args.gains,
                       args.start, gcs=args.gcs, fault_exits=crashes)  # fmt: skip
    if plan.replaced:
        print(f"fleet: {out} held an earlier run; it was replaced", flush=True)
    sim_estimate = plan.path_duration_s + 60.0  # take-off, settle, landing
    timeout = args.timeout or (sim_estimate + 300.0 if clock.kind == "realtime"
                               else max(600.0, 5.0 * sim_estimate))  # fmt: skip
    gcs = (f"; GCS link on UDP {14550 + plan.port_offset}" if args.gcs and plan.vehicles <= 10
           else "")  # fmt: skip
    print(f"fleet: {plan.mission.mission.name}, {plan.vehicles} vehicle(s), {clock.kind}"
          + (f" x{clock.factor:g}" if clock.kind == "speedup" else "") + gcs
          + f", ~{sim_estimate:.0f} s simulated; run folder {out}", flush=True)  # fmt: skip
    o = run_fleet(plan, timeout, quiet=args.quiet)
    sim = f"{o.sim_s:.1f} s simulated in " if o.sim_s else ""
    rtf = f" (x{o.sim_s / o.wall_s:.1f})" if o.sim_s and o.wall_s > 0 else ""
    print(f"fleet: {o.reason}; {sim}{o.wall_s:.1f} s wall{rtf}; exit codes "
          f"{exit_codes_text(o.member_codes)}", flush=True)  # fmt: skip
    for line in failed_member_lines(plan, o.member_codes, o.interrupted):
        print(f"fleet: {line}", flush=True)
    code = 0
    if o.interrupted:
        code = 128 + (o.signal or signal.SIGINT)
    elif not o.reason.startswith(NORMAL_END):
        code = EXIT_BROKEN
    elif any(c != 0 for c in o.member_codes):
        code = EXIT_FAILED
    if not args.no_report and plan.mission.formation is not None:
        rc = _report(out)
        code = code or rc
    return code


SHOWN_FAILURES = 3
"""Members whose failure :func:`failed_member_lines` quotes (the rest are counted)."""


def failed_member_lines(plan: RunPlan, codes: list[int | None], interrupted: bool) -> list[str]:
    """One line per member whose companion did not exit 0 (up to SHOWN_FAILURES): its
    exit status and the last error line of its output (``member<i>.out``), so a cause
    such as a config error shows without opening the file. None when interrupted (the
    signal ended them)."""
    if interrupted:
        return []
    failed = [(i, c) for i, c in enumerate(codes) if c != 0]
    lines = []
    for i, c in failed[:SHOWN_FAILURES]:
        why = last_error_line(plan.out / f"member{i}.out")
        lines.append(f"member{i} exited {c}" + (f": {why}" if why else "") +
                     f" (member{i}.out)")  # fmt: skip
    if len(failed) > SHOWN_FAILURES:
        lines.append(f"... and {len(failed) - SHOWN_FAILURES} more member(s) did not exit 0")
    return lines


def last_error_line(path: Path) -> str:
    """The last line of ``path`` that reports an error (a CLI's ``error:`` line, an
    exception, a failsafe), else its last line; "" if there is none."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    for ln in reversed(lines):
        if "error" in ln.lower() or "exception" in ln.lower():
            return ln
    return lines[-1] if lines else ""


def main(argv: list[str] | None = None) -> int:
    def inner() -> int:
        args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
        if args.command == "report":
            return _report(args.run_dir)
        return _run(args)

    return run_cli(inner, PROG)


if __name__ == "__main__":
    sys.exit(main())
