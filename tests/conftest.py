"""Shared helpers: synthetic contour maps and the paper's invariants.

``contour_surface`` turns an analytic surface into contour lines (with
contourpy); ``check_invariants`` asserts what Christensen's method promises of
the TIN fitted to them (no triangle edge crosses a contour, no triangle on one
contour, every input vertex kept with its level, grid values between the
levels of the face they fall in).
"""
from __future__ import annotations

import numpy as np
import pytest
import shapely

import contourdtm
from contourdtm.tin import CONTOUR_VERTEX, SPOT_VERTEX


def contour_surface(f, n, L, interval):
    """Contour ``z = f(X, Y)`` sampled on an (n+1) x (n+1) grid over [0, L]^2.

    Levels are the multiples of ``interval`` strictly between the sampled
    minimum and maximum (so that no contour shrinks to a point). Lines with
    fewer than two distinct vertices are dropped. The lines are otherwise as
    contourpy gives them: closed rings repeat their first vertex, a line
    through a grid node repeats that vertex, and ends on the frame may be a
    rounding error off it (from_lines and the frame snapping deal with that).

    Returns
    -------
    (list of shapely LineStrings, ndarray of levels, frame (0, 0, L, L))
    """
    import contourpy

    x = np.linspace(0.0, float(L), n + 1)
    X, Y = np.meshgrid(x, x)
    Z = np.asarray(f(X, Y), dtype=np.float64)
    gen = contourpy.contour_generator(X, Y, Z)
    k0 = int(np.floor(Z.min() / interval)) + 1
    k1 = int(np.ceil(Z.max() / interval)) - 1
    geoms, levels = [], []
    for k in range(k0, k1 + 1):
        level = k * interval
        for line in gen.lines(level):
            line = np.asarray(line, dtype=np.float64)
            if len(np.unique(line, axis=0)) < 2:
                continue
            geoms.append(shapely.LineString(line))
            levels.append(level)
    return geoms, np.array(levels, dtype=np.float64), (0.0, 0.0, float(L), float(L))


def reconstruction_fill(z, outlet=None):
    """The harness's depression fill, the reference of the priority floods (contourdtm.grid's drainage,
    contourdtm.qc.fill_depressions): a grayscale reconstruction by erosion (scikit-image), 8-connected,
    the border and the ``outlet`` cells draining at their own value (``z`` without NaN)."""
    from skimage.morphology import reconstruction

    seed = np.full_like(z, np.nanmax(z) + 1.0)
    out = np.zeros(z.shape, bool) if outlet is None else outlet.copy()
    out[0, :] = out[-1, :] = out[:, 0] = out[:, -1] = True
    seed[out] = z[out]
    return reconstruction(seed, z, method="erosion", footprint=np.ones((3, 3)))


