"""The raster stage (contourdtm.raster: sampling, cell ranges, drainage; the contour fit is in
test_fit.py), the grid specification helpers (contourdtm.gridspec), and contourdtm.grid, the names
they had."""
import numba
import numpy as np
import pytest
import shapely
from affine import Affine

from hypothesis import given, settings, strategies as st

import contourdtm
import contourdtm.raster.sample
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


def test_many_triangles_do_not_depend_on_threads(monkeypatch):
    from contourdtm import _jit

    monkeypatch.setattr(_jit, "PARALLEL_WORK", 0)  # the parallel kernels, on this small input too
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


# ---------------------------------------------------------- drainage enforcement

def _reference_flood(key, seed, guide):
    """The plain priority flood the fast kernels must agree with (every cell through the heap, ordered
    by (filled level, cell index)): the filled surface, and each cell's parent, among its neighbours
    flooded before it the one with the lowest ``guide``, the first (row by row) on a tie; -1 for the
    outlets (the seeds, the border, the cells next to NaN)."""
    import heapq

    rows, cols = key.shape
    k, g = key.ravel(), guide.ravel()
    nbrs = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    state = np.where(np.isnan(k), 1, 0)
    filled, parent, outlet = k.copy(), np.full(k.size, -1), np.zeros(k.size, bool)
    heap = []
    for i in np.flatnonzero(state == 0):
        r, c = divmod(int(i), cols)
        border = r in (0, rows - 1) or c in (0, cols - 1)
        if seed.ravel()[i] or border or np.isnan(key[r - 1:r + 2, c - 1:c + 2]).any():
            outlet[i], state[i] = True, 1
            heapq.heappush(heap, (k[i], int(i)))
    while heap:
        _, i = heapq.heappop(heap)
        state[i] = 2
        r, c = divmod(i, cols)
        best, p = np.inf, -1
        for dr, dc in nbrs:
            if 0 <= r + dr < rows and 0 <= c + dc < cols:
                j = (r + dr) * cols + c + dc
                if state[j] == 2 and (p < 0 or g[j] < best):
                    best, p = g[j], j
                elif state[j] == 0:
                    state[j] = 1
                    filled[j] = max(k[j], filled[i])
                    heapq.heappush(heap, (filled[j], j))
        parent[i] = -1 if outlet[i] else p
    return filled.reshape(key.shape), parent


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), rows=st.integers(1, 14), cols=st.integers(1, 14),
       levels=st.integers(1, 6), nan=st.floats(0.0, 0.3), seeds=st.floats(0.0, 0.1))
def test_fill_and_flood_tree_match_the_plain_priority_flood(seed, rows, cols, levels, nan, seeds):
    """Random grids of a few levels (so flats and ties everywhere), with nodata and seed cells: the
    climb-then-flood fill gives the same filled surface, and the lazily found parents (the flats
    numbered as the flood takes them) the same tree, cell for cell."""
    from contourdtm.raster.drainage import _flood_tree, _parent, fill, outlets

    rng = np.random.default_rng(seed)
    key = rng.integers(0, levels, (rows, cols)).astype(float)
    key[rng.random(key.shape) < nan] = np.nan
    sd = rng.random(key.shape) < seeds
    guide = np.where(np.isnan(key), np.inf, rng.integers(0, 3, key.shape).astype(float))
    ref_filled, ref_parent = _reference_flood(key, sd, guide)
    outlet = outlets(np.isfinite(key), sd)
    filled = fill(key, outlet)
    np.testing.assert_array_equal(filled, ref_filled)
    tree = _flood_tree(filled, guide, outlet)
    for i in np.flatnonzero(np.isfinite(key)):
        assert _parent(tree, i) == ref_parent[i]


def test_fill_of_a_pit_behind_a_rim():
    """A bowl whose rim is lowest on one side: it fills to that side's level; the slope outside and the
    rim keep their values."""
    from contourdtm.raster.drainage import fill, outlets

    y, x = np.mgrid[0:21, 0:21]
    r = np.hypot(x - 10, y - 10)
    key = np.where(r < 6, r, 12 - r) + 0.05 * x  # the rim (r = 6) is lowest at x = 4
    filled = fill(key, outlets(np.ones(key.shape, bool), np.zeros(key.shape, bool)))
    ref, _ = _reference_flood(key, np.zeros(key.shape, bool), key)
    np.testing.assert_array_equal(filled, ref)
    inside = r < 3
    assert (filled[inside] > key[inside]).all()
    assert np.ptp(filled[inside]) == 0.0 and 5.2 < filled[10, 10] < 6.3  # the rim's lowest, about 6 + 0.05 * 4
    np.testing.assert_array_equal(filled[r > 6.5], key[r > 6.5])


