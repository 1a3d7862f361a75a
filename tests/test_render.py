"""Tests of the off-screen renderer: they look at pixels and read written files back."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image, ImageSequence

from render import (
    AnimationWriter,
    GifWriter,
    contact_sheet,
    field_shape,
    field_view,
    gif_delays_cs,
    layout_view,
    led_view,
    light_to_srgb8,
    linear_to_srgb,
    side_by_side,
    srgb_to_linear,
    write_gif,
    write_mp4,
    write_png,
)
from render.field import _DEEP_DENSITY, DOT_COLOR, OBSTACLE_COLOR, WALL_COLOR
from render.palette import water_colors

BG = (8, 10, 16)
BOX = (8.0, 8.0)


def gaussian_density(shape, box, centre, sigma, peak):
    """Density sampled at cell centres of a grid covering `box`, row 0 = top (y-down)."""
    h, w = shape
    x = (np.arange(w) + 0.5) * box[0] / w
    y = box[1] - (np.arange(h) + 0.5) * box[1] / h  # row 0 is the top of the box
    r2 = (x[None, :] - centre[0]) ** 2 + (y[:, None] - centre[1]) ** 2
    return peak * np.exp(-r2 / (2 * sigma**2))


def differs_from(img, color):
    return np.any(img != np.asarray(color, dtype=np.uint8), axis=-1)


# ---------------------------------------------------------------- field view


@pytest.mark.parametrize("grid", [256, 32])  # image-sized grid, and a coarse one upsampled
def test_blob_lights_only_the_expected_region(grid):
    rho = gaussian_density((grid, grid), BOX, centre=(2.0, 6.0), sigma=0.6, peak=1.5)
    rho = rho.astype(np.float32)
    before = rho.copy()
    img = field_view(rho, box=BOX, size_px=256, walls=False)
    assert (rho == before).all(), "the caller's density must not be modified"
    assert img.shape == (256, 256, 3) and img.dtype == np.uint8
    changed = differs_from(img, BG)
    ys, xs = np.nonzero(changed)
    # Sim (2, 6) with y up is 1/4 from the left and 1/4 from the top: pixel (64, 64).
    assert changed.any()
    assert ys.max() < 128 and xs.max() < 128, "blob leaked out of the top-left quadrant"
    assert abs(xs.mean() - 64) < 1.5 and abs(ys.mean() - 64) < 1.5
    # Radius of the rho = 0.5 contour: sigma * sqrt(2 ln 3) = 0.889 sim = 28.4 px.
    radius = np.sqrt(changed.sum() / np.pi)
    assert abs(radius - 28.4) < 1.5
    centre = img[64, 64].astype(int)
    assert centre[2] > centre[0] + 60, "inside of the blob should be water blue"
    assert not changed[192, 64], "the y-mirrored spot must stay background"


def test_surface_is_antialiased_over_one_pixel():
    # rho rises 0.01 per pixel and crosses the threshold 0.5 at x = 100.3 px: pixel 100 (spanning
    # 100..101) is 70 % fluid, pixel 99 none, pixel 101 all, whatever the slope.
    x = np.arange(256) + 0.5
    for slope in (0.01, 0.2):
        rho = np.tile(0.5 + slope * (x - 100.3), (64, 1))
        img = field_view(rho, box=(8.0, 2.0), size_px=256, walls=False).astype(float)
        row = img[32]
        assert (row[:100] == BG).all()
        fluid = water_colors((0.2 * slope) / (_DEEP_DENSITY - 0.5)).astype(float)
        expected = np.asarray(BG) + 0.7 * (fluid - np.asarray(BG))
        assert np.abs(row[100] - expected).max() <= 2.0
        assert (row[101] != BG).all()


def test_zero_density_is_pure_background():
    img = field_view(np.zeros((64, 64)), box=BOX, size_px=128, walls=False, background=BG)
    assert (img == np.asarray(BG, np.uint8)).all()


def test_walls_outline_the_border():
    img = field_view(np.zeros((128, 128)), box=BOX, size_px=128, walls=True)
    wall = np.asarray(WALL_COLOR, np.uint8)
    for edge in (img[0], img[-1], img[:, 0], img[:, -1]):
        assert (edge == wall).all()
    assert (img[1:-1, 1:-1] == np.asarray(BG, np.uint8)).all()


def test_gravity_arrow_sits_top_right_and_points_down():
    zeros = np.zeros((256, 256))

    def widest(g):
        """Row and column where the arrow is widest: that is the arrowhead's base."""
        img = field_view(zeros, box=BOX, size_px=256, walls=False, gravity=g)
        bright = img.astype(int).sum(axis=2) > 300
        ys, xs = np.nonzero(bright)
        assert ys.max() < 64 and xs.min() > 192, "arrow should be in the top-right corner"
        return bright.sum(axis=1).argmax(), bright.sum(axis=0).argmax()

    down_row, _ = widest((0.0, -9.8))  # sim y-up: gravity -y points down the picture
    up_row, _ = widest((0.0, 9.8))
    _, right_col = widest((9.8, 0.0))
    _, left_col = widest((-9.8, 0.0))
    assert down_row > up_row + 3 and right_col > left_col + 3
    img = field_view(zeros, box=BOX, size_px=256, walls=False, gravity=(0.0, 0.0))
    assert (img.astype(int).sum(axis=2) > 300).any(), "zero gravity still shows a marker"


