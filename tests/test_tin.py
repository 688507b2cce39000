"""tin.py and the whole method (build_tin): the paper's promises on synthetic
surfaces whose truth is known.

Error bounds below are set with a margin on what was measured (interval 10,
spacing 5, 5 m grid); the measured values are in the comments.
"""
import dataclasses

import numpy as np
import pytest
import shapely
from affine import Affine
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

import contourdtm
from contourdtm.axis import TOP
from contourdtm.contours import clip_contours
from contourdtm.smooth import split_four
from contourdtm.tin import AXIS_VERTEX, CONTOUR_VERTEX, FRAME_VERTEX

from conftest import cell_centres, check_invariants, contour_polygons, contour_surface, saddle_lines

L, IV = 1000.0, 10.0


def hull_mask(geoms, X, Y):
    hull = shapely.MultiLineString([list(g.coords) for g in geoms]).convex_hull
    return shapely.contains_xy(hull, X, Y)


def signed_area2(tin):
    p = tin.xy[tin.triangles]
    return (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])


# ------------------------------------------------------------------ the plane

@pytest.fixture(scope="module")
def plane_case():
    """The tilted plane z = 100 + 0.05 x + 0.03 y over a 1000 m square,
    contoured every 10 m, and its TIN (spacing 5)."""
    def f(X, Y):
        return 100.0 + 0.05 * X + 0.03 * Y
    geoms, levels, frame = contour_surface(f, 20, 1000.0, 10.0)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=5.0)
    return f, geoms, levels, frame, tin


def test_tilted_plane_is_reproduced_exactly(plane_case):
    f, geoms, levels, frame, tin = plane_case
    grid = check_invariants(tin, geoms, levels, resolution=5.0)
    X, Y = cell_centres(grid)
    inside = hull_mask(geoms, X, Y)
    assert inside.sum() > 0.9 * inside.size
    raw = tin.grid(resolution=5.0, bounds=frame, fit_contours=False, drainage=False)
    assert np.abs(raw.values - f(X, Y))[inside].max() <= 1e-6 * IV  # measured: 6e-14
    # the fit to the contours moves the cells whose contour vertices also lean on a cell beyond the
    # last contour (extrapolated): by 0.065 % of the interval at most
    assert np.abs(grid.values - f(X, Y))[inside].max() <= 1e-3 * IV


def test_tilted_plane_in_utm_coordinates():
    """Large map coordinates cost no precision (local origin)."""
    def f(X, Y):
        return 100.0 + 0.05 * X + 0.03 * Y
    geoms, levels, frame = contour_surface(f, 20, L, IV)
    E, N = 500000.0, 5000000.0
    geoms = [shapely.transform(g, lambda c: c + [E, N]) for g in geoms]
    frame = (E, N, E + L, N + L)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=5.0)
    np.testing.assert_array_equal(tin.origin, [E, N])
    grid = tin.grid(resolution=5.0, bounds=frame, fit_contours=False, drainage=False)
    X, Y = cell_centres(grid)
    inside = hull_mask(geoms, X, Y)
    assert np.abs(grid.values - f(X - E, Y - N))[inside].max() <= 1e-6 * IV  # measured: 2e-11


def test_contours_beyond_the_frame_are_clipped(plane_case):
    f, geoms, levels, _, _ = plane_case
    frame = (100.0, 100.0, 900.0, 900.0)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=5.0)
    cs = clip_contours(contourdtm.from_lines(geoms, levels), frame)
    assert tin.n_input == cs.n_vertices
    assert tin.stats["repairs"]["vertices outside the frame clipped"] > 0
    clipped = list(cs.geometries())
    grid = check_invariants(tin, clipped, cs.levels, resolution=5.0)
    X, Y = cell_centres(grid)
    inside = hull_mask(clipped, X, Y)
    assert np.abs(grid.values - f(X, Y))[inside].max() <= 1e-6 * IV  # measured: 6e-14
    # and the same input gives the same TIN
    again = contourdtm.build_tin(geoms, levels, frame=frame, spacing=5.0)
    np.testing.assert_array_equal(again.xy, tin.xy)
    np.testing.assert_array_equal(again.triangles, tin.triangles)
    np.testing.assert_array_equal(again.z, tin.z)


