"""The neighbour list: binning by counting sort, the list build, and the loops over a
particle's neighbours.

Every pass must see exactly the pairs closer than h at that pass's positions (the reference
re-bins after every pass; a list built once per step lets particles that close in during the
passes pass through each other and clump), and so must the finish's XSPH and vorticity at the
step's final positions. The list holds the pairs within the list radius
h (1 + skin) of the positions at its build (geometry.list_radius; skin is a fraction of h), and
is rebuilt before a pass (or before the finish, where XSPH or vorticity read it) when a
particle of that simulation has moved more than skin h / 2 since: then no pair within h can be
missing. A rebuild bins by counting sort over cells whose
side is the list radius, sorts each cell by particle id (so the order never depends on thread
timing), and rearranges every per-particle row into cell order. Pairs in the list beyond h
contribute exact zeros.

List widths. Each simulation has a list width of its own (simi's width; the table's stride is
the widest simulation's). A particle with more list neighbours than its simulation's width
scans its 3 x 3 build cells instead, in the same order, so nothing is ever dropped. The widths
change only at width epochs (tables.WIDTH_EPOCH: every 256 steps, counted from the start),
from the simulation's own last build: wider once more than 1/64 of its particles overflow,
narrower (not below its rest-density width) once its longest list fits in half, so that the
table shrinks again after a start transient.

The list's skin. The cells always have the configured skin's side, h (1 + skin); the list may
hold only the pairs within h (1 + skin / 2) (`sim.skin_adapt`, steer_skin): a sixth fewer
entries at skin 0.2, rebuilt once a particle moved skin h / 4. Each simulation narrows after
an epoch at the full skin and stays narrow while its rebuilds keep within a budget set by
that epoch's, decided after every step from its own counts, so that like the widths it
depends on the simulation's history alone. Since the 3 x 3 cells still hold every pair within
the list radius, the overflow scans and the rebuild are unchanged.

Two folds. The Jacobi pass's (fold_pairs) is two loops: a branch-free one over the table's
entries, which LLVM vectorises, and a cell scan for the particles that overflow. Their sums are
fixed-point integers (phases.py), exact in any order, so the two loops, every driver and any
width give the same bits. The finish's velocity sums (vorticity, XSPH) and the tests' collect
use fold_neighbours, one loop for both paths in float: it compiles to the same bits in every
driver, but its two paths need not round alike (with fast_math LLVM may sum the table's path
in its own order), which is why the widths change at fixed steps only: then what a simulation
computes depends on its own history alone, never on its batch or on how its steps are called.

A neighbour-loop body is `body(acc, k, j, src, st, ids, c, aux) -> acc`, where `c` is a struct
of the values it needs, by name (phases.py declares one struct type per body).
"""

import functools

import taichi as ti

from .arrays import F2A, I1A, I2A, get, put, span
from .sph import vec2
from .tables import IDS, INT, PARAM, STATE, WIDTH_EPOCH
from .team import block, by_one, meet

# Counting-sort scratch, kept in the first two slots of each particle's stretch of the
# neighbour table (rebuilt right after the sort anyway): the table is at least 2 wide.
SCRATCH_CELL, SCRATCH_PERM = 0, 1
LIST_MARGIN = 1.0 + 1e-5  # list radius slack: rounding must never drop a pair at h (1 + skin)


@ti.func
def cell_of(p: vec2, b: int, simf: F2A, simi: I2A):
    inv = 1.0 / simf[b, PARAM.cell]
    cx = ti.min(ti.max(ti.cast(p.x * inv, ti.i32), 0), simi[b, INT.nx] - 1)
    cy = ti.min(ti.max(ti.cast(p.y * inv, ti.i32), 0), simi[b, INT.ny] - 1)
    return cx, cy


@ti.func
def cell_block(p: vec2, reach: int, b: int, simf: F2A, simi: I2A):
    """The cells within `reach` of p's cell, clipped to the grid: columns [x0, x1), rows
    [y0, y1), and the grid's row length and first cell."""
    cx, cy = cell_of(p, b, simf, simi)
    nx, ny = simi[b, INT.nx], simi[b, INT.ny]
    return (ti.max(cx - reach, 0), ti.min(cx + reach + 1, nx), ti.max(cy - reach, 0),
            ti.min(cy + reach + 1, ny), nx, simi[b, INT.cell_offset])


