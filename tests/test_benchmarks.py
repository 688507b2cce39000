"""benchmarks/speed.py's report of earlier runs (``--from``): the tables of several ``--json`` files
together, and a clear refusal where two files hold the same size; its probe of the cores.
benchmarks/fidelity.py's saddle points and clipped grid, on exact answers."""
import json
import subprocess
import sys
from pathlib import Path

SPEED = Path(__file__).resolve().parents[1] / "benchmarks" / "speed.py"


def _run_file(path, target, walls, probe=None):
    """A --json file of one size, one round per wall time of (contourdtm-cli, scipy_linear_tin)."""
    case = dict(target=target, n_vertices=int(target) + 7, cells=1_000_000)
    records = [dict(method=m, target=target, n_vertices=case["n_vertices"], cells=case["cells"], status="ok",
                    wall=w, peak_rss_mib=100.0 + k, round=k)
               for k, pair in enumerate(walls) for m, w in zip(("contourdtm-cli", "scipy_linear_tin"), pair)]
    path.write_text(json.dumps(dict(machine=dict(cpu="test CPU", cores=2), versions=dict(contourdtm="0 (git x)"),
                                    cases=[case], records=records, load_average_end=[0.5, 0.5, 0.5],
                                    **({} if probe is None else dict(core_probe=probe)))))
    return path


def _speed(*args):
    return subprocess.run([sys.executable, str(SPEED), *args], capture_output=True, text=True, timeout=120)


def test_from_reports_the_runs_together_with_medians_and_ratios(tmp_path):
    probe = dict(start=dict(copies=2, alone_s=[1.0, 1.2], together_s=[1.0, 1.5, 1.1, 2.0]))
    a = _run_file(tmp_path / "a.json", 1e4, [(2.0, 1.0), (3.0, 1.0), (4.0, 2.0)], probe=probe)
    b = _run_file(tmp_path / "b.json", 1e7, [(150.0, 300.0)])
    png = tmp_path / "speed.png"
    p = _speed("--from", f"{a},{b}", "--markdown", "--plot", str(png))
    assert p.returncode == 0, p.stderr
    rows = [ln.split(" | ") for ln in p.stdout.splitlines() if ln.startswith("| 1e+")]
    got = {(r[0].strip("| "), r[3]): (r[5], r[7].strip(" |")) for r in rows}
    # medians of the rounds (3.0 s; ratios 2, 3, 2 -> 2.00), the range in brackets
    assert got[("1e+04", "contourdtm-cli")] == ("3.00 (2.00-4.00)", "1.00")
    assert got[("1e+04", "scipy_linear_tin")] == ("1.00 (1.00-2.00)", "2.00")
    assert got[("1e+07", "scipy_linear_tin")] == ("300", "0.50")
    assert f"{a}: contourdtm 0 (git x)" in p.stdout and "sizes 1e+07" in p.stdout
    # a's probe of the cores (the slowest copy at once 2.0 s, the fastest alone 1.0 s), b without one
    # (a run from before the probe)
    assert ("core probe (start): a CPU-bound loop 1.00-1.20 s alone, 1.00-2.00 s as 2 at once (2 rounds; "
            "the slowest at once 2.00 times the fastest alone); uneven (the slowest loop 2.00 times the fastest, "
            "above 1.25)") in p.stdout
    assert p.stdout.count("core probe") == 1
    assert png.stat().st_size > 0


def test_from_refuses_two_files_of_one_size(tmp_path):
    a = _run_file(tmp_path / "a.json", 1e6, [(20.0, 22.0)])
    b = _run_file(tmp_path / "b.json", 1e6, [(19.0, 21.0)])
    p = _speed("--from", f"{a},{b}")
    assert p.returncode != 0
    assert f"{b} repeats a size" in p.stderr and "Traceback" not in p.stderr


def test_from_names_a_file_that_is_not_a_run(tmp_path):
    a = _run_file(tmp_path / "a.json", 1e6, [(20.0, 22.0)])
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    for other in (bad, tmp_path / "missing.json"):
        p = _speed("--from", f"{a},{other}")
        assert p.returncode != 0
        assert f"{other} is not a --json file of speed.py" in p.stderr and "Traceback" not in p.stderr


def test_stage_table_gives_the_grid_stage_over_both_yardsticks(tmp_path):
    """The grid stage's time over one memory pass and over the bare rasterization, from the run of
    median time; an older file without the bare rasterization shows a dash there."""
    a = _run_file(tmp_path / "a.json", 1e6, [(20.0, 22.0)])
    b = _run_file(tmp_path / "b.json", 1e7, [(160.0, 300.0)])
    for path, runs in ((a, [(6.0, 0.012, 0.8), (8.0, 0.010, 1.0), (7.0, 0.014, 0.7)]), (b, [(55.0, 0.1, None)])):
        d = json.loads(path.read_text())
        c = d["cases"][0]
        for k, (grid, mem, bare) in enumerate(runs):
            r = dict(method="contourdtm", target=c["target"], n_vertices=c["n_vertices"], cells=c["cells"],
                     status="ok", wall=grid + 10, peak_rss_mib=1.0, round=k, seconds=grid + 10, import_seconds=0.5,
                     stages=dict(grid=grid), n_tin_vertices=10, n_triangles=20, memory_pass=mem)
            if bare is not None:
                r["bare_raster"] = bare
            d["records"].append(r)
        path.write_text(json.dumps(d))
    p = _speed("--from", f"{a},{b}", "--markdown")
    assert p.returncode == 0, p.stderr
    rows = {ln.split(" | ")[0].strip("| "): [x.strip(" |") for x in ln.split(" | ")]
            for ln in p.stdout.splitlines() if ln.startswith("| 1,0") or ln.startswith("| 10,0")}
    # the run of median time (grid 7.0 s): 7.0 / 0.014 = 500 passes, 7.0 / 0.7 = 10.0 bare rasterizations
    assert rows["1,000,007"][-4:] == ["14.00", "500", "0.70", "10.0"]
    assert rows["10,000,007"][-4:] == ["100.00", "550", "—", "—"]


