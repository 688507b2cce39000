"""contourdtm.faces: the conforming Delaunay triangulation of contours and frame,
and its split into faces (the regions between successive contours)."""
import dataclasses

import numpy as np
import pytest
import shapely
from conftest import ring
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import contourdtm
from contourdtm import InputError, from_lines
from contourdtm.contours import sample_contours
from contourdtm.faces import FRAME, close_beyond_frame, decompose


def local_frame(cs, frame):
    ox, oy = cs.origin
    return (frame[0] - ox, frame[1] - oy, frame[2] - ox, frame[3] - oy)


def make_faces(geoms, levels, frame, spacing, beyond=False):
    """The pipeline up to the faces (optionally with the contours continued
    beyond the frame, as build_tin does)."""
    cs = from_lines(geoms, levels)
    s = sample_contours(cs, spacing)
    fr = local_frame(cs, frame)
    if beyond:
        s, fr, spacing, _ = close_beyond_frame(cs, s, fr, spacing)
    return cs, s, decompose(cs, s, fr, spacing)


@pytest.fixture(scope="module")
def nested():
    geoms = [ring(5, 5, 3.7, 40), ring(5.2, 4.9, 1.6, 17)]
    return geoms, make_faces(geoms, [1.0, 2.0], (0, 0, 10, 10), 0.5)


def edge_set(simplices):
    e = np.vstack([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [2, 0]]])
    return set(map(tuple, np.sort(e, axis=1).tolist()))


def test_nested_rings_in_a_frame_make_three_faces(nested):
    geoms, (cs, s, f) = nested
    assert f.n_faces == 3
    lohi = sorted(zip(f.face_lo.tolist(), f.face_hi.tolist()))
    assert lohi == [(1.0, 1.0), (1.0, 2.0), (2.0, 2.0)]
    outer = int(np.flatnonzero(f.face_frame)[0])
    assert f.face_frame.sum() == 1 and f.face_lo[outer] == f.face_hi[outer] == 1.0
    annulus = int(np.flatnonzero(f.face_lo < f.face_hi)[0])
    inner = ({0, 1, 2} - {outer, annulus}).pop()
    np.testing.assert_array_equal(f.line_faces(2), [sorted([outer, annulus]), sorted([annulus, inner])])
    # every triangle is labelled with the region its centroid lies in
    c = f.points[f.simplices].mean(axis=1) + cs.origin
    p1, p2 = shapely.Polygon(geoms[0]), shapely.Polygon(geoms[1])
    in1, in2 = shapely.contains_xy(p1, c[:, 0], c[:, 1]), shapely.contains_xy(p2, c[:, 0], c[:, 1])
    in_frame = (c >= 0).all(axis=1) & (c <= 10).all(axis=1)
    np.testing.assert_array_equal(f.face[in2], inner)
    np.testing.assert_array_equal(f.face[in1 & ~in2], annulus)
    np.testing.assert_array_equal(f.face[in_frame & ~in1], outer)
    assert (f.face >= 0).all()  # the triangulation covers exactly the frame


def test_points_layout(nested):
    _, (cs, s, f) = nested
    n = len(s.xy)
    np.testing.assert_array_equal(f.points[:n], s.xy)  # contour samples first, unchanged
    np.testing.assert_array_equal(f.line[:n], s.line)
    assert (f.line[n:] >= FRAME).all()
    np.testing.assert_array_equal(f.level[:n], cs.levels[s.line])
    assert np.isnan(f.level[f.line < 0]).all()
    fr = f.points[f.line == FRAME]
    x0, y0, x1, y1 = f.frame
    on = np.isclose(fr[:, 0], x0) | np.isclose(fr[:, 0], x1) | np.isclose(fr[:, 1], y0) | np.isclose(fr[:, 1], y1)
    assert on.all()


def check_conforming(f, s):
    """Every contour segment is an edge of the triangulation (after splitting),
    marked constrained, and has the Gabriel property."""
    edges = edge_set(f.simplices[f.face >= 0])
    seg = np.sort(f.seg, axis=1)
    missing = [tuple(e) for e in seg.tolist() if tuple(e) not in edges]
    assert not missing, f"{len(missing)} contour segments are not triangle edges"
    # the constrained flags mark them (and the frame segments) and nothing else
    t, k = np.nonzero(f.constrained)
    a, b = f.simplices[t, (k + 1) % 3], f.simplices[t, (k + 2) % 3]
    con = set(map(tuple, np.sort(np.column_stack([a, b]), axis=1).tolist()))
    assert set(map(tuple, seg.tolist())) <= con
    extra = [e for e in con if not (f.line[e[0]] == FRAME or f.line[e[1]] == FRAME)]
    assert set(extra) == set(map(tuple, seg.tolist()))
    # the split segments cover the sample's segments exactly
    p, q = f.points[f.seg[:, 0]], f.points[f.seg[:, 1]]
    ps, qs = s.xy[s.seg[:, 0]], s.xy[s.seg[:, 1]]
    assert np.hypot(*(q - p).T).sum() == pytest.approx(np.hypot(*(qs - ps).T).sum(), rel=1e-12)
    np.testing.assert_array_equal(f.line[f.seg[:, 0]], f.line[f.seg[:, 1]])
    # Gabriel: no point strictly inside the diametral circle of a contour segment
    tree = cKDTree(f.points)
    mid, rad = (p + q) / 2, np.hypot(*(q - p).T) / 2
    for i, near in enumerate(tree.query_ball_point(mid, rad * (1 - 1e-9))):
        others = set(near) - {f.seg[i, 0], f.seg[i, 1]}
        assert not others, f"segment {f.seg[i].tolist()} has points in its diametral circle"


