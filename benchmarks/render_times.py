"""Rendering cost per frame: the field view at 512 x 512 from 10^4 and 10^5 particles (density
sampling included), and the default patch's whole side-by-side frame (sampling, field view, LED
view with glow, composition), against the same patch's simulation time per frame.

    python benchmarks/render_times.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout, not an install

import render  # noqa: E402
from taichi_pbf import sampler  # noqa: E402
from taichi_pbf.config import load_config  # noqa: E402
from taichi_pbf.previews import Views  # noqa: E402
from taichi_pbf.run import Frame, led_stage  # noqa: E402
from taichi_pbf.solver import Simulation  # noqa: E402


def best_ms(fn, repeats: int = 15) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * min(times)


def field_case(n: int) -> dict:
    side = np.sqrt(n) * 0.88 * 1.4  # a tank at the benchmark's spacing, fluid filling 1/2
    rng = np.random.default_rng(0)
    pos = rng.uniform([0, 0], [side, side / 2], size=(n, 2)).astype(np.float32)
    box = (side, side)
    grid = render.field_shape(box, (256, 256))

    def frame():
        rho = sampler.density_grid(pos, box, grid, h=1.1, mass=0.88**2, rest_density=1.0)
        return render.field_view(rho, box=box, size_px=(512, 512), gravity=(0.0, -9.8))

    return {"case": f"field view 512 x 512, {n:,} particles", "ms": best_ms(frame)}


def patch_case() -> list[dict]:
    cfg = load_config("configs/patch.yaml")
    sim = Simulation(cfg)
    sim.step(300)
    stage = led_stage(cfg)

    pos, vel = sim.positions(), sim.velocities()
    fr = Frame(0, sim.time, pos, vel, np.array([0.0, -100.0]), sim.diagnostics(),
               stage.frame(pos, vel))

    v = Views(cfg, stage, None)  # the pictures of a run's frame, no GIF files
    render_ms = best_ms(lambda: v.add(fr))

    def sim_frame():  # what the run does per frame besides rendering
        sim.step(2)
        sim.positions(), sim.velocities(), sim.diagnostics()
        stage.frame(sim.positions(), sim.velocities())

    sim_ms = best_ms(sim_frame) * (1.0 / 60.0 / cfg.sim.dt) / 2.0  # 1.67 steps per frame
    return [{"case": "patch side-by-side frame (320 px, glow)", "ms": render_ms},
            {"case": "patch simulation per frame (steps, readback, LED stage)", "ms": sim_ms}]


def main() -> None:
    rows = [field_case(10_000), field_case(100_000), *patch_case()]
    for r in rows:
        print(f"{r['case']:<58} {r['ms']:7.2f} ms")


if __name__ == "__main__":
    main()
