"""What bounds the fluid: the tank's walls, solid obstacles, walls that lend density, pushes.

The reference firmware's rules (docs/physics.md): positions are clamped to the box per axis; a
velocity component pointing out of a wall the particle touches is reflected with the
restitution, each axis on its own (in a corner both); obstacle faces reflect the same way within
1e-5 of the face.

The obstacle and push rows live in the parameter table `simf`, after the simulations' rows
(simi's obstacle_first / push_first point at them).
"""

import math

import taichi as ti

from .sph import vec2
from .tables import INT, OBSTACLE, PARAM, PUSH

F2A = ti.types.ndarray(dtype=ti.f32, ndim=2)
I2A = ti.types.ndarray(dtype=ti.i32, ndim=2)

FACE_EPS = 1e-5  # how close to an obstacle face counts as touching it (the reference's value)


@ti.func
def obstacle_box(simf: F2A, o: int, t: ti.f32):
    """Corners and velocity of obstacle o at time t."""
    w = 2.0 * math.pi * simf[o, OBSTACLE.frequency]
    amp = vec2(simf[o, OBSTACLE.amp_x], simf[o, OBSTACLE.amp_y])
    shift = amp * ti.sin(w * t)
    lo = vec2(simf[o, OBSTACLE.x0], simf[o, OBSTACLE.y0]) + shift
    hi = vec2(simf[o, OBSTACLE.x1], simf[o, OBSTACLE.y1]) + shift
    return lo, hi, amp * (w * ti.cos(w * t))


@ti.func
def project(p: vec2, b: int, t: ti.f32, simf: F2A, simi: I2A) -> vec2:
    """Clamp p into the box per axis, then move it out of any obstacle through the nearest face
    that opens into the tank (a face lying on a wall would push it out of the box)."""
    w, h = simf[b, PARAM.box_w], simf[b, PARAM.box_h]
    p.x = ti.min(ti.max(p.x, 0.0), w)
    p.y = ti.min(ti.max(p.y, 0.0), h)
    first = simi[b, INT.obstacle_first]
    for o in range(first, first + simi[b, INT.obstacle_count]):
        lo, hi, _vel = obstacle_box(simf, o, t)
        if lo.x < p.x and p.x < hi.x and lo.y < p.y and p.y < hi.y:
            inf = 3.0e38
            dl = p.x - lo.x if lo.x > 0.0 else inf
            dr = hi.x - p.x if hi.x < w else inf
            dd = p.y - lo.y if lo.y > 0.0 else inf
            du = hi.y - p.y if hi.y < h else inf
            m = ti.min(ti.min(dl, dr), ti.min(dd, du))
            if m < inf:
                if m == du:
                    p.y = hi.y
                elif m == dd:
                    p.y = lo.y
                elif m == dl:
                    p.x = lo.x
                else:
                    p.x = hi.x
    return p


@ti.func
def reflect_component(v: ti.f32, u: ti.f32, into: ti.i32, rest: ti.f32) -> ti.f32:
    """v relative to a surface moving at u, reflected with restitution when it points into the
    surface (into = +1: moving along +axis is into it; -1: along -axis)."""
    rel = v - u
    if rel * ti.cast(into, ti.f32) > 0.0:
        v = u - rest * rel
    return v


@ti.func
def reflect(p: vec2, v: vec2, b: int, t: ti.f32, simf: F2A, simi: I2A) -> vec2:
    rest = simf[b, PARAM.restitution]
    w, h = simf[b, PARAM.box_w], simf[b, PARAM.box_h]
    if p.x <= 0.0:
        v.x = reflect_component(v.x, 0.0, -1, rest)
    elif p.x >= w:
        v.x = reflect_component(v.x, 0.0, 1, rest)
    if p.y <= 0.0:
        v.y = reflect_component(v.y, 0.0, -1, rest)
    elif p.y >= h:
        v.y = reflect_component(v.y, 0.0, 1, rest)
    first = simi[b, INT.obstacle_first]
    for o in range(first, first + simi[b, INT.obstacle_count]):
        lo, hi, u = obstacle_box(simf, o, t)
        in_y = lo.y - FACE_EPS <= p.y and p.y <= hi.y + FACE_EPS
        in_x = lo.x - FACE_EPS <= p.x and p.x <= hi.x + FACE_EPS
        if in_y and ti.abs(p.x - lo.x) <= FACE_EPS:
            v.x = reflect_component(v.x, u.x, 1, rest)
        elif in_y and ti.abs(p.x - hi.x) <= FACE_EPS:
            v.x = reflect_component(v.x, u.x, -1, rest)
        if in_x and ti.abs(p.y - lo.y) <= FACE_EPS:
            v.y = reflect_component(v.y, u.y, 1, rest)
        elif in_x and ti.abs(p.y - hi.y) <= FACE_EPS:
            v.y = reflect_component(v.y, u.y, -1, rest)
    return v


