"""The phases of a PBF step, as Taichi functions over the particles of simulations b0 .. b1-1.

A step (docs/physics.md):
  predict   x* = x + (x - x_prev) + (g + pushes) dt^2, projected onto the boundaries;
  pass      `iterations` times: refresh the neighbour list if it may be stale (lists.py), then
            the density constraint's lambda, then the position corrections (Jacobi: applied
            together into the other buffer of a ping-pong pair), projected onto the boundaries;
  finish    velocities, vorticity, XSPH, wall reflection, viscous decay; commit x and x_prev.

Every phase is written once: inside a kernel's top level its loops run in parallel over
particles (the parallel driver), inside a per-simulation loop they run serially on one thread
(the per-simulation driver). Arguments come in one order everywhere:
  st, ids, nbr, cells, simf, simi
(`simf` holds the simulations' parameter rows, then the obstacles', then the pushes').
"""

import taichi as ti

from .arrays import F2A, I1A, I2A, V2A, get, iparam, param, put, span, switched_off, time_of
from .boundaries import lent_density, project, push_accel, reflect, touching
from .lists import (
    LIST_MARGIN,
    flag_if_outran,
    fold_neighbours,
    fold_pairs,
    reset_flags,
    scan_cells,
    steer_skin,
)
from .sph import ipow, poly6, spiky_grad, spiky_grad_inside, vec2
from .tables import (
    DELTA_BITS,
    DIAG,
    EXP_MAX,
    EXP_MIN,
    IDS,
    INT,
    KIND_ESCAPED,
    KIND_NONFINITE,
    PARAM,
    STATE,
)
from .team import block, by_one, meet, not_teamed

# What each neighbour-loop body reads, by name (lists.fold_neighbours hands it through).
PairArgs = ti.types.struct(h=ti.f32, h2=ti.f32, poly6=ti.f32, spiky=ti.f32)
LambdaArgs = ti.types.struct(h=ti.f32, h2=ti.f32, poly6=ti.f32, spiky=ti.f32, m_rho0=ti.f32,
                             fixed_rho=ti.f32, fixed_grad=ti.f32, fixed_grad2=ti.f32,
                             fixed_grad2_rel=ti.f32)
DeltaArgs = ti.types.struct(h=ti.f32, h2=ti.f32, poly6=ti.f32, spiky=ti.f32, lam_k=ti.f32,
                            tensile_k=ti.f32, inv_w_dq=ti.f32, tensile_n=ti.i32,
                            fixed_dx=ti.f32, m_rho0=ti.f32)
FlowArgs = ti.types.struct(h=ti.f32, h2=ti.f32, poly6=ti.f32, spiky=ti.f32, inv_dt=ti.f32,
                           v_k=vec2)
CollectArgs = ti.types.struct(h2=ti.f32, slots=ti.i32)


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


# --- predict ---------------------------------------------------------------------------------

@ti.func
def predict(s: int, b0: int, b1: int, me: ti.template(), st: F2A, ids: I2A, cells: I1A,
            simf: F2A, simi: I2A, gseq: V2A):
    """x* into row a (gravity of this step: gseq[s, b]), flagging the lists it outran (me:
    team.py)."""
    lo, hi = span(b0, b1, simi)
    lo, hi = block(lo, hi, me)
    if ti.static(not_teamed(me)):  # a team's were reset by the last finish, or at its launch
        reset_pass(0, b0, b1, cells, simi)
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
        acc = gseq[s, b] + push_accel(x, b, t, simf, simi)
        p = project(x + disp + acc * (dt * dt), b, t + dt, simf, simi)
        put(st, STATE.ax, k, p)
        flag_if_outran(0, p, k, b, st, simf, simi)
    meet(me, cells)


# --- the Jacobi pass -------------------------------------------------------------------------

# The Jacobi pass's neighbour sums are fixed-point integers: each term, scaled by a power of two
# so that it is at most 2^LAMBDA_BITS (the lambda loop) or 2^DELTA_BITS (the correction loop),
# is truncated to an int64, and integer sums are exact in any order. With fast_math, LLVM
# vectorises the table loop and reassociates float sums, in different ways in different
# kernels (docs/performance.md); exact sums make the result independent of that, of the driver,
# and of whether a particle's neighbours come from the table or from a cell scan. The lambda
# loop's terms have fixed bounds (W and |grad W| at r = 0); the correction's bound follows the
# largest |lambda| of the pass, which can be far above a typical term.
Fixed4 = ti.types.vector(4, ti.i64)
Fixed2 = ti.types.vector(2, ti.i64)


