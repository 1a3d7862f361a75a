"""fluid_config.h: every constant of the config as the C solver and LED stage read it.

Constants are written as hexadecimal float literals: the exact float32 (or float64) values
the Python side uses, with no decimal round trip. `check_supported` refuses (one line naming
the key) what the C does not implement."""

from __future__ import annotations

import math

import numpy as np

from ..config import Config
from ..errors import ConfigError
from ..leds import LedStage
from ..leds.pipeline import color_order_perm, gamma_table
from ..run import led_stage
from ..sampler import grid_geometry, one_pass_particles, stencil_offsets
from ..scene import initial_positions
from ..solver.tables import PARAM, param_row

# Cells of h / CELL_DIV. Cells of h / 2 cut the candidates of the half stencil by a third
# (3.1 h^2 of area against 4.5 h^2) but cost more than that in ranges and cells: measured on
# configs/patch.yaml, 221,449 instructions a step against 194,394 with cells of h.
CELL_DIV = 1

MODES = {"occupancy": 0, "count": 1, "density": 2, "hysteresis": 3}


# --- what the C solver supports ------------------------------------------------------------

def check_supported(cfg: Config) -> None:
    """Raise ConfigError (one line naming the key) for what the C code does not implement."""
    for i, o in enumerate(cfg.scene.obstacles):
        if o.frequency != 0 and any(a != 0 for a in o.amplitude):
            raise ConfigError(f"scene.obstacles[{i}].frequency: {o.frequency:g} Hz moves the "
                              "obstacle; the C solver has fixed obstacles only (allowed: 0, or "
                              "amplitude [0, 0])")
    if cfg.leds.palette == "speed":
        raise ConfigError("leds.palette: 'speed' is not supported by the C LED stage; allowed: "
                          "solid, level")
    n = len(initial_positions(cfg))
    if n > 65535:
        raise ConfigError(f"scene: {n} particles are more than the C solver's 65535")
    if cfg.leds.mode in ("density", "hysteresis") and cfg.leds.splat == "kernel":
        rows, cols = led_stage(cfg).sample_shape
        _gx0, _gy1, cw, ch, _r, _c = grid_geometry(tuple(cfg.sim.box), (rows, cols),
                                                     cfg.leds.margin)
        chunk = one_pass_particles(float(cfg.sim.h), cw, ch)
        if n > chunk:
            raise ConfigError(f"scene: {n} particles are more than the C LED stage sums in one "
                              f"pass ({chunk} for leds.splat kernel)")


# --- C literals ----------------------------------------------------------------------------

def f32(v) -> str:
    """Exact float32 literal."""
    x = float(np.float32(v))
    if x == 0.0:
        return "0.0f"
    return f"{x.hex()}f"


def f64(v) -> str:
    """Exact float64 literal."""
    x = float(v)
    return "0.0" if x == 0.0 else x.hex()


