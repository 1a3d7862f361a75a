"""contact.png and contact.gif: one labelled cell per run, showing the run's field view beside
its LED view, read back from the run folder.

A cell comes from the run's field.gif and leds.gif when it has both (previews on, render.gif
true); else from leds.npz, re-rendered with render.led_view (LED view only: previews off, or a
run that failed, whose animations were dropped); else it is an empty placeholder."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image

import render
from render import text

from ..run import led_stage
from .expand import format_value
from .spec import Sweep

STILL_AT = 0.6  # contact.png shows each run 60% of the way in, like a run's preview.png
MAX_GIF_RUNS = 100  # above this many runs contact.gif is left out (contact.png is still made)
PLACEHOLDER = (28, 28, 34)


class _Cell:
    """The frames of one run, as pictures."""

    def __init__(self, run_dir: Path, cfg, size: int):
        self.size, self._gifs, self._rgb = size, None, None
        self.kind = "field+leds"
        field, leds = run_dir / "field.gif", run_dir / "leds.gif"
        try:
            if field.is_file() and leds.is_file():
                self._gifs = (Image.open(field), Image.open(leds))
                self.n = min(g.n_frames for g in self._gifs)
                return
            self._gifs = None
        except OSError:
            self.close()
        try:
            with np.load(run_dir / "leds.npz") as d:
                self._rgb = d["rgb"]
            self._stage = led_stage(cfg)
            self._render = cfg.render
            self.n = len(self._rgb)
            self.kind = "leds"
            if self.n:
                return
        except (OSError, KeyError, ValueError):
            pass
        self._rgb = None
        self.n = 1
        self.kind = "none"

    def frame(self, fraction: float) -> np.ndarray:
        i = int(round(fraction * (self.n - 1)))
        if self._gifs is not None:
            pics = []
            for g in self._gifs:
                g.seek(i)
                pics.append(np.asarray(g.convert("RGB")))
            return render.side_by_side(pics[0], pics[1], gap=4)
        if self._rgb is not None:
            st, r = self._stage, self._render
            mask = st.unorient(st.mask)
            pitch = max(2, self.size // mask.shape[0])
            return render.led_view(st.unorient(self._rgb[i]), mask=mask, pitch_px=pitch,
                                   dot=r.led_dot, glow=r.led_glow, as_light=r.led_as_light)
        return np.full((self.size, self.size, 3), PLACEHOLDER, np.uint8)

    def close(self) -> None:
        for g in self._gifs or ():
            g.close()
        self._gifs = None


def default_columns(sweep: Sweep, n: int) -> int:
    """The innermost loops of the expansion on one row (a 6 x 3 grid: 3 columns), when that
    gives a sensible shape; else a near-square grid."""
    axes = sweep.axes
    if sweep.duplicates == 0 and len(axes) >= 2:
        inner = math.prod(axes[1:])
        if 2 <= inner <= 12:
            return inner
    if n <= 8:
        return n
    return math.ceil(math.sqrt(n))


def cell_label(row: dict, sweep: Sweep) -> str:
    names = sweep.short_names()
    lines = [f"{names[k]}={format_value(v)}" for k, v in row["params"].items()] or [row["label"]]
    m = sweep.objective["metric"]
    if row["status"] == "done":
        v = row["metrics"].get(m)
        lines.append(f"#{row['rank']}  {m} {v:.4g}" if v is not None else f"{m} —")
    else:
        lines.append(row["status"].upper())
    return "\n".join(lines)


def label_width(labels: list[str], size: int) -> int:
    """Width the widest label needs under a picture `size` px high (render.contact_sheet
    writes labels in render.text's caption size, with its margin)."""
    px = text.caption_px(size)
    return max(text.text_width(t, px) for t in labels) + 2 * text.caption_pad(px) + 2


def _fit(picture: np.ndarray, size: int, width: int) -> np.ndarray:
    """Scale to `size` px high and pad to at least `width` px, so that labels fit the cell."""
    h, w = picture.shape[:2]
    if h != size:
        ww = max(1, int(round(w * size / h)))
        exact = size % h == 0 and ww == w * (size // h)
        img = Image.fromarray(picture).resize(
            (ww, size), Image.Resampling.NEAREST if exact else Image.Resampling.LANCZOS)
        picture, w = np.asarray(img), ww
    if w >= width:
        return picture
    out = np.zeros((size, width, 3), np.uint8)
    x = (width - w) // 2
    out[:, x:x + w] = picture
    return out


def _header(title: str, width: int) -> np.ndarray:
    """The title, wrapped to the sheet's width."""
    px, lines, line = 13, [], ""
    for word in title.split(" "):
        trial = f"{line} {word}".strip()
        if line and text.text_width(trial, px) > width - 12:
            lines.append(line)
            line = word
        else:
            line = trial
    lines.append(line)
    img = Image.new("RGB", (width, 8 + 18 * len(lines)), (0, 0, 0))
    text.draw_text(img, (6, 5), "\n".join(lines), px, text.CAPTION_COLOR, spacing=4)
    return np.asarray(img)


def _sheet(pictures, labels, columns, size, title):
    width = label_width(labels, size)
    pictures = [_fit(p, size, width) for p in pictures]
    sheet = render.contact_sheet(pictures, columns=columns, labels=labels, height=size)
    return np.concatenate([_header(title, sheet.shape[1]), sheet], axis=0)


def write_contact(out: Path, sweep: Sweep, rows: list[dict]) -> list[str]:
    """contact.png (each run at 60% of its length) and contact.gif (the runs playing
    together); `rows` in any order, the sheet follows the sweep's order."""
    c = sweep.contact
    rows = sorted(rows, key=lambda r: r["index"])
    runs = {r.run_id: r for r in sweep.runs}
    cells = [_Cell(out / row["run"], runs[row["run"]].config, c["size"]) for row in rows]
    try:
        labels = [cell_label(row, sweep) for row in rows]
        columns = c["columns"] or default_columns(sweep, len(rows))
        obj = sweep.objective
        kinds = {cell.kind for cell in cells} - {"none"}
        shown = ("field view | LED view" if kinds == {"field+leds"} else "LED view"
                 if kinds == {"leds"} else "field view | LED view (LED view alone: no GIFs)")
        title = (f"{sweep.name}: {len(rows)} runs, {shown}; #rank by {obj['metric']} "
                 f"({obj['goal']})")
        still = _sheet([cell.frame(STILL_AT) for cell in cells], labels, columns, c["size"],
                       title)
        render.write_png(out / "contact.png", still)
        written = ["contact.png"]
        if c["gif"] and len(rows) <= MAX_GIF_RUNS:
            k = max(2, min(c["frames"], max(cell.n for cell in cells)))
            cfg = sweep.runs[0].config
            duration = cfg.output.frames / cfg.render.fps
            fps = min(50.0, max(1.0, k / duration))
            with render.AnimationWriter(out / "contact.gif", fps) as w:
                for i in range(k):
                    w.append(_sheet([cell.frame(i / (k - 1)) for cell in cells], labels,
                                    columns, c["size"], title))
            written.append("contact.gif")
        return written
    finally:
        for cell in cells:
            cell.close()
