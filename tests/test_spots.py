"""spots.py and the pipeline with spot heights: every spot height kept is a TIN
vertex with its value, the axis of its face runs between it and the contours,
and spot heights that contradict their face are reported and skipped."""
import logging

import numpy as np
import pytest
import shapely
from conftest import check_invariants, contour_surface, ring

import contourdtm
from contourdtm import InputError
from contourdtm.axis import DEPRESSION, HAIR, TOP
from contourdtm.spots import SpotHeights, from_points
from contourdtm.tin import SPOT_VERTEX

L, IV = 1000.0, 10.0
FRAME = (0.0, 0.0, L, L)


def hill(sign=1.0, cx=500.0, cy=500.0, h=95.0, s=260.0):
    return lambda X, Y: sign * h * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * s * s))


def build(geoms, levels, spots=None, **kw):
    kw.setdefault("spacing", 10.0)
    return contourdtm.build_tin(geoms, levels, frame=FRAME, spots=spots, **kw)


def spot_vertices(tin):
    k = tin.vertex_kind == SPOT_VERTEX
    return tin.xy[k] + tin.origin, tin.z[k]


def inside_top(geoms, levels, X, Y, level):
    """Cells inside the closed contour(s) of ``level``."""
    m = np.zeros(X.shape, bool)
    for g, lv in zip(geoms, levels):
        if lv == level and g.is_closed:
            m |= shapely.contains_xy(shapely.Polygon(g), X, Y)
    return m


@pytest.mark.slow
@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["summit", "pit"])
def test_top_with_spot_height_is_exact_and_more_accurate(sign):
    f = hill(sign)
    geoms, levels, _ = contour_surface(f, 200, L, IV)
    peak = sign * 95.0  # the surface's extreme, at the centre
    spot = from_points(np.array([[500.0, 500.0]]), np.array([peak]))
    tin = build(geoms, levels, spot)
    tin0 = build(geoms, levels)
    xy, z = spot_vertices(tin)
    np.testing.assert_array_equal(xy, [[500.0, 500.0]])
    np.testing.assert_array_equal(z, [peak])
    assert tin.stats["spots"] == dict(n_input=1, n_kept=1, skipped=[])
    # the summit's axis runs between the contour and the spot height
    top_level = levels.max() if sign > 0 else levels.min()
    ftop = tin.faces.point_face()[tin.vertex_kind[:len(tin.faces.points)] == SPOT_VERTEX][0]
    sel = (tin.axis.face == ftop) & (tin.axis_kind != HAIR)
    assert (tin.axis_kind[sel] == (TOP if sign > 0 else DEPRESSION)).all()
    zs = tin.axis_z[sel]
    lo, hi = sorted([top_level, peak])
    assert (zs > lo).all() and (zs < hi).all()
    # the grid: exact at the spot's cell, and closer to the surface in the top
    g = tin.grid(resolution=10.0, bounds=FRAME)
    g0 = tin0.grid(resolution=10.0, bounds=FRAME)
    col, row = ~g.spec.transform @ (500.0, 500.0)
    r, c = int(np.floor(row)), int(np.floor(col))
    assert abs(g.values[r, c] - peak) <= 1e-6
    X, Y = np.meshgrid(*g.spec.centres())
    m = inside_top(geoms, levels, X, Y, top_level)
    truth = f(X, Y)
    err, err0 = np.abs(g.values - truth)[m], np.abs(g0.values - truth)[m]
    # without it the summit is extrapolated (3.3 m off here); with it the
    # error left is the cone's against the Gaussian's round top (1.2 m). The
    # pit, whose band's slope would cross the next level, takes its expected
    # floor without it (heights.expected_relief), nearer the round pit on the
    # whole than the cone to the spot height; the spot takes the largest error down
    if sign > 0:
        assert err.max() < 0.5 * err0.max()
        assert np.sqrt((err ** 2).mean()) <= np.sqrt((err0 ** 2).mean())
    else:  # (1.22 against 1.45 m; the RMSE 0.79 against 0.50)
        assert err.max() < err0.max()
    check_invariants(tin, geoms, levels, grid=g)


def test_without_spot_heights_the_summit_stays_below_the_next_level():
    geoms, levels, _ = contour_surface(hill(), 200, L, IV)
    tin = build(geoms, levels)
    g = tin.grid(resolution=10.0, bounds=FRAME)
    X, Y = np.meshgrid(*g.spec.centres())
    top = levels.max()
    m = inside_top(geoms, levels, X, Y, top)
    assert (g.values[m] > top - 1e-9).all() and g.values[m].max() < top + IV


