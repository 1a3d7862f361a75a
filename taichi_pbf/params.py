"""Declare a parameter once; derive validation, defaults, overrides, docs and JSON Schema from it.

A `Section` is an ordered group of `Param`s. A param whose kind is `records` holds a list of small
records, each validated against its own `Section` (blocks of particles, obstacles, keyframes).
Validation turns a raw mapping (from YAML) into a frozen tree of `Node`s with attribute access, or
raises `ConfigError` with one line naming the key path, the bad value and what is allowed.
"""

from __future__ import annotations

import difflib
import math
import numbers
import reprlib
from dataclasses import dataclass, field
from typing import Any

from .errors import ConfigError

KINDS = ("float", "int", "bool", "str", "path", "choice", "vec2", "ivec2", "rgb", "rgb_list",
         "records")


@dataclass(frozen=True)
class Param:
    name: str
    kind: str
    default: Any
    doc: str
    unit: str = ""
    lo: float | None = None  # inclusive bounds for float/int and every vec2 component
    hi: float | None = None
    choices: tuple = ()
    nullable: bool = False  # None is allowed and means "not set" (doc says what that implies)
    item: Section | None = None  # for kind == "records"

    def __post_init__(self):
        assert self.kind in KINDS, self.kind
        assert (self.kind == "records") == (self.item is not None), self.name
        assert self.kind != "choice" or self.choices, self.name

    def allowed(self) -> str:
        """What is allowed, in words, for error messages and docs."""
        if self.kind == "choice":
            text = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.kind == "bool":
            text = "true or false"
        elif self.kind in ("str", "path"):
            text = "a string"
        elif self.kind == "rgb":
            text = "[r, g, b] with integers 0..255"
        elif self.kind == "rgb_list":
            text = "a list of [r, g, b] colours"
        elif self.kind == "records":
            text = "a list of mappings with keys " + ", ".join(p.name for p in self.item.params)
        else:
            what = {"float": "a number", "int": "an integer", "vec2": "[x, y] numbers",
                    "ivec2": "[x, y] integers"}[self.kind]
            text = what + _range_text(self.lo, self.hi)
        return text + (" or null" if self.nullable else "")


def _range_text(lo, hi) -> str:
    if lo is not None and hi is not None:
        return f" in [{lo:g}, {hi:g}]"
    if lo is not None:
        return f" >= {lo:g}"
    if hi is not None:
        return f" <= {hi:g}"
    return ""


@dataclass(frozen=True)
class Section:
    name: str
    doc: str
    params: tuple[Param, ...] = field(default_factory=tuple)

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self) -> dict:
        return {p.name: _copy(p.default) for p in self.params}


def _copy(value):
    if isinstance(value, list):
        return [_copy(v) for v in value]
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    return value


class Node:
    """A validated, read-only section: `cfg.sim.h`. `to_dict()` gives plain data back."""

    __slots__ = ("_values", "_section")

    def __init__(self, section: Section, values: dict):
        object.__setattr__(self, "_section", section)
        object.__setattr__(self, "_values", values)

    def __getattr__(self, name):
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f"{self._section.name} has no parameter {name!r}") from None

    def __setattr__(self, name, value):
        raise AttributeError("configs are read-only: derive a new one with Config.replace()")

    def __repr__(self):
        return f"Node({self._section.name}, {self._values!r})"

    def __eq__(self, other):
        return isinstance(other, Node) and self.to_dict() == other.to_dict()

    def to_dict(self) -> dict:
        return {k: _plain(v) for k, v in self._values.items()}


def _plain(value):
    if isinstance(value, Node):
        return value.to_dict()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _fmt(value) -> str:
    return _REPR.repr(value) if isinstance(value, str) else _short(value)


# Error messages show at most this much of a value, however long or deep it is.
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxlong, _REPR.maxother = 3, 60, 40, 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = 8
INT_LIMIT = 2**63 - 1  # beyond int64 no array, seed or counter downstream can hold it


def _short(value) -> str:
    if isinstance(value, int) and value.bit_length() > 128:  # str() refuses 4300+ digits
        return f"an integer of about {int(value.bit_length() * math.log10(2))} digits"
    text = str(value) if isinstance(value, (int, float, str)) else _REPR.repr(value)
    text = text.replace("True", "true").replace("False", "false").replace("None", "null")
    return text if len(text) <= 60 else text[:57] + "..."


