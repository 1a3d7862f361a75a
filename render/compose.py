"""Putting pictures together: side by side with a caption, and contact sheets."""

from __future__ import annotations

import numpy as np
from PIL import Image

from .text import CAPTION_COLOR, caption_strip

__all__ = ["side_by_side", "contact_sheet", "CAPTION_COLOR"]


def side_by_side(left, right, *, caption=None, height=None, gap=8, background=(0, 0, 0)):
    """Two pictures scaled to one height, `gap` px apart, with an optional caption strip below.

    height: the common picture height (default: the taller input's). caption: one or more lines
    of text, e.g. "t=1.23 s  frame 74  lit 31/64  412 mA". Returns uint8 (H, W, 3).
    """
    images = [_as_rgb(left), _as_rgb(right)]
    hh = int(height) if height is not None else max(a.shape[0] for a in images)
    a, b = (_scaled_array(x, hh) for x in images)
    g = int(gap)
    width = a.shape[1] + g + b.shape[1]
    strip, strip_h = caption_strip(caption, width, hh, background)
    # Put together in numpy: three block copies, no Pillow images in between.
    canvas = np.empty((hh + strip_h, width, 3), np.uint8)
    canvas[:hh, :a.shape[1]] = a
    canvas[:hh, a.shape[1]:a.shape[1] + g] = background
    canvas[:hh, a.shape[1] + g:] = b
    if strip is not None:
        canvas[hh:] = strip
    return canvas


def contact_sheet(images, *, columns=None, labels=None, height=None, gap=8, background=(0, 0, 0)):
    """Pictures in a grid, row-major, each scaled to `height` with an optional label beneath.

    columns: default ceil(sqrt(n)). Cells are as wide as the widest scaled picture, which is
    centred in its cell. Returns uint8 (H, W, 3).
    """
    images = [_as_rgb(a) for a in images]
    if not images:
        raise ValueError("contact_sheet needs at least one image")
    n = len(images)
    if labels is not None and len(labels) != n:
        raise ValueError(f"{len(labels)} labels for {n} images")
    cols = int(columns) if columns else int(np.ceil(np.sqrt(n)))
    rows = -(-n // cols)
    hh = int(height) if height is not None else max(a.shape[0] for a in images)
    scaled = [_scale_to_height(a, hh) for a in images]
    cw = max(s.width for s in scaled)
    strips = [caption_strip(labels[i] if labels is not None else None, cw, hh, background)
              for i in range(n)]
    sh = max(h for _, h in strips)
    cell_h = hh + sh
    g = int(gap)
    canvas = Image.new(
        "RGB", (cols * cw + (cols - 1) * g, rows * cell_h + (rows - 1) * g), tuple(background)
    )
    for i in range(n):
        img, strip = scaled[i], strips[i][0]
        r, c = divmod(i, cols)
        x, y = c * (cw + g), r * (cell_h + g)
        canvas.paste(img, (x + (cw - img.width) // 2, y))
        if strip is not None:
            canvas.paste(Image.fromarray(strip), (x, y + hh))
    return np.asarray(canvas, dtype=np.uint8).copy()


def _as_rgb(a):
    a = np.asarray(a)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
    return np.ascontiguousarray(a[..., :3].astype(np.uint8, copy=False))


def _scaled_array(a, hh):
    return a if a.shape[0] == hh else np.asarray(_scale_to_height(a, hh))


def _scale_to_height(a, hh):
    h, w = a.shape[:2]
    img = Image.fromarray(a)
    if h == hh:
        return img
    ww = max(1, int(round(w * hh / h)))
    # Integer upscales stay pixel-exact (crisp LED dots); anything else gets a proper filter.
    exact = hh % h == 0 and ww == w * (hh // h)
    method = Image.Resampling.NEAREST if exact else Image.Resampling.LANCZOS
    return img.resize((ww, hh), method)
