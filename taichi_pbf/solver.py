"""Position Based Fluids in 2D (Macklin & Mueller 2013; the seed post's variant), batched.

One `Simulation` advances B independent simulations together: their particles share one set of
arrays (simulation b owns the index range [offset_b, offset_b + n_b)), and every parameter lives in
per-simulation tables, so a sweep of small patches is one set of kernel launches and a run is
B = 1. All state is held in Taichi ndarrays passed to module-level kernels as arguments: kernels
compile once per process (and come from the offline cache after that), whatever the parameters,
particle counts or number of Simulation objects (a `@ti.data_oriented` class or a Python global
read inside a kernel would recompile or, worse, freeze values; DESIGN.md §2b).

A step (DESIGN.md §3):
  predict x* = x + (x - x_prev) + (g + pushes) dt^2, project onto the boundaries;
  bin by counting sort over cells of size h (count -> prefix sum -> scatter -> per-cell sort, so
  the order is deterministic), gather particles into cell order;
  build the neighbour list once (count -> prefix sum -> fill: no capacity limit; the list grows
  and the step is redone if it did not fit), reused by every pass;
  `iterations` Jacobi passes: density -> lambda, then the tensile-corrected position deltas,
  applied together into the other buffer of a ping-pong pair and projected onto the boundaries;
  velocity update with wall restitution, optional XSPH viscosity and vorticity confinement.
Two drivers share these phases: simulations of up to PER_SIM_MAX particles are stepped one per
thread, many steps per launch (a batch of patches fills every core, a lone patch pays no
thread-pool start-up per phase); larger ones run each phase in parallel over all particles. Both
compute the same bits.
"""


import functools
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from . import runtime
from .errors import SimulationError
from .gravity import direction
from .kernels import poly6, poly6_coef, spiky_coef, spiky_grad, vec2
from .scene import initial_positions

# Rows of the state tables. Plain ints: they are compile-time constants by design.
X, XPREV, XS, P0, P1 = 0, 1, 2, 3, 4  # vec2 rows: position, previous, sorted x, ping-pong x*
LAMBDA, DENS, OMEGA = 0, 1, 2  # f32 rows
ID, ID_NEW, CELL, PERM, SIM = 0, 1, 2, 3, 4  # i32 rows
COUNT, START = 0, 1  # cell table rows
# Per-simulation float parameters.
(F_W, F_H, F_HK, F_M, F_RHO0, F_DT, F_CLAMP, F_EPS, F_TK, F_TN, F_DQW, F_REST, F_XSPH, F_VORT,
 F_VMAX, F_POLY6, F_SPIKY, F_WALL, F_RELAX) = range(19)
NF = 19
# Per-simulation int parameters.
I_N, I_OFF, I_ITERS, I_NX, I_NY, I_COFF, I_OB0, I_OBN, I_PU0, I_PUN = range(10)
NI = 10
# Status rows: first failing step (or NO_FAIL), kind, particle id, steps done, neighbours needed
# (0 when the table was wide enough).
S_FAIL, S_KIND, S_WHO, S_STEPS, S_NEED = range(5)
NO_FAIL = 2**31 - 1
KIND_NONFINITE, KIND_ESCAPED = 1, 2
NDIAG = 9  # columns of the diagnostics table

# Simulations up to this many particles each are stepped one per thread, many steps a launch
# (measured here: a lone 10^4-particle tank ran 1.3x faster that way, 10^5 1.6x slower).
PER_SIM_MAX = 20000
GRAVITY_CHUNK = 256  # steps per launch of the per-simulation driver
TASKS = 2048  # loop iterations the per-simulation driver spreads its simulations over

V1A = ti.types.ndarray(dtype=vec2, ndim=1)
V2A = ti.types.ndarray(dtype=vec2, ndim=2)
F1A = ti.types.ndarray(dtype=ti.f32, ndim=1)
F2A = ti.types.ndarray(dtype=ti.f32, ndim=2)
I1A = ti.types.ndarray(dtype=ti.i32, ndim=1)
I2A = ti.types.ndarray(dtype=ti.i32, ndim=2)


@ti.func
def nonfinite(v: vec2) -> bool:
    # Bit test instead of v != v: fast_math lets the compiler assume there are no NaNs.
    bx = ti.bit_cast(v.x, ti.u32) & ti.u32(0x7F800000)
    by = ti.bit_cast(v.y, ti.u32) & ti.u32(0x7F800000)
    return bx == ti.u32(0x7F800000) or by == ti.u32(0x7F800000)


@ti.func
def obstacle_box(obst: F2A, o: int, t: ti.f32):
    s = ti.sin(2.0 * math.pi * obst[o, 6] * t)
    c = ti.cos(2.0 * math.pi * obst[o, 6] * t)
    shift = vec2(obst[o, 4], obst[o, 5]) * s
    vel = vec2(obst[o, 4], obst[o, 5]) * (2.0 * math.pi * obst[o, 6] * c)
    return vec2(obst[o, 0], obst[o, 1]) + shift, vec2(obst[o, 2], obst[o, 3]) + shift, vel


