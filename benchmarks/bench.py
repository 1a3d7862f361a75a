"""taichi-pbf benchmark suite: throughput against Taichi's own pbf2d example, the 128-particle
patch, a batched sweep of patches, and start-up time.

    python benchmarks/bench.py                       # full suite (~5-10 min on 2 cores)
    python benchmarks/bench.py --quick               # smoke test, < 60 s
    python benchmarks/bench.py --sizes 1200,1e5 --skip patch,batch,startup
    python benchmarks/bench.py --markdown BENCHMARKS.md          # run, then write the page
    python benchmarks/bench.py --from-json benchmarks/results.json --markdown BENCHMARKS.md
    python benchmarks/bench.py --arch vulkan --quick   # another backend (see BENCHMARKS.md)

This file runs the suite; the measurements are benchmarks/bench_workers.py (one per subprocess)
and the tables benchmarks/bench_report.py.

Every measurement runs in a subprocess of its own (`ti.init` is once per process, and the peer's
field sizes are fixed at materialisation), so each pays its own start-up; start-up and the first
step (compile, or offline-cache load) are reported apart from the timed steps. The timed steps
are split into chunks and the best chunk is the headline rate (the machine is shared and noisy);
the mean over all timed steps is kept in the JSON too. All subprocesses of one suite share a
fresh Taichi offline cache (TI_OFFLINE_CACHE_FILE_PATH; one for taichi-pbf, one for the peer), so
the first taichi-pbf process compiles and later ones load from the cache; the peer's kernels bake
the field sizes in, so each of its sizes compiles anew. The start-up case uses a cache of its own:
empty (cold), then reused (warm).

See benchmarks/README.md for what is matched between taichi-pbf and the peer.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
import llvm_target  # noqa: E402
from bench_report import (  # noqa: E402
    DESIGN_PEER,
    ROOFLINE_LOW,
    RUST_PATCH_STEPS,
    _brief,
    _fmt_s,
    markdown,
    rates,
    text_table,
)
from bench_workers import (  # noqa: E402
    BATCH,
    MARK,
    STARTUP_SNIPPET,
    default_steps,
    warmup_steps,
)

WORKER_SCRIPT = HERE / "bench_workers.py"
FULL_SIZES = [1200, 10_000, 100_000, 1_000_000]



# ---------------------------------------------------------------------------------------------
# Orchestration


def _env(cache: Path) -> dict:
    env = dict(os.environ)
    env["TI_OFFLINE_CACHE_FILE_PATH"] = str(cache)
    # A PYTHONPATH given by the caller comes first: `PYTHONPATH=old/checkout python
    # benchmarks/bench.py` must measure the old checkout's package, not this tree's.
    env["PYTHONPATH"] = os.pathsep.join(p for p in (env.get("PYTHONPATH", ""), str(ROOT)) if p)
    env.setdefault("TI_LOG_LEVEL", "warn")
    return env


def _spawn(cmd: list[str], cache: Path, timeout: float) -> dict:
    """Run a worker; return its MARK json (or an error record)."""
    cache_was_empty = not any(cache.iterdir()) if cache.exists() else True
    t0 = time.time()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=_env(cache), capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s", "cmd": shlex.join(cmd)}
    wall = time.time() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(MARK)]
    if proc.returncode != 0 or not lines:
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-15:]
        return {"error": f"exit {proc.returncode}", "tail": tail, "cmd": shlex.join(cmd)}
    out = json.loads(lines[-1][len(MARK):])
    out["process_wall_s"] = wall
    out["cache_was_empty"] = cache_was_empty
    return out


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_suite(opts) -> dict:
    py = sys.executable
    me = str(WORKER_SCRIPT)
    peer = str(HERE / "peer_pbf2d.py")
    tmp = Path(tempfile.mkdtemp(prefix="taichi_pbf_bench_"))
    cache = tmp / "ticache"  # taichi-pbf's processes share one cache, the peer's another
    peer_cache = tmp / "ticache_peer"
    cache.mkdir()
    peer_cache.mkdir()
    chunks = str(opts.chunks)
    result = {"machine": machine_info(), "date": _dt.datetime.now().astimezone().isoformat(
        timespec="seconds"), "command": opts.command, "arch": opts.arch, "quick": opts.quick,
        "git": git_info(), "cases": [], "startup": None,
        "load_average_before": list(os.getloadavg())}
    overrides = json.dumps(dict(opts.ours_set))
    try:
        for n in opts.sizes:
            steps = opts.steps or (100 if opts.quick else default_steps(n))
            warm = str(warmup_steps(n))
            case = {"case": f"pbf2d {n:,}" if n != 1200 else "pbf2d 1,200 (example's own)",
                    "kind": "size", "n": n, "steps": steps, "warmup": int(warm)}
            # Rounds alternate the peer and taichi-pbf, so that a slow spell of the machine
            # (shared: the same code measured 2x apart within an hour) falls on both; each
            # side's headline is its best round.
            rounds = []
            for r in range(opts.rounds):
                got = {}
                if "peer" not in opts.skip:
                    _log(f"peer pbf2d   N={n:,} steps={steps} round {r + 1}/{opts.rounds} ...")
                    got["peer"] = _spawn([py, peer, "--n", str(n), "--steps", str(steps),
                                          "--warmup", warm, "--chunks", chunks, "--arch",
                                          opts.arch], peer_cache, opts.timeout)
                _log(f"taichi-pbf   N={n:,} steps={steps} round {r + 1}/{opts.rounds} ...")
                got["ours"] = _spawn([py, me, "size", "--n", str(n), "--steps",
                                      str(steps), "--warmup", warm, "--chunks", chunks, "--arch",
                                      opts.arch, "--overrides", overrides], cache, opts.timeout)
                rounds.append(got)
            for who in ("peer", "ours"):
                if who in rounds[0]:
                    case[who] = _best([g[who] for g in rounds])
            case["rounds"] = [{who: (rates(g.get(who)) or {}).get("rate") for who in g}
                              for g in rounds]
            _finish_case(case)
            result["cases"].append(case)
            _log("  " + _brief(case))
        if "patch" not in opts.skip:
            steps = opts.patch_steps or (3000 if opts.quick else 60000)
            _log(f"patch        N=128 steps={steps} ...")
            case = {"case": "patch 128 (Config())", "kind": "patch", "n": 128, "steps": steps}
            case["ours"] = _spawn([py, me, "patch", "--steps", str(steps),
                                   "--warmup", "100", "--chunks", chunks, "--arch", opts.arch],
                                  cache, opts.timeout)
            _finish_case(case)
            result["cases"].append(case)
            _log("  " + _brief(case))
        if "batch" not in opts.skip:
            b = opts.batch or (16 if opts.quick else BATCH)
            steps = opts.batch_steps or (100 if opts.quick else 1000)
            _log(f"batch        {b} x 128 steps={steps} ...")
            case = {"case": f"batch {b} x patch", "kind": "batch", "n": 128 * b, "steps": steps,
                    "batch": b}
            case["ours"] = _spawn([py, me, "batch", "--batch", str(b), "--steps",
                                   str(steps), "--warmup", "10", "--chunks", chunks, "--arch",
                                   opts.arch], cache, opts.timeout)
            _finish_case(case)
            result["cases"].append(case)
            _log("  " + _brief(case))
        if "bandwidth" not in opts.skip:
            _log("bandwidth    Taichi triad, memory and cache ...")
            n = (1 << 24) if opts.quick else (1 << 25)  # 192 or 384 MiB: past any cache
            result["bandwidth"] = _spawn([py, me, "bandwidth", "--n", str(n), "--arch",
                                          opts.arch], cache, opts.timeout)
            result["bandwidth"]["llc_bytes"] = _llc_bytes()
            _log(f"  {result['bandwidth'].get('memory_gb_per_s', 0):.1f} GB/s memory, "
                 f"{result['bandwidth'].get('cache_gb_per_s', 0):.1f} GB/s cache")
        if "startup" not in opts.skip:
            _log("start-up     cold + warm ...")
            result["startup"] = startup(tmp / "startup_cache", opts.arch,
                                        1 if opts.quick else 3, opts.timeout)
            _log(f"  cold {_fmt_s(result['startup'].get('cold_s'))}, warm "
                 f"{_fmt_s(result['startup'].get('warm_s'))}")
            if (ROOT / "taichi_pbf" / "cli.py").is_file() and (ROOT / "configs" / "patch.yaml"
                                                              ).is_file():
                _log("start-up     taichi-pbf run (CLI), cold + warm ...")
                result["startup_cli"] = startup_cli(tmp / "startup_cli_cache", opts.arch,
                                                    1 if opts.quick else 3, opts.timeout, tmp)
                _log(f"  cold {_fmt_s(result['startup_cli'].get('cold_s'))}, warm "
                     f"{_fmt_s(result['startup_cli'].get('warm_s'))}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result["load_average_after"] = list(os.getloadavg())
    return result


def _llc_bytes() -> int:
    """The last-level cache's size (Linux sysfs; 0 where unknown)."""
    best = 0
    for index in Path("/sys/devices/system/cpu/cpu0/cache").glob("index*"):
        try:
            text = (index / "size").read_text().strip()
        except OSError:
            continue
        unit = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(text[-1:], 1)
        best = max(best, int(text.rstrip("KMG")) * unit)
    return best