def ring(cx, cy, r, n=40, phase=0.1):
    """A closed polygonal circle of ``n`` vertices."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False) + phase
    c = np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
    return shapely.LineString(np.vstack([c, c[:1]]))


def cell_centres(grid):
    """Map coordinates (X, Y) of the cell centres of a :class:`contourdtm.Grid`."""
    xs, ys = grid.spec.centres()
    return np.meshgrid(xs, ys)


def tin_edges(tin):
    """Unique undirected edges (E, 2) of the TIN's triangles."""
    t = tin.triangles
    e = np.vstack([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def proper_crossings(p, q, a, b, tol):
    """Which segment pairs (p[i], q[i]) x (a[i], b[i]) cross properly.

    A proper crossing has each segment's ends strictly on opposite sides of
    the other segment's line, by more than ``tol`` (a distance): touching at a
    vertex, or an edge lying along a contour, is not a crossing.
    """
    def side(o, d, r):
        ln = np.hypot(d[:, 0], d[:, 1])
        cr = d[:, 0] * (r[:, 1] - o[:, 1]) - d[:, 1] * (r[:, 0] - o[:, 0])
        return cr / np.where(ln > 0, ln, 1.0)

    d1 = b - a
    sp, sq = side(a, d1, p), side(a, d1, q)
    d2 = q - p
    sa, sb = side(p, d2, a), side(p, d2, b)
    return (((sp > tol) & (sq < -tol)) | ((sp < -tol) & (sq > tol))) & \
        (((sa > tol) & (sb < -tol)) | ((sa < -tol) & (sb > tol)))


def contour_polygons(geoms, levels, frame, strict_contact=False):
    """The faces of a contour map, found independently of the package: the
    contours and the frame noded and polygonized by shapely. Returns a list of
    (polygon, sorted distinct levels of the contours on its boundary).

    A contour is on the boundary when it comes within a tolerance (1e-7 of
    the frame's diagonal) of the polygon; with ``strict_contact``, only when
    it runs along it (for at least 100 tolerances, or a hundredth of the
    polygon's perimeter, or half of the contour's own length): a contour that
    comes within the tolerance of a face at one point only (two contours
    almost touching) does not bound it.
    """
    xmin, ymin, xmax, ymax = frame
    ring = shapely.box(xmin, ymin, xmax, ymax).exterior
    tol = 1e-7 * np.hypot(xmax - xmin, ymax - ymin)

    def snap(c):  # ends a rounding error off the frame are on it (as for the package)
        c = c.copy()
        for j, lo, hi in ((0, xmin, xmax), (1, ymin, ymax)):
            c[np.abs(c[:, j] - lo) <= tol, j] = lo
            c[np.abs(c[:, j] - hi) <= tol, j] = hi
        return c

    lines = [shapely.clip_by_rect(shapely.transform(g, snap), xmin, ymin, xmax, ymax) for g in geoms]
    noded = shapely.unary_union(lines + [ring])
    polys = shapely.get_parts(shapely.polygonize(shapely.get_parts(noded)))
    tree = shapely.STRtree(np.asarray(geoms, dtype=object))
    out = []
    for poly in polys:
        hit = tree.query(poly, predicate="dwithin", distance=tol)
        if strict_contact and len(hit):
            near = shapely.length(shapely.intersection(np.asarray(geoms, dtype=object)[hit], poly.buffer(tol)))
            hit = hit[near >= np.minimum(min(100 * tol, 0.01 * poly.length),
                                         0.5 * shapely.length(np.asarray(geoms, dtype=object)[hit]))]
        out.append((poly, np.unique(np.asarray(levels)[hit])))
    return out


def check_invariants(tin, geoms, levels, grid=None, resolution=None):
    """Assert the paper's promises for a TIN fitted to ``geoms`` / ``levels``.

    (a) no TIN edge crosses a contour segment;
    (b) no triangle has its three vertices on one contour;
    (c) the first ``tin.n_input`` TIN vertices are the input vertices (after
        :func:`contourdtm.from_lines`' repairs), in order, each with its level,
        and each is a vertex of some triangle;
    (d) a grid cell whose centre lies in a face between levels a < b has a
        value in [a, b]; in a face bounded by one level L (a top or a
        depression, or a corner beyond the last contour) the value stays
        within one interval of L, never reaching the next level (unless a
        spot height there has that value). Every cell
        centre in the frame has a value.

    ``grid`` is computed (``resolution``: default a 1/80 of the frame) when
    not given. A TIN with breaks (the smooth surface) is checked as its four
    triangles for each one, made (:func:`contourdtm.smooth.split_four`), and
    gridded as it is. Returns the grid.
    """
    from contourdtm.smooth import split_four

    lazy = tin
    tin = split_four(tin)
    levels = np.asarray(levels, dtype=np.float64)
    cs = contourdtm.from_lines(geoms, levels)
    origin = np.asarray(tin.origin, dtype=np.float64)
    xy = tin.xy + origin
    x0, y0, x1, y1 = tin.frame
    frame = (x0 + origin[0], y0 + origin[1], x1 + origin[0], y1 + origin[1])
    size = max(x1 - x0, y1 - y0)
    tol = 1e-9 * size

    # (c) input vertices first, in order, with their levels
    n = cs.n_vertices
    assert tin.n_input == n
    np.testing.assert_allclose(xy[:n], cs.coords + cs.origin, rtol=0, atol=tol)
    assert (tin.vertex_kind[:n] == CONTOUR_VERTEX).all()
    line_v = cs.line_of_vertex()
    np.testing.assert_array_equal(tin.vertex_line[:n], line_v)
    np.testing.assert_array_equal(tin.z[:n], cs.levels[line_v])
    used = np.zeros(len(tin.xy), bool)
    used[tin.triangles.ravel()] = True
    assert used[:n].all(), f"{(~used[:n]).sum()} input vertices are in no triangle"
    # every contour vertex (sample, split or continuation) carries its level
    isc = tin.vertex_kind == CONTOUR_VERTEX
    np.testing.assert_array_equal(tin.z[isc], cs.levels[tin.vertex_line[isc]])
    inf = np.zeros(len(tin.xy), bool)
    inf[tin.triangles_in_frame().ravel()] = True
    assert np.isfinite(tin.z[inf]).all(), "vertices of triangles in the frame without elevation"

    # (b) no triangle on one contour (no flat triangles along a contour)
    k = tin.vertex_kind[tin.triangles]
    ln = tin.vertex_line[tin.triangles]
    flat = (k == CONTOUR_VERTEX).all(axis=1) & (ln[:, 0] == ln[:, 1]) & (ln[:, 1] == ln[:, 2])
    assert not flat.any(), f"{flat.sum()} triangles have their three vertices on one contour"

    # (a) no TIN edge crosses a contour segment
    e = tin_edges(tin)
    seg = cs.segments()
    a, b = cs.coords[seg[:, 0]] + cs.origin, cs.coords[seg[:, 1]] + cs.origin
    tree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))
    edges = shapely.linestrings(np.stack([xy[e[:, 0]], xy[e[:, 1]]], axis=1))
    ie, isg = tree.query(edges, predicate="intersects")
    cross = proper_crossings(xy[e[ie, 0]], xy[e[ie, 1]], a[isg], b[isg], tol)
    assert not cross.any(), (f"{cross.sum()} TIN edges cross a contour, e.g. edge "
                             f"{xy[e[ie[cross][0]]].tolist()} and contour segment {seg[isg[cross][0]].tolist()}")

    # (d) grid values between the levels of their face
    if grid is None:
        grid = lazy.grid(resolution=resolution or size / 80.0, bounds=frame)
    check_face_levels(grid, geoms, levels, frame, float(tin.stats["interval"]),
                      spotted=(tin.vertex_kind == SPOT_VERTEX).any())
    return grid