@ti.func
def project(p: vec2, b: int, t: ti.f32, simf: F2A, simi: I2A, obst: F2A):
    """Move p out of the walls and obstacles; return it, the contact normal and the surface
    velocity (zero when there is no contact). Points exactly on a surface count as contact."""
    w, h = simf[b, F_W], simf[b, F_H]
    n = vec2(0.0, 0.0)
    u = vec2(0.0, 0.0)
    for o in range(simi[b, I_OB0], simi[b, I_OB0] + simi[b, I_OBN]):
        lo, hi, vel = obstacle_box(obst, o, t)
        if lo.x <= p.x and p.x <= hi.x and lo.y <= p.y and p.y <= hi.y:
            # Nearest face that opens into the tank (a face on a wall would push p out of it).
            inf = 3.0e38
            dl = p.x - lo.x if lo.x > 0.0 else inf
            dr = hi.x - p.x if hi.x < w else inf
            dd = p.y - lo.y if lo.y > 0.0 else inf
            du = hi.y - p.y if hi.y < h else inf
            m = ti.min(ti.min(dl, dr), ti.min(dd, du))
            if m < inf:
                u = vel
                if m == du:
                    p.y = hi.y
                    n = vec2(0.0, 1.0)
                elif m == dd:
                    p.y = lo.y
                    n = vec2(0.0, -1.0)
                elif m == dl:
                    p.x = lo.x
                    n = vec2(-1.0, 0.0)
                else:
                    p.x = hi.x
                    n = vec2(1.0, 0.0)
    if p.x <= 0.0:
        p.x = 0.0
        n = vec2(1.0, 0.0)
        u = vec2(0.0, 0.0)
    elif p.x >= w:
        p.x = w
        n = vec2(-1.0, 0.0)
        u = vec2(0.0, 0.0)
    if p.y <= 0.0:
        p.y = 0.0
        n = vec2(0.0, 1.0)
        u = vec2(0.0, 0.0)
    elif p.y >= h:
        p.y = h
        n = vec2(0.0, -1.0)
        u = vec2(0.0, 0.0)
    return p, n, u


@ti.func
def push_accel(p: vec2, b: int, t: ti.f32, simi: I2A, pushes: F2A) -> vec2:
    a = vec2(0.0, 0.0)
    for q in range(simi[b, I_PU0], simi[b, I_PU0] + simi[b, I_PUN]):
        if pushes[q, 0] <= t and t < pushes[q, 1]:
            d = p - vec2(pushes[q, 2], pushes[q, 3])
            r = d.norm()
            radius = pushes[q, 4]
            if 0.0 < r and r < radius:
                a += d * (pushes[q, 5] * (1.0 - r / radius) / r)
    return a


@ti.func
def half_plane(d: ti.f32, h: ti.f32):
    """Poly6 density (in units of rho0) of a half-plane of fluid at rest density whose edge is
    d away, and its derivative in d: 1/2 - 128/(35 pi) F(asin(d/h)) with F = int cos^8."""
    phi = 0.0
    dphi = 0.0
    if d < h:
        q = ti.max(d, 0.0) / h
        th = ti.asin(q)
        f = (35.0 * th / 128.0 + 7.0 / 32.0 * ti.sin(2.0 * th) + 7.0 / 128.0 * ti.sin(4.0 * th)
             + ti.sin(6.0 * th) / 96.0 + ti.sin(8.0 * th) / 1024.0)
        phi = 0.5 - 128.0 / (35.0 * math.pi) * f
        c = 1.0 - q * q
        dphi = -128.0 / (35.0 * math.pi) * c * c * c * ti.sqrt(c) / h
    return phi, dphi


@ti.func
def wall_density(p: vec2, b: int, simf: F2A):
    """Density the box walls lend a particle (sim.wall_density) and its gradient: each wall
    acts as fluid at rest density filling the half-plane beyond it, so particles near a wall
    see a full kernel instead of piling onto the wall line."""
    rho = 0.0
    grad = vec2(0.0, 0.0)
    if simf[b, F_WALL] > 0.0:
        hk = simf[b, F_HK]
        for k in ti.static(range(4)):
            d = 0.0
            nrm = vec2(0.0, 0.0)  # into the fluid
            if ti.static(k == 0):
                d, nrm = p.x, vec2(1.0, 0.0)
            elif ti.static(k == 1):
                d, nrm = simf[b, F_W] - p.x, vec2(-1.0, 0.0)
            elif ti.static(k == 2):
                d, nrm = p.y, vec2(0.0, 1.0)
            else:
                d, nrm = simf[b, F_H] - p.y, vec2(0.0, -1.0)
            phi, dphi = half_plane(d, hk)
            rho += phi
            grad += dphi * nrm
    return rho, grad


@ti.func
def cell_of(p: vec2, b: int, simf: F2A, simi: I2A):
    inv = 1.0 / simf[b, F_HK]
    cx = ti.min(ti.max(ti.cast(p.x * inv, ti.i32), 0), simi[b, I_NX] - 1)
    cy = ti.min(ti.max(ti.cast(p.y * inv, ti.i32), 0), simi[b, I_NY] - 1)
    return cx, cy


@ti.func
def fail(status: I2A, b: int, step: int, kind: int, who: int):
    old = ti.atomic_min(status[b, S_FAIL], step)
    if step < old:
        status[b, S_KIND] = kind
        status[b, S_WHO] = who


@ti.func
def ipow(x: ti.f32, e: int) -> ti.f32:
    """x**e for 0 <= e <= 15 by squaring: branch-free, so the neighbour loop still vectorises
    (ti.pow with a runtime exponent is a libm call per neighbour)."""
    r = 1.0
    sq = x
    for bit in ti.static(range(4)):
        r *= sq if (e >> bit) & 1 else 1.0
        sq *= sq
    return r


@ti.func
def span(b0: int, b1: int, simi: I2A):
    """Particles [lo, hi) and cells [c0, c1) of simulations b0 .. b1-1: each simulation's
    particles and cells are contiguous, before and after every sort."""
    last = b1 - 1
    return (simi[b0, I_OFF], simi[last, I_OFF] + simi[last, I_N], simi[b0, I_COFF],
            simi[last, I_COFF] + simi[last, I_NX] * simi[last, I_NY])