def _best(records: list[dict]) -> dict:
    """The record of the fastest round (an error record only if every round failed)."""
    ok = [r for r in records if rates(r)]
    return max(ok, key=lambda r: rates(r)["rate"]) if ok else records[-1]


def _finish_case(case: dict) -> None:
    ours = rates(case.get("ours"))
    peer = rates(case.get("peer"))
    case["ours_rates"], case["peer_rates"] = ours, peer
    if case["kind"] == "patch" and ours:
        case["reference"] = {"steps_per_s": RUST_PATCH_STEPS, "rate": RUST_PATCH_STEPS * 128,
                             "source": "reference Rust firmware, 1 core (docs/performance.md, "
                                       "documented, not measured here)"}
        case["ratio"] = ours["steps_per_s"] / RUST_PATCH_STEPS
        rec = case["ours"]
        if rec.get("single_step_seconds"):
            ours["single_call_steps_per_s"] = rec["single_step_calls"] / rec["single_step_seconds"]
    elif ours and peer:
        case["ratio"] = ours["rate"] / peer["rate"]
    if case["kind"] == "size" and ours:
        case["roofline_fraction"] = ours["rate"] / ROOFLINE_LOW
    if case["kind"] == "size" and case["n"] in DESIGN_PEER:
        case["design_peer_rate"] = DESIGN_PEER[case["n"]]


