"""2D SPH smoothing kernels as Taichi functions (docs/physics.md), plus a kernel to evaluate them.

poly6:          W(r)      =  4 / (pi h^8) (h^2 - r^2)^3          for r < h
spiky gradient: grad W(d) = -30 / (pi h^5) (h - r)^2 d / r        for 0 < r < h
The coefficients depend on h only, so the solver packs them per simulation (tables.param_row).
"""

import math

import taichi as ti

vec2 = ti.types.vector(2, ti.f32)


@ti.func
def poly6(r2: ti.f32, h2: ti.f32, coef: ti.f32) -> ti.f32:
    w = 0.0
    if r2 < h2:
        q = h2 - r2
        w = coef * q * q * q
    return w


@ti.func
def spiky_grad_inside(d: vec2, r: ti.f32, h: ti.f32, coef: ti.f32) -> vec2:
    """spiky_grad where the caller knows that 0 < r <= h (r = sqrt(r2) with 0 < r2 < h*h is,
    the square root being correctly rounded): the same values without its tests, which cost
    the vectorised neighbour loops lanes."""
    q = h - r
    return d * (coef * q * q / r)


@ti.func
def spiky_grad(d: vec2, r: ti.f32, h: ti.f32, coef: ti.f32) -> vec2:
    g = vec2(0.0, 0.0)
    if 0.0 < r and r < h:
        g = spiky_grad_inside(d, r, h, coef)
    return g


@ti.func
def ipow(x: ti.f32, e: int) -> ti.f32:
    """x**e for 0 <= e <= 15 by squaring: branch-free, so neighbour loops stay vectorisable
    (ti.pow with a runtime exponent is a libm call per neighbour)."""
    r = 1.0
    sq = x
    for bit in ti.static(range(4)):
        r *= sq if (e >> bit) & 1 else 1.0
        sq *= sq
    return r


@ti.kernel
def evaluate(d: ti.types.ndarray(dtype=vec2, ndim=1), h: ti.f32,
             w: ti.types.ndarray(dtype=ti.f32, ndim=1),
             grad: ti.types.ndarray(dtype=vec2, ndim=1)):
    """W and grad W at each offset d (for tests and tools: the very functions the solver uses)."""
    pc = 4.0 / (math.pi * h**8)
    sc = -30.0 / (math.pi * h**5)
    for i in d:
        r = d[i].norm()
        w[i] = poly6(r * r, h * h, pc)
        grad[i] = spiky_grad(d[i], r, h, sc)
