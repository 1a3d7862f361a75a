"""`run_tune`: an Optuna study over a tune spec, trials asked a batch at a time and run as one
batched Simulation, stored in SQLite (or any SQLAlchemy URL) so that a killed tune resumes.

Reproducibility: the sampler is made afresh for every batch, seeded from the spec's seed and the
number of trials already in the study; everything else a sampler knows (NSGA-II's generations
and parents, TPE's history) is in the storage. So a tune killed and resumed asks exactly the
trials an unkilled one would, and the trials it had asked but not finished (RUNNING, owned by a
process that is gone) are run again with their own parameters rather than asked anew.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import runtime
from ..atomic import write_json
from ..config import Config
from ..errors import ConfigError
from ..outputs import as_path, claim
from ..progress import Progress
from .spec import (
    CONSTRAINTS_KEY,
    DUPLICATE_KEY,
    METRICS_KEY,
    PRUNED_KEY,
    REALISATIONS_KEY,
    TuneSpec,
    best_config,
    finite,
    load_tune_spec,
    metric_value,
    objective_name,
    realisation,
    trial_values,
)

EXECUTORS = ("local", "processes", "dask")
OWNER_KEY = "owner"  # which tune process asked a trial (user attribute)
SYSTEM_CONSTRAINTS = "constraints"  # Optuna's own key (optuna.study._constrained_optimization)
_lock = threading.Lock()
_LIVE: set[str] = set()  # tokens of the tunes running in this process


# --- evaluating trials (any process) ---------------------------------------------------------

PRUNE_EVERY = 10  # frames between the pruner's looks at the bounds (a failure: every frame)


def evaluate(cfgs: list[Config], varying: tuple[str, ...] = (), trials=None,
             prune=None) -> list[dict]:
    """Simulate the configs (one batched Simulation per group of equal dt, fps and frames) and
    measure each through the run's own frame loop and `Record` (run.record_frames), writing
    nothing: one outcome per config, {status (done, failed, pruned), error, summary, clock}.
    The summary is a run's metrics.json summary, look metrics included, so a trial re-run
    with previews gives the same figures. `varying`: the searched keys, never compiled into
    the kernels (Simulation), so that no batch recompiles. `trials`: lists of indices of
    `cfgs` that are one trial's realisations (default: each config alone); `prune`: the
    rules (`prune_rules`) by which a trial is stopped as soon as one of its realisations
    (more than a rule allows) cannot meet a constraint, or fails."""
    from ..run import Record, batch_key, led_stage, record_frames
    from ..solver import Simulation

    out: list[dict | None] = [None] * len(cfgs)
    trial_of = {}
    for t, ks in enumerate(trials if trials is not None else [[k] for k in range(len(cfgs))]):
        for k in ks:
            trial_of[k] = t
    groups: dict = {}
    for k, c in enumerate(cfgs):
        groups.setdefault(batch_key(c), []).append(k)
    for members in groups.values():
        group = [cfgs[k] for k in members]
        t0 = time.perf_counter()
        clock = {"setup": 0.0, "simulate": 0.0, "readback": 0.0, "leds": 0.0, "look": 0.0,
                 "render": 0.0, "summary": 0.0}
        try:
            sim = Simulation(group, varying=varying)
        except Exception as err:  # noqa: BLE001 - a trial that cannot start fails alone
            for k in members:
                out[k] = _failed(f"{type(err).__name__}: {err}")
            continue
        records = [Record(c, led_stage(c), None, previews=False, look=True) for c in group]
        clock["setup"] = time.perf_counter() - t0
        hook = (_pruner(prune, [trial_of[k] for k in members], group[0].output.frames)
                if prune is not None else None)
        record_frames(group, sim, records, clock, each_frame=hook)
        t = time.perf_counter()
        for b, k in enumerate(members):
            rec = records[b]
            if rec.error:
                out[k] = _failed(rec.error)
            elif rec.stopped:
                out[k] = {"status": "pruned", "error": rec.stopped, "summary": {},
                          "violation": getattr(hook, "violations", {}).get(b),
                          "worker": _worker()}
            else:
                out[k] = {"status": "done", "error": None,
                          "summary": _plain(rec.summary(sim, clock)), "worker": _worker()}
        clock["summary"] = time.perf_counter() - t
        wall = time.perf_counter() - t0
        for k in members:
            out[k]["clock"] = {key: v / len(members) for key, v in clock.items()} | {
                "total": wall / len(members), "batch": len(members)}
    return out


def prune_rules(spec: TuneSpec) -> list[dict]:
    """The constraints a running trial can be found to break for sure (look.LookMeter.bounds:
    means of frames, the density ratio and detached share; the regime liquid), each with how
    many of a trial's realisations may break it (constraint.quantile)."""
    from ..look import MEAN_OF_FRAMES

    k = spec.realisations["count"]
    out = []
    for c in spec.constraints:
        bounded = c["metric"] in MEAN_OF_FRAMES or c["metric"] in ("density_ratio",
                                                                   "detached_share")
        if not (bounded or (c["metric"] == "regime" and c["equals"] == "liquid")):
            continue
        out.append({"name": objective_name(c), "metric": c["metric"], "min": c["min"],
                    "max": c["max"], "equals": c["equals"],
                    "allowed": k - needed(c["quantile"], k)})
    return out