@ti.func
def fixed64(v: ti.f32, scale: ti.f32) -> ti.i64:
    return ti.cast(v * scale, ti.i64)


@ti.func
def pow2(e: int) -> ti.f32:
    """2^e as a float32, exactly, from its bits."""
    return ti.bit_cast((ti.min(ti.max(e, EXP_MIN), EXP_MAX) + 127) << 23, ti.f32)


@ti.func
def lambda_terms(k: int, j: int, src: int, st: F2A, ids: I2A, c) -> Fixed4:
    """Density, gradient and squared-gradient terms of pair (k, j), fixed point (c: LambdaArgs,
    spiky times m/rho0)."""
    d = get(st, src, k) - get(st, src, j)
    r2 = d.norm_sqr()
    terms = Fixed4(0, 0, 0, 0)
    if r2 < c.h2:  # list entries out to h (1 + skin): most of the loop is this test
        # c.spiky carries the gradient's fixed-point scale (a power of two, so the terms are
        # exactly those of the unscaled gradient times it).
        g = vec2(0.0, 0.0)
        if r2 > 0.0:  # a coincident pair has no gradient
            g = spiky_grad_inside(d, ti.sqrt(r2), c.h, c.spiky)
        terms = Fixed4(fixed64(poly6(r2, c.h2, c.poly6), c.fixed_rho), ti.cast(g.x, ti.i64),
                       ti.cast(g.y, ti.i64), fixed64(g.norm_sqr(), c.fixed_grad2_rel))
    return terms


@ti.func
def delta_terms(k: int, j: int, src: int, st: F2A, ids: I2A, c) -> Fixed2:
    """Position correction (x, y) of pair (k, j) and the coincident-pair push along +x, fixed
    point (c: DeltaArgs)."""
    d = get(st, src, k) - get(st, src, j)
    r2 = d.norm_sqr()
    pair = c.lam_k + st[STATE.lam, j]
    terms = Fixed2(0, 0)
    if r2 == 0.0:
        # Exactly coincident (clamped into the same corner): the gradient is zero, so the
        # reference pushes the lower id along +x.
        if ids[IDS.id, k] < ids[IDS.id, j]:
            terms[0] = fixed64(pair, c.fixed_dx)
    elif r2 < c.h2:
        scorr = -c.tensile_k * ipow(poly6(r2, c.h2, c.poly6) * c.inv_w_dq, c.tensile_n)
        r = ti.sqrt(r2)
        g = spiky_grad_inside(d, r, c.h, c.spiky)  # 0 < r2 < h^2 here
        # A select that every pair here passes, kept on purpose: without it fast_math
        # reassociates the gradient into the product below, and differently where tensile_k
        # is compiled in (a batch member would then differ from the same run alone).
        g = g if r > 0.0 else vec2(0.0, 0.0)
        terms[0] = fixed64((pair + scorr) * g.x, c.fixed_dx)
        terms[1] = fixed64((pair + scorr) * g.y, c.fixed_dx)
    return terms


@ti.func
def lambda_exp(bits: int) -> int:
    """An exponent e with |lambda| < 2^e for every lambda up to the float with these bits."""
    return (bits >> 23) - 127 + 1


@ti.func
def lambda_args(known: ti.template(), b: int, simf: F2A):
    """What the lambda loop's terms read (known: the batch's constants, tables.constants)."""
    h = param(known, b, PARAM.h, simf)
    m_rho0 = param(known, b, PARAM.mass, simf) / param(known, b, PARAM.rest_density, simf)
    fixed_grad = param(known, b, PARAM.fixed_grad, simf)
    return LambdaArgs(h=h, h2=h * h, poly6=param(known, b, PARAM.poly6, simf),
                      spiky=param(known, b, PARAM.spiky, simf) * m_rho0 * fixed_grad,
                      m_rho0=m_rho0, fixed_rho=param(known, b, PARAM.fixed_rho, simf),
                      fixed_grad=fixed_grad,
                      fixed_grad2=param(known, b, PARAM.fixed_grad2, simf),
                      fixed_grad2_rel=param(known, b, PARAM.fixed_grad2_rel, simf))


