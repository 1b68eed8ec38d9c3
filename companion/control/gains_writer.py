"""Write a :class:`~companion.control.gains.GainsFile` back to TOML text.

A small emitter for the fixed structure of gains files (tables of numbers and strings,
nested dataclasses as sub-tables), with no dependency beyond the standard library.
It walks the dataclass tree in field order, so a field added to the schema is written
without changes here. Guarantees ``load_gains(path) == gains`` after writing ``gains``
to ``path``:

- floats are written with ``repr`` (the shortest text that reads back to the same
  double); ``inf``/``nan`` use TOML's spellings;
- strings are TOML basic strings with every control character escaped;
- ``None`` (an unset optional field) is left out, which the loader reads back as None;
- scalar keys of a table come before its sub-tables, as TOML requires.

Each axis table gets a trailing comment with its eq-23 PID gains and poles, and the file
starts with a caller-supplied header comment.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from companion.control import backstepping as bs
from companion.control.gains import AxisGainsSpec, GainsFile


def _toml_string(s: str) -> str:
    out = ['"']
    for ch in s:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} value {v!r} as TOML")


def _axis_comment(spec: AxisGainsSpec) -> str:
    kp, ki, kd = bs.pid_from_backstepping(spec.k1, spec.k2, spec.c1, spec.c2)
    wn = math.sqrt(spec.c1 * spec.c2 + spec.k1 * spec.k1)
    zeta = (spec.c1 + spec.c2) / (2.0 * wn)
    p = spec.k2 / spec.k1
    poles = f"poles: wn {wn:.4g} rad/s, zeta {zeta:.3g}"
    if ki:
        return f"# KP {kp:.4g}, KI {ki:.4g}, KD {kd:.4g}; {poles}, integrator {p:.4g} rad/s"
    return f"# KP {kp:.4g}, KD {kd:.4g} (PD); {poles}"


def _emit_table(obj: Any, name: str, lines: list[str]) -> None:
    fields = dataclasses.fields(obj)
    scalars = [(f.name, getattr(obj, f.name)) for f in fields]
    subtables = [(k, v) for k, v in scalars if dataclasses.is_dataclass(v)]
    scalars = [(k, v) for k, v in scalars if not dataclasses.is_dataclass(v) and v is not None]
    if name:
        if lines:
            lines.append("")
        lines.append(f"[{name}]")
        if isinstance(obj, AxisGainsSpec):
            lines.append(_axis_comment(obj))
    for k, v in scalars:
        lines.append(f"{k} = {_toml_value(v)}")
    for k, v in subtables:
        _emit_table(v, f"{name}.{k}" if name else k, lines)


def gains_to_toml(gains: GainsFile, header: str = "") -> str:
    """TOML text of ``gains``; ``header`` (any lines) becomes a ``#`` comment at the top."""
    lines: list[str] = []
    for line in header.splitlines():
        lines.append(f"# {line}".rstrip())
    if lines:
        lines.append("")
    body: list[str] = []
    _emit_table(gains, "", body)
    return "\n".join(lines + body) + "\n"


def write_gains(path: str | Path, gains: GainsFile, header: str = "") -> None:
    """Write ``gains`` to ``path`` as TOML (UTF-8), overwriting it."""
    Path(path).write_text(gains_to_toml(gains, header), encoding="utf-8")
