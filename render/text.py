"""Text on pictures: the one font, the caption size rule, and captions from cached glyphs.

A run writes a new caption every frame ("t=1.23 s  frame 74 ..."); laying it out with Pillow
each time (font lookup, text layout, bounding box, drawing) cost more than the whole field
view. Here each character is rasterised once per font size and a caption is put together from
those masks, at the pen positions Pillow's own layout gives (advance widths and kerning, in
FreeType's 1/64 px units, each glyph placed at its rounded position), then drawn with the same
blend as ImageDraw.text: the strip comes out as Pillow would draw it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont

__all__ = ["font", "caption_px", "caption_pad", "text_box", "text_width", "caption_strip",
           "draw_text", "caption_colors"]

CAPTION_COLOR = (200, 200, 206)


@lru_cache(maxsize=64)
def font(px: int):
    """Pillow's default face at `px` pixels (the fixed bitmap font before Pillow 10.1)."""
    try:
        return ImageFont.load_default(size=int(px))
    except TypeError:  # Pillow < 10.1: only the fixed bitmap font
        return ImageFont.load_default()


def caption_px(picture_h: int) -> int:
    """Caption size under a picture `picture_h` px high: 4.5 % of it, 12 to 32 px."""
    return int(np.clip(round(picture_h * 0.045), 12, 32))


