"""The phases of a PBF step, as Taichi functions over the particles of simulations b0 .. b1-1.

A step (docs/physics.md):
  predict   x* = x + (x - x_prev) + (g + pushes) dt^2, projected onto the boundaries;
  pass      `iterations` times: refresh the neighbour list if it may be stale, then the density
            constraint's lambda, then the position corrections (Jacobi: applied together into
            the other buffer of a ping-pong pair), projected onto the boundaries;
  finish    velocities, vorticity, XSPH, wall reflection, viscous decay; commit x and x_prev.

Neighbours. Every pass must see exactly the pairs closer than h at that pass's positions (the
reference re-bins after every pass; a list built once per step lets particles that close in
during the passes pass through each other and clump). The list holds the pairs within
h + skin of the positions at its build, and is rebuilt before a pass when a particle of that
simulation has moved more than skin/2 since: then no pair within h can be missing. A rebuild
bins by counting sort over cells of size h + skin, sorts each cell by particle id (so the order
never depends on thread timing), and rearranges every per-particle row into cell order. Pairs
in the list beyond h contribute exact zeros. A particle with more list neighbours than the
table's width scans its 3 x 3 cells instead, in the same order, so nothing is ever dropped; the
table is widened after the launch.

Every phase is written once: inside a kernel's top level its loops run in parallel over
particles (the parallel driver), inside a per-simulation loop they run serially on one thread
(the per-simulation driver). Arguments come in one order everywhere:
  st, ids, nbr, cells, simf, simi, obst, pushes
"""

import taichi as ti

from .boundaries import lent_density, project, push_accel, reflect, touching
from .sph import ipow, poly6, spiky_grad, vec2
from .tables import DIAG, IDS, INT, KIND_ESCAPED, KIND_NONFINITE, PARAM, STATE

F1A = ti.types.ndarray(dtype=ti.f32, ndim=1)
F2A = ti.types.ndarray(dtype=ti.f32, ndim=2)
I1A = ti.types.ndarray(dtype=ti.i32, ndim=1)
I2A = ti.types.ndarray(dtype=ti.i32, ndim=2)
V2A = ti.types.ndarray(dtype=vec2, ndim=2)
C8 = ti.types.vector(8, ti.f32)  # per-simulation constants handed to a neighbour-loop body
# Counting-sort scratch, kept in the first two slots of each particle's stretch of the
# neighbour table (rebuilt right after the sort anyway): the table is at least 2 wide.
SCRATCH_CELL, SCRATCH_PERM = 0, 1
LIST_MARGIN = 1.0 + 1e-5  # list radius slack: rounding must never drop a pair at h + skin


@ti.func
def get(st: F2A, row: int, k: int) -> vec2:
    return vec2(st[row, k], st[row + 1, k])


@ti.func
def put(st: F2A, row: int, k: int, v: vec2):
    st[row, k] = v.x
    st[row + 1, k] = v.y


@ti.func
def pass_rows(it: int):
    """Source and destination rows of Jacobi pass `it` (ping-pong between a and b)."""
    odd = it % 2
    return STATE.ax + 2 * odd, STATE.bx - 2 * odd


@ti.func
def nonfinite(v: vec2) -> bool:
    # Bit test instead of v != v: fast_math lets the compiler assume there are no NaNs.
    bx = ti.bit_cast(v.x, ti.u32) & ti.u32(0x7F800000)
    by = ti.bit_cast(v.y, ti.u32) & ti.u32(0x7F800000)
    return bx == ti.u32(0x7F800000) or by == ti.u32(0x7F800000)


@ti.func
def fail(simi: I2A, b: int, step: int, kind: int, who: int):
    old = ti.atomic_min(simi[b, INT.fail_step], step)
    if step < old:
        simi[b, INT.fail_kind] = kind
        simi[b, INT.fail_who] = who


@ti.func
def span(b0: int, b1: int, simi: I2A):
    """Particles [lo, hi) of simulations b0 .. b1-1 (each simulation's particles are
    contiguous, in scene order and in cell order alike)."""
    last = b1 - 1
    return simi[b0, INT.offset], simi[last, INT.offset] + simi[last, INT.n]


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


@ti.func
def time_of(b: int, simf: F2A, simi: I2A) -> ti.f32:
    return ti.cast(simi[b, INT.steps], ti.f32) * simf[b, PARAM.dt]