# ------------------------------------------------------------------- the cone

def cone(X, Y):
    # the apex off the sampling lattice, so that no contour runs through a node
    return 200.0 - 0.2 * np.hypot(X - 503.7, Y - 496.1)


@pytest.fixture(scope="module")
def cone_case():
    geoms, levels, frame = contour_surface(cone, 100, L, IV)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=5.0)
    grid = check_invariants(tin, geoms, levels, resolution=5.0)
    return geoms, levels, tin, grid


def test_cone_errors(cone_case):
    geoms, levels, tin, grid = cone_case
    X, Y = cell_centres(grid)
    v = grid.values
    err = np.abs(v - cone(X, Y)) / IV
    r = np.hypot(X - 503.7, Y - 496.1)
    # between whole rings (levels 110 to 190) the ruled surface is the cone
    ring_bands = (r > 50) & (r < 450)
    assert err[ring_bands].max() < 0.02  # measured 0.0086
    # the top (inside ring 190, 50 m wide) carries the slope on, capped
    assert err[r < 50].max() < 0.15  # measured 0.096
    # everywhere, the bands cut by the frame included
    assert err.max() < 0.6  # measured 0.51 (straight continuations of circles beyond the frame)
    assert np.sqrt((err ** 2).mean()) < 0.04  # measured 0.026


def test_cone_top(cone_case):
    geoms, levels, tin, grid = cone_case
    tops = np.flatnonzero(tin.axis_kind == TOP)
    assert len(np.unique(tin.axis.face[tops])) == 1
    summit = tin.axis_z[tops].max()
    assert 190 < summit < 200
    assert summit > 195  # not a truncated top: the band's slope goes on (measured 199.0, the cap)
    assert grid.values.max() < 200


# ------------------------------------------------------- two hills, a saddle

def hills(X, Y):
    return (100.0 + 60.0 * np.exp(-((X - 320.5) ** 2 + (Y - 500.3) ** 2) / (2 * 150.0 ** 2))
            + 50.0 * np.exp(-((X - 700.2) ** 2 + (Y - 480.1) ** 2) / (2 * 140.0 ** 2)))


SADDLE = (532.0, 489.0, 146.388)  # found on the analytic surface


@pytest.fixture(scope="module")
def hills_case():
    geoms, levels, frame = contour_surface(hills, 100, L, IV)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=5.0)
    grid = check_invariants(tin, geoms, levels, resolution=5.0)
    return geoms, levels, frame, tin, grid


def test_hills_structure(hills_case):
    geoms, levels, frame, tin, grid = hills_case
    # rings 110..140 around both hills, two rings 150, one ring 160 on the higher hill
    assert sorted(levels.tolist()) == [110, 120, 130, 140, 150, 150, 160]
    assert all(g.is_ring for g in geoms)
    f = tin.faces
    one = f.face_lo == f.face_hi
    # the saddle face: between 140 and both rings 150
    lf = f.line_faces(len(levels))
    r150 = np.flatnonzero(levels == 150)
    r140 = np.flatnonzero(levels == 140)[0]
    saddle_face = (set(lf[r150[0]]) & set(lf[r150[1]]) & set(lf[r140])).pop()
    assert (f.face_lo[saddle_face], f.face_hi[saddle_face]) == (140, 150)
    # two tops (inside the upper 150 and the 160), the outside a depression
    top_faces = set(np.unique(tin.axis.face[tin.axis_kind == TOP]).tolist())
    assert len(top_faces) == 2 and top_faces <= set(np.flatnonzero(one).tolist())