def v_valley(side=1.0, down=0.2, ang=0.3, x0=30.0, interval=2.0, size=100.0):
    """Contours of z = down * y + side * |x - (x0 + ang * y)|: a V-shaped valley, skewed to the grid,
    whose floor is a crease; each contour is two straight arms meeting at the valley floor."""
    geoms, levels = [], []
    for k in range(1, 40):
        lev = k * interval
        yb, yt = -10.0, min(lev / down, size + 10.0)
        arm = [(x0 + ang * yb - (lev - down * yb) / side, yb), (x0 + ang * yt - (lev - down * yt) / side, yt)]
        other = [(x0 + ang * yt + (lev - down * yt) / side, yt), (x0 + ang * yb + (lev - down * yb) / side, yb)]
        lines = [arm + other] if lev / down <= size + 10.0 else [arm, other]
        for line in lines:
            for part in shapely.get_parts(shapely.clip_by_rect(shapely.LineString(line), 0, 0, size, size)):
                if not part.is_empty and part.length > 0:
                    geoms.append(part)
                    levels.append(lev)
    return geoms, np.array(levels), (0.0, 0.0, size, size)


def test_enforce_drainage_removes_sampling_pits_in_a_narrow_valley():
    """A valley narrower than a cell: its crease runs between the cell centres, which sample its side
    slopes, so the grid has closed depressions the TIN does not have. Drained, none is left outside the
    face below the lowest contour (the valley's outlet at the frame, a one-level face), the values stay
    between the levels of their faces, and only few cells change, by less than an interval."""
    from conftest import check_invariants, reconstruction_fill

    geoms, levels, frame = v_valley()
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=1.0)
    g = tin.grid(resolution=4.0, bounds=frame, fit_contours=False, drainage=False)
    v = g.values
    low = v < levels.min()  # the face below the lowest contour: a legitimate outlet
    assert ((reconstruction_fill(v, low) - v) > 1e-9).sum() >= 3
    d, st = contourdtm.grid.enforce_drainage(g, tin, report=True)
    w = d.values
    assert d.spec == g.spec and np.isfinite(w).all()
    assert not ((reconstruction_fill(w, low) - w) > 1e-9).any()
    assert st["residual_cells"] == 0 and st["depressions"] >= 1
    changed = w != v
    assert 0 < changed.sum() < 0.01 * v.size
    assert np.abs(w - v).max() < 2.0
    check_invariants(tin, geoms, levels, grid=d)
    # every value is one the TIN takes inside the cell
    t = g.spec.transform
    lo, hi = contourdtm.raster.sample.footprint_range(tin.xy, tin.z, tin.triangles, t.c - tin.origin[0], t.a,
                                                      t.f - tin.origin[1], t.e, *g.spec.shape)
    assert (w >= lo.reshape(w.shape) - 1e-9).all() and (w <= hi.reshape(w.shape) + 1e-9).all()
    # drained once is drained: a second pass changes nothing
    again = contourdtm.grid.enforce_drainage(d, tin)
    np.testing.assert_array_equal(again.values, w)


def test_enforce_drainage_keeps_a_real_depression():
    """Closed contours with the lower side inside (a hollow in a slope) are a depression of the TIN:
    it stays, as deep as before, and its cells keep their values."""
    from conftest import check_invariants, contour_surface, reconstruction_fill

    def f(x, y):
        return 0.1 * x + 0.05 * y - 12.0 * np.exp(-((x - 50.0) ** 2 + (y - 50.0) ** 2) / 200.0)

    geoms, levels, frame = contour_surface(f, 200, 100.0, 2.0)
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=1.0)
    assert (tin.axis_kind == contourdtm.axis.DEPRESSION).any()
    g = tin.grid(resolution=2.0, bounds=frame, fit_contours=False, drainage=False)
    v = g.values
    d = contourdtm.grid.enforce_drainage(g, tin)
    w = d.values
    depth0, depth1 = reconstruction_fill(v) - v, reconstruction_fill(w) - w
    i, j = np.unravel_index(np.argmax(depth0), v.shape)
    assert depth0[i, j] > 2.0  # the hollow, more than an interval deep
    assert abs(i - 25) <= 3 and abs(j - 25) <= 3
    assert depth1[i, j] == pytest.approx(depth0[i, j], abs=1e-9)
    hollow = depth0 > 1e-9
    np.testing.assert_array_equal(w[hollow], v[hollow])
    check_invariants(tin, geoms, levels, grid=d)


