"""Declare a parameter once; derive validation, defaults, overrides, docs and JSON Schema from it.

A `Section` is an ordered group of `Param`s. A param whose kind is `records` holds a list of small
records, each validated against its own `Section` (blocks of particles, obstacles, keyframes).
Validation turns a raw mapping (from YAML) into a frozen tree of `Node`s with attribute access, or
raises `ConfigError` with one line naming the key path, the bad value and what is allowed (and the
path itself in `.path`). `resolve` is the one walker of key paths (`scene.blocks.0.spacing`) over
declarations and raw mappings: `--set`, `Config.replace` and the sweep spec all go through it.
"""

from __future__ import annotations

import difflib
import math
import numbers
import re
import reprlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from .errors import ConfigError

KINDS = ("float", "int", "bool", "str", "path", "choice", "vec2", "ivec2", "rgb", "rgb_list",
         "records", "mapping")  # mapping: free keys, values checked by the section's user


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
    required: bool = False  # must be given (the default is then only for the docs)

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
        elif self.kind == "mapping":
            text = "a mapping"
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
        return {p.name: copy_plain(p.default) for p in self.params}


def copy_plain(value):
    """A deep copy of plain data (lists, dicts, scalars): defaults are copied before use, so no
    config ever shares (and mutates) a declaration's default list."""
    if isinstance(value, list):
        return [copy_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: copy_plain(v) for k, v in value.items()}
    return value


class Node:
    """A validated, read-only section: `cfg.sim.h`. `to_dict()` gives plain data back."""

    __slots__ = ("_values", "_section")

    def __init__(self, section: Section, values: dict):
        object.__setattr__(self, "_section", section)
        object.__setattr__(self, "_values", values)

    def __getattr__(self, name):
        if name.startswith("_"):  # a half-built node (unpickling) has no _values yet
            raise AttributeError(name)
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f"{self._section.name} has no parameter {name!r}") from None

    def __setattr__(self, name, value):
        raise AttributeError("configs are read-only: derive a new one with Config.replace()")

    def __reduce__(self):  # pickled as what builds it (the preview worker gets configs)
        return (Node, (self._section, self._values))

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
            raise _not_allowed(value, p, path) from None
    # numbers.Real: NumPy scalars from the Python API count as numbers too.
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _not_allowed(value, p, path)
    if not isinstance(value, numbers.Integral) and not math.isfinite(value):
        raise _not_allowed(value, p, path)  # before int(): int(nan) and int(inf) raise
    # The range before any conversion or arithmetic: a float or an integer of any size compares
    # exactly with the bounds, and the message shows the value as the parameter reads it (a
    # float parameter's -1 as -1.0), an integer's 1e308 as 1e+308, not as its 309 digits.
    if (p.lo is not None and value < p.lo) or (p.hi is not None and value > p.hi):
        shown = value
        if not integer and isinstance(value, numbers.Integral) and value.bit_length() <= 1023:
            shown = float(value)
        raise ConfigError(f"{_fmt(shown)} is out of range: allowed is {p.allowed()}", path)
    if integer:
        if value != int(value):
            raise _not_allowed(value, p, path)
        value = int(value)
        if abs(value) > INT_LIMIT:
            raise ConfigError(f"{_fmt(value)} is out of range: allowed is {p.allowed()}", path)
    else:
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the largest float
            raise ConfigError(f"{_fmt(value)} is out of range: allowed is {p.allowed()}",
                              path) from None
    if (p.lo is not None and value < p.lo) or (p.hi is not None and value > p.hi):
        raise ConfigError(f"{_fmt(value)} is out of range: allowed is {p.allowed()}", path)
    return value


def _not_allowed(value, p: Param, path: str, hint: str = "") -> ConfigError:
    return ConfigError(f"{_fmt(value)} is not {p.allowed()}{hint}", path)


def check_value(p: Param, value, path: str):
    """Validate one value against its declaration; return it normalised."""
    if value is None:
        if p.nullable:
            return None
        raise ConfigError(f"null is not allowed: expected {p.allowed()}", path)
    k = p.kind
    if k == "float":
        return _number(value, path, p, integer=False)
    if k == "int":
        return _number(value, path, p, integer=True)
    if k == "bool":
        if not isinstance(value, bool):
            raise _not_allowed(value, p, path)
        return value
    if k in ("str", "path"):
        if not isinstance(value, str):
            raise _not_allowed(value, p, path)
        return value
    if k == "choice":
        if value not in p.choices:
            hint = did_you_mean(str(value), [str(c) for c in p.choices])
            raise _not_allowed(value, p, path, hint)
        return value
    if k in ("vec2", "ivec2"):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise _not_allowed(value, p, path)
        return [_number(v, f"{path}[{i}]", p, integer=k == "ivec2") for i, v in enumerate(value)]
    if k == "rgb":
        return _rgb(value, path, p)
    if k == "rgb_list":
        if not isinstance(value, (list, tuple)) or not value:
            raise _not_allowed(value, p, path)
        return [_rgb(v, f"{path}[{i}]", p) for i, v in enumerate(value)]
    if k == "records":
        if not isinstance(value, (list, tuple)):
            raise _not_allowed(value, p, path)
        return [validate_section(p.item, v, f"{path}[{i}]") for i, v in enumerate(value)]
    if k == "mapping":
        if not isinstance(value, dict):
            raise _not_allowed(value, p, path)
        return value
    raise AssertionError(k)


