"""The cases the GPU tests compare against the CPU, computed by one function on either side.

    python tests/gpu_cases.py ARCH OUT.npz     # ti.init(ARCH) in this process, then every case

The test process runs on the CPU (one ti.init per process, tests/conftest.py), so tests/test_gpu.py
computes the CPU side itself and runs this file in a subprocess for the GPU side. A process that
cannot start ARCH prints `UNAVAILABLE <reason>` and exits 0.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import reference_oracle as oracle  # noqa: E402

PATCH = HERE.parent / "configs" / "patch.yaml"
RUN_FRAMES = 4


# A block at rest spacing (sqrt(mass / rho0) = 0.5). The patch's own start, a block at four
# times rest density, amplifies any rounding a thousandfold a step (docs/performance.md), so
# the position bounds are checked from calm starts and the explosive one against that chaos.
REST = {"origin": [0.25, 0.25], "count": [16, 8], "spacing": 0.5}


def batch_configs():
    """Five different simulations from rest lattices: the patch's parameters, a tilted one with
    more tensile correction, one with 3 iterations and XSPH, and two with a moving obstacle, a
    push and vorticity: one with the firmware's plain walls, one with walls that lend density
    (wall_density, whose half-plane integral calls asin: see test_gpu.py's bounds)."""
    from taichi_pbf.config import Config

    rest = {"scene.blocks": [REST]}
    stirred = {"sim": {"iterations": 3, "wall_density": True, "vorticity": 5.0},
               "scene": {"obstacles": [{"lower": [3.0, 5.0], "upper": [5.0, 6.0],
                                        "amplitude": [0.5, 0.0], "frequency": 0.5}],
                         "blocks": [{**REST, "count": [14, 9]}]},
               "interaction": {"pushes": [{"t0": 0.0, "t1": 0.5, "center": [4.0, 2.0],
                                           "radius": 2.0, "strength": 300.0}]}}
    return [
        Config().replace(rest),
        Config().replace({**rest, "sim.tensile_k": 0.05, "gravity.angle": -60}),
        Config().replace({**rest, "sim.iterations": 3, "sim.xsph": 0.02,
                          "gravity.angle": -120}),
        Config(stirred),
        Config(stirred).replace({"sim.wall_density": False}),
    ]


def big_config():
    """10^4 particles at rest spacing, filling the bottom of a 100 x 40 tank."""
    from taichi_pbf.config import Config

    return Config({"sim": {"box": [100.0, 40.0]},
                   "scene": {"blocks": [{**REST, "count": [200, 50]}]}})


def positions_after(sim, steps=(1, 10)) -> dict:
    out, done = {}, 0
    for s in steps:
        sim.step(s - done)
        done = s
        out[s] = [sim.positions(b) for b in range(sim.nsim)]
    return out


def run_cases(arch: str, run_dir: Path) -> dict[str, np.ndarray]:
    from taichi_pbf.solver import Simulation

    out: dict[str, np.ndarray] = {}
    for name, cfgs in (("patch", [batch_configs()[0]]), ("batch", batch_configs()),
                       ("big", [big_config()])):
        got = positions_after(Simulation(cfgs, arch=arch))
        for s, pos in got.items():
            for b, p in enumerate(pos):
                out[f"{name}_{b}_{s}"] = p
    for b, cfg in enumerate(batch_configs()):  # batch = alone
        out[f"alone_{b}_10"] = positions_after(Simulation(cfg, arch=arch))[10][0]
    out["patch_0_10_rerun"] = positions_after(Simulation(batch_configs()[0], arch=arch))[10][0]
    # The patch's own, explosive start.
    from taichi_pbf.config import Config

    for s, pos in positions_after(Simulation(Config(), arch=arch), (1, 2)).items():
        out[f"explosive_{s}"] = pos[0]
    # The reference oracle's rest lattice (tests/test_reference.py).
    sim = Simulation(batch_configs()[0], arch=arch)
    sim.set_state(oracle.block((0.25, 0.25), (16, 8), 0.5))
    down = np.tile(np.array([0.0, -100.0], np.float32), (10, 1))
    sim.step(5, gravity=down[:5])
    out["oracle_5"] = sim.positions()
    sim.step(5, gravity=down[5:])
    out["oracle_10"] = sim.positions()
    # A run folder: the first frames of the default run.
    from taichi_pbf.cli import main

    main(["run", str(PATCH), "--arch", arch, "--frames", str(RUN_FRAMES), "--out",
          str(run_dir), "--quiet", "--set", f"scene.blocks={json.dumps([REST])}"])
    out["run_wire"] = np.load(run_dir / "leds.npz")["wire"]
    return out


def main(argv: list[str]) -> int:
    arch, dest = argv[0], Path(argv[1])
    from taichi_pbf import runtime
    from taichi_pbf.errors import ConfigError

    try:
        runtime.init(arch)
    except ConfigError as err:
        print(f"UNAVAILABLE {err}")
        return 0
    np.savez(dest, **run_cases(arch, dest.parent / f"run_{arch}"))
    print("DONE")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
