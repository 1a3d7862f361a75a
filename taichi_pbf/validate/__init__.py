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

Layout, as in `sweep/`: `cases.py` declares the settings and reads the files; `dam_break.py`,
`convergence.py` and `hydrostatic.py` each simulate and score one case in `run(ctx)`;
`results.py` is what a case returns; `runner.py` runs the requested cases and writes the report
(`report.py`, `plots.py`).
"""

from ..lazy import lazy_getattr

# Names resolved on first use: the case modules import the solver (and Taichi), which reading
# and checking the case files (`cases.py`) does not need.
_LAZY = {"CASE_NAMES": "runner", "CaseResult": "results", "Check": "results", "Context": "runner",
         "Validation": "runner", "main": "runner", "run_validation": "runner",
         "convergence_levels": "convergence"}

__all__ = sorted(_LAZY)

__getattr__ = lazy_getattr(__name__, _LAZY)
