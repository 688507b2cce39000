"""The QGIS Processing plugin (qgis_plugin/contourdtm_processing).

Its runner (no QGIS needed) against the real command: progress lines, the
one-line error, cancelling. Then, where QGIS is installed (skipped
otherwise), the provider headless under ``qgis_process`` with a throw-away
profile: build, check and qc, compared with the command's own outputs, and a
cancel through PyQGIS. The command run is this interpreter's ``python -m
contourdtm``, passed in ``CONTOURDTM_EXECUTABLE``.
"""
from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pyogrio
import pyogrio.raw
import pytest
import rasterio
import shapely

from contourdtm.cli.build import STAGES

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "qgis_plugin"
CONE = Path(__file__).parent / "data" / "cone.gpkg"
COMMAND = [sys.executable, "-m", "contourdtm"]

sys.path.insert(0, str(PLUGINS))
from contourdtm_processing import runner  # the plugin folder is not on the path

sys.path.remove(str(PLUGINS))


def crossing(path):
    """Three straight contours (100, 110, 120) that cross each other."""
    x0, y0 = 500000.0, 5200000.0
    g = [shapely.LineString([(x0, y0 + 100), (x0 + 1000, y0 + 900)]),
         shapely.LineString([(x0, y0 + 900), (x0 + 1000, y0 + 100)]),
         shapely.LineString([(x0, y0 + 500), (x0 + 1000, y0 + 520)])]
    pyogrio.raw.write(str(path), shapely.to_wkb(np.array(g, dtype=object)), [np.array([100.0, 110.0, 120.0])],
                      ["ELEV"], layer="contour", driver="GPKG", crs="EPSG:32633", geometry_type="LineString")
    return path


def cli(*args):
    """The command itself: (exit status, stdout, stderr)."""
    r = subprocess.run(COMMAND + [str(a) for a in args], check=False, capture_output=True, text=True,
                       timeout=600)
    return r.returncode, r.stdout, r.stderr


def same_raster(a, b):
    with rasterio.open(a) as x, rasterio.open(b) as y:
        assert x.crs == y.crs and x.transform == y.transform and x.shape == y.shape and x.nodata == y.nodata
        np.testing.assert_array_equal(x.read(1), y.read(1))


def no_leftovers(d):
    assert not [n for n in os.listdir(d) if ".part" in n], os.listdir(d)


# --------------------------------------------------------------------------- the runner, without QGIS

def test_find_command_setting_then_environment_then_path(tmp_path):
    exe = tmp_path / "dir with space" / "contourdtm"
    exe.parent.mkdir()
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    env = {"PATH": str(exe.parent), runner.ENV_VAR: "/venv/bin/python -m contourdtm"}
    assert runner.find_command(str(exe), env) == [str(exe)]  # an existing file: taken whole, spaces and all
    assert runner.find_command("'/a b/python' -m contourdtm", env) == ["/a b/python", "-m", "contourdtm"]
    assert runner.find_command(None, env) == ["/venv/bin/python", "-m", "contourdtm"]
    assert runner.find_command("", {"PATH": str(exe.parent)}) == [str(exe)]
    assert runner.find_command(None, {"PATH": str(tmp_path)}) is None


def test_command_env_drops_qgis_own_python_gdal_proj():
    env = runner.command_env({"PATH": "/bin", "PYTHONHOME": "/qgis", "PYTHONPATH": "/qgis/python",
                              "PROJ_LIB": "/qgis/proj", "GDAL_DATA": "/qgis/gdal", "HOME": "/root"})
    assert env == {"PATH": "/bin", "HOME": "/root", "CONTOURDTM_PROGRESS": "lines", "PYTHONUNBUFFERED": "1"}


