"""Parameter sweeps: a YAML spec (base config + grid / zip / random / repeats) expanded into
runs, every run validated first, run batched in this process, in worker processes or on Dask,
resumable, then tabled, ranked, plotted and shown on a contact sheet. See docs/sweeps.md.

    from taichi_pbf.sweep import load_spec, run_sweep
    sweep = load_spec("configs/sweep_tensile.yaml")   # ConfigError naming the spec line
    result = run_sweep(sweep, "runs/tensile")          # SweepResult: rows, counts, best
"""

from .execute import EXECUTORS, finished
from .runner import SweepResult, main, run_sweep
from .spec import DEFAULT_METRICS, KNOWN_METRICS, PlannedRun, Sweep, load_spec

__all__ = ["DEFAULT_METRICS", "EXECUTORS", "KNOWN_METRICS", "PlannedRun", "Sweep",
           "SweepResult", "finished", "load_spec", "main", "run_sweep"]