def test_enforce_drainage_options_and_nodata():
    geoms, levels, frame = v_valley()
    tin = contourdtm.build_tin(geoms, levels, frame=frame, spacing=1.0)
    g = tin.grid(resolution=4.0, bounds=frame, fit_contours=False, drainage=False)
    with pytest.raises(ValueError, match="keep"):
        contourdtm.grid.enforce_drainage(g, tin, keep="all")
    d, st = contourdtm.grid.enforce_drainage(g, tin, keep="grid", report=True)
    assert set(st) >= {"depressions", "carved", "filled", "lowered", "raised", "max_lowering", "max_raising",
                       "residual_cells", "seconds"}
    assert st["max_lowering"] == pytest.approx(max(0.0, float((g.values - d.values).max())))
    # nodata cells stay nodata and act as outlets
    v = g.values.copy()
    v[10:14, 3:8] = np.nan
    d = contourdtm.grid.enforce_drainage(Grid(values=v, spec=g.spec), tin)
    np.testing.assert_array_equal(np.isnan(d.values), np.isnan(v))
    empty = Grid(values=np.full(g.spec.shape, np.nan), spec=g.spec)
    assert np.isnan(contourdtm.grid.enforce_drainage(empty, tin).values).all()


@pytest.mark.parametrize("seed", [3, 4, 5])
@pytest.mark.parametrize("hull", ["beyond", "on the grid's edge"])
@pytest.mark.parametrize("turned", [False, True])
def test_footprint_range_is_exact(seed, hull, turned):
    """The TIN's minimum and maximum over each cell's square, against shapely clipping of every
    triangle with every cell: the TIN reaching beyond the grid, or ending on its outer edge (where
    a cell's extreme can be at a corner that rounding puts just outside the triangle above it, and
    only the side on the edge gives it); the triangles oriented one way, or some of them turned (a
    side two triangles share is then met in the same direction by both, and neither may leave it to
    the other)."""
    from scipy.spatial import Delaunay

    from contourdtm.raster.sample import footprint_range

    rng = np.random.default_rng(seed)
    if hull == "beyond":
        box = [[-1, -1], [11, -1], [11, 11], [-1, 11]]
    else:  # the grid's corners, and points along its edges
        box = [[0.3, 0.5], [8.8, 0.5], [8.8, 9.6], [0.3, 9.6], [0.3 + 1.7 * 2, 0.5], [8.8, 9.6 - 1.3 * 3],
               [0.3 + 1.7 * 1.5, 9.6], [0.3, 4.0]]
    xy = np.vstack([rng.uniform(0.5, 8.5, (40, 2)) + [0, 0.5], box])
    z = rng.normal(size=len(xy))
    tri = Delaunay(xy).simplices
    if turned:
        tri[::3] = tri[::3, ::-1]
    spec = GridSpec(Affine(1.7, 0, 0.3, 0, -1.3, 9.6), (7, 5))
    rows, cols = spec.shape
    lo, hi = footprint_range(xy, z, tri.astype(np.int64), 0.3, 1.7, 9.6, -1.3, rows, cols)
    for i in range(rows):
        for j in range(cols):
            box = shapely.box(0.3 + 1.7 * j, 9.6 - 1.3 * (i + 1), 0.3 + 1.7 * (j + 1), 9.6 - 1.3 * i)
            vals = []
            for t in tri:
                part = shapely.intersection(shapely.Polygon(xy[t]), box)
                if part.is_empty or part.area == 0:
                    continue
                p = shapely.get_coordinates(part)
                a, b, c = xy[t]
                m = np.column_stack([b - a, c - a])
                lam = np.linalg.solve(m, (p - a).T).T
                vals.append(z[t[0]] + lam @ (z[t[1:]] - z[t[0]]))
            vals = np.concatenate(vals)
            assert lo[i * cols + j] == pytest.approx(vals.min(), abs=1e-9)
            assert hi[i * cols + j] == pytest.approx(vals.max(), abs=1e-9)


