"""Sweep specs: the spec's own declarations, and the reading and checking of a spec (its YAML
read with line numbers by `inputs.read_yaml_lines`; its runs laid out by `expand.py`), so that
every run's full Config is validated before anything starts.

Errors are ConfigErrors naming the spec file and line, then the spec key path:

    sweep_tensile.yaml:7: grid.sim.tensil_k: unknown key (did you mean 'tensile_k'?); ...
"""

from __future__ import annotations

import collections
import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import SECTIONS, Config, read_yaml
from ..errors import ConfigError
from ..inputs import LineTable, read_yaml_lines
from ..look import SUMMARY as LOOK_METRICS
from ..metrics import SUMMARY_METRICS, TEXT_METRICS
from ..params import (
    Param,
    Section,
    check_keys,
    check_value,
    did_you_mean,
    normalise_key,
    resolve,
    validate_section,
)
from ..resources import MAX_RUNS
from .expand import (
    SEED_KEY,
    PlannedRun,
    combinations,
    folder_safe,
    format_value,
    plan_runs,
    short_names,
)

TOP_KEYS = ("name", "base", "set", "grid", "zip", "random", "repeats", "metrics", "objective",
            "previews", "contact", "batch_size")
SAMPLERS = ("range", "log_range", "choices")

# The per-run summary metrics that `run_batch` writes to metrics.json ("summary").
KNOWN_METRICS = SUMMARY_METRICS
DEFAULT_METRICS = ("compression_mean", "compression_max", "kinetic_energy_mean", "lit_mean",
                   "flicker", "mean_ma", "peak_ma", "runtime_h")

# The spec's own sections and settings, declared like a run's parameters (docs/sweeps.md).
RANDOM = Section("random", "Random samples: every listed key drawn n times, reproducibly.", (
    Param("n", "int", 1, "Number of samples", lo=1, required=True),
    Param("seed", "int", 0, "Seed of the random generator", lo=0),
    Param("params", "mapping", {}, "Key path -> {range: [lo, hi]}, {log_range: [lo, hi]} or "
          "{choices: [...]}", required=True),
))
OBJECTIVE = Section("objective", "What ranking.md and the contact sheet rank the runs by.", (
    Param("metric", "choice", "flicker", "Summary metric to rank by",
          choices=tuple(m for m in KNOWN_METRICS if m not in TEXT_METRICS)),
    Param("goal", "choice", "min", "min: lower is better, max: higher is better",
          choices=("min", "max")),
))
CONTACT = Section("contact", "The contact sheet: one labelled picture per run.", (
    Param("size", "int", 96, "Height of each run's picture", "px", lo=16),
    Param("frames", "int", 48, "Frames of contact.gif", "", lo=2),
    Param("columns", "int", None, "Pictures per row (null: the innermost loops of the expansion "
          "on one row)", "", lo=1, nullable=True),
    Param("gif", "bool", True, "Write contact.gif as well as contact.png"),
))
PREVIEWS = Param("previews", "bool", True, "Let each run write its GIFs and preview.png")
BATCH_SIZE = Param("batch_size", "int", 256, "Most runs in one batched simulation", "", lo=1)


@dataclass
class Sweep:
    """A validated, expanded sweep spec (see docs/sweeps.md)."""

    name: str
    path: Path | None  # the spec file (None for a spec given as a mapping)
    base: Path | None  # the base config file
    swept: list[str]  # swept key paths, in label order
    runs: list[PlannedRun]
    metrics: list[str]
    objective: dict  # {"metric": ..., "goal": "min" | "max"}
    previews: bool
    contact: dict
    batch_size: int
    axes: list[int] = field(default_factory=list)  # sizes of the expansion's nested loops
    duplicates: int = 0  # generated runs dropped because an earlier run had the same config
    notes: list[str] = field(default_factory=list)  # worth telling the user; not errors

    def short_names(self) -> dict[str, str]:
        return short_names(self.swept)


# --- key paths -------------------------------------------------------------------------------


def _where(path: str | None) -> tuple:
    """A ConfigError's key path as a spec location: `contact.size` -> ("contact", "size")."""
    if not path:
        return ()
    return tuple(int(p) if p.isdigit() else p for p in normalise_key(path).split("."))


def _detail_about(err: ConfigError, key: str) -> str | None:
    """What a config error says about exactly `key`, or None if it is about another path."""
    return err.detail if err.path is not None and normalise_key(err.path) == key else None


