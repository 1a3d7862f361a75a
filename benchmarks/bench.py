"""taichi-pbf benchmark suite: throughput against Taichi's own pbf2d example, the 128-particle
patch, a batched sweep of patches, and start-up time.

    python benchmarks/bench.py                       # full suite (~5-10 min on 2 cores)
    python benchmarks/bench.py --quick               # smoke test, < 60 s
    python benchmarks/bench.py --sizes 1200,1e5 --skip patch,batch,startup
    python benchmarks/bench.py --markdown BENCHMARKS.md          # run, then write the page
    python benchmarks/bench.py --from-json benchmarks/results.json --markdown BENCHMARKS.md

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
import peer_pbf2d  # noqa: E402  (the peer's geometry, shared with the taichi-pbf problem)

MARK = "BENCH_JSON "
ROOFLINE_LOW = 25e6  # particle-steps/s, low end of docs/performance.md (10^5, 5 iterations)
RUST_PATCH_STEPS = 5474.0  # steps/s, Rust firmware, 128 particles, 1 core (docs/performance.md)
DESIGN_PEER = {1200: 0.59e6, 100000: 1.40e6, 1000000: 1.30e6}  # docs/performance.md

FULL_SIZES = [1200, 10_000, 100_000, 1_000_000]
FULL_STEPS = {1200: 2500, 10_000: 350, 100_000: 40, 1_000_000: 8}
BATCH = 256
TARGETS = {  # the project's goals (the solver-throughput issue), checked in the table
    1200: ("ratio", 5.0), 10_000: ("ratio", 5.0), 100_000: ("ratio", 5.0),
    1_000_000: ("ratio", 5.0), "patch": ("steps_per_s", 50000.0), "batch": ("rate", 10e6),
    "startup_warm": ("s", 1.5),
}


def default_steps(n: int) -> int:
    return FULL_STEPS.get(n, max(5, min(5000, round(3.5e6 / n))))


def warmup_steps(n: int) -> int:
    return 2 if n >= 500_000 else 3


# ---------------------------------------------------------------------------------------------
# The same problem for taichi-pbf


def matched_config(n: int, arch: str = "cpu", overrides: dict | None = None):
    """taichi-pbf's config for the peer's problem at n particles: the same tank interior (the
    peer confines particles `wall_margin` = 0.3 inside its boundary, so our box is 0.6 smaller
    and shifted by 0.3), the same block of particles on the same lattice (spacing 0.8 h = 0.88),
    h = 1.1, 5 iterations, |g| = 9.8, tensile k = 0.001 (the peer's corrK; dq = 0.3 h and n = 4
    are both codes' defaults), and mass / rest_density = spacing^2 so that the rest spacing
    sqrt(mass / rest_density) is the peer's lattice spacing. One thing differs: dt = 0.01, not
    the peer's 1/20. With h only 1.25 lattice spacings, taichi-pbf's stiff constraint (eps 1e-6,
    the seed's) blows up at dt = 0.05 (and at 0.02 in the 10^4 tank) and collapses into a dense
    heap, while the peer's soft one (eps 100, 3D constants) lets its fluid compress instead; dt
    does not change the work of a step, and at 0.01 our fluid stays at rest density in every
    case (the neighbour counts and densities are reported)."""
    from taichi_pbf.config import Config

    g = peer_pbf2d.geometry(n)
    h, margin = 1.1, 0.3
    sp = 0.8 * h
    nx, rows = g["num_particles_x"], g["rows"]
    bw, bh = g["boundary"]
    # The peer's particle (i, j) sits at offs + (i, j) sp; a fill centres particles in cells.
    offs = ((bw - sp * nx) * 0.5, bh * 0.02)
    lower = [offs[0] - margin - 0.5 * sp, offs[1] - margin - 0.5 * sp]
    upper = [lower[0] + (nx + 0.5) * sp, lower[1] + (rows + 0.5) * sp]
    values = {
        "sim.arch": arch, "sim.box": [bw - 2 * margin, bh - 2 * margin], "sim.h": h,
        "sim.iterations": 5, "sim.dt": 0.01, "sim.mass": sp * sp, "sim.rest_density": 1.0,
        "sim.tensile_k": 0.001, "gravity.magnitude": 9.8, "gravity.angle": -90.0,
        "scene.blocks": [], "scene.fills": [{"lower": lower, "upper": upper, "n": n}],
    }
    values.update(overrides or {})
    return Config().replace(values)


# ---------------------------------------------------------------------------------------------
# Workers (run in subprocesses; each prints one MARK line)


def _split(steps: int, chunks: int) -> list[int]:
    chunks = max(1, min(chunks, steps))
    base, extra = divmod(steps, chunks)
    return [base + (1 if i < extra else 0) for i in range(chunks)]


def _timed_chunks(sim, ti, chunk_steps: list[int]) -> list[float]:
    times = []
    for k in chunk_steps:
        t0 = time.perf_counter()
        sim.step(k)
        ti.sync()
        times.append(time.perf_counter() - t0)
    return times


def _neighbours(sim) -> float:
    return sim.diagnostics().neighbours_mean


def worker_size(args) -> dict:
    t_start = time.perf_counter()
    from taichi_pbf.errors import SimulationError
    from taichi_pbf.solver import Simulation

    cfg = matched_config(args.n, args.arch, json.loads(args.overrides))
    sim = Simulation(cfg)
    import taichi as ti

    t_init = time.perf_counter()
    out = {"solver": "taichi-pbf", "n": args.n, "steps": args.steps, "warmup": args.warmup,
           "arch": args.arch, "config": {k: v for k, v in cfg.to_dict()["sim"].items()},
           "gravity": cfg.gravity.magnitude, "overrides": json.loads(args.overrides)}
    try:
        sim.step(1)
        ti.sync()
        t_first = time.perf_counter()
        if args.warmup > 1:
            sim.step(args.warmup - 1)
        ti.sync()
        out["chunk_steps"] = _split(args.steps, args.chunks)
        out["chunk_seconds"] = _timed_chunks(sim, ti, out["chunk_steps"])
        out["first_step_s"] = t_first - t_init
    except SimulationError as err:
        out["error"] = f"SimulationError: {err}"
    out["import_init_s"] = t_init - t_start
    nb = _neighbours(sim)
    try:
        d = sim.diagnostics()
        out["stats"] = {"neighbours_mean": nb, "density_mean": d.density_mean,
                        "compression_max": d.compression_max, "failed": bool(sim.failed()[0])}
    except Exception as err:  # a diverged run may not measure
        out["stats"] = {"neighbours_mean": nb, "error": repr(err)}
    return out


def _time_steps(sim, args, t_start: float) -> dict:
    """First step (compile or cache load), warm-up, then the timed chunks of args.steps."""
    import taichi as ti

    t_init = time.perf_counter()
    sim.step(1)
    ti.sync()
    t_first = time.perf_counter()
    sim.step(max(1, args.warmup))
    chunk_steps = _split(args.steps, args.chunks)
    return {"solver": "taichi-pbf", "n": sim.n, "steps": args.steps, "arch": args.arch,
            "chunk_steps": chunk_steps, "chunk_seconds": _timed_chunks(sim, ti, chunk_steps),
            "import_init_s": t_init - t_start, "first_step_s": t_first - t_init}


def worker_patch(args) -> dict:
    t_start = time.perf_counter()
    import taichi as ti

    from taichi_pbf.config import Config
    from taichi_pbf.solver import Simulation

    sim = Simulation(Config().replace({"sim.arch": args.arch}))
    out = _time_steps(sim, args, t_start)
    # One step per call, as a frame-by-frame driver with live gravity would call it.
    single = max(1, args.steps // 20)
    t0 = time.perf_counter()
    for _ in range(single):
        sim.step(1)
    ti.sync()
    t_single = time.perf_counter() - t0
    return {**out, "single_step_calls": single, "single_step_seconds": t_single,
            "iterations": sim.configs[0].sim.iterations,
            "stats": {"neighbours_mean": _neighbours(sim),
                      "density_mean": sim.diagnostics().density_mean,
                      "failed": bool(sim.failed()[0])}}


def worker_batch(args) -> dict:
    t_start = time.perf_counter()
    import numpy as np

    from taichi_pbf.config import Config
    from taichi_pbf.solver import Simulation

    ks = np.linspace(0.0, 0.02, args.batch)
    base = Config().replace({"sim.arch": args.arch})
    sim = Simulation([base.replace({"sim.tensile_k": float(k)}) for k in ks])
    return {**_time_steps(sim, args, t_start), "batch": args.batch,
            "tensile_k": [float(ks[0]), float(ks[-1])],
            "stats": {"neighbours_mean": _neighbours(sim), "failed": int(sim.failed().sum())}}


WORKERS = {"size": worker_size, "patch": worker_patch, "batch": worker_batch}

STARTUP_SNIPPET = ("import time; from taichi_pbf.config import Config; "
                   "from taichi_pbf.solver import Simulation; "
                   "Simulation(Config().replace({{'sim.arch': {arch!r}}})).step(1); "
                   f"print({MARK!r} + repr(time.time()), flush=True)")


# ---------------------------------------------------------------------------------------------
# Orchestration


def _env(cache: Path) -> dict:
    env = dict(os.environ)
    env["TI_OFFLINE_CACHE_FILE_PATH"] = str(cache)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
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


def rates(rec: dict, particles: int | None = None) -> dict:
    """Best-chunk and mean particle-steps/s (and steps/s) of a worker record."""
    if not rec or "chunk_seconds" not in rec:
        return {}
    n = particles or rec["n"]
    per = [k / t for k, t in zip(rec["chunk_steps"], rec["chunk_seconds"], strict=True) if t > 0]
    total = sum(rec["chunk_steps"]) / sum(rec["chunk_seconds"])
    return {"steps_per_s": max(per), "steps_per_s_mean": total, "rate": max(per) * n,
            "rate_mean": total * n}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_suite(opts) -> dict:
    py = sys.executable
    me = str(Path(__file__).resolve())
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
            if "peer" not in opts.skip:
                _log(f"peer pbf2d   N={n:,} steps={steps} ...")
                case["peer"] = _spawn([py, peer, "--n", str(n), "--steps", str(steps),
                                       "--warmup", warm, "--chunks", chunks, "--arch", opts.arch],
                                      peer_cache, opts.timeout)
            _log(f"taichi-pbf   N={n:,} steps={steps} ...")
            case["ours"] = _spawn([py, me, "--worker", "size", "--n", str(n), "--steps",
                                   str(steps), "--warmup", warm, "--chunks", chunks, "--arch",
                                   opts.arch, "--overrides", overrides], cache, opts.timeout)
            _finish_case(case)
            result["cases"].append(case)
            _log("  " + _brief(case))
        if "patch" not in opts.skip:
            steps = opts.patch_steps or (3000 if opts.quick else 60000)
            _log(f"patch        N=128 steps={steps} ...")
            case = {"case": "patch 128 (Config())", "kind": "patch", "n": 128, "steps": steps}
            case["ours"] = _spawn([py, me, "--worker", "patch", "--steps", str(steps),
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
            case["ours"] = _spawn([py, me, "--worker", "batch", "--batch", str(b), "--steps",
                                   str(steps), "--warmup", "10", "--chunks", chunks, "--arch",
                                   opts.arch], cache, opts.timeout)
            _finish_case(case)
            result["cases"].append(case)
            _log("  " + _brief(case))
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
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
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
    return {"nproc": usable, "cpu_count": os.cpu_count(), "cpu_model": model,
            "platform": platform.platform(), "python": platform.python_version(),
            "taichi": version("taichi"), "numpy": version("numpy"),
            "mem_total_gib": _mem_total_gib()}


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
# Reporting


def _fmt_rate(v) -> str:
    if v is None:
        return "—"
    if v >= 1e6:
        return f"{v / 1e6:.2f} M"
    if v >= 1e3:
        return f"{v / 1e3:.1f} k"
    return f"{v:.0f}"


def _fmt_s(v) -> str:
    return "—" if v is None else f"{v:.2f} s"


def _brief(case: dict) -> str:
    o, p = case.get("ours_rates") or {}, case.get("peer_rates") or {}
    errs = [f"{who}: {case[who]['error']}" for who in ("ours", "peer")
            if isinstance(case.get(who), dict) and "error" in case[who]]
    ratio = case.get("ratio")
    s = (f"{case['case']}: taichi-pbf {_fmt_rate(o.get('rate'))} p-steps/s, peer "
         f"{_fmt_rate(p.get('rate'))}, ratio " + ("—" if ratio is None else f"{ratio:.2f}"))
    return s + ("  [" + "; ".join(errs) + "]" if errs else "")


def _target(case: dict) -> str:
    key = case["n"] if case["kind"] == "size" else case["kind"]
    if case["kind"] == "batch" and case.get("batch") != BATCH:
        return "—"
    if key not in TARGETS:
        return "—"
    what, goal = TARGETS[key]
    o = case.get("ours_rates") or {}
    if what == "ratio":
        have, text = case.get("ratio"), f">= {goal:g}x peer"
    elif what == "steps_per_s":
        have, text = o.get("steps_per_s"), f">= {goal:,.0f} steps/s"
    else:
        have, text = o.get("rate"), f">= {goal / 1e6:g} M"
    if have is None:
        return text
    return f"{text}: {'met' if have >= goal else 'not met'}"


def table_rows(result: dict) -> list[list[str]]:
    rows = []
    for c in result["cases"]:
        o, p = c.get("ours_rates") or {}, c.get("peer_rates") or {}
        ours_rec, peer_rec = c.get("ours") or {}, c.get("peer") or {}
        if c["kind"] == "patch":
            peer_cell = f"{_fmt_rate(RUST_PATCH_STEPS * 128)} (Rust ref., documented)"
        else:
            peer_cell = _fmt_rate(p.get("rate")) if "peer" in c else "—"
        ratio = c.get("ratio")
        frac = c.get("roofline_fraction")
        rho = (ours_rec.get("stats") or {}).get("density_mean")
        nb_o = (ours_rec.get("stats") or {}).get("neighbours_mean")
        nb_p = (peer_rec.get("stats") or {}).get("neighbours_mean")
        first = [ours_rec.get("first_step_s"), peer_rec.get("first_step_s")]
        rows.append([
            c["case"], f"{c['n']:,}", f"{c['steps']:,}",
            _fmt_rate(o.get("rate")) + (" ERR" if "error" in ours_rec else ""),
            _fmt_rate(o.get("steps_per_s")),
            peer_cell + (" ERR" if "error" in peer_rec else ""),
            "—" if ratio is None else f"{ratio:.2f}x",
            "—" if frac is None else f"{100 * frac:.0f}%",
            " / ".join("—" if v is None else f"{v:.1f}" for v in nb_o_p(nb_o, nb_p, c)),
            "—" if rho is None else f"{rho:.2f}",
            " / ".join("—" if v is None else f"{v:.2f}" for v in first[: 2 if "peer" in c else 1]),
            _target(c),
        ])
    return rows


def nb_o_p(nb_o, nb_p, case):
    return [nb_o, nb_p] if "peer" in case else [nb_o]


HEADER = ["case", "N", "steps", "taichi-pbf p-steps/s", "taichi-pbf steps/s", "peer p-steps/s",
          "ratio", "of roofline (25 M)", "neighbours ours / peer", "rho/rho0 ours",
          "first step s ours / peer",
          "target"]


def text_table(result: dict) -> str:
    rows = [HEADER] + table_rows(result)
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for key, what in (("startup", "Simulation(Config()).step(1), process start -> first step"),
                      ("startup_cli", "taichi-pbf run configs/patch.yaml --frames 2, "
                                      "process start -> exit")):
        st = result.get(key)
        if not st:
            continue
        if "error" in st:
            lines.append(f"start-up ({what}): {st['error']} {' | '.join(st.get('tail', []))}")
            continue
        line = (f"start-up ({what}): cold {_fmt_s(st['cold_s'])}, warm {_fmt_s(st['warm_s'])} "
                f"(median of {len(st['runs']) - 1}; best {_fmt_s(st['warm_best_s'])})")
        if key == "startup":
            line += f"; target warm < 1.5 s: {'met' if st['warm_s'] < 1.5 else 'not met'}"
        lines += ["" if key == "startup" else None, line]
    lines = [ln for ln in lines if ln is not None]
    for c in result["cases"]:
        for who in ("ours", "peer"):
            rec = c.get(who)
            if isinstance(rec, dict) and "error" in rec:
                tail = " | ".join(rec.get("tail", []))
                lines.append(f"{c['case']} ({who}): {rec['error']} {tail}")
    return "\n".join(lines)


def markdown(result: dict) -> str:
    m = result["machine"]
    rows = [HEADER] + table_rows(result)
    md = ["# Benchmarks", "",
          "Generated by `benchmarks/bench.py` from its JSON output; do not edit by hand "
          "(regenerate with `python benchmarks/bench.py --from-json benchmarks/results.json "
          "--markdown BENCHMARKS.md`). Method and caveats: `benchmarks/README.md`.", "",
          f"- **Date**: {result['date']}",
          f"- **Command**: `{result['command']}`",
          f"- **Machine**: {m['nproc']} usable cores (nproc), {m['cpu_model']}, "
          f"{m.get('mem_total_gib')} GiB; {m['platform']}",
          f"- **Software**: taichi {m['taichi']}, numpy {m['numpy']}, Python {m['python']}; "
          f"arch `{result['arch']}`",
          f"- **Code**: commit {result['git'].get('commit')}"
          + (" with uncommitted changes in taichi_pbf/" if result["git"].get("solver_modified")
             else ""),
          f"- **Load average** before / after: "
          f"{' '.join(f'{v:.2f}' for v in result['load_average_before'])} / "
          f"{' '.join(f'{v:.2f}' for v in result['load_average_after'])} "
          "(the machine is shared; rates are the best of the timed chunks)", ""]
    md.append("| " + " | ".join(rows[0]) + " |")
    md.append("|" + "|".join(" --- " for _ in rows[0]) + "|")
    md += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    md.append("")
    st, cli = result.get("startup"), result.get("startup_cli")
    if st and "error" not in st:
        md += ["**Start-up**: process start to first step completed of", "",
               f"    {st['command']}", ""]
        if cli and "error" not in cli:
            md += ["and, the CLI, process start to exit (it also reads the YAML, samples, "
                   "renders and writes a run folder):", "", f"    {cli['command']}", ""]
        md += ["| offline cache | python -c ... step(1) |"
               + (" taichi-pbf run, 2 frames |" if cli and "error" not in cli else ""),
               "| --- | --- |" + (" --- |" if cli and "error" not in cli else "")]
        for label, k in (("cold (empty `TI_OFFLINE_CACHE_FILE_PATH`)", "cold_s"),
                         (f"warm (same cache, median of {len(st['runs']) - 1})", "warm_s")):
            row = f"| {label} | {st[k]:.2f} s |"
            if cli and "error" not in cli:
                row += f" {cli[k]:.2f} s |"
            md.append(row)
        md += ["", f"Target warm < 1.5 s (first step): "
               f"{'met' if st['warm_s'] < 1.5 else 'not met'}.", ""]
    md += ["**Columns.** p-steps/s = particle-steps per second (particles x steps / s), best "
           "timed chunk. *ratio* = taichi-pbf / peer (for the patch: taichi-pbf steps/s over "
           f"the reference Rust firmware's documented {RUST_PATCH_STEPS:,.0f} steps/s on one "
           "core, docs/performance.md — quoted, not measured here). *of roofline* = taichi-pbf's "
           "rate over 25 M particle-steps/s, the low end of docs/performance.md's 25-65 M "
           "estimate, which "
           "was worked out for 10^5 particles at 5 iterations (applied to the other 5-iteration "
           "sizes as a yardstick). *neighbours* = mean neighbour-list length per particle at "
           "the end of the run (a measure of the work per particle: the two codes settle at "
           "different packings). *rho/rho0 ours* = taichi-pbf's mean density over rest density at "
           "the end (about 1 for a settled tank; far above 1 means the fluid collapsed). "
           "*first step* = the first step's time in its process, i.e. "
           "kernel compilation or offline-cache load.", ""]
    notes = case_notes(result)
    if notes:
        md += ["**Notes from this run.**", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(md)


def case_notes(result: dict) -> list[str]:
    notes = []
    for c in result["cases"]:
        o = c.get("ours") or {}
        p = c.get("peer") or {}
        so, sp = o.get("stats") or {}, p.get("stats") or {}
        if c["kind"] == "size":
            if so.get("density_mean") is not None and so["density_mean"] > 1.5:
                notes.append(f"{c['case']}: taichi-pbf's fluid is not at rest density at the "
                             f"end (mean rho/rho0 = {so['density_mean']:.2f}, "
                             f"{so.get('neighbours_mean') or 0:.0f} neighbours per particle): "
                             "it collapsed (at the peer's dt = 0.05 it does; this run's dt is "
                             "printed with the config), so its rate is for a much heavier "
                             "neighbour load than the peer's.")
            if sp.get("cell_overflow"):
                notes.append(f"{c['case']}: the peer's per-cell capacity overflowed "
                             f"({sp['cell_occupancy_max']} > 100), which it does not check.")
            if sp.get("at_neighbour_cap"):
                notes.append(f"{c['case']}: {sp['at_neighbour_cap']} peer particles hit its "
                             "100-neighbour cap (lists silently truncated).")
            if c["n"] in DESIGN_PEER and c.get("peer_rates"):
                notes.append(f"{c['case']}: peer measured {_fmt_rate(c['peer_rates']['rate'])}"
                             f" p-steps/s here vs {_fmt_rate(DESIGN_PEER[c['n']])} in "
                             "docs/performance.md.")
        for who, label in (("ours", "taichi-pbf"), ("peer", "peer")):
            rec = c.get(who) or {}
            if rec.get("chunk_seconds"):
                per = [k / t for k, t in zip(rec["chunk_steps"], rec["chunk_seconds"],
                                             strict=True)]
                if max(per) > 2 * min(per):
                    notes.append(f"{c['case']}: {label}'s steps/s changed over the timed chunks "
                                 f"({', '.join(f'{v:,.1f}' for v in per)}): the best chunk "
                                 "overstates the whole run (mean "
                                 f"{_fmt_rate(rates(rec, c['n'])['rate_mean'])} p-steps/s).")
        if c["kind"] == "patch" and c.get("ours_rates", {}).get("single_call_steps_per_s"):
            notes.append(f"{c['case']}: {c['ours_rates']['single_call_steps_per_s']:,.0f} "
                         "steps/s when called one step at a time (`step(1)` in a loop) vs "
                         f"{c['ours_rates']['steps_per_s']:,.0f} for `step(n)`.")
        if c["kind"] == "batch" and so.get("failed"):
            notes.append(f"{c['case']}: {so['failed']} of {c['batch']} simulations diverged.")
    return notes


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
    ap.add_argument("--skip", default="", help="comma-separated: peer,patch,batch,startup")
    ap.add_argument("--steps", type=int, default=None, help="steps for every size (override)")
    ap.add_argument("--patch-steps", type=int, default=None)
    ap.add_argument("--batch", type=int, default=None, help=f"patches in the batch ({BATCH})")
    ap.add_argument("--batch-steps", type=int, default=None)
    ap.add_argument("--chunks", type=int, default=3, help="timed chunks per measurement")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per subprocess")
    ap.add_argument("--ours-set", type=parse_set, action="append", default=[],
                    metavar="KEY=VALUE", help="extra taichi-pbf config override for the sizes "
                    "(e.g. sim.max_speed=5); recorded in the JSON")
    # Internal: worker mode (one measurement in this process).
    ap.add_argument("--worker", choices=sorted(WORKERS), help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=1200, help=argparse.SUPPRESS)
    ap.add_argument("--warmup", type=int, default=3, help=argparse.SUPPRESS)
    ap.add_argument("--overrides", default="{}", help=argparse.SUPPRESS)
    opts = ap.parse_args(argv)

    if opts.worker:
        if opts.steps is None:
            opts.steps = default_steps(opts.n)
        opts.batch = opts.batch or BATCH
        print(MARK + json.dumps(WORKERS[opts.worker](opts)), flush=True)
        return 0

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
