"""The grid, tile by tile (contourdtm.tiles): the tiles equal the whole grid, on any executor."""
from __future__ import annotations

import concurrent.futures
import multiprocessing

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import contourdtm
from contourdtm.axis import DEPRESSION, TOP
from contourdtm.grid import spec_from_bounds
from contourdtm.raster.tiles import gridding_tin
from contourdtm.tiles import grid_tiles, tile_windows, window_tin

from conftest import contour_surface


def hills_and_pits(X, Y):
    """Two hills and two pits (tops and depression faces that tiles cut), on a tilted plane."""
    z = 0.05 * X + 0.02 * Y
    for cx, cy, a, s in ((300, 300, 40, 120), (700, 650, 35, 150), (650, 250, -30, 100), (250, 750, -25, 90)):
        z = z + a * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * s ** 2))
    return z


@pytest.fixture(scope="module")
def case():
    geoms, levels, frame = contour_surface(hills_and_pits, 100, 1000.0, 5.0)
    tin = contourdtm.build_tin(contourdtm.from_lines(geoms, levels), frame=frame, spacing=10.0)
    return tin, spec_from_bounds(frame, 5.0)


def assemble(tiles, shape):
    out = np.full(shape, -1.0)
    for (r, c, nr, nc), v in tiles:
        out[r:r + nr, c:c + nc] = v
    return out


def test_tile_windows_cover_the_grid_once():
    w = tile_windows((5000, 3000), 2048)
    cover = np.zeros((5000, 3000), int)
    for r, c, nr, nc in w:
        cover[r:r + nr, c:c + nc] += 1
    assert (cover == 1).all() and len(w) == 3 * 2 and w[0] == (0, 0, 2048, 2048)


def test_window_tin_keeps_every_top_and_depression_face(case):
    tin, spec = case
    kinds = (tin.axis_kind == DEPRESSION) | (tin.axis_kind == TOP)
    assert kinds.any()
    sub = window_tin(tin, np.arange(10), np.arange(10), np.arange(0))
    assert set(np.unique(sub.axis.face[(sub.axis_kind == DEPRESSION) | (sub.axis_kind == TOP)])) == \
        set(np.unique(tin.axis.face[kinds]))
    assert sub.n_input <= 30 and len(sub.triangles) == 10 and sub.triangles.max() < len(sub.xy)
    # of the axis, only what the gridding reads: the depression vertices, and one per top face
    assert np.isin(sub.axis_kind, [DEPRESSION, TOP]).all() and (sub.axis_kind == TOP).sum() == \
        len(np.unique(tin.axis.face[tin.axis_kind == TOP]))


@given(st.integers(0, 2 ** 32 - 1))
@settings(max_examples=30, deadline=None)
def test_subset_is_the_used_vertices_and_their_numbering(seed):
    from contourdtm.raster.tiles import _subset

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 50))
    tri, seg = rng.integers(0, n, (int(rng.integers(0, 40)), 3)), rng.integers(0, n, (int(rng.integers(0, 40)), 2))
    st_, ss = (np.flatnonzero(rng.random(len(a)) < 0.5) for a in (tri, seg))
    used, (t2, s2) = _subset(n, (tri, st_), (seg, ss))
    assert np.array_equal(used, np.unique(np.r_[tri[st_].ravel(), seg[ss].ravel()]).astype(np.int64))
    assert np.array_equal(t2, np.searchsorted(used, tri[st_])) and np.array_equal(s2, np.searchsorted(used, seg[ss]))


@pytest.mark.parametrize("tile", [37, 64])
def test_tiles_equal_the_whole_grid(case, tile):
    """The contour fit and the drainage are local: tiles with a halo of 64 cells give the whole grid's
    values to 1e-6 m (the fit's system is cut at the halo) and the same nodata."""
    tin, spec = case
    whole = contourdtm.grid_tin(tin, like=spec).values
    tiled = assemble(grid_tiles(tin, spec, tile=tile), spec.shape)
    assert np.array_equal(np.isnan(whole), np.isnan(tiled))
    assert np.nanmax(np.abs(whole - tiled)) < 1e-6


def test_every_tile_fits_with_one_damping(case, monkeypatch):
    """The contour fit's damping of a grid of several tiles is chosen once (on the window of
    CV_WINDOW cells with the most contour vertices) and every tile fits with it: the tiles equal the
    whole grid fitted with that damping."""
    from contourdtm.raster import tiles as tiles_module
    from contourdtm.raster.window import grid_whole

    tin, spec = case
    calls = []

    def chosen(values, sub_spec, xy, levels, tolerance):
        calls.append((sub_spec.shape, len(xy)))
        return 0.4
    monkeypatch.setattr(tiles_module, "fit_damping", chosen)
    monkeypatch.setattr(tiles_module, "CV_WINDOW", 50)
    tiled = assemble(grid_tiles(tin, spec, tile=64), spec.shape)
    assert len(calls) == 1 and calls[0][0][0] <= 50 + 2 * 64 and calls[0][1] > 0
    whole = grid_whole(tin, spec, damp=0.4).values
    assert np.nanmax(np.abs(whole - tiled)) < 1e-6
    assert np.nanmax(np.abs(grid_whole(tin, spec, damp=0.1).values - whole)) > 1e-3  # the damping counts