def _vec_list(xy: np.ndarray, per_line: int = 3) -> str:
    items = [f"{{{f32(x)}, {f32(y)}}}" for x, y in np.asarray(xy, np.float32)]
    lines = [", ".join(items[k:k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n    " + ",\n    ".join(lines) + "\n}"


def _int_list(values, per_line: int = 16) -> str:
    items = [str(int(v)) for v in values]
    lines = [", ".join(items[k:k + per_line]) for k in range(0, len(items), per_line)]
    return "{\n    " + ",\n    ".join(lines) + "\n}"


def pair_pool(n: int, h: float, rest_density: float, mass: float) -> int:
    """Pairs the pool holds: 1.25 x the n * (neighbours / 2) pairs at rest density."""
    return max(1, n * math.ceil(0.5 * 1.25 * math.pi * h * h * rest_density / mass))


def cell_inv(h: float) -> float:
    """CELL_DIV / h as a float32, rounded down (cells never narrower than h / CELL_DIV)."""
    v = np.float32(CELL_DIV / h)
    while float(v) * h > CELL_DIV:
        v = np.nextafter(v, np.float32(0))
    return float(v)


def _lr(v) -> str:
    """A constant of the LED stage: the exact float64 value, in the stage's precision
    (LED_REAL: float on the board, -DLED_REAL=double for the float64 reference)."""
    return f"((LED_REAL){f64(v)})"


def _define(name: str, value) -> str:
    return f"#define {name} {value}"


# --- fluid_config.h ------------------------------------------------------------------------

def wire_cells(stage: LedStage) -> np.ndarray:
    """For wire position k, the cell (row * cols + col) of the sampled grid that LED k shows:
    the mounting rotation and flips, the layout and the missing LEDs folded into one table."""
    rows, cols = stage.sample_shape
    shown = stage.orient(np.arange(rows * cols).reshape(rows, cols))
    cells = np.empty(stage.count, np.int64)
    present = stage.index >= 0
    cells[stage.index[present]] = shown[present]
    return cells


def _imu_axis(spec: str) -> tuple[int, int]:
    return "XYZ".index(spec[1]), (1 if spec[0] == "+" else -1)


def config_header(cfg: Config, scene: np.ndarray | None = None) -> str:
    """fluid_config.h for `cfg`; `scene` replaces the config's starting positions."""
    s = cfg.sim
    scene = initial_positions(cfg) if scene is None else np.asarray(scene, np.float32)
    n = len(scene)
    hk = float(s.h)
    nx = max(1, math.ceil(s.box[0] * CELL_DIV / hk - 1e-6))
    ny = max(1, math.ceil(s.box[1] * CELL_DIV / hk - 1e-6))
    param = param_row(s)  # the very values the Taichi solver holds (rounded to float32 here)
    ix, sx = _imu_axis(cfg.gravity.trace_x)
    iy, sy = _imu_axis(cfg.gravity.trace_y)
    lines = [
        "/* Generated by `taichi-pbf firmware` from the resolved config; do not edit. */",
        "#ifndef FLUID_CONFIG_H", "#define FLUID_CONFIG_H", "", "#include <stdint.h>", "",
        "/* Solver (float32 values of the sim section, as the Taichi solver holds them). */",
        _define("PBF_N", n),
        _define("PBF_BOX_W", f32(s.box[0])), _define("PBF_BOX_H", f32(s.box[1])),
        "/* Binning: cells of h / PBF_CELL_DIV (PBF_CELL_INV: the float32 of PBF_CELL_DIV / h",
        "   rounded down, so a cell is never narrower), PBF_NX x PBF_NY of them. */",
        _define("PBF_CELL_DIV", CELL_DIV), _define("PBF_CELL_INV", f32(cell_inv(hk))),
        _define("PBF_NX", nx), _define("PBF_NY", ny),
        _define("PBF_H", f32(hk)), _define("PBF_MASS", f32(s.mass)),
        _define("PBF_REST_DENSITY", f32(s.rest_density)), _define("PBF_DT", f32(s.dt)),
        _define("PBF_ITERATIONS", s.iterations), _define("PBF_CLAMP", f32(s.clamp)),
        _define("PBF_EPS", f32(s.eps)), _define("PBF_TENSILE_K", f32(s.tensile_k)),
        _define("PBF_TENSILE_N", s.tensile_n),
        _define("PBF_TENSILE_INV_WDQ", f32(param[PARAM.inv_w_dq])),
        _define("PBF_RESTITUTION", f32(s.restitution)),
        _define("PBF_DECAY", f32(param[PARAM.decay])),
        _define("PBF_XSPH", f32(s.xsph)), _define("PBF_XSPH_ON", int(s.xsph > 0)),
        _define("PBF_VORTICITY", f32(s.vorticity)),
        _define("PBF_VORTICITY_ON", int(s.vorticity > 0)),
        _define("PBF_WALL_DENSITY", int(bool(s.wall_density))),
        _define("PBF_POLY6", f32(param[PARAM.poly6])),
        _define("PBF_SPIKY", f32(param[PARAM.spiky])),
        "/* Pairs kept per pass (each pair once, 16 bytes): 1.25 x the pairs of a fluid at rest",
        "   density; the particles whose pairs do not fit have theirs computed afresh (slower,",
        "   the same answer); -DPBF_NB_POOL=... trades RAM for time. */",
        "#ifndef PBF_NB_POOL",
        _define("PBF_NB_POOL", pair_pool(n, hk, s.rest_density, s.mass)),
        "#endif",
        "",
        "/* Fixed obstacles: {lower-left, upper-right} corners. */",
        _define("PBF_NOBSTACLES", len(cfg.scene.obstacles)),
        _define("PBF_OBSTACLES", "{" + ", ".join(
            f"{{{{{f32(o.lower[0])}, {f32(o.lower[1])}}}, {{{f32(o.upper[0])}, "
            f"{f32(o.upper[1])}}}}}" for o in cfg.scene.obstacles) + "}"),
        "",
        "/* Scripted pushes: {t0, t1, centre x, centre y, radius, strength}. */",
        _define("PBF_NPUSHES", len(cfg.interaction.pushes)),
        _define("PBF_PUSHES", "{" + ", ".join(
            "{" + ", ".join(f32(v) for v in (u.t0, u.t1, *u.center, u.radius, u.strength))
            + "}" for u in cfg.interaction.pushes) + "}"),
        _define("PBF_MAX_SPEED", f32(s.max_speed)),
        "",
        "/* Gravity from the IMU: g = -PBF_GRAVITY_SCALE * (sign * acceleration in g) on the",
        "   IMU axis (0 = X, 1 = Y, 2 = Z) that is sim x, and likewise sim y. */",
        _define("PBF_GRAVITY_SCALE", f32(cfg.gravity.magnitude)),
        _define("PBF_IMU_X_AXIS", ix), _define("PBF_IMU_X_SIGN", f"({sx})"),
        _define("PBF_IMU_Y_AXIS", iy), _define("PBF_IMU_Y_SIGN", f"({sy})"),
        _define("PBF_FPS", f32(cfg.render.fps)),
        "",
        "/* The config's starting scene (pbf_init(scene, NULL) starts it at rest). */",
        f"#define PBF_SCENE_XY {_vec_list(scene)}".replace("\n", " \\\n"),
        "",
    ]
    lines += _led_lines(cfg, n)
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _led_lines(cfg: Config, n: int) -> list[str]:
    led = cfg.leds
    stage = led_stage(cfg)
    rows, cols = stage.sample_shape
    gx0, gy1, cw, ch, _r, _c = grid_geometry(stage.box, (rows, cols), stage.leds.margin)
    h = stage.h
    (x0, x1), (y0, y1) = stencil_offsets(h, cw), stencil_offsets(h, ch)
    colors = np.asarray(led.colors, np.float64).reshape(-1, 3)
    out = [
        "/* LED stage: the sampled grid (LED_ROWS x LED_COLS, row 0 at the top), the LEDs on",
        "   the wire, and the tables that make the bytes match taichi-pbf's leds.npz. */",
        "/* The stage's arithmetic: single precision, the FPU's (the float64 of the Python stage",
        "   is software on a Cortex-M4F: 3.5 x the instructions); -DLED_REAL=double gives it. */",
        "#ifndef LED_REAL", "#define LED_REAL float", "#endif",
        "#define LED_MODE_OCCUPANCY 0", "#define LED_MODE_COUNT 1", "#define LED_MODE_DENSITY 2",
        "#define LED_MODE_HYSTERESIS 3", "#define LED_SPLAT_KERNEL 0",
        "#define LED_SPLAT_BILINEAR 1", "#define LED_PALETTE_SOLID 0",
        "#define LED_PALETTE_LEVEL 1",
        _define("LED_MODE", MODES[led.mode]),
        _define("LED_SPLAT", 0 if led.splat == "kernel" else 1),
        _define("LED_PALETTE", 0 if led.palette == "solid" else 1),
        _define("LED_ROWS", rows), _define("LED_COLS", cols),
        _define("LED_COUNT", stage.count), _define("LED_WIDTH", stage.width),
        _define("LED_HEIGHT", stage.height),
        _define("LED_GX0", _lr(gx0)), _define("LED_GY1", _lr(gy1)),
        _define("LED_CW", _lr(cw)), _define("LED_CH", _lr(ch)),
        _define("LED_CW_F", f32(cw)), _define("LED_CH_F", f32(ch)),
        _define("LED_H2", f32(h * h)),
        _define("LED_OFF_X0", x0), _define("LED_OFF_X1", x1),
        _define("LED_OFF_Y0", y0), _define("LED_OFF_Y1", y1),
        _define("LED_KEEP_X0", _lr(gx0 - h)), _define("LED_KEEP_X1", _lr(gx0 + cols * cw + h)),
        _define("LED_KEEP_Y1", _lr(gy1 + h)), _define("LED_KEEP_Y0", _lr(gy1 - rows * ch - h)),
        _define("LED_KEEP_ALL", int(gx0 - h < 0.0 and gx0 + cols * cw + h > stage.box[2]
                                    and gy1 + h > stage.box[3]
                                    and gy1 - rows * ch - h < 0.0)),
        _define("LED_DENSITY_SCALE",
                f64(4.0 / (math.pi * h**8) * float(stage.mass) / float(stage.rest_density))),
        _define("LED_BILINEAR_SCALE", _lr(float(stage.mass) / (float(stage.rest_density)
                                                               * cw * ch))),
        _define("LED_COUNT_FULL", _lr(float(led.count_full))),
        _define("LED_ON_LEVEL", _lr(led.on_level)), _define("LED_OFF_LEVEL", _lr(led.off_level)),
        _define("LED_SMOOTHING", _lr(led.smoothing)),
        _define("LED_SMOOTHING_ON", int(led.smoothing > 0)),
        _define("LED_BRIGHTNESS", int(led.brightness)),
        _define("LED_MA_PER_CHANNEL", f64(led.ma_per_channel)),
        _define("LED_IDLE_MA", f64(led.idle_ma)), _define("LED_MAX_MA", f64(led.max_ma)),
        _define("LED_NCOLORS", len(colors)),
        "",
        "static const LED_REAL LED_COLOR[3] = {"
        + ", ".join(f64(c) for c in led.color) + "};",
        f"static const LED_REAL LED_COLORS[{len(colors)}][3] = {{"
        + ", ".join("{" + ", ".join(f64(c) for c in row) + "}" for row in colors) + "};",
        f"/* Wire byte k of an LED is channel LED_ORDER[k] (0 = R, 1 = G, 2 = B): "
        f"{led.color_order}. */",
        "static const uint8_t LED_ORDER[3] = {"
        + ", ".join(str(c) for c in color_order_perm(led.color_order)) + "};",
        f"/* round(255 * (v / 255)^{led.gamma:g}) */",
        f"static const uint8_t LED_GAMMA[256] = {_int_list(gamma_table(led.gamma))};",
        "/* Grid cell (row * LED_COLS + col) shown by the LED at each wire position. */",
        f"static const uint16_t LED_WIRE_CELL[LED_COUNT] = {_int_list(wire_cells(stage))};",
    ]
    return out


# --- board.h and board.mk ------------------------------------------------------------------

# WS2812B datasheet timings (ns): high time of a 0 and of a 1 (each +-150), low times
# (T0L 850, T1L 450, each +-150), the bit period (1250 +-600), and the reset/latch low time of
# current parts (> 280 us; old parts: 50 us).
WS_T0H, WS_T1H, WS_T0L, WS_T1L, WS_TOL = 400.0, 800.0, 850.0, 450.0, 150.0
WS_BIT, WS_BIT_TOL, WS_RESET_US = 1250.0, 600.0, 300.0


def ws2812_timing(apb2_hz: int) -> dict:
    """The SPI encoding of a WS2812 bit at this bus clock: the prescaler (2^(br+1)), the SPI
    bits per LED bit and how many of them are high for a 0 and a 1, with the resulting times
    (ns); the fewest SPI bits that meet every datasheet tolerance, then the closest to the
    nominal times."""
    best = None
    for br in range(8):
        bit_ns = 1e9 * 2 ** (br + 1) / apb2_hz
        for n in range(2, 9):
            for h0 in range(1, n):
                for h1 in range(h0 + 1, n):
                    t = {"t0h": h0 * bit_ns, "t1h": h1 * bit_ns, "t0l": (n - h0) * bit_ns,
                         "t1l": (n - h1) * bit_ns, "bit": n * bit_ns}
                    ok = (abs(t["t0h"] - WS_T0H) <= WS_TOL and abs(t["t1h"] - WS_T1H) <= WS_TOL
                          and abs(t["t0l"] - WS_T0L) <= WS_TOL
                          and abs(t["t1l"] - WS_T1L) <= WS_TOL
                          and abs(t["bit"] - WS_BIT) <= WS_BIT_TOL)
                    if not ok:
                        continue
                    err = abs(t["t0h"] - WS_T0H) + abs(t["t1h"] - WS_T1H)
                    key = (n, err)
                    if best is None or key < best[0]:
                        best = (key, {"br": br, "bits": n, "high0": h0, "high1": h1,
                                      "spi_hz": apb2_hz / 2 ** (br + 1), **t})
    if best is None:
        raise ConfigError(f"firmware.board: no SPI prescaler of {apb2_hz / 1e6:g} MHz meets the "
                          "WS2812B timings")
    out = best[1]
    out["reset_bytes"] = math.ceil(WS_RESET_US * 1e3 / (out["t0h"] + out["t0l"])
                                   * out["bits"] / 8)
    out["lead_bytes"] = 1
    return out


BOARD_TEST_FRAMES = 12


def board_header(cfg: Config, board) -> str:
    """board.h: the board's clock tree, pins, WS2812 encoding and the main loop's settings."""
    from ..gravity import causal_alpha, direction
    from .boards import HSI_HZ, resolve_pins

    c = board.clock
    fw = cfg.firmware
    pins = resolve_pins(board, fw.i2c_scl, fw.i2c_sda, fw.led_pin)
    ws = ws2812_timing(c.apb2_hz)
    hsi = ws2812_timing(HSI_HZ)  # the start-up's fallback runs the buses undivided from HSI
    down = direction(cfg.gravity.angle) * float(cfg.gravity.magnitude)
    vos = {"blackpill-f401": 2, "blackpill-f411": 3, "qemu-f405": 1}.get(board.name, 3)
    lines = [
        "/* Generated by `taichi-pbf firmware --board`; do not edit. */",
        "#ifndef FW_BOARD_H", "#define FW_BOARD_H", "",
        f'#define FW_BOARD_NAME "{board.name}"',
        f'#define FW_MCU "{board.mcu}"',
        f"#define FW_FLASH_BYTES {board.flash_bytes}u",
        f"#define FW_RAM_BYTES {board.ram_bytes}u",
        "",
        f"/* Clock tree: HSE {c.hse_hz / 1e6:g} MHz / M {c.pllm} * N {c.plln} / P {c.pllp} = "
        f"{c.sysclk_hz / 1e6:g} MHz (Q {c.pllq}); AHB /{c.ahb_div}, APB1 /{c.apb1_div} = "
        f"{c.apb1_hz / 1e6:g} MHz, APB2 /{c.apb2_div} = {c.apb2_hz / 1e6:g} MHz; {c.flash_latency}"
        " flash wait states. Without the crystal: HSI. */",
        f"#define FW_HSE_HZ {c.hse_hz}u", f"#define FW_HSI_HZ {HSI_HZ}u",
        f"#define FW_PLLM {c.pllm}", f"#define FW_PLLN {c.plln}", f"#define FW_PLLP {c.pllp}",
        f"#define FW_PLLQ {c.pllq}", f"#define FW_AHB_DIV {c.ahb_div}u",
        f"#define FW_APB1_DIV {c.apb1_div}u", f"#define FW_APB2_DIV {c.apb2_div}u",
        f"#define FW_FLASH_LATENCY {c.flash_latency}", f"#define FW_SYSCLK_HZ {c.sysclk_hz}u",
        f"#define FW_PWR_VOS {vos} /* regulator scale for this clock (PWR_CR bits 14-15) */",
        "",
        f"/* MPU-6050 on {board.i2c}: SCL {pins.scl.name}, SDA {pins.sda.name}. */",
        f"#define FW_I2C_SCL_PORT {pins.scl.port}", f"#define FW_I2C_SCL_PIN {pins.scl.number}",
        f"#define FW_I2C_SCL_AF {pins.scl.af}",
        f"#define FW_I2C_SDA_PORT {pins.sda.port}", f"#define FW_I2C_SDA_PIN {pins.sda.number}",
        f"#define FW_I2C_SDA_AF {pins.sda.af}",
        f"#define FW_I2C_TIMEOUT_US {int(fw.imu_timeout_us)}u",
        f"#define FW_MPU_DLPF {int(fw.imu_dlpf)}",
        f"#define FW_IMU_RETRY_MAX {int(fw.imu_retry_max)}u",
        f"/* gravity.imu_tau = {cfg.gravity.imu_tau:g} s at {cfg.render.fps:g} fps: "
        "1 - exp(-1 / (fps tau)). */",
        f"#define FW_IMU_ALPHA {f32(causal_alpha(cfg.render.fps, cfg.gravity.imu_tau))}",
        "/* Gravity before the first good IMU reading: gravity.angle, gravity.magnitude. */",
        f"#define FW_GRAVITY_DEFAULT_X {f32(down[0])}",
        f"#define FW_GRAVITY_DEFAULT_Y {f32(down[1])}",
        "",
        "/* The frame rule of taichi-pbf run: frame f after round(f / fps / dt) steps. */",
        f"#define FW_FPS_D {f64(cfg.render.fps)}", f"#define FW_DT_D {f64(cfg.sim.dt)}",
        "",
        f"/* WS2812 data on {pins.led.name} ({board.led_spi} MOSI, AF{pins.led.af}), DMA"
        f"{board.led_dma[0]} stream {board.led_dma[1]} channel {board.led_dma[2]}: SPI at "
        f"{ws['spi_hz'] / 1e6:.4g} MHz (APB2 / {2 ** (ws['br'] + 1)}), {ws['bits']} SPI bits an "
        f"LED bit: T0H {ws['t0h']:.0f} ns, T1H {ws['t1h']:.0f} ns, T0L {ws['t0l']:.0f} ns, T1L "
        f"{ws['t1l']:.0f} ns, a bit {ws['bit']:.0f} ns; then {ws['reset_bytes']} zero bytes "
        f"(>= {WS_RESET_US:g} us low: reset/latch). */",
        f"#define FW_LED_PORT {pins.led.port}", f"#define FW_LED_PIN {pins.led.number}",
        f"#define FW_LED_AF {pins.led.af}",
        f"#define FW_DMA_STREAM {board.led_dma[1]}", f"#define FW_DMA_CHANNEL {board.led_dma[2]}",
        f"#define FW_WS_SPI_BR {ws['br']}", f"#define FW_WS_SPI_HZ {f64(ws['spi_hz'])}",
        f"#define FW_WS_BITS {ws['bits']}", f"#define FW_WS_HIGH0 {ws['high0']}",
        f"#define FW_WS_HIGH1 {ws['high1']}", f"#define FW_WS_LEAD_BYTES {ws['lead_bytes']}",
        f"#define FW_WS_RESET_BYTES {ws['reset_bytes']}",
        f"#define FW_WS_RESET_US {f64(WS_RESET_US)}",
        f"/* The same for the HSI fallback (APB2 {HSI_HZ / 1e6:g} MHz without the crystal): SPI at "
        f"{hsi['spi_hz'] / 1e6:.4g} MHz (APB2 / {2 ** (hsi['br'] + 1)}), {hsi['bits']} SPI bits an "
        f"LED bit: T0H {hsi['t0h']:.0f} ns, T1H {hsi['t1h']:.0f} ns, a bit {hsi['bit']:.0f} ns; "
        f"{hsi['reset_bytes']} zero bytes. ws2812_clock() picks the one for the clock reached. */",
        f"#define FW_APB2_HZ {c.apb2_hz}u",
        f"#define FW_WS_HSI_SPI_BR {hsi['br']}", f"#define FW_WS_HSI_BITS {hsi['bits']}",
        f"#define FW_WS_HSI_HIGH0 {hsi['high0']}", f"#define FW_WS_HSI_HIGH1 {hsi['high1']}",
        f"#define FW_WS_HSI_RESET_BYTES {hsi['reset_bytes']}",
        "",
        "/* make board-test: frames the test build runs and mirrors to USART1. */",
        f"#define FW_BOARD_TEST_FRAMES {BOARD_TEST_FRAMES}u",
        "", "#endif", "",
    ]
    return "\n".join(lines)


def board_makefile(board) -> str:
    return (f"# Generated by `taichi-pbf firmware --board`: the board this folder builds for.\n"
            f"BOARD = {board.name}\nFLASH_ORIGIN = 0x{board.flash_origin:08x}\n")