def test_nested_rings_conforming(nested):
    _, (cs, s, f) = nested
    check_conforming(f, s)


def test_sharp_angles_are_made_conforming():
    # a narrow V (about 8 degrees) and a ring squeezed against it: long
    # segments that must be split, near each other
    v = shapely.LineString([(1, 1), (9, 1.6), (1, 2.2)])
    r = shapely.LineString([(1, 2.6), (9, 2.0), (9.2, 2.6), (1, 3.4), (1, 2.6)])
    cs, s, f = make_faces([v, r], [1.0, 2.0], (0, 0, 10, 10), 3.0)
    assert f.n_split > 0
    check_conforming(f, s)
    # the V dangles inside the outer face (it does not split it); the ring
    # has a face of its own
    assert f.n_faces == 2
    np.testing.assert_array_equal(f.line_faces(2)[0, 0], f.line_faces(2)[0, 1])


def test_open_lines_reaching_the_frame_split_it():
    # three parallel lines across the map: 4 faces, all on the frame
    geoms = [shapely.LineString([(0, y), (10, y + 1)]) for y in (2, 5, 8)]
    cs, s, f = make_faces(geoms, [1.0, 2.0, 3.0], (0, 0, 10, 10), 0.5)
    assert f.n_faces == 4 and f.face_frame.all()
    assert sorted(zip(f.face_lo.tolist(), f.face_hi.tolist())) == [(1, 1), (1, 2), (2, 3), (3, 3)]
    check_conforming(f, s)


def test_continued_beyond_frame():
    geoms = [shapely.LineString([(0, 3), (10, 3)]), shapely.LineString([(0, 7), (4, 6), (10, 7)])]
    cs = from_lines(geoms, [1.0, 2.0])
    s = sample_contours(cs, 0.5)
    fr = local_frame(cs, (0, 0, 10, 10))
    s2, box, box_spacing, near = close_beyond_frame(cs, s, fr, 0.5)
    assert len(near) == len(s2.seg) and near[:len(s.seg)].all() and not near.all()
    assert box[0] < fr[0] and box[1] < fr[1] and box[2] > fr[2] and box[3] > fr[3]
    assert box_spacing >= 0.5
    n = len(s.xy)
    np.testing.assert_array_equal(s2.xy[:n], s.xy)
    np.testing.assert_array_equal(s2.seg[:len(s.seg)], s.seg)
    assert s2.seg.dtype.kind == "i"
    new = s2.xy[n:]
    assert len(new) > 0 and not ((new >= fr[:2]) & (new <= fr[2:])).all(axis=1).any()  # all outside the frame
    # the straight line goes straight on, out to the box, sampled as densely as
    # the contours near the map and more and more sparsely beyond
    mine = new[s2.line[n:] == 0]
    np.testing.assert_allclose(mine[:, 1], fr[1] + 3, atol=1e-9)
    assert np.isclose(mine[:, 0], box[0]).any() and np.isclose(mine[:, 0], box[2]).any()
    right = np.sort(mine[mine[:, 0] > fr[2], 0])
    steps = np.diff(np.r_[fr[2], right])
    assert steps[0] == pytest.approx(0.5)
    f = decompose(cs, s2, box, box_spacing)
    check_conforming(f, s2)
    assert f.n_faces == 3


