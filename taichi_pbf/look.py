"""What looks like water: squish, surface noise, splash and regime, measured from the particles,
and splash as the wearer sees it, measured on the LED view.

The seed post judges its fluid by three qualities that the solver's own diagnostics do not name:
a *squishy* fluid (the bottom of a column denser than the top), a *noisy surface* (surface
particles jittering and crowding), and too little *splash* (few separated particles thrown into
the air). `LookMeter` measures them frame by frame from the positions and velocities the run
loop has already read back (numpy only: no kernel launch, no Taichi), and summarises them per
run; `docs/metrics.md` gives every formula.

    meter = LookMeter.for_config(cfg)
    for each frame: row = meter.add(t, positions, velocities, gravity, lit=led_frame_lit_mask)
    meter.summary()   # {"squish": ..., "surface_noise": ..., "splash_rate": ..., "regime": ...}
    meter.bounds(frames_left)  # what the summary can still become (a tune's pruner)

This module imports neither the solver nor Taichi: the sweep spec checks metric names against
`SUMMARY` without them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .geometry import particle_count

# Numeric summary metrics, then the text one. Sweeps and tune may rank by the numbers and
# filter on the regime.
NUMERIC = ("squish", "area_ratio", "surface_noise", "surface_close", "splash_rate",
           "splash_count", "splash_height", "sloshing_s", "density_ratio", "detached_share",
           "led_splash")
TEXT = ("regime",)
SUMMARY = NUMERIC + TEXT
REGIMES = ("liquid", "spray", "clumped")
MAX_PARTICLES = 20_000  # above this a run skips the look metrics (they cost seconds a frame)
FRAME_KEYS = ("steady", "detached", "squish", "area_ratio", "surface_vrms", "surface_close",
              "density_ratio", "led_stray")
# What one frame's figure can be, for the summary means `bounds` brackets: (row key, least,
# greatest). Squish is a density ratio minus 1, so at least -1; the shares are in [0, 1].
MEAN_OF_FRAMES = {"squish": ("squish", -1.0, math.inf),
                  "area_ratio": ("area_ratio", 0.0, math.inf),
                  "surface_noise": ("surface_vrms", 0.0, math.inf),
                  "surface_close": ("surface_close", 0.0, 1.0)}


@dataclass(frozen=True)
class LookSettings:
    """The thresholds of the look metrics (docs/metrics.md); lengths as fractions of h."""

    settle_s: float = 0.5  # gravity constant this long -> a steady frame (squish, surface)
    warmup_s: float = 0.5  # splash and the regime are not counted before this time
    link: float = 1.0  # particles closer than link * h (at most 1) belong to one body
    small: int = 4  # bodies of at most this many particles are detached drops
    hold_frames: int = 3  # a drop counts as a splash once detached this many frames in a row
    close: float = 0.25  # surface pairs closer than close * h count as crowded
    surface_depth: float = 0.5  # surface particles: within this depth of their column's top
    column: float = 0.5  # lateral width of the columns that find the top
    moving: float = 0.05  # body RMS speed above moving * sqrt(|g| h): sloshing
    spray_below: float = 0.85  # regime: median density ratio below this is spray
    clumped_above: float = 1.15  # and above this, clumped
    spray_detached: float = 0.2  # or more than this share of particles detached: spray


DEFAULT = LookSettings()


# --- geometry --------------------------------------------------------------------------------


def pairs_within(pos: np.ndarray, radius: float, exact: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs closer than `radius`, each once (i < j, sorted by i then j, whatever the cell
    layout), by a cell list of cell size `radius`: index arrays i, j and distances r, measured
    on `exact` when given (positions that `pos` only shifts apart). O(N)."""
    pos = np.asarray(pos, np.float64)
    exact = pos if exact is None else np.asarray(exact, np.float64)
    n = len(pos)
    e = np.zeros(0, np.int64)
    if n < 2:
        return e, e, np.zeros(0)
    cell = np.floor((pos - pos.min(axis=0)) / radius).astype(np.int64)
    ny = int(cell[:, 1].max()) + 3
    key = (cell[:, 0] + 1) * ny + (cell[:, 1] + 1)
    order = np.argsort(key, kind="stable")
    # Counting sort's table: the particles of cell c are order[start[c]:start[c + 1]].
    ncell = (int(cell[:, 0].max()) + 3) * ny
    start = np.concatenate([[0], np.cumsum(np.bincount(key, minlength=ncell))])
    out_i, out_j, out_r = [], [], []
    # A thousand particles at a time: their candidates (about 90 each) stay in the cache.
    for s0 in range(0, n, 1024):
        idx = np.arange(s0, min(n, s0 + 1024))
        cand_i, cand_j = [], []
        for dx, dy in ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1)):  # half stencil: each pair once
            nk = key[idx] + dx * ny + dy
            lo = start[nk]
            cnt = start[nk + 1] - lo
            total = int(cnt.sum())
            if total == 0:
                continue
            ii = np.repeat(idx, cnt)
            first = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
            jj = order[first + np.arange(total)]
            if dx == 0 and dy == 0:
                keep = jj > ii
                ii, jj = ii[keep], jj[keep]
            cand_i.append(ii)
            cand_j.append(jj)
        if not cand_i:
            continue
        a, b = np.concatenate(cand_i), np.concatenate(cand_j)
        d = exact[a] - exact[b]
        r = np.sqrt((d * d).sum(axis=1))
        keep = r < radius
        out_i.append(a[keep])
        out_j.append(b[keep])
        out_r.append(r[keep])
    if not out_i:
        return e, e, np.zeros(0)
    a, b, r = np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_r)
    i, j = np.minimum(a, b), np.maximum(a, b)
    canon = np.argsort(i * n + j, kind="stable")  # sums over pairs add up in one order
    return i[canon], j[canon], r[canon]


