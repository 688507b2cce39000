"""heights.py: elevations of the Medial Axis (main lines, branches, tops and
depressions) and of the frame."""
import logging

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
import shapely
from conftest import ring
from scipy.spatial import cKDTree

import contourdtm
from contourdtm import from_lines
from contourdtm.axis import BRANCH, DEPRESSION, HAIR, LEVEL, MAIN, TOP, medial_axis
from contourdtm.contours import sample_contours
from contourdtm.faces import FRAME, decompose
from contourdtm.heights import TOP_CAP, axis_heights, expected_relief
from contourdtm.tin import FRAME_VERTEX

FRAME100 = (0, 0, 100, 100)
OUTER, INNER = ring(50, 50, 40, 80), ring(52, 48, 15, 40)


def build(geoms, levels, **kw):
    kw.setdefault("spacing", 1.0)
    return contourdtm.build_tin(geoms, levels, frame=FRAME100, **kw)


def face_of(tin, level_lo, level_hi):
    f = tin.faces
    hit = np.flatnonzero((f.face_lo == level_lo) & (f.face_hi == level_hi))
    return hit


def contour_distance(tin, xy):
    pts = tin.faces.points[tin.faces.line >= 0]
    return cKDTree(pts).query(xy)[0]


@pytest.fixture(scope="module")
def top():
    """Ring 100 around ring 110: the inside of 110 is a top."""
    return build([OUTER, INNER], [100.0, 110.0])


@pytest.fixture(scope="module")
def lobe():
    a = shapely.LineString([(0, 2), (10, 2)])
    b = shapely.LineString([(0, 6), (4, 6), (4, 9.5), (4.6, 9.5), (4.6, 6), (10, 6)])
    return [a, b], [1.0, 2.0]


# ------------------------------------------------------------------ main lines

def test_main_line_gets_the_mean_of_its_two_contours(top):
    tin = top
    main = tin.axis_kind == MAIN
    assert main.sum() > 100
    np.testing.assert_allclose(tin.axis_z[main], 105.0, atol=0.01)


def test_parallel_band_main_line_exact_and_frame_linear():
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (10, 7)])]
    tin = contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=0.5)
    main = tin.axis_kind == MAIN
    np.testing.assert_allclose(tin.axis_z[main], 1.5, atol=1e-12)
    # along the box that closes the continued contours, between the ends of the
    # two contours, the height is linear along the box (the ruled surface met
    # by the box): on the left and right sides it rises with y from 1 to 2
    fr = np.flatnonzero(tin.vertex_kind == FRAME_VERTEX)
    xy = tin.xy[fr] + tin.origin
    ends = tin.xy[(tin.vertex_kind == 0)] + tin.origin
    x0 = ends[:, 0].min()  # the tips of the continuations on the left
    lo_tip = ends[np.isclose(ends[:, 0], x0)][:, 1].min()
    hi_tip = ends[np.isclose(ends[:, 0], x0)][:, 1].max()
    left = np.isclose(xy[:, 0], x0) & (xy[:, 1] > lo_tip) & (xy[:, 1] < hi_tip)
    assert left.sum() >= 3
    np.testing.assert_allclose(tin.z[fr][left], 1 + (xy[left, 1] - lo_tip) / (hi_tip - lo_tip), atol=1e-9)
    between = (xy[:, 1] > lo_tip) & (xy[:, 1] < hi_tip)
    # beyond the last contours the box follows the one-level faces: the slope
    # carried on, lowered so that the map itself stays within the cap
    z = tin.z[fr][~between]
    below = xy[~between, 1] < 3
    assert (z[below] < 1).all() and (z[~below] > 2).all()
    g = tin.grid(resolution=0.1, bounds=(0, 0, 10, 10)).values
    assert np.nanmin(g) >= 1 - TOP_CAP - 1e-9 and np.nanmax(g) <= 2 + TOP_CAP + 1e-9
    # the band's slope (1 per 4) carried on: the top row, 2.95 beyond the 2-contour
    np.testing.assert_allclose(g[0], 2 + 2.95 / 4, atol=1e-3)  # the slope is measured on the sample


# --------------------------------------------------------------------- branches

