"""The repairs of real contour maps (issue 31): one fixture per class, the repair and its location
asserted; the repaired map passes the checks and builds; ``strict`` refuses, located."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import contourdtm
from contourdtm.checks import FATAL, check_contours
from contourdtm.contours import from_lines
from contourdtm.errors import InputError
from contourdtm.pipeline import prepare_contours
from contourdtm.repair import CUT, classes_of, cut_apart, rebuild_levels, thin, untangle
from contourdtm.repair.thin import LATTICE

FRAME = (0.0, 0.0, 100.0, 100.0)


def ring(cx, cy, r, n=64, wobble=None):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rr = r + (wobble(t) if wobble is not None else 0)
    c = np.column_stack([cx + rr * np.cos(t), cy + rr * np.sin(t)])
    return shapely.LineString(np.vstack([c, c[:1]]))


def figure_eight():
    return shapely.LineString([(30, 50), (40, 60), (50, 50), (60, 40), (70, 50), (60, 60), (50, 50), (40, 40), (30, 50)])


def prepared(geoms, levels, tol=4.0):
    cs = prepare_contours(from_lines(geoms, levels), FRAME, snap_tolerance=1.0, repair_tolerance=tol)
    assert not [p for p in check_contours(cs, frame=FRAME) if p.kind in FATAL]
    return cs


def test_a_figure_eight_is_split_into_two_rings_at_its_crossing():
    cs = prepared([ring(50, 50, 40), figure_eight()], [10.0, 20.0])
    assert cs.n_lines == 3 and cs.closed.all()
    (r,) = [r for r in cs.log if r.kind == "self"]
    assert (r.fid, r.x, r.y, r.level) == (1, 50.0, 50.0, 20.0)
    # each lobe is a ring of its own, with its vertices
    lobes = sorted(shapely.Polygon(shapely.get_coordinates(g)).area for g in cs.geometries()[cs.levels == 20])
    assert lobes == pytest.approx([200.0, 200.0], rel=1e-3)  # less the hair the touch is moved apart by


def test_a_noise_loop_smaller_than_the_tolerance_is_dropped_and_reported():
    c = shapely.get_coordinates(ring(50, 50, 30))[:-1]
    c = np.vstack([c[:10], [c[10] + [1.5, 0.3]], [c[10] + [1.0, -0.8]], [c[9] + [-0.2, 0.6]], c[11:], c[:1]])
    cs = prepared([ring(50, 50, 40), shapely.LineString(c)], [10.0, 20.0], tol=4.0)
    dropped = [r for r in cs.log if r.kind == "self" and "dropped" in r.message]
    assert len(dropped) >= 1 and all(0 < r.change < 4.0 for r in dropped)
    assert (cs.levels == 20).sum() == 1  # the line goes on, a simple ring


def test_lines_of_one_level_that_touch_inside_segments_are_re_paired_and_moved_apart():
    cs = prepared([ring(50, 50, 45), ring(35, 50, 10, n=4), ring(55, 50, 10, n=4)], [10.0, 20.0, 20.0])
    touch = [r for r in cs.log if r.kind == "touch"]
    assert all(r.x == pytest.approx(45.0) and r.y == pytest.approx(50.0) for r in touch)
    assert {r.fid for r in touch} | {r.other for r in touch} - {None} == {1, 2}
    # the rings touch at a vertex where they are paired already: moved apart, not re-paired
    assert not [r for r in touch if "re-paired" in r.message]
    assert (cs.levels == 20).sum() == 2


def test_rebuilding_the_levels_again_changes_nothing_and_says_nothing():
    """Lines of one level left touching where they are paired (a saddle's two lines) come out of the
    rebuild as they went in: no record, the same set, however often it runs."""
    two = from_lines([ring(50, 50, 45), ring(35, 50, 10, n=4), ring(55, 50, 10, n=4)], [10.0, 20.0, 20.0])
    once = rebuild_levels(two, 4.0)
    assert once is two and not once.log
    eight = from_lines([ring(50, 50, 45), figure_eight()], [10.0, 20.0])
    once = rebuild_levels(eight, 4.0)
    assert once is not eight and once.log
    assert rebuild_levels(once, 4.0) is once


def test_a_stretch_shared_by_two_lines_of_one_level_is_kept_once():
    sq1 = shapely.LineString([(30, 30), (50, 30), (50, 70), (30, 70), (30, 30)])
    sq2 = shapely.LineString([(50, 40), (70, 40), (70, 60), (50, 60), (50, 40)])
    cs = prepared([ring(50, 50, 45), sq1, sq2], [10.0, 20.0, 20.0])
    (r,) = [r for r in cs.log if r.kind == "overlap"]
    assert "for 20:" in r.message and r.x == 50.0 and 40 <= r.y <= 60
    # the stretch is there once: the lines' length is the two rectangles' (120 and 80) less the shared 20,
    # less the two ends pulled back where three pieces met
    assert shapely.length(cs.geometries()[cs.levels == 20]).sum() == pytest.approx(120 + 80 - 20, abs=0.1)


@pytest.mark.parametrize("order", [[0, 1, 2, 3], [3, 1, 0, 2]])
def test_pieces_of_one_contour_in_any_order_and_direction_are_joined(order):
    r = shapely.get_coordinates(ring(50, 50, 30, n=40))
    pieces = [r[0:11], r[10:21][::-1], r[20:31], r[30:41][::-1]]
    cs = prepared([ring(50, 50, 45)] + [shapely.LineString(pieces[k]) for k in order], [10.0] + [20.0] * 4)
    assert cs.n_lines == 2 and cs.closed.all()
    assert len([r for r in cs.log if r.kind == "join"]) == 4  # four meeting points close the ring


def test_three_ends_at_one_point_join_the_straightest_pair_and_leave_one_open():
    a = shapely.LineString([(10, 50), (50, 50)])
    b = shapely.LineString([(50, 50), (90, 50)])
    c = shapely.LineString([(50, 50), (50, 90)])
    cs = prepare_contours(from_lines([a, b, c], [20.0] * 3), FRAME, snap_tolerance=0.0, repair_tolerance=4.0)
    lines = cs.geometries()
    assert cs.n_lines == 2
    assert max(shapely.length(lines)) == pytest.approx(80.0)  # a and b, straight through
    short = lines[np.argmin(shapely.length(lines))]
    assert 0 < shapely.distance(short, shapely.Point(50, 50)) <= 0.05  # pulled back, not touching


def bulge(t):
    return 8 * np.exp(-((t - 1) / 0.15) ** 2)


def test_contours_of_different_levels_that_cross_are_untangled_locally():
    inner = ring(50, 50, 25, n=128, wobble=bulge)
    cs = prepared([ring(50, 50, 30), inner], [10.0, 20.0])
    cross = [r for r in cs.log if r.kind == "cross"]
    assert cross and cross[0].level in (10.0, 20.0) and cross[0].change < 4
    g = cs.geometries()
    outer, inn = (g[cs.levels == lv][0] for lv in (10.0, 20.0))
    assert shapely.contains(shapely.Polygon(outer), shapely.Polygon(inn))  # the order their levels demand
    # the change is local: away from the bulge both lines are as they were
    far = shapely.Point(50, 20).buffer(10)
    assert shapely.equals_exact(shapely.intersection(outer, far), shapely.intersection(ring(50, 50, 30), far), 1e-9)


def test_an_x_of_two_levels_is_cut_at_the_crossing_in_both_lines():
    """Each half of each line on either side of the other: neither has a side to move to, so both are
    cut around the crossing (a gap of 2 CUT tolerances), and reported."""
    a = shapely.LineString([(0, 0), (100, 100)])
    b = shapely.LineString([(0, 100), (100, 0)])
    cs = prepare_contours(from_lines([a, b], [10.0, 20.0]), FRAME, snap_tolerance=1.0, repair_tolerance=4.0)
    cross = [r for r in cs.log if r.kind == "cross"]
    assert sorted((r.fid, r.other) for r in cross) == [(0, 1), (1, 0)]
    assert all(r.x == pytest.approx(50) and r.y == pytest.approx(50) for r in cross)
    # the first line's gap is then snapped shut (it is narrower than the snap tolerance, and the other
    # line's gap leaves room): one line goes through, the other is cut
    assert [r.kind for r in cs.log if r.kind == "gap"] == ["gap"]
    assert cs.n_lines == 3 and not [p for p in check_contours(cs, frame=FRAME) if p.kind in FATAL]
    d = np.sort(shapely.distance(cs.geometries(), shapely.Point(50, 50)))
    assert d[0] < 1e-9 and np.allclose(d[1:], CUT * 4.0, rtol=1e-6)  # the cut halves end a gap's radius away


def _pieces():
    r = shapely.get_coordinates(ring(50, 50, 30, n=40))
    return [shapely.LineString(r[0:21]), shapely.LineString(r[20:41][::-1])]


def _gapped():
    return shapely.LineString(shapely.get_coordinates(ring(50, 50, 30, n=40))[:-1])  # the closing segment, 4.7


SQ1 = shapely.LineString([(30, 30), (50, 30), (50, 70), (30, 70), (30, 30)])
SQ2 = shapely.LineString([(50, 40), (70, 40), (70, 60), (50, 60), (50, 40)])


@pytest.mark.parametrize("geoms, levels, kind", [
    ([figure_eight()], [20.0], "self"),
    ([ring(50, 50, 30), ring(50, 50, 25, n=128, wobble=bulge)], [10.0, 20.0], "cross"),
    ([SQ1, SQ2], [20.0, 20.0], "overlap"),
    ([ring(50, 50, 45), ring(35, 50, 10, n=4), ring(55, 50, 10, n=4)], [10.0, 20.0, 20.0], "touch"),
    (_pieces(), [20.0, 20.0], "join"),
    ([_gapped()], [20.0], "gap"),
    ([shapely.LineString([(10, 0.5), (50, 50), (99.5, 90)])], [20.0], "frame"),
    ([ring(50, 50, 30), shapely.LineString([(20, 20), (20, 20 + 1e-9), (20, 20)])], [10.0, 20.0], "ring"),
])
def test_strict_refuses_each_class_located(geoms, levels, kind):
    """--refuse CLASS (--strict: self, overlap, touch, cross) refuses the first repair of the class, with
    its features and place, instead of making it."""
    with pytest.raises(InputError, match=rf"^{kind}: .*feature .*at \(") as e:
        prepare_contours(from_lines(geoms, levels), FRAME, snap_tolerance=5.0, refuse=(kind,))
    assert f"[refused: {kind}]" in str(e.value)
    # and without the refusal the same map is repaired
    assert kind in classes_of(prepare_contours(from_lines(geoms, levels), FRAME, snap_tolerance=5.0).log)


def test_thinning_keeps_every_dropped_vertex_within_the_tolerance_of_its_line():
    dense = shapely.segmentize(ring(50, 50, 30, n=32), 0.25)
    cs = from_lines([dense, ring(50, 50, 40)], [20.0, 10.0])
    out = thin(cs, 0.05)
    assert out.n_vertices < cs.n_vertices / 4
    thinned = out.geometries()[out.levels == 20][0]
    assert shapely.distance(thinned, shapely.points(shapely.get_coordinates(dense))).max() <= 0.05 + 1e-9


def test_a_ring_no_wider_than_the_thinning_tolerance_is_a_vertex_at_its_level_whatever_the_extent():
    # gdal_contour's ring around a cell at the level: four vertices millimetres apart. The merge tolerance
    # (a fraction of the map's diagonal) made it a vertex in a large map and left it a ring in a small one
    micro = shapely.LineString([(50.00007, 50.0), (50.0, 49.9997), (49.9975, 50.0), (50.0, 50.00008), (50.00007, 50.0)])
    for size in (100.0, 60.0, 4000.0):  # the sheet, and maps of other extents around it
        corner = shapely.LineString([(0.0, 0.0), (size, size)]) if size > 100 else shapely.LineString([(0, 0), (1, 0)])
        cs = from_lines([micro, ring(50, 50, 20), corner], [30.0, 20.0, 10.0])
        out = thin(cs, 0.1)
        kept = [r for r in out.log if r.kind == "ring" and r.message.endswith("kept as a vertex at its level")]
        assert len(kept) == 1 and kept[0].level == 30.0, (size, out.log)
        assert abs(kept[0].x - 50.0) < 0.01 and abs(kept[0].y - 50.0) < 0.01
        assert 30.0 not in out.levels  # the ring itself is gone: a vertex stands for it
        spots = contourdtm.pipeline.ring_spots(out)
        np.testing.assert_allclose(spots.z, [30.0])
        assert out.repairs["rings kept as a thin ring or a vertex at their level"] >= 1
    assert thin(cs, 0.0) is cs  # no thinning: every ring as it is


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(0.05, 0.95))
def test_thinning_a_line_cut_shorter_keeps_the_same_vertices_beyond_the_cut(seed, where):
    """A sheet cut from a map: the part of a line beyond the first lattice line past the cut is thinned
    as in the whole line (Douglas-Peucker alone starts from the line's ends)."""
    rng = np.random.default_rng(seed)
    n = 400
    xy = np.column_stack([np.linspace(0.0, 300.0, n), np.cumsum(rng.normal(0.0, 0.05, n))])
    whole = thin(from_lines([shapely.LineString(xy)], [10.0]), 0.01)
    k = int(where * n)
    part = thin(from_lines([shapely.LineString(xy[k:])], [10.0]), 0.01)
    beyond = (np.floor(xy[k, 0] / (LATTICE * 0.01)) + 1) * LATTICE * 0.01  # the first lattice line past the cut
    w = whole.coords + whole.origin
    p = part.coords + part.origin
    assert (w[:, 0] >= beyond).sum() >= 3
    np.testing.assert_allclose(w[w[:, 0] >= beyond], p[p[:, 0] >= beyond])


def test_dense_input_gives_a_tin_near_the_clean_maps_size():
    rings = [ring(50, 50, r, n=48) for r in (10, 20, 30, 40)]
    levels = [40.0, 30.0, 20.0, 10.0]
    clean = contourdtm.build_tin(prepare_contours(from_lines(rings, levels), FRAME, snap_tolerance=1.0,
                                                  thin_tolerance=0.01), frame=FRAME, spacing=1.0)
    dense = [shapely.segmentize(r, 0.1) for r in rings]
    cs = prepare_contours(from_lines(dense, levels), FRAME, snap_tolerance=1.0, thin_tolerance=0.01)
    assert cs.n_vertices <= 1.5 * 4 * 48  # of 6400
    tin = contourdtm.build_tin(cs, frame=FRAME, spacing=1.0)
    assert len(tin.triangles) <= 1.1 * len(clean.triangles)


def test_classes_are_counted_in_order():
    cs = rebuild_levels(from_lines([figure_eight()], [20.0]), 4.0)
    assert classes_of(cs.log) == {"self": 1}


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10 ** 6), sigma=st.floats(0.05, 1.5))
def test_random_defects_are_mended_and_every_repair_is_logged(seed, sigma):
    """Rings of a random bump surface, jittered (self-crossings, crossings of neighbours) and cut in
    pieces in random order and direction: prepare_contours mends them or refuses with a location,
    never crashes, and what it mends passes the checks."""
    rng = np.random.default_rng(seed)
    geoms, levels = [], []
    for k, r in enumerate((8, 16, 24, 32, 40)):
        c = shapely.get_coordinates(ring(50, 50, r, n=int(6 * r), wobble=lambda t: rng.normal(0, 0.3) * np.sin(3 * t)))
        c = c + rng.normal(0, sigma, c.shape)
        c[-1] = c[0]
        cut = np.sort(rng.choice(np.arange(1, len(c) - 1), size=2, replace=False))
        for p in np.split(np.arange(len(c)), cut):
            piece = c[max(p[0] - 1, 0):p[-1] + 1]
            if len(piece) >= 2:
                geoms.append(shapely.LineString(piece[::-1] if rng.random() < 0.5 else piece))
                levels.append(100.0 - 10 * k)
    order = rng.permutation(len(geoms))
    cs = from_lines([geoms[i] for i in order], [levels[i] for i in order])
    try:
        out = prepare_contours(cs, FRAME, snap_tolerance=1.0, repair_tolerance=1.0, thin_tolerance=0.01)
    except InputError as e:  # refused: one line, located
        assert " at (" in str(e) and "\n" not in str(e)
        return
    assert not [p for p in check_contours(out, frame=FRAME) if p.kind in FATAL]
    assert all(r.kind in ("vertex", "ring", "self", "overlap", "touch", "join", "cross", "gap", "frame")
               and np.isfinite([r.x, r.y]).all() for r in out.log)
    assert out.n_lines >= 5