def _rgb(value, path, p):
    ok = (
        isinstance(value, (list, tuple))
        and len(value) == 3
        and all(isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 255 for c in value)
    )
    if not ok:
        raise ConfigError(f"{_fmt(value)} is not [r, g, b] with integers 0..255", path)
    return list(value)


def did_you_mean(word: str, options) -> str:
    """' (did you mean 'x'?)' for the closest of `options`, or '' when none is close."""
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_keys(raw: dict, names: Sequence[str], path: str, what: str = "key") -> None:
    """An unknown key is an error naming it, with a did-you-mean and the allowed keys."""
    for key in raw:
        if key not in names:
            raise ConfigError(f"unknown {what}{did_you_mean(str(key), names)}; allowed: "
                              f"{', '.join(map(str, names))}", f"{path}.{key}" if path else key)


def validate_section(section: Section, raw, path: str) -> Node:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        names = ", ".join(q.name for q in section.params)
        raise ConfigError(f"expected a mapping of {section.name} parameters (keys {names}), got "
                          f"{_fmt(raw)}", path)
    check_keys(raw, [p.name for p in section.params], path)
    values = {}
    for p in section.params:
        if p.required and p.name not in raw:
            raise ConfigError(f"missing: give {p.allowed()}", f"{path}.{p.name}")
        value = raw[p.name] if p.name in raw else copy_plain(p.default)
        values[p.name] = check_value(p, value, f"{path}.{p.name}")
    return Node(section, values)


# --- key paths --------------------------------------------------------------------------------


def normalise_key(key) -> str:
    """`scene.blocks[0].spacing` -> `scene.blocks.0.spacing`, the form `resolve` walks."""
    return re.sub(r"\[(\d+)\]", r".\1", str(key)).strip()


@dataclass(frozen=True)
class Target:
    """Where a key path leads: the declaration it ends on (None when it ends on a whole list
    entry, `scene.blocks.0`) and, when `resolve` was given a raw mapping, the slot in it."""

    key: str  # normalised
    param: Param | None
    container: dict | list | None = None
    slot: str | int | None = None

    def set(self, value) -> None:
        self.container[self.slot] = value


def resolve(sections: Sequence[Section], key: str, raw: dict | None = None) -> Target:
    """Follow `key` (`section.name`, `section.list.0.name`, or `[0]` for `.0`) through the
    declarations; with `raw`, also through that raw mapping, creating the section mapping and
    copying declared default lists into it as the path needs (so setting a value never writes
    into a declaration's own default), and checking each index against the list it indexes.
    Raises ConfigError with `.path` = `key` as given."""
    k = normalise_key(key)
    parts = k.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError("a key path is section.key (e.g. sim.h)", key)
    by_name = {s.name: s for s in sections}
    if parts[0] not in by_name:
        raise ConfigError(f"unknown section {parts[0]!r}{did_you_mean(parts[0], list(by_name))};"
                          f" allowed: {', '.join(by_name)}", key)
    section, node = by_name[parts[0]], raw
    if raw is not None:
        node = raw.setdefault(parts[0], {})
    i = 1
    while True:
        names = [q.name for q in section.params]
        if parts[i] not in names:
            raise ConfigError(f"unknown key{did_you_mean(parts[i], names)}; allowed: "
                              + ", ".join(names), key)
        param = section.param(parts[i])
        if raw is not None and not isinstance(node, dict):
            raise ConfigError(f"{'.'.join(parts[:i])} is {_fmt(node)}, not a mapping", key)
        if i == len(parts) - 1:
            return Target(k, param, node, parts[i])
        if param.kind != "records":
            raise ConfigError(f"{'.'.join(parts[:i + 1])} is not a list of records", key)
        index, items = parts[i + 1], None
        if raw is not None:
            items = node.setdefault(parts[i], copy_plain(param.default or []))
            if not isinstance(items, list) or not index.isdigit() or int(index) >= len(items):
                size = f"{len(items)}-entry list" if isinstance(items, list) else "list"
                raise ConfigError(f"{index!r} is not an index of the {size}", key)
            node = items[int(index)]
        elif not index.isdigit():
            raise ConfigError(f"{index!r} is not an index of a list", key)
        if i + 1 == len(parts) - 1:
            return Target(k, None, items, int(index))
        section, i = param.item, i + 2


# --- derived artefacts -------------------------------------------------------------------------


def json_schema_of(section: Section) -> dict:
    props = {p.name: _param_schema(p) for p in section.params}
    schema = {"type": "object", "description": section.doc, "properties": props,
              "additionalProperties": False}
    required = [p.name for p in section.params if p.required]
    return {**schema, "required": required} if required else schema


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
    elif k == "mapping":
        s = {"type": "object"}
    else:
        s = {"type": "array", "items": json_schema_of(p.item)}
    if p.nullable:
        s = {"anyOf": [s, {"type": "null"}]}
    s["description"] = p.doc + (f" [{p.unit}]" if p.unit else "")
    s["default"] = copy_plain(p.default)
    return s


def _rgb_schema():
    return {"type": "array", "items": {"type": "integer", "minimum": 0, "maximum": 255},
            "minItems": 3, "maxItems": 3}


def markdown_rows(section: Section, prefix: str) -> list[str]:
    rows = []
    for p in section.params:
        key = f"{prefix}.{p.name}"
        default = ("—" if p.kind == "records" else "required" if p.required
                   else f"`{_short(p.default)}`")
        rows.append(f"| `{key}` | {default} | {p.unit or ''} | {p.allowed()} | {p.doc} |")
        if p.kind == "records":
            rows += markdown_rows(p.item, f"{key}[]")
    return rows
