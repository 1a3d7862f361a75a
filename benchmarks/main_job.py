"""The main job: `taichi-pbf run configs/patch.yaml` (420 frames, every output written).

    python benchmarks/main_job.py                                  # this checkout
    python benchmarks/main_job.py --baseline f0d3817 --markdown BENCHMARKS.md
    python benchmarks/main_job.py --skip wall,sweep                # the stage table only

Three measurements:

- **wall**: the run as a subprocess, process start to exit, median of 5 with a warm Taichi
  offline cache (the cold run first), before and after taking turns run by run, and once with
  a cold cache (TI_OFFLINE_CACHE_FILE_PATH
  pointed at an empty temporary folder: Taichi 1.7.4 reads every ti.init option from a TI_<OPTION>
  variable, and runtime.init passes no path of its own).
- **stages**: the same frames driven in-process, every stage timed on its own with
  perf_counter: steps, diagnostics, readback, LED stage, field view (density sampling
  included), LED view, compositing (side by side with its caption) and encoding (the three GIF
  frames, encoded synchronously here; a run encodes them on background threads). Milliseconds
  per frame: summed over the run and divided by its 420 frames (the views are drawn every
  render.stride-th frame), and per drawn frame.
- **sweep**: benchmarks/sweep_throughput.py (64 default patch runs of 180 frames, batched),
  previews on and off; runs/s of the execute phase.

`--baseline REV` measures the same on another commit in the same invocation (its tree is
exported with `git archive` into a temporary folder and imported from there), so before and
after share the machine's mood. `--markdown FILE` replaces the "Main job" section of FILE (or
appends one), leaving the rest of the file alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = "configs/patch.yaml"
STAGES = ("steps", "diagnostics", "readback", "leds", "field_view", "led_view", "compose",
          "encode")
STAGE_NAMES = {"steps": "steps", "diagnostics": "diagnostics", "readback": "readback",
               "leds": "LED stage", "field_view": "field view (with density sampling)",
               "led_view": "LED view", "compose": "compositing (side by side, caption)",
               "encode": "encoding (3 GIF frames)"}
SECTION = "## Main job"


# ------------------------------------------------------------------------- stages, in-process
def stage_table(code: Path) -> dict:
    """Drive the patch's frames with every stage timed; runs in a process importing `code`."""
    sys.path.insert(0, str(code))
    os.chdir(code)
    import numpy as np

    import render
    from taichi_pbf import runtime
    from taichi_pbf.config import load_config
    from taichi_pbf.gravity import gravity_source
    from taichi_pbf.solver import Simulation

    # The preview writers' module, where this checkout has one (asked of the tree, not of the
    # import system: an editable install would hand over this checkout's module instead).
    if (Path(code) / "taichi_pbf" / "previews.py").exists():
        from taichi_pbf import previews as views_mod
    else:
        from taichi_pbf import run as views_mod

    from taichi_pbf.run import led_stage

    runtime.init("cpu")
    cfg = load_config(CONFIG)
    # One untimed frame first: kernels loaded, lookup tables and glyphs built.
    warm_sim, warm_stage = Simulation(cfg), led_stage(cfg)
    warm_sim.step(2)
    warm_sim.diagnostics(0)
    views = views_mod.Views(cfg, warm_stage, None)
    p, v = warm_sim.positions(0), warm_sim.velocities(0)
    _draw(views, p, v, 0, 0.0, warm_stage.frame(p, v), (0.0, -100.0))
    sim, stage = Simulation(cfg), led_stage(cfg)
    views = views_mod.Views(cfg, stage, None)
    source = gravity_source(cfg)
    fps, dt, stride = cfg.render.fps, cfg.sim.dt, cfg.render.stride
    clock = dict.fromkeys(STAGES, 0.0)
    drawn = 0
    with tempfile.TemporaryDirectory() as tmp:
        writers = [_gif_writer(render, views, Path(tmp) / n, fps / stride)
                   for n in ("field.gif", "leds.gif", "side_by_side.gif")]
        for f in range(cfg.output.frames):
            t0 = time.perf_counter()
            n = int(round(f / fps / dt)) - sim.steps
            if n > 0:
                sim.step(n, gravity=source.steps(sim.steps, n, dt))
            t1 = time.perf_counter()
            diag = sim.diagnostics(0)
            t2 = time.perf_counter()
            pos, vel = sim.positions(0), sim.velocities(0)
            t3 = time.perf_counter()
            led = stage.frame(pos, vel)
            t4 = time.perf_counter()
            clock["steps"] += t1 - t0
            clock["diagnostics"] += t2 - t1
            clock["readback"] += t3 - t2
            clock["leds"] += t4 - t3
            del diag
            if f % stride:
                continue
            drawn += 1
            g = source.at(np.array([sim.time]))[0]
            times, pics = _draw(views, pos, vel, f, sim.time, led, g)
            for k in ("field_view", "led_view", "compose"):
                clock[k] += times[k]
            t5 = time.perf_counter()
            for w, pic in zip(writers, pics, strict=True):
                w.append(pic)
            clock["encode"] += time.perf_counter() - t5
        for w in writers:
            w.close()
    frames = cfg.output.frames
    return {"frames": frames, "drawn": drawn,
            "ms_per_frame": {k: 1e3 * v / frames for k, v in clock.items()},
            "ms_per_drawn_frame": {k: 1e3 * v / drawn for k, v in clock.items()}}


