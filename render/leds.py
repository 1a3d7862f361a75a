"""Pictures of the LED matrix: lit LEDs as round dots, and the wiring layout."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFilter

from .palette import light_to_srgb8
from .text import font

__all__ = ["led_view", "layout_view", "led_colors"]

PATH_COLOR = (255, 170, 40)
FIRST_LED_COLOR = (70, 210, 100)
SOCKET_FILL = (30, 30, 36)
SOCKET_EDGE = (78, 78, 90)
OUTLINE_COLOR = (110, 110, 124)
TEXT_COLOR = (235, 235, 240)

# Overlays (path, numbers) are drawn at this multiple of the final size and downsampled, which
# anti-aliases Pillow's otherwise hard-edged lines and polygons.
_SUPERSAMPLE = 3


def led_view(
    rgb,
    *,
    mask=None,
    pitch_px=40,
    dot=0.7,
    unlit=(18, 18, 22),
    glow=0.0,
    as_light=True,
    wiring=None,
):
    """Picture of the LED matrix, uint8 (H * pitch_px, W * pitch_px, 3).

    rgb: (H, W, 3) uint8 LED values in logical order (row 0 = top). An all-zero LED is drawn in
        the faint `unlit` colour.
    mask: (H, W) bool, False where the matrix has no LED: nothing is drawn there.
    dot: LED diameter as a fraction of the pitch; the rest of the pitch is black gap.
    glow: strength of a soft halo around lit LEDs (0 = none, 1 = strong).
    as_light: True treats values as PWM duty (linear light) and sRGB-encodes them, so a screen
        shows each LED as bright as it looks in the room, with the unlit package showing through
        dim LEDs (a channel at 255 is drawn exactly); False draws the raw bytes exactly.
    wiring: (H, W) int wire indices (-1 = no LED): overlays the index numbers and the data path.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[..., None], 3, axis=2)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        if not np.issubdtype(rgb.dtype, np.integer):
            raise ValueError(f"rgb must hold integer LED values 0..255, got {rgb.dtype}")
        rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    h, w = rgb.shape[:2]
    p = int(pitch_px)
    if p < 2:
        raise ValueError(f"pitch_px must be at least 2, got {pitch_px}")

    lit = rgb.any(axis=2)
    unlit_c = np.asarray(unlit, dtype=np.float32).reshape(3)
    if as_light:
        shown = light_to_srgb8(rgb).astype(np.float32)
        # The LED package stays visible behind a dim LED and is drowned out by a bright one, so
        # a faintly lit LED never looks darker than an unlit one, and full colours stay exact.
        shown += unlit_c * (1.0 - shown.max(axis=2, keepdims=True) / 255.0)
    else:
        shown = rgb.astype(np.float32)  # the bytes exactly, for checking values
    colors = np.where(lit[..., None], shown, unlit_c)
    present = np.ones((h, w), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if present.shape != (h, w):
        raise ValueError(f"mask shape {present.shape} does not match the LED grid {(h, w)}")
    colors = np.where(present[..., None], colors, 0).astype(np.float32)

    # Every pixel is its LED's colour times the dot's coverage there, and coverage takes only
    # 17 values (4 x 4 supersampling): one gather from an (LED, coverage) table of this frame's
    # colours, through a pixel -> entry map kept per matrix and pitch.
    sprite = _dot_sprite(h, w, p, float(dot))
    table = colors.reshape(-1, 1, 3) * _COVERAGE[None, :, None]
    table += np.float32(0.5)
    out = np.take(table.astype(np.uint8).reshape(-1, 3), sprite.entry, axis=0)

    if glow > 0:
        # The halo is smooth, so it is blurred at a quarter of the pitch and scaled up: the
        # full-size blur cost 4x more than the rest of the view.
        q = max(4, p // 4)
        halo_src = np.where((lit & present)[..., None], colors, 0).astype(np.float32)
        halo_src = _tile_colors(halo_src, _disc_tile(q, 0.5 * float(dot) * q))
        small = Image.fromarray(np.clip(halo_src, 0, 255).astype(np.uint8))
        blurred = small.filter(ImageFilter.GaussianBlur(radius=0.45 * q)).resize(
            (w * p, h * p), Image.BILINEAR)
        # A blur spreads a dot's light over the whole pitch cell, so it needs gain to be seen;
        # the halo goes around the dots, not over them, so a lit LED keeps its exact colour.
        # In 16-bit integers, the gain in 1/256: half the memory traffic of floats.
        halo = np.asarray(blurred, dtype=np.uint16)
        halo *= _halo_gain(present, sprite.tile, float(glow))
        halo += 128
        halo >>= 8
        halo += out
        np.minimum(halo, 255, out=halo)  # saturate at white
        out = halo.astype(np.uint8)
    if wiring is not None:
        out = _overlay_wiring(out, _check_index(wiring, (h, w)), p, on_leds=True)
    return out


def led_colors(values, *, unlit=(18, 18, 22), as_light=True, wiring=False):
    """A swatch of the colours led_view draws for LEDs showing `values` ((K, 3) uint8: the
    LED values a stage can output), for fixed_palette: each LED colour at every dot-edge
    coverage (which is also how the glow fades), the unlit LED the same way, and black; with
    `wiring`, the overlay's path, marker and number colours too."""
    v = np.asarray(values, dtype=np.uint8).reshape(-1, 1, 3)
    unlit_c = np.asarray(unlit, dtype=np.float32).reshape(3)
    if as_light:
        shown = light_to_srgb8(v).astype(np.float32)
        shown += unlit_c * (1.0 - shown.max(axis=2, keepdims=True) / 255.0)
    else:
        shown = v.astype(np.float32)
    shown = np.concatenate([shown.reshape(-1, 3), unlit_c[None]])
    if wiring:
        shown = np.concatenate([shown, np.array([PATH_COLOR, FIRST_LED_COLOR, TEXT_COLOR],
                                                np.float32)])
    k = np.linspace(0.0, 1.0, 33, dtype=np.float32)[:, None, None]
    ramp = (shown[None] * k).reshape(-1, 3)
    full = np.repeat(shown, 16, axis=0)  # the inside of a dot: the commonest colours
    black = np.zeros((len(shown) * 16, 3), np.float32)
    return np.clip(np.concatenate([ramp, full, black]) + 0.5, 0, 255).astype(np.uint8)


def layout_view(index, *, pitch_px=48):
    """Wiring diagram, uint8 (H * pitch_px, W * pitch_px, 3).

    index: (H, W) int wire index of each LED in logical order (row 0 = top), -1 = no LED.
    Draws the matrix outline, an empty socket and the index number at every LED, and the data
    path through the LED centres in wire order, with arrowheads and LED 0 marked in green.
    """
    index = _check_index(index, None)
    h, w = index.shape
    p = int(pitch_px)
    base = np.zeros((h * p, w * p, 3), dtype=np.uint8)
    base[:] = (12, 12, 15)
    return _overlay_wiring(base, index, p, on_leds=False)


def _check_index(index, shape):
    index = np.asarray(index)
    if index.ndim != 2 or not np.issubdtype(index.dtype, np.integer):
        raise ValueError(f"wiring index must be a 2D int array, got {index.dtype} {index.shape}")
    if shape is not None and index.shape != shape:
        raise ValueError(f"wiring shape {index.shape} does not match the LED grid {shape}")
    used = index[index >= 0]
    if len(np.unique(used)) != len(used):
        raise ValueError("wiring index has duplicate wire positions")
    return index


# The coverages a 4 x 4 supersampled disc edge can have.
_COVERAGE = np.arange(17, dtype=np.float32) / np.float32(16.0)


class _Sprite:
    """The dot drawn at one pitch over an (h, w) matrix: `entry` (h * p, w * p) indexes an
    (LED, coverage) table, `tile` the (p, p) coverage of one dot."""

    def __init__(self, h, w, p, dot):
        self.tile = _disc_tile(p, 0.5 * dot * p)
        level = np.rint(self.tile * 16).astype(np.intp)  # exact: sixteenths
        led = np.arange(h * w, dtype=np.intp).reshape(h, 1, w, 1)
        self.entry = (led * 17 + level[None, :, None, :]).reshape(h * p, w * p)
        self.entry.setflags(write=False)


@lru_cache(maxsize=16)
def _dot_sprite(h, w, p, dot) -> _Sprite:
    return _Sprite(h, w, p, dot)


def _halo_gain(present, tile, glow):
    """(H * p, W * p, 1) uint16: the glow's gain outside the LED dots, in 1/256 (kept per
    layout)."""
    key = (present.shape, present.tobytes(), tile.shape[0], tile.tobytes(), glow)
    gain = _HALO_GAINS.get(key)
    if gain is None:
        gain = (2.0 * glow) * (1.0 - _tile_colors(present[..., None].astype(np.float32), tile))
        gain = np.rint(gain * 256.0).astype(np.uint16)
        gain.setflags(write=False)
        if len(_HALO_GAINS) > 16:
            _HALO_GAINS.clear()
        _HALO_GAINS[key] = gain
    return gain


_HALO_GAINS: dict = {}


@lru_cache(maxsize=64)
def _disc_tile(p, radius):
    """(p, p) coverage of a disc centred in a pitch cell, 4x4 supersampled for a smooth edge
    (drawn once per pitch and size: it is the sprite every LED dot is stamped from)."""
    s = 4
    c = (np.arange(p * s, dtype=np.float32) + 0.5) / s - 0.5 * p
    r2 = c[:, None] ** 2 + c[None, :] ** 2
    inside = (r2 <= radius * radius).astype(np.float32)
    tile = inside.reshape(p, s, p, s).mean(axis=(1, 3))
    tile.setflags(write=False)
    return tile


def _tile_colors(colors, tile):
    """Each LED's colour times the disc tile: (H, W, C) -> (H * p, W * p, C) by broadcasting."""
    h, w, c = colors.shape
    p = tile.shape[0]
    img = colors[:, None, :, None, :] * tile[None, :, None, :, None]
    return img.reshape(h * p, w * p, c)


def _overlay_wiring(base, index, p, *, on_leds):
    """Draw the data path and index numbers over `base`, supersampled then downsampled."""
    h, w = index.shape
    s = _SUPERSAMPLE
    big = Image.fromarray(base).resize((w * p * s, h * p * s), Image.Resampling.NEAREST)
    layer = Image.new("RGBA", big.size, (0, 0, 0, 0))
    d = ImageDraw.Draw(layer)
    ps = p * s

    def centre(y, x):
        return ((x + 0.5) * ps, (y + 0.5) * ps)

    ys, xs = np.nonzero(index >= 0)
    order = np.argsort(index[ys, xs], kind="stable")
    pts = [centre(ys[k], xs[k]) for k in order]
    labels = [str(int(index[ys[k], xs[k]])) for k in order]

    if not on_leds:
        m = max(1, s)
        d.rectangle((m, m, w * ps - 1 - m, h * ps - 1 - m), outline=OUTLINE_COLOR, width=2 * s)

    alpha = 170 if on_leds else 255
    line_w = max(s, int(round(ps * 0.05)))
    path_rgba = PATH_COLOR + (alpha,)
    if len(pts) > 1:
        d.line(pts, fill=path_rgba, width=line_w, joint="curve")
        # Arrowheads mid-way between consecutive LEDs, in the gap, show the data direction.
        head = ps * 0.13
        for i in range(len(pts) - 1):
            (x0, y0), (x1, y1) = pts[i], pts[i + 1]
            dx, dy = x1 - x0, y1 - y0
            n = np.hypot(dx, dy)
            if n < 1e-9:
                continue
            ux, uy = dx / n, dy / n
            mx, my = x0 + dx * 0.5 + ux * head * 0.5, y0 + dy * 0.5 + uy * head * 0.5
            bx, by = mx - ux * head, my - uy * head
            d.polygon(
                [
                    (mx, my),
                    (bx - uy * head * 0.6, by + ux * head * 0.6),
                    (bx + uy * head * 0.6, by - ux * head * 0.6),
                ],
                fill=path_rgba,
            )

    r = ps * 0.34
    if not on_leds:
        for x, y in pts:
            d.ellipse((x - r, y - r, x + r, y + r), fill=SOCKET_FILL, outline=SOCKET_EDGE, width=s)
    if pts:
        x, y = pts[0]
        rr = r * (1.0 if not on_leds else 1.08)
        d.ellipse((x - rr, y - rr, x + rr, y + rr), outline=FIRST_LED_COLOR, width=3 * s)

    # Longer numbers get a smaller face so they stay inside the socket.
    digits = max((len(t) for t in labels), default=1)
    size = int(round(ps * {1: 0.30, 2: 0.30, 3: 0.26}.get(digits, 0.20)))
    face = font(max(8, size))
    stroke = max(1, size // 7) if on_leds else 0
    for (x, y), label in zip(pts, labels):  # noqa: B905 - built together, equal lengths
        box = d.textbbox((0, 0), label, font=face, stroke_width=stroke)
        tx = x - (box[0] + box[2]) / 2.0
        ty = y - (box[1] + box[3]) / 2.0
        d.text(
            (tx, ty), label, font=face, fill=TEXT_COLOR, stroke_width=stroke, stroke_fill="black"
        )

    big = Image.alpha_composite(big.convert("RGBA"), layer).convert("RGB")
    small = big.resize((w * p, h * p), Image.Resampling.BOX)
    return np.asarray(small, dtype=np.uint8).copy()