def test_across_a_gap_beyond_the_tolerance_the_surface_is_continuous_and_within_the_levels():
    """Issue 31 (e): a contour with a gap wider than the snap tolerance; the face then touches three
    levels (10, 20, 30), and the surface across the open end stays between them, near 20 where the
    line would be, without a step."""
    t = np.linspace(0, 2 * np.pi, 128, endpoint=False)
    mid = np.column_stack([50 + 25 * np.cos(t), 50 + 25 * np.sin(t)])
    gap = (t > 0.0) & (t < 0.8)  # about 20 m of the 20 ring missing
    k0 = np.flatnonzero(gap)[-1] + 1
    geoms = [ring(50, 50, 40, n=128), shapely.LineString(np.roll(mid, -k0, axis=0)[:(~gap).sum()]),
             ring(50, 50, 10, n=128)]
    v = contourdtm.build(geoms, [10.0, 20.0, 30.0], resolution=1.0, bounds=FRAME).values
    yy, xx = np.mgrid[0:100, 0:100] + 0.5
    r = np.hypot(xx - 50, (100 - yy) - 50)
    ang = np.arctan2((100 - yy) - 50, xx - 50) % (2 * np.pi)
    band = (r > 11) & (r < 39)
    in_gap = band & (ang > 0.05) & (ang < 0.75)
    assert 10 <= v[band].min() and v[band].max() <= 30
    assert np.abs(v[in_gap & (np.abs(r - 25) < 1)] - 20).max() < 3.5  # measured 2.3
    step = np.abs(np.diff(v, axis=1))
    assert step[in_gap[:, 1:]].max() <= 2 * step[band[:, 1:] & ~in_gap[:, 1:]].max()  # measured 1.4 vs 0.8