def test_field_picture_keeps_the_box_aspect():
    assert field_shape((16.0, 8.0), 256) == (128, 256)
    assert field_shape((4.0, 8.0), 256) == (256, 128)
    img = field_view(np.zeros((10, 20)), box=(16.0, 8.0), size_px=256, walls=False)
    assert img.shape == (128, 256, 3)


def test_dots_land_at_the_flipped_particle_positions():
    pos = np.array([[2.0, 6.0], [6.0, 1.0]])
    img = field_view(
        np.zeros((256, 256)),
        box=BOX,
        size_px=256,
        walls=False,
        positions=pos,
        dots=True,
        dot_radius_px=3.0,
    )
    changed = differs_from(img, BG)
    # (2, 6) -> pixel (x 64, y 64); (6, 1) -> pixel (x 192, y 224).
    assert np.abs(img[64, 64].astype(int) - DOT_COLOR).max() <= 1
    assert np.abs(img[224, 192].astype(int) - DOT_COLOR).max() <= 1
    ys, xs = np.nonzero(changed)
    near = (np.hypot(xs - 64, ys - 64) < 4.5) | (np.hypot(xs - 192, ys - 224) < 4.5)
    assert near.all(), "dot pixels outside the two discs"
    assert abs(changed.sum() / 2 - np.pi * 3.5**2) < 8  # AA disc touches radius r + 0.5


def test_box_not_at_the_origin():
    box = (10.0, 0.0, 18.0, 8.0)  # x0, y0, x1, y1
    img = field_view(
        np.zeros((8, 8)),
        box=box,
        size_px=256,
        walls=False,
        positions=[[12.0, 6.0]],
        dots=True,
        dot_radius_px=2.0,
        obstacles=[(14.0, 0.0, 18.0, 4.0)],
    )
    assert np.abs(img[64, 64].astype(int) - DOT_COLOR).max() <= 1
    obstacle = (img == np.asarray(OBSTACLE_COLOR, np.uint8)).all(axis=2)
    assert obstacle[128:, 128:].all() and obstacle.sum() == 128 * 128


def test_dots_coloured_by_speed_differ_for_slow_and_fast():
    pos = np.array([[2.0, 4.0], [6.0, 4.0]])
    img = field_view(
        np.zeros((128, 128)),
        box=BOX,
        size_px=128,
        walls=False,
        positions=pos,
        speeds=np.array([0.0, 5.0]),
        dots=True,
        color_by_speed=True,
        speed_max=5.0,
        dot_radius_px=3.0,
    ).astype(int)
    slow, fast = img[64, 32], img[64, 96]
    assert fast.sum() > slow.sum() + 200  # slow is deep blue, fast is near white


