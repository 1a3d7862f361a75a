"""What a frame of the firmware costs on a board, from a config alone (no Taichi, no emulator).

`frame_ms(cfg, board)` models the worst and the mean frame of the firmware's main loop at the
board's clock: the solver steps the frame rule puts in that frame (the same rule as
`taichi-pbf run`: frame f shows the state after round(f / fps / dt) steps), the LED frame and
the IMU read. The instruction counts come from a linear model whose constants
(`calibration.json`, next to this file) were measured in QEMU with `-icount` by
`python -m taichi_pbf.firmware.measure --calibrate` (the command and the date are in the file):

    step  = N * (iterations * per_particle_iteration * pairs + per_particle) + per_step
    pairs = 1 + pair_slope * (neighbours / neighbours_ref - 1)
    led   = led_base + led_per_led * LEDs + led_per_particle * N

where `neighbours` is pi h^2 rho0 / m, the particles within h of one at rest density.
Instructions become time through the board's clock and the cycles per instruction that the
Cortex-M4 cycle model (`cpi.py`) gave for the solver's instruction mix; the IMU read is the
wall time of its I2C burst (the driver polls).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

from . import boards as _boards
from .boards import BOARDS, DEFAULT_BOARD

__all__ = ["frame_ms", "calibration", "step_instructions", "led_instructions", "frame_steps_max",
           "max_particles", "BOARDS", "DEFAULT_BOARD"]

CALIBRATION = Path(__file__).with_name("calibration.json")
# The IMU burst: START, address+W, register, repeated START, address+R, 6 data bytes, STOP:
# 9 bits a byte on the wire at the I2C clock, plus the start and stop conditions.
I2C_HZ = 400_000
IMU_BITS = 9 * (1 + 1 + 1 + 6) + 4


@lru_cache(maxsize=1)
def calibration() -> dict:
    """The measured constants (see the module doc)."""
    return json.loads(CALIBRATION.read_text())


def _count(cfg) -> int:
    from ..config import particle_count

    return particle_count(cfg)


def neighbours(cfg) -> float:
    s = cfg.sim
    return math.pi * s.h * s.h * s.rest_density / s.mass


def step_instructions(cfg, n: int | None = None, iterations: int | None = None) -> float:
    """Modelled instructions of one solver step (`n` particles and `iterations` passes
    replace the config's)."""
    c = calibration()
    n = _count(cfg) if n is None else n
    it = cfg.sim.iterations if iterations is None else iterations
    pairs = 1.0 + c["pair_slope"] * (neighbours(cfg) / c["neighbours_ref"] - 1.0)
    extra = 0.0
    if cfg.sim.xsph > 0 or cfg.sim.vorticity > 0:
        extra = c["per_particle_finish_pairs"] * pairs
    return n * (it * c["per_particle_iteration"] * pairs + c["per_particle"] + extra) \
        + c["per_step"]


def led_instructions(cfg, n: int | None = None) -> float:
    c = calibration()
    n = _count(cfg) if n is None else n
    leds = cfg.leds.width * cfg.leds.height
    return c["led_base"] + c["led_per_led"] * leds + c["led_per_particle"] * n


def frame_steps_max(fps: float, dt: float, frames: int = 2000) -> int:
    """The most steps the frame rule puts into one frame (over the first `frames` frames)."""
    prev, most = 0, 0
    for f in range(1, frames + 1):
        s = int(round(f / fps / dt))
        most = max(most, s - prev)
        prev = s
    return most


def frame_ms(cfg, board: str = DEFAULT_BOARD) -> dict:
    """Worst and mean frame of `cfg`'s firmware on `board`, in ms at the board's clock, with
    the budget of one frame (1000 / render.fps) and what went into them."""
    b = BOARDS[board] if board in BOARDS else _board(board)
    c = calibration()
    step = step_instructions(cfg)
    led = led_instructions(cfg)
    worst_steps = frame_steps_max(cfg.render.fps, cfg.sim.dt)
    mean_steps = 1.0 / (cfg.render.fps * cfg.sim.dt)
    cpi = c["cpi"]
    hz = b.clock_hz
    imu_ms = IMU_BITS / I2C_HZ * 1e3

    def ms(instructions: float) -> float:
        return instructions * cpi / hz * 1e3

    return {
        "worst_ms": ms(worst_steps * step + led + c["loop_overhead"]) + imu_ms,
        "mean_ms": ms(mean_steps * step + led + c["loop_overhead"]) + imu_ms,
        "budget_ms": 1000.0 / cfg.render.fps,
        "clock_hz": int(hz),
        "board": b.name,
        "particles": _count(cfg),
        "iterations": int(cfg.sim.iterations),
        "step_instructions": step,
        "instructions_per_particle_step": step / max(1, _count(cfg)),
        "led_frame_instructions": led,
        "imu_ms": imu_ms,
        "steps_worst": worst_steps,
        "steps_mean": mean_steps,
        "cpi": cpi,
    }


def _board(name: str):
    return _boards.board(name)  # raises the ConfigError that lists the boards


def max_particles(cfg, board: str = DEFAULT_BOARD, iterations: int | None = None,
                  fps: float | None = None, headroom: float = 0.0) -> int:
    """The largest N whose worst frame fits the frame budget (less `headroom`, a fraction)
    at `iterations` and `fps` (default: the config's), with the config's neighbours."""
    b = BOARDS[board] if board in BOARDS else _board(board)
    c = calibration()
    it = cfg.sim.iterations if iterations is None else iterations
    fps = cfg.render.fps if fps is None else fps
    budget = 1000.0 / fps * (1.0 - headroom) - IMU_BITS / I2C_HZ * 1e3
    cap = budget * 1e-3 * b.clock_hz / c["cpi"]  # instructions a frame may take
    steps = frame_steps_max(fps, cfg.sim.dt)
    lo, hi = 0, 1
    while _frame_instr(cfg, hi, it, steps) <= cap and hi < 1 << 20:
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _frame_instr(cfg, mid, it, steps) <= cap:
            lo = mid
        else:
            hi = mid
    return lo


def _frame_instr(cfg, n: int, it: int, steps: int) -> float:
    return steps * step_instructions(cfg, n, it) + led_instructions(cfg, n) \
        + calibration()["loop_overhead"]
