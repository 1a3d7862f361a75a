"""The validation cases' settings, declared once (name, type, default, unit, range, meaning), and
their files: `validation/<case>/case.yaml` (settings) and `validation/dam_break/reference.csv`
(the experiment, with its provenance in comment lines).

Solver parameters are given relative to the particle spacing dx (h = h_over_dx * dx, tensile
k = tensile_k_over_h2 * h^2, dt = cfl * h / sqrt(2 g H)) so that one case file serves every
resolution; `solver_config` turns them into a `sim` section in physical units.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..inputs import read_text, read_yaml_file
from ..params import Node, Param, Section, did_you_mean, validate_section

SOLVER = Section("solver", "PBF settings shared by the cases, relative to the spacing dx.", (
    Param("h_over_dx", "float", 1.8, "Kernel radius h in particle spacings", "", lo=1.0, hi=4.0),
    Param("cfl", "float", 0.2, "dt = cfl * h / sqrt(2 g H), H the fluid height (the free-fall "
          "speed from H)", "", lo=1e-3, hi=2.0),
    Param("iterations", "int", 6, "Jacobi iterations per step", "", lo=1, hi=100),
    Param("xsph", "float", 0.01, "XSPH viscosity c", "", lo=0.0, hi=1.0),
    Param("tensile_k_over_h2", "float", 0.0, "Tensile strength k in units of h^2 (sim.tensile_k "
          "is a length^2: it is added to lambda)", "", lo=0.0),
    Param("tensile_n", "int", 4, "Tensile exponent n", "", lo=1, hi=8),
    Param("tensile_dq", "float", 0.3, "Tensile reference distance, fraction of h", "", lo=0.0,
          hi=0.99),
    Param("clamp", "float", 0.0, "Lower clamp of C = rho/rho0 - 1 (0: no cohesion; a negative "
          "clamp pulls under-dense particles together by a displacement per iteration, i.e. a "
          "force that grows as 1/dt^2)", "", lo=-1.0, hi=0.0),
    Param("restitution", "float", 0.0, "Wall restitution (0: a wall stops the normal motion)",
          "", lo=0.0, hi=1.0),
    Param("wall_density", "bool", True, "sim.wall_density: walls lend half-plane density "
          "(false: the plain clamp, particles pile onto the wall line)"),
))

VARIANT = Section("variant", "One row of a parameter study: settings that differ from the "
                  "case's (null = unchanged).", (
    Param("label", "str", "", "What the row shows"),
    Param("settle", "bool", None, "dam_break.settle (false: release the lattice unsettled, "
          "with 2R^2 particles)", nullable=True),
    Param("h_over_dx", "float", None, "solver.h_over_dx", "", lo=1.0, hi=4.0, nullable=True),
    Param("cfl", "float", None, "solver.cfl", "", lo=1e-3, hi=2.0, nullable=True),
    Param("clamp", "float", None, "solver.clamp", "", lo=-1.0, hi=0.0, nullable=True),
    Param("tensile_k_over_h2", "float", None, "solver.tensile_k_over_h2", "", lo=0.0,
          nullable=True),
    Param("iterations", "int", None, "solver.iterations", "", lo=1, hi=100, nullable=True),
    Param("xsph", "float", None, "solver.xsph", "", lo=0.0, hi=1.0, nullable=True),
    Param("restitution", "float", None, "solver.restitution", "", lo=0.0, hi=1.0,
          nullable=True),
    Param("wall_density", "bool", None, "solver.wall_density", nullable=True),
))

DAM_BREAK = Section("dam_break", "Martin & Moyce (1952) dam break: a column a wide and "
                    "height_ratio * a high at the left wall of a long tank.", (
    Param("a", "float", 0.05715, "Column width a (2.25 in)", "m", lo=1e-6),
    Param("height_ratio", "float", 2.0, "Column height / a (n^2)", "", lo=0.1),
    Param("tank_length", "float", 6.0, "Tank length in units of a", "", lo=2.0),
    Param("tank_height", "float", 3.0, "Tank height in units of a", "", lo=1.0),
    Param("gravity", "float", 9.81, "Gravity", "m/s^2", lo=1e-6),
    Param("rest_density", "float", 1000.0, "Rest density rho0; mass = rho0 dx^2", "kg/m^2",
          lo=1e-9),
    Param("resolution", "int", 80, "R = particles across a (dx = a / R); --resolution sets it",
          "", lo=4, hi=1000),
    Param("settle", "bool", True, "Settle the column behind a gate (the right wall of an "
          "a-wide box) before the release, as in the experiment"),
    Param("settle_time", "float", 0.25, "Settling time behind the gate", "s", lo=0.0),
    Param("resettle_time", "float", 0.15, "Settling time after the column height was matched",
          "s", lo=0.0),
    Param("settle_xsph", "float", 0.3, "XSPH c while settling (damps the settling waves)", "",
          lo=0.0, hi=1.0),
    Param("match_height", "bool", True, "Add (or remove) rows after settling until the settled "
          "column is height_ratio * a high (the walls pack the fluid: README.md)"),
    Param("front_density", "float", 0.6, "The front is the right-most particle centre whose "
          "kernel density is at least this fraction of rho0 (lone splashes and pairs fall "
          "below) and that no gap wider than h separates from the body along x", "", lo=0.0,
          hi=1.0),
    Param("sample_dT", "float", 0.02, "Front sampling interval in T", "", lo=1e-4),
    Param("T_end", "float", 3.4, "Simulated duration in T = t sqrt(2 g / a)", "", lo=0.5),
    Param("window", "vec2", [0.4, 3.0], "T range of the experimental points that are scored",
          "", lo=0.0),
    Param("gate_shift", "float", 0.175, "Gate-removal lag: Z_exp(T) is compared with "
          "Z_sim(T - gate_shift)", "", lo=0.0, hi=1.0),
    Param("tol_mean_shifted", "float", 0.10, "Check: mean |dZ|/Z with the shift at most this",
          "", lo=0.0),
    Param("tol_max_shifted", "float", 0.20, "Check: max |dZ|/Z with the shift at most this", "",
          lo=0.0),
    Param("study_resolution", "int", 40, "R of the parameter study runs, at most `resolution` "
          "(0 = no study)", "", lo=0, hi=1000),
    Param("variants", "records", [], "Parameter study: each row is the case at "
          "study_resolution with these changes", item=VARIANT),
))

CONVERGENCE = Section("convergence", "The dam break at successively halved resolutions.", (
    Param("finest", "int", 80, "Finest R; --resolution sets it", "", lo=4, hi=1000),
    Param("levels", "int", 4, "Resolutions finest, finest/2, ... (those >= min_resolution)", "",
          lo=2, hi=8),
    Param("min_resolution", "int", 8, "Coarsest R allowed", "", lo=2),
    Param("tol_change", "float", 0.03, "Check: the front changes by at most this (mean "
          "|Z(R) - Z(R/2)| / Z) between the two finest levels", "", lo=0.0),
))

HYDROSTATIC = Section("hydrostatic", "A tank of water at rest: density with depth, interior "
                      "density error, centre-of-mass drift.", (
    Param("columns", "int", 80, "Particles across the tank", "", lo=4),
    Param("rows", "int", 40, "Particle rows (the nominal depth is rows * spacing)", "", lo=4),
    Param("spacing", "float", 0.0025, "Particle spacing dx; mass = rho0 dx^2", "m", lo=1e-6),
    Param("tank_height_ratio", "float", 2.0, "Tank height / nominal depth", "", lo=1.0),
    Param("gravity", "float", 9.81, "Gravity", "m/s^2", lo=1e-6),
    Param("rest_density", "float", 1000.0, "Rest density rho0", "kg/m^2", lo=1e-9),
    Param("settle_time", "float", 1.0, "Time before the measurement window", "s", lo=0.0),
    Param("window", "float", 0.5, "Measurement window (centre-of-mass drift)", "s", lo=1e-3),
    Param("samples", "int", 50, "Centre-of-mass samples in the window", "", lo=3),
    Param("bin_width", "float", 2.0, "Depth bins of the density profile, in dx", "", lo=0.25),
    Param("tol_interior_mean", "float", 0.01, "Check: interior mean |rho/rho0 - 1| below this",
          "", lo=0.0),
    Param("tol_interior_max", "float", 0.05, "Check: interior max |rho/rho0 - 1| below this", "",
          lo=0.0),
    Param("tol_drift", "float", 1e-3, "Check: centre-of-mass speed over the window below this "
          "fraction of sqrt(g D)", "", lo=0.0),
    Param("study_columns", "int", 40, "Parameter study tank: particles across (0 = no study)",
          "", lo=0),
    Param("study_rows", "int", 20, "Parameter study tank: rows", "", lo=1),
    Param("study_spacing", "float", 0.005, "Parameter study tank: spacing", "m", lo=1e-6),
    Param("variants", "records", [], "Parameter study rows (the first row is always the case's "
          "own settings)", item=VARIANT),
))

CASE_SECTIONS = {"dam_break": DAM_BREAK, "hydrostatic": HYDROSTATIC,
                 "convergence": CONVERGENCE}


def validation_dir() -> Path:
    """`validation/` of the source tree (or $TAICHI_PBF_VALIDATION_DIR, or ./validation)."""
    env = os.environ.get("TAICHI_PBF_VALIDATION_DIR")
    candidates = ([Path(env)] if env else []) + [
        Path(__file__).resolve().parents[2] / "validation", Path.cwd() / "validation"]
    for c in candidates:
        if (c / "dam_break").is_dir():
            return c
    raise ConfigError("validate: no validation/ folder found (looked in "
                      + ", ".join(str(c) for c in candidates)
                      + "); set TAICHI_PBF_VALIDATION_DIR")


def load_case(name: str, root: Path | None = None) -> tuple[Node, Node]:
    """(case settings, solver settings) of validation/<name>/case.yaml."""
    root = validation_dir() if root is None else root
    section = CASE_SECTIONS[name]
    path = root / name / "case.yaml"
    raw = {}
    if os.path.lexists(path):  # no case.yaml: the declared defaults; a broken one is an error
        raw = read_yaml_file(path, "validation case")
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping with keys {name}, solver")
    for key in raw:
        if key not in (name, "solver"):
            hint = did_you_mean(str(key), [name, "solver"])
            raise ConfigError(f"{path}: {key}: unknown section{hint}; allowed: {name}, solver")
    return (validate_section(section, raw.get(name), f"{path.name}:{name}"),
            validate_section(SOLVER, raw.get("solver"), f"{path.name}:solver"))


def load_reference(root: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) of Martin & Moyce's table, from validation/dam_break/reference.csv."""
    root = validation_dir() if root is None else root
    path = root / "dam_break" / "reference.csv"
    text = read_text(path, "reference table")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines or [c.strip() for c in lines[0].split(",")] != ["T", "Z"]:
        raise ConfigError(f"{path}: expected a header line 'T,Z' after the comment lines")
    try:
        data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], np.float64)
    except ValueError:
        data = np.zeros((0, 0))
    if data.ndim != 2 or data.shape[1:] != (2,) or not np.isfinite(data).all():
        raise ConfigError(f"{path}: expected rows of two finite numbers T,Z after the header")
    return data[:, 0], data[:, 1]


