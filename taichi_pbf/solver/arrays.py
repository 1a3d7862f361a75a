"""The array types the kernels take, and the accessors every phase shares.

The per-particle float state is a structure of arrays (`st[row, slot]`, tables.STATE), a 2D
quantity occupying two consecutive rows; `get` and `put` read and write one as a vec2.
`param` and `iparam` read a simulation's parameter, or the constant a batch compiled in for it
(`known`: tables.constants, a template argument).
"""

import taichi as ti

from .sph import vec2
from .tables import INT, PARAM

F1A = ti.types.ndarray(dtype=ti.f32, ndim=1)
F2A = ti.types.ndarray(dtype=ti.f32, ndim=2)
I1A = ti.types.ndarray(dtype=ti.i32, ndim=1)
I2A = ti.types.ndarray(dtype=ti.i32, ndim=2)
V2A = ti.types.ndarray(dtype=vec2, ndim=2)


@ti.func
def get(st: F2A, row: int, k: int) -> vec2:
    return vec2(st[row, k], st[row + 1, k])


@ti.func
def put(st: F2A, row: int, k: int, v: vec2):
    st[row, k] = v.x
    st[row + 1, k] = v.y


@ti.func
def span(b0: int, b1: int, simi: I2A):
    """Particles [lo, hi) of simulations b0 .. b1-1 (each simulation's particles are
    contiguous, in scene order and in cell order alike)."""
    last = b1 - 1
    return simi[b0, INT.offset], simi[last, INT.offset] + simi[last, INT.n]


@ti.func
def time_of(b: int, simf: F2A, simi: I2A) -> ti.f32:
    return ti.cast(simi[b, INT.steps], ti.f32) * simf[b, PARAM.dt]


def _compiled(known, table: int, col: int):
    return known[table][col]


def _is_compiled(known, table: int, col: int) -> bool:
    return known[table][col] is not None


def switched_off(known, *cols: int) -> bool:
    """Whether every PARAM column of `cols` is compiled in as 0 (the whole batch has it off,
    and nobody changes it): code that only those columns switch on can be left out."""
    return all(known[0][c] is not None and known[0][c] == 0.0 for c in cols)


@ti.func
def _entry(known: ti.template(), t: ti.template(), b: int, col: ti.template(),
           table: ti.template(), dtype: ti.template()):
    """Row b, column `col` of table t (0: PARAM in simf, 1: INT in simi), or its constant."""
    if ti.static(_is_compiled(known, t, col)):
        return ti.cast(ti.static(_compiled(known, t, col)), dtype)
    else:
        return table[b, col]


@ti.func
def param(known: ti.template(), b: int, col: ti.template(), simf: F2A) -> ti.f32:
    """Simulation b's PARAM column `col`: the batch's constant where it has one."""
    return _entry(known, 0, b, col, simf, ti.f32)


@ti.func
def iparam(known: ti.template(), b: int, col: ti.template(), simi: I2A) -> ti.i32:
    """Simulation b's INT column `col`: the batch's constant where it has one."""
    return _entry(known, 1, b, col, simi, ti.i32)