# --- neighbour loops -------------------------------------------------------------------------

@ti.func
def scan_cells(k: int, acc, body: ti.template(), src: int, reach: int, r2max: ti.f32, st: F2A,
               ids: I2A, cells: I1A, simf: F2A, simi: I2A, c: C8, aux: I1A):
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
                    nbr: I1A, cells: I1A, simf: F2A, simi: I2A, c: C8, aux: I1A):
    """Fold body over k's list neighbours (every particle within h + skin of it at the build),
    from the table, or, when the table was too narrow for k, from its 3 x 3 build cells in the
    same order. One loop for both, so the body is compiled once."""
    count = ids[IDS.count, k]
    listed = count <= width
    base = k * width
    lk = vec2(0.0, 0.0)
    rl2 = 0.0
    starts = ti.Vector([0, 0, 0])
    sizes = ti.Vector([0, 0, 0])
    if not listed:
        b = ids[IDS.sim, k]
        lk = get(st, STATE.lx, k)
        rl = simf[b, PARAM.cell] * LIST_MARGIN
        rl2 = rl * rl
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


# --- predict ---------------------------------------------------------------------------------

@ti.func
def predict(s: int, b0: int, b1: int, st: F2A, ids: I2A, simf: F2A, simi: I2A, obst: F2A,
            pushes: F2A, gseq: V2A):
    """x* into row a (gravity of this step: gseq[s, b]), flagging the lists it outran."""
    lo, hi = span(b0, b1, simi)
    reset_flags(0, b0, b1, simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        dt = simf[b, PARAM.dt]
        t = time_of(b, simf, simi)
        i = ids[IDS.id, k]
        x = get(st, STATE.x, i)
        disp = x - get(st, STATE.px, i)
        vmax = simf[b, PARAM.max_speed] * dt
        if vmax > 0.0 and disp.norm_sqr() > vmax * vmax:
            disp *= vmax / disp.norm()
        acc = gseq[s, b] + push_accel(x, b, t, simi, pushes)
        p = project(x + disp + acc * (dt * dt), b, t + dt, simf, simi, obst)
        put(st, STATE.ax, k, p)
        flag_if_outran(0, p, k, b, st, simf, simi)


# --- the neighbour list ----------------------------------------------------------------------

@ti.func
def reset_flags(it: int, b0: int, b1: int, simi: I2A):
    """Before the positions of pass `it` are written: rebuild then only if marked stale (a
    simulation with fewer passes never rebuilds for a pass it does not make)."""
    for b in range(b0, b1):
        simi[b, INT.rebuild] = simi[b, INT.stale] if it < simi[b, INT.iterations] else 0


@ti.func
def flag_if_outran(it: int, p: vec2, k: int, b: int, st: F2A, simf: F2A, simi: I2A):
    """Flag simulation b for a rebuild before pass `it` if particle k, now at p, moved more
    than skin/2 from where its list was built: then a pair within h could be missing."""
    if it < simi[b, INT.iterations] and simi[b, INT.rebuild] == 0:
        # Written once: batched simulations share cache lines of this table.
        if (p - get(st, STATE.lx, k)).norm_sqr() > simf[b, PARAM.skin_half2]:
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
def rebuild(src: int, width: int, b0: int, b1: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A,
            simf: F2A, simi: I2A):
    """For the flagged simulations: counting sort by cell of row src, every row rearranged into
    cell order, the build positions (lx, ly) taken, the list refilled."""
    lo, hi = span(b0, b1, simi)
    free = STATE.ax + STATE.bx - src  # the other ping-pong buffer holds nothing live now
    # One int per cell: the count, then (inclusive prefix) the end of the cell's slots, then
    # (counting down while scattering) its first slot. Each grid has a sentinel cell of its
    # own after its last, holding its simulation's end, so no two simulations share a word.
    for b in range(b0, b1):
        if simi[b, INT.rebuild]:
            first = simi[b, INT.cell_offset]
            for cell in range(first, first + simi[b, INT.nx] * simi[b, INT.ny]):
                cells[cell] = 0
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        if simi[b, INT.rebuild]:
            cx, cy = cell_of(get(st, src, k), b, simf, simi)
            cell = simi[b, INT.cell_offset] + cy * simi[b, INT.nx] + cx
            nbr[k * width + SCRATCH_CELL] = cell
            ti.atomic_add(cells[cell], 1)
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
    for k in range(lo, hi):
        if simi[ids[IDS.sim, k], INT.rebuild]:
            cell = nbr[k * width + SCRATCH_CELL]
            slot = ti.atomic_sub(cells[cell], 1) - 1
            nbr[slot * width + SCRATCH_PERM] = k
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
    # Gather the cell-ordered rows (src and ids; x and px stay in scene order) through the free
    # buffer.
    for k in range(lo, hi):
        if simi[ids[IDS.sim, k], INT.rebuild]:
            old = nbr[k * width + SCRATCH_PERM]
            put(st, free, k, get(st, src, old))
            nbr[k * width + SCRATCH_CELL] = ids[IDS.id, old]
    for k in range(lo, hi):
        if simi[ids[IDS.sim, k], INT.rebuild]:
            p = get(st, free, k)
            put(st, src, k, p)
            put(st, STATE.lx, k, p)
            ids[IDS.id, k] = nbr[k * width + SCRATCH_CELL]
    fill_list(0, width, b0, b1, st, ids, nbr, cells, simf, simi)
    for b in range(b0, b1):
        if simi[b, INT.rebuild]:
            simi[b, INT.stale] = 0
            simi[b, INT.rebuilds] += 1


@ti.func
def fill_list(every: int, width: int, b0: int, b1: int, st: F2A, ids: I2A, nbr: I1A,
              cells: I1A, simf: F2A, simi: I2A):
    """The list of every particle of the flagged simulations (every = 1: of all of them, from
    the last build, when the table is widened): the particles within h + skin of its build
    position, in cell order; the count even where it exceeds the table's width."""
    lo, hi = span(b0, b1, simi)
    for b in range(b0, b1):
        if every or simi[b, INT.rebuild]:
            simi[b, INT.overflow] = 0
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        if every or simi[b, INT.rebuild]:
            p = get(st, STATE.lx, k)
            rl = simf[b, PARAM.cell] * LIST_MARGIN
            rl2 = rl * rl
            x0, x1, y0, y1, nx, coff = cell_block(p, 1, b, simf, simi)
            base = k * width
            m = 0
            for yy in range(y0, y1):
                row = coff + yy * nx
                for j in range(cells[row + x0], cells[row + x1]):
                    if j != k and (p - get(st, STATE.lx, j)).norm_sqr() < rl2:
                        if m < width:
                            nbr[base + m] = j
                        m += 1
            ids[IDS.count, k] = m
            if m > width:
                ti.atomic_max(simi[b, INT.need], m)
                ti.atomic_add(simi[b, INT.overflow], 1)


# --- the Jacobi pass -------------------------------------------------------------------------

@ti.func
def lambda_body(acc: ti.types.vector(4, ti.f32), k: int, j: int, src: int, st: F2A, ids: I2A,
                c: C8, aux: I1A):
    """Density, gradient sum and squared gradients: c = (h, h^2, poly6, spiky m/rho0)."""
    d = get(st, src, k) - get(st, src, j)
    r2 = d.norm_sqr()
    if r2 < c[1]:  # list entries out to h + skin: most of the loop is this test
        g = spiky_grad(d, ti.sqrt(r2), c[0], c[3])
        acc += ti.Vector([poly6(r2, c[1], c[2]), g.x, g.y, g.norm_sqr()])
    return acc


@ti.func
def delta_body(acc: ti.types.vector(3, ti.f32), k: int, j: int, src: int, st: F2A, ids: I2A,
               c: C8, aux: I1A):
    """Position correction (x, y) and the coincident-pair push along +x: c = (h, h^2, poly6,
    spiky, lambda_k, tensile k, 1 / W(dq h), tensile n)."""
    d = get(st, src, k) - get(st, src, j)
    r2 = d.norm_sqr()
    pair = c[4] + st[STATE.lam, j]
    if r2 == 0.0:
        # Exactly coincident (clamped into the same corner): the gradient is zero, so the
        # reference pushes the lower id along +x.
        if ids[IDS.id, k] < ids[IDS.id, j]:
            acc[2] += pair
    elif r2 < c[1]:
        scorr = -c[5] * ipow(poly6(r2, c[1], c[2]) * c[6], ti.cast(c[7], ti.i32))
        g = spiky_grad(d, ti.sqrt(r2), c[0], c[3])
        acc[0] += (pair + scorr) * g.x
        acc[1] += (pair + scorr) * g.y
    return acc


@ti.func
def jacobi_pass(it: int, width: int, b0: int, b1: int, st: F2A, ids: I2A, nbr: I1A,
                cells: I1A, simf: F2A, simi: I2A, obst: F2A):
    """Lambda for every particle, then every correction, from row src into row dst (a
    simulation with fewer iterations than `it` copies its positions through)."""
    src, dst = pass_rows(it)
    lo, hi = span(b0, b1, simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        if it < simi[b, INT.iterations]:
            hk = simf[b, PARAM.h]
            m_rho0 = simf[b, PARAM.mass] / simf[b, PARAM.rest_density]
            c = C8(hk, hk * hk, simf[b, PARAM.poly6], simf[b, PARAM.spiky] * m_rho0,
                   0.0, 0.0, 0.0, 0.0)
            acc = ti.Vector([poly6(0.0, c[1], c[2]), 0.0, 0.0, 0.0])
            acc = fold_neighbours(k, acc, lambda_body, src, width, st, ids, nbr, cells, simf,
                                  simi, c, nbr)
            t = time_of(b, simf, simi) + simf[b, PARAM.dt]
            lent_rho, lent_grad = lent_density(get(st, src, k), b, t, simf, simi, obst)
            put(st, dst, k, lent_grad)  # for the correction below; dst is free until then
            gsum = vec2(acc[1], acc[2]) + lent_grad
            con = ti.max(acc[0] * m_rho0 + lent_rho - 1.0, simf[b, PARAM.clamp])
            st[STATE.lam, k] = -con / (acc[3] + gsum.norm_sqr() + simf[b, PARAM.eps])
    reset_flags(it + 1, b0, b1, simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        p = get(st, src, k)
        if it < simi[b, INT.iterations]:
            hk = simf[b, PARAM.h]
            lam = st[STATE.lam, k]
            c = C8(hk, hk * hk, simf[b, PARAM.poly6], simf[b, PARAM.spiky], lam,
                   simf[b, PARAM.tensile_k], simf[b, PARAM.inv_w_dq],
                   ti.cast(simi[b, INT.tensile_n], ti.f32))
            acc = fold_neighbours(k, ti.Vector([0.0, 0.0, 0.0]), delta_body, src, width, st,
                                  ids, nbr, cells, simf, simi, c, nbr)
            t = time_of(b, simf, simi) + simf[b, PARAM.dt]
            lent_grad = get(st, dst, k)
            m_rho0 = simf[b, PARAM.mass] / simf[b, PARAM.rest_density]
            dx = vec2(acc[0] + acc[2], acc[1]) * m_rho0 + lam * lent_grad
            p += dx
            if nonfinite(p):
                fail(simi, b, simi[b, INT.steps] + 1, KIND_NONFINITE, ids[IDS.id, k])
            p = project(p, b, t, simf, simi, obst)
            flag_if_outran(it + 1, p, k, b, st, simf, simi)
        put(st, dst, k, p)


# --- finish ----------------------------------------------------------------------------------

@ti.func
def velocity(st: F2A, ids: I2A, fin: int, j: int, inv_dt: ti.f32) -> vec2:
    """Velocity over the step of the particle in slot j (fin: its final position)."""
    return (get(st, fin, j) - get(st, STATE.x, ids[IDS.id, j])) * inv_dt


@ti.func
def vorticity_body(acc: ti.types.vector(1, ti.f32), k: int, j: int, src: int, st: F2A,
                   ids: I2A, c: C8, aux: I1A):
    """(v_j - v_k) x grad_k W, z component: c = (h, h^2, poly6, spiky, 1/dt, v_k.x, v_k.y)."""
    d = get(st, src, k) - get(st, src, j)
    g = spiky_grad(d, d.norm(), c[0], c[3])
    dv = velocity(st, ids, src, j, c[4]) - vec2(c[5], c[6])
    return acc + ti.Vector([dv.x * g.y - dv.y * g.x])


@ti.func
def viscosity_body(acc: ti.types.vector(4, ti.f32), k: int, j: int, src: int, st: F2A,
                   ids: I2A, c: C8, aux: I1A):
    """XSPH's sum of (v_j - v_k) W and the |omega| gradient: c as for vorticity_body."""
    d = get(st, src, k) - get(st, src, j)
    r2 = d.norm_sqr()
    dv = (velocity(st, ids, src, j, c[4]) - vec2(c[5], c[6])) * poly6(r2, c[1], c[2])
    eta = ti.abs(st[STATE.lam, j]) * spiky_grad(d, ti.sqrt(r2), c[0], c[3])
    return acc + ti.Vector([dv.x, dv.y, eta.x, eta.y])


@ti.func
def finish(fin: int, width: int, b0: int, b1: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A,
           simf: F2A, simi: I2A, obst: F2A):
    """Velocities from row fin (vorticity needs every omega first), XSPH, wall reflection and
    viscous decay; commit x and x_prev and count the step."""
    lo, hi = span(b0, b1, simi)
    spare = STATE.ax + STATE.bx - fin  # the other ping-pong buffer: the new velocities
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        st[STATE.lam, k] = 0.0
        if simf[b, PARAM.vorticity] > 0.0:
            inv_dt = 1.0 / simf[b, PARAM.dt]
            vk = velocity(st, ids, fin, k, inv_dt)
            c = C8(simf[b, PARAM.h], 0.0, 0.0, simf[b, PARAM.spiky], inv_dt, vk.x, vk.y, 0.0)
            w = fold_neighbours(k, ti.Vector([0.0]), vorticity_body, fin, width, st, ids, nbr,
                                cells, simf, simi, c, nbr)
            st[STATE.lam, k] = w[0] * simf[b, PARAM.mass] / simf[b, PARAM.rest_density]
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        dt = simf[b, PARAM.dt]
        p = get(st, fin, k)
        v = velocity(st, ids, fin, k, 1.0 / dt)
        xsph, vort = simf[b, PARAM.xsph], simf[b, PARAM.vorticity]
        if xsph > 0.0 or vort > 0.0:
            hk = simf[b, PARAM.h]
            c = C8(hk, hk * hk, simf[b, PARAM.poly6], simf[b, PARAM.spiky], 1.0 / dt, v.x, v.y,
                   0.0)
            acc = fold_neighbours(k, ti.Vector([0.0, 0.0, 0.0, 0.0]), viscosity_body, fin,
                                  width, st, ids, nbr, cells, simf, simi, c, nbr)
            v += vec2(acc[0], acc[1]) * (xsph * simf[b, PARAM.mass] / simf[b, PARAM.rest_density])
            # Confinement pushes along N x omega, N pointing up the |omega| gradient.
            eta = vec2(acc[2], acc[3])
            if vort > 0.0 and eta.norm_sqr() > 1e-20:
                nrm = eta.normalized()
                w = st[STATE.lam, k]
                v += vort * dt * vec2(nrm.y * w, -nrm.x * w)
        t1 = ti.cast(simi[b, INT.steps] + 1, ti.f32) * dt
        v = reflect(p, v, b, t1, simf, simi, obst) * simf[b, PARAM.decay]
        vmax = simf[b, PARAM.max_speed]
        if vmax > 0.0 and v.norm_sqr() > vmax * vmax:
            v *= vmax / v.norm()
        if nonfinite(p) or nonfinite(v):
            fail(simi, b, simi[b, INT.steps] + 1, KIND_NONFINITE, ids[IDS.id, k])
        elif (p.x < 0.0 or p.x > simf[b, PARAM.box_w] or p.y < 0.0
              or p.y > simf[b, PARAM.box_h]):
            fail(simi, b, simi[b, INT.steps] + 1, KIND_ESCAPED, ids[IDS.id, k])
        put(st, spare, k, v)
    # Commit only once every velocity is known: the loop above reads its neighbours' x.
    for k in range(lo, hi):
        p = get(st, fin, k)
        i = ids[IDS.id, k]
        put(st, STATE.x, i, p)
        put(st, STATE.px, i, p - get(st, spare, k) * simf[ids[IDS.sim, k], PARAM.dt])
    for b in range(b0, b1):
        simi[b, INT.steps] += 1


# --- measuring and reading out ---------------------------------------------------------------

@ti.func
def density_body(acc: ti.types.vector(2, ti.f32), k: int, j: int, src: int, st: F2A,
                 ids: I2A, c: C8, aux: I1A):
    """Kernel sum and the number of particles within h: c = (h, h^2, poly6)."""
    r2 = (get(st, src, k) - get(st, src, j)).norm_sqr()
    return acc + ti.Vector([poly6(r2, c[1], c[2]), 1.0 if r2 < c[1] else 0.0])


@ti.func
def within_h(b: int, out: F2A, simf: F2A):
    """Scan reach (in cells) and squared build distance that cover every pair within h now,
    given how far particles moved since the build (out[b, moved_max])."""
    hk, cell = simf[b, PARAM.h], simf[b, PARAM.cell]
    r = (hk + 2.0 * out[b, DIAG.moved_max]) * LIST_MARGIN
    return ti.max(1, ti.cast(ti.ceil(r / cell), ti.i32)), r * r


@ti.func
def measure(b0: int, b1: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A,
            obst: F2A, out: F2A, part: F2A):
    """Diagnostics of the current state, each simulation's sums in a fixed order, and every
    particle's position, velocity and density in scene order (part row B + i: x, y, vx, vy,
    rho).
    Changes no solver state: it scans the last build's cells far enough to cover how far the
    particles moved since."""
    lo, hi = span(b0, b1, simi)
    for b in range(b0, b1):
        for col in ti.static(range(len(DIAG))):
            out[b, col] = 0.0
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        p = get(st, STATE.x, ids[IDS.id, k])
        put(st, STATE.ax, k, p)  # row a is scratch between steps
        ti.atomic_max(out[b, DIAG.moved_max], (p - get(st, STATE.lx, k)).norm())
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        hk = simf[b, PARAM.h]
        c = C8(hk, hk * hk, simf[b, PARAM.poly6], 0.0, 0.0, 0.0, 0.0, 0.0)
        reach, r2max = within_h(b, out, simf)
        acc = scan_cells(k, ti.Vector([poly6(0.0, c[1], c[2]), 0.0]), density_body, STATE.ax,
                         reach, r2max, st, ids, cells, simf, simi, c, nbr)
        p = get(st, STATE.ax, k)
        lent, _g = lent_density(p, b, time_of(b, simf, simi), simf, simi, obst)
        rho = acc[0] * simf[b, PARAM.mass] + lent * simf[b, PARAM.rest_density]
        st[STATE.lam, k] = rho
        i = ids[IDS.id, k]
        v = (p - get(st, STATE.px, i)) / simf[b, PARAM.dt]
        r = simi.shape[0] + i  # particle rows follow the simulations' in the same array
        part[r, 0], part[r, 1], part[r, 2], part[r, 3], part[r, 4] = p.x, p.y, v.x, v.y, rho
        ti.atomic_add(out[b, DIAG.neighbours_sum], acc[1])  # integers: exact in any order
    ti.loop_config(serialize=True)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        err = st[STATE.lam, k] / simf[b, PARAM.rest_density] - 1.0
        compression = ti.max(err, 0.0)
        out[b, DIAG.compression_sum] += compression
        out[b, DIAG.compression_max] = ti.max(out[b, DIAG.compression_max], compression)
        out[b, DIAG.density_sum] += err + 1.0
        out[b, DIAG.abs_error_max] = ti.max(out[b, DIAG.abs_error_max], ti.abs(err))
        p = get(st, STATE.ax, k)
        v = (p - get(st, STATE.px, ids[IDS.id, k])) / simf[b, PARAM.dt]
        out[b, DIAG.kinetic] += 0.5 * simf[b, PARAM.mass] * v.norm_sqr()
        if touching(p, b, time_of(b, simf, simi), simf, simi, obst):
            out[b, DIAG.on_wall] += 1.0
        out[b, DIAG.com_x] += p.x
        out[b, DIAG.com_y] += p.y


@ti.func
def collect_body(acc: ti.types.vector(1, ti.i32), k: int, j: int, src: int, st: F2A,
                 ids: I2A, c: C8, aux: I1A):
    """Writes the ids of the neighbours within h into aux (c = (h^2, slots per particle))."""
    if (get(st, src, k) - get(st, src, j)).norm_sqr() < c[0]:
        aux[ids[IDS.id, k] * ti.cast(c[1], ti.i32) + acc[0]] = ids[IDS.id, j]
        acc[0] += 1
    return acc