@ti.func
def begin_step(s: int, advance: int, b0: int, b1: int, width: int, vec: V2A, ids: I2A,
               cells: I2A, ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, status: I2A, gseq: V2A,
               obst: F2A, pushes: F2A) -> int:
    """Predict (or, with advance = 0, take the current positions), bin, gather into cell order
    and build the neighbour table (`width` slots per particle). Touches no persistent state (X,
    XPREV, ID, step counters), so it is simply redone, wider, when a particle has more than
    `width` neighbours: it returns the largest such count (0 when everything fitted)."""
    lo, hi, c0, c1 = span(b0, b1, simi)
    # 1. Predict and count particles per cell (the counts were left zeroed by the last bin).
    for b in range(b0, b1):
        status[b, S_NEED] = 0
    for i in range(lo, hi):
        b = ids[SIM, i]
        dt = simf[b, F_DT]
        t = ti.cast(status[b, S_STEPS], ti.f32) * dt
        x = vec[X, i]
        disp = (x - vec[XPREV, i]) * ti.cast(advance, ti.f32)
        vmax = simf[b, F_VMAX] * dt
        if vmax > 0.0 and disp.norm_sqr() > vmax * vmax:
            disp *= vmax / disp.norm()
        acc = (gseq[s, b] + push_accel(x, b, t, simi, pushes)) * ti.cast(advance, ti.f32)
        p, _n, _u = project(x + disp + acc * (dt * dt), b, t + dt, simf, simi, obst)
        vec[P1, i] = p
        cx, cy = cell_of(p, b, simf, simi)
        c = simi[b, I_COFF] + cy * simi[b, I_NX] + cx
        ids[CELL, i] = c
        ti.atomic_add(cells[COUNT, c], 1)
    # 2. Counting sort: prefix sum, scatter, then sort each cell (the scatter's order within a
    # cell depends on thread timing; sorting makes runs bit-identical).
    ti.loop_config(serialize=True)
    for c in range(c0, c1):
        if c == c0:
            cells[START, c0] = lo
        cells[START, c + 1] = cells[START, c] + cells[COUNT, c]
        cells[COUNT, c] = 0
    for i in range(lo, hi):
        c = ids[CELL, i]
        ids[PERM, cells[START, c] + ti.atomic_add(cells[COUNT, c], 1)] = i
    for c in range(c0, c1):
        first, end = cells[START, c], cells[START, c + 1]
        for k in range(first + 1, end):
            v = ids[PERM, k]
            j = k - 1
            while j >= first and ids[PERM, j] > v:
                ids[PERM, j + 1] = ids[PERM, j]
                j -= 1
            ids[PERM, j + 1] = v
        cells[COUNT, c] = 0  # ready for the next bin
    for k in range(lo, hi):
        i = ids[PERM, k]
        vec[XS, k] = vec[X, i]
        vec[P0, k] = vec[P1, i]
        ids[ID_NEW, k] = ids[ID, i]
    # 3. Neighbour table in one pass; the cells of a row are contiguous in sorted order, so each
    # of the 3 rows of the 3 x 3 block is one range of particles.
    for k in range(lo, hi):
        b = ids[SIM, k]
        p = vec[P0, k]
        h2 = simf[b, F_HK] * simf[b, F_HK]
        cx, cy = cell_of(p, b, simf, simi)
        nx, ny, coff = simi[b, I_NX], simi[b, I_NY], simi[b, I_COFF]
        x0, x1 = ti.max(cx - 1, 0), ti.min(cx + 2, nx)
        base = k * width
        m = 0
        for yy in range(ti.max(cy - 1, 0), ti.min(cy + 2, ny)):
            row = coff + yy * nx
            for j in range(cells[START, row + x0], cells[START, row + x1]):
                if j != k and (p - vec[P0, j]).norm_sqr() < h2:
                    if m < width:
                        nbr[base + m] = j
                    m += 1
        ncount[k] = m
        if m > width:
            ti.atomic_max(status[b, S_NEED], m)
    need = 0
    ti.loop_config(serialize=True)
    for b in range(b0, b1):
        need = ti.max(need, status[b, S_NEED])
    return need