def needed(quantile: float, k: int) -> int:
    """Realisations of k in which a constraint of `quantile` must hold (at least one)."""
    return max(1, math.ceil(quantile * k - 1e-9))


def _surely_broken(rule: dict, bounds: dict) -> float:
    """How far `rule`'s constraint is broken for sure, by the bounds (> 0), else 0: the
    least violation the realisation can still end with (1 for a regime, as constraint_values
    counts it)."""
    from ..look import surely_not

    if rule["equals"] is not None:
        return 1.0 if surely_not(rule["equals"], bounds) else 0.0
    b = bounds.get(rule["metric"])
    if b is None:
        return 0.0
    over = [b[0] - rule["max"] if rule["max"] is not None else 0.0,
            rule["min"] - b[1] if rule["min"] is not None else 0.0]
    return max(0.0, *over)


def _pruner(rules: list[dict], trial_ids: list[int], n_frames: int):
    """record_frames' each_frame hook: stop every realisation of a trial once one of them has
    failed, or once more of them than a rule allows cannot meet its constraint whatever
    their remaining frames hold."""
    by_trial: dict = {}
    for b, t in enumerate(trial_ids):
        by_trial.setdefault(t, []).append(b)
    metrics = {r["metric"] for r in rules}
    violations: dict = {}  # b -> (constraint, least violation) of a realisation found broken

    def hook(f, records):
        look = (f + 1) % PRUNE_EVERY == 0 and f + 1 < n_frames
        left = n_frames - f - 1
        for bs in by_trial.values():
            if any(records[b].stopped for b in bs):
                continue
            failed = [r for r, b in enumerate(bs) if records[b].error]
            if failed:
                for b in bs:
                    records[b].stop(f"stopped at frame {f}: realisation {failed[0]} failed")
                continue
            if not look or not rules:
                continue
            bounds = [records[b].look.bounds(left, metrics) for b in bs]
            for rule in rules:
                amount = [_surely_broken(rule, bd) for bd in bounds]
                broken = [r for r, a in enumerate(amount) if a > 0]
                if len(broken) > rule["allowed"]:
                    why = (f"pruned at frame {f} of {n_frames}: {rule['name']} cannot hold in "
                           f"realisation{'s' if len(broken) > 1 else ''} "
                           f"{', '.join(map(str, broken))}")
                    for r, b in enumerate(bs):
                        records[b].stop(why)
                        if amount[r] > 0:
                            violations[b] = (rule["name"], amount[r])
                    break

    hook.violations = violations
    return hook


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _failed(message: str) -> dict:
    return {"status": "failed", "error": message, "summary": {}, "worker": _worker()}


def _plain(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def evaluate_payload(payload: dict) -> list[dict]:
    """Worker entry point (a spawned process or a Dask worker): configs as plain data."""
    with _lock:
        runtime.init(payload["arch"])
        cfgs = [Config(raw, name=name, base_dir=Path(base)) for raw, name, base in
                payload["runs"]]
        return evaluate(cfgs, tuple(payload["varying"]), payload.get("trials"),
                        payload.get("prune"))


def _payload(cfgs: list[Config], varying: tuple[str, ...], trials=None, prune=None) -> dict:
    return {"arch": cfgs[0].sim.arch, "varying": list(varying), "trials": trials,
            "prune": prune,
            "runs": [(c.to_dict(), c.name, str(Path(c.base_dir).resolve())) for c in cfgs]}


class _Local:
    name = "local"

    def __init__(self, arch):
        runtime.init(arch)

    def map(self, cfgs, varying=(), trials=None, prune=None):
        with _lock:
            return evaluate(cfgs, varying, trials, prune)

    def close(self):
        pass


def _init_worker(arch: str) -> None:
    runtime.init(arch)


class _Processes:
    name = "processes"

    def __init__(self, arch, workers):
        self.workers = workers or os.cpu_count() or 1
        self.pool = cf.ProcessPoolExecutor(max_workers=self.workers,
                                           mp_context=multiprocessing.get_context("spawn"),
                                           initializer=_init_worker, initargs=(arch,))

    def map(self, cfgs, varying=(), trials=None, prune=None):
        chunks = _chunks(cfgs, trials, self.workers)
        futures = [self.pool.submit(evaluate_payload, _payload([cfgs[k] for k in idx], varying,
                                                               tr, prune))
                   for idx, tr in chunks]
        return _joined(len(cfgs), chunks, [f.result() for f in futures])

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Dask:
    name = "dask"

    def __init__(self, arch, workers, scheduler):
        from ..sweep.execute import DASK_MISSING

        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError(DASK_MISSING) from None
        self.cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as err:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect to a Dask "
                                  f"scheduler there ({err})") from None
        else:
            self.cluster = LocalCluster(n_workers=workers or 2, processes=True,
                                        threads_per_worker=1, dashboard_address=None)
            self.client = Client(self.cluster)
        self.workers = workers or max(1, sum(self.client.nthreads().values()))

    def map(self, cfgs, varying=(), trials=None, prune=None):
        chunks = _chunks(cfgs, trials, self.workers)
        futures = [self.client.submit(evaluate_payload,
                                      _payload([cfgs[k] for k in idx], varying, tr, prune),
                                      pure=False, key=f"taichi-pbf-tune-{uuid.uuid4().hex}")
                   for idx, tr in chunks]
        return _joined(len(cfgs), chunks, [f.result() for f in futures])

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _chunks(cfgs, trials, n):
    """About n chunks of whole trials (a trial's realisations stay in one batch): per chunk,
    the indices of its configs and its trials re-indexed within it."""
    groups = trials if trials is not None else [[k] for k in range(len(cfgs))]
    size = max(1, math.ceil(len(groups) / n))
    out = []
    for i in range(0, len(groups), size):
        idx = [k for g in groups[i:i + size] for k in g]
        local = {k: j for j, k in enumerate(idx)}
        out.append((idx, [[local[k] for k in g] for g in groups[i:i + size]]))
    return out


