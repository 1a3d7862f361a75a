"""`taichi-pbf firmware`: a self-contained C99 folder for one config.

The C solver and LED stage (pbf.c, led.c and their headers, next to this file) are maintained
here; a run of the generator adds what is specific to the config:

- ``fluid_config.h``: every solver constant, N, the box, the gravity scale and IMU axes, the
  config's starting scene, and the LED tables (gamma lookup, wire index -> grid cell, colour
  order) computed here in Python, so the C never re-derives what must match bit for bit;
- ``golden.h``: a Taichi run of the config from a gentle start (the same particle count at rest
  density on the floor of the box): the initial state, the gravity of each step, positions
  after steps 1, 5 and 10 (and at every frame in between) and the wire bytes of those frames;
- the ``Makefile`` (``make test`` on the host, ``make arm``, ``make emulate`` under QEMU);
- ``report.md``: flash, RAM, instructions per step and per frame, and ms per frame at 84 MHz
  for the config and for N in {64, 128, 256, 512} x iterations 1-4 (``measure=True`` and the
  ARM toolchain and QEMU present; otherwise the report says what is missing).

Constants are written as hexadecimal float literals: the exact float32 (or float64) values the
Python side uses, with no decimal round trip.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..config import Config
from ..errors import ConfigError
from ..leds import LedStage
from ..leds.pipeline import color_order_perm, gamma_table
from ..sampler import _CHUNK_ELEMENTS, grid_geometry  # the chunk the C must not exceed
from ..scene import initial_positions
from ..solver.tables import PARAM, param_row

# Files copied into every folder, as they are in the package.
SOURCES = ("pbf.c", "pbf.h", "led.c", "led.h", "clock.h", "clock_host.c",
           "startup_stm32f405.c", "stm32f405.ld", "golden_test.c", "bench.c", "Makefile")

GOLDEN_STEPS = 10
TOL_5, TOL_10, WIRE_TOL = 1e-4, 1e-3, 1e-5  # the issue's acceptance limits
MCU_HZ = 84e6  # STM32F401 at its top clock
FRAME_BUDGET_MS = 1000.0 / 60.0
# Cycles per instruction assumed for a Cortex-M4F running from flash at 84 MHz. The executed
# instruction mix of the patch's golden test, weighed by the M4's cycle tables
# (`python -m taichi_pbf.firmware.cpi FOLDER`), gives 1.38 at best and 1.74 at worst; the top
# leaves room for what that model cannot see (see _assumption_lines).
CPI_RANGE = (1.4, 2.0)
TABLE_N = (64, 128, 256, 512)
TABLE_ITERATIONS = (1, 2, 3, 4)
QEMU_TIMEOUT_S = 120

MODES = {"occupancy": 0, "count": 1, "density": 2, "hysteresis": 3}


def source_dir() -> Path:
    """The folder holding the C sources (inside the installed package)."""
    return Path(str(resources.files(__name__)))


# --- what the C solver supports ------------------------------------------------------------

def check_supported(cfg: Config) -> None:
    """Raise ConfigError (one line naming the key) for what the C code does not implement."""
    for i, o in enumerate(cfg.scene.obstacles):
        if o.frequency != 0 and any(a != 0 for a in o.amplitude):
            raise ConfigError(f"scene.obstacles[{i}].frequency: {o.frequency:g} Hz moves the "
                              "obstacle; the C solver has fixed obstacles only (allowed: 0, or "
                              "amplitude [0, 0])")
    if cfg.leds.palette == "speed":
        raise ConfigError("leds.palette: 'speed' is not supported by the C LED stage; allowed: "
                          "solid, level")
    n = len(initial_positions(cfg))
    if n > 65535:
        raise ConfigError(f"scene: {n} particles are more than the C solver's 65535")
    if cfg.leds.mode in ("density", "hysteresis") and cfg.leds.splat == "kernel":
        kx, ky = _stencil(cfg)
        chunk = max(1, _CHUNK_ELEMENTS // ((2 * kx + 2) * (2 * ky + 2)))
        if n > chunk:
            raise ConfigError(f"scene: {n} particles are more than the C LED stage sums in one "
                              f"pass ({chunk} for leds.splat kernel)")


# --- C literals ----------------------------------------------------------------------------

def f32(v) -> str:
    """Exact float32 literal."""
    x = float(np.float32(v))
    if x == 0.0:
        return "0.0f"
    return f"{x.hex()}f"


def f64(v) -> str:
    """Exact float64 literal."""
    x = float(v)
    return "0.0" if x == 0.0 else x.hex()


def _vec_list(xy: np.ndarray, per_line: int = 3) -> str:
    items = [f"{{{f32(x)}, {f32(y)}}}" for x, y in np.asarray(xy, np.float32)]
    lines = [", ".join(items[k:k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n    " + ",\n    ".join(lines) + "\n}"


def _int_list(values, per_line: int = 16) -> str:
    items = [str(int(v)) for v in values]
    lines = [", ".join(items[k:k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n    " + ",\n    ".join(lines) + "\n}"


def _define(name: str, value) -> str:
    return f"#define {name} {value}"


# --- fluid_config.h ------------------------------------------------------------------------

def led_stage(cfg: Config) -> LedStage:
    return LedStage.from_section(cfg.leds, box=tuple(cfg.sim.box), h=cfg.sim.h,
                                 mass=cfg.sim.mass, rest_density=cfg.sim.rest_density,
                                 base_dir=cfg.base_dir)


def _stencil(cfg: Config) -> tuple[int, int]:
    rows, cols = led_stage(cfg).sample_shape
    _gx0, _gy1, cw, ch, _r, _c = grid_geometry(tuple(cfg.sim.box), (rows, cols), cfg.leds.margin)
    h = float(cfg.sim.h)
    return int(math.ceil(h / cw)), int(math.ceil(h / ch))


def wire_cells(stage: LedStage) -> np.ndarray:
    """For wire position k, the cell (row * cols + col) of the sampled grid that LED k shows:
    the mounting rotation and flips, the layout and the missing LEDs folded into one table."""
    rows, cols = stage.sample_shape
    shown = stage.orient(np.arange(rows * cols).reshape(rows, cols))
    cells = np.empty(stage.count, np.int64)
    present = stage.index >= 0
    cells[stage.index[present]] = shown[present]
    return cells


def _imu_axis(spec: str) -> tuple[int, int]:
    return "XYZ".index(spec[1]), (1 if spec[0] == "+" else -1)


def config_header(cfg: Config, scene: np.ndarray | None = None) -> str:
    """fluid_config.h for `cfg`; `scene` replaces the config's starting positions."""
    s = cfg.sim
    scene = initial_positions(cfg) if scene is None else np.asarray(scene, np.float32)
    n = len(scene)
    hk = float(s.h)
    nx = max(1, math.ceil(s.box[0] / hk - 1e-6))
    ny = max(1, math.ceil(s.box[1] / hk - 1e-6))
    param = param_row(s)  # the very values the Taichi solver holds (rounded to float32 here)
    ix, sx = _imu_axis(cfg.gravity.trace_x)
    iy, sy = _imu_axis(cfg.gravity.trace_y)
    lines = [
        "/* Generated by `taichi-pbf firmware` from the resolved config; do not edit. */",
        "#ifndef FLUID_CONFIG_H", "#define FLUID_CONFIG_H", "", "#include <stdint.h>", "",
        "/* Solver (float32 values of the sim section, as the Taichi solver holds them). */",
        _define("PBF_N", n),
        _define("PBF_BOX_W", f32(s.box[0])), _define("PBF_BOX_H", f32(s.box[1])),
        _define("PBF_NX", nx), _define("PBF_NY", ny),
        _define("PBF_H", f32(hk)), _define("PBF_MASS", f32(s.mass)),
        _define("PBF_REST_DENSITY", f32(s.rest_density)), _define("PBF_DT", f32(s.dt)),
        _define("PBF_ITERATIONS", s.iterations), _define("PBF_CLAMP", f32(s.clamp)),
        _define("PBF_EPS", f32(s.eps)), _define("PBF_TENSILE_K", f32(s.tensile_k)),
        _define("PBF_TENSILE_N", s.tensile_n),
        _define("PBF_TENSILE_INV_WDQ", f32(param[PARAM.inv_w_dq])),
        _define("PBF_RESTITUTION", f32(s.restitution)),
        _define("PBF_DECAY", f32(param[PARAM.decay])),
        _define("PBF_XSPH", f32(s.xsph)), _define("PBF_XSPH_ON", int(s.xsph > 0)),
        _define("PBF_VORTICITY", f32(s.vorticity)),
        _define("PBF_VORTICITY_ON", int(s.vorticity > 0)),
        _define("PBF_WALL_DENSITY", int(bool(s.wall_density))),
        _define("PBF_POLY6", f32(param[PARAM.poly6])),
        _define("PBF_SPIKY", f32(param[PARAM.spiky])),
        "/* Pairs kept per pass: 1.5 x the pairs of a fluid at rest density (more only cost a",
        "   second scan of the cells, for the particles that do not fit); -DPBF_NB_POOL=...",
        "   trades RAM for time. */",
        "#ifndef PBF_NB_POOL",
        _define("PBF_NB_POOL", n * math.ceil(1.5 * (math.pi * hk * hk * s.rest_density / s.mass
                                                     + 1))),
        "#endif",
        "",
        "/* Fixed obstacles: {lower-left, upper-right} corners. */",
        _define("PBF_NOBSTACLES", len(cfg.scene.obstacles)),
        _define("PBF_OBSTACLES", "{" + ", ".join(
            f"{{{{{f32(o.lower[0])}, {f32(o.lower[1])}}}, {{{f32(o.upper[0])}, "
            f"{f32(o.upper[1])}}}}}" for o in cfg.scene.obstacles) + "}"),
        "",
        "/* Scripted pushes: {t0, t1, centre x, centre y, radius, strength}. */",
        _define("PBF_NPUSHES", len(cfg.interaction.pushes)),
        _define("PBF_PUSHES", "{" + ", ".join(
            "{" + ", ".join(f32(v) for v in (u.t0, u.t1, *u.center, u.radius, u.strength))
            + "}" for u in cfg.interaction.pushes) + "}"),
        _define("PBF_MAX_SPEED", f32(s.max_speed)),
        "",
        "/* Gravity from the IMU: g = -PBF_GRAVITY_SCALE * (sign * acceleration in g) on the",
        "   IMU axis (0 = X, 1 = Y, 2 = Z) that is sim x, and likewise sim y. */",
        _define("PBF_GRAVITY_SCALE", f32(cfg.gravity.magnitude)),
        _define("PBF_IMU_X_AXIS", ix), _define("PBF_IMU_X_SIGN", f"({sx})"),
        _define("PBF_IMU_Y_AXIS", iy), _define("PBF_IMU_Y_SIGN", f"({sy})"),
        _define("PBF_FPS", f32(cfg.render.fps)),
        "",
        "/* The config's starting scene (pbf_init(scene, NULL) starts it at rest). */",
        f"#define PBF_SCENE_XY {_vec_list(scene)}".replace("\n", " \\\n"),
        "",
    ]
    lines += _led_lines(cfg, n)
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _led_lines(cfg: Config, n: int) -> list[str]:
    led = cfg.leds
    stage = led_stage(cfg)
    rows, cols = stage.sample_shape
    gx0, gy1, cw, ch, _r, _c = grid_geometry(stage.box, (rows, cols), stage.margin)
    h = stage.h
    kx, ky = int(math.ceil(h / cw)), int(math.ceil(h / ch))
    colors = np.asarray(led.colors, np.float64).reshape(-1, 3)
    out = [
        "/* LED stage: the sampled grid (LED_ROWS x LED_COLS, row 0 at the top), the LEDs on",
        "   the wire, and the tables that make the bytes match taichi-pbf's leds.npz. */",
        "#define LED_MODE_OCCUPANCY 0", "#define LED_MODE_COUNT 1", "#define LED_MODE_DENSITY 2",
        "#define LED_MODE_HYSTERESIS 3", "#define LED_SPLAT_KERNEL 0",
        "#define LED_SPLAT_BILINEAR 1", "#define LED_PALETTE_SOLID 0",
        "#define LED_PALETTE_LEVEL 1",
        _define("LED_MODE", MODES[led.mode]),
        _define("LED_SPLAT", 0 if led.splat == "kernel" else 1),
        _define("LED_PALETTE", 0 if led.palette == "solid" else 1),
        _define("LED_ROWS", rows), _define("LED_COLS", cols),
        _define("LED_COUNT", stage.count), _define("LED_WIDTH", stage.width),
        _define("LED_HEIGHT", stage.height),
        _define("LED_GX0", f64(gx0)), _define("LED_GY1", f64(gy1)),
        _define("LED_CW", f64(cw)), _define("LED_CH", f64(ch)),
        _define("LED_CW_F", f32(cw)), _define("LED_CH_F", f32(ch)),
        _define("LED_H2", f32(h * h)), _define("LED_KX", kx), _define("LED_KY", ky),
        _define("LED_KEEP_X0", f64(gx0 - h)), _define("LED_KEEP_X1", f64(gx0 + cols * cw + h)),
        _define("LED_KEEP_Y1", f64(gy1 + h)), _define("LED_KEEP_Y0", f64(gy1 - rows * ch - h)),
        _define("LED_KEEP_ALL", int(gx0 - h < 0.0 and gx0 + cols * cw + h > stage.box[2]
                                    and gy1 + h > stage.box[3]
                                    and gy1 - rows * ch - h < 0.0)),
        _define("LED_DENSITY_SCALE",
                f64(4.0 / (math.pi * h**8) * float(stage.mass) / float(stage.rest_density))),
        _define("LED_BILINEAR_SCALE", f64(float(stage.mass) / (float(stage.rest_density)
                                                               * cw * ch))),
        _define("LED_COUNT_FULL", f64(float(led.count_full))),
        _define("LED_ON_LEVEL", f64(led.on_level)), _define("LED_OFF_LEVEL", f64(led.off_level)),
        _define("LED_SMOOTHING", f64(led.smoothing)),
        _define("LED_SMOOTHING_ON", int(led.smoothing > 0)),
        _define("LED_BRIGHTNESS", int(led.brightness)),
        _define("LED_MA_PER_CHANNEL", f64(led.ma_per_channel)),
        _define("LED_IDLE_MA", f64(led.idle_ma)), _define("LED_MAX_MA", f64(led.max_ma)),
        _define("LED_NCOLORS", len(colors)),
        "",
        "static const double LED_COLOR[3] = {"
        + ", ".join(f64(c) for c in led.color) + "};",
        f"static const double LED_COLORS[{len(colors)}][3] = {{"
        + ", ".join("{" + ", ".join(f64(c) for c in row) + "}" for row in colors) + "};",
        f"/* Wire byte k of an LED is channel LED_ORDER[k] (0 = R, 1 = G, 2 = B): "
        f"{led.color_order}. */",
        "static const uint8_t LED_ORDER[3] = {"
        + ", ".join(str(c) for c in color_order_perm(led.color_order)) + "};",
        f"/* round(255 * (v / 255)^{led.gamma:g}) */",
        f"static const uint8_t LED_GAMMA[256] = {_int_list(gamma_table(led.gamma))};",
        "/* Grid cell (row * LED_COLS + col) shown by the LED at each wire position. */",
        f"static const uint16_t LED_WIRE_CELL[LED_COUNT] = {_int_list(wire_cells(stage))};",
    ]
    return out