def test_a_near_miss_of_two_levels_is_moved_apart():
    """A vertex of one contour a micrometre from another of another level: shapely sees no crossing,
    the triangulation, in its own coordinates, may. They are moved a hair apart."""
    inner = shapely.get_coordinates(ring(50, 50, 20, n=32))
    inner[0] = (50 + 30 - 1e-6, 50.0)  # on the 30 ring, a micrometre inside it
    cs = from_lines([ring(50, 50, 30, n=64), shapely.LineString(np.vstack([inner[:-1], inner[:1]]))], [10.0, 20.0])
    out = untangle(cs, 4.0)
    cross = [r for r in out.log if r.kind == "cross"]
    assert cross and abs(cross[0].x - 80) < 1e-3 and abs(cross[0].y - 50) < 1e-3
    g = out.geometries()
    assert shapely.distance(shapely.union_all(g[out.levels == 10]), shapely.union_all(g[out.levels == 20])) > 1e-5


def test_lines_of_two_levels_along_the_frame_keep_the_longer():
    """Two lines of different levels drawn along the frame's edge, one on the other there (a tracer's
    lines in the outer half cell, generalised): the shorter one's stretch on the frame is dropped."""
    a = shapely.LineString([(0, 100), (60, 100), (60, 40)])
    b = shapely.LineString([(10, 100), (30, 100)])
    cs = untangle(from_lines([a, b], [10.0, 20.0]), 4.0, frame=FRAME)
    (r,) = [r for r in cs.log if r.kind == "cross"]
    assert "on the frame for 20" in r.message and r.fid == 1
    assert cs.n_lines == 1 and cs.levels[0] == 10.0


