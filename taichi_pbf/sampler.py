"""Particles -> grids (LED grid and image grid).

Pure numpy; no Taichi.  Used by the LED stage (8 x 8 grids, ~128 particles) and by the
image renderer (hundreds of pixels a side, up to ~10^5 particles).

Coordinate convention (docs/architecture.md): the simulation is y-up in a box
``[x0, x1] x [y0, y1]`` (usually ``[0, W_box] x [0, H_box]``); grids are y-down, row 0 at the
top, column 0 at the left.  This module is the one place where y is flipped.

A grid of shape ``(rows, cols)`` covers the box minus ``margin`` sim units on every side;
cell ``(r, c)`` spans ``x in [gx0 + c*cw, gx0 + (c+1)*cw)`` and
``y in (gy1 - (r+1)*ch, gy1 - r*ch]`` where ``gx0 = x0 + margin``, ``gy1 = y1 - margin``.
Cell centres are at ``x = gx0 + (c + 0.5) cw`` and ``y = gy1 - (r + 0.5) ch``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "box_bounds",
    "grid_geometry",
    "cell_grid",
    "occupancy",
    "counts",
    "cell_mean",
    "density_grid",
    "density_grids",
    "bilinear_splat",
    "poly6",
]

# Work arrays in density_grid are kept to about this many elements per chunk.
_CHUNK_ELEMENTS = 1 << 17
# Above this many particles, density_grid first orders them by coarse tile (cheap 16-bit
# radix sort) so the scatter of each chunk stays within a small part of the grid.
_SORT_ABOVE = 20000
# Footprints of at least this many grid points, for at most _BLOCKS_UP_TO particles, are added
# as whole blocks (one slice add per particle) instead of by np.bincount: a bincount pays for
# an index per point, a slice add for the particle only (the image grid of the patch: 42 x 42
# points per particle, 2.4x faster). Few particles keep the Python loop short.
_BLOCK_POINTS = 1000
_BLOCKS_UP_TO = 2000
_BLOCK_CHUNK = 32  # particles whose blocks are computed at once (stays in the CPU cache)


def box_bounds(box) -> tuple[float, float, float, float]:
    """Return ``(x0, y0, x1, y1)`` for ``box`` given as ``(W, H)`` or ``((x0, y0), (x1, y1))``."""
    arr = np.asarray(box, dtype=np.float64)
    if arr.shape == (2,):
        x0, y0, x1, y1 = 0.0, 0.0, float(arr[0]), float(arr[1])
    elif arr.shape == (2, 2):
        (x0, y0), (x1, y1) = arr.tolist()
    elif arr.shape == (4,):
        x0, y0, x1, y1 = arr.tolist()
    else:
        raise ValueError(f"box must be (W, H) or ((x0, y0), (x1, y1)), got shape {arr.shape}")
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"box must have positive size, got {box!r}")
    return float(x0), float(y0), float(x1), float(y1)


def grid_geometry(box, shape, margin: float = 0.0):
    """Return ``(gx0, gy1, cw, ch, rows, cols)`` for a grid covering ``box`` minus ``margin``."""
    x0, y0, x1, y1 = box_bounds(box)
    rows, cols = (int(s) for s in shape)
    if rows < 1 or cols < 1:
        raise ValueError(f"grid shape must be positive, got {shape!r}")
    margin = float(margin)
    if margin < 0 or 2 * margin >= min(x1 - x0, y1 - y0):
        raise ValueError(f"margin {margin} leaves no area inside box {box!r}")
    gx0, gy1 = x0 + margin, y1 - margin
    cw = (x1 - x0 - 2 * margin) / cols
    ch = (y1 - y0 - 2 * margin) / rows
    return gx0, gy1, cw, ch, rows, cols


def _positions(positions) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        if p.size == 0:
            return p.reshape(0, 2)
        raise ValueError(f"positions must have shape (N, 2), got {p.shape}")
    return p


def cell_grid(positions, box, shape, *, margin: float = 0.0):
    """Map sim positions ``(N, 2)`` to integer grid cells.

    Returns ``(row, col)``, two int64 arrays of length N.  Row 0 is the top of the box
    (largest y).  A particle exactly on a boundary between cells belongs to the cell to its
    right (x) and below it (y-down, i.e. the lower cell in sim coordinates); particles exactly
    on the far walls (x = right wall, y = bottom wall) belong to the last cell.  Particles
    outside the grid area (in the margin, or outside the box) are clamped into the edge cells.
    """
    p = _positions(positions)
    gx0, gy1, cw, ch, rows, cols = grid_geometry(box, shape, margin)
    col = np.floor((p[:, 0] - gx0) / cw).astype(np.int64)
    row = np.floor((gy1 - p[:, 1]) / ch).astype(np.int64)
    np.clip(col, 0, cols - 1, out=col)
    np.clip(row, 0, rows - 1, out=row)
    return row, col


def counts(positions, box, shape, *, margin: float = 0.0) -> np.ndarray:
    """Number of particles per cell, ``(rows, cols)`` int32."""
    rows, cols = (int(s) for s in shape)
    row, col = cell_grid(positions, box, shape, margin=margin)
    flat = np.bincount(row * cols + col, minlength=rows * cols)
    return flat.astype(np.int32).reshape(rows, cols)


def occupancy(positions, box, shape, *, margin: float = 0.0) -> np.ndarray:
    """True where a cell holds at least one particle, ``(rows, cols)`` bool."""
    return counts(positions, box, shape, margin=margin) > 0


def cell_mean(positions, values, box, shape, *, margin: float = 0.0, empty: float = 0.0):
    """Mean of per-particle ``values`` (N,) over each cell's particles; ``empty`` where none."""
    rows, cols = (int(s) for s in shape)
    row, col = cell_grid(positions, box, shape, margin=margin)
    flat = row * cols + col
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.shape[0] != flat.shape[0]:
        raise ValueError(f"values has {v.shape[0]} entries for {flat.shape[0]} particles")
    total = np.bincount(flat, weights=v, minlength=rows * cols)
    n = np.bincount(flat, minlength=rows * cols)
    out = np.full(rows * cols, float(empty))
    nz = n > 0
    out[nz] = total[nz] / n[nz]
    return out.reshape(rows, cols)


