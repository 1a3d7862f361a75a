"""Tests for taichi_pbf.leds.pipeline: levels, colour, gamma, brightness, wire bytes, LedStage."""

import json
import math
import time

import numpy as np
import pytest

from taichi_pbf.config import Config
from taichi_pbf.leds import LedStage, export, layout
from taichi_pbf.leds.pipeline import (
    apply_brightness,
    apply_color_order,
    apply_gamma,
    color_order_perm,
    gamma_table,
    hysteresis_update,
    interpolate_colors,
    smooth,
    to_wire,
)


def section(**over):
    """A complete leds section as the config system would pass it."""
    base = dict(width=4, height=4, start="top-left", major="rows", serpentine=True, ledmap="",
                shape="rect", rotate=0, flip_x=False, flip_y=False, margin=0.0,
                mode="occupancy", on_level=0.5, off_level=0.2, count_full=2, splat="kernel",
                smoothing=0.0, palette="solid", color=[0, 0, 255],
                colors=[[0, 0, 0], [0, 0, 255]], speed_max=2.0, gamma=1.0, brightness=255,
                color_order="RGB", ma_per_channel=20.0, idle_ma=1.0, max_ma=0.0, voltage=5.0,
                battery_mah=1000.0)
    base.update(over)
    return Config({"leds": base}).leds


def stage(box=(4.0, 4.0), h=1.0, mass=0.25, rest_density=1.0, **over):
    return LedStage.from_section(section(**over), box=box, h=h, mass=mass,
                                 rest_density=rest_density)


def blue(frame):
    return frame.rgb[..., 2].astype(int)


def check_wire(frame, order):
    perm = color_order_perm(order)
    wire = frame.wire.reshape(-1, 3)
    count = int((frame.index >= 0).sum())
    assert frame.wire.dtype == np.uint8 and frame.wire.shape == (count * 3,)
    for y, x in zip(*np.nonzero(frame.index >= 0), strict=True):
        i = frame.index[y, x]
        for k in range(3):
            assert wire[i, k] == frame.rgb[y, x, perm[k]]


# ------------------------------------------------------------------------ small step functions
def test_gamma_end_points_and_identity():
    for g in (1.0, 2.2, 2.6, 2.8):
        t = gamma_table(g)
        assert t[0] == 0 and t[255] == 255
        assert (np.diff(t.astype(int)) >= 0).all()
    np.testing.assert_array_equal(gamma_table(1.0), np.arange(256))
    assert gamma_table(2.6)[128] == round(255 * (128 / 255) ** 2.6) == 42
    rgb = np.array([[[0, 128, 255]]], dtype=np.uint8)
    np.testing.assert_array_equal(apply_gamma(rgb, 1.0), rgb)
    np.testing.assert_array_equal(apply_gamma(rgb, 2.6), [[[0, 42, 255]]])


def test_brightness():
    rgb = np.array([[[0, 128, 255]]], dtype=np.uint8)
    np.testing.assert_array_equal(apply_brightness(rgb, 255), rgb)
    np.testing.assert_array_equal(apply_brightness(rgb, 0), [[[0, 0, 0]]])
    np.testing.assert_array_equal(apply_brightness(rgb, 128), [[[0, 64, 128]]])


def test_color_order_perms():
    assert color_order_perm("GRB") == [1, 0, 2]
    assert color_order_perm("rgb") == [0, 1, 2]
    assert color_order_perm("BGR") == [2, 1, 0]
    with pytest.raises(ValueError):
        color_order_perm("RGBW")
    with pytest.raises(ValueError):
        color_order_perm("RRB")
    wire_rgb = np.array([[10, 20, 30], [40, 50, 60]], dtype=np.uint8)
    assert apply_color_order(wire_rgb, "GRB").tolist() == [20, 10, 30, 50, 40, 60]
    assert apply_color_order(wire_rgb, "BRG").tolist() == [30, 10, 20, 60, 40, 50]


def test_to_wire_skips_absent():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    index = np.array([[2, -1, 0], [1, -1, 3]])
    w = to_wire(rgb, index)
    np.testing.assert_array_equal(w, [rgb[0, 2], rgb[1, 0], rgb[0, 0], rgb[1, 2]])


def test_interpolate_colors():
    cols = [[0, 0, 0], [255, 0, 0], [255, 255, 255]]
    out = interpolate_colors(np.array([0.0, 0.25, 0.5, 0.75, 1.0, 2.0]), cols)
    np.testing.assert_allclose(out, [[0, 0, 0], [127.5, 0, 0], [255, 0, 0],
                                     [255, 127.5, 127.5], [255, 255, 255], [255, 255, 255]])
    np.testing.assert_allclose(interpolate_colors(np.array([0.3]), [[1, 2, 3]]), [[1, 2, 3]])


