"""One recording of the live session (a take), written as it happens.

A take folder is a run folder that `taichi-pbf run DIR/config.yaml` replays bit for bit. While the
take runs, its frames and the gravity of every step are appended to the folder and flushed (and
fsync'ed) at least every `FLUSH_S` seconds, and `config.yaml` is rewritten (atomically) to say how
many frames are kept; so a take cut by SIGKILL, a crash or a power cut keeps everything up to the
last flush, and the replay of that part is exact:

    config.yaml   the tuned config; gravity.source recorded, the clicks as pushes, output.frames
                  the frames kept so far; output.dir runs/<take name>-replay
    gravity.csv   step,gx,gy: the float32 gravity of every step, appended
    leds.rgb      while recording (and in a cut take): the LED frames, H x W x 3 bytes each, in
                  the stage's layout (LedFrame.rgb), appended; a finished take has leds.npz
                  instead (and leds.h, ledmap.json, power.csv, layout.png, metrics.json)

A take that never got a frame writes nothing (its folder is removed if it made it); one cut before
its first flush has no config.yaml, so it is no take.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import yaml

from ..atomic import write_text
from ..config import Config
from ..gravity import RECORDED_COLUMNS
from ..run import Frame, Record

FLUSH_S = 1.0
MAX_TAKE_BYTES = 256 << 20  # one take's appended files; then it ends, with a message
MAX_TAKE_S = 1800.0  # one take's length (its frames are also held in memory until it ends)
MIN_FREE_BYTES = 256 << 20  # a take does not start, and ends, when the disk has less free
LEDS_RAW = "leds.rgb"
GRAVITY_HEADER = ("# gravity of every step, sim units/s^2, y-up (taichi-pbf live)\n"
                  + ",".join(RECORDED_COLUMNS) + "\n")


def _rows(first: int, g: np.ndarray) -> str:
    """Rows of gravity.csv, written as gravity.write_recorded writes them (the shortest decimal
    of each float32's exact float64 widening: reading back gives the same bits)."""
    g = np.asarray(g, np.float32).reshape(-1, 2)
    return "".join(f"{first + k},{float(gx)!r},{float(gy)!r}\n"
                   for k, (gx, gy) in enumerate(g.tolist()))


def free_bytes(path: Path) -> int:
    while not path.exists() and path != path.parent:
        path = path.parent
    return shutil.disk_usage(path).free


class Take:
    """One take into folder `out` (created here)."""

    def __init__(self, cfg: Config, stage, out: Path, config_pushes: list[tuple], *,
                 clock=time.monotonic):
        self.cfg, self.stage, self.out, self.clock = cfg, stage, Path(out), clock
        created = not self.out.exists()
        self.out.mkdir(parents=True, exist_ok=True)
        self._made = created
        self.record = Record(cfg, stage, self.out, previews=False)
        self.pushes: list[tuple] = list(config_pushes)
        self.frames = 0  # frames added
        self.kept = 0  # frames flushed, and named by config.yaml
        self.steps = 0  # gravity rows added
        self.bytes = 0
        self._gravity = open(self.out / "gravity.csv", "w", encoding="utf-8", newline="")
        self._gravity.write(GRAVITY_HEADER)
        self._leds = open(self.out / LEDS_RAW, "wb")
        self._g_text: list[str] = []
        self._led_bytes: list[bytes] = []
        self._pushes_kept = -1
        self._last_flush = clock()
        self.t0 = time.perf_counter()
        self.simulate_s = 0.0  # time spent in the solver's steps (steps_per_s)
        self.first_gravity = None

    def add(self, fr, steps: np.ndarray, simulate_s: float = 0.0) -> None:
        """Frame `fr` (a LiveFrame) and the gravity of the `steps` taken for it."""
        if self.first_gravity is None:
            self.first_gravity = np.asarray(fr.gravity, np.float32)
        if len(steps):
            text = _rows(self.steps, steps)
            self._g_text.append(text)
            self.steps += len(steps)
            self.bytes += len(text)
        rgb = np.ascontiguousarray(fr.led.rgb, np.uint8).tobytes()
        self._led_bytes.append(rgb)
        self.bytes += len(rgb)
        look = (self.record.look.add(fr.t, fr.positions, fr.velocities, fr.gravity)
                if self.record.look else {})
        self.record.add(Frame(fr.sim_frame, fr.t, fr.positions, fr.velocities, fr.gravity,
                              fr.diagnostics, fr.led), look)
        self.frames += 1
        self.simulate_s += simulate_s
        if self.clock() - self._last_flush >= FLUSH_S:
            self.flush()

    @property
    def full(self) -> str | None:
        """Why the take must end now (its size cap, the disk nearly full), or None."""
        if self.bytes >= MAX_TAKE_BYTES:
            return f"the take reached its cap of {MAX_TAKE_BYTES >> 20} MB"
        if self.frames >= MAX_TAKE_S * self.cfg.render.fps:
            return f"the take reached its cap of {MAX_TAKE_S / 60:g} minutes"
        return None

    def flush(self) -> None:
        """Append what came since the last flush, make it durable, then say so in config.yaml
        (so config.yaml never names a frame whose gravity or LEDs are not on disk)."""
        self._last_flush = self.clock()
        if self._g_text:
            self._gravity.write("".join(self._g_text))
            self._g_text.clear()
        if self._led_bytes:
            self._leds.write(b"".join(self._led_bytes))
            self._led_bytes.clear()
        for f in (self._gravity, self._leds):
            f.flush()
            os.fsync(f.fileno())
        # A replayable take needs a frame and a step (gravity.csv must have a row); a take of
        # frame 0 alone gets its row when it finishes.
        if self.frames and self.steps and (self.kept != self.frames
                                            or self._pushes_kept != len(self.pushes)):
            self._write_config(self.frames)
            self.kept, self._pushes_kept = self.frames, len(self.pushes)

    def _write_config(self, frames: int) -> None:
        write_text(self.out / "config.yaml",
                   yaml.safe_dump(self.replay_config(frames).to_dict(), sort_keys=False))

    def replay_config(self, frames: int) -> Config:
        """The tuned config with gravity = the recorded steps and the clicks as pushes."""
        raw = self.cfg.to_dict()
        g = raw["gravity"]
        g["source"], g["recorded"] = "recorded", "gravity.csv"
        g["keyframes"], g["trace"] = [], ""
        raw["interaction"]["pushes"] = [
            {"t0": p[0], "t1": p[1], "center": [p[2], p[3]], "radius": p[4], "strength": p[5]}
            for p in self.pushes]
        raw["output"]["frames"] = max(1, frames)
        # `taichi-pbf run DIR/config.yaml` writes beside the other runs, named after the take.
        raw["output"]["dir"] = str(Path("runs") / f"{self.out.name}-replay")
        raw["output"]["leds"] = True  # the LED frames are what a take is for
        if raw["leds"]["ledmap"]:  # the replay reads it from the run folder's config
            raw["leds"]["ledmap"] = str(self.cfg.resolve_path(raw["leds"]["ledmap"]).resolve())
        return Config(raw, name=self.cfg.name, base_dir=self.out)

    def finish(self, sim) -> Path | None:
        """Write the finished run folder; None (and nothing left behind) for a take without a
        frame."""
        if self.frames == 0:
            self.discard()
            return None
        if self.steps == 0:  # a take of frame 0 alone takes no step; the file needs a row
            self._g_text.append(_rows(0, self.first_gravity))
            self.steps = 1
        self.flush()
        self.close()
        self.record.cfg = self.replay_config(self.frames)
        clock = {"setup": 0.0, "simulate": self.simulate_s, "readback": 0.0, "leds": 0.0,
                 "render": 0.0, "write": 0.0}
        self.record.finish(sim, 0, clock, self.t0)
        (self.out / LEDS_RAW).unlink(missing_ok=True)  # leds.npz holds the same frames
        return self.out

    def discard(self) -> None:
        self.close()
        for name in ("gravity.csv", LEDS_RAW, "config.yaml"):
            (self.out / name).unlink(missing_ok=True)
        if self._made:
            try:
                self.out.rmdir()
            except OSError:
                pass

    def close(self) -> None:
        for f in (self._gravity, self._leds):
            if not f.closed:
                f.close()


def read_kept_leds(out: Path, shape: tuple[int, int]) -> np.ndarray:
    """(frames, H, W, 3) LED frames of a cut take's leds.rgb, `shape` = (H, W) of LedFrame.rgb
    (for checking its replay)."""
    raw = np.fromfile(Path(out) / LEDS_RAW, np.uint8)
    size = shape[0] * shape[1] * 3
    return raw[:raw.size // size * size].reshape(-1, *shape, 3)


__all__ = ["FLUSH_S", "MAX_TAKE_BYTES", "MAX_TAKE_S", "MIN_FREE_BYTES", "Take", "free_bytes",
           "read_kept_leds"]
