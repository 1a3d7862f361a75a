"""Tests for taichi_pbf.leds.layout: wire index rule, mounting transform, masks, ledmap."""

import json

import numpy as np
import pytest

from taichi_pbf.leds import export, layout
from taichi_pbf.leds.layout import (
    apply_mask,
    orient,
    orient_shape,
    read_ledmap,
    round_mask,
    unorient,
    wire_index,
)

# docs/leds.md, W = 4, H = 3, rows are y = 0..2, entries are wire positions.
GOLDEN = {
    ("rows", "top-left"): [[0, 1, 2, 3],
                           [7, 6, 5, 4],
                           [8, 9, 10, 11]],
    ("rows", "top-right"): [[3, 2, 1, 0],
                            [4, 5, 6, 7],
                            [11, 10, 9, 8]],
    ("rows", "bottom-left"): [[8, 9, 10, 11],
                              [7, 6, 5, 4],
                              [0, 1, 2, 3]],
    ("rows", "bottom-right"): [[11, 10, 9, 8],
                               [4, 5, 6, 7],
                               [3, 2, 1, 0]],
    ("columns", "top-left"): [[0, 5, 6, 11],
                              [1, 4, 7, 10],
                              [2, 3, 8, 9]],
    ("columns", "top-right"): [[11, 6, 5, 0],
                               [10, 7, 4, 1],
                               [9, 8, 3, 2]],
    ("columns", "bottom-left"): [[2, 3, 8, 9],
                                 [1, 4, 7, 10],
                                 [0, 5, 6, 11]],
    ("columns", "bottom-right"): [[9, 8, 3, 2],
                                  [10, 7, 4, 1],
                                  [11, 6, 5, 0]],
}

PROGRESSIVE = {
    ("rows", "top-left"): [[0, 1, 2, 3],
                           [4, 5, 6, 7],
                           [8, 9, 10, 11]],
    ("rows", "bottom-right"): [[11, 10, 9, 8],
                               [7, 6, 5, 4],
                               [3, 2, 1, 0]],
    ("rows", "top-right"): [[3, 2, 1, 0],
                            [7, 6, 5, 4],
                            [11, 10, 9, 8]],
    ("columns", "top-left"): [[0, 3, 6, 9],
                              [1, 4, 7, 10],
                              [2, 5, 8, 11]],
    ("columns", "bottom-left"): [[2, 5, 8, 11],
                                 [1, 4, 7, 10],
                                 [0, 3, 6, 9]],
    ("columns", "top-right"): [[9, 6, 3, 0],
                               [10, 7, 4, 1],
                               [11, 8, 5, 2]],
}


@pytest.mark.parametrize("major,start", sorted(GOLDEN))
def test_golden_serpentine_4x3(major, start):
    idx = wire_index(4, 3, start=start, major=major, serpentine=True)
    assert idx.shape == (3, 4)
    assert idx.dtype == np.int32
    np.testing.assert_array_equal(idx, np.array(GOLDEN[(major, start)]))


@pytest.mark.parametrize("major,start", sorted(PROGRESSIVE))
def test_progressive_4x3(major, start):
    idx = wire_index(4, 3, start=start, major=major, serpentine=False)
    np.testing.assert_array_equal(idx, np.array(PROGRESSIVE[(major, start)]))


def test_check_case_8x8_rows_bottom_left():
    idx = wire_index(8, 8, start="bottom-left", major="rows", serpentine=True)
    assert idx[7, 0] == 0  # LED 0 at (x=0, y=7)
    assert idx[6, 7] == 8  # LED 8 at (x=7, y=6)
    assert idx[7, 7] == 7
    assert idx[0, 0] == 63  # top line (line 7, odd) runs right to left and ends at (0, 0)
    assert idx[0, 7] == 56


@pytest.mark.parametrize("w,h", [(5, 7), (6, 4), (1, 9), (9, 1), (1, 1), (7, 5), (2, 2)])
@pytest.mark.parametrize("start", layout.STARTS)
@pytest.mark.parametrize("major", layout.MAJORS)
@pytest.mark.parametrize("serpentine", [True, False])
def test_bijection(w, h, start, major, serpentine):
    idx = wire_index(w, h, start=start, major=major, serpentine=serpentine)
    assert idx.shape == (h, w)
    np.testing.assert_array_equal(np.sort(idx.ravel()), np.arange(w * h))
    # the start corner holds LED 0
    y0 = h - 1 if start.startswith("bottom") else 0
    x0 = w - 1 if start.endswith("right") else 0
    assert idx[y0, x0] == 0
    # consecutive LEDs are neighbours on the grid when serpentine
    if serpentine:
        ys, xs = np.unravel_index(np.argsort(idx.ravel()), idx.shape)
        steps = np.abs(np.diff(ys)) + np.abs(np.diff(xs))
        assert (steps == 1).all()


def test_odd_lines_counted_from_start_corner_5x3():
    # H = 3 rows from the bottom: line 0 = y 2, line 1 = y 1 (reversed), line 2 = y 0
    idx = wire_index(5, 3, start="bottom-right", major="rows")
    np.testing.assert_array_equal(idx, [[14, 13, 12, 11, 10],
                                        [5, 6, 7, 8, 9],
                                        [4, 3, 2, 1, 0]])


def test_invalid_layout_arguments():
    with pytest.raises(ValueError, match="start: 'top-centre' is not one of top-left"):
        wire_index(4, 3, start="top-centre")
    with pytest.raises(ValueError, match="major"):
        wire_index(4, 3, major="diagonal")
    with pytest.raises(ValueError):
        wire_index(0, 3)
    assert np.array_equal(wire_index(4, 3, major="cols"), wire_index(4, 3, major="columns"))


