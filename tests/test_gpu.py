"""GPU backends compute the fluid the CPU computes (docs/performance.md, "GPU backends").

Each arch runs tests/gpu_cases.py in a subprocess of its own (its own ti.init); this process
computes the same cases on the CPU. Vulkan runs wherever a Vulkan driver exists (Mesa's software
lavapipe on CI, .ci/run installs it; without one the tests skip naming the packages, and fail
under CI); CUDA where a CUDA device exists, else they skip saying so.

What is claimed and checked, against the CPU (docs/reproducibility.md):
- positions after 1 and 10 steps within GPU_ULPS times the CPU's own drift over the same steps
  when every coordinate of the start moves by one ulp (tests/agreement.py, start_drift; the CPU
  computes it for each case), from calm starts (rest lattices) for the patch's parameters and
  four variants (tilted, stronger tensile term; 3 iterations, XSPH; a moving obstacle, a push and
  vorticity with the firmware's plain walls), for 10^4 particles in a deep block, and for the
  patch's own explosive start (four times rest density) after 1 step. GPU_ULPS = 4: Vulkan
  allows a division 2.5 ulp and a square root about 3 (CUDA's fast math uses approximations of
  the same order), where x64 rounds each within half an ulp, so a GPU step is a few ulps away
  from the CPU's in every gradient; measured on lavapipe (AMD EPYC host) the GPU stays within
  0.5x (1 step) and 1.2x (10 steps) of the one-ulp drift, a margin of 3.4x at worst;
- the stirred simulation with walls that lend density (wall_density) is the exception: its
  half-plane integral calls asin, whose precision Vulkan leaves to the driver (GLSL's asin is
  defined through atan, 4096 ulp), so its bound is a measured spread with a margin: within 1e-4
  / 1e-2 (measured on lavapipe 1.2e-5 / 9.3e-4 on two CPUs, 8x and 11x inside);
- the reference-oracle rest lattice within the CPU test's bounds (1e-4 after 5 steps, 1e-3 after
  10);
- a run folder's first frames: wire bytes equal except where a channel sits on a rounding edge
  (a byte off by one, in at most 1% of a frame's bytes);
- on the GPU itself: a rerun gives the same bits, and a batch gives each simulation's bits alone.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gpu_cases
import numpy as np
import pytest
import reference_oracle as oracle

HERE = Path(__file__).resolve().parent
ARCHS = ("vulkan", "cuda")
GPU_ULPS = 4  # see above
MEASURED_TOL = {"batch_3": {1: 1e-4, 10: 1e-2}}  # asin: see above


@pytest.fixture(scope="module", params=ARCHS)
def gpu(request, tmp_path_factory):
    arch = request.param
    out = tmp_path_factory.mktemp(arch) / "cases.npz"
    proc = subprocess.run([sys.executable, str(HERE / "gpu_cases.py"), arch, str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    if "UNAVAILABLE" in proc.stdout:
        reason = proc.stdout.split("UNAVAILABLE", 1)[1].strip()
        if arch == "vulkan" and os.environ.get("CI"):
            pytest.fail(f"CI must run the Vulkan tests: {reason}")
        pytest.skip(f"no {arch} device here: {reason}")
    return arch, dict(np.load(out))


@pytest.fixture(scope="module")
def cpu(tmp_path_factory):
    return gpu_cases.run_cases("cpu", tmp_path_factory.mktemp("cpu") / "run")


@pytest.fixture(scope="module")
def drift():
    """The CPU's one-ulp start drift of each case after 1 and 10 steps (case_b_steps)."""
    from agreement import start_drift

    from taichi_pbf.config import Config
    from taichi_pbf.solver import Simulation

    cases = [(f"batch_{b}", c) for b, c in enumerate(gpu_cases.batch_configs())]
    cases += [("patch_0", gpu_cases.batch_configs()[0]), ("big_0", gpu_cases.big_config())]
    out = {f"{name}_{s}": start_drift(lambda c=cfg: Simulation(c), s)
           for name, cfg in cases for s in (1, 10)}
    out["explosive_1"] = start_drift(lambda: Simulation(Config()), 1)
    return out


def bound(key: str, drift: dict) -> float:
    case, steps = key.rsplit("_", 1)
    measured = MEASURED_TOL.get(case)
    return measured[int(steps)] if measured else GPU_ULPS * drift[key]


@pytest.mark.parametrize("case, sims", [("patch", 1), ("batch", 5), ("big", 1)])
def test_positions_match_the_cpu(gpu, cpu, drift, case, sims):
    arch, got = gpu
    for b in range(sims):
        for steps in (1, 10):
            key = f"{case}_{b}_{steps}"
            err, tol = np.abs(got[key] - cpu[key]).max(), bound(key, drift)
            assert err <= tol, f"{arch} {key}: max |x_gpu - x_cpu| = {err:.3g} (bound {tol:.3g})"
    if case == "big":
        assert len(got["big_0_1"]) == 10_000


def test_the_explosive_start_stays_within_its_own_chaos(gpu, cpu, drift):
    _arch, got = gpu
    err, tol = np.abs(got["explosive_1"] - cpu["explosive_1"]).max(), bound("explosive_1", drift)
    assert err <= tol, f"{err:.3g} against {tol:.3g}"


def test_a_batch_gives_each_simulation_its_bits_alone_and_reruns_repeat(gpu):
    _arch, got = gpu
    for b in range(len(gpu_cases.batch_configs())):
        assert got[f"batch_{b}_10"].tobytes() == got[f"alone_{b}_10"].tobytes()
    assert got["patch_0_10"].tobytes() == got["patch_0_10_rerun"].tobytes()


def test_the_rest_lattice_follows_the_reference(gpu):
    _arch, got = gpu
    x0 = oracle.block((0.25, 0.25), (16, 8), 0.5)
    want = oracle.run(x0, np.tile(np.array([0.0, -100.0], np.float32), (10, 1)), record=(5, 10))
    assert np.abs(got["oracle_5"] - want[5]).max() < 1e-4
    assert np.abs(got["oracle_10"] - want[10]).max() < 1e-3


def test_a_run_folder_lights_the_leds_the_cpu_lights(gpu, cpu):
    _arch, got = gpu
    a, b = got["run_wire"].astype(int), cpu["run_wire"].astype(int)
    assert a.shape == b.shape and len(a) >= gpu_cases.RUN_FRAMES
    diff = np.abs(a - b)
    assert diff.max() <= 1, "a byte differs by more than a rounding edge"
    assert (diff > 0).sum(axis=1).max() <= 0.01 * a.shape[1]