def test_hysteresis_update_and_smooth():
    s = hysteresis_update(None, np.array([0.6, 0.3, 0.1]), 0.5, 0.2)
    assert s.tolist() == [True, False, False]
    s = hysteresis_update(s, np.array([0.3, 0.3, 0.3]), 0.5, 0.2)
    assert s.tolist() == [True, False, False]
    s = hysteresis_update(s, np.array([0.1, 0.51, 0.2]), 0.5, 0.2)
    assert s.tolist() == [False, True, False]
    np.testing.assert_allclose(smooth(None, np.ones(2), 0.5), 1.0)
    np.testing.assert_allclose(smooth(np.ones(2), np.zeros(2), 0.25), 0.25)


# -------------------------------------------------------------------------------- sampling modes
def test_occupancy_mode_hand_placed():
    st = stage(mode="occupancy")
    p = np.array([[1.0, 3.0],   # on the corner of four LEDs -> (x=1, y=1)
                  [4.0, 0.0],   # on the far walls -> (x=3, y=3)
                  [0.5, 3.5]])  # centre of (0, 0)
    f = st.frame(p)
    expected = np.zeros((4, 4), dtype=int)
    expected[1, 1] = expected[3, 3] = expected[0, 0] = 255
    np.testing.assert_array_equal(blue(f), expected)
    assert f.lit == 3
    assert f.current_ma == pytest.approx(16 * 1.0 + 3 * 20.0)
    check_wire(f, "RGB")


def test_empty_and_full_frames():
    st = stage(mode="occupancy")
    f = st.frame(np.zeros((0, 2)))
    assert not f.rgb.any() and not f.wire.any() and f.lit == 0
    assert f.current_ma == pytest.approx(16.0)  # idle current only
    xs = np.arange(0.5, 4, 1.0)
    X, Y = np.meshgrid(xs, xs)
    full = np.column_stack([X.ravel(), Y.ravel()])
    f = st.frame(full)
    assert (blue(f) == 255).all() and f.lit == 16
    assert f.current_ma == pytest.approx(16 * 21.0)
    st = stage(mode="density", splat="bilinear", mass=1.0)
    assert (blue(st.frame(full)) == 255).all()
    assert not st.frame(np.zeros((0, 2))).rgb.any()


def test_count_mode():
    st = stage(mode="count", count_full=2)
    p = np.array([[0.5, 3.5],                      # 1 particle -> 0.5 -> 128
                  [1.5, 3.5], [1.6, 3.6],          # 2 -> full
                  [2.5, 3.5], [2.4, 3.4], [2.6, 3.3]])  # 3 -> clamped to full
    f = st.frame(p)
    assert blue(f)[0].tolist() == [128, 255, 255, 0]
    assert blue(f)[1:].sum() == 0


def test_density_kernel_mode_single_particle():
    h = 0.4  # smaller than half an LED: only its own LED sees it
    mass = 0.6 * math.pi * h * h / 4  # W(0) m / rho0 = 0.6
    st = stage(mode="density", splat="kernel", h=h, mass=mass)
    f = st.frame(np.array([[2.5, 1.5]]))  # centre of LED (x=2, y=2)
    expected = np.zeros((4, 4), dtype=int)
    expected[2, 2] = 153  # 0.6 * 255
    np.testing.assert_array_equal(blue(f), expected)
    np.testing.assert_allclose(f.level[2, 2], 0.6, rtol=1e-6)


def test_density_bilinear_mode_boundary_particle():
    st = stage(mode="density", splat="bilinear", mass=1.0)
    # on the corner shared by LED centres (1,1),(2,1),(1,2),(2,2): a quarter each
    f = st.frame(np.array([[2.0, 2.0]]))
    expected = np.zeros((4, 4), dtype=int)
    expected[1:3, 1:3] = 64  # round(0.25 * 255)
    np.testing.assert_array_equal(blue(f), expected)


def test_hysteresis_mode_sequence():
    # bilinear splat of k particles at an LED centre reads k * m / (rho0 * area) = 0.1 k
    st = stage(mode="hysteresis", splat="bilinear", mass=0.1, on_level=0.5, off_level=0.2)
    ks = [0, 3, 6, 4, 3, 1, 3, 6, 5]
    expected = [0, 0, 1, 1, 1, 0, 0, 1, 1]
    got = []
    for k in ks:
        p = np.tile([[0.5, 3.5]], (k, 1))
        f = st.frame(p)
        got.append(int(blue(f)[0, 0] == 255))
        assert blue(f)[1:].sum() == 0 and blue(f)[0, 1:].sum() == 0
    assert got == expected
    st.reset()
    assert blue(st.frame(np.tile([[0.5, 3.5]], (4, 1))))[0, 0] == 0  # 0.4: stays off after reset


