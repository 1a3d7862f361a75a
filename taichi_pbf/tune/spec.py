"""Tune specs: a base config, the parameters to search with their ranges, the objectives and the
constraints (docs/tune.md). Read with the sweep spec's reader, so an error is one line naming the
file, the line and the spec key, and every range is checked against the parameter's declaration
(its kind and allowed values) before a trial starts. No Taichi, no Optuna here.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..config import SECTIONS, Config
from ..errors import ConfigError
from ..inputs import LineTable, read_yaml_lines
from ..look import REGIMES
from ..metrics import SUMMARY_METRICS, TEXT_METRICS
from ..params import Param, Section, check_value, did_you_mean, resolve, validate_section
from ..resources import MAX_RUNS
from ..scene import realisation
from ..sweep.expand import folder_safe
from ..sweep.spec import CONTACT, SpecBuilder

TOP_KEYS = ("name", "base", "set", "params", "objectives", "constraints", "realisations",
            "sampler", "seed", "trials", "batch_size", "front", "contact", "check")
# What a trial measures: a run's summary (look metrics included) and the firmware's frame cost.
FIRMWARE_METRICS = ("frame_ms", "frame_ms_mean")  # worst / mean ms a frame on `board`
NUMERIC_METRICS = tuple(m for m in SUMMARY_METRICS if m not in TEXT_METRICS) + FIRMWARE_METRICS
METRICS = NUMERIC_METRICS + TEXT_METRICS
SAMPLERS = ("auto", "tpe", "nsga2")
STATS = ("mean", "median", "worst")  # an objective over a trial's realisations
DEFAULT_BOARD = "blackpill-f401"

OBJECTIVE = Section("objective", "One objective of the search.", (
    Param("metric", "choice", "splash_rate", "A numeric metric of the trial",
          choices=NUMERIC_METRICS, required=True),
    Param("goal", "choice", "min", "min: lower is better, max: higher is better",
          choices=("min", "max"), required=True),
    Param("board", "str", DEFAULT_BOARD, "For frame_ms / frame_ms_mean: the board"),
    Param("stat", "choice", "mean", "The objective over the trial's realisations: their mean, "
          "median, or worst (the least for max, the greatest for min)", choices=STATS),
))
CONSTRAINT = Section("constraint", "A trial is feasible when every constraint holds.", (
    Param("metric", "choice", "regime", "The metric constrained", choices=METRICS,
          required=True),
    Param("min", "float", None, "Feasible when the metric is at least this", nullable=True),
    Param("max", "float", None, "Feasible when the metric is at most this", nullable=True),
    Param("equals", "choice", None, "For regime: the regime required", choices=REGIMES,
          nullable=True),
    Param("board", "str", DEFAULT_BOARD, "For frame_ms / frame_ms_mean: the board"),
    Param("quantile", "float", 1.0, "Feasible when the constraint holds in at least this "
          "share of the trial's realisations (rounded up to whole realisations; 1: in every "
          "one)", "", lo=0.01, hi=1.0),
    Param("margin_sd", "float", 0.0, "Also feasible only when the realisations' mean stays "
          "this many of their standard deviations inside the bound (mean + margin_sd sd <= "
          "max, mean - margin_sd sd >= min): a trial that holds in its own realisations by "
          "luck does not pass; 2.5 leaves about 1 fresh start in 160 outside a normal spread",
          "sd", lo=0.0, hi=10.0),
))
REALISATIONS = Section("realisations", "Every trial runs in `count` realisations, one batched "
                       "simulation: the config itself and count - 1 starts jittered with seeds "
                       "seed + 1 .. seed + count - 1, the same for every trial (common random "
                       "numbers: trials differ by their parameters, not by their dice).", (
    Param("count", "int", 4, "Realisations of every trial (1: the config alone)", "", lo=1,
          hi=64),
    Param("seed", "int", 0, "Realisation r > 0 starts from scene.seed = seed + r", "", lo=0),
    Param("jitter", "float", 1e-4, "How far realisations r > 0 move the starting particles: "
          "the scene's jitter, a fraction of the lattice spacing", "", lo=0.0, hi=0.5),
))
FRONT = Section("front", "What is kept of the best trials: run folders with previews.", (
    Param("count", "int", 8, "Most trials of the front run again with previews and written "
          "as best/*.yaml", "", lo=1, hi=64),
    Param("height", "int", 96, "render.height of the front's previews", "px", lo=16, hi=1024),
))
CHECK = Section("check", "The shown trials run again in realisations the search never saw "
                "(seeds from check.seed on): best.yaml is the best shown trial that holds its "
                "constraints in all of them.", (
    Param("replicas", "int", 4, "Fresh realisations of each shown trial (0: no check)", "",
          lo=0, hi=64),
    Param("seed", "int", 1000, "The check's realisation r starts from scene.seed = seed + r "
          "(r = 1 .. replicas): keep it clear of realisations.seed's", "", lo=0),
    Param("jitter", "float", 1e-4, "How far the check's realisations move the starting "
          "particles: the scene's jitter, a fraction of the lattice spacing", "", lo=0.0,
          hi=0.5),
))
SETTINGS = (
    Param("sampler", "choice", "auto", "auto: NSGA-II for several objectives, TPE for one",
          choices=SAMPLERS),
    Param("seed", "int", 0, "Seed of the sampler: the same seed gives the same trials", lo=0),
    Param("trials", "int", 64, "Trials in the study when the tune ends (--trials)", lo=1,
          hi=MAX_RUNS),
    Param("batch_size", "int", 64, "Trials asked at once and run as one batched simulation",
          lo=1, hi=1024),
)


@dataclass(frozen=True)
class Space:
    """One searched parameter: a key path, how it is drawn and its declared kind."""

    key: str
    how: str  # range, log_range, choices
    kind: str  # the declaration's kind: int, float, or another (choices only)
    lo: float | None = None
    hi: float | None = None
    values: tuple = ()


@dataclass
class TuneSpec:
    name: str
    path: Path | None
    base: Path | None
    base_raw: dict
    base_dir: Path
    space: list[Space]
    objectives: list[dict]  # {"metric", "goal", "board"}
    constraints: list[dict]  # {"metric", "min", "max", "equals", "board"}
    sampler: str
    seed: int
    trials: int
    batch_size: int
    front: dict
    contact: dict
    check: dict = field(default_factory=lambda: {"replicas": 4, "seed": 1000, "jitter": 1e-4})
    realisations: dict = field(default_factory=lambda: {"count": 4, "seed": 0, "jitter": 1e-4})
    raw: dict = field(default_factory=dict)  # the spec as read (tune.json keeps it)
    lines: LineTable | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def keys(self) -> list[str]:
        return [s.key for s in self.space]

    @property
    def sampler_name(self) -> str:
        if self.sampler != "auto":
            return self.sampler
        return "nsga2" if len(self.objectives) > 1 else "tpe"

    def config(self, values: dict, name: str = "trial") -> Config:
        """The full, validated config of a trial with `values` (key path -> value)."""
        raw = copy.deepcopy(self.base_raw)
        for k, v in values.items():
            resolve(SECTIONS, k, raw).set(copy.deepcopy(v))
        return Config(raw, name=name, base_dir=self.base_dir)

    def trial_configs(self, cfg: Config) -> list[Config]:
        """A trial's realisations: its config and count - 1 jittered starts (REALISATIONS)."""
        r = self.realisations
        return [realisation(cfg, k, r["jitter"], r["seed"]) for k in range(r["count"])]

    def seeds(self) -> list[int | None]:
        """The scene.seed of each realisation of a trial (None: the config's own start)."""
        r = self.realisations
        return [None] + [r["seed"] + k for k in range(1, r["count"])]

    def boards(self) -> list[str]:
        return sorted({x["board"] for x in self.objectives + self.constraints
                       if x["metric"] in FIRMWARE_METRICS})


