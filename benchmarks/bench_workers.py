"""The measurements of benchmarks/bench.py, each run in a subprocess of its own:

    python benchmarks/bench_workers.py size --n 100000 --steps 40 --arch cpu
    python benchmarks/bench_workers.py patch --steps 4000
    python benchmarks/bench_workers.py batch --batch 256 --steps 400

Each prints one line, MARK followed by its JSON record. The problem taichi-pbf solves against
the peer (`matched_config`) is defined here too, so that the profilers measure the same one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import peer_pbf2d  # noqa: E402  (the peer's geometry, shared with the taichi-pbf problem)

MARK = "BENCH_JSON "
FULL_STEPS = {1200: 2500, 10_000: 350, 100_000: 40, 1_000_000: 8}
BATCH = 256


def default_steps(n: int) -> int:
    return FULL_STEPS.get(n, max(5, min(5000, round(3.5e6 / n))))


def warmup_steps(n: int) -> int:
    return 2 if n >= 500_000 else 3


# ---------------------------------------------------------------------------------------------
# The same problem for taichi-pbf


def matched_config(n: int, arch: str = "cpu", overrides: dict | None = None):
    """taichi-pbf's config for the peer's problem at n particles: the same tank interior (the
    peer confines particles `wall_margin` = 0.3 inside its boundary, so our box is 0.6 smaller
    and shifted by 0.3), the same block of particles on the same lattice (spacing 0.8 h = 0.88),
    h = 1.1, 5 iterations, |g| = 9.8, tensile k = 0.001 (the peer's corrK; dq = 0.3 h and n = 4
    are both codes' defaults), and mass / rest_density = spacing^2 so that the rest spacing
    sqrt(mass / rest_density) is the peer's lattice spacing. One thing differs: dt = 0.01, not
    the peer's 1/20. With h only 1.25 lattice spacings, taichi-pbf's stiff constraint (eps 1e-6,
    the seed's) blows up at dt = 0.05 (and at 0.02 in the 10^4 tank) and collapses into a dense
    heap, while the peer's soft one (eps 100, 3D constants) lets its fluid compress instead; dt
    does not change the work of a step, and at 0.01 our fluid stays at rest density in every
    case (the neighbour counts and densities are reported)."""
    from taichi_pbf.config import Config

    g = peer_pbf2d.geometry(n)
    h, margin = 1.1, 0.3
    sp = 0.8 * h
    nx, rows = g["num_particles_x"], g["rows"]
    bw, bh = g["boundary"]
    # The peer's particle (i, j) sits at offs + (i, j) sp; a fill centres particles in cells.
    offs = ((bw - sp * nx) * 0.5, bh * 0.02)
    lower = [offs[0] - margin - 0.5 * sp, offs[1] - margin - 0.5 * sp]
    upper = [lower[0] + (nx + 0.5) * sp, lower[1] + (rows + 0.5) * sp]
    values = {
        "sim.arch": arch, "sim.box": [bw - 2 * margin, bh - 2 * margin], "sim.h": h,
        "sim.iterations": 5, "sim.dt": 0.01, "sim.mass": sp * sp, "sim.rest_density": 1.0,
        "sim.tensile_k": 0.001, "gravity.magnitude": 9.8, "gravity.angle": -90.0,
        "scene.blocks": [], "scene.fills": [{"lower": lower, "upper": upper, "n": n}],
    }
    values.update(overrides or {})
    return Config().replace(values)


# ---------------------------------------------------------------------------------------------
# Workers (run in subprocesses; each prints one MARK line)


def _split(steps: int, chunks: int) -> list[int]:
    chunks = max(1, min(chunks, steps))
    base, extra = divmod(steps, chunks)
    return [base + (1 if i < extra else 0) for i in range(chunks)]


def _timed_chunks(sim, ti, chunk_steps: list[int]) -> list[float]:
    times = []
    for k in chunk_steps:
        t0 = time.perf_counter()
        sim.step(k)
        ti.sync()
        times.append(time.perf_counter() - t0)
    return times


def _neighbours(sim) -> float:
    return sim.diagnostics().neighbours_mean


def _list_entries(sim) -> float:
    """Mean neighbour-list length (entries within the list radius h (1 + skin) at the last
    build), which sets the table's bytes a pass streams (bench_report.traffic_bytes)."""
    from taichi_pbf.solver.tables import IDS

    return float(sim._ids.to_numpy()[IDS.count].mean())


def worker_size(args) -> dict:
    t_start = time.perf_counter()
    from taichi_pbf.errors import SimulationError
    from taichi_pbf.solver import Simulation

    cfg = matched_config(args.n, args.arch, json.loads(args.overrides))
    sim = Simulation(cfg)
    import taichi as ti

    t_init = time.perf_counter()
    out = {"solver": "taichi-pbf", "n": args.n, "steps": args.steps, "warmup": args.warmup,
           "arch": args.arch, "config": {k: v for k, v in cfg.to_dict()["sim"].items()},
           "gravity": cfg.gravity.magnitude, "overrides": json.loads(args.overrides)}
    try:
        sim.step(1)
        ti.sync()
        t_first = time.perf_counter()
        if args.warmup > 1:
            sim.step(args.warmup - 1)
        ti.sync()
        built = sim.list_rebuilds()
        out["chunk_steps"] = _split(args.steps, args.chunks)
        out["chunk_seconds"] = _timed_chunks(sim, ti, out["chunk_steps"])
        out["first_step_s"] = t_first - t_init
        out["rebuilds_per_step"] = (sim.list_rebuilds() - built) / args.steps
        out["list_entries_mean"] = _list_entries(sim)
        out["working_set_bytes"] = sim.memory_bytes()
    except SimulationError as err:
        out["error"] = f"SimulationError: {err}"
    out["import_init_s"] = t_init - t_start
    nb = _neighbours(sim)
    try:
        d = sim.diagnostics()
        out["stats"] = {"neighbours_mean": nb, "density_mean": d.density_mean,
                        "compression_max": d.compression_max, "failed": bool(sim.failed()[0])}
    except Exception as err:  # a diverged run may not measure
        out["stats"] = {"neighbours_mean": nb, "error": repr(err)}
    return out


def _time_steps(sim, args, t_start: float) -> dict:
    """First step (compile or cache load), warm-up, then the timed chunks of args.steps."""
    import taichi as ti

    t_init = time.perf_counter()
    sim.step(1)
    ti.sync()
    t_first = time.perf_counter()
    sim.step(max(1, args.warmup))
    chunk_steps = _split(args.steps, args.chunks)
    return {"solver": "taichi-pbf", "n": sim.n, "steps": args.steps, "arch": args.arch,
            "chunk_steps": chunk_steps, "chunk_seconds": _timed_chunks(sim, ti, chunk_steps),
            "import_init_s": t_init - t_start, "first_step_s": t_first - t_init}


def worker_patch(args) -> dict:
    t_start = time.perf_counter()
    import taichi as ti

    from taichi_pbf.config import Config
    from taichi_pbf.solver import Simulation

    sim = Simulation(Config().replace({"sim.arch": args.arch}))
    out = _time_steps(sim, args, t_start)
    # One step per call, as a frame-by-frame driver with live gravity would call it.
    single = max(1, args.steps // 20)
    t0 = time.perf_counter()
    for _ in range(single):
        sim.step(1)
    ti.sync()
    t_single = time.perf_counter() - t0
    return {**out, "single_step_calls": single, "single_step_seconds": t_single,
            "iterations": sim.configs[0].sim.iterations,
            "stats": {"neighbours_mean": _neighbours(sim),
                      "density_mean": sim.diagnostics().density_mean,
                      "failed": bool(sim.failed()[0])}}


def worker_batch(args) -> dict:
    t_start = time.perf_counter()
    import numpy as np

    from taichi_pbf.config import Config
    from taichi_pbf.solver import Simulation

    ks = np.linspace(0.0, 0.02, args.batch)
    base = Config().replace({"sim.arch": args.arch})
    sim = Simulation([base.replace({"sim.tensile_k": float(k)}) for k in ks])
    return {**_time_steps(sim, args, t_start), "batch": args.batch,
            "tensile_k": [float(ks[0]), float(ks[-1])],
            "stats": {"neighbours_mean": _neighbours(sim), "failed": int(sim.failed().sum())}}


def worker_bandwidth(args) -> dict:
    """The machine's memory bandwidth as Taichi's CPU code sees it: a parallel triad
    a = b + s c over float32 ndarrays, best of 10, counted as 12 bytes an element (two reads
    and a write, as STREAM counts; the write's read for ownership is not counted), from arrays
    far larger than the last-level cache (`--n` elements each) and from arrays that fit in it
    (2^19 elements each, 6 MiB in all)."""
    import numpy as np

    from taichi_pbf import runtime

    runtime.init(args.arch)
    import taichi as ti

    def triad(a, b, c, s, reps):
        # Blocks in parallel, each a plain loop over its stretch (reps times: enough work
        # a launch where the arrays are cached).
        n = a.shape[0]
        size = (n + BLOCKS - 1) // BLOCKS
        for block in range(BLOCKS):
            for _r in range(reps):
                for i in range(block * size, ti.min(n, (block + 1) * size)):
                    a[i] = b[i] + s * c[i]

    BLOCKS = 4096  # Taichi runs a parallel loop of at most 512 iterations on one thread
    # Set here: this module's annotations are strings (from __future__), which Taichi does
    # not evaluate.
    vec = ti.types.ndarray(dtype=ti.f32, ndim=1)
    triad.__annotations__ = {"a": vec, "b": vec, "c": vec, "s": ti.f32, "reps": ti.i32}
    triad = ti.kernel(triad)

    out = {"threads": ti.lang.impl.current_cfg().cpu_max_num_threads}
    for label, n in (("memory", args.n), ("cache", 1 << 19)):
        arrays = [ti.ndarray(ti.f32, (n,)) for _ in range(3)]
        for x in arrays:
            x.from_numpy(np.ones(n, np.float32))
        reps = max(1, (1 << 25) // n)
        best = float("inf")
        for _ in range(10):
            t0 = time.perf_counter()
            triad(*arrays, 0.5, reps)
            ti.sync()
            best = min(best, time.perf_counter() - t0)
        out[f"{label}_bytes"] = 12 * n
        out[f"{label}_gb_per_s"] = 12 * n * reps / best / 1e9
    return out


WORKERS = {"size": worker_size, "patch": worker_patch, "batch": worker_batch,
           "bandwidth": worker_bandwidth}

STARTUP_SNIPPET = ("import time; from taichi_pbf.config import Config; "
                   "from taichi_pbf.solver import Simulation; "
                   "Simulation(Config().replace({{'sim.arch': {arch!r}}})).step(1); "
                   f"print({MARK!r} + repr(time.time()), flush=True)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("worker", choices=sorted(WORKERS))
    ap.add_argument("--arch", default="cpu", choices=("cpu", "cuda", "vulkan"))
    ap.add_argument("--n", type=int, default=1200)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--chunks", type=int, default=3)
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--overrides", default="{}")
    opts = ap.parse_args(argv)
    if opts.steps is None:
        opts.steps = default_steps(opts.n)
    print(MARK + json.dumps(WORKERS[opts.worker](opts)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
