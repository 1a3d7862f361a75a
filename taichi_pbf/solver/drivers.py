"""The kernels: two drivers over the same phases, and the small kernels around them.

Per-simulation driver (simulations up to PER_SIM_MAX particles): one launch advances every
simulation by many steps, one simulation per thread, its phases serial with its particles in
cache and no barrier between them (thread-pool start-up costs more than a 128-particle phase).
The launch ends by measuring and reading out the state when asked, so a frame of the main job is
one launch.

Parallel driver (large simulations): one launch per phase group, each loop parallel over all
particles, because Taichi parallelises only a kernel's outermost loops.

Both compute the same bits: the same phases in the same order, the same list rebuilds (each
simulation decides its own), the same sums in the same order.
"""

import taichi as ti

from .phases import (
    F2A,
    I1A,
    I2A,
    V2A,
    collect_body,
    copy_rows,
    fill_list,
    finish,
    fold_neighbours,
    jacobi_pass,
    mark_stale,
    measure,
    pass_rows,
    predict,
    rebuild,
    span,
)
from .tables import IDS, INT, NO_FAIL, PARAM, STATE

PER_SIM_MAX = 20000
TASKS = 2048  # loop iterations the per-simulation driver spreads its simulations over

Status = ti.types.vector(2, ti.i32)  # (simulations failed, longest list seen)


@ti.func
def status(simi: I2A) -> Status:
    failed = 0
    need = 0
    ti.loop_config(serialize=True)
    for b in range(simi.shape[0]):
        if simi[b, INT.fail_step] != NO_FAIL:
            failed += 1
        need = ti.max(need, simi[b, INT.need])
    return Status(failed, need)


@ti.func
def pass_with_list(it: int, width: int, b0: int, b1: int, st: F2A, ids: I2A, nbr: I1A,
                   cells: I2A, simf: F2A, simi: I2A, obst: F2A):
    src, _dst = pass_rows(it)
    mark_stale(it, 1, src, b0, b1, st, ids, simf, simi)
    rebuild(src, width, b0, b1, st, ids, nbr, cells, simf, simi)
    jacobi_pass(it, width, b0, b1, st, ids, nbr, cells, simf, simi, obst)


@ti.kernel
def advance_per_sim(spread: int, base: int, target: int, observe: int, width: int, st: F2A,
                    ids: I2A, nbr: I1A, cells: I2A, simf: F2A, simi: I2A, obst: F2A,
                    pushes: F2A, gseq: V2A, out: F2A, part: F2A) -> Status:
    """Step every simulation up to `target` steps (gravity row = step - base), then measure
    and read out when `observe`."""
    ti.loop_config(block_dim=1)
    for task in range(simi.shape[0] * spread):
        b = task // spread
        if task % spread == 0:
            while simi[b, INT.steps] < target:
                predict(simi[b, INT.steps] - base, b, b + 1, st, ids, simf, simi, obst, pushes,
                        gseq)
                iters = simi[b, INT.iterations]
                for it in range(iters):
                    pass_with_list(it, width, b, b + 1, st, ids, nbr, cells, simf, simi, obst)
                finish(STATE.ax + 2 * (iters % 2), width, b, b + 1, st, ids, nbr, cells, simf,
                       simi, obst)
            if observe:
                measure(b, b + 1, st, ids, nbr, cells, simf, simi, obst, out, part)
    return status(simi)


@ti.kernel
def predict_parallel(st: F2A, ids: I2A, simf: F2A, simi: I2A, obst: F2A, pushes: F2A,
                     gseq: V2A):
    predict(0, 0, simi.shape[0], st, ids, simf, simi, obst, pushes, gseq)


@ti.kernel
def pass_parallel(it: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I2A, simf: F2A,
                  simi: I2A, obst: F2A):
    pass_with_list(it, width, 0, simi.shape[0], st, ids, nbr, cells, simf, simi, obst)


@ti.kernel
def finish_parallel(passes: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I2A,
                    simf: F2A, simi: I2A, obst: F2A) -> Status:
    finish(STATE.ax + 2 * (passes % 2), width, 0, simi.shape[0], st, ids, nbr, cells, simf,
           simi, obst)
    return status(simi)


@ti.kernel
def observe_parallel(st: F2A, ids: I2A, nbr: I1A, cells: I2A, simf: F2A, simi: I2A,
                     obst: F2A, out: F2A, part: F2A):
    measure(0, simi.shape[0], st, ids, nbr, cells, simf, simi, obst, out, part)


@ti.kernel
def bin_current(moved: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I2A, simf: F2A,
                simi: I2A) -> Status:
    """Refresh the list of the current positions where it may be stale (a new simulation, new
    state, a new grid), exactly as a pass would; nothing else changes."""
    copy_rows(STATE.ax, STATE.x, 0, simi.shape[0], st, simi)
    mark_stale(0, moved, STATE.ax, 0, simi.shape[0], st, ids, simf, simi)
    rebuild(STATE.ax, width, 0, simi.shape[0], st, ids, nbr, cells, simf, simi)
    return status(simi)


@ti.kernel
def relist(width: int, st: F2A, ids: I2A, nbr: I1A, cells: I2A, simf: F2A, simi: I2A):
    """Lay every list out again at a new table width, from the same build: the same entries in
    the same order, so widening the table never changes a result."""
    fill_list(1, width, 0, simi.shape[0], st, ids, nbr, cells, simf, simi)


@ti.kernel
def collect_within_h(slots: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I2A,
                     simf: F2A, simi: I2A, out: I1A, count: I1A):
    """For the tests: through the pass's own neighbour loop, the ids of every particle within
    h of each particle's current position (expects a list valid for them: bin_current)."""
    lo, hi, _c0, _c1 = span(0, simi.shape[0], simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        hk = simf[b, PARAM.h]
        c = ti.Vector([hk * hk, ti.cast(slots, ti.f32), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        got = fold_neighbours(k, ti.Vector([0]), collect_body, STATE.x, width, st, ids, nbr,
                              cells, simf, simi, c, out)
        count[ids[IDS.id, k]] = got[0]


@ti.kernel
def scatter_state(st: F2A, ids: I2A, x: V2A, offset: int, n: int, dt: ti.f32):
    """Replace the positions and velocities (x[i] = (position, velocity) of scene particle
    offset + i) of one simulation."""
    for k in range(st.shape[1]):
        i = ids[IDS.id, k] - offset
        if 0 <= i and i < n:
            p, v = x[i, 0], x[i, 1]
            st[STATE.x, k], st[STATE.x + 1, k] = p.x, p.y
            q = p - v * dt
            st[STATE.px, k], st[STATE.px + 1, k] = q.x, q.y

