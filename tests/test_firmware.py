"""`taichi-pbf firmware`: the C solver and LED stage against the Taichi run (host `make test`
through cc: the golden test, then the driver tests against register fakes), the board images,
the golden image and the board image in QEMU (skipped, naming the tool, where the ARM toolchain
or QEMU is missing), the report, and the refusals."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from taichi_pbf import cli, firmware
from taichi_pbf.config import Config, load_config
from taichi_pbf.errors import ConfigError
from taichi_pbf.firmware.boards import BOARDS
from taichi_pbf.firmware.sources import GENERATED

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
    names = {str(p.relative_to(patch_folder)) for p in patch_folder.rglob("*") if p.is_file()}
    assert set(firmware.SOURCES) | set(GENERATED) | {"report.md", "report.json"} <= names
    assert "boards/blackpill-f401/memory.ld" in names and "boards/qemu-f405/memory.ld" in names
    assert "boards/blackpill-f411/memory.ld" not in names  # only the chosen board (+ QEMU's)
    header = (patch_folder / "fluid_config.h").read_text()
    assert "#define PBF_N 128" in header and "#define LED_COUNT 64" in header
    assert "Not measured" in (patch_folder / "report.md").read_text()
    assert "BOARD = blackpill-f401" in (patch_folder / "board.mk").read_text()


def test_host_golden_and_driver_tests_pass(patch_folder):
    _need("cc", "make")
    text = _make(patch_folder, "test")
    assert "golden: PASS" in text and "drivers: PASS" in text and "FAIL" not in text
    # The LED stage (single precision) on the Taichi positions is byte-exact for every frame,
    # and the solver's first frames agree closely enough to be compared byte for byte too.
    assert text.count("from the Taichi positions: identical") == len(
        firmware.frame_steps(load_config(PATCH), firmware.GOLDEN_STEPS))
    assert "leds frame 3 (step 5) from the C positions: identical" in text
    # The two coincident pairs of the golden start are in it.
    start = firmware.golden_start(load_config(PATCH))
    assert len({tuple(p) for p in start.tolist()}) == len(start) - 2


@pytest.mark.parametrize("mutation, lines", [
    ("viscous decay", [("        v.x *= PBF_DECAY;", "        (void)0;"),
                       ("        v.y *= PBF_DECAY;", "        (void)0;")]),
    ("coincident-pair rule", [("        slot[k].rho += LAMBDA(k) + LAMBDA(j);",
                               "        (void)k, (void)j;"),
                              ("            a->rho += lk + LAMBDA(j);", "            (void)j;")]),
])
def test_golden_test_catches_a_dropped_rule(mutation, lines, tmp_path):
    """The golden test is tight enough to fail a solver without the viscous decay or without
    the push of coincident pairs (the seed's passed both)."""
    _need("cc", "make")
    firmware.write_folder(load_config(PATCH), tmp_path, measure=False)
    src = tmp_path / "solver" / "pbf.c"
    text = src.read_text()
    for old, new in lines:
        assert text.count(old) == 1, (mutation, old)
        text = text.replace(old, new)
    src.write_text(text)
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path), "build/golden_host"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(tmp_path / "build" / "golden_host")], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode != 0 and "golden: FAIL" in run.stdout, mutation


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


