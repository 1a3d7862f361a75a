"""Where a step's time goes: each kernel of the parallel driver timed on its own (a sync
before and after), on benchmarks/bench.py's pbf2d tank, plus cycles per neighbour interaction.

    python benchmarks/phase_profile.py --n 100000 --steps 20
    PYTHONPATH=/path/to/older/checkout python benchmarks/phase_profile.py --n 100000

The second form profiles an older checkout (the solver before it became a package: phases
begin / iterate / finish), for a before-and-after table measured the same way. Syncing after
every kernel costs a little, so the shares, not the sum, are the point; bench.py gives rates.
Prints one JSON line (prefix PHASES_JSON) after the table.
"""

from __future__ import annotations

import argparse
import json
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
        stale = timed("predict", drivers.predict_parallel, st, ids, simf, simi, g)
        for it in range(sim.max_iters):
            if stale:
                timed("list rebuild", drivers.rebuild_parallel, it, sim._width, st, ids, nbr,
                      cells, simf, simi)
            stale = timed("jacobi passes", drivers.jacobi_parallel, it, sim._width,
                          *sim._arrays())
        _failed, need = timed("finish", drivers.finish_parallel, sim.max_iters, sim._width,
                              *sim._arrays())
        if need > sim._width:
            sim._widen(int(need))
        sim._steps += 1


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=float, default=1e5)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--skin", type=float, default=None, help="sim.skin (package only)")
    opts = ap.parse_args(argv)
    import taichi as ti

    from taichi_pbf.solver import Simulation

    n = int(opts.n)
    over = {"sim.skin": opts.skin} if opts.skin is not None else None
    sim = Simulation(matched_config(n, overrides=over), driver="parallel")
    sim.step(opts.warmup)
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
