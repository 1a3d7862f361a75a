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
import numbers
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config
from ..errors import ConfigError, SimulationError
from ..gravity import direction
from ..run import led_stage
from ..solver import Simulation
from . import take as takes
from . import tunables
from .tunables import LED_TUNABLES, SOLVER_TUNABLES, TUNABLES

MAX_TILT_G = 4.0  # an input beyond 4 g is a glitch (MPU-6050 spans +-2 g at power-on)
# Each tilt component is bounded before any arithmetic: after ti.init, math.hypot(1e308, 1e308)
# is nan and float32 denormals flush to zero, so neither huge nor tiny values may reach it.
TILT_BOUND_G, TILT_TINY_G = 1e6, 1e-9
# A click's push: 15 times the patch's gravity for 0.3 s within 1.5 units opens a hole in the
# settled pool at once (the config default, 400, only dents it against incompressibility).
PUSH_STRENGTH = 1500.0  # units/s^2 at the centre, falling linearly to 0 at the radius
PUSH_RADIUS = 1.5
PUSH_DURATION = 0.3
NOTICES_KEPT = 50
PROBATION_S = 2.0  # a tuned solver value is good once the solver survived it this long
QUICK_DIVERGENCE_S = 1.0  # diverging again this soon after a restart: back to the config's values
MAX_TAKES = 100  # takes per session
MAX_TAKES_BYTES = 1 << 30  # all takes of a session together
MAX_TAKE_PUSHES = 5000  # clicks in one take (each one is a row of its config)