# --- the neighbour list ----------------------------------------------------------------------

@ti.func
def list_radius2(b: int, simf: F2A, simi: I2A) -> ti.f32:
    """The squared radius of simulation b's lists: the cell's side h (1 + skin), or, while its
    list is narrow, h (1 + skin / 2) (with the margin that keeps rounding from dropping a pair)."""
    r = simf[b, PARAM.cell]
    if simi[b, INT.narrow]:
        r = 0.5 * (simf[b, PARAM.h] + r)
    r *= LIST_MARGIN
    return r * r


@ti.func
def skin_half2(b: int, simf: F2A, simi: I2A) -> ti.f32:
    """(skin h / 2)^2 of simulation b's lists: a particle that moved further since the build
    could have a pair within h the list lacks."""
    return simf[b, PARAM.skin_half2] * (0.25 if simi[b, INT.narrow] else 1.0)


NARROW_SLACK = 4  # rebuilds a narrow list may run ahead of its budget's pace


@ti.func
def over_budget(b: int, simi: I2A) -> bool:
    """Whether simulation b's narrow list has rebuilt, so far this width epoch, more often than
    the epoch's budget allows at this pace (plus NARROW_SLACK): the budget is 1.25 times the
    rebuilds of the last epoch at the full skin, or one rebuild in a hundred passes more,
    whichever is more. In int64s: the products outgrow int32s at a hundred iterations."""
    rebuilt = ti.cast(simi[b, INT.rebuilds] - simi[b, INT.epoch_rebuilds], ti.i64)
    wide = ti.cast(simi[b, INT.wide_rebuilds], ti.i64)
    passes = ti.cast(WIDTH_EPOCH * simi[b, INT.iterations], ti.i64)
    elapsed = ti.cast((simi[b, INT.steps] - 1) % WIDTH_EPOCH + 1, ti.i64)
    budget400 = ti.max(500 * wide, 400 * wide + 4 * passes)  # 400 times the epoch's budget
    return 400 * WIDTH_EPOCH * (rebuilt - NARROW_SLACK) > budget400 * elapsed


@ti.func
def steer_skin(b: int, simi: I2A):
    """After each step of simulation b (one thread): the list's skin. A list of half the skin
    holds about a sixth fewer entries at skin 0.2, which both neighbour loops of every pass pay
    for, and is outrun sooner. An epoch at the full skin measures its rebuilds, then the list
    narrows and stays narrow as long as it keeps within over_budget; once over, it widens at
    once (a splash within about five steps) and waits 1, 2, 4 .. 32 epochs at the full skin
    before the next try (a settled pool rebuilds about as rarely either way, a splash seven
    times as often). Every change rebuilds the list before the next pass, so the rebuild test
    always matches the build's radius. All from the simulation's own counts at fixed steps: no
    batch, driver or call pattern matters."""
    if simi[b, INT.skin_adapt] == 0:
        if simi[b, INT.narrow]:  # turned off by set_config
            set_narrow(b, simi, 0)
    else:
        if simi[b, INT.narrow] and over_budget(b, simi):
            set_narrow(b, simi, 0)
            simi[b, INT.widened] = 1
            simi[b, INT.narrow_hold] = simi[b, INT.narrow_backoff]
            simi[b, INT.narrow_backoff] = ti.min(2 * simi[b, INT.narrow_backoff], 32)
        if simi[b, INT.steps] % WIDTH_EPOCH == 0:
            if simi[b, INT.narrow]:
                simi[b, INT.narrow_backoff] = 1  # a whole epoch within the budget
            elif simi[b, INT.widened]:
                simi[b, INT.widened] = 0  # partly narrow: no measure of the full skin
            else:
                simi[b, INT.wide_rebuilds] = simi[b, INT.rebuilds] - simi[b, INT.epoch_rebuilds]
                if simi[b, INT.narrow_hold] > 0:
                    simi[b, INT.narrow_hold] -= 1
                else:
                    set_narrow(b, simi, 1)
            simi[b, INT.epoch_rebuilds] = simi[b, INT.rebuilds]


@ti.func
def set_narrow(b: int, simi: I2A, narrow: int):
    """Simulation b's list at half the skin (1) or the full skin (0), rebuilt before the next
    pass so that the rebuild test matches the build's radius."""
    simi[b, INT.narrow] = narrow
    simi[b, INT.stale] = 1


