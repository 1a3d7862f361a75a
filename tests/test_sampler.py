"""Tests for taichi_pbf.sampler (particles -> grids)."""

import math
import time

import numpy as np
import pytest

from taichi_pbf import sampler
from taichi_pbf.sampler import (
    bilinear_splat,
    cell_grid,
    cell_mean,
    counts,
    density_grid,
    occupancy,
    poly6,
)


def brute_density(p, box, shape, h, mass, rho0, margin=0.0):
    x0, y0, x1, y1 = sampler.box_bounds(box)
    rows, cols = shape
    cw = (x1 - x0 - 2 * margin) / cols
    ch = (y1 - y0 - 2 * margin) / rows
    xc = x0 + margin + (np.arange(cols) + 0.5) * cw
    yc = y1 - margin - (np.arange(rows) + 0.5) * ch
    X, Y = np.meshgrid(xc, yc)
    d = np.hypot(X[..., None] - p[:, 0], Y[..., None] - p[:, 1])
    return (mass * poly6(d, h)).sum(-1) / rho0


# --------------------------------------------------------------------------------- cell_grid
def test_cell_grid_y_flip_walls_and_boundaries():
    p = np.array([
        [0.0, 0.0],    # bottom-left corner -> last row, first column
        [8.0, 8.0],    # top-right corner (far x wall) -> row 0, last column
        [8.0, 0.0],    # bottom-right -> last row, last column
        [0.0, 8.0],    # top-left -> row 0, column 0
        [3.0, 5.0],    # exactly on boundaries: x=3 -> column 3; y=5 -> row 3 (cell y in (4, 5])
        [0.5, 7.5],    # centre of the top-left cell
        [7.99, 0.01],
    ])
    row, col = cell_grid(p, (8.0, 8.0), (8, 8))
    assert row.tolist() == [7, 0, 7, 0, 3, 0, 7]
    assert col.tolist() == [0, 7, 7, 0, 3, 0, 7]


def test_cell_grid_margin_and_nonsquare():
    # box 10 x 6, margin 1 -> grid area x in [1, 9], y in [1, 5]; shape (2 rows, 4 cols)
    p = np.array([[1.0, 5.0], [0.2, 5.8], [9.0, 1.0], [9.9, 0.0], [3.0, 3.0], [2.99, 3.01]])
    row, col = cell_grid(p, (10.0, 6.0), (2, 4), margin=1.0)
    assert col.tolist() == [0, 0, 3, 3, 1, 0]
    assert row.tolist() == [0, 0, 1, 1, 1, 0]


def test_cell_grid_box_with_origin():
    p = np.array([[-2.0, 1.0], [2.0, 3.0], [0.0, 2.0]])
    row, col = cell_grid(p, ((-2.0, 1.0), (2.0, 3.0)), (2, 4))
    assert row.tolist() == [1, 0, 1]
    assert col.tolist() == [0, 3, 2]


def test_counts_and_occupancy_hand_placed():
    p = np.array([[0.5, 7.5], [0.6, 7.4], [7.5, 0.5], [4.0, 4.0], [8.0, 8.0]])
    c = counts(p, (8, 8), (8, 8))
    expected = np.zeros((8, 8), dtype=np.int32)
    expected[0, 0] = 2
    expected[7, 7] = 1
    expected[4, 4] = 1  # (4, 4) on a corner of four cells -> column 4, row 4
    expected[0, 7] = 1
    np.testing.assert_array_equal(c, expected)
    assert c.dtype == np.int32
    np.testing.assert_array_equal(occupancy(p, (8, 8), (8, 8)), expected > 0)


def test_empty_inputs():
    empty = np.zeros((0, 2))
    assert counts(empty, (8, 8), (4, 4)).sum() == 0
    assert not occupancy(empty, (8, 8), (4, 4)).any()
    assert density_grid(empty, (8, 8), (4, 4), h=1, mass=1, rest_density=1).sum() == 0
    assert bilinear_splat(empty, (8, 8), (4, 4), mass=1, rest_density=1).sum() == 0


def test_cell_mean():
    p = np.array([[0.5, 3.5], [0.7, 3.2], [3.5, 0.5]])
    m = cell_mean(p, [1.0, 3.0, 5.0], (4, 4), (4, 4))
    expected = np.zeros((4, 4))
    expected[0, 0] = 2.0
    expected[3, 3] = 5.0
    np.testing.assert_array_equal(m, expected)


# ------------------------------------------------------------------------------ density_grid
@pytest.mark.parametrize("shape,margin,h", [((8, 8), 0.0, 1.0), ((16, 12), 0.3, 1.0),
                                            ((5, 9), 0.0, 2.5), ((64, 64), 0.0, 0.7),
                                            # footprints added as whole blocks per particle
                                            ((160, 150), 0.0, 1.0), ((90, 120), 0.4, 1.3)])
def test_density_grid_matches_brute_force(shape, margin, h):
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.2, 8.2, size=(200, 2))  # some slightly outside the box
    got = density_grid(p, (8, 8), shape, h=h, mass=0.25, rest_density=1.3, margin=margin)
    ref = brute_density(p, (8, 8), shape, h, 0.25, 1.3, margin)
    np.testing.assert_allclose(got, ref, rtol=2e-5, atol=1e-6 * ref.max())