@pytest.mark.parametrize("mode", ["linear", "constant"])
def test_branch_heights(lobe, mode):
    geoms, levels = lobe
    tin = contourdtm.build_tin(geoms, levels, frame=(0, 0, 10, 10), spacing=0.1, axis_heights_mode=mode)
    ax, z = tin.axis, tin.axis_z
    xy = ax.xy + tin.origin
    br = (tin.axis_kind == BRANCH) & tin.in_frame(ax.xy) & (xy[:, 1] > 6.3)
    assert br.sum() > 10
    z_root = z[ax.root[br]]
    assert (tin.axis_kind[ax.root[br]] == MAIN).all()
    if mode == "constant":
        # Fig. 6: the branch keeps the main line's height
        np.testing.assert_array_equal(z[br], z_root)
    else:
        # Fig. 7: linear in the distance along the branch, from the main
        # line's height at the node to the contour's level beyond the end
        L = ax.lo[br]
        t, reach = ax.t[br], ax.reach[br]
        np.testing.assert_allclose(z[br], L + (z_root - L) * reach / (t + reach), rtol=1e-12)
        lo, hi = np.minimum(L, z_root), np.maximum(L, z_root)
        assert ((z[br] > lo) & (z[br] < hi)).all()
        # here the lobe is of the upper contour: the branch climbs from the
        # main line's 1.5 towards 2 at the far end of the lobe
        k = np.flatnonzero(br)
        o = np.argsort(xy[k, 1])
        assert (np.diff(z[k[o]]) > -1e-9).all()
        assert z[k[o[0]]] < 1.75 < 1.95 < z[k[o[-1]]] < 2.0


def test_mode_is_checked():
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (10, 7)])]
    with pytest.raises(ValueError, match="mode"):
        contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=1.0, axis_heights_mode="cubic")


# ------------------------------------------------------ tops and depressions

def test_top_summit_strictly_between_level_and_next(top):
    tin = top
    f = face_of(tin, 110, 110)
    assert len(f) == 1
    inside = tin.axis.face == f[0]
    kinds = set(np.unique(tin.axis_kind[inside]).tolist())
    assert TOP in kinds and kinds <= {TOP, HAIR}
    z = tin.axis_z[inside]
    summit = z.max()
    assert 110 < summit < 120
    assert summit <= 110 + TOP_CAP * 10 + 1e-9
    # the slope of the band outside (10 m over about 25 m) is carried on
    # inside: about 0.4 * 15 = 6 m above the contour at the centre
    assert summit == pytest.approx(116.0, abs=0.6)
    # z rises linearly with the distance to the contour (a cone-like top)
    d = contour_distance(tin, tin.axis.xy[inside])
    np.testing.assert_allclose(z - 110, (summit - 110) * d / d.max(), atol=1e-9)
    # the grid inside the ring: above 110, below 120
    g = tin.grid(resolution=1.0, bounds=FRAME100)
    xs, ys = g.spec.centres()
    X, Y = np.meshgrid(xs, ys)
    m = shapely.contains_xy(shapely.Polygon(INNER), X, Y)
    assert ((g.values[m] >= 110) & (g.values[m] < 120)).all()


def test_outside_lower_gives_depression_outside(top):
    tin = top
    # the face outside ring 100 (up to the frame): its neighbour is higher
    f = face_of(tin, 100, 100)
    assert len(f) == 1
    sel = (tin.axis.face == f[0]) & (tin.axis_kind != HAIR)
    assert (tin.axis_kind[sel] == DEPRESSION).all()
    assert (tin.axis_z[sel] < 100).all()
    # inside the map it stays above the next level down
    inmap = sel & tin.in_frame(tin.axis.xy)
    assert inmap.any() and (tin.axis_z[inmap] > 90).all()


def test_depression():
    tin = build([OUTER, INNER], [110.0, 100.0])
    f = face_of(tin, 100, 100)
    inside = (tin.axis.face == f[0]) & (tin.axis_kind != HAIR)
    assert (tin.axis_kind[inside] == DEPRESSION).all()
    bottom = tin.axis_z[inside].min()
    assert 90 < bottom < 100
    # the band's slope (10 m over about 25 m) carried 15 m in, 6 m: within the cap, nothing says the
    # terrain turns, and the depression is the cone, as a top
    assert bottom == pytest.approx(100 - 6.0, abs=0.6)
    d = contour_distance(tin, tin.axis.xy[inside])
    np.testing.assert_allclose(100 - tin.axis_z[inside], (100 - bottom) * d / d.max(), atol=1e-9)
    out = (tin.axis.face == face_of(tin, 110, 110)[0]) & (tin.axis_kind != HAIR)
    assert (tin.axis_kind[out] == TOP).all()