def with_variant(solver: Node, variant: Node) -> Node:
    """The solver settings with a variant's non-null solver keys applied."""
    values = solver.to_dict()
    for key, value in variant.to_dict().items():
        if key in values and value is not None:
            values[key] = value
    return validate_section(SOLVER, values, f"variant {variant.label!r}")


def solver_config(solver: Node, *, dx: float, rest_density: float, gravity: float,
                  height: float, box: list[float]) -> dict:
    """The `sim` section of a run in physical units for spacing dx and fluid height H."""
    h = solver.h_over_dx * dx
    dt = solver.cfl * h / math.sqrt(2.0 * gravity * height)
    return {"box": [float(box[0]), float(box[1])], "h": h, "mass": rest_density * dx * dx,
            "rest_density": rest_density, "dt": dt, "iterations": solver.iterations,
            "xsph": solver.xsph, "tensile_k": solver.tensile_k_over_h2 * h * h,
            "tensile_n": solver.tensile_n, "tensile_dq": solver.tensile_dq,
            "clamp": solver.clamp, "restitution": solver.restitution,
            "wall_density": solver.wall_density,
            "reynolds": 0.0}  # the firmware's decay is a rule of the patch's units


def gravity_config(g: float) -> dict:
    return {"source": "constant", "magnitude": float(g), "angle": -90.0}


def particles_scene(positions: np.ndarray) -> dict:
    """A scene holding exactly these particles (one 1 x 1 block each): how a settled state is
    carried into a new Simulation with the public API."""
    return {"blocks": [{"origin": [float(x), float(y)], "count": [1, 1], "spacing": 1.0}
                       for x, y in np.asarray(positions, np.float64)]}
