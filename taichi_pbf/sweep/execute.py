"""Running a sweep's runs: in this process (batched or one after another), in spawned worker
processes, or on a Dask cluster. Every way ends in the same run folders, written by
`run_batch`; a run that fails (diverges, or raises) is recorded in its folder and the others go
on. A folder whose metrics.json says done/failed and whose config.yaml is the run's resolved
config is finished: `finished()` finds those, and the sweep skips them."""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing
import os
import shutil
import threading
import time
import traceback
from collections.abc import Iterator
from pathlib import Path

import yaml

from .. import resources, runtime
from ..atomic import write_json, write_text
from ..config import Config
from ..errors import ConfigError
from ..geometry import particle_count
from ..outputs import disk_full
from ..run import batch_key, run_batch
from .executors import EXECUTORS, SMALL_SIM
from .spec import PlannedRun, Sweep

OUTCOME_KEYS = ("status", "error", "summary", "wall_time_s", "batch_size")

_lock = threading.Lock()  # Taichi is not thread-safe: one batch at a time per process


# --- finished runs ---------------------------------------------------------------------------


def finished(run_dir: Path, canonical: dict) -> dict | None:
    """The outcome recorded in `run_dir` if that run is finished with exactly this config."""
    try:
        metrics = json.loads((run_dir / "metrics.json").read_text())
        saved = yaml.safe_load((run_dir / "config.yaml").read_text())
    except (OSError, ValueError, yaml.YAMLError):
        return None
    if not isinstance(metrics, dict) or metrics.get("status") not in ("done", "failed"):
        return None
    if saved != canonical:
        return None
    return outcome_of(metrics)


def outcome_of(metrics: dict) -> dict:
    return {k: metrics.get(k) for k in OUTCOME_KEYS}


# --- one chunk of runs (in any process) ------------------------------------------------------


def execute_runs(cfgs: list[Config], outs: list[Path], previews: bool,
                 varying: tuple[str, ...] = ()) -> list[dict]:
    """Run configs that share a batch key together; return one outcome per run. An exception
    in a batch reruns its configs one by one, so it costs only the run that raised.
    `varying`: the swept keys, never compiled into the kernels (Simulation), so that every
    chunk of a sweep runs the same kernels and computes what its runs would in any other."""
    for o in outs:
        if o.exists():
            shutil.rmtree(o)  # an unfinished folder of this run: start it afresh
        o.mkdir(parents=True)
    t0 = time.perf_counter()
    try:
        results = run_batch(cfgs, outs, progress=False, previews=previews, varying=varying)
        return [outcome_of(r.metrics) for r in results]
    except Exception as err:  # noqa: BLE001 - recorded, not swallowed
        if disk_full(err):  # every later run would fail alike: stop the sweep, in one line
            raise
        if len(cfgs) > 1:
            return [o for c, d in zip(cfgs, outs, strict=True)
                    for o in execute_runs([c], [d], previews, varying)]
        return [record_exception(cfgs[0], outs[0], err, time.perf_counter() - t0)]


