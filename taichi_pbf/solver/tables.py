"""The solver's tables: every column declared once, by name, and packed by name.

Kernels index the tables with these names as compile-time constants (`simf[b, PARAM.h]`), and
the Python side fills a row from a mapping, which must name every column exactly once. Numpy
only: the packing is tested without Taichi.
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import grid_shape, list_radius


class Columns:
    """Named columns of a table. `cols.name` is the column's index; `cols.row(values)` packs a
    mapping that names every column exactly once. `shared` names a column's other uses: a row
    that holds different quantities in different phases is named for each of them."""

    def __init__(self, table: str, names: tuple[str, ...],
                 shared: dict[str, tuple[str, ...]] | None = None):
        also = [a for uses in (shared or {}).values() for a in uses]
        if len(set(names) | set(also)) != len(names) + len(also):
            raise ValueError(f"{table}: a column is declared twice")
        self.table, self.names = table, names
        for i, n in enumerate(names):
            setattr(self, n, i)
        for n, uses in (shared or {}).items():
            for a in uses:
                setattr(self, a, names.index(n))

    def __len__(self) -> int:
        return len(self.names)

    def row(self, values: dict) -> list:
        missing = [n for n in self.names if n not in values]
        extra = [n for n in values if n not in self.names]
        if missing or extra:
            raise ValueError(f"{self.table} row: missing {missing}, undeclared {extra}")
        return [values[n] for n in self.names]


# Per-simulation float parameters.
PARAM = Columns("param", (
    "box_w", "box_h",  # the tank spans [0, box_w] x [0, box_h]
    "h", "cell",  # kernel radius; binning cell = neighbour-list radius h (1 + skin)
    "skin_half2",  # (skin / 2)^2: a particle that moved further since the build forces a rebuild
    "mass", "rest_density", "dt", "clamp", "eps",
    "tensile_k", "inv_w_dq",  # s_corr = -k (W(r) * inv_w_dq)^n
    "restitution", "decay",  # velocity kept per step, clamp(1 - dt / Re, 0, 1) (1 = off)
    "xsph", "vorticity", "max_speed", "wall_density",
    "poly6", "spiky",  # kernel coefficients 4 / (pi h^8) and -30 / (pi h^5)
    # Fixed-point scales (powers of two) of the lambda loop's sums: density, gradient, and
    # squared gradient terms, each scaled to at most 2^LAMBDA_BITS (phases.py); the loop squares
    # the gradient already scaled by fixed_grad, so it scales that by fixed_grad2_rel =
    # fixed_grad2 / fixed_grad^2.
    "fixed_rho", "fixed_grad", "fixed_grad2", "fixed_grad2_rel",
))


def _padded(names: tuple[str, ...], to: int, tag: str) -> tuple[str, ...]:
    return names + tuple(f"_{tag}{i}" for i in range(to - len(names)))


# Per-simulation integer parameters, then the simulation's running status, each in a 64-byte
# cache line of its own: in a batch, each thread writes its simulation's status every pass, and
# a status line shared with another simulation's parameters would bounce between the cores.
INT = Columns("int", _padded((
    "n", "offset",  # particles [offset, offset + n) of the shared arrays
    "iterations", "tensile_n",
    "nx", "ny", "cell_offset",  # the cell grid and where its cells start in the cell table
    "obstacle_first", "obstacle_count", "push_first", "push_count",
    "base_width",  # list entries for a fluid at rest density: the narrowest list width
    # Exponents bounding the correction loop's terms: |spiky gradient| <= 2^grad_exp, and
    # |s_corr| <= 2^scorr_exp (with lambda's largest magnitude, its fixed-point scale).
    "grad_exp", "scorr_exp",
    "skin_adapt",  # 1: the list may narrow to half the skin (lists.py, "The list's skin")
    # The passes that read the list: the Jacobi passes, and one more, the finish, when its
    # XSPH or vorticity loop reads the neighbours (lists.flag_if_outran).
    "listed_passes",
), 16, "param") + _padded((  # status, written by the kernels
    "steps", "fail_step", "fail_kind", "fail_who",
    "width",  # this simulation's list width (the table's stride is the widest simulation's)
    "longest",  # the longest neighbour list at the last build
    "overflow",  # particles whose list outgrew the width at the last build (they scan instead)
    "stale",  # 1: rebuild the list before the next pass whatever the displacements
    "rebuild",  # scratch: this pass rebuilds
    "rebuilds",  # how many times the list was rebuilt (a statistic)
    # The largest |lambda| of a pass, as float bits (ordered like the floats), of the even and
    # the odd passes (so that the next pass's is cleared while this pass's is still read).
    "lam_bits", "lam_bits_odd",
    # The list's skin (lists.steer_skin): 1 while it is half the configured one; width epochs
    # to wait before the next try, and the wait after the next failed one; the rebuild count at
    # the epoch's start; the rebuilds of the last epoch at the full skin; 1 when this epoch
    # was narrow for a while.
    "narrow", "narrow_hold", "narrow_backoff", "epoch_rebuilds", "wide_rebuilds", "widened",
), 32, "status"))
# List widths change, and a list tries half its skin, only every WIDTH_EPOCH steps counted from
# the start (it widens again after any step), from the simulation's own history (lists.py), so
# that what a simulation computes depends neither on its batch, nor on the driver, nor on how
# its steps are split into calls.
WIDTH_EPOCH = 256

OBSTACLE = Columns("obstacle", (
    "x0", "y0", "x1", "y1",  # corners at t = 0
    "amp_x", "amp_y", "frequency",  # moves as corners + amplitude * sin(2 pi frequency t)
))

PUSH = Columns("push", ("t0", "t1", "cx", "cy", "radius", "strength"))

# Per-simulation diagnostics, summed in a fixed order.
DIAG = Columns("diag", (
    "compression_sum", "compression_max", "kinetic", "on_wall", "com_x", "com_y",
    "density_sum", "abs_error_max", "neighbours_sum",
    "moved_max",  # furthest any particle moved since the list build
))

# Rows of the per-particle float state (structure of arrays: state[row, slot]). x and px are
# indexed by particle id (scene order); every other row by the particle's slot in cell order
# (ids[IDS.id, slot] is its id), rearranged at each list rebuild so that the neighbour loops
# read memory in order.
STATE = Columns("state", (
    "x", "y",  # position at the start of the step (committed at its end), by id
    "px", "py",  # previous position (Verlet: x - px is the velocity times dt), by id
    "ax", "ay", "bx", "by",  # predicted positions, ping-pong between Jacobi passes
    "lx", "ly",  # positions at the last list build (skin check, build cells)
    "lam",  # lambda within a pass (also named omega and rho, below)
), shared={"lam": (
    "omega",  # the vorticity, in the finish
    "rho",  # the density, when measured
)})
# Rows of the per-particle int state.
IDS = Columns("ids", (
    "id",  # the particle's index in the batch's scene order
    "sim",  # the simulation it belongs to
    "count",  # neighbours within the list radius (longer than the table: scanned instead)
))

# The neighbour sums of the Jacobi pass are fixed-point integers: exact, so their value does
# not depend on the order the compiler sums them in (phases.py). Both loops' terms are int64s,
# the lambda loop's of at most 2^LAMBDA_BITS, the correction loop's of at most 2^DELTA_BITS,
# leaving 2^19 terms of headroom. (The lambda loop's terms were int32s of at most 2^24, which
# vectorise twice as wide; but a neighbour at r = 0.8 h, the lattice's nearest at h 0.64 and
# spacing 0.5, weighs 0.2% of the squared-gradient bound |grad W(0)|^2, 1.2e4 quanta of 2^24,
# and truncating each term put lambda 1e-5 off a float sum: a first step 3e-5 off the
# firmware's C, whose float sums are exact to rounding.)
LAMBDA_BITS, DELTA_BITS = 44, 44
EXP_MIN, EXP_MAX = -126, 127  # exponents of normal float32 powers of two


def bound_exp(bound: float) -> int:
    """An exponent e with |x| < 2^e for every float32 x near `bound` or below: one above the
    exact bound's, for rounding (a bound of 0: the smallest)."""
    if not bound > 0.0:
        return EXP_MIN
    return min(max(math.frexp(bound)[1] + 1, EXP_MIN), EXP_MAX)


