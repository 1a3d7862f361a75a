"""The firmware's worst case: the five scenarios of test/bench.c (-DFW_WORST_FRAMES) under QEMU,
a few frames each (the firmware command's report runs 120), the schedule of the main loop that
runs ahead into LED snapshots, the neighbour cap, the report's worst-case keys, and the
256-particle patch's image. Skipped, naming the tool, where the ARM toolchain or QEMU is
missing."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from taichi_pbf.config import load_config
from taichi_pbf.firmware import measure, report
from taichi_pbf.firmware.boards import BOARDS

ROOT = Path(__file__).resolve().parent.parent
PATCH = ROOT / "configs" / "patch.yaml"
PATCH_256 = ROOT / "configs" / "patch_256.yaml"
FRAMES = 4  # frames 0-3: 0, 2, 1 and 2 steps


def _need(*tools: str) -> None:
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        pytest.skip(f"{', '.join(missing)} not found (Debian: apt-get install "
                    "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")


@pytest.fixture(scope="module")
def patch_folder(tmp_path_factory) -> Path:
    """The patch's firmware sources and its fluid_config.h (its own scene), without the
    golden data (no Taichi run: the bench needs none)."""
    out = tmp_path_factory.mktemp("fw") / "patch"
    out.mkdir()
    measure.bench_folder(load_config(PATCH), out, own_scene=True)
    return out


@pytest.fixture(scope="module")
def worst(patch_folder) -> dict:
    _need("make", "arm-none-eabi-gcc", "qemu-system-arm")
    return measure.worst_case(patch_folder, FRAMES)


def test_five_scenarios_frame_by_frame(worst):
    """Every scenario ran FRAMES frames; its worst frame is the costliest of its frames and is
    the sum of its parts; a frame with steps costs more than the LED frame alone; the packed
    block starts with several times the pairs of the fluid at rest."""
    assert list(worst) == list(measure.SCENARIOS)
    for name, w in worst.items():
        assert w["frames"] == FRAMES and len(w["per_frame"]) == FRAMES, name
        assert w["total"] == max(w["per_frame"]), name
        assert abs(w["total"] - (w["solver"] + w["led"] + w["wire"])) <= 2, name
        # two steps, each timed alone as well (plus the frame rule's soft-float division and
        # the timer reads around them)
        assert w["steps"] == 2 and w["step_max"] <= w["solver"] <= 2 * w["step_max"] + 1000, name
        assert w["per_frame"][0] < min(w["per_frame"][1:]), name  # frame 0 runs no step
        assert len(w["per_step"]) == 5, name  # 0 + 2 + 1 + 2 steps
        assert w["window3"] >= 3 * min(w["per_frame"][1:]), name
    first = {k: w["per_step"][0][1] for k, w in worst.items()}  # pairs at the first step
    assert first["packed"] > 2.5 * first["corner"] and first["packed"] > 2.5 * first["tilt"]
    assert worst["packed"]["pairs_max"] > 2 * worst["corner"]["pairs_max"]
    # A denser start costs more: the packed block's first step against the fluid at rest.
    assert worst["packed"]["per_step"][0][0] > 1.3 * worst["tilt"]["per_step"][0][0]


def test_scenarios_differ_and_repeat(worst, patch_folder):
    """The scenarios are five different fluids, and a second run computes the same bits."""
    assert len({w["hash"] for w in worst.values()}) == 5
    again = measure.worst_case(patch_folder, FRAMES)
    assert {k: w["hash"] for k, w in again.items()} == {k: w["hash"] for k, w in worst.items()}
    assert {k: w["per_step"] for k, w in again.items()} == \
        {k: w["per_step"] for k, w in worst.items()}  # -icount: the same instructions too


def test_neighbour_cap_bounds_the_packed_step(patch_folder, worst):
    """-DPBF_NB_CAP=6: the packed block's first step (about 25 partners a slot) costs less than
    uncapped, and the cap changes that fluid (the Taichi run has no cap)."""
    _need("make", "arm-none-eabi-gcc", "qemu-system-arm")
    capped = measure.worst_case(patch_folder, FRAMES, "-DPBF_NB_CAP=6")
    assert capped["packed"]["per_step"][0][0] < 0.8 * worst["packed"]["per_step"][0][0]
    assert capped["packed"]["hash"] != worst["packed"]["hash"]


def test_ahead_schedule():
    """measure.ahead_period: one snapshot is the plain loop (the costliest frame); more
    snapshots let a costly frame borrow from cheap ones, never below the mean frame; a costly
    first frame has the periods up to its tick (frame f is shown at tick f + slots)."""
    frames = [1.0, 10.0, 10.0, 5.0, 10.0, 10.0, 5.0] * 4
    plain = measure.ahead_period(frames, 1)
    assert plain == pytest.approx(max(frames), rel=1e-9)
    periods = [measure.ahead_period(frames, s) for s in (1, 2, 3, 4)]
    assert periods == sorted(periods, reverse=True) and periods[2] < 0.9 * plain
    assert periods[-1] >= sum(frames) / len(frames) - 1e-9
    spike = [1.0, 100.0] + [1.0] * 40
    assert measure.ahead_period(spike, 3) == pytest.approx((1.0 + 100.0) / (1 + 3), rel=1e-6)


def test_report_names_the_worst_scenario(worst):
    """report.json's worst_case_frame_ms is the costliest frame of the five at the board's
    clock and the cycle model's CPI, with the scenario that set it; report.md says it."""
    cfg = load_config(PATCH)
    b = BOARDS["blackpill-f401"]
    row = {"1": 1, "2": 1, "3": 1, "4": 1, "led": 1, "wire": 1}
    figures = {"bench": row, "board_flash": 1, "board_ram": 1, "worst": worst}
    data = report.report_data(cfg, b, figures)
    name = max(worst, key=lambda k: worst[k]["total"])
    assert data["worst_case_scenario"] == name
    expect = worst[name]["total"] * report.CPI_RANGE[1] / b.clock_hz * 1e3 \
        + report.cost.IMU_BITS / report.cost.I2C_HZ * 1e3
    assert data["worst_case_frame_ms"] == pytest.approx(expect, abs=1e-3)
    assert data["worst_case_ahead_ms"] <= data["worst_case_frame_ms"]
    assert data["worst_case_ahead_scenario"] in measure.SCENARIOS
    text = "\n".join(report._worst_lines(cfg, worst, b))
    assert f"set by `{name}`" in text and text.count("\n| ") == 7
    assert list(json.loads(json.dumps(data))) == list(report.REPORT_KEYS)


def test_patch_256_image_builds_and_fits(tmp_path):
    """configs/patch_256.yaml: 256 particles, 2 iterations; its board image builds and fits
    the F401's 256 KB flash and 64 KB RAM."""
    _need("make", "arm-none-eabi-gcc", "arm-none-eabi-size")
    cfg = load_config(PATCH_256)
    assert cfg.sim.iterations == 2
    out = tmp_path / "fw256"
    out.mkdir()
    measure.bench_folder(cfg, out, own_scene=True)  # `taichi-pbf firmware`'s sources, no Taichi
    proc = subprocess.run(["make", "-s", "-C", str(out)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    sizes = measure.parse_sizes(measure._make(out, "size"))
    assert 0 < sizes["board_flash"] <= 256 * 1024 and 0 < sizes["board_ram"] <= 64 * 1024
    assert "#define PBF_N 256" in (out / "fluid_config.h").read_text()