def test_continuations_do_not_cross():
    # two lines converging towards the frame: their straight continuations
    # would cross just outside it
    geoms = [shapely.LineString([(0, 2), (10, 4.6)]), shapely.LineString([(0, 8), (10, 5.4)])]
    cs = from_lines(geoms, [1.0, 2.0])
    s = sample_contours(cs, 0.5)
    fr = local_frame(cs, (0, 0, 10, 10))
    s2, box, bs, _ = close_beyond_frame(cs, s, fr, 0.5)
    n = len(s.xy)
    lines = [shapely.LineString(s2.xy[np.r_[s2.seg[s2.line[s2.seg[:, 0]] == i][:, 0]]]) for i in (0, 1)]
    segs = [shapely.linestrings(s2.xy[s2.seg[s2.line[s2.seg[:, 0]] == i]]) for i in (0, 1)]
    assert not shapely.intersects(shapely.union_all(segs[0]), shapely.union_all(segs[1]))
    del lines, n
    f = decompose(cs, s2, box, bs)
    assert f.n_faces == 3


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_an_ends_direction_is_that_of_the_lines_last_eight_spacings(seed):
    """close_beyond_frame's direction at each end on the frame (faces.frame._frame_ends): toward the end from
    the vertex where the distance along the line from the end first reaches 8 spacings (at least the
    4th vertex, at most the other end), whether the sums reach that far within their first vertices or
    only over the whole line (every ``reach``); dangling ends inside the map are left out."""
    from contourdtm.faces.frame import _frame_ends

    rng = np.random.default_rng(seed)
    geoms = []
    for k in range(6):  # wandering lines from the left side to the right; some end in fine vertices
        n = int(rng.integers(2, 120))
        x = np.sort(np.r_[0.0, rng.uniform(0, 99.5, n - 2), 100.0])
        fine = min(n - 2, 50)
        if fine >= 2 and rng.random() < 0.5:
            x[-fine:] = np.linspace(99.8, 100.0, fine)  # up to 50 vertices in the last 0.2
        geoms.append(shapely.LineString(np.column_stack([x, 10 + 15 * k + rng.uniform(-3, 3, n)])))
    geoms.append(shapely.LineString([(30, 50), (40, 55), (50, 50)]))  # dangles inside the map
    cs = from_lines(geoms, np.arange(1.0, len(geoms) + 1))
    fr = local_frame(cs, (0, 0, 100, 100))
    spacing = float(rng.uniform(0.5, 3))
    tol = 1e-7 * np.hypot(100, 100)
    got = _frame_ends(cs, fr, tol, spacing)
    for reach in (2, 5, 10**4):
        for a, b in zip(got, _frame_ends(cs, fr, tol, spacing, reach=reach)):
            np.testing.assert_array_equal(a, b)
    ends, dirs, norms, lines, vidx = got
    expect = []
    for li in range(len(geoms) - 1):
        c = cs.coords[cs.offsets[li]:cs.offsets[li + 1]]
        for back in (c[::-1], c):
            dist = np.r_[0.0, np.cumsum(np.hypot(*np.diff(back, axis=0).T))]
            j = min(max(int(np.argmax(dist >= 8 * spacing)) if dist[-1] >= 8 * spacing else len(back), 4),
                    len(back) - 1)
            d = back[0] - back[j]
            expect.append((back[0], d / np.hypot(*d), -1.0 if back[0][0] < fr[0] + 1 else 1.0))
    np.testing.assert_array_equal(lines, np.repeat(np.arange(len(geoms) - 1), 2))
    np.testing.assert_array_equal(ends, [e for e, _, _ in expect])
    np.testing.assert_allclose(dirs, [d for _, d, _ in expect], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(norms, [[x, 0.0] for _, _, x in expect])
    np.testing.assert_array_equal(cs.coords[vidx], ends)


def test_continuations_are_sampled_densely_near_the_map_then_ever_more_sparsely():
    """Each continuation (close_beyond_frame) is one chain of segments from the line's end: its points
    every spacing out to the local band width (or its knee), then at steps growing 1.25 times, with a
    point at the knee and one on the box. The two continuations of a line that would cross (a U whose
    arms lean together below the frame) meet where they cross: one ends on the other's last point."""
    t = np.linspace(0, 1, 20)
    u = np.r_[np.column_stack([3 - 2 * t, 5 * t]), [(5, 6)], np.column_stack([7 + 2 * t, 5 * t])[::-1]]
    arms = [shapely.LineString(u), shapely.LineString([(0, 8), (10, 8.5)])]  # the U's arms lean together
    cs = from_lines(arms, [1.0, 2.0])
    s = sample_contours(cs, 0.5)
    fr = local_frame(cs, (0, 0, 10, 10))
    s2, box, _, near = close_beyond_frame(cs, s, fr, 0.5)
    m = len(s.seg)
    new = s2.seg[m:]
    # chains: each segment starts where the one before ended, or at a line's end on the frame
    starts = np.flatnonzero(np.r_[True, new[1:, 0] != new[:-1, 1]])
    assert set(new[starts, 0].tolist()) <= {int(v) for li in range(2) for v in
                                             (cs.offsets[li], cs.offsets[li + 1] - 1)}
    chains = np.split(new, starts[1:])
    assert len(chains) == 4
    u = [c for c in chains if s2.line[c[0, 0]] == 0]
    # the U's two continuations meet: the second ends on the first's last point
    assert u[1][-1, 1] == u[0][-1, 1]
    assert {u[0][-1, 1]} == set(u[0][:, 1]) & set(u[1][:, 1])
    for c in chains:
        pts = s2.xy[np.r_[c[0, 0], c[:, 1]]]
        d = np.diff(pts, axis=0)
        turn = np.abs(np.cross(d[:-1], d[1:])) > 1e-9 * np.hypot(*d[:-1].T) * np.hypot(*d[1:].T)
        t = np.r_[0.0, np.cumsum(np.hypot(*d.T))]  # the distance along the continuation
        if s2.line[c[0, 0]] == 0:  # straight on to where the two meet
            assert not turn.any() and np.allclose(np.diff(t)[:-1], 0.5)
            continue
        assert turn.sum() == 1  # straight on, then along the normal from the knee
        steps = np.diff(np.delete(t, np.flatnonzero(turn) + 1))  # without the knee
        growth = steps[1:-1] / steps[:-2]
        assert steps[0] == pytest.approx(0.5)
        assert np.isclose(growth, 1.0).any() and np.isclose(growth, 1.25).any()
        assert (np.isclose(growth, 1.0) | np.isclose(growth, 1.25)).all()
        assert not (np.isclose(growth[1:], 1.0) & np.isclose(growth[:-1], 1.25)).any()  # even, then growing
        assert steps[-1] <= 1.25 * steps[-2] + 1e-9  # the last one short, to the box
    flat = chains[[s2.line[c[0, 0]] for c in chains].index(1)]
    pts = s2.xy[flat[:, 1]]
    assert np.isclose(pts[:, 0], box[0]).any() or np.isclose(pts[:, 0], box[2]).any()
    assert near[m:].any() and not near[m:].all()


def test_build_tin_default_spacing_two_vertex_lines():
    geoms = [shapely.LineString([(0, 5), (10, 5)]), shapely.LineString([(0, 8), (10, 8)])]
    tin = contourdtm.build_tin(geoms, [1.0, 2.0], frame=(0, 0, 10, 10))
    assert tin.faces.n_faces == 3


def test_crossing_contours_are_refused_where_they_cross():
    a = shapely.LineString([(0, 0.3), (10, 9.8)])
    b = shapely.LineString([(0, 9.3), (10, 0.7)])
    with pytest.raises(InputError) as e:
        contourdtm.build_tin([a, b], [1.0, 2.0], frame=(0, 0, 10, 10), spacing=1.0)
    x = 9.0 / 1.81
    assert e.value.xy == pytest.approx((x, 0.3 + 0.95 * x), abs=1e-3)
    assert e.value.fid in (0, 1)


def test_contours_of_different_levels_touching_are_refused():
    a = shapely.LineString([(0, 0), (5, 5), (10, 0)])
    b = shapely.LineString([(0, 10), (5, 5), (10, 10)])
    with pytest.raises(InputError, match=r"different levels \(1 and 2\) touch or cross.*\(5\.000, 5\.000\)"):
        contourdtm.build_tin([a, b], [1.0, 2.0], frame=(0, 0, 10, 10), spacing=1.0)


def test_samples_outside_the_frame_are_refused():
    cs = from_lines([shapely.LineString([(0, 0), (10, 0)])], [1.0])
    with pytest.raises(ValueError, match="outside the frame"):
        decompose(cs, sample_contours(cs, 1.0), (0, 0, 5, 5), 1.0)


def refinement_case():
    """Narrow Vs and a wavy line, sampled coarsely: encroached segments in several faces, each
    refined on its own. Returns (contours, samples, frame) for ``decompose(..., spacing=3)``."""
    v1 = shapely.LineString([(1, 1), (9, 1.6), (1, 2.2)])
    v2 = shapely.LineString([(9, 8), (1, 7.5), (9, 7.0)])
    x = np.linspace(0, 10, 41)
    w = shapely.LineString(np.column_stack([x, 4.5 + 0.3 * np.sin(3 * x)]))
    cs = from_lines([v1, v2, w], [1.0, 3.0, 2.0])
    return cs, sample_contours(cs, 3.0, adaptive=False), local_frame(cs, (0, 0, 10, 10))


def test_refined_faces_are_conforming():
    cs, s, fr = refinement_case()
    f = decompose(cs, s, fr, 3.0, jobs=1)
    assert f.n_split > 0 and len(np.unique(f.face)) == f.n_faces
    check_conforming(f, s)


def several_faces_case():
    """Contours of a wavy surface sampled coarsely: 17 faces to refine. Returns (contours, samples,
    frame) for ``decompose(..., spacing=2)``."""
    from conftest import contour_surface

    geoms, levels, frame = contour_surface(lambda x, y: 30 * np.sin(x / 7) * np.cos(y / 5) + 0.3 * x, 30, 50.0,
                                           5.0)
    cs = from_lines(geoms, levels)
    return cs, sample_contours(cs, 2.0, adaptive=False), local_frame(cs, frame)


def test_faces_are_refined_independently_of_the_workers(monkeypatch):
    """jobs=2 refines the faces in threads: the same faces as one by one."""
    import concurrent.futures

    made = []
    real = concurrent.futures.ThreadPoolExecutor
    monkeypatch.setattr(concurrent.futures, "ThreadPoolExecutor", lambda *a, **k: made.append(1) or real(*a, **k))
    cs, s, fr = several_faces_case()
    two = decompose(cs, s, fr, 2.0, jobs=2)
    assert made, "no ThreadPoolExecutor"
    n = len(made)
    one = decompose(cs, s, fr, 2.0, jobs=1)
    assert len(made) == n  # jobs=1: here
    assert one.n_split > 0 and len(np.unique(one.face)) == one.n_faces
    for name in ("points", "simplices", "neighbors", "constrained", "face", "seg"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))


