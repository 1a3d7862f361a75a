"""The names of a run's summary metrics (metrics.json "summary"): `run.py` computes them, the
sweep spec checks `metrics:` and `objective:` against them. Kept apart from run.py so a sweep
spec can be validated without importing the solver (and Taichi)."""

SUMMARY_METRICS = ("compression_mean", "compression_max", "kinetic_energy_mean", "lit_mean",
                   "flicker", "mean_ma", "peak_ma", "mean_mw", "runtime_h", "steps_per_s",
                   "steps", "sim_time_s", "led_count")
