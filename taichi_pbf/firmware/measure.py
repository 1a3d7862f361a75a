"""Measuring the firmware: builds, sizes, and instruction counts in QEMU (`-icount`).

- `measure_folder`: what report.md and report.json give for a written folder: flash and RAM
  of the board image (and of the solver and LED stage), the golden test's pass and cost, the
  bench at the config's N (gentle start, the config's "down": instructions per particle per
  step and per LED frame), the table over N and iterations, and `make board-test`'s line;
- `worst_case`: the worst frame over five scenarios (the config's start, a block 4 x denser
  than rest, a 3 g shake, a 360-degree tilt sweep, resting in a corner), frame by frame under
  QEMU (`make bench` built with -DFW_WORST_FRAMES, test/bench.c);
- `calibrate`: the constants of the cost model (`cost.py`, calibration.json) regenerated from
  the bench: ``python -m taichi_pbf.firmware.measure --calibrate [CONFIG]``;
- ``python -m taichi_pbf.firmware.measure --compare REV [CONFIG] [-- EXTRA_CFLAGS]``: the worst
  case of the solver at git revision REV and of the working tree's, in one run, side by side.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ..config import Config
from ..errors import ConfigError
from ..scene import initial_positions
from .golden import gentle_start
from .headers import board_header, board_makefile, config_header
from .sources import EMULATOR_BOARD, source_dir, source_files, write_sources

TABLE_N = (64, 128, 256, 512)
TABLE_ITERATIONS = (1, 2, 3, 4)
QEMU_TIMEOUT_S = 300
# The worst case: frames per scenario (2 s at 60 fps: the packed block has spread and the
# tilt sweep has turned the fluid through 360 degrees by then), the scenarios in bench.c's order.
WORST_FRAMES = 120
SCENARIOS = ("start", "packed", "shake", "tilt", "corner")
# The LED snapshots app/main.c's loop runs ahead into (its FW_AHEAD).
AHEAD_SLOTS = 3


def missing_tools() -> list[str]:
    """The cross tools the board image and the emulator runs need that are not on PATH."""
    return [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-objcopy",
                        "qemu-system-arm", "make", "cc") if shutil.which(t) is None]


def _make(folder: Path, target: str, *args: str) -> str:
    try:
        proc = subprocess.run(["make", "-s", "-C", str(folder), target, *args],
                              capture_output=True, text=True, timeout=QEMU_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"make {target} in {folder} took more than {QEMU_TIMEOUT_S} s") from None
    if proc.returncode != 0 or "No such file" in proc.stderr:
        raise RuntimeError(f"make {target} in {folder} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def parse_sizes(text: str) -> dict:
    """Flash and RAM from `make arm` (solver + LED stage, golden image) or `make size` (the
    board image)."""
    out = {}
    m = re.search(r"solver \+ LED stage.*?flash (\d+) bytes, RAM (\d+) bytes", text)
    if m:
        out.update(flash=int(m[1]), ram=int(m[2]))
    g = re.search(r"golden test image.*?flash (\d+) bytes, RAM (\d+) bytes", text)
    if g:
        out.update(image_flash=int(g[1]), image_ram=int(g[2]))
    b = re.search(r"board image.*?flash (\d+) bytes, RAM (\d+) bytes", text)
    if b:
        out.update(board_flash=int(b[1]), board_ram=int(b[2]))
    if not out:
        raise RuntimeError(f"make printed no sizes:\n{text}")
    return out


def parse_emulate(text: str) -> dict:
    m = re.search(r"instructions: (\d+) per step, (\d+) per LED frame, (\d+) per frame", text)
    if not m or "golden: PASS" not in text:
        raise RuntimeError(f"make emulate did not pass:\n{text}")
    return {"step": int(m[1]), "led": int(m[2]), "frame": int(m[3])}


def parse_bench(text: str) -> dict:
    row = {}
    for what, val in re.findall(r"^bench \d+ (\w+) (\d+)$", text, re.M):
        row[what] = int(val)
    if not row:
        raise RuntimeError(f"make bench printed nothing:\n{text}")
    return row


def parse_board_test(text: str) -> dict:
    m = re.search(r"^board-test: (\d+) frames, (\d+) overruns, .*$", text, re.M)
    if not m or "PASS" not in m[0]:
        raise RuntimeError(f"make board-test did not pass:\n{text}")
    return {"frames": int(m[1]), "overruns": int(m[2]), "line": m[0]}


_WORST = re.compile(r"^worst (\w+) (\d+) frame (\d+) steps (\d+) solver (\d+) led (\d+) "
                    r"wire (\d+) total (\d+) step_max (\d+) window3 (\d+) pairs_max (\d+) "
                    r"hash ([0-9a-f]+)$", re.M)
_WORST_KEYS = ("frames", "frame", "steps", "solver", "led", "wire", "total", "step_max",
               "window3", "pairs_max")


def parse_worst(text: str) -> dict:
    """Scenario -> its worst frame (instructions: solver, led, wire, total), the steps in it,
    the costliest step, the costliest three consecutive frames, the most pairs a particle had
    and the final positions' hash, from `make bench` built with -DFW_WORST_FRAMES."""
    out = {}
    for m in _WORST.finditer(text):
        out[m[1]] = dict(zip(_WORST_KEYS, (int(v) for v in m.groups()[1:11]), strict=True))
        out[m[1]]["hash"] = m[12]
    for m in re.finditer(r"^frames (\w+)((?: \d+)*)$", text, re.M):
        if m[1] in out:
            out[m[1]]["per_frame"] = [int(v) for v in m[2].split()]
    for m in re.finditer(r"^steps (\w+)((?: \d+:\d+)*)$", text, re.M):
        if m[1] in out:  # (instructions, pairs within h of the step's starting positions)
            out[m[1]]["per_step"] = [tuple(int(v) for v in t.split(":")) for t in m[2].split()]
    if sorted(out) != sorted(SCENARIOS):
        raise RuntimeError(f"make bench (worst case) printed {sorted(out)}, not the five "
                           f"scenarios {list(SCENARIOS)}:\n{text}")
    return out