def test_density_grid_large_chunked_and_sorted_path_matches_brute_force():
    rng = np.random.default_rng(2)
    p = rng.uniform(0, 30, size=(25000, 2))  # above the sort threshold, several chunks
    got = density_grid(p, (30, 30), (12, 10), h=2.1, mass=0.5, rest_density=1.0)
    ref = brute_density(p, (30, 30), (12, 10), 2.1, 0.5, 1.0)
    np.testing.assert_allclose(got, ref, rtol=1e-4)


def test_density_single_particle_at_centre():
    # h = 0.4 < half a cell: only the cell holding the particle sees it, value W(0) m / rho0
    p = np.array([[2.5, 1.5]])  # centre of column 2, row 2 of a 4x4 grid over 4x4
    g = density_grid(p, (4, 4), (4, 4), h=0.4, mass=0.3, rest_density=2.0)
    expected = np.zeros((4, 4))
    expected[2, 2] = 0.3 * 4 / (math.pi * 0.4**2) / 2.0
    np.testing.assert_allclose(g, expected, rtol=1e-6, atol=1e-12)


def test_density_uniform_lattice_reads_rest_density():
    # square lattice, spacing s, m = rho0 s^2: interior density ~ 1 (kernel sum ~ integral)
    s, h = 0.25, 1.0
    xs = np.arange(0.5 * s, 16, s)
    X, Y = np.meshgrid(xs, xs)
    p = np.column_stack([X.ravel(), Y.ravel()])
    g = density_grid(p, (16, 16), (16, 16), h=h, mass=s * s, rest_density=1.0)
    interior = g[3:-3, 3:-3]
    np.testing.assert_allclose(interior, 1.0, atol=0.01)
    assert g[0, 0] < interior.min() - 0.05  # kernel deficiency next to the walls


# ----------------------------------------------------------------------------- bilinear_splat
def test_bilinear_uniform_lattice_reads_one_everywhere():
    s = 0.5
    xs = np.arange(0.5 * s, 8, s)
    X, Y = np.meshgrid(xs, xs)
    p = np.column_stack([X.ravel(), Y.ravel()])
    g = bilinear_splat(p, (8, 8), (8, 8), mass=s * s, rest_density=1.0)
    np.testing.assert_allclose(g, 1.0, rtol=1e-12)
    g2 = bilinear_splat(p, (8, 8), (4, 4), mass=s * s, rest_density=1.0)
    np.testing.assert_allclose(g2, 1.0, rtol=1e-12)


def test_bilinear_weights_and_mass_conservation():
    # a particle at a cell centre goes to that cell only
    g = bilinear_splat(np.array([[1.5, 2.5]]), (4, 4), (4, 4), mass=0.5, rest_density=1.0)
    expected = np.zeros((4, 4))
    expected[1, 1] = 0.5
    np.testing.assert_allclose(g, expected)
    # a particle on the corner shared by four centres: a quarter each
    g = bilinear_splat(np.array([[2.0, 2.0]]), (4, 4), (4, 4), mass=1.0, rest_density=1.0)
    expected = np.zeros((4, 4))
    expected[1:3, 1:3] = 0.25
    np.testing.assert_allclose(g, expected)
    # 3/4 - 1/4 split along x
    g = bilinear_splat(np.array([[1.75, 0.5]]), (4, 4), (4, 4), mass=1.0, rest_density=1.0)
    np.testing.assert_allclose(g[3, 1:3], [0.75, 0.25])
    # mass is conserved, walls included
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 8, size=(500, 2))
    g = bilinear_splat(p, (8, 8), (5, 7), mass=0.25, rest_density=2.0)
    cell_area = (8 / 7) * (8 / 5)
    assert g.sum() * cell_area * 2.0 == pytest.approx(500 * 0.25, rel=1e-12)


# ---------------------------------------------------------------------------------- timings
def _best(fn, reps):
    best = math.inf
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def test_patch_density_is_sub_millisecond():
    rng = np.random.default_rng(4)
    p = rng.uniform(0, 8, size=(128, 2))
    best = _best(lambda: density_grid(p, (8, 8), (8, 8), h=1.0, mass=0.25, rest_density=1.0),
                 30)
    assert best < 1e-3


def test_image_density_1e5_particles_512_is_fast():
    # measured ~25-70 ms on the 2-core machine; the bound leaves room for a loaded machine
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 278, size=(100_000, 2))
    best = _best(lambda: density_grid(p, (278, 278), (512, 512), h=1.1, mass=0.77,
                                      rest_density=1.0), 2)
    assert best < 0.3


@pytest.mark.parametrize("shape,margin,h", [((8, 8), 0.0, 1.0), ((6, 10), 0.5, 1.0),
                                            ((160, 160), 0.0, 1.0)])
def test_density_grids_equal_density_grid_of_each_set_bit_for_bit(shape, margin, h):
    rng = np.random.default_rng(5)
    sets = [rng.uniform(-0.3, 8.3, (int(rng.integers(0, 300)), 2)) for _ in range(12)]
    got = sampler.density_grids(sets, (8, 8), shape, h=h, mass=0.25, rest_density=1.1,
                                margin=margin)
    for g, p in zip(got, sets, strict=True):
        want = density_grid(p, (8, 8), shape, h=h, mass=0.25, rest_density=1.1, margin=margin)
        assert np.array_equal(g, want)