def load_tune_spec(spec: str | Path | dict, *, base_dir: Path | None = None,
                   name: str | None = None) -> TuneSpec:
    """Read and check a tune spec (a YAML file, or a mapping). Raises ConfigError naming the
    spec line."""
    if isinstance(spec, dict):
        data, lines = copy.deepcopy(spec), LineTable(name or "tune", {})
        path, root, stem = None, Path(base_dir) if base_dir else Path.cwd(), name or "tune"
    else:
        path = Path(spec)
        data, lines = read_yaml_lines(path, "tune spec")  # lines of every key
        root, stem = path.parent, path.stem
    return _TuneBuilder(data, lines, root, stem, path).build()


class _TuneBuilder(SpecBuilder):
    """The sweep spec's builder (base + set, samplers checked against the declarations, errors
    at the spec line) with the tune spec's own sections."""

    def build(self) -> TuneSpec:
        data = self.data
        if not isinstance(data, dict):
            raise self.err((), "a tune spec is a mapping with base, set, params, objectives, "
                                "constraints")
        for key in data:
            if key not in TOP_KEYS:
                raise self.err((key,), f"{key}: unknown tune key"
                                       f"{did_you_mean(str(key), TOP_KEYS)}; allowed: "
                                       f"{', '.join(TOP_KEYS)}")
        name = data.get("name", self.stem)
        if not isinstance(name, str) or folder_safe(name) != name.strip():
            raise self.err(("name",), f"name: {name!r} is not a plain folder name "
                                      "(letters, digits, . _ - , = +)")
        base_raw, base_path, base_dir = self._base()
        space = self._space(base_raw, base_dir)
        objectives = self._records("objectives", OBJECTIVE, required=True)
        constraints = self._records("constraints", CONSTRAINT, required=False)
        for i, c in enumerate(constraints):
            self._check_constraint(i, c)
        for what, items in (("objectives", objectives), ("constraints", constraints)):
            for i, x in enumerate(items):
                if x["metric"] in FIRMWARE_METRICS:
                    self._check_board(what, i, x["board"])
        seen = {}
        for i, o in enumerate(objectives):
            key = (o["metric"], o["board"] if o["metric"] in FIRMWARE_METRICS else "")
            if key in seen:
                raise self.err(("objectives", i), f"objectives[{i}]: {o['metric']} is already "
                                                  f"objectives[{seen[key]}]")
            seen[key] = i
        settings = {p.name: self.setting(p) for p in SETTINGS}
        front = self.section(FRONT, data.get("front"))
        contact = self.section(CONTACT, data.get("contact"))
        check = self.section(CHECK, data.get("check"))
        reals = self.section(REALISATIONS, data.get("realisations"))
        if check["replicas"] and reals["count"] > 1:
            lo, hi = reals["seed"] + 1, reals["seed"] + reals["count"] - 1
            c_lo, c_hi = check["seed"] + 1, check["seed"] + check["replicas"]
            if c_lo <= hi and c_hi >= lo:
                raise self.err(("check", "seed"), f"check.seed: {check['seed']} makes the "
                               f"check's seeds {c_lo}..{c_hi} overlap the trials' {lo}..{hi} "
                               "(realisations.seed): the check must see fresh starts")
        return TuneSpec(name=name.strip(), path=self.path, base=base_path, base_raw=base_raw,
                        base_dir=base_dir, space=space, objectives=objectives,
                        constraints=constraints, front=front, contact=contact, check=check,
                        realisations=reals, raw=copy.deepcopy(data), lines=self.lines,
                        **settings)

    def _records(self, key, section: Section, required: bool) -> list[dict]:
        items = (self.data or {}).get(key)
        if items is None and not required:
            return []
        if not isinstance(items, list) or not items:
            raise self.err((key,), f"{key}: expected a list of {{metric: ..., "
                                   f"{'goal' if section is OBJECTIVE else 'min/max/equals'}"
                                   f": ...}} mappings, got {items!r}")
        out = []
        for i, raw in enumerate(items):
            try:
                out.append(validate_section(section, raw, f"{key}[{i}]").to_dict())
            except ConfigError as err:
                where = (key, i) + ((err.path.rsplit(".", 1)[-1],)
                                    if err.path and "." in err.path else ())
                raise self.err(where, str(err)) from None
        return out

    def _check_constraint(self, i, c):
        where = ("constraints", i)
        label = f"constraints[{i}]"
        if c["metric"] in TEXT_METRICS:
            if c["equals"] is None or c["min"] is not None or c["max"] is not None:
                raise self.err(where, f"{label}: {c['metric']} is a word: give equals: one of "
                                      f"{', '.join(REGIMES)}")
            return
        if c["equals"] is not None:
            raise self.err(where, f"{label}.equals: only for regime; {c['metric']} takes min "
                                  "and/or max")
        if c["min"] is None and c["max"] is None:
            raise self.err(where, f"{label}: give min and/or max for {c['metric']}")
        if c["min"] is not None and c["max"] is not None and c["min"] > c["max"]:
            raise self.err(where, f"{label}: min {c['min']:g} is above max {c['max']:g}")

    def _check_board(self, what, i, board):
        from ..firmware.cost import BOARDS

        if board not in BOARDS:
            raise self.err((what, i, "board"), f"{what}[{i}].board: {board!r} is not a board"
                                               f"{did_you_mean(board, list(BOARDS))}; allowed: "
                                               f"{', '.join(BOARDS)}")

    def _space(self, base_raw, base_dir) -> list[Space]:
        params = (self.data or {}).get("params")
        if not isinstance(params, dict) or not params:
            raise self.err(("params",), "params: expected a mapping of key path -> "
                                        "{range: [lo, hi]} | {log_range: [lo, hi]} | "
                                        "{choices: [...]}")
        out = []
        for key, spec in params.items():
            where = ("params", key)
            k = self._sweep_key(key, where)
            try:  # the sweep's checks of random.params, worded for this spec
                _, bounds = self._sampler(k, key, spec, where)
            except ConfigError as err:
                raise ConfigError(str(err).replace("random.params.", "params.", 1)) from None
            how = next(iter(spec))
            p = self._declaration(k, where, "params")
            kind = p.kind if p is not None else "records"
            values = bounds if how == "choices" else [bounds[0], bounds[1]]
            # Every end of a range and every choice, alone on the base: a value that the
            # declaration or a rule between parameters refuses is named at its line.
            for v in values:
                if kind == "float" and how != "choices":
                    v = float(v)
                self._config(base_raw, {k: v}, base_dir, where + (how,), where, k)
            if how == "choices":
                out.append(Space(k, how, kind, values=tuple(copy.deepcopy(bounds))))
            else:
                lo, hi = bounds
                out.append(Space(k, how, kind, lo=lo, hi=hi))
        return out

    def _config(self, base_raw, params, base_dir, where_value, where_key, key):
        try:
            return super()._config(base_raw, params, base_dir, where_value, where_key, key)
        except ConfigError as err:  # the sweep words it "grid.<key>"; here it is params
            raise ConfigError(str(err).replace("random.params.", "params.", 1)) from None