def poly6(r, h: float):
    """2D poly6 kernel W(r) = 4/(pi h^8) (h^2 - r^2)^3 for r < h, else 0."""
    r = np.asarray(r, dtype=np.float64)
    q = np.clip(h * h - r * r, 0.0, None)
    return 4.0 / (math.pi * h**8) * q**3


def stencil_offsets(h: float, step: float) -> tuple[int, int]:
    """The first and last offsets, from a particle's base line ``floor(u)``, of the grid lines
    of one axis that its kernel can reach: -k .. k + 1 (k = ceil(h / step)), less the two ends
    wherever they weigh nothing.

    The ends lie at least k steps from the particle, so at least h. They weigh nothing when
    the float32 distance computed there, ``(off - frac) * step`` with frac in [0, 1], squares
    to at least float32(h^2); its smallest value is at |off - frac| = k, and rounding is
    monotonic, so one float32 check at k decides it for every particle. Leaving them out adds
    no zero to any sum: the same values, (2k)^2 points a particle instead of (2k + 2)^2 (4
    against 16 on the patch's LED grid). The C LED stage uses the same offsets."""
    k = int(math.ceil(h / step))
    d = np.float32(np.float32(k) * np.float32(step))
    if np.float32(d * d) >= np.float32(h * h):
        return -k + 1, k
    return -k, k + 1


