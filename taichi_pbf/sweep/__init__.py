"""Parameter sweeps: a YAML spec (base config + grid / zip / random / repeats) expanded into
runs, every run validated first, run batched in this process, in worker processes or on Dask,
resumable, then tabled, ranked, plotted and shown on a contact sheet. See docs/sweeps.md.

    from taichi_pbf.sweep import load_spec, run_sweep
    sweep = load_spec("configs/sweep_tensile.yaml")   # ConfigError naming the spec line
    result = run_sweep(sweep, "runs/tensile")          # SweepResult: rows, counts, best
"""

from ..lazy import lazy_getattr

# Names resolved on first use: `taichi_pbf.sweep.spec` (reading and checking a spec) must stay
# free of the solver and Taichi, and importing this package must not pull them in for it.
_LAZY = {"EXECUTORS": "executors", "finished": "execute", "SweepResult": "runner", "main": "runner",
         "run_sweep": "runner", "DEFAULT_METRICS": "spec", "KNOWN_METRICS": "spec",
         "PlannedRun": "spec", "Sweep": "spec", "load_spec": "spec"}

__all__ = sorted(_LAZY)

__getattr__ = lazy_getattr(__name__, _LAZY)
