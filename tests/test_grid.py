"""grid.py: the numba rasterizer (planar values at cell centres) and the grid
specification helpers."""
import numba
import numpy as np
import pytest
import shapely
from affine import Affine

import contourdtm
from contourdtm.grid import Grid, GridSpec, grid_tin, rasterize, spec_from_bounds


def plane(x, y):
    return 1.0 + 0.1 * x + 0.2 * y


TRI_XY = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])


def centres(spec):
    xs, ys = spec.centres()
    return np.meshgrid(xs, ys)


@pytest.mark.parametrize("north_up", [True, False])
def test_single_triangle(north_up):
    t = Affine(1, 0, 0, 0, -1, 10) if north_up else Affine(1, 0, 0, 0, 1, 0)
    spec = GridSpec(t, (10, 10))
    v = rasterize(TRI_XY, plane(*TRI_XY.T), [[0, 1, 2]], spec)
    X, Y = centres(spec)
    inside = X + Y <= 10 + 1e-12  # the hypotenuse counts
    assert inside.sum() == 55
    np.testing.assert_allclose(v[inside], plane(X, Y)[inside], rtol=0, atol=1e-12)
    assert np.isnan(v[~inside]).all()


def test_vertex_order_does_not_matter():
    spec = GridSpec(Affine(1, 0, 0, 0, -1, 10), (10, 10))
    a = rasterize(TRI_XY, plane(*TRI_XY.T), [[0, 1, 2]], spec)
    b = rasterize(TRI_XY, plane(*TRI_XY.T), [[0, 2, 1]], spec)  # clockwise
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_two_triangle_square_is_covered_exactly():
    xy = np.array([[0.0, 0.0], [8.0, 0.0], [8.0, 8.0], [0.0, 8.0]])
    tri = [[0, 1, 2], [0, 2, 3]]
    spec = GridSpec(Affine(0.5, 0, 0, 0, -0.5, 8), (16, 16))  # the diagonal runs through cell centres
    v = rasterize(xy, plane(*xy.T), tri, spec)
    X, Y = centres(spec)
    assert np.isfinite(v).all()
    np.testing.assert_allclose(v, plane(X, Y), rtol=0, atol=1e-12)
    # a larger grid around it: NaN outside the square
    spec = GridSpec(Affine(0.5, 0, -2, 0, -0.5, 10), (24, 24))
    v = rasterize(xy, plane(*xy.T), tri, spec)
    X, Y = centres(spec)
    inside = (X > 0) & (X < 8) & (Y > 0) & (Y < 8)
    np.testing.assert_allclose(v[inside], plane(X, Y)[inside], rtol=0, atol=1e-12)
    assert np.isnan(v[~inside]).all()


def test_a_crease_gives_the_same_value_from_both_sides():
    # not one plane: a ridge along the diagonal, whose cells lie on the edge
    xy = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    z = np.array([5.0, 0.0, 5.0, 0.0])
    spec = GridSpec(Affine(1, 0, 0, 0, -1, 4), (4, 4))
    v = rasterize(xy, z, [[0, 1, 2], [0, 2, 3]], spec)
    np.testing.assert_allclose(np.diag(v[::-1]), 5.0)  # on the ridge
    np.testing.assert_allclose(v[0, 0], 1.25)  # x=0.5, y=3.5: z = 5 - 5 (y - x) / 4
    np.testing.assert_allclose(v, v.T[::-1, ::-1])  # symmetric about the ridge


def test_origin_and_out():
    spec = GridSpec(Affine(1, 0, 1000, 0, -1, 2010), (10, 10))
    out = np.full(spec.shape, -1.0)
    v = rasterize(TRI_XY, plane(*TRI_XY.T), [[0, 1, 2]], spec, origin=(1000.0, 2000.0), out=out)
    assert v is out
    X, Y = centres(spec)
    inside = (X - 1000) + (Y - 2000) <= 10 + 1e-9
    np.testing.assert_allclose(v[inside], plane(X - 1000, Y - 2000)[inside], atol=1e-12)
    assert (v[~inside] == -1).all()  # cells no triangle reaches are left alone


def test_no_triangles():
    spec = GridSpec(Affine(1, 0, 0, 0, -1, 3), (3, 3))
    assert np.isnan(rasterize(TRI_XY, np.zeros(3), np.zeros((0, 3), int), spec)).all()