def test_a_line_drawn_twice_at_two_levels_is_refused_located():
    """No local change mends a contour given twice with two levels: refused, where, which features."""
    line = shapely.LineString([(20, 50), (80, 52)])
    cs = from_lines([ring(50, 50, 45), line, line], [90.0, 100.0, 110.0])
    with pytest.raises(InputError, match=r"^cross: contours of levels 100 and 110 .*feature 1 and 2, at \(20\.000, "):
        prepare_contours(cs, FRAME, snap_tolerance=1.0)


def test_a_short_line_lying_wholly_on_a_long_one_of_another_level_is_dropped():
    """A piece of a 20 line lying on the 10 ring (a generalised cliff): it says nothing the ring does
    not, and is dropped, named; the ring stays whole."""
    outer = ring(50, 50, 40, n=64)
    piece = shapely.LineString(shapely.get_coordinates(outer)[5:9])
    cs = untangle(from_lines([outer, ring(50, 50, 20), piece], [10.0, 30.0, 20.0]), 4.0, frame=FRAME)
    (r,) = [r for r in cs.log if r.kind == "cross"]
    assert r.fid == 2 and r.other == 0 and "dropped" in r.message
    assert cs.n_lines == 2 and sorted(cs.levels) == [10.0, 30.0]


def test_lines_of_two_levels_running_along_each_other_are_moved_apart_to_their_sides():
    """A cliff: the 20 ring runs on the 10 ring over most of its length, then turns inside. Not a
    contradiction: the rest of the 20 ring says which side it is on. Moved apart by a hair, named,
    and the map builds with the 20 ring inside the 10 ring all along."""
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    r = np.where(np.arange(64) <= 40, 40.0, 30.0)
    outer = ring(50, 50, 40, n=64)
    c = np.column_stack([50 + r * np.cos(t), 50 + r * np.sin(t)])
    cliff = shapely.LineString(np.vstack([c, c[:1]]))
    shared = shapely.length(shapely.intersection(outer, cliff))
    assert shared > 0.45 * shapely.length(cliff)
    cs = prepared([outer, cliff, ring(50, 50, 10)], [10.0, 20.0, 30.0])
    (r20,) = [k for k in range(cs.n_lines) if cs.levels[k] == 20.0]
    g = cs.geometries()
    assert shapely.Polygon(g[cs.levels == 10.0][0]).contains_properly(g[r20])
    moved = [x for x in cs.log if x.kind == "cross" and "ran along each other" in x.message]
    assert moved and {moved[0].fid, moved[0].other} == {0, 1}
    assert np.hypot(moved[0].x - 50, moved[0].y - 50) == pytest.approx(40, abs=1e-6)


