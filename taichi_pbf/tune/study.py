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
from ..config import Config
from ..errors import ConfigError
from ..outputs import as_path, claim
from ..progress import Progress
from .spec import (
    CONSTRAINTS_KEY,
    METRICS_KEY,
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


def evaluate(cfgs: list[Config], varying: tuple[str, ...] = ()) -> list[dict]:
    """Simulate the configs (one batched Simulation per group of equal dt, fps and frames) and
    measure each as a run would, without writing anything: one outcome per config, {status,
    error, summary, clock}. The summary is a run's metrics.json summary, look metrics
    included, so a front trial re-run with previews gives the same figures. `varying`: the
    searched keys, never compiled into the kernels (Simulation), so that no batch recompiles."""
    from ..leds import LedStage  # noqa: F401 - imported with the run loop below
    from ..look import LookMeter, add_frames
    from ..metrics import flicker_of, frame_metrics, summary
    from ..run import batch_key, frames, led_stage
    from ..solver import Simulation

    out: list[dict | None] = [None] * len(cfgs)
    groups: dict = {}
    for k, c in enumerate(cfgs):
        groups.setdefault(batch_key(c), []).append(k)
    for members in groups.values():
        group = [cfgs[k] for k in members]
        t0 = time.perf_counter()
        clock = {"setup": 0.0, "simulate": 0.0, "readback": 0.0, "leds": 0.0, "look": 0.0,
                 "summary": 0.0}
        try:
            sim = Simulation(group, varying=varying)
        except Exception as err:  # noqa: BLE001 - a trial that cannot start fails alone
            for k in members:
                out[k] = _failed(f"{type(err).__name__}: {err}")
            continue
        stages = [led_stage(c) for c in group]
        meters = [LookMeter.for_config(c) for c in group]
        rows = [[] for _ in group]
        leds = [[] for _ in group]
        errors: list[str | None] = [None] * len(group)
        clock["setup"] = time.perf_counter() - t0
        for f, per in enumerate(frames(group, sim, stages, clock)):
            t = time.perf_counter()
            alive = []
            for b, fr in enumerate(per):
                if fr is None:
                    if errors[b] is None:
                        errors[b] = f"frame {f}: {sim.failure(b)}"
                    continue
                alive.append(b)
                rows[b].append({"frame": fr.index, "t": fr.t,
                                **frame_metrics(fr.diagnostics, fr.led)})
                leds[b].append(fr.led)
            # The look metrics of the whole batch in one pass (the numbers of a run alone).
            add_frames([meters[b] for b in alive], per[alive[0]].t if alive else 0.0,
                       [per[b].positions for b in alive], [per[b].velocities for b in alive],
                       [per[b].gravity for b in alive])
            clock["look"] += time.perf_counter() - t
            if all(errors):
                break
        t = time.perf_counter()
        for b, k in enumerate(members):
            if errors[b]:
                out[k] = _failed(errors[b])
                continue
            current = np.array([fr.current_ma for fr in leds[b]], np.float64)
            s = summary(rows[b], current, stages[b], sim, clock, flicker_of(leds[b]))
            s.update(meters[b].summary())
            out[k] = {"status": "done", "error": None, "summary": _plain(s)}
        clock["summary"] = time.perf_counter() - t
        wall = time.perf_counter() - t0
        for k in members:
            out[k]["clock"] = {key: v / len(members) for key, v in clock.items()} | {
                "total": wall / len(members), "batch": len(members)}
            out[k]["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return out


def _failed(message: str) -> dict:
    return {"status": "failed", "error": message, "summary": {},
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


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
        return evaluate(cfgs, tuple(payload["varying"]))


def _payload(cfgs: list[Config], varying: tuple[str, ...]) -> dict:
    return {"arch": cfgs[0].sim.arch, "varying": list(varying),
            "runs": [(c.to_dict(), c.name, str(Path(c.base_dir).resolve())) for c in cfgs]}


class _Local:
    name = "local"

    def __init__(self, arch):
        runtime.init(arch)

    def map(self, cfgs, varying=()):
        with _lock:
            return evaluate(cfgs, varying)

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

    def map(self, cfgs, varying=()):
        chunks = _chunks(cfgs, self.workers)
        futures = [self.pool.submit(evaluate_payload, _payload(c, varying)) for c in chunks]
        return [o for f in futures for o in f.result()]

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

    def map(self, cfgs, varying=()):
        chunks = _chunks(cfgs, self.workers)
        futures = [self.client.submit(evaluate_payload, _payload(c, varying), pure=False,
                                      key=f"taichi-pbf-tune-{uuid.uuid4().hex}")
                   for c in chunks]
        return [o for f in futures for o in f.result()]

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _chunks(items, n):
    size = max(1, math.ceil(len(items) / n))
    return [items[i:i + size] for i in range(0, len(items), size)]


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
                f"{c['fail']} failed; {self.ran} run now"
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
                "feasible": feasible}


def check_realisations(spec: TuneSpec, shown) -> dict:
    """Each shown trial in `check.replicas` realisations (itself and replicas - 1 jittered
    ones, `realisation`), measured as trials are: per trial, each objective's values (the
    trial's own first), their mean and sd, and in how many realisations every constraint held.
    {} when check.replicas is 1."""
    reps = spec.check["replicas"]
    if reps <= 1 or not shown:
        return {}
    cfgs, owner = [], []
    for t in shown:
        base = best_config(spec, t)
        for r in range(1, reps):
            cfgs.append(realisation(base, r, spec.check["jitter"]))
            owner.append(t.number)
    runtime.init(cfgs[0].sim.arch)
    outcomes = evaluate(cfgs, tuple(distributions(spec)))
    got: dict = {t.number: [(list(t.values), True, [])] for t in shown}
    for n, cfg, o in zip(owner, cfgs, outcomes, strict=True):
        if o["status"] != "done":
            got[n].append(([None] * len(spec.objectives), False, ["failed: " + o["error"]]))
            continue
        m = dict(o["summary"]) | {"firmware": firmware_costs(spec, cfg)}
        vals = [metric_value(m, x["metric"], x["board"]) for x in spec.objectives]
        held = constraint_values(spec, m)
        broke = [objective_name(c) for c, v in zip(spec.constraints, held, strict=True) if v > 0]
        got[n].append(([v if finite(v) else None for v in vals], not broke, broke))
    out = {}
    for n, rows in got.items():
        per = list(zip(*[v for v, _, _ in rows], strict=True))
        stats = []
        for vs in per:
            xs = [v for v in vs if v is not None]
            stats.append({"values": list(vs), "mean": float(np.mean(xs)) if xs else None,
                          "sd": float(np.std(xs, ddof=1)) if len(xs) > 1 else None})
        broke = sorted({b for _, _, bs in rows for b in bs})
        out[n] = {"objectives": stats, "held": sum(ok for _, ok, _ in rows), "of": len(rows),
                  "broken": broke}
    return out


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


def _loop(spec, study, ex, want, token, progress, log):
    optuna = _optuna()
    dists = distributions(spec)
    owner = _owner(token)
    ran = adopted = 0
    timing = {"trials_s": 0.0, "evaluate_s": 0.0, "ask_tell_s": 0.0, "batches": 0}
    trials = study.get_trials(deepcopy=False)
    orphans = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING
               and _orphan(t.user_attrs.get(OWNER_KEY))]
    finished = sum(1 for t in trials if t.state.is_finished())
    if log:
        log(f"tune {spec.name}: {finished} trials finished earlier"
            + (f", {len(orphans)} unfinished to redo" if orphans else "")
            + f", {want} wanted, sampler {spec.sampler_name}, seed {spec.seed}")
    bar = Progress(want, progress, "trials", skipped=finished)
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
            t_eval = time.perf_counter()
            cfgs = [spec.config(v, name=f"trial-{n:04d}") for n, v in pending]
            outcomes = ex.map(cfgs, tuple(dists))
            timing["evaluate_s"] += time.perf_counter() - t_eval
            t_tell = time.perf_counter()
            for (number, _), cfg, o in zip(pending, cfgs, outcomes, strict=True):
                _tell(spec, study, number, cfg, o)
            timing["ask_tell_s"] += time.perf_counter() - t_tell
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
    del timing["trials_s"]
    return ran, adopted, timing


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


def _tell(spec, study, number, cfg, outcome):
    optuna = _optuna()
    storage = study._storage
    tid = storage.get_trial_id_from_study_id_trial_number(study._study_id, number)
    metrics = dict(outcome.get("summary") or {})
    if outcome["status"] == "done":
        metrics["firmware"] = firmware_costs(spec, cfg)
    metrics["worker"] = outcome.get("worker")
    metrics["clock"] = outcome.get("clock")
    storage.set_trial_user_attr(tid, METRICS_KEY, metrics)
    if outcome["status"] != "done":
        storage.set_trial_user_attr(tid, "error", outcome["error"])
        study.tell(number, state=optuna.trial.TrialState.FAIL)
        return
    values = [metric_value(metrics, o["metric"], o["board"]) for o in spec.objectives]
    missing = [o["metric"] for o, v in zip(spec.objectives, values, strict=True)
               if not finite(v)]
    if missing:
        storage.set_trial_user_attr(tid, "error", f"not measured: {', '.join(missing)} "
                                    "(docs/metrics.md says when each metric is measured)")
        study.tell(number, state=optuna.trial.TrialState.FAIL)
        return
    held = constraint_values(spec, metrics)
    storage.set_trial_user_attr(tid, CONSTRAINTS_KEY, held)
    if held:  # what the samplers read as the trial's constraints (<= 0: holds), in one write
        storage.set_trial_system_attr(tid, SYSTEM_CONSTRAINTS, held)
    study.tell(number, [float(v) for v in values])


def main(args) -> int:
    """`taichi-pbf tune SPEC [--out DIR] [--trials N] [--storage URL] [--executor E]
    [--workers N] [--scheduler ADDR] [--quiet]`."""
    quiet = getattr(args, "quiet", False)
    result = run_tune(args.spec, getattr(args, "out", None), trials=getattr(args, "trials", None),
                      storage=getattr(args, "storage", None),
                      executor=getattr(args, "executor", None) or "local",
                      workers=getattr(args, "workers", None),
                      scheduler=getattr(args, "scheduler", None), progress=not quiet,
                      log=None if quiet else print)
    if not quiet:
        print(result.line())
    return 0 if result.counts()["complete"] else 1
