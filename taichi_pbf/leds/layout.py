"""LED matrix layout: logical (x, y) -> position along the data wire.

Logical grid: x = 0..W-1 left to right, y = 0..H-1 top to bottom.  An index array has shape
``(H, W)``, dtype int32, ``index[y, x]`` = wire position of the LED at (x, y), ``-1`` = no LED
there.  Present LEDs are numbered 0..count-1 contiguously along the wire.

The NeoMatrix / WLED / FastLED rule (docs/leds.md)::

    xx = start_right ? W-1-x : x ;  yy = start_bottom ? H-1-y : y
    rows:    line = yy, pos = xx, L = W        columns: line = xx, pos = yy, L = H
    serpentine and line odd: pos = L-1-pos ;   i = line*L + pos
"""

from __future__ import annotations

import json
import os

import numpy as np

__all__ = [
    "STARTS",
    "MAJORS",
    "wire_index",
    "orient",
    "orient_shape",
    "unorient",
    "ROTATIONS",
    "round_mask",
    "apply_mask",
    "validate_index",
    "led_count",
    "ledmap_dict",
    "read_ledmap",
    "parse_ledmap",
    "format_ledmap",
]

STARTS = ("top-left", "top-right", "bottom-left", "bottom-right")
MAJORS = ("rows", "columns")
_MAJOR_ALIASES = {"rows": "rows", "row": "rows", "columns": "columns", "cols": "columns",
                  "column": "columns", "col": "columns"}
ROTATIONS = (0, 90, 180, 270)


def wire_index(width: int, height: int, *, start: str = "top-left", major: str = "rows",
               serpentine: bool = True) -> np.ndarray:
    """Wire index of every LED of a W x H matrix, ``(H, W)`` int32 (NeoMatrix/WLED rule)."""
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise ValueError(f"matrix size must be positive, got {width} x {height}")
    if start not in STARTS:
        raise ValueError(f"start: {start!r} is not one of {', '.join(STARTS)}")
    if major not in _MAJOR_ALIASES:
        raise ValueError(f"major: {major!r} is not one of {', '.join(MAJORS)}")
    major = _MAJOR_ALIASES[major]
    y, x = np.mgrid[0:height, 0:width]
    xx = width - 1 - x if start.endswith("right") else x
    yy = height - 1 - y if start.startswith("bottom") else y
    if major == "rows":
        line, pos, length = yy, xx, width
    else:
        line, pos, length = xx, yy, height
    if serpentine:
        pos = np.where(line % 2 == 1, length - 1 - pos, pos)
    return (line * length + pos).astype(np.int32)


