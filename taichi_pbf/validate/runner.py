"""`run_validation`: check the request -> load every case file -> each case's `run()` -> report.
And `main`, what `taichi-pbf validate` calls. The cases themselves are `dam_break.py`,
`convergence.py` and `hydrostatic.py`, each with a `run(ctx) -> CaseResult`."""

from __future__ import annotations

import importlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from ..params import did_you_mean
from . import cases as cf
from .results import Check

CASE_NAMES = ("dam_break", "convergence", "hydrostatic")  # also the order they run in


@dataclass
class Validation:
    out_dir: Path
    checks: list[Check] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    files: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)


@dataclass
class Context:
    """What the cases read: their settings, the experiment, the request, where figures go, the
    log, and the dam-break runs they share (convergence reuses dam_break's)."""

    out: Path
    resolution: int | None  # --resolution, or None for the case files' own
    log: Callable[[str], None]
    root: Path = field(default_factory=cf.validation_dir)
    levels: list[int] = field(default_factory=list)  # convergence resolutions, when it runs
    dam_runs: dict = field(default_factory=dict)  # (R, variant label) -> scored run

    def __post_init__(self):
        self.T_ref, self.Z_ref = cf.load_reference(self.root)
        self.dam, self.solver = cf.load_case("dam_break", self.root)
        self.conv, _ = cf.load_case("convergence", self.root)
        self.tank, self.tank_solver = cf.load_case("hydrostatic", self.root)


def check_cases(cases) -> list[str]:
    names = list(cases) if cases else list(CASE_NAMES)
    for c in names:
        if c not in CASE_NAMES:
            raise ConfigError(f"validate: unknown case {c!r}{did_you_mean(c, CASE_NAMES)}; "
                              f"allowed: {', '.join(CASE_NAMES)}")
    return [c for c in CASE_NAMES if c in names]  # fixed order, no repeats


def run_validation(cases=None, *, resolution: int | None = None,
                   out: str | Path = "runs/validation", quiet: bool = False) -> Validation:
    """Run the cases, write the report and figures into `out`; return the checks."""
    from .. import runtime
    from ..atomic import write_text
    from ..outputs import prepare_dir
    from . import report
    from .convergence import convergence_levels

    names = check_cases(cases)
    if resolution is not None and not 4 <= resolution <= 1000:
        raise ConfigError(f"--resolution: {resolution} is out of range: allowed is an integer "
                          "in [4, 1000]")

    def log(msg: str) -> None:
        if not quiet:
            print(msg, file=sys.stderr, flush=True)

    out = Path(out)
    ctx = Context(out=out, resolution=resolution, log=log)
    if "convergence" in names:  # a bad --resolution is reported before anything runs
        ctx.levels = convergence_levels(resolution or ctx.conv.finest, ctx.conv.levels,
                                        ctx.conv.min_resolution)
    prepare_dir(out)  # an --out that cannot be made or written: one line, before any case runs
    runtime.init("cpu")
    result, sections = Validation(out), {}
    t_all = time.perf_counter()
    for name in names:
        t0 = time.perf_counter()
        case = importlib.import_module(f".{name}", __package__).run(ctx)
        result.checks += case.checks
        result.files += case.files
        sections[name] = case.data
        result.seconds[name] = time.perf_counter() - t0
    result.seconds["total"] = time.perf_counter() - t_all
    text = report.markdown(result, sections, dam=ctx.dam, solver=ctx.solver, tank=ctx.tank,
                           tank_solver=ctx.tank_solver, T_ref=ctx.T_ref, Z_ref=ctx.Z_ref,
                           levels=ctx.levels, command=_command(names, resolution, out))
    write_text(out / "report.md", text)
    # Plain json.dumps: a convergence order can be inf or nan, which strict JSON refuses.
    write_text(out / "results.json",
               json.dumps(report.results_json(result, sections), indent=1) + "\n")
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
