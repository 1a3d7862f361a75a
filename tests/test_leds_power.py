"""Tests for taichi_pbf.leds.power: current model, limiting, runtime; the seed's power figure."""

import math

import numpy as np
import pytest

from taichi_pbf.config import Config
from taichi_pbf.leds import LedStage
from taichi_pbf.leds.power import current_ma, limit_current, limit_scale, power_mw, runtime_hours


def test_current_model():
    rgb = np.zeros((2, 2, 3), dtype=np.uint8)
    assert current_ma(rgb) == 4.0  # idle only
    rgb[0, 0] = [255, 255, 255]
    rgb[1, 1] = [0, 0, 255]
    rgb[0, 1] = [51, 0, 0]
    assert current_ma(rgb) == pytest.approx(4 + 60 + 20 + 4)
    mask = np.array([[True, False], [True, True]])
    assert current_ma(rgb, mask) == pytest.approx(3 + 60 + 20)
    assert current_ma(rgb, ma_per_channel=10, idle_ma=0.5) == pytest.approx(2 + 30 + 10 + 2)


def test_limit_over_budget_scaled_into_budget():
    rgb = np.full((8, 8, 3), 255, dtype=np.uint8)  # 64 white: 64 + 3840 = 3904 mA
    out, cur, scale = limit_current(rgb, 1000.0)
    assert scale == pytest.approx((1000 - 64) / (3904 - 64))
    assert cur <= 1000.0
    assert cur == pytest.approx(current_ma(out))
    assert cur > 1000.0 - 64 * 3 * 20 / 255  # at most one step per channel lost to rounding
    assert out.dtype == np.uint8 and (out == 62).all()  # floor(255 * 0.24375) = 62
    # a mixed frame keeps its colour ratios (up to rounding down)
    rgb = np.zeros((4, 4, 3), dtype=np.uint8)
    rgb[..., 0] = 200
    rgb[..., 2] = 100
    out, cur, scale = limit_current(rgb, 200.0)
    assert cur <= 200.0
    assert (out[..., 0] == np.floor(200 * scale)).all()
    assert (out[..., 2] == np.floor(100 * scale)).all()


def test_limit_under_budget_untouched():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(8, 8, 3), dtype=np.uint8)
    req = current_ma(rgb)
    out, cur, scale = limit_current(rgb, req + 1.0)
    assert out is rgb and scale == 1.0 and cur == pytest.approx(req)
    out, cur, scale = limit_current(rgb, req)  # exactly at the limit: untouched
    assert out is rgb and scale == 1.0
    out, cur, scale = limit_current(rgb, 0.0)  # 0 = no limit
    assert out is rgb and scale == 1.0


def test_limit_budget_below_idle_goes_dark():
    rgb = np.full((4, 4, 3), 255, dtype=np.uint8)
    out, cur, scale = limit_current(rgb, 10.0)  # 16 mA idle alone exceeds it
    assert scale == 0.0 and not out.any() and cur == pytest.approx(16.0)
    assert limit_scale(100.0, 16.0, 10.0) == 0.0
    assert limit_scale(100.0, 16.0, 58.0) == pytest.approx(0.5)


def test_limit_respects_mask():
    rgb = np.full((2, 2, 3), 255, dtype=np.uint8)
    mask = np.array([[True, True], [True, False]])
    rgb[1, 1] = 0
    out, cur, scale = limit_current(rgb, 93.0, mask)  # 3 idle + 3*60 = 183 requested
    assert scale == pytest.approx(90 / 180)
    assert cur <= 93.0


def test_runtime_and_power():
    assert runtime_hours(600, 1000) == pytest.approx(1000 / 600)
    assert runtime_hours(0, 1000) == math.inf
    assert power_mw(600, 5.0) == 3000.0
    with pytest.raises(ValueError):
        runtime_hours(100, -1)


def test_seed_power_figure_half_the_leds_on():
    """The seed post: "around half the LEDs on ... at full brightness ... about 0.6 amps at 5v",
    "3 AAA batteries, which hold about 1 amp hour", "about an hour and a half".

    Which configuration gives that under the 20 mA/channel + 1 mA idle model?  The patch's
    128 particles of mass 0.25 at rest density 1 cover 128 * 0.25 = 32 of the 8 x 8 box's 64
    area units: half the box, so half of an 8 x 8 matrix (32 of 64 LEDs) is lit.  In one
    colour channel at 255 (pure blue, the water colour):

        32 lit * 20 mA + 64 LEDs * 1 mA idle = 640 + 64 = 704 mA  (0.64 A from the lit LEDs)
        1000 mAh / 704 mA = 1.42 h

    i.e. "about 0.6 A" is the lit LEDs' 640 mA (the post ignores idle current) and the
    runtime rounds to "about an hour and a half".  The alternatives are further off: two
    channels (cyan) give 32 * 40 + 64 = 1344 mA, white 32 * 60 + 64 = 1984 mA (0.5 h), and a
    16 x 16 matrix half lit in one channel 128 * 20 + 256 = 2816 mA.
    """
    leds = Config({"leds": dict(width=8, height=8, mode="occupancy", palette="solid",
                                color=[0, 0, 255], gamma=2.6, brightness=255,
                                color_order="GRB", ma_per_channel=20.0, idle_ma=1.0,
                                max_ma=0.0, voltage=5.0, battery_mah=1000.0)}).leds
    stage = LedStage(leds, box=(8.0, 8.0), h=1.0, mass=0.25, rest_density=1.0)
    # 128 particles settled at rest density: a 16 x 8 lattice at spacing 0.5 filling y < 4
    xs = np.arange(0.25, 8.0, 0.5)
    ys = np.arange(0.25, 4.0, 0.5)
    X, Y = np.meshgrid(xs, ys)
    p = np.column_stack([X.ravel(), Y.ravel()])
    assert p.shape == (128, 2)
    frame = stage.frame(p)
    assert frame.lit == 32
    assert (frame.rgb[4:, :, 2] == 255).all() and not frame.rgb[:4].any()
    assert frame.current_ma == pytest.approx(704.0)
    assert frame.current_ma - 64 * 1.0 == pytest.approx(640.0)  # the lit LEDs: ~0.6 A
    summary = stage.power_summary([frame.current_ma])
    assert summary["mean_mw"] == pytest.approx(3520.0)
    assert summary["runtime_h"] == pytest.approx(1000 / 704)
    assert 1.3 < summary["runtime_h"] < 1.7  # "about an hour and a half"