@pytest.mark.parametrize("case", [refinement_case, several_faces_case])
def test_first_splits_are_the_faces_own(monkeypatch, case):
    """A face's first round splits the segments the whole map's triangles find encroached from inside
    it: those its own triangulation finds (the same triangles), in the same order."""
    import contourdtm.faces.refine as faces_module
    from contourdtm.faces.cdt import triangulate

    real, seen = faces_module._refine_face, []

    def check(task):
        g = task if isinstance(task, dict) else faces_module._face_data(task, **faces_module._SHARED)
        simp, _ = triangulate(g["pts"], g["seg"], holes=True)
        _, can, _ = faces_module.encroached(g["pts"], g["seg"], simp, g["segnear"], g["min_len"])
        assert len(g["first"]) > 5e-4 * len(g["seg"])  # it would not have stopped there
        np.testing.assert_array_equal(g["first"], np.flatnonzero(can))
        seen.append(len(g["first"]))
        return real(task)

    monkeypatch.setattr(faces_module, "_refine_face", check)
    cs, s, fr = case()
    f = decompose(cs, s, fr, 3.0 if case is refinement_case else 2.0, jobs=1)
    assert len(seen) >= (1 if case is refinement_case else 10) and f.n_split >= sum(seen) > 0


def _incircle_exact(pts, a, b, c, d):
    """The in-circle determinant of d against the counter-clockwise a, b, c, in exact arithmetic
    (positive: inside)."""
    from fractions import Fraction

    (ax, ay), (bx, by), (cx, cy), (dx, dy) = ((Fraction(float(v)) for v in pts[i]) for i in (a, b, c, d))
    m = [(ax - dx, ay - dy), (bx - dx, by - dy), (cx - dx, cy - dy)]
    lift = [u * u + v * v for u, v in m]
    return (lift[0] * (m[1][0] * m[2][1] - m[2][0] * m[1][1]) + lift[1] * (m[2][0] * m[0][1] - m[0][0] * m[2][1])
            + lift[2] * (m[0][0] * m[1][1] - m[1][0] * m[0][1]))


