"""What the default run's kernels cost before its first frames: Taichi's front end and the
offline cache (or the compile, with --cold).

    python benchmarks/first_frames.py [--cold] [--config configs/patch.yaml] [--repeat 3]

Each sitting is a fresh process (Taichi keeps compiled kernels per process): `Simulation` of
the config (its table kernels), then a readback, two steps and a readback (the per-frame
kernel and the measurement), timed apart. --cold points TI_OFFLINE_CACHE_FILE_PATH at an empty
folder for every sitting. To compare two commits, run it from both trees in turns.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sitting(config: str) -> None:
    sys.path.insert(0, str(ROOT))
    from taichi_pbf import runtime

    runtime.init("cpu")
    from taichi_pbf.config import load_config
    from taichi_pbf.solver import Simulation

    cfg = load_config(config)
    t0 = time.perf_counter()
    sim = Simulation([cfg], checked=True)
    t1 = time.perf_counter()
    sim.positions(0)
    sim.step(2)
    sim.positions(0)
    t2 = time.perf_counter()
    print(f"Simulation {t1 - t0:.3f} s, first frames {t2 - t1:.3f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "patch.yaml"))
    ap.add_argument("--cold", action="store_true", help="an empty offline cache each sitting")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sitting", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sitting:
        sitting(args.config)
        return 0
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ)
            if args.cold:
                env["TI_OFFLINE_CACHE_FILE_PATH"] = cache
            out = subprocess.run([sys.executable, __file__, "--sitting", "--config", args.config],
                                 env=env, capture_output=True, text=True, check=True).stdout
        print(out.strip().splitlines()[-1])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