def test_smoothing():
    st = stage(mode="occupancy", smoothing=0.5)
    on = np.array([[0.5, 3.5]])
    off = np.zeros((0, 2))
    levels = [st.frame(p).level[0, 0] for p in (on, off, off, on)]
    assert levels == [1.0, 0.5, 0.25, 0.625]


def test_palette_level_and_speed():
    st = stage(mode="count", count_full=4, palette="level",
               colors=[[0, 0, 0], [255, 0, 0], [255, 255, 255]])
    p = np.array([[0.5, 3.5]] * 2 + [[1.5, 3.5]])  # levels 0.5 and 0.25
    f = st.frame(p)
    assert f.rgb[0, 0].tolist() == [255, 0, 0]
    assert f.rgb[0, 1].tolist() == [128, 0, 0]
    st = stage(mode="occupancy", palette="speed", colors=[[0, 0, 255], [255, 0, 0]],
               speed_max=2.0)
    p = np.array([[0.5, 3.5], [0.6, 3.6], [3.5, 0.5]])
    v = np.array([[0.6, 0.8], [0.0, 0.0], [3.0, 4.0]])  # mean speed 0.5 and 5
    f = st.frame(p, v)
    assert f.rgb[0, 0].tolist() == [64, 0, 191]   # t = 0.25
    assert f.rgb[3, 3].tolist() == [255, 0, 0]    # t clamped to 1
    with pytest.raises(ValueError, match="velocities"):
        st.frame(p)


# ---------------------------------------------------------------------------- wire and layout
@pytest.mark.parametrize("order", ["GRB", "RGB", "BGR", "BRG", "RBG", "GBR"])
@pytest.mark.parametrize("start,major", [("top-left", "rows"), ("bottom-right", "columns"),
                                         ("bottom-left", "rows")])
def test_wire_is_rgb_permuted_by_index(order, start, major):
    rng = np.random.default_rng(7)
    st = LedStage.from_section(
        section(width=5, height=3, start=start, major=major, mode="count", count_full=3,
                palette="level", colors=[[10, 200, 30], [250, 5, 120]], gamma=2.6,
                color_order=order),
        box=(5.0, 3.0), h=1.0, mass=0.25, rest_density=1.0)
    f = st.frame(rng.uniform(0, [5, 3], size=(20, 2)))
    assert len(set(map(tuple, f.rgb.reshape(-1, 3).tolist()))) > 2
    check_wire(f, order)
    np.testing.assert_array_equal(
        f.index, layout.wire_index(5, 3, start=start, major=major))


def test_ledmap_with_gaps_used_by_stage(tmp_path):
    idx = np.array([[-1, 0, 1, -1],
                    [5, 4, 3, 2],
                    [6, 7, 8, 9],
                    [-1, 11, 10, -1]], dtype=np.int32)
    path = tmp_path / "ledmap.json"
    export.write_ledmap(path, idx)
    st = stage(ledmap=str(path), mode="occupancy", color_order="GRB", color=[255, 255, 255])
    np.testing.assert_array_equal(st.index, idx)
    assert st.count == 12
    xs = np.arange(0.5, 4, 1.0)
    X, Y = np.meshgrid(xs, xs)
    f = st.frame(np.column_stack([X.ravel(), Y.ravel()]))  # every cell occupied
    assert f.wire.shape == (36,) and (f.wire == 255).all()
    assert not f.rgb[~st.mask].any()  # the four corners are absent: dark, not on the wire
    assert f.lit == 12
    assert f.current_ma == pytest.approx(12 * 61.0)
    check_wire(f, "GRB")
    # a ledmap of the wrong size is refused with the key path
    with pytest.raises(ValueError, match="leds.ledmap"):
        stage(ledmap=str(path), width=5)
    # relative paths resolve against base_dir
    st2 = LedStage.from_section(section(ledmap="ledmap.json"), box=(4, 4), h=1, mass=0.25,
                                rest_density=1, base_dir=tmp_path)
    np.testing.assert_array_equal(st2.index, idx)
    json.loads(path.read_text())


