"""Continuous view of the fluid: density field, free surface, particles, walls, gravity."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw

from .palette import SPEED, WATER

__all__ = ["field_shape", "field_view", "field_colors"]

WALL_COLOR = (150, 152, 162)
OBSTACLE_COLOR = (96, 98, 108)
DOT_COLOR = (225, 245, 255)
ARROW_COLOR = (235, 235, 240)

# Density (in rest-density units) drawn as the deepest water colour; bulk fluid at rest (1.0)
# then sits in the middle-blue part of the ramp and compression shows as darker water.
_DEEP_DENSITY = 1.3


def field_shape(box, size_px):
    """(height, width) in pixels of the field view of a sim box.

    `box` is (width, height), or (x0, y0, x1, y1) / ((x0, y0), (x1, y1)) for a box not at the
    origin. `size_px` is either the longer side in pixels or an explicit (width, height).
    Callers that sample the density on the image grid use this so their grid matches exactly.
    """
    x0, y0, x1, y1 = _box_bounds(box)
    if np.ndim(size_px) == 1:
        w, h = (int(v) for v in size_px)
    else:
        bw, bh = x1 - x0, y1 - y0
        n = int(size_px)
        if bw >= bh:
            w, h = n, int(round(n * bh / bw))
        else:
            w, h = int(round(n * bw / bh)), n
    if w < 1 or h < 1:
        raise ValueError(f"image size must be at least 1x1 pixel, got {w}x{h}")
    return h, w


def _box_bounds(box):
    a = np.asarray(box, dtype=np.float64).reshape(-1)
    if a.shape == (2,):
        x0, y0, x1, y1 = 0.0, 0.0, a[0], a[1]
    elif a.shape == (4,):
        x0, y0, x1, y1 = a
    else:
        raise ValueError(f"box must be (W, H) or (x0, y0, x1, y1), got {box!r}")
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"box must have positive width and height, got {box!r}")
    return float(x0), float(y0), float(x1), float(y1)


def field_view(
    density,
    *,
    box,
    size_px,
    threshold=0.5,
    positions=None,
    speeds=None,
    dots=False,
    color_by_speed=False,
    obstacles=(),
    gravity=None,
    background=(8, 10, 16),
    walls=True,
    dot_radius_px=None,
    speed_max=None,
):
    """Render the fluid as an RGB image, uint8 (H, W, 3), H x W = field_shape(box, size_px).

    box: (width, height) in sim units, or (x0, y0, x1, y1).
    density: 2D array in rest-density units, row 0 = top of the picture, covering the whole box;
        bilinearly resampled when its shape differs from the picture's.
    threshold: density of the free surface, drawn anti-aliased over about one pixel.
    positions: (N, 2) particle positions in sim units, y-up; speeds: (N,) their speeds.
    dots: draw the particles as anti-aliased dots over the field.
    color_by_speed: colour the dots (or, without dots, the water) by speed instead of density;
        the scale runs from 0 to `speed_max` (default: the 99th percentile of `speeds`).
    obstacles: (x0, y0, x1, y1) rectangles in sim units, y-up.
    gravity: (gx, gy) sim vector, y-up; draws an arrow in the top-right corner pointing "down".
    walls: draw the box outline on the picture border.
    dot_radius_px: dot radius; default estimated from the fluid area per particle.
    """
    h, w = field_shape(box, size_px)
    bx0, by0, bx1, by1 = _box_bounds(box)
    bg = np.asarray(background, dtype=np.float32).reshape(3)

    rho = _resample_bilinear(np.asarray(density, dtype=np.float32), h, w)
    alpha = _surface_coverage(rho, float(threshold))

    pts = spd = None
    if positions is not None:
        pos = np.asarray(positions, dtype=np.float32).reshape(-1, 2)
        # Continuous pixel coordinates: x right, y down, pixel (i, j) spans [j, j+1) x [i, i+1).
        pts = np.empty_like(pos)
        pts[:, 0] = (pos[:, 0] - bx0) * (w / (bx1 - bx0))
        pts[:, 1] = (by1 - pos[:, 1]) * (h / (by1 - by0))
        if speeds is not None:
            spd = np.asarray(speeds, dtype=np.float32).reshape(-1)
            if spd.shape[0] != pts.shape[0]:
                raise ValueError(f"{spd.shape[0]} speeds for {pts.shape[0]} positions")
    if color_by_speed and spd is None:
        raise ValueError("color_by_speed needs positions and speeds")
    if dots and pts is None:
        raise ValueError("dots needs positions")

    vmax = None
    if spd is not None and color_by_speed:
        vmax = float(speed_max) if speed_max is not None else _robust_max(spd)

    if color_by_speed and not dots:
        table = SPEED
        t = _speed_field(pts, spd, h, w, alpha) / vmax
    else:
        table = WATER
        t = (rho - threshold) * (1.0 / (_DEEP_DENSITY - threshold))
    out = _blend_lookup(table, bg, t, alpha)

    if dots and len(pts):
        r = dot_radius_px if dot_radius_px is not None else _auto_dot_radius(alpha, len(pts))
        if color_by_speed:
            cov, tsum = _splat_discs(pts, float(r), h, w, spd / vmax)
        else:
            cov, tsum = _splat_discs(pts, float(r), h, w)
        # Blend only covered pixels: with 10^4 dots that is a small part of the picture.
        hit = np.flatnonzero(cov)
        flat = out.reshape(-1, 3)
        c = cov.reshape(-1)[hit]
        if color_by_speed:
            color = _lookup(SPEED, tsum.reshape(-1)[hit] / c).astype(np.float32)
        else:
            color = np.asarray(DOT_COLOR, dtype=np.float32)
        a = np.minimum(c, 1.0)[:, None]
        under = flat[hit].astype(np.float32)
        flat[hit] = (under + a * (color - under) + 0.5).astype(np.uint8)

    for rect in obstacles:
        _fill_rect(out, rect, (bx0, by0, bx1, by1), OBSTACLE_COLOR)
    if walls:
        t_px = max(1, int(round(min(h, w) / 256)))
        out[:t_px, :] = WALL_COLOR
        out[-t_px:, :] = WALL_COLOR
        out[:, :t_px] = WALL_COLOR
        out[:, -t_px:] = WALL_COLOR

    if gravity is not None:
        _draw_gravity_arrow(out, gravity)
    return out


def field_colors(*, color_by_speed=False, dots=False, background=(8, 10, 16)):
    """A swatch of the colours field_view draws with these settings, (N, 3) uint8, the common
    ones repeated (for fixed_palette): the water (or speed) ramp, its blends over the
    background at the surface, the walls, obstacles and dots, and the gravity arrow over its
    darkening disc."""
    bg = np.asarray(background, dtype=np.float32).reshape(3)
    tables = [SPEED, WATER] if color_by_speed or dots else [WATER]
    parts = []
    for table in tables:
        blend = _blend_table(table, bg).reshape(256, 256, 3)
        parts += [np.repeat(table, 24, axis=0), blend[:, ::8].reshape(-1, 3)]
    fixed = np.array([WALL_COLOR, OBSTACLE_COLOR, DOT_COLOR, ARROW_COLOR], np.float32)
    k = np.linspace(0.0, 1.0, 33, dtype=np.float32)[:, None, None]
    water = np.concatenate([t.astype(np.float32) for t in tables] + [fixed, bg[None]])
    dark = water[None] * (1.0 - 0.55 * k)  # under the arrow's disc
    arrow = dark + k * (np.asarray(ARROW_COLOR, np.float32) - dark)
    over_bg = bg + k * (fixed[None] - bg)  # anti-aliased walls, obstacles, dots
    parts += [np.repeat(fixed, 256, axis=0), np.repeat(bg[None], 2048, axis=0),
              dark.reshape(-1, 3), arrow.reshape(-1, 3), over_bg.reshape(-1, 3)]
    return np.clip(np.concatenate(parts) + 0.5, 0, 255).astype(np.uint8)


def _lookup(table, t):
    idx = np.clip(t * 255.0 + 0.5, 0.0, 255.0).astype(np.uint8)
    return table[idx]


def _blend_lookup(table, bg, t, alpha):
    """table colour at t blended over bg by alpha, as uint8 (H, W, 3).

    Both inputs are quantised to 8 bits and looked up in one 256x256 table of pre-blended
    colours (built once per colour table and background): one gather instead of several
    full-image float passes.
    """
    lut = _blend_table(table, bg)
    x = t * np.float32(255.0)
    x += np.float32(0.5)
    np.clip(x, 0.0, 255.0, out=x)
    index = x.astype(np.uint16)
    index <<= 8
    a = alpha * np.float32(255.0)
    a += np.float32(0.5)
    index |= a.astype(np.uint16)
    return np.take(lut, index, axis=0)


_BLEND_TABLES: dict = {}


def _blend_table(table, bg):
    """(65536, 3) uint8: entry t << 8 | a is table[t] blended over bg by a / 255."""
    key = (table.tobytes(), np.asarray(bg, np.float32).tobytes())
    lut = _BLEND_TABLES.get(key)
    if lut is None:
        a = np.linspace(0.0, 1.0, 256, dtype=np.float32)[None, :, None]
        lut = bg + a * (table.astype(np.float32)[:, None, :] - bg)
        lut = (lut + 0.5).astype(np.uint8).reshape(-1, 3)
        lut.setflags(write=False)
        if len(_BLEND_TABLES) > 16:
            _BLEND_TABLES.clear()
        _BLEND_TABLES[key] = lut
    return lut


def _resample_bilinear(grid, h, w):
    """Resample a cell-centred grid to (h, w) cells covering the same area."""
    if grid.ndim != 2:
        raise ValueError(f"density must be 2D, got shape {grid.shape}")
    if not np.isfinite(grid).all():
        grid = np.nan_to_num(grid)  # a copy: never write into the caller's array
    gh, gw = grid.shape
    if (gh, gw) == (h, w):
        return grid
    # Rows first, then columns: two 1D passes cost far less than gathering 4 corners per pixel.
    rows = _upsample_axis(grid, h, axis=0)
    return _upsample_axis(rows, w, axis=1)


def _upsample_axis(grid, n_out, axis):
    """Linear resampling of cell-centred values along axis 0 or 1 to n_out cells."""
    n_in = grid.shape[axis]
    if n_out == n_in:
        return grid

    def cut(a, b, step=1):
        return (slice(a, b, step), slice(None)) if axis == 0 else (slice(None), slice(a, b, step))

    if n_out % n_in == 0 and n_in > 1:
        # An integer factor f: output cell i * f + k sits at the same fraction between two
        # input cells for every i, so each phase k is two whole-array slices (no gathers).
        # The edge cells repeat (the same clamp as the gathers below).
        f = n_out // n_in
        padded = np.concatenate([grid[cut(0, 1)], grid, grid[cut(n_in - 1, n_in)]], axis=axis)
        shape = list(grid.shape)
        shape[axis] = n_out
        out = np.empty(shape, np.float32)
        for k in range(f):
            c = np.float32((k + 0.5) / f - 0.5)
            lo = int(np.floor(c))
            wk = np.float32(c - lo)
            dst = out[cut(k, None, f)]
            np.multiply(padded[cut(lo + 1, lo + 1 + n_in)], np.float32(1.0) - wk, out=dst)
            dst += padded[cut(lo + 2, lo + 2 + n_in)] * wk
        return out
    i0, i1, wt = _linear_taps(n_in, n_out)
    if axis == 0:
        return grid[i0] * (1.0 - wt)[:, None] + grid[i1] * wt[:, None]
    return grid[:, i0] * (1.0 - wt) + grid[:, i1] * wt


def _linear_taps(n_in, n_out):
    c = (np.arange(n_out, dtype=np.float32) + 0.5) * (n_in / n_out) - 0.5
    c = np.clip(c, 0.0, n_in - 1)
    i0 = np.floor(c).astype(np.intp)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, (c - i0).astype(np.float32)


def _surface_coverage(rho, threshold):
    """Fraction of each pixel inside the fluid, anti-aliasing the iso-line rho = threshold.

    (rho - threshold) / |grad rho| is the distance in pixels to the surface (first order), so the
    ramp is one pixel wide however steep or gentle the field is near the surface.
    """
    gx = _derivative(rho, axis=1)
    gy = _derivative(rho, axis=0)
    # In place throughout: fewer full-size temporaries is measurably faster at 512x512.
    gx *= gx
    gy *= gy
    gx += gy
    grad = np.sqrt(gx, out=gx)
    # The floor keeps flat plateaus (e.g. a constant field at the threshold) finite and crisp.
    np.maximum(grad, 1e-4, out=grad)
    d = np.subtract(rho, np.float32(threshold), out=gy)
    d /= grad
    d += 0.5
    return np.clip(d, 0.0, 1.0, out=d)


def _derivative(f, axis):
    """Central differences inside, one-sided at the edges, in units of field per pixel."""
    g = np.zeros_like(f)
    n = f.shape[axis]
    if n < 2:
        return g
    src = np.moveaxis(f, axis, 0)
    dst = np.moveaxis(g, axis, 0)
    np.subtract(src[2:], src[:-2], out=dst[1:-1])
    dst[1:-1] *= 0.5
    dst[0] = src[1] - src[0]
    dst[-1] = src[-1] - src[-2]
    return g


def _robust_max(values):
    # The 99th percentile, so one particle flung off a wall does not wash out the whole scale.
    if values.size == 0:
        return 1.0
    v = float(np.percentile(values, 99.0))
    return v if v > 0 else 1.0


def _auto_dot_radius(alpha, n):
    area = float(alpha.sum())
    if area < 1.0:
        area = alpha.size * 0.5
    spacing = np.sqrt(area / n)
    return float(np.clip(0.35 * spacing, 0.6, 8.0))


def _splat_discs(pts, r, h, w, values=None):
    """Sum of anti-aliased disc coverage per pixel (and of coverage * value, if given)."""
    reach = r + 0.5  # a pixel centre closer than r + 0.5 is at least partly covered
    k = int(np.floor(2.0 * reach)) + 1
    # Accumulate into a grid padded by k on every side so no stencil entry needs a bounds test;
    # particles outside the box are clamped into the padding and cropped away with it.
    ph, pw = h + 2 * k, w + 2 * k
    px = np.clip(pts[:, 0], -k * 0.5, w + k * 0.5) + k
    py = np.clip(pts[:, 1], -k * 0.5, h + k * 0.5) + k
    # Stencil-major (k, k, N) layout: numpy's inner loops then run over N, not over k = 2..4.
    offs = np.arange(k, dtype=np.int32)[:, None]
    # First pixel whose centre (j + 0.5) can be within `reach` of the particle.
    jx = np.ceil(px - (reach + 0.5)).astype(np.int32) + offs
    jy = np.ceil(py - (reach + 0.5)).astype(np.int32) + offs
    dx = jx + np.float32(0.5) - px
    dy = jy + np.float32(0.5) - py
    dist = np.sqrt(dy[:, None, :] ** 2 + dx[None, :, :] ** 2)
    cov = np.clip(np.float32(reach) - dist, 0.0, 1.0, out=dist).reshape(-1)
    flat = ((jy * pw)[:, None, :] + jx[None, :, :]).reshape(-1)
    total = np.bincount(flat, weights=cov, minlength=ph * pw).reshape(ph, pw)
    total = total[k:-k, k:-k].astype(np.float32)
    if values is None:
        return total, None
    vc = (cov.reshape(k * k, -1) * values.astype(np.float32)).reshape(-1)
    wsum = np.bincount(flat, weights=vc, minlength=ph * pw).reshape(ph, pw)
    return total, wsum[k:-k, k:-k].astype(np.float32)


def _speed_field(pts, spd, h, w, alpha):
    """Per-pixel particle speed, averaged over a few particle spacings.

    Binned on a grid about one particle spacing fine, smoothed there and upsampled: the result is
    smooth anyway, and the coarse grid makes it ~10x cheaper than smoothing at full resolution.
    """
    n = max(len(pts), 1)
    spacing = np.sqrt(max(float(alpha.sum()), 1.0) / n)
    gh = int(np.clip(round(h / spacing), 1, h))
    gw = int(np.clip(round(w / spacing), 1, w))
    jx = np.clip((pts[:, 0] * (gw / w)).astype(np.intp), 0, gw - 1)
    jy = np.clip((pts[:, 1] * (gh / h)).astype(np.intp), 0, gh - 1)
    flat = jy * gw + jx
    cnt = np.bincount(flat, minlength=gh * gw).reshape(gh, gw).astype(np.float32)
    tot = np.bincount(flat, weights=spd, minlength=gh * gw).reshape(gh, gw).astype(np.float32)
    # Two 3x3 box passes make a 5x5 tent: every pixel in the fluid sees a few particles.
    for _ in range(2):
        cnt = _box3(cnt)
        tot = _box3(tot)
    return _resample_bilinear(tot / np.maximum(cnt, 1e-6), h, w)


def _box3(a):
    p = np.pad(a, 1, mode="edge")
    a = p[:-2] + p[1:-1] + p[2:]
    return a[:, :-2] + a[:, 1:-1] + a[:, 2:]


def _fill_rect(img, rect, bounds, color):
    """Alpha-fill a sim-space rectangle with exact per-axis coverage at its edges."""
    h, w = img.shape[:2]
    bx0, by0, bx1, by1 = bounds
    sx, sy = w / (bx1 - bx0), h / (by1 - by0)
    x0, y0, x1, y1 = (float(v) for v in rect)
    x0, x1 = sorted(((x0 - bx0) * sx, (x1 - bx0) * sx))
    # y-up sim -> y-down picture
    y0, y1 = sorted(((by1 - y0) * sy, (by1 - y1) * sy))
    j0, j1 = max(int(np.floor(x0)), 0), min(int(np.ceil(x1)), w)
    i0, i1 = max(int(np.floor(y0)), 0), min(int(np.ceil(y1)), h)
    if j0 >= j1 or i0 >= i1:
        return
    jj = np.arange(j0, j1, dtype=np.float32)
    ii = np.arange(i0, i1, dtype=np.float32)
    cx = np.clip(np.minimum(jj + 1, x1) - np.maximum(jj, x0), 0.0, 1.0)
    cy = np.clip(np.minimum(ii + 1, y1) - np.maximum(ii, y0), 0.0, 1.0)
    a = (cy[:, None] * cx[None, :])[..., None]
    region = img[i0:i1, j0:j1].astype(np.float32)
    region += a * (np.asarray(color, dtype=np.float32) - region)
    img[i0:i1, j0:j1] = (region + 0.5).astype(np.uint8)


def _draw_gravity_arrow(out, gravity):
    """Arrow in the top-right corner pointing along gravity, drawn 4x supersampled for AA."""
    h, w = out.shape[:2]
    s = int(np.clip(round(min(h, w) * 0.09), 12, 96))
    margin = max(2, s // 6)
    if s + 2 * margin > min(h, w):
        return
    disc_a, arrow_a = _arrow_masks(s, float(gravity[0]), float(gravity[1]))
    y0, x0 = margin, w - margin - s
    patch = out[y0 : y0 + s, x0 : x0 + s].astype(np.float32)
    # A half-dark disc behind the arrow keeps it readable over bright water.
    patch *= 1.0 - 0.55 * disc_a[..., None]
    patch += arrow_a[..., None] * (np.asarray(ARROW_COLOR, dtype=np.float32) - patch)
    out[y0 : y0 + s, x0 : x0 + s] = np.clip(patch + 0.5, 0, 255).astype(np.uint8)


@lru_cache(maxsize=256)
def _arrow_masks(s, gx, gy):
    """(disc, arrow) coverage masks (s, s) for gravity (gx, gy), y-up. Kept: the runs of a
    batched sweep all show the same gravity in the same frame."""
    ss = 4
    n = s * ss
    disc = Image.new("L", (n, n), 0)
    ImageDraw.Draw(disc).ellipse((0, 0, n - 1, n - 1), fill=255)
    arrow = Image.new("L", (n, n), 0)
    d = ImageDraw.Draw(arrow)
    c = n / 2.0
    gy = -gy  # y-up sim -> y-down picture
    norm = np.hypot(gx, gy)
    if norm < 1e-12:
        # Zero gravity: a ring, so "no arrow" is visibly deliberate.
        rr = n * 0.18
        d.ellipse((c - rr, c - rr, c + rr, c + rr), outline=255, width=max(1, n // 14))
    else:
        ux, uy = gx / norm, gy / norm
        half = n * 0.34
        head = n * 0.22
        tip = (c + ux * half, c + uy * half)
        base = (c - ux * half, c - uy * half)
        neck = (tip[0] - ux * head, tip[1] - uy * head)
        d.line([base, neck], fill=255, width=max(1, n // 10))
        px, py = -uy, ux
        d.polygon(
            [
                tip,
                (neck[0] + px * head * 0.6, neck[1] + py * head * 0.6),
                (neck[0] - px * head * 0.6, neck[1] - py * head * 0.6),
            ],
            fill=255,
        )
    disc_a = np.asarray(disc.resize((s, s), Image.Resampling.BOX), dtype=np.float32) / 255.0
    arrow_a = np.asarray(arrow.resize((s, s), Image.Resampling.BOX), dtype=np.float32) / 255.0
    disc_a.setflags(write=False)
    arrow_a.setflags(write=False)
    return disc_a, arrow_a
