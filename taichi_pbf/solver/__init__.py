"""The PBF solver, laid out as the algorithm (docs/physics.md):

    tables.py      the per-simulation parameter, obstacle and push tables, declared by name
    sph.py         the smoothing kernels (poly6, spiky gradient)
    arrays.py      the kernels' array types and the row accessors every phase shares
    boundaries.py  walls, obstacles, walls that lend density, pushes
    lists.py       the neighbour list: binning, the build, the loops over a particle's neighbours
    phases.py      predict, the Jacobi pass, finish, measure
    drivers.py     the kernels: per-simulation and parallel drivers over the same phases
    simulation.py  Simulation and Diagnostics, the public surface
"""

from .. import frontend

frontend.install()  # before the kernels below are decorated (frontend.py)

from .drivers import PER_SIM_MAX  # noqa: E402
from .simulation import Diagnostics, Simulation  # noqa: E402

__all__ = ["Diagnostics", "PER_SIM_MAX", "Simulation"]