def worst_case(folder: Path, frames: int = WORST_FRAMES, extra_cflags: str = "") -> dict:
    """The five scenarios of test/bench.c run for `frames` frames each in a scratch copy of the
    firmware folder `folder` (its own fluid_config.h: the config's scene and constants)."""
    with tempfile.TemporaryDirectory(prefix="taichi-pbf-worst-") as tmp:
        work = Path(tmp) / "fw"
        shutil.copytree(folder, work, ignore=shutil.ignore_patterns("build", "board-test",
                                                                     "fluid.*"))
        flags = f"-DFW_WORST_FRAMES={int(frames)} {extra_cflags}".strip()
        return parse_worst(_make(work, "bench", f"EXTRA_CFLAGS={flags}"))


def ahead_period(per_frame: list[int], slots: int) -> float:
    """The shortest frame period (in instructions) at which a main loop with `slots` LED
    snapshots shows every frame on time, given each frame's work (`per_frame`).

    As app/main.c runs it: the frame tick k (time k t) shows frame k - slots, so frame f must
    be done by (f + slots) t; frame f may start once the solver has finished frame f - 1 and
    its snapshot is free (frame f - slots shown, at f t; frames 0 .. slots - 1 at once). One
    snapshot (slots = 1) is the plain loop: every frame's work within its own period. The last
    frame must also be done by the tick after it (len(per_frame) t), so that the figure borrows
    no time from after the measured frames. The period is found by bisection on this greedy
    schedule (the earliest start is the best one for a sequential solver)."""
    def on_time(t: float) -> bool:
        done = 0.0
        for f, c in enumerate(per_frame):
            done = max(done, f * t if f >= slots else 0.0) + c
            if done > (f + slots) * t:
                return False
        # and caught up by the end: no slack borrowed from after the measured frames
        return done <= len(per_frame) * t

    lo, hi = 0.0, float(max(per_frame)) + 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if on_time(mid) else (mid, hi)
    return hi


