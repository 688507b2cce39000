"""The optional smoothing (section "The Grid from Triangles"): triangles broken
at their half heights, breaks on a monotone cubic along the lines of maximum
gradient; exact through the contours, no new extrema, more accurate on curved
surfaces, unchanged on planes."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import contourdtm
from contourdtm.grid import grid_tin
from contourdtm.raster.sample import footprint_range
from contourdtm.smooth import (_edges, _edges_kernel, _index_type, _triangle_in_direction, break_at_half_heights,
                               half_height_breaks, split_four)
from contourdtm.tin import BREAK_VERTEX, CONTOUR_VERTEX, FRAME_VERTEX

from conftest import check_invariants, contour_surface, tin_edges

L = 1000.0


def build(f, n=100, interval=10.0, surface="linear"):
    geoms, levels, frame = contour_surface(f, n, L, interval)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=L / n, surface=surface)
    return geoms, levels, tin


def gauss(X, Y):
    return 150 * np.exp(-((X - 500) ** 2 + (Y - 480) ** 2) / (2 * 250 ** 2))


def bowl(X, Y):
    return ((X - 510) ** 2 + (Y - 490) ** 2) / 2000


def rmse(tin, f, levels, res=10.0):
    g = tin.grid(resolution=res, bounds=(0, 0, L, L))
    xs, ys = g.spec.centres()
    X, Y = np.meshgrid(xs, ys)
    Z = f(X, Y)
    inner = (Z > levels.min()) & (Z < levels.max())  # between the contours (not the tops' extrapolation)
    return float(np.sqrt(np.mean((g.values - Z)[inner] ** 2)))


def test_triangle_in_direction_fan():
    # a vertex with a full fan of 6 triangles, and one on the boundary
    t = np.linspace(0, 2 * np.pi, 7)[:-1]
    xy = np.vstack([[0, 0], np.column_stack([np.cos(t), np.sin(t)])])
    tri = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    ang = np.array([0.1, 1.2, 2.2, 3.3, 4.3, 5.5, 0.0])
    got = _triangle_in_direction(xy, tri, np.zeros(len(ang), np.int64), np.column_stack([np.cos(ang), np.sin(ang)]))
    np.testing.assert_array_equal(got[:6], (ang[:6] // (np.pi / 3)).astype(int))
    assert got[6] in (0, 5)  # along an edge: either triangle (they agree along it)
    # vertex 1 is on the boundary: outward there is no triangle
    out = _triangle_in_direction(xy, tri, np.array([1]), np.array([[1.0, 0.0]]))
    assert out[0] == -1


@pytest.fixture(scope="module")
def hill():
    geoms, levels, tin = build(gauss)
    return geoms, levels, tin, break_at_half_heights(tin)


def test_breaks_keep_contours_and_old_vertices(hill):
    geoms, levels, tin, sm = hill
    n = len(tin.xy)
    assert len(sm.triangles) == 4 * len(tin.triangles)
    assert sm.stats["n_breaks"] == len(sm.xy) - n == len(tin_edges(tin))
    np.testing.assert_array_equal(sm.xy[:n], tin.xy)
    np.testing.assert_array_equal(sm.z[:n], tin.z)
    # a contour segment's break is a contour vertex at the contour's level, exactly
    new = np.arange(n, len(sm.xy))
    on = new[sm.vertex_kind[new] == CONTOUR_VERTEX]
    assert len(on) > 100
    lv = contourdtm.from_lines(geoms, levels).levels
    np.testing.assert_array_equal(sm.z[on], lv[sm.vertex_line[on]])
    assert set(np.unique(sm.vertex_kind[new])) <= {CONTOUR_VERTEX, BREAK_VERTEX, FRAME_VERTEX}
    check_invariants(sm, geoms, levels)


def test_edges_are_the_same_in_either_index_type(hill):
    """The edges as int32 (every index fits) and as int64 (the type of a TIN of 2^31 sides or more) are
    the same edges, in the same order."""
    tin = hill[2]
    tri, n = np.ascontiguousarray(tin.triangles, np.int64), len(tin.xy)
    narrow, wide = _edges(tri, n), _edges_kernel(tri, n, np.empty(0, np.int64))
    assert [a.dtype for a in narrow] == [np.int32] * 3 and [a.dtype for a in wide] == [np.int64] * 3
    assert all(np.array_equal(a, b) for a, b in zip(narrow, wide))
    assert np.array_equal(np.c_[narrow[0], narrow[1]], tin_edges(tin))
    assert _index_type(2 ** 31 - 1, 2 ** 30 // 3) is np.int32
    assert _index_type(2 ** 31, 10) is np.int64 and _index_type(10, 2 ** 31 // 3 + 1) is np.int64


@pytest.mark.parametrize("seed", [0, 1])
def test_breaks_do_not_depend_on_the_order_of_the_triangles(hill, seed):
    """The same TIN, its triangles shuffled and their corners rotated, has the same break on every edge
    but for rounding (also where the ray beyond an end runs along a side between a triangle inside the
    frame and one reaching beyond it)."""
    import dataclasses

    _, _, tin, _ = hill
    rng = np.random.default_rng(seed)
    tri = tin.triangles[rng.permutation(len(tin.triangles))]
    tri = np.take_along_axis(tri, (np.arange(3) + rng.integers(0, 3, len(tri))[:, None]) % 3, axis=1)
    other = dataclasses.replace(tin, triangles=tri)

    def by_edge(t):
        b = half_height_breaks(t).breaks
        side = np.stack([t.triangles, np.roll(t.triangles, -1, axis=1)], axis=2).reshape(-1, 2)
        return dict(zip(map(tuple, np.sort(side, axis=1).tolist()), b.ravel().tolist()))

    a, b = by_edge(tin), by_edge(other)
    assert a.keys() == b.keys()
    np.testing.assert_allclose([b[k] for k in a], list(a.values()), rtol=1e-13, atol=0)


def test_a_ray_along_a_side_takes_the_triangle_inside_the_frame(hill):
    """Beyond b, edge a-b's ray runs along side b-c, between a triangle inside the frame (b, c, d) and
    one reaching beyond it (b, e, c): the one inside gives the slope, in either order of the two."""
    import dataclasses

    _, _, tin, _ = hill
    xy = np.array([[-2.0, 1], [0, 1], [2, 1], [0, 3], [1, -1]])  # a, b, c, d, e (e beyond y = 0)
    z = np.array([0.0, 1, 3, 3, -5])
    t0, t1, t2, t3 = [0, 1, 3], [1, 2, 3], [1, 4, 2], [0, 4, 1]
    got = []
    for tri in ([t0, t1, t2, t3], [t0, t2, t1, t3]):
        small = dataclasses.replace(tin, xy=xy, z=z, triangles=np.array(tri), breaks=None, frame=(-10, 0, 10, 10),
                                    vertex_kind=np.zeros(5, np.int8), vertex_line=np.zeros(5, np.int64))
        got.append(half_height_breaks(small).breaks[0, 0])  # side a-b of the first triangle
    # PCHIP at b: the harmonic mean of 0.5 (a-b) and 1 (along b-c, in both triangles on it); at a the edge's
    # own slope (nothing beyond a): break = 0.5 + 2 * (0.5 - 2 / 3) / 8
    assert got[0] == got[1]
    assert got[0] == pytest.approx(0.5 + 2 * (0.5 - 2 / 3) / 8, abs=1e-12)


def test_breaks_lie_between_their_ends_no_new_extrema(hill):
    _, _, tin, sm = hill
    n = len(tin.xy)
    e = tin_edges(tin)
    za, zb = tin.z[e[:, 0]], tin.z[e[:, 1]]
    # break of edge (a, b) is the vertex at its midpoint
    mid = 0.5 * (tin.xy[e[:, 0]] + tin.xy[e[:, 1]])
    order = np.lexsort(sm.xy[n:].T[::-1])
    k = np.lexsort(mid.T[::-1])
    zm = np.empty(len(e))
    zm[k] = sm.z[n:][order]
    lo, hi = np.minimum(za, zb), np.maximum(za, zb)
    level = za == zb
    np.testing.assert_array_equal(zm[level], za[level])
    d = hi - lo
    assert ((zm[~level] >= lo[~level] + 0.25 * d[~level] - 1e-9) &
            (zm[~level] <= hi[~level] - 0.25 * d[~level] + 1e-9)).all()
    # so the local extrema of the broken TIN are vertices of the planar one
    assert set(_extrema(sm)) <= set(_extrema(tin))


def _extrema(tin):
    """Vertices strictly above or below all their neighbours."""
    e = tin_edges(tin)
    nv = len(tin.xy)
    hi = np.full(nv, -np.inf)
    lo = np.full(nv, np.inf)
    for a, b in ((e[:, 0], e[:, 1]), (e[:, 1], e[:, 0])):
        np.maximum.at(hi, a, tin.z[b])
        np.minimum.at(lo, a, tin.z[b])
    return np.flatnonzero((tin.z > hi) | (tin.z < lo))


def test_plane_is_unchanged():
    # where the planar TIN is the plane (an edge whose ends and their neighbours
    # lie on it), the breaks lie on it too: a straight profile has no curvature
    def plane(X, Y):
        return 0.08 * X + 0.03 * Y
    geoms, levels, tin = build(plane)
    sm = break_at_half_heights(tin)
    n = len(tin.xy)
    e = tin_edges(tin)
    exact = np.abs(tin.z - plane(*(tin.xy + tin.origin).T)) < 1e-9
    clean = exact.copy()
    for a, b in ((e[:, 0], e[:, 1]), (e[:, 1], e[:, 0])):
        np.logical_and.at(clean, a, exact[b])
    mid = 0.5 * tin.xy[e].sum(axis=1)
    k = np.lexsort(mid.T[::-1])
    order = np.lexsort(sm.xy[n:].T[::-1])
    zm = np.empty(len(e))
    zm[k] = sm.z[n:][order]
    sel = clean[e[:, 0]] & clean[e[:, 1]]
    assert sel.mean() > 0.5
    np.testing.assert_allclose(zm[sel], plane(*(0.5 * (tin.xy[e[sel, 0]] + tin.xy[e[sel, 1]]) + tin.origin).T),
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize("f", [gauss, bowl], ids=["gaussian-hill", "bowl"])
def test_smooth_is_more_accurate_on_curved_surfaces(f):
    geoms, levels, tin = build(f)
    lin = rmse(tin, f, levels)
    smo = rmse(break_at_half_heights(tin), f, levels)
    assert smo < 0.95 * lin, (lin, smo)


def test_build_tin_surface_option():
    geoms, levels, frame = contour_surface(gauss, 40, L, 20.0)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, surface="smooth")
    lin = contourdtm.build_tin(geoms, levels, frame=frame, surface="linear")
    assert tin.breaks.shape == lin.triangles.shape and lin.breaks is None and "smoothing" in tin.stats["timings"]
    np.testing.assert_array_equal(tin.triangles, lin.triangles)
    assert (split_four(tin).vertex_kind == BREAK_VERTEX).any()
    with pytest.raises(ValueError, match="surface"):
        contourdtm.build_tin(geoms, levels, frame=frame, surface="cubic")


def test_breaks_grid_as_the_four_triangles_made(hill):
    """The gridding evaluates each triangle with breaks as its four, in place: the same values as the
    four triangles made (split_four), but for rounding (a point's coordinates in the one of the four
    that holds it are found from those in the triangle); the same range over each cell, but for
    rounding (the middle triangle's sides are visited once, as the corner triangles' sides, in the
    other direction, and the cells' corners as the values at centres)."""
    geoms, levels, tin, sm = hill
    lazy = half_height_breaks(tin)
    assert lazy.breaks.shape == (len(tin.triangles), 3) and len(sm.triangles) == 4 * len(tin.triangles)
    np.testing.assert_array_equal(split_four(lazy).triangles, sm.triangles)
    np.testing.assert_array_equal(split_four(lazy).z, sm.z)
    spec = contourdtm.spec_from_bounds((0, 0, L, L), 3.7)
    a = contourdtm.rasterize(lazy.xy, lazy.z, lazy.triangles, spec, breaks=lazy.breaks)
    b = contourdtm.rasterize(sm.xy, sm.z, sm.triangles, spec)
    assert np.isfinite(a).all()
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert not np.allclose(a, contourdtm.rasterize(tin.xy, tin.z, tin.triangles, spec), rtol=0, atol=1e-3)
    t = spec.transform
    ra = footprint_range(lazy.xy, lazy.z, lazy.triangles, t.c, t.a, t.f, t.e, *spec.shape, breaks=lazy.breaks)
    rb = footprint_range(sm.xy, sm.z, sm.triangles, t.c, t.a, t.f, t.e, *spec.shape)
    for k in (0, 1):
        np.testing.assert_array_equal(np.isfinite(ra[k]), np.isfinite(rb[k]))
        np.testing.assert_allclose(ra[k], rb[k], rtol=0, atol=1e-9)
    np.testing.assert_allclose(grid_tin(lazy, like=spec).values, grid_tin(sm, like=spec).values, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="one row of three per triangle"):
        contourdtm.rasterize(lazy.xy, lazy.z, lazy.triangles, spec, breaks=lazy.breaks[:-1])


@pytest.mark.slow
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 31 - 1))
def test_random_surfaces_keep_the_invariants(seed):
    rng = np.random.default_rng(seed)
    c = rng.uniform(150, 850, (4, 2))
    s = rng.uniform(80, 250, 4)
    a = rng.uniform(-60, 100, 4)

    def f(X, Y):
        return sum(a[i] * np.exp(-((X - c[i, 0]) ** 2 + (Y - c[i, 1]) ** 2) / (2 * s[i] ** 2)) for i in range(4))
    geoms, levels, frame = contour_surface(f, 60, L, 10.0)
    if len(geoms) == 0:
        return
    lin = contourdtm.build_tin(geoms, levels, frame=frame, surface="linear")
    sm = break_at_half_heights(lin)
    check_invariants(sm, geoms, levels)
    assert set(_extrema(sm)) <= set(_extrema(lin))
