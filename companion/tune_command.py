"""``companion tune``: optimise gains over the nonlinear closed loop (companion/control/tuning.py).

Kept apart from companion/cli.py so that a flight process never imports the tuner (and with it
scipy, numba and the simulator): ``companion --config`` loads only what flying needs.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from companion.control import tuning
from companion.control.gains import GainsFile, load_gains
from companion.control.gains_writer import gains_to_toml
from uavcore.airframe import Airframe, load_airframe
from uavcore.schema import ConfigError

PROG = "companion"
REPO_ROOT = Path(__file__).resolve().parents[1]
VEHICLES_DIR = REPO_ROOT / "configs" / "vehicles"
GAINS_DIR = REPO_ROOT / "configs" / "gains"


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0.0):
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return v


def _positive_float(text: str) -> float:
    v = _nonneg_float(text)
    if v == 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def _read_config(loader: Callable[[Path], object], path: Path) -> object:
    try:
        return loader(path)
    except (OSError, UnicodeDecodeError) as exc:  # read_toml converts the usual ones
        why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise ConfigError(path, "", None, f"cannot read ({why})") from None


def resolve_airframe(name_or_path: str) -> Path:
    """A vehicle file from a name in configs/vehicles (``os4_plus``) or a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or "/" in name_or_path:
        return p
    candidate = VEHICLES_DIR / f"{name_or_path}.toml"
    if not candidate.exists():
        known = ", ".join(sorted(f.stem for f in VEHICLES_DIR.glob("*.toml"))) or "none"
        raise ConfigError(
            "", "--airframe", name_or_path, f"no such airframe; known: {known}, or a TOML path"
        )
    return candidate