def _refining(monkeypatch, exactly=False):
    """What _refine_face is given and returns, face by face, in a list (with ``exactly``, every face
    refined as where the kernel's predicates are not certain: each round a new triangulation)."""
    import contourdtm.faces.refine as faces_module

    real, seen = faces_module._refine_face, []
    if exactly:
        kernel = faces_module._refine_kernel
        monkeypatch.setattr(faces_module, "_refine_kernel", lambda *a: kernel(*a)[:-1] + (False,))
    monkeypatch.setattr(faces_module, "_refine_face", lambda task: seen.append(
        (faces_module._face_data(task, **faces_module._SHARED), real(task))) or seen[-1][1])
    return seen


@pytest.mark.parametrize("exactly", [False, True])
@pytest.mark.parametrize("case", [refinement_case, several_faces_case])
def test_refined_face_is_its_constrained_delaunay_triangulation(monkeypatch, case, exactly):
    """Each refined face (its split points inserted into the whole map's triangles in it, with Lawson's
    flips; or, where those cannot be certain, each round a new triangulation): counter-clockwise
    triangles that cover the face's area, neighbours that hold the sides they are across, every side
    that is not a segment locally Delaunay in exact arithmetic (so the whole is the constrained
    Delaunay triangulation of the face's points), the face's segments split as constrained sides at
    the new points on them; and the same triangles as pythoncdt's triangulation of the face's final
    points, except where four points lie on one circle."""
    import contourdtm.faces.refine as faces_module

    fell_back = []
    real = faces_module._refine_face_exactly
    monkeypatch.setattr(faces_module, "_refine_face_exactly", lambda g: fell_back.append(1) or real(g))
    seen = _refining(monkeypatch, exactly)
    cs, s, fr = case()
    decompose(cs, s, fr, 3.0 if case is refinement_case else 2.0, jobs=1)
    assert len(seen) >= (1 if case is refinement_case else 10)
    if exactly:
        assert len(fell_back) == len(seen)
    elif case is several_faces_case:  # (the refinement case's symmetric Vs put four split points on a circle)
        assert len(fell_back) < len(seen)
    _check_refined(seen)


@pytest.mark.slow
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1))
def test_refined_faces_of_random_maps_are_constrained_delaunay(monkeypatch, seed):
    """As above, on random tilted hills (the surface of _halves_case, sampled every 3 units, the frame
    not continued: 10 to 17 faces refined in seeds 0-7)."""
    from conftest import contour_surface

    rng = np.random.default_rng(seed)
    c, h = rng.uniform(5, 45, (4, 2)), rng.uniform(-20, 20, 4)
    tilt = rng.uniform(0.3, 1, 2) * rng.choice([-1, 1], 2)
    geoms, levels, frame = contour_surface(
        lambda x, y: tilt[0] * x + tilt[1] * y + sum(hh * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 60.0)
                                                     for (cx, cy), hh in zip(c, h)), 60, 50.0, 2.0)
    cs = from_lines(geoms, levels)
    s = sample_contours(cs, 3.0, adaptive=False)
    with monkeypatch.context() as m:
        seen = _refining(m)
        decompose(cs, s, local_frame(cs, frame), 3.0, jobs=1)
    assert seen
    _check_refined(seen)