def pair_cost(worst: dict, n: int) -> tuple[float, float]:
    """(instructions per pair within h, per particle) of a step: the least-squares fit
    step = a pairs + b n over every scenario's steps with at most twice the median pairs."""
    steps = [s for w in worst.values() for s in w.get("per_step", [])]
    if len(steps) < 2:
        return 0.0, 0.0
    cap = 2 * sorted(p for _, p in steps)[len(steps) // 2]
    rows = [(p, float(n), float(c)) for c, p in steps if p <= cap]
    sxx = sum(x * x for x, _, _ in rows)
    sxy = sum(x * y for x, y, _ in rows)
    syy = sum(y * y for _, y, _ in rows)
    sxc = sum(x * c for x, _, c in rows)
    syc = sum(y * c for _, y, c in rows)
    det = sxx * syy - sxy * sxy
    if det == 0:
        return 0.0, 0.0
    return (sxc * syy - syc * sxy) / det, (syc * sxx - sxc * sxy) / det


def worst_frame(worst: dict) -> tuple[str, dict]:
    """The scenario whose worst frame costs the most instructions, and its figures."""
    name = max(SCENARIOS, key=lambda k: worst[k]["total"])
    return name, worst[name]


def bench_config(cfg: Config, n: int) -> Config:
    """The config's fluid at another resolution: the same box and fluid area, n particles at rest
    density on the floor, mass and h scaled so each particle keeps its number of neighbours."""
    n0 = len(initial_positions(cfg))
    ratio = n0 / n
    return cfg.replace({"sim.mass": cfg.sim.mass * ratio, "sim.h": cfg.sim.h * math.sqrt(ratio),
                        "scene.blocks": [],
                        "scene.fills": [{"lower": [0.0, 0.0], "upper": list(cfg.sim.box),
                                         "n": n}]})


def bench_folder(cfg: Config, folder: Path, own_scene: bool = False) -> None:
    """A folder whose bench (and sizes) run `cfg` from its gentle start, or with `own_scene`
    from the config's scene (no golden data)."""
    from .boards import BOARDS

    b = BOARDS[cfg.firmware.board]
    src = source_dir()
    for name in source_files(b.name):
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src / name, folder / name)
    (folder / "fluid_config.h").write_text(config_header(cfg, None if own_scene else
                                                         gentle_start(cfg)))
    (folder / "board.h").write_text(board_header(cfg, b))
    (folder / "board.mk").write_text(board_makefile(b))
    (folder / "golden.h").write_text("")
    (folder / "board_expect.h").write_text("")


def bench(cfg: Config) -> dict:
    """Instructions per step at iterations 1-4, per LED frame and per WS2812 send for `cfg`
    from its gentle start under its "down", and the flash and RAM of its board image."""
    with tempfile.TemporaryDirectory(prefix="taichi-pbf-bench-") as tmp:
        folder = Path(tmp)
        bench_folder(cfg, folder)
        row = parse_bench(_make(folder, "bench"))
        try:
            sizes = parse_sizes(_make(folder, "size"))
            row.update(flash=sizes["board_flash"], ram=sizes["board_ram"], fits=True)
        except RuntimeError as err:  # the link refuses an image that overflows the board
            if "overflowed" not in str(err) and "do not fit" not in str(err):
                raise
            row.update(flash=None, ram=None, fits=False)
        sizes = parse_sizes(_make(folder, "objects"))
    row.update(solver_flash=sizes["flash"], solver_ram=sizes["ram"])
    return row


def measure_table(cfg: Config) -> dict:
    """`bench` for each N of the table (the config's fluid area, neighbours kept)."""
    return {n: bench(bench_config(cfg, n)) for n in TABLE_N}


def measure_folder(cfg: Config, out: Path, board=None) -> dict:
    """Everything report.md and report.json need, measured in `out` (written for `board`)."""
    missing = missing_tools()
    if missing:
        return {"missing": missing}
    figures = parse_sizes(_make(out, "arm"))
    figures.update(parse_sizes(_make(out, "size")))
    figures["emulate"] = parse_emulate(_make(out, "emulate"))
    figures["bench"] = bench(cfg)
    figures["table"] = measure_table(cfg)
    figures["board_test"] = parse_board_test(_make(out, "board-test"))
    figures["boards"] = board_sizes(cfg, out)
    figures["worst"] = worst_case(out)
    figures["emulator"] = emulated(cfg, out)
    return figures


EMULATED_FRAMES = 60  # a second of the config's own start on the chip model


def emulated(cfg: Config, out: Path) -> dict:
    """The board image on the project's emulator of its chip (blackpill-f401 / f411 only;
    docs/emulator.md) for EMULATED_FRAMES frames of the config's gravity: rule violations,
    frames equal to the host C build, and the frame cycles the image's own SysTick counts
    (one cycle an instruction). {"missing": why} where it cannot run."""
    try:
        from .emulate import runner, svd
    except ImportError as err:  # unicorn, pyelftools: the emulate extra
        return {"missing": f"the emulator needs {err.name} (pip install 'taichi-pbf[emulate]')"}
    try:
        runner.board_of(out)
        svd.fetch()
    except (ConfigError, svd.SvdMissing) as err:
        return {"missing": str(err)}
    run = runner.emulate(out, frames=EMULATED_FRAMES, cfg=cfg, build=True)
    res = runner.judge(out, run, cfg, taichi=False)
    st = run["status"]
    return {"frames": st["frames"], "decoded": len(run["decoded"]),
            "violations": sum(run["violations"].values()),
            "host_identical": res.get("host_frames", 0) - len(res.get("host_mismatch", [])),
            "worst_cycles": st["worst_cycles"],
            "mean_cycles": st["total_cycles"] / max(st["frames"], 1),
            "sysclk_hz": run["clock"]["sysclk"], "wall_s": round(run["wall_s"], 1),
            "summary": runner.summary(run, res)}