def orient(picture: np.ndarray, rotate: int = 0, flip_x: bool = False,
           flip_y: bool = False) -> np.ndarray:
    """Apply the mounting transform to a logical picture ``(rows, cols, ...)``.

    ``rotate`` (0/90/180/270) turns the picture clockwise as seen from the front of the
    matrix; then ``flip_x`` mirrors it left-right and ``flip_y`` top-bottom.  For 90/270 the
    picture's rows/cols are swapped, so sample the simulation on ``orient_shape(...)``.
    """
    rotate = int(rotate)
    if rotate not in ROTATIONS:
        raise ValueError(f"rotate: {rotate!r} is not one of 0, 90, 180, 270")
    out = np.rot90(picture, k=-(rotate // 90), axes=(0, 1))
    if flip_x:
        out = out[:, ::-1]
    if flip_y:
        out = out[::-1, :]
    return np.ascontiguousarray(out)


def unorient(picture: np.ndarray, rotate: int = 0, flip_x: bool = False,
             flip_y: bool = False) -> np.ndarray:
    """Inverse of ``orient``: matrix picture -> picture as sampled (the viewer's upright view)."""
    rotate = int(rotate)
    if rotate not in ROTATIONS:
        raise ValueError(f"rotate: {rotate!r} is not one of 0, 90, 180, 270")
    out = picture
    if flip_y:
        out = out[::-1, :]
    if flip_x:
        out = out[:, ::-1]
    return np.ascontiguousarray(np.rot90(out, k=rotate // 90, axes=(0, 1)))


def orient_shape(width: int, height: int, rotate: int = 0) -> tuple[int, int]:
    """``(rows, cols)`` of the picture that ``orient`` turns into an H x W matrix picture."""
    if int(rotate) % 180 == 90:
        return int(width), int(height)
    return int(height), int(width)


def round_mask(width: int, height: int) -> np.ndarray:
    """``(H, W)`` bool: LEDs whose centre lies inside the inscribed circle/ellipse."""
    y, x = np.mgrid[0:height, 0:width]
    ax, ay = width / 2.0, height / 2.0
    r2 = ((x + 0.5 - ax) / ax) ** 2 + ((y + 0.5 - ay) / ay) ** 2
    return r2 <= 1.0 + 1e-12


def apply_mask(index: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Remove the LEDs where ``mask`` is False and renumber the rest along the wire.

    Masked LEDs are absent from the wire (-1); the remaining LEDs keep their order along the
    wire and are renumbered 0..count-1.
    """
    index = np.asarray(index)
    mask = np.asarray(mask, dtype=bool)
    if index.shape != mask.shape:
        raise ValueError(f"mask shape {mask.shape} does not match index shape {index.shape}")
    keep = mask & (index >= 0)
    out = np.full(index.shape, -1, dtype=np.int32)
    old = index[keep]
    rank = np.empty(old.size, dtype=np.int32)
    rank[np.argsort(old, kind="stable")] = np.arange(old.size, dtype=np.int32)
    out[keep] = rank
    return out


def validate_index(index: np.ndarray, where: str = "index") -> np.ndarray:
    """Check an index array: ints >= -1, non-negative entries a permutation of 0..count-1."""
    arr = np.asarray(index)
    if arr.ndim != 2:
        raise ValueError(f"{where}: index must be 2-D (H, W), got shape {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise ValueError(f"{where}: index entries must be integers, got dtype {arr.dtype}")
    if (arr < -1).any():
        bad = int(arr[arr < -1][0])
        raise ValueError(f"{where}: entry {bad} is invalid (use -1 for 'no LED')")
    present = np.sort(arr[arr >= 0].ravel())
    count = present.size
    if count == 0:
        raise ValueError(f"{where}: no LEDs (every entry is -1)")
    expected = np.arange(count)
    if not np.array_equal(present, expected):
        dup = present[1:][present[1:] == present[:-1]]
        if dup.size:
            raise ValueError(f"{where}: wire index {int(dup[0])} is used more than once")
        missing = np.setdiff1d(expected, present)
        raise ValueError(
            f"{where}: the {count} LEDs must be numbered 0..{count - 1}; "
            f"index {int(missing[0])} is missing (largest is {int(present[-1])})"
        )
    return arr.astype(np.int32, copy=False)


def led_count(index: np.ndarray) -> int:
    """Number of LEDs on the wire."""
    return int(np.count_nonzero(np.asarray(index) >= 0))


def ledmap_dict(index: np.ndarray, name: str = "") -> dict:
    """WLED ledmap object: ``{"n", "width", "height", "map"}`` with map[y*W+x] = wire index."""
    idx = validate_index(index)
    h, w = idx.shape
    return {"n": str(name), "width": int(w), "height": int(h),
            "map": [int(v) for v in idx.ravel()]}


def parse_ledmap(obj, where: str = "ledmap") -> tuple[np.ndarray, str]:
    """Validate a decoded ledmap object; return ``(index (H, W) int32, name)``."""
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object with keys n, width, height, map")
    for key in ("width", "height", "map"):
        if key not in obj:
            raise ValueError(f"{where}: missing key {key!r}")
    w, h, m = obj["width"], obj["height"], obj["map"]
    for key, val in (("width", w), ("height", h)):
        if isinstance(val, bool) or not isinstance(val, int) or val < 1:
            raise ValueError(f"{where}: {key} must be a positive integer, got {val!r}")
    if not isinstance(m, list):
        raise ValueError(f"{where}: map must be a list, got {type(m).__name__}")
    if len(m) != w * h:
        raise ValueError(
            f"{where}: map has {len(m)} entries, expected width*height = {w}*{h} = {w * h}"
        )
    for k, v in enumerate(m):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{where}: map[{k}] = {v!r} is not an integer")
    idx = np.asarray(m, dtype=np.int64).reshape(h, w)
    idx = validate_index(idx, where)
    return idx, str(obj.get("n", ""))


def read_ledmap(path) -> np.ndarray:
    """Read and validate a WLED ``ledmap.json``; return the ``(H, W)`` int32 index."""
    from ..inputs import MAX_LEDMAP_BYTES, read_text

    path = os.fspath(path)
    text = read_text(path, "ledmap file", max_bytes=MAX_LEDMAP_BYTES)
    try:
        obj = json.loads(text)
    except ValueError as exc:  # JSONDecodeError, or an integer of more than 4300 digits
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc
    except RecursionError:
        raise ValueError(f"{path}: not valid JSON (nested too deeply)") from None
    return parse_ledmap(obj, where=path)[0]


def format_ledmap(index: np.ndarray, name: str = "") -> str:
    """ledmap JSON text, one matrix row per line."""
    d = ledmap_dict(index, name)
    w = d["width"]
    rows = [", ".join(str(v) for v in d["map"][r * w:(r + 1) * w]) for r in range(d["height"])]
    body = ",\n  ".join(rows)
    return (f'{{"n": {json.dumps(d["n"])}, "width": {d["width"]}, "height": {d["height"]},'
            f' "map": [\n  {body}\n]}}\n')