def _bowl(floor, a=0.01, levels=(95.0, 100.0, 105.0), c=(50.0, 50.0), sign=1.0):
    """Rings of the paraboloid z = floor + sign * a * r**2 (a bowl, or with sign -1 a dome), cut at
    ``levels``, and its grid truth (1 m cells over FRAME100)."""
    rings, lv = [], []
    for L in levels:
        r2 = (L - floor) / (sign * a)
        if r2 > 0 and np.sqrt(r2) < 48:
            rings.append(ring(*c, np.sqrt(r2), n=120))
            lv.append(L)
    return rings, lv, lambda X, Y: floor + sign * a * ((X - c[0]) ** 2 + (Y - c[1]) ** 2)


@pytest.mark.slow
def test_bowl_floors_are_expected_inside_their_interval_and_nearer_than_their_ring():
    """Paraboloid bowls cut by contours every 5 m, no spot height: the lowest ring (95) is a
    depression whose floor lies anywhere in (90, 95), here at three depths spread over the interval.
    Inside it the grid stays within (90, 95) (the contours are replicated: no 90 contour appears); over
    the three it is nearer the truth than the ring's level, inside the ring and at the floor."""
    sq_est, sq_ring, floor_est, floor_ring = [], [], [], []
    for floor in (90.6, 92.5, 94.4):
        rings, lv, z = _bowl(floor)
        tin = contourdtm.build_tin(rings, lv, frame=FRAME100, spacing=1.0, interval=5.0)
        g = tin.grid(resolution=1.0, bounds=FRAME100)
        X, Y = np.meshgrid(*g.spec.centres())
        m = shapely.contains_xy(shapely.Polygon(rings[0]), X, Y)
        v, t = g.values[m], z(X, Y)[m]
        assert ((v > 90) & (v <= 95 + 1e-9)).all()
        sq_est.append(np.mean((v - t) ** 2))
        sq_ring.append(np.mean((95 - t) ** 2))
        floor_est.append(abs(v.min() - floor))
        floor_ring.append(95 - floor)
    assert np.mean(sq_est) < 0.5 * np.mean(sq_ring)
    assert np.mean(floor_est) < np.mean(floor_ring)


@pytest.mark.slow
def test_large_compact_lake_is_below_its_shore_at_its_expected_floor():
    """A lake: a wide basin inside the 95 ring, with steep shores (bands 5 m over 3 m), no spot
    height. The band's slope carried on would be 0.9 interval down within a few metres; the floor lies
    anywhere in (90, 95), so the expected surface is flat at 92.5 a few metres in from the shore. The
    TIN of a round face is a fan from the contour to the axis at its centre: the rule gives the fan the
    expected surface's mean, so the lake comes out below its shore, at 92.5 on the whole, within
    (90, 95): not at the shore's level, and not a cone as deep as the cap."""
    rings = [ring(50, 50, r, n=160) for r in (30.0, 33.0, 36.0)]
    tin = contourdtm.build_tin(rings, [95.0, 100.0, 105.0], frame=FRAME100, spacing=1.0, interval=5.0)
    g = tin.grid(resolution=1.0, bounds=FRAME100)
    X, Y = np.meshgrid(*g.spec.centres())
    v = g.values[np.hypot(X - 50, Y - 50) < 29.5]
    assert ((v > 90) & (v < 95)).all()
    assert v.mean() == pytest.approx(92.5, abs=0.3)
    assert np.mean(v < 94) > 0.8


def test_plateau_keeps_the_bands_slope_to_its_summit(top):
    """A top keeps the paper's rule, the band's slope carried to the summit (capped): measured on the
    harness's real cases, a summit levelled off at the expected half interval above its ring was the
    worse estimate on every one (see the module docstring)."""
    f = face_of(top, 110, 110)[0]
    inside = top.axis.face == f
    d = contour_distance(top, top.axis.xy[inside])
    z = top.axis_z[inside]
    assert z.max() - 110 > expected_relief(0.4 * d.max(), 10.0) + 1.0


@pytest.mark.parametrize("cap", [0.5, TOP_CAP])
def test_top_cap(cap):
    # a steep band (10 m over 3 m) would carry the top 50 m up: the cap holds it
    tin = build([ring(50, 50, 18, 80), INNER], [100.0, 110.0], top_cap=cap)
    f = face_of(tin, 110, 110)[0]
    summit = tin.axis_z[tin.axis.face == f].max()
    assert summit == pytest.approx(110 + cap * 10, abs=1e-9)