def test_many_dots_render():
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 8, size=(100_000, 2))
    rho = np.ones((256, 256))
    img = field_view(rho, box=BOX, size_px=256, positions=pos, dots=True)
    assert img.shape == (256, 256, 3)


def test_obstacle_is_drawn_in_place():
    img = field_view(
        np.zeros((128, 128)), box=BOX, size_px=128, walls=False, obstacles=[(0.0, 0.0, 4.0, 4.0)]
    )
    obstacle = (img == np.asarray(OBSTACLE_COLOR, np.uint8)).all(axis=2)
    assert obstacle[64:, :64].all()  # bottom-left quadrant (y-up rectangle)
    assert not obstacle[:64].any() and not obstacle[:, 64:].any()


# ---------------------------------------------------------------- LED view


UNLIT = (18, 18, 22)


def test_one_lit_led_is_one_dot_at_its_centre():
    p = 20
    rgb = np.zeros((3, 4, 3), np.uint8)
    rgb[1, 2] = (255, 0, 0)  # x = 2, y = 1
    img = led_view(rgb, pitch_px=p, dot=0.7, unlit=UNLIT)
    assert img.shape == (3 * p, 4 * p, 3)
    for y in range(3):
        for x in range(4):
            c = img[y * p + p // 2, x * p + p // 2]
            expected = (255, 0, 0) if (y, x) == (1, 2) else UNLIT
            assert tuple(c) == expected, (y, x)
    # Gaps between LEDs (cell corners and edge midpoints) are black.
    for y in range(3):
        for x in range(4):
            assert tuple(img[y * p, x * p]) == (0, 0, 0)
            assert tuple(img[y * p, x * p + p // 2]) == (0, 0, 0)
    # Nothing outside the lit LED's cell is brighter than an unlit LED.
    outside = np.ones(img.shape[:2], bool)
    outside[p : 2 * p, 2 * p : 3 * p] = False
    assert img[outside].max() <= max(UNLIT)
    # The lit dot is round with diameter 0.7 pitch: area pi * 7^2 px.
    cell = img[p : 2 * p, 2 * p : 3 * p].astype(int)
    assert abs((cell[..., 0] > 127).sum() - np.pi * 7**2) < 12
    assert (cell[..., 1] == 0).all()


def test_masked_leds_are_absent():
    rgb = np.full((2, 2, 3), 200, np.uint8)
    rgb[1, 1] = 0
    mask = np.array([[False, True], [True, False]])
    img = led_view(rgb, mask=mask, pitch_px=16)
    assert (img[:16, :16] == 0).all(), "a masked lit LED draws nothing"
    assert (img[16:, 16:] == 0).all(), "a masked unlit LED draws nothing"
    assert img[8, 24].min() > 100


def test_as_light_shows_dim_pwm_brighter_than_raw():
    rgb = np.zeros((1, 1, 3), np.uint8)
    rgb[0, 0] = (64, 64, 64)
    light = led_view(rgb, pitch_px=10, as_light=True)[5, 5]
    raw = led_view(rgb, pitch_px=10, as_light=False)[5, 5]
    assert tuple(raw) == (64, 64, 64)
    assert light.min() > 120  # 64/255 of full light is about 54 % sRGB grey
    encoded = int(light_to_srgb8(np.array(64)))
    assert encoded <= light.min() and light.max() <= encoded + UNLIT[2]


def test_dim_lit_led_is_never_darker_than_an_unlit_one():
    rgb = np.zeros((1, 2, 3), np.uint8)
    rgb[0, 0] = (0, 0, 1)  # the dimmest possible blue
    img = led_view(rgb, pitch_px=10, unlit=UNLIT)
    dim, off = img[5, 5].astype(int), img[5, 15].astype(int)
    assert tuple(off) == UNLIT
    assert (dim >= off - 1).all() and dim[2] > off[2]


def test_glow_lights_the_gaps_around_lit_leds_only():
    rgb = np.zeros((3, 3, 3), np.uint8)
    rgb[1, 1] = (255, 255, 255)
    plain = led_view(rgb, pitch_px=20)
    glowing = led_view(rgb, pitch_px=20, glow=0.8)
    assert glowing[20, 30].max() > plain[20, 30].max() + 20  # gap next to the lit LED
    assert tuple(glowing[30, 30]) == tuple(plain[30, 30])  # the lit dot keeps its colour
    assert glowing[2, 2].max() < 10  # far corner stays dark


def serpentine_rows_bottom_left(w, h):
    idx = np.zeros((h, w), int)
    for y in range(h):
        line = h - 1 - y
        pos = np.arange(w) if line % 2 == 0 else w - 1 - np.arange(w)
        idx[y] = line * w + pos
    return idx


def test_layout_view_numbers_every_led_and_marks_led_zero():
    p = 48
    idx = serpentine_rows_bottom_left(4, 3)
    idx[0, 3] = -1  # no LED here
    img = layout_view(idx, pitch_px=p)
    assert img.shape == (3 * p, 4 * p, 3)
    white = img.astype(int).min(axis=2) > 180
    for y in range(3):
        for x in range(4):
            q = p // 4  # the middle half of the cell, clear of the path and the arrowheads
            core = white[y * p + q : (y + 1) * p - q, x * p + q : (x + 1) * p - q]
            assert core.any() == (idx[y, x] >= 0), (y, x)
    # LED 0 (bottom-left) has the green marker ring, no other cell has one.
    green = (img[..., 1].astype(int) > 150) & (img[..., 0] < 120) & (img[..., 2] < 160)
    assert green[2 * p :, :p].sum() > 20
    green[2 * p :, :p] = False
    assert green.sum() == 0
    # The path (orange) runs between LEDs 0 and 1 along the bottom row.
    seg = img[2 * p + p // 2, p - 4 : p + 4].astype(int)
    assert (seg[:, 0] > 150).any() and (seg[:, 2] < 100).any()


def test_led_view_with_wiring_overlays_numbers():
    idx = serpentine_rows_bottom_left(4, 4)
    rgb = np.zeros((4, 4, 3), np.uint8)
    plain = led_view(rgb, pitch_px=40)
    wired = led_view(rgb, pitch_px=40, wiring=idx)
    assert wired.shape == plain.shape
    assert (wired.astype(int).min(axis=2) > 180).sum() > 100


# ---------------------------------------------------------------- compose


def test_side_by_side_scales_to_one_height_with_a_caption_strip():
    left = np.full((100, 100, 3), 200, np.uint8)
    right = np.full((8, 16, 3), 90, np.uint8)
    out = side_by_side(left, right, gap=8)
    assert out.shape[0] == 100 and out.shape[1] == 100 + 8 + 200
    assert (out[:, 100:108] == 0).all()
    assert (out[:100, 108:] == 90).all()  # integer upscale: exact pixels
    cap = side_by_side(left, right, caption="t=1.23 s  frame 74  lit 31/64  412 mA", height=160)
    assert cap.shape[1] == 160 + 8 + 320 and cap.shape[0] > 160
    strip = cap[160:]
    assert (strip.astype(int).sum(axis=2) > 300).sum() > 50, "caption text missing"


def test_contact_sheet_grid_shape():
    imgs = [np.full((20, 30, 3), 40 * i, np.uint8) for i in range(5)]
    out = contact_sheet(imgs, columns=3, gap=2)
    assert out.shape == (2 * 20 + 2, 3 * 30 + 2 * 2, 3)
    assert (out[22:42, 32:62] == 160).all()  # image 4: row 1, column 1


# ---------------------------------------------------------------- writers


def read_gif(path):
    im = Image.open(path)
    frames, durations = [], []
    for fr in ImageSequence.Iterator(im):
        durations.append(fr.info["duration"])
        frames.append(np.asarray(fr.convert("RGB")))
    return frames, durations, im.info.get("loop")


@pytest.mark.parametrize("n, fps", [(37, 60), (25, 24), (10, 30), (7, 7)])
def test_gif_frame_count_and_total_duration(tmp_path, n, fps):
    rng = np.random.default_rng(n)
    colors = rng.integers(0, 256, (200, 3), dtype=np.uint8)
    frames = [colors[rng.integers(0, 200, (16, 24))] for _ in range(n)]
    frames[3] = frames[2]  # an unchanged frame must still count as a frame
    path = write_gif(tmp_path / "a.gif", frames, fps)
    back, durations, loop = read_gif(path)
    assert len(back) == n
    assert abs(sum(durations) - 1000.0 * n / fps) <= 10.0
    assert loop == 0
    assert all(d >= 10 for d in durations)
    for a, b in zip(frames, back):  # noqa: B905 - lengths checked above
        assert (a == b).all()  # <= 256 colours a frame: stored exactly


def test_gif_delays_track_cumulative_time():
    for fps in (24, 25, 30, 50, 60, 29.97, 12.5):
        for n in (1, 2, 37, 299):
            d = gif_delays_cs(n, fps)
            assert len(d) == n
            assert abs(10 * sum(d) - 1000.0 * n / fps) <= 5.0 + 1e-9
    assert gif_delays_cs(6, 60) == [2, 1, 2, 2, 1, 2]


def test_gif_keeps_colours_and_black_background(tmp_path):
    # A smooth gradient with thousands of colours over a black border.
    y, x = np.mgrid[0:96, 0:128]
    frame = np.zeros((96, 128, 3), np.uint8)
    frame[8:-8, 8:-8, 0] = (x[8:-8, 8:-8] * 2).astype(np.uint8)
    frame[8:-8, 8:-8, 1] = (y[8:-8, 8:-8] * 2).astype(np.uint8)
    frame[8:-8, 8:-8, 2] = 200
    frames = [frame, np.roll(frame, 5, axis=1)]
    back, _, _ = read_gif(write_gif(tmp_path / "g.gif", frames, 10))
    for a, b in zip(frames, back):  # noqa: B905 - two each
        err = np.abs(a.astype(int) - b)
        assert err.mean() < 3 and err.max() < 24
        black = (a == 0).all(axis=2)
        assert (b[black] == 0).all(), "black must stay exactly black (no dithering)"


def test_gif_streams_with_a_context_manager(tmp_path):
    path = tmp_path / "s.gif"
    with GifWriter(path, fps=20) as w:
        for i in range(5):
            w.append(np.full((8, 8, 3), 50 * i, np.uint8))
        assert not path.exists(), "final name appears only when the file is complete"
    assert w.frames_written == 5 and abs(w.duration_s - 0.25) < 1e-9
    back, _, _ = read_gif(path)
    assert [int(f[0, 0, 0]) for f in back] == [0, 50, 100, 150, 200]
    assert os.listdir(tmp_path) == ["s.gif"]


def test_png_overwrite_is_atomic_and_leaves_no_temp(tmp_path):
    path = tmp_path / "frame.png"
    write_png(path, np.zeros((4, 5, 3), np.uint8))
    write_png(path, np.full((6, 7, 3), 9, np.uint8))
    back = np.asarray(Image.open(path))
    assert back.shape == (6, 7, 3) and (back == 9).all()
    with pytest.raises(ValueError):
        write_png(path, np.zeros((4, 4), np.float32))
    assert os.listdir(tmp_path) == ["frame.png"]
    assert (np.asarray(Image.open(path)) == 9).all(), "failed write must not touch the file"


def test_interrupted_animation_leaves_old_file_and_no_temp(tmp_path):
    path = tmp_path / "run.gif"
    write_gif(path, [np.zeros((4, 4, 3), np.uint8)], 10)
    before = path.read_bytes()
    with pytest.raises(KeyboardInterrupt):
        with AnimationWriter(path, 10) as w:
            w.append(np.full((4, 4, 3), 255, np.uint8))
            raise KeyboardInterrupt
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["run.gif"]
    with pytest.raises(ValueError):
        write_gif(tmp_path / "empty.gif", [], 10)
    assert os.listdir(tmp_path) == ["run.gif"]


def test_mp4_without_imageio_ffmpeg_says_how_to_get_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import now raises ImportError
    message = "MP4 needs imageio-ffmpeg: pip install 'taichi-pbf[mp4]'"
    with pytest.raises(RuntimeError, match=re.escape(message)):
        write_mp4(tmp_path / "a.mp4", [np.zeros((8, 8, 3), np.uint8)], 10)
    assert os.listdir(tmp_path) == []


def test_mp4_round_trip_when_available(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v3 as iio

    frames = [np.full((31, 45, 3), 10 * i, np.uint8) for i in range(12)]  # odd sides get padded
    path = write_mp4(tmp_path / "a.mp4", frames, 24)
    back = iio.imread(path, index=None)
    assert back.shape[0] == 12 and abs(float(back[6].mean()) - 60) < 3
    assert os.listdir(tmp_path) == ["a.mp4"]


# ---------------------------------------------------------------- palette and hygiene


def test_srgb_round_trip_and_light_encoding():
    x = np.linspace(0, 1, 101)
    assert np.allclose(srgb_to_linear(linear_to_srgb(x)), x, atol=1e-9)
    lut = light_to_srgb8(np.arange(256))
    assert lut[0] == 0 and lut[255] == 255 and (np.diff(lut.astype(int)) >= 0).all()
    assert lut[64] > 64


def test_render_does_not_import_taichi():
    code = (
        "import sys, render\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('taichi', 'taichi_pbf')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------- cached glyphs, fixed palette


def test_caption_from_cached_glyphs_is_what_pillow_draws():
    from PIL import ImageDraw

    from render import text

    for caption in ("t=1.23 s  frame 74  lit 31/64  412 mA", "t=10.07 s  frame 604  lit 0/64  "
                    "7 mA", "AV Ty fi 3651/64"):
        for picture_h in (96, 320, 700):
            got, h = text.caption_strip(caption, 520, picture_h, (5, 6, 7))
            px, pad = text.caption_px(picture_h), text.caption_pad(text.caption_px(picture_h))
            box = ImageDraw.Draw(Image.new("RGB", (1, 1))).textbbox((0, 0), caption,
                                                                    font=text.font(px))
            want = Image.new("RGB", (520, h), (5, 6, 7))
            ImageDraw.Draw(want).text((pad, pad - box[1]), caption, font=text.font(px),
                                      fill=text.CAPTION_COLOR)
            assert h == (box[3] - box[1]) + 2 * pad
            assert (got == np.asarray(want)).all(), (caption, picture_h)


def test_gif_with_a_fixed_palette_maps_every_frame_to_it(tmp_path):
    from render import fixed_palette

    rng = np.random.default_rng(4)
    colors = rng.integers(0, 256, (40, 3), dtype=np.uint8)
    frames = [colors[rng.integers(0, 40, (12, 20))] for _ in range(9)]
    frames[5] = frames[4]  # unchanged: still a frame of its own
    palette = fixed_palette(np.repeat(colors, 10, axis=0), keep=[(0, 0, 0), (8, 10, 16)])
    assert palette.shape == (256, 3)
    kept = {tuple(c) for c in palette}
    assert (0, 0, 0) in kept and (8, 10, 16) in kept
    path = tmp_path / "p.gif"
    with GifWriter(path, 30, palette=palette) as w:
        for f in frames:
            w.append(f)
    back, durations, _ = read_gif(path)
    assert len(back) == 9 and durations == [d * 10 for d in gif_delays_cs(9, 30)]
    for a, b in zip(frames, back, strict=True):
        assert (a == b).all()  # every colour of the frames is in the palette: exact
    # A colour that is not in the palette gets the nearest one that is.
    with GifWriter(tmp_path / "q.gif", 10, palette=[(0, 0, 0), (250, 250, 250)]) as w:
        w.append(np.full((4, 4, 3), 200, np.uint8))
    (only,), _, _ = read_gif(tmp_path / "q.gif")
    assert (only == 250).all()
