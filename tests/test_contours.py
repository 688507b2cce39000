"""The contours package: from_lines (cleaning and refusing input), detect_interval,
sample_contours, clip_contours, snap_gaps."""
import logging

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import contourdtm
from contourdtm import InputError, detect_interval, from_lines
from contourdtm.contours import clip_contours, extend_to_frame, refine_samples, sample_contours, snap_gaps
from contourdtm.contours.types import SLIT_WIDTH
from contourdtm.contours.sampling import _any_within, _feature_size, _subdivide

MERGED = "duplicate or near-duplicate consecutive vertices merged"


def square(x0, y0, s, z=None):
    c = [(x0, y0), (x0 + s, y0), (x0 + s, y0 + s), (x0, y0 + s), (x0, y0)]
    if z is not None:
        c = [(x, y, z) for x, y in c]
    return shapely.LineString(c)


# --------------------------------------------------------------- from_lines

def test_flat_arrays_and_local_origin():
    a = shapely.LineString([(500000.5, 5000000.25), (500010.0, 5000002.0), (500020.0, 5000001.0)])
    b = shapely.LineString([(500001.0, 5000010.0), (500002.0, 5000011.0)])
    cs = from_lines([a, b], [10.0, 20.0])
    assert cs.n_lines == 2 and cs.n_vertices == 5
    np.testing.assert_array_equal(cs.offsets, [0, 3, 5])
    np.testing.assert_array_equal(cs.levels, [10.0, 20.0])
    np.testing.assert_array_equal(cs.fids, [0, 1])
    np.testing.assert_array_equal(cs.origin, [500000.0, 5000000.0])  # lower left, rounded down
    np.testing.assert_array_equal(cs.coords[0], [0.5, 0.25])
    np.testing.assert_array_equal(cs.line_of_vertex(), [0, 0, 0, 1, 1])
    assert cs.bounds() == (500000.5, 5000000.25, 500020.0, 5000011.0)
    back = cs.geometries()
    assert shapely.equals_exact(back[0], a, 0) and shapely.equals_exact(back[1], b, 0)
    assert cs.repairs == {}


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_level_is_refused_naming_the_feature(bad):
    geoms = [shapely.LineString([(0, 0), (1, 0)]), shapely.LineString([(2, 3), (4, 5)])]
    with pytest.raises(InputError, match=r"level is missing or not a finite number.*feature 8.*\(2\.000, 3\.000\)") as e:
        from_lines(geoms, [1.0, bad], fids=[7, 8])
    assert e.value.fid == 8
    assert isinstance(e.value, ValueError) and isinstance(e.value, contourdtm.ContourDTMError)


def test_nan_level_default_fid_is_the_index():
    geoms = [shapely.LineString([(0, 0), (1, 0)])] * 3
    with pytest.raises(InputError, match="feature 2"):
        from_lines(geoms, [1.0, 2.0, float("nan")])


def test_wrong_number_of_levels_and_no_lines_and_non_lines_are_refused():
    line = shapely.LineString([(0, 0), (1, 0)])
    with pytest.raises(InputError, match="2 levels for 1 lines"):
        from_lines([line], [1.0, 2.0])
    with pytest.raises(InputError, match="no line features"):
        from_lines([], [])
    with pytest.raises(InputError, match="not a line geometry.*feature 1"):
        from_lines([line, shapely.Point(0, 0)], [1.0, 2.0])
    with pytest.raises(InputError, match="no usable line"):
        from_lines([shapely.LineString([(0, 0), (0, 0)])], [1.0])


def test_duplicate_consecutive_vertices_are_merged_and_reported():
    line = shapely.LineString([(0, 0), (1, 0), (1, 0), (2, 0), (2, 1), (2, 1), (2, 1)])
    cs = from_lines([line], [5.0])
    np.testing.assert_array_equal(cs.coords, [[0, 0], [1, 0], [2, 0], [2, 1]])
    assert cs.repairs == {MERGED: 3}
    assert not cs.closed[0]


def test_near_duplicate_vertices_are_merged_but_close_ones_kept():
    line = shapely.LineString([(0, 0), (1, 0), (1 + 1e-9, 0), (2, 0), (2 + 1e-4, 0)])
    cs = from_lines([line], [5.0])
    np.testing.assert_array_equal(cs.coords[:, 0], [0, 1, 2, 2 + 1e-4])
    assert cs.repairs == {MERGED: 1}