def check_value_of(space: Space, value):
    """A sampled value normalised to the declared kind (Optuna returns floats for int ranges
    only when asked wrongly; choices come back as stored)."""
    if space.how == "choices":
        return value
    p = resolve(SECTIONS, space.key).param
    return check_value(p, int(round(value)) if space.kind == "int" else float(value),
                       space.key)


def finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


# --- what a trial stored means ------------------------------------------------------------------

# A trial's user attributes: its measured metrics, and its constraint values (<= 0: holds).
METRICS_KEY, CONSTRAINTS_KEY = "metrics", "constraints"
# Each realisation's figures ({r, seed, status, error, objectives, constraints, summary}); why a
# trial was pruned; the earlier trial whose parameters (and so figures) a trial repeats.
REALISATIONS_KEY, PRUNED_KEY, DUPLICATE_KEY = "realisations", "pruned", "duplicate_of"


def trial_values(spec: TuneSpec, params: dict) -> dict:
    """Optuna's stored parameters -> config values (choices that are not scalars are stored
    as their index)."""
    out = {}
    for s in spec.space:
        v = params[s.key]
        if s.how == "choices" and not all(x is None or isinstance(x, (bool, int, float, str))
                                          for x in s.values):
            v = s.values[int(v)]
        out[s.key] = v
    return out


def metric_value(metrics: dict, metric: str, board: str | None = None):
    if metric in FIRMWARE_METRICS:
        return (metrics.get("firmware") or {}).get(board, {}).get(metric)
    return metrics.get(metric)


def best_config(spec: TuneSpec, t) -> Config:
    """The full config of a stored trial `t`."""
    cfg = spec.config(trial_values(spec, t.params), name=f"trial-{t.number:04d}")
    return cfg


def objective_name(o: dict) -> str:
    """An objective or constraint as the report names it: `frame_ms@blackpill-f401`."""
    return o["metric"] + (f"@{o['board']}" if o["metric"] in FIRMWARE_METRICS else "")