def test_single_ring_without_evidence_is_left_flat(pkg_log):
    """A lone ring: nothing says whether it is a top or a depression. The
    documented behaviour: both faces stay flat at the ring's level, with a
    warning saying where."""
    tin = build([ring(50, 50, 30, 80)], [100.0])
    assert np.isnan(tin.stats["interval"])
    assert set(np.unique(tin.axis_kind).tolist()) <= {LEVEL, HAIR}
    np.testing.assert_array_equal(tin.axis_z, 100.0)
    np.testing.assert_array_equal(tin.z[np.isfinite(tin.z)], 100.0)
    warned = [r.getMessage() for r in pkg_log.records if r.levelno == logging.WARNING]
    flat = [m for m in warned if "neither top nor depression: left flat" in m]
    assert len(flat) == 1 and flat[0].startswith("2 faces")
    assert any("(50.0, 50.0)" in m for m in warned)
    g = tin.grid(resolution=2.0, bounds=FRAME100)
    np.testing.assert_allclose(g.values, 100.0, rtol=0, atol=1e-12)


def test_single_ring_with_interval_is_still_flat(pkg_log):
    tin = build([ring(50, 50, 30, 80)], [100.0], interval=10.0)
    np.testing.assert_array_equal(tin.axis_z, 100.0)
    assert "left flat" in pkg_log.text


def test_axis_heights_direct(top):
    """The stage on its own gives the same heights as the pipeline, and the
    face signs: +1 top, -1 depression, 0 for two-level faces."""
    cs = from_lines([OUTER, INNER], [100.0, 110.0])
    s = sample_contours(cs, 1.0)
    ox, oy = cs.origin
    faces = decompose(cs, s, (-ox, -oy, 100 - ox, 100 - oy), 1.0)
    ax = medial_axis(faces)
    h = axis_heights(cs, faces, ax, 10.0)
    one = faces.face_lo == faces.face_hi
    sign = dict(zip(faces.face_lo[one].tolist(), h.face_sign[one].tolist()))
    assert sign == {110.0: 1, 100.0: -1}
    assert (h.face_sign[~one] == 0).all()
    assert np.isfinite(h.axis).all()
    isc = faces.line >= 0
    np.testing.assert_array_equal(h.points[isc], faces.level[isc])
    assert np.isfinite(h.points[faces.line == FRAME]).all()


def test_every_frame_point_gets_a_height():
    # an L-shaped contour cuts off the lower left corner; a hill (ring 2)
    # stands in the corner: the corner face is bounded by 1 and 2, and its
    # stretch of frame runs between the two ends of contour 1
    geoms = [shapely.LineString([(0, 60), (60, 60), (60, 0)]), shapely.Point(30, 30).buffer(10, quad_segs=8).exterior]
    tin = contourdtm.build_tin(geoms, [1.0, 2.0], frame=FRAME100, spacing=2.0)
    used = np.zeros(len(tin.xy), bool)
    used[tin.triangles.ravel()] = True
    bad = used & ~np.isfinite(tin.z)
    assert not bad.any(), f"{bad.sum()} TIN vertices without elevation, e.g. {tin.xy[bad][:3].tolist()}"


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_segment_neighbours_are_the_first_and_last_segment_ends(seed):
    """Each point's neighbours, as the main lines' distances read them (the first and the last partner of
    segment_index): the other ends of its first and last segments, as a stable sort of the ends (each
    point's ends as a first end, in order, then as a second end) orders them."""
    from contourdtm.faces.segments import segment_index

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    seg = rng.integers(0, n, (int(rng.integers(0, 80)), 2))
    ends, other = np.r_[seg[:, 0], seg[:, 1]], np.r_[seg[:, 1], seg[:, 0]]
    o = np.argsort(ends, kind="stable")
    ends, other = ends[o], other[o]
    first = np.r_[True, ends[1:] != ends[:-1]] if len(ends) else np.zeros(0, bool)
    nb1, nb2 = np.full(n, -1), np.full(n, -1)
    nb1[ends[first]] = other[first]
    last = np.r_[ends[1:] != ends[:-1], True] if len(ends) else np.zeros(0, bool)
    nb2[ends[last & ~first]] = other[last & ~first]
    start, partner, _ = segment_index(seg, n)
    deg = np.diff(start)
    got1 = np.where(deg > 0, partner[np.minimum(start[:-1], len(partner) - 1)] if len(partner) else -1, -1)
    got2 = np.where(deg > 1, partner[np.maximum(start[1:] - 1, 0)] if len(partner) else -1, -1)
    np.testing.assert_array_equal(got1, nb1)
    np.testing.assert_array_equal(got2, nb2)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_axis_means_and_line_widths_are_the_bincount_sums(seed):
    """_mean_of_axis and _line_widths: the sums np.bincount makes (in the same order: the same bits)."""
    from types import SimpleNamespace

    from contourdtm.heights import _line_widths, _mean_of_axis

    rng = np.random.default_rng(seed)
    n_pts, n_ax, n_lines = int(rng.integers(3, 60)), int(rng.integers(1, 200)), int(rng.integers(1, 6))
    ptr = rng.integers(0, n_pts, (n_ax, 3))
    z = np.where(rng.random(n_ax) < 0.2, np.nan, rng.normal(100, 30, n_ax))
    faces = SimpleNamespace(points=np.zeros((n_pts, 2)), line=rng.integers(-2, n_lines, n_pts))
    axis = SimpleNamespace(pointers=ptr)
    pts = np.unique(rng.integers(0, n_pts, int(rng.integers(1, n_pts + 1))))
    rows = np.flatnonzero(np.isin(ptr, pts).any(axis=1) & np.isfinite(z))
    idx = ptr[rows].ravel()
    s = np.bincount(idx, weights=np.repeat(z[rows], 3), minlength=n_pts)
    c = np.bincount(idx, minlength=n_pts).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        np.testing.assert_array_equal(_mean_of_axis(faces, axis, z, pts), s[pts] / c[pts])
    mv = np.flatnonzero(rng.random(n_ax) < 0.7)
    wv = rng.uniform(1, 50, len(mv))
    pl = faces.line[ptr[mv]]
    lines, widths = [], []
    for k in range(3):
        first = pl[:, k] >= 0
        for j in range(k):
            first &= pl[:, j] != pl[:, k]
        lines.append(pl[first, k])
        widths.append(wv[first])
    lines = np.concatenate(lines)
    _, _, lsum, lcnt = _line_widths(faces, axis, mv, wv, n_lines)
    np.testing.assert_array_equal(lsum, np.bincount(lines, weights=np.concatenate(widths), minlength=n_lines))
    np.testing.assert_array_equal(lcnt, np.bincount(lines, minlength=n_lines).astype(np.float64))