def _error_key(err: ConfigError) -> str | None:
    return normalise_key(err.path) if err.path is not None else None


def _related(a: str, b: str) -> bool:
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def _round6(x: float) -> float:
    return float(f"{x:.6g}")


# --- the spec --------------------------------------------------------------------------------


def load_spec(spec: str | Path | dict, *, base_dir: Path | None = None,
              name: str | None = None) -> Sweep:
    """Read, expand and validate a sweep spec (a YAML file, or a mapping with `base_dir` for its
    relative paths). Raises ConfigError naming the spec line."""
    if isinstance(spec, dict):
        data, lines = copy.deepcopy(spec), LineTable(name or "sweep", {})
        path, root = None, Path(base_dir) if base_dir is not None else Path.cwd()
        stem = name or "sweep"
    else:
        path = Path(spec)
        data, lines = read_yaml_lines(path, "sweep spec")
        root, stem = path.parent, path.stem
    return SpecBuilder(data, lines, root, stem, path).build()


class SpecBuilder:
    """Reads a spec's sections against their declarations, its base config and its set:,
    reporting each error at its line; `build` expands a sweep. The tune spec extends it."""

    def __init__(self, data, lines: LineTable, root: Path, stem: str, path: Path | None):
        self.data, self.lines, self.root, self.stem, self.path = data, lines, root, stem, path
        self.seen: dict[str, tuple] = {}  # swept key -> spec path tuple where it was swept

    def err(self, path, message) -> ConfigError:
        return self.lines.error(tuple(path), message)

    def located(self, err: ConfigError) -> ConfigError:
        """A declaration's error about a spec key (`contact.size: ...`) at that key's line."""
        return self.err(_where(err.path), str(err))

    def section(self, section: Section, raw) -> dict:
        try:
            return validate_section(section, raw, section.name).to_dict()
        except ConfigError as err:
            raise self.located(err) from None

    def setting(self, param: Param):
        try:
            return check_value(param, (self.data or {}).get(param.name, param.default),
                               param.name)
        except ConfigError as err:
            raise self.located(err) from None

    def build(self) -> Sweep:
        data = self.data
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise self.err((), "a sweep spec is a mapping with base, set, grid, zip, random, "
                                "repeats, metrics, objective")
        try:
            check_keys(data, TOP_KEYS, "", what="sweep key")
        except ConfigError as err:
            raise self.located(err) from None
        name = data.get("name", self.stem)
        if not isinstance(name, str) or not name.strip() or folder_safe(name) != name.strip():
            raise self.err(("name",), f"name: {name!r} is not a plain folder name "
                                      "(letters, digits, . _ - , = +)")
        base_raw, base_path, base_dir = self._base()
        grid = self._grid()
        zipped = self._zip()
        random_rows = self._random()
        repeats = self._repeats()
        metrics = self._metrics()
        objective = self._objective()
        if objective["metric"] not in metrics:
            metrics.append(objective["metric"])
        out_raw = base_raw.get("output")
        if isinstance(out_raw, dict) and "look" not in out_raw \
                and not any(m in LOOK_METRICS for m in metrics):
            out_raw["look"] = False  # a frame's look metrics cost more than its LED stage
        previews = self.setting(PREVIEWS)
        contact = self.section(CONTACT, data.get("contact"))
        batch_size = self.setting(BATCH_SIZE)

        # Each value alone on the base: a bad value is reported at its own line.
        for key, values, where in self._all_values(grid, zipped, random_rows, repeats):
            for i, v in enumerate(values):
                self._config(base_raw, {key: v}, base_dir, where + (i,), where, key)

        planned = math.prod([len(v) for _, v, _ in grid] + [len(zipped[1]) or 1,
                             len(random_rows[1]) or 1, len(repeats) or 1])
        if planned > MAX_RUNS:
            raise self.err((), f"the spec expands to {planned} runs, more than a sweep plans "
                               f"(at most {MAX_RUNS}): split it")
        keys, axes, combos = combinations(grid, zipped, random_rows, repeats)
        wheres = [self.seen[k] for k in keys]  # where in the spec each key is swept
        runs, dupes = plan_runs(keys, combos, lambda params: self._run_config(
            base_raw, params, base_dir, keys, wheres))
        archs = {r.config.sim.arch for r in runs}
        if len(archs) > 1:
            raise self.err(wheres[keys.index("sim.arch")] if "sim.arch" in keys else (),
                           f"sim.arch: a sweep runs on one arch, got {', '.join(sorted(archs))}")
        ids = collections.Counter(r.run_id for r in runs)
        dup = next((i for i, n in ids.items() if n > 1), None)
        if dup is not None:  # equal labels and equal 8-digit hash prefixes: next to never
            raise self.err((), f"two runs would share the folder {dup}; change a value")
        for r in runs:  # names carry the run id (metrics.json "config", ledmap.json "n")
            r.config = Config(r.config.to_dict(), name=r.run_id, base_dir=base_dir)
        notes = []
        if dupes:
            notes.append(f"{dupes} generated runs had the config of an earlier run and were "
                         "dropped")
        if repeats and not any(x.jitter > 0 for r in runs
                               for x in (*r.config.scene.blocks, *r.config.scene.fills)):
            notes.append("repeats set scene.seed, which only moves particles with a jitter > 0 "
                         "(scene.blocks[].jitter, scene.fills[].jitter): these runs will be "
                         "identical")
        return Sweep(name=name.strip(), path=self.path, base=base_path, swept=keys, runs=runs,
                     metrics=metrics, objective=objective, previews=previews, contact=contact,
                     batch_size=batch_size, axes=axes, duplicates=dupes, notes=notes)

    # -- sections of the spec -----------------------------------------------------------------

    def _base(self):
        data = self.data or {}
        base = data.get("base")
        if base is None:
            raw, base_path, base_dir = {}, None, self.root
        else:
            if not isinstance(base, str) or not base:
                raise self.err(("base",), f"base: {base!r} is not a config file path")
            p = Path(base)
            base_path = p if p.is_absolute() else self.root / p
            try:
                raw = read_yaml(base_path)
            except ConfigError as err:
                raise self.err(("base",), f"base: {err}") from None
            base_dir = base_path.parent
        raw = copy.deepcopy(raw)
        sets = data.get("set") or {}
        if not isinstance(sets, dict):
            raise self.err(("set",), "set: expected a mapping of key path -> value")
        for key, value in sets.items():
            k = normalise_key(key)
            self._set(raw, k, value, ("set", key), "set")
        raw.setdefault("output", {})
        if isinstance(raw["output"], dict):
            raw["output"]["dir"] = ""  # the sweep chooses run folders; not part of the identity
        try:
            Config(raw, base_dir=base_dir)
        except ConfigError as err:
            epath = _error_key(err)
            for key in sets:
                if epath is not None and _related(normalise_key(key), epath):
                    rest = _detail_about(err, normalise_key(key))
                    raise self.err(("set", key), f"set.{key}: {rest or err}") from None
            raise self.err(("base",) if base is not None else (),
                           f"base{' ' + str(base) if base else ''}: {err}") from None
        return raw, base_path, base_dir

    def _set(self, raw, key, value, where, section):
        try:
            resolve(SECTIONS, key, raw).set(value)
        except ConfigError as err:
            raise self.err(where, f"{section}.{err}") from None

    def _declaration(self, key, where, section) -> Param | None:
        """What `key` ends on (None: a whole list entry); an unknown key is an error here."""
        try:
            return resolve(SECTIONS, key).param
        except ConfigError as err:
            raise self.err(where, f"{section}.{err}") from None

    def _sweep_key(self, key, where) -> str:
        k = normalise_key(key)
        if k in self.seen:
            other = self.lines.of(self.seen[k])
            raise self.err(where, f"{'.'.join(map(str, where))}: {k} is already swept"
                                  f"{f' at line {other}' if other else ''}; sweep a key once")
        self.seen[k] = where
        sets = (self.data or {}).get("set") or {}
        if isinstance(sets, dict) and k in {normalise_key(s) for s in sets}:
            raise self.err(where, f"{'.'.join(map(str, where))}: {k} is also under set:; "
                                  "give it in one place")
        return k

    def _list(self, value, where, what="a non-empty list of values"):
        if not isinstance(value, list) or not value:
            raise self.err(where, f"{'.'.join(map(str, where))}: expected {what}, "
                                  f"got {value!r}")
        return value

    def _grid(self):
        grid = (self.data or {}).get("grid")
        if grid is None:
            return []
        if not isinstance(grid, dict) or not grid:
            raise self.err(("grid",), "grid: expected a mapping of key path -> list of values")
        out = []
        for key, values in grid.items():
            k = self._sweep_key(key, ("grid", key))
            out.append((k, self._list(values, ("grid", key)), ("grid", key)))
        return out

    def _zip(self):
        z = (self.data or {}).get("zip")
        if z is None:
            return [], []
        if not isinstance(z, dict) or not z:
            raise self.err(("zip",), "zip: expected a mapping of key path -> list of values")
        keys, cols, first = [], [], None
        for key, values in z.items():
            k = self._sweep_key(key, ("zip", key))
            vals = self._list(values, ("zip", key))
            if first is None:
                first = (key, len(vals))
            elif len(vals) != first[1]:
                raise self.err(("zip", key), f"zip.{key}: {len(vals)} values, but "
                                             f"zip.{first[0]} has {first[1]}: zip lists walk "
                                             "together and need equal lengths")
            keys.append(k)
            cols.append(vals)
        return keys, [tuple(row) for row in zip(*cols, strict=True)]

    def _random(self):
        r = (self.data or {}).get("random")
        if r is None:
            return [], []
        r = self.section(RANDOM, r)
        n, seed, params = r["n"], r["seed"], r["params"]
        if n > MAX_RUNS:
            raise self.err(("random", "n"), f"random.n: {n} is more runs than a sweep plans "
                                            f"(at most {MAX_RUNS})")
        if not params:
            raise self.err(("random", "params"),
                           "random.params: expected a mapping of key path -> {range: [lo, hi]} "
                           "| {log_range: [lo, hi]} | {choices: [...]}")
        samplers = []
        for key, spec in params.items():
            where = ("random", "params", key)
            k = self._sweep_key(key, where)
            samplers.append((k, *self._sampler(k, key, spec, where)))
        rng = np.random.default_rng(seed)
        rows = []
        for _ in range(n):
            rows.append(tuple(draw(rng) for _, draw, _ in samplers))
        return [k for k, _, _ in samplers], rows

    def _sampler(self, k, key, spec, where):
        label = f"random.params.{key}"
        if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in SAMPLERS:
            bad = next(iter(spec)) if isinstance(spec, dict) and spec else None
            hint = did_you_mean(str(bad), SAMPLERS) if bad is not None else ""
            raise self.err(where, f"{label}: expected one of {{range: [lo, hi]}}, "
                                  f"{{log_range: [lo, hi]}}, {{choices: [...]}}{hint}")
        kind, arg = next(iter(spec.items()))
        sub = where + (kind,)
        p = self._declaration(k, where, "random.params")
        if kind == "choices":
            values = self._list(arg, sub)
            return (lambda rng, v=values: copy.deepcopy(v[int(rng.integers(len(v)))])), values
        if p is None or p.kind not in ("float", "int"):
            what = f"{k} is {p.allowed()}" if p is not None else f"{k} is a whole list entry"
            raise self.err(sub, f"{label}.{kind}: {what}; a range needs a number parameter "
                                "(float or int): use choices")
        ok = (isinstance(arg, list) and len(arg) == 2
              and all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in arg))
        if not ok:
            raise self.err(sub, f"{label}.{kind}: expected [lo, hi] numbers, got {arg!r}")
        lo, hi = arg
        if p.kind == "int" and (float(lo) != int(lo) or float(hi) != int(hi)):
            raise self.err(sub, f"{label}.{kind}: {k} is an integer parameter; give integer "
                                f"bounds, got {arg!r}")
        if not lo < hi:
            raise self.err(sub, f"{label}.{kind}: lo {lo} must be below hi {hi}")
        if kind == "log_range" and lo <= 0:
            raise self.err(sub, f"{label}.log_range: lo {lo} must be > 0 (use range)")
        if p.kind == "int":
            lo, hi = int(lo), int(hi)
            if kind == "range":
                return (lambda rng: int(rng.integers(lo, hi, endpoint=True))), [lo, hi]
            return (lambda rng: int(min(hi, math.floor(math.exp(
                rng.uniform(math.log(lo), math.log(hi + 1))))))), [lo, hi]
        lo, hi = float(lo), float(hi)
        if kind == "range":
            return (lambda rng: _round6(rng.uniform(lo, hi))), [lo, hi]
        return (lambda rng: _round6(math.exp(rng.uniform(math.log(lo), math.log(hi))))), [lo, hi]

    def _repeats(self):
        rep = (self.data or {}).get("repeats")
        if rep is None:
            return []
        if isinstance(rep, bool):
            raise self.err(("repeats",), f"repeats: {rep!r} is not a count or a list of seeds")
        if isinstance(rep, int):
            if rep < 1:
                raise self.err(("repeats",), f"repeats: {rep} is not a count >= 1")
            if rep > MAX_RUNS:
                raise self.err(("repeats",), f"repeats: {rep} is more runs than a sweep plans "
                                             f"(at most {MAX_RUNS})")
            seeds = list(range(rep))
        else:
            seeds = self._list(rep, ("repeats",), "a count or a list of seeds")
            for i, s in enumerate(seeds):
                if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                    raise self.err(("repeats", i), f"repeats[{i}]: {s!r} is not a seed "
                                                   "(an integer >= 0)")
            if len(set(seeds)) != len(seeds):
                raise self.err(("repeats",), f"repeats: seeds {seeds} repeat themselves")
        self._sweep_key(SEED_KEY, ("repeats",))
        return seeds

    def _metrics(self):
        m = (self.data or {}).get("metrics")
        if m is None:
            return list(DEFAULT_METRICS)
        m = self._list(m, ("metrics",), "a list of summary metric names")
        for i, name in enumerate(m):
            if name not in KNOWN_METRICS:
                raise self.err(("metrics", i), f"metrics[{i}]: unknown metric {name!r}"
                                               f"{did_you_mean(str(name), KNOWN_METRICS)}; "
                                               f"known: {', '.join(KNOWN_METRICS)}")
        return list(dict.fromkeys(m))

    def _objective(self):
        o = (self.data or {}).get("objective")
        if isinstance(o, str):  # the short form: just the metric
            o = {"metric": o}
        return self.section(OBJECTIVE, o)

    # -- runs ---------------------------------------------------------------------------------

    def _all_values(self, grid, zipped, random_rows, repeats):
        for k, values, where in grid:
            yield k, values, where
        zkeys, zrows = zipped
        for j, k in enumerate(zkeys):
            yield k, [row[j] for row in zrows], ("zip", self._raw_key("zip", k))
        rkeys, rrows = random_rows
        for j, k in enumerate(rkeys):
            yield k, [row[j] for row in rrows], ("random", "params", self._raw_key("random", k))
        if repeats:
            yield SEED_KEY, repeats, ("repeats",)

    def _raw_key(self, section, k):
        where = self.seen.get(k)
        return where[-1] if where else k

    def _config(self, base_raw, params, base_dir, where_value, where_key, key):
        raw = copy.deepcopy(base_raw)
        spec_key = ".".join(map(str, where_key))
        if where_key[0] == "random":  # sampled values have no line of their own
            where_value = where_key
        prefix = {"grid": "grid", "zip": "zip", "random": "random.params"}.get(where_key[0])
        for k, v in params.items():
            if prefix is None:
                resolve(SECTIONS, k, raw).set(copy.deepcopy(v))
            else:
                self._set(raw, k, copy.deepcopy(v), where_key, prefix)
        try:
            return Config(raw, base_dir=base_dir)
        except ConfigError as err:
            rest = _detail_about(err, key)
            if rest is None:
                # A path inside the value, e.g. scene.blocks.0.count[1] or a rule between params
                raise self.err(where_value, f"{spec_key}: {format_value(params[key])}: "
                                            f"{err}") from None
            raise self.err(where_value, f"{spec_key}: {rest}") from None

    def _run_config(self, base_raw, params, base_dir, keys, wheres):
        raw = copy.deepcopy(base_raw)
        for k, v in params.items():
            resolve(SECTIONS, k, raw).set(copy.deepcopy(v))  # each key was checked alone already
        try:
            cfg = Config(raw, base_dir=base_dir)
        except ConfigError as err:
            epath = _error_key(err)
            where = next((w for k, w in zip(keys, wheres, strict=True)
                          if epath is not None and _related(k, epath)),
                         wheres[0] if wheres else ())
            run = ", ".join(f"{k}={format_value(v)}" for k, v in params.items())
            raise self.err(where, f"run ({run}): {err}") from None
        # Normalise values to their declared types, so 3 and 3.0 give one config and one hash.
        for k in params:
            p = resolve(SECTIONS, k).param
            if p is not None and p.kind != "records":
                try:
                    params[k] = check_value(p, params[k], k)
                except ConfigError:
                    pass
        return cfg
