"""TOML -> frozen dataclasses, strictly: unknown keys and missing values are errors.

Usage::

    @dataclasses.dataclass(frozen=True)
    class FilterConfig:
        marker_cutoff_hz: float = 9.0

    cfg = from_mapping(FilterConfig, {"marker_cutoff_hz": 8.0}, source="pipeline.toml", section="process")

Nested dataclass fields are filled from nested tables. A field without a default must be present.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
import types
import typing
from pathlib import Path

from cyclecli.errors import UserInputError


def load_toml(path, /) -> dict:
    """Read a TOML file, turning a missing or unreadable file, non-UTF-8 bytes or a syntax error into a
    :class:`UserInputError` (syntax errors with tomllib's line and column).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise UserInputError("file not found", path=path) from None
    except tomllib.TOMLDecodeError as exc:
        raise UserInputError(f"invalid TOML: {exc}", path=path) from None
    except UnicodeDecodeError as exc:
        line = exc.object[:exc.start].count(b"\n") + 1
        raise UserInputError(f"invalid TOML: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at line {line})",
                             path=path) from None
    except OSError as exc:
        raise UserInputError(f"cannot read the file ({exc.strerror or exc})", path=path) from None


_TABLE_HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY_LINE = re.compile(r"^\s*([A-Za-z0-9_\-\.\"' ]+?)\s*=")


def key_line(path, key: str, /) -> int | None:
    """1-based line of the dotted ``key`` (``"trial.height_m"``) or table (``"trial"``) in a TOML file, or None.

    A plain scan of table headers and ``key =`` lines (bare keys only; enough to point a user at the line of a
    value that failed validation: the value itself has already been parsed by :mod:`tomllib`).
    """
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    parts = key.split(".")
    table: list[str] = []
    for i, line in enumerate(lines, start=1):
        m = _TABLE_HEADER.match(line)
        if m:
            table = [t.strip().strip("\"'") for t in m.group(1).split(".")]
            if table == parts:
                return i
            continue
        m = _KEY_LINE.match(line)
        if m and table + [k.strip().strip("\"'") for k in m.group(1).split(".")] == parts:
            return i
    return None


def with_line(exc: UserInputError, /) -> UserInputError:
    """``exc`` with the line of its key appended when the key can be found in its file (else ``exc`` itself)."""
    if exc.path is None or exc.key is None or "line " in exc.detail:
        return exc
    line = key_line(exc.path, exc.key)
    if line is None:  # a missing key: point at its table
        parent = exc.key.rsplit(".", 1)[0] if "." in exc.key else None
        line = key_line(exc.path, parent) if parent else None
        if line is None:
            return exc
        return UserInputError(f"{exc.detail} (in the table at line {line})", path=exc.path, key=exc.key)
    return UserInputError(f"{exc.detail} (line {line})", path=exc.path, key=exc.key)


def from_mapping(cls, mapping, /, *, source=None, section: str = ""):
    """Build the frozen dataclass ``cls`` from a mapping, rejecting unknown and missing keys.

    Parameters
    ----------
    cls : dataclass type
        Target type.
    mapping : dict
        Values (from TOML).
    source : path-like, optional
        File named in error messages.
    section : str
        Dotted key prefix named in error messages.
    """
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        raise UserInputError(f"expected a table, found {type(mapping).__name__}", path=source, key=section or None)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        where = f"{section}." if section else ""
        raise UserInputError(
            f"unknown key(s) {', '.join(where + k for k in unknown)}; allowed: {', '.join(sorted(fields))}",
            path=source, key=(where + unknown[0]))
    kwargs = {}
    for name, f in fields.items():
        key = f"{section}.{name}" if section else name
        if name in mapping:
            kwargs[name] = _coerce(hints[name], mapping[name], source=source, key=key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise UserInputError("missing required key", path=source, key=key)
    return cls(**kwargs)


def to_mapping(obj, /) -> dict:
    """Inverse of :func:`from_mapping` (tuples become lists), for provenance records and TOML output."""
    return dataclasses.asdict(obj)


def _coerce(tp, value, *, source, key):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, source=source, section=key)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, source=source, key=key)
            except UserInputError as exc:
                errors.append(exc)
        raise errors[0]
    if origin is typing.Literal:
        if value not in args:
            raise UserInputError(f"expected one of {list(args)}, found {value!r}", path=source, key=key)
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise UserInputError(f"expected a list, found {value!r}", path=source, key=key)
        inner = args[0] if args else typing.Any
        return tuple(_coerce(inner, v, source=source, key=key) for v in value)
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise UserInputError(f"expected a table, found {value!r}", path=source, key=key)
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserInputError(f"expected a number, found {value!r}", path=source, key=key)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserInputError(f"expected an integer, found {value!r}", path=source, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise UserInputError(f"expected true or false, found {value!r}", path=source, key=key)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise UserInputError(f"expected a string, found {value!r}", path=source, key=key)
        return value
    if isinstance(tp, type) and issubclass(tp, __import__("enum").Enum):
        try:
            return tp(value)
        except ValueError:
            raise UserInputError(f"expected one of {[m.value for m in tp]}, found {value!r}",
                                 path=source, key=key) from None
    return value
