"""checks.py and `contourdtm check`: every class of problem, found at the right place."""
import numpy as np
import pyogrio
import pyogrio.raw
import pytest
import shapely
from hypothesis import given, settings, strategies as st
from click.testing import CliRunner
from conftest import ring

from contourdtm import from_lines
from contourdtm.checks import check_contours
from contourdtm.cli.main import cli

FRAME = (0, 0, 100, 100)


def problems(geoms, levels, **kw):
    cs = from_lines(geoms, levels, fids=np.arange(10, 10 + len(geoms)))
    return check_contours(cs, frame=FRAME, **kw)


def only(ps, kind):
    sel = [p for p in ps if p.kind == kind]
    assert sel, [str(p) for p in ps]
    return sel


def test_clean_map_has_no_problems():
    across = shapely.LineString([(0, 20), (100, 25)])
    assert problems([ring(50, 60, 20, phase=0.0), ring(50, 60, 10, phase=0.0), across], [100, 110, 90]) == []


def test_contours_of_different_levels_that_cross():
    a = shapely.LineString([(0, 0), (100, 100)])
    b = shapely.LineString([(0, 100), (100, 0)])
    (p,) = only(problems([a, b], [100, 110]), "cross")
    assert (p.fid, p.other) == (10, 11) and (p.x, p.y) == pytest.approx((50, 50))


def test_contours_of_different_levels_that_touch():
    a = shapely.LineString([(0, 50), (50, 60), (100, 50)])
    b = shapely.LineString([(0, 70), (50, 60), (100, 70)])
    (p,) = only(problems([a, b], [100, 110]), "cross")
    assert (p.x, p.y) == pytest.approx((50, 60))


def test_self_intersection():
    bow = shapely.LineString([(10, 10), (60, 60), (60, 10), (10, 60), (10, 10)])
    (p,) = only(problems([bow], [100]), "self")
    assert p.fid == 10 and (p.x, p.y) == pytest.approx((35, 35))


def test_duplicate_lines():
    a = shapely.LineString([(0, 30), (100, 30)])
    b = shapely.LineString([(20, 30), (70, 30)])
    (p,) = only(problems([a, b], [100, 100]), "overlap")
    assert (p.fid, p.other) == (10, 11) and p.y == pytest.approx(30) and 20 <= p.x <= 70


def test_one_level_touching():
    a = shapely.LineString([(0, 50), (50, 50), (100, 50)])
    b = shapely.LineString([(50, 50), (50, 100)])
    c = shapely.LineString([(50, 0), (50, 50)])
    ps = only(problems([a, b, c], [100, 100, 100]), "touch")
    assert all((p.x, p.y) == pytest.approx((50, 50)) for p in ps)


def test_gap_between_ends_of_one_level():
    a = shapely.LineString([(0, 40), (49, 40)])
    b = shapely.LineString([(50, 40.5), (100, 40)])
    ps = problems([a, b], [100, 100], snap_tolerance=2.0)
    (p,) = only(ps, "gap")
    assert (p.x, p.y) == pytest.approx((49.5, 40.25))
    assert not [q for q in ps if q.kind == "dangle"]
    # without a tolerance, the two ends are dangling ends
    ps = problems([a, b], [100, 100])
    assert len(only(ps, "dangle")) == 2


def test_dangling_end_inside_the_map():
    a = shapely.LineString([(0, 40), (60, 45)])
    (p,) = only(problems([a], [100]), "dangle")
    assert (p.x, p.y) == pytest.approx((60, 45)) and p.fid == 10


def test_ends_beyond_the_frame_do_not_dangle():
    """A line that runs off the map (the build clips it there) does not dangle."""
    a = shapely.LineString([(-20, 40), (60, 45), (130, 50)])
    assert problems([a], [100]) == []


def test_level_off_the_interval():
    geoms = [shapely.LineString([(0, y), (100, y)]) for y in (10, 25, 40, 55, 70, 85)]
    (p,) = only(problems(geoms, [100, 110, 120, 125, 130, 140]), "off-interval")
    assert p.level == 125 and p.fid == 13
    # with the interval given
    (p,) = only(problems(geoms[:3] + geoms[4:], [100, 110, 125, 130, 140], interval=10), "off-interval")
    assert p.level == 125