def add_frames(meters, t: float, positions, velocities, gravities, lits=None) -> list[dict]:
    """`LookMeter.add` for several simulations' frames at once (the same rows, in one pass over
    all of them). `lits`: each simulation's lit LEDs ((H, W) bool), or None."""
    lits = [None] * len(meters) if lits is None else list(lits)
    rows: list = [None] * len(meters)
    measured = []
    for b, m in enumerate(meters):
        if m.n > MAX_PARTICLES:
            rows[b] = dict.fromkeys(FRAME_KEYS)
            m.rows.append(rows[b])
        else:
            measured.append(b)
    if measured:
        mine = [meters[b] for b in measured]
        clocks = [m._clock(t, gravities[b]) for m, b in zip(mine, measured, strict=True)]
        fr = _Frame(mine, [positions[b] for b in measured], [velocities[b] for b in measured],
                    clocks, [lits[b] for b in measured])
        for k, (m, b) in enumerate(zip(mine, measured, strict=True)):
            rows[b] = m._take(t, fr, k, clocks[k])
    return rows


def poly6(r, h):
    """The 2D poly6 kernel 4 / (pi h^8) (h^2 - r^2)^3 for r < h (h a number, or one per r)."""
    h = np.asarray(h, np.float64)
    q = np.maximum(h * h - np.asarray(r, np.float64) ** 2, 0.0)
    return 4.0 / (math.pi * h**8) * q**3


def densities(n: int, i, j, r, h, mass, kernel=None) -> np.ndarray:
    """SPH densities rho_k = sum_l m W(r_kl) (the particle itself included) from the pairs;
    h and mass numbers, or one per particle (a batch of simulations: a pair takes its i's).
    `kernel`: the pairs' W(r), when already computed."""
    h = np.broadcast_to(np.asarray(h, np.float64), (n,))
    mass = np.broadcast_to(np.asarray(mass, np.float64), (n,))
    w = mass[i] * (poly6(r, h[i]) if kernel is None else kernel)
    return mass * poly6(0.0, h) + np.bincount(i, w, minlength=n) + np.bincount(j, w, minlength=n)


