"""Memory and disk a run (or a batch, or a sweep) will need, estimated from its validated config
before anything is allocated, and checked against what the machine has and what the user allows.

The estimate is a small formula over counts that the config fixes: particles, binning cells,
neighbour-table slots per particle, pixels of the previews, LEDs and frames. The byte counts per
item are the named constants below; they follow the solver's and the writers' layouts and are
checked against `Simulation.memory_bytes()` and real run folders by tests/test_resources.py, so
a change of layout means a change of constants here.

Two checks, with different limits:
- `check_config` (from `Config`): what no machine of this one's size could run, and what Taichi
  cannot even represent (an array dimension above 2^31 - 1). A `Config` that passes it can be
  handed to `Simulation` without a Taichi error.
- `check_run` / `check_sweep` (before a run or a sweep starts): the memory free now
  (MemAvailable, a cgroup limit) or the user's `--max-memory` (TAICHI_PBF_MAX_MEMORY), and the
  free disk under the output folder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from . import geometry
from .errors import ConfigError
from .geometry import ceil_big
from .inputs import size_text
from .machine import free_disk, free_memory, machine_memory

# --- the solver's arrays (taichi_pbf/solver) -----------------------------------------------
# Per particle: 11 f32 state rows (position, previous position, two corrections, the list's
# build position, lambda) = 44 and 3 i32 id rows = 12.
SOLVER_BYTES_PER_PARTICLE = 56
SOLVER_BYTES_PER_CELL = 4  # one i32 a cell (count, end, then start of its slots)
SOLVER_BYTES_PER_SLOT = 4  # one i32 neighbour index
# The list holds pairs within h (1 + sim.skin), and the table starts with room for a fluid at
# rest density there, ceil(pi (h (1 + skin))^2 rho0 / m) neighbours; cells are that wide.
NEIGHBOUR_SLACK, NEIGHBOUR_EXTRA, NEIGHBOUR_MIN = 1.0, 1, 2
TAICHI_MAX_DIM = 2**31 - 1  # Taichi refuses an ndarray dimension above this

# --- the rest of the process ----------------------------------------------------------------
PROCESS_BYTES = 256 << 20  # Python, NumPy, Taichi and its compiled kernels (RSS of a small run)
PREVIEW_WORKER_BYTES = 96 << 20  # the process that draws and encodes previews (59 MB RSS)
HOST_BYTES_PER_PARTICLE = 84  # NumPy: the (n, 5) f32 read-back table, positions, velocities
FRAME_BYTES = 2048  # per frame held to the end: metrics row, LED frame object, gravity
LED_BYTES_PER_LED = 3 + 3 + 8  # per frame held: rgb, wire bytes, float64 level
PARTICLE_FRAME_BYTES = 2 * 8  # output.particles: (x, y) float32 held, then stacked once more
PIXEL_BYTES_HELD = 3 * 12  # per preview pixel: RGB, in 8 queued + 4 live copies per writer
FIELD_PIXEL_WORK = 72  # per field-view pixel: float64 RGB working images while drawing it
STENCIL_ELEMENT_BYTES = 28  # density sampling: f32 weights, i64 indices, f64 scatter weights
STENCIL_CHUNK = 1 << 17  # density_grid's work chunk (taichi_pbf/sampler.py)
GIF_MAX_SIDE = 65535

# --- files ---------------------------------------------------------------------------------
GIF_BYTES_PER_PIXEL = 0.15  # LZW of changed rectangles; the patch measures 0.10 (1 s) to 0.17 (4 s)
LEDS_H_BYTES_PER_BYTE = 11  # "0x1f, " and line breaks per wire byte
METRICS_BYTES_PER_FRAME = 420
POWER_CSV_BYTES_PER_FRAME = 40
FIXED_FILE_BYTES = 256 << 10  # config.yaml, preview.png, layout.png, ledmap.json

# Runs one sweep spec may expand to: each is validated (about a millisecond) and gets a folder
# before the first starts; beyond this a typo (a 10^9 grid) would hang the planning.
MAX_RUNS = 100_000


@dataclass
class Part:
    what: str  # "neighbour table (1.2e+13 slots per particle x 128 particles)"
    keys: tuple[str, ...]  # the config keys that set its size
    bytes: float


@dataclass
class Estimate:
    memory: list[Part] = field(default_factory=list)
    disk: list[Part] = field(default_factory=list)

    @property
    def memory_bytes(self) -> float:
        return sum(p.bytes for p in self.memory)

    @property
    def disk_bytes(self) -> float:
        return sum(p.bytes for p in self.disk)

    def biggest(self, kind: str) -> Part:
        return max(getattr(self, kind), key=lambda p: p.bytes)

    def __add__(self, other: Estimate) -> Estimate:
        return Estimate(self.memory + other.memory, self.disk + other.disk)

    def note(self) -> str:
        """For progress lines: `~180 MiB RAM, ~9.1 MiB disk`."""
        return f"~{size_text(self.memory_bytes)} RAM, ~{size_text(self.disk_bytes)} disk"


# --- counts the config fixes -----------------------------------------------------------------


def cells(cfg) -> float:
    """Binning cells of one simulation (a float: it may be astronomically large)."""
    return geometry.cell_count(cfg.sim)


def neighbour_slots(cfg) -> float:
    """Neighbour-table slots per particle once the solver has binned the starting scene: room
    for a fluid at rest density, or the densest start block's count within the list radius
    if that is more (the table widens to it on the first binning)."""
    radius = geometry.list_radius(cfg.sim)
    rest = geometry.rest_neighbours(cfg.sim)
    if not math.isfinite(rest):
        return rest
    slots = max(NEIGHBOUR_MIN, math.floor(rest * NEIGHBOUR_SLACK) + NEIGHBOUR_EXTRA)
    for b in cfg.scene.blocks:
        across = 2 * radius / b.spacing + 1  # lattice points across the list's diameter
        nx, ny = min(b.count[0], across), min(b.count[1], across)
        inside = nx * ny * (math.pi / 4 if nx == ny == across else 1.0)
        if math.isfinite(inside):
            slots = max(slots, math.floor(inside) + NEIGHBOUR_EXTRA)
        else:
            return inside
    return slots


def field_pixels(cfg) -> tuple[float, float]:
    """(width, height) of the field view in pixels (the previews size it by the same rule)."""
    w, h = geometry.field_size_px(cfg)
    return float(w), float(h)


def _led_pixels(cfg) -> float:
    pitch = geometry.led_pitch(cfg)
    return float(pitch * cfg.leds.width * pitch * cfg.leds.height)


def _stencil(h: float, cell_w: float, cell_h: float) -> float:
    """Elements density_grid works on for one particle on a grid of this cell size, at most
    (sampler.stencil_offsets may leave the outer ring out; this stays an upper bound, and
    works for sizes beyond float64's integers)."""
    return (2 * ceil_big(h / cell_w) + 2) * (2 * ceil_big(h / cell_h) + 2)


def _led_count(cfg) -> float:
    return float(cfg.leds.width * cfg.leds.height)


# --- estimates -------------------------------------------------------------------------------


def solver_bytes(cfgs) -> float:
    """Bytes of the solver's Taichi arrays for these configs as one batch: the formula that
    `Simulation.memory_bytes()` measures once they are allocated."""
    cfgs = list(cfgs) if isinstance(cfgs, (list, tuple)) else [cfgs]
    n = sum(geometry.particle_count(c) for c in cfgs)
    slots = max(neighbour_slots(c) for c in cfgs)
    return (n * (SOLVER_BYTES_PER_PARTICLE + slots * SOLVER_BYTES_PER_SLOT)
            + sum(cells(c) for c in cfgs) * SOLVER_BYTES_PER_CELL)


def estimate(cfgs, *, previews: bool = True) -> Estimate:
    """Memory and disk of these configs run as one batch (one Simulation)."""
    cfgs = list(cfgs) if isinstance(cfgs, (list, tuple)) else [cfgs]
    n = sum(geometry.particle_count(c) for c in cfgs)
    slots = max(neighbour_slots(c) for c in cfgs)  # one table width for the whole batch
    ncell = sum(cells(c) for c in cfgs)
    est = Estimate()
    est.memory += [
        Part("Python, NumPy and Taichi themselves", (), PROCESS_BYTES),
        Part(f"particles ({n} in all)", ("scene.blocks", "scene.fills"),
             n * (SOLVER_BYTES_PER_PARTICLE + HOST_BYTES_PER_PARTICLE)),
        Part(f"neighbour table ({slots:.3g} slots per particle x {n} particles)",
             ("sim.h", "sim.rest_density", "sim.mass"), n * slots * SOLVER_BYTES_PER_SLOT),
        Part(f"cell grid ({ncell:.3g} cells of size sim.h)", ("sim.box", "sim.h"),
             ncell * SOLVER_BYTES_PER_CELL),
    ]
    if previews:
        est.memory.append(Part("the preview worker process", (), PREVIEW_WORKER_BYTES))
    for c in cfgs:
        est = est + _outputs(c, previews)
    return est


def _outputs(cfg, previews: bool) -> Estimate:
    frames, n, leds = cfg.output.frames, geometry.particle_count(cfg), _led_count(cfg)
    est = Estimate()
    held = frames * (FRAME_BYTES + leds * LED_BYTES_PER_LED
                     + (n * PARTICLE_FRAME_BYTES if cfg.output.particles else 0))
    keys = ("output.frames", "leds.width", "leds.height") + (
        ("output.particles",) if cfg.output.particles else ())
    est.memory.append(Part(f"{frames} frames held for the outputs", keys, held))
    if cfg.leds.mode == "density" and cfg.leds.splat == "kernel":
        w, h = cfg.sim.box
        margin = cfg.leds.margin
        cw, ch = (w - 2 * margin) / cfg.leds.width, (h - 2 * margin) / cfg.leds.height
        elements = max(STENCIL_CHUNK, _stencil(cfg.sim.h, cw, ch))
        est.memory.append(Part("LED density sampling (sim.h against the LED pitch)",
                               ("sim.h", "leds.width", "leds.height"),
                               elements * STENCIL_ELEMENT_BYTES))
    if previews:
        fw, fh = field_pixels(cfg)
        pixels = fw * fh + _led_pixels(cfg)
        both = pixels * 1.1  # side by side: both pictures and a caption strip
        cell = cfg.sim.box[0] / max(4.0, fw // 2)
        elements = max(STENCIL_CHUNK, _stencil(cfg.sim.h, cell, cell))
        est.memory.append(Part(f"previews ({fw:.0f} x {fh:.0f} px field view)",
                               ("render.height", "sim.box"),
                               (pixels + both) * PIXEL_BYTES_HELD + fw * fh * FIELD_PIXEL_WORK
                               + elements * STENCIL_ELEMENT_BYTES))
        if cfg.render.gif or cfg.render.mp4:
            shown = math.ceil(frames / cfg.render.stride)
            est.disk.append(Part(f"animations ({shown} frames of {pixels + both:.3g} px)",
                                 ("output.frames", "render.stride", "render.height"),
                                 shown * (pixels + both) * GIF_BYTES_PER_PIXEL
                                 * (1 + cfg.render.mp4)))
    if cfg.output.leds:
        wire = leds * 3
        est.disk.append(Part("LED exports (leds.npz, leds.h, power.csv)",
                             ("output.frames", "leds.width", "leds.height"),
                             frames * (wire * (2 + LEDS_H_BYTES_PER_BYTE)
                                       + POWER_CSV_BYTES_PER_FRAME)))
    if cfg.output.particles:
        est.disk.append(Part("particles.npz", ("output.frames", "output.particles"),
                             frames * n * 8.0))
    est.disk.append(Part("metrics.json and the fixed files", ("output.frames",),
                         frames * METRICS_BYTES_PER_FRAME + FIXED_FILE_BYTES))
    return est


# --- checks ---------------------------------------------------------------------------------


def _refuse_memory(est: Estimate, limit: float, where: str, what: str) -> ConfigError:
    keyed = [p for p in est.memory if p.keys]
    part = max(keyed, key=lambda p: p.bytes)
    if sum(p.bytes for p in keyed) <= limit:  # no setting is to blame: the limit is too low
        fixed = est.biggest("memory")
        head = "--max-memory" if "--max-memory" in where else "memory"
        return ConfigError(f"{head}: {what} needs about {size_text(est.memory_bytes)} of memory, "
                           f"{size_text(fixed.bytes)} of it for {fixed.what}; more than the "
                           f"{size_text(limit)} {where}")
    return ConfigError(f"{', '.join(part.keys)}: {what} needs about "
                       f"{size_text(est.memory_bytes)} of memory, {size_text(part.bytes)} of it "
                       f"for the {part.what}; more than the {size_text(limit)} {where}")


def check_config(cfg) -> None:
    """Refuse what Taichi cannot represent or no run on this machine could hold."""
    n, slots, ncell = geometry.particle_count(cfg), neighbour_slots(cfg), cells(cfg)
    if n * slots > TAICHI_MAX_DIM:
        s = cfg.sim
        raise ConfigError(
            f"sim.h = {s.h:g}, sim.rest_density = {s.rest_density:g}, sim.mass = {s.mass:g}: "
            f"the neighbour table would need {slots:.3g} "
            f"slots per particle x {n} particles = {n * slots:.3g}, more than the "
            f"{TAICHI_MAX_DIM} a Taichi array holds (pi (h (1 + skin))^2 rest_density / mass "
            "is the neighbour count at rest: lower sim.h or sim.rest_density, or raise "
            "sim.mass)")
    if ncell + 1 > TAICHI_MAX_DIM:
        w, h = cfg.sim.box
        raise ConfigError(f"sim.box = [{w:g}, {h:g}], sim.h = {cfg.sim.h:g}: {ncell:.3g} binning "
                          f"cells (box / (h (1 + skin)) per axis), more than the "
                          f"{TAICHI_MAX_DIM} a Taichi "
                          "array holds: raise sim.h")
    if cfg.render.gif or cfg.render.mp4:
        fw, fh = field_pixels(cfg)
        if fw > GIF_MAX_SIDE:
            raise ConfigError(f"render.height, sim.box: the field view would be {fw:.3g} px "
                              f"wide ({cfg.render.height} px high, box {cfg.sim.box[0]:g} x "
                              f"{cfg.sim.box[1]:g}); animation frames are at most "
                              f"{GIF_MAX_SIDE} px a side")
    total, where = machine_memory()
    est = estimate([cfg])
    if est.memory_bytes > total:
        raise _refuse_memory(est, total, where, "this run")


def _check_batch_dims(cfgs, what: str) -> None:
    """A batch shares one neighbour table and one cell table: each config can fit Taichi's
    array limit while their sum does not."""
    if len(cfgs) < 2:
        return
    n = sum(geometry.particle_count(c) for c in cfgs)
    slots = max(neighbour_slots(c) for c in cfgs)
    ncell = sum(cells(c) for c in cfgs)
    if n * slots > TAICHI_MAX_DIM or ncell + 1 > TAICHI_MAX_DIM:
        raise ConfigError(f"batch_size: {what} would need {n * slots:.3g} neighbour-table slots "
                          f"and {ncell:.3g} cells in one simulation, more than the "
                          f"{TAICHI_MAX_DIM} a Taichi array holds: run fewer at once")


def check_simulation(cfgs) -> None:
    """For `Simulation(configs)` built directly: a batch whose shared tables Taichi cannot hold,
    or whose solver arrays exceed the memory free now, is a ConfigError before allocation."""
    cfgs = list(cfgs) if isinstance(cfgs, (list, tuple)) else [cfgs]
    _check_batch_dims(cfgs, f"this batch of {len(cfgs)} simulations")
    need, (limit, where) = solver_bytes(cfgs), free_memory()
    if need > limit:
        raise ConfigError(f"sim.h, sim.rest_density, scene: the solver's arrays for "
                          f"{len(cfgs)} simulation(s) need about {size_text(need)}, more than the "
                          f"{size_text(limit)} {where}")


def check_run(cfgs, out_dirs, *, previews: bool = True) -> Estimate:
    """Before a run (or a batch) starts: memory free now, disk free under its folders."""
    _check_batch_dims(cfgs, f"this batch of {len(cfgs)} runs")
    est = estimate(cfgs, previews=previews)
    limit, where = free_memory()
    if est.memory_bytes > limit:
        raise _refuse_memory(est, limit, where, "this run" if len(cfgs) == 1 else
                             f"this batch of {len(cfgs)} runs")
    if out_dirs:  # None: nothing is written (stream)
        _check_disk(est, Path(out_dirs[0]), "this run")
    return est


def _check_disk(est: Estimate, out: Path, what: str) -> None:
    free = free_disk(out)
    if est.disk_bytes > free:
        part = est.biggest("disk")
        raise ConfigError(f"{', '.join(part.keys)}: {what} writes about "
                          f"{size_text(est.disk_bytes)} (mostly {part.what}: "
                          f"{size_text(part.bytes)}), more than the {size_text(free)} free "
                          f"on the disk of {out}")


def check_sweep(batches: list[list], out: Path, *, previews: bool, parallel: int = 1,
                memory: bool = True) -> Estimate:
    """Before a sweep starts: its largest batch (times the batches run at once) must fit the
    memory free now, and all its runs the disk."""
    if not batches:
        return Estimate()
    for b in batches:
        _check_batch_dims(b, f"a batch of {len(b)} runs")
    per_batch = [estimate(b, previews=previews) for b in batches]
    largest = max(per_batch, key=lambda e: e.memory_bytes)
    at_once = min(parallel, len(batches))
    limit, where = free_memory()
    if memory and largest.memory_bytes * at_once > limit:
        what = (f"its largest batch ({len(batches[per_batch.index(largest)])} runs)"
                + (f" x {at_once} at once" if at_once > 1 else ""))
        scaled = Estimate([Part(p.what, p.keys, p.bytes * at_once) for p in largest.memory])
        raise _refuse_memory(scaled, limit, where, f"the sweep: {what}")
    total = Estimate(disk=[p for e in per_batch for p in e.disk])
    _check_disk(total, out, f"the sweep ({sum(len(b) for b in batches)} runs)")
    return Estimate(largest.memory, total.disk)
