"""axis.py: the Medial Axis of each face, its pointers and its classes."""
import numpy as np
import pytest
import shapely
from conftest import ring
from scipy.spatial import cKDTree

import contourdtm
from contourdtm import from_lines
from contourdtm.axis import BRANCH, FRAMEK, HAIR, KINDS, MAIN, circumcentres, medial_axis
from contourdtm.contours import sample_contours
from contourdtm.faces import decompose


@pytest.fixture(scope="module")
def nested():
    """Two nested rings in a frame, axis computed directly from the faces."""
    geoms = [ring(5, 5, 3.7, 40), ring(5.2, 4.9, 1.6, 17)]
    cs = from_lines(geoms, [1.0, 2.0])
    s = sample_contours(cs, 0.2)
    ox, oy = cs.origin
    faces = decompose(cs, s, (-ox, -oy, 10 - ox, 10 - oy), 0.2)
    return geoms, cs, faces, medial_axis(faces)


@pytest.fixture(scope="module")
def band():
    """Two parallel straight contours y = 3 (level 1) and y = 7 (level 2)."""
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (10, 7)])]
    return contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=0.25)


@pytest.fixture(scope="module")
def lobe():
    """A band whose upper contour has a narrow lobe (a pocket 0.6 wide and 3.5
    deep) reaching up into it."""
    a = shapely.LineString([(0, 2), (10, 2)])
    b = shapely.LineString([(0, 6), (4, 6), (4, 9.5), (4.6, 9.5), (4.6, 6), (10, 6)])
    return contourdtm.build_tin([a, b], [1.0, 2.0], frame=(0, 0, 10, 10), spacing=0.1)


def test_circumcentres():
    p = np.array([[[0, 0], [2, 0], [0, 2]], [[1, 1], [3, 1], [2, 1 + np.sqrt(3)]]], dtype=float)
    c, r = circumcentres(p)
    np.testing.assert_allclose(c, [[1, 1], [2, 1 + 1 / np.sqrt(3)]])
    np.testing.assert_allclose(r, [np.sqrt(2), 2 / np.sqrt(3)])


def test_main_vertices_lie_between_two_contours_of_different_levels(nested):
    geoms, cs, faces, ax = nested
    main = ax.kind == MAIN
    assert main.sum() > 50
    lv = faces.level[ax.pointers[main]]
    assert (np.nanmin(lv, axis=1) == 1).all() and (np.nanmax(lv, axis=1) == 2).all()
    np.testing.assert_array_equal(ax.lo[main], 1.0)
    np.testing.assert_array_equal(ax.hi[main], 2.0)
    xy = ax.xy[main] + cs.origin
    outer, inner = shapely.Polygon(geoms[0]), shapely.Polygon(geoms[1])
    annulus = outer.difference(inner)
    assert shapely.contains_xy(annulus, xy[:, 0], xy[:, 1]).all()
    # and all of them belong to the annulus face
    assert (faces.face_lo[ax.face[main]] == 1).all() and (faces.face_hi[ax.face[main]] == 2).all()
    # non-main vertices see one level only
    other = ~main & np.isfinite(ax.lo)
    np.testing.assert_array_equal(ax.lo[other], ax.hi[other])


def test_radius_is_the_distance_to_the_pointers_and_the_circle_is_empty(nested):
    _, cs, faces, ax = nested
    assert ax.n_clamped == 0
    d = np.hypot(*(faces.points[ax.pointers] - ax.xy[:, None, :]).transpose(2, 0, 1))
    np.testing.assert_allclose(d, np.repeat(ax.radius[:, None], 3, axis=1), rtol=1e-9)
    # a Voronoi vertex: no sample point is nearer than its pointers
    dn, _ = cKDTree(faces.points).query(ax.xy)
    np.testing.assert_allclose(dn, ax.radius, rtol=1e-9, atol=1e-12)