def _gif_writer(render, views, path: Path, fps: float):
    """The GIF writer a run uses for this view (a fixed palette where the checkout has one)."""
    make = getattr(views, "gif_writer", None)
    return make(path.name, path, fps) if make else render.GifWriter(path, fps)


def _draw(views, pos, vel, index, t, led, gravity):
    """One frame's three pictures through the checkout's own drawing code (`field`, `leds`,
    `compose`, which every measured revision has), each step timed."""
    t0 = time.perf_counter()
    field_img = views.field(pos, vel, t, gravity)
    t1 = time.perf_counter()
    led_img = views.leds(led)
    t2 = time.perf_counter()
    both = views.compose(field_img, led_img, index, t, led)
    t3 = time.perf_counter()
    times = {"field_view": t1 - t0, "led_view": t2 - t1, "compose": t3 - t2}
    return times, (field_img, led_img, both)


# ---------------------------------------------------------------------------------- wall time
def wall_times(codes: list[Path], repeats: int = 5, bytecode: bool = False) -> list[dict]:
    """The default run as a subprocess, for each tree: a cold cache once, then warm (median of
    `repeats`). The trees take turns (cold runs first, then the warm runs alternating), so that
    a slow spell of the machine falls on before and after alike (it moved 1.3-1.4x within
    minutes here). `bytecode`: the runs may write Python's bytecode (PYTHONDONTWRITEBYTECODE
    removed from their environment: Python's default), so the cold run writes it and the warm
    runs read it."""
    def once(code, env, out):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "taichi_pbf", "run", CONFIG, "--out", out,
                        "--quiet"], cwd=code, env=env, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        clocks.append(_run_clock(Path(out), wall))
        return wall

    clocks: list[dict] = []

    with tempfile.TemporaryDirectory() as tmp:
        envs = [dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(Path(tmp) / f"ticache{k}"),
                     PYTHONPATH=str(code)) for k, code in enumerate(codes)]
        for env in envs if bytecode else []:
            env.pop("PYTHONDONTWRITEBYTECODE", None)
        cold = [once(code, env, str(Path(tmp) / f"cold{k}"))
                for k, (code, env) in enumerate(zip(codes, envs, strict=True))]
        warm: list[list[float]] = [[] for _ in codes]
        for i in range(repeats):
            for k, (code, env) in enumerate(zip(codes, envs, strict=True)):
                warm[k].append(once(code, env, str(Path(tmp) / f"warm{k}_{i}")))
    n = len(codes)
    warm_clocks = [clocks[n + k::n] for k in range(n)]  # the cold runs came first
    return [{"cold_s": c, "warm_s": statistics.median(w), "warm_all_s": w,
             "warm_clock_s": {key: statistics.median(r[key] for r in rs) for key in rs[0]}}
            for c, w, rs in zip(cold, warm, warm_clocks, strict=True)]