@ti.func
def touching(p: vec2, b: int, t: ti.f32, simf: F2A, simi: I2A) -> bool:
    """On a wall or an obstacle face (for the diagnostics)."""
    w, h = simf[b, PARAM.box_w], simf[b, PARAM.box_h]
    hit = p.x <= 0.0 or p.x >= w or p.y <= 0.0 or p.y >= h
    first = simi[b, INT.obstacle_first]
    for o in range(first, first + simi[b, INT.obstacle_count]):
        lo, hi, _u = obstacle_box(simf, o, t)
        if (lo.x - FACE_EPS <= p.x and p.x <= hi.x + FACE_EPS and lo.y - FACE_EPS <= p.y
                and p.y <= hi.y + FACE_EPS):
            hit = True
    return hit


@ti.func
def half_plane(d: ti.f32, h: ti.f32):
    """Poly6 density (in units of rho0) of a half-plane of fluid at rest density whose edge is
    d away, and its derivative in d: 1/2 - 128/(35 pi) F(asin(d/h)) with F = int cos^8. The
    multiple-angle sines come from sin and cos of the angle (one asin, no sin calls: smaller
    and faster code)."""
    phi = 0.0
    dphi = 0.0
    if d < h:
        q = ti.max(d, 0.0) / h
        c2 = 1.0 - q * q
        c = ti.sqrt(c2)
        s2, k2 = 2.0 * q * c, 1.0 - 2.0 * q * q  # sin, cos of 2 theta
        s4, k4 = 2.0 * s2 * k2, 1.0 - 2.0 * s2 * s2
        s6 = s4 * k2 + k4 * s2
        s8 = 2.0 * s4 * k4
        f = 35.0 * ti.asin(q) / 128.0 + 7.0 / 32.0 * s2 + 7.0 / 128.0 * s4 + s6 / 96.0 \
            + s8 / 1024.0
        phi = 0.5 - 128.0 / (35.0 * math.pi) * f
        dphi = -128.0 / (35.0 * math.pi) * c2 * c2 * c2 * c / h
    return phi, dphi


@ti.func
def lent_density(p: vec2, b: int, t: ti.f32, simf: F2A, simi: I2A):
    """Density (in units of rho0) that walls and obstacles lend a particle (sim.wall_density),
    and its gradient: each acts as fluid at rest density filling the half-plane beyond its face,
    so particles near it see a full kernel instead of piling onto the face. An obstacle lends
    through the face the particle is in front of (within the face's span). One loop over the
    four walls and then the obstacles, so the half-plane integral is compiled once."""
    rho = 0.0
    grad = vec2(0.0, 0.0)
    if simf[b, PARAM.wall_density] > 0.0:
        hk = simf[b, PARAM.h]
        w, h = simf[b, PARAM.box_w], simf[b, PARAM.box_h]
        first = simi[b, INT.obstacle_first]
        for face in range(4 + simi[b, INT.obstacle_count]):
            d = 3.0e38
            nrm = vec2(0.0, 0.0)  # the gradient of d in p
            if face == 0:
                d, nrm = p.x, vec2(1.0, 0.0)
            elif face == 1:
                d, nrm = w - p.x, vec2(-1.0, 0.0)
            elif face == 2:
                d, nrm = p.y, vec2(0.0, 1.0)
            elif face == 3:
                d, nrm = h - p.y, vec2(0.0, -1.0)
            else:
                lo, hi, _u = obstacle_box(simf, first + face - 4, t)
                if lo.y <= p.y and p.y <= hi.y:
                    if p.x <= lo.x:
                        d, nrm = lo.x - p.x, vec2(-1.0, 0.0)
                    elif p.x >= hi.x:
                        d, nrm = p.x - hi.x, vec2(1.0, 0.0)
                elif lo.x <= p.x and p.x <= hi.x:
                    if p.y <= lo.y:
                        d, nrm = lo.y - p.y, vec2(0.0, -1.0)
                    elif p.y >= hi.y:
                        d, nrm = p.y - hi.y, vec2(0.0, 1.0)
            if d < hk:
                phi, dphi = half_plane(d, hk)
                rho += phi
                grad += dphi * nrm
    return rho, grad


@ti.func
def push_accel(p: vec2, b: int, t: ti.f32, simf: F2A, simi: I2A) -> vec2:
    """Radial pushes active at t: strength * (1 - r / radius) outward, within the radius."""
    a = vec2(0.0, 0.0)
    first = simi[b, INT.push_first]
    for q in range(first, first + simi[b, INT.push_count]):
        if simf[q, PUSH.t0] <= t and t < simf[q, PUSH.t1]:
            d = p - vec2(simf[q, PUSH.cx], simf[q, PUSH.cy])
            r = d.norm()
            radius = simf[q, PUSH.radius]
            if 0.0 < r and r < radius:
                a += d * (simf[q, PUSH.strength] * (1.0 - r / radius) / r)
    return a
