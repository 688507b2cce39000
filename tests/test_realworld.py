"""benchmarks/realworld.py: its defect variants on a tiny synthetic map (concentric rings and open
lines), its reading of a build's log and its goals, and one run end to end on a small synthetic case."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from rasterio.transform import from_origin

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "realworld.py"
CELL = 10.0


@pytest.fixture
def rw(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPT.parent))
    import realworld
    return realworld


@pytest.fixture
def tiny():
    """Four concentric rings (100 vertices each, closed) and three open lines across a 400 m frame."""
    t = np.linspace(0.0, 2 * np.pi, 101)
    rings = [shapely.LineString(np.c_[200 + r * np.cos(t), 200 + r * np.sin(t)]) for r in (30, 60, 90, 120)]
    x = np.linspace(0.0, 400.0, 81)
    opens = [shapely.LineString(np.c_[x, y + 15 * np.sin(x / 40)]) for y in (20, 350, 380)]
    return np.array(rings + opens, dtype=object), np.array([50, 40, 30, 20, 10, 60, 70], float)


def _n(lines):
    return int(shapely.get_num_coordinates(np.asarray(lines, dtype=object)).sum())


def test_douglas_peucker_thins_within_its_tolerance(rw, tiny):
    lines, levels = tiny
    for tol in (CELL, 3 * CELL):
        out, lev = rw.douglas_peucker(lines, levels, tol)
        assert _n(out) < _n(lines) / 2 and np.array_equal(lev, levels)
        assert all(shapely.hausdorff_distance(a, b) <= tol + 1e-9 for a, b in zip(lines, out))
    assert _n(rw.douglas_peucker(lines, levels, 3 * CELL)[0]) < _n(rw.douglas_peucker(lines, levels, CELL)[0])


def test_chaikin_twice_quadruples_the_vertices_and_keeps_open_ends(rw, tiny):
    lines, levels = tiny
    out, lev = rw.chaikin(lines, levels, 2)
    assert np.array_equal(lev, levels)
    for a, b in zip(lines, out):
        ratio = shapely.get_num_coordinates(b) / shapely.get_num_coordinates(a)
        assert 3.8 < ratio < 4.2
        pa, pb = shapely.get_coordinates(a), shapely.get_coordinates(b)
        if a.is_closed:
            assert b.is_closed and not np.allclose(pb[0], pa[0])  # the ring's corners are cut all round
        else:
            assert np.array_equal(pb[[0, -1]], pa[[0, -1]])
        assert shapely.hausdorff_distance(a, b) < 2.0  # smoothing, not moving


def test_jitter_moves_vertices_by_sigma_and_keeps_rings_closed(rw, tiny):
    lines, levels = tiny
    for sigma in (CELL / 8, CELL / 3):
        out, lev = rw.jitter(lines, levels, sigma, seed=1)
        assert np.array_equal(lev, levels) and _n(out) == _n(lines)
        d = shapely.get_coordinates(out) - shapely.get_coordinates(lines)
        assert 0.9 * sigma < d.std() < 1.1 * sigma and abs(d.mean()) < 0.1 * sigma
        assert all(b.is_closed for a, b in zip(lines, out) if a.is_closed)
    same = rw.jitter(lines, levels, 1.0, seed=np.random.default_rng(7))[0]
    again = rw.jitter(lines, levels, 1.0, seed=np.random.default_rng(7))[0]
    assert all(shapely.equals_exact(a, b, 0) for a, b in zip(same, again))  # seeded: reproducible


def test_sheets_cut_the_lines_into_shuffled_pieces_half_reversed(rw, tiny):
    lines, levels = tiny
    size = 64.0
    pieces, lev = rw.sheets(lines, levels, size, seed=3, origin=(0.0, 0.0))
    assert len(pieces) > 3 * len(lines)
    assert set(lev) == set(levels)
    for g in pieces:  # each piece within one sheet
        x0, y0, x1, y1 = g.bounds
        assert np.floor(x0 / size + 1e-9) >= np.ceil(x1 / size - 1e-9) - 1
        assert np.floor(y0 / size + 1e-9) >= np.ceil(y1 / size - 1e-9) - 1
    for g, z in zip(lines, levels):  # the pieces of a level cover its line
        cover = shapely.union_all(pieces[lev == z]).buffer(1e-9)
        assert shapely.difference(g, cover).length < 1e-9
    # the open lines' pieces: about half run against their line
    back = total = 0
    for g, z in zip(lines, levels):
        if g.is_closed:
            continue
        for p in pieces[lev == z]:
            a, b = shapely.get_coordinates(p)[[0, -1]]
            back += g.project(shapely.Point(a)) > g.project(shapely.Point(b))
            total += 1
    assert 0.25 * total < back < 0.75 * total
    # and shuffled: the pieces of one line are not all together
    assert len(np.flatnonzero(np.diff(lev) != 0)) > len(levels)


def test_segmentize_bounds_every_segment(rw, tiny):
    lines, levels = tiny
    out, lev = rw.segmentize(lines, levels, CELL / 4)
    xy, i = shapely.get_coordinates(out, return_index=True)
    same = i[1:] == i[:-1]
    assert np.hypot(*np.diff(xy, axis=0)[same].T).max() <= CELL / 4 + 1e-9
    assert _n(out) > 2 * _n(lines) and np.array_equal(lev, levels)


def test_tracers_give_the_levels_in_map_coordinates(rw):
    """A cone on a 10 m grid: both tracers draw its rings at the right radius, in map coordinates."""
    n, x0, y0 = 60, 1000.0, 5000.0
    tr = from_origin(x0, y0, CELL, CELL)
    c = (np.arange(n) + 0.5) * CELL
    X, Y = np.meshgrid(x0 + c, y0 - c)
    z = np.hypot(X - (x0 + 300), Y - (y0 - 300))
    for trace in (rw.trace_skimage, rw.trace_contourpy):
        out, lev = trace(z, tr, [100.0, 200.0])
        assert sorted(set(lev)) == [100.0, 200.0]
        for g, r in zip(out, lev):
            d = np.hypot(*(shapely.get_coordinates(g) - (x0 + 300, y0 - 300)).T)
            assert np.allclose(d, r, atol=1.0)


def test_parse_log_reads_repairs_the_tin_and_a_refusal(rw):
    log = ("INFO: read 3 contour lines\nINFO: TIN: 120 triangles, 70 vertices (10 axis), 4 faces\n"
           "WARNING: repaired: self: 12\nWARNING: repaired: cross: 3\nWARNING: repaired: self: 1\n")
    got = rw.parse_log(log)
    assert got == dict(repairs={"self": 13, "cross": 3}, tin_triangles=120, tin_vertices=70, error=None)
    assert rw.repairs_text(got["repairs"]) == "self 13, cross 3"
    refused = rw.parse_log("WARNING: something\nError: contours 3 and 4 cross at (1, 2)\n")
    assert refused["error"] == "contours 3 and 4 cross at (1, 2)" and refused["repairs"] == {}


def test_judge_compares_with_the_clean_build(rw):
    base = dict(case="c", interval=10.0, has_truth=True, peers={"scipy": dict(status="ok", rmse_pct=5.0)})
    recs = [dict(base, variant="clean", status="ok", wall_s=10.0, peak_mib=100.0, rmse_pct=2.0),
            dict(base, variant="dp1c", status="ok", wall_s=15.0, peak_mib=160.0, rmse_pct=2.2),
            dict(base, variant="sheets", status="ok", wall_s=25.0, peak_mib=100.0, rmse_pct=2.05),
            dict(base, variant="jitter_c3", status="refused", wall_s=1.0, peak_mib=50.0, rmse_pct=None),
            dict(base, variant="segmentize", status="ok", wall_s=12.0, peak_mib=110.0, rmse_pct=2.02),
            dict(base, variant="skimage", status="ok", wall_s=12.0, peak_mib=110.0, rmse_pct=6.0)]
    rw.judge(recs)
    assert recs[0]["goals"] == dict(builds=True, peers=True)
    assert recs[1]["rmse_ratio"] == pytest.approx(1.1) and recs[1]["goals"]["rmse"]
    assert rw.goals_text(recs[1]["goals"]) == "FAIL memory"  # 1.6 times the clean build's peak
    assert rw.goals_text(recs[2]["goals"]) == "FAIL time"    # RMSE 1.025 <= 1.05, but 2.5 times the time
    assert rw.goals_text(recs[3]["goals"]) == "FAIL builds" and recs[3]["time_ratio"] is None
    assert rw.goals_text(recs[4]["goals"]) == "pass"
    assert rw.goals_text(recs[5]["goals"]) == "FAIL rmse, peers"  # 3 times the clean RMSE, above scipy's
    # without a clean build, the ratios cannot be judged
    alone = rw.judge([dict(recs[4], goals=None)])[0]
    assert rw.goals_text(alone["goals"]) == "pass (n/a rmse, time, memory)"


def test_repeated_builds_give_the_median_time_and_memory(rw, monkeypatch):
    """--repeat N: each variant built N times, its time and peak RSS the medians, the last build's
    record otherwise; a build that does not finish ends the rounds."""
    three = [dict(status="ok", wall_s=w, peak_mib=m, tin_vertices=7) for w, m in ((9.0, 300), (5.0, 100), (6.0, 200))]
    runs = iter(three + [dict(status="ok", wall_s=1.0, peak_mib=10), dict(status="failed", wall_s=2.0, peak_mib=None)])
    monkeypatch.setattr(rw, "build", lambda *a: dict(next(runs)))
    rec = rw.build_repeated("c.gpkg", None, None, 60, 3)
    assert (rec["wall_s"], rec["peak_mib"], rec["tin_vertices"]) == (6.0, 200, 7)
    assert rec["wall_runs"] == [9.0, 5.0, 6.0] and rec["peak_runs"] == [300, 100, 200]
    failed = rw.build_repeated("c.gpkg", None, None, 60, 3)
    assert failed["status"] == "failed" and "wall_runs" not in failed
    assert next(runs, None) is None  # the third round was not run


def test_a_run_end_to_end_on_a_small_synthetic_case(tmp_path):
    """accuracy.py's 200 x 200 plane, clean and one variant, scipy as the peer: nothing from ../shared."""
    js = tmp_path / "rw.json"
    p = subprocess.run([sys.executable, str(SCRIPT), "--cases", "plane", "--variants", "clean,dp1c", "--out",
                        str(tmp_path / "out"), "--json", str(js), "--markdown"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    recs = json.loads(js.read_text())["records"]
    assert [r["variant"] for r in recs] == ["clean", "dp1c"]
    for r in recs:
        assert r["status"] in ("ok", "refused", "failed", "timeout")
        assert (r["status"] == "ok") == (r["exit"] == 0)
        assert r["peers"]["scipy"]["status"] == "ok" and r["peers"]["scipy"]["rmse_pct"] < 5
        if r["status"] == "ok":
            assert r["tin_vertices"] > 0 and r["rmse_pct"] is not None and r["peak_mib"] > 0
        else:
            assert r["error"]
    assert recs[1]["vertices"] < recs[0]["vertices"]
    assert "| plane | 10 | clean |" in p.stdout and "command: python benchmarks/realworld.py --cases plane" in p.stdout
    assert not (tmp_path / "out" / "plane" / "ci10" / "dp1c" / "contours.gpkg").exists()  # no --keep
    again = subprocess.run([sys.executable, str(SCRIPT), "--from", str(js)], capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 0, again.stderr
    assert again.stdout.startswith("realworld.py, ") and "dp1c" in again.stdout