@ti.func
def reset_flags(it: int, b0: int, b1: int, simi: I2A):
    """Before the positions of pass `it` are written: rebuild then only if marked stale (a
    simulation never rebuilds for a pass that does not read its list; pass `iterations` is
    the finish, INT.listed_passes). A flag raised for the finish is acted on before the next
    round, so a simulation that copies its positions through further passes builds once."""
    ti.loop_config(serialize=True)  # over simulations: no thread-pool dispatch
    for b in range(b0, b1):
        simi[b, INT.rebuild] = simi[b, INT.stale] if it < simi[b, INT.listed_passes] else 0


@ti.func
def flag_if_outran(it: int, p: vec2, k: int, b: int, st: F2A, simf: F2A, simi: I2A):
    """Flag simulation b for a rebuild before pass `it` if particle k, now at p, moved more
    than skin h / 2 from where its list was built: then a pair within h could be missing.
    `it` = iterations is the finish, whose XSPH and vorticity read the list too: a last pass
    that moves a particle far (a coincident pair pushed apart, a splash) must not leave them
    a list without some of the pairs within h."""
    if it < simi[b, INT.listed_passes] and simi[b, INT.rebuild] == 0:
        # Written once: batched simulations share cache lines of this table.
        if (p - get(st, STATE.lx, k)).norm_sqr() > skin_half2(b, simf, simi):
            simi[b, INT.rebuild] = 1


@ti.func
def mark_current(moved: int, b0: int, b1: int, st: F2A, ids: I2A, simf: F2A, simi: I2A):
    """The current positions into row a (cell order), flagging the stale lists (moved = 1:
    also those the positions outran)."""
    lo, hi = span(b0, b1, simi)
    reset_flags(0, b0, b1, simi)
    for k in range(lo, hi):
        p = get(st, STATE.x, ids[IDS.id, k])
        put(st, STATE.ax, k, p)
        if moved:
            flag_if_outran(0, p, k, ids[IDS.sim, k], st, simf, simi)


@ti.func
def rebuild(src: int, width: int, b0: int, b1: int, me: ti.template(), st: F2A, ids: I2A,
            nbr: I1A, cells: I1A, simf: F2A, simi: I2A):
    """For the flagged simulations: counting sort by cell of row src, every row rearranged into
    cell order, the build positions (lx, ly) taken, the list refilled (me: team.py)."""
    lo, hi = span(b0, b1, simi)
    lo, hi = block(lo, hi, me)
    s0, s1 = block(b0, b1, me)
    free = STATE.ax + STATE.bx - src  # the other ping-pong buffer holds nothing live now
    # One int per cell: the count, then (inclusive prefix) the end of the cell's slots, then
    # (counting down while scattering) its first slot. Each grid has a sentinel cell of its
    # own after its last, holding its simulation's end, so no two simulations share a word.
    for b in range(s0, s1):
        if simi[b, INT.rebuild]:
            first = simi[b, INT.cell_offset]
            for cell in range(first, first + simi[b, INT.nx] * simi[b, INT.ny]):
                cells[cell] = 0
    meet(me, cells)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        if simi[b, INT.rebuild]:
            cx, cy = cell_of(get(st, src, k), b, simf, simi)
            cell = simi[b, INT.cell_offset] + cy * simi[b, INT.nx] + cx
            nbr[k * width + SCRATCH_CELL] = cell
            ti.atomic_add(cells[cell], 1)
    meet(me, cells)
    by_one(me, cell_ends, 0, b0, b1, cells, simi)
    for k in range(lo, hi):
        if simi[ids[IDS.sim, k], INT.rebuild]:
            cell = nbr[k * width + SCRATCH_CELL]
            slot = ti.atomic_sub(cells[cell], 1) - 1
            nbr[slot * width + SCRATCH_PERM] = k
    meet(me, cells)
    # The scatter's order within a cell depends on thread timing: sort each cell by id (the
    # cell's first slot sorts it).
    for q in range(lo, hi):
        if simi[ids[IDS.sim, q], INT.rebuild]:
            cell = nbr[nbr[q * width + SCRATCH_PERM] * width + SCRATCH_CELL]
            if cells[cell] == q:
                for r in range(q + 1, cells[cell + 1]):
                    v = nbr[r * width + SCRATCH_PERM]
                    key = ids[IDS.id, v]
                    j = r - 1
                    while j >= q and ids[IDS.id, nbr[j * width + SCRATCH_PERM]] > key:
                        nbr[(j + 1) * width + SCRATCH_PERM] = nbr[j * width + SCRATCH_PERM]
                        j -= 1
                    nbr[(j + 1) * width + SCRATCH_PERM] = v
    meet(me, cells)
    # Gather the cell-ordered rows (src and ids; x and px stay in scene order) through the free
    # buffer.
    for k in range(lo, hi):
        if simi[ids[IDS.sim, k], INT.rebuild]:
            old = nbr[k * width + SCRATCH_PERM]
            put(st, free, k, get(st, src, old))
            nbr[k * width + SCRATCH_CELL] = ids[IDS.id, old]
    meet(me, cells)
    for k in range(lo, hi):
        if simi[ids[IDS.sim, k], INT.rebuild]:
            p = get(st, free, k)
            put(st, src, k, p)
            put(st, STATE.lx, k, p)
            ids[IDS.id, k] = nbr[k * width + SCRATCH_CELL]
    meet(me, cells)
    fill_list(0, width, b0, b1, me, st, ids, nbr, cells, simf, simi)
    by_one(me, count_rebuild, 0, b0, b1, cells, simi)