def fixed_scale(bound: float, bits: int) -> float:
    """The power of two that scales every term up to `bound` to at most 2^bits."""
    return 2.0 ** min(max(bits - bound_exp(bound), EXP_MIN), EXP_MAX)


NO_FAIL = 2**31 - 1
KIND_NONFINITE, KIND_ESCAPED = 1, 2
NEVER = 3.0e38  # a build position no particle can be near: the first pass rebuilds


def _kernel_bounds(s) -> tuple[float, float, float, float]:
    """poly6's coefficient, W(dq), and the largest W and |grad W| (both at r = 0)."""
    h = s.h
    poly6 = 4.0 / (math.pi * h**8)
    w_dq = poly6 * (h * h - (s.tensile_dq * h) ** 2) ** 3
    return poly6, w_dq, poly6 * h**6, 30.0 / (math.pi * h**3)


def param_row(s) -> list:
    """The PARAM row of a validated `sim` section."""
    h = s.h
    poly6, w_dq, w_max, grad_max = _kernel_bounds(s)
    grad_rho = grad_max * s.mass / s.rest_density  # the lambda loop's gradient is of C
    fixed_grad = fixed_scale(grad_rho, LAMBDA_BITS)
    fixed_grad2 = fixed_scale(grad_rho * grad_rho, LAMBDA_BITS)
    return PARAM.row({
        "box_w": s.box[0], "box_h": s.box[1], "h": h, "cell": list_radius(s),
        "skin_half2": (0.5 * s.skin * h) ** 2, "mass": s.mass, "rest_density": s.rest_density,
        "dt": s.dt, "clamp": s.clamp, "eps": s.eps, "tensile_k": s.tensile_k,
        "inv_w_dq": 1.0 / w_dq, "restitution": s.restitution,
        "decay": min(max(1.0 - s.dt / s.reynolds, 0.0), 1.0) if s.reynolds > 0 else 1.0,
        "xsph": s.xsph, "vorticity": s.vorticity, "max_speed": s.max_speed,
        "wall_density": float(s.wall_density),
        "poly6": poly6, "spiky": -30.0 / (math.pi * h**5),
        "fixed_rho": fixed_scale(w_max, LAMBDA_BITS),
        "fixed_grad": fixed_grad, "fixed_grad2": fixed_grad2,
        "fixed_grad2_rel": fixed_grad2 / fixed_grad**2,
    })


