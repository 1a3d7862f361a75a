"""The live patch: one simulation, its LED stage and what the user does to it, frame by frame.

`LiveSession` knows nothing of clocks, sockets or threads: `next_frame()` produces frame
`session.frame` and advances, so a test (or the wall-clock driver in `driver.py`) decides when
frames happen. Frame f of the current simulation sits at step round(f / fps / dt), exactly as in
`taichi_pbf.run.frames`, so a recording replays through `taichi-pbf run` bit for bit.

Every public method takes the session's lock: the driver thread steps while the web server's
thread delivers keys, pushes and slider values.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config
from ..errors import ConfigError, SimulationError
from ..gravity import direction
from ..run import Frame, Record, led_stage
from ..solver import Simulation
from .tunables import LED_TUNABLES, SOLVER_TUNABLES, TUNABLES

MAX_TILT_G = 4.0  # an input beyond 4 g is a glitch (MPU-6050 spans +-2 g at power-on)
# A click's push: 15 times the patch's gravity for 0.3 s within 1.5 units opens a hole in the
# settled pool at once (the config default, 400, only dents it against incompressibility).
PUSH_STRENGTH = 1500.0  # units/s^2 at the centre, falling linearly to 0 at the radius
PUSH_RADIUS = 1.5
PUSH_DURATION = 0.3
NOTICES_KEPT = 50


@dataclass
class LiveFrame:
    """What one live frame shows: the LED frame and the state it came from."""

    index: int  # frames since the session began (the wall-clock driver counts these)
    sim_frame: int  # frames since the current simulation started (a reset starts at 0)
    t: float  # simulated time of the current simulation, s
    positions: np.ndarray
    velocities: np.ndarray
    gravity: np.ndarray  # (2,) sim units/s^2 applied by the steps that led here
    diagnostics: object
    led: object
    steps: int  # steps taken for this frame (0 for frame 0)
    recording: bool


class LiveSession:
    """A live simulation of `cfg`'s scene, tilted and tuned while it runs."""

    def __init__(self, cfg: Config):
        self.base = cfg
        self.cfg = cfg
        self.fps, self.dt = float(cfg.render.fps), float(cfg.sim.dt)
        self._lock = threading.RLock()
        self.notices: deque[str] = deque(maxlen=NOTICES_KEPT)
        self.on_notice = None  # the server's hook: print the line, tell the pages
        # Gravity input in g along sim x and y (1 g -> gravity.magnitude), and who set it last.
        self.tilt = direction(cfg.gravity.angle).astype(np.float64)
        self.tilt_source = "config"
        self.frame = 0
        self.take = 0
        self.recorder: _Take | None = None
        self.recordings: list[Path] = []
        _warm_up(cfg)
        self._start(cfg)

    # --- the simulation ------------------------------------------------------------------------

    def _start(self, cfg: Config) -> None:
        """A fresh simulation of the config's initial scene (kernels are compiled already)."""
        self.sim = Simulation(cfg)
        self.stage = led_stage(cfg)
        self.sim_frame0 = self.frame
        self.live_pushes: list[tuple] = []

    def _config_pushes(self, cfg: Config) -> list[tuple]:
        return [(p.t0, p.t1, *p.center, p.radius, p.strength) for p in cfg.interaction.pushes]

    def _gravity_vector(self) -> np.ndarray:
        return (self.tilt * self.cfg.gravity.magnitude).astype(np.float32)

    def next_frame(self) -> LiveFrame:
        """Simulate up to frame `self.frame` and return it (frame 0 of a simulation is its
        initial state). A diverged simulation is reported and restarted from the scene."""
        with self._lock:
            f = self.frame - self.sim_frame0
            n = int(round(f / self.fps / self.dt)) - self.sim.steps
            g = self._gravity_vector()
            steps = np.tile(g, (max(n, 0), 1))
            if n > 0:
                try:
                    self.sim.step(n, gravity=steps)
                except SimulationError as err:
                    self.notice(f"simulation diverged ({err}); restarted from the initial scene")
                    self._end_take("the simulation diverged")
                    self._start(self.cfg)
                    return self.next_frame()
            pos, vel, diag = self.sim.positions(), self.sim.velocities(), self.sim.diagnostics()
            led = self.stage.frame(pos, vel)
            fr = LiveFrame(self.frame, f, self.sim.time, pos, vel, g, diag, led, max(n, 0),
                           self.recorder is not None)
            if self.recorder is not None:
                self.recorder.add(fr, steps)
            self._prune_pushes()
            self.frame += 1
            return fr

    def skip_to(self, frame: int) -> int:
        """Let the session's frame count jump to `frame` without simulating the frames between
        (the driver does this after a stall); returns how many were skipped. The simulation's
        own frame numbering goes on unbroken, so steps stay whole and a recording stays exact."""
        with self._lock:
            skipped = max(0, int(frame) - self.frame)
            self.sim_frame0 += skipped
            self.frame += skipped
            return skipped

    # --- input ---------------------------------------------------------------------------------

    def set_tilt(self, gx: float, gy: float, source: str = "page") -> None:
        """Gravity along sim x and y in g (1 g = gravity.magnitude), from any input."""
        v = np.array([float(gx), float(gy)], np.float64)
        if not np.isfinite(v).all():
            raise ValueError(f"tilt ({gx}, {gy}) is not finite")
        norm = math.hypot(*v)
        if norm > MAX_TILT_G:
            v *= MAX_TILT_G / norm
        with self._lock:
            self.tilt, self.tilt_source = v, source

    def push(self, x: float, y: float, *, pull: bool = False) -> str | None:
        """A push (or pull) at sim position (x, y), starting with the next step; None when
        done, else why not."""
        with self._lock:
            w, h = self.cfg.sim.box
            if not (math.isfinite(x) and math.isfinite(y) and 0 <= x <= w and 0 <= y <= h):
                return f"push at ({x:g}, {y:g}) is outside the {w:g} x {h:g} box"
            # Half a step before the next step's time: the solver's float32 comparison then
            # starts it at that step, and no earlier step (which has already run) would see it.
            t0 = max(0.0, (self.sim.steps - 0.5) * self.dt)
            push = (t0, t0 + PUSH_DURATION, float(x), float(y), PUSH_RADIUS,
                    -PUSH_STRENGTH if pull else PUSH_STRENGTH)
            self.live_pushes.append(push)
            if self.recorder is not None:
                self.recorder.pushes.append(push)
            self.sim.set_pushes(self._config_pushes(self.cfg) + self.live_pushes, sim=0)
            return None

    def _prune_pushes(self) -> None:
        # An ended push never acts again, and the solver skips inactive pushes in its sum, so
        # dropping it changes no bits; without this, the table would grow with every click.
        t = self.sim.steps * self.dt
        kept = [p for p in self.live_pushes if p[1] > t - self.dt]
        if len(kept) != len(self.live_pushes):
            self.live_pushes = kept
            self.sim.set_pushes(self._config_pushes(self.cfg) + self.live_pushes, sim=0)

    def tune(self, key: str, value) -> str | None:
        """Set one tunable parameter from the next frame on; None when done, else the one-line
        reason (an unknown key, a value the declaration does not allow)."""
        if key not in TUNABLES:
            return f"{key}: not tunable live; tunable: {', '.join(TUNABLES)}"
        with self._lock:
            try:
                new = self.cfg.replace({key: value})
            except ConfigError as err:
                return str(err)
            if new == self.cfg:
                return None
            if key.startswith(("sim.", "leds.")):  # gravity is recorded per step anyway
                self._end_take(f"{key} changed")
            self.cfg = new
            if key in SOLVER_TUNABLES and key.startswith("sim."):
                self._retune_solver(new)
            elif key in LED_TUNABLES:
                self.stage = led_stage(new)
            return None

    def _retune_solver(self, new: Config) -> None:
        self.sim.set_config(new, sim=0)
        if self.live_pushes:  # set_config put back the config's pushes alone
            self.sim.set_pushes(self._config_pushes(new) + self.live_pushes, sim=0)

    def reset(self) -> None:
        """Back to the config's initial scene, keeping the tuned values."""
        with self._lock:
            self._end_take("reset")
            self._start(self.cfg)

    def notice(self, text: str) -> None:
        """A one-line message for the user (stderr and the page)."""
        self.notices.append(text)
        if self.on_notice is not None:
            self.on_notice(text)

    # --- recording -----------------------------------------------------------------------------

    def start_recording(self, out_dir: Path) -> None:
        """A take starts from the config's initial scene with the current tuned values; it ends
        with stop_recording(), a parameter change or a reset."""
        with self._lock:
            self._end_take("a new take started")
            self._start(self.cfg)
            self.take += 1
            self.recorder = _Take(self.cfg, self.stage, Path(out_dir),
                                  self._config_pushes(self.cfg))

    def stop_recording(self) -> Path | None:
        with self._lock:
            return self._end_take(None)

    def _end_take(self, why: str | None) -> Path | None:
        take, self.recorder = self.recorder, None
        if take is None:
            return None
        out = take.finish(self.sim)
        self.recordings.append(out)
        reason = f" ({why} ends a take)" if why else ""
        self.notice(f"recorded {take.frames} frames to {out}{reason}; replay: "
                    f"taichi-pbf run {out / 'config.yaml'}")
        return out

    @property
    def recording(self) -> Path | None:
        return self.recorder.out if self.recorder is not None else None