def _stencil_axis(coord, step, n, offsets, h2):
    """Per-particle squared distances and indices to the grid lines ``offsets`` (first, last;
    stencil_offsets) of one axis.

    ``coord`` is the particle coordinate measured from the grid's first edge in its index
    direction (so cell centre j sits at (j + 0.5) * step).  Returns ``d2 (S, N) float32``
    with entries set to ``h2`` (zero weight) where the grid line is outside ``0..n-1``, and
    ``idx (S, N) int64`` clipped into range.
    """
    u = coord / step - 0.5
    base = np.floor(u)
    frac = (u - base).astype(np.float32)
    base = base.astype(np.int64)
    off = np.arange(offsets[0], offsets[1] + 1, dtype=np.int64)[:, None]
    idx = base[None, :] + off
    d = (off.astype(np.float32) - frac[None, :]) * np.float32(step)
    d2 = d * d
    bad = (idx < 0) | (idx >= n)
    if bad.any():
        d2[bad] = h2
        np.clip(idx, 0, n - 1, out=idx)
    return d2, idx


def _stencil(box, shape, margin: float, h: float):
    """The grid (grid_geometry), h, the footprint's offsets ox, oy (stencil_offsets) and sides
    sx, sy, and h^2 in float32: what both density samplers start from."""
    g = grid_geometry(box, shape, margin)
    h = float(h)
    if h <= 0:
        raise ValueError(f"h must be positive, got {h}")
    ox, oy = stencil_offsets(h, g[2]), stencil_offsets(h, g[3])
    return g, h, ox, oy, ox[1] - ox[0] + 1, oy[1] - oy[0] + 1, np.float32(h * h)


def one_pass_particles(h: float, cell_w: float, cell_h: float) -> int:
    """The most particles density_grid sums on a grid of these cells in one np.bincount, in
    their own order (one chunk, no tile sort): the C LED stage, which sums in one pass in that
    order, must stay within it."""
    ox, oy = stencil_offsets(h, cell_w), stencil_offsets(h, cell_h)
    return _one_pass(ox[1] - ox[0] + 1, oy[1] - oy[0] + 1)


