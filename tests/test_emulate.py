"""`taichi-pbf firmware emulate`: the board image (fluid.elf as linked) on the project's own
emulator of the STM32F401 / STM32F411 (taichi_pbf/firmware/emulate, docs/emulator.md): the
happy path on both chips against the vendor's numbers, every fault bounded with a visible
status and valid WS2812 pulses, the decoded frames equal to the host C build and to the LED
stage on the emulated RAM, and mutations of the generated sources each caught by its rule.

The SVD files (ST's, from the cmsis-svd 0.4 sdist, pinned by sha256) are fetched on first use;
without them the tests fail under CI (the environment variable CI set) and skip elsewhere."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from taichi_pbf.config import load_config

ROOT = Path(__file__).resolve().parent.parent
PATCH = ROOT / "configs" / "patch.yaml"


@pytest.fixture(scope="module")
def svd_ready():
    pytest.importorskip("unicorn") if not os.environ.get("CI") else None
    from taichi_pbf.firmware.emulate import svd

    try:
        svd.fetch()
    except svd.SvdMissing as exc:
        if os.environ.get("CI"):
            pytest.fail(f"the SVD files are required in CI: {exc}")
        pytest.skip(f"no SVD files and no network: {exc}")
    return svd


def _tools():
    missing = [t for t in ("make", "cc", "arm-none-eabi-gcc") if shutil.which(t) is None]
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"{', '.join(missing)} missing in CI")
        pytest.skip(f"{', '.join(missing)} not found (apt-get install gcc-arm-none-eabi "
                    "libnewlib-arm-none-eabi build-essential)")


def _folder(tmp_path_factory, board: str) -> Path:
    from taichi_pbf import firmware

    _tools()
    out = tmp_path_factory.mktemp("emu") / board
    # golden/board_expect vectors are not needed by the emulator: empty stand-ins keep it fast
    cfg = load_config(PATCH)
    firmware.write_folder(cfg, out, board=board, measure=False, golden=_no_golden(cfg),
                          expect=_no_expect(cfg))
    subprocess.run(["make", "-s", "-C", str(out), "fluid.elf"], check=True, capture_output=True,
                   timeout=300)
    return out


def _no_golden(cfg):
    import numpy as np

    from taichi_pbf.firmware.golden import frame_steps, gentle_start

    start = gentle_start(cfg)
    n = len(start)
    count = cfg.leds.width * cfg.leds.height
    return {"start": start, "gravity": np.zeros((12, 2), np.float32),
            "check_steps": [1], "positions": start[None], "frame_steps": frame_steps(cfg, 12),
            "wire": np.zeros((len(frame_steps(cfg, 12)), count * 3), np.uint8)} if n else {}


def _no_expect(cfg):
    import numpy as np

    from taichi_pbf.scene import initial_positions

    start = initial_positions(cfg)
    count = cfg.leds.width * cfg.leds.height
    return {"frame_steps": [0], "positions": start[None], "wire": np.zeros((1, count * 3),
                                                                             np.uint8),
            "gravity": np.zeros(2, np.float32)}


@pytest.fixture(scope="module")
def f401(tmp_path_factory, svd_ready):
    return _folder(tmp_path_factory, "blackpill-f401")


@pytest.fixture(scope="module")
def f411(tmp_path_factory, svd_ready):
    return _folder(tmp_path_factory, "blackpill-f411")


def test_svd_is_pinned_and_read(svd_ready):
    svd = svd_ready
    for chip, (name, digest) in svd.PINNED.items():
        path = svd.svd_path(chip)
        assert path.name == name
        assert hashlib.sha256(path.read_bytes()).hexdigest() == digest
    r = svd.register("STM32F401", "RCC", "PLLCFGR")
    assert r.address == 0x40023804 and r.reset == 0x24003010
    assert r.reserved & (1 << 29) and not r.reserved & (1 << 22)  # bit 29 reserved, PLLSRC not
    assert svd.register("STM32F411", "I2C1", "SR1").address == 0x40005414  # derivedFrom I2C3
    assert svd.register("STM32F401", "DMA2", "LIFCR").access == "write-only"


def test_happy_path_f401(f401):
    from taichi_pbf.firmware.emulate import runner

    cfg = load_config(PATCH)
    run = runner.emulate(f401, frames=12, cfg=cfg, build=False)
    res = runner.judge(f401, run, cfg, taichi=False)
    assert run["violations"] == {}, run["violation_lines"]
    c = run["clock"]
    assert c["sysclk"] == 84e6 and c["pclk1"] == 42e6 and c["pclk2"] == 84e6
    assert c["latency"] == 2 and c["vos"] == 2 and c["trise"] == 13
    assert abs(c["i2c_scl_hz"] - 400e3) < 1 and abs(c["spi_hz"] - 2.625e6) < 1
    assert c["pllcfgr"] & (1 << 29)  # the reserved bit kept
    w = run["ws_worst"]
    assert round(w["t0h"][0] * 1e9) == round(w["t0h"][1] * 1e9) == 381
    assert round(w["t1h"][1] * 1e9) == 762
    assert run["status"]["clock_source"] == 0 and run["status"]["imu_faults"] == 0
    assert len(run["decoded"]) == 12 and res["host_frames"] == 12 and not res["host_mismatch"]
    assert res["stage_frames"] == 12 and not res["stage_mismatch"]
    assert res["imu_ok_frames"] >= 12  # the MPU-6050 was read every frame
    assert any(sum(f) for f in run["decoded"])  # not a dark strip: the comparison means something


def test_happy_path_f411(f411):
    from taichi_pbf.firmware.emulate import runner

    run = runner.emulate(f411, frames=6, build=False)
    res = runner.judge(f411, run)
    assert run["violations"] == {}, run["violation_lines"]
    c = run["clock"]
    assert c["sysclk"] == 100e6 and c["pclk1"] == 50e6 and c["latency"] == 3 and c["vos"] == 3
    assert c["spi_hz"] == 6.25e6
    assert res["host_frames"] == 6 and not res["host_mismatch"]


@pytest.mark.parametrize("fault, frames", [("no-hse", 4), ("imu-nack", 4), ("imu-wrong-id", 4),
                                           ("sda-stuck", 3), ("imu-unplugged", 8),
                                           ("dma-stall", 1)])
def test_faults_end_bounded_and_visible(fault, frames, f401):
    from taichi_pbf.firmware.emulate import runner

    run = runner.emulate(f401, frames=frames, fault=fault, build=False)
    st = run["status"]
    assert run["stop"] == "frames done", run["stop"]
    assert run["violations"] == {}, run["violation_lines"]  # the LEDs stay valid WS2812 too
    if fault == "dma-stall":
        assert st["led_late"] >= 1 and not run["decoded"]
        return
    res = runner.judge(f401, run)
    assert len(run["decoded"]) >= frames and not res["host_mismatch"]
    if fault == "no-hse":
        assert st["clock_source"] == 1 and st["clock_fault"] == 1 and st["sysclk_hz"] == 16e6
        w = run["ws_worst"]  # every pulse inside the datasheet: 4 MHz, 5 SPI bits a bit
        assert 250e-9 <= w["t0h"][0] <= w["t0h"][1] <= 550e-9
        assert 650e-9 <= w["t1h"][0] <= w["t1h"][1] <= 950e-9
        assert run["clock"]["spi_hz"] == 4e6
    else:
        assert st["imu_faults"] >= 1
        if fault == "imu-unplugged":
            assert res["imu_ok_frames"] >= 1  # it worked before it left


def _mutant(src: Path, dst: Path, path: str, old: str, new: str) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("build", "fluid.*"))
    f = dst / path
    text = f.read_text()
    assert old in text, (path, old)
    f.write_text(text.replace(old, new, 1))
    return dst


MUTATIONS = {
    "pa7_on_af4": ("board.h", "#define FW_LED_AF 5", "#define FW_LED_AF 4", "gpio.af", "", 4),
    "flash_latency_1": ("board.h", "#define FW_FLASH_LATENCY 2", "#define FW_FLASH_LATENCY 1",
                        "flash.latency", "", 1),
    "spi_clock_after_cr1": ("drivers/ws2812.c",
                            "    REG_SET(RCC_APB2ENR, RCC_APB2ENR_SPI1);\n", "",
                            "bus.clock_gate", "", 1),
    "spi_br_off_by_one": ("board.h", "#define FW_WS_SPI_BR 4", "#define FW_WS_SPI_BR 3",
                          "ws2812.t0h", "", 4),
    "dma_channel_2": ("board.h", "#define FW_DMA_CHANNEL 3", "#define FW_DMA_CHANNEL 2",
                      "dma.request", "", 4),
    "i2c_ack_cleared_late": ("drivers/i2c.c", "if (k == n - 2) {", "if (k == n - 1) {",
                             "i2c.last_byte_nack", "", 1),
    "hse_wait_without_timeout": ("drivers/clock.c",
                                 "if (!hw_wait_set(RCC_CR, RCC_CR_HSERDY, CLOCK_SPINS)) {",
                                 "while (!(REG_RD(RCC_CR) & RCC_CR_HSERDY)) {\n    }\n    if (0) {",
                                 "fw.hang", "no-hse", 1),
}


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_mutation_is_caught(name, f401, tmp_path):
    """Each mutation of the generated sources, built and run briefly, breaks its rule."""
    from taichi_pbf.firmware.emulate import runner

    path, old, new, rule, fault, frames = MUTATIONS[name]
    if name == "spi_clock_after_cr1":  # the enable moved after CR1 and CR2 are written
        folder = _mutant(f401, tmp_path / name, path, old, new)
        f = folder / path
        t = f.read_text()
        t = t.replace("    REG_SET(SPI_CR1, SPI_CR1_SPE);\n", "    REG_SET(RCC_APB2ENR, "
                      "RCC_APB2ENR_SPI1);\n    REG_SET(SPI_CR1, SPI_CR1_SPE);\n")
        f.write_text(t)
    else:
        folder = _mutant(f401, tmp_path / name, path, old, new)
    run = runner.emulate(folder, frames=frames, fault=fault, until=rule, hang_s=0.1)
    assert rule in run["violations"], (run["stop"], run["violation_lines"])


def test_the_look_of_a_run_is_judged_against_the_spread_of_pc_realisations():
    # The rule behind `emulate --config` over 120 frames or more: a run's look metrics against
    # realisations of `taichi-pbf run`. A realisation is inside its own spread; a splash rate
    # ten standard deviations off, or another regime, is not. (No emulator here: the rule.)
    import numpy as np

    from taichi_pbf.firmware.emulate import runner

    cfg = load_config(PATCH)
    pc = runner.look_of_pc(cfg, 120, realisations=4)
    assert len(pc) == 4 and all(r["regime"] == "liquid" for r in pc)
    # Common starts: realisation 0 is the config itself; the jittered ones differ.
    assert len({round(r["surface_noise"], 9) for r in pc}) > 1
    same = runner.look_spread(pc[0], pc)
    assert same["inside"] and same["regime_inside"], same
    assert {"squish", "surface_noise", "splash_rate", "led_splash"} <= set(same["metrics"])
    m = same["metrics"]["surface_noise"]
    assert m["min"] <= m["board"] <= m["max"] and m["sd"] > 0
    values = [r["surface_noise"] for r in pc]
    assert m["mean"] == pytest.approx(np.mean(values)) and m["sd"] == pytest.approx(
        np.std(values, ddof=1))
    off = dict(pc[0], surface_noise=m["mean"] + 10 * m["sd"])
    res = runner.look_spread(off, pc)
    assert not res["inside"] and not res["metrics"]["surface_noise"]["inside"]
    assert res["metrics"]["squish"]["inside"]
    spray = runner.look_spread(dict(pc[0], regime="spray"), pc)
    assert not spray["inside"] and not spray["regime_inside"]


def test_a_byte_on_a_float_rounding_edge_is_told_from_a_different_byte():
    # The board's LED stage computes in float32, the Python one in float64: at a rounding
    # edge the two may round a channel apart. Such a byte is one the Python stage itself gives
    # the board's way when the positions move by one ulp; any other difference is a mismatch.
    import numpy as np

    from taichi_pbf.firmware.emulate.runner import _on_rounding_edge
    from taichi_pbf.run import led_stage
    from taichi_pbf.scene import initial_positions

    cfg = load_config(PATCH)
    base = initial_positions(cfg)
    rng = np.random.default_rng(473)  # a start with a channel on an edge (found by search)
    p = (base + rng.normal(0, 0.3, base.shape)).clip(0.01, 7.99).astype(np.float32)
    stage = led_stage(cfg)
    ours = bytes(stage.fork().frame(p).wire)
    q = np.nextafter(p, np.float32(-np.inf)).astype(np.float32)
    edge = bytes(stage.fork().frame(q).wire)
    assert edge != ours  # one ulp moves a byte: an edge
    assert _on_rounding_edge(stage, p, ours, edge)
    other = bytearray(edge)
    k = next(i for i in range(len(other)) if other[i] == ours[i])
    other[k] = (other[k] + 40) % 256
    assert not _on_rounding_edge(stage, p, ours, bytes(other))
    assert stage.fork().frame(p).wire.tobytes() == ours  # fork left the stage as it was