@ti.func
def jacobi_iteration(it: int, b0: int, b1: int, width: int, vec: V2A, sca: F2A, ids: I2A,
                     ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, status: I2A, obst: F2A):
    """One Jacobi pass on the density constraint, from P0/P1 into the other (ping-pong)."""
    src = P0 + it % 2
    dst = P1 - it % 2
    lo, hi, _c0, _c1 = span(b0, b1, simi)
    for k in range(lo, hi):
        b = ids[SIM, k]
        if it < simi[b, I_ITERS]:
            hk = simf[b, F_HK]
            h2 = hk * hk
            m_rho0 = simf[b, F_M] / simf[b, F_RHO0]
            c6, cs = simf[b, F_POLY6], simf[b, F_SPIKY] * m_rho0
            p = vec[src, k]
            rho = poly6(0.0, h2, c6)
            gsum = vec2(0.0, 0.0)
            g2 = 0.0
            base = k * width
            for q in range(ncount[k]):
                d = p - vec[src, nbr[base + q]]
                r2 = d.norm_sqr()
                rho += poly6(r2, h2, c6)
                g = spiky_grad(d, ti.sqrt(r2), hk, cs)
                gsum += g
                g2 += g.norm_sqr()
            wall, gwall = wall_density(p, b, simf)
            gsum += gwall
            c = ti.max(rho * m_rho0 + wall - 1.0, simf[b, F_CLAMP])
            sca[LAMBDA, k] = -c / (g2 + gsum.norm_sqr() + simf[b, F_EPS])
    for k in range(lo, hi):
        b = ids[SIM, k]
        p = vec[src, k]
        if it < simi[b, I_ITERS]:
            hk = simf[b, F_HK]
            h2 = hk * hk
            c6, cs = simf[b, F_POLY6], simf[b, F_SPIKY]
            tk, dqw = simf[b, F_TK], simf[b, F_DQW]
            tn = ti.cast(simf[b, F_TN], ti.i32)
            lam = sca[LAMBDA, k]
            dx = vec2(0.0, 0.0)
            base = k * width
            for q in range(ncount[k]):
                j = nbr[base + q]
                d = p - vec[src, j]
                r2 = d.norm_sqr()
                scorr = -tk * ipow(poly6(r2, h2, c6) * dqw, tn)
                dx += (lam + sca[LAMBDA, j] + scorr) * spiky_grad(d, ti.sqrt(r2), hk, cs)
            _w, gwall = wall_density(p, b, simf)
            p += (dx * (simf[b, F_M] / simf[b, F_RHO0]) + lam * gwall) * simf[b, F_RELAX]
            if nonfinite(p):
                fail(status, b, status[b, S_STEPS] + 1, KIND_NONFINITE, ids[ID_NEW, k])
            t1 = ti.cast(status[b, S_STEPS] + 1, ti.f32) * simf[b, F_DT]
            p, _n, _u = project(p, b, t1, simf, simi, obst)
        vec[dst, k] = p


@ti.func
def finish_step(b0: int, b1: int, max_iters: int, width: int, vec: V2A, sca: F2A, ids: I2A,
                ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, status: I2A, obst: F2A):
    """Velocities (vorticity needs every omega first, then XSPH and wall restitution), and commit
    the step into X, XPREV, ID and the step counters."""
    fin = P0 + max_iters % 2
    lo, hi, _c0, _c1 = span(b0, b1, simi)
    for k in range(lo, hi):
        b = ids[SIM, k]
        sca[OMEGA, k] = 0.0
        if simf[b, F_VORT] > 0.0:
            inv_dt = 1.0 / simf[b, F_DT]
            hk, cs = simf[b, F_HK], simf[b, F_SPIKY]
            vk = (vec[fin, k] - vec[XS, k]) * inv_dt
            w = 0.0
            base = k * width
            for q in range(ncount[k]):
                j = nbr[base + q]
                d = vec[fin, k] - vec[fin, j]
                g = spiky_grad(d, d.norm(), hk, cs)
                dv = (vec[fin, j] - vec[XS, j]) * inv_dt - vk
                w += dv.x * g.y - dv.y * g.x  # (v_j - v_k) x grad_k W, z component
            sca[OMEGA, k] = w * simf[b, F_M] / simf[b, F_RHO0]
    for k in range(lo, hi):
        b = ids[SIM, k]
        dt = simf[b, F_DT]
        p = vec[fin, k]
        v = (p - vec[XS, k]) / dt
        xsph, vort = simf[b, F_XSPH], simf[b, F_VORT]
        if xsph > 0.0 or vort > 0.0:
            hk = simf[b, F_HK]
            c6, cs = simf[b, F_POLY6], simf[b, F_SPIKY]
            dv = vec2(0.0, 0.0)
            eta = vec2(0.0, 0.0)
            base = k * width
            for q in range(ncount[k]):
                j = nbr[base + q]
                d = p - vec[fin, j]
                r2 = d.norm_sqr()
                vj = (vec[fin, j] - vec[XS, j]) / dt
                dv += (vj - v) * poly6(r2, hk * hk, c6)
                eta += ti.abs(sca[OMEGA, j]) * spiky_grad(d, ti.sqrt(r2), hk, cs)
            v += dv * (xsph * simf[b, F_M] / simf[b, F_RHO0])
            # Confinement pushes along N x omega, N pointing up the |omega| gradient.
            if vort > 0.0 and eta.norm_sqr() > 1e-20:
                nrm = eta.normalized()
                w = sca[OMEGA, k]
                v += vort * dt * vec2(nrm.y * w, -nrm.x * w)
        t1 = ti.cast(status[b, S_STEPS] + 1, ti.f32) * dt
        p, nrm, u = project(p, b, t1, simf, simi, obst)
        vn = (v - u).dot(nrm)
        if vn < 0.0:
            v -= (1.0 + simf[b, F_REST]) * vn * nrm
        vmax = simf[b, F_VMAX]
        if vmax > 0.0 and v.norm_sqr() > vmax * vmax:
            v *= vmax / v.norm()
        if nonfinite(p) or nonfinite(v):
            fail(status, b, status[b, S_STEPS] + 1, KIND_NONFINITE, ids[ID_NEW, k])
        elif p.x < 0.0 or p.x > simf[b, F_W] or p.y < 0.0 or p.y > simf[b, F_H]:
            fail(status, b, status[b, S_STEPS] + 1, KIND_ESCAPED, ids[ID_NEW, k])
        vec[X, k] = p
        vec[XPREV, k] = p - v * dt
        ids[ID, k] = ids[ID_NEW, k]
    for b in range(b0, b1):
        status[b, S_STEPS] += 1