# Where a run's time goes, from the clock it keeps itself (metrics.json's wall_time_s): the
# process's wall time minus the run's own total is the interpreter, the imports, the config and
# the exit.
CLOCK_ROWS = (
    ("outside", "interpreter, imports, config, exit"),
    ("setup", "setup: ti.init, Simulation, its kernels' front end and cache load, "
              "the first list, the preview worker's start"),
    ("readback", "readback (and the first launch of a kernel that setup did not launch)"),
    ("simulate", "steps"),
    ("leds", "LED stage"),
    ("look", "look metrics"),
    ("render", "field view, hand-over to the preview worker"),
    ("write", "writes, waiting for the preview worker's GIFs"),
)


def _run_clock(out: Path, wall: float) -> dict:
    clock = json.loads((out / "metrics.json").read_text())["wall_time_s"]
    row = {key: float(clock.get(key, 0.0)) for key, _ in CLOCK_ROWS if key != "outside"}
    row["outside"] = wall - float(clock["total"])
    return row


# ------------------------------------------------------------------------------------- sweep
def sweep_throughput(code: Path) -> dict:
    script = code / "benchmarks" / "sweep_throughput.py"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep.json"
        env = dict(os.environ, PYTHONPATH=str(code))
        subprocess.run([sys.executable, str(script), "--executors", "batched", "--json",
                        str(out)], cwd=code, env=env, check=True, stdout=subprocess.DEVNULL)
        rec = json.loads(out.read_text())
    return {("on" if r["previews"] else "off"): r["runs_per_s"] for r in rec["results"]}


# --------------------------------------------------------------------------------- reporting
def measure(code: Path, skip: set[str]) -> dict:
    rec: dict = {"code": str(code)}
    if "stages" not in skip:
        out = subprocess.run([sys.executable, __file__, "--stages-json", str(code)],
                             check=True, capture_output=True, text=True).stdout
        rec["stages"] = json.loads(out.strip().splitlines()[-1])
    if "sweep" not in skip:
        rec["sweep"] = sweep_throughput(code)
    return rec


def export(rev: str, dest: Path) -> Path:
    """Commit `rev`'s tree into `dest` (git archive), or exit with git's reason."""
    dest.mkdir(parents=True, exist_ok=True)
    got = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True)
    if got.returncode:
        reason = got.stderr.decode(errors="replace").strip().splitlines()
        raise SystemExit(f"git archive {rev}: {reason[-1] if reason else 'failed'}")
    subprocess.run(["tar", "-x", "-C", str(dest)], input=got.stdout, check=True)
    return dest


def commit_of(rev: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True,
                          capture_output=True, text=True).stdout.strip()