def test_closed_ring_detection():
    ring = square(0, 0, 10)
    open_line = shapely.LineString([(0, 20), (10, 20), (10, 30)])
    cs = from_lines([ring, open_line, shapely.LinearRing([(20, 0), (30, 0), (30, 10)])], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(cs.closed, [True, False, True])
    # the closing vertex is not repeated: 4 + 3 + 3 vertices
    np.testing.assert_array_equal(np.diff(cs.offsets), [4, 3, 3])
    assert cs.repairs == {}
    # segments wrap around the rings
    seg = cs.segments()
    assert len(seg) == 4 + 2 + 3
    np.testing.assert_array_equal(seg[:4], [[0, 1], [1, 2], [2, 3], [3, 0]])
    # and the geometries close them again
    assert cs.geometries()[0].is_ring


def same_ring(coords, expected):
    """``coords`` is ``expected`` up to where the ring starts."""
    expected = np.asarray(expected, dtype=float)
    if len(coords) != len(expected):
        return False
    return any(np.array_equal(np.roll(coords, -k, axis=0), expected) for k in range(len(coords)))


def test_ring_with_duplicate_first_vertex_is_repaired():
    line = shapely.LineString([(0, 0), (0, 0), (1, 0), (1, 1), (0, 1), (0, 0)])
    cs = from_lines([line], [1.0])
    assert cs.closed[0]
    assert same_ring(cs.coords, [[0, 0], [1, 0], [1, 1], [0, 1]]), cs.coords
    assert cs.repairs == {MERGED: 1}


def test_ring_with_duplicate_closing_vertex_is_repaired():
    line = shapely.LineString([(0, 0), (1, 0), (1, 1), (0, 1), (0, 0), (0, 0)])
    cs = from_lines([line], [1.0])
    assert cs.closed[0]
    assert same_ring(cs.coords, [[0, 0], [1, 0], [1, 1], [0, 1]]), cs.coords
    assert cs.repairs.get(MERGED) == 1


def test_build_tin_accepts_ring_with_duplicate_closing_vertex():
    line = shapely.LineString([(2, 2), (8, 2), (8, 8), (2, 8), (2, 2), (2, 2)])
    contourdtm.build_tin([line], [1.0], frame=(0, 0, 10, 10), spacing=1.0)


def test_multilinestring_parts_become_lines_of_one_feature():
    m = shapely.MultiLineString([[(0, 0), (1, 0)], [(0, 1), (1, 1), (1, 2)]])
    other = shapely.LineString([(5, 5), (6, 6)])
    cs = from_lines([m, other], [3.0, 4.0], fids=[10, 20])
    assert cs.n_lines == 3
    np.testing.assert_array_equal(cs.offsets, [0, 2, 5, 7])
    np.testing.assert_array_equal(cs.levels, [3.0, 3.0, 4.0])
    np.testing.assert_array_equal(cs.fids, [10, 10, 20])


def test_3d_lines_without_levels_use_z():
    cs = from_lines([shapely.LineString([(0, 0, 5), (1, 0, 5), (1, 1, 5)]), square(3, 3, 1, z=7.5)])
    np.testing.assert_array_equal(cs.levels, [5.0, 7.5])
    np.testing.assert_array_equal(cs.closed, [False, True])
    assert cs.coords.shape == (3 + 4, 2)
    # explicit levels win over Z
    cs = from_lines([shapely.LineString([(0, 0, 5), (1, 0, 5)])], [9.0])
    np.testing.assert_array_equal(cs.levels, [9.0])


def test_3d_line_with_varying_z_or_2d_line_without_levels_is_refused():
    with pytest.raises(InputError, match="not one finite level.*feature 1"):
        from_lines([shapely.LineString([(0, 0, 5), (1, 0, 5)]), shapely.LineString([(0, 1, 5), (1, 1, 6)])])
    with pytest.raises(InputError, match="no elevation.*feature 0"):
        from_lines([shapely.LineString([(0, 0), (1, 0)])])


def test_empty_lines_are_skipped_and_a_line_of_one_point_is_kept_as_a_vertex(pkg_log):
    # issue 31 (f): nothing the user gave is dropped: a line or ring too small to triangulate is a vertex
    # at its level (the pipeline makes it a spot height)
    geoms = [None, shapely.LineString(), shapely.LineString([(0, 0), (1, 0)]), shapely.LineString([(3, 3), (3, 3)])]
    cs = from_lines(geoms, [1.0, 2.0, 3.0, 4.0])
    assert cs.n_lines == 1
    np.testing.assert_array_equal(cs.fids, [2])
    np.testing.assert_array_equal(cs.levels, [3.0])
    assert cs.repairs == {"empty geometries skipped": 2, "rings kept as a thin ring or a vertex at their level": 1}
    (r,) = cs.log
    assert (r.kind, r.fid, r.x, r.y, r.level) == ("ring", 3, 3.0, 3.0, 4.0)
    warned = [r.getMessage() for r in pkg_log.records if r.levelno == logging.WARNING]
    assert any("kept as a vertex or a thin ring" in m and "3" in m for m in warned), warned


def test_a_ring_collapsed_to_a_segment_is_kept_as_a_thin_ring_around_it():
    sliver = shapely.LineString([(0, 0), (0, 50), (1e-9, 50), (1e-9, 0), (0, 0)])
    cs = from_lines([sliver, shapely.LineString([(-10, -10), (10, -10)])], [5.0, 0.0])
    assert cs.n_lines == 2 and cs.closed.tolist() == [True, False]
    (r,) = cs.log
    assert r.kind == "ring" and r.change == pytest.approx(2 * SLIT_WIDTH * 50)
    ring = shapely.Polygon(cs.coords[cs.offsets[0]:cs.offsets[1]] + cs.origin)
    assert ring.is_valid and ring.area > 0
    assert shapely.hausdorff_distance(ring.boundary, shapely.LineString([(0, 0), (0, 50)])) <= SLIT_WIDTH * 50 + 1e-9


def test_a_slit_within_another_slit_stays_within_it():
    """Generalisation collapsed two nested rings of different levels onto one line (topobathy,
    Douglas-Peucker of a cell): the thin rings are nested, apart, not crossing."""
    inner = shapely.LineString([(0, 20), (0, 45), (0, 20)])
    outer = shapely.LineString([(0, 5), (0, 53), (0, 5)])
    cs = from_lines([outer, inner], [400.0, 300.0])
    a, b = (shapely.Polygon(cs.coords[cs.offsets[k]:cs.offsets[k + 1]]) for k in (0, 1))
    assert cs.closed.all() and a.contains(b) and shapely.distance(a.boundary, b.boundary) > 0


# ----------------------------------------------------------- detect_interval

@pytest.mark.parametrize("levels, expected", [
    ([100, 110, 120, 130, 135, 100, 120], 10.0),
    ([130, 100, 110, 120], 10.0),  # order does not matter
    ([0.1, 0.2, 0.3, 0.4], 0.1),
    ([-20, -10, 0, 10, 15], 10.0),
])
def test_detect_interval(levels, expected):
    assert detect_interval(levels) == pytest.approx(expected, abs=1e-12)


def test_detect_interval_single_level_is_nan():
    assert np.isnan(detect_interval([5.0, 5.0, 5.0]))


# ----------------------------------------------------------- sample_contours

def _sample_case():
    geoms = [shapely.LineString([(0, 0), (10, 0), (10, 3.5), (10.2, 3.6)]), square(20, 0, 7),
             shapely.LineString([(0, 20), (0.5, 20)])]
    return from_lines(geoms, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("spacing", [0.3, 1.0, 2.5, 100.0])
def test_sample_keeps_input_vertices_first_and_bounds_segment_length(spacing):
    cs = _sample_case()
    s = sample_contours(cs, spacing)
    assert s.n_vertices == cs.n_vertices
    np.testing.assert_array_equal(s.xy[:cs.n_vertices], cs.coords)
    np.testing.assert_array_equal(s.line[:cs.n_vertices], cs.line_of_vertex())
    length = np.hypot(*(s.xy[s.seg[:, 1]] - s.xy[s.seg[:, 0]]).T)
    assert length.max() <= spacing * (1 + 1e-12)
    assert length.min() > 0
    # segments stay on their line, and the sample of a line is one chain
    # (a ring: one cycle) through all its points
    np.testing.assert_array_equal(s.line[s.seg[:, 0]], s.line[s.seg[:, 1]])
    for li in range(cs.n_lines):
        pts = np.flatnonzero(s.line == li)
        segs = s.seg[s.line[s.seg[:, 0]] == li]
        assert len(segs) == len(pts) - (0 if cs.closed[li] else 1)
        deg = np.bincount(segs.ravel(), minlength=len(s.xy))[pts]
        assert (deg == 2).sum() == len(pts) - (0 if cs.closed[li] else 2)
    # densification points lie on the input segments, evenly
    total_in = sum(shapely.length(g) for g in cs.geometries())
    assert length.sum() == pytest.approx(total_in, rel=1e-12)


def test_sample_points_follow_each_segment_in_order():
    cs = from_lines([shapely.LineString([(0, 0), (10, 0)])], [1.0])
    s = sample_contours(cs, 3.0)  # 10 / 3 -> 4 pieces of 2.5
    np.testing.assert_allclose(s.xy[:, 0], [0, 10, 2.5, 5, 7.5])
    np.testing.assert_array_equal(s.seg, [[0, 2], [2, 3], [3, 4], [4, 1]])


# ------------------------------------------------------------ clip_contours

def test_clip_keeps_lines_inside_unchanged_and_reports_the_cut(pkg_log):
    ring = square(3, 3, 4)
    inner = square(4, 4, 2)
    across = shapely.LineString([(-1, 1), (5, 1.5), (11, 1)])
    outside = shapely.LineString([(20, 20), (30, 30)])
    cs = from_lines([ring, across, inner, outside], [2.0, 1.0, 3.0, 4.0])
    out = clip_contours(cs, (0, 0, 10, 10))
    assert "clipped" in pkg_log.text
    np.testing.assert_array_equal(out.levels, [2.0, 1.0, 3.0])
    np.testing.assert_array_equal(out.closed, [True, False, True])
    np.testing.assert_array_equal(out.coords[:4] + out.origin, cs.coords[:4] + cs.origin)
    np.testing.assert_array_equal(out.coords[7:] + out.origin, cs.coords[7:11] + cs.origin)
    c = out.coords[4:7] + out.origin
    assert c[0, 0] == 0 and c[-1, 0] == 10 and c[1].tolist() == [5, 1.5]
    assert out.repairs["vertices outside the frame clipped"] == 4
    assert out.repairs["lines wholly outside the frame dropped"] == 1


def test_clip_is_identity_when_all_inside():
    cs = _sample_case()
    assert clip_contours(cs, (-1, -1, 100, 100)) is cs


def test_lines_of_one_level_meeting_end_to_end_are_joined():
    a = shapely.LineString([(0, 5), (5, 6)])
    b = shapely.LineString([(5, 6), (10, 5)])
    c = shapely.LineString([(0, 8), (10, 8)])
    cs = from_lines([a, b, c], [1.0, 1.0, 2.0], fids=[7, 3, 9])
    assert cs.n_lines == 2 and sorted(cs.fids.tolist()) == [3, 9]
    assert cs.repairs == {"lines of one level that meet end to end joined": 1}
    assert cs.n_vertices == 5  # the shared end once
    # a ring cut in two halves becomes one closed ring
    r = from_lines([shapely.LineString([(2, 2), (8, 2), (8, 8)]), shapely.LineString([(8, 8), (2, 8), (2, 2)])],
                   [5.0, 5.0])
    assert r.n_lines == 1 and r.closed[0] and r.n_vertices == 4
    # lines of different levels that share an end are not joined (and are refused later)
    d = from_lines([a, b], [1.0, 2.0])
    assert d.n_lines == 2 and not d.repairs


def test_three_lines_meeting_at_a_point_are_refused():
    p = (5, 5)
    lines = [shapely.LineString([(0, 5), p]), shapely.LineString([p, (10, 5)]), shapely.LineString([p, (5, 10)])]
    with pytest.raises(InputError, match=r"touch.*\(5\.000, 5\.000\)"):
        contourdtm.build_tin(lines, [1.0, 1.0, 1.0], frame=(0, 0, 10, 10), spacing=0.5)


# ---------------------------------------------------------------- snap_gaps

SNAPPED = "gaps between line ends of one level snapped shut (<= 1)"
FRAME = (0, 0, 20, 20)


def _halves():
    """Two halves of a ring around (10, 10), with a 0.5 gap at both joins."""
    a = shapely.LineString([(5, 5), (15, 5), (15, 15)])
    b = shapely.LineString([(14.5, 15), (5, 15), (5, 5.5)])
    return a, b


def test_snap_gaps_closes_two_halves_into_one_ring_keeping_every_vertex(pkg_log):
    a, b = _halves()
    cs = from_lines([a, b], [5.0, 5.0], fids=[12, 15])
    out = snap_gaps(cs, 1.0, FRAME)
    assert out.n_lines == 1 and out.closed[0] and out.fids.tolist() == [12] and out.levels.tolist() == [5.0]
    got = out.coords + out.origin
    expected = shapely.get_coordinates([a, b])
    assert len(got) == len(expected)
    assert {tuple(p) for p in got} == {tuple(p) for p in expected}  # exact coordinates, none moved
    assert out.repairs == {SNAPPED: 2}
    joins = [r.getMessage() for r in pkg_log.records if "snapped a gap" in r.getMessage()]
    assert len(joins) == 2 and all("features 12 and 15" in m and "0.5" in m and "level 5" in m for m in joins)
    assert any("(14.750, 15.000)" in m for m in joins) and any("(5.000, 5.250)" in m for m in joins)


def test_snap_gaps_closes_a_line_with_its_own_ends_close():
    line = shapely.LineString([(5, 5), (15, 5), (15, 15), (5, 15), (5, 5.3)])
    out = snap_gaps(from_lines([line], [1.0]), 1.0, FRAME)
    assert out.n_lines == 1 and out.closed[0] and out.n_vertices == 5
    assert out.repairs == {SNAPPED: 1}


def test_snap_gaps_leaves_gaps_wider_than_the_tolerance_and_tolerance_zero():
    cs = from_lines(list(_halves()), [5.0, 5.0])
    assert snap_gaps(cs, 0.4, FRAME) is cs
    assert snap_gaps(cs, 0.0, FRAME) is cs
    assert snap_gaps(cs, -1.0, FRAME) is cs


def test_snap_gaps_does_not_join_ends_of_different_levels():
    cs = from_lines(list(_halves()), [5.0, 6.0])
    assert snap_gaps(cs, 1.0, FRAME) is cs


def test_snap_gaps_does_not_join_ends_on_the_frame():
    a = shapely.LineString([(0, 5), (10, 5), (10, 0)])
    b = shapely.LineString([(0, 5.5), (10.5, 5.5), (10.5, 0)])
    cs = from_lines([a, b], [1.0, 1.0])
    assert snap_gaps(cs, 1.0, (0, 0, 20, 20)) is cs
    # the default frame is the contours' bounds: these ends are on it too
    assert snap_gaps(cs, 1.0) is cs


def test_snap_gaps_does_not_join_across_another_contour():
    a = shapely.LineString([(5, 10), (9.6, 10)])
    b = shapely.LineString([(10.4, 10), (15, 10)])
    wall = shapely.LineString([(10, 5), (10, 15)])
    cs = from_lines([a, b, wall], [1.0, 1.0, 2.0])
    assert snap_gaps(cs, 1.0, FRAME) is cs
    # without the other contour they are joined
    out = snap_gaps(from_lines([a, b], [1.0, 1.0]), 1.0, FRAME)
    assert out.n_lines == 1 and not out.closed[0] and out.n_vertices == 4


def test_snap_gaps_takes_the_nearest_end_once_and_counts_the_joins():
    a = shapely.LineString([(2, 10), (9.5, 10)])
    near = shapely.LineString([(10, 10), (18, 10)])
    far = shapely.LineString([(9.5, 10.8), (9.5, 18)])
    other = [shapely.LineString([(2, 2), (9, 2)]), shapely.LineString([(9.3, 2), (18, 2)])]
    cs = from_lines([a, far, near] + other, [1.0, 1.0, 1.0, 3.0, 3.0], fids=[4, 2, 3, 8, 7])
    out = snap_gaps(cs, 1.0, FRAME)
    assert out.repairs == {SNAPPED: 2}
    assert sorted(out.fids.tolist()) == [2, 3, 7]  # far is left; a and near join, keeping 3
    joined = out.geometries()[out.fids.tolist().index(3)]
    assert shapely.get_coordinates(joined).tolist() in ([[2, 10], [9.5, 10], [10, 10], [18, 10]],
                                                        [[18, 10], [10, 10], [9.5, 10], [2, 10]])
    # repairs of the input set are kept
    cs2 = from_lines([shapely.LineString([(2, 10), (9.5, 10), (9.5, 10)]), near], [1.0, 1.0])
    assert snap_gaps(cs2, 1.0, FRAME).repairs == {MERGED: 1, SNAPPED: 1}


def test_snap_gaps_is_deterministic():
    a, b = _halves()
    geoms = [a, b, shapely.LineString([(1, 1), (3, 1)]), shapely.LineString([(3.4, 1), (3.4, 3)])]
    cs = from_lines(geoms, [5.0, 5.0, 1.0, 1.0])
    r1, r2 = snap_gaps(cs, 1.0, FRAME), snap_gaps(cs, 1.0, FRAME)
    for f in ("coords", "offsets", "levels", "fids", "closed", "origin"):
        np.testing.assert_array_equal(getattr(r1, f), getattr(r2, f))
    assert r1.repairs == r2.repairs == {SNAPPED: 3}


# --------------------------------------------------------------------------- ends short of the frame

FRAME = (0.0, 0.0, 100.0, 100.0)


def test_extend_to_frame_continues_a_line_straight_to_the_frame():
    # a line traced from a grid stops half a cell inside the frame, at both ends
    cs = from_lines([shapely.LineString([(2.5, 10.0), (50.0, 30.0), (97.5, 50.0)])], [10.0])
    out = extend_to_frame(cs, 5.0, FRAME)
    c = out.coords + out.origin
    assert out.n_vertices == 5
    np.testing.assert_allclose(c[[0, -1]], [[0.0, 10.0 - 2.5 * 20 / 47.5], [100.0, 50.0 + 2.5 * 20 / 47.5]])
    # every input vertex kept, in order
    np.testing.assert_allclose(c[1:-1], cs.coords + cs.origin)
    assert out.repairs["line ends within 5 of the frame extended to it"] == 2


def test_extend_to_frame_takes_the_nearest_frame_point_for_a_line_along_the_frame():
    cs = from_lines([shapely.LineString([(50.0, 10.0), (60.0, 98.0), (90.0, 99.0)])], [10.0])
    out = extend_to_frame(cs, 2.0, FRAME)
    c = out.coords + out.origin
    np.testing.assert_allclose(c[-1], [90.0, 100.0])  # straight on would be 30 m away
    np.testing.assert_allclose(c[0], [50.0, 10.0])     # far from the frame: left alone


def test_extend_to_frame_leaves_far_ends_ends_on_the_frame_and_blocked_ends():
    far = shapely.LineString([(10.0, 10.0), (50.0, 50.0)])
    on = shapely.LineString([(0.0, 60.0), (50.0, 70.0)])
    blocked = shapely.LineString([(97.0, 20.0), (60.0, 20.0)])
    wall = shapely.LineString([(98.5, 0.0), (98.5, 100.0)])  # another contour between the end and the frame
    cs = from_lines([far, on, blocked, wall], [10.0, 20.0, 30.0, 40.0])
    assert extend_to_frame(cs, 5.0, FRAME) is cs
    assert extend_to_frame(cs, 0.0, FRAME) is cs


def _traced_plane(stubs):
    """A plane traced by contourpy from the cell centres of a 80 x 80 grid of 5 m cells: every line stops
    half a cell inside the grid; with ``stubs``, each goes on to the frame perpendicular to it, as
    gdal_contour's do. Returns the contours, the grid and the plane at the cell centres."""
    import contourpy

    from contourdtm.grid import spec_from_bounds

    cell, n = 5.0, 80
    size = n * cell
    x = (np.arange(n) + 0.5) * cell
    X, Y = np.meshgrid(x, x[::-1])
    Z = 0.1 * X + 0.05 * Y

    def stub(p):  # the nearest point of the frame
        q = np.array(p, dtype=float)
        k = int(np.argmin([q[0], size - q[0], q[1], size - q[1]]))
        q[k // 2] = (0.0, size)[k % 2]
        return q

    gen = contourpy.contour_generator(X, Y, Z)
    lines, lv = [], []
    for L in np.arange(5.0, 60.0, 5.0):
        for ln in gen.lines(L):
            lines.append(shapely.LineString(np.vstack([stub(ln[0]), ln, stub(ln[-1])]) if stubs else ln))
            lv.append(L)
    return from_lines(lines, lv), spec_from_bounds((0, 0, size, size), cell), Z


def _plane_error(cs, spec, Z):
    """The largest error of the TIN of ``cs`` on the plane ``Z``, between its first and last contours
    (the corners beyond are extrapolated)."""
    tin = contourdtm.build_tin(cs, frame=spec.bounds, spacing=spec.resolution[0], interval=5.0)
    inner = (Z > 5) & (Z < 55)
    return np.abs(tin.grid(like=spec).values - Z)[inner].max()


def test_plane_traced_short_of_the_frame_is_replicated_up_to_it():
    # extended, the map's border is as good as its middle
    cs, spec, Z = _traced_plane(stubs=False)
    err = {name: _plane_error(c, spec, Z) for name, c in (("as traced", cs),
                                                            ("extended", extend_to_frame(cs, 5.0, spec.bounds)))}
    assert err["extended"] < 0.01 * 5.0 < err["as traced"], err


def test_extend_to_frame_straightens_a_tracers_stub():
    # gdal_contour: from the last cell centres (2.5 inside) straight out to the frame, perpendicular
    traced = [(2.5, 10.0), (50.0, 30.0), (97.5, 50.0)]
    cs = from_lines([shapely.LineString([(0.0, 10.0), *traced, (100.0, 50.0)])], [10.0])
    out = extend_to_frame(cs, 5.0, FRAME)
    c = out.coords + out.origin
    shift = 2.5 * 20 / 47.5
    np.testing.assert_allclose(c, [(0.0, 10.0 - shift), *traced, (100.0, 50.0 + shift)])
    assert out.repairs["stubs of at most 5 perpendicular to the frame straightened"] == 2
    frame = [r for r in out.log if r.kind == "frame"]
    assert len(frame) == 2 and all(abs(r.change - shift) < 1e-9 for r in frame)
    assert {(r.x, r.y) for r in frame} == {(0.0, 10.0), (100.0, 50.0)}  # located where the stubs ended


def test_extend_to_frame_leaves_lines_that_meet_the_frame_as_drawn():
    square = shapely.LineString([(0.0, 50.0), (50.0, 50.0), (100.0, 50.0)])  # perpendicular all along: no stub
    long_stub = shapely.LineString([(0.0, 20.0), (8.0, 20.0), (50.0, 40.0)])  # its last segment longer than 5
    blocked = shapely.LineString([(40.0, 0.0), (40.0, 2.0), (20.0, 12.0)])    # straight on (to (44, 0)) would
    wall = shapely.LineString([(41.0, 0.0), (48.0, 7.0)])                      # cross this line
    oblique = shapely.LineString([(70.0, 0.0), (70.5, 2.0), (80.0, 12.0)])    # not along the frame's normal
    cs = from_lines([square, long_stub, blocked, wall, oblique], [10.0, 20.0, 30.0, 40.0, 50.0])
    assert extend_to_frame(cs, 5.0, FRAME) is cs


def test_plane_traced_by_gdal_contour_is_replicated_up_to_the_frame():
    # kept, a stub lies off its level by the gradient times half a cell, and the frame's continuation
    # carries that along the frame; straightened, the border is as good as the middle
    cs, spec, Z = _traced_plane(stubs=True)
    err = {name: _plane_error(c, spec, Z) for name, c in (("with stubs", cs),
                                                            ("straightened", extend_to_frame(cs, 5.0, spec.bounds)))}
    assert err["straightened"] < 0.01 * 5.0 < err["with stubs"], err


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.0, 2.0))
def test_refine_samples_measures_again_only_what_changed(seed, min_piece):
    """refine_samples measures, after the first pass, only the new pieces and the segments a new sample
    came near: the same sample as measuring every segment at every pass."""
    rng = np.random.default_rng(seed)
    rings = []
    for _ in range(rng.integers(2, 6)):
        c, r = rng.uniform(20, 80, 2), rng.uniform(3, 30)
        t = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(5, 40)))
        rr = r * rng.uniform(0.6, 1.0, len(t))
        rings.append(shapely.LineString(np.column_stack([c[0] + rr * np.cos(t), c[1] + rr * np.sin(t)])))
    cs = from_lines(rings, np.arange(len(rings), dtype=float))
    s = sample_contours(cs, 4.0, adaptive=False)
    near = rng.random(len(s.seg)) < 0.8
    got, gflags = refine_samples(s, min_piece=min_piece, near=near)
    xy, line, seg, flags = s.xy, s.line, s.seg, near
    for _ in range(4):  # the reference: every segment measured at every pass
        fs = np.maximum(_feature_size(xy, line, seg)[0], min_piece / 0.9)
        fs[~flags] = np.inf
        n0 = len(xy)
        xy, line, seg, parent = _subdivide(xy, line, seg, 0.9 * fs, with_parent=True)
        flags = flags[parent]
        if len(xy) == n0:
            break
    np.testing.assert_array_equal(got.xy, xy)
    np.testing.assert_array_equal(got.seg, seg)
    np.testing.assert_array_equal(gflags, flags)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(0, 300), st.floats(0.0, 50.0), st.booleans())