def _warm_up(cfg: Config) -> None:
    """Compile (or load from Taichi's cache) every kernel a frame uses, on a scratch simulation,
    so the first live frames are not late."""
    scratch = Simulation(cfg)
    scratch.step(1, gravity=np.zeros((1, 2), np.float32))
    scratch.positions(), scratch.velocities(), scratch.diagnostics()
    led_stage(cfg).frame(scratch.positions(), scratch.velocities())


class _Take:
    """One recording: the run folder of `taichi_pbf.run` plus the gravity of every step."""

    def __init__(self, cfg: Config, stage, out: Path, config_pushes: list[tuple]):
        out.mkdir(parents=True, exist_ok=True)
        self.cfg, self.out = cfg, out
        self.record = Record(cfg, stage, out, previews=False)
        self.gravity: list[np.ndarray] = []
        self.pushes: list[tuple] = list(config_pushes)
        self.frames = 0
        self.t0 = time.perf_counter()
        self.clock = {"setup": 0.0, "simulate": 0.0, "readback": 0.0, "leds": 0.0,
                      "render": 0.0, "write": 0.0}

    def add(self, fr: LiveFrame, steps: np.ndarray) -> None:
        if len(steps):
            self.gravity.append(steps)
        self.record.add(Frame(fr.sim_frame, fr.t, fr.positions, fr.velocities, fr.gravity,
                              fr.diagnostics, fr.led))
        self.frames += 1

    def replay_config(self) -> Config:
        """The tuned config with gravity = the recorded steps and the clicks as pushes."""
        raw = self.cfg.to_dict()
        g = raw["gravity"]
        g["source"], g["recorded"] = "recorded", "gravity.csv"
        g["keyframes"], g["trace"] = [], ""
        raw["interaction"]["pushes"] = [
            {"t0": p[0], "t1": p[1], "center": [p[2], p[3]], "radius": p[4], "strength": p[5]}
            for p in self.pushes]
        raw["output"]["frames"] = max(1, self.frames)
        raw["output"]["dir"] = ""
        raw["output"]["leds"] = True  # the LED frames are what a take is for
        if raw["leds"]["ledmap"]:  # the replay reads it from the run folder's config
            raw["leds"]["ledmap"] = str(self.cfg.resolve_path(raw["leds"]["ledmap"]).resolve())
        return Config(raw, name=self.cfg.name, base_dir=self.out)

    def finish(self, sim: Simulation) -> Path:
        from ..gravity import write_recorded

        g = np.concatenate(self.gravity) if self.gravity else np.zeros((0, 2), np.float32)
        if len(g) == 0:  # a take of frame 0 alone takes no step; the file still needs a row
            g = np.zeros((1, 2), np.float32)
        write_recorded(self.out / "gravity.csv", g)
        self.record.cfg = self.replay_config()
        self.record.finish(sim, 0, self.clock, self.t0)
        return self.out
