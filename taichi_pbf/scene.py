"""Initial particle positions from the `scene` section (numpy, float32, y-up), and the
realisations of a scene: the same config from a starting lattice jittered by a hair."""

from __future__ import annotations

import math

import numpy as np

from .config import Config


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


def realisation(cfg: Config, r: int, jitter: float, seed: int | None = None) -> Config:
    """Realisation `r` of a trial's config: 0 is the config itself; r > 0 jitters the scene's
    starting lattice by `jitter` of its spacing with seed `seed` + r (default: scene.seed + r).
    The solver is chaotic: a change this small gives another, equally likely run of the same
    constants."""
    if r == 0:
        return cfg
    raw = cfg.to_dict()
    scene = raw["scene"]
    for part in scene.get("blocks", []) + scene.get("fills", []):
        part["jitter"] = max(float(part.get("jitter") or 0.0), jitter)
    scene["seed"] = int(scene.get("seed") or 0 if seed is None else seed) + r
    return Config(raw, name=f"{cfg.name}-r{r}", base_dir=cfg.base_dir)