def _check_refined(seen):
    """The checks of test_refined_face_is_its_constrained_delaunay_triangulation, of each face seen."""
    from contourdtm.faces.cdt import triangulate

    for g, (new_pts, new_line, simp, nb, con, cseg, n_split) in seen:
        pts = np.vstack([g["pts"], new_pts])
        assert len(new_pts) == n_split > 0
        a, b, c = pts[simp[:, 0]], pts[simp[:, 1]], pts[simp[:, 2]]
        area = lambda s: 0.5 * ((s[1][:, 0] - s[0][:, 0]) * (s[2][:, 1] - s[0][:, 1])  # noqa: E731
                                - (s[1][:, 1] - s[0][:, 1]) * (s[2][:, 0] - s[0][:, 0]))
        assert (area((a, b, c)) > 0).all()
        old = g["pts"][g["simp"]]
        assert np.isclose(area((a, b, c)).sum(), area((old[:, 0], old[:, 1], old[:, 2])).sum(), rtol=1e-12)
        t, k = np.nonzero(nb >= 0)
        assert len(t)  # a face of more than one triangle
        for ti, ki, ui in zip(t, k, nb[t, k]):
            j = np.flatnonzero(nb[ui] == ti)
            assert len(j) == 1 and {simp[ui, (j[0] + 1) % 3], simp[ui, (j[0] + 2) % 3]} == \
                {simp[ti, (ki + 1) % 3], simp[ti, (ki + 2) % 3]}
            if not con[ti, ki]:
                assert _incircle_exact(pts, *simp[ti], simp[ui, j[0]]) <= 0
        # the constrained sides: the face's segments, each split at the new points on it (the contour
        # segments among them returned)
        n0 = len(g["pts"])
        want, want_contour = set(), set()
        for (a, b), on_box in zip(g["seg"], g["segframe"]):
            d = pts[b] - pts[a]
            f = (new_pts - pts[a]) @ d / (d @ d)
            off = np.abs((new_pts[:, 0] - pts[a, 0]) * d[1] - (new_pts[:, 1] - pts[a, 1]) * d[0])
            on = np.flatnonzero((f > 0) & (f < 1) & (off <= 1e-9 * (d @ d)))
            assert (new_line[on] == (FRAME if on_box else g["line"][a])).all()
            chain = [a] + (n0 + on[np.argsort(f[on])]).tolist() + [b]
            edges = {frozenset(e) for e in zip(chain, chain[1:])}
            want |= edges
            want_contour |= set() if on_box else edges
        cons = {frozenset((simp[t, (k + 1) % 3], simp[t, (k + 2) % 3])) for t, k in zip(*np.nonzero(con))}
        assert cons == want and {frozenset(e) for e in cseg.tolist()} == want_contour
        segs = np.array([sorted(e) for e in cons], np.int64)
        ref = triangulate(pts, segs, within=segs)
        key = lambda s: set(map(tuple, np.sort(s, axis=1).tolist()))  # noqa: E731
        only_new, only_ref = key(simp) - key(ref[0]), key(ref[0]) - key(simp)
        assert len(only_new) == len(only_ref)
        for tri in (only_new, only_ref):
            assert _tied(pts, np.array(sorted(tri), np.int64).reshape(-1, 3)).all()


def _cdt_by_pythoncdt(pts, seg):
    """A face's triangulation as pythoncdt's own erase_outer_triangles_and_holes leaves it."""
    import pythoncdt

    from contourdtm.faces.cdt import _cdt_arrays

    t = pythoncdt.Triangulation(pythoncdt.VertexInsertionOrder.AUTO,
                                pythoncdt.IntersectingConstraintEdges.NOT_ALLOWED, 0.0)
    t.insert_vertices(np.asarray(pts, np.float64))
    t.insert_edges(np.asarray(seg, np.uint32))
    t.erase_outer_triangles_and_holes()
    tr = t.triangles_array()
    return _cdt_arrays(tr["vertices"], tr["neighbors"], pythoncdt.NO_NEIGHBOR, np.ones(len(tr), bool), 0)


def _rings_face(rng, n_rings, variant):
    """Nested rings of random sizes and vertex counts about one centre (a face with holes, and islands
    in them), a dangling line, scattered points; with ``variant`` "through", a point on a segment
    (pythoncdt then splits that segment), with "twice", the innermost ring's segments given twice
    (pythoncdt then counts a crossing of them twice)."""
    pts, seg = [], []
    radii = np.sort(rng.uniform(1.0, 10.0, n_rings))[::-1] * (1 + 0.1 * np.arange(n_rings))[::-1]
    for r in radii:
        k = int(rng.integers(3, 40))
        a = np.sort(rng.uniform(0, 2 * np.pi, k))
        a = np.unique(np.round(a, 6))
        p = np.column_stack([r * np.cos(a), r * np.sin(a)]) * (1 + 0.02 * rng.uniform(-1, 1, (len(a), 1)))
        i0 = sum(len(q) for q in pts)
        seg += [(i0 + j, i0 + (j + 1) % len(p)) for j in range(len(p))]
        pts.append(p)
    i0 = sum(len(q) for q in pts)
    r_in = radii[-1] * 0.3
    pts.append(np.array([[-r_in, 0.0], [0.0, r_in * 0.5], [r_in, 0.1]]))  # a dangling line in the innermost
    seg += [(i0, i0 + 1), (i0 + 1, i0 + 2)]
    if variant == "twice":
        seg += seg[-len(pts[-2]) - 2:-2]
    pts.append(rng.uniform(-12, 12, (int(rng.integers(0, 30)), 2)))
    if variant == "through":  # an outer square, and a point on its lower side
        i0 = sum(len(q) for q in pts)
        pts.append(np.array([[-20.0, -20.0], [20.0, -20.0], [20.0, 20.0], [-20.0, 20.0], [0.0, -20.0]]))
        seg += [(i0 + j, i0 + (j + 1) % 4) for j in range(4)]
    return np.vstack(pts), np.array(seg, np.int64)