# -------------------------------------------------------------------------- mounting transform
def test_orient_rotations_and_flips():
    pic = np.array([[1, 2, 3],
                    [4, 5, 6]])
    np.testing.assert_array_equal(orient(pic, 0), pic)
    np.testing.assert_array_equal(orient(pic, 90), [[4, 1], [5, 2], [6, 3]])  # clockwise
    np.testing.assert_array_equal(orient(pic, 180), [[6, 5, 4], [3, 2, 1]])
    np.testing.assert_array_equal(orient(pic, 270), [[3, 6], [2, 5], [1, 4]])
    np.testing.assert_array_equal(orient(pic, 0, flip_x=True), [[3, 2, 1], [6, 5, 4]])
    np.testing.assert_array_equal(orient(pic, 0, flip_y=True), [[4, 5, 6], [1, 2, 3]])
    np.testing.assert_array_equal(orient(pic, 90, flip_x=True), [[1, 4], [2, 5], [3, 6]])
    with pytest.raises(ValueError, match="rotate"):
        orient(pic, 45)
    assert orient_shape(4, 2, 90) == (4, 2)
    assert orient_shape(4, 2, 0) == (2, 4)


@pytest.mark.parametrize("rot", [0, 90, 180, 270])
@pytest.mark.parametrize("fx", [False, True])
@pytest.mark.parametrize("fy", [False, True])
def test_unorient_inverts_orient(rot, fx, fy):
    pic = np.arange(3 * 5 * 3).reshape(3, 5, 3)
    np.testing.assert_array_equal(unorient(orient(pic, rot, fx, fy), rot, fx, fy), pic)


# ---------------------------------------------------------------------------------- round mask
def test_round_mask_8x8():
    m = round_mask(8, 8)
    assert m.sum(axis=1).tolist() == [4, 6, 8, 8, 8, 8, 6, 4]
    assert m[0].tolist() == [False, False, True, True, True, True, False, False]
    np.testing.assert_array_equal(m, m[::-1])
    np.testing.assert_array_equal(m, m[:, ::-1])
    assert round_mask(1, 1).all()
    # an ellipse for a non-square matrix
    e = round_mask(8, 4)
    assert e.sum(axis=1).tolist() == [6, 8, 8, 6]


def test_apply_mask_renumbers_along_wire():
    idx = wire_index(8, 8, start="top-left", major="rows")
    m = round_mask(8, 8)
    out = apply_mask(idx, m)
    assert (out[~m] == -1).all()
    np.testing.assert_array_equal(np.sort(out[m]), np.arange(52))
    # order along the wire is preserved
    order_old = np.argsort(np.where(m, idx, 10**6).ravel())[:52]
    order_new = np.argsort(np.where(m, out, 10**6).ravel())[:52]
    np.testing.assert_array_equal(order_old, order_new)
    # first row: (2..5, 0) left to right, then row 1 right to left (serpentine kept)
    assert out[0].tolist() == [-1, -1, 0, 1, 2, 3, -1, -1]
    assert out[1].tolist() == [-1, 9, 8, 7, 6, 5, 4, -1]


def test_apply_mask_small_exact():
    idx = np.array([[0, 1, 2], [5, 4, 3]], dtype=np.int32)
    mask = np.array([[True, False, True], [True, True, False]])
    np.testing.assert_array_equal(apply_mask(idx, mask), [[0, -1, 1], [3, 2, -1]])


# ------------------------------------------------------------------------------------ ledmap
def test_ledmap_round_trip_with_gaps(tmp_path):
    idx = np.array([[-1, 0, 1, -1],
                    [5, 4, 3, 2],
                    [-1, 6, 7, -1]], dtype=np.int32)
    path = tmp_path / "ledmap.json"
    export.write_ledmap(path, idx, name="patch")
    obj = json.loads(path.read_text())
    assert obj == {"n": "patch", "width": 4, "height": 3,
                   "map": [-1, 0, 1, -1, 5, 4, 3, 2, -1, 6, 7, -1]}
    back = read_ledmap(path)
    assert back.dtype == np.int32
    np.testing.assert_array_equal(back, idx)
    assert layout.led_count(back) == 8


@pytest.mark.parametrize("obj,message", [
    ({"n": "x", "width": 2, "height": 2, "map": [0, 1, 2]}, "3 entries, expected"),
    ({"n": "x", "width": 2, "height": 2, "map": [0, 1, 1, 2]}, "used more than once"),
    ({"n": "x", "width": 2, "height": 2, "map": [0, 1, 3, -1]}, "index 2 is missing"),
    ({"n": "x", "width": 2, "height": 2, "map": [0, 1, 2, -2]}, "entry -2 is invalid"),
    ({"n": "x", "width": 2, "height": 2, "map": [0, 1, 2, 3.5]}, r"map\[3\] = 3.5"),
    ({"n": "x", "height": 2, "map": [0, 1, 2, 3]}, "missing key 'width'"),
    ({"n": "x", "width": 0, "height": 2, "map": []}, "width must be a positive integer"),
    ({"n": "x", "width": 2, "height": 1, "map": [-1, -1]}, "no LEDs"),
    ([0, 1, 2], "expected a JSON object"),
])
def test_ledmap_validation_names_the_file(tmp_path, obj, message):
    path = tmp_path / "bad_ledmap.json"
    path.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match=message) as info:
        read_ledmap(path)
    assert str(path) in str(info.value)


def test_ledmap_invalid_json_names_the_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"width": 2, ')
    with pytest.raises(ValueError, match="not valid JSON") as info:
        read_ledmap(path)
    assert str(path) in str(info.value)
