"""Dam break (Martin & Moyce 1952): settle a column behind a gate, release it, track the front.

Setup, in physical units: the column is R particles across (dx = a / R) and, before settling,
round(height_ratio * R) rows, placed on the lattice from (dx/2, dx/2); mass = rho0 dx^2. It settles
for `settle_time` in a box exactly a wide (its right wall is the gate), with strong XSPH damping.
The walls carry no density (the solver's walls are a position clamp), so the fluid next to them
packs tighter than rho0 and the settled column is lower than height_ratio * a; with
`match_height` rows are added on top (or removed) and it settles again, so the released column has
the experiment's shape. The release copies the settled positions, at rest, into a tank
`tank_length` a long (the gate vanishes at t = 0, instantly).

Front: `measure.front_position` (the right-most particle centre with kernel density >=
front_density rho0 that is connected to the body: no gap wider than h along x), sampled
every `sample_dT` in T = t sqrt(2 g / a); Z = x_front / a.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..config import Config
from ..solver import Simulation
from . import measure, plots
from .cases import gravity_config, particles_scene, solver_config, with_variant
from .results import CaseResult, Check

MATCH_PASSES = 3  # at most this many add-rows-and-resettle rounds


@dataclass
class DamBreakRun:
    resolution: int
    settled: bool
    dx: float
    h: float
    dt: float
    particles: int
    rows_initial: int
    rows: int
    height_probe: float  # settled column height / a before the rows were matched (nan if none)
    height: float  # column height / a at the release
    T: np.ndarray
    Z: np.ndarray
    steps: int
    seconds: float
    settle_seconds: float
    snapshots: dict = field(default_factory=dict)  # T -> (positions / a, rho / rho0)
    errors: dict = field(default_factory=dict)  # "noshift" / "shift" -> measure.front_errors
    label: str = ""
    solver: object = None  # the solver settings used

    def row(self) -> dict:
        return {"R": self.resolution, "particles": self.particles, "dx_mm": self.dx * 1e3,
                "h_mm": self.h * 1e3, "dt_ms": self.dt * 1e3, "steps": self.steps,
                "height": self.height, "seconds": self.seconds}


def _settle(case, solver, R: int, rows: int, positions=None, duration: float = 0.0):
    a = case.a
    dx = a / R
    sim_raw = solver_config(solver, dx=dx, rest_density=case.rest_density, gravity=case.gravity,
                            height=case.height_ratio * a, box=[a, case.tank_height * a])
    sim_raw["xsph"] = case.settle_xsph
    if positions is None:
        scene = {"blocks": [{"origin": [dx / 2, dx / 2], "count": [R, rows], "spacing": dx}]}
    else:
        scene = particles_scene(positions)
    sim = Simulation(Config({"sim": sim_raw, "scene": scene,
                             "gravity": gravity_config(case.gravity)}, name="dam_break_settle"))
    sim.step(int(round(duration / sim_raw["dt"])))
    p = sim.positions()
    rho = sim.densities() / case.rest_density
    height = measure.surface_height(p, rho, dx, 0.0, a, case.front_density)
    return p, height


def _add_rows(p: np.ndarray, height: float, k: int, R: int, dx: float) -> np.ndarray:
    """k > 0: k lattice rows on top of a settled surface at `height`; k < 0: drop the top
    |k| * R particles."""
    if k > 0:
        iy, ix = np.mgrid[0:k, 0:R]
        new = np.stack([(ix.ravel() + 0.5) * dx, height + (iy.ravel() + 0.5) * dx], axis=1)
        return np.concatenate([p, new.astype(np.float32)], axis=0)
    if k < 0:
        keep = np.argsort(p[:, 1])[: len(p) + k * R]
        return p[np.sort(keep)]
    return p


def simulate(case, solver, R: int, *, settle: bool | None = None, match_height: bool | None = None,
             snapshot_T=(0.0, 1.0, 2.0, 3.0), label: str = "", log=print) -> DamBreakRun:
    settle = case.settle if settle is None else settle
    match_height = case.match_height if match_height is None else match_height
    a, g = case.a, case.gravity
    dx = a / R
    t0 = time.perf_counter()
    rows0 = int(round(case.height_ratio * R))
    rows = rows0
    probe = float("nan")
    positions = None
    if settle:
        positions, height = _settle(case, solver, R, rows, duration=case.settle_time)
        if match_height:
            probe = height / a
            for _ in range(MATCH_PASSES):
                k = int(round((case.height_ratio * a - height) / dx))
                if k == 0:
                    break
                positions = _add_rows(positions, height, k, R, dx)
                rows += k
                positions, height = _settle(case, solver, R, rows, positions,
                                            duration=case.resettle_time)
        height /= a
    else:
        height = rows * dx / a
    settle_seconds = time.perf_counter() - t0

    sim_raw = solver_config(solver, dx=dx, rest_density=case.rest_density, gravity=g,
                            height=case.height_ratio * a,
                            box=[case.tank_length * a, case.tank_height * a])
    if positions is None:
        scene = {"blocks": [{"origin": [dx / 2, dx / 2], "count": [R, rows], "spacing": dx}]}
    else:
        scene = particles_scene(positions)
    sim = Simulation(Config({"sim": sim_raw, "scene": scene, "gravity": gravity_config(g)},
                            name="dam_break"))
    dt = sim_raw["dt"]
    t_scale = math.sqrt(2.0 * g / a)  # T = t * t_scale
    total = int(math.ceil(case.T_end / t_scale / dt))
    every = max(1, int(round(case.sample_dT / t_scale / dt)))
    T, Z, snaps = [], [], {}
    wanted = sorted(snapshot_T)
    while True:
        p = sim.positions()
        rho = sim.densities() / case.rest_density
        T.append(sim.time * t_scale)
        Z.append(measure.front_position(p, rho, sim_raw["h"], case.front_density) / a)
        while wanted and T[-1] >= wanted[0] - 0.5 * case.sample_dT:
            snaps[wanted.pop(0)] = (p / a, rho)
        if sim.steps >= total:
            break
        sim.step(min(every, total - sim.steps))
    seconds = time.perf_counter() - t0
    run = DamBreakRun(resolution=R, settled=settle, dx=dx, h=sim_raw["h"], dt=dt,
                      particles=sim.n, rows_initial=rows0, rows=rows, height_probe=probe,
                      height=height, T=np.array(T), Z=np.array(Z), steps=sim.steps,
                      seconds=seconds, settle_seconds=settle_seconds, snapshots=snaps,
                      label=label, solver=solver)
    log(f"  dam break R = {R}{f' ({label})' if label else ''}: {sim.n} particles, "
        f"{sim.steps} steps, column {height:.3f} a, {seconds:.1f} s")
    return run


def score(run: DamBreakRun, case, T_ref: np.ndarray, Z_ref: np.ndarray) -> DamBreakRun:
    window = tuple(case.window)
    run.errors = {
        "noshift": measure.front_errors(run.T, run.Z, T_ref, Z_ref, window, 0.0),
        "shift": measure.front_errors(run.T, run.Z, T_ref, Z_ref, window, case.gate_shift),
    }
    return run


# --- the case ----------------------------------------------------------------------------------


def scored_run(ctx, R: int, variant=None) -> DamBreakRun:
    """The case at resolution R, or with a parameter-study variant, simulated and scored once
    per validation (convergence reuses dam_break's runs)."""
    key = (R, None if variant is None else variant.label)
    if key not in ctx.dam_runs:
        solver = ctx.solver if variant is None else with_variant(ctx.solver, variant)
        settle = None if variant is None else variant.settle
        fresh = simulate(ctx.dam, solver, R, settle=settle,
                         match_height=False if settle is False else None,
                         label="" if variant is None else variant.label, log=ctx.log)
        fresh.label = fresh.label or "case settings"
        ctx.dam_runs[key] = score(fresh, ctx.dam, ctx.T_ref, ctx.Z_ref)
    return ctx.dam_runs[key]


def run(ctx) -> CaseResult:
    """The front at the case's R against the experiment, plus the parameter study."""
    dam = ctx.dam
    R = ctx.resolution or dam.resolution
    ctx.log(f"dam_break: R = {R}")
    main = scored_run(ctx, R)
    study = []
    R_study = min(dam.study_resolution, R)
    if R_study and dam.variants:
        ctx.log(f"  parameter study: {len(dam.variants)} runs at R = {R_study}")
        study = [scored_run(ctx, R_study)] + [scored_run(ctx, R_study, v) for v in dam.variants]
    files = [plots.dam_break_front(ctx.out / "dam_break_front.png", main, ctx.T_ref, ctx.Z_ref,
                                   dam),
             plots.dam_break_snapshots(ctx.out / "dam_break_snapshots.png", main, dam)]
    if study:
        files.append(plots.dam_break_study(ctx.out / "dam_break_study.png", study, ctx.T_ref,
                                           ctx.Z_ref, dam))
    e = main.errors["shift"]
    checks = [Check("dam_break", f"mean |dZ|/Z with shift, R = {R}", e["mean"],
                    dam.tol_mean_shifted, e["mean"] <= dam.tol_mean_shifted),
              Check("dam_break", f"max |dZ|/Z with shift, R = {R}", e["max"],
                    dam.tol_max_shifted, e["max"] <= dam.tol_max_shifted)]
    return CaseResult(checks, files, (main, study))
