"""A team of threads sharing every loop of one launch (the team driver, drivers.py).

Taichi parallelises only a kernel's top-level loops, and each costs a thread-pool dispatch:
waking the workers and waiting for the last, 55-140 us on the 2-core development machine
(docs/performance.md), about as long as a whole loop over 10^4 particles. The team driver runs
instead one task per thread for many steps: each member takes its own block of every loop's
range, and the members meet at a barrier between loops, a counter they spin on (about 2 us).

A member is a `Crew` (t, size): member t of a team of `size`. The other drivers run the same
phases with LONE (None) for the member: the team's code is compiled out (`ti.static`), every
loop is whole, nothing waits, and loops at a kernel's top level stay parallel loops (Vulkan's
compiler fails on a top-level loop whose range a team would have computed).

The barrier's words are the cell array's last TEAM_WORDS (simulation.py allocates them): the
arrivals counter in a cache line of its own, a zero the spin reads its address through (so
that the compiler cannot hoist the load out of the loop), and the stall flag.
"""

import taichi as ti

from .arrays import I1A, I2A

Crew = ti.types.struct(t=ti.i32, size=ti.i32)

TEAM_WORDS = 48
ARRIVED, ZERO, STALLED, PATIENCE = 0, 16, 32, 33  # offsets into the team's words
# Tasks per member: Taichi 1.7.4 starts one thread per 512 iterations of a parallel loop (a
# loop of up to 512 runs on one thread, measured), so a team of n asks for n * LOT iterations
# and only every LOT-th is a member.
LOT = 512
# A barrier gives up after 2^patience spins and flags a stall rather than hang, should the
# members not all get a thread; every later barrier of the launch then passes at once, and the
# driver reports the stall. A step's barriers wait microseconds; 2^36 spins are over half a
# minute (a member descheduled that long is no machine to run a team on); the probe that
# decides whether this machine runs teams at all (drivers.team_size) waits 2^26, about 50 ms.
PATIENCE_RUN, PATIENCE_PROBE = 36, 26


LONE = None


def teamed(me) -> bool:
    """Whether a phase runs as a team's member (Python, for `ti.static`: Taichi parses no
    `is` in a kernel)."""
    return me is not LONE


def not_teamed(me) -> bool:
    return me is LONE


@ti.func
def by_one(me: ti.template(), work: ti.template(), arg: int, b0: int, b1: int, cells: I1A,
           simi: I2A):
    """work(arg, b0, b1, cells, simi), the part of a phase that one thread does for the team
    (member 0), then a barrier; a lone member just does it."""
    if ti.static(not_teamed(me)):
        work(arg, b0, b1, cells, simi)
    else:
        if me.t == 0:
            work(arg, b0, b1, cells, simi)
    meet(me, cells)


@ti.func
def block(lo: int, hi: int, me: ti.template()):
    """Member me's part of the range [lo, hi): contiguous, so that members write apart."""
    a, z = lo, hi
    if ti.static(teamed(me)):
        size = (hi - lo + me.size - 1) // me.size
        a = ti.min(lo + me.t * size, hi)
        z = ti.min(a + size, hi)
    return a, z


@ti.func
def meet(me: ti.template(), cells: I1A):
    """Wait until every member of me's team has arrived here. The counter's atomic add (a full
    fence on arrival) and the atomic read at the end order every write before the barrier
    before every read after it."""
    if ti.static(teamed(me)):
        base = cells.shape[0] - TEAM_WORDS
        arrived = ti.atomic_add(cells[base + ARRIVED], 1)
        goal = (arrived // me.size + 1) * me.size  # members arrive team by team
        if cells[base + STALLED] == 0:
            zero = ti.cast(cells[base + ZERO], ti.i64)
            limit = ti.i64(1) << ti.cast(cells[base + PATIENCE], ti.i64)
            spins = ti.i64(0)
            while cells[base + ARRIVED + spins * zero] < goal and spins < limit:
                spins += 1
            if spins >= limit:
                cells[base + STALLED] = 1
        ti.atomic_add(cells[base + ARRIVED], 0)


@ti.func
def start(cells: I1A, patience: int):
    """Before a team's loop (a serial statement of the kernel): the barrier's words set."""
    base = cells.shape[0] - TEAM_WORDS
    cells[base + ARRIVED] = 0
    cells[base + ZERO] = 0
    cells[base + STALLED] = 0
    cells[base + PATIENCE] = patience


@ti.func
def stalled(cells: I1A) -> int:
    return cells[cells.shape[0] - TEAM_WORDS + STALLED]
