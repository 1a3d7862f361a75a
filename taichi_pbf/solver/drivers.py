"""The kernels: three drivers over the same phases, and the small kernels around them.

Arguments are few, because each costs microseconds of marshalling per launch: the parameter,
obstacle and push tables are one table (`simf`, whose obstacle and push rows follow the
simulations' rows), and the measured diagnostics and particles come back in one array (`obs`:
a row per simulation, then a row per particle).

Per-simulation driver (CPU; simulations up to TEAM_MIN particles): one launch advances every
simulation by many steps, one simulation per thread, its phases serial with its particles in
cache and no barrier between them (thread-pool start-up costs more than a 128-particle phase).
The launch ends by measuring and reading out the state when asked, so a frame of the main job is
one launch.

Team driver (CPU; larger simulations): one launch advances every simulation by many steps, and
every loop of every phase is shared by a team of threads, one block of its range each, that
meet at a spin barrier between loops (team.py). A parallel loop of Taichi's costs a thread-pool
dispatch of 55-140 us, and a step of the parallel driver has about 30 of them plus its launches;
a barrier costs about 2 us. The rebuild's loops run only when a simulation's flag asks for one,
decided inside the launch.

Parallel driver (GPUs, and the CPU without a team): one launch per phase group, each loop
parallel over all particles, because Taichi parallelises only a kernel's outermost loops.

All three compute the same bits: the same phases in the same order, the same list rebuilds
(each simulation decides its own), the same sums (fixed point, exact in any order).
"""
import taichi as ti

from .arrays import F2A, I1A, I2A, V2A, span
from .lists import fill_list, fold_neighbours, mark_current, rebuild
from .phases import (
    CollectArgs,
    collect_body,
    finish,
    jacobi_pass,
    measure,
    pass_rows,
    predict,
    reset_pass,
)
from .tables import IDS, INT, NO_CONSTANTS, NO_FAIL, PARAM, STATE, WIDTH_EPOCH
from .team import (
    LONE,
    LOT,
    PATIENCE_PROBE,
    PATIENCE_RUN,
    TEAM_WORDS,
    Crew,
    meet,
    not_teamed,
    stalled,
    start,
)

DRIVERS = ("per_sim", "team", "parallel")
# On the CPU a simulation of more than TEAM_MIN particles is shared by a team; up to it each
# simulation runs on one thread (the patch, 128 particles, ran 20-37 k steps/s on a team of 2,
# 33-34 k alone; 1,200 particles 2.2-2.5 M particle-steps/s on a team, 1.6 M alone).
TEAM_MIN = 1000
# Without a team (a one-thread pool): one thread per simulation up to PER_SIM_MAX particles.
PER_SIM_MAX = 20000
TASKS = 2048  # loop iterations the per-simulation driver spreads its simulations over
OVERFLOW_SHARE = 64  # widen once more than 1/64 of a simulation's particles overflow its width

Status = ti.types.vector(2, ti.i32)  # (simulations failed, simulations whose width should change)


@ti.func
def status(simi: I2A) -> Status:
    failed = 0
    resize = 0
    ti.loop_config(serialize=True)
    for b in range(simi.shape[0]):
        if simi[b, INT.fail_step] != NO_FAIL:
            failed += 1
        if new_width(simi, b) != simi[b, INT.width]:
            resize += 1
    return Status(failed, resize)


@ti.func
def new_width(simi: I2A, b: int) -> int:
    """Simulation b's list width at the next width epoch (lists.py): wider only once its overflow
    is more than a few dense spots (each entry of width costs memory on every particle),
    narrower once its longest list fits in half (after a start transient)."""
    width, longest = simi[b, INT.width], simi[b, INT.longest]
    new = width
    if simi[b, INT.overflow] * OVERFLOW_SHARE > simi[b, INT.n]:
        new = longest
    elif longest * 2 <= width:
        new = ti.max(simi[b, INT.base_width], longest)
    return new


@ti.kernel
def set_widths(simi: I2A) -> int:
    """Apply every simulation's new width; returns the table's stride (the widest; at least 2,
    the rebuild's scratch)."""
    widest = 2
    ti.loop_config(serialize=True)
    for b in range(simi.shape[0]):
        simi[b, INT.width] = new_width(simi, b)
        widest = ti.max(widest, simi[b, INT.width])
    return widest


@ti.func
def any_rebuild(b0: int, b1: int, simi: I2A) -> int:
    found = 0
    ti.loop_config(serialize=True)
    for b in range(b0, b1):
        found = ti.max(found, simi[b, INT.rebuild])
    return found


