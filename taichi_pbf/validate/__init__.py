"""`taichi-pbf validate [CASE ...] [--resolution R] [--out DIR] [--quiet]`: physics validation.

Cases (default: all three, in this order), each set up by `validation/<case>/case.yaml`:

  dam_break    Martin & Moyce (1952) surge front Z(T) at R = dam_break.resolution particles
               across the column (80 by default), scored against their table with and without
               the gate-removal shift; plus a parameter study at R = min(40, R) (unsettled
               release, halved dt, the package's clamp, a tensile term, h = 2 dx).
  convergence  the same dam break at R = finest, finest/2, ... (80, 40, 20, 10 by default):
               error against the experiment and self-convergence of the simulated front.
  hydrostatic  a settled tank (80 x 40 particles): density with depth, interior density error,
               centre-of-mass drift; plus a parameter study on a 40 x 20 tank.

`--resolution R` sets dam_break's R and the finest convergence level (the levels below it halve
it down to convergence.min_resolution); it does not change the hydrostatic tank. `--out DIR`
(default runs/validation) receives report.md, results.json and the PNG figures, all regenerated
by every call.

Exit codes: 0 every check passed; 1 at least one check failed (the report is still written and
says which); 2 bad input (unknown case, bad --resolution, bad case file: ConfigError).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..params import did_you_mean

CASE_NAMES = ("dam_break", "convergence", "hydrostatic")


@dataclass
class Check:
    case: str
    name: str
    value: float
    limit: float
    passed: bool
    note: str = ""


@dataclass
class Validation:
    out_dir: Path
    checks: list[Check] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    files: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)


def convergence_levels(finest: int, levels: int, min_resolution: int) -> list[int]:
    rs = sorted({finest // 2**k for k in range(levels) if finest // 2**k >= min_resolution})
    if len(rs) < 2:
        raise ConfigError(f"--resolution: {finest} leaves fewer than two convergence levels "
                          f">= {min_resolution} (need at least {2 * min_resolution})")
    return rs


def _check_cases(cases) -> list[str]:
    names = list(cases) if cases else list(CASE_NAMES)
    for c in names:
        if c not in CASE_NAMES:
            raise ConfigError(f"validate: unknown case {c!r}{did_you_mean(c, CASE_NAMES)}; "
                              f"allowed: {', '.join(CASE_NAMES)}")
    return [c for c in CASE_NAMES if c in names]  # fixed order, no repeats


def run_validation(cases=None, *, resolution: int | None = None,
                   out: str | Path = "runs/validation", quiet: bool = False) -> Validation:
    """Run the cases, write the report and figures into `out`; return the checks."""
    from . import cases as cf
    from . import dam_break as db
    from . import hydrostatic as hs
    from . import plots, report

    names = _check_cases(cases)
    if resolution is not None and not 4 <= resolution <= 1000:
        raise ConfigError(f"--resolution: {resolution} is out of range: allowed is an integer "
                          "in [4, 1000]")
    root = cf.validation_dir()
    T_ref, Z_ref = cf.load_reference(root)
    dam, solver = cf.load_case("dam_break", root)
    conv, _ = cf.load_case("convergence", root)
    tank, tank_solver = cf.load_case("hydrostatic", root)
    R_dam = resolution or dam.resolution
    levels = (convergence_levels(resolution or conv.finest, conv.levels, conv.min_resolution)
              if "convergence" in names else [])

    def log(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = Validation(out)
    from .. import runtime

    runtime.init("cpu")
    t_all = time.perf_counter()
    cache: dict = {}

    def dam_run(R: int, variant=None):
        """The case at resolution R, or with a parameter-study variant (cached: convergence
        reuses dam_break's run)."""
        key = (R, None if variant is None else variant.label)
        if key not in cache:
            s = solver if variant is None else cf.with_variant(solver, variant)
            settle = None if variant is None else variant.settle
            run = db.simulate(dam, s, R, settle=settle,
                              match_height=False if settle is False else None,
                              label="" if variant is None else variant.label, log=log)
            run.label = run.label or "case settings"
            cache[key] = db.score(run, dam, T_ref, Z_ref)
        return cache[key]

    sections = {}
    if "dam_break" in names:
        t0 = time.perf_counter()
        log(f"dam_break: R = {R_dam}")
        run = dam_run(R_dam)
        study = []
        R_study = min(dam.study_resolution, R_dam)
        if R_study and dam.variants:
            log(f"  parameter study: {len(dam.variants)} runs at R = {R_study}")
            study = [dam_run(R_study)] + [dam_run(R_study, v) for v in dam.variants]
        result.files += [plots.dam_break_front(out / "dam_break_front.png", run, T_ref, Z_ref,
                                               dam),
                         plots.dam_break_snapshots(out / "dam_break_snapshots.png", run, dam)]
        if study:
            result.files.append(plots.dam_break_study(out / "dam_break_study.png", study, T_ref,
                                                      Z_ref, dam))
        e = run.errors["shift"]
        result.checks += [
            Check("dam_break", f"mean |dZ|/Z with shift, R = {R_dam}", e["mean"],
                  dam.tol_mean_shifted, e["mean"] <= dam.tol_mean_shifted),
            Check("dam_break", f"max |dZ|/Z with shift, R = {R_dam}", e["max"],
                  dam.tol_max_shifted, e["max"] <= dam.tol_max_shifted)]
        sections["dam_break"] = (run, study)
        result.seconds["dam_break"] = time.perf_counter() - t0

    if "convergence" in names:
        t0 = time.perf_counter()
        log(f"convergence: R = {', '.join(map(str, levels))}")
        runs = [dam_run(R) for R in levels]
        from .measure import curve_difference

        diffs = []
        for coarse, fine in zip(runs[:-1], runs[1:], strict=True):
            d = curve_difference(coarse.T, coarse.Z, fine.T, fine.Z, tuple(dam.window))
            diffs.append({"R": fine.resolution, "coarse": coarse.resolution, "diff": d})
        for k in range(1, len(diffs)):
            ratio = diffs[k - 1]["diff"] / max(diffs[k]["diff"], 1e-12)
            diffs[k]["order"] = math.log(ratio) / math.log(
                diffs[k]["R"] / diffs[k - 1]["R"])
        result.files.append(plots.convergence(out / "convergence.png", runs, diffs, T_ref,
                                              Z_ref, dam))
        last = diffs[-1]
        result.checks.append(Check(
            "convergence", f"front change from R = {last['coarse']} to {last['R']} (mean "
            "|Z(R) - Z(R/2)| / Z)", last["diff"], conv.tol_change,
            last["diff"] <= conv.tol_change))
        sections["convergence"] = (runs, diffs)
        result.seconds["convergence"] = time.perf_counter() - t0

    if "hydrostatic" in names:
        t0 = time.perf_counter()
        log(f"hydrostatic: {tank.columns} x {tank.rows} tank")
        main_run = hs.simulate(tank, tank_solver, columns=tank.columns, rows=tank.rows,
                               spacing=tank.spacing, label="case settings", keep_state=True)
        log(f"  settled depth {main_run.depth / main_run.depth_nominal:.4f} D, interior "
            f"mean {100 * main_run.interior_mean:.2f} %, max {100 * main_run.interior_max:.2f} "
            f"%, {main_run.seconds:.1f} s")
        study = []
        if tank.study_columns:
            variants = [None, *tank.variants]  # None: the case's own settings
            log(f"  parameter study: {len(variants)} runs at {tank.study_columns} x "
                f"{tank.study_rows}")
            for v in variants:
                s = tank_solver if v is None else cf.with_variant(tank_solver, v)
                study.append((v, hs.simulate(tank, s, columns=tank.study_columns,
                                             rows=tank.study_rows, spacing=tank.study_spacing,
                                             label="case settings" if v is None else v.label)))
        result.files += [plots.hydrostatic(out / "hydrostatic_density.png", main_run, tank),
                         plots.hydrostatic_com(out / "hydrostatic_com.png", main_run)]
        result.checks += [
            Check("hydrostatic", "interior mean |rho/rho0 - 1|", main_run.interior_mean,
                  tank.tol_interior_mean, main_run.interior_mean < tank.tol_interior_mean),
            Check("hydrostatic", "interior max |rho/rho0 - 1|", main_run.interior_max,
                  tank.tol_interior_max, main_run.interior_max < tank.tol_interior_max),
            Check("hydrostatic", "centre-of-mass speed / sqrt(g D) over the window",
                  main_run.drift_ratio, tank.tol_drift, main_run.drift_ratio < tank.tol_drift)]
        sections["hydrostatic"] = (main_run, study)
        result.seconds["hydrostatic"] = time.perf_counter() - t0

    result.seconds["total"] = time.perf_counter() - t_all
    text = report.markdown(result, sections, dam=dam, solver=solver, tank=tank,
                           tank_solver=tank_solver, T_ref=T_ref, Z_ref=Z_ref, levels=levels,
                           command=_command(names, resolution, out))
    from ..atomic import write_text

    write_text(out / "report.md", text)
    write_text(out / "results.json", json.dumps(report.results_json(result, sections), indent=1)
               + "\n")
    result.files += ["report.md", "results.json"]
    for c in result.checks:
        log(f"{'PASS' if c.passed else 'FAIL'}  {c.case}: {c.name}: {c.value:.4g} "
            f"(limit {c.limit:.4g})")
    log(f"validation {'passed' if result.passed else 'FAILED'} in "
        f"{result.seconds['total']:.1f} s: {out / 'report.md'}")
    return result


def _command(names, resolution, out) -> str:
    parts = ["taichi-pbf", "validate", *names]
    if resolution is not None:
        parts += ["--resolution", str(resolution)]
    return " ".join(parts + ["--out", str(out)])


def main(args) -> int:
    """Entry point of `taichi-pbf validate` (args: the argparse namespace of cli.py)."""
    result = run_validation(getattr(args, "cases", None) or None,
                            resolution=getattr(args, "resolution", None),
                            out=getattr(args, "out", None) or "runs/validation",
                            quiet=bool(getattr(args, "quiet", False)))
    return 0 if result.passed else 1


__all__ = ["CASE_NAMES", "Check", "Validation", "convergence_levels", "main", "run_validation"]