@pytest.mark.parametrize("variant", ["plain", "through", "twice"])
def test_face_triangulation_is_pythoncdts_own(variant, monkeypatch):
    """The triangles of odd depth, found here, are those pythoncdt's erase_outer_triangles_and_holes
    keeps, in the same order with the same neighbours; where a point splits a segment, or a segment is
    given twice, the rule is pythoncdt's own."""
    from contourdtm.faces import cdt as faces_module

    _cdt, odd = faces_module.triangulate, faces_module._odd_depth
    paths = []
    monkeypatch.setattr(faces_module, "_odd_depth", lambda *a: paths.append(odd(*a) is not None) or odd(*a))
    rng = np.random.default_rng(7)
    for _ in range(80):
        pts, seg = _rings_face(rng, int(rng.integers(1, 5)), variant)
        d = cKDTree(pts).query(pts, k=2)[0][:, 1]
        if d.min() < 1e-6:
            continue  # coinciding points: not a face
        try:
            ref = _cdt_by_pythoncdt(pts, seg)
        except RuntimeError:  # rings of close radii that cross: not a face either
            continue
        simp, nb = _cdt(pts, seg, holes=True)
        assert np.array_equal(simp, ref[0]) and np.array_equal(nb, ref[1])
    # the depths found here for a plain face, pythoncdt's own for the others
    plain = variant == "plain"
    assert len(paths) > 30 and all(paths) == plain and any(paths) == plain


def _tied(pts, tri):
    """Whether each triangle has a fourth of the points exactly on its circumcircle (exact arithmetic)."""
    from fractions import Fraction

    tree = cKDTree(pts)
    out = []
    for t in tri:
        a, b, c = (pts[i] for i in t)
        ax, ay, bx, by, cx, cy = (Fraction(float(v)) for v in (*a, *b, *c))
        d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        ux = ((ax * ax + ay * ay) * (by - cy) + (bx * bx + by * by) * (cy - ay) + (cx * cx + cy * cy) * (ay - by)) / d
        uy = ((ax * ax + ay * ay) * (cx - bx) + (bx * bx + by * by) * (ax - cx) + (cx * cx + cy * cy) * (bx - ax)) / d
        r2 = (ax - ux) ** 2 + (ay - uy) ** 2
        near = tree.query_ball_point([float(ux), float(uy)], np.sqrt(float(r2)) * (1 + 1e-9) + 1e-12)
        out.append(any((Fraction(float(pts[j, 0])) - ux) ** 2 + (Fraction(float(pts[j, 1])) - uy) ** 2 == r2
                       for j in near if j not in t))
    return np.array(out, bool)


