"""The firmware's frame-time model and board table: importable without Taichi, consistent with
the frame rule and the calibration it was measured with."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from taichi_pbf.config import load_config
from taichi_pbf.errors import ConfigError
from taichi_pbf.firmware import cost
from taichi_pbf.firmware.boards import BOARDS, resolve_pins
from taichi_pbf.firmware.cost import frame_ms

PATCH = Path(__file__).resolve().parent.parent / "configs" / "patch.yaml"


def test_cost_and_boards_import_without_taichi():
    code = ("import sys; from taichi_pbf.firmware.cost import frame_ms; "
            "from taichi_pbf.firmware import BOARDS; from taichi_pbf.config import Config; "
            "frame_ms(Config()); assert 'taichi' not in sys.modules, 'taichi imported'")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_frame_ms_keys_and_budget():
    cfg = load_config(PATCH)
    r = frame_ms(cfg)
    assert r["budget_ms"] == pytest.approx(1000.0 / 60.0)
    assert r["clock_hz"] == 84_000_000 == BOARDS["blackpill-f401"].clock_hz
    assert 0 < r["mean_ms"] < r["worst_ms"]  # 1.67 steps a frame on average, 2 at worst
    assert r["steps_worst"] == 2
    f411 = frame_ms(cfg, "blackpill-f411")
    assert f411["clock_hz"] == 100_000_000 and f411["worst_ms"] < r["worst_ms"]
    with pytest.raises(ConfigError, match="blackpill-f401"):
        frame_ms(cfg, "arduino-uno")


def test_cost_grows_with_particles_and_iterations():
    cfg = load_config(PATCH)
    one = frame_ms(cfg.replace({"sim.iterations": 1}))["worst_ms"]
    four = frame_ms(cfg.replace({"sim.iterations": 4}))["worst_ms"]
    assert one < frame_ms(cfg)["worst_ms"] < four
    assert cost.step_instructions(cfg, n=256) > 1.9 * cost.step_instructions(cfg, n=128)
    n1, n4 = cost.max_particles(cfg, iterations=1), cost.max_particles(cfg, iterations=4)
    assert n1 > n4 > 0
    # The largest N fits and the next one does not.
    cap = (1000 / 60 - cost.IMU_BITS / cost.I2C_HZ * 1e3) * 1e-3 * 84e6 / cost.calibration()["cpi"]
    assert cost._frame_instr(cfg, n4, 4, 2) <= cap < cost._frame_instr(cfg, n4 + 1, 4, 2)


@pytest.mark.parametrize("fps, dt", [(60.0, 0.01), (30.0, 0.01), (60.0, 1 / 60), (50.0, 0.004)])
def test_worst_frame_steps_follow_the_run_rule(fps, dt):
    steps = [int(round(f / fps / dt)) for f in range(2001)]
    worst = max(b - a for a, b in zip(steps[:-1], steps[1:], strict=True))
    assert cost.frame_steps_max(fps, dt) == worst


def test_pins_resolve_and_refuse():
    b = BOARDS["blackpill-f401"]
    p = resolve_pins(b)
    assert (p.scl.name, p.sda.name, p.led.name) == ("PB6", "PB7", "PA7")
    assert resolve_pins(b, scl="pb8").scl.name == "PB8"
    with pytest.raises(ConfigError, match=r"firmware\.led_pin.*PA7, PB5"):
        resolve_pins(b, led="PC13")
