"""Drive Taichi's own 2D PBF example (`examples/simulation/pbf2d.py` in the installed wheel)
headless, as the benchmark's peer.

Nothing of the example is copied into this repository: at run time its source is read from the
installed taichi package, a handful of module-level constants are rewritten textually (arch,
tank size, particle count), the result is written to a temporary file and imported under a name
other than "__main__", so its `main()` (which opens a ti.GUI window) never runs. Each rewrite
must match exactly once, so a changed example fails loudly instead of being measured wrongly.

Run one size per process (the example calls `ti.init` at import and its field sizes are fixed
when the fields materialise):

    python benchmarks/peer_pbf2d.py --n 100000 --steps 50

prints one line `BENCH_JSON {...}` with the timings.

Scaling: the example's own problem is 1,200 particles (60 x 20 on a square lattice of spacing
0.8 h = 0.88) in an 80 x 40 tank. For N particles the tank and the block are scaled by
s = sqrt(N / 1200): tank 80 s x 40 s, block round(sqrt(3 N)) particles wide (N = 1200 gives the
example exactly). The example's right wall ("board") oscillates when `move_board()` is called
each frame; the benchmark keeps it fixed (a static tank, like taichi-pbf's) unless
`--move-board` is given.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import re
import sys
import tempfile
import time
from pathlib import Path

EXAMPLE = Path("examples") / "simulation" / "pbf2d.py"
WALL_MARGIN = "particle_radius_in_world"  # the example confines particles this far inside


def example_path() -> Path:
    """Path of pbf2d.py inside the installed taichi wheel (taichi is imported lazily: the
    caller may still want to set TI_* environment variables)."""
    spec = importlib.util.find_spec("taichi")
    if spec is None or spec.origin is None:
        raise SystemExit("taichi is not installed")
    path = Path(spec.origin).parent / EXAMPLE
    if not path.is_file():
        raise SystemExit(f"{path}: Taichi's pbf2d example is not in this wheel")
    return path


def geometry(n: int) -> dict:
    """The example's problem scaled to n particles (see the module docstring)."""
    s = math.sqrt(n / 1200.0)
    nx = max(1, round(math.sqrt(3.0 * n)))
    return {"scale": s, "screen_res": (800.0 * s, 400.0 * s), "boundary": (80.0 * s, 40.0 * s),
            "num_particles_x": nx, "rows": math.ceil(n / nx), "num_particles": n}


def _sub_once(pattern: str, repl: str, text: str) -> str:
    new, count = re.subn(pattern, repl, text, flags=re.MULTILINE)
    if count != 1:
        raise SystemExit(f"pbf2d.py: expected exactly one match of {pattern!r}, found {count}; "
                         "the example changed, update benchmarks/peer_pbf2d.py")
    return new


def patched_source(n: int, arch: str) -> str:
    """The example's source with arch, tank size and particle count rewritten (same line count,
    so the kernels' source lines, which Taichi re-parses, are untouched)."""
    src = example_path().read_text()
    g = geometry(n)
    src = _sub_once(r"^ti\.init\(arch=ti\.gpu\)$", f"ti.init(arch=ti.{arch})", src)
    src = _sub_once(r"^screen_res = \(800, 400\)$",
                    f"screen_res = ({g['screen_res'][0]!r}, {g['screen_res'][1]!r})", src)
    src = _sub_once(r"^num_particles_x = 60$", f"num_particles_x = {g['num_particles_x']}", src)
    src = _sub_once(r"^num_particles = num_particles_x \* 20$", f"num_particles = {n}", src)
    return src


def load(n: int, arch: str = "cpu", workdir: str | None = None):
    """Import the patched example as module `pbf2d_peer` (this runs its ti.init)."""
    src = patched_source(n, arch)
    workdir = workdir or tempfile.mkdtemp(prefix="pbf2d_peer_")
    path = Path(workdir) / "pbf2d_peer.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("pbf2d_peer", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["pbf2d_peer"] = mod
    spec.loader.exec_module(mod)
    return mod