def _joined(n, chunks, results):
    out = [None] * n
    for (idx, _), res in zip(chunks, results, strict=True):
        for k, o in zip(idx, res, strict=True):
            out[k] = o
    return out


def make_executor(name: str, arch: str, workers: int | None, scheduler: str | None):
    if name not in EXECUTORS:
        raise ConfigError(f"--executor: {name!r} is not one of {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ConfigError(f"--workers: {workers!r} is out of range: allowed is an integer >= 1")
    if scheduler and name != "dask":
        raise ConfigError(f"--scheduler: only for --executor dask (got --executor {name})")
    if name == "local":
        if workers is not None:
            raise ConfigError("--workers: only for --executor processes or dask")
        return _Local(arch)
    if name == "processes":
        return _Processes(arch, workers)
    return _Dask(arch, workers, scheduler)


# --- the study -------------------------------------------------------------------------------


def _optuna():
    try:
        import optuna
    except ImportError:
        raise ConfigError("tune needs Optuna: pip install optuna (or pip install "
                          "'taichi-pbf[tune]')") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def distributions(spec: TuneSpec) -> dict:
    d = _optuna().distributions
    out = {}
    for s in spec.space:
        if s.how == "choices":
            scalar = all(v is None or isinstance(v, (bool, int, float, str)) for v in s.values)
            out[s.key] = d.CategoricalDistribution(
                list(s.values) if scalar else list(range(len(s.values))))
        elif s.kind == "int":
            out[s.key] = d.IntDistribution(int(s.lo), int(s.hi), log=s.how == "log_range")
        else:
            out[s.key] = d.FloatDistribution(float(s.lo), float(s.hi), log=s.how == "log_range")
    return dict(sorted(out.items()))  # asked in one order, however the spec lists them


def constraint_values(spec: TuneSpec, metrics: dict) -> list[float]:
    """One value per constraint, <= 0 where it holds (Optuna's convention)."""
    out = []
    for c in spec.constraints:
        v = metric_value(metrics, c["metric"], c["board"])
        if c["equals"] is not None:
            out.append(0.0 if v == c["equals"] else 1.0)
            continue
        if not finite(v):
            out.append(1.0)
            continue
        worst = -math.inf
        if c["min"] is not None:
            worst = max(worst, c["min"] - v)
        if c["max"] is not None:
            worst = max(worst, v - c["max"])
        out.append(float(worst))
    return out


def firmware_costs(spec: TuneSpec, cfg: Config) -> dict:
    boards = spec.boards()
    if not boards:
        return {}
    from taichi_pbf.firmware.cost import frame_ms

    out = {}
    for b in boards:
        r = frame_ms(cfg, board=b)
        out[b] = {"frame_ms": r["worst_ms"], "frame_ms_mean": r["mean_ms"],
                  "budget_ms": r["budget_ms"], "clock_hz": r["clock_hz"]}
    return out


def make_sampler(spec: TuneSpec, done: int):
    """The sampler of the batch that starts when `done` trials are in the study."""
    optuna = _optuna()
    seed = (spec.seed * 1_000_003 + done) % (2**32)
    # Constraints reach the samplers as each trial's own (Trial.set_constraint, in _tell).
    if spec.sampler_name == "nsga2":
        return optuna.samplers.NSGAIISampler(population_size=spec.batch_size, seed=seed)
    return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                      n_startup_trials=min(spec.batch_size, 16))