def test_graph_structure(nested):
    _, cs, faces, ax = nested
    assert set(np.unique(ax.kind).tolist()) <= set(range(len(KINDS)))
    e = ax.edges
    assert (e[:, 0] < e[:, 1]).all()
    np.testing.assert_array_equal(ax.face[e[:, 0]], ax.face[e[:, 1]])  # no axis edge leaves its face
    np.testing.assert_array_equal(ax.face, faces.face[ax.tri])
    # roots: main vertices are their own roots, at distance 0
    main = ax.kind == MAIN
    np.testing.assert_array_equal(ax.root[main], np.flatnonzero(main))
    np.testing.assert_array_equal(ax.t[main], 0.0)
    # everything else hangs from a root by a path of parents, with t growing
    has = ax.parent >= 0
    assert (ax.t[has] > ax.t[ax.parent[has]]).all()
    np.testing.assert_array_equal(ax.root[has], ax.root[ax.parent[has]])
    assert (ax.reach >= ax.radius - 1e-12).all()
    # a face without main line (the inside of the inner ring, the outside of
    # the outer one) hangs from its centre: its widest vertex
    for f in np.flatnonzero(faces.face_lo == faces.face_hi):
        m = np.flatnonzero(ax.face == f)
        roots = np.unique(ax.root[m])
        assert len(roots) == 1 and ax.radius[roots[0]] == ax.radius[m].max()


def test_axis_of_a_band_between_parallel_contours_is_the_midline(band):
    tin = band
    ax = tin.axis
    main = (ax.kind == MAIN) & tin.in_frame(ax.xy)
    assert main.sum() >= 30
    xy = ax.xy[main] + tin.origin
    np.testing.assert_allclose(xy[:, 1], 5.0, atol=1e-9)
    # 2 from each contour, to the spacing's precision (a Voronoi vertex of the samples)
    np.testing.assert_allclose(ax.radius[main], 2.0, atol=0.25 ** 2 / 8 + 1e-9)
    assert xy[:, 0].min() <= 0.5 and xy[:, 0].max() >= 9.5  # the whole width of the map
    # nothing else inside the band: no branch, no hair
    in_band = tin.in_frame(ax.xy) & (np.abs(ax.xy[:, 1] + tin.origin[1] - 5) < 2)
    assert (ax.kind[in_band] == MAIN).all()


def test_branch_reaches_into_a_lobe(lobe):
    tin = lobe
    ax = tin.axis
    xy = ax.xy + tin.origin
    pocket = (xy[:, 0] > 4) & (xy[:, 0] < 4.6) & (xy[:, 1] > 6.3) & (xy[:, 1] < 9.5)
    assert pocket.sum() > 10
    kept = pocket & (ax.kind != HAIR)
    assert (ax.kind[kept] == BRANCH).all() and kept.sum() > 10
    # a branch sees one level (the lobe's) and hangs from the main line
    np.testing.assert_array_equal(ax.lo[kept], 2.0)
    np.testing.assert_array_equal(ax.hi[kept], 2.0)
    assert (ax.kind[ax.root[kept]] == MAIN).all()
    # the branch runs up the middle of the pocket, t growing towards its end
    np.testing.assert_allclose(xy[kept, 0], 4.3, atol=0.05)
    k = np.flatnonzero(kept)
    o = np.argsort(xy[k, 1])
    assert (np.diff(ax.t[k[o]]) > -1e-9).all()  # (co-circular samples: vertices in pairs)
    assert ax.t[k[o[-1]]] - ax.t[k[o[0]]] > 2.5
    # reach: from the vertex on along the branch to the contour at its end (y = 9.5)
    np.testing.assert_allclose(ax.reach[k], 9.5 - xy[k, 1], atol=0.35)