def test_any_within_is_the_brute_force_answer(seed, npts, scale, clustered):
    """_any_within (refine_samples' check of the segments a new sample came near) says, for each row,
    whether some point lies within its radius: as a brute force does, except where a point is within
    1e-9 of the radius (it may then say near: a doubt only measures a segment again)."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-20, 120, (rng.integers(0, 200), 2))
    pts = rng.uniform(0, 100, (npts, 2))
    if clustered and npts:  # most points in a few tight clusters, or all at one place
        pts = pts[rng.integers(0, min(3, npts), npts)] + rng.normal(0, rng.choice([0.0, 0.5]), (npts, 2))
    radius = scale * rng.uniform(0, 1, len(xy))
    radius[rng.random(len(xy)) < 0.05] = np.inf
    radius[rng.random(len(xy)) < 0.05] = 0.0
    got = _any_within(xy, radius, pts)
    d2 = ((xy[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2)  # (rows, 0) without points: none is near
    exact = (d2 <= radius[:, None] ** 2).any(axis=1)
    doubt = (np.abs(d2 - radius[:, None] ** 2) <= 1e-8 * np.maximum(radius[:, None] ** 2, 1e-300)).any(axis=1)
    assert np.all(got[~doubt] == exact[~doubt])
    assert np.all(got[exact])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.1, 3.0), st.booleans())
def test_bounded_feature_size_is_exact_below_its_bound(seed, scale, clustered):
    """_feature_size with a bound per segment (a grid of the samples): every distance below the bound is
    the unbounded one (a KD tree's), and the radius it reports covers the k nearest samples or the bound;
    also where the samples crowd in a few tight clusters."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 100, (rng.integers(3, 400), 2))
    if clustered:
        xy = xy[rng.integers(0, 3, len(xy))] + rng.normal(0, 0.3, xy.shape)
    line = rng.integers(0, 5, len(xy))
    seg = rng.integers(0, len(xy), (rng.integers(1, 300), 2))
    bound = scale * rng.uniform(0, 20, len(seg))
    fs, kth = _feature_size(xy, line, seg)
    bfs, radius = _feature_size(xy, line, seg, bound=bound)
    below = fs < bound
    np.testing.assert_array_equal(bfs[below], fs[below])
    assert np.all((bfs == fs) | (bfs >= bound))
    assert np.all((radius == kth) | (radius >= bound))


# ---------------------------------------------------------------- separate_touches

def test_separate_touches_moves_each_vertex_into_its_own_turn():
    from contourdtm.contours import TOUCH_SHIFT, separate_touches

    left = shapely.LineString([(-10, 10), (0, 0), (-10, -10)])    # ">" with its tip at (0, 0)
    right = shapely.LineString([(10, 20), (0, 0), (10, -20)])     # "<", the same tip
    ring = shapely.LinearRing([(0, 0), (5, 30), (-5, 30)])        # a ring whose first vertex is there
    cs = from_lines([left, right], [5.0, 5.0])
    out = separate_touches(cs, [(0.0, 0.0)])
    assert out.repairs == {"vertices where contours of one level touched moved apart": 2}
    moved = out.coords + out.origin
    step = TOUCH_SHIFT * np.hypot(10, 10)
    np.testing.assert_allclose(moved[1], (-step, 0.0), atol=1e-12)                # towards (-10, 0)
    np.testing.assert_allclose(moved[4], (TOUCH_SHIFT * np.hypot(10, 20), 0.0), atol=1e-12)
    assert not shapely.intersects(*out.geometries())
    np.testing.assert_array_equal(np.delete(moved, [1, 4], axis=0), np.delete(cs.coords + cs.origin, [1, 4], axis=0))
    # a ring's vertex wraps: its neighbours are its last and its second
    r = separate_touches(from_lines([ring, right], [5.0, 5.0]), [(0.0, 0.0)])
    assert (r.coords + r.origin)[0, 1] > 0 and not shapely.intersects(*r.geometries())
    # left alone: a line that ends there, a vertex between collinear segments, a point at no vertex
    end = from_lines([shapely.LineString([(0, 0), (-10, 0)]), right], [5.0, 5.0])
    assert separate_touches(end, [(0.0, 0.0)]) is end
    straight = from_lines([shapely.LineString([(-10, 0), (0, 0), (10, 0)]),
                           shapely.LineString([(-10, 10), (0, 0), (10, 10)])], [5.0, 5.0])
    assert separate_touches(straight, [(0.0, 0.0)]).repairs == {
        "vertices where contours of one level touched moved apart": 1}  # only the "v" moves
    assert separate_touches(cs, [(3.0, 3.0)]) is cs


def _reference_clean_round(local, cidx, closed, tol):
    """One round of the cleaning as numpy arrays (the rule :func:`contourdtm.contours.cleaning._clean_marks`
    must agree with): vertices within ``tol`` of the one before, and spikes, of two adjacent the first."""
    n = len(local)
    start = np.r_[True, cidx[1:] != cidx[:-1]]
    end = np.r_[cidx[1:] != cidx[:-1], True]
    first, last = np.flatnonzero(start), np.flatnonzero(end)
    pstart, pend = np.repeat(first, last - first + 1), np.repeat(last, last - first + 1)
    ring = closed[cidx]
    i = np.arange(n)
    prev = np.where(start, np.where(ring, pend, -1), i - 1)
    nxt = np.where(end, np.where(ring, pstart, -1), i + 1)
    has_prev = prev >= 0
    step = np.full(n, np.inf)
    step[has_prev] = np.hypot(*(local[has_prev] - local[prev[has_prev]]).T)
    dup = has_prev & (step <= tol) & (prev != i)
    inner = has_prev & (nxt >= 0) & (prev != nxt) & ~dup
    u, w = local[i[inner]] - local[prev[inner]], local[nxt[inner]] - local[i[inner]]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = (u * w).sum(axis=1) / (np.hypot(*u.T) * np.hypot(*w.T))
    spike = np.zeros(n, bool)
    spike[i[inner]] = cos < -0.99999
    return dup, spike & ~np.r_[False, spike[:-1] & ~start[1:]]


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2 ** 32 - 1))
def test_clean_marks_match_the_vectorised_rule(seed):
    """Parts of 1-11 vertices on a coarse lattice (so repeats, back-turns and runs of spikes are
    common), open or closed: the one-pass kernel marks the same vertices as the numpy rule."""
    from contourdtm.contours.cleaning import _clean_marks

    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 6))
    cidx = np.repeat(np.arange(m), rng.integers(1, 12, m))
    local = rng.integers(0, 4, (len(cidx), 2)) * rng.choice([1.0, 0.5])
    local = local + rng.normal(0, 1e-3, local.shape) * (rng.random((len(cidx), 1)) < 0.3)
    closed = rng.random(m) < 0.5
    tol = float(rng.choice([0.0, 1e-3, 0.6]))
    dup, spike = _clean_marks(local, cidx.astype(np.int64), closed, tol)
    ref_dup, ref_spike = _reference_clean_round(local, cidx, closed, tol)
    np.testing.assert_array_equal(dup, ref_dup)
    np.testing.assert_array_equal(spike, ref_spike)