def _bay(drain_out=True, monkeypatch=None):
    """A bay below a 100 contour that reaches the map's bottom edge only through a neck (a valley
    that narrows on its way out of the map), the 110 contour 60 m outside it, on a 1 km map: the
    grid (10 m cells) and the bay's face's cells."""
    import contourdtm.heights as heights
    from contourdtm.grid import grid_tin, spec_from_bounds

    if not drain_out:
        monkeypatch.setattr(heights, "_drain_out", lambda *a: None)
    line = shapely.LineString([(450, -50), (450, 100), (200, 300), (200, 700), (500, 850), (800, 700), (800, 300),
                               (550, 100), (550, -50)])
    bay = shapely.Polygon(line.coords)
    outer = shapely.LineString(bay.buffer(60, join_style="mitre").exterior.coords)
    frame = (0, 0, 1000, 1000)
    box = shapely.box(*frame)
    outer = shapely.line_merge(outer.intersection(box))
    tin = contourdtm.build_tin([line.intersection(box), outer], [100.0, 110.0], frame=frame, spacing=10.0)
    spec = spec_from_bounds(frame, 10.0)
    grid = grid_tin(tin, like=spec).values
    t = spec.transform
    X, Y = np.meshgrid(t.c + (np.arange(spec.shape[1]) + 0.5) * t.a, t.f + (np.arange(spec.shape[0]) + 0.5) * t.e)
    inside = shapely.contains_xy(bay, X, Y)
    return grid, inside


def test_a_lowland_that_runs_off_the_map_has_no_closed_hollow(monkeypatch):
    """A one-level depression face that reaches the frame takes the band's slope carried on, deeper
    where it is wider: without the spill rule (_drain_out) the bay, wider than its neck, is a closed
    hollow of the grid; with it (the way out breached), every cell drains out of the map, and the
    bay stays below its shore and within the cap."""
    from contourdtm.raster.drainage import fill, outlets

    def hollow(grid):
        return fill(grid, outlets(np.isfinite(grid), np.zeros(grid.shape, bool))) - grid

    before, inside = _bay(False, monkeypatch)
    assert np.nanmax(hollow(before)[inside]) > 1.0
    monkeypatch.undo()
    after, inside = _bay()
    assert np.nanmax(hollow(after)) < 1e-9
    assert np.nanmax(after[inside]) <= 100.0 + 1e-9 and np.nanmin(after[inside]) > 100.0 - TOP_CAP * 10 - 1e-9
    assert np.nanmean(after[inside]) < 99.0