def markdown(rec: dict) -> str:
    after, before = rec["after"], rec.get("before")
    lines = [SECTION, "",
             f"Generated by `python benchmarks/main_job.py {rec['args']}` "
             f"({rec['date']}; {rec['machine']}; load average before / after "
             f"{rec['load'][0]} / {rec['load'][1]}). The default run, `taichi-pbf run "
             f"{CONFIG}`: 420 frames, every output written. "
             + (f"Before: commit {before['commit']}; after: commit {after['commit']}"
                f"{' plus uncommitted changes' if rec.get('dirty') else ''}, measured in "
                f"the same invocation." if before else f"Commit {after['commit']}."),
             ""]
    if "stages" in after:
        cols = ["stage"] + (["before ms/frame"] if before else []) + ["ms/frame",
                                                                       "ms/drawn frame"]
        lines += ["**Stages** (in-process, ms per frame over the 420 frames; the views are "
                  "drawn every 2nd frame, so *ms/drawn frame* is per picture):", "",
                  "| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
        a, b = after["stages"], before["stages"] if before else None

        def row(name, key_set):
            cells = [name]
            if b:
                cells.append(f"{sum(b['ms_per_frame'][k] for k in key_set):.3f}")
            cells.append(f"{sum(a['ms_per_frame'][k] for k in key_set):.3f}")
            cells.append(f"{sum(a['ms_per_drawn_frame'][k] for k in key_set):.3f}")
            return "| " + " | ".join(cells) + " |"

        for k in STAGES:
            lines.append(row(STAGE_NAMES[k], [k]))
        lines.append(row("**all but encoding** (target <= 2 ms)",
                         [k for k in STAGES if k != "encode"]))
        lines.append("")
    if "wall" in after:
        def w(r, key):
            return f"{r['wall'][key]:.2f} s" if r and "wall" in r else "—"
        lines += ["**Wall time** of the default run, process start to exit:", "",
                  "| offline cache | " + ("before | " if before else "") + "after | target |",
                  "| --- |" + (" --- |" if before else "") + " --- | --- |",
                  "| warm (median of 5) | " + (w(before, "warm_s") + " | " if before else "")
                  + w(after, "warm_s") + " | <= 3.0 s |",
                  "| cold (empty TI_OFFLINE_CACHE_FILE_PATH) | "
                  + (w(before, "cold_s") + " | " if before else "") + w(after, "cold_s")
                  + " | <= 6 s |", ""]
        if "warm_clock_s" in after["wall"]:
            def c(r, key):
                clock = r["wall"].get("warm_clock_s") if r and "wall" in r else None
                return f"{clock[key]:.2f}" if clock else "—"
            lines += ["**Where a warm run's time goes** (s, medians over the 5 warm runs; the "
                      "run's own clock, metrics.json's `wall_time_s`):", "",
                      "| part | " + ("before | " if before else "") + "after |",
                      "| --- |" + (" --- |" if before else "") + " --- |"]
            lines += ["| " + name + " | " + (c(before, key) + " | " if before else "")
                      + c(after, key) + " |" for key, name in CLOCK_ROWS]
            lines.append("")
    if "sweep" in after:
        def s(r, key):
            return f"{r['sweep'][key]:.2f}" if r and "sweep" in r else "—"
        lines += ["**Sweep throughput** (`benchmarks/sweep_throughput.py --executors batched`: "
                  "64 default patch runs of 180 frames, runs/s of the execute phase):", "",
                  "| previews | " + ("before | " if before else "") + "after | target |",
                  "| --- |" + (" --- |" if before else "") + " --- | --- |",
                  "| on | " + (s(before, "on") + " | " if before else "") + s(after, "on")
                  + " | >= 5 |",
                  "| off | " + (s(before, "off") + " | " if before else "") + s(after, "off")
                  + " | >= 15 |", ""]
    lines += _verdicts(after)
    return "\n".join(lines)


def _verdicts(after: dict) -> list[str]:
    """One line per target: met, or by how much it is missed."""
    checks = []
    if "stages" in after:
        frame = sum(v for k, v in after["stages"]["ms_per_frame"].items() if k != "encode")
        checks.append(("a frame, all but encoding", frame, 2.0, "ms", "<="))
    if "wall" in after:
        checks.append(("the default run, warm", after["wall"]["warm_s"], 3.0, "s", "<="))
        checks.append(("the default run, cold", after["wall"]["cold_s"], 6.0, "s", "<="))
    if "sweep" in after:
        checks.append(("sweep with previews", after["sweep"]["on"], 5.0, "runs/s", ">="))
        checks.append(("sweep without previews", after["sweep"]["off"], 15.0, "runs/s", ">="))
    out = ["**Targets** (after):", ""]
    for name, value, target, unit, sense in checks:
        ok = value <= target if sense == "<=" else value >= target
        factor = value / target if sense == "<=" else target / max(value, 1e-9)
        out.append(f"- {name}: {value:.2f} {unit} against {sense} {target:g} {unit}: "
                   + ("met" if ok else f"not met ({factor:.1f}x off)"))
    return out + [""]


def write_section(path: Path, text: str) -> None:
    old = path.read_text() if path.exists() else ""
    start = old.find(SECTION)
    if start < 0:
        new = old.rstrip("\n") + "\n\n" + text
    else:
        end = old.find("\n## ", start + len(SECTION))
        new = old[:start] + text + (old[end + 1:] if end >= 0 else "")
    path.write_text(new.rstrip("\n") + "\n")


def _rerun_args(argv: list[str]) -> str:
    out, skip_next = [], False
    for a in argv:
        if skip_next:
            skip_next = False
            continue
        if a in ("--after", "--json"):
            skip_next = True
            continue
        if a.startswith(("--after=", "--json=")):
            continue
        out.append(a)
    return " ".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", help="also measure this commit (git rev), before this tree")
    ap.add_argument("--after", help="measure this commit (git rev) instead of the working tree")
    ap.add_argument("--skip", default="", help="comma list of stages, wall, sweep")
    ap.add_argument("--bytecode", action="store_true",
                    help="let the timed runs write and read Python's bytecode (Python's default) "
                         "where this environment sets PYTHONDONTWRITEBYTECODE")
    ap.add_argument("--json", help="write the record here")
    ap.add_argument("--markdown", help="replace the main job section of this file")
    ap.add_argument("--from-json", help="write the markdown from a record of an earlier run")
    ap.add_argument("--stages-json", help=argparse.SUPPRESS)  # internal: one stage table
    args = ap.parse_args(argv)
    if args.stages_json:
        print(json.dumps(stage_table(Path(args.stages_json))))
        return 0
    if args.from_json:
        rec = json.loads(Path(args.from_json).read_text())
        text = markdown(rec)
        print(text)
        if args.markdown:
            write_section(Path(args.markdown), text)
        return 0
    skip = {s for s in args.skip.split(",") if s}
    load0 = os.getloadavg()
    rec = {"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "machine": f"{os.cpu_count()} cores, Python {platform.python_version()}"
                      + ("; PYTHONDONTWRITEBYTECODE set: every run compiles the package's "
                         "sources" if sys.flags.dont_write_bytecode and not args.bytecode else "")
                      + ("; --bytecode: the wall-time runs write and read bytecode (Python's "
                         "default; PYTHONDONTWRITEBYTECODE removed for them)"
                         if args.bytecode else "")}
    # The command as a reader would rerun it on the committed tree (no --after, no --json).
    rec["args"] = _rerun_args(argv if argv is not None else sys.argv[1:])
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                            "taichi_pbf", "render", "benchmarks"], capture_output=True,
                           text=True).stdout.strip()
    rec["dirty"] = bool(dirty)
    with tempfile.TemporaryDirectory() as tmp:
        if args.baseline:
            base = export(args.baseline, Path(tmp) / "baseline")
            rec["before"] = measure(base, skip) | {"commit": commit_of(args.baseline)}
            print(json.dumps(rec["before"], indent=1), flush=True)
        if args.after:
            tree = export(args.after, Path(tmp) / "after")
            rec["after"] = measure(tree, skip) | {"commit": commit_of(args.after)}
            rec["dirty"] = False
        else:
            rec["after"] = measure(ROOT, skip) | {"commit": commit_of("HEAD")}
        if "wall" not in skip:  # the trees in turns (wall_times)
            codes = ([base] if args.baseline else []) + [tree if args.after else ROOT]
            walls = wall_times(codes, bytecode=args.bytecode)
            for side, wall in zip(["before"] * bool(args.baseline) + ["after"], walls,
                                  strict=True):
                rec[side]["wall"] = wall
    print(json.dumps(rec["after"], indent=1))
    rec["load"] = [f"{load0[0]:.2f}", f"{os.getloadavg()[0]:.2f}"]
    text = markdown(rec)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(rec, indent=1) + "\n")
    if args.markdown:
        write_section(Path(args.markdown), text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