@pytest.mark.parametrize("board", sorted(BOARDS))
def test_board_image_builds_and_fits(board, tmp_path):
    """`make` gives fluid.elf and fluid.bin for each board, inside its memory, with the
    vector table at the start of its flash; every C file builds with -Werror; and the README's
    example (app/example.c) builds for the board."""
    _need("make", "cc", "arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-objcopy")
    b = BOARDS[board]
    firmware.write_folder(load_config(PATCH), tmp_path, board=board, measure=False)
    _make(tmp_path, "all")
    assert (tmp_path / "fluid.elf").is_file() and (tmp_path / "fluid.bin").stat().st_size > 4096
    sizes = firmware.parse_sizes(_make(tmp_path, "size"))
    assert 0 < sizes["board_flash"] <= b.flash_bytes and 0 < sizes["board_ram"] <= b.ram_bytes
    words = np.frombuffer((tmp_path / "fluid.bin").read_bytes()[:8], "<u4")
    assert words[0] == 0x20000000 + b.ram_bytes  # initial stack pointer: the top of its RAM
    assert b.flash_origin < words[1] < b.flash_origin + sizes["board_flash"]  # reset handler
    assert "every C file builds" in _make(tmp_path, "warnings")
    _make(tmp_path, "example")
    assert (tmp_path / "build" / "example.elf").is_file()


def test_flash_targets(patch_folder):
    _need("make")
    dfu = subprocess.run(["make", "-n", "-C", str(patch_folder), "flash"], capture_output=True,
                         text=True).stdout
    assert "dfu-util -a 0 -s 0x08000000:leave -D fluid.bin" in dfu
    st = subprocess.run(["make", "-n", "-C", str(patch_folder), "flash-stlink"],
                        capture_output=True, text=True).stdout
    assert "st-flash write fluid.bin 0x08000000" in st