def bodies(n: int, i, j) -> np.ndarray:
    """Connected components of the pair graph: a label per particle (the smallest index of its
    body), by min-label propagation with pointer jumping."""
    lab = np.arange(n)
    if len(i) == 0:
        return lab
    while True:
        m = np.minimum(lab[i], lab[j])
        new = lab.copy()
        np.minimum.at(new, i, m)
        np.minimum.at(new, j, m)
        while True:  # pointer jumping: every label points at its own root
            jumped = new[new]
            if np.array_equal(jumped, new):
                break
            new = jumped
        if np.array_equal(new, lab):
            return lab
        lab = new


def stray_leds(lit: np.ndarray) -> int:
    """Lit LEDs outside the largest lit blob of the matrix (`lit`: (H, W) bool; blobs: lit
    pixels touching by a side or a corner): what the wearer sees of a splash. A drop of one or
    two particles often lights no LED at all, so this counts what is visible, not what flies."""
    return int(stray_leds_batch([lit])[0])


def stray_leds_batch(lits) -> np.ndarray:
    """`stray_leds` of several matrices at once: stacked one above the other with an unlit row
    between (so no blob crosses from one to the next), the links between lit neighbours
    labelled as `bodies`."""
    grids = [np.asarray(x, bool) for x in lits]
    heights = np.array([g.shape[0] + 1 for g in grids])
    img = np.zeros((int(heights.sum()), max(g.shape[1] for g in grids)), bool)
    tops = np.concatenate([[0], np.cumsum(heights)])
    for g, y in zip(grids, tops[:-1], strict=True):
        img[y:y + g.shape[0], :g.shape[1]] = g
    ys, _ = np.nonzero(img)
    owner = np.searchsorted(tops, ys, side="right") - 1
    idx = np.full(img.shape, -1, np.int64)
    idx[img] = np.arange(len(ys))
    a, b = [], []
    for here, there in ((np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :]),
                        (np.s_[:-1, :-1], np.s_[1:, 1:]), (np.s_[:-1, 1:], np.s_[1:, :-1])):
        both = img[here] & img[there]
        a.append(idx[here][both])
        b.append(idx[there][both])
    lab = bodies(len(ys), np.concatenate(a), np.concatenate(b))
    largest = np.zeros(len(grids), np.int64)
    np.maximum.at(largest, owner, np.bincount(lab, minlength=len(ys)))
    return np.bincount(owner, minlength=len(grids)) - largest


# --- one frame of several simulations ------------------------------------------------------


class _Particles:
    """One frame of several simulations as one set of arrays: their particles concatenated
    (`owner`: the simulation of each; `offs`: where each one starts), the pairs closer than
    each one's h (one cell list, the simulations shifted apart, i < j, in a canonical order),
    the SPH densities `rho` and the bodies `lab` (particle indices into the concatenation).
    Every figure is the simulation's own: the pairs never cross, and every sum over pairs
    adds them in the same order whatever else is in the batch."""

    def __init__(self, positions, hs, masses, links, widths):
        counts = np.array([len(p) for p in positions], np.int64)
        self.counts, self.offs = counts, np.concatenate([[0], np.cumsum(counts)])
        n = int(self.offs[-1])
        self.owner = owner = np.repeat(np.arange(len(positions)), counts)
        self.x = x = np.concatenate(positions).reshape(n, 2)
        hmax = max(hs)
        if len(positions) > 1:
            shift = np.concatenate([[0.0], np.cumsum([w + 3 * hmax for w in widths])])[:-1]
            shifted = x + np.repeat(shift, counts)[:, None] * np.array([1.0, 0.0])
        else:
            shifted = x
        i, j, r = pairs_within(shifted, hmax, exact=x)
        self.h = h = np.array(hs, np.float64)
        sim = owner[i]
        keep = r < h[sim]
        self.i, self.j, self.r, self.sim = i[keep], j[keep], r[keep], sim[keep]
        self.w = poly6(self.r, h[self.sim])
        self.rho = densities(n, self.i, self.j, self.r, h[owner],
                             np.array(masses, np.float64)[owner], kernel=self.w)
        linked = self.r < np.array(links, np.float64)[self.sim] * h[self.sim]
        self.lab = bodies(n, self.i[linked], self.j[linked])