def check_face_levels(grid, geoms, levels, frame, interval, spotted=False, ztol=None, strict_contact=False):
    """(d) of :func:`check_invariants`, on any grid (a :class:`contourdtm.Grid`,
    or anything with ``values`` and ``spec``, e.g. a GeoTIFF read back): every
    cell centre in ``frame`` has a value, and a cell whose centre lies in a
    face between levels a < b has a value in [a, b]; in a face bounded by one
    level L, within one interval of L, never reaching the next level (unless
    ``spotted``: a spot height may be given at the next level); with no
    interval (a map of one level), L itself. ``ztol``: default 1e-9 of the
    largest |level| (at least 1e-9); ``strict_contact``: see
    :func:`contour_polygons`."""
    levels = np.asarray(levels, dtype=np.float64)
    X, Y = cell_centres(grid)
    v = grid.values
    in_frame = (X >= frame[0]) & (X <= frame[2]) & (Y >= frame[1]) & (Y <= frame[3])
    assert np.isfinite(v[in_frame]).all(), "cells in the frame without a value"
    if ztol is None:
        ztol = 1e-9 * max(1.0, np.abs(levels).max())
    for poly, lv in contour_polygons(geoms, levels, frame, strict_contact=strict_contact):
        m = shapely.contains_xy(poly, X, Y)
        if not m.any() or len(lv) == 0:
            continue
        vals = v[m]
        if len(lv) >= 2:
            lo, hi = lv[0], lv[-1]
            assert ((vals >= lo - ztol) & (vals <= hi + ztol)).all(), (
                f"face between {lo:g} and {hi:g}: values {vals.min():g}..{vals.max():g}")
        else:
            lvl = lv[0]
            if not np.isfinite(interval):
                reach = np.abs(vals - lvl) <= ztol
            else:
                reach = np.abs(vals - lvl) <= interval if spotted else np.abs(vals - lvl) < interval
            assert reach.all(), (
                f"face bounded by level {lvl:g} only: values {vals.min():g}..{vals.max():g}")


