"""Runs: config -> simulation -> per frame (sampler -> LED stage -> renderer) -> run folder.

Frames are taken every 1/render.fps seconds of simulated time (frame f at t = f / fps, frame 0
the initial state); the solver takes whole steps of sim.dt in between, with gravity evaluated
at the start of each step. `run_batch` advances several compatible configs (same dt, fps and
frame count) in one batched Simulation and writes one run folder each; `run` is a batch of one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

import render

from . import outputs, resources
from .atomic import atomic_open, write_json, write_text
from .config import Config
from .errors import ConfigError, SimulationError
from .gravity import gravity_source
from .leds import LedStage
from .leds import export as led_export
from .look import LookMeter, add_frames
from .metrics import SUMMARY_METRICS, flicker_of, frame_metrics, summary, summary_line, versions
from .preview_worker import RemoteViews
from .previews import layout_picture
from .progress import Progress
from .solver import Simulation

__all__ = ["RunResult", "Frame", "Record", "run", "run_batch", "frames", "record_frames",
           "led_stage", "batch_key", "default_out_dir", "summary_line", "SUMMARY_METRICS"]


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


def default_out_dir(cfg: Config) -> Path:
    return Path(cfg.output.dir) if cfg.output.dir else Path("runs") / cfg.name


def led_stage(cfg: Config) -> LedStage:
    return LedStage(cfg.leds, box=tuple(cfg.sim.box), h=cfg.sim.h, mass=cfg.sim.mass,
                    rest_density=cfg.sim.rest_density, base_dir=cfg.base_dir)


def batch_key(cfg: Config) -> tuple:
    """Configs with equal keys can share one batched Simulation."""
    return (cfg.sim.arch, cfg.sim.dt, cfg.render.fps, cfg.output.frames)


def frames(cfgs: list[Config], sim: Simulation, stages: list[LedStage], clock: dict,
           skip: set[int] | None = None):
    """Simulate frame by frame; yield, per frame, one `Frame` per simulation (None once that
    simulation has failed: `sim.failure(b)` says why). `skip`: simulations whose frames
    nobody wants any more (read at every frame; a caller may add to it between frames): they
    are still stepped with their batch, but not read back nor put through the LED stage, and
    yield None."""
    cfg0 = cfgs[0]
    sources, source_of = shared_gravity(cfgs)
    fps, dt = cfg0.render.fps, cfg0.sim.dt
    dead = [False] * len(cfgs)
    for f in range(cfg0.output.frames):
        t = time.perf_counter()
        n_steps = max(0, int(round(f / fps / dt)) - sim.steps)
        # One more than the steps: the last entry is the gravity at the frame's own time.
        per_source = [s.steps(sim.steps, n_steps + 1, dt) for s in sources]
        g = np.stack([per_source[k] for k in source_of], axis=1)
        if n_steps > 0:
            try:
                sim.step(n_steps, gravity=g[:n_steps])
            except SimulationError:
                pass  # a batch of one raises; sim.failed() below tells every case alike
        t1 = time.perf_counter()
        failed = sim.failed()
        alive = []
        for b in range(len(cfgs)):
            dead[b] = dead[b] or bool(failed[b])
            if not dead[b] and not (skip and b in skip):
                alive.append(b)
        t2 = time.perf_counter()
        read = {b: (sim.positions(b), sim.velocities(b), sim.diagnostics(b)) for b in alive}
        t3 = time.perf_counter()
        # The batch's LED stages advance together where their settings allow (same frames).
        leds = LedStage.frames([stages[b] for b in alive], [read[b][0] for b in alive],
                               [read[b][1] for b in alive])
        clock["readback"] += t3 - t2
        clock["leds"] += time.perf_counter() - t3
        led_of = dict(zip(alive, leds, strict=True))
        out = [Frame(f, sim.time, read[b][0], read[b][1], g[-1, b], read[b][2], led_of[b])
               if b in led_of else None for b in range(len(cfgs))]
        clock["simulate"] += t1 - t
        yield out


def shared_gravity(cfgs: list[Config]):
    """(sources, source_of): one GravitySource per distinct gravity section of `cfgs`, and the
    index of each config's source (a sweep's runs mostly share one: it is evaluated once)."""
    sources, keys, source_of = [], {}, []
    for c in cfgs:
        key = (repr(c.to_dict()["gravity"]), str(c.base_dir))
        if key not in keys:
            keys[key] = len(sources)
            sources.append(gravity_source(c))
        source_of.append(keys[key])
    return sources, source_of


def run(cfg: Config, out_dir: Path | None = None, *, progress: bool = True) -> RunResult:
    """Simulate `cfg` and write its run folder. Raises SimulationError naming the frame."""
    result = run_batch([cfg], [out_dir if out_dir is not None else default_out_dir(cfg)],
                       progress=progress)[0]
    if result.error:
        raise SimulationError(result.error)
    return result


def run_batch(cfgs: list[Config], out_dirs: list[Path], *, progress: bool = True,
              previews: bool = True, varying: tuple[str, ...] = ()) -> list[RunResult]:
    """Run compatible configs together, one run folder each. A simulation that fails is
    recorded (error.txt, RunResult.error naming the frame) and does not stop the others.
    Memory, disk and the folders are checked first, and the folders held while it runs.
    `varying`: keys kept out of the kernels' constants (Simulation)."""
    for c in cfgs:
        if not isinstance(c, Config):
            raise ConfigError(f"run: expected a Config, got {type(c).__name__} (build one with "
                              "Config(mapping) or load_config(path))")
    out_dirs = [outputs.as_path(o) for o in out_dirs]
    with outputs.claim(out_dirs):
        need = resources.check_run(cfgs, out_dirs, previews=previews)
        return _run_batch(cfgs, out_dirs, need, progress=progress, previews=previews,
                          varying=varying)