def open_study(spec: TuneSpec, storage: str):
    optuna = _optuna()
    directions = ["maximize" if o["goal"] == "max" else "minimize" for o in spec.objectives]
    try:
        study = optuna.create_study(study_name=spec.name, storage=_storage(storage),
                                    directions=directions, load_if_exists=True)
    except Exception as err:  # noqa: BLE001 - a bad URL, a missing driver: one line
        raise ConfigError(f"--storage {storage}: cannot open the study there "
                          f"({type(err).__name__}: {str(err).splitlines()[0]})") from None
    if list(study.directions) != [getattr(optuna.study.StudyDirection, d.upper())
                                  for d in directions]:
        raise ConfigError(f"--storage {storage}: study {spec.name!r} there has other "
                          "objectives; give another --out or --storage")
    stored = study.user_attrs.get("space")
    mine = {k: repr(v) for k, v in distributions(spec).items()}
    if stored is None:
        study.set_user_attr("space", mine)
    elif stored != mine:
        raise ConfigError(f"--storage {storage}: study {spec.name!r} there searched other "
                          "parameters or ranges; give another --out or --storage")
    # What a trial's figures mean: its realisations (common to every trial) and statistics.
    scored = {"realisations": dict(spec.realisations), "seeds": spec.seeds(),
              "objectives": [f"{objective_name(o)}: {o['stat']}" for o in spec.objectives],
              "constraints": [f"{objective_name(c)}: quantile {c['quantile']:g}"
                              for c in spec.constraints]}
    if study.user_attrs.get("scored") is None:
        study.set_user_attr("scored", scored)
    elif study.user_attrs["scored"] != scored:
        raise ConfigError(f"--storage {storage}: study {spec.name!r} there scored its trials "
                          "over other realisations or statistics; give another --out or "
                          "--storage")
    return study


def _storage(url: str):
    """The storage of `url`. SQLite gets a write-ahead log with NORMAL sync: a commit is then a
    write, not an fsync (4x faster asks; still safe when the process is killed)."""
    optuna = _optuna()
    if not url.startswith("sqlite:"):
        return url
    from sqlalchemy import event

    storage = optuna.storages.RDBStorage(url)

    def pragmas(conn, _record):
        cur = conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    event.listen(storage.engine, "connect", pragmas)
    storage.engine.dispose()  # connections made from now on get the pragmas
    return storage


def _owner(token: str) -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{token}"


def _orphan(owner: str | None) -> bool:
    """A RUNNING trial whose tune is gone: asked on this machine by a process that ended (or
    by an earlier tune of this process). Trials of other machines are left to them."""
    if not owner:
        return True
    try:
        host, pid, token = owner.rsplit(":", 2)
        pid = int(pid)
    except ValueError:
        return True
    if host != socket.gethostname():
        return False
    if pid == os.getpid():
        return token not in _LIVE
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


@dataclass
class TuneResult:
    out: Path
    spec: TuneSpec
    storage: str
    executor: str
    trials: list  # FrozenTrial, by number
    ran: int  # trials evaluated by this call
    adopted: int  # unfinished trials of a killed tune, finished now
    timings: dict = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    front: list = field(default_factory=list)  # trial numbers on the front
    chosen: int | None = None
    checked: dict = field(default_factory=dict)  # trial number -> its check (report.py)

    def line(self) -> str:
        c = self.counts()
        text = (f"{c['total']} trials: {c['complete']} complete ({c['feasible']} feasible), "
                f"{c['pruned']} pruned, {c['fail']} failed; {self.ran} run now"
                + (f" ({self.adopted} unfinished ones of a stopped tune)" if self.adopted
                   else "")
                + f" in {self.timings.get('total', 0):.1f} s -> {self.out}")
        if self.chosen is not None:
            text += f"; chosen: trial {self.chosen} (best.yaml)"
        return text

    def counts(self) -> dict:
        states = [t.state.name for t in self.trials]
        feasible = sum(1 for t in self.trials if t.state.name == "COMPLETE"
                       and all(v <= 0 for v in t.user_attrs.get(CONSTRAINTS_KEY, [])))
        return {"total": len(states), "complete": states.count("COMPLETE"),
                "fail": states.count("FAIL"), "running": states.count("RUNNING"),
                "pruned": states.count("PRUNED"), "feasible": feasible}


