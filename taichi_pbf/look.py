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
    out_i, out_j = [], []
    idx = np.arange(n)
    for dx, dy in ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1)):  # half stencil: each pair once
        nk = key + dx * ny + dy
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
        out_i.append(ii)
        out_j.append(jj)
    if not out_i:
        return e, e, np.zeros(0)
    a, b = np.concatenate(out_i), np.concatenate(out_j)
    i, j = np.minimum(a, b), np.maximum(a, b)
    d = exact[i] - exact[j]
    r = np.sqrt((d * d).sum(axis=1))
    keep = r < radius
    i, j, r = i[keep], j[keep], r[keep]
    canon = np.argsort(i * n + j, kind="stable")  # sums over pairs add up in one order
    return i[canon], j[canon], r[canon]


def geometry(pos: np.ndarray, h: float, mass: float, link: float):
    """(i, j, r, rho, labels) of one simulation: pairs within h, densities, bodies."""
    return _geometry([np.asarray(pos, np.float64)], [h], [mass], [link], [8.0])[0]


def geometry_batch(meters, positions) -> list[tuple]:
    """`geometry` of several simulations at once (one cell list over all of them, shifted
    apart), with exactly the numbers each gets alone (`geometry` is this with one)."""
    return _geometry([np.asarray(p, np.float64) for p in positions], [m.h for m in meters],
                     [m.mass for m in meters], [m.settings.link for m in meters],
                     [m.box[0] for m in meters])


def _geometry(pos, hs, masses, links, widths):
    counts = np.array([len(p) for p in pos])
    offs = np.concatenate([[0], np.cumsum(counts)])
    n = int(offs[-1])
    hmax = max(hs)
    exact = np.concatenate(pos)
    if len(pos) > 1:
        shift = np.concatenate([[0.0], np.cumsum([w + 3 * hmax for w in widths])])[:-1]
        shifted = exact + np.repeat(shift, counts)[:, None] * np.array([1.0, 0.0])
    else:
        shifted = exact
    i, j, r = pairs_within(shifted, hmax, exact=exact)
    owner = np.repeat(np.arange(len(pos)), counts)
    sim = owner[i]
    h = np.array(hs, np.float64)
    keep = r < h[sim]
    i, j, r, sim = i[keep], j[keep], r[keep], sim[keep]
    h2 = np.array([x * x for x in hs])
    coef = np.array([4.0 / (math.pi * x**8) for x in hs])
    mass = np.array(masses, np.float64)
    q = np.maximum(h2[sim] - r * r, 0.0)
    w = mass[sim] * (coef[sim] * (q * q * q))
    own = np.array([m * (4.0 / (math.pi * x**8)) * (x * x) ** 3 for m, x in zip(masses, hs,
                                                                                strict=True)])
    rho = own[owner] + np.bincount(i, w, minlength=n) + np.bincount(j, w, minlength=n)
    linked = r < np.array(links)[sim] * h[sim]
    lab = bodies(n, i[linked], j[linked])
    bounds = np.searchsorted(sim, np.arange(len(pos) + 1))  # pairs are sorted by i
    out = []
    for b in range(len(pos)):
        lo, hi, o = bounds[b], bounds[b + 1], offs[b]
        out.append((i[lo:hi] - o, j[lo:hi] - o, r[lo:hi], rho[o:offs[b + 1]],
                    lab[o:offs[b + 1]] - o))
    return out


def add_frames(meters, t: float, positions, velocities, gravities, lits=None) -> list[dict]:
    """`LookMeter.add` for several simulations' frames at once (the same rows). `lits`: each
    simulation's lit LEDs ((H, W) bool), or None."""
    lits = [None] * len(meters) if lits is None else lits
    if any(m.n > MAX_PARTICLES for m in meters):
        return [m.add(t, p, v, g, lit=x) for m, p, v, g, x in
                zip(meters, positions, velocities, gravities, lits, strict=True)]
    geo = geometry_batch(meters, positions)
    return [m.add(t, p, v, g, found=x, lit=lt) for m, p, v, g, x, lt in
            zip(meters, positions, velocities, gravities, geo, lits, strict=True)]


def poly6(r, h: float):
    """The 2D poly6 kernel 4 / (pi h^8) (h^2 - r^2)^3 for r < h."""
    q = np.maximum(h * h - np.asarray(r, np.float64) ** 2, 0.0)
    return 4.0 / (math.pi * h**8) * q**3