@pytest.fixture
def pkg_log(caplog):
    """``caplog`` for the package's logger at DEBUG, also when a CLI run has
    set ``propagate = False`` or a high level on it."""
    import logging

    logger = logging.getLogger("contourdtm")
    old = logger.level, logger.propagate
    logger.addHandler(caplog.handler)
    logger.setLevel(logging.DEBUG)
    logger.propagate = False  # each record once
    try:
        yield caplog
    finally:
        logger.removeHandler(caplog.handler)
        logger.setLevel(old[0])
        logger.propagate = old[1]


def nested_squares(levels=(100.0, 110.0), step=150.0, x0=500000.0, y0=5200000.0):
    """Closed square contours around (x0 + 500, y0 + 500), one per level, the first the largest (half side
    400, then ``step`` less each)."""
    out = []
    for i, _ in enumerate(levels):
        h = 400 - step * i
        out.append(shapely.linestrings([(x0 + 500 - h, y0 + 500 - h), (x0 + 500 + h, y0 + 500 - h),
                                        (x0 + 500 + h, y0 + 500 + h), (x0 + 500 - h, y0 + 500 + h),
                                        (x0 + 500 - h, y0 + 500 - h)]))
    return out


def saddle_lines(gap, s=1e-3, half=500.0, n=101):
    """z = 100 + s (y^2 - x^2) contoured every 10 over [-half, half]^2 by hand, the two 100 lines
    (the saddle's X) passing ``gap`` apart at the saddle (0, 0), as gdal_contour's do when a DEM cell
    is at the level there (``gap=0``: touching there, each at its vertex (0, 0))."""
    geoms, levels = [], []
    t = np.linspace(-half, half, n)
    for lv in np.arange(60.0, 141.0, 10.0):
        k = (lv - 100.0) / s
        if lv == 100.0:
            branches = [np.column_stack([-(np.abs(t) + gap / 2), t]), np.column_stack([np.abs(t) + gap / 2, t])]
        elif lv > 100:
            y = np.sqrt(t * t + k)
            branches = [np.column_stack([t, y]), np.column_stack([t, -y])]
        else:
            x = np.sqrt(t * t - k)
            branches = [np.column_stack([x, t]), np.column_stack([-x, t])]
        for b in branches:
            g = shapely.clip_by_rect(shapely.LineString(b), -half, -half, half, half)
            if not g.is_empty:
                geoms.append(g)
                levels.append(lv)
    return geoms, levels


# The quick loop: `pytest -m "not slow"` (at most a minute on 2 cores); `pytest` runs everything, as
# CI does. Whole modules are slow here, and single tests of modules that other work edits often (the
# rest carry @pytest.mark.slow where they are defined).
SLOW_MODULES = {"test_fuzz.py", "test_real_data.py", "test_qgis_plugin.py"}
SLOW_TESTS = {
    "test_cli.py": {"test_build_tile_by_tile_is_byte_identical_across_jobs", "test_build_memory_limit",
                    "test_demo"},
    "test_grid.py": {"test_enforce_drainage_removes_sampling_pits_in_a_narrow_valley"},
    "test_contours.py": {"test_refine_samples_measures_again_only_what_changed"},
    "test_pipeline.py": {"test_clipped_frame_equals_full_run_away_from_the_new_frame",
                         "test_clipped_frame_no_nodata_no_cliff"},
    "test_realworld.py": {"test_a_run_end_to_end_on_a_small_synthetic_case"},
}


def pytest_collection_modifyitems(config, items):
    """Mark ``slow`` the tests of ``SLOW_MODULES`` and those named in ``SLOW_TESTS``."""
    for item in items:
        name = item.path.name
        if name in SLOW_MODULES or getattr(item, "originalname", item.name) in SLOW_TESTS.get(name, ()):
            item.add_marker(pytest.mark.slow)
