"""The LED pipeline: particles -> levels -> colour -> gamma -> brightness -> current limit
-> layout -> colour order -> wire bytes.

Each step is a small function over ``(H, W)`` / ``(H, W, 3)`` arrays; ``LedStage`` strings them
together and keeps the per-LED state (hysteresis, temporal smoothing) between frames.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import sampler
from ..errors import ConfigError
from . import layout, power

__all__ = [
    "MODES",
    "SPLATS",
    "PALETTES",
    "density_ratio",
    "sample_level",
    "hysteresis_update",
    "smooth",
    "interpolate_colors",
    "colorize",
    "to_uint8",
    "gamma_table",
    "apply_gamma",
    "apply_brightness",
    "to_wire",
    "color_order_perm",
    "apply_color_order",
    "LedFrame",
    "LedStage",
]

MODES = ("occupancy", "count", "density", "hysteresis")
SPLATS = ("kernel", "bilinear")
PALETTES = ("solid", "level", "speed")
SHAPES = ("rect", "round")


# ---------------------------------------------------------------------------------------------
# 1. levels
def density_ratio(positions, box, shape, *, h, mass, rest_density, margin=0.0,
                  splat="kernel") -> np.ndarray:
    """rho/rho0 per cell by poly6 kernel at cell centres (``kernel``) or 2x2 ``bilinear`` splat."""
    if splat == "kernel":
        return sampler.density_grid(positions, box, shape, h=h, mass=mass,
                                    rest_density=rest_density, margin=margin)
    if splat == "bilinear":
        return sampler.bilinear_splat(positions, box, shape, mass=mass,
                                      rest_density=rest_density, margin=margin)
    raise ValueError(f"splat: {splat!r} is not one of {', '.join(SPLATS)}")


def sample_level(positions, box, shape, *, mode, h=1.0, mass=1.0, rest_density=1.0,
                 margin=0.0, count_full=1.0, splat="kernel") -> np.ndarray:
    """Level per cell, ``(rows, cols)`` float64.

    ``occupancy``: 1 where a cell holds a particle, else 0.  ``count``: count/count_full
    clamped to [0, 1].  ``density``: clamp(rho/rho0, 0, 1).  ``hysteresis``: the raw rho/rho0
    (unclamped), to be fed to ``hysteresis_update``.
    """
    if mode == "occupancy":
        return sampler.occupancy(positions, box, shape, margin=margin).astype(np.float64)
    if mode == "count":
        c = sampler.counts(positions, box, shape, margin=margin)
        return np.clip(c / float(count_full), 0.0, 1.0)
    if mode in ("density", "hysteresis"):
        rho = density_ratio(positions, box, shape, h=h, mass=mass, rest_density=rest_density,
                            margin=margin, splat=splat)
        return np.clip(rho, 0.0, 1.0) if mode == "density" else rho
    raise ValueError(f"mode: {mode!r} is not one of {', '.join(MODES)}")


def hysteresis_update(state, ratio, on_level: float, off_level: float) -> np.ndarray:
    """New on/off state: on where ratio > on_level, off where ratio < off_level, else kept."""
    ratio = np.asarray(ratio)
    state = np.zeros(ratio.shape, dtype=bool) if state is None else np.asarray(state, bool)
    return np.where(ratio > on_level, True, np.where(ratio < off_level, False, state))


def smooth(prev, level, factor: float) -> np.ndarray:
    """Exponential smoothing: ``factor * prev + (1 - factor) * level`` (factor 0 = none)."""
    if prev is None or factor <= 0:
        return np.asarray(level, dtype=np.float64)
    return factor * prev + (1.0 - factor) * np.asarray(level, dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# 2. colour
def interpolate_colors(t, colors) -> np.ndarray:
    """Piecewise-linear colour ramp: ``colors[0]`` at t = 0 ... ``colors[-1]`` at t = 1."""
    cols = np.asarray(colors, dtype=np.float64).reshape(-1, 3)
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
    if cols.shape[0] == 1:
        return np.broadcast_to(cols[0], t.shape + (3,)).copy()
    x = t * (cols.shape[0] - 1)
    i0 = np.minimum(np.floor(x).astype(np.int64), cols.shape[0] - 2)
    f = (x - i0)[..., None]
    return cols[i0] * (1.0 - f) + cols[i0 + 1] * f


def colorize(level, palette, *, color=(0, 0, 255), colors=((0, 0, 0), (0, 0, 255)),
             speed=None, speed_max=1.0) -> np.ndarray:
    """Float RGB ``(H, W, 3)`` in 0..255.

    ``solid``: level * color.  ``level``: the ramp ``colors`` evaluated at the level.
    ``speed``: level * ramp(colors) at mean speed / speed_max.
    """
    level = np.asarray(level, dtype=np.float64)
    if palette == "solid":
        return level[..., None] * np.asarray(color, dtype=np.float64)
    if palette == "level":
        return interpolate_colors(level, colors)
    if palette == "speed":
        if speed is None:
            raise ValueError("palette 'speed' needs particle velocities")
        t = np.asarray(speed, dtype=np.float64) / float(speed_max)
        return level[..., None] * interpolate_colors(t, colors)
    raise ValueError(f"palette: {palette!r} is not one of {', '.join(PALETTES)}")


def to_uint8(rgbf) -> np.ndarray:
    """Round and clamp float channels to uint8."""
    return np.rint(np.clip(rgbf, 0.0, 255.0)).astype(np.uint8)


# ---------------------------------------------------------------------------------------------
# 3. gamma, brightness
def gamma_table(gamma: float) -> np.ndarray:
    """256-entry uint8 table ``round(255 * (v/255)^gamma)`` (Adafruit gamma8 style)."""
    if gamma <= 0:
        raise ValueError(f"gamma must be > 0, got {gamma}")
    v = np.arange(256, dtype=np.float64) / 255.0
    return np.rint(255.0 * v ** float(gamma)).astype(np.uint8)


def apply_gamma(rgb8, gamma: float, table=None) -> np.ndarray:
    """Gamma-correct uint8 channels through ``gamma_table(gamma)``."""
    table = gamma_table(gamma) if table is None else table
    return table[np.asarray(rgb8, dtype=np.uint8)]


def apply_brightness(rgb8, brightness: int) -> np.ndarray:
    """Global brightness 0..255: ``round(v * brightness / 255)``; 255 = unchanged."""
    b = int(brightness)
    rgb8 = np.asarray(rgb8, dtype=np.uint8)
    if b >= 255:
        return rgb8
    return ((rgb8.astype(np.uint32) * b + 127) // 255).astype(np.uint8)


# ---------------------------------------------------------------------------------------------
# 4. layout, colour order
def to_wire(rgb8, index) -> np.ndarray:
    """Logical ``(H, W, 3)`` -> wire order ``(count, 3)``; LEDs with index -1 are left out."""
    index = np.asarray(index)
    present = index >= 0
    out = np.zeros((int(present.sum()), 3), dtype=np.uint8)
    out[index[present]] = np.asarray(rgb8)[present]
    return out


def color_order_perm(order: str) -> list[int]:
    """Channel permutation for a colour order: 'GRB' -> [1, 0, 2] (wire byte k = rgb[perm[k]])."""
    o = str(order).upper()
    if sorted(o) != ["B", "G", "R"]:
        raise ValueError(f"color_order: {order!r} is not a permutation of RGB")
    return ["RGB".index(c) for c in o]


def apply_color_order(wire_rgb, order: str = "GRB") -> np.ndarray:
    """Wire-order RGB ``(count, 3)`` -> wire bytes ``(count*3,)`` uint8 in ``order``."""
    return np.ascontiguousarray(np.asarray(wire_rgb)[:, color_order_perm(order)]).reshape(-1)


# ---------------------------------------------------------------------------------------------
# 5. the stage
@dataclass
class LedFrame:
    """One LED frame.

    rgb: (H, W, 3) uint8, matrix logical order (after mounting transform), after gamma,
        brightness and current limit; absent LEDs are 0.
    wire: (count*3,) uint8, the bytes on the data line (wire order, colour order applied).
    current_ma: modelled current after limiting; requested_ma: before limiting.
    lit: number of LEDs with any channel > 0.
    level: (H, W) float64 level in [0, 1] (after hysteresis/smoothing), matrix logical order.
    scale: the current limiter's scale (1.0 = not limited).
    index: (H, W) int32 wire index (shared, not copied).
    """

    rgb: np.ndarray
    wire: np.ndarray
    current_ma: float
    lit: int
    level: np.ndarray
    requested_ma: float
    scale: float
    index: np.ndarray


class LedStage:
    """Stateful LED pipeline for one matrix: ``LedStage(cfg.leds, box=..., h=..., mass=...,
    rest_density=...)``.

    Attributes: ``leds`` the validated `leds` section it was built from (taichi_pbf.config
    declares, checks and documents every parameter; this class only reads them), ``index``
    (H, W) int32 wire index (-1 = no LED), ``mask`` (H, W) bool LEDs present, ``count`` LEDs on
    the wire, ``sample_shape`` (rows, cols) of the grid sampled from the simulation (the matrix
    shape before the mounting rotation).
    """

    def __init__(self, leds: Any, *, box, h: float, mass: float, rest_density: float,
                 base_dir=None):
        self.leds = leds
        self.width, self.height = int(leds.width), int(leds.height)
        self.box = sampler.box_bounds(box)
        self.h, self.mass, self.rest_density = float(h), float(mass), float(rest_density)
        self.index = self._wire_index(leds, base_dir)
        self.index.setflags(write=False)
        self.mask = self.index >= 0
        self.mask.setflags(write=False)
        self.count = int(self.mask.sum())
        self.sample_shape = layout.orient_shape(self.width, self.height, int(leds.rotate))
        self._gamma_table = gamma_table(leds.gamma)
        # Per frame, the wire bytes are one gather from the flat (H * W * 3) picture: byte k of
        # LED i is channel perm[k] of the LED wired at position i.
        present = np.flatnonzero(self.mask.reshape(-1))
        by_wire = present[np.argsort(self.index.reshape(-1)[present], kind="stable")]
        perm = np.asarray(color_order_perm(leds.color_order))
        self._wire_bytes = (by_wire[:, None] * 3 + perm[None, :]).reshape(-1)
        self._absent = ~self.mask
        self._idle_total = float(leds.idle_ma) * self.count
        # Stages with equal keys can run their frames together (LedStage.frames): stateless
        # kernel-density levels in a solid or level palette, the sweeps' usual case.
        stateless = (leds.mode == "density" and leds.splat == "kernel" and leds.smoothing <= 0
                     and leds.palette in ("solid", "level"))
        self._batch_key = ((repr(leds.to_dict()), self.box, self.h, self.mass,
                            self.rest_density, self.index.tobytes()) if stateless else None)
        self.reset()

    def _wire_index(self, leds, base_dir) -> np.ndarray:
        if leds.ledmap:
            path = os.fspath(leds.ledmap)
            if base_dir is not None and not os.path.isabs(path):
                path = os.path.join(os.fspath(base_dir), path)
            try:
                index = layout.read_ledmap(path)
            except (OSError, ValueError) as exc:
                raise ConfigError(f"leds.ledmap: {exc}") from None
            if index.shape != (self.height, self.width):
                raise ConfigError(
                    f"leds.ledmap: {path} is {index.shape[1]} x {index.shape[0]} but "
                    f"leds.width x leds.height is {self.width} x {self.height}")
        else:
            index = layout.wire_index(self.width, self.height, start=leds.start,
                                      major=leds.major, serpentine=bool(leds.serpentine))
        if leds.shape == "round":
            index = layout.apply_mask(index, layout.round_mask(self.width, self.height))
        return index

    def reset(self) -> None:
        """Forget hysteresis and smoothing state."""
        self._state = None
        self._prev = None

    # -- geometry helpers ----------------------------------------------------------------------
    def orient(self, picture):
        """Sampled picture (sample_shape) -> matrix picture (H, W)."""
        return layout.orient(picture, self.leds.rotate, self.leds.flip_x, self.leds.flip_y)

    def unorient(self, picture):
        """Matrix picture (H, W, ...) -> upright view as sampled (for previews)."""
        return layout.unorient(picture, self.leds.rotate, self.leds.flip_x, self.leds.flip_y)

    # -- the pipeline --------------------------------------------------------------------------
    def levels(self, positions) -> np.ndarray:
        """Level (or raw rho/rho0 in hysteresis mode) on the matrix grid, before state."""
        s = self.leds
        raw = sample_level(positions, self.box, self.sample_shape, mode=s.mode, h=self.h,
                           mass=self.mass, rest_density=self.rest_density, margin=s.margin,
                           count_full=s.count_full, splat=s.splat)
        return self.orient(raw)

    def fork(self) -> LedStage:
        """A stage in this one's state (hysteresis, smoothing), to try a frame on without
        advancing this one."""
        twin = copy.copy(self)
        twin._state = None if self._state is None else self._state.copy()
        twin._prev = None if self._prev is None else np.array(self._prev, copy=True)
        return twin

    def frame(self, positions, velocities=None) -> LedFrame:
        """Advance one frame: particle positions (N, 2) (and velocities for palette 'speed')."""
        s = self.leds
        lv = self.levels(positions)
        if s.mode == "hysteresis":
            self._state = hysteresis_update(self._state, lv, s.on_level, s.off_level)
            self._state &= self.mask
            lv = self._state.astype(np.float64)
        lv[self._absent] = 0.0
        lv = smooth(self._prev, lv, s.smoothing)
        self._prev = lv

        speed = None
        if s.palette == "speed":
            if velocities is None:
                raise ValueError("leds.palette 'speed' needs velocities: call "
                                 "frame(positions, velocities)")
            vel = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
            speed = self.orient(sampler.cell_mean(positions, np.hypot(vel[:, 0], vel[:, 1]),
                                                  self.box, self.sample_shape,
                                                  margin=s.margin))
        rgb = to_uint8(colorize(lv, s.palette, color=s.color, colors=s.colors, speed=speed,
                                speed_max=s.speed_max))
        rgb = self._gamma_table[rgb]
        rgb = apply_brightness(rgb, s.brightness)
        rgb[self._absent] = 0
        # Absent LEDs are 0 now, so the channel sum over the whole picture is the present LEDs'.
        requested = self._idle_total + s.ma_per_channel * float(rgb.sum(dtype=np.float64)) / 255.0
        current, scale = requested, 1.0
        if s.max_ma > 0 and requested > s.max_ma:
            rgb, current, scale = power.limit_current(rgb, s.max_ma, self.mask,
                                                      ma_per_channel=s.ma_per_channel,
                                                      idle_ma=s.idle_ma)
        wire = rgb.reshape(-1)[self._wire_bytes]
        lit = int(np.count_nonzero(rgb.any(axis=-1)))
        return LedFrame(rgb=rgb, wire=wire, current_ma=float(current), lit=lit, level=lv,
                        requested_ma=float(requested), scale=float(scale), index=self.index)

    def output_colors(self) -> np.ndarray:
        """The LED values this stage can show, (K, 3) uint8: every level (and for palette
        'speed' every speed) through colour, gamma and brightness, before current limiting
        (which only dims them). For a preview's fixed GIF palette."""
        s = self.leds
        level, speed = np.linspace(0.0, 1.0, 256), None
        if s.palette == "speed":
            lv, sp = np.meshgrid(np.linspace(0.0, 1.0, 16), np.linspace(0.0, s.speed_max, 16))
            level, speed = lv.ravel(), sp.ravel()
        rgb = to_uint8(colorize(level, s.palette, color=s.color, colors=s.colors, speed=speed,
                                speed_max=s.speed_max))
        return apply_brightness(self._gamma_table[rgb], s.brightness)

    @staticmethod
    def frames(stages: list[LedStage], positions: list, velocities: list) -> list[LedFrame]:
        """`stage.frame(positions[i], velocities[i])` for each stage, with stages of equal
        settings advanced together (one density scatter and one pass of the pipeline for all
        of them): the frames are the same, bit for bit, as one stage at a time gives."""
        out: list[LedFrame | None] = [None] * len(stages)
        groups: dict = {}
        for i, st in enumerate(stages):
            if st._batch_key is None:
                out[i] = st.frame(positions[i], velocities[i])
            else:
                groups.setdefault(st._batch_key, []).append(i)
        for members in groups.values():
            if len(members) == 1:
                i = members[0]
                out[i] = stages[i].frame(positions[i], velocities[i])
                continue
            group = [stages[i] for i in members]
            for i, fr in zip(members, group[0]._frames_together(group, [positions[i]
                                                                       for i in members]),
                             strict=True):
                out[i] = fr
        return out

    def _frames_together(self, group: list[LedStage], positions: list) -> list[LedFrame]:
        """The frames of stages that share this stage's settings (see _batch_key)."""
        s = self.leds
        rho = sampler.density_grids(positions, self.box, self.sample_shape, h=self.h,
                                    mass=self.mass, rest_density=self.rest_density,
                                    margin=s.margin)
        lv = np.clip(rho, 0.0, 1.0)
        # The mounting transform of every picture at once (layout.orient on axes 1, 2).
        lv = np.rot90(lv, k=-(int(s.rotate) // 90), axes=(1, 2))
        if s.flip_x:
            lv = lv[:, :, ::-1]
        if s.flip_y:
            lv = lv[:, ::-1, :]
        lv = np.ascontiguousarray(lv)
        lv[:, self._absent] = 0.0
        rgb = to_uint8(colorize(lv, s.palette, color=s.color, colors=s.colors,
                                speed_max=s.speed_max))
        rgb = self._gamma_table[rgb]
        rgb = apply_brightness(rgb, s.brightness)
        rgb[:, self._absent] = 0
        k = len(group)
        sums = rgb.reshape(k, -1).sum(axis=1, dtype=np.float64)
        lit = np.count_nonzero(rgb.any(axis=-1).reshape(k, -1), axis=1)
        frames = []
        for j, st in enumerate(group):
            st._prev = lv[j]
            requested = self._idle_total + s.ma_per_channel * float(sums[j]) / 255.0
            img, current, scale, n_lit = rgb[j], requested, 1.0, int(lit[j])
            if s.max_ma > 0 and requested > s.max_ma:
                img, current, scale = power.limit_current(img, s.max_ma, self.mask,
                                                          ma_per_channel=s.ma_per_channel,
                                                          idle_ma=s.idle_ma)
                n_lit = int(np.count_nonzero(img.any(axis=-1)))
            frames.append(LedFrame(rgb=img, wire=img.reshape(-1)[self._wire_bytes],
                                   current_ma=float(current), lit=n_lit, level=lv[j],
                                   requested_ma=float(requested), scale=float(scale),
                                   index=self.index))
        return frames

    # -- power summary -------------------------------------------------------------------------
    def power_summary(self, current_ma) -> dict:
        """Mean/peak current, mean power and battery runtime for a series of frame currents."""
        c = np.asarray(current_ma, dtype=np.float64)
        mean = float(c.mean()) if c.size else 0.0
        return {
            "mean_ma": mean,
            "peak_ma": float(c.max()) if c.size else 0.0,
            "mean_mw": power.power_mw(mean, self.leds.voltage),
            "runtime_h": power.runtime_hours(mean, self.leds.battery_mah),
            "battery_mah": self.leds.battery_mah,
            "voltage": self.leds.voltage,
            "max_ma": self.leds.max_ma,
            "leds": self.count,
        }
