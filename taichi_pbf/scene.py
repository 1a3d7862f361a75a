"""Initial particle positions from the `scene` section (numpy, float32, y-up)."""

from __future__ import annotations

import math

import numpy as np


def initial_positions(cfg) -> np.ndarray:
    """All particles of the scene, blocks first then fills, in declaration order: (N, 2) float32."""
    rng = np.random.default_rng(cfg.scene.seed)
    parts = []
    for b in cfg.scene.blocks:
        nx, ny = b.count
        iy, ix = np.mgrid[0:ny, 0:nx]
        p = np.stack([b.origin[0] + ix.ravel() * b.spacing,
                      b.origin[1] + iy.ravel() * b.spacing], axis=1)
        parts.append(_jitter(p, b.jitter * b.spacing, rng))
    spacing = math.sqrt(cfg.sim.mass / cfg.sim.rest_density)
    for f in cfg.scene.fills:
        cols = max(1, int((f.upper[0] - f.lower[0]) / spacing + 1e-6))
        k = np.arange(f.n)
        # Centred in their lattice cells, so the block sits at rest density against the walls.
        p = np.stack([f.lower[0] + (k % cols + 0.5) * spacing,
                      f.lower[1] + (k // cols + 0.5) * spacing], axis=1)
        parts.append(_jitter(p, f.jitter * spacing, rng))
    pos = np.concatenate(parts, axis=0)
    w, h = cfg.sim.box
    pos[:, 0] = np.clip(pos[:, 0], 0.0, w)
    pos[:, 1] = np.clip(pos[:, 1], 0.0, h)
    return pos.astype(np.float32)


def _jitter(p: np.ndarray, amount: float, rng) -> np.ndarray:
    if amount > 0:
        p = p + rng.uniform(-amount, amount, size=p.shape)
    return p
