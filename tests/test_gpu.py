"""GPU backends compute the fluid the CPU computes (docs/performance.md, "GPU backends").

Each arch runs tests/gpu_cases.py in a subprocess of its own (its own ti.init); this process
computes the same cases on the CPU. Vulkan runs wherever a Vulkan driver exists (Mesa's software
lavapipe on CI, .ci/run installs it; without one the tests skip naming the packages, and fail
under CI); CUDA where a CUDA device exists, else they skip saying so.

What is claimed and checked, against the CPU:
- positions within 1e-5 after 1 step and 1e-4 after 10 from calm starts (rest lattices) for the
  patch's parameters and three variants (tilted, stronger tensile term; 3 iterations, XSPH; a
  moving obstacle, a push and vorticity with the firmware's plain walls);
- looser, as measured on lavapipe with a margin: within 1e-4 / 1e-2 for that stirred simulation
  with walls that lend density (wall_density; measured 1.2e-5 / 9.3e-4, against 4.8e-7 / 2.0e-5
  with plain walls: its half-plane integral calls asin, whose precision Vulkan leaves to the
  driver), and 1e-5 / 1e-3 for 10^4 particles in a deep block (measured 2.4e-7 / 1.7e-4: a
  step's rounding grows over 10 steps of a deep column; a 1e-7 shift of the start moves the CPU's
  own result by 4e-5 there);
- the patch's own explosive start (four times rest density), where a 1e-6 change of the start
  moves the CPU's own result by 1e-3 after one step: within 1e-4 after 1 step;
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
STEP_TOL = {1: 1e-5, 10: 1e-4}
LOOSE_TOL = {"batch_3": {1: 1e-4, 10: 1e-2}, "big_0": {1: 1e-5, 10: 1e-3}}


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


@pytest.mark.parametrize("case, sims", [("patch", 1), ("batch", 4), ("big", 1)])
def test_positions_match_the_cpu(gpu, cpu, case, sims):
    arch, got = gpu
    for b in range(sims):
        for steps, tol in LOOSE_TOL.get(f"{case}_{b}", STEP_TOL).items():
            key = f"{case}_{b}_{steps}"
            err = np.abs(got[key] - cpu[key]).max()
            assert err < tol, f"{arch} {key}: max |x_gpu - x_cpu| = {err:.3g} (bound {tol})"
    if case == "big":
        assert len(got["big_0_1"]) == 10_000


def test_the_explosive_start_stays_within_its_own_chaos(gpu, cpu):
    _arch, got = gpu
    assert np.abs(got["explosive_1"] - cpu["explosive_1"]).max() < 1e-4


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