def startup(cache: Path, arch: str, warm_runs: int, timeout: float) -> dict:
    """Process start to first step completed, cold (empty offline cache) and warm (the same cache
    again): `python -c "...; Simulation(Config()).step(1)"`."""
    snippet = STARTUP_SNIPPET.format(arch=arch)
    out = _startup_runs([sys.executable, "-c", snippet], cache, warm_runs, timeout, marked=True)
    out["command"] = f'python -c "{snippet}"'
    return out


def startup_cli(cache: Path, arch: str, warm_runs: int, timeout: float, workdir: Path) -> dict:
    """`taichi-pbf run configs/patch.yaml --frames 2` (frame 0 is the initial state, so 2 frames
    are 2 steps) from process start to exit (it also loads
    the YAML, samples, renders and writes its run folder), cold and warm like `startup`."""
    cmd = [sys.executable, "-m", "taichi_pbf", "run", "configs/patch.yaml", "--frames", "2",
           "--quiet", "--arch", arch, "--out", str(workdir / "cli_run")]
    out = _startup_runs(cmd, cache, warm_runs, timeout, marked=False)
    out["command"] = (f"taichi-pbf run configs/patch.yaml --frames 2 --quiet --arch {arch} "
                      "--out <tmp>")
    return out


def _startup_runs(cmd, cache: Path, warm_runs: int, timeout: float, marked: bool) -> dict:
    cache.mkdir(parents=True, exist_ok=True)
    runs = []
    for i in range(1 + warm_runs):
        t0 = time.time()
        try:
            proc = subprocess.run(cmd, cwd=ROOT, env=_env(cache), capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"error": "timed out", "runs": runs}
        t_exit = time.time() - t0
        marks = [ln for ln in proc.stdout.splitlines() if ln.startswith(MARK)]
        if proc.returncode != 0 or (marked and not marks):
            return {"error": f"exit {proc.returncode}",
                    "tail": (proc.stdout + proc.stderr).strip().splitlines()[-15:], "runs": runs}
        done = float(marks[-1][len(MARK):]) - t0 if marked else t_exit
        runs.append({"cache": "cold" if i == 0 else "warm", "first_step_s": done,
                     "exit_s": t_exit})
    warm = sorted(r["first_step_s"] for r in runs[1:])
    return {"runs": runs, "cold_s": runs[0]["first_step_s"],
            "warm_s": warm[len(warm) // 2] if warm else None,
            "warm_best_s": warm[0] if warm else None,
            "until": "first step done" if marked else "process exit",
            "env": "TI_OFFLINE_CACHE_FILE_PATH=<fresh temporary folder>"}


# ---------------------------------------------------------------------------------------------
# Machine description


def machine_info() -> dict:
    model, mhz = "unknown", None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and model == "unknown":
                model = line.split(":", 1)[1].strip()
            elif line.startswith("cpu MHz") and mhz is None:
                mhz = float(line.split(":", 1)[1])
    except (OSError, ValueError):
        pass

    def version(pkg):
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {"nproc": usable, "cpu_count": os.cpu_count(), "cpu_model": model, "cpu_mhz": mhz,
            "platform": platform.platform(), "python": platform.python_version(),
            "taichi": version("taichi"), "numpy": version("numpy"),
            "mem_total_gib": _mem_total_gib(),
            # What Taichi's LLVM vectorises for here (llvm_target.py): the per-CPU difference.
            "llvm_target": llvm_target.probe()}


def _mem_total_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def git_info() -> dict:
    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True,
                                  timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {"commit": git("rev-parse", "--short", "HEAD") or None,
            "solver_modified": bool(git("status", "--porcelain", "--", "taichi_pbf"))}


# ---------------------------------------------------------------------------------------------


def parse_sizes(text: str) -> list[int]:
    if text.strip().lower() in ("", "none"):
        return []
    return [int(float(v)) for v in text.split(",") if v.strip()]


def parse_set(text: str):
    key, _, value = text.partition("=")
    if not key or not _:
        raise argparse.ArgumentTypeError(f"{text}: expected key=value, e.g. sim.max_speed=5")
    try:
        value = json.loads(value)
    except json.JSONDecodeError:
        pass
    return key.strip(), value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=parse_sizes, default=None,
                    help="particle counts vs the peer, comma-separated (default "
                         "1200,1e4,1e5,1e6; --quick: 1200; none: no size cases)")
    ap.add_argument("--quick", action="store_true", help="tiny version for a smoke test (< 60 s)")
    ap.add_argument("--arch", default="cpu", choices=("cpu", "cuda", "vulkan"))
    ap.add_argument("--out", type=Path, default=HERE / "results.json", help="JSON output")
    ap.add_argument("--markdown", type=Path, default=None, help="also write this markdown page")
    ap.add_argument("--from-json", type=Path, default=None,
                    help="do not run: report (and --markdown) from an earlier JSON")
    ap.add_argument("--skip", default="",
                    help="comma-separated: peer,patch,batch,bandwidth,startup")
    ap.add_argument("--steps", type=int, default=None, help="steps for every size (override)")
    ap.add_argument("--patch-steps", type=int, default=None)
    ap.add_argument("--batch", type=int, default=None, help=f"patches in the batch ({BATCH})")
    ap.add_argument("--batch-steps", type=int, default=None)
    ap.add_argument("--chunks", type=int, default=3, help="timed chunks per measurement")
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternating peer / taichi-pbf rounds per size (the best of each counts)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per subprocess")
    ap.add_argument("--ours-set", type=parse_set, action="append", default=[],
                    metavar="KEY=VALUE", help="extra taichi-pbf config override for the sizes "
                    "(e.g. sim.max_speed=5); recorded in the JSON")
    opts = ap.parse_args(argv)

    if opts.from_json:
        result = json.loads(opts.from_json.read_text())
    else:
        opts.skip = {s.strip() for s in opts.skip.split(",") if s.strip()}
        if opts.sizes is None:
            opts.sizes = [1200] if opts.quick else FULL_SIZES
        opts.command = shlex.join(["python", "benchmarks/bench.py", *(argv or sys.argv[1:])])
        result = run_suite(opts)
        opts.out.parent.mkdir(parents=True, exist_ok=True)
        opts.out.write_text(json.dumps(result, indent=1) + "\n")
        _log(f"wrote {opts.out}")
    print(text_table(result))
    if opts.markdown:
        # Sections other scripts write (## Main job, ...) stay as they are.
        old = opts.markdown.read_text() if opts.markdown.exists() else ""
        tail = old[old.index("\n## ") + 1:] if "\n## " in old else ""
        opts.markdown.write_text(markdown(result) + "\n" + ("\n" + tail if tail else ""))
        _log(f"wrote {opts.markdown}")
    bad = [c for c in result["cases"] for w in ("ours", "peer")
           if isinstance(c.get(w), dict) and "error" in c[w]]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