def caption_pad(px: int) -> int:
    """Margin around a caption of size `px`."""
    return max(3, px // 3)


def _spacing(px: int) -> int:
    return px // 4


@lru_cache(maxsize=4096)
def text_box(text: str, px: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of `text` (lines split at newlines) drawn at the origin in size `px`."""
    probe = ImageDraw.Draw(Image.new("L", (1, 1)))
    return tuple(probe.multiline_textbbox((0, 0), str(text), font=font(px),
                                          spacing=_spacing(px)))


def text_width(text: str, px: int) -> int:
    x0, _, x1, _ = text_box(text, px)
    return x1 - x0


def draw_text(img: Image.Image, xy, text: str, px: int, fill, spacing: int | None = None):
    """Multi-line text onto a Pillow image (for one-off labels: titles, headers)."""
    ImageDraw.Draw(img).multiline_text(xy, str(text), font=font(px), fill=fill,
                                       spacing=_spacing(px) if spacing is None else spacing)


class _Glyphs:
    """The masks of one font size's characters, each rasterised once."""

    def __init__(self, px: int):
        self.px, self.font = px, font(px)
        self._masks: dict[str, tuple[np.ndarray, int, int]] = {}
        self._advance: dict[str, int] = {}
        self._kerning: dict[tuple[str, str], int] = {}
        self._words: dict[str, tuple[np.ndarray, int, int, int]] = {}
        self.layout_exact = hasattr(self.font, "getlength")

    def advance(self, ch: str) -> int:
        """Advance width in 1/64 px."""
        if ch not in self._advance:
            self._advance[ch] = int(round(self.font.getlength(ch) * 64))
        return self._advance[ch]

    def kerning(self, a: str, b: str) -> int:
        key = (a, b)
        if key not in self._kerning:
            pair = int(round(self.font.getlength(a + b) * 64))
            self._kerning[key] = pair - self.advance(a) - self.advance(b)
        return self._kerning[key]

    def word(self, word: str) -> tuple[np.ndarray, int, int, int]:
        """(mask, x offset, y offset, advance in 1/64 px) of `word` with its pen at (0, 0),
        its glyphs placed and blended as in a caption."""
        hit = self._words.get(word)
        if hit is None:
            pen, boxes = 0, []
            for k, ch in enumerate(word):
                if k:
                    pen += self.kerning(word[k - 1], ch)
                m, dx, dy = self.mask(ch)
                if m.size:
                    boxes.append((m, ((pen + 32) >> 6) + dx, dy))
                pen += self.advance(ch)
            if boxes:
                x0 = min(x for _, x, _ in boxes)
                y0 = min(y for _, _, y in boxes)
                x1 = max(x + m.shape[1] for m, x, _ in boxes)
                y1 = max(y + m.shape[0] for m, _, y in boxes)
                mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
                for m, x, y in boxes:
                    _stamp(mask, m, x - x0, y - y0)
                hit = (mask, x0, y0, pen)
            else:
                hit = (np.zeros((0, 0), np.uint8), 0, 0, pen)
            if len(self._words) > 4096:
                self._words.clear()
            self._words[word] = hit
        return hit

    def mask(self, ch: str) -> tuple[np.ndarray, int, int]:
        """(alpha mask, x offset, y offset) of `ch` drawn with its pen at (0, 0), anchor 'la'."""
        if ch not in self._masks:
            m = 2 * self.px + 4  # room for any bearing
            im = Image.new("L", (4 * self.px + 2 * m, 3 * self.px + 2 * m), 0)
            ImageDraw.Draw(im).text((m, m), ch, font=self.font, fill=255)
            a = np.asarray(im)
            ys, xs = np.nonzero(a)
            if ys.size == 0:
                self._masks[ch] = (np.zeros((0, 0), np.uint8), 0, 0)
            else:
                y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
                self._masks[ch] = (a[y0:y1, x0:x1].copy(), int(x0) - m, int(y0) - m)
        return self._masks[ch]


def _words(text: str) -> list[str]:
    """`text` cut into runs of non-spaces and single spaces, in order."""
    out, start = [], 0
    for i, ch in enumerate(text):
        if ch == " ":
            if i > start:
                out.append(text[start:i])
            out.append(" ")
            start = i + 1
    if start < len(text):
        out.append(text[start:])
    return out


@lru_cache(maxsize=16)
def _glyphs(px: int) -> _Glyphs:
    return _Glyphs(px)


@lru_cache(maxsize=16)
def _line_box(px: int) -> tuple[int, int]:
    """Top and bottom (y) of a caption line: Pillow's box of a line holding every digit, the
    letters of the frame caption and the unit signs, so the strip height stays the same from
    frame to frame whatever the numbers are."""
    _, y0, _, y1 = text_box("t=0123456789. s frame lit/ mA", px)
    return y0, y1


def caption_colors(background=(0, 0, 0), color=CAPTION_COLOR):
    """A swatch of a caption's colours, (N, 3) uint8: the text colour blended over the
    background at every coverage (for fixed_palette)."""
    bg = np.asarray(background, dtype=np.float32)
    k = np.linspace(0.0, 1.0, 33, dtype=np.float32)[:, None]
    return np.clip(bg + k * (np.asarray(color, np.float32) - bg) + 0.5, 0, 255).astype(np.uint8)


def caption_strip(caption, width: int, picture_h: int, background=(0, 0, 0),
                  color=CAPTION_COLOR):
    """(strip uint8 (strip_h, width, 3), strip_h) holding `caption` under a picture
    `picture_h` px high, or (None, 0) when there is no caption."""
    if not caption:
        return None, 0
    text = str(caption)
    px = caption_px(picture_h)
    pad = caption_pad(px)
    g = _glyphs(px)
    if "\n" in text or not g.layout_exact:
        return _pillow_strip(text, width, px, pad, background, color)
    # The line's box is the union of its characters' boxes (cached per character).
    top, bottom = _line_box(px)
    for ch in set(text):
        _, y0, _, y1 = text_box(ch, px)
        if y1 > y0:
            top, bottom = min(top, y0), max(bottom, y1)
    strip_h = (bottom - top) + 2 * pad
    alpha = np.zeros((strip_h, width), np.uint8)
    pen, prev = 0, None
    for word in _words(text):
        if prev is not None:
            pen += g.kerning(prev, word[0])
        if word != " " and pen % 64 == 0:
            # A word starting on a whole pixel is one stamp of its cached mask (the words of a
            # caption repeat: "frame", "mA", and in a sweep every run's time and frame number).
            m, dx, dy, advance = g.word(word)
            if m.size:
                _stamp(alpha, m, pad + (pen >> 6) + dx, pad - top + dy)
            pen += advance
        else:
            for k, ch in enumerate(word):
                if k:
                    pen += g.kerning(word[k - 1], ch)
                m, dx, dy = g.mask(ch)
                if m.size:
                    _stamp(alpha, m, pad + ((pen + 32) >> 6) + dx, pad - top + dy)
                pen += g.advance(ch)
        prev = word[-1]
    strip = Image.new("RGB", (width, strip_h), tuple(background))
    ImageDraw.Draw(strip).bitmap((0, 0), Image.fromarray(alpha, "L"), fill=tuple(color))
    return np.asarray(strip), strip_h


def _stamp(alpha: np.ndarray, m: np.ndarray, x: int, y: int) -> None:
    """Glyph mask onto the line's mask where glyphs overlap as Pillow does: a + b - a b / 255
    (the "screen" of the two coverages, rounded)."""
    h, w = alpha.shape
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + m.shape[1], w), min(y + m.shape[0], h)
    if x0 < x1 and y0 < y1:
        dst = alpha[y0:y1, x0:x1]
        src = m[y0 - y:y1 - y, x0 - x:x1 - x]
        if not dst.any():  # the usual case: no neighbour reaches this far
            dst[...] = src
            return
        src = src.astype(np.uint16)
        old = dst.astype(np.uint16)
        dst[...] = old + src - (old * src + 127) // 255


@lru_cache(maxsize=512)
def _pillow_strip_cached(text, width, px, pad, background, color):
    box = text_box(text, px)
    strip_h = (box[3] - box[1]) + 2 * pad
    strip = Image.new("RGB", (width, strip_h), background)
    draw_text(strip, (pad, pad - box[1]), text, px, color)
    out = np.asarray(strip)
    out.setflags(write=False)
    return out, strip_h


def _pillow_strip(text, width, px, pad, background, color):
    """Multi-line captions (contact sheet labels, which repeat from frame to frame): drawn by
    Pillow once and kept."""
    return _pillow_strip_cached(text, int(width), px, pad, tuple(background), tuple(color))