@ti.func
def one_step(s: int, passes: int, fresh: int, width: int, b0: int, b1: int, me: ti.template(),
             known: ti.template(), st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A,
             gseq: V2A):
    """A step of simulations b0 .. b1-1 with gravity row s, inside a launch: `passes` passes
    (their most; one with fewer copies its positions through), each after a rebuild when
    flagged (me: team.py; known: the batch's constants, tables.constants). fresh > 0: no step,
    only the lists of the current positions refreshed where stale, as bin_current (fresh = 2:
    also where the positions outran them), through this rebuild: a kernel that steps needs no
    second copy of it, nor a kernel of its own to start from."""
    if ti.static(not_teamed(me)):  # a team's launch always steps (advance_team: fresh = 0)
        if fresh:
            mark_current(fresh - 1, b0, b1, st, ids, simf, simi)
        else:
            predict(s, b0, b1, me, st, ids, cells, simf, simi, gseq)
    else:
        predict(s, b0, b1, me, st, ids, cells, simf, simi, gseq)
    # Round `passes` is the finish's: its XSPH and vorticity read the list at the final
    # positions (lists.flag_if_outran). One rebuild in the loop keeps the kernel's code small.
    for it in range(passes + 1):
        src, _dst = pass_rows(it)
        if any_rebuild(b0, b1, simi):
            rebuild(src, width, b0, b1, me, st, ids, nbr, cells, simf, simi)
        if fresh:
            break
        if it < passes:
            jacobi_pass(it, width, b0, b1, me, known, st, ids, nbr, cells, simf, simi)
    if not fresh:
        finish(STATE.ax + 2 * (passes % 2), width, b0, b1, me, known, st, ids, nbr, cells,
               simf, simi)


AdvanceStatus = ti.types.vector(3, ti.i32)  # Status, then the steps simulation 0 has made


def _advance_kernel(serial: bool):
    @ti.kernel
    def advance(spread: int, base: int, target: int, observe: int, fresh: int, width: int,
                known: ti.template(), st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A,
                simi: I2A, gseq: V2A, obs: F2A) -> AdvanceStatus:
        """Step every simulation up to `target` steps (gravity row = step - base), then
        measure and read out when `observe`; fresh > 0: refresh the stale lists first, as
        bin_current (one_step). A lone simulation (serial) stops early at a
        width epoch where it has failed or its width changes, which the caller handles there
        (Simulation.step): so one launch may span epochs, and its fixed cost (about 0.15 ms,
        mostly Taichi's argument handling) is paid once a call instead of once an epoch."""
        ti.loop_config(block_dim=1, serialize=serial)
        for task in range(simi.shape[0] * spread):
            b = task // spread
            if task % spread == 0:
                refresh = fresh
                while refresh or simi[b, INT.steps] < target:
                    one_step(simi[b, INT.steps] - base, simi[b, INT.iterations], refresh, width,
                             b, b + 1, LONE, known, st, ids, nbr, cells, simf, simi, gseq)
                    refresh = 0
                    if ti.static(serial):
                        if simi[b, INT.steps] % WIDTH_EPOCH == 0 and (
                                simi[b, INT.fail_step] != NO_FAIL
                                or new_width(simi, b) != simi[b, INT.width]):
                            break
                if observe:
                    measure(b, b + 1, st, ids, nbr, cells, simf, simi, obs)
        got = status(simi)
        return AdvanceStatus(got[0], got[1], simi[0, INT.steps])

    return advance


# The same kernel twice: a lone simulation runs on the calling thread (no thread-pool wake-up,
# which costs 60-90 us on a quiet machine and milliseconds on a loaded one), a batch on all.
advance_alone = _advance_kernel(serial=True)
advance_per_sim = _advance_kernel(serial=False)


TeamStatus = ti.types.vector(3, ti.i32)  # Status, then whether the team's barrier stalled