def test_digitising_noise_makes_hairs_not_branches():
    x = np.linspace(0, 10, 101)
    y = 3 + 0.03 * np.where(np.arange(101) % 2 == 0, 1, -1)  # a 3 cm zigzag
    geoms = [shapely.LineString(np.column_stack([x, y])), shapely.LineString([(0, 7), (10, 7)])]
    tin = contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=0.05)
    ax = tin.axis
    inside = tin.in_frame(ax.xy)
    kinds = set(np.unique(ax.kind[inside]).tolist())
    assert kinds == {MAIN, HAIR}
    # hairs are only ever at the ends of the axis: the main line stays connected
    main = np.flatnonzero(ax.kind == MAIN)
    assert (ax.root[main] == main).all()
    # the hairs between the two contours, away from the frame (where the
    # continuations of the noisy line bend the axis a little), hug the noisy one
    x = ax.xy[:, 0] + tin.origin[0]
    band = inside & (x > 0.5) & (x < 9.5) & (ax.xy[:, 1] + tin.origin[1] > 3.1) & (ax.xy[:, 1] + tin.origin[1] < 7)
    hair = (ax.kind == HAIR) & band
    assert hair.any()
    np.testing.assert_array_less(np.abs(ax.xy[hair, 1] + tin.origin[1] - 3), 0.25)


def test_frame_only_vertices():
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (10, 7)])]
    tin = contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10), spacing=0.5)
    ax = tin.axis
    fr = ax.kind == FRAMEK
    assert fr.any()
    assert np.isnan(ax.lo[fr]).all() and np.isnan(ax.hi[fr]).all()
    assert (tin.faces.line[ax.pointers[fr]] < 0).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_axis_graph_matrix_is_scipys(seed):
    """axis._graph makes the CSR matrix scipy's coo_matrix(...).tocsr() makes (the same Dijkstra input)."""
    import scipy.sparse as sp

    from contourdtm.axis import _graph

    rng = np.random.default_rng(seed)
    n = 60
    pairs = {tuple(sorted(p)) for p in rng.integers(0, n, (200, 2)).tolist() if p[0] != p[1]}
    e = np.array(sorted(pairs), np.int64)[rng.permutation(len(pairs))]
    w = rng.random(len(e))
    ref = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    g = _graph(e, w, n)
    for k in ("data", "indices", "indptr"):
        np.testing.assert_array_equal(getattr(g, k), getattr(ref, k))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_nearest_root_is_dijkstra_on_the_whole_graph(seed):
    """axis._nearest_root searches only the edges with an end that is not a root; it gives the lengths,
    roots and predecessors (random lengths: no ties) of scipy's Dijkstra from all roots on every edge, and
    each predecessor is one step of a shortest path to the vertex's root."""
    from scipy.sparse.csgraph import dijkstra

    from contourdtm.axis import _graph, _lengths, _nearest_root

    rng = np.random.default_rng(seed)
    n = 80
    xy = rng.random((n, 2)) * 10
    pairs = {tuple(sorted(p)) for p in rng.integers(0, n, (160, 2)).tolist() if p[0] != p[1]}
    e = np.array(sorted(pairs), np.int64)
    roots = np.sort(rng.choice(n - 1, 25, replace=False)) + 1  # vertex 0 is never a root
    t, pred, src = _nearest_root(xy, e, roots, n, 10.0)
    w = _lengths(xy, e[:, 0], e[:, 1])
    tr, pr, sr = dijkstra(_graph(e, w, n), directed=False, indices=roots, min_only=True, return_predecessors=True)
    np.testing.assert_allclose(t, tr, rtol=1e-12)
    reached = np.isfinite(tr)
    np.testing.assert_array_equal(src[reached], sr[reached])
    np.testing.assert_array_equal(pred[reached], np.where(pr[reached] < 0, -1, pr[reached]))  # random: no ties
    assert (src[~reached] == -1).all() and (pred[~reached] == -1).all()
    assert (pred[roots] == -1).all() and (t[roots] == 0).all() and (src[roots] == roots).all()
    inner = np.flatnonzero(reached & (pred >= 0))
    assert len(inner) > 10
    step = np.hypot(*(xy[inner] - xy[pred[inner]]).T)
    np.testing.assert_allclose(t[pred[inner]] + step, t[inner], rtol=1e-12)
    assert (src[pred[inner]] == src[inner]).all()