# Two drivers. Large simulations: one launch per phase, parallel over particles, because Taichi
# parallelises only a kernel's outermost loops (an iteration loop around the particle loops would
# serialise them). Small ones: one launch for many steps, parallel over simulations, each
# simulation stepped serially on one thread with its particles in cache and no barrier between
# phases (thread-pool start-up costs more than a 128-particle phase).
@ti.kernel
def begin_parallel(advance: int, nsim: int, width: int, vec: V2A, ids: I2A, cells: I2A,
                   ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, status: I2A, gseq: V2A,
                   obst: F2A, pushes: F2A) -> int:
    return begin_step(0, advance, 0, nsim, width, vec, ids, cells, ncount, nbr, simf, simi,
                      status, gseq, obst, pushes)


@ti.kernel
def iterate_parallel(it: int, nsim: int, width: int, vec: V2A, sca: F2A, ids: I2A,
                     ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, status: I2A, obst: F2A):
    jacobi_iteration(it, 0, nsim, width, vec, sca, ids, ncount, nbr, simf, simi, status, obst)


@ti.func
def count_failed(nsim: int, status: I2A) -> int:
    failed = 0
    ti.loop_config(serialize=True)
    for b in range(nsim):
        if status[b, S_FAIL] != NO_FAIL:
            failed += 1
    return failed


@ti.kernel
def finish_parallel(nsim: int, max_iters: int, width: int, vec: V2A, sca: F2A, ids: I2A,
                    ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, status: I2A,
                    obst: F2A) -> int:
    finish_step(0, nsim, max_iters, width, vec, sca, ids, ncount, nbr, simf, simi, status, obst)
    return count_failed(nsim, status)


@ti.kernel
def steps_per_sim(spread: int, base: int, target: int, nsim: int, width: int, vec: V2A,
                  sca: F2A, ids: I2A, cells: I2A, ncount: I1A, nbr: I1A, simf: F2A, simi: I2A,
                  status: I2A, gseq: V2A, obst: F2A, pushes: F2A) -> ti.types.vector(2, ti.i32):
    """Step every simulation from its step count up to `target` (gravity row = step - base).
    A simulation whose neighbour table is too narrow stops short (status S_NEED says how wide
    it must be) and is resumed by the next call. Returns (simulations failed, width needed)."""
    ti.loop_config(block_dim=1)
    for task in range(nsim * spread):
        b = task // spread
        while task % spread == 0 and status[b, S_STEPS] < target:
            need = begin_step(status[b, S_STEPS] - base, 1, b, b + 1, width, vec, ids, cells,
                              ncount, nbr, simf, simi, status, gseq, obst, pushes)
            if need > 0:
                break
            iters = simi[b, I_ITERS]
            for it in range(iters):
                jacobi_iteration(it, b, b + 1, width, vec, sca, ids, ncount, nbr, simf, simi,
                                 status, obst)
            finish_step(b, b + 1, iters, width, vec, sca, ids, ncount, nbr, simf, simi, status,
                        obst)
    need = 0
    ti.loop_config(serialize=True)
    for b in range(nsim):
        need = ti.max(need, status[b, S_NEED])
    return ti.Vector([count_failed(nsim, status), need])


@ti.func
def measure_state(b0: int, b1: int, width: int, vec: V2A, sca: F2A, ids: I2A, ncount: I1A,
                  nbr: I1A, simf: F2A, simi: I2A, obst: F2A, status: I2A, out: F2A, dens: F1A):
    """Per-simulation diagnostics of the current state, summed in a fixed order. Expects the
    neighbour table of the current positions (begin_step with advance = 0: sorted copies in P0)."""
    lo, hi, _c0, _c1 = span(b0, b1, simi)
    for k in range(lo, hi):
        b = ids[SIM, k]
        hk = simf[b, F_HK]
        c6 = simf[b, F_POLY6]
        p = vec[P0, k]
        rho = poly6(0.0, hk * hk, c6)
        for q in range(ncount[k]):
            rho += poly6((p - vec[P0, nbr[k * width + q]]).norm_sqr(), hk * hk, c6)
        wall, _g = wall_density(p, b, simf)
        rho = rho * simf[b, F_M] + wall * simf[b, F_RHO0]
        sca[DENS, k] = rho
        dens[ids[ID_NEW, k]] = rho
    ti.loop_config(serialize=True)
    for k in range(lo, hi):
        b = ids[SIM, k]
        if k == simi[b, I_OFF]:
            for c in ti.static(range(NDIAG)):
                out[b, c] = 0.0
        err = sca[DENS, k] / simf[b, F_RHO0] - 1.0
        compression = ti.max(err, 0.0)
        out[b, 0] += compression
        out[b, 1] = ti.max(out[b, 1], compression)
        out[b, 6] += sca[DENS, k] / simf[b, F_RHO0]
        out[b, 7] = ti.max(out[b, 7], ti.abs(err))
        dt = simf[b, F_DT]
        p = vec[X, k]
        v = (p - vec[XPREV, k]) / dt
        out[b, 2] += 0.5 * simf[b, F_M] * v.norm_sqr()
        t = ti.cast(status[b, S_STEPS], ti.f32) * dt
        _p, nrm, _u = project(p, b, t, simf, simi, obst)
        if nrm.norm_sqr() > 0.0:
            out[b, 3] += 1.0
        out[b, 4] += p.x
        out[b, 5] += p.y
        out[b, 8] += ti.cast(ncount[k], ti.f32)


@ti.kernel
def measure_parallel(nsim: int, width: int, vec: V2A, sca: F2A, ids: I2A, ncount: I1A,
                     nbr: I1A, simf: F2A, simi: I2A, obst: F2A, status: I2A, out: F2A,
                     dens: F1A):
    measure_state(0, nsim, width, vec, sca, ids, ncount, nbr, simf, simi, obst, status, out,
                  dens)