def test_cli_exit_codes_and_output(tmp_path):
    runner = CliRunner()
    a = shapely.LineString([(0, 0), (100, 100)])
    b = shapely.LineString([(0, 100), (100, 0)])
    bad = tmp_path / "bad.gpkg"
    pyogrio.raw.write(str(bad), shapely.to_wkb(np.array([a, b])), [np.array([100.0, 110.0])], ["ELEV"],
                      driver="GPKG", crs="EPSG:32633", geometry_type="LineString")
    out = tmp_path / "errors.gpkg"
    res = runner.invoke(cli, ["check", str(bad), "-o", str(out)])
    assert res.exit_code == 1
    assert "cross: contours of levels 100 and 110 cross or touch, feature 1 and 2, at (50.000, 50.000)" in res.output
    info = pyogrio.read_info(out)
    assert info["features"] == 1 and info["geometry_type"] == "Point" and info["crs"] == "EPSG:32633"
    _, _, g, f = pyogrio.raw.read(out, columns=["kind", "feature", "other_feature"])
    assert list(f[0]) == ["cross"] and list(f[1]) == [1] and list(f[2]) == [2]
    from pathlib import Path
    cone = Path(__file__).parent / "data" / "cone.gpkg"
    assert runner.invoke(cli, ["check", str(cone)]).exit_code == 0
    res = runner.invoke(cli, ["check", str(tmp_path / "missing.gpkg")])
    assert res.exit_code == 2 and "no such file" in res.output


def test_levels_jumping_more_than_one_interval(tmp_path):
    # 100 around 120 (no 110 between them); elsewhere the map steps by 10
    geoms = [ring(30, 50, 25, phase=0.0), ring(30, 50, 12, phase=0.0), ring(75, 50, 18, phase=0.0), ring(75, 50, 9, phase=0.0)]
    levels = [100.0, 120.0, 130.0, 140.0]
    p = tmp_path / "jump.gpkg"
    pyogrio.raw.write(str(p), shapely.to_wkb(np.array(geoms)), [np.array(levels)], ["ELEV"], driver="GPKG",
                      crs="EPSG:32633", geometry_type="LineString")
    runner = CliRunner()
    res = runner.invoke(cli, ["check", str(p)])
    assert res.exit_code == 1, res.output
    jumps = [ln for ln in res.output.splitlines() if ln.startswith("jump:")]
    # the ring 100 around 120, and the outer face, bounded by 100 and by the 130 of the other hill
    assert len(jumps) == 2 and "100 and 130" in jumps[1] and "feature 1 and 3" in jumps[1]
    assert "100 and 120" in jumps[0] and "feature 1 and 2" in jumps[0]
    x, y = (float(v) for v in jumps[0].split("at (")[1].rstrip(")").split(","))
    assert 12 <= np.hypot(x - 30, y - 50) <= 25  # in the ring between the two
    # build warns, and still builds
    res = runner.invoke(cli, ["build", str(p), "-o", str(tmp_path / "o.tif"), "--resolution", "1"])
    assert res.exit_code == 0 and "more than one interval apart" in res.output


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2 ** 16), n=st.integers(2, 25))
def test_intersecting_lines_by_pieces_equal_whole_lines(seed, n):
    """The piece-by-piece search finds exactly the pairs a tree of whole lines finds (crossings,
    touches at a vertex or mid-segment, overlaps, shared end points), for lines of one piece of
    PIECE segments and of several."""
    from contourdtm._pieces import PIECE
    from contourdtm.checks import intersecting_lines

    rng = np.random.default_rng(seed)
    lines = []
    for _ in range(n):
        k = rng.integers(2, 3 * PIECE)
        xy = np.round(rng.uniform(0, 10, (k, 2)), 0)  # on a coarse lattice: touches and overlaps happen
        lines.append(shapely.LineString(xy) if len(np.unique(xy, axis=0)) > 1 else shapely.LineString([(0, 0), (1, 0)]))
    g = np.array(lines, dtype=object)
    i, j = shapely.STRtree(g).query(g, predicate="intersects")
    want = sorted(set(zip(i[i < j].tolist(), j[i < j].tolist())))
    a, b = intersecting_lines(g)
    assert list(zip(a.tolist(), b.tolist())) == want


def test_contours_of_different_levels_a_rounding_apart_cross():
    """Nearer than a rounding of the map's coordinates the triangulation may take two levels for
    crossing (topobathy, Douglas-Peucker of a cell: 4e-12 apart after the repairs): a cross, located.
    Lines of one level as near stay fine (gdal_contour's saddles are micrometres apart)."""
    a = shapely.LineString([(0, 50), (100, 50)])
    b = shapely.LineString([(0, 40), (50, 50 - 1e-12), (100, 40)])
    (p,) = check_contours(from_lines([a, b], [10.0, 20.0]), frame=(0, 0, 100, 100))
    assert p.kind == "cross" and "come within" in p.message and (p.x, p.y) == pytest.approx((50, 50))
    assert check_contours(from_lines([a, b], [10.0, 10.0]), frame=(0, 0, 100, 100)) == []