# --- golden.h ------------------------------------------------------------------------------

def gentle_start(cfg: Config) -> np.ndarray:
    """The config's particle count at rest density, row by row on the floor of the box, each
    particle centred in its lattice cell (the scene's `fills` rule) and none inside an
    obstacle: no initial compression, so the first steps are smooth and two float32 solvers
    stay comparable."""
    n = len(initial_positions(cfg))
    spacing = math.sqrt(cfg.sim.mass / cfg.sim.rest_density)
    w, h = cfg.sim.box
    cols = max(1, int(w / spacing + 1e-6))
    boxes = [(o.lower, o.upper) for o in cfg.scene.obstacles]
    xy, k = [], 0
    while len(xy) < n:
        p = ((k % cols + 0.5) * spacing, (k // cols + 0.5) * spacing)
        k += 1
        if p[1] < h and any(lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]
                            for lo, hi in boxes):
            continue
        xy.append(p)
    out = np.array(xy, np.float64)
    out[:, 0] = np.clip(out[:, 0], 0.0, w)
    out[:, 1] = np.clip(out[:, 1], 0.0, h)
    return out.astype(np.float32)


def frame_steps(cfg: Config, steps: int) -> list[int]:
    """Steps at which frames 0, 1, ... are taken (as taichi_pbf.run does), up to `steps`."""
    out, f = [], 0
    while (s := int(round(f / cfg.render.fps / cfg.sim.dt))) <= steps:
        out.append(s)
        f += 1
    return out


def golden_vectors(cfg: Config, steps: int = GOLDEN_STEPS, start: np.ndarray | None = None,
                   gravity: np.ndarray | None = None) -> dict:
    """A Taichi run of `cfg` from the gentle start (or `start`, at rest) under the config's
    gravity (or `gravity`, one row per step): positions at the checked steps and the wire bytes
    of the frames taken on the way."""
    from ..gravity import gravity_source
    from ..solver import Simulation

    start = gentle_start(cfg) if start is None else np.asarray(start, np.float32)
    sim = Simulation(cfg)
    sim.set_state(start, np.zeros_like(start))
    if gravity is None:
        gravity = gravity_source(cfg).at(np.arange(steps) * cfg.sim.dt)
    gravity = np.asarray(gravity, np.float32).reshape(steps, 2)
    fsteps = frame_steps(cfg, steps)
    checks = sorted({1, 5, steps} | {s for s in fsteps if s > 0})
    stage = led_stage(cfg)
    xy, wire = [], []
    for s in range(steps + 1):
        if s > 0:
            sim.step(1, gravity=gravity[s - 1:s])
        if s in checks:
            xy.append(sim.positions())
        if s in fsteps:
            wire.append(stage.frame(sim.positions(), sim.velocities()).wire.copy())
    return {"start": start, "gravity": gravity, "check_steps": checks,
            "positions": np.stack(xy), "frame_steps": fsteps, "wire": np.stack(wire)}


def level_lipschitz(cfg: Config) -> float:
    """A bound on how much the raw LED level (rho/rho0 at a cell) changes when every particle
    moves by at most 1 unit (to first order): the particles in reach of a cell, taken as 4x a
    fluid at rest density, times the steepest slope of one particle's weight."""
    s, led = cfg.sim, cfg.leds
    stage = led_stage(cfg)
    _gx0, _gy1, cw, ch, _r, _c = grid_geometry(stage.box, stage.sample_shape, led.margin)
    per_area = 4.0 * s.rest_density / s.mass  # particles per unit area, compressed 4x
    if led.splat == "bilinear":
        n = per_area * 4.0 * cw * ch  # the 2 x 2 cells around a centre
        return n * s.mass / (s.rest_density * cw * ch) * (1.0 / cw + 1.0 / ch)
    h = s.h
    poly6 = 4.0 / (math.pi * h**8)
    steepest = 6.0 * poly6 * (h / math.sqrt(5.0)) * (0.8 * h * h) ** 2  # max |dW/dr|
    return per_area * math.pi * h * h * s.mass / s.rest_density * steepest


def channel_slope(cfg: Config) -> float:
    """The steepest change of a channel value (0-255) per unit of level."""
    led = cfg.leds
    if led.palette == "solid":
        return float(max(led.color))
    cols = np.asarray(led.colors, np.float64).reshape(-1, 3)
    if len(cols) == 1:
        return 0.0
    return float(np.abs(np.diff(cols, axis=0)).max() * (len(cols) - 1))


def golden_header(cfg: Config, golden: dict) -> str:
    checks, fsteps = golden["check_steps"], golden["frame_steps"]
    frame_check = [checks.index(s) if s in checks else -1 for s in fsteps]
    n = golden["start"].shape[0]
    count = golden["wire"].shape[1] // 3
    lines = [
        "/* Generated by `taichi-pbf firmware`: a Taichi run of the config from a gentle start",
        "   (the particles at rest density on the floor of the box), for golden_test.c. */",
        "#ifndef GOLDEN_H", "#define GOLDEN_H", "", '#include "pbf.h"', "",
        _define("GOLDEN_STEPS", len(golden["gravity"])),
        _define("GOLDEN_CHECKS", len(checks)), _define("GOLDEN_FRAMES", len(fsteps)),
        _define("GOLDEN_TOL_5", f64(TOL_5)), _define("GOLDEN_TOL_10", f64(TOL_10)),
        _define("GOLDEN_WIRE_TOL", f64(WIRE_TOL)),
        "/* How far a move of GOLDEN_WIRE_TOL can shift a channel value before rounding, and a",
        "   raw density, at most (see level_lipschitz in taichi_pbf/firmware). */",
        _define("GOLDEN_EDGE", f64(channel_slope(cfg) * level_lipschitz(cfg) * WIRE_TOL)),
        _define("GOLDEN_EDGE_RATIO", f64(level_lipschitz(cfg) * WIRE_TOL)),
        _define("GOLDEN_STEPS_PER_FRAME", f64(1.0 / (cfg.render.fps * cfg.sim.dt))),
        "",
        f"static const pbf_vec2 GOLDEN_INIT_XY[{n}] = {_vec_list(golden['start'])};",
        "/* Gravity of each step (sim units/s^2). */",
        f"static const pbf_vec2 GOLDEN_GRAVITY[GOLDEN_STEPS] = {_vec_list(golden['gravity'])};",
        f"static const int GOLDEN_CHECK_STEP[GOLDEN_CHECKS] = {_int_list(checks)};",
        f"static const pbf_vec2 GOLDEN_XY[GOLDEN_CHECKS][{n}] = {{",
        ",\n".join(_vec_list(p) for p in golden["positions"]),
        "};",
        f"static const int GOLDEN_FRAME_STEP[GOLDEN_FRAMES] = {_int_list(fsteps)};",
        "/* Index into GOLDEN_XY of each frame's positions (-1: the start). */",
        f"static const int GOLDEN_FRAME_CHECK[GOLDEN_FRAMES] = {_int_list(frame_check)};",
        f"static const uint8_t GOLDEN_WIRE[GOLDEN_FRAMES][{count * 3}] = {{",
        ",\n".join(_int_list(w) for w in golden["wire"]),
        "};", "", "#endif", "",
    ]
    return "\n".join(lines)


# --- the folder ----------------------------------------------------------------------------

def write_folder(cfg: Config, out: Path, *, measure: bool = True,
                 golden: dict | None = None) -> dict:
    """Write the firmware folder for `cfg` into `out`; return the measured figures (empty
    without `measure` or without the tools)."""
    check_supported(cfg)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out: {out}: {exc.strerror or exc}; allowed: a folder that can be "
                          "created or written") from None
    src = source_dir()
    for name in SOURCES:
        write_text(out / name, (src / name).read_text())
    write_text(out / "fluid_config.h", config_header(cfg))
    write_text(out / "golden.h", golden_header(cfg, golden or golden_vectors(cfg)))
    figures = measure_folder(cfg, out) if measure else {}
    write_text(out / "report.md", report_text(cfg, figures))
    return figures