def _run_batch(cfgs: list[Config], out_dirs: list[Path], need: resources.Estimate, *,
               progress: bool, previews: bool, varying: tuple[str, ...] = ()
               ) -> list[RunResult]:
    if len({batch_key(c) for c in cfgs}) != 1:
        raise ConfigError("run_batch: configs differ in sim.arch, sim.dt, render.fps or "
                          "output.frames and cannot share one batched simulation")
    t0 = time.perf_counter()
    clock = {"setup": 0.0, "simulate": 0.0, "readback": 0.0, "leds": 0.0, "render": 0.0,
             "write": 0.0}
    outs = [Path(o) for o in out_dirs]
    stages = [led_stage(c) for c in cfgs]
    # The records first: the preview worker sets up their views while the kernels compile.
    records = [Record(c, s, o, previews) for c, s, o in zip(cfgs, stages, outs, strict=True)]
    try:
        sim = Simulation(cfgs, checked=True, varying=varying)
    except BaseException:
        for r in records:
            r.abort()
        raise
    clock["setup"] = time.perf_counter() - t0
    n_frames = cfgs[0].output.frames
    bar = Progress(n_frames, progress, "frame")
    size = need.note()
    try:
        record_frames(cfgs, sim, records, clock, each_frame=lambda f, _records: bar.update(
            f + 1, f"{bar.rate(sim.steps):8.0f} steps/s  ({size})"))
    except BaseException:
        for r in records:
            r.abort()
        raise
    finally:
        bar.close()
    return [r.finish(sim, b, clock, t0) for b, r in enumerate(records)]