def test_spot_heights_off_cell_centres_hold_their_cells():
    geoms, levels, _ = contour_surface(hill(h=75.0), 200, L, IV)
    pts = np.array([[503.7, 498.2], [300.3, 420.9], [640.0, 610.0]])
    vals = hill(h=75.0)(pts[:, 0], pts[:, 1])
    tin = build(geoms, levels, from_points(pts, vals))
    xy, z = spot_vertices(tin)
    np.testing.assert_allclose(xy, pts, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(z, vals)
    g = tin.grid(resolution=7.0, bounds=FRAME)
    col, row = ~g.spec.transform @ (pts[:, 0], pts[:, 1])
    got = g.values[np.floor(row).astype(int), np.floor(col).astype(int)]
    np.testing.assert_allclose(got, vals, rtol=0, atol=1e-6)
    check_invariants(tin, geoms, levels, grid=g)


def test_a_spot_height_in_a_band_changes_the_surface_only_around_it():
    """A spot height between two contours is a vertex; the axis and the
    triangles change in its own neighbourhood only (its Voronoi cell, which
    reaches half way to the contours around it)."""
    geoms, levels, _ = contour_surface(hill(h=75.0, s=300.0), 200, L, IV)
    r55 = 300.0 * np.sqrt(2 * np.log(75 / 55))  # the surface is 55 there, mid-band
    p = np.array([[500.0 + r55, 500.0]])
    zp = np.array([57.0])  # in its band, 2 m off the surface
    tin = build(geoms, levels, from_points(p, zp))
    tin0 = build(geoms, levels)
    g = tin.grid(resolution=5.0, bounds=FRAME)
    g0 = tin0.grid(resolution=5.0, bounds=FRAME)
    X, Y = np.meshgrid(*g.spec.centres())
    d = np.hypot(X - p[0, 0], Y - p[0, 1])
    diff = np.abs(g.values - g0.values)
    width = 10.0 / (55.0 * r55 / 300 ** 2)  # band width there: interval / gradient
    assert diff[d < 5].max() > 1.0
    # beyond, only the iterative solution of the fit to the contours differs (rounding, 1e-9 m)
    assert diff[d > 2 * width].max() < 1e-6 * IV
    check_invariants(tin, geoms, levels, grid=g)


def test_lone_ring_takes_its_sign_from_a_spot_height(pkg_log):
    """A lone ring says neither top nor depression; a spot height inside does,
    and the outside becomes the other (no flat warning)."""
    r = ring(50, 50, 30, 80)
    spot = from_points(np.array([[50.0, 50.0]]), np.array([106.0]))
    tin = contourdtm.build_tin([r], [100.0], frame=(0, 0, 100, 100), spacing=1.0, interval=10.0, spots=spot)
    assert "left flat" not in pkg_log.text
    inner = tin.faces.point_face()[tin.faces.line == -2][0]
    sel = (tin.axis.face == inner) & (tin.axis_kind != HAIR)
    assert (tin.axis_kind[sel] == TOP).all()
    assert (tin.axis_z[sel] > 100).all() and (tin.axis_z[sel] < 106).all()
    out = (tin.axis.face != inner) & (tin.axis_kind != HAIR) & tin.in_frame(tin.axis.xy)
    assert (tin.axis_kind[out] == DEPRESSION).all()
    assert (tin.axis_z[out] < 100).all() and (tin.axis_z[out] > 90).all()
    g = check_invariants(tin, [r], [100.0], resolution=1.0)
    assert g.values.max() == pytest.approx(106.0, abs=1e-9)


def test_saddle_face_bounded_by_one_level_uses_its_spot_heights(pkg_log):
    """Two rings of one level in a map with no other contour: the face between
    them and the frame is bounded by that level only; spot heights say where
    it rises, and the two rings become depressions."""
    rings = [ring(30, 50, 12, 60), ring(70, 50, 12, 60)]
    spot = from_points(np.array([[50.0, 50.0], [50.0, 85.0]]), np.array([104.0, 107.0]))
    tin = contourdtm.build_tin(rings, [100.0, 100.0], frame=(0, 0, 100, 100), spacing=1.0, interval=10.0,
                               spots=spot)
    assert "left flat" not in pkg_log.text
    _, z = spot_vertices(tin)
    np.testing.assert_array_equal(z, [104.0, 107.0])
    for c in (30, 70):
        inside = (np.hypot(*(tin.axis.xy + tin.origin - [c, 50]).T) < 11) & (tin.axis_kind != HAIR)
        assert inside.any() and (tin.axis_kind[inside] == DEPRESSION).all()
        assert (tin.axis_z[inside] < 100).all() and (tin.axis_z[inside] > 90).all()
    check_invariants(tin, rings, [100.0, 100.0], resolution=1.0)


def test_contradicting_spot_height_is_skipped_with_a_warning_or_stops_strict(pkg_log):
    geoms, levels, _ = contour_surface(hill(), 120, L, IV)
    top = levels.max()
    pts = np.array([[500.0, 500.0], [200.0, 500.0], [500.0, 505.0]])
    vals = np.array([top - 3.0, 20.0, top + 4.0])  # below its top contour; far from its band; fine
    sp = SpotHeights(pts, vals, np.array([11, 12, 13]))
    tin = build(geoms, levels, sp)
    st = tin.stats["spots"]
    assert st["n_kept"] == 1
    assert [s["fid"] for s in st["skipped"]] == [11, 12]
    assert "contradicts its face" in st["skipped"][0]["reason"]
    assert f"not above its top contour {top:g}" in st["skipped"][0]["reason"]
    assert "outside the levels" in st["skipped"][1]["reason"]
    _, z = spot_vertices(tin)
    np.testing.assert_array_equal(z, [top + 4.0])
    warned = [r.getMessage() for r in pkg_log.records if r.levelno == logging.WARNING]
    assert any(m.startswith("2 spot heights skipped") and "feature 11" in m and "(500.000, 500.000)" in m
               for m in warned)
    with pytest.raises(InputError, match=r"spot height .* contradicts its face.*feature 11, at \(500.000, 500.000\)"):
        build(geoms, levels, sp, strict=True)


def test_spot_heights_outside_on_a_contour_or_doubled_are_reported():
    r = ring(50, 50, 30, 80)
    on = np.asarray(r.coords)[3]
    pts = np.array([[50.0, 50.0], [150.0, 50.0], on, [50.0, 50.0 + 1e-3]])
    sp = SpotHeights(pts, np.array([105.0, 105.0, 100.0, 105.0]), np.array([1, 2, 3, 4]))
    tin = contourdtm.build_tin([r], [100.0], frame=(0, 0, 100, 100), spacing=1.0, interval=10.0, spots=sp)
    st = tin.stats["spots"]
    assert st["n_input"] == 4 and st["n_kept"] == 1
    why = {s["fid"]: s["reason"] for s in st["skipped"]}
    assert why[2] == "outside the map frame"
    assert why[3].startswith("on the contour of level 100") and "agrees" in why[3]
    assert why[4].startswith("at the place of spot height 1")


def test_from_points_reads_z_and_refuses_missing_values():
    sp = from_points([shapely.Point(1, 2, 30), shapely.MultiPoint([(3, 4, 5), (6, 7, 8)])], fids=[7, 9])
    np.testing.assert_array_equal(sp.z, [30, 5, 8])
    np.testing.assert_array_equal(sp.fids, [7, 9, 9])
    with pytest.raises(InputError, match=r"no value, feature 1, at \(3.000, 4.000\)"):
        from_points(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([1.0, np.nan]))
    with pytest.raises(InputError, match="points are 2D"):
        from_points([shapely.Point(1, 2)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spot_heights_on_random_surfaces_keep_the_invariants(seed):
    """Spot heights sampled from a random surface at random places: every one
    not on a contour is a TIN vertex with its value, and the invariants hold."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(150, 850, (4, 2))
    a = rng.uniform(-60, 60, 4)
    s = rng.uniform(120, 250, 4)

    def f(X, Y):
        return 200 + sum(a[i] * np.exp(-((X - c[i, 0]) ** 2 + (Y - c[i, 1]) ** 2) / (2 * s[i] ** 2))
                         for i in range(4))

    geoms, levels, _ = contour_surface(f, 150, L, IV)
    pts = rng.uniform(20, 980, (25, 2))
    sp = from_points(pts, f(pts[:, 0], pts[:, 1]))
    tin = build(geoms, levels, sp)
    st = tin.stats["spots"]
    assert all(s["reason"].startswith("on the contour") for s in st["skipped"])
    xy, z = spot_vertices(tin)
    assert len(z) == st["n_kept"] == 25 - len(st["skipped"])
    np.testing.assert_array_equal(z, f(xy[:, 0], xy[:, 1]))
    check_invariants(tin, geoms, levels, resolution=10.0)