def record_exception(cfg: Config, out: Path, err: BaseException, wall: float) -> dict:
    """Write a failed run's folder for a run that raised (not a diverged one: run_batch
    records those itself)."""
    message = f"{type(err).__name__}: {err}".strip()
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "error.txt", "".join(traceback.format_exception(err)))
    write_text(out / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    metrics = {"config": cfg.name, "status": "failed", "error": message, "summary": {},
               "wall_time_s": {"total": round(wall, 4)}, "batch_size": 1, "exception": True}
    write_json(out / "metrics.json", metrics)
    return outcome_of(metrics)


def run_chunk(payload: dict) -> list[dict]:
    """Worker entry point (a spawned process or a Dask worker): configs as plain data in,
    outcomes out; the run folders are written where the payload says."""
    with _lock:
        runtime.init(payload["arch"])
        cfgs = [Config(raw, name=name, base_dir=Path(base_dir))
                for raw, name, base_dir, _ in payload["runs"]]
        outs = [Path(out) for *_, out in payload["runs"]]
        return execute_runs(cfgs, outs, payload["previews"], tuple(payload["varying"]))


def _init_worker(arch: str) -> None:
    runtime.init(arch)


def _payload(runs: list[PlannedRun], out: Path, previews: bool, varying: list[str]) -> dict:
    root = out.resolve()
    return {"arch": runs[0].config.sim.arch, "previews": previews, "varying": list(varying),
            "runs": [(r.config.to_dict(), r.run_id, str(Path(r.config.base_dir).resolve()),
                      str(root / r.run_id)) for r in runs]}


# --- executors -------------------------------------------------------------------------------


def choose_executor(sweep: Sweep, executor: str | None, workers: int | None,
                    scheduler: str | None) -> str:
    if executor is not None and executor not in EXECUTORS:
        raise ConfigError(f"--executor: {executor!r} is not one of {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ConfigError(f"--workers: {workers!r} is out of range: allowed is an integer >= 1")
    if scheduler and executor not in (None, "dask"):
        raise ConfigError(f"--scheduler: only for --executor dask (got --executor {executor})")
    if executor is None:
        if scheduler:
            executor = "dask"
        elif workers is not None:
            executor = "processes"
        else:
            big = max((particle_count(r.config) for r in sweep.runs), default=0) > SMALL_SIM
            executor = "processes" if big else "batched"
    if workers is not None and executor in ("batched", "sequential"):
        raise ConfigError(f"--workers: only for --executor processes or dask (got {executor})")
    if executor == "dask":
        try:
            import dask.distributed  # noqa: F401 - checked before anything is written
        except ImportError:
            raise ConfigError(DASK_MISSING) from None
    return executor


def check_sweep_resources(sweep: Sweep, runs: list[PlannedRun], out: Path, executor: str,
                          workers: int | None, scheduler: str | None) -> resources.Estimate:
    """Refuse (ConfigError) a sweep whose batches, as this executor runs them, would not fit
    the memory free now, or whose runs would not fit the disk under `out`."""
    if executor in ("batched", "sequential"):
        chunks = batch_groups(runs, sweep.batch_size if executor == "batched" else 1)
        parallel = 1
    else:
        parallel = workers or (os.cpu_count() or 1 if executor == "processes" else 2)
        chunks = _worker_chunks(runs, sweep.batch_size, parallel)
    configs = [[r.config for r in c] for c in chunks]
    # A remote Dask cluster's memory is not this machine's: only the disk is checked here.
    return resources.check_sweep(configs, out, previews=sweep.previews,
                                 parallel=parallel, memory=not scheduler)


def batch_groups(runs: list[PlannedRun], size: int) -> list[list[PlannedRun]]:
    """Runs with equal batch keys, in sweep order, in chunks of at most `size`."""
    by_key: dict = {}
    for r in runs:
        by_key.setdefault(batch_key(r.config), []).append(r)
    out = []
    for members in by_key.values():
        out += [members[i:i + size] for i in range(0, len(members), size)]
    return out


def _worker_chunks(runs: list[PlannedRun], batch_size: int, workers: int):
    """For workers: big sims one per task; small ones batched, with enough tasks to keep
    every worker busy and a result coming back often."""
    out = []
    for g in batch_groups(runs, len(runs) or 1):
        if max(particle_count(r.config) for r in g) > SMALL_SIM:
            out += [[r] for r in g]
        else:
            size = max(1, min(batch_size, math.ceil(len(g) / (4 * workers))))
            out += [g[i:i + size] for i in range(0, len(g), size)]
    return out


def execute(sweep: Sweep, runs: list[PlannedRun], out: Path, executor: str,
            workers: int | None = None, scheduler: str | None = None
            ) -> Iterator[list[tuple[PlannedRun, dict]]]:
    """Run `runs`; yield (run, outcome) pairs chunk by chunk as they finish."""
    if not runs:
        return
    if executor in ("batched", "sequential"):
        runtime.init(runs[0].config.sim.arch)
        size = sweep.batch_size if executor == "batched" else 1
        for chunk in batch_groups(runs, size):
            outcomes = execute_runs([r.config for r in chunk], [out / r.run_id for r in chunk],
                                    sweep.previews, tuple(sweep.swept))
            yield list(zip(chunk, outcomes, strict=True))
    elif executor == "processes":
        yield from _processes(sweep, runs, out, workers or os.cpu_count() or 1)
    elif executor == "dask":
        yield from _dask(sweep, runs, out, workers, scheduler)
    else:
        raise ConfigError(f"--executor: {executor!r} is not one of {', '.join(EXECUTORS)}")


def _processes(sweep, runs, out, workers):
    arch = runs[0].config.sim.arch
    pool = cf.ProcessPoolExecutor(max_workers=workers,
                                  mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_init_worker, initargs=(arch,))
    try:
        futures = {pool.submit(run_chunk, _payload(chunk, out, sweep.previews, sweep.swept)): chunk
                   for chunk in _worker_chunks(runs, sweep.batch_size, workers)}
        for fut in cf.as_completed(futures):
            chunk = futures[fut]
            yield list(zip(chunk, _result_or_failure(fut.result, chunk, out), strict=True))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop now, not when the running chunks end
        # A run stopped midway has no metrics.json, so a resumed sweep redoes it; the runs
        # already finished are complete on disk. (The pool has no public way to stop workers.)
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _result_or_failure(get, chunk, out):
    """A worker that died (killed, out of memory) fails its chunk's runs, not the sweep."""
    try:
        return get()
    except Exception as err:  # noqa: BLE001 - recorded in each run's folder
        if disk_full(err):
            raise
        return [record_exception(r.config, out / r.run_id, err, 0.0) for r in chunk]


DASK_MISSING = ("--executor dask needs dask.distributed, an optional extra: "
                "pip install 'taichi-pbf[dask]' (or pip install 'dask[distributed]')")


def _dask(sweep, runs, out, workers, scheduler):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ConfigError(DASK_MISSING) from None
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as err:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler "
                              f"there ({err})") from None
    else:
        cluster = LocalCluster(n_workers=workers or 2, processes=True, threads_per_worker=1,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        n = workers or max(1, sum(client.nthreads().values()))
        futures = {}
        for i, chunk in enumerate(_worker_chunks(runs, sweep.batch_size, n)):
            key = f"taichi-pbf-{sweep.name}-{i}-{os.getpid()}-{time.time_ns()}"
            fut = client.submit(run_chunk, _payload(chunk, out, sweep.previews, sweep.swept),
                                pure=False, key=key)
            futures[fut.key] = (fut, chunk)
        for fut in as_completed([f for f, _ in futures.values()]):
            chunk = futures[fut.key][1]
            try:
                outcomes = fut.result()
            except Exception as err:  # noqa: BLE001 - a worker lost: its runs failed
                outcomes = [record_exception(r.config, out / r.run_id, err, 0.0) for r in chunk]
            yield list(zip(chunk, outcomes, strict=True))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
