"""Sizes a validated config fixes before anything runs: the particle count, the neighbour-list
radius, the binning grid, the LED pitch and the field view's pixels.

Plain Python (no numpy, no Taichi), so that validation, the resource estimate, the solver's
tables, the previews and the firmware generator all read one definition. The grid functions
take values that may be astronomically large (the resource checks call them before they refuse
a config): `grid_extent` returns floats and never overflows; `grid_shape` is for configs that
passed those checks.
"""

from __future__ import annotations

import math


def particle_count(cfg) -> int:
    """Particles of the starting scene: every block's lattice and every fill."""
    return (sum(b.count[0] * b.count[1] for b in cfg.scene.blocks)
            + sum(f.n for f in cfg.scene.fills))


def list_radius(sim) -> float:
    """Radius of the neighbour lists: h (1 + skin), skin being a fraction of h. It is also the
    binning cell's side, so a list is built from the 3 x 3 cells around a particle."""
    return sim.h * (1.0 + sim.skin)


def ceil_big(x: float) -> float:
    """math.ceil that passes inf and values beyond 2^53 through (they stay floats)."""
    return math.ceil(x) if abs(x) < 2.0**53 else x


def grid_extent(sim) -> tuple[float, float]:
    """Binning cells along x and y (at least 1 each), as numbers that may be huge."""
    cell = list_radius(sim)
    return (max(1.0, ceil_big(sim.box[0] / cell - 1e-6)),
            max(1.0, ceil_big(sim.box[1] / cell - 1e-6)))


def grid_shape(sim) -> tuple[int, int]:
    """Binning cells along x and y of a config that fits Taichi's arrays."""
    nx, ny = grid_extent(sim)
    return int(nx), int(ny)


def cell_count(sim) -> float:
    nx, ny = grid_extent(sim)
    return nx * ny


def rest_neighbours(sim) -> float:
    """Particles within the list radius of a fluid at rest density: pi r^2 rho0 / m."""
    return math.pi * list_radius(sim) ** 2 * sim.rest_density / sim.mass


def led_pitch(cfg) -> int:
    """Pixels per LED in the LED view: the field view's height over the matrix's rows."""
    return max(8, int(round(cfg.render.height / cfg.leds.height)))


def field_size_px(cfg) -> tuple[int, int]:
    """(width, height) of the field view: render.height high, as wide as the box's aspect
    (the width stays a float where it is too large to be a picture's; validation refuses it)."""
    bw, bh = cfg.sim.box
    w = cfg.render.height * bw / bh
    return (max(8, int(round(w))) if abs(w) < 2.0**53 else w), cfg.render.height