def check_realisations(spec: TuneSpec, shown) -> dict:
    """Each shown trial in `check.replicas` fresh realisations (seeds check.seed + 1, ...,
    none of which the search saw), measured as trials are, in one batched simulation: per
    trial, each objective's values over the trial's own realisations and over the check's,
    the statistic of all of them, and in how many of the check's every constraint held.
    {} when check.replicas is 0."""
    reps = spec.check["replicas"]
    if reps < 1 or not shown:
        return {}
    cfgs, owner = [], []
    for t in shown:
        base = best_config(spec, t)
        for r in range(1, reps + 1):
            cfgs.append(realisation(base, r, spec.check["jitter"], spec.check["seed"]))
            owner.append(t.number)
    runtime.init(cfgs[0].sim.arch)
    outcomes = evaluate(cfgs, tuple(distributions(spec)))
    got: dict = {t.number: [] for t in shown}
    for n, cfg, o in zip(owner, cfgs, outcomes, strict=True):
        if o["status"] != "done":
            got[n].append(([None] * len(spec.objectives), ["failed: " + o["error"]], None))
            continue
        m = dict(o["summary"]) | {"firmware": firmware_costs(spec, cfg)}
        vals = [metric_value(m, x["metric"], x["board"]) for x in spec.objectives]
        held = constraint_values(spec, m)
        broke = [objective_name(c) for c, v in zip(spec.constraints, held, strict=True) if v > 0]
        got[n].append(([v if finite(v) else None for v in vals], broke, held))
    out = {}
    for t in shown:
        rows = got[t.number]
        own = [r.get("objectives") for r in t.user_attrs.get(REALISATIONS_KEY, [])]
        stats = []
        for i, o in enumerate(spec.objectives):
            mine = [x[i] if x else None for x in own]
            theirs = [v[i] for v, _, _ in rows]
            xs = [v for v in mine + theirs if v is not None]
            stats.append({"trial": mine, "values": theirs,
                          "all": statistic(xs, o) if xs else None,
                          "mean": float(np.mean(xs)) if xs else None,
                          "sd": float(np.std(xs, ddof=1)) if len(xs) > 1 else None})
        broke = sorted({b for _, bs, _ in rows for b in bs})
        # A margin (constraint.margin_sd) judged again over all the trial's realisations,
        # its own and the check's: twice as many draws estimate the spread better.
        own_c = [r.get("constraints") for r in t.user_attrs.get(REALISATIONS_KEY, [])]
        short = []
        for i, c in enumerate(spec.constraints):
            xs = [x[i] for x in own_c if x] + [h[i] for _, _, h in rows if h]
            if c["margin_sd"] > 0 and len(xs) > 1 and held_at(xs, 1.0, c["margin_sd"]) > 0:
                short.append(objective_name(c))
        out[t.number] = {"objectives": stats, "held": sum(not bs for _, bs, _ in rows),
                         "of": len(rows), "broken": broke, "margin_short": short,
                         "seeds": [spec.check["seed"] + r for r in range(1, reps + 1)]}
    return out


def statistic(values: list[float], objective: dict) -> float:
    """An objective's figure over realisations (objective.stat)."""
    xs = np.asarray(values, np.float64)
    if objective["stat"] == "median":
        return float(np.median(xs))
    if objective["stat"] == "worst":
        return float(xs.min() if objective["goal"] == "max" else xs.max())
    return float(xs.mean())


def held_at(values: list[float], quantile: float, margin_sd: float = 0.0) -> float:
    """A constraint's value over realisations (<= 0: holds): the n-th least of the
    realisations' values, n = needed(quantile, k), so it holds when it holds in n of them;
    with `margin_sd`, at least their mean + margin_sd standard deviations (a constraint's
    value is the metric's excess over its bound, so this is the margin on the metric)."""
    xs = sorted(values)
    held = float(xs[needed(quantile, len(xs)) - 1])
    if margin_sd > 0 and len(xs) > 1:
        held = max(held, float(np.mean(xs) + margin_sd * np.std(xs, ddof=1)))
    return held


def default_out(spec: TuneSpec) -> Path:
    return Path("runs") / spec.name


def run_tune(spec: TuneSpec | str | Path | dict, out: str | Path | None = None, *,
             trials: int | None = None, storage: str | None = None, executor: str = "local",
             workers: int | None = None, scheduler: str | None = None, progress: bool = True,
             report: bool = True, log=None) -> TuneResult:
    """Run (or resume) the study of `spec` until it holds `trials` trials (default: the
    spec's), then write the report (front, plots, contact sheet, best.yaml)."""
    t0 = time.perf_counter()
    spec = spec if isinstance(spec, TuneSpec) else load_tune_spec(spec)
    if trials is not None and (isinstance(trials, bool) or not isinstance(trials, int)
                               or trials < 1):
        raise ConfigError(f"--trials: {trials!r} is out of range: allowed is an integer >= 1")
    want = trials or spec.trials
    out = as_path(out) if out is not None else default_out(spec)
    arch = spec.config({s.key: _first(s) for s in spec.space}).sim.arch
    with claim([out]):
        storage = storage or f"sqlite:///{(out / 'study.db').resolve()}"
        study = open_study(spec, storage)
        write_json(out / SPEC_FILE, {"name": spec.name, "storage": storage,
                                     "base_dir": str(Path(spec.base_dir).resolve()),
                                     "spec": _absolute(spec)})
        token = uuid.uuid4().hex
        _LIVE.add(token)
        ex = make_executor(executor, arch, workers, scheduler)
        try:
            ran, adopted, timing = _loop(spec, study, ex, want, token, progress, log)
        finally:
            _LIVE.discard(token)
            ex.close()
        t_exec = time.perf_counter()
        result = TuneResult(out, spec, storage, executor, study.get_trials(deepcopy=False),
                            ran, adopted)
        result.timings = {"execute": round(t_exec - t0, 3), **timing}
        if report:
            from .report import write_report

            write_report(result, study, lambda shown: check_realisations(spec, shown))
        result.timings["total"] = round(time.perf_counter() - t0, 3)
        return result