def parameters(mod) -> dict:
    """What the example actually runs with, read back from the loaded module."""
    return {
        "num_particles": mod.num_particles, "num_particles_x": mod.num_particles_x,
        "boundary": list(mod.boundary), "grid_size": list(mod.grid_size),
        "cell_size": mod.cell_size, "h": mod.h_, "neighbor_radius": mod.neighbor_radius,
        "lattice_spacing": mod.h_ * 0.8,  # `delta = h_ * 0.8` in init_particles
        "time_delta": mod.time_delta, "iterations": mod.pbf_num_iters, "mass": mod.mass,
        "rho0": mod.rho0, "lambda_epsilon": mod.lambda_epsilon, "corrK": mod.corrK,
        "corr_deltaQ_coeff": mod.corr_deltaQ_coeff, "gravity": [0.0, -9.8],
        "wall_margin": getattr(mod, WALL_MARGIN),
        "max_num_neighbors": mod.max_num_neighbors,
        "max_num_particles_per_cell": mod.max_num_particles_per_cell,
    }


def stats(mod) -> dict:
    """Neighbour and cell occupancy after the run, against the example's fixed capacities
    (the example truncates neighbour lists at max_num_neighbors silently and does not check the
    per-cell capacity at all)."""
    import numpy as np

    nb = mod.particle_num_neighbors.to_numpy()
    cells = mod.grid_num_particles.to_numpy()
    pos = mod.positions.to_numpy()
    return {
        "neighbours_mean": float(nb.mean()), "neighbours_max": int(nb.max()),
        "at_neighbour_cap": int((nb >= mod.max_num_neighbors).sum()),
        "cell_occupancy_max": int(cells.max()),
        "cell_overflow": bool(cells.max() > mod.max_num_particles_per_cell),
        "finite": bool(np.isfinite(pos).all()),
    }


def run(n: int, steps: int, warmup: int, chunks: int, arch: str, move_board: bool) -> dict:
    t_start = time.perf_counter()
    mod = load(n, arch)
    import taichi as ti

    t_import = time.perf_counter()

    def step():
        if move_board:
            mod.move_board()
        mod.run_pbf()

    mod.init_particles()
    step()  # first step: compiles (or loads from the offline cache) every kernel
    ti.sync()
    t_first = time.perf_counter()
    for _ in range(warmup - 1):
        step()
    ti.sync()
    chunk_steps = _split(steps, chunks)
    times = []
    for k in chunk_steps:
        t0 = time.perf_counter()
        for _ in range(k):
            step()
        ti.sync()
        times.append(time.perf_counter() - t0)
    return {
        "solver": "pbf2d", "n": n, "steps": steps, "warmup": warmup, "arch": arch,
        "move_board": move_board, "chunk_steps": chunk_steps, "chunk_seconds": times,
        "import_init_s": t_import - t_start, "first_step_s": t_first - t_import,
        "parameters": parameters(mod), "stats": stats(mod),
        "taichi": ".".join(str(v) for v in ti.__version__),
    }


def _split(steps: int, chunks: int) -> list[int]:
    chunks = max(1, min(chunks, steps))
    base, extra = divmod(steps, chunks)
    return [base + (1 if i < extra else 0) for i in range(chunks)]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1200, help="particles (1200 = the example's own)")
    ap.add_argument("--steps", type=int, default=200, help="timed steps")
    ap.add_argument("--warmup", type=int, default=3, help="untimed steps first (>= 1)")
    ap.add_argument("--chunks", type=int, default=3, help="timed chunks (best one is reported)")
    ap.add_argument("--arch", default="cpu", choices=("cpu", "cuda", "vulkan"))
    ap.add_argument("--move-board", action="store_true",
                    help="call the example's move_board() every step (oscillating right wall)")
    args = ap.parse_args(argv)
    os.environ.setdefault("TI_LOG_LEVEL", "warn")
    out = run(args.n, args.steps, max(1, args.warmup), args.chunks, args.arch, args.move_board)
    print("BENCH_JSON " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