def test_hills_errors(hills_case):
    geoms, levels, frame, tin, grid = hills_case
    X, Y = cell_centres(grid)
    err = np.abs(grid.values - hills(X, Y)) / IV
    worst_two, worst_top = 0.0, 0.0
    for poly, lv in contour_polygons(geoms, levels, frame):
        m = shapely.contains_xy(poly, X, Y)
        if len(lv) == 2:
            worst_two = max(worst_two, err[m].max())
        elif len(lv) == 1 and not poly.touches(shapely.box(*frame).exterior):
            worst_top = max(worst_top, err[m].max())
    assert worst_two < 0.3  # measured 0.21 (the saddle band)
    assert worst_top < 0.6  # measured 0.50 (the lower hill's top overshoots: the saddle band is wide)
    assert err.max() < 0.75  # measured 0.64 (outside ring 110, extrapolated down towards the corners)
    inside = hull_mask(geoms, X, Y)
    assert np.sqrt((err[inside] ** 2).mean()) < 0.08  # measured 0.050


def test_hills_saddle(hills_case):
    geoms, levels, frame, tin, grid = hills_case
    sx, sy, sz = SADDLE
    spec = contourdtm.GridSpec(Affine(1e-3, 0, sx - 5e-4, 0, -1e-3, sy + 5e-4), (1, 1))
    v = contourdtm.rasterize(tin.xy, tin.z, tin.triangles, spec, origin=tin.origin)[0, 0]
    assert 140 <= v <= 150
    assert abs(v - sz) / IV < 0.15  # measured 0.085


def test_hills_constant_branch_mode_keeps_invariants(hills_case):
    geoms, levels, frame, _, _ = hills_case
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=5.0, axis_heights_mode="constant")
    check_invariants(tin, geoms, levels, resolution=10.0)


def at_the_saddle(tin):
    """The TIN's value at (0, 0), as the gridding evaluates it (a one-cell grid centred there)."""
    spec = contourdtm.GridSpec(Affine(1e-3, 0, -5e-4, 0, -1e-3, 5e-4), (1, 1))
    return contourdtm.rasterize(tin.xy, tin.z, tin.triangles, spec, origin=tin.origin, breaks=tin.breaks)[0, 0]


@pytest.mark.parametrize("gap", [1e-9, 1e-6])
def test_contours_of_one_level_that_nearly_touch_leave_no_hole_and_keep_their_level(gap):
    """At a neck the axis gets a vertex at the level (no hole, no bump between the two lines). With
    the map-wide degeneracy tolerance of before, the needles of a 1e-9 m gap went and left a hole
    at the saddle (NaN there); at 1e-6 the saddle took 100.07, the axis' height either side."""
    geoms, levels = saddle_lines(gap)
    frame = (-500.0, -500.0, 500.0, 500.0)
    tin = contourdtm.build_tin(geoms, levels, frame=frame)
    assert tin.stats["n_necks"] >= 1
    v = at_the_saddle(tin)
    assert abs(v - 100.0) <= 1e-6 * IV  # measured: 0 (1e-9), 0 (1e-6)
    a2 = signed_area2(tin)
    assert (a2 > 0).all()
    x0, y0, x1, y1 = tin.faces.frame
    assert a2.sum() / 2 == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-9)
    check_invariants(tin, geoms, levels, resolution=8.0)


def test_contours_of_one_level_that_touch_at_the_saddle_are_moved_apart_and_keep_their_level():
    """Two lines of one level that touch at a vertex (the saddle's X drawn as two lines) were refused
    ("contours touch"); build moves the two vertices apart by 1e-4 of a segment, says so, and the
    saddle keeps its level."""
    geoms, levels = saddle_lines(0.0)
    frame = (-500.0, -500.0, 500.0, 500.0)
    cs = contourdtm.pipeline.prepare_contours(contourdtm.contours.from_lines(geoms, levels), frame, snap_tolerance=8.0)
    assert cs.repairs == {"vertices where contours of one level touched moved apart": 2}
    tin = contourdtm.build_tin(cs, frame=frame)
    v = at_the_saddle(tin)
    assert abs(v - 100.0) <= 1e-6 * IV  # measured: 0
    grid = contourdtm.build(geoms, levels, resolution=8.0, bounds=frame)
    assert np.isfinite(grid.values).all()
    assert abs(grid.values[62, 62] - 100.0) <= 1e-3 * IV  # the cell centred on the saddle; measured 1.5e-6
    check_invariants(tin, cs.geometries(), cs.levels, resolution=8.0)