def test_run_streams_the_build_progress_in_order(tmp_path):
    out, seen = tmp_path / "dtm.tif", []
    status = runner.run(COMMAND + ["build", str(CONE), "-o", str(out), "--resolution", "10", "--tile-size", "64",
                                   "-v"], on_line=seen.append, is_canceled=lambda: False)
    assert status == 0 and out.exists()
    prog = [runner.parse_progress(ln) for ln in seen if runner.parse_progress(ln)]
    stages = [p for p in prog if p[0] == "building"]
    tiles = [p for p in prog if p[0] == "gridding"]
    names = list(STAGES) + ["smoothing"]
    assert [(k, n, item) for _, k, n, item in stages] == [(0, 6, None)] + [(i + 1, 6, s) for i, s in
                                                                            enumerate(names)]
    assert [(k, n) for _, k, n, _ in tiles] == [(k, 4) for k in range(5)]  # 100 x 100 cells in 64-cell tiles
    assert any(ln.startswith("INFO: wrote") for ln in seen)


def test_run_raises_the_command_error_line(tmp_path):
    bad, out = crossing(tmp_path / "cross.gpkg"), tmp_path / "dtm.tif"
    with pytest.raises(runner.CommandError) as e:
        runner.run(COMMAND + ["build", str(bad), "-o", str(out), "--resolution", "10", "--strict"],
                   on_line=lambda ln: None, is_canceled=lambda: False)
    # (build repairs the crossings by default, issue 31: --strict refuses them)
    status, _, err = cli("build", bad, "-o", out, "--resolution", 10, "--strict")
    assert status == 2 and str(e.value) == err.strip()  # the command's one line, as is
    assert str(e.value).startswith("Error: cross: contours of levels 100 and 110 cross")
    assert not out.exists()
    # check finds problems (status 1): a result, not a failure, when allowed
    assert runner.run(COMMAND + ["check", str(bad)], on_line=lambda ln: None, is_canceled=lambda: False,
                      ok_status=(0, 1)) == 1


