"""Runs: config -> simulation -> per frame (sampler -> LED stage -> renderer) -> run folder.

Frames are taken every 1/render.fps seconds of simulated time (frame f at t = f / fps, frame 0
the initial state); the solver takes whole steps of sim.dt in between, with gravity evaluated
at the start of each step. `run_batch` advances several compatible configs (same dt, fps and
frame count) in one batched Simulation and writes one run folder each; `run` is a batch of one.
"""

from __future__ import annotations

import math
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

import render

from . import __version__, sampler
from .atomic import atomic_open, write_json, write_text
from .config import Config
from .errors import ConfigError, SimulationError
from .gravity import gravity_source
from .leds import LedStage
from .leds import export as led_export
from .solver import Simulation

FIELD_GRID_PX = 2  # the field view samples density every 2 px and upsamples (smooth anyway)


@dataclass
class RunResult:
    out_dir: Path
    frames: int
    metrics: dict
    files: list[str] = field(default_factory=list)
    error: str | None = None  # set when the simulation failed (the folder then has error.txt)


@dataclass
class Frame:
    index: int
    t: float
    positions: np.ndarray
    velocities: np.ndarray
    gravity: np.ndarray
    diagnostics: object
    led: object


class Progress:
    """A one-line progress bar on stderr, only when it is a terminal."""

    def __init__(self, total: int, enabled: bool, label: str = "frame"):
        self.total, self.label = total, label
        self.enabled = enabled and sys.stderr.isatty()
        self.start = time.perf_counter()
        self._last = 0.0

    def update(self, done: int, steps: int) -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 0.1 and done < self.total):
            return
        self._last = now
        elapsed = now - self.start
        eta = elapsed / max(done, 1) * (self.total - done)
        bar = "#" * int(30 * done / self.total)
        sys.stderr.write(f"\r[{bar:<30}] {self.label} {done}/{self.total}  "
                         f"{steps / max(elapsed, 1e-9):8.0f} steps/s  ETA {eta:5.1f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def default_out_dir(cfg: Config) -> Path:
    return Path(cfg.output.dir) if cfg.output.dir else Path("runs") / cfg.name


def led_stage(cfg: Config) -> LedStage:
    return LedStage.from_section(cfg.leds, box=tuple(cfg.sim.box), h=cfg.sim.h,
                                 mass=cfg.sim.mass, rest_density=cfg.sim.rest_density,
                                 base_dir=cfg.base_dir)


def batch_key(cfg: Config) -> tuple:
    """Configs with equal keys can share one batched Simulation."""
    return (cfg.sim.arch, cfg.sim.dt, cfg.render.fps, cfg.output.frames)


def frames(cfgs: list[Config], sim: Simulation, stages: list[LedStage], clock: dict):
    """Simulate frame by frame; yield, per frame, one `Frame` per simulation (None once that
    simulation has failed: `sim.failure(b)` says why)."""
    cfg0 = cfgs[0]
    sources = [gravity_source(c) for c in cfgs]
    fps, dt = cfg0.render.fps, cfg0.sim.dt
    dead = [False] * len(cfgs)
    for f in range(cfg0.output.frames):
        t = time.perf_counter()
        n_steps = int(round(f / fps / dt)) - sim.steps
        if n_steps > 0:
            times = (sim.steps + np.arange(n_steps)) * dt
            g = np.stack([s.at(times) for s in sources], axis=1)
            try:
                sim.step(n_steps, gravity=g)
            except SimulationError:
                pass  # a batch of one raises; sim.failed() below tells every case alike
        t1 = time.perf_counter()
        failed = sim.failed()
        out = []
        for b in range(len(cfgs)):
            if dead[b] or failed[b]:
                dead[b] = True
                out.append(None)
                continue
            t2 = time.perf_counter()
            pos, vel, diag = sim.positions(b), sim.velocities(b), sim.diagnostics(b)
            t3 = time.perf_counter()
            led = stages[b].frame(pos, vel)
            clock["readback"] += t3 - t2
            clock["leds"] += time.perf_counter() - t3
            out.append(Frame(f, sim.time, pos, vel, sources[b].at(np.array([sim.time]))[0],
                             diag, led))
        clock["simulate"] += t1 - t
        yield out


def run(cfg: Config, out_dir: Path | None = None, *, progress: bool = True) -> RunResult:
    """Simulate `cfg` and write its run folder. Raises SimulationError naming the frame."""
    result = run_batch([cfg], [out_dir if out_dir is not None else default_out_dir(cfg)],
                       progress=progress)[0]
    if result.error:
        raise SimulationError(result.error)
    return result


def run_batch(cfgs: list[Config], out_dirs: list[Path], *, progress: bool = True,
              previews: bool = True) -> list[RunResult]:
    """Run compatible configs together, one run folder each. A simulation that fails is
    recorded (error.txt, RunResult.error naming the frame) and does not stop the others."""
    if len({batch_key(c) for c in cfgs}) != 1:
        raise ConfigError("run_batch: configs differ in sim.arch, sim.dt, render.fps or "
                          "output.frames and cannot share one batched simulation")
    t0 = time.perf_counter()
    clock = {"setup": 0.0, "simulate": 0.0, "readback": 0.0, "leds": 0.0, "render": 0.0,
             "write": 0.0}
    outs = [Path(o) for o in out_dirs]
    for o in outs:
        o.mkdir(parents=True, exist_ok=True)
    sim = Simulation(cfgs)
    stages = [led_stage(c) for c in cfgs]
    records = [Record(c, s, o, previews) for c, s, o in zip(cfgs, stages, outs, strict=True)]
    clock["setup"] = time.perf_counter() - t0
    n_frames = cfgs[0].output.frames
    bar = Progress(n_frames, progress)
    try:
        for f, per_sim in enumerate(frames(cfgs, sim, stages, clock)):
            t = time.perf_counter()
            for b, (rec, fr) in enumerate(zip(records, per_sim, strict=True)):
                if fr is None:
                    rec.fail(f"frame {f}: {sim.failure(b)}")
                else:
                    rec.add(fr)
            clock["render"] += time.perf_counter() - t
            bar.update(f + 1, sim.steps)
            if all(r.error for r in records):
                break
    except BaseException:
        for r in records:
            r.abort()
        raise
    finally:
        bar.close()
    return [r.finish(sim, b, clock, t0) for b, r in enumerate(records)]


class Record:
    """Everything one simulation of a batch accumulates, and its run folder."""

    def __init__(self, cfg: Config, stage: LedStage, out: Path, previews: bool):
        self.cfg, self.stage, self.out = cfg, stage, out
        self.views = Views(cfg, stage, out) if previews else None
        self.per_frame: list[dict] = []
        self.led_frames = []
        self.positions = []
        self.error: str | None = None

    def add(self, fr: Frame) -> None:
        if self.views and fr.index % self.cfg.render.stride == 0:
            self.views.add(fr)
        self.led_frames.append(fr.led)
        if self.cfg.output.particles:
            self.positions.append(fr.positions)
        self.per_frame.append({"frame": fr.index, "t": round(fr.t, 9),
                               **_frame_metrics(fr.diagnostics, fr.led)})

    def fail(self, message: str) -> None:
        if self.error is None:
            self.error = message
            self.abort()

    def abort(self) -> None:
        if self.views:
            self.views.abort()
            self.views = None

    def finish(self, sim: Simulation, b: int, clock: dict, t0: float) -> RunResult:
        cfg, out = self.cfg, self.out
        t_write = time.perf_counter()
        files = []
        if self.error:
            write_text(out / "error.txt", self.error + "\n")
            files.append("error.txt")
        if self.views:
            files += self.views.close(out)
        frames_t = np.array([f["t"] for f in self.per_frame])
        current_ma = np.array([fr.current_ma for fr in self.led_frames], np.float64)
        if cfg.output.leds and self.led_frames:
            files += _write_led_outputs(out, cfg, self.stage, self.led_frames, frames_t,
                                        current_ma)
        if cfg.output.particles and self.positions:
            with atomic_open(out / "particles.npz") as fh:
                np.savez_compressed(fh, positions=np.array(self.positions, np.float32),
                                    t=frames_t)
            files.append("particles.npz")
        write_text(out / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
        files.append("config.yaml")
        wall = time.perf_counter() - t0
        clock = clock | {"write": time.perf_counter() - t_write}
        metrics = {
            "config": cfg.name,
            "status": "failed" if self.error else "done",
            "error": self.error,
            "summary": _summary(self.per_frame, current_ma, self.stage, sim, clock,
                                flicker_of(self.led_frames)),
            "wall_time_s": {k: round(v, 4) for k, v in clock.items()} | {"total": round(wall, 4)},
            "batch_size": sim.nsim,
            "versions": _versions(),
            "arch": cfg.sim.arch,
            "frames": self.per_frame,
        }
        write_json(out / "metrics.json", metrics)
        files.append("metrics.json")
        return RunResult(out, len(self.per_frame), metrics, sorted(files), self.error)


def _frame_metrics(diag, led) -> dict:
    return {
        "compression_mean": round(diag.compression_mean, 6),
        "compression_max": round(diag.compression_max, 6),
        "density_mean": round(diag.density_mean, 6),
        "kinetic_energy": round(diag.kinetic_energy, 6),
        "on_wall": diag.on_wall,
        "lit": int(led.lit),
        "current_ma": round(float(led.current_ma), 3),
    }


def flicker_of(led_frames) -> float:
    """Mean fraction of LEDs that switch on or off from one frame to the next."""
    if len(led_frames) < 2:
        return 0.0
    on = np.array([fr.rgb.reshape(-1, 3).any(axis=1) for fr in led_frames])
    return float((on[1:] != on[:-1]).mean())


SUMMARY_METRICS = ("compression_mean", "compression_max", "kinetic_energy_mean", "lit_mean",
                   "flicker", "mean_ma", "peak_ma", "mean_mw", "runtime_h", "steps_per_s",
                   "steps", "sim_time_s", "led_count")


def _summary(frames: list[dict], current_ma: np.ndarray, stage, sim, clock: dict,
             flicker: float) -> dict:
    """Run summary (keys: SUMMARY_METRICS and the power figures). The solver's figures leave
    out frame 0, the scene as placed (a start block may be far from rest density)."""
    if not frames:
        return {"steps": sim.steps}
    solved = frames[1:] or frames

    def col(key, rows=solved):
        return np.array([f[key] for f in rows], np.float64)

    power = {k: (v if not isinstance(v, float) or math.isfinite(v) else None)  # JSON has no inf
             for k, v in stage.power_summary(current_ma).items()}
    lit = col("lit", frames)
    return {
        "steps": sim.steps,
        "sim_time_s": sim.time,
        "steps_per_s": round(sim.steps / max(clock["simulate"], 1e-9), 1),
        "compression_mean": float(col("compression_mean").mean()),
        "compression_max": float(col("compression_max").max()),
        "kinetic_energy_mean": float(col("kinetic_energy").mean()),
        "lit_mean": float(lit.mean()),
        "led_count": int(stage.count),
        "flicker": flicker,
        **power,
    }


def _versions() -> dict:
    import taichi

    return {"taichi_pbf": __version__, "taichi": ".".join(map(str, taichi.__version__)),
            "numpy": np.__version__, "python": platform.python_version()}


def _write_led_outputs(out: Path, cfg: Config, stage, led_frames, frames_t, current_ma):
    led_export.write_leds_npz(out / "leds.npz", led_frames)
    led_export.write_header(out / "leds.h", led_frames, fps=cfg.render.fps,
                            color_order=cfg.leds.color_order)
    led_export.write_ledmap(out / "ledmap.json", stage.index, name=cfg.name)
    led_export.write_power_csv(out / "power.csv", frames_t, current_ma)
    render.write_png(out / "layout.png", _layout_picture(stage.unorient(stage.index)))
    return ["leds.npz", "leds.h", "ledmap.json", "power.csv", "layout.png"]


def _layout_picture(index: np.ndarray) -> np.ndarray:
    """The wiring diagram, drawn once per distinct layout (a sweep's runs mostly share one)."""
    key = (index.shape, index.tobytes())
    if key not in _LAYOUTS:
        _LAYOUTS[key] = render.layout_view(index)
    return _LAYOUTS[key]


_LAYOUTS: dict = {}


class Views:
    """Field, LED and side-by-side pictures of the rendered frames, streamed into GIFs."""

    def __init__(self, cfg: Config, stage: LedStage, out: Path | None):
        """`out` None: pictures only (for measuring them), no animation files."""
        self.cfg, self.stage, self.out = cfg, stage, out
        r = cfg.render
        self.pitch = max(8, int(round(r.height / cfg.leds.height)))
        bw, bh = cfg.sim.box
        self.size_px = (max(8, int(round(r.height * bw / bh))), r.height)  # (w, h): height fixed
        self.grid = render.field_shape(tuple(cfg.sim.box),
                                       (max(4, self.size_px[0] // FIELD_GRID_PX),
                                        max(4, self.size_px[1] // FIELD_GRID_PX)))
        # The preview still is taken 60% of the way in: the fluid is moving by then.
        self.preview_frame = int(round(0.6 * (cfg.output.frames - 1)))
        self.preview = None
        names = ["field.gif", "leds.gif", "side_by_side.gif"] if r.gif and out else []
        if r.mp4 and out:
            names.append("side_by_side.mp4")
        fps = r.fps / r.stride
        # Each animation encodes on a thread of its own while the solver runs the next frame.
        self.writers = {n: render.BackgroundWriter(render.AnimationWriter(out / n, fps))
                        for n in names}

    def add(self, fr: Frame) -> None:
        cfg, stage = self.cfg, self.stage
        box = tuple(cfg.sim.box)
        density = sampler.density_grid(fr.positions, box, self.grid, h=cfg.sim.h,
                                       mass=cfg.sim.mass, rest_density=cfg.sim.rest_density)
        by_speed = cfg.render.color_by_speed
        field_img = render.field_view(
            density, box=box, size_px=self.size_px, threshold=cfg.render.threshold,
            positions=fr.positions if by_speed or cfg.render.dots else None,
            speeds=np.linalg.norm(fr.velocities, axis=1) if by_speed else None,
            dots=cfg.render.dots, color_by_speed=by_speed,
            obstacles=[obstacle_at(o, fr.t) for o in cfg.scene.obstacles],
            gravity=tuple(fr.gravity))
        # The LED stage works in the matrix's mounted layout; previews show it upright.
        led_img = render.led_view(
            stage.unorient(fr.led.rgb), mask=stage.unorient(stage.mask), pitch_px=self.pitch,
            dot=cfg.render.led_dot, glow=cfg.render.led_glow, as_light=cfg.render.led_as_light,
            wiring=stage.unorient(stage.index) if cfg.render.wiring else None)
        caption = (f"t={fr.t:.2f} s  frame {fr.index}  lit {fr.led.lit}/{stage.count}  "
                   f"{fr.led.current_ma:.0f} mA")
        both = render.side_by_side(field_img, led_img, caption=caption)
        if fr.index <= self.preview_frame:
            self.preview = both
        for name, img in (("field.gif", field_img), ("leds.gif", led_img),
                          ("side_by_side.gif", both), ("side_by_side.mp4", both)):
            if name in self.writers:
                self.writers[name].append(img)

    def close(self, out: Path) -> list[str]:
        files = []
        for name, w in self.writers.items():
            w.close()
            files.append(name)
        if self.preview is not None:
            render.write_png(out / "preview.png", self.preview)
            files.append("preview.png")
        return files

    def abort(self) -> None:
        for w in self.writers.values():
            w.abort()
        self.writers = {}


def obstacle_at(o, t: float) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of an obstacle at time t (the solver moves it the same way)."""
    s = math.sin(2 * math.pi * o.frequency * t)
    dx, dy = o.amplitude[0] * s, o.amplitude[1] * s
    return (o.lower[0] + dx, o.lower[1] + dy, o.upper[0] + dx, o.upper[1] + dy)


def stream(cfg: Config, address: str, *, order: str = "wire", loop: bool = False) -> dict:
    """Simulate `cfg` and play its LED frames live over DDP to `address` (HOST[:PORT]) at
    render.fps. WLED applies its own colour order, so the payload is RGB: in wire order (WLED
    set up as a plain strip) or logical row-major order (WLED set up as a 2D matrix)."""
    from .leds.ddp import DDP_PORT, DdpSender, ddp_payload, play

    host, _, port = address.rpartition(":") if ":" in address else (address, "", "")
    try:
        port_n = int(port) if port else DDP_PORT
    except ValueError:
        raise ConfigError(f"--ddp: {address!r} is not HOST[:PORT]") from None
    with DdpSender(host, port_n) as sender:
        while True:
            sim, stages = Simulation(cfg), [led_stage(cfg)]
            clock = {"simulate": 0.0, "readback": 0.0, "leds": 0.0}
            leds = (_alive(per[0], sim).led for per in frames([cfg], sim, stages, clock))
            stats = play(leds, cfg.render.fps, sender,
                         payload=lambda fr: ddp_payload(fr, order=order))
            if not loop:
                return stats


def _alive(fr: Frame | None, sim: Simulation) -> Frame:
    if fr is None:
        raise SimulationError(sim.failure(0))
    return fr


def summary_line(result: RunResult) -> str:
    s, wall = result.metrics["summary"], result.metrics["wall_time_s"]["total"]
    runtime = f", {s['runtime_h']:.1f} h on battery" if s.get("runtime_h") else ""
    return (f"{result.frames} frames ({s['sim_time_s']:.2f} s simulated, {s['steps']} steps) in "
            f"{wall:.1f} s; LEDs {s.get('mean_ma', 0):.0f} mA mean, "
            f"{s.get('peak_ma', 0):.0f} mA peak{runtime} -> {result.out_dir}")