def int_row(s, *, n: int, offset: int, cell_offset: int, obstacles: tuple[int, int],
            pushes: tuple[int, int], base_width: int) -> list:
    nx, ny = grid_shape(s)
    _poly6, w_dq, w_max, grad_max = _kernel_bounds(s)
    scorr_max = s.tensile_k * (w_max / w_dq) ** s.tensile_n
    return INT.row({
        "n": n, "offset": offset, "iterations": s.iterations, "tensile_n": s.tensile_n,
        "nx": nx, "ny": ny, "cell_offset": cell_offset,
        "obstacle_first": obstacles[0], "obstacle_count": obstacles[1],
        "push_first": pushes[0], "push_count": pushes[1], "base_width": base_width,
        "grad_exp": bound_exp(grad_max), "scorr_exp": bound_exp(scorr_max),
        "steps": 0, "fail_step": NO_FAIL, "fail_kind": 0, "fail_who": -1, "width": base_width,
        "longest": 0, "overflow": 0,
        "stale": 1, "rebuild": 0, "rebuilds": 0, "lam_bits": 0, "lam_bits_odd": 0,
        "skin_adapt": int(bool(s.skin_adapt) and s.skin > 0.0),
        "listed_passes": s.iterations + int(s.xsph > 0.0 or s.vorticity > 0.0),
        "narrow": 0, "narrow_hold": 1, "narrow_backoff": 1, "epoch_rebuilds": 0,
        "wide_rebuilds": 0, "widened": 0,
        **{name: 0 for name in INT.names if name.startswith("_")},
    })