@pytest.mark.parametrize("sigint", ["default", "ignored"])
def test_run_cancel_interrupts_and_leaves_no_file(tmp_path, sigint):
    """A cancel stops the command within the grace and leaves no file; also where the command inherits
    SIGINT ignored (QGIS started from a background shell or nohup: the children of such a process ignore
    it too)."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if sigint == "ignored" else None
    try:
        _cancel_run(tmp_path)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def _cancel_run(tmp_path):
    out, seen = tmp_path / "dtm.tif", []
    t = {}

    def cancel():
        if "at" not in t and any(ln.startswith("progress: gridding") for ln in seen):
            t["at"] = time.monotonic()
        return "at" in t

    # 500 x 500 cells in 16-cell tiles: the first tile's line comes long before the last
    status = runner.run(COMMAND + ["build", str(CONE), "-o", str(out), "--resolution", "2", "--tile-size", "16"],
                        on_line=seen.append, is_canceled=cancel)
    assert status is None
    assert time.monotonic() - t["at"] < runner.GRACE  # stopped by the interrupt, not killed
    assert not out.exists()
    no_leftovers(tmp_path)


# --------------------------------------------------------------------------- under QGIS

def _qgis_process():
    """qgis_process if it runs; on Debian bookworm (QGIS 3.22) the wrapper
    script passes --noversioncheck from /etc/default/qgis, which qgis_process
    refuses (qgis/QGIS#57683): then the binary beside it, qgis_process.bin."""
    exe = shutil.which("qgis_process")
    if exe is None:
        return None
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    for cand in (exe, exe + ".bin"):
        if os.path.exists(cand) and subprocess.run([cand, "--version"], env=env, check=False, capture_output=True,
                                                   timeout=120).returncode == 0:
            return cand
    return None


QGIS_PROCESS = _qgis_process()
needs_qgis = pytest.mark.skipif(QGIS_PROCESS is None, reason="QGIS (qgis_process) is not installed")


@pytest.fixture(scope="module")
def qgis(tmp_path_factory):
    """Runs ``qgis_process ARGS`` headless in a new profile with the plugin
    enabled: returns (exit status, stdout + stderr)."""
    d = tmp_path_factory.mktemp("qgis")
    (d / "runtime").mkdir(mode=0o700)
    # QGIS's embedded Python finds its home from the first python3 on PATH: this one's (a virtual environment's, or
    # pyenv's) would not do, so qgis_process's folder (/usr/bin, beside Debian's python3) goes first
    path = os.pathsep.join([os.path.dirname(QGIS_PROCESS), os.environ.get("PATH", "")])
    env = dict(os.environ, PATH=path, QT_QPA_PLATFORM="offscreen", QGIS_CUSTOM_CONFIG_PATH=str(d / "profile"),
               XDG_RUNTIME_DIR=str(d / "runtime"), QGIS_PLUGINPATH=str(PLUGINS),
               CONTOURDTM_EXECUTABLE=shlex.join(COMMAND))

    def run(*args):
        r = subprocess.run([QGIS_PROCESS, *map(str, args)], env=env, check=False, capture_output=True, text=True,
                           timeout=600)
        return r.returncode, r.stdout + r.stderr

    status, text = run("plugins", "enable", "contourdtm_processing")
    assert status == 0, text
    run.env = env
    return run


def run_alg(qgis, alg, **params):
    """``qgis_process --json run contourdtm:ALG -- K=V...``: (exit status, JSON or None, all output)."""
    status, text = qgis("--json", "run", f"contourdtm:{alg}", "--", *(f"{k}={v}" for k, v in params.items()))
    start = text.find("{")
    try:
        doc = json.JSONDecoder().raw_decode(text[start:])[0] if start >= 0 else None
    except ValueError:
        doc = None
    return status, doc, text


@pytest.fixture(scope="module")
def built(qgis, tmp_path_factory):
    """contourdtm:build on the cone (10 m cells, an extent, TIN and axis), and the command's own outputs."""
    d = tmp_path_factory.mktemp("built")
    ext = (500200.0, 5200200.0, 500800.0, 5200700.0)
    status, doc, text = run_alg(qgis, "build", INPUT=CONE, RESOLUTION=10,
                                EXTENT=f"{ext[0]},{ext[2]},{ext[1]},{ext[3]} [EPSG:32633]", OUTPUT=d / "dtm.tif",
                                TIN=d / "tin.gpkg", AXIS=d / "axis.gpkg")
    assert status == 0, text
    status, _, err = cli("build", CONE, "-o", d / "cli.tif", "--resolution", 10, "--extent", *ext,
                         "--tin", d / "cli_tin.gpkg", "--axis", d / "cli_axis.gpkg")
    assert status == 0, err
    return d, doc


@needs_qgis
def test_qgis_process_lists_the_algorithms(qgis):
    status, text = qgis("list")
    assert status == 0, text
    for alg in ("contourdtm:build", "contourdtm:check", "contourdtm:qc"):
        assert alg in text


@needs_qgis
def test_the_zip_installs_as_a_plugin(qgis, tmp_path):
    """The zip of the folder (as the README makes it), unpacked where QGIS's
    'Install from ZIP' puts it (the profile's python/plugins), without
    QGIS_PLUGINPATH."""
    z = tmp_path / "contourdtm_processing.zip"
    with zipfile.ZipFile(z, "w") as f:
        for p in sorted((PLUGINS / "contourdtm_processing").rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts:
                f.write(p, p.relative_to(PLUGINS).as_posix())
    profile = tmp_path / "profile"
    with zipfile.ZipFile(z) as f:
        f.extractall(profile / "profiles" / "default" / "python" / "plugins")
    env = {k: v for k, v in qgis.env.items() if k != "QGIS_PLUGINPATH"}
    env["QGIS_CUSTOM_CONFIG_PATH"] = str(profile)
    for args in (["plugins", "enable", "contourdtm_processing"], ["list"]):
        r = subprocess.run([QGIS_PROCESS, *args], env=env, check=False, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
    assert "contourdtm:build" in r.stdout and "contourdtm:qc" in r.stdout


@needs_qgis
def test_qgis_build_is_the_command_s_build(built):
    d, doc = built
    assert doc["results"] == {"OUTPUT": str(d / "dtm.tif"), "TIN": str(d / "tin.gpkg"), "AXIS": str(d / "axis.gpkg")}
    same_raster(d / "dtm.tif", d / "cli.tif")
    with rasterio.open(d / "dtm.tif") as ds:
        assert ds.bounds == (500200.0, 5200200.0, 500800.0, 5200700.0)
    for name in ("tin", "axis"):
        a, b = pyogrio.read_info(d / f"{name}.gpkg"), pyogrio.read_info(d / f"cli_{name}.gpkg")
        assert a["features"] == b["features"] > 0 and a["geometry_type"] == b["geometry_type"]
    # the command's messages reach QGIS's log
    info = doc["log"]["info"]
    assert any(ln.startswith("read 19 contour lines") for ln in info) and any(ln.startswith("wrote ") for ln in info)
    no_leftovers(d)


@needs_qgis
def test_qgis_build_exports_a_filtered_layer(qgis, tmp_path):
    """A layer that is no plain file (here one with a subset filter; a memory
    layer alike) goes to the command as a temporary GeoPackage; with a
    reference raster and the linear surface."""
    ref = tmp_path / "ref.tif"
    with rasterio.open(ref, "w", driver="GTiff", width=37, height=23, count=1, dtype="float32", crs="EPSG:32633",
                       transform=rasterio.transform.from_origin(500100.0, 5200900.0, 20.0, 25.0)) as ds:
        ds.write(np.zeros((1, 23, 37), np.float32))
    status, doc, text = run_alg(qgis, "build", INPUT=f'{CONE}|layername=contour|subset="ELEV" <= 175', LIKE=ref,
                                SURFACE=1, JOBS=1, OUTPUT=tmp_path / "dtm.tif")
    assert status == 0, text
    assert any("read 15 contour lines" in ln for ln in doc["log"]["info"])  # of the 19
    meta, _, geom, fields = pyogrio.raw.read(CONE, where="ELEV <= 175")
    pyogrio.raw.write(str(tmp_path / "sub.gpkg"), geom, fields, meta["fields"], layer="contour", driver="GPKG",
                      crs=meta["crs"], geometry_type="LineString")
    status, _, err = cli("build", tmp_path / "sub.gpkg", "-o", tmp_path / "cli.tif", "--like", ref, "--surface",
                         "linear")
    assert status == 0, err
    same_raster(tmp_path / "dtm.tif", tmp_path / "cli.tif")


@needs_qgis
def test_qgis_check_reports_the_problems(qgis, tmp_path):
    bad = crossing(tmp_path / "cross.gpkg")
    status, doc, text = run_alg(qgis, "check", INPUT=bad, OUTPUT=tmp_path / "problems.gpkg")
    assert status == 0, text  # problems found are the result, not a failure
    _, out, _ = cli("check", bad)
    assert doc["results"]["PROBLEMS"] == 3 == len(out.splitlines())
    for ln in out.splitlines():
        assert ln in doc["log"]["info"]
    _, _, _, f = pyogrio.raw.read(tmp_path / "problems.gpkg", columns=["kind"])
    assert list(f[0]) == ["cross"] * 3
    status, doc, text = run_alg(qgis, "check", INPUT=CONE)
    assert status == 0 and doc["results"]["PROBLEMS"] == 0, text


@needs_qgis
def test_qgis_qc_writes_the_report(qgis, built, tmp_path):
    d, _ = built
    rep = tmp_path / "report"
    status, doc, text = run_alg(qgis, "qc", DTM=d / "dtm.tif", INPUT=CONE, TIN=d / "tin.gpkg", OUTPUT=rep)
    assert status == 0, text
    assert doc["results"]["HTML"] == str(rep / "index.html") and (rep / "index.html").is_file()
    q = json.loads((rep / "qc.json").read_text())
    assert q["inputs"]["n_lines"] == 19 and q["inputs"]["interval"] == 5.0
    assert q["tin"]["triangles_on_one_contour"] == 0 and q["tin"]["edges_crossing_contours"] == 0
    assert any(ln.startswith("replication:") for ln in doc["log"]["info"])  # the command's summary


@needs_qgis
def drawn_twice(path):
    """A contour drawn twice, at levels 100 and 110, inside a 90 ring: a contradiction no repair mends
    (build repairs crossings by default, issue 31)."""
    x0, y0 = 500000.0, 5200000.0
    line = shapely.LineString([(x0 + 200, y0 + 500), (x0 + 800, y0 + 520)])
    g = [shapely.Point(x0 + 500, y0 + 500).buffer(450).exterior, line, line]
    pyogrio.raw.write(str(path), shapely.to_wkb(np.array(g, dtype=object)), [np.array([90.0, 100.0, 110.0])],
                      ["ELEV"], layer="contour", driver="GPKG", crs="EPSG:32633", geometry_type="LineString")
    return path


def test_qgis_bad_input_fails_with_the_command_s_error(qgis, tmp_path):
    bad, out = drawn_twice(tmp_path / "twice.gpkg"), tmp_path / "dtm.tif"
    status, _, text = run_alg(qgis, "build", INPUT=bad, RESOLUTION=10, OUTPUT=out)
    assert status != 0
    _, _, err = cli("build", bad, "-o", tmp_path / "cli.tif", "--resolution", 10)
    assert err.strip().startswith("Error: cross:") and err.strip() in text
    assert "Traceback" not in text
    assert not out.exists()
    no_leftovers(tmp_path)
    status, _, text = run_alg(qgis, "build", INPUT=CONE, OUTPUT=out)  # no grid given: the plugin's own message
    assert status != 0 and "give the output grid" in text


CANCEL_SCRIPT = r"""
import json, sys, time
from qgis.core import QgsApplication, QgsProcessingException, QgsProcessingFeedback
app = QgsApplication([], False)
app.initQgis()
sys.path.append("/usr/share/qgis/python/plugins")
import processing
from processing.core.Processing import Processing
Processing.initialize()
sys.path.insert(0, sys.argv[1])
from contourdtm_processing.provider import ContourDTMProvider
provider = ContourDTMProvider()  # kept: the registry does not keep the Python object alive
QgsApplication.processingRegistry().addProvider(provider)
feedback, seen = QgsProcessingFeedback(), {}

def on_progress(p):
    if p > 0 and "at" not in seen:  # the second stage of the TIN has started
        seen["at"] = time.monotonic()
        feedback.cancel()

feedback.progressChanged.connect(on_progress)
try:
    processing.run("contourdtm:build", {"INPUT": sys.argv[2], "RESOLUTION": 2, "OUTPUT": sys.argv[3]},
                   feedback=feedback)
    error = None
except QgsProcessingException as e:
    error = str(e)
print(json.dumps({"error": error, "after_cancel": time.monotonic() - seen.get("at", 0)}))
"""


@needs_qgis
def test_pyqgis_cancel_interrupts_the_command(qgis, tmp_path):
    """In QGIS's own Python (as in the desktop): feedback.cancel() stops the
    command at once, the algorithm fails with 'canceled', no file is left."""
    py = "/usr/bin/python3"  # assumption: Debian's python3-qgis, for the system Python
    if subprocess.run([py, "-c", "import qgis.core"], check=False, capture_output=True).returncode != 0:
        pytest.skip("no Python with PyQGIS at /usr/bin/python3")
    out = tmp_path / "dtm.tif"
    r = subprocess.run([py, "-c", CANCEL_SCRIPT, str(PLUGINS), str(CONE), str(out)], env=qgis.env, check=False,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["error"] and res["error"].startswith("canceled"), res
    assert res["after_cancel"] < runner.GRACE, res
    assert not out.exists()
    no_leftovers(tmp_path)
