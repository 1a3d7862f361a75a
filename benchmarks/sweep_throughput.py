"""Sweep throughput: N runs of the default patch batched in one simulation, against the same N
runs done one after another in this process (and, on request, in worker processes).

    python benchmarks/sweep_throughput.py                       # 64 runs x 180 frames
    python benchmarks/sweep_throughput.py --runs 16 --frames 60 --previews off
    python benchmarks/sweep_throughput.py --executors sequential,batched,processes --workers 2

Each measurement is a whole `run_sweep` into a fresh folder (validation, runs, summary, plots,
contact sheet); the table gives runs/s of the execute phase (the runs and their folders) and
of the whole sweep. Taichi is initialised and the kernels loaded by an untimed one-run sweep
first. The runs of every executor are checked to give bit-identical LED frames.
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
from taichi_pbf.sweep import load_spec, run_sweep  # noqa: E402


def spec(runs: int, frames: int, previews: bool) -> dict:
    return {
        "base": str(ROOT / "configs" / "patch.yaml"),
        "set": {"output.frames": frames, "render.height": 96, "render.stride": 2},
        # N patches that differ only in k (every run costs the same as the default patch)
        "grid": {"sim.tensile_k": [round(0.02 * i / max(1, runs - 1), 8) for i in range(runs)]},
        "metrics": ["flicker", "compression_mean", "mean_ma"],
        "previews": previews,
        "contact": {"size": 64, "frames": 24},
    }


def measure(name, sweep, executor, workers, root: Path) -> dict:
    out = root / f"{name}-{executor}"
    t = time.perf_counter()
    res = run_sweep(sweep, out, executor=executor, workers=workers, progress=False)
    wall = time.perf_counter() - t
    n = len(sweep.runs)
    c = res.counts
    if c["done"] != n:
        raise SystemExit(f"{executor}: {c}")
    ex = res.timings["execute"]
    return {"executor": executor, "previews": sweep.previews, "runs": n,
            "execute_s": round(ex, 3), "total_s": round(wall, 3),
            "report_s": res.timings["report"], "runs_per_s": round(n / ex, 2),
            "runs_per_s_total": round(n / wall, 2), "out": str(out)}


def same_leds(a: Path, b: Path, sweep) -> bool:
    return all(np.array_equal(np.load(a / r.run_id / "leds.npz")["rgb"],
                              np.load(b / r.run_id / "leds.npz")["rgb"]) for r in sweep.runs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--frames", type=int, default=180)
    ap.add_argument("--previews", default="off,on", help="off, on or off,on")
    ap.add_argument("--executors", default="sequential,batched",
                    help="comma list of sequential, batched, processes")
    ap.add_argument("--workers", type=int, default=2, help="for processes")
    ap.add_argument("--json", help="write the record here")
    ap.add_argument("--keep", help="keep the sweep folders under this folder")
    args = ap.parse_args(argv)
    runtime.init("cpu")
    executors = args.executors.split(",")
    load0 = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        warm = load_spec(spec(1, 2, False), name="warm")
        run_sweep(warm, root / "warm", executor="sequential", progress=False)
        for mode in args.previews.split(","):
            previews = mode == "on"
            sweep = load_spec(spec(args.runs, args.frames, previews), name="bench")
            done = []
            for ex in executors:
                r = measure(f"previews-{mode}", sweep, ex, args.workers if ex == "processes"
                            else None, root)
                rows.append(r)
                done.append(r)
                print(f"previews {mode:3}  {ex:10}  {r['runs']} runs  execute {r['execute_s']:7.2f}"
                      f" s = {r['runs_per_s']:6.2f} runs/s   whole sweep {r['total_s']:7.2f} s = "
                      f"{r['runs_per_s_total']:6.2f} runs/s", flush=True)
            ref = Path(done[0]["out"])
            for r in done[1:]:
                r["identical_leds_to_" + done[0]["executor"]] = same_leds(ref, Path(r["out"]),
                                                                          sweep)
            by = {r["executor"]: r for r in done}
            if "sequential" in by and "batched" in by:
                b, s = by["batched"], by["sequential"]
                same = all(v for r in done for k, v in r.items() if k.startswith("identical"))
                print(f"  batched / sequential: {b['runs_per_s'] / s['runs_per_s']:.2f}x "
                      f"(execute), {b['runs_per_s_total'] / s['runs_per_s_total']:.2f}x "
                      f"(whole sweep); identical LED frames: {same}")
    record = {"runs": args.runs, "frames": args.frames, "results": rows,
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform()},
              "loadavg_before": load0, "loadavg_after": os.getloadavg()}
    print(f"load average before {load0[0]:.2f}, after {os.getloadavg()[0]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