def test_many_triangles_do_not_depend_on_threads():
    rng = np.random.default_rng(1)
    from scipy.spatial import Delaunay
    xy = rng.uniform(0, 100, (400, 2))
    tri = Delaunay(xy).simplices
    z = rng.normal(size=len(xy))
    spec = GridSpec(Affine(0.37, 0, 0, 0, -0.37, 100), (271, 271))  # several strips of rows
    n = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = rasterize(xy, z, tri, spec)
    finally:
        numba.set_num_threads(n)
    many = rasterize(xy, z, tri, spec)
    np.testing.assert_array_equal(one, many)
    # every cell in the hull got the plane of its triangle
    X, Y = centres(spec)
    d = Delaunay(xy)
    s = d.find_simplex(np.column_stack([X.ravel(), Y.ravel()]))
    ok = s >= 0
    b = d.transform[s[ok], :2] @ (np.column_stack([X.ravel(), Y.ravel()])[ok] - d.transform[s[ok], 2])[:, :, None]
    bary = np.column_stack([b[:, :, 0], 1 - b[:, :, 0].sum(axis=1)])
    expect = (bary * z[d.simplices[s[ok]]]).sum(axis=1)
    np.testing.assert_allclose(many.ravel()[ok], expect, atol=1e-9)


# ---------------------------------------------------------- grid specification

@pytest.mark.parametrize("bounds, res, origin, shape", [
    ((3, 7, 27, 31), 10, (0, 40), (4, 3)),
    ((0, 0, 30, 40), 10, (0, 40), (4, 3)),  # already on the lattice: unchanged
    ((-3, -7, -2.5, -6.9), 1, (-3, -6), (1, 1)),
    ((500001.2, 5000002.7, 500049.9, 5000098.1), 5, (500000, 5000100), (20, 10)),
])
def test_spec_from_bounds_snaps_outward(bounds, res, origin, shape):
    s = spec_from_bounds(bounds, res, crs="EPSG:32632")
    t = s.transform
    assert (t.a, t.b, t.d, t.e) == (res, 0, 0, -res)
    assert (t.c, t.f) == origin
    assert s.shape == shape
    assert s.crs == "EPSG:32632"
    x0, y0, x1, y1 = s.bounds
    assert x0 <= bounds[0] and y0 <= bounds[1] and x1 >= bounds[2] and y1 >= bounds[3]
    for v in s.bounds:
        assert v / res == pytest.approx(round(v / res))
    assert s.resolution == (res, res)


def test_spec_from_bounds_refuses_bad_resolution():
    with pytest.raises(ValueError):
        spec_from_bounds((0, 0, 1, 1), 0)
    with pytest.raises(ValueError):
        spec_from_bounds((0, 0, 1, 1), -1)


def test_gridspec_validation_and_centres():
    with pytest.raises(ValueError, match="rotated"):
        GridSpec(Affine(1, 0.1, 0, 0, -1, 0), (2, 2))
    with pytest.raises(ValueError):
        GridSpec(Affine(-1, 0, 0, 0, -1, 0), (2, 2))
    with pytest.raises(ValueError):
        GridSpec(Affine(1, 0, 0, 0, 0, 0), (2, 2))
    with pytest.raises(ValueError, match="shape"):
        GridSpec(Affine(1, 0, 0, 0, -1, 0), (0, 2))
    s = GridSpec(Affine(2, 0, 10, 0, -3, 30), (2, 3))
    xs, ys = s.centres()
    np.testing.assert_array_equal(xs, [11, 13, 15])
    np.testing.assert_array_equal(ys, [28.5, 25.5])
    assert s.bounds == (10, 24, 16, 30)


def test_grid_tin_ways_to_give_the_grid():
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (10, 7)])]
    tin = contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=0.5)
    spec = spec_from_bounds((0, 0, 10, 10), 0.5)
    a = grid_tin(tin, like=spec)
    b = grid_tin(tin, transform=spec.transform, shape=spec.shape)
    c = grid_tin(tin, resolution=0.5, bounds=(0, 0, 10, 10))
    d = tin.grid(spec)
    assert isinstance(a, Grid) and a.transform == spec.transform and a.crs is None
    for g in (b, c, d):
        np.testing.assert_array_equal(g.values, a.values)
    X, Y = centres(spec)
    band = (Y > 3) & (Y < 7)
    np.testing.assert_allclose(a.values[band], 1 + (Y[band] - 3) / 4, atol=1e-12)
    assert np.isfinite(a.values).all()
    with pytest.raises(ValueError):
        grid_tin(tin)