# --------------------------------------------------------------- TIN structure

def test_triangles_tile_the_box_counter_clockwise(cone_case):
    _, _, tin, _ = cone_case
    a2 = signed_area2(tin)
    assert (a2 > 0).all()
    x0, y0, x1, y1 = tin.faces.frame  # the box beyond the frame closes the TIN
    assert a2.sum() / 2 == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-9)
    # no triangle twice
    assert len(np.unique(np.sort(tin.triangles, axis=1), axis=0)) == len(tin.triangles)


def test_every_triangle_has_an_axis_vertex(cone_case):
    geoms, levels, _, _ = cone_case
    # the paper's triangulation, before any smoothing breaks its triangles
    tin = contourdtm.build_tin(geoms, levels, frame=(0, 0, L, L), spacing=5.0, surface="linear")
    k = tin.vertex_kind[tin.triangles]
    assert ((k == AXIS_VERTEX).sum(axis=1) >= 1).all()
    assert set(np.unique(tin.vertex_kind).tolist()) == {CONTOUR_VERTEX, FRAME_VERTEX, AXIS_VERTEX}
    assert (tin.vertex_line[tin.vertex_kind != CONTOUR_VERTEX] == -1).all()
    np.testing.assert_array_equal(tin.xy[tin.vertex_kind == AXIS_VERTEX][:5],
                                  tin.xy[len(tin.xy) - tin.stats["n_axis_vertices"]:][:5])


def test_frame_helpers_and_stats(plane_case):
    _, geoms, levels, frame, tin = plane_case
    assert tin.frame == (0.0, 0.0, 1000.0, 1000.0)  # local; origin (0, 0) here
    inf = tin.triangles_in_frame()
    p = tin.xy[inf]
    assert len(inf) < len(tin.triangles)
    assert ((p[:, :, 0].max(axis=1) > 0) & (p[:, :, 0].min(axis=1) < 1000)).all()
    assert tin.in_frame(np.array([[0.0, 0.0], [500.0, 500.0], [-1.0, 5.0]])).tolist() == [True, True, False]
    st_ = tin.stats
    assert st_["interval"] == IV and st_["spacing"] == 5.0
    assert st_["n_input_vertices"] == tin.n_input and st_["n_triangles"] == 4 * len(tin.triangles)
    assert st_["n_triangles"] == len(split_four(tin).triangles)  # the smooth TIN's, made
    assert set(st_["timings"]) == {"contours", "faces", "axis", "heights", "triangulation", "smoothing"}


def test_stage_progress_callback():
    seen = []
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (10, 7)])]
    contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=1.0, progress=seen.append)
    assert seen == ["contours", "faces", "axis", "heights", "triangulation", "smoothing"]
    seen.clear()
    contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=1.0, progress=seen.append,
                         surface="linear")
    assert seen == ["contours", "faces", "axis", "heights", "triangulation"]


def test_empty_frame_is_refused():
    geoms = [shapely.LineString([(0, 3), (10, 3)])]
    with pytest.raises(ValueError, match="empty map frame"):
        contourdtm.build_tin(geoms, [1.0], frame=(0, 0, 0, 10))


