"""Measurements on particle states (numpy only): surge front, free-surface height, errors."""

from __future__ import annotations

import numpy as np


def reference_densities(h_over_dx: float) -> dict:
    """rho/rho0 (poly6, mass = rho0 dx^2) of small lattice configurations at spacing dx: a lone
    particle, each of a pair, the middle of a line of three, a particle of a flat surface row and
    one inside the square lattice."""
    def w(offsets):
        r2 = np.array([ox * ox + oy * oy for ox, oy in offsets], float)
        h2 = h_over_dx * h_over_dx
        return float(np.sum(np.where(r2 < h2, 4.0 / (np.pi * h2**4) * (h2 - r2) ** 3, 0.0)))

    k = range(-4, 5)
    lattice = [(i, j) for i in k for j in k]
    return {"lone": w([(0, 0)]), "pair": w([(0, 0), (1, 0)]),
            "line3": w([(0, 0), (1, 0), (-1, 0)]),
            "surface": w([(i, j) for i, j in lattice if j <= 0]), "bulk": w(lattice)}


def front_position(positions: np.ndarray, density_ratio: np.ndarray, gap: float,
                   threshold: float = 0.6) -> float:
    """Right-most extent of the fluid body: among particles whose kernel density is at least
    `threshold` rho0, the largest x reached from the left wall without a gap wider than `gap`
    (the kernel radius h) along x. Particle centres: the settled column's outer particles sit
    on the gate, so Z = 1 at the release.

    The density test drops splashes of one or two particles (with h = 1.8 dx, `reference_-
    densities`: a lone particle has rho/rho0 = 0.39, each of a pair 0.52, the middle of a line
    of three 0.65, a flat surface 0.83); the gap test drops bigger blobs thrown ahead of the
    surge. If no particle qualifies, all particles count."""
    ok = density_ratio >= threshold
    x = np.sort(positions[ok, 0] if ok.any() else positions[:, 0])
    breaks = np.flatnonzero(np.diff(x) > gap)
    return float(x[breaks[0]] if len(breaks) else x[-1])


def surface_height(positions: np.ndarray, density_ratio: np.ndarray, dx: float, x0: float,
                   x1: float, threshold: float = 0.5) -> float:
    """Height of a (nearly) flat free surface between x0 and x1: in columns 2 dx wide over the
    middle 80 % (away from the wall menisci), the top particle with density >= threshold rho0,
    averaged, plus dx/2."""
    ok = density_ratio >= threshold
    x, y = positions[ok, 0], positions[ok, 1]
    width = x1 - x0
    edges = np.arange(x0 + 0.1 * width, x0 + 0.9 * width + 1e-12, 2.0 * dx)
    if len(edges) < 2:
        edges = np.array([x0, x1])
    tops = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (x >= lo) & (x < hi)
        if sel.any():
            tops.append(y[sel].max())
    if not tops:
        return float(y.max()) + 0.5 * dx if len(y) else 0.0
    return float(np.mean(tops)) + 0.5 * dx


def local_top(positions: np.ndarray, radius: float) -> np.ndarray:
    """For each particle, the highest particle centre within `radius` horizontally."""
    x, y = positions[:, 0], positions[:, 1]
    order = np.argsort(x)
    xs, ys = x[order], y[order]
    lo = np.searchsorted(xs, x - radius, side="left")
    hi = np.searchsorted(xs, x + radius, side="right")
    # Range maximum by a sparse table: O(N log N), fine for 10^5 particles.
    levels = [ys]
    k = 1
    while 2 * k <= len(ys):
        prev = levels[-1]
        levels.append(np.maximum(prev[:-k], prev[k:]))
        k *= 2
    n = hi - lo
    j = np.floor(np.log2(np.maximum(n, 1))).astype(np.int64)
    out = np.empty(len(x))
    for level in np.unique(j):
        sel = j == level
        table = levels[level]
        w = 1 << int(level)
        out[sel] = np.maximum(table[lo[sel]], table[hi[sel] - w])
    return out


def front_errors(T: np.ndarray, Z: np.ndarray, T_ref: np.ndarray, Z_ref: np.ndarray,
                 window: tuple[float, float], shift: float = 0.0) -> dict:
    """Relative error |Z_sim - Z_ref| / Z_ref at the reference points with T in `window`.

    `shift` is the gate-removal lag: the experiment at time T_ref is compared with the
    simulation at T_ref - shift (equivalently, the simulated curve is drawn at T_sim + shift)."""
    sel = (T_ref >= window[0]) & (T_ref <= window[1])
    Tq = T_ref[sel] - shift
    if Tq.min() < T[0] or Tq.max() > T[-1]:
        raise ValueError(f"simulated T covers [{T[0]:.3g}, {T[-1]:.3g}], the comparison needs "
                         f"[{Tq.min():.3g}, {Tq.max():.3g}]")
    Zs = np.interp(Tq, T, Z)
    rel = np.abs(Zs - Z_ref[sel]) / Z_ref[sel]
    return {"mean": float(rel.mean()), "max": float(rel.max()), "n": int(sel.sum()),
            "T": T_ref[sel].tolist(), "Z_sim": Zs.tolist(), "rel": rel.tolist()}


def curve_difference(T_a, Z_a, T_b, Z_b, window: tuple[float, float], step: float = 0.01):
    """Mean |Z_a - Z_b| / Z_b over a uniform T grid in `window` (self-convergence)."""
    grid = np.arange(window[0], window[1] + 1e-9, step)
    za, zb = np.interp(grid, T_a, Z_a), np.interp(grid, T_b, Z_b)
    return float(np.mean(np.abs(za - zb) / zb))