@ti.func
def cell_ends(_: int, b0: int, b1: int, cells: I1A, simi: I2A):
    """For the flagged simulations, each cell's count becomes the end of its slots (an
    inclusive prefix sum from the simulation's first slot; one thread)."""
    ti.loop_config(serialize=True)
    for b in range(b0, b1):
        if simi[b, INT.rebuild]:
            first = simi[b, INT.cell_offset]
            last = first + simi[b, INT.nx] * simi[b, INT.ny]
            end = simi[b, INT.offset]
            for cell in range(first, last):
                end += cells[cell]
                cells[cell] = end
            cells[last] = end


@ti.func
def count_rebuild(_: int, b0: int, b1: int, cells: I1A, simi: I2A):
    ti.loop_config(serialize=True)  # over simulations: no thread-pool dispatch
    for b in range(b0, b1):
        if simi[b, INT.rebuild]:
            simi[b, INT.stale] = 0
            simi[b, INT.rebuilds] += 1


@ti.func
def clear_list_status(every: int, b0: int, b1: int, cells: I1A, simi: I2A):
    ti.loop_config(serialize=True)  # over simulations: no thread-pool dispatch
    for b in range(b0, b1):
        if every or simi[b, INT.rebuild]:
            simi[b, INT.overflow] = 0
            simi[b, INT.longest] = 0