def test_thinning_keeps_the_vertices_of_a_line_another_comes_a_rounding_near():
    """A line of many collinear vertices, and one of its level with a spike a rounding off one of
    them (shapely sees no touch; the triangulation may: it made triangles of one contour there).
    Thinning must not straighten the first line under the spike: it keeps the vertex there."""
    a = shapely.LineString([(28.90625 + 3.125 * k / 12, 100.0 - 100.0 * k / 12) for k in range(13)])
    spike = np.array(a.coords[3]) + (1e-12, 0.0)
    b = shapely.LineString([(54.6875, 100), (55.208, 83.333), tuple(spike), (55.469, 75), (57.8125, 0)])
    cs = thin(from_lines([a, b], [10.0, 10.0]), 0.04)
    kept = cs.coords[cs.offsets[0]:cs.offsets[1]] + cs.origin
    assert np.hypot(*(kept - a.coords[3]).T).min() < 1e-9 and len(kept) < 13
    assert shapely.distance(cs.geometries()[0], cs.geometries()[1]) == pytest.approx(1e-12, abs=1e-13)
    far = thin(from_lines([a, shapely.LineString([(60, 100), (60, 0)])], [10.0, 10.0]), 0.04)
    # with no line near, the straight run is thinned to its ends and the vertices that begin a square
    # of the thinning's lattice
    xy = np.array(a.coords)
    sq = np.floor(xy / (LATTICE * 0.04))
    pins = xy[np.r_[True, (sq[1:] != sq[:-1]).any(axis=1)] | (np.arange(len(xy)) == len(xy) - 1)]
    np.testing.assert_allclose(far.coords[far.offsets[0]:far.offsets[1]] + far.origin, pins)
    assert 2 < len(pins) < 13