def test_naive_delaunay_breaks_the_invariants(plane_case):
    """The check is not vacuous: a plain Delaunay triangulation of the contour
    vertices (Fig. 1 and 2 of the paper) has flat triangles on one contour."""
    _, geoms, levels, frame, tin = plane_case
    n = tin.n_input
    xy = tin.xy[:n]
    tri = Delaunay(xy).simplices
    naive = dataclasses.replace(tin, triangles=tri, breaks=None)
    with pytest.raises(AssertionError, match="three vertices on one contour|cross"):
        check_invariants(naive, geoms, levels, resolution=20.0)


def test_crossing_edges_are_detected(plane_case):
    _, geoms, levels, frame, tin = plane_case
    # join the middle vertices of the two lowest contours across the contour between (parallel lines:
    # the edge crosses it), with the axis vertex nearest the first as the third
    cs = contourdtm.from_lines(geoms, levels)
    a, c = [(cs.offsets[i] + cs.offsets[i + 1]) // 2 for i in (0, 2)]
    axv = np.flatnonzero(tin.vertex_kind == AXIS_VERTEX)
    ax = axv[np.argmin(np.hypot(*(tin.xy[axv] - tin.xy[a]).T))]
    bad = dataclasses.replace(tin, triangles=np.vstack([tin.triangles, [[a, c, ax]]]), breaks=None)
    with pytest.raises(AssertionError, match="cross a contour"):
        check_invariants(bad, geoms, levels, resolution=50.0)


# --------------------------------------------------------- random surfaces

gaussian = st.tuples(st.floats(-80, 80), st.floats(0, L), st.floats(0, L), st.floats(80, 300))


def drop_repeated_points(line):
    """Consecutive repeated points of a contourpy line (where it runs through a
    grid node). Removed so that the property test is about the invariants, not
    about the from_lines ring repair (test_contours has that)."""
    c = np.asarray(line.coords)
    keep = np.r_[True, (np.diff(c, axis=0) != 0).any(axis=1)]
    return shapely.LineString(c[keep])


@pytest.mark.slow
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tilt=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)),
       bumps=st.lists(gaussian, min_size=2, max_size=4), n_intervals=st.integers(3, 8))
def test_random_smooth_surfaces_keep_the_invariants(tilt, bumps, n_intervals):
    def f(X, Y):
        z = 100.0 + tilt[0] * X + tilt[1] * Y
        for a, cx, cy, s in bumps:
            z = z + a * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * s * s))
        return z
    n = 30
    x = np.linspace(0, L, n + 1)
    Z = f(*np.meshgrid(x, x))
    assume(np.ptp(Z) > 1.0)
    interval = np.ptp(Z) / n_intervals
    geoms, levels, frame = contour_surface(f, n, L, interval)
    assume(len(np.unique(levels)) >= 2)
    geoms = [drop_repeated_points(g) for g in geoms]
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=10.0)
    check_invariants(tin, geoms, levels, resolution=20.0)


def test_grid_defaults_to_the_map_frame():
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (10, 7)])]
    tin = contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=0.5)
    assert tin.bounds == (0.0, 0.0, 10.0, 10.0)
    g = tin.grid(resolution=0.5)
    assert g.spec.shape == (20, 20) and g.spec.bounds == (0.0, 0.0, 10.0, 10.0)
    assert np.isfinite(g.values).all()


@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 5, 10**6, 2**40, 2**62]), st.integers(0, 3000))
@settings(max_examples=40, deadline=None)
def test_coinciding_rows_are_those_np_unique_finds(seed, span, n):
    """Each row's least equal row, against np.unique's first index of its group (duplicates, negative
    keys, keys of 62 bits)."""
    from contourdtm.tin import _coinciding

    rng = np.random.default_rng(seed)
    q = rng.integers(-span, span, (n, 2), endpoint=True)
    dup = rng.random(n) < 0.3
    q[dup] = q[rng.integers(0, max(n, 1), n)[dup]]  # rows given again (of earlier or later rows)
    _, first, inv = np.unique(q, axis=0, return_index=True, return_inverse=True)
    assert np.array_equal(_coinciding(q), first[inv.ravel()])