def densities(n: int, i, j, r, h: float, mass: float) -> np.ndarray:
    """SPH densities rho_k = sum_l m W(r_kl) (the particle itself included) from the pairs."""
    w = mass * poly6(r, h)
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
    two particles often lights no LED at all, so this counts what is visible, not what flies.
    A flood fill in Python: a matrix has a few dozen lit pixels, where numpy's per-call cost
    would be most of the time."""
    ys, xs = np.nonzero(np.asarray(lit, bool))
    if len(ys) < 2:
        return 0
    todo = set(zip(ys.tolist(), xs.tolist(), strict=True))
    largest = 0
    while todo:
        stack, size = [todo.pop()], 0
        while stack:
            y, x = stack.pop()
            size += 1
            for p in ((y - 1, x - 1), (y - 1, x), (y - 1, x + 1), (y, x - 1), (y, x + 1),
                      (y + 1, x - 1), (y + 1, x), (y + 1, x + 1)):
                if p in todo:
                    todo.remove(p)
                    stack.append(p)
        largest = max(largest, size)
    return len(ys) - largest


def field_area(pos: np.ndarray, h: float, mass: float, rest_density: float,
               box, threshold: float = 0.5) -> float:
    """Area of the box where the SPH density field sum_k m W(|x - x_k|) reaches threshold *
    rest density, on a grid of pitch h / 4. The walls mirror the particles within h of them
    (fluid resting on a wall fills the box up to the wall, as fluid beyond it would)."""
    pitch = h / 4
    w, hh = float(box[0]), float(box[1])
    pos = np.asarray(pos, np.float64)
    ghosts = [pos]
    for axis, wall in ((0, 0.0), (0, w), (1, 0.0), (1, hh)):
        near = np.abs(pos[:, axis] - wall) < h
        g = pos[near].copy()
        g[:, axis] = 2 * wall - g[:, axis]
        ghosts.append(g)
    pos = np.concatenate(ghosts)
    nx, ny = max(1, int(math.ceil(w / pitch))), max(1, int(math.ceil(hh / pitch)))
    grid = np.zeros((nx, ny))
    reach = int(math.ceil(h / pitch))
    offs = np.arange(-reach, reach + 1)
    ox, oy = np.meshgrid(offs, offs, indexing="ij")
    ox, oy = ox.ravel(), oy.ravel()
    base = np.floor(pos / pitch).astype(np.int64)
    cx = base[:, 0:1] + ox[None, :]
    cy = base[:, 1:2] + oy[None, :]
    ok = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
    px = (cx + 0.5) * pitch - pos[:, 0:1]
    py = (cy + 0.5) * pitch - pos[:, 1:2]
    wgt = mass * poly6(np.sqrt(px * px + py * py), h)
    grid += np.bincount((cx[ok] * ny + cy[ok]), wgt[ok], minlength=nx * ny).reshape(nx, ny)
    return float((grid >= threshold * rest_density).sum()) * pitch * pitch


def extents(key: np.ndarray, value: np.ndarray, width: float):
    """For each particle, the least and greatest `value` among the particles in its bin of
    `key` (bins of `width`): the bottom and top of its column, or the ends of its row."""
    b = np.floor(key / width).astype(np.int64)
    b -= b.min()
    hi = np.full(int(b.max()) + 1, -np.inf)
    lo = np.full(int(b.max()) + 1, np.inf)
    np.maximum.at(hi, b, value)
    np.minimum.at(lo, b, value)
    return lo[b], hi[b]


def local_fluctuation(vel: np.ndarray, n: int, i, j, r, h: float) -> np.ndarray:
    """|v_k - mean of its neighbours' velocities| (poly6-weighted, itself left out): the part
    of a particle's motion its neighbourhood does not share (jitter, not a wave)."""
    w = poly6(r, h)
    wsum = np.bincount(i, w, minlength=n) + np.bincount(j, w, minlength=n)
    vsum = np.stack([np.bincount(i, w * vel[j, a], minlength=n)
                     + np.bincount(j, w * vel[i, a], minlength=n) for a in (0, 1)], axis=1)
    has = wsum > 0
    mean = np.where(has[:, None], vsum / np.where(has, wsum, 1.0)[:, None], vel)
    d = vel - mean
    return np.sqrt((d * d).sum(axis=1))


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

    def add(self, t: float, positions, velocities, gravity, found=None, lit=None) -> dict:
        """Measure one frame; returns its row (FRAME_KEYS; None where not measured).
        `found`: this frame's (i, j, r, rho, labels) when already found (geometry_batch).
        `lit`: the frame's lit LEDs ((H, W) bool, the LED view), for led_splash."""
        st, h = self.settings, self.h
        if self.n > MAX_PARTICLES:
            row = dict.fromkeys(FRAME_KEYS)
            self.rows.append(row)
            return row
        pos = np.asarray(positions, np.float64)
        vel = np.asarray(velocities, np.float64)
        g = np.asarray(gravity, np.float64).reshape(2)
        dt_frame = 0.0 if self._prev_t is None else t - self._prev_t
        self._prev_t = t
        if self._g_last is None or np.abs(g - self._g_last).max() > 1e-9 + 1e-6 * np.abs(g).max():
            self._g_since = t
        self._g_last = g
        gmag = float(np.hypot(*g))
        steady = t - self._g_since >= st.settle_s - 1e-9 and gmag > 1e-9

        if found is None:
            found = geometry(pos, h, self.mass, st.link)
        i, j, r, rho, lab = found
        ratio = rho / self.rest_density
        sizes = np.bincount(lab, minlength=self.n)
        main_label = int(np.argmax(sizes))
        main = lab == main_label
        detached = (~main) & (sizes[lab] <= st.small)

        down = g / gmag if gmag > 1e-9 else np.array([0.0, -1.0])
        across = np.array([-down[1], down[0]])
        z = -(pos @ down)  # height against gravity
        lat = pos @ across
        z_top = float(z[main].max())

        # Splash: drops detached for hold_frames frames in a row, once per episode.
        self._streak = np.where(detached, self._streak + 1, 0)
        above = np.maximum(z - z_top, 0.0)
        for k in np.flatnonzero(detached):
            ep = self._episodes.get(int(k))
            if ep is None:
                ep = self._episodes[int(k)] = _Episode(start=t)
            ep.peak = max(ep.peak, float(above[k]))
            if not ep.counted and self._streak[k] >= st.hold_frames:
                ep.counted = True
        for k in [k for k in self._episodes if not detached[k]]:
            self._close(self._episodes.pop(k))

        vmain = vel[main]
        vrel = vmain - vmain.mean(axis=0)
        body_rms = float(np.sqrt((vrel * vrel).sum(axis=1).mean())) if len(vmain) else 0.0
        post = t >= st.warmup_s - 1e-9
        median = float(np.median(ratio))
        stray = None if lit is None else stray_leds(lit)
        if stray is not None:
            self._led_frames += 1
        if post:
            moving = body_rms > st.moving * math.sqrt(max(gmag, 1e-12) * h)
            if not steady or moving:
                self._sloshing += dt_frame
                if stray is not None:  # the LED view's splash, over the same seconds
                    self._led_stray_s += stray * dt_frame
            self._post.append((median, float(detached.mean())))

        row = {"steady": bool(steady), "detached": int(detached.sum()), "squish": None,
               "area_ratio": None, "surface_vrms": None, "surface_close": None,
               "density_ratio": round(median, 6), "led_stray": stray}
        if steady:
            row.update(self._steady(pos, vel, ratio, main, z, lat, i, j, r))
        self.rows.append(row)
        return row

    def _close(self, ep: _Episode) -> None:
        if ep.counted and ep.start >= self.settings.warmup_s - 1e-9:
            self._events.append(ep)

    def _steady(self, pos, vel, ratio, main, z, lat, i, j, r) -> dict:
        st, h = self.settings, self.h
        out = {}
        bottom, top = extents(lat[main], z[main], st.column * h)
        left, right = extents(z[main], lat[main], st.column * h)
        depth = np.full(self.n, np.nan)
        depth[main] = top - z[main]
        surface = main & (depth <= st.surface_depth * h)
        # Squish: the deepest third of the interior (at least h from every edge of the body
        # and from the walls, so every particle has its whole kernel support) against the
        # shallowest third.
        w, hh = self.box
        off_wall = ((pos[:, 0] >= h) & (pos[:, 0] <= w - h) & (pos[:, 1] >= h)
                    & (pos[:, 1] <= hh - h))
        inside = np.zeros(self.n, bool)
        zm, lm = z[main], lat[main]
        inside[main] = ((top - zm >= h) & (zm - bottom >= h) & (lm - left >= h)
                        & (right - lm >= h))
        inner = inside & off_wall
        if inner.sum() >= 6:
            d, rho = depth[inner], ratio[inner]
            order = np.argsort(d, kind="stable")
            third = len(order) // 3
            shallow, deep = rho[order[:third]].mean(), rho[order[-third:]].mean()
            out["squish"] = round(float(deep / shallow - 1.0), 6)
        area = field_area(pos, h, self.mass, self.rest_density, self.box)
        out["area_ratio"] = round(area / (self.n * self.mass / self.rest_density), 6)
        if surface.sum() >= 2:
            jitter = local_fluctuation(vel, self.n, i, j, r, h)[surface]
            out["surface_vrms"] = round(float(np.sqrt((jitter * jitter).mean())), 6)
            both = surface[i] & surface[j]
            if both.any():
                out["surface_close"] = round(float((r[both] < st.close * h).mean()), 6)
        return out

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