def test_two_jittered_copies_of_one_line_that_meet_many_times_are_mended_everywhere():
    """A feature given twice, each copy digitized apart: the copies cross each other at many points.
    The checks report one point per pair of lines; every meeting point is mended in one go."""
    rng = np.random.default_rng(7)
    y = np.linspace(0, 100, 41)
    copies = [shapely.LineString(np.column_stack([50 + rng.normal(0, 0.5, len(y)), y])) for _ in range(2)]
    meets = len(shapely.get_coordinates(shapely.intersection(*copies)))
    assert meets >= 6
    cs = prepared(copies + [ring(20, 50, 10), ring(80, 50, 10)], [10.0, 10.0, 20.0, 20.0])
    g = cs.geometries()
    tens = [k for k in range(cs.n_lines) if cs.levels[k] == 10.0]
    assert all(shapely.distance(g[p], g[q]) > 0 for p in tens for q in tens if p < q)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2 ** 16), noise=st.floats(0.3, 0.8))
def test_two_digitized_rings_of_two_levels_that_cross_many_times_stay_two_nested_rings(seed, noise):
    """A ring of 20 digitized 1 inside a ring of 10, each vertex moved by noise: they cross at many
    points. Every stretch of the inner ring outside the outer is moved inside it; none is cut out (a
    cut leaves open gaps, and each gap merges the faces of two levels)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)

    def noisy(r):
        rr = r + rng.normal(0, noise, len(t))
        c = np.column_stack([50 + rr * np.cos(t), 50 + rr * np.sin(t)])
        return shapely.LineString(np.vstack([c, c[:1]]))

    a, b = noisy(30.0), noisy(29.0)
    assume(shapely.is_simple(a) and shapely.is_simple(b) and shapely.intersects(a, b))
    cs = untangle(from_lines([a, b], [10.0, 20.0]), 4.0, FRAME)
    assert cs.n_lines == 2 and cs.closed.all()
    assert not [r for r in cs.log if "cut" in r.message]
    outer, inner = (cs.geometries()[cs.levels == lv][0] for lv in (10.0, 20.0))
    assert shapely.contains_properly(shapely.Polygon(outer), inner)


def test_two_lines_of_one_level_that_cross_a_third_at_one_place_are_not_moved_onto_each_other():
    """A 20 line dips across two 10 lines below it. Each 10 line's stretch inside the dip is the
    lesser: moved round the dip, both would lie on one offset of it. The first is moved, the second's
    stretch is cut out instead (an open gap), and no two lines come within a rounding of each other."""
    g = shapely.LineString([(0, 50), (45, 50), (50, 30), (55, 50), (100, 50)])
    low, high = (shapely.LineString([(0, y), (100, y)]) for y in (40.0, 45.0))
    cs = untangle(from_lines([g, low, high], [20.0, 10.0, 10.0]), 4.0, FRAME)
    geoms = cs.geometries()
    assert all(shapely.is_simple(geoms))
    eps = 1e-7 * np.hypot(100, 100)
    assert all(shapely.distance(geoms[a], geoms[b]) > eps for a in range(cs.n_lines) for b in range(a))
    rec = [r for r in cs.log if r.kind == "cross"]
    assert sorted(r.fid for r in rec) == [1, 2] and sum("cut out" in r.message for r in rec) == 1
    assert not shapely.intersects(geoms[cs.levels == 20.0][0], shapely.union_all(geoms[cs.levels == 10.0]))


def test_lines_of_two_levels_at_a_small_angle_are_cut_where_they_come_near():
    """The last resort (cut_apart): two levels crossing at a small angle, where a gap at the point
    only moves the crossing along. Each is cut where it comes within CUT of the tolerance of the other,
    around the point; the rest of both stays, and nothing crosses."""
    a = shapely.LineString([(0, 50), (100, 50)])
    b = shapely.LineString([(0, 49), (100, 51)])  # 1.1 degrees: within 0.2 of a over 20
    tol = 4.0
    cs = cut_apart(from_lines([a, b], [10.0, 20.0]), [(50.0, 50.0)], tol)
    assert not [p for p in check_contours(cs, frame=FRAME) if p.kind in FATAL]
    rec = [r for r in cs.log if r.kind == "cross"]
    assert sorted(r.fid for r in rec) == [0, 1]
    near = 2 * CUT * tol / 0.02  # the stretch within CUT * tol of the other, either side of the point
    for r in rec:
        assert near * 0.9 <= r.change <= near * 1.1 + 1
    kept = shapely.length(cs.geometries()).sum()
    assert kept >= shapely.length(a) + shapely.length(b) - 2 * (near * 1.1 + 1)


def test_a_slit_ring_near_the_frame_is_not_extended_to_it():
    """A ring that generalisation collapsed to a segment near the frame (topobathy DP 1 cell) has no
    open ends: it stays a thin ring and is not extended to the frame or snapped to another line."""
    slit = shapely.LineString([(50, 20), (50, 95), (50, 20)])
    low = shapely.LineString([(0, 5), (100, 5)])
    cs = prepare_contours(from_lines([low, slit], [10.0, 20.0]), FRAME, snap_tolerance=8.0)
    (k,) = np.flatnonzero(cs.levels == 20.0)
    assert cs.closed[k]
    assert shapely.get_coordinates(cs.geometries()[k])[:, 1].max() == pytest.approx(95)
    assert not [r for r in cs.log if r.kind in ("frame", "gap")]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 16), n=st.integers(2, 60), m=st.integers(1, 20))
def test_polyline_measures_equal_geos_linear_referencing(seed, n, m):
    """The repairs' arc-length measures (:mod:`contourdtm.repair.polyline`) agree with GEOS's
    ``line_locate_point``, ``line_interpolate_point`` and ``distance`` on random lines, with
    repeated vertices, and points on, near and far from the line."""
    from contourdtm.repair.polyline import cumulative, interpolate, locate, stretches

    rng = np.random.default_rng(seed)
    c = np.round(rng.uniform(0, 10, (n, 2)), 1)
    c[rng.random(n) < 0.1] = c[0]  # repeated vertices: segments of no length
    if len(np.unique(c, axis=0)) < 2:
        c = np.array([[0.0, 0.0], [1.0, 1.0]])
    line = shapely.LineString(c)
    pts = np.vstack([rng.uniform(-5, 15, (m, 2)), c[rng.integers(0, n, 3)]])
    cum = cumulative(c)
    at, dist = locate(c, pts, cum, distance=True)
    np.testing.assert_allclose(dist, shapely.distance(line, shapely.points(pts)), atol=1e-9)
    # where two segments are equally near, the two may pick different ones: compare the points
    near = shapely.get_coordinates(shapely.line_interpolate_point(line, shapely.line_locate_point(line,
                                                                                      shapely.points(pts))))
    assert np.hypot(*(interpolate(c, cum, at) - pts).T) == pytest.approx(np.hypot(*(near - pts).T), abs=1e-9)
    d = rng.uniform(0, cum[-1] + 1, m)  # (GEOS measures a negative length from the end; the repairs clip)
    np.testing.assert_allclose(interpolate(c, cum, d),
                               shapely.get_coordinates(shapely.line_interpolate_point(line, d)), atol=1e-9)
    s, t = np.sort(rng.uniform(0, cum[-1], (2, m)), axis=0)
    for piece, a, b in zip(stretches(c, cum, s, t), s, t):
        assert shapely.length(shapely.LineString(piece)) == pytest.approx(b - a, abs=1e-9)
        assert shapely.hausdorff_distance(shapely.LineString(piece), shapely.line_merge(
            shapely.intersection(line, shapely.LineString(piece).buffer(1e-7)))) < 1e-6 or b - a < 1e-6