def _halves_case(seed, spots=False):
    """Contours of a random tilted surface of hills, continued beyond the frame (many lines from box to
    box), with spot heights if asked. Returns (contours, samples, box, spacing, spots)."""
    from conftest import contour_surface

    rng = np.random.default_rng(seed)
    c = rng.uniform(5, 45, (4, 2))
    h = rng.uniform(-20, 20, 4)
    tilt = rng.uniform(0.3, 1, 2) * rng.choice([-1, 1], 2)  # contours across the map, from box to box

    def f(x, y):
        z = tilt[0] * x + tilt[1] * y
        for (cx, cy), hh in zip(c, h):
            z = z + hh * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 60.0)
        return z

    geoms, levels, frame = contour_surface(f, 60, 50.0, 2.0)
    cs = from_lines(geoms, levels)
    s = sample_contours(cs, 1.0)
    s, box, spacing, _ = close_beyond_frame(cs, s, local_frame(cs, frame), 1.0)
    sp = None
    if spots:
        xy = rng.uniform(1, 49, (20, 2)) - cs.origin
        sp = (xy, f(*(xy + cs.origin).T))
    return cs, s, box, spacing, sp


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), spots=st.booleans())
def test_whole_map_in_two_halves_is_the_whole_maps_triangulation(monkeypatch, seed, spots):
    """Divided along a contour from box to box, the halves' triangulations joined are the whole map's:
    the same triangles (where they differ, four points or more lie on one circle, and either choice is
    Delaunay), the same constrained edges and the same faces; neighbours across the divide joined."""
    import contourdtm.faces.decomposition as faces_module

    cs, s, box, spacing, sp = _halves_case(seed, spots)
    joined = []
    with monkeypatch.context() as m:  # (one context per example)
        real = faces_module._joined
        m.setattr(faces_module, "_joined", lambda *a: joined.append(real(*a)) or joined[-1])
        m.setattr(faces_module, "SPLIT_POINTS", 0)
        two = decompose(cs, s, box, spacing, spots=sp)
        assert len(joined) == 1 and joined[0] is not None  # divided
        serial = decompose(cs, s, box, spacing, spots=sp, jobs=1)  # the halves one after the other: the same
        for name in ("points", "simplices", "neighbors", "constrained", "face"):
            np.testing.assert_array_equal(getattr(serial, name), getattr(two, name))
        m.setattr(faces_module, "SPLIT_POINTS", np.inf)
        one = decompose(cs, s, box, spacing, spots=sp)
        assert len(joined) == 2
    # the same points (the faces refined in another order append their splits in another order; a
    # segment between two faces is split by each, in each), numbered by place
    o1, o2 = np.lexsort(one.points.T), np.lexsort(two.points.T)
    np.testing.assert_array_equal(one.points[o1], two.points[o2])
    np.testing.assert_array_equal(one.line[o1], two.line[o2])
    assert len(one.simplices) == len(two.simplices)
    pts, place = np.unique(one.points, axis=0, return_inverse=True)
    one = dataclasses.replace(one, simplices=place.ravel()[one.simplices])
    two = dataclasses.replace(two, simplices=np.unique(two.points, axis=0, return_inverse=True)[1].ravel()[
        two.simplices])
    key = lambda f: set(map(tuple, np.sort(f.simplices, axis=1).tolist()))  # noqa: E731
    only_one, only_two = key(one) - key(two), key(two) - key(one)
    assert len(only_one) == len(only_two) < 0.01 * len(one.simplices)
    for tri in (only_one, only_two):
        assert _tied(pts, np.array(sorted(tri), np.int64).reshape(-1, 3)).all()

    def constrained(f):
        t, k = np.nonzero(f.constrained)
        return set(map(tuple, np.sort(np.c_[f.simplices[t, (k + 1) % 3], f.simplices[t, (k + 2) % 3]], 1).tolist()))

    def faces(f):
        return {frozenset(np.unique(f.simplices[f.face == i]).tolist()) for i in range(f.n_faces)}

    assert constrained(one) == constrained(two)
    assert faces(one) == faces(two) and one.n_faces == two.n_faces
    for f in (one, two):  # each neighbour holds the side it is across
        t, k = np.nonzero(f.neighbors >= 0)
        a, b = f.simplices[t, (k + 1) % 3], f.simplices[t, (k + 2) % 3]
        u = f.simplices[f.neighbors[t, k]]
        assert ((u == a[:, None]).any(1) & (u == b[:, None]).any(1)).all()
    np.testing.assert_array_equal(np.sort(one.face_lo), np.sort(two.face_lo))


def test_no_contour_from_box_to_box_triangulates_the_whole_map(monkeypatch, nested):
    """Rings only: nothing divides the map, which is triangulated whole."""
    import contourdtm.faces.decomposition as faces_module

    geoms, ref = nested
    monkeypatch.setattr(faces_module, "SPLIT_POINTS", 0)
    cs = from_lines(geoms, [1.0, 2.0])
    s = sample_contours(cs, 0.5)
    assert faces_module._divide(*_divide_args(cs, s, local_frame(cs, (0, 0, 10, 10)), 0.5)) is None
    f = decompose(cs, s, local_frame(cs, (0, 0, 10, 10)), 0.5)
    for name in ("points", "simplices", "neighbors", "face"):
        np.testing.assert_array_equal(getattr(f, name), getattr(ref[2], name))


def _divide_args(cs, s, frame, spacing):
    """What decompose gives _divide (without spot heights)."""
    from contourdtm.faces.frame import frame_points

    xy = s.xy.copy()
    fxy, fseg = frame_points(xy, frame, spacing)
    line = np.r_[s.line, np.full(len(fxy), FRAME)]
    return (np.vstack([xy, fxy]), np.vstack([s.seg, fseg]),
            np.r_[np.zeros(len(s.seg), bool), np.ones(len(fseg), bool)], line, cs)


@pytest.mark.parametrize("where", ["in one half", "across the divide"])
@pytest.mark.parametrize("split", [False, True])
def test_crossing_contours_are_refused_whether_divided_or_not(monkeypatch, split, where):
    """Contours that cross are reported as where they cross, with the map divided or not."""
    import contourdtm.faces.decomposition as faces_module

    monkeypatch.setattr(faces_module, "SPLIT_POINTS", 0 if split else np.inf)
    called = []
    real = faces_module._triangulated
    monkeypatch.setattr(faces_module, "_triangulated",
                        lambda *a, half=None: called.append(half is not None) or real(*a, half=half))
    divide = shapely.LineString([(3.5, 0), (4, 6), (3.7, 10)])
    if where == "in one half":
        a, b = shapely.LineString([(0.5, 1), (2.6, 4.3)]), shapely.LineString([(0.5, 4), (2.5, 1)])
    else:
        a, b = shapely.LineString([(1, 8), (3, 8)]), shapely.LineString([(3, 5), (5.5, 5.5)])
    at = shapely.get_coordinates(shapely.intersection(b, divide if where != "in one half" else a))[0]
    cs = from_lines([divide, a, b], [2.0, 1.0, 3.0])
    s = sample_contours(cs, 0.5)
    with pytest.raises(InputError, match="contours cross") as e:
        decompose(cs, s, local_frame(cs, (0, 0, 10, 10)), 0.5)
    assert any(called) == split
    assert np.hypot(*(np.asarray(e.value.xy) - at)) < 0.2
