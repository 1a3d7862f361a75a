"""A run's pictures: the field view, the LED view, both side by side (streamed into GIFs with
one fixed palette each, an MP4 on request), the preview still, and the wiring diagram."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np

import render

from . import geometry, sampler
from .config import Config
from .leds import LedStage

FIELD_GRID_PX = 2  # the field view samples density every 2 px and upsamples (smooth anyway)
ANIMATIONS = ("field.gif", "leds.gif", "side_by_side.gif", "side_by_side.mp4")


class Pictures:
    """The pictures of one frame: the field view, the LED view and both side by side with the
    caption. The one way a frame is drawn, for runs, live mode and the benchmarks."""

    def __init__(self, cfg: Config, stage: LedStage):
        self.cfg, self.stage = cfg, stage
        self.pitch = geometry.led_pitch(cfg)
        self.size_px = geometry.field_size_px(cfg)
        self.grid = render.field_shape(tuple(cfg.sim.box),
                                       (max(4, self.size_px[0] // FIELD_GRID_PX),
                                        max(4, self.size_px[1] // FIELD_GRID_PX)))
        # The LED stage works in the matrix's mounted layout; previews show it upright.
        self._mask = stage.unorient(stage.mask)
        self._wiring = stage.unorient(stage.index) if cfg.render.wiring else None

    def field(self, positions, velocities, t: float, gravity) -> np.ndarray:
        cfg = self.cfg
        box, r = tuple(cfg.sim.box), cfg.render
        density = sampler.density_grid(positions, box, self.grid, h=cfg.sim.h,
                                       mass=cfg.sim.mass, rest_density=cfg.sim.rest_density)
        by_speed = r.color_by_speed
        return render.field_view(
            density, box=box, size_px=self.size_px, threshold=r.threshold,
            positions=positions if by_speed or r.dots else None,
            speeds=np.linalg.norm(velocities, axis=1) if by_speed else None,
            dots=r.dots, color_by_speed=by_speed,
            obstacles=[obstacle_at(o, t) for o in cfg.scene.obstacles],
            gravity=tuple(gravity))

    def leds(self, led) -> np.ndarray:
        r = self.cfg.render
        return render.led_view(self.stage.unorient(led.rgb), mask=self._mask,
                               pitch_px=self.pitch, dot=r.led_dot, glow=r.led_glow,
                               as_light=r.led_as_light, wiring=self._wiring)

    def compose(self, field_img, led_img, index: int, t: float, led) -> np.ndarray:
        caption = (f"t={t:.2f} s  frame {index}  lit {led.lit}/{self.stage.count}  "
                   f"{led.current_ma:.0f} mA")
        return render.side_by_side(field_img, led_img, caption=caption)

    def draw(self, positions, velocities, t: float, gravity, led, index: int):
        """(field view, LED view, side by side) of one frame."""
        field_img = self.field(positions, velocities, t, gravity)
        led_img = self.leds(led)
        return field_img, led_img, self.compose(field_img, led_img, index, t, led)


class Views(Pictures):
    """A run's frames drawn (`Pictures`) and streamed into the animation files, encoded as
    they come (in a run, by the preview worker: preview_worker.py)."""

    def __init__(self, cfg: Config, stage: LedStage, out: Path | None):
        """`out` None: pictures only (for measuring them), no animation files."""
        super().__init__(cfg, stage)
        self.out = out
        r = cfg.render
        # The preview still is taken 60% of the way in: the fluid is moving by then.
        self.preview_frame = int(round(0.6 * (cfg.output.frames - 1)))
        self.preview = None
        names = ["field.gif", "leds.gif", "side_by_side.gif"] if r.gif and out else []
        if r.mp4 and out:
            names.append("side_by_side.mp4")
        fps = r.fps / r.stride
        self.writers = {n: self.gif_writer(n, out / n, fps) for n in names}

    def add(self, fr, field_img: np.ndarray | None = None) -> None:
        """Draw a frame (a run.Frame; `field_img`: its field view, when drawn elsewhere) and
        encode its pictures into the animation files."""
        if field_img is None:
            field_img = self.field(fr.positions, fr.velocities, fr.t, fr.gravity)
        led_img = self.leds(fr.led)
        both = self.compose(field_img, led_img, fr.index, fr.t, fr.led)
        if fr.index <= self.preview_frame:
            self.preview = both
        for name, img in zip(ANIMATIONS, (field_img, led_img, both, both), strict=True):
            if name in self.writers:
                self.writers[name].append(img)

    # -- animations ----------------------------------------------------------------------------
    def gif_writer(self, name: str, path: Path, fps: float):
        """The animation writer of view `name` (a fixed palette for the GIFs)."""
        palette = self.palette(name) if name.endswith(".gif") else None
        return render.AnimationWriter(path, fps, palette=palette)

    def palette(self, name: str) -> np.ndarray:
        """The fixed GIF palette of view `name`, from the colours that view can draw: known
        from the config before the first frame, so no frame is quantised on its own."""
        r = self.cfg.render
        return _palette(name, r.color_by_speed, r.dots, r.led_as_light, r.wiring,
                        self.stage.output_colors().tobytes())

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


@lru_cache(maxsize=64)
def _palette(name: str, color_by_speed: bool, dots: bool, as_light: bool, wiring: bool,
             led_values: bytes) -> np.ndarray:
    """Kept per settings: the runs of a sweep mostly share their palettes."""
    background, black, unlit = (8, 10, 16), (0, 0, 0), (18, 18, 22)
    field = render.field_colors(color_by_speed=color_by_speed, dots=dots,
                                background=background)
    values = np.frombuffer(led_values, np.uint8).reshape(-1, 3)
    leds = render.led_colors(values, as_light=as_light, wiring=wiring)
    if name == "field.gif":
        swatch, keep = field, [background, render.field.WALL_COLOR]
    elif name == "leds.gif":
        swatch, keep = leds, [black, unlit]
    else:
        swatch = np.concatenate([field, leds, render.caption_colors()])
        keep = [black, background, unlit, render.field.WALL_COLOR, render.compose.CAPTION_COLOR]
    pal = render.fixed_palette(swatch, keep=keep)
    pal.setflags(write=False)
    return pal


def layout_picture(index: np.ndarray) -> np.ndarray:
    """The wiring diagram, drawn once per distinct layout (a sweep's runs mostly share one)."""
    key = (index.shape, index.tobytes())
    if key not in _LAYOUTS:
        _LAYOUTS[key] = render.layout_view(index)
    return _LAYOUTS[key]


_LAYOUTS: dict = {}


def obstacle_at(o, t: float) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of an obstacle at time t (the solver moves it the same way)."""
    s = math.sin(2 * math.pi * o.frequency * t)
    dx, dy = o.amplitude[0] * s, o.amplitude[1] * s
    return (o.lower[0] + dx, o.lower[1] + dy, o.upper[0] + dx, o.upper[1] + dy)