def _first(s):
    return s.values[0] if s.how == "choices" else s.lo


SPEC_FILE = "tune.json"  # the spec as read, so `taichi-pbf tune report DIR` needs only DIR


def _absolute(spec: TuneSpec) -> dict:
    raw = dict(spec.raw)
    raw["name"] = spec.name
    if spec.base is not None:
        raw["base"] = str(Path(spec.base).resolve())
    return raw


def report_folder(out: str | Path, *, log=None) -> TuneResult:
    """`taichi-pbf tune report DIR`: the report of the tune in DIR written again from its
    study (front, plots, importances, history, the front's runs and contact sheet, the
    check, best.yaml, report.md), without running a trial."""
    import json

    out = as_path(out)
    meta_path = out / SPEC_FILE
    if not meta_path.is_file():
        raise ConfigError(f"tune report: {out} has no {SPEC_FILE} (not a tune folder, or a "
                          "tune from before it was written: run the tune again there)")
    meta = json.loads(meta_path.read_text())
    spec = load_tune_spec(meta["spec"], base_dir=Path(meta["base_dir"]), name=meta["name"])
    own = out / "study.db"
    if meta["storage"].startswith("sqlite:///") and meta["storage"].endswith("/study.db") \
            and own.is_file():  # the folder's own study, wherever the folder has been moved
        meta["storage"] = f"sqlite:///{own.resolve()}"
    optuna = _optuna()
    with claim([out]):
        try:
            study = optuna.load_study(study_name=spec.name, storage=_storage(meta["storage"]))
        except Exception as err:  # noqa: BLE001 - a moved or deleted study: one line
            raise ConfigError(f"tune report: cannot open study {spec.name!r} at "
                              f"{meta['storage']} ({type(err).__name__})") from None
        t0 = time.perf_counter()
        result = TuneResult(out, spec, meta["storage"], "local",
                            study.get_trials(deepcopy=False), 0, 0)
        from .report import write_report

        write_report(result, study, lambda shown: check_realisations(spec, shown))
        result.timings["total"] = round(time.perf_counter() - t0, 3)
    if log:
        log(result.line())
    return result


def _loop(spec, study, ex, want, token, progress, log):
    optuna = _optuna()
    dists = distributions(spec)
    owner = _owner(token)
    ran = adopted = 0
    timing = {"evaluate_s": 0.0, "ask_tell_s": 0.0, "batches": 0, "simulations": 0,
              "duplicates": 0, "not_run": 0}
    trials = study.get_trials(deepcopy=False)
    orphans = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING
               and _orphan(t.user_attrs.get(OWNER_KEY))]
    finished = sum(1 for t in trials if t.state.is_finished())
    if log:
        log(f"tune {spec.name}: {finished} trials finished earlier"
            + (f", {len(orphans)} unfinished to redo" if orphans else "")
            + f", {want} wanted, sampler {spec.sampler_name}, seed {spec.seed}, "
            f"{spec.realisations['count']} realisations a trial")
    bar = Progress(want, progress, "trials", skipped=finished)
    rules = prune_rules(spec)
    try:
        # A trial killed while it was being asked has only some of its parameters: it cannot
        # be run as asked, so it fails (the rest of its batch is asked anew).
        for t in [t for t in orphans if set(t.params) != set(dists)]:
            study._storage.set_trial_user_attr(t._trial_id, "error", "asked when a tune "
                                               "was stopped; not all parameters were stored")
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        orphans = [t for t in orphans if set(t.params) == set(dists)]
        pending = [(t.number, trial_values(spec, t.params)) for t in orphans]
        adopted = len(pending)
        for number, _ in pending:
            study._storage.set_trial_user_attr(study._storage.get_trial_id_from_study_id_trial_number(
                study._study_id, number), OWNER_KEY, owner)
        while True:
            if not pending:
                n_all = len(study.get_trials(deepcopy=False))
                room = want - n_all
                if room <= 0:
                    break
                t_ask = time.perf_counter()
                pending = _ask_batch(spec, study, dists, owner, n_all, min(spec.batch_size, room))
                timing["ask_tell_s"] += time.perf_counter() - t_ask
            _run_batch(spec, study, ex, dists, rules, pending, timing)
            timing["batches"] += 1
            ran += len(pending)
            pending = []
            bar.update(sum(1 for t in study.get_trials(deepcopy=False)
                           if t.state.is_finished()))
    finally:
        bar.close()
    timing["evaluate_s"] = round(timing["evaluate_s"], 3)
    timing["ask_tell_s"] = round(timing["ask_tell_s"], 3)
    timing["trials_per_s"] = round(ran / timing["evaluate_s"], 2) if timing["evaluate_s"] else None
    return ran, adopted, timing


def _params_key(values: dict) -> str:
    return repr(sorted(values.items()))


