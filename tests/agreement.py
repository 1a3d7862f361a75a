"""What two runs of the solver may be asked to agree on (docs/reproducibility.md).

Under strict math (TAICHI_PBF_MATH=strict) every code path computes the same IEEE operations
in the same order, so two paths give the same bits. Under the default fast math LLVM may
reassociate and fuse float operations differently in each compiled kernel (a vector body, a
scalar tail, a kernel with constants folded in), so two paths differ in the last bits of a
few terms, and the fluid, which is chaotic, amplifies that step by step. There the bound is
derived, not chosen: two paths must stay as close as the same path stays to itself when every
coordinate of the start is moved by one ulp (`start_drift`). Measured on the patch
(scripts/path_spread.py, AMD EPYC, AVX2): the paths differ by 1 ulp (4.8e-7) after one step
and 2.4e-6 after three, where a one-ulp start drifts 3.7e-5 and 2.6e-4: a margin of 78x and
110x. Chaos shrinks that margin with the horizon (54x at ten steps), so fast-math
comparisons use a horizon of a few steps (FAST_HORIZON).
"""

from __future__ import annotations

import numpy as np

from taichi_pbf import runtime

# Steps over which two fast-math paths are compared (see above).
FAST_HORIZON = 3


def strict() -> bool:
    return runtime.math_mode() == "strict"


def horizon(steps: int) -> int:
    """The steps a comparison of two code paths runs: all of them where the paths must give the
    same bits (strict math), a short horizon where they agree only within rounding (fast)."""
    return steps if strict() else min(steps, FAST_HORIZON)


def start_drift(make, steps: int, sim: int = 0) -> float:
    """Max |x - x'| after `steps` between a fresh simulation from make() and one whose start
    moved by one ulp per coordinate (the sensitivity of the run to one rounding)."""
    ref, nudged = make(), make()
    pos, vel = nudged.positions(sim), nudged.velocities(sim)
    nudged.set_state(np.nextafter(pos, np.float32(np.inf)), vel, sim=sim)
    ref.step(steps)
    nudged.step(steps)
    return float(np.abs(ref.positions(sim) - nudged.positions(sim)).max())


def assert_agree(a, b, drift: float | None, what: str = "", sim_a: int = 0, sim_b: int = 0):
    """Strict math: a and b have the same positions and velocities, bit for bit. Fast math:
    positions within `drift` (start_drift over the same horizon)."""
    pa, pb = a.positions(sim_a), b.positions(sim_b)
    if strict() or drift is None:
        assert pa.tobytes() == pb.tobytes(), f"{what}: positions differ in their bits"
        assert a.velocities(sim_a).tobytes() == b.velocities(sim_b).tobytes(), \
            f"{what}: velocities differ in their bits"
        return
    err = float(np.abs(pa - pb).max())
    assert err <= drift, f"{what}: paths {err:.3g} apart, one-ulp start drift {drift:.3g}"