@pytest.mark.parametrize("tile", [64, None])
def test_the_gridding_tin_gives_the_same_grid(case, tile):
    """Without the axis' tree, its other vertices and the face triangles' neighbours, the TIN gives the
    same grid, byte for byte, tiled or whole; it keeps every top and depression vertex."""
    tin, spec = case
    slim = gridding_tin(tin)
    kinds = (tin.axis_kind == DEPRESSION) | (tin.axis_kind == TOP)
    assert len(slim.axis_z) == kinds.sum() < len(tin.axis_z) and len(slim.axis.edges) == 0
    assert np.array_equal(slim.axis.xy, tin.axis.xy[kinds]) and np.array_equal(slim.axis.face, tin.axis.face[kinds])
    assert slim.faces.neighbors.shape == tin.faces.neighbors.shape and slim.faces.neighbors.base is not None
    kw = dict(tile=tile) if tile else {}
    full, part = (assemble(grid_tiles(t, spec, **kw), spec.shape) for t in (tin, slim))
    assert np.array_equal(full, part, equal_nan=True)


def test_a_grid_of_one_tile_is_the_whole_grid(case):
    tin, spec = case
    (w, v), = list(grid_tiles(tin, spec))
    assert w == (0, 0) + spec.shape
    assert np.array_equal(v, contourdtm.grid_tin(tin, like=spec).values, equal_nan=True)


@pytest.mark.slow
def test_tiles_do_not_depend_on_the_executor(case):
    """Here one tile at a time, here with each tile's drainage beside the next tile (the default), or in
    a process pool: the same values, bit for bit."""
    tin, spec = case
    serial = assemble(grid_tiles(tin, spec, tile=48, in_flight=1), spec.shape)
    beside = assemble(grid_tiles(tin, spec, tile=48), spec.shape)
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("forkserver")) as ex:
        pooled = assemble(grid_tiles(tin, spec, tile=48, executor=ex, in_flight=3), spec.shape)
    assert np.isfinite(serial).any()
    assert np.array_equal(serial, beside, equal_nan=True)
    assert np.array_equal(serial, pooled, equal_nan=True)


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 16), tile=st.integers(20, 90))
def test_tiles_equal_the_whole_grid_on_random_surfaces(seed, tile):
    rng = np.random.default_rng(seed)
    c = rng.uniform(100, 900, (4, 2))
    a = rng.uniform(-40, 40, 4)
    s = rng.uniform(60, 200, 4)

    def f(X, Y):
        return 0.03 * X + sum(a[i] * np.exp(-((X - c[i, 0]) ** 2 + (Y - c[i, 1]) ** 2) / (2 * s[i] ** 2))
                              for i in range(4))
    geoms, levels, frame = contour_surface(f, 60, 1000.0, 5.0)
    tin = contourdtm.build_tin(contourdtm.from_lines(geoms, levels), frame=frame, spacing=15.0)
    spec = spec_from_bounds(frame, 8.0)
    whole = contourdtm.grid_tin(tin, like=spec).values
    tiled = assemble(grid_tiles(tin, spec, tile=tile), spec.shape)
    assert np.array_equal(np.isnan(whole), np.isnan(tiled))
    assert np.nanmax(np.abs(whole - tiled)) < 1e-6


def test_tiles_keep_spot_heights_and_equal_the_whole_grid():
    """Spot heights (a top's and two in bands) near tile corners hold their cells in the tiles as in the
    whole grid."""
    from contourdtm.spots import from_points

    def hill(X, Y):
        return 75.0 * np.exp(-((X - 500.0) ** 2 + (Y - 500.0) ** 2) / (2 * 260.0 ** 2))
    geoms, levels, frame = contour_surface(hill, 200, 1000.0, 10.0)
    pts = np.array([[503.7, 498.2], [448.3, 447.9], [640.0, 610.0]])  # 64-cell tiles of 7 m: corners at 448
    vals = hill(pts[:, 0], pts[:, 1])
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=10.0, spots=from_points(pts, vals))
    spec = spec_from_bounds(frame, 7.0)
    whole = contourdtm.grid_tin(tin, like=spec).values
    tiled = assemble(grid_tiles(tin, spec, tile=64), spec.shape)
    col, row = ~spec.transform @ (pts[:, 0], pts[:, 1])
    np.testing.assert_allclose(tiled[np.floor(row).astype(int), np.floor(col).astype(int)], vals, rtol=0, atol=1e-6)
    assert np.nanmax(np.abs(whole - tiled)) < 1e-6