def clamp_tilt(gx, gy) -> tuple[float, float]:
    """A tilt in g from any input, within MAX_TILT_G: huge ints and floats are clipped before
    any arithmetic (so nothing overflows), tiny ones are 0 (so nothing is a denormal); NaN, inf
    and non-numbers are a ValueError."""
    out = []
    for v in (gx, gy):
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ValueError(f"tilt {v!r:.40} is not a number")
        if isinstance(v, numbers.Integral):  # exact comparison with any int, then a float
            v = max(-TILT_BOUND_G, min(TILT_BOUND_G, int(v)))
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"tilt ({gx!r:.40}, {gy!r:.40}) is not finite")
        v = max(-TILT_BOUND_G, min(TILT_BOUND_G, v))
        out.append(0.0 if abs(v) < TILT_TINY_G else v)
    norm = math.hypot(*out)
    if norm > MAX_TILT_G:
        out = [max(-MAX_TILT_G, min(MAX_TILT_G, v * (MAX_TILT_G / norm))) for v in out]
    if not all(math.isfinite(v) and abs(v) <= MAX_TILT_G for v in out):  # never reached
        raise ValueError(f"tilt ({gx!r:.40}, {gy!r:.40}) cannot be clamped")
    return out[0], out[1]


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
        # Constants from the table: no slider recompiles, and a take's config says so.
        cfg = cfg.replace({"sim.constants": "table"})
        self.base = cfg
        self.cfg = cfg
        self.fps, self.dt = float(cfg.render.fps), float(cfg.sim.dt)
        self._lock = threading.RLock()
        self.notices: deque[str] = deque(maxlen=NOTICES_KEPT)
        self.on_notice = None  # the server's hook: print the line, tell the pages
        self.on_revert = None  # the server's hook: (key, value, why) of a reverted value
        # Gravity input in g along sim x and y (1 g -> gravity.magnitude), and who set it last.
        self.tilt = direction(cfg.gravity.angle).astype(np.float64)
        self.tilt_source = "config"
        self.frame = 0
        self.take = 0
        self.recorder: takes.Take | None = None
        self.recordings: list[Path] = []
        self.takes_bytes = 0  # what this session's takes wrote
        self.pending_push: tuple | None = None  # the click to apply with the next frame
        # Tuned solver values not yet proven (key -> the last good value), until this step.
        self.trial: dict[str, object] = {}
        self.trial_until = 0
        self.restarted_at: float | None = None  # wall time of the last divergence restart
        self.reverted: deque[tuple] = deque(maxlen=NOTICES_KEPT)  # (key, value, why)
        _warm_up(cfg)
        self._start(cfg)

    # --- the simulation ------------------------------------------------------------------------

    def _start(self, cfg: Config) -> None:
        """A fresh simulation of the config's initial scene (kernels are compiled already)."""
        self.sim = Simulation(cfg)
        self.stage = led_stage(cfg)
        self.sim_frame0 = self.frame
        self.live_pushes: list[tuple] = []
        self.pending_push = None

    def _config_pushes(self, cfg: Config) -> list[tuple]:
        return [(p.t0, p.t1, *p.center, p.radius, p.strength) for p in cfg.interaction.pushes]

    def _gravity_vector(self) -> np.ndarray:
        return (self.tilt * self.cfg.gravity.magnitude).astype(np.float32)

    def next_frame(self) -> LiveFrame:
        """Simulate up to frame `self.frame` and return it (frame 0 of a simulation is its
        initial state). A diverged simulation is reported and restarted from the scene."""
        with self._lock:
            self._apply_push()
            f = self.frame - self.sim_frame0
            n = int(round(f / self.fps / self.dt)) - self.sim.steps
            g = self._gravity_vector()
            steps = np.tile(g, (max(n, 0), 1))
            t_step = time.perf_counter()
            if n > 0:
                try:
                    self.sim.step(n, gravity=steps)
                except SimulationError as err:
                    self._diverged(err)
                    return self.next_frame()
            t_step = time.perf_counter() - t_step
            if self.trial and self.sim.steps >= self.trial_until:
                self.trial = {}  # the tuned values held: they are the good ones now
            pos, vel, diag = self.sim.positions(), self.sim.velocities(), self.sim.diagnostics()
            led = self.stage.frame(pos, vel)
            fr = LiveFrame(self.frame, f, self.sim.time, pos, vel, g, diag, led, max(n, 0),
                           self.recorder is not None)
            if self.recorder is not None:
                try:
                    self.recorder.add(fr, steps, t_step)
                    full = self.recorder.full or self._disk_full()
                except OSError as err:  # the disk filled up, the folder went: the take ends
                    full = f"a failed write ({err.strerror or err})"
                if full:
                    self._end_take(full)
            self._prune_pushes()
            self.frame += 1
            return fr

    def _diverged(self, err: SimulationError) -> None:
        """A diverged simulation: the tuned values on trial go back to their last good ones (or,
        diverging again right after a restart, every tunable to the config's), the take ends,
        and the simulation restarts from the scene."""
        now = time.monotonic()
        quick = self.restarted_at is not None and now - self.restarted_at < QUICK_DIVERGENCE_S
        back = dict(self.trial)
        if not back and quick:
            back = {k: tunables.value(self.base, k) for k in SOLVER_TUNABLES
                    if tunables.value(self.base, k) != tunables.value(self.cfg, k)}
        self._end_take("the simulation diverged")
        if back:
            why = f"the simulation diverged ({err})"
            for key, old in back.items():
                self.reverted.append((key, old, why))
                if self.on_revert is not None:
                    self.on_revert(key, old, why)
                bad = tunables.value(self.cfg, key)
                self.notice(f"{key} = {bad!r}: {why}; back to {old!r}, its last good value; "
                            "restarted from the initial scene")
            self.cfg = self.cfg.replace(back)
        else:
            self.notice(f"simulation diverged ({err}); restarted from the initial scene")
        self.trial = {}
        self.restarted_at = now
        self._start(self.cfg)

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
        v = np.array(clamp_tilt(gx, gy), np.float64)
        with self._lock:
            self.tilt, self.tilt_source = v, source

    def push(self, x: float, y: float, *, pull: bool = False) -> str | None:
        """A push (or pull) at sim position (x, y), starting with the next frame's first step;
        None when taken, else why not. Pushes coalesce: of those that arrive between two
        frames, the last one acts."""
        w, h = self.cfg.sim.box
        if isinstance(x, bool) or isinstance(y, bool) or not (
                isinstance(x, numbers.Real) and isinstance(y, numbers.Real)):
            return f"push at ({x!r:.20}, {y!r:.20}): not numbers"
        try:
            x, y = float(x), float(y)
        except OverflowError:
            x = y = math.inf
        if not (math.isfinite(x) and math.isfinite(y) and 0 <= x <= w and 0 <= y <= h):
            return f"push at ({x:g}, {y:g}) is outside the {w:g} x {h:g} box"
        with self._lock:
            self.pending_push = (x, y, bool(pull))
            return None

    def _apply_push(self) -> None:
        if self.pending_push is None:
            return
        x, y, pull = self.pending_push
        self.pending_push = None
        # Half a step before the next step's time: the solver's float32 comparison then starts
        # it at that step, and no earlier step (which has already run) would see it.
        t0 = max(0.0, (self.sim.steps - 0.5) * self.dt)
        push = (t0, t0 + PUSH_DURATION, x, y, PUSH_RADIUS,
                -PUSH_STRENGTH if pull else PUSH_STRENGTH)
        self.live_pushes.append(push)
        if self.recorder is not None:
            self.recorder.pushes.append(push)
            if len(self.recorder.pushes) >= MAX_TAKE_PUSHES:
                self._end_take(f"its click number {MAX_TAKE_PUSHES}, a take's most,")
        self.sim.set_pushes(self._config_pushes(self.cfg) + self.live_pushes, sim=0)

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
        if not isinstance(key, str) or key not in TUNABLES:
            return f"{key!r:.60}: not tunable live; tunable: {', '.join(TUNABLES)}"
        with self._lock:
            try:  # the live range (what the page offers), then the config's own rules
                new = self.cfg.replace({key: tunables.check(key, value)})
            except ConfigError as err:
                return str(err)
            if new == self.cfg:
                return None
            if key.startswith(("sim.", "leds.")):  # gravity is recorded per step anyway
                self._end_take(f"{key} changed")
            if key in SOLVER_TUNABLES:  # on trial until the solver has survived it a while
                self.trial.setdefault(key, tunables.value(self.cfg, key))
                self.trial_until = self.sim.steps + int(math.ceil(PROBATION_S / self.dt))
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

    def start_recording(self, out_dir: Path) -> str | None:
        """A take starts from the config's initial scene with the current tuned values; it ends
        with stop_recording(), a parameter change or a reset. None when started, else why not
        (the session's caps on takes, a nearly full disk)."""
        with self._lock:
            self._end_take("a new take started")
            if self.take >= MAX_TAKES:
                return (f"not recording: this session has made {MAX_TAKES} takes, its most "
                        "(restart taichi-pbf live for more)")
            if self.takes_bytes >= MAX_TAKES_BYTES:
                return (f"not recording: this session's takes hold {self.takes_bytes >> 20} MB, "
                        f"their most ({MAX_TAKES_BYTES >> 20} MB)")
            free = takes.free_bytes(Path(out_dir))
            if free < takes.MIN_FREE_BYTES:
                return (f"not recording: {free >> 20} MB free on the disk of {out_dir}, under "
                        f"{takes.MIN_FREE_BYTES >> 20} MB")
            self._start(self.cfg)
            try:
                self.recorder = takes.Take(self.cfg, self.stage, Path(out_dir),
                                           self._config_pushes(self.cfg))
            except OSError as err:
                return f"not recording: cannot write {out_dir}: {err.strerror or err}"
            self.take += 1
            return None

    def _disk_full(self) -> str | None:
        rec = self.recorder
        if self.takes_bytes + rec.bytes >= MAX_TAKES_BYTES:
            return f"this session's takes reached their cap of {MAX_TAKES_BYTES >> 20} MB"
        if rec.frames % 60 == 0 and takes.free_bytes(rec.out) < takes.MIN_FREE_BYTES:
            return f"the disk has under {takes.MIN_FREE_BYTES >> 20} MB free"
        return None

    def stop_recording(self) -> Path | None:
        with self._lock:
            return self._end_take(None)

    def _end_take(self, why: str | None) -> Path | None:
        take, self.recorder = self.recorder, None
        if take is None:
            return None
        reason = f" ({why} ends a take)" if why else ""
        try:
            out = take.finish(self.sim)
        except OSError as err:
            take.close()
            self.notice(f"the take in {take.out} could not be finished ({err.strerror or err})"
                        f"{reason}; what was flushed before is kept: taichi-pbf run "
                        f"{take.out / 'config.yaml'} replays it")
            return None
        self.takes_bytes += take.bytes
        if out is None:
            self.notice(f"the take had no frame: nothing written{reason}")
            return None
        self.recordings.append(out)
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

