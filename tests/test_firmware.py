"""`taichi-pbf firmware`: the C solver and LED stage against the Taichi run (host `make test`
through cc), the Cortex-M4F build and the QEMU run (skipped, naming the tool, where the ARM
toolchain or QEMU is missing), the tables, and the refusals."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from taichi_pbf import cli, firmware
from taichi_pbf.config import Config, load_config
from taichi_pbf.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
PATCH = ROOT / "configs" / "patch.yaml"


def _need(*tools: str) -> None:
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        pytest.skip(f"{', '.join(missing)} not found (Debian: apt-get install "
                    "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm; cc and make "
                    "from build-essential)")


def _make(folder: Path, target: str) -> str:
    proc = subprocess.run(["make", "-s", "-C", str(folder), target], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


@pytest.fixture(scope="module")
def patch_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fw") / "patch"
    assert cli.main(["firmware", str(PATCH), "--out", str(out), "--no-measure"]) == 0
    return out


def test_folder_is_self_contained(patch_folder):
    names = {p.name for p in patch_folder.iterdir()}
    assert set(firmware.SOURCES) | {"fluid_config.h", "golden.h", "report.md"} <= names
    header = (patch_folder / "fluid_config.h").read_text()
    assert "#define PBF_N 128" in header and "#define LED_COUNT 64" in header
    assert "Not measured" in (patch_folder / "report.md").read_text()


def test_host_golden_test_passes(patch_folder):
    _need("cc", "make")
    text = _make(patch_folder, "test")
    assert "golden: PASS" in text
    # The LED stage on the Taichi positions is byte-exact for every frame, and the solver's
    # first frames agree closely enough to be compared byte for byte too.
    assert text.count("from the Taichi positions: identical") == len(
        firmware.frame_steps(load_config(PATCH), firmware.GOLDEN_STEPS))
    assert "leds frame 3 (step 5) from the C positions: identical" in text


def test_pairs_pool_overflow_rescans(tmp_path):
    """With a pool of one pair every particle falls back to scanning its cells again: the
    same answer, only slower."""
    _need("cc", "make")
    firmware.write_folder(load_config(PATCH), tmp_path, measure=False)
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path), "test",
                           "EXTRA_CFLAGS=-DPBF_NB_POOL=1"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and "golden: PASS" in proc.stdout, proc.stdout + proc.stderr


def test_arm_build_and_emulator(patch_folder, tmp_path):
    _need("make", "arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")
    text = _make(patch_folder, "arm")
    sizes = firmware.parse_sizes(text)
    assert "No such file" not in text
    assert 0 < sizes["flash"] < sizes["image_flash"] < 1024 * 1024
    assert 0 < sizes["ram"] < sizes["image_ram"] < 128 * 1024
    cost = firmware.parse_emulate(_make(patch_folder, "emulate"))  # raises unless it passed
    assert 0 < cost["step"] < cost["frame"]


def test_report_table(tmp_path):
    _need("make", "arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")
    cfg = load_config(PATCH)
    table = firmware.measure_table(cfg)
    assert sorted(table) == list(firmware.TABLE_N)
    for n in firmware.TABLE_N:
        steps = [table[n][str(it)] for it in firmware.TABLE_ITERATIONS]
        assert steps == sorted(steps) and table[n]["led"] > 0  # more passes cost more
    assert table[512]["2"] > 3 * table[128]["2"]  # about linear in N at equal neighbours
    text = firmware.report_text(cfg, {"flash": 1, "ram": 2, "image_flash": 3, "image_ram": 4,
                                      "emulate": {"step": 5, "led": 6, "frame": 7},
                                      "table": table})
    assert "| 512 |" in text and "cycles per instruction" in text


# Each variant exercises LED modes and solver options the patch does not use; the golden test
# compares the C against the Taichi run of that very config.
VARIANTS = {
    "occupancy_rotated": {"leds.mode": "occupancy", "leds.rotate": 90, "leds.flip_x": True,
                          "leds.color_order": "BRG", "leds.brightness": 128,
                          "leds.max_ma": 300.0, "leds.width": 6, "leds.height": 4},
    "hysteresis_round": {"leds.mode": "hysteresis", "leds.splat": "bilinear",
                         "leds.palette": "level", "leds.smoothing": 0.5, "leds.shape": "round",
                         "leds.margin": 0.5, "leds.start": "top-right", "leds.major": "columns"},
    "obstacles_walls": {"scene.obstacles": [{"lower": [3.0, 0.0], "upper": [5.0, 1.2]},
                                            {"lower": [0.0, 2.5], "upper": [1.5, 3.0]}],
                        "sim.wall_density": True},
    "pushes_max_speed": {"interaction.pushes": [
                             {"t0": 0.02, "t1": 0.07, "center": [4.0, 0.5], "radius": 1.5,
                              "strength": 2000.0},
                             {"t0": 0.0, "t1": 0.04, "center": [1.0, 1.0], "radius": 1.0,
                              "strength": -500.0}],
                         "sim.max_speed": 8.0},
    "vorticity": {"sim.vorticity": 2.0, "gravity.source": "constant", "gravity.angle": -30.0},
    "vorticity_xsph": {"sim.vorticity": 0.5, "sim.xsph": 0.02, "sim.wall_density": True},
    "count_walls_xsph": {"leds.mode": "count", "sim.wall_density": True, "sim.xsph": 0.01,
                         "sim.reynolds": 0.0, "leds.gamma": 2.2, "leds.width": 16,
                         "leds.height": 16},
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_variants_match_the_taichi_run(name, tmp_path):
    _need("cc", "make")
    cfg = load_config(PATCH).replace(VARIANTS[name])
    firmware.write_folder(cfg, tmp_path, measure=False)
    text = _make(tmp_path, "test")
    assert "golden: PASS" in text and "from the Taichi positions: FAIL" not in text


def test_wire_cells_follow_the_stage():
    cfg = Config().replace({"leds.rotate": 270, "leds.flip_y": True, "leds.shape": "round",
                            "leds.width": 5, "leds.height": 7})
    stage = firmware.led_stage(cfg)
    rows, cols = stage.sample_shape
    picture = np.arange(rows * cols, dtype=np.float64).reshape(rows, cols)
    shown = stage.orient(picture)
    cells = firmware.wire_cells(stage)
    for (y, x), k in np.ndenumerate(stage.index):
        if k >= 0:
            assert cells[k] == shown[y, x]
    assert len(cells) == stage.count < 35


@pytest.mark.parametrize("key, value", [("leds.palette", "speed")])
def test_refuses_what_the_c_lacks(key, value, tmp_path, capsys):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        firmware.check_supported(Config().replace({key: value}))
    code = cli.main(["firmware", str(PATCH), "--out", str(tmp_path / "x"), "--no-measure",
                     "--set", f"{key}={value}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0]
    assert not (tmp_path / "x").exists()


def test_refuses_moving_obstacles():
    cfg = Config().replace({"scene.obstacles": [{"lower": [3, 0], "upper": [5, 2],
                                                 "amplitude": [1, 0], "frequency": 0.5}]})
    with pytest.raises(ConfigError, match=r"scene\.obstacles\[0\]\.frequency"):
        firmware.check_supported(cfg)


def test_literals_are_exact():
    for v in (0.1, 1e-6, -0.005, 8.0, 1.0 / 3.0):
        lit = firmware.f32(v)
        assert lit.endswith("f") and float.fromhex(lit[:-1]) == float(np.float32(v))
        assert float.fromhex(firmware.f64(v)) == v


def test_sources_ship_with_the_package():
    for name in firmware.SOURCES:
        assert (firmware.source_dir() / name).is_file(), name
    pyproject = (ROOT / "pyproject.toml").read_text()
    for pattern in ("firmware/*.c", "firmware/*.h", "firmware/*.ld", "firmware/Makefile"):
        assert pattern in pyproject


def test_cycle_model():
    from taichi_pbf.firmware.cpi import _cycles

    assert _cycles("vsqrt.f32", "s0, s1", False, False, False) == 14
    assert _cycles("vadd.f32", "s0, s1, s2", False, False, True) == 1
    assert _cycles("bne", "#0x8000", True, False, False) == 2  # refill on an ART hit
    assert _cycles("bne", "#0x8000", True, False, True) == 6  # 3 + 2 wait states
    assert _cycles("bne", "#0x8000", False, False, True) == 1  # not taken
    assert _cycles("pop", "{r4, r5, pc}", True, False, False) == 5
    assert _cycles("ldr", "r0, [r1]", False, True, False) == 1  # pipelined after a load


def test_coincident_pairs_and_corners_match_the_taichi_run(tmp_path):
    """The rules the gentle start never reaches: two particles at the same point (the lower
    index is pushed along +x), particles in a corner moving into both walls (each axis
    reflects), pulled sideways so the fluid piles into the bottom-left corner."""
    _need("cc", "make")
    cfg = load_config(PATCH)
    start = firmware.gentle_start(cfg)
    start[5] = start[6]
    start[40] = start[41]
    start[0] = (0.0, 0.0)
    gravity = np.tile(np.float32([-60.0, -80.0]), (firmware.GOLDEN_STEPS, 1))
    golden = firmware.golden_vectors(cfg, start=start, gravity=gravity)
    firmware.write_folder(cfg, tmp_path, measure=False, golden=golden)
    assert "golden: PASS" in _make(tmp_path, "test")


def test_a_wrong_byte_fails(tmp_path):
    """The golden test is not lenient: one wrong byte in the golden frames fails both the LED
    check on the Taichi positions and the one on the C positions (identical positions leave no
    rounding edge to blame)."""
    _need("cc", "make")
    cfg = load_config(PATCH)
    golden = firmware.golden_vectors(cfg)
    golden["wire"][0][10] ^= 0x40
    firmware.write_folder(cfg, tmp_path, measure=False, golden=golden)
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path), "test"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode != 0 and "golden: FAIL" in proc.stdout
    assert "leds frame 0 (step 0) from the Taichi positions: FAIL, 1 of 192 bytes" in proc.stdout
    assert "leds frame 0 (step 0) from the C positions: 1 bytes differ, FAIL" in proc.stdout


def test_out_must_be_a_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = cli.main(["firmware", str(PATCH), "--out", str(blocker), "--no-measure"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--out" in err[0]
