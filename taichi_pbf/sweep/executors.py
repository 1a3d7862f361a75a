"""The ways a sweep's runs can execute, named once: `execute.py` implements them and the CLI's
`--executor` offers them. Kept apart from execute.py, which imports the solver, so building the
command line does not import Taichi."""

SMALL_SIM = 4096  # particles per run up to which the default executor batches runs together

EXECUTORS = {
    "batched": f"many sims in one set of kernels; the default up to {SMALL_SIM} particles",
    "sequential": "one run after another in this process, for comparison",
    "processes": "spawned worker processes; the default for larger sims",
    "dask": "a Dask cluster (--scheduler), or a local one",
}