def test_round_shape_stage():
    st = LedStage.from_section(section(width=8, height=8, shape="round", color=[255, 0, 0]),
                               box=(8.0, 8.0), h=1.0, mass=0.25, rest_density=1.0)
    assert st.count == 52
    xs = np.arange(0.5, 8, 1.0)
    X, Y = np.meshgrid(xs, xs)
    f = st.frame(np.column_stack([X.ravel(), Y.ravel()]))
    assert f.wire.shape == (52 * 3,)
    assert f.lit == 52
    assert not f.rgb[0, 0].any() and f.rgb[0, 2, 0] == 255
    check_wire(f, "RGB")


def test_rotation_in_stage():
    # 8x8 rotated 90: the sim's top-left cell shows on the matrix's top-right LED
    st = LedStage.from_section(section(width=8, height=8, rotate=90), box=(8.0, 8.0), h=1.0,
                               mass=0.25, rest_density=1.0)
    f = st.frame(np.array([[0.5, 7.5]]))
    assert np.argwhere(blue(f) > 0).tolist() == [[0, 7]]
    # non-square 4 wide x 2 high matrix mounted at 90: the sim box is 2 wide x 4 tall
    st = LedStage.from_section(section(width=4, height=2, rotate=90), box=(2.0, 4.0), h=1.0,
                               mass=0.25, rest_density=1.0)
    assert st.sample_shape == (4, 2)
    f = st.frame(np.array([[0.5, 0.5]]))  # sim bottom-left -> sampled (row 3, col 0)
    assert f.rgb.shape == (2, 4, 3)
    assert np.argwhere(blue(f) > 0).tolist() == [[0, 0]]
    np.testing.assert_array_equal(np.argwhere(st.unorient(blue(f)) > 0), [[3, 0]])
    st = LedStage.from_section(section(width=4, height=4, flip_x=True), box=(4.0, 4.0),
                               h=1.0, mass=0.25, rest_density=1.0)
    assert np.argwhere(blue(st.frame(np.array([[0.5, 3.5]]))) > 0).tolist() == [[0, 3]]


def test_current_limit_in_stage():
    st = LedStage.from_section(section(width=8, height=8, color=[255, 255, 255], max_ma=1000),
                               box=(8.0, 8.0), h=1.0, mass=0.25, rest_density=1.0)
    xs = np.arange(0.5, 8, 1.0)
    X, Y = np.meshgrid(xs, xs)
    f = st.frame(np.column_stack([X.ravel(), Y.ravel()]))
    assert f.requested_ma == pytest.approx(64 * 61.0)
    assert f.current_ma <= 1000.0
    assert f.current_ma > 1000.0 - 64 * 3 * 20 / 255  # within one step per channel
    assert f.scale == pytest.approx((1000 - 64) / (3904 - 64))
    assert len(set(f.rgb.reshape(-1).tolist())) == 1
    check_wire(f, "RGB")


# ------------------------------------------------------------------------------ configuration
def test_from_section_validation_names_keys():
    with pytest.raises(ValueError, match="leds.mode: 'blink' is not one of occupancy"):
        stage(mode="blink")
    with pytest.raises(ValueError, match="leds.start: 'top-centre' is not one of"):
        stage(start="top-centre")
    with pytest.raises(ValueError, match="leds.color_order"):
        stage(color_order="RGBX")
    with pytest.raises(ValueError, match="leds.rotate"):
        stage(rotate=45)
    with pytest.raises(ValueError, match="leds.off_level"):
        stage(on_level=0.2, off_level=0.5)
    with pytest.raises(ValueError, match="leds.color"):
        stage(color=[0, 0, 300])
    with pytest.raises(ValueError, match="leds.brightness"):
        stage(brightness=300)
    with pytest.raises(ValueError, match="leds.palette"):
        stage(palette="rainbow")
    with pytest.raises(ValueError, match="leds.splat"):
        stage(splat="cubic")


def test_default_frame_and_timing():
    st = LedStage.from_section(section(width=8, height=8, mode="density", gamma=2.6,
                                       color_order="GRB", max_ma=500),
                               box=(8.0, 8.0), h=1.0, mass=0.25, rest_density=1.0)
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 8, size=(128, 2))
    f = st.frame(p)
    assert f.rgb.shape == (8, 8, 3) and f.rgb.dtype == np.uint8
    assert f.index.shape == (8, 8) and f.index.dtype == np.int32
    assert f.current_ma <= 500
    check_wire(f, "GRB")
    best = math.inf
    for _ in range(30):
        t = time.perf_counter()
        st.frame(p)
        best = min(best, time.perf_counter() - t)
    assert best < 1e-3
