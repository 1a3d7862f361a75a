"""Hydrostatic tank: fill, settle, then measure density against depth, the interior density
error and the centre-of-mass drift.

Interior = particles whose whole kernel support (radius h) lies inside the fluid: at least h from
the side walls and the floor (particles on a wall sit at x = 0: the distance is measured from the
wall itself) and at least h below the local free surface, taken as the highest particle centre
within h horizontally (the surface row is ragged, so the mean surface would let the supports of
the second row poke into the air). Outside the interior the kernel sum is truncated by the walls
(no boundary particles) or the air, and rho/rho0 < 1 there says nothing about compression.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..config import Config
from ..solver import Simulation
from . import measure, plots
from .cases import gravity_config, solver_config, with_variant
from .results import CaseResult, Check


@dataclass
class TankRun:
    label: str
    columns: int
    rows: int
    dx: float
    h: float
    dt: float
    particles: int
    depth_nominal: float  # rows * dx
    depth: float  # settled free-surface height
    interior: int
    interior_mean: float  # mean |rho/rho0 - 1| over the interior
    interior_max: float
    interior_rho: float  # mean rho/rho0 over the interior
    drift: tuple  # centre-of-mass velocity over the window (linear fit), m/s
    drift_ratio: float  # |drift| / sqrt(g D)
    v_rms: float  # at the end, m/s
    floor_packing: float  # particles per dx^2 within h of the floor (interior: about 1)
    interior_packing: float
    on_floor: int  # particles exactly on the floor line (the position clamp puts them there)
    on_sides: int  # ... on the two side walls
    wall_spacing: float  # median spacing of the particles on the floor, in dx
    seconds: float
    # Depth bins: (depth_lo / dx, depth_hi / dx, mean rho/rho0, std, count, particles per dx^2)
    profile: list = field(default_factory=list)
    com_t: np.ndarray | None = None
    com: np.ndarray | None = None
    positions: np.ndarray | None = None
    rho: np.ndarray | None = None


def simulate(case, solver, *, columns: int, rows: int, spacing: float, label: str = "",
             keep_state: bool = False) -> TankRun:
    t0 = time.perf_counter()
    dx = spacing
    W, D = columns * dx, rows * dx
    sim_raw = solver_config(solver, dx=dx, rest_density=case.rest_density, gravity=case.gravity,
                            height=D, box=[W, case.tank_height_ratio * D])
    # The lattice exactly fills [0, W] x [0, D] (cells of dx centred on the particles).
    scene = {"blocks": [{"origin": [dx / 2, dx / 2], "count": [columns, rows], "spacing": dx}]}
    sim = Simulation(Config({"sim": sim_raw, "scene": scene,
                             "gravity": gravity_config(case.gravity)}, name="hydrostatic"))
    dt = sim_raw["dt"]
    h = sim_raw["h"]
    sim.step(int(round(case.settle_time / dt)))
    window_steps = max(case.samples - 1, int(round(case.window / dt)))
    marks = np.linspace(0, window_steps, case.samples).round().astype(int)
    start = sim.steps
    com_t, com = [], []
    for m in marks:
        sim.step(start + int(m) - sim.steps)
        p = sim.positions().astype(np.float64)
        com_t.append(sim.time)
        com.append(p.mean(axis=0))
    com_t, com = np.array(com_t), np.array(com)
    drift = np.polyfit(com_t - com_t[0], com, 1)[0]

    p = sim.positions().astype(np.float64)
    rho = sim.densities().astype(np.float64) / case.rest_density
    v = sim.velocities().astype(np.float64)
    depth = measure.surface_height(p, rho, dx, 0.0, W)
    top = measure.local_top(p, h)
    away = (p[:, 0] >= h) & (p[:, 0] <= W - h)
    interior = away & (p[:, 1] >= h) & (p[:, 1] <= top - h)
    err = np.abs(rho[interior] - 1.0)
    below = depth - p[:, 1]
    edges = np.arange(0.0, depth + case.bin_width * dx, case.bin_width * dx)
    inner_w = W - 2 * h
    profile = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = away & (below >= lo) & (below < hi)
        if sel.any():
            # Packing only for whole bins: a sliver at the floor holds just the wall row.
            packing = sel.sum() * dx * dx / (inner_w * (hi - lo)) if hi <= depth else math.nan
            profile.append((lo / dx, hi / dx, float(rho[sel].mean()), float(rho[sel].std()),
                            int(sel.sum()), float(packing)))
    floor = away & (p[:, 1] < h)
    mid = away & (p[:, 1] >= 0.25 * depth) & (p[:, 1] < 0.75 * depth)
    eps = 1e-6 * dx
    on_floor = p[:, 1] <= eps
    on_sides = (p[:, 0] <= eps) | (p[:, 0] >= W - eps)
    fx = np.sort(p[on_floor, 0])
    run = TankRun(
        label=label, columns=columns, rows=rows, dx=dx, h=h, dt=dt, particles=sim.n,
        depth_nominal=D, depth=depth, interior=int(interior.sum()),
        interior_mean=float(err.mean()) if err.size else float("nan"),
        interior_max=float(err.max()) if err.size else float("nan"),
        interior_rho=float(rho[interior].mean()) if err.size else float("nan"),
        drift=(float(drift[0]), float(drift[1])),
        drift_ratio=float(np.hypot(*drift) / math.sqrt(case.gravity * D)),
        v_rms=float(np.sqrt((v ** 2).sum(axis=1).mean())),
        floor_packing=float(floor.sum() * dx * dx / (inner_w * h)),
        interior_packing=float(mid.sum() * dx * dx / (inner_w * 0.5 * depth)),
        on_floor=int(on_floor.sum()), on_sides=int(on_sides.sum()),
        wall_spacing=float(np.median(np.diff(fx)) / dx) if len(fx) > 1 else math.nan,
        seconds=time.perf_counter() - t0, profile=profile, com_t=com_t, com=com)
    if keep_state:
        run.positions, run.rho = p, rho
    return run


# --- the case ----------------------------------------------------------------------------------


def run(ctx) -> CaseResult:
    """The case's tank (density with depth, interior error, drift), plus the parameter study."""
    tank, solver = ctx.tank, ctx.tank_solver
    ctx.log(f"hydrostatic: {tank.columns} x {tank.rows} tank")
    main = simulate(tank, solver, columns=tank.columns, rows=tank.rows, spacing=tank.spacing,
                    label="case settings", keep_state=True)
    ctx.log(f"  settled depth {main.depth / main.depth_nominal:.4f} D, interior mean "
            f"{100 * main.interior_mean:.2f} %, max {100 * main.interior_max:.2f} %, "
            f"{main.seconds:.1f} s")
    study = []
    if tank.study_columns:
        variants = [None, *tank.variants]  # None: the case's own settings
        ctx.log(f"  parameter study: {len(variants)} runs at {tank.study_columns} x "
                f"{tank.study_rows}")
        for v in variants:
            s = solver if v is None else with_variant(solver, v)
            study.append((v, simulate(tank, s, columns=tank.study_columns, rows=tank.study_rows,
                                      spacing=tank.study_spacing,
                                      label="case settings" if v is None else v.label)))
    files = [plots.hydrostatic(ctx.out / "hydrostatic_density.png", main, tank),
             plots.hydrostatic_com(ctx.out / "hydrostatic_com.png", main)]
    checks = [
        Check("hydrostatic", "interior mean |rho/rho0 - 1|", main.interior_mean,
              tank.tol_interior_mean, main.interior_mean < tank.tol_interior_mean),
        Check("hydrostatic", "interior max |rho/rho0 - 1|", main.interior_max,
              tank.tol_interior_max, main.interior_max < tank.tol_interior_max),
        Check("hydrostatic", "centre-of-mass speed / sqrt(g D) over the window",
              main.drift_ratio, tank.tol_drift, main.drift_ratio < tank.tol_drift)]
    return CaseResult(checks, files, (main, study))