@ti.kernel
def advance_team(size: int, passes: int, base: int, target: int, width: int, known: ti.template(),
                 st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A,
                 gseq: V2A) -> TeamStatus:
    """Step every simulation up to `target` steps (gravity row = step - base), all together,
    each loop shared by a team of `size` threads (team.py)."""
    start(cells, PATIENCE_RUN)
    reset_pass(0, 0, simi.shape[0], cells, simi)  # then each finish resets it for the next step
    ti.loop_config(block_dim=1)
    for task in range(size * LOT):
        if task % LOT == 0:
            me = Crew(t=task // LOT, size=size)
            while simi[0, INT.steps] < target:
                one_step(simi[0, INT.steps] - base, passes, 0, width, 0, simi.shape[0], me, known,
                         st, ids, nbr, cells, simf, simi, gseq)
    got = status(simi)
    return TeamStatus(got[0], got[1], stalled(cells))


@ti.kernel
def team_probe(size: int, cells: I1A) -> int:
    """Whether a team of `size` gets a thread per member (0) or stalls (1)."""
    start(cells, PATIENCE_PROBE)
    ti.loop_config(block_dim=1)
    for task in range(size * LOT):
        if task % LOT == 0:
            me = Crew(t=task // LOT, size=size)
            for _ in range(3):
                meet(me, cells)
    return stalled(cells)


# A pass of the parallel driver is one launch, plus a rebuild launch before it only when the
# phase before (predict, or the last pass) flagged a simulation whose list it outran.
@ti.kernel
def predict_parallel(st: F2A, ids: I2A, cells: I1A, simf: F2A, simi: I2A, gseq: V2A) -> int:
    predict(0, 0, simi.shape[0], LONE, st, ids, cells, simf, simi, gseq)
    return any_rebuild(0, simi.shape[0], simi)


@ti.kernel
def rebuild_parallel(it: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A,
                     simi: I2A):
    src, _dst = pass_rows(it)
    rebuild(src, width, 0, simi.shape[0], LONE, st, ids, nbr, cells, simf, simi)


@ti.kernel
def jacobi_parallel(it: int, width: int, known: ti.template(), st: F2A, ids: I2A, nbr: I1A,
                    cells: I1A, simf: F2A, simi: I2A) -> int:
    jacobi_pass(it, width, 0, simi.shape[0], LONE, known, st, ids, nbr, cells, simf, simi)
    return any_rebuild(0, simi.shape[0], simi)


@ti.kernel
def finish_parallel(passes: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A,
                    simf: F2A, simi: I2A) -> Status:
    finish(STATE.ax + 2 * (passes % 2), width, 0, simi.shape[0], LONE, NO_CONSTANTS, st, ids,
           nbr, cells, simf, simi)
    return status(simi)


@ti.kernel
def observe_parallel(st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A,
                     obs: F2A):
    measure(0, simi.shape[0], st, ids, nbr, cells, simf, simi, obs)


@ti.kernel
def bin_current(moved: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A,
                simi: I2A) -> Status:
    """Refresh the list of the current positions where it may be stale (a new simulation, new
    state, a new grid), exactly as a pass would; nothing else changes."""
    mark_current(moved, 0, simi.shape[0], st, ids, simf, simi)
    rebuild(STATE.ax, width, 0, simi.shape[0], LONE, st, ids, nbr, cells, simf, simi)
    return status(simi)


@ti.kernel
def relist(width: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A, simf: F2A, simi: I2A):
    """Lay every list out again at new widths, from the same build: the same entries in the
    same order."""
    fill_list(1, width, 0, simi.shape[0], LONE, st, ids, nbr, cells, simf, simi)


@ti.kernel
def collect_within_h(slots: int, width: int, st: F2A, ids: I2A, nbr: I1A, cells: I1A,
                     simf: F2A, simi: I2A, out: I1A, count: I1A):
    """For the tests: through the pass's own neighbour loop, the ids of every particle within
    h of each particle's current position (expects a list valid for them: bin_current)."""
    lo, hi = span(0, simi.shape[0], simi)
    for k in range(lo, hi):
        b = ids[IDS.sim, k]
        hk = simf[b, PARAM.h]
        c = CollectArgs(h2=hk * hk, slots=slots)
        got = fold_neighbours(k, ti.Vector([0]), collect_body, STATE.ax, width, st, ids, nbr,
                              cells, simf, simi, c, out)
        count[ids[IDS.id, k]] = got[0]


@ti.kernel
def scatter_state(st: F2A, x: V2A, offset: int, dt: ti.f32):
    """Replace the positions and velocities of scene particles offset + i (x[i] = (position,
    velocity)); x and x_prev are kept in scene order."""
    for i in range(x.shape[0]):
        p, v = x[i, 0], x[i, 1]
        q = p - v * dt
        st[STATE.x, offset + i], st[STATE.x + 1, offset + i] = p.x, p.y
        st[STATE.px, offset + i], st[STATE.px + 1, offset + i] = q.x, q.y


_team_size: int | None = None


def team_size() -> int:
    """The team driver's size on this machine: Taichi's CPU thread count, once a probe showed
    that every member gets a thread of its own (else 1: no team)."""
    global _team_size
    if _team_size is None:
        size = int(ti.lang.impl.current_cfg().cpu_max_num_threads)
        works = size > 1 and team_probe(size, ti.ndarray(ti.i32, (TEAM_WORDS,))) == 0
        _team_size = size if works else 1
    return _team_size