def test_core_probe_times_a_loop_alone_and_as_one_copy_per_core(monkeypatch):
    monkeypatch.syspath_prepend(str(SPEED.parent))
    import speed

    pr = speed.core_probe(copies=2, n=20_000, rounds=2)
    assert pr["copies"] == 2 and len(pr["alone_s"]) == 2 and len(pr["together_s"]) == 4
    assert all(0 < t < 60 for t in pr["alone_s"] + pr["together_s"])
    assert speed.probe_line("end", pr).startswith("core probe (end): a CPU-bound loop ")


def test_probe_line_calls_the_cores_steady_or_uneven(monkeypatch):
    monkeypatch.syspath_prepend(str(SPEED.parent))
    import speed

    steady = dict(copies=2, alone_s=[1.0, 1.1], together_s=[1.05, 1.2, 1.0, 1.25])  # 1.25 / 1.0: at the limit
    assert speed.probe_line("start", steady).endswith("fastest alone); steady")
    # a slow loop alone counts too (the cores' speed drifted between rounds), and so does a copy at once
    # faster than any loop alone (0.8: the machine was slowed while the loop ran alone)
    drift = dict(copies=2, alone_s=[1.0, 1.3], together_s=[1.0, 1.1, 1.0, 1.1])
    assert "; uneven (the slowest loop 1.30 times the fastest, above 1.25)" in speed.probe_line("end", drift)
    quick = dict(copies=2, alone_s=[1.0, 1.1], together_s=[0.8, 1.1, 0.9, 1.0])
    assert "; uneven (the slowest loop 1.38 times the fastest, above 1.25)" in speed.probe_line("end", quick)


def _fidelity():
    """benchmarks/fidelity.py as a module (its folder on sys.path, as when it runs)."""
    import importlib
    sys.path.insert(0, str(SPEED.parent))
    try:
        return importlib.import_module("fidelity")
    finally:
        sys.path.remove(str(SPEED.parent))


def test_fidelity_finds_the_saddle_of_a_quadratic_saddle_and_only_it():
    """z = x^2 - y^2 (plus a tilt that moves the saddle): one saddle point, where the gradient is 0."""
    import numpy as np
    fid = _fidelity()
    c = (np.arange(101) - 50.0) * 10.0
    X, Y = np.meshgrid(c, c[::-1])
    z = (X - 100.0) ** 2 / 1e4 - (Y + 50.0) ** 2 / 1e4  # the saddle at x = 100, y = -50
    (pt,) = fid.saddle_points(z, 10.0)
    assert (X[tuple(pt)], Y[tuple(pt)]) == (100.0, -50.0)
    cells, n = fid.saddle_cells(z, 10.0, 30.0)
    assert n == 1 and cells.sum() == 29  # the cells within 3 cells of it: 29 centres
    assert fid.saddle_points(X / 100.0 + Y / 50.0, 10.0).size == 0  # a plane has none


def test_fidelity_saddle_error_and_the_best_peer():
    """The P95 and the mean of the error over the saddle cells, in % of the interval; the peers' best."""
    import types

    import numpy as np
    fid = _fidelity()
    truth = np.zeros((4, 5))
    case = types.SimpleNamespace(truth=truth, interval=10.0)
    cells = np.zeros(truth.shape, bool)
    cells[1:3, 1:3] = True
    values = truth.copy()
    values[cells] = [1.0, -1.0, 2.0, -2.0]  # off by 10 % and 20 % of the interval, either way
    values[0, 0] = 50.0  # not a saddle cell: not counted
    p95, bias = fid.saddle_error(values, case, cells)
    assert abs(p95 - 20.0) < 1e-9 and abs(bias) < 1e-9
    assert fid._best_peer({"scipy_linear_tin": 54.9, "grass_v.surf.rst": 29.8}) == "29.8 (grass_v.surf.rst)"
    assert fid._best_peer({}) == fid._best_peer(None) == "–"


def test_fidelity_clip_keeps_the_cells_of_the_whole_grid():
    from contourdtm import GridSpec
    from rasterio.transform import from_origin
    fid = _fidelity()
    spec = GridSpec(from_origin(1000.0, 5000.0, 10.0, 10.0), (100, 150), None)
    clip, k = fid.clip_spec(spec, 0.2)
    assert k == 20 and clip.shape == (60, 110)
    assert clip.bounds == (1200.0, 4200.0, 2300.0, 4800.0)