@ti.func
def fill_list(every: int, width: int, b0: int, b1: int, me: ti.template(), st: F2A,
              ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A):
    """The list of every particle of the flagged simulations (every = 1: of all of them, from
    the last build, when the widths change): the particles within the list radius of its
    build position, in cell order; the count even where it exceeds the simulation's width."""
    lo, hi = span(b0, b1, simi)
    lo, hi = block(lo, hi, me)
    by_one(me, clear_list_status, every, b0, b1, cells, simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        if every or simi[b, INT.rebuild]:
            p = get(st, STATE.lx, k)
            rl2 = list_radius2(b, simf, simi)
            x0, x1, y0, y1, nx, coff = cell_block(p, 1, b, simf, simi)
            base = k * width
            wb = simi[b, INT.width]
            m = 0
            for yy in range(y0, y1):
                row = coff + yy * nx
                for j in range(cells[row + x0], cells[row + x1]):
                    # Every candidate is written to the next free entry and kept only if it is a
                    # neighbour: about a third of the 3 x 3 cells' candidates are, and a branch
                    # on that mispredicts (m < wb is almost always true).
                    if m < wb:
                        nbr[base + m] = j
                    m += ti.select(j != k and (p - get(st, STATE.lx, j)).norm_sqr() < rl2, 1, 0)
            ids[IDS.count, k] = m
            if m > simi[b, INT.longest]:  # an atomic only where the maximum may grow: every
                ti.atomic_max(simi[b, INT.longest], m)  # thread of a build shares this word
            if m > wb:
                ti.atomic_add(simi[b, INT.overflow], 1)
    meet(me, cells)


# --- loops over the neighbours --------------------------------------------------------------

@ti.func
def scan_cells(k: int, acc, body: ti.template(), src: int, reach: int, r2max: ti.f32, st: F2A,
               ids: I2A, cells: I1A, simf: F2A, simi: I2A, c, aux: I1A):
    """Fold body over the particles j != k whose build positions lie within sqrt(r2max) of
    k's, found in the (2 reach + 1)^2 cells around k's build cell; cell rows are contiguous in
    sorted order, so each row of cells is one range of particles."""
    b = ids[IDS.sim, k]
    lk = get(st, STATE.lx, k)
    x0, x1, y0, y1, nx, coff = cell_block(lk, reach, b, simf, simi)
    for yy in range(y0, y1):
        row = coff + yy * nx
        for j in range(cells[row + x0], cells[row + x1]):
            if j != k and (lk - get(st, STATE.lx, j)).norm_sqr() < r2max:
                acc = body(acc, k, j, src, st, ids, c, aux)
    return acc


@ti.func
def fold_neighbours(k: int, acc, body: ti.template(), src: int, width: int, st: F2A, ids: I2A,
                    nbr: I1A, cells: I1A, simf: F2A, simi: I2A, c, aux: I1A):
    """Fold body over k's list neighbours (every particle within the list radius of it at the
    build), from the table, or, when its simulation's width was too narrow for k, from its 3 x 3
    build cells in the same order. One loop for both paths, for float sums: it compiles to the
    same bits in every driver's kernel (see the module's notes), and the body is compiled
    once."""
    count = ids[IDS.count, k]
    b = ids[IDS.sim, k]
    listed = count <= simi[b, INT.width]
    base = k * width
    lk = vec2(0.0, 0.0)
    rl2 = 0.0
    starts = ti.Vector([0, 0, 0])
    sizes = ti.Vector([0, 0, 0])
    if not listed:
        lk = get(st, STATE.lx, k)
        rl2 = list_radius2(b, simf, simi)
        x0, x1, y0, y1, nx, coff = cell_block(lk, 1, b, simf, simi)
        for r in ti.static(range(3)):
            yy = y0 + r
            if yy < y1:
                row = coff + yy * nx
                starts[r] = cells[row + x0]
                sizes[r] = cells[row + x1] - cells[row + x0]
        count = sizes[0] + sizes[1] + sizes[2]
    for q in range(count):
        j = 0
        take = True
        if listed:
            j = nbr[base + q]
        else:
            if q < sizes[0]:
                j = starts[0] + q
            elif q < sizes[0] + sizes[1]:
                j = starts[1] + q - sizes[0]
            else:
                j = starts[2] + q - sizes[0] - sizes[1]
            take = j != k and (lk - get(st, STATE.lx, j)).norm_sqr() < rl2
        if take:
            acc = body(acc, k, j, src, st, ids, c, aux)
    return acc


@ti.func
def fold_pairs(k: int, acc, zero, terms: ti.template(), src: int, width: int, st: F2A,
               ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A, c):
    """acc (int64s) plus the sum of terms(k, j, src, st, ids, c) over k's list neighbours: a
    branch-free loop over the table's entries, summed in the terms' own type (`zero`), when they
    fit its simulation's width; else a scan of its 3 x 3 build cells, summed in int64s. Integer
    sums are exact, so the two loops, which compile apart (the table's vectorised), give the
    same bits, as do the drivers' kernels."""
    b = ids[IDS.sim, k]
    count = ids[IDS.count, k]
    if count <= simi[b, INT.width]:
        base = k * width
        part = zero
        for q in range(count):
            part += terms(k, nbr[base + q], src, st, ids, c)
        acc += ti.cast(part, ti.i64)
    else:
        acc = scan_cells(k, acc, ti.static(summing(terms)), src, 1, list_radius2(b, simf, simi),
                         st, ids, cells, simf, simi, c, nbr)
    return acc


@functools.cache
def summing(terms):
    """The neighbour-loop body that adds terms(k, j, src, st, ids, c) as int64s (one per terms
    function, so that each kernel compiles it once)."""
    @ti.func
    def body(acc, k: int, j: int, src: int, st: F2A, ids: I2A, c, aux: I1A):
        return acc + ti.cast(terms(k, j, src, st, ids, c), ti.i64)

    return body