def _run_batch(spec, study, ex, dists, rules, pending, timing):
    """One batch of asked trials: those whose parameters an earlier trial (or one of this
    batch) already has are not run again but take its figures; those that break a
    constraint known before running (the firmware's frame cost) are pruned unrun; the rest
    run with all their realisations as one batched simulation, under the pruner."""
    t_eval = time.perf_counter()
    earlier = {}
    for t in study.get_trials(deepcopy=False):
        if t.state.is_finished() and REALISATIONS_KEY in t.user_attrs \
                and set(t.params) == set(dists):
            earlier.setdefault(_params_key(trial_values(spec, t.params)), t.number)
    runs, copies, unrun, first = [], [], [], {}
    for number, values in pending:
        key = _params_key(values)
        if key in earlier or key in first:
            copies.append((number, earlier.get(key, first.get(key))))
            continue
        cfg = spec.config(values, name=f"trial-{number:04d}")
        fw = firmware_costs(spec, cfg)
        broken = _broken_before_running(spec, fw)
        if broken:
            unrun.append((number, cfg, fw, broken))
            continue
        first[key] = number
        runs.append((number, cfg, fw))
    flat, groups = [], []
    for _, cfg, _ in runs:
        reals = spec.trial_configs(cfg)
        groups.append(list(range(len(flat), len(flat) + len(reals))))
        flat += reals
    outcomes = ex.map(flat, tuple(dists), groups, rules) if flat else []
    timing["evaluate_s"] += time.perf_counter() - t_eval
    timing["simulations"] += len(flat)
    timing["duplicates"] += len(copies)
    timing["not_run"] += len(unrun)
    t_tell = time.perf_counter()
    for (number, cfg, fw), idx in zip(runs, groups, strict=True):
        _tell(spec, study, number, cfg, fw, [outcomes[k] for k in idx])
    for number, _cfg, fw, broken in unrun:
        _tell_unrun(spec, study, number, fw, broken)
    for number, src in copies:
        _tell_copy(study, number, src)
    timing["ask_tell_s"] += time.perf_counter() - t_tell


def _broken_before_running(spec, fw: dict) -> list[str]:
    """The constraints on the firmware's frame cost that a trial breaks (its cost is known from
    its config alone, the same in every realisation)."""
    from .spec import FIRMWARE_METRICS

    out = []
    for c in spec.constraints:
        if c["metric"] in FIRMWARE_METRICS:
            v = metric_value({"firmware": fw}, c["metric"], c["board"])
            if not finite(v) or (c["max"] is not None and v > c["max"]) \
                    or (c["min"] is not None and v < c["min"]):
                out.append(f"{objective_name(c)} {v:.3g}" if finite(v) else objective_name(c))
    return out


def _ask_batch(spec, study, dists, owner, n_all, size):
    """Ask `size` trials. The sampler works on an in-memory copy of the study (every trial
    with its parameters, values, constraints and the samplers' own attributes, such as
    NSGA-II's generation), and each asked trial is written to the storage in one transaction:
    the same trials as asking the storage itself, without its reads and writes per parameter
    (4x faster with SQLite). Nothing but the stored trials decides what is asked."""
    optuna = _optuna()
    mirror = optuna.create_study(directions=study.directions,
                                 storage=optuna.storages.InMemoryStorage(),
                                 sampler=make_sampler(spec, n_all))
    mirror.add_trials(study.get_trials(deepcopy=False))
    asked = []
    for _ in range(size):
        tr = mirror.ask(dists)
        tr.set_user_attr(OWNER_KEY, owner)
        frozen = mirror._storage.get_trial(tr._trial_id)
        tid = study._storage.create_new_trial(study._study_id, template_trial=frozen)
        number = study._storage.get_trial_number_from_id(tid)
        asked.append((number, trial_values(spec, frozen.params)))
    study.sampler = optuna.samplers.RandomSampler()  # tell() asks nothing of it
    return asked


def _tid(study, number):
    return study._storage.get_trial_id_from_study_id_trial_number(study._study_id, number)