def _shown(path: Path) -> str:
    """``path`` relative to the repository when inside it (for file headers)."""
    try:
        return str(path.resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


# companion tune -----------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = tuning.TuneOptions()
    c = d.cost
    p.add_argument(
        "--airframe",
        required=True,
        metavar="NAME|PATH",
        help="airframe name in configs/vehicles (os4_plus, x500_quadx) or a vehicle TOML file",
    )
    p.add_argument(
        "--axis",
        required=True,
        choices=tuple(tuning.GROUPS),
        help="what to tune: one block (roll, pitch, yaw, xy: x and y share gains, z) or a "
        "group (attitude, position, all = attitude then position)",
    )
    p.add_argument(
        "--from",
        dest="start",
        type=Path,
        metavar="GAINS",
        help="start gains file (default: configs/gains/<airframe>.toml, the hand gains)",
    )
    p.add_argument("--out", required=True, type=Path, metavar="FILE", help="gains TOML to write")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument(
        "--max-evals",
        type=_positive_int,
        default=d.max_evals,
        metavar="N",
        help=f"cost evaluations per block (default {d.max_evals})",
    )
    p.add_argument("--seed", type=int, default=d.seed, help="seed of the restart simplices")
    p.add_argument(
        "--integral",
        action="store_true",
        help="give PD axes (k2 = 0: yaw, and z of os4_plus) an integrator and tune it",
    )
    p.add_argument(
        "--effort-weight",
        type=_nonneg_float,
        default=c.effort_weight,
        metavar="W",
        help=f"weight of the mean squared normalised effort (default {c.effort_weight})",
    )
    p.add_argument(
        "--overshoot-max-attitude",
        type=_nonneg_float,
        default=c.overshoot_max_attitude,
        metavar="FRAC",
        help=f"overshoot limit of attitude steps (default {c.overshoot_max_attitude})",
    )
    p.add_argument(
        "--overshoot-max-position",
        type=_nonneg_float,
        default=c.overshoot_max_position,
        metavar="FRAC",
        help=f"overshoot limit of position steps (default {c.overshoot_max_position})",
    )
    p.add_argument(
        "--saturation-max",
        type=_nonneg_float,
        default=c.saturation_max,
        metavar="FRAC",
        help=f"allowed fraction of mixer-saturated ticks (default {c.saturation_max})",
    )
    p.add_argument(
        "--attitude-bw-frac",
        type=_positive_float,
        default=d.attitude_bw_frac,
        metavar="F",
        help="bound of the attitude natural frequency, fraction of the motor bandwidth "
        f"1/tau (default {d.attitude_bw_frac})",
    )
    p.add_argument(
        "--position-bw-frac",
        type=_positive_float,
        default=d.position_bw_frac,
        metavar="F",
        help="bound of the position natural frequency, fraction of the roll/pitch one "
        f"(default {d.position_bw_frac})",
    )
    p.add_argument(
        "--progress-every",
        type=_positive_int,
        default=10,
        metavar="N",
        help="progress line every N evaluations as well as on each improvement (default 10)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines (summary only)")


def _fmt_gains(gs: Sequence[tuning.bs.AxisGains]) -> str:
    g = gs[0]
    wn, zeta, p = tuning.poles_of(g)
    integ = f" p {p:.3g}" if p else ""
    return (
        f"wn {wn:.3g} zeta {zeta:.3g}{integ} | k1 {g.k1:.4g} k2 {g.k2:.4g} "
        f"c1 {g.c1:.4g} c2 {g.c2:.4g}"
    )


def _fmt_scenario(s: tuning.ScenarioResult) -> str:
    if s.status != "ok":
        return f"{s.status}: {s.message}"
    unit = "deg" if s.scenario.is_attitude else "m"
    scale = math.degrees(1.0) if s.scenario.is_attitude else 1.0
    if s.metrics is None:  # wind
        return (
            f"peak dev {s.peak_error * scale:.3g} {unit}, final {s.final_error * scale:.3g} {unit}"
        )
    m = s.metrics
    return (
        f"rise {m.rise_time_s:.3g} s, settle {m.settling_time_s:.3g} s, "
        f"overshoot {100 * m.overshoot_frac:.1f} %"
    )


def summary_lines(result: tuning.TuneResult) -> list[str]:
    """Human-readable before/after summary of a tuning run."""
    out = []
    for b in result.blocks:
        out.append(
            f"{b.block.name}: cost {b.before.cost:.4g} -> {b.after.cost:.4g} "
            f"({b.n_evals} evaluations)"
        )
        out.append(f"  before: {_fmt_gains(b.gains_before)}")
        out.append(f"  after:  {_fmt_gains(b.gains_after)}")
        for s0, s1 in zip(b.before.scenarios, b.after.scenarios, strict=True):
            out.append(f"  {s0.scenario.name:18s} J {s0.cost:.4g} -> {s1.cost:.4g}")
            out.append(f"    before: {_fmt_scenario(s0)}")
            out.append(f"    after:  {_fmt_scenario(s1)}")
    return out


def run(args: argparse.Namespace) -> int:
    af_path = resolve_airframe(args.airframe)
    airframe = _read_config(load_airframe, af_path)
    assert isinstance(airframe, Airframe)
    start_path: Path = args.start or GAINS_DIR / f"{airframe.name}.toml"
    gains = _read_config(load_gains, start_path)
    assert isinstance(gains, GainsFile)
    if gains.info.airframe != airframe.name:
        raise ConfigError(
            start_path,
            "info.airframe",
            gains.info.airframe,
            f"these gains are not for airframe '{airframe.name}' ({af_path})",
        )
    out: Path = args.out
    if out.exists() and not args.force:
        raise ConfigError("", "--out", str(out), "exists; pass --force to overwrite it")
    if not out.parent.is_dir():
        raise ConfigError("", "--out", str(out), f"directory {out.parent} does not exist")
    try:
        options = tuning.TuneOptions(
            max_evals=args.max_evals,
            seed=args.seed,
            integral=args.integral,
            attitude_bw_frac=args.attitude_bw_frac,
            position_bw_frac=args.position_bw_frac,
            cost=tuning.CostOptions(
                effort_weight=args.effort_weight,
                overshoot_max_attitude=args.overshoot_max_attitude,
                overshoot_max_position=args.overshoot_max_position,
                saturation_max=args.saturation_max,
            ),
        )
    except ValueError as exc:
        raise ConfigError("", "", None, str(exc)) from None

    t0 = time.monotonic()

    def progress(p: tuning.Progress) -> None:
        if args.quiet or not (p.improved or p.n_eval % args.progress_every == 0):
            return
        mark = "*" if p.improved else " "
        print(
            f"[{p.block}] eval {p.n_eval:3d}/{p.max_evals} cost {p.cost:9.4g} "
            f"best {p.best_cost:9.4g}{mark} {_fmt_gains(p.gains)}  {time.monotonic() - t0:6.1f} s",
            file=sys.stderr,
            flush=True,
        )

    blocks = tuning.GROUPS[args.axis]
    result = tuning.tune(airframe, gains, blocks, options, progress)

    costs = ", ".join(
        f"{b.block.name} {b.before.cost:.3g} -> {b.after.cost:.3g}" for b in result.blocks
    )
    info = type(gains.info)(
        name=f"{airframe.name}_tuned",
        airframe=airframe.name,
        description=f"companion tune --axis {args.axis} from '{gains.info.name}': cost {costs}",
    )
    tuned = type(gains)(info=info, attitude=result.gains.attitude, position=result.gains.position)
    cmd = shlex.join([PROG, *args.argv])
    shown_start = _shown(start_path)
    header = "\n".join(
        [
            f"Tuned gains for airframe '{airframe.name}', written by `companion tune`",
            "(companion/control/tuning.py; the cost is documented there and in docs/tuning.md).",
            f"Command: {cmd}",
            f"Start gains: {shown_start} ('{gains.info.name}'); tuned blocks: {', '.join(blocks)}.",
            f"Options: max-evals {options.max_evals}, seed {options.seed}, "
            f"integral {options.integral}, bandwidth fractions {options.attitude_bw_frac} "
            f"(attitude, of 1/tau_motor) / {options.position_bw_frac} (position, of attitude),",
            f"effort weight {options.cost.effort_weight}, "
            f"overshoot max {options.cost.overshoot_max_attitude} (attitude) / "
            f"{options.cost.overshoot_max_position} (position), "
            f"saturation max {options.cost.saturation_max}.",
            "Cost before -> after (lower is better):",
            *(
                f"  {b.block.name:6s} {b.before.cost:.4g} -> {b.after.cost:.4g}"
                for b in result.blocks
            ),
        ]
    )
    try:
        out.write_text(gains_to_toml(tuned, header), encoding="utf-8")
    except OSError as exc:
        raise ConfigError("", "--out", str(out), f"cannot write ({exc.strerror})") from None
    for line in summary_lines(result):
        print(line)
    print(f"wrote {out} ({time.monotonic() - t0:.1f} s)")
    return 0