@ti.func
def delta_args(known: ti.template(), b: int, lam: ti.f32, lam_bits: int, simf: F2A, simi: I2A):
    """What the correction loop's terms read, for a particle of this lambda (lam_bits: the
    column of the pass's largest |lambda|)."""
    h = param(known, b, PARAM.h, simf)
    # |pair| <= 2 max|lambda| < 2^pair_exp and |s_corr| < 2^scorr_exp, so a term
    # (pair + s_corr) grad W is below 2^term_exp; the coincident push (pair alone) shares the
    # scale.
    pair_exp = lambda_exp(simi[b, lam_bits]) + 1
    term_exp = ti.max(ti.max(pair_exp, iparam(known, b, INT.scorr_exp, simi)) + 1
                      + iparam(known, b, INT.grad_exp, simi), pair_exp)
    return DeltaArgs(h=h, h2=h * h, poly6=param(known, b, PARAM.poly6, simf),
                     spiky=param(known, b, PARAM.spiky, simf), lam_k=lam,
                     tensile_k=param(known, b, PARAM.tensile_k, simf),
                     inv_w_dq=param(known, b, PARAM.inv_w_dq, simf),
                     tensile_n=iparam(known, b, INT.tensile_n, simi),
                     fixed_dx=pow2(DELTA_BITS - term_exp),
                     m_rho0=param(known, b, PARAM.mass, simf)
                     / param(known, b, PARAM.rest_density, simf))


@ti.func
def reset_pass(it: int, b0: int, b1: int, cells: I1A, simi: I2A):
    """Before pass `it` starts (one thread): its rebuild flags (lists.reset_flags) and its
    largest |lambda|."""
    reset_flags(it, b0, b1, simi)
    ti.loop_config(serialize=True)  # over simulations: no thread-pool dispatch
    for b in range(b0, b1):
        simi[b, INT.lam_bits + it % 2] = 0