@ti.kernel
def measure_per_sim(spread: int, nsim: int, width: int, vec: V2A, sca: F2A, ids: I2A,
                    ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, obst: F2A, status: I2A,
                    out: F2A, dens: F1A):
    ti.loop_config(block_dim=1)
    for task in range(nsim * spread):
        b = task // spread
        if task % spread == 0:
            measure_state(b, b + 1, width, vec, sca, ids, ncount, nbr, simf, simi, obst, status,
                          out, dens)


@ti.kernel
def export_state(n: int, vec: V2A, ids: I2A, simf: F2A, x: V1A, v: V1A):
    """Positions and velocities in scene order, straight into numpy arrays (one launch instead
    of a copy of every table and a numpy scatter)."""
    for k in range(n):
        i = ids[ID, k]
        x[i] = vec[X, k]
        v[i] = (vec[X, k] - vec[XPREV, k]) / simf[ids[SIM, k], F_DT]


@ti.kernel
def begin_per_sim(spread: int, advance: int, nsim: int, width: int, vec: V2A, ids: I2A,
                  cells: I2A, ncount: I1A, nbr: I1A, simf: F2A, simi: I2A, status: I2A,
                  gseq: V2A, obst: F2A, pushes: F2A) -> int:
    ti.loop_config(block_dim=1)
    for task in range(nsim * spread):
        b = task // spread
        if task % spread == 0:
            begin_step(0, advance, b, b + 1, width, vec, ids, cells, ncount, nbr, simf, simi,
                       status, gseq, obst, pushes)
    need = 0
    ti.loop_config(serialize=True)
    for b in range(nsim):
        need = ti.max(need, status[b, S_NEED])
    return need


@dataclass(frozen=True)
class Diagnostics:
    """State of one simulation after the last step. Densities are measured afresh from the
    positions. `compression_*` is the violated part of the constraint, max(rho/rho0 - 1, 0): PBF
    enforces rho <= rho0, and free-surface particles sit below rest density by design."""

    step: int
    time: float
    compression_mean: float
    compression_max: float
    density_mean: float  # mean rho/rho0 over all particles (surface included)
    abs_error_max: float  # max |rho/rho0 - 1| over all particles (surface included)
    kinetic_energy: float
    on_wall: int  # particles touching a wall or an obstacle
    center_of_mass: tuple[float, float]
    iterations: int
    neighbours_mean: float  # particles within h, per particle

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