# The batch's constants. The Jacobi pass's parameters below are compiled into the CPU's
# kernels as constants where every simulation of a batch has the same value (a sweep's swept
# ones stay run-time values), each with the `sim` keys its value derives from. A kernel is
# compiled once per set of such values (Simulation.constants) and kept in Taichi's offline
# cache. LLVM folds them into the neighbour loops (the patch 1.08x, 256 patches 1.07x,
# docs/performance.md). Left out, because compiled in they changed bits under fast_math on
# the first machine (LLVM reordered a sum or a product around a constant): eps (the lambda
# denominator), and tensile_n but for 2, 4 and 8 (ONLY_WHERE). A batch computes the bits its
# members compute alone when they compile the same constants; a kernel with constants and one
# without are two code paths, the same bits only under strict math (docs/reproducibility.md:
# on other CPUs LLVM reassociates around the others too). `sim.constants: table` compiles none
# in (live mode). GPUs
# get none: on Vulkan (lavapipe) constants in the finish (XSPH and vorticity off) gave a batch
# member other bits than the same config alone, and no GPU here measures what they would gain.
COMPILED_IN = {
    "h": ("h",), "mass": ("mass",), "rest_density": ("rest_density",),
    "tensile_k": ("tensile_k",),
    "poly6": ("h",), "spiky": ("h",), "inv_w_dq": ("h", "tensile_dq"),
    "fixed_rho": ("h",), "fixed_grad": ("h", "mass", "rest_density"),
    "fixed_grad2": ("h", "mass", "rest_density"),
    "fixed_grad2_rel": ("h", "mass", "rest_density"),
    # Compiled in only as 0 (ONLY_WHERE): the finish then leaves out the neighbour loops they
    # switch on, which it would skip at run time anyway (phases.finish).
    "xsph": ("xsph",), "vorticity": ("vorticity",),
}
COMPILED_IN_INT = {
    "grad_exp": ("h",),
    "scorr_exp": ("tensile_k", "tensile_n", "tensile_dq"),  # W(0) / W(dq h): no h
    "tensile_n": ("tensile_n",),  # powers of two only (ONLY_WHERE)
}
# Where a column is compiled in only for some values. s_corr = -k (W inv_w_dq)^n: for n = 2,
# 4, 8 the power is a chain of squarings, then one product with k, and LLVM had nothing to
# reorder; at n = 1 it folded k inv_w_dq into one constant, at n = 3 it reordered x x^2 k:
# other bits, each.
ONLY_WHERE = {"tensile_n": lambda n: n in (2, 4, 8), "xsph": lambda v: v == 0.0,
              "vorticity": lambda v: v == 0.0}


class Constants:
    """The values a batch compiles in (`constants`): (PARAM values, INT values), indexed and
    unpacked like that pair, passed to the kernels as one template argument. Taichi looks a
    kernel's compiled instance up by its template arguments at every launch and walks a tuple
    item by item (these 90 or so values cost the patch about 40 us a launch); an object it keys
    by its hash and equality, here the values'."""

    __slots__ = ("values", "_hash")

    def __init__(self, floats: tuple, ints: tuple):
        self.values = (floats, ints)
        self._hash = hash(self.values)

    def __getitem__(self, table: int) -> tuple:
        return self.values[table]

    def __iter__(self):
        return iter(self.values)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return isinstance(other, Constants) and self.values == other.values


NO_CONSTANTS = Constants((None,) * len(PARAM), (None,) * len(INT))


def constants(param_rows, int_rows, varying: tuple[str, ...] = ()) -> Constants:
    """The values compiled in, as (PARAM values, INT values), one entry per column: the
    value every row shares (a float32's exact value), or None (read from the table at run
    time: the rows differ, it derives from a `varying` key, or it is not in COMPILED_IN)."""
    def shared(rows, names, declared, cast):
        out = [None] * len(names)
        for name, keys in declared.items():
            col = names.index(name)
            values = {cast(r[col]) for r in rows}
            if (len(values) == 1 and not set(keys) & set(varying)
                    and ONLY_WHERE.get(name, lambda _v: True)(next(iter(values)))):
                out[col] = values.pop()
        return tuple(out)

    exact = lambda v: float(np.float32(v))  # noqa: E731 - the table holds float32s
    return Constants(shared(param_rows, PARAM.names, COMPILED_IN, exact),
                     shared(int_rows, INT.names, COMPILED_IN_INT, int))


def obstacle_row(o) -> list:
    return OBSTACLE.row({"x0": o.lower[0], "y0": o.lower[1], "x1": o.upper[0],
                         "y1": o.upper[1], "amp_x": o.amplitude[0], "amp_y": o.amplitude[1],
                         "frequency": o.frequency})


def push_row(t0: float, t1: float, cx: float, cy: float, radius: float,
             strength: float) -> list:
    return PUSH.row({"t0": t0, "t1": t1, "cx": cx, "cy": cy, "radius": radius,
                     "strength": strength})