def test_fan_sums_are_zero_exactly_at_the_closed_fans_oriented_one_way():
    """:func:`contourdtm._rasterize._fan_sums` (which sides the footprints may leave to the triangle across):
    0 at the interior vertices of a triangulation oriented one way, not 0 on its hull; a turned
    triangle makes its three vertices not 0; the same sums with one part or many."""
    from scipy.spatial import Delaunay

    from contourdtm._rasterize import _fan_sums, _fan_sums_kernel

    rng = np.random.default_rng(7)
    xy = rng.uniform(0, 100, (3000, 2))
    d = Delaunay(xy)
    tri = d.simplices.astype(np.int64)
    a, b, c = (xy[tri[:, k]] for k in range(3))
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    tri[cw] = tri[cw, ::-1]  # all counter-clockwise
    hull = np.zeros(len(xy), bool)
    hull[d.convex_hull.ravel()] = True
    s = _fan_sums(tri, len(xy))
    assert s.dtype == np.uint64
    np.testing.assert_array_equal(s != 0, hull)
    np.testing.assert_array_equal(_fan_sums_kernel(tri, len(xy), 5), s)
    inner = np.flatnonzero(~hull[tri].any(axis=1))[0]
    turned = tri.copy()
    turned[inner] = turned[inner, ::-1]
    s2 = _fan_sums(turned, len(xy))
    expect = hull.copy()
    expect[tri[inner]] = True
    np.testing.assert_array_equal(s2 != 0, expect)


# --------------------------------------------------------------------------- cell ranges

def test_a_cell_centred_on_a_contour_keeps_its_level():
    from contourdtm.raster.ranges import cell_range

    # contours on the lines x = 15, 35, ... through cell centres (10 m cells), a kinked profile
    xs = np.arange(15.0, 100.0, 20.0)
    geoms = [shapely.LineString([(x, -5.0), (x, 105.0)]) for x in xs]
    levels = np.array([10.0, 20.0, 40.0, 50.0, 70.0])
    tin = contourdtm.build_tin(geoms, levels, frame=(0, 0, 100, 100), spacing=5.0)
    spec = spec_from_bounds((0, 0, 100, 100), 10.0)
    lo, hi, _ = cell_range(tin, spec)
    g = grid_tin(tin, like=spec).values
    X, _ = centres(spec)
    for x, lv in zip(xs, levels):
        on = np.isclose(X, x)
        assert (lo[on] == lv).all() and (hi[on] == lv).all()
        np.testing.assert_allclose(g[on], lv, rtol=0, atol=1e-12)


def test_spec_from_bounds_covers_its_bounds_despite_rounding():
    """Edges snapped outward cover the bounds even where a quotient rounds the wrong way (bounds on
    multiples of the cell, at UTM-like coordinates: found by tests/test_fuzz.py)."""
    rng = np.random.default_rng(0)
    for _ in range(20000):
        r = float(rng.choice([1 / 34, 1 / 12, 0.1, 0.3, 2.5, 1000 / 150]))
        x0, y0 = (rng.integers(0, 10 ** 7, 2) * r).astype(float)
        x1, y1 = x0 + r * rng.integers(1, 500), y0 + r * rng.integers(1, 500)
        b = spec_from_bounds((x0, y0, x1, y1), r).bounds
        assert b[0] <= x0 and b[1] <= y0 and b[2] >= x1 and b[3] >= y1, (x0, y0, x1, y1, r)
        assert b[2] - b[0] < x1 - x0 + 2.5 * r and b[3] - b[1] < y1 - y0 + 2.5 * r  # no more than a cell more a side


@pytest.mark.parametrize("offset", [0.0, 9.9e6])
@pytest.mark.parametrize("cell", [1 / 39, 0.1])
def test_cell_centred_on_a_contour_keeps_its_level_at_large_coordinates(offset, cell):
    """A contour vertex on a cell centre: the cell holds the contour's level, also at map coordinates
    of 1e7, whose rounding step (2e-9) exceeds 1e-9 of a small cell (found by tests/test_fuzz.py)."""
    spec = spec_from_bounds((offset, offset, offset + 1.0, offset + 1.0), cell)
    xs, ys = spec.centres()
    geoms = []
    for k, r in enumerate((0.45, 0.33, 0.21, 0.09)):
        t = np.linspace(0, 2 * np.pi, 41)[:-1] + 0.1
        c = np.column_stack([offset + 0.5 + r * np.cos(t), offset + 0.5 + r * np.sin(t)])
        if k == 1:
            i, j = np.argmin(np.abs(xs - c[7, 0])), np.argmin(np.abs(ys - c[7, 1]))
            c[7] = (xs[i], ys[j])
            target = (j, i)
        geoms.append(shapely.LineString(np.vstack([c, c[:1]])))
    tin = contourdtm.build_tin(geoms, [100.0, 101.0, 102.0, 103.0], frame=spec.bounds, spacing=cell)
    assert tin.grid(like=spec).values[target] == 101.0