class Simulation:
    """B simulations advanced together (B = 1 for `Simulation(config)`).

    >>> sim = Simulation(Config())
    >>> sim.step(100); sim.positions().shape
    (128, 2)
    """

    def __init__(self, configs, *, arch: str | None = None, driver: str | None = None):
        """`driver`: "per_sim" (each simulation on one thread, many steps a launch) or
        "parallel" (every phase parallel over all particles); default: per_sim when every
        simulation has at most PER_SIM_MAX particles. Both give the same physics."""
        configs = list(configs) if isinstance(configs, (list, tuple)) else [configs]
        if not configs:
            raise ValueError("Simulation needs at least one config")
        self.configs = configs
        runtime.init(arch or configs[0].sim.arch)
        self.nsim = len(configs)
        starts = [initial_positions(c) for c in configs]
        self.counts = np.array([len(p) for p in starts], np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)]).astype(np.int64)
        self.n = int(self.offsets[-1])
        simf = np.zeros((self.nsim, NF), np.float32)
        simi = np.zeros((self.nsim, NI), np.int32)
        obst, pushes = [], []
        coff = 0
        for b, c in enumerate(configs):
            s = c.sim
            hk = s.h
            nx = max(1, math.ceil(s.box[0] / hk - 1e-6))
            ny = max(1, math.ceil(s.box[1] / hk - 1e-6))
            w_dq = poly6_coef(hk) * (hk * hk - (s.tensile_dq * hk) ** 2) ** 3
            simf[b] = [s.box[0], s.box[1], hk, s.mass, s.rest_density, s.dt, s.clamp, s.eps,
                       s.tensile_k, s.tensile_n, 1.0 / w_dq, s.restitution, s.xsph, s.vorticity,
                       s.max_speed, poly6_coef(hk), spiky_coef(hk), float(s.wall_density),
                       s.relaxation]
            simi[b] = [self.counts[b], self.offsets[b], s.iterations, nx, ny, coff,
                       len(obst), len(c.scene.obstacles), len(pushes),
                       len(c.interaction.pushes)]
            coff += nx * ny
            obst += [[*o.lower, *o.upper, *o.amplitude, o.frequency, 0.0]
                     for o in c.scene.obstacles]
            pushes += [[p.t0, p.t1, *p.center, p.radius, p.strength]
                       for p in c.interaction.pushes]
        self.ncell = coff
        self.max_iters = int(simi[:, I_ITERS].max())
        if driver not in (None, "per_sim", "parallel"):
            raise ValueError(f"driver {driver!r} is not per_sim or parallel")
        self._per_sim = (driver == "per_sim" if driver
                         else int(self.counts.max()) <= PER_SIM_MAX)
        # Taichi runs a parallel loop of <= 512 iterations on one thread, and balances a few
        # thousand well: the per-simulation loop gets idle iterations between simulations.
        self._spread = 1 if self.nsim == 1 else -(-TASKS // self.nsim)

        self._vec = ti.ndarray(vec2, (5, self.n))
        self._sca = ti.ndarray(ti.f32, (3, self.n))
        self._ids = ti.ndarray(ti.i32, (5, self.n))
        self._cells = ti.ndarray(ti.i32, (2, self.ncell + 1))
        self._ncount = ti.ndarray(ti.i32, (self.n,))
        self._simf = _upload(ti.f32, simf)
        self._simi = _upload(ti.i32, simi)
        self._obst = _upload(ti.f32, np.array(obst or [[0.0] * 8], np.float32))
        self._pushes = _upload(ti.f32, np.array(pushes or [[0.0] * 6], np.float32))
        self._status = _upload(ti.i32, np.tile(np.array([NO_FAIL, 0, -1, 0, 0], np.int32),
                                               (self.nsim, 1)))
        self._failed = 0
        # Room for a fluid at rest density (pi h^2 / spacing^2 neighbours); a compressed start
        # widens the table on its first step, and it never narrows.
        rest = max(math.pi * c.sim.h**2 * c.sim.rest_density / c.sim.mass for c in configs)
        self._width = 0
        self._widen(int(rest * 1.3) + 4)

        pos = np.concatenate(starts, axis=0).astype(np.float32)
        state = np.zeros((5, self.n, 2), np.float32)
        state[X] = pos
        state[XPREV] = pos
        self._vec.from_numpy(state)
        ids = np.zeros((5, self.n), np.int32)
        ids[ID] = np.arange(self.n)
        ids[SIM] = np.repeat(np.arange(self.nsim), self.counts)
        self._ids.from_numpy(ids)
        self._gravity = np.zeros((self.nsim, 2), np.float32)
        for b, c in enumerate(configs):
            self._gravity[b] = c.gravity.magnitude * direction(c.gravity.angle)
        self._steps = 0
        self._cache: dict = {}

    # --- stepping ----------------------------------------------------------------------------

    def set_gravity(self, gx: float, gy: float, sim: int | None = None) -> None:
        """Gravity (sim units/s^2, y-up) used by the following steps; for all sims or one."""
        if sim is None:
            self._gravity[:] = (gx, gy)
        else:
            self._gravity[sim] = (gx, gy)

    def step(self, n: int = 1, gravity: np.ndarray | None = None) -> None:
        """Advance every simulation by n steps. `gravity`, if given, is one vector per step:
        shape (n, 2) for all sims or (n, B, 2) per sim; it overrides set_gravity for these steps
        and the last row becomes the current gravity."""
        if n <= 0:
            return
        if gravity is None:
            g = np.broadcast_to(self._gravity, (n, self.nsim, 2))
        else:
            g = np.asarray(gravity, np.float32)
            g = np.broadcast_to(g.reshape(n, 1, 2) if g.ndim == 2 else g, (n, self.nsim, 2))
            self._gravity[:] = g[-1]
        # Handed to the kernels as it is (numpy arrays pass without a copy), one row per step.
        g = np.ascontiguousarray(g, np.float32)
        done = 0
        while done < n:
            if self._per_sim:
                chunk = g[done:done + GRAVITY_CHUNK]
                failed, need = steps_per_sim(self._spread, self._steps,
                                             self._steps + len(chunk), *self._args(chunk))
                ran = 0 if need > 0 else len(chunk)  # a sim that stopped short resumes next call
            else:
                ran, need, failed = self._step_parallel(g[done:done + 1])
            done += int(ran)
            self._steps += int(ran)
            self._failed = int(failed)
            if need > 0:
                self._widen(need + 2)
        self._cache.clear()
        if self._failed and self.nsim == 1:
            raise SimulationError(self.failure(0), step=int(self._status.to_numpy()[0, S_FAIL]))

    def _args(self, gravity: np.ndarray):
        return (self.nsim, self._width, self._vec, self._sca, self._ids, self._cells,
                self._ncount, self._nbr, self._simf, self._simi, self._status, gravity,
                self._obst, self._pushes)

    def _begin(self, advance: int, gravity: np.ndarray | None = None) -> int:
        if gravity is None:
            gravity = np.zeros((1, self.nsim, 2), np.float32)
        kernel = (functools.partial(begin_per_sim, self._spread) if self._per_sim
                  else begin_parallel)
        return kernel(advance, self.nsim, self._width, self._vec, self._ids, self._cells,
                      self._ncount, self._nbr, self._simf, self._simi, self._status, gravity,
                      self._obst, self._pushes)

    def neighbour_lists(self, sim: int = 0) -> list[np.ndarray]:
        """For each particle (scene order), the particles within h of it (scene order, sorted),
        from binning the current positions with the solver's own search."""
        self._bin_current()
        k_of = np.empty(self.n, np.int64)
        k_of[self._ids.to_numpy()[ID_NEW]] = np.arange(self.n)
        sorted_ids = self._ids.to_numpy()[ID_NEW]
        count, nbr = self._ncount.to_numpy(), self._nbr.to_numpy().reshape(self.n, self._width)
        r = self._range(sim)
        out = []
        for i in range(r.start, r.stop):
            k = k_of[i]
            out.append(np.sort(sorted_ids[nbr[k, :count[k]]]) - r.start)
        return out

    def _step_parallel(self, gravity: np.ndarray):
        need = self._begin(1, gravity)
        if need > 0:
            return 0, need, self._failed
        common = (self._width, self._vec, self._sca, self._ids, self._ncount, self._nbr,
                  self._simf, self._simi, self._status, self._obst)
        for it in range(self.max_iters):
            iterate_parallel(it, self.nsim, *common)
        return 1, 0, finish_parallel(self.nsim, self.max_iters, *common)

    def _widen(self, width: int) -> None:
        self._width = width
        self._nbr = ti.ndarray(ti.i32, (self.n * width,))


    def failure(self, sim: int = 0) -> str | None:
        """Why simulation `sim` failed (None if it did not)."""
        status = self._status.to_numpy()
        step, kind, who = (int(v) for v in status[sim, :3])
        if step == NO_FAIL:
            return None
        who -= int(self.offsets[sim])  # the index in this simulation's scene, not the batch's
        t = step * float(self.configs[sim].sim.dt)
        what = ("a position or velocity became NaN/inf" if kind == KIND_NONFINITE
                else "a particle left the box")
        return f"simulation diverged at step {step} (t = {t:.4g} s): {what} (particle {who})"

    def failed(self) -> np.ndarray:
        """Boolean per simulation: has it failed?"""
        if not self._failed:
            return np.zeros(self.nsim, bool)
        return self._status.to_numpy()[:, S_FAIL] != NO_FAIL

    # --- reading state -----------------------------------------------------------------------

    @property
    def time(self) -> float:
        return self._steps * float(self.configs[0].sim.dt)

    @property
    def steps(self) -> int:
        return self._steps

    def times(self) -> np.ndarray:
        return np.array([self._steps * c.sim.dt for c in self.configs])

    def _state(self):
        if "state" not in self._cache:
            x = np.empty((self.n, 2), np.float32)
            v = np.empty((self.n, 2), np.float32)
            export_state(self.n, self._vec, self._ids, self._simf, x, v)
            self._cache["state"] = (x, v)
        return self._cache["state"]

    def _range(self, sim: int) -> slice:
        return slice(int(self.offsets[sim]), int(self.offsets[sim + 1]))

    def set_state(self, positions: np.ndarray, velocities: np.ndarray | None = None,
                  sim: int = 0) -> None:
        """Replace simulation `sim`'s particles (scene order, (N, 2), y-up) and velocities
        (default: at rest), e.g. to release a settled column in another tank. Positions must
        lie in the box; the particle count is fixed at construction."""
        r = self._range(sim)
        pos = np.asarray(positions, np.float32)
        vel = np.zeros_like(pos) if velocities is None else np.asarray(velocities, np.float32)
        n = r.stop - r.start
        if pos.shape != (n, 2) or vel.shape != (n, 2):
            raise ValueError(f"set_state: simulation {sim} has {n} particles: positions and "
                             f"velocities must be ({n}, 2), got {pos.shape} and {vel.shape}")
        w, h = self.configs[sim].sim.box
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            raise ValueError("set_state: positions and velocities must be finite")
        if (pos < 0).any() or (pos[:, 0] > w).any() or (pos[:, 1] > h).any():
            raise ValueError(f"set_state: positions must lie in the {w:g} x {h:g} box")
        state = self._vec.to_numpy()
        ids = self._ids.to_numpy()[ID]
        k = np.flatnonzero((ids >= r.start) & (ids < r.stop))
        scene = ids[k] - r.start
        state[X, k] = pos[scene]
        state[XPREV, k] = pos[scene] - vel[scene] * np.float32(self.configs[sim].sim.dt)
        self._vec.from_numpy(state)
        self._cache.clear()

    def positions(self, sim: int = 0) -> np.ndarray:
        """(N, 2) float32 positions of simulation `sim`, in the scene's particle order."""
        return self._state()[0][self._range(sim)].copy()

    def velocities(self, sim: int = 0) -> np.ndarray:
        """(N, 2) float32 velocities (x - x_prev) / dt."""
        return self._state()[1][self._range(sim)].copy()

    def densities(self, sim: int = 0) -> np.ndarray:
        """(N,) float32 densities measured at the current positions."""
        self._measure()
        dens = self._cache["dens"]
        return dens[self._range(sim)].copy()

    def _bin_current(self) -> None:
        """Neighbour list of the current positions (into the step's scratch arrays)."""
        while (need := self._begin(0)) > 0:
            self._widen(need + 2)

    def _measure(self) -> None:
        if "diag" in self._cache:
            return
        self._bin_current()
        kernel = (functools.partial(measure_per_sim, self._spread) if self._per_sim
                  else measure_parallel)
        dens = np.empty(self.n, np.float32)
        diag = np.empty((self.nsim, NDIAG), np.float32)
        kernel(self.nsim, self._width, self._vec, self._sca, self._ids, self._ncount, self._nbr,
               self._simf, self._simi, self._obst, self._status, diag, dens)
        self._cache["dens"] = dens
        self._cache["diag"] = diag.astype(np.float64)

    def diagnostics(self, sim: int = 0) -> Diagnostics:
        self._measure()
        d = [float(v) for v in self._cache["diag"][sim]]
        n = float(self.counts[sim])
        return Diagnostics(
            step=self._steps, time=self._steps * float(self.configs[sim].sim.dt),
            compression_mean=d[0] / n, compression_max=d[1], density_mean=d[6] / n,
            abs_error_max=d[7], kinetic_energy=d[2], on_wall=int(d[3]),
            center_of_mass=(d[4] / n, d[5] / n), iterations=int(self.configs[sim].sim.iterations),
            neighbours_mean=d[8] / n)

    def memory_bytes(self) -> int:
        """Bytes held by this simulation's Taichi arrays."""
        arrays = [self._vec, self._sca, self._ids, self._cells, self._ncount, self._nbr,
                  self._simf, self._simi, self._obst, self._pushes, self._status]
        return sum(int(np.prod(a.shape)) * 4 * (2 if a is self._vec else 1) for a in arrays)


def _upload(dtype, array: np.ndarray):
    a = ti.ndarray(dtype, array.shape)
    a.from_numpy(array)
    return a