def _number(value, path: str, p: Param, integer: bool):
    if isinstance(value, str):
        try:  # YAML reads 1e-6 (no dot) as a string; accept what is clearly a number
            value = float(value)
        except ValueError:
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}") from None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
    if not isinstance(value, numbers.Integral) and not math.isfinite(value):
        raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
    if integer:
        if value != int(value):
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
        value = int(value)
        if abs(value) > INT_LIMIT:
            raise ConfigError(f"{path}: {_fmt(value)} is out of range: allowed is {p.allowed()}")
    else:
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the largest float
            raise ConfigError(f"{path}: {_fmt(value)} is out of range: allowed is "
                              f"{p.allowed()}") from None
    if (p.lo is not None and value < p.lo) or (p.hi is not None and value > p.hi):
        raise ConfigError(f"{path}: {_fmt(value)} is out of range: allowed is {p.allowed()}")
    return value


def check_value(p: Param, value, path: str):
    """Validate one value against its declaration; return it normalised."""
    if value is None:
        if p.nullable:
            return None
        raise ConfigError(f"{path}: null is not allowed: expected {p.allowed()}")
    k = p.kind
    if k == "float":
        return _number(value, path, p, integer=False)
    if k == "int":
        return _number(value, path, p, integer=True)
    if k == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
        return value
    if k in ("str", "path"):
        if not isinstance(value, str):
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
        return value
    if k == "choice":
        if value not in p.choices:
            hint = _did_you_mean(str(value), [str(c) for c in p.choices])
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}{hint}")
        return value
    if k in ("vec2", "ivec2"):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
        return [_number(v, f"{path}[{i}]", p, integer=k == "ivec2") for i, v in enumerate(value)]
    if k == "rgb":
        return _rgb(value, path, p)
    if k == "rgb_list":
        if not isinstance(value, (list, tuple)) or not value:
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
        return [_rgb(v, f"{path}[{i}]", p) for i, v in enumerate(value)]
    if k == "records":
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: {_fmt(value)} is not {p.allowed()}")
        return [validate_section(p.item, v, f"{path}[{i}]") for i, v in enumerate(value)]
    raise AssertionError(k)


def _rgb(value, path, p):
    ok = (
        isinstance(value, (list, tuple))
        and len(value) == 3
        and all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 255 for c in value)
    )
    if not ok:
        raise ConfigError(f"{path}: {_fmt(value)} is not [r, g, b] with integers 0..255")
    return list(value)


def _did_you_mean(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def validate_section(section: Section, raw, path: str) -> Node:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of {section.name} parameters, "
                          f"got {_fmt(raw)}")
    names = [p.name for p in section.params]
    for key in raw:
        if key not in names:
            hint = _did_you_mean(str(key), names)
            raise ConfigError(f"{path}.{key}: unknown key{hint}; allowed: {', '.join(names)}")
    values = {}
    for p in section.params:
        value = raw[p.name] if p.name in raw else _copy(p.default)
        values[p.name] = check_value(p, value, f"{path}.{p.name}")
    return Node(section, values)


# --- derived artefacts -------------------------------------------------------------------------


def json_schema_of(section: Section) -> dict:
    props = {p.name: _param_schema(p) for p in section.params}
    return {"type": "object", "description": section.doc, "properties": props,
            "additionalProperties": False}


def _param_schema(p: Param) -> dict:
    k = p.kind
    bounds = {key: v for key, v in (("minimum", p.lo), ("maximum", p.hi)) if v is not None}
    if k in ("float", "int"):
        s = {"type": "number" if k == "float" else "integer", **bounds}
    elif k == "bool":
        s = {"type": "boolean"}
    elif k in ("str", "path"):
        s = {"type": "string"}
    elif k == "choice":
        s = {"enum": list(p.choices)}
    elif k in ("vec2", "ivec2"):
        item = {"type": "number" if k == "vec2" else "integer", **bounds}
        s = {"type": "array", "items": item, "minItems": 2, "maxItems": 2}
    elif k == "rgb":
        s = _rgb_schema()
    elif k == "rgb_list":
        s = {"type": "array", "items": _rgb_schema(), "minItems": 1}
    else:
        s = {"type": "array", "items": json_schema_of(p.item)}
    if p.nullable:
        s = {"anyOf": [s, {"type": "null"}]}
    s["description"] = p.doc + (f" [{p.unit}]" if p.unit else "")
    s["default"] = _copy(p.default)
    return s


def _rgb_schema():
    return {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255},
            "minItems": 3, "maxItems": 3}


def markdown_rows(section: Section, prefix: str) -> list[str]:
    rows = []
    for p in section.params:
        key = f"{prefix}.{p.name}"
        default = "—" if p.kind == "records" else f"`{_short(p.default)}`"
        rows.append(f"| `{key}` | {default} | {p.unit or ''} | {p.allowed()} | {p.doc} |")
        if p.kind == "records":
            rows += markdown_rows(p.item, f"{key}[]")
    return rows