# --------------------------------------------------------------------------- the package's shape

def test_grid_and_tiles_keep_the_names_they_had():
    """contourdtm.grid and contourdtm.tiles re-export what they exported before the raster package
    (issue 32), the same objects as where they now live."""
    import contourdtm.grid as old_grid
    import contourdtm.tiles as old_tiles
    from contourdtm import gridspec
    from contourdtm.raster import drainage, fit, ranges, sample, tiles

    where = dict(GridSpec=gridspec, Grid=gridspec, spec_from_bounds=gridspec, NODATA=gridspec, rasterize=sample,
                 cell_range=ranges, fit_to_contours=fit, FIT_DAMP=fit, FIT_DUAL_PAIRS=fit,
                 FIT_CG_RTOL=fit, FIT_CG_MAXITER=fit, enforce_drainage=drainage)
    assert set(old_grid.__all__) == set(where) | {"grid_tin"}
    for name, mod in where.items():
        assert getattr(old_grid, name) is getattr(mod, name), name
    assert set(old_tiles.__all__) >= {"TILE", "HALO", "tile_windows", "window_tin", "grid_tiles", "tile_bytes"}
    for name in old_tiles.__all__:
        assert getattr(old_tiles, name) is getattr(tiles, name), name
    assert contourdtm.grid_tin is old_grid.grid_tin and contourdtm.Grid is gridspec.Grid
    assert contourdtm.rasterize is sample.rasterize


def test_grid_tin_takes_a_raster_path_where_the_stage_takes_a_spec(tmp_path):
    """A raster's path as ``like`` is read by contourdtm.grid_tin (and TIN.grid); the raster stage,
    which reads no file, refuses it and says where to go."""
    import rasterio

    from contourdtm.raster.gridding import grid_tin as stage_grid_tin

    geoms = [shapely.Point(50, 50).buffer(r).exterior for r in (10, 20, 30)]
    tin = contourdtm.build_tin(geoms, np.array([130.0, 120.0, 110.0]), frame=(0, 0, 100, 100), spacing=5.0)
    spec = spec_from_bounds((0, 0, 100, 100), 5.0)
    ref = tmp_path / "ref.tif"
    with rasterio.open(ref, "w", driver="GTiff", width=spec.shape[1], height=spec.shape[0], count=1,
                       dtype="float32", transform=spec.transform) as ds:
        ds.write(np.zeros((1, *spec.shape), np.float32))
    want = stage_grid_tin(tin, like=spec).values
    np.testing.assert_array_equal(grid_tin(tin, like=ref).values, want)
    np.testing.assert_array_equal(tin.grid(str(ref)).values, want)
    with pytest.raises(TypeError, match="GridSpec"):
        stage_grid_tin(tin, like=ref)


def test_the_raster_stage_imports_no_edge_and_no_private_name():
    """The layers of issue 32 for the raster package and the grid's data types: contourdtm.gridspec
    imports no contourdtm module; the raster modules import only the stages before them, the data
    types and the shared utilities (not io, xr, cli, pipeline, nor the compatibility modules grid and
    tiles), all at the top of the module, and no other module's private name."""
    import ast
    from pathlib import Path

    src = Path(contourdtm.__file__).parent
    allowed = {"contourdtm.gridspec", "contourdtm._sorting", "contourdtm._jit", "contourdtm._rasterize", "contourdtm.parallel",
               "contourdtm.tin", "contourdtm.axis"}
    files = {"contourdtm.gridspec": src / "gridspec.py"}
    files.update({f"contourdtm.raster.{p.stem}".replace(".__init__", ""): p
                  for p in sorted((src / "raster").glob("*.py"))})
    assert len(files) >= 9
    for name, path in files.items():
        tree = ast.parse(path.read_text())
        top = {id(n) for n in tree.body}
        package = name.rsplit(".", 1)[0] if path.name != "__init__.py" else name
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
                names = []
            elif isinstance(node, ast.ImportFrom):
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level else []
                mods = [".".join(base + ([node.module] if node.module else []))]
                names = [a.name for a in node.names]
            else:
                continue
            for mod in mods:
                if not mod.startswith("contourdtm"):
                    continue
                where = f"{path.name}:{node.lineno}"
                assert name != "contourdtm.gridspec", f"{where}: gridspec imports {mod}"
                assert id(node) in top, f"{where}: a function-level import of {mod}"
                assert mod.startswith("contourdtm.raster.") or mod in allowed, f"{where}: imports {mod}"
                assert not any(n.startswith("_") for n in names), f"{where}: a private name of {mod}"
