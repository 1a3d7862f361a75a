"""Where a step's time goes: each kernel of the parallel driver timed on its own (a sync
before and after), on benchmarks/bench.py's pbf2d tank, plus cycles per neighbour interaction.

    python benchmarks/phase_profile.py --n 100000 --steps 20
    python benchmarks/phase_profile.py --n 100000 --steps 20 --loops   # per loop, profiler
    python benchmarks/phase_profile.py --n 100000 --steps 20 --loops --driver team
    PYTHONPATH=/path/to/older/checkout python benchmarks/phase_profile.py --n 100000

The second form profiles an older checkout (the solver before it became a package: phases
begin / iterate / finish), for a before-and-after table measured the same way. Syncing after
every kernel costs a little, so the shares, not the sum, are the point; bench.py gives rates.
Prints one JSON line (prefix PHASES_JSON) after the table.

--loops: Taichi's kernel profiler instead (TI_KERNEL_PROFILER=1 is set before Taichi starts),
steps run by `Simulation.step` as usual: the time of every offloaded loop (Taichi's task: a
kernel's top-level loop, named kernel_cN_I_type), per step, grouped as the solver's loops (the
lambda loop and the correction loop of a pass, the list fill, binning/sort/reorder, predict and
finish) and "outside loops" (the wall time per step not spent in any profiled loop: launches,
Python, thread-pool gaps). Prints LOOPS_JSON. --driver team (or per_sim) profiles that driver
instead: its launch is one task holding every loop, so only its total and "outside loops" are
comparable with the parallel driver's rows.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_workers import matched_config  # noqa: E402


def cpu_mhz() -> float | None:
    try:
        mhz = [float(line.split(":")[1]) for line in open("/proc/cpuinfo")
               if line.startswith("cpu MHz")]
        return max(mhz) if mhz else None
    except OSError:
        return None


def profile_package(sim, steps: int, timed) -> None:
    from taichi_pbf.solver import drivers

    g = np.ascontiguousarray(np.broadcast_to(sim._gravity, (1, sim.nsim, 2)), np.float32)
    for _ in range(steps):
        st, ids, nbr, cells, simf, simi = sim._arrays()
        stale = timed("predict", drivers.predict_parallel, st, ids, cells, simf, simi, g)
        for it in range(sim.max_iters):
            if stale:
                timed("list rebuild", drivers.rebuild_parallel, it, sim._width, st, ids, nbr,
                      cells, simf, simi)
            known = (sim._known,) if hasattr(sim, "_known") else ()  # older: no constants
            stale = timed("jacobi passes", drivers.jacobi_parallel, it, sim._width, *known,
                          *sim._arrays())
        _failed, resize = timed("finish", drivers.finish_parallel, sim.max_iters, sim._width,
                                *sim._arrays())
        sim._steps += 1
        if resize:
            sim._retable()


def profile_module(sim, steps: int, timed) -> None:
    from taichi_pbf import solver as old

    for _ in range(steps):
        g = np.ascontiguousarray(np.broadcast_to(sim._gravity, (1, sim.nsim, 2)), np.float32)
        need = timed("predict + bin + list", sim._begin, 1, g)
        if need > 0:
            sim._widen(need + 2)
            continue
        common = (sim._width, sim._vec, sim._sca, sim._ids, sim._ncount, sim._nbr, sim._simf,
                  sim._simi, sim._status, sim._obst)
        for it in range(sim.max_iters):
            timed("jacobi passes", old.iterate_parallel, it, sim.nsim, *common)
        timed("finish", old.finish_parallel, sim.nsim, sim.max_iters, *common)
        sim._steps += 1


TASK = re.compile(r"^(?P<kernel>.+?)_c\d+_\d+_kernel_(?P<index>\d+)_(?P<kind>\w+)$")


def pass_loops(tasks: dict[str, float]) -> dict[str, str]:
    """The pass kernel's two neighbour loops: its two heaviest parallel loops, the lambda loop
    first in source order (the small loops around them differ between versions); and the
    list fill."""
    found = [(t, int(m["index"]), name) for name, t in tasks.items()
             if (m := TASK.match(name)) and m["kernel"] == "jacobi_parallel"
             and m["kind"] == "range_for"]
    heaviest = sorted(sorted(found, reverse=True)[:2], key=lambda f: f[1])
    named = {name: group for (_t, _i, name), group in zip(heaviest, ("lambda loop", "delta loop"),
                                                           strict=False)}
    # The list fill: the rebuild kernel's last parallel loop (its serial parts differ between
    # versions, and with them the loops' numbers).
    rebuild = [(int(m["index"]), name) for name in tasks
               if (m := TASK.match(name)) and m["kernel"] == "rebuild_parallel"
               and m["kind"] == "range_for"]
    if rebuild:
        named[max(rebuild)[1]] = "list fill"
    return named


def loop_group(task: str) -> str:
    """The solver's loop a profiled task belongs to, by its kernel and its place in it
    (Taichi names a kernel's top-level loops kernel_cN_0_kernel_I_type, I in source order;
    the pass kernel's neighbour loops: pass_loops)."""
    m = TASK.match(task)
    if not m:
        return "other"
    kernel = m["kernel"]
    if kernel == "jacobi_parallel":
        return "pass, other"
    if kernel == "rebuild_parallel":
        # rebuild(): cells zeroed, counted, prefix sum, scatter, sort by id, two gathers, then
        # fill_list (pass_loops names the fill)
        return "bin/sort/reorder"
    if kernel == "relist":
        return "list fill"
    if kernel in ("predict_parallel", "finish_parallel"):
        return "predict+finish"
    if kernel == "advance_team":
        return "team launch (all loops)"
    return "other"


def profile_loops(sim, steps: int) -> dict:
    import taichi as ti
    from taichi.lang import impl

    ti.sync()
    ti.profiler.clear_kernel_profiler_info()
    t0 = time.perf_counter()
    sim.step(steps, observe=False)  # (fewer than 256 steps: the driver never changes)
    ti.sync()
    wall = time.perf_counter() - t0
    prog = impl.get_runtime().prog
    prog.sync_kernel_profiler()
    prog.update_kernel_profiler()
    tasks: dict[str, float] = {}
    for rec in prog.get_kernel_profiler_records():
        tasks[rec.name] = tasks.get(rec.name, 0.0) + rec.kernel_time * 1e-3
    groups: dict[str, float] = {}
    named = pass_loops(tasks)
    for name, t in tasks.items():
        g = named.get(name) or loop_group(name)
        groups[g] = groups.get(g, 0.0) + t
    groups["outside loops"] = wall - sum(tasks.values())
    return {"wall_ms_per_step": wall / steps * 1e3,
            "groups_ms_per_step": {k: v / steps * 1e3 for k, v in groups.items()},
            "tasks_ms_per_step": {k: v / steps * 1e3 for k, v in sorted(
                tasks.items(), key=lambda kv: -kv[1])},
            "rebuilds_per_step": None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=float, default=1e5)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--skin", type=float, default=None, help="sim.skin (package only)")
    ap.add_argument("--loops", action="store_true",
                    help="per-loop breakdown with Taichi's kernel profiler (package only)")
    ap.add_argument("--driver", default="parallel", choices=("parallel", "team", "per_sim"),
                    help="with --loops: the driver (team and per_sim run every loop of a "
                         "launch as one profiled task)")
    opts = ap.parse_args(argv)
    if opts.loops:
        os.environ["TI_KERNEL_PROFILER"] = "1"  # read by ti.init (runtime.init does not set it)
    import taichi as ti

    from taichi_pbf.solver import Simulation

    n = int(opts.n)
    over = {"sim.skin": opts.skin} if opts.skin is not None else None
    sim = Simulation(matched_config(n, overrides=over),
                     driver=opts.driver if opts.loops else "parallel")
    sim.step(opts.warmup)
    if opts.loops:
        before = sim.list_rebuilds()
        out = profile_loops(sim, opts.steps)
        out["rebuilds_per_step"] = (sim.list_rebuilds() - before) / opts.steps
        out.update({"n": n, "steps": opts.steps})
        print(f"solver package, kernel profiler: N = {n:,}, {opts.steps} steps, "
              f"{out['wall_ms_per_step']:.1f} ms/step wall, "
              f"{out['rebuilds_per_step']:.2f} list rebuilds/step")
        for name, v in sorted(out["groups_ms_per_step"].items(), key=lambda kv: -kv[1]):
            print(f"  {name:24s} {v:9.2f} ms/step")
        print("  per task (kernel_cN_index_type):")
        for name, v in out["tasks_ms_per_step"].items():
            print(f"    {name:44s} {v:8.3f} ms/step")
        print("LOOPS_JSON " + json.dumps(out))
        return 0
    times: dict[str, float] = {}

    def timed(name, fn, *args):
        ti.sync()
        t = time.perf_counter()
        r = fn(*args)
        ti.sync()
        times[name] = times.get(name, 0.0) + time.perf_counter() - t
        return r

    package = hasattr(sim, "_arrays")
    (profile_package if package else profile_module)(sim, opts.steps, timed)
    total = sum(times.values())
    d = sim.diagnostics()
    passes = times.get("jacobi passes", 0.0)
    interactions = n * d.neighbours_mean * sim.max_iters * opts.steps * 2  # lambda + delta
    mhz = cpu_mhz()
    cycles = passes / interactions * mhz * 1e6 if mhz and interactions else None
    print(f"{'solver package' if package else 'solver module'}: N = {n:,}, {opts.steps} steps, "
          f"{total / opts.steps * 1e3:.1f} ms/step ({n * opts.steps / total / 1e6:.2f} M "
          f"particle-steps/s with a sync per kernel), {d.neighbours_mean:.2f} neighbours "
          f"within h per particle")
    for name, v in times.items():
        print(f"  {name:24s} {v / opts.steps * 1e3:9.2f} ms/step  {100 * v / total:5.1f} %")
    if cycles:
        print(f"  jacobi passes: {cycles:.0f} cycles per neighbour interaction (2 per pair "
              f"and pass, at {mhz:.0f} MHz, all cores' time counted once)")
    print("PHASES_JSON " + json.dumps({
        "layout": "package" if package else "module", "n": n, "steps": opts.steps,
        "ms_per_step": {k: v / opts.steps * 1e3 for k, v in times.items()},
        "neighbours_mean": d.neighbours_mean, "cycles_per_interaction": cycles,
        "mhz": mhz}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