def test_board_test_in_the_emulator(tmp_path):
    """The board image in QEMU: the clock falls back to HSI, the IMU times out for real, the
    gravity stays the config's down, and the wire bytes mirrored to USART1 agree with a
    taichi-pbf run under that gravity."""
    _need("make", "cc", "arm-none-eabi-gcc", "qemu-system-arm")
    firmware.write_folder(load_config(PATCH), tmp_path, measure=False)
    text = _make(tmp_path, "board-test")
    line = [x for x in text.splitlines() if x.startswith("board-test: ") and "frames," in x]
    assert len(line) == 1 and line[0].endswith("PASS"), text
    fig = firmware.parse_board_test(text)
    assert fig["frames"] == 12
    assert "wire bytes agree" in line[0] and "clock HSI 16 MHz, no crystal" in line[0]
    assert "IMU faults 0" not in line[0]
    wire = (tmp_path / "board-test" / "wire.bin").read_bytes()
    assert wire.count(b"WIRE") >= 12 and b"DONE" in wire
    # A wrong gravity is caught: the capture judged against the run under another gravity.
    expect = firmware.board_expect_vectors(load_config(PATCH).replace({"gravity.angle": -80.0}))
    (tmp_path / "board_expect.h").write_text(
        firmware.board_expect_header(load_config(PATCH), expect))
    proc = subprocess.run(["make", "-s", "-C", str(tmp_path), "build/board_compare"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    judged = subprocess.run([str(tmp_path / "build" / "board_compare"),
                             str(tmp_path / "board-test" / "wire.bin")], capture_output=True,
                            text=True)
    assert judged.returncode != 0 and judged.stdout.strip().endswith("FAIL")


@pytest.mark.parametrize("fps, dt", [(60.0, 0.01), (30.0, 0.01), (60.0, 1 / 60), (50.0, 0.004),
                                     (24.0, 0.0125), (144.0, 0.005)])
def test_frame_rule_matches_taichi_pbf(fps, dt, patch_folder):
    """The C frame rule (app/frame.c) gives the steps `taichi-pbf run` takes before each frame
    (taichi_pbf/run.py: round(f / fps / dt))."""
    _need("cc", "make")
    _make(patch_folder, "build/driver_test")
    out = subprocess.run([str(patch_folder / "build" / "driver_test"), "--frames", repr(fps),
                          repr(dt), "3000"], capture_output=True, text=True, timeout=60)
    got = [int(v) for v in out.stdout.split()]
    assert got == [int(round(f / fps / dt)) for f in range(3000)]


def test_measured_report(tmp_path):
    """`taichi-pbf firmware` with the tools: report.json has exactly the issue's keys, and the
    figures meet the issue's targets on the patch: <= 1,500 instructions per particle per
    step, <= 80 k a LED frame, a worst frame <= 10 ms at 84 MHz, inside the F401's memory."""
    _need("make", "cc", "arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm")
    out = tmp_path / "fw"
    assert cli.main(["firmware", str(PATCH), "--board", "blackpill-f401", "--out",
                     str(out)]) == 0
    r = json.loads((out / "report.json").read_text())
    assert list(r) == list(firmware.REPORT_KEYS)
    assert r["board"] == "blackpill-f401" and r["clock_hz"] == 84_000_000
    assert 0 < r["flash_bytes"] <= r["flash_limit"] == 256 * 1024
    assert 0 < r["ram_bytes"] <= r["ram_limit"] == 64 * 1024
    assert 0 < r["instructions_per_particle_step"] <= 1500
    assert 0 < r["led_frame_instructions"] <= 80_000
    assert 0 < r["mean_frame_ms"] < r["worst_frame_ms"] <= 10.0
    n = r["max_particles_60fps"]
    assert list(n) == ["1", "2", "3", "4"] and n["1"] > n["2"] > n["3"] > n["4"] >= 128
    text = (out / "report.md").read_text()
    assert "board-test: 12 frames" in text and "| 512 |" in text and "qemu-f405" in text
    # The image on the chip model: no rule broken, and its own frame counts agree with
    # QEMU's (the mean within 15 %; its worst frame is the config's start, dearer than the
    # typical worst).
    assert "## On the chip model" in text and r["emulated_violations"] == 0
    assert r["emulated_frames"] >= 60
    assert abs(r["emulated_mean_frame_ms"] / r["mean_frame_ms"] - 1) < 0.15
    assert r["emulated_worst_frame_ms"] >= r["worst_frame_ms"]
    table = json.loads((firmware.source_dir().parent / "calibration.json").read_text())["table"]
    for n_, row in table.items():
        steps = [row[str(it)] for it in firmware.TABLE_ITERATIONS]
        assert steps == sorted(steps) and row["led"] > 0, n_  # more passes cost more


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
    # cells of h / 2: a kernel stencil of k = 2, its outer ring left out (stencil_offsets)
    "density_fine": {"leds.width": 16, "leds.height": 16, "leds.margin": 0.25},
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_variants_match_the_taichi_run(name, tmp_path):
    _need("cc", "make")
    cfg = load_config(PATCH).replace(VARIANTS[name])
    firmware.write_folder(cfg, tmp_path, measure=False)
    text = _make(tmp_path, "test")
    assert "golden: PASS" in text and "from the Taichi positions: FAIL" not in text


@pytest.mark.parametrize("h, step", [(1.0, 1.0), (0.70710678, 1.0), (1.0, 0.5), (0.3, 0.1),
                                     (0.7, 0.35), (1.25, 0.5), (0.999999, 1.0 / 3.0)])
def test_stencil_offsets_leave_out_only_zero_weights(h, step):
    """The offsets the C LED stage leaves out weigh nothing for any fraction in [0, 1] in its
    float32 arithmetic (d = (off - frac) * step, weight where d^2 < LED_H2), and those inside
    the kept range can weigh something."""
    from taichi_pbf.sampler import stencil_offsets

    k = int(np.ceil(h / step))
    lo, hi = stencil_offsets(h, step)
    assert (lo, hi) in ((-k + 1, k), (-k, k + 1))
    h2, s32 = np.float32(h * h), np.float32(step)
    one = np.float32(1.0)
    frac = np.concatenate([np.linspace(0, 1, 20001, dtype=np.float32),
                           [np.float32(0), np.nextafter(one, np.float32(0)), one]])
    for off in range(-k, k + 2):
        d = (np.float32(off) - frac) * s32
        weighs = bool((d * d < h2).any())
        if not lo <= off <= hi:
            assert not weighs, off  # left out: never any weight
        elif lo < off < hi:
            assert weighs, off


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
    from pathlib import PurePosixPath

    for name in firmware.SOURCES:
        assert (firmware.source_dir() / name).is_file(), name
    import re

    pyproject = (ROOT / "pyproject.toml").read_text()
    data = re.search(r"\[tool\.setuptools\.package-data\]\s*taichi_pbf = \[(.*?)\]", pyproject,
                     re.S)
    globs = re.findall(r'"([^"]+)"', data[1])
    root = firmware.source_dir().parent.parent  # the package
    for path in (firmware.source_dir()).rglob("*"):
        if path.is_file():
            rel = str(path.relative_to(root))
            # as setuptools globs: a * never crosses a /
            assert any(len(PurePosixPath(rel).parts) == len(PurePosixPath(g).parts)
                       and PurePosixPath(rel).match(g) for g in globs), rel
    assert (firmware.source_dir().parent / "calibration.json").is_file()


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


def test_causal_trace_replay_gives_the_firmware_gravity(tmp_path):
    """A trace replayed through `taichi-pbf run` with gravity.trace_filter: causal gives every
    step the gravity the firmware's filter (app/frame.c, fed the same readings once a frame)
    gives that step's frame."""
    _need("cc", "make")
    from taichi_pbf.gravity import gravity_source

    t = np.arange(0, 2.0, 0.004)
    acc = np.stack([0.6 * np.sin(2 * np.pi * 1.3 * t), 0.2 * np.cos(5 * t),
                    np.cos(2 * np.pi * 0.7 * t)], axis=1)
    trace = tmp_path / "trace.csv"
    trace.write_text("t,ax,ay,az\n" + "".join(f"{a},{b},{c},{d}\n" for a, (b, c, d)
                                              in zip(t, acc, strict=True)))
    cfg = load_config(PATCH).replace({
        "gravity.source": "trace", "gravity.trace": str(trace), "gravity.trace_filter": "causal",
        "gravity.imu_tau": 0.08, "gravity.trace_x": "+X", "gravity.trace_y": "+Z"})
    firmware.write_folder(cfg, tmp_path / "fw", measure=False)
    _make(tmp_path / "fw", "build/driver_test")
    frames = 90
    ft = np.arange(frames) / cfg.render.fps
    readings = np.stack([np.interp(ft, t, acc[:, k]) for k in range(3)], axis=1)
    feed = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in readings.astype(np.float32).tolist())
    out = subprocess.run([str(tmp_path / "fw" / "build" / "driver_test"), "--gravity"],
                         input=feed, capture_output=True, text=True, timeout=60).stdout
    c_gravity = np.array([[float.fromhex(v) for v in line.split()] for line in out.splitlines()])
    assert c_gravity.shape == (frames, 2)
    src = gravity_source(cfg)
    steps = int(round((frames - 1) / cfg.render.fps / cfg.sim.dt))
    run_gravity = src.steps(0, steps, cfg.sim.dt)  # what taichi-pbf run feeds the solver
    step_frame = [next(f for f in range(frames) if int(round(f / cfg.render.fps / cfg.sim.dt))
                       > k) for k in range(steps)]
    np.testing.assert_allclose(run_gravity, c_gravity[step_frame], rtol=2e-5, atol=2e-4)
    # The filter lags: not the raw reading (which the zero-phase trace path would follow).
    raw = -100.0 * readings[:, [0, 2]]
    assert np.abs(c_gravity[1:] - raw[1:]).max() > 5.0


def test_readme_example_is_the_file_the_tests_build():
    """The README's board example is app/example.c verbatim (test_board_image_builds_and_fits
    builds it for every board)."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Put it on the patch", 1)[1].split("\n## ", 1)[0]
    code = section.split("```c\n", 1)[1].split("```", 1)[0]
    assert code == (firmware.source_dir() / "app" / "example.c").read_text()