# --- measuring ------------------------------------------------------------------------------

def missing_tools() -> list[str]:
    """The cross tools `make arm` and `make emulate` need that are not on PATH."""
    return [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm", "make")
            if shutil.which(t) is None]


def _make(folder: Path, target: str) -> str:
    try:
        proc = subprocess.run(["make", "-s", "-C", str(folder), target], capture_output=True,
                              text=True, timeout=QEMU_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"make {target} in {folder} took more than {QEMU_TIMEOUT_S} s") from None
    if proc.returncode != 0 or "No such file" in proc.stderr:
        raise RuntimeError(f"make {target} in {folder} failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def parse_sizes(text: str) -> dict:
    m = re.search(r"solver \+ LED stage.*?flash (\d+) bytes, RAM (\d+) bytes", text)
    g = re.search(r"golden test image.*?flash (\d+) bytes, RAM (\d+) bytes", text)
    if not (m and g):
        raise RuntimeError(f"make arm printed no sizes:\n{text}")
    return {"flash": int(m[1]), "ram": int(m[2]), "image_flash": int(g[1]),
            "image_ram": int(g[2])}


def parse_emulate(text: str) -> dict:
    m = re.search(r"instructions: (\d+) per step, (\d+) per LED frame, (\d+) per frame", text)
    if not m or "golden: PASS" not in text:
        raise RuntimeError(f"make emulate did not pass:\n{text}")
    return {"step": int(m[1]), "led": int(m[2]), "frame": int(m[3])}


def bench_config(cfg: Config, n: int) -> Config:
    """The config's fluid at another resolution: the same box and fluid area, n particles at rest
    density on the floor, mass and h scaled so each particle keeps its number of neighbours."""
    n0 = len(initial_positions(cfg))
    ratio = n0 / n
    scaled = cfg.replace({"sim.mass": cfg.sim.mass * ratio, "sim.h": cfg.sim.h * math.sqrt(ratio),
                          "scene.blocks": [],
                          "scene.fills": [{"lower": [0.0, 0.0], "upper": list(cfg.sim.box),
                                           "n": n}]})
    return scaled


def measure_table(cfg: Config) -> dict:
    """Instructions per step (iterations 1-4) and per LED frame for each N of the table, each
    built from the source folder into a scratch folder and run under QEMU."""
    table = {}
    with tempfile.TemporaryDirectory(prefix="taichi-pbf-bench-") as tmp:
        for n in TABLE_N:
            folder = Path(tmp) / f"n{n}"
            folder.mkdir()
            bc = bench_config(cfg, n)
            for name in SOURCES:
                shutil.copy(source_dir() / name, folder / name)
            (folder / "fluid_config.h").write_text(config_header(bc, gentle_start(bc)))
            (folder / "golden.h").write_text("")
            text = _make(folder, "bench") + _make(folder, "size")
            sizes = re.search(r"solver \+ LED stage.*?flash (\d+) bytes, RAM (\d+) bytes", text)
            row = {"flash": int(sizes[1]), "ram": int(sizes[2])}
            for it, val in re.findall(r"^bench \d+ (\w+) (\d+)$", text, re.M):
                row[it] = int(val)
            table[n] = row
    return table


def measure_folder(cfg: Config, out: Path) -> dict:
    missing = missing_tools()
    if missing:
        return {"missing": missing}
    figures = parse_sizes(_make(out, "arm"))
    figures["emulate"] = parse_emulate(_make(out, "emulate"))
    figures["table"] = measure_table(cfg)
    return figures


# --- report.md -----------------------------------------------------------------------------

def ms_range(instructions: float) -> tuple[float, float]:
    return tuple(instructions * cpi / MCU_HZ * 1e3 for cpi in CPI_RANGE)


def report_text(cfg: Config, figures: dict) -> str:
    n = len(initial_positions(cfg))
    spf = 1.0 / (cfg.render.fps * cfg.sim.dt)
    lines = [f"# Firmware report: {cfg.name}", "",
             f"{n} particles, {cfg.sim.iterations} iterations, dt {cfg.sim.dt:g} s, "
             f"{cfg.render.fps:g} fps ({spf:.4g} steps a frame), "
             f"{cfg.leds.width} x {cfg.leds.height} LEDs ({cfg.leds.mode}).", ""]
    if not figures:
        lines += ["Not measured (written with `--no-measure`): `make arm` and `make emulate` "
                  "here give flash, RAM and the instructions per step; `taichi-pbf firmware` "
                  "without `--no-measure` writes them here with the table over N and "
                  "iterations.", ""]
        return "\n".join(lines)
    if "missing" in figures:
        lines += ["Not measured: " + ", ".join(figures["missing"]) + " not found. On Debian: "
                  "`apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm`, "
                  "then `make arm` and `make emulate` here (or rerun `taichi-pbf firmware`).", ""]
        return "\n".join(lines)
    e = figures["emulate"]
    lo, hi = ms_range(e["frame"])
    lines += [
        "## Memory (`make arm`: arm-none-eabi-gcc -O2, Cortex-M4F hard float)", "",
        "| | flash | RAM |", "| --- | --- | --- |",
        f"| solver + LED stage (pbf.o + led.o) | {figures['flash']:,} B | {figures['ram']:,} B |",
        f"| golden test image (newlib, printf, golden.h) | {figures['image_flash']:,} B | "
        f"{figures['image_ram']:,} B |", "",
        "RAM is static data only (every array is sized at compile time); the stack comes on top "
        "(the solver's frames are small: no recursion, no arrays on the stack).", "",
        "## Cost (`make emulate`: QEMU netduinoplus2, STM32F405, `-icount shift=0`)", "",
        f"- instructions per step: {e['step']:,}",
        f"- instructions per LED frame: {e['led']:,}",
        f"- instructions per frame ({spf:.4g} steps + 1 LED frame): {e['frame']:,}",
        f"- estimated time per frame at 84 MHz: {lo:.2f} - {hi:.2f} ms "
        f"(budget {FRAME_BUDGET_MS:.1f} ms at 60 fps)", "",
        "Instructions were counted on the golden test's 10 steps (gentle start, the config's "
        "gravity) by SysTick under QEMU's instruction counting (one instruction per "
        "nanosecond of virtual time), calibrated on a loop of known length.", "",
    ]
    lines += _table_lines(cfg, figures["table"], spf)
    lines += _assumption_lines()
    return "\n".join(lines)


def _table_lines(cfg: Config, table: dict, spf: float) -> list[str]:
    n0 = len(initial_positions(cfg))
    head = "| N | " + " | ".join(f"{it} iteration{'s' if it > 1 else ''}"
                                 for it in TABLE_ITERATIONS) + " | LED frame |"
    lines = [
        "## ms per frame at 84 MHz against the 16.7 ms budget of 60 fps", "",
        f"Each cell: {spf:.4g} steps + one LED frame, as a range for "
        f"{CPI_RANGE[0]}-{CPI_RANGE[1]} cycles per instruction; "
        "**bold** where even the slow end fits 16.7 ms, *italic* where only the fast end does. "
        f"Scene: the config's fluid area at rest density in the same box (N particles, mass x "
        f"{n0}/N, h x sqrt({n0}/N): every particle keeps about the same number of neighbours); "
        "instructions averaged over 4 steps after 2, gravity down.", "",
        head, "| --- " * (len(TABLE_ITERATIONS) + 2) + "|",
    ]
    fit = {}
    for n in TABLE_N:
        row = table[n]
        cells = []
        for it in TABLE_ITERATIONS:
            instr = row[str(it)] * spf + row["led"]
            lo, hi = ms_range(instr)
            text = f"{lo:.1f}-{hi:.1f}"
            if hi <= FRAME_BUDGET_MS:
                text = f"**{text}**"
            elif lo <= FRAME_BUDGET_MS:
                text = f"*{text}*"
            cells.append(text)
            fit[(n, it)] = (lo, hi)
        led_lo, led_hi = ms_range(row["led"])
        lines.append(f"| {n} | " + " | ".join(cells) + f" | {led_lo:.2f}-{led_hi:.2f} |")
    lines += ["", "Instructions per step (iterations 1-4) and per LED frame, and the static RAM "
              "and flash of the solver and LED stage (pbf.o + led.o) at each N:", "",
              "| N | " + " | ".join(str(it) for it in TABLE_ITERATIONS) + " | LED | RAM | flash |",
              "| --- " * (len(TABLE_ITERATIONS) + 4) + "|"]
    for n in TABLE_N:
        row = table[n]
        lines.append(f"| {n} | " + " | ".join(f"{row[str(it)]:,}" for it in TABLE_ITERATIONS)
                     + f" | {row['led']:,} | {row['ram']:,} B | {row['flash']:,} B |")
    lines += ["", *_limit_lines(cfg, table, fit), ""]
    return lines


def _limit_lines(cfg: Config, table: dict, fit: dict) -> list[str]:
    """What sets the largest N that keeps 60 fps at the config's iterations."""
    it = min(max(cfg.sim.iterations, TABLE_ITERATIONS[0]), TABLE_ITERATIONS[-1])
    sure = [n for n in TABLE_N if fit[(n, it)][1] <= FRAME_BUDGET_MS]
    maybe = [n for n in TABLE_N if fit[(n, it)][0] <= FRAME_BUDGET_MS]
    big = TABLE_N[-1]
    per_particle = (table[big][str(it)] - table[TABLE_N[0]][str(it)]) / (big - TABLE_N[0])
    pass_cost = table[big]["2"] - table[big]["1"]
    rest = table[big]["1"] - pass_cost
    ram_per_particle = (table[big]["ram"] - table[TABLE_N[0]]["ram"]) / (big - TABLE_N[0])
    fits = (f"at most {sure[-1]} particles fit 60 fps for certain" if sure
            else "no N of the table fits 60 fps for certain")
    fits += (f", {maybe[-1]} at the fast end of the range" if maybe and maybe != sure
             else "")
    return [
        f"**What limits N at 60 fps.** With {it} iteration{'s' if it > 1 else ''}, {fits}. "
        "The limit is processor time, not memory: the step costs about "
        f"{per_particle:,.0f} instructions per particle (every particle keeps its neighbours, "
        "so the cost grows linearly in N), while the static RAM grows by about "
        f"{ram_per_particle:,.0f} bytes per particle: {table[big]['ram'] / 1024:.1f} KiB at "
        f"N = {big}, inside the 64-96 KiB of an STM32F401 (the pairs pool, 2 bytes per kept "
        "pair, is the largest part; `-DPBF_NB_POOL=...` shrinks it at the cost of rescans). "
        f"A step is almost all Jacobi passes (at N = {big}: {pass_cost:,.0f} instructions a "
        f"pass, {max(rest, 0):,.0f} for the rest), so fewer iterations, a longer dt (fewer "
        "steps a frame) or a lower frame rate are what buy particles.",
    ]


def _assumption_lines() -> list[str]:
    lo, hi = CPI_RANGE
    return [
        "## Assumptions", "",
        f"Instructions are not cycles. The estimate multiplies the counted instructions by {lo}-"
        f"{hi} cycles per instruction, for a Cortex-M4F at 84 MHz (STM32F401) running from "
        "flash with 2 wait states. Why that range:", "",
        "- `python -m taichi_pbf.firmware.cpi .` (after `make arm`) replays the golden test in "
        "QEMU, logs every executed instruction of the solver, the LED stage and the soft-float "
        "helpers, and weighs each with the Cortex-M4 cycle tables. For the patch it gave 1.38 "
        "cycles per instruction at best and 1.74 at worst: most instructions are single-cycle "
        "(FPU add and multiply, integer ALU); loads take 1-2 cycles; taken branches refill the "
        "pipeline (1-3 cycles, plus 2 wait states on an ART accelerator miss); VSQRT and VDIV "
        "take 14 cycles each but are about 1% of the instructions;",
        f"- {lo} is the best case rounded; {hi} adds to the worst case what the model cannot "
        "see: literal-pool loads from flash that miss the ART data cache, bus contention with "
        "the WS2812 DMA, and the I-cache misses of a firmware larger than this test.", "",
        "Not counted: the MPU-6050 read over I2C and the WS2812 output (a timer with DMA: "
        "about 30 us per LED on the wire, 1.9 ms for 64 LEDs, which overlaps the next step). "
        "No hardware was tested: these are emulator counts and a modelled cycle range, not "
        "timings on a board.", "",
    ]
