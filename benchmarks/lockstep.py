"""Before against after in lock step: two processes, one per side (a tree, or a setting), step
the same case chunk by chunk and take turns, so that the machine's slow spells fall on both.

    python benchmarks/lockstep.py --before HEAD                  # working tree vs HEAD, 10^5 tank
    python benchmarks/lockstep.py --before HEAD~3 --n 1e6 --chunks 16
    python benchmarks/lockstep.py --patch --before HEAD          # the 128-particle patch
    python benchmarks/lockstep.py --set-after sim.skin=0.4       # one tree, two settings
    python benchmarks/lockstep.py --before HEAD --after HEAD     # A/A: the method's resolution

Why: on a shared 2-core VM one code's rate moves 2x over minutes (2.2-4.3 M particle-steps/s
at 10^5 in one sitting, 2026-12-25), so a run before and a run after cannot show a 5% change.
Here each side keeps its simulation in its own process; the sides step `--steps` steps in
turns (ABBA: A B B A A B ...), every chunk timed on its own (`ti.sync`), and the figure is the
median of the after/before ratios of the chunk pairs, which a slow spell of a few seconds moves
little. The case starts from the same state on both sides (the bench's lattice tank at `--n`,
as `bench.py` sets it up, or the embedded defaults, which are `configs/patch.yaml`), and the
ratios are also reported per quarter of the run, because a change can help in one regime (a
settling lattice) and cost in another (a sloshing tank).

A side is a tree: `--before REV` / `--after REV` export that commit with `git archive` into a
temporary folder; by default after is this working tree and before is the same tree (then only
`--set-before` / `--set-after` differ). The child process imports `taichi_pbf` from its side's
tree (PYTHONPATH) and this script's case setup. Each side has an offline cache of its own, and
the steps before the first timed chunk (`--warmup`) compile or load the kernels.

Prints one line per quarter and `LOCKSTEP_JSON {...}`. Lower than 1 means after is faster.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from main_job import export  # noqa: E402  (git archive of a rev, shared with main_job.py)


def child(n: int, steps: int, warmup: int, overrides: dict) -> None:
    """One side: build the case, step `warmup` steps, then one chunk of `steps` per line read,
    answering with its seconds."""
    import taichi as ti

    from taichi_pbf.config import Config
    from taichi_pbf.errors import ConfigError
    from taichi_pbf.solver import Simulation

    try:
        if n:
            from bench_workers import matched_config

            cfg = matched_config(n, overrides=overrides)
        else:  # the embedded defaults are configs/patch.yaml
            cfg = Config().replace({"sim.arch": "cpu", **overrides})
    except ConfigError as err:
        print(f"lockstep: {err}", file=sys.stderr)
        sys.exit(2)
    sim = Simulation(cfg)
    sim.step(warmup)
    ti.sync()
    print(f"ready {sim.n}", flush=True)
    for _ in sys.stdin:
        t = time.perf_counter()
        sim.step(steps)
        ti.sync()
        print(time.perf_counter() - t, flush=True)


def start(tree: Path, n: int, steps: int, warmup: int, overrides: dict, cache: Path):
    env = dict(os.environ, PYTHONPATH=str(tree), TI_OFFLINE_CACHE_FILE_PATH=str(cache))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--n", str(n), "--steps",
           str(steps), "--warmup", str(warmup), "--overrides", json.dumps(overrides)]
    proc = subprocess.Popen(cmd, cwd=tree, env=env, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.startswith("ready"):
            return proc, int(line.split()[1])
    raise SystemExit(f"lockstep: the side in {tree} failed before its first chunk "
                     f"(exit status {proc.wait()})")


def chunk(proc) -> float:
    proc.stdin.write("go\n")
    proc.stdin.flush()
    line = proc.stdout.readline()
    if not line:
        raise SystemExit(f"lockstep: a side stopped mid-run (exit status {proc.wait()})")
    return float(line)


def summary(before: list[float], after: list[float], steps: int, n: int) -> dict:
    ratios = [a / b for b, a in zip(before, after, strict=True)]
    quarter = max(1, len(ratios) // 4)
    parts = [ratios[q * quarter:(q + 1) * quarter] for q in range(4)
             if ratios[q * quarter:(q + 1) * quarter]]
    return {"median_ratio": statistics.median(ratios),
            "total_ratio": sum(after) / sum(before),
            "quarters": [statistics.median(p) for p in parts],
            "best_before": steps * n / min(before), "best_after": steps * n / min(after),
            "ratios": ratios}


def main(argv=None) -> int:
    from bench import parse_set  # bench.py's --ours-set syntax (a JSON value, else a string)

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", help="git rev for the before side (default: this tree)")
    ap.add_argument("--after", help="git rev for the after side (default: this working tree)")
    ap.add_argument("--set-before", type=parse_set, action="append", default=[],
                    metavar="KEY=VALUE")
    ap.add_argument("--set-after", type=parse_set, action="append", default=[],
                    metavar="KEY=VALUE")
    ap.add_argument("--n", type=lambda v: int(float(v)), default=100_000,
                    help="particles of the bench's tank (default 1e5)")
    ap.add_argument("--patch", action="store_true", help="configs/patch.yaml's scene instead")
    ap.add_argument("--steps", type=int, default=None,
                    help="steps per chunk (default: about 0.1 s of stepping)")
    ap.add_argument("--chunks", type=int, default=40, help="chunks per side")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--json", type=Path, help="also write the record here")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--overrides", default="{}", help=argparse.SUPPRESS)
    opts = ap.parse_args(argv)
    n = 0 if opts.patch else opts.n
    sets = {"before": dict(opts.set_before), "after": dict(opts.set_after)}
    steps = opts.steps or (2000 if opts.patch else max(1, round(4e5 / opts.n)))
    if opts.child:
        child(n, steps, opts.warmup, json.loads(opts.overrides))
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="lockstep_"))
    try:
        trees = [export(rev, tmp / name) if rev else ROOT
                 for name, rev in (("before", opts.before), ("after", opts.after))]
        sides = [start(tree, n, steps, opts.warmup, sets[name], tmp / f"cache_{name}")
                 for tree, name in zip(trees, ("before", "after"), strict=True)]
        particles = sides[0][1]
        times: list[list[float]] = [[], []]
        for c in range(opts.chunks):
            for side in ((0, 1), (1, 0))[c % 2]:
                times[side].append(chunk(sides[side][0]))
        for proc, _ in sides:
            proc.stdin.close()
            proc.wait()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rec = summary(times[0], times[1], steps, particles)
    rec.update(before=opts.before or "this tree", after=opts.after or "this working tree",
               set_before=sets["before"], set_after=sets["after"],
               case="patch" if opts.patch else f"tank {particles}", particles=particles,
               steps_per_chunk=steps, chunks=opts.chunks, warmup=opts.warmup,
               times_before=times[0], times_after=times[1])
    for q, r in enumerate(rec["quarters"]):
        lo = opts.warmup + q * (opts.chunks // 4) * steps
        print(f"quarter {q + 1} (from step {lo}): after/before {r:.3f}")
    print(f"{rec['case']}, {opts.chunks} chunks of {steps} steps a side: median after/before "
          f"{rec['median_ratio']:.3f}, all chunks {rec['total_ratio']:.3f}; best chunks "
          f"{rec['best_before'] / 1e6:.2f} M -> {rec['best_after'] / 1e6:.2f} M particle-steps/s")
    if opts.json:
        opts.json.write_text(json.dumps(rec, indent=1))
    print("LOCKSTEP_JSON " + json.dumps({k: v for k, v in rec.items()
                                          if k not in ("ratios", "times_before", "times_after")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