@dataclass(frozen=True)
class _Clock:
    """A meter's view of the frame's time: since when gravity holds, which way is down."""

    dt: float  # simulated time since the meter's previous frame
    steady: bool
    gmag: float
    down: tuple


class _Frame:
    """The look figures of one frame of several meters' simulations, computed over all of them
    at once (numpy's cost is per call: a tune's trials x realisations share every call)."""

    def __init__(self, meters, positions, velocities, clocks, lits):
        self.meters = meters
        b = len(meters)
        st = [m.settings for m in meters]
        p = _Particles([np.asarray(x, np.float64) for x in positions], [m.h for m in meters],
                       [m.mass for m in meters], [s.link for s in st],
                       [m.box[0] for m in meters])
        self.p, owner, first, counts = p, p.owner, p.offs[:-1], p.counts
        n = len(owner)
        vel = np.concatenate([np.asarray(v, np.float64) for v in velocities]).reshape(n, 2)
        self.ratio = p.rho / np.array([m.rest_density for m in meters], np.float64)[owner]
        sizes = np.bincount(p.lab, minlength=n)
        biggest = np.maximum.reduceat(sizes, first)
        # The main body: the largest, the one of the smallest label among equals.
        main_label = np.minimum.reduceat(np.where(sizes == biggest[owner], np.arange(n), n),
                                         first)
        self.main = main = p.lab == main_label[owner]
        small = np.array([s.small for s in st])
        self.detached = ~main & (sizes[p.lab] <= small[owner])
        down = np.array([c.down for c in clocks], np.float64)[owner]
        x = p.x
        self.z = z = -(x[:, 0] * down[:, 0] + x[:, 1] * down[:, 1])  # height against gravity
        self.lat = x[:, 1] * down[:, 0] - x[:, 0] * down[:, 1]  # across: down turned by +90°
        z_top = np.maximum.reduceat(np.where(main, z, -np.inf), first)
        self.above = np.maximum(z - z_top[owner], 0.0)
        n_main = np.bincount(owner, main, minlength=b)
        mean_v = np.stack([np.bincount(owner, vel[:, a] * main, minlength=b) for a in (0, 1)],
                          axis=1) / n_main[:, None]
        d = vel - mean_v[owner]
        self.body_rms = np.sqrt(np.bincount(owner, (d * d).sum(axis=1) * main, minlength=b)
                                / n_main)
        srt = self.ratio[np.lexsort((self.ratio, owner))]
        self.median = 0.5 * (srt[first + (counts - 1) // 2] + srt[first + counts // 2])
        self.n_detached = np.bincount(owner[self.detached], minlength=b)
        self.detached_share = self.n_detached / counts
        given = [k for k, lit in enumerate(lits) if lit is not None]
        self.stray = [None] * b
        if given:
            for k, s in zip(given, stray_leds_batch([lits[k] for k in given]), strict=True):
                self.stray[k] = int(s)
        self.steady_rows = (self._steady(vel) if any(c.steady for c in clocks)
                            else [{}] * b)

    def slice(self, k: int) -> slice:
        return slice(int(self.p.offs[k]), int(self.p.offs[k + 1]))

    def _steady(self, vel) -> list[dict]:
        """Squish, area, surface noise and crowding of every simulation (used where steady)."""
        p, meters, main, z, lat = self.p, self.meters, self.main, self.z, self.lat
        owner, b, h = p.owner, len(meters), p.h
        st = [m.settings for m in meters]
        hh = h[owner]
        width = (np.array([s.column for s in st]) * h)[owner]
        bottom, top = _extents(lat, z, width, main, owner, b)
        left, right = _extents(z, lat, width, main, owner, b)
        depth = top - z
        surface = main & (depth <= (np.array([s.surface_depth for s in st]) * h)[owner])
        # Squish: the deepest third of the interior (at least h from every edge of the body
        # and from the walls, so every particle has its whole kernel support) against the
        # shallowest third.
        box = np.array([m.box for m in meters], np.float64)[owner]
        x = p.x
        off_wall = ((x[:, 0] >= hh) & (x[:, 0] <= box[:, 0] - hh) & (x[:, 1] >= hh)
                    & (x[:, 1] <= box[:, 1] - hh))
        inner = (main & off_wall & (top - z >= hh) & (z - bottom >= hh) & (lat - left >= hh)
                 & (right - lat >= hh))
        sel = np.flatnonzero(inner)
        sel = sel[np.lexsort((depth[sel], owner[sel]))]  # by simulation, then depth (stable)
        so = owner[sel]
        count = np.bincount(so, minlength=b)
        rank = np.arange(len(sel)) - (np.cumsum(count) - count)[so]
        third = count // 3
        rs = self.ratio[sel]
        with np.errstate(divide="ignore", invalid="ignore"):
            shallow = np.bincount(so, rs * (rank < third[so]), minlength=b) / third
            deep = np.bincount(so, rs * (rank >= (count - third)[so]), minlength=b) / third
            squish = deep / shallow - 1.0
        area = _field_areas(p, meters)
        rest_area = np.array([m.n * m.mass / m.rest_density for m in meters])
        # Surface noise: each surface particle's velocity against its neighbours' mean.
        w = p.w
        n = len(owner)
        wsum = np.bincount(p.i, w, minlength=n) + np.bincount(p.j, w, minlength=n)
        vsum = np.stack([np.bincount(p.i, w * vel[p.j, a], minlength=n)
                         + np.bincount(p.j, w * vel[p.i, a], minlength=n) for a in (0, 1)],
                        axis=1)
        has = wsum > 0
        mean = np.where(has[:, None], vsum / np.where(has, wsum, 1.0)[:, None], vel)
        d = vel - mean
        n_surface = np.bincount(owner, surface, minlength=b)
        jitter2 = np.bincount(owner, (d * d).sum(axis=1) * surface, minlength=b)
        both = surface[p.i] & surface[p.j]
        n_both = np.bincount(p.sim, both, minlength=b)
        close = np.array([s.close for s in st]) * h
        n_close = np.bincount(p.sim, both & (p.r < close[p.sim]), minlength=b)
        rows = []
        for k in range(b):
            row = {"area_ratio": round(float(area[k] / rest_area[k]), 6)}
            if count[k] >= 6:
                row["squish"] = round(float(squish[k]), 6)
            if n_surface[k] >= 2:
                row["surface_vrms"] = round(float(math.sqrt(jitter2[k] / n_surface[k])), 6)
                if n_both[k]:
                    row["surface_close"] = round(float(n_close[k] / n_both[k]), 6)
            rows.append(row)
        return rows


def _extents(key, value, width, mask, owner, b: int):
    """For each particle of `mask`, the least and greatest `value` among the particles of
    `mask` of its simulation in its bin of `key` (bins of `width`): the bottom and top of its
    column, or the ends of its row (NaN outside `mask`)."""
    sel = np.flatnonzero(mask)
    o = owner[sel]
    bins = np.floor(key[sel] / width[sel]).astype(np.int64)
    least = np.full(b, np.iinfo(np.int64).max)
    np.minimum.at(least, o, bins)
    bins -= least[o]
    span = np.zeros(b, np.int64)
    np.maximum.at(span, o, bins + 1)
    bins += (np.cumsum(span) - span)[o]
    hi = np.full(int(span.sum()), -np.inf)
    lo = np.full(int(span.sum()), np.inf)
    np.maximum.at(hi, bins, value[sel])
    np.minimum.at(lo, bins, value[sel])
    out_lo, out_hi = np.full(len(key), np.nan), np.full(len(key), np.nan)
    out_lo[sel], out_hi[sel] = lo[bins], hi[bins]
    return out_lo, out_hi


# The grid cells a particle's kernel can reach, as (column, row) offsets from its own cell: the
# pitch is h / 4, and a cell's centre, at offset o, lies at least |o| - 1/2 pitches from any
# point of the particle's cell, so only offsets within 4 pitches by that measure can get a
# weight (61 of the 9 x 9 around it).
_REACH = np.array([(ox, oy) for ox in range(-4, 5) for oy in range(-4, 5)
                   if max(abs(ox) - 0.5, 0) ** 2 + max(abs(oy) - 0.5, 0) ** 2 < 16])


def _field_areas(p: _Particles, meters, threshold: float = 0.5) -> np.ndarray:
    """Per simulation, the area of its box where the SPH density field sum_k m W(|x - x_k|)
    reaches threshold * rest density, on a grid of pitch h / 4. The walls mirror the particles
    within h of them (fluid resting on a wall fills the box up to the wall, as fluid beyond it
    would)."""
    h = p.h
    pitch = h / 4
    box = np.array([m.box for m in meters], np.float64)
    x, owner = p.x, p.owner
    ghosts, owners = [x], [owner]
    for axis, wall in ((0, np.zeros(len(meters))), (0, box[:, 0]), (1, np.zeros(len(meters))),
                       (1, box[:, 1])):
        near = np.abs(x[:, axis] - wall[owner]) < h[owner]
        g = x[near].copy()
        g[:, axis] = 2 * wall[owner[near]] - g[:, axis]
        ghosts.append(g)
        owners.append(owner[near])
    x, owner = np.concatenate(ghosts), np.concatenate(owners)
    nx = np.maximum(1, np.ceil(box[:, 0] / pitch)).astype(np.int64)
    ny = np.maximum(1, np.ceil(box[:, 1] / pitch)).astype(np.int64)
    cells = nx * ny
    start = np.concatenate([[0], np.cumsum(cells)])
    # m 4 / (pi h^8) (h^2 - r^2)^3, with h^2 - r^2 = pitch^2 q below
    scale = np.array([m.mass for m in meters], np.float64) * 4.0 / (math.pi * h**8) * pitch**6
    grid = np.zeros(int(start[-1]))
    # Whole simulations at a time, about _CHUNK points (the temporaries stay in the cache):
    # each simulation's cells get its points in the same order, whatever else is in its chunk.
    per_sim = np.bincount(owner, minlength=len(meters))
    cut = np.searchsorted(np.cumsum(per_sim), np.arange(_CHUNK, per_sim.sum(), _CHUNK))
    bounds = np.unique(np.concatenate([[0], cut + 1, [len(meters)]]).clip(0, len(meters)))
    for b0, b1 in zip(bounds[:-1], bounds[1:], strict=True):
        mine = (owner >= b0) & (owner < b1) if len(bounds) > 2 else slice(None)
        xo, oo = x[mine], owner[mine]
        # In units of the pitch, so that the kernel's radius is 4 and the offsets add as ints.
        u = xo / pitch[oo][:, None]
        base = np.floor(u)
        cx = base[:, 0].astype(np.int64)[:, None] + _REACH[:, 0]  # (points, 61)
        cy = base[:, 1].astype(np.int64)[:, None] + _REACH[:, 1]
        dx = (base[:, 0] + 0.5 - u[:, 0])[:, None] + _REACH[:, 0]
        dy = (base[:, 1] + 0.5 - u[:, 1])[:, None] + _REACH[:, 1]
        q = np.maximum(16.0 - dx * dx - dy * dy, 0.0)
        wgt = scale[oo][:, None] * (q * q * q)
        nyo = ny[oo][:, None]
        ok = (cx >= 0) & (cx < nx[oo][:, None]) & (cy >= 0) & (cy < nyo)
        lo, hi = int(start[b0]), int(start[b1])
        cell = np.where(ok, (start[oo] - lo)[:, None] + cx * nyo + cy, hi - lo)
        grid[lo:hi] = np.bincount(cell.ravel(), wgt.ravel(), minlength=hi - lo + 1)[:hi - lo]
    rest = np.array([m.rest_density for m in meters], np.float64)
    cell_owner = np.repeat(np.arange(len(meters)), cells)
    filled = np.bincount(cell_owner, grid >= threshold * rest[cell_owner], minlength=len(meters))
    return filled * pitch * pitch


_CHUNK = 512


# --- the meter -------------------------------------------------------------------------------


@dataclass
class _Episode:
    start: float
    peak: float = 0.0
    counted: bool = False


@dataclass
class LookMeter:
    """Per-frame look metrics of one simulation, and their run summary."""

    n: int
    h: float
    mass: float
    rest_density: float
    box: tuple
    settings: LookSettings = DEFAULT
    rows: list = field(default_factory=list)

    def __post_init__(self):
        self._g_last = None  # gravity of the previous frame
        self._g_since = 0.0  # time since when gravity has been what it is
        self._prev_t = None
        self._streak = np.zeros(self.n, np.int64)
        self._episodes: dict[int, _Episode] = {}
        self._events: list[_Episode] = []
        self._sloshing = 0.0
        self._post = []  # (density_ratio, detached share) of frames after warm-up
        self._led_frames = 0  # frames with the LED view given
        self._led_stray_s = 0.0  # stray lit LEDs x seconds, over the sloshing frames

    @classmethod
    def for_config(cls, cfg, n: int | None = None, settings: LookSettings = DEFAULT):
        s = cfg.sim
        return cls(n=particle_count(cfg) if n is None else n, h=s.h, mass=s.mass,
                   rest_density=s.rest_density, box=tuple(s.box), settings=settings)

    # -- one frame --------------------------------------------------------------------------

    def add(self, t: float, positions, velocities, gravity, lit=None) -> dict:
        """Measure one frame; returns its row (FRAME_KEYS; None where not measured).
        `lit`: the frame's lit LEDs ((H, W) bool, the LED view), for led_splash."""
        return add_frames([self], t, [positions], [velocities], [gravity], [lit])[0]

    def _clock(self, t: float, gravity) -> _Clock:
        gx, gy = (float(v) for v in np.asarray(gravity, np.float64).reshape(2))
        dt = 0.0 if self._prev_t is None else t - self._prev_t
        self._prev_t = t
        last = self._g_last
        if last is None or max(abs(gx - last[0]), abs(gy - last[1])) > (
                1e-9 + 1e-6 * max(abs(gx), abs(gy))):
            self._g_since = t
        self._g_last = (gx, gy)
        gmag = math.hypot(gx, gy)
        steady = t - self._g_since >= self.settings.settle_s - 1e-9 and gmag > 1e-9
        down = (gx / gmag, gy / gmag) if gmag > 1e-9 else (0.0, -1.0)
        return _Clock(dt=dt, steady=steady, gmag=gmag, down=down)

    def _take(self, t: float, fr: _Frame, k: int, clock: _Clock) -> dict:
        """This meter's row of frame `fr` (its simulation k), and what the summary keeps."""
        st = self.settings
        part = fr.slice(k)
        detached, above = fr.detached[part], fr.above[part]
        # Splash: drops detached for hold_frames frames in a row, once per episode.
        self._streak = np.where(detached, self._streak + 1, 0)
        for d in np.flatnonzero(detached).tolist():
            ep = self._episodes.get(d)
            if ep is None:
                ep = self._episodes[d] = _Episode(start=t)
            ep.peak = max(ep.peak, float(above[d]))
            if not ep.counted and self._streak[d] >= st.hold_frames:
                ep.counted = True
        for d in [d for d in self._episodes if not detached[d]]:
            self._close(self._episodes.pop(d))

        median, stray = float(fr.median[k]), fr.stray[k]
        if stray is not None:
            self._led_frames += 1
        if t >= st.warmup_s - 1e-9:
            moving = fr.body_rms[k] > st.moving * math.sqrt(max(clock.gmag, 1e-12) * self.h)
            if not clock.steady or moving:
                self._sloshing += clock.dt
                if stray is not None:  # the LED view's splash, over the same seconds
                    self._led_stray_s += stray * clock.dt
            self._post.append((median, float(fr.detached_share[k])))
        row = {"steady": bool(clock.steady), "detached": int(fr.n_detached[k]), "squish": None,
               "area_ratio": None, "surface_vrms": None, "surface_close": None,
               "density_ratio": round(median, 6), "led_stray": stray}
        if clock.steady:
            row.update(fr.steady_rows[k])
        self.rows.append(row)
        return row

    def _close(self, ep: _Episode) -> None:
        if ep.counted and ep.start >= self.settings.warmup_s - 1e-9:
            self._events.append(ep)


    # -- the run ----------------------------------------------------------------------------

    def summary(self) -> dict:
        """The run's look summary (SUMMARY keys; None where nothing was measured)."""
        if self.n > MAX_PARTICLES:
            return dict.fromkeys(SUMMARY)
        for k in list(self._episodes):  # drops still in the air at the end
            self._close(self._episodes.pop(k))

        def mean_of(key):
            vals = [r[key] for r in self.rows if r[key] is not None]
            return float(np.mean(vals)) if vals else None

        events = self._events
        post = np.array(self._post) if self._post else np.zeros((0, 2))
        density = float(post[:, 0].mean()) if len(post) else None
        share = float(post[:, 1].mean()) if len(post) else None
        out = {
            "squish": mean_of("squish"),
            "area_ratio": mean_of("area_ratio"),
            "surface_noise": mean_of("surface_vrms"),
            "surface_close": mean_of("surface_close"),
            "splash_rate": (len(events) / self._sloshing) if self._sloshing > 0 else 0.0,
            "splash_count": len(events),
            "splash_height": float(np.mean([e.peak for e in events])) if events else 0.0,
            "sloshing_s": self._sloshing,
            "density_ratio": density,
            "detached_share": share,
            "led_splash": (None if not self._led_frames else
                           self._led_stray_s / self._sloshing if self._sloshing > 0 else 0.0),
        }
        out["regime"] = regime_of(density, share, self.settings)
        return out

    def bounds(self, frames_left: int, metrics=None) -> dict:
        """What the run's summary can still become when at most `frames_left` more frames are
        measured, whatever they hold: metric -> (least, greatest) for the means of frames
        (MEAN_OF_FRAMES), density_ratio and detached_share (`metrics`: only these). A metric
        absent has no figure yet and may get any (or none). Exact, not a guess: a tune's
        pruner stops a trial only when a constraint cannot hold (docs/tune.md)."""
        out = {}
        if self.n > MAX_PARTICLES:
            return out
        for metric, (key, least, most) in MEAN_OF_FRAMES.items():
            if metrics is not None and metric not in metrics:
                continue
            vals = [r[key] for r in self.rows if r[key] is not None]
            b = _mean_bounds(sum(vals), len(vals), frames_left, least, most)
            if b is not None:
                out[metric] = b
        post = np.array(self._post) if self._post else np.zeros((0, 2))
        for col, metric, least, most in ((0, "density_ratio", 0.0, math.inf),
                                         (1, "detached_share", 0.0, 1.0)):
            b = _mean_bounds(float(post[:, col].sum()), len(post), frames_left, least, most)
            if b is not None:
                out[metric] = b
        return out


def _mean_bounds(total: float, n: int, left: int, least: float, most: float):
    """The least and greatest mean of n values summing to `total` and m more in [least, most],
    over every m in 0..left (the mean moves monotonically with m: the ends bound it); None
    when no value can come."""
    ends = [total / n] if n else []
    if left > 0:
        for v in (least, most):
            ends.append(v if not n or math.isinf(v) else (total + left * v) / (n + left))
    return (min(ends), max(ends)) if ends else None


def surely_not(regime: str, bounds: dict, settings: LookSettings = DEFAULT) -> bool:
    """True when the run's regime cannot end as `regime`, by `LookMeter.bounds`. Decided for
    liquid only (spray by the detached share, clumped by the density), the regime a tune
    requires; False (not decided) otherwise."""
    if regime != "liquid":
        return False
    share, density = bounds.get("detached_share"), bounds.get("density_ratio")
    return bool((share is not None and share[0] > settings.spray_detached)
                or (density is not None and density[0] > settings.clumped_above))


def regime_of(density_ratio: float | None, detached_share: float | None,
              settings: LookSettings = DEFAULT) -> str | None:
    """liquid, spray (median density well below rest, or many drops) or clumped (well above)."""
    if density_ratio is None:
        return None
    if density_ratio > settings.clumped_above:
        return "clumped"
    if density_ratio < settings.spray_below or (detached_share or 0.0) > settings.spray_detached:
        return "spray"
    return "liquid"
