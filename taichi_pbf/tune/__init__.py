"""`taichi-pbf tune`: search a config's constants for the look the maker wants (splash up,
surface noise and squish down, ...) under constraints (the liquid regime, ms per frame on a
board, battery hours), with Optuna; trials run a batch at a time as one batched simulation.
See docs/tune.md.

    from taichi_pbf.tune import load_tune_spec, run_tune
    spec = load_tune_spec("configs/tune_splash.yaml")   # ConfigError naming the spec line
    result = run_tune(spec, "runs/tune_splash")          # TuneResult: trials, front, chosen
    report_folder("runs/tune_splash")                    # its report again, from the folder
    check_draws(tuned_cfg, base_cfg, spec, draws=10)     # the tuned config on fresh starts
"""

from ..lazy import lazy_getattr

# `spec` stays free of Taichi and Optuna; `study` and `report` import them when used.
_LAZY = {"load_tune_spec": "spec", "TuneSpec": "spec", "run_tune": "study",
         "TuneResult": "study", "main": "command", "EXECUTORS": "study",
         "report_folder": "study", "check_draws": "check"}

__all__ = sorted(_LAZY)

__getattr__ = lazy_getattr(__name__, _LAZY)
