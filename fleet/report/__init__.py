"""The troop mission report (``fleet report RUN_DIR``): the paper's figures, metrics, verdict.

:func:`build_report` reads a troop run folder (:mod:`fleet.report.logs`), aligns the
members on one time base (:mod:`fleet.report.flight`), computes the metrics
(:mod:`fleet.report.metrics`) and checks them against the mission's ``[criteria]``
(:mod:`fleet.report.checks`), and writes into ``out_dir``:

- PNG figures reproducing the paper's Figs 2-10 and 13-14, plus the minimum
  inter-vehicle distance and the obstacle clearance over time (:mod:`fleet.report.plots`);
- ``metrics.json`` (every number, keys with units, plus ``passed`` and ``failures``);
- ``report.md`` and ``report.html`` (:mod:`fleet.report.document`).

A folder that is not a run folder raises :class:`ReportError` (a ``ValueError``) with one
message naming the file and what is missing. See docs/report.md.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fleet.report.checks import Check, evaluate, summarize, thresholds
from fleet.report.flight import Flight, build_flight
from fleet.report.integrity import run_end, run_end_notes
from fleet.report.logs import ReportError, RunFolder, load_run
from fleet.report.metrics import run_metrics

__all__ = ["Analysis", "ReportError", "ReportResult", "analyse_run", "build_report"]


@dataclass(frozen=True)
class ReportResult:
    """What :func:`build_report` wrote and found.

    Attributes:
        metrics: the content of metrics.json (includes ``passed`` and ``failures``).
        passed: every checked criterion passed and every member exited with 0.
        failures: one line per failed criterion: metric, value, threshold.
        files: every file written (figures, metrics.json, report.md, report.html).
    """

    metrics: dict[str, Any]
    passed: bool
    failures: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)


def _clean(x: Any) -> Any:
    """JSON-safe copy: NaN / inf -> None, tuples -> lists, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and callable(x.item):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


@dataclass(frozen=True)
class Analysis:
    """A run analysed, nothing written: the inputs of the figures and documents."""

    run: RunFolder
    flight: Flight
    limits: dict[str, Any]
    checks: list[Check]
    metrics: dict[str, Any]


def analyse_run(run_dir: Path) -> Analysis:
    """Read ``run_dir`` and compute its metrics and verdict (no file written; fast, no
    matplotlib); ReportError for a non-run folder. ``metrics`` is metrics.json's content."""
    run = load_run(Path(run_dir))
    flight = build_flight(run)
    limits = thresholds(run.mission)
    metrics = run_metrics(
        run, flight, limits["separation_error_max_m"], limits["convergence_time_max_s"]
    )
    checks = evaluate(metrics, run.mission)
    passed, failures, check_rows = summarize(checks)
    metrics["criteria"] = limits
    metrics["checks"] = check_rows
    metrics["notes"] = run_end_notes(run_end(run)) + list(run.notes) + _flown_note(metrics)
    metrics["passed"] = passed
    metrics["failures"] = failures
    return Analysis(run, flight, limits, checks, _clean(metrics))


def _flown_note(metrics: dict[str, Any]) -> list[str]:
    """A note when the troop path was not flown to its end in a run that did not end
    normally (then not a failure of its own: the run's end is)."""
    short, tol = metrics.get("mission_not_flown_s"), metrics.get("mission_not_flown_tolerance_s")
    if metrics["run_end"]["normal"] is not False or short is None or short <= (tol or 0.0):
        return []
    return [
        f"mission flown {metrics['mission_flown_s']:.1f} s of a "
        f"{metrics['mission_path_duration_s']:.1f} s path: the run stopped before the "
        "troop path's end (not checked)"
    ]


def build_report(run_dir: Path, out_dir: Path | None = None) -> ReportResult:
    """Write the report of the run folder ``run_dir`` into ``out_dir`` (default
    ``run_dir / "report"``) and return the verdict; ReportError for a non-run folder
    (or an output folder that cannot be written)."""
    from fleet.report.document import write_documents  # matplotlib only when writing
    from fleet.report.plots import write_figures

    a = analyse_run(run_dir)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "report"
    try:
        out.mkdir(parents=True, exist_ok=True)
        figures = write_figures(a.run, a.flight, a.metrics, a.limits, out)
        metrics_path = out / "metrics.json"
        metrics_path.write_text(json.dumps(a.metrics, indent=2) + "\n", encoding="utf-8")
        docs = write_documents(a.metrics, a.checks, figures, out)
    except OSError as exc:
        raise ReportError(f"{out}: cannot write the report: {exc}") from None
    files = [f.path for f in figures] + [metrics_path, *docs]
    return ReportResult(a.metrics, bool(a.metrics["passed"]), list(a.metrics["failures"]), files)