def _one_pass(sx: int, sy: int) -> int:
    return min(_SORT_ABOVE, max(1, _CHUNK_ELEMENTS // (sx * sy)))


def _in_reach(p, g, h: float) -> np.ndarray:
    """Particles within h of the grid area (the others cannot contribute)."""
    gx0, gy1, cw, ch, rows, cols = g
    return ((p[:, 0] > gx0 - h) & (p[:, 0] < gx0 + cols * cw + h)
            & (p[:, 1] < gy1 + h) & (p[:, 1] > gy1 - rows * ch - h))


def _poly6_stencil(q, g, ox, oy, h2, base):
    """Flat grid indices (offset by `base`, per particle or 0) and unscaled poly6 weights
    (h^2 - r^2)^3 of each particle's footprint, for one np.bincount."""
    gx0, gy1, cw, ch, rows, cols = g
    dx2, ci = _stencil_axis(q[:, 0] - gx0, cw, cols, ox, h2)
    dy2, ri = _stencil_axis(gy1 - q[:, 1], ch, rows, oy, h2)
    w = h2 - (dy2[:, None, :] + dx2[None, :, :])
    np.maximum(w, 0.0, out=w)
    w *= w * w  # w <- w^3
    return (ri * cols + base)[:, None, :] + ci[None, :, :], w


def density_grid(
    positions,
    box,
    shape,
    *,
    h: float,
    mass: float,
    rest_density: float,
    margin: float = 0.0,
) -> np.ndarray:
    """Kernel density rho/rho0 at every grid cell centre, ``(rows, cols)`` float64.

    ``rho(p) = sum_j mass * W_poly6(|p - x_j|, h)`` (2D normalisation), divided by
    ``rest_density`` so 1.0 means rest density.  Every particle contributes to the grid
    points within h of it, including particles in the margin or slightly outside the grid.

    Implementation: each particle's footprint is the block of grid centres around it that
    its kernel can reach (stencil_offsets: (2k)^2 or (2k+2)^2, k = ceil(h / cell size) per
    axis); squared distances are separable, so only a row of distances per particle and axis
    is computed and combined by broadcasting, then
    scattered with one ``np.bincount`` per chunk of particles; a few particles with large
    footprints (an image grid) are instead added block by block (``_density_blocks``).
    """
    p = _positions(positions)
    g, h, ox, oy, sx, sy, h2 = _stencil(box, shape, margin, h)
    gx0, gy1, cw, ch, rows, cols = g
    out = np.zeros(rows * cols, dtype=np.float64)
    n = p.shape[0]
    if n == 0:
        return out.reshape(rows, cols)
    keep = _in_reach(p, g, h)
    if not keep.all():
        p = p[keep]
        n = p.shape[0]
    if n > _SORT_ABOVE:
        tile = max(1, int(math.ceil(math.sqrt(rows * cols / 60000.0))))
        tcols, trows = cols // tile + 3, rows // tile + 3
        tx = np.clip((p[:, 0] - gx0) // (cw * tile) + 1, 0, tcols - 1)
        ty = np.clip((gy1 - p[:, 1]) // (ch * tile) + 1, 0, trows - 1)
        key = (ty * tcols + tx).astype(np.int64)
        if tcols * trows <= 1 << 16:
            key = key.astype(np.uint16)  # numpy radix-sorts 16-bit keys with kind="stable"
        p = p[np.argsort(key, kind="stable")]
    if sx * sy >= _BLOCK_POINTS and n <= _BLOCKS_UP_TO:
        out = _density_blocks(p, gx0, gy1, cw, ch, rows, cols, ox, oy, h2)
        out *= np.float32(4.0 / (math.pi * h**8) * float(mass) / float(rest_density))
        return out.astype(np.float64)
    chunk = max(1, _CHUNK_ELEMENTS // (sx * sy))
    for s in range(0, n, chunk):
        flat, w = _poly6_stencil(p[s : s + chunk], g, ox, oy, h2, 0)
        out += np.bincount(flat.ravel(), weights=w.ravel(), minlength=rows * cols)
    out *= 4.0 / (math.pi * h**8) * float(mass) / float(rest_density)
    return out.reshape(rows, cols)


def density_grids(
    positions,
    box,
    shape,
    *,
    h: float,
    mass: float,
    rest_density: float,
    margin: float = 0.0,
) -> np.ndarray:
    """``density_grid`` of several particle sets on one grid, ``(K, rows, cols)`` float64.

    Sets small enough for density_grid's one-chunk scatter share a single ``np.bincount``
    (each set's points offset into a grid of its own): every grid then gets the same weights,
    summed in the same order, as density_grid computes for that set alone, so the results are
    bit for bit the same. Other sets go through density_grid one by one.
    """
    sets = [_positions(p) for p in positions]
    g, h, ox, oy, sx, sy, h2 = _stencil(box, shape, margin, h)
    gx0, gy1, cw, ch, rows, cols = g
    one_chunk = _one_pass(sx, sy)
    if sx * sy >= _BLOCK_POINTS or any(p.shape[0] > one_chunk for p in sets):
        return np.stack([density_grid(p, box, shape, h=h, mass=mass, rest_density=rest_density,
                                      margin=margin) for p in sets])
    n_cells = rows * cols
    out = np.zeros(len(sets) * n_cells, dtype=np.float64)
    kept, owner = [], []
    for k, p in enumerate(sets):
        keep = _in_reach(p, g, h)
        q = p if keep.all() else p[keep]
        kept.append(q)
        owner.append(np.full(q.shape[0], k * n_cells, dtype=np.int64))
    q = np.concatenate(kept) if kept else np.zeros((0, 2))
    if q.shape[0]:
        flat, w = _poly6_stencil(q, g, ox, oy, h2, np.concatenate(owner))
        out += np.bincount(flat.ravel(), weights=w.ravel(), minlength=out.size)
    out *= 4.0 / (math.pi * h**8) * float(mass) / float(rest_density)
    return out.reshape(len(sets), rows, cols)


def _density_blocks(p, gx0, gy1, cw, ch, rows, cols, ox, oy, h2) -> np.ndarray:
    """Unscaled poly6 sums (h^2 - r^2)^3 on the grid, one (sy, sx) block per particle (the
    offsets ox, oy of stencil_offsets), float32 (rows, cols). Blocks land in a grid padded by
    a block size on every side, so no block needs clipping; the padding is cut off at the
    end."""
    sx, sy = ox[1] - ox[0] + 1, oy[1] - oy[0] + 1
    u = (p[:, 0] - gx0) / cw - 0.5
    v = (gy1 - p[:, 1]) / ch - 0.5
    bu, bv = np.floor(u), np.floor(v)
    dx = np.arange(ox[0], ox[1] + 1, dtype=np.float32) - (u - bu).astype(np.float32)[:, None]
    dx *= np.float32(cw)
    dx *= dx
    dy = np.arange(oy[0], oy[1] + 1, dtype=np.float32) - (v - bv).astype(np.float32)[:, None]
    dy *= np.float32(ch)
    dy *= dy
    rest = h2 - dy  # h^2 - dy^2 per block row
    # Block (a, b) of a particle is cell (bv + oy0 + a, bu + ox0 + b): padded row bv + oy0 + sy.
    # Particles beyond the padding are clamped into it (their footprints miss the grid anyway).
    r0 = (np.clip(bv, -oy[0] - sy, rows - oy[0]) + oy[0] + sy).astype(np.intp)
    c0 = (np.clip(bu, -ox[0] - sx, cols - ox[0]) + ox[0] + sx).astype(np.intp)
    out = np.zeros((rows + 2 * sy, cols + 2 * sx), np.float32)
    w = np.empty((_BLOCK_CHUNK, sy, sx), np.float32)
    for a in range(0, p.shape[0], _BLOCK_CHUNK):
        m = min(_BLOCK_CHUNK, p.shape[0] - a)
        wm = w[:m]
        np.subtract(rest[a:a + m, :, None], dx[a:a + m, None, :], out=wm)
        np.maximum(wm, 0.0, out=wm)
        w3 = wm * wm
        w3 *= wm
        for k in range(m):
            r, c = r0[a + k], c0[a + k]
            out[r:r + sy, c:c + sx] += w3[k]
    return out[sy:sy + rows, sx:sx + cols]


def bilinear_splat(
    positions,
    box,
    shape,
    *,
    mass: float,
    rest_density: float,
    margin: float = 0.0,
) -> np.ndarray:
    """Bilinear 2x2 splat of particle mass onto cell centres, as rho/rho0, ``(rows, cols)``.

    Each particle's mass goes to the four cell centres around it with bilinear weights
    (weights that would fall outside the grid are folded onto the edge cells, so mass is
    conserved), and every cell is divided by ``rest_density * cell_area``: a uniform fluid at
    rest density reads 1.0 everywhere, edge cells included.
    """
    p = _positions(positions)
    gx0, gy1, cw, ch, rows, cols = grid_geometry(box, shape, margin)
    out = np.zeros(rows * cols, dtype=np.float64)
    if p.shape[0] == 0:
        return out.reshape(rows, cols)
    u = (p[:, 0] - gx0) / cw - 0.5
    v = (gy1 - p[:, 1]) / ch - 0.5
    c0 = np.floor(u)
    r0 = np.floor(v)
    fx = u - c0
    fy = v - r0
    c0 = c0.astype(np.int64)
    r0 = r0.astype(np.int64)
    cs = (np.clip(c0, 0, cols - 1), np.clip(c0 + 1, 0, cols - 1))
    rs = (np.clip(r0, 0, rows - 1) * cols, np.clip(r0 + 1, 0, rows - 1) * cols)
    wxs = (1.0 - fx, fx)
    wys = (1.0 - fy, fy)
    for a in range(2):
        for b in range(2):
            out += np.bincount(rs[a] + cs[b], weights=wys[a] * wxs[b], minlength=rows * cols)
    out *= float(mass) / (float(rest_density) * cw * ch)
    return out.reshape(rows, cols)