def _tell(spec, study, number, cfg, fw, outcomes):
    """A trial's realisations told as one trial: each realisation's figures stored
    (REALISATIONS_KEY), the objectives their statistic, the constraints held at their
    quantile. A realisation that failed fails the trial; one stopped by the pruner prunes it."""
    optuna = _optuna()
    storage = study._storage
    tid = _tid(study, number)
    seeds = spec.seeds()
    reals, per = [], []
    for r, o in enumerate(outcomes):
        m = dict(o.get("summary") or {}) | {"firmware": fw}
        row = {"r": r, "seed": seeds[r], "status": o["status"], "error": o.get("error"),
               "objectives": [metric_value(m, x["metric"], x["board"])
                              for x in spec.objectives]}
        if o["status"] == "done":
            row["constraints"] = constraint_values(spec, m)
            row["summary"] = o["summary"]
            per.append(m)
        reals.append(row)
    storage.set_trial_user_attr(tid, REALISATIONS_KEY, reals)
    metrics = _mean_metrics(per) | {"firmware": fw, "worker": outcomes[0].get("worker"),
                                    "clock": _clock_sum(outcomes)}
    storage.set_trial_user_attr(tid, METRICS_KEY, metrics)
    failed = [row for row in reals if row["status"] == "failed"]
    if failed:
        storage.set_trial_user_attr(tid, "error", f"realisation {failed[0]['r']} (seed "
                                    f"{failed[0]['seed']}): {failed[0]['error']}")
        study.tell(number, state=optuna.trial.TrialState.FAIL)
        return
    pruned = [row for row in reals if row["status"] == "pruned"]
    if pruned:
        # The samplers rank infeasible trials of any state by their constraints' violation
        # (TPE: after the complete and pruned ones): the least by which each constraint is
        # sure to be broken, so the search learns where, and by how much, it went wrong.
        known = [0.0] * len(spec.constraints)
        for o in outcomes:
            if o.get("violation"):
                name, amount = o["violation"]
                for i, c in enumerate(spec.constraints):
                    if objective_name(c) == name:
                        known[i] = max(known[i], float(amount))
        _tell_pruned(study, tid, number, pruned[0]["error"], known)
        return
    values = []
    for i, o in enumerate(spec.objectives):
        xs = [row["objectives"][i] for row in reals]
        values.append(statistic(xs, o) if all(finite(v) for v in xs) else None)
    missing = [o["metric"] for o, v in zip(spec.objectives, values, strict=True)
               if not finite(v)]
    if missing:
        storage.set_trial_user_attr(tid, "error", f"not measured: {', '.join(missing)} "
                                    "(docs/metrics.md says when each metric is measured)")
        study.tell(number, state=optuna.trial.TrialState.FAIL)
        return
    held = [held_at([row["constraints"][i] for row in reals], c["quantile"], c["margin_sd"])
            for i, c in enumerate(spec.constraints)]
    storage.set_trial_user_attr(tid, CONSTRAINTS_KEY, held)
    if held:  # what the samplers read as the trial's constraints (<= 0: holds), in one write
        storage.set_trial_system_attr(tid, SYSTEM_CONSTRAINTS, held)
    study.tell(number, [float(v) for v in values])


def _tell_unrun(spec, study, number, fw, broken):
    from .spec import FIRMWARE_METRICS

    tid = _tid(study, number)
    study._storage.set_trial_user_attr(tid, METRICS_KEY, {"firmware": fw})
    study._storage.set_trial_user_attr(tid, REALISATIONS_KEY, [])
    known = [max(0.0, constraint_values(_one(spec, c), {"firmware": fw})[0])
             if c["metric"] in FIRMWARE_METRICS else 0.0 for c in spec.constraints]
    _tell_pruned(study, tid, number, "not run: breaks " + ", ".join(broken)
                 + " (known from its config)", known)


def _one(spec, c):
    import copy

    s = copy.copy(spec)
    s.constraints = [c]
    return s


def _tell_pruned(study, tid, number, why, known):
    optuna = _optuna()
    study._storage.set_trial_user_attr(tid, PRUNED_KEY, why)
    study._storage.set_trial_user_attr(tid, CONSTRAINTS_KEY, known)
    if known:
        study._storage.set_trial_system_attr(tid, SYSTEM_CONSTRAINTS, known)
    study.tell(number, state=optuna.trial.TrialState.PRUNED)


def _tell_copy(study, number, src_number):
    """A trial whose parameters trial `src_number` already ran: its figures, state and
    values, not run again (the solver is deterministic: they would be the same)."""
    optuna = _optuna()
    storage = study._storage
    src = storage.get_trial(_tid(study, src_number))
    tid = _tid(study, number)
    for key in (METRICS_KEY, REALISATIONS_KEY, CONSTRAINTS_KEY, PRUNED_KEY, "error"):
        if key in src.user_attrs:
            storage.set_trial_user_attr(tid, key, src.user_attrs[key])
    storage.set_trial_user_attr(tid, DUPLICATE_KEY, src_number)
    if src.user_attrs.get(CONSTRAINTS_KEY):
        storage.set_trial_system_attr(tid, SYSTEM_CONSTRAINTS, src.user_attrs[CONSTRAINTS_KEY])
    if src.state == optuna.trial.TrialState.COMPLETE:
        study.tell(number, list(src.values))
    else:
        study.tell(number, state=src.state)


def _mean_metrics(per: list[dict]) -> dict:
    """The realisations' summaries as one: numbers their mean, words the word when all agree
    (else `mixed`)."""
    out = {}
    for key in (per[0] if per else {}):
        if key == "firmware":
            continue
        vs = [m.get(key) for m in per]
        if all(finite(v) for v in vs):
            out[key] = float(np.mean(vs))
        elif all(isinstance(v, str) for v in vs):
            out[key] = vs[0] if len(set(vs)) == 1 else "mixed"
        else:
            out[key] = None
    return out


def _clock_sum(outcomes) -> dict:
    clocks = [o.get("clock") or {} for o in outcomes]
    keys = {k for c in clocks for k in c if k != "batch"}
    return {k: float(sum(c.get(k, 0.0) for c in clocks)) for k in sorted(keys)} | {
        "batch": clocks[0].get("batch") if clocks else None, "realisations": len(outcomes)}
