"""taichi-pbf: 2D Position Based Fluids in Taichi, shown on a Neopixel LED matrix.

    from taichi_pbf import Config, Simulation
    sim = Simulation(Config())          # the 128-particle patch of the reference firmware
    sim.set_gravity(0.0, -100.0)
    sim.step(60)
    xy = sim.positions()                # (128, 2) float32, y-up
"""

from .lazy import lazy_getattr

# The one place the version is written (pyproject.toml reads it from here): importing
# importlib.metadata to look it up cost every process, the preview worker's too, about 30 ms.
__version__ = "0.1.0"

_LAZY = {  # importing taichi costs ~0.3 s: only pay it when the solver is used
    "Config": "config", "load_config": "config", "ConfigError": "errors",
    "SimulationError": "errors", "Simulation": "solver", "Diagnostics": "solver",
}

__all__ = sorted(_LAZY) + ["__version__"]

__getattr__ = lazy_getattr(__name__, _LAZY)
