"""How far two code paths of the solver drift apart: max |x_a - x_b| after n steps, next to
how far one rounding of the start (every coordinate moved by one ulp) drifts the same run.

    python scripts/path_spread.py [--steps 1,10,60]

The numbers behind the tolerances of tests/test_solver.py (docs/reproducibility.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", default="1,10,60")
    args = ap.parse_args()
    from taichi_pbf import runtime
    from taichi_pbf.config import Config
    from taichi_pbf.solver import Simulation, drivers, tables
    from taichi_pbf.solver.tables import INT

    runtime.init("cpu")
    every = tuple(sorted({f"sim.{k}" for keys in (*tables.COMPILED_IN.values(),
                                                  *tables.COMPILED_IN_INT.values())
                          for k in keys}))
    print(f"math {runtime.math_mode()}")
    for n in (int(s) for s in args.steps.split(",")):
        cfg = Config()
        ref = Simulation(cfg)
        ref.step(n)
        x0 = ref.positions()
        nudged = Simulation(cfg)
        start = nudged.positions()
        nudged.set_state(np.nextafter(start, np.float32(np.inf)), nudged.velocities())
        nudged.step(n)
        noc = Simulation(cfg, varying=every)
        noc.step(n)
        scan = Simulation(cfg)
        simi = scan._simi.to_numpy()
        simi[:, INT.width] = 2
        scan._simi.from_numpy(simi)
        drivers.relist(scan._width, *scan._arrays())
        scan.step(n)
        par = Simulation(cfg, driver="parallel")
        par.step(n)
        row = {"one-ulp start": nudged, "no constants": noc, "cell scan": scan, "parallel": par}
        print(n, "  ".join(f"{k}: {np.abs(s.positions() - x0).max():.3g}"
                          for k, s in row.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
