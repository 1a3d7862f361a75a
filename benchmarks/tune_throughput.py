"""How fast `taichi-pbf tune` evaluates trials, and where a trial's time goes.

    python benchmarks/tune_throughput.py [--batch 64] [--trials 128] [--frames 180,420] [--json OUT]

1. For each trial window of `--frames` (180: the patch's first 3 s, the window tune trials had
   before; 420: its whole 7 s script, the window configs/tune_splash.yaml's trials run now),
   one batch of `--batch` trials of the patch (configs/patch.yaml at its dt 0.01; tensile_k,
   iterations, restitution and xsph spread over the batch) evaluated as a tune evaluates them:
   one batched Simulation, the run loop's readback and LED stage, the look metrics, the
   summary. Reported per trial: setup, simulate, readback, LEDs, look, summary.
2. A whole tune of `--trials` trials in batches of `--batch` at the last window (NSGA-II,
   SQLite in a temporary folder, no report): trials per second including asking and telling
   Optuna.
The kernels are compiled (or loaded from Taichi's cache) by a small warm-up batch first.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_pbf import runtime  # noqa: E402
from taichi_pbf.config import load_config  # noqa: E402


def patch_batch(n: int, frames: int = 180):
    base = load_config(ROOT / "configs" / "patch.yaml", [f"output.frames={frames}"])
    rng = np.random.default_rng(0)
    return [base.replace({"sim.tensile_k": float(rng.uniform(0, 0.04)),
                          "sim.iterations": int(rng.integers(1, 4)),
                          "sim.restitution": float(rng.uniform(0.2, 0.8)),
                          "sim.xsph": float(rng.uniform(0, 0.03))}) for _ in range(n)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--trials", type=int, default=128)
    ap.add_argument("--frames", default="180,420", help="trial windows, frames (comma-separated)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    runtime.init("cpu")
    from taichi_pbf.tune import load_tune_spec, run_tune
    from taichi_pbf.tune.study import evaluate

    t = time.perf_counter()
    evaluate(patch_batch(2, frames=10))  # compile or load the kernels
    warm = time.perf_counter() - t

    windows = [int(f) for f in args.frames.split(",")]
    keys = ["setup", "simulate", "readback", "leds", "look", "summary"]
    per_window = {}
    for frames in windows:
        cfgs = patch_batch(args.batch, frames)
        steps = int(round(frames / cfgs[0].render.fps / cfgs[0].sim.dt))
        t, cpu = time.perf_counter(), time.process_time()
        outcomes = evaluate(cfgs)
        wall, cpu = time.perf_counter() - t, time.process_time() - cpu
        split = {k: float(np.mean([o["clock"][k] for o in outcomes])) for k in keys}
        failed = sum(o["status"] != "done" for o in outcomes)
        print(f"batch of {args.batch} patch trials ({frames / cfgs[0].render.fps:g} s, {frames} "
              f"frames, {steps} steps each): {wall:.2f} s wall, {wall / args.batch * 1e3:.1f} ms "
              f"a trial, {args.batch / wall:.1f} trials/s ({failed} failed); CPU {cpu:.2f} s, "
              f"{cpu / args.batch * 1e3:.1f} ms a trial (load average "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
        print("  per trial: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in split.items()))
        per_window[frames] = {"frames": frames, "steps": steps, "batch_wall_s": round(wall, 3),
                              "batch_cpu_s": round(cpu, 3),
                              "ms_per_trial": round(wall / args.batch * 1e3, 1),
                              "trials_per_s_evaluate": round(args.batch / wall, 2),
                              "split_ms": {k: round(v * 1e3, 2) for k, v in split.items()},
                              "load_average": round(os.getloadavg()[0], 2)}

    spec = {"base": str(ROOT / "configs" / "patch.yaml"),
            "set": {"output.frames": windows[-1], "render.gif": False},
            "params": {"sim.tensile_k": {"range": [0.0, 0.04]},
                       "sim.iterations": {"range": [1, 3]},
                       "sim.restitution": {"range": [0.2, 0.8]},
                       "sim.xsph": {"range": [0.0, 0.03]}},
            "objectives": [{"metric": "splash_rate", "goal": "max"},
                           {"metric": "surface_noise", "goal": "min"}],
            "constraints": [{"metric": "regime", "equals": "liquid"},
                            {"metric": "frame_ms", "max": 13.3}],
            "trials": args.trials, "batch_size": args.batch}
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        result = run_tune(load_tune_spec(spec, name="bench"), Path(tmp) / "t", progress=False,
                          report=False)
        tune_wall = time.perf_counter() - t
    tm = result.timings
    print(f"tune of {args.trials} trials of {windows[-1]} frames in batches of {args.batch} "
          "(NSGA-II, SQLite): "
          f"{tune_wall:.1f} s, {args.trials / tune_wall:.2f} trials/s; evaluating "
          f"{tm['evaluate_s']:.1f} s, asking and telling Optuna {tm['ask_tell_s']:.1f} s "
          f"({tm['ask_tell_s'] / args.trials * 1e3:.0f} ms a trial)")
    figures = {"batch": args.batch, "warmup_s": round(warm, 3),
               "windows": list(per_window.values()),
               "tune_frames": windows[-1], "tune_trials": args.trials,
               "tune_wall_s": round(tune_wall, 2),
               "tune_trials_per_s": round(args.trials / tune_wall, 3),
               "tune_evaluate_s": tm["evaluate_s"], "tune_ask_tell_s": tm["ask_tell_s"],
               "cpus": os.cpu_count(), "python": platform.python_version()}
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