def record_frames(cfgs: list[Config], sim: Simulation, records: list[Record], clock: dict, *,
                  each_frame=None) -> None:
    """The frame loop of a batch: every frame of every simulation into its `Record` (a run's,
    or a tune trial's that writes nothing), the look metrics of the whole batch in one pass
    (each the numbers of a run alone). `each_frame(f, records)` is called after frame f; it may
    `stop` records (a tune's pruner), whose simulations are then no longer read back, put
    through the LED stage or measured. Ends when every record has failed or stopped."""
    skip: set[int] = set()
    clock.setdefault("look", 0.0)
    clock.setdefault("render", 0.0)
    for f, per_sim in enumerate(frames(cfgs, sim, [r.stage for r in records], clock, skip)):
        t = time.perf_counter()
        alive = [b for b, fr in enumerate(per_sim) if fr is not None and records[b].look]
        looks = dict(zip(alive, add_frames(
            [records[b].look for b in alive], per_sim[alive[0]].t,
            [per_sim[b].positions for b in alive], [per_sim[b].velocities for b in alive],
            [per_sim[b].gravity for b in alive],
            [per_sim[b].led.rgb.any(axis=2) for b in alive]), strict=True)) if alive else {}
        t1 = time.perf_counter()
        clock["look"] += t1 - t
        for b, (rec, fr) in enumerate(zip(records, per_sim, strict=True)):
            if rec.stopped:
                continue
            if fr is None:
                rec.fail(f"frame {f}: {sim.failure(b)}")
            else:
                rec.add(fr, looks.get(b, {}))
        clock["render"] += time.perf_counter() - t1
        if each_frame is not None:
            each_frame(f, records)
        skip.update(b for b, r in enumerate(records) if r.stopped)
        if all(r.error or r.stopped for r in records):
            break


class Record:
    """Everything one simulation of a batch accumulates, and its run folder. `out` None: a
    measurement only (a tune's trial): no previews, nothing written; `summary` gives the
    figures that `finish` would write into metrics.json."""

    def __init__(self, cfg: Config, stage: LedStage, out: Path | None, previews: bool, *,
                 look: bool | None = None):
        self.cfg, self.stage, self.out = cfg, stage, out
        # Drawn and encoded in the preview worker, beside the frame loop (preview_worker.py).
        self.views = RemoteViews(cfg, stage, out) if previews and out is not None else None
        self.per_frame: list[dict] = []
        self.led_frames = []
        self.positions = []
        self.error: str | None = None
        self.stopped: str | None = None  # why nobody wants its frames any more (stop)
        # squish, surface noise, splash, regime (output.look, unless `look` says)
        want_look = cfg.output.look if look is None else look
        self.look = LookMeter.for_config(cfg) if want_look else None

    def add(self, fr: Frame, look: dict) -> None:
        """Take frame `fr`, with its look metrics from `self.look` (measured batch-wide)."""
        if self.views and fr.index % self.cfg.render.stride == 0:
            self.views.add(fr)
        self.led_frames.append(fr.led)
        if self.cfg.output.particles:
            self.positions.append(fr.positions)
        self.per_frame.append({"frame": fr.index, "t": round(fr.t, 9),
                               **frame_metrics(fr.diagnostics, fr.led), **look})

    def fail(self, message: str) -> None:
        if self.error is None:
            self.error = message
            self.abort()

    def stop(self, reason: str) -> None:
        """Take no more frames (record_frames stops reading this simulation)."""
        if self.stopped is None and self.error is None:
            self.stopped = reason
            self.abort()

    def summary(self, sim: Simulation, clock: dict) -> dict:
        """The run summary of metrics.json: the run's figures and its look metrics."""
        current_ma = np.array([fr.current_ma for fr in self.led_frames], np.float64)
        return (summary(self.per_frame, current_ma, self.stage, sim, clock,
                        flicker_of(self.led_frames))
                | (self.look.summary() if self.look else {}))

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
            "summary": self.summary(sim, clock),
            "wall_time_s": {k: round(v, 4) for k, v in clock.items()} | {"total": round(wall, 4)},
            "batch_size": sim.nsim,
            "versions": versions(),
            "arch": cfg.sim.arch,
            "frames": self.per_frame,
        }
        write_json(out / "metrics.json", metrics)
        files.append("metrics.json")
        return RunResult(out, len(self.per_frame), metrics, sorted(files), self.error)


def _write_led_outputs(out: Path, cfg: Config, stage, led_frames, frames_t, current_ma):
    led_export.write_leds_npz(out / "leds.npz", led_frames)
    led_export.write_header(out / "leds.h", led_frames, fps=cfg.render.fps,
                            color_order=cfg.leds.color_order)
    led_export.write_ledmap(out / "ledmap.json", stage.index, name=cfg.name)
    led_export.write_power_csv(out / "power.csv", frames_t, current_ma)
    render.write_png(out / "layout.png", layout_picture(stage.unorient(stage.index)))
    return ["leds.npz", "leds.h", "ledmap.json", "power.csv", "layout.png"]