@ti.func
def jacobi_pass(it: int, width: int, b0: int, b1: int, me: ti.template(), known: ti.template(),
                st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A):
    """Lambda for every particle, then every correction, from row src into row dst (a
    simulation with fewer iterations than `it` copies its positions through; me: team.py;
    known: the batch's constants, tables.constants)."""
    src, dst = pass_rows(it)
    lo, hi = span(b0, b1, simi)
    lo, hi = block(lo, hi, me)
    lam_bits = INT.lam_bits + it % 2
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        if it < simi[b, INT.iterations]:
            c = lambda_args(known, b, simf)
            acc = Fixed4(fixed64(poly6(0.0, c.h2, c.poly6), c.fixed_rho), 0, 0, 0)
            acc = fold_pairs(k, acc, Fixed4(0, 0, 0, 0), lambda_terms, src, width, st, ids, nbr,
                             cells, simf, simi, c)
            t = time_of(b, simf, simi) + simf[b, PARAM.dt]
            lent_rho, lent_grad = lent_density(get(st, src, k), b, t, simf, simi)
            put(st, dst, k, lent_grad)  # for the correction below; dst is free until then
            gsum = vec2(ti.cast(acc[1], ti.f32), ti.cast(acc[2], ti.f32)) / c.fixed_grad
            gsum += lent_grad
            rho = ti.cast(acc[0], ti.f32) / c.fixed_rho
            grad2 = ti.cast(acc[3], ti.f32) / c.fixed_grad2
            con = ti.max(rho * c.m_rho0 + lent_rho - 1.0, simf[b, PARAM.clamp])
            lam = -con / (grad2 + gsum.norm_sqr() + simf[b, PARAM.eps])
            st[STATE.lam, k] = lam
            bits = ti.bit_cast(ti.abs(lam), ti.i32)
            if bits > simi[b, lam_bits]:  # an atomic only where the maximum may grow
                ti.atomic_max(simi[b, lam_bits], bits)
    meet(me, cells)
    # Every member has decided this pass's rebuild and left the next pass's max.
    by_one(me, reset_pass, it + 1, b0, b1, cells, simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        p = get(st, src, k)
        if it < simi[b, INT.iterations]:
            lam = st[STATE.lam, k]
            c = delta_args(known, b, lam, lam_bits, simf, simi)
            acc = fold_pairs(k, Fixed2(0, 0), Fixed2(0, 0), delta_terms, src, width, st,
                             ids, nbr, cells, simf, simi, c)
            t = time_of(b, simf, simi) + simf[b, PARAM.dt]
            lent_grad = get(st, dst, k)
            corr = vec2(ti.cast(acc[0], ti.f32), ti.cast(acc[1], ti.f32)) / c.fixed_dx
            dx = corr * c.m_rho0 + lam * lent_grad
            p += dx
            if nonfinite(p):
                fail(simi, b, simi[b, INT.steps] + 1, KIND_NONFINITE, ids[IDS.id, k])
            p = project(p, b, t, simf, simi)
            flag_if_outran(it + 1, p, k, b, st, simf, simi)
        put(st, dst, k, p)
    meet(me, cells)


# --- finish ----------------------------------------------------------------------------------

@ti.func
def velocity(st: F2A, ids: I2A, fin: int, j: int, inv_dt: ti.f32) -> vec2:
    """Velocity over the step of the particle in slot j (fin: its final position)."""
    return (get(st, fin, j) - get(st, STATE.x, ids[IDS.id, j])) * inv_dt


@ti.func
def vorticity_body(acc: ti.types.vector(1, ti.f32), k: int, j: int, src: int, st: F2A,
                   ids: I2A, c, aux: I1A):
    """(v_j - v_k) x grad_k W, z component (c: FlowArgs)."""
    d = get(st, src, k) - get(st, src, j)
    g = spiky_grad(d, d.norm(), c.h, c.spiky)
    dv = velocity(st, ids, src, j, c.inv_dt) - c.v_k
    return acc + ti.Vector([dv.x * g.y - dv.y * g.x])


@ti.func
def viscosity_body(acc: ti.types.vector(4, ti.f32), k: int, j: int, src: int, st: F2A,
                   ids: I2A, c, aux: I1A):
    """XSPH's sum of (v_j - v_k) W and the |omega| gradient (c: FlowArgs)."""
    d = get(st, src, k) - get(st, src, j)
    r2 = d.norm_sqr()
    dv = (velocity(st, ids, src, j, c.inv_dt) - c.v_k) * poly6(r2, c.h2, c.poly6)
    eta = ti.abs(st[STATE.omega, j]) * spiky_grad(d, ti.sqrt(r2), c.h, c.spiky)
    return acc + ti.Vector([dv.x, dv.y, eta.x, eta.y])


@ti.func
def neighbour_flows(b0: int, b1: int, simf: F2A, simi: I2A):
    """Whether any of the simulations has vorticity, and whether any has XSPH or vorticity
    (the finish's loops that read the neighbours: then the finish is a listed pass,
    tables.int_row)."""
    vortices = 0
    flows = 0
    ti.loop_config(serialize=True)
    for b in range(b0, b1):
        if simf[b, PARAM.vorticity] > 0.0:
            vortices = 1
        if simi[b, INT.listed_passes] > simi[b, INT.iterations]:
            flows = 1
    return vortices, flows


@ti.func
def finish(fin: int, width: int, b0: int, b1: int, me: ti.template(), known: ti.template(),
           st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A):
    """Velocities from row fin (vorticity needs every omega first), XSPH, wall reflection and
    viscous decay; commit x and x_prev and count the step (me: team.py). The neighbour loops
    of vorticity and XSPH are left out where the batch has them compiled in as off (`known`):
    the kernel's front end and compile are then a third shorter, and the steps the same."""
    lo, hi = span(b0, b1, simi)
    lo, hi = block(lo, hi, me)
    spare = STATE.ax + STATE.bx - fin  # the other ping-pong buffer: the new velocities
    vortices, flows = neighbour_flows(b0, b1, simf, simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        st[STATE.omega, k] = 0.0
        if ti.static(switched_off(known, PARAM.vorticity)):
            pass
        elif simf[b, PARAM.vorticity] > 0.0:
            inv_dt = 1.0 / simf[b, PARAM.dt]
            vk = velocity(st, ids, fin, k, inv_dt)
            c = FlowArgs(h=simf[b, PARAM.h], h2=0.0, poly6=0.0, spiky=simf[b, PARAM.spiky],
                         inv_dt=inv_dt, v_k=vk)
            w = fold_neighbours(k, ti.Vector([0.0]), vorticity_body, fin, width, st, ids, nbr,
                                cells, simf, simi, c, nbr)
            st[STATE.omega, k] = w[0] * simf[b, PARAM.mass] / simf[b, PARAM.rest_density]
    if vortices:  # the loop below reads the neighbours' omega
        meet(me, cells)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        dt = simf[b, PARAM.dt]
        p = get(st, fin, k)
        v = velocity(st, ids, fin, k, 1.0 / dt)
        xsph, vort = simf[b, PARAM.xsph], simf[b, PARAM.vorticity]
        if ti.static(switched_off(known, PARAM.xsph, PARAM.vorticity)):
            pass
        elif xsph > 0.0 or vort > 0.0:
            hk = simf[b, PARAM.h]
            c = FlowArgs(h=hk, h2=hk * hk, poly6=simf[b, PARAM.poly6], spiky=simf[b, PARAM.spiky],
                         inv_dt=1.0 / dt, v_k=v)
            acc = fold_neighbours(k, ti.Vector([0.0, 0.0, 0.0, 0.0]), viscosity_body, fin,
                                  width, st, ids, nbr, cells, simf, simi, c, nbr)
            v += vec2(acc[0], acc[1]) * (xsph * simf[b, PARAM.mass] / simf[b, PARAM.rest_density])
            # Confinement pushes along N x omega, N pointing up the |omega| gradient.
            eta = vec2(acc[2], acc[3])
            if vort > 0.0 and eta.norm_sqr() > 1e-20:
                nrm = eta.normalized()
                w = st[STATE.omega, k]
                v += vort * dt * vec2(nrm.y * w, -nrm.x * w)
        t1 = ti.cast(simi[b, INT.steps] + 1, ti.f32) * dt
        v = reflect(p, v, b, t1, simf, simi) * simf[b, PARAM.decay]
        vmax = simf[b, PARAM.max_speed]
        if vmax > 0.0 and v.norm_sqr() > vmax * vmax:
            v *= vmax / v.norm()
        if nonfinite(p) or nonfinite(v):
            fail(simi, b, simi[b, INT.steps] + 1, KIND_NONFINITE, ids[IDS.id, k])
        elif (p.x < 0.0 or p.x > simf[b, PARAM.box_w] or p.y < 0.0
              or p.y > simf[b, PARAM.box_h]):
            fail(simi, b, simi[b, INT.steps] + 1, KIND_ESCAPED, ids[IDS.id, k])
        put(st, spare, k, v)
    # Commit only once every velocity is known: with XSPH or vorticity the loop above reads
    # its neighbours' x.
    if flows:
        meet(me, cells)
    for k in range(lo, hi):
        p = get(st, fin, k)
        i = ids[IDS.id, k]
        put(st, STATE.x, i, p)
        put(st, STATE.px, i, p - get(st, spare, k) * simf[ids[IDS.sim, k], PARAM.dt])
    by_one(me, end_step, 0, b0, b1, cells, simi)


@ti.func
def end_step(_: int, b0: int, b1: int, cells: I1A, simi: I2A):
    """Count the step, steer the list's skin (lists.steer_skin), and reset the next step's
    first pass (a team resets nowhere else)."""
    ti.loop_config(serialize=True)  # over simulations: no thread-pool dispatch
    for b in range(b0, b1):
        simi[b, INT.steps] += 1
        steer_skin(b, simi)
    reset_pass(0, b0, b1, cells, simi)


# --- measuring and reading out ---------------------------------------------------------------

@ti.func
def density_body(acc: ti.types.vector(2, ti.f32), k: int, j: int, src: int, st: F2A,
                 ids: I2A, c, aux: I1A):
    """Kernel sum and the number of particles within h (c: PairArgs)."""
    r2 = (get(st, src, k) - get(st, src, j)).norm_sqr()
    return acc + ti.Vector([poly6(r2, c.h2, c.poly6), 1.0 if r2 < c.h2 else 0.0])


@ti.func
def within_h(b: int, obs: F2A, simf: F2A):
    """Scan reach (in cells) and squared build distance that cover every pair within h now,
    given how far particles moved since the build (obs[b, moved_max])."""
    hk, cell = simf[b, PARAM.h], simf[b, PARAM.cell]
    r = (hk + 2.0 * obs[b, DIAG.moved_max]) * LIST_MARGIN
    return ti.max(1, ti.cast(ti.ceil(r / cell), ti.i32)), r * r


@ti.func
def measure(b0: int, b1: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A,
            obs: F2A):
    """Diagnostics of the current state into obs row b (DIAG), each simulation's sums in a
    fixed order, and every particle's position, velocity and density in scene order (obs row
    B + i: x, y, vx, vy, rho).
    Changes no solver state: it scans the last build's cells far enough to cover how far the
    particles moved since."""
    lo, hi = span(b0, b1, simi)
    ti.loop_config(serialize=True)  # over simulations: no thread-pool dispatch
    for b in range(b0, b1):
        for col in ti.static(range(len(DIAG))):
            obs[b, col] = 0.0
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        p = get(st, STATE.x, ids[IDS.id, k])
        put(st, STATE.ax, k, p)  # row a is scratch between steps
        ti.atomic_max(obs[b, DIAG.moved_max], (p - get(st, STATE.lx, k)).norm())
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        hk = simf[b, PARAM.h]
        c = PairArgs(h=hk, h2=hk * hk, poly6=simf[b, PARAM.poly6], spiky=0.0)
        reach, r2max = within_h(b, obs, simf)
        acc = scan_cells(k, ti.Vector([poly6(0.0, c.h2, c.poly6), 0.0]), density_body, STATE.ax,
                         reach, r2max, st, ids, cells, simf, simi, c, nbr)
        p = get(st, STATE.ax, k)
        lent, _g = lent_density(p, b, time_of(b, simf, simi), simf, simi)
        rho = acc[0] * simf[b, PARAM.mass] + lent * simf[b, PARAM.rest_density]
        st[STATE.rho, k] = rho
        i = ids[IDS.id, k]
        v = (p - get(st, STATE.px, i)) / simf[b, PARAM.dt]
        r = simi.shape[0] + i  # particle rows follow the simulations' in the same array
        obs[r, 0], obs[r, 1], obs[r, 2], obs[r, 3], obs[r, 4] = p.x, p.y, v.x, v.y, rho
        ti.atomic_add(obs[b, DIAG.neighbours_sum], acc[1])  # integers: exact in any order
    ti.loop_config(serialize=True)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        err = st[STATE.rho, k] / simf[b, PARAM.rest_density] - 1.0
        compression = ti.max(err, 0.0)
        obs[b, DIAG.compression_sum] += compression
        obs[b, DIAG.compression_max] = ti.max(obs[b, DIAG.compression_max], compression)
        obs[b, DIAG.density_sum] += err + 1.0
        obs[b, DIAG.abs_error_max] = ti.max(obs[b, DIAG.abs_error_max], ti.abs(err))
        p = get(st, STATE.ax, k)
        v = (p - get(st, STATE.px, ids[IDS.id, k])) / simf[b, PARAM.dt]
        obs[b, DIAG.kinetic] += 0.5 * simf[b, PARAM.mass] * v.norm_sqr()
        if touching(p, b, time_of(b, simf, simi), simf, simi):
            obs[b, DIAG.on_wall] += 1.0
        obs[b, DIAG.com_x] += p.x
        obs[b, DIAG.com_y] += p.y


@ti.func
def collect_body(acc: ti.types.vector(1, ti.i32), k: int, j: int, src: int, st: F2A,
                 ids: I2A, c, aux: I1A):
    """Writes the ids of the neighbours within h into aux (c: CollectArgs)."""
    if (get(st, src, k) - get(st, src, j)).norm_sqr() < c.h2:
        aux[ids[IDS.id, k] * c.slots + acc[0]] = ids[IDS.id, j]
        acc[0] += 1
    return acc
