"""Typed, validated TOML configuration: TOML tables to frozen dataclasses.

Every configuration file of the project (airframes, gains, fleet configs,
missions) is declared as frozen dataclasses whose fields carry their unit,
bounds and meaning in ``field(metadata=spec(...))``. One loader validates any
of them and reports the first problem as a :class:`ConfigError` that names the
file, the dotted key, the offending value and what is allowed. Callers in CLIs
print ``str(err)`` and exit non-zero; no traceback reaches the user.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

T = TypeVar("T")

_MISSING = dataclasses.MISSING


class ConfigError(Exception):
    """A user-facing configuration error.

    Attributes:
        path: file the value came from (or a description such as ``"<argument>"``).
        key: dotted key inside the file, e.g. ``"body.mass_kg"`` ("" for the whole file).
        value: the offending value (``None`` when the key is missing).
        allowed: what would have been accepted, in words.
    """

    def __init__(self, path: str | Path, key: str, value: object, allowed: str) -> None:
        self.path = str(path)
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f"{self.path}: " if self.path else ""
        if not self.key:
            return f"{where}{self.allowed}"
        if self.value is None:
            return f"{where}key '{self.key}': {self.allowed}"
        return f"{where}key '{self.key}' = {self.value!r}: {self.allowed}"


def spec(
    *,
    doc: str,
    unit: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    length: int | None = None,
) -> dict[str, Any]:
    """Metadata for one config field: meaning, unit and numeric bounds.

    ``gt``/``ge``/``lt``/``le`` bound a number (or every element of a number
    tuple); ``length`` fixes a tuple's length.
    """
    return {"doc": doc, "unit": unit, "gt": gt, "ge": ge, "lt": lt, "le": le, "length": length}


def field_doc(cls: type, name: str) -> str:
    """The documented meaning and unit of field ``name`` of dataclass ``cls``."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    md = f.metadata
    unit = f" [{md['unit']}]" if md.get("unit") else ""
    return f"{md.get('doc', '')}{unit}"


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing file or a syntax error becomes a ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(p, "", None, "file not found") from None
    except IsADirectoryError:
        raise ConfigError(p, "", None, "is a directory, expected a TOML file") from None
    except PermissionError:
        raise ConfigError(p, "", None, "cannot read the file (permission denied)") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(p, "", None, f"not UTF-8 text, so not TOML ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(p, "", None, f"not valid TOML ({exc})") from None


def load_file(cls: type[T], path: str | Path) -> T:
    """Read ``path`` and build dataclass ``cls`` from its top-level table."""
    return build(cls, read_toml(path), path)


def build(cls: type[T], table: Mapping[str, Any], path: str | Path, prefix: str = "") -> T:
    """Build frozen dataclass ``cls`` from a TOML table, validating every field.

    Unknown keys, missing keys, wrong types and out-of-range values raise
    ConfigError. After the fields, ``cls.__post_init__`` (if any) may raise
    ValueError for cross-field rules; it is re-raised as a ConfigError on the
    key named in the message's leading ``key: `` part (or on the table).
    """
    if not isinstance(table, Mapping):
        raise ConfigError(path, prefix.rstrip("."), table, "expected a table")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key in table:
        if key not in fields:
            allowed = ", ".join(sorted(fields))
            raise ConfigError(
                path, prefix + key, None, f"unknown key; allowed keys here: {allowed}"
            )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in table:
            if f.default is _MISSING and f.default_factory is _MISSING:
                doc = field_doc(cls, name) or (
                    f"the [{key}] table" if dataclasses.is_dataclass(hints[name]) else "a value"
                )
                raise ConfigError(path, key, None, f"missing (required: {doc})")
            continue
        kwargs[name] = _convert(hints[name], table[name], f.metadata, path, key)
    try:
        return cls(**kwargs)
    except ValueError as exc:
        msg = str(exc)
        sub, sep, rest = msg.partition(": ")
        if sep and sub.split(".")[0] in fields:
            raise ConfigError(path, prefix + sub, _lookup(table, sub), rest) from None
        raise ConfigError(path, prefix.rstrip("."), None, msg) from None


def _lookup(table: Mapping[str, Any], dotted: str) -> Any:
    node: Any = table
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _type_name(tp: Any) -> str:
    if get_origin(tp) is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _check_bounds(
    x: float, md: Mapping[str, Any], path: str | Path, key: str, shown: object
) -> None:
    if not math.isfinite(x):
        raise ConfigError(path, key, shown, "must be a finite number")
    checks = (
        ("gt", lambda b: x > b, "> {}"),
        ("ge", lambda b: x >= b, ">= {}"),
        ("lt", lambda b: x < b, "< {}"),
        ("le", lambda b: x <= b, "<= {}"),
    )
    parts = [fmt.format(md[k]) for k, _, fmt in checks if md.get(k) is not None]
    for k, ok, _ in checks:
        bound = md.get(k)
        if bound is not None and not ok(bound):
            unit = f" {md['unit']}" if md.get("unit") else ""
            raise ConfigError(path, key, shown, f"must be {' and '.join(parts)}{unit}")


def _convert(tp: Any, value: Any, md: Mapping[str, Any], path: str | Path, key: str) -> Any:
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in get_args(tp) if a is not type(None)]
        return _convert(members[0], value, md, path, key)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path, key + ".")  # type: ignore[arg-type]
    if origin is typing.Literal:
        if value not in get_args(tp):
            raise ConfigError(path, key, value, f"must be {_type_name(tp)}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(path, key, value, "must be an array")
        n = md.get("length")
        if n is not None and len(value) != n:
            raise ConfigError(path, key, value, f"must be an array of {n} elements")
        elem = get_args(tp)[0]
        if dataclasses.is_dataclass(elem):
            return tuple(build(elem, v, path, f"{key}[{i}].") for i, v in enumerate(value))  # type: ignore[arg-type]
        return tuple(_convert(elem, v, md, path, f"{key}[{i}]") for i, v in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(path, key, value, "must be a number")
        _check_bounds(float(value), md, path, key, value)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, key, value, "must be an integer")
        _check_bounds(float(value), md, path, key, value)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, key, value, "must be true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, key, value, "must be a string")
        return value
    raise TypeError(f"schema type {tp!r} of {key} is not supported")  # programming error