def board_sizes(cfg: Config, out: Path) -> dict:
    """Flash and RAM of the board image built for every board, from a copy of `out`."""
    from .boards import BOARDS

    sizes = {}
    src = source_dir()
    for b in BOARDS.values():
        with tempfile.TemporaryDirectory(prefix="taichi-pbf-size-") as tmp:
            folder = Path(tmp) / "fw"
            shutil.copytree(out, folder, ignore=shutil.ignore_patterns("build", "board-test",
                                                                       "fluid.*"))
            for name in source_files(b.name):
                if name.startswith("boards/"):
                    (folder / name).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy(src / name, folder / name)
            (folder / "board.h").write_text(board_header(cfg, b))
            (folder / "board.mk").write_text(board_makefile(b))
            sizes[b.name] = parse_sizes(_make(folder, "size"))
    return sizes


# --- the cost model's constants ------------------------------------------------------------

def _fit(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """Least-squares line y = a x + b."""
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    a = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx
    return a, my - a * mx


def calibrate(cfg: Config, command: str) -> dict:
    """calibration.json's constants measured on `cfg` (see cost.py for the model)."""
    from datetime import date

    from .cost import neighbours

    table = measure_table(cfg)
    ns = list(TABLE_N)
    # Per pass: the slope of the step over iterations, per particle, averaged over N.
    per_pass = [(table[n]["4"] - table[n]["1"]) / 3.0 for n in ns]
    a_pass, b_pass = _fit(ns, per_pass)
    rest = [table[n]["1"] - per_pass[k] for k, n in enumerate(ns)]
    a_rest, b_rest = _fit(ns, rest)
    # More neighbours: the same N with h x 1.25 (1.56 x the pairs).
    n0 = len(initial_positions(cfg))
    # The LED frame, anchored at the config's N: the stencil follows h, which the table
    # scales with N, so the slope is taken between N and 2 N only.
    near = min(ns, key=lambda n: abs(n - n0))
    far = min(ns, key=lambda n: abs(n - 2 * near))
    a_led = (table[far]["led"] - table[near]["led"]) / (far - near)
    b_led = table[near]["led"] - a_led * near
    wide = bench(bench_config(cfg, n0).replace({"sim.h": cfg.sim.h * 1.25}))
    base = table[min(ns, key=lambda n: abs(n - n0))] if n0 not in table else table[n0]
    pass0 = (base["4"] - base["1"]) / 3.0
    pass1 = (wide["4"] - wide["1"]) / 3.0
    slope = (pass1 / pass0 - 1.0) / (1.25 ** 2 - 1.0)
    # LEDs: 16 x 16 against 8 x 8 at the config's N.
    big = bench(bench_config(cfg, n0).replace({"leds.width": 16, "leds.height": 16}))
    leds0 = cfg.leds.width * cfg.leds.height
    per_led = (big["led"] - base["led"]) / (256 - leds0)
    # The finish's neighbour loops: XSPH alone, and with vorticity confinement (two loops).
    off = {"sim.xsph": 0.0, "sim.vorticity": 0.0}
    plain = bench(bench_config(cfg, n0).replace(off))
    xsph = bench(bench_config(cfg, n0).replace({**off, "sim.xsph": 0.01}))
    vort = bench(bench_config(cfg, n0).replace({**off, "sim.vorticity": 0.5}))
    cpi = measure_cpi(cfg)
    return {
        "command": command,
        "measured": date.today().isoformat(),
        "board_measured": EMULATOR_BOARD,
        "per_particle_iteration": round(a_pass, 2),
        "per_particle": round(a_rest, 2),
        "per_pass": round(b_pass, 1),
        "per_step": round(b_rest, 1),
        "per_particle_xsph": round((xsph["1"] - plain["1"]) / n0, 2),
        "per_particle_vorticity": round((vort["1"] - plain["1"]) / n0, 2),
        "pair_slope": round(slope, 4),
        "neighbours_ref": neighbours(cfg),
        "led_base": round(b_led - per_led * leds0, 1),
        "led_per_led": round(per_led, 2),
        "led_per_particle": round(a_led, 2),
        "loop_overhead": float(base.get("wire", 0)),
        "cpi": cpi["worst"],
        "cpi_best": cpi["best"],
        "cpi_art": cpi["art"],
        "table": {str(n): table[n] for n in ns},
    }


def measure_cpi(cfg: Config) -> dict:
    """Cycles per instruction of the golden test's solver and LED stage (cpi.py)."""
    from . import cpi as cpi_model
    from .boards import board

    cfg = cfg.replace({"firmware.board": EMULATOR_BOARD})  # the folder's own board
    with tempfile.TemporaryDirectory(prefix="taichi-pbf-cpi-") as tmp:
        write_sources(cfg, Path(tmp), board(EMULATOR_BOARD))
        _make(Path(tmp), "arm")
        count, best, worst, _mix, _pf, art = cpi_model.run(Path(tmp))
    return {"best": round(best / count, 3), "worst": round(worst / count, 3),
            "art": round(art / count, 3)}


def compare(cfg: Config, rev: str, extra_cflags: str = "", frames: int = WORST_FRAMES) -> dict:
    """The worst case of `cfg` with solver/pbf.c as at git revision `rev` ("before") and as
    in the working tree ("after", built with `extra_cflags`), one after the other."""
    src = source_dir() / "solver" / "pbf.c"
    root = subprocess.run(["git", "-C", str(src.parent), "rev-parse", "--show-toplevel"],
                          capture_output=True, text=True, check=True).stdout.strip()
    rel = src.relative_to(root).as_posix()
    old = subprocess.run(["git", "-C", root, "show", f"{rev}:{rel}"], capture_output=True,
                         text=True)
    if old.returncode != 0:
        raise RuntimeError(f"git show {rev}:{rel}: {old.stderr.strip()}")
    out = {}
    with tempfile.TemporaryDirectory(prefix="taichi-pbf-compare-") as tmp:
        folder = Path(tmp) / "fw"
        folder.mkdir()
        bench_folder(cfg, folder, own_scene=True)
        new = (folder / "solver" / "pbf.c").read_text()
        (folder / "solver" / "pbf.c").write_text(old.stdout)
        out["before"] = worst_case(folder, frames)
        (folder / "solver" / "pbf.c").write_text(new)
        out["after"] = worst_case(folder, frames, extra_cflags)
    return out


def _compare_main(argv: list[str]) -> int:
    from ..config import load_config

    extra = ""
    if "--" in argv:
        extra = " ".join(argv[argv.index("--") + 1:])
        argv = argv[:argv.index("--")]
    if len(argv) < 2:
        print("usage: python -m taichi_pbf.firmware.measure --compare REV [CONFIG] "
              "[-- EXTRA_CFLAGS]", file=sys.stderr)
        return 2
    path = argv[2] if len(argv) > 2 else "configs/patch.yaml"
    res = compare(load_config(path), argv[1], extra)
    print(f"worst case of {path}, {WORST_FRAMES} frames a scenario, instructions (QEMU "
          f"-icount): solver at {argv[1]} | working tree {extra}")
    print("| scenario | worst frame before | after | ratio | 3 frames before | after | ratio "
          "| same positions |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for k in SCENARIOS:
        b, a = res["before"][k], res["after"][k]
        print(f"| {k} | {b['total']:,} | {a['total']:,} | {a['total'] / b['total']:.3f} | "
              f"{b['window3']:,} | {a['window3']:,} | {a['window3'] / b['window3']:.3f} | "
              f"{'yes' if a['hash'] == b['hash'] else 'no'} |")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--compare":
        return _compare_main(argv)
    if not argv or argv[0] != "--calibrate":
        print("usage: python -m taichi_pbf.firmware.measure --calibrate [CONFIG] | --compare "
              "REV [CONFIG] [-- EXTRA_CFLAGS]", file=sys.stderr)
        return 2
    from ..config import load_config
    from .cost import CALIBRATION

    path = argv[1] if len(argv) > 1 else "configs/patch.yaml"
    cfg = load_config(path)
    data = calibrate(cfg, f"python -m taichi_pbf.firmware.measure --calibrate {path}")
    CALIBRATION.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {CALIBRATION}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
