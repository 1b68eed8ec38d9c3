"""The report documents: ``report.md`` (Markdown) and ``report.html`` (inline CSS).

Both show the same content: title, a warning line when the run did not end normally
(interrupted, timeout, the SITL died: run.json), the verdict, the run (mission, vehicles, clock,
real-time factor), the failures, the criteria table, the per-follower numbers, and each
figure with its caption. Images are referenced by file name, relative to the document
(the figures are written next to it).
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fleet.report.checks import Check
from fleet.report.plots import FigureFile


@dataclass(frozen=True)
class _Doc:
    """What both documents show, as text (rows of cells)."""

    title: str
    banner: str | None
    verdict: str
    facts: list[tuple[str, str]]
    failures: list[str]
    notes: list[str]
    checks: list[list[str]]
    followers: list[list[str]]
    figures: list[FigureFile]


CHECK_HEADER = ["criterion", "value", "threshold", "source", "result"]
FOLLOWER_HEADER = [
    "follower",
    "slot",
    "convergence [s]",
    "steady-state error X [m]",
    "steady-state error Y [m]",
    "steady-state error RMS [m]",
    "velocity error RMS [m/s]",
]


def _v(x: Any, unit: str = "", nd: int | None = None) -> str:
    """A value for a table: ``nd`` decimals (default 3 with a unit, shortest without)."""
    if x is None:
        return "n/a"
    if isinstance(x, float):
        if nd is None:
            nd = 3 if unit else None
        s = f"{x:g}" if nd is None else f"{x:.{nd}f}"
    else:
        s = str(x)
    return f"{s} {unit}".strip()


def _result(c: Check) -> str:
    return "not checked" if not c.checked else "PASS" if c.passed else "FAIL"


def _run_ended(metrics: dict[str, Any]) -> str:
    end = metrics.get("run_end") or {}
    if end.get("normal") is None:
        return "not recorded (no run.json reason)"
    reason = str(end.get("reason") or ("interrupted" if end.get("interrupted") else "?"))
    return reason if end["normal"] else f"{reason} (not normally)"


def _build(metrics: dict[str, Any], checks: list[Check], figures: list[FigureFile]) -> _Doc:
    rtf = metrics.get("real_time_factor")
    facts = [
        ("mission", f"{metrics['mission_name']}: {metrics['mission_description']}".rstrip(": ")),
        ("vehicles", f"{metrics['vehicles']} (members with logs: {metrics['members_found']})"),
        ("run ended", _run_ended(metrics)),
        ("clock", _v(metrics.get("clock"))),
        ("real-time factor", _v(rtf, "", 2) if rtf is not None else "n/a (no run.json)"),
        (
            "sim / wall time",
            f"{_v(metrics.get('sim_time_s'), 's', 1)} / {_v(metrics.get('wall_time_s'), 's', 1)}",
        ),
        (
            "mission flown",
            f"{_v(metrics.get('mission_flown_s'), 's', 1)} of a "
            f"{_v(metrics.get('mission_path_duration_s'), 's', 1)} path",
        ),
        ("positions for safety metrics", str(metrics.get("position_source"))),
        ("collisions", _v(metrics.get("collisions"))),
    ]
    if metrics.get("faults"):
        crashes = ", ".join(
            f"member{f['member']}'s companion at {f['exit_at_s']:g} s loop time"
            for f in metrics["faults"]
        )
        facts.append(("crashes injected (--crash)", crashes))
    if metrics.get("shape_changes"):
        changes = ", ".join(
            f"{c['shape']} at {c['mission_t_s']:.1f} s" for c in metrics["shape_changes"]
        )
        facts.append(("shape changes", changes))
    rows = []
    for c in checks:
        thr = (c.expected or f"{c.op} {c.limit:g} {c.unit}".strip()) if c.checked else "-"
        val = (c.shown or _v(c.value, c.unit)) + (f" ({c.detail})" if c.detail else "")
        rows.append([c.label, val, thr, c.source, _result(c)])
    fol = []
    for name, f in metrics.get("followers", {}).items():
        fol.append(
            [
                name,
                _v(f["slot_initial"]),
                _v(f["convergence_time_s"], "", 2),
                _v(f["steady_state_error_x_m"], "", 3),
                _v(f["steady_state_error_y_m"], "", 3),
                _v(f.get("steady_state_error_rms_m"), "", 3),
                _v(f["velocity_error_rms_m_s"], "", 3),
            ]
        )
    passed = bool(metrics.get("passed"))
    return _Doc(
        title=f"Troop mission report: {metrics['mission_name']}",
        banner=(metrics.get("run_end") or {}).get("headline"),
        verdict="PASSED" if passed else f"FAILED ({len(metrics.get('failures', []))} failure(s))",
        facts=facts,
        failures=list(metrics.get("failures", [])),
        notes=list(metrics.get("notes", [])),
        checks=rows,
        followers=fol,
        figures=figures,
    )


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
    return out


def _rel(p: Path, base: Path) -> str:
    return Path(os.path.relpath(p, base)).as_posix()


def render_markdown(doc: _Doc, base: Path) -> str:
    """Markdown text of the report; image links relative to ``base``."""
    lines = [f"# {doc.title}", ""]
    if doc.banner:
        lines += [f"> **Warning: {_md_cell(doc.banner)}**", ""]
    lines += [f"**Result: {doc.verdict}**", ""]
    lines += [*_md_table(["", ""], [[f"**{k}**", v] for k, v in doc.facts]), ""]
    if doc.failures:
        lines += ["## Failures", ""] + [f"- {_md_cell(f)}" for f in doc.failures] + [""]
    if doc.notes:
        lines += ["## Notes", ""] + [f"- {_md_cell(n)}" for n in doc.notes] + [""]
    lines += ["## Criteria", "", *_md_table(CHECK_HEADER, doc.checks), ""]
    if doc.followers:
        lines += ["## Formation (per follower)", ""]
        lines += [*_md_table(FOLLOWER_HEADER, doc.followers), ""]
    lines += ["## Figures", ""]
    for f in doc.figures:
        lines += [f"### {f.title}", "", f"![{f.title}]({_rel(f.path, base)})", "", f.caption, ""]
    return "\n".join(lines)


_CSS = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 4px 8px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
.pass { color: #1a7f37; font-weight: bold; }
.fail { color: #c62828; font-weight: bold; }
.off { color: #777; }
.banner { background: #fdecea; border: 2px solid #c62828; padding: 0.6em 1em; font-weight: bold; }
figure { margin: 2em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.95em; color: #444; margin-top: 0.5em; }
"""


