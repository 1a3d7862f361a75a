"""How fast `taichi-pbf tune` evaluates trials, and where a trial's time goes.

    python benchmarks/tune_throughput.py [--batch 64] [--trials 128] [--frames 180,420] [--json OUT]
    python benchmarks/tune_throughput.py --realisations 1,4 [--k-trials 16] [--k-frames 420]

1. For each trial window of `--frames` (180: the patch's first 3 s, the window tune trials had
   before; 420: its whole 7 s script, the window configs/tune_splash.yaml's trials run now),
   one batch of `--batch` trials of the patch (configs/patch.yaml at its dt 0.01; tensile_k,
   iterations, restitution and xsph spread over the batch) evaluated as a tune evaluates them:
   one batched Simulation, the run loop's readback and LED stage, the look metrics, the
   summary. Reported per trial: setup, simulate, readback, LEDs, look, summary.
2. A whole tune of `--trials` trials in batches of `--batch` at the last window (NSGA-II,
   SQLite in a temporary folder, no report): trials per second including asking and telling
   Optuna.
3. With --realisations 1,4 (and then only this): trials per second when every trial runs in
   K realisations (realisations.count), for each K in one run, one after the other on the
   same machine: the same --k-trials trials of configs/tune_splash.yaml's space (its first,
   random batch: the same parameters for every K), each K's K x trials simulations as one
   batched simulation. Measured twice per K: without the pruner (the batched simulation's own
   cost) and with the spec's pruner. The ratio K=4 / K=1 of the cost a trial is printed;
   without batching it would be 4. (Asking and telling Optuna, ~20 ms a trial, is left out.)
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
    ap.add_argument("--realisations", help="K values to compare (e.g. 1,4): section 3 only")
    ap.add_argument("--k-trials", type=int, default=16, help="trials for section 3")
    ap.add_argument("--k-frames", type=int, default=420, help="trial window for section 3")
    ap.add_argument("--repeat", type=int, default=2, help="sittings of section 3, interleaved")
    args = ap.parse_args()
    runtime.init("cpu")
    if args.realisations:
        return realisations_section(args)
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


def realisations_section(args) -> int:
    import copy

    from taichi_pbf.firmware.cost import frame_ms
    from taichi_pbf.inputs import read_yaml_lines
    from taichi_pbf.tune import load_tune_spec
    from taichi_pbf.tune.study import _ask_batch, distributions, evaluate, open_study, prune_rules

    ks = [int(k) for k in args.realisations.split(",")]
    raw, _ = read_yaml_lines(ROOT / "configs" / "tune_splash.yaml", "tune spec")
    raw = copy.deepcopy(raw)
    raw["base"] = str(ROOT / "configs" / "patch.yaml")
    raw["set"] = {"output.frames": args.k_frames}
    # The trials: the spec's own random first batch (its sampler, its seed), asked 8 times as
    # large, and the first --k-trials of them within the frame budget (a tune never runs the
    # others); the same trials for every K.
    spec1 = load_tune_spec(dict(raw, realisations={"count": 1}), name="kbench")
    with tempfile.TemporaryDirectory() as tmp:
        study = open_study(spec1, f"sqlite:///{Path(tmp) / 'ask.db'}")
        raw_batch = dict(raw, batch_size=8 * args.k_trials, realisations={"count": 1})
        asker = load_tune_spec(raw_batch, name="kbench")
        asked = _ask_batch(asker, study, distributions(spec1), "bench", 0,
                           8 * args.k_trials)
    values = [v for _, v in asked if frame_ms(spec1.config(v))["worst_ms"] <= 13.3]
    values = values[:args.k_trials]
    t = time.perf_counter()  # warm-up: the kernels of a batch of these trials, 10 frames
    evaluate([spec1.config(v).replace({"output.frames": 10}) for v in values[:2]] * 2,
             tuple(distributions(spec1)))
    print(f"warm-up {time.perf_counter() - t:.1f} s; {len(values)} trials of {args.k_frames} "
          f"frames within the frame budget; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores")
    rows = []
    for k in ks * args.repeat:  # K=1, K=4, K=1, K=4: the machine's load drifts
        spec = load_tune_spec(dict(raw, realisations={"count": k}), name=f"kbench{k}")
        cfgs, groups = [], []
        for v in values:
            reals = spec.trial_configs(spec.config(v))
            groups.append(list(range(len(cfgs), len(cfgs) + len(reals))))
            cfgs += reals
        row = {"k": k, "trials": len(values), "simulations": len(cfgs)}
        for label, prune in (("plain", None), ("pruned", prune_rules(spec))):
            t, cpu = time.perf_counter(), time.process_time()
            outcomes = evaluate(cfgs, tuple(distributions(spec)), groups, prune)
            wall, cpu = time.perf_counter() - t, time.process_time() - cpu
            stopped = sum(any(outcomes[i]["status"] == "pruned" for i in g) for g in groups)
            row[label] = {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
                          "s_per_trial": round(wall / len(values), 3),
                          "trials_per_s": round(len(values) / wall, 3),
                          "trials_pruned": stopped,
                          "load_average": round(os.getloadavg()[0], 2)}
            print(f"K={k} {label:6s}: {len(values)} trials ({len(cfgs)} simulations, one "
                  f"batched simulation) in {wall:.1f} s wall, {row[label]['trials_per_s']:.3f} "
                  f"trials/s, {wall / len(values):.2f} s a trial (CPU {cpu:.1f} s; "
                  f"{stopped} trials pruned; load {os.getloadavg()[0]:.1f})")
        rows.append(row)
    lo, hi = min(ks), max(ks)
    for label in ("plain", "pruned"):
        for rep in range(args.repeat):
            a = [r for r in rows if r["k"] == lo][rep]
            b = [r for r in rows if r["k"] == hi][rep]
            print(f"{label}, sitting {rep + 1}: a trial at K={hi} costs "
                  f"{b[label]['s_per_trial'] / a[label]['s_per_trial']:.2f}x one at K={lo} "
                  f"(unbatched: {hi / lo:.0f}x); trials/s {b[label]['trials_per_s']:.3f} "
                  f"against {a[label]['trials_per_s']:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"realisations": rows, "frames": args.k_frames,
                                               "cpus": os.cpu_count()}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
