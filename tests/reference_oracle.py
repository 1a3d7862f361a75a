"""A test oracle: the reference firmware's tick (macmv/fluid-sim, fl-sim, at commit 0e46fca),
written from its rules as plain float32 numpy with brute-force neighbours (docs/physics.md lists
the rules). It shares no code with the solver, so agreeing with it means something.

Every pair is considered in every pass (no grid, no list), so the neighbour set is by
construction "every particle within h of the current positions"; sums run over all N particles
with out-of-range pairs masked to zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

F = np.float32


@dataclass(frozen=True)
class Rules:
    box: tuple[float, float] = (8.0, 8.0)
    h: float = 1.0
    mass: float = 0.25
    rest_density: float = 1.0
    dt: float = 0.01
    iterations: int = 2
    clamp: float = -0.005
    eps: float = 1e-6
    tensile_k: float = 0.01
    tensile_n: int = 4
    tensile_dq: float = 0.3
    restitution: float = 0.4
    reynolds: float = 200.0


def poly6(r2, h):
    h2 = F(h) * F(h)
    q = np.maximum(h2 - r2, F(0))
    return np.where(r2 < h2, F(4.0 / (np.pi * h**8)) * q * q * q, F(0)).astype(F)


def spiky_grad(d, r, h):
    """(..., 2) gradient of the spiky kernel at offsets d with lengths r; 0 at r = 0 and r >= h."""
    ok = (r > 0) & (r < F(h))
    safe = np.where(ok, r, F(1))
    mag = F(-30.0 / (np.pi * h**5)) * (F(h) - safe) ** 2 / safe
    return np.where(ok[..., None], d * mag[..., None], F(0)).astype(F)


def clamp_box(x, box):
    x[:, 0] = np.clip(x[:, 0], F(0), F(box[0]))
    x[:, 1] = np.clip(x[:, 1], F(0), F(box[1]))
    return x


def densities(x, rules: Rules = Rules()):
    """rho_i = sum_j m W(|x_i - x_j|), the particle itself included."""
    d = x[:, None, :] - x[None, :, :]
    r2 = (d * d).sum(axis=2)
    return (F(rules.mass) * poly6(r2, rules.h)).sum(axis=1)


def jacobi_pass(xs, rules: Rules):
    h, m, rho0 = rules.h, F(rules.mass), F(rules.rest_density)
    n = len(xs)
    d = xs[:, None, :] - xs[None, :, :]
    r2 = (d * d).sum(axis=2)
    r = np.sqrt(r2)
    w = poly6(r2, h)
    grad = spiky_grad(d, r, h)
    rho = (m * w).sum(axis=1)
    g = grad * (m / rho0)
    gsum = g.sum(axis=1)
    g2 = (g * g).sum(axis=(1, 2)) + (gsum * gsum).sum(axis=1)
    c = np.maximum(rho / rho0 - F(1), F(rules.clamp))
    lam = (-c / (g2 + F(rules.eps))).astype(F)
    wdq = poly6(np.array(F(rules.tensile_dq * h) ** 2), h)
    scorr = (-F(rules.tensile_k) * (w / wdq) ** rules.tensile_n).astype(F)
    pair = lam[:, None] + lam[None, :]
    dx = ((pair + scorr)[..., None] * m * grad).sum(axis=1)
    # Exactly coincident particles: the gradient is zero, so the reference pushes the one with
    # the lower index along +x (a particle paired with itself adds nothing).
    idx = np.arange(n)
    coincident = (r2 == 0) & (idx[:, None] < idx[None, :])
    dx[:, 0] += (np.where(coincident, pair, F(0)) * m).sum(axis=1)
    return clamp_box((xs + dx / rho0).astype(F), rules.box)


def tick(x, xprev, gravity, rules: Rules = Rules()):
    """One step: returns the new (x, x_prev). gravity is the (2,) acceleration in units/s^2."""
    dt = F(rules.dt)
    xs = clamp_box((x + (x - xprev) + np.asarray(gravity, F) * dt * dt).astype(F), rules.box)
    for _ in range(rules.iterations):
        xs = jacobi_pass(xs, rules)
    v = ((xs - x) / dt).astype(F)
    for axis in (0, 1):
        out = ((xs[:, axis] <= 0) & (v[:, axis] < 0)) | ((xs[:, axis] >= rules.box[axis])
                                                        & (v[:, axis] > 0))
        v[out, axis] *= F(-rules.restitution)
    if rules.reynolds > 0:
        v *= F(np.clip(F(1) - dt / F(rules.reynolds), 0, 1))
    return xs, (xs - v * dt).astype(F)


def run(x0, gravity_per_step, rules: Rules = Rules(), record=()):
    """Step from rest at x0 through gravity_per_step ((n, 2)); returns the positions after
    every step listed in `record` (1-based step numbers) as {step: (N, 2)}."""
    x = np.asarray(x0, F).copy()
    xprev = x.copy()
    want = set(record)
    out = {}
    for s, g in enumerate(gravity_per_step, start=1):
        x, xprev = tick(x, xprev, g, rules)
        if s in want:
            out[s] = x.copy()
    return out


def block(origin=(1.0, 1.0), count=(16, 8), spacing=0.25) -> np.ndarray:
    """The reference demo's start: a block on a square lattice, in row-major order."""
    ix, iy = np.meshgrid(np.arange(count[0]), np.arange(count[1]))
    pts = np.stack([origin[0] + ix.ravel() * spacing, origin[1] + iy.ravel() * spacing], axis=1)
    return pts.astype(F)