def _cls(result: str) -> str:
    return {"PASS": "pass", "FAIL": "fail"}.get(result, "off")


def _html_table(header: list[str], rows: list[list[str]], result_col: int | None = None) -> str:
    e = html.escape
    out = ["<table>", "<tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>"]
    for r in rows:
        cells = []
        for k, c in enumerate(r):
            cls = f' class="{_cls(c)}"' if k == result_col else ""
            cells.append(f"<td{cls}>{e(c)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def render_html(doc: _Doc, base: Path) -> str:
    """HTML text of the report; image sources relative to ``base``."""
    e = html.escape
    verdict_cls = "pass" if doc.verdict == "PASSED" else "fail"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(doc.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{e(doc.title)}</h1>",
        *([f'<p class="banner">Warning: {e(doc.banner)}</p>'] if doc.banner else []),
        f'<p>Result: <span class="{verdict_cls}">{e(doc.verdict)}</span></p>',
        "<table>"
        + "".join(f"<tr><th>{e(k)}</th><td>{e(v)}</td></tr>" for k, v in doc.facts)
        + "</table>",
    ]
    if doc.failures:
        parts += ["<h2>Failures</h2>", "<ul>"] + [f"<li>{e(f)}</li>" for f in doc.failures]
        parts.append("</ul>")
    if doc.notes:
        parts += ["<h2>Notes</h2>", "<ul>"] + [f"<li>{e(n)}</li>" for n in doc.notes] + ["</ul>"]
    parts += ["<h2>Criteria</h2>", _html_table(CHECK_HEADER, doc.checks, result_col=4)]
    if doc.followers:
        parts += ["<h2>Formation (per follower)</h2>", _html_table(FOLLOWER_HEADER, doc.followers)]
    parts.append("<h2>Figures</h2>")
    for f in doc.figures:
        parts.append(
            f'<figure><h3>{e(f.title)}</h3><img src="{e(_rel(f.path, base))}" '
            f'alt="{e(f.title)}"><figcaption>{e(f.caption)}</figcaption></figure>'
        )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_documents(
    metrics: dict[str, Any], checks: list[Check], figures: list[FigureFile], out: Path
) -> list[Path]:
    """Write ``report.md`` and ``report.html`` into ``out``; returns their paths."""
    doc = _build(metrics, checks, figures)
    md, page = out / "report.md", out / "report.html"
    md.write_text(render_markdown(doc, out), encoding="utf-8")
    page.write_text(render_html(doc, out), encoding="utf-8")
    return [md, page]
