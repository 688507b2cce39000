"""Speed of contourdtm against a Delaunay linear TIN and GRASS r.surf.contour (issue 5, point 1).

Synthetic fractal terrains (fixed seeds) are contoured to about 10^4, 10^5, 10^6 (and, on
request, 10^7) contour vertices and gridded onto 10^6 to 10^8 cells. For each size, in the
same run, on the same contours and grid template, it times:

* ``contourdtm`` stage by stage (read, the TIN's own stages from ``tin.stats["timings"]``,
  grid, write), in a fresh subprocess (``--one contourdtm``) so that the peak RSS is per run;
  after it, the yardstick of the issue's grid target, one memory-bound pass over the output
  array (``memory_pass``: the grid's float64 values copied to another array in memory), and the
  grid stage's time over it; and the bare rasterization of this TIN (``bare_raster``: its planar
  triangles sampled once at the cell centres, the grid stage's first step alone, in one call), and
  the grid stage's time over that;
* ``contourdtm-cli``: the whole ``contourdtm build CONTOURS --field ELEV --like TEMPLATE -o OUT``
  call (the shared harness's command);
* ``scipy_linear_tin``: ``scipy.interpolate.griddata(method="linear")`` on the deduplicated
  contour vertices at the cell centres, read to write, in a fresh subprocess (``--one scipy``);
* ``gdal_grid``: ``gdal_grid -a linear:radius=0 -zfield ELEV`` on the same file (every vertex of the
  lines, GDAL's Delaunay TIN) onto the same grid, issue 34's yardstick; skipped with a note when
  ``gdal_grid`` is absent;
* ``grass_r.surf.contour``: the harness's ``grass --tmp-location EPSG:<epsg> --exec`` session
  (``v.in.ogr``, ``g.region`` from numbers, ``v.to.rast use=attr``, ``r.surf.contour``,
  ``r.out.gdal``), skipped with a note when ``grass`` is absent.

With ``--repeat N`` every method runs N rounds on each case, one method after the other in each
round (so that a drift of the machine's speed falls on all alike): the tables give each method's
median wall time and its range, and the ratio is the median of the rounds' ratios.

Before the runs, contourdtm's modules are byte-compiled where they are installed (as ``pip
install`` does; an editable install with ``PYTHONDONTWRITEBYTECODE`` set would compile them from
source in every process). Every method runs in its own process under a timeout; its peak RSS is
the ``ru_maxrss`` that ``os.wait4`` reports for it (the largest of the process and the children
it waited for).
The ratio column is contourdtm's end-to-end CLI wall time divided by the method's
(whole-process wall times for all, so the comparison is like for like). Before the runs and after
them, ``core_probe`` times a CPU-bound loop alone and as one copy per core at once: how much a busy
host slows the cores apart from the runs (``probe_line`` calls them steady, or uneven above
:data:`UNEVEN`).

The terrain recipe is the shared harness's (``../shared/eval/dem_io.py``, ``fractal`` and
``synthetic``): spectral synthesis with random phases and amplitude |k|^-1.8 (Hurst 0.8), a
fixed seed, an n x n grid of 10 m cells, scaled to 300 m of relief above 100 m, placed at
(500000, 4000000) in EPSG:32633. It is contoured with ``gdal_contour -a ELEV -i CI -f GPKG``
(the harness's call; contourpy when ``gdal_contour`` is missing), CI chosen (with contourpy's
vertex count) so that the contours have about the target number of vertices.

    python benchmarks/speed.py                                # 1e4, 1e5, 1e6 vertices
    python benchmarks/speed.py --sizes 1e4,1e5 --markdown --json speed.json --plot speed.png
    python benchmarks/speed.py --sizes 1e7 --cells 1e8 --timeout 3600
    python benchmarks/speed.py --repeat 3                     # medians of 3 rounds
    python benchmarks/speed.py --from a.json,b.json --plot speed.png   # earlier runs together
    python benchmarks/speed.py --first-run --markdown          # a new user's first contact (below)

``--first-run`` measures a new user's first contact instead of the sizes: it makes a new virtual
environment in the work folder, ``pip install``-s this checkout into it (with its pip's usual
sources), and times there, each in a new empty folder: the first ``contourdtm demo`` (it compiles
and caches the kernels the demo needs), the second, and then, median of three each, a tiny build
(four rings, 100 x 100 cells; the fixed cost of a run) and the bare imports of contourdtm's heavy
dependencies (numpy, scipy, shapely, rasterio, pyogrio), and their difference. The first demo runs
with a listener of numba's compile events (:data:`COMPILE_TIMES`): a second table gives the
kernels that took longest to compile, each one's own time (less that of the kernels and numba's
own overloads compiled within it) and with them, and how many type variants it compiled.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from statistics import median

import _machine  # this folder (the script's) is on sys.path

HERE = Path(__file__).resolve()
EPSG = 32633
X0, Y0 = 500000.0, 4000000.0  # the harness's invented UTM 33N placement
CELL = 10.0  # terrain cell, m (the harness's)
RELIEF = 300.0  # m (the harness's)
NODATA = -9999.0
METHODS = ("contourdtm", "contourdtm-cli", "scipy_linear_tin", "gdal_grid", "grass_r.surf.contour")

# The harness's GRASS session (../shared/eval/methods.py), as benchmarks/accuracy.py runs it.
GRASS_SCRIPT = """\
set -e
export GRASS_OVERWRITE=1
v.in.ogr -o --quiet input={contours} layer=contour output=contours
g.region n={n} s={s} e={e} w={w} rows={rows} cols={cols}
v.to.rast --quiet input=contours type=line output=crast use=attr attribute_column=ELEV
r.surf.contour input=crast output=dem
r.out.gdal -c -f --quiet input=dem output={out} format=GTiff type=Float32 nodata={nodata} createopt=COMPRESS=DEFLATE
"""

STAGES = ("read", "prepare", "contours", "faces", "axis", "heights", "triangulation", "smoothing", "grid", "write")


# --------------------------------------------------------------------------- terrain and contours

def fractal(n: int, seed: int = 1, hurst: float = 0.8):
    """The shared harness's ``dem_io.fractal``: spectral synthesis, random phases, amplitude
    |k|^-(H+1) = |k|^-1.8, fixed seed; unscaled, periodic."""
    import numpy as np
    rng = np.random.default_rng(seed)
    kx = np.fft.rfftfreq(n)
    ky = np.fft.fftfreq(n)
    k = np.hypot(ky[:, None], kx[None, :])
    k[0, 0] = 1.0
    amp = k ** -(hurst + 1.0)
    amp[0, 0] = 0.0
    spec = amp * (rng.standard_normal(amp.shape) + 1j * rng.standard_normal(amp.shape))
    return np.fft.irfft2(spec, s=(n, n))


def terrain(n, seed):
    """The harness's ``synthetic("fractal", n, cell=10, relief=300, seed)`` scaling."""
    z = fractal(n, seed)
    return (z - z.min()) / (z.max() - z.min()) * RELIEF + 100.0


def terrain_side(vertices):
    """Terrain cells a side for a target vertex count (a power of two, about 1.3 sqrt(V):
    128, 512, 1024, 4096 for 1e4 .. 1e7), so that the contours are some tens to hundreds of levels."""
    return int(2 ** round(math.log2(1.3 * math.sqrt(vertices))))


def count_vertices(gen, zmin, zmax, ci):
    import numpy as np
    levels = np.arange(math.ceil(zmin / ci) * ci, zmax, ci)
    return sum(sum(len(a) for a in gen.lines(v)) for v in levels), len(levels)


def choose_interval(z, target):
    """CI whose contours (multiples of CI, contourpy's vertex count) have about ``target`` vertices."""
    import contourpy
    gen = contourpy.contour_generator(z=z, line_type="Separate")
    zmin, zmax = float(z.min()), float(z.max())
    n = z.shape[0]
    ci = (zmax - zmin) * 6.0 * n / target  # about 6 vertices per level and terrain cell a side
    for _ in range(4):
        nv, _ = count_vertices(gen, zmin, zmax, ci)
        if nv == 0:
            ci /= 4
            continue
        if abs(nv / target - 1) < 0.03:
            break
        ci *= nv / target
    return ci


def write_tif(path, z, transform, nodata=None):
    import numpy as np
    import rasterio
    prof = dict(driver="GTiff", height=z.shape[0], width=z.shape[1], count=1, dtype="float32",
                crs=f"EPSG:{EPSG}", transform=transform, compress="deflate", tiled=True)
    if nodata is not None:
        prof["nodata"] = nodata
        z = np.where(np.isfinite(z), z, nodata)
    with rasterio.open(path, "w", **prof) as ds:
        ds.write(z.astype(np.float32), 1)


def write_template(path, side, L):
    """A zero grid of side x side cells over the terrain's extent, written in strips."""
    import numpy as np
    import rasterio
    from affine import Affine
    res = L / side
    prof = dict(driver="GTiff", height=side, width=side, count=1, dtype="float32", crs=f"EPSG:{EPSG}",
                transform=Affine(res, 0, X0, 0, -res, Y0 + L), compress="deflate", tiled=True,
                BIGTIFF="IF_SAFER")
    with rasterio.open(path, "w", **prof) as ds:
        step = max(1, min(side, 2 ** 24 // side))
        for r in range(0, side, step):
            h = min(step, side - r)
            ds.write(np.zeros((h, side), np.float32), 1, window=rasterio.windows.Window(0, r, side, h))


def make_case(target, cells, seed, d: Path, notes):
    """Terrain, contours and grid template of one size; returns the case's description."""
    import numpy as np
    import contourpy
    import pyogrio
    import shapely
    from affine import Affine
    d.mkdir(parents=True, exist_ok=True)
    n = terrain_side(target)
    L = n * CELL
    side = int(round(math.sqrt(cells)))
    t0 = time.perf_counter()
    z = terrain(n, seed)
    ci = choose_interval(z, target)
    truth = d / "terrain.tif"
    write_tif(truth, z, Affine(CELL, 0, X0, 0, -CELL, Y0 + L))
    gpkg = d / "contours.gpkg"
    if gpkg.exists():
        gpkg.unlink()
    if shutil.which("gdal_contour"):
        subprocess.run(["gdal_contour", "-q", "-a", "ELEV", "-i", repr(float(ci)), "-f", "GPKG", str(truth), str(gpkg)],
                       check=True, capture_output=True)
        how = "gdal_contour"
    else:
        note = "gdal_contour is missing: contours by contourpy on the terrain's cell centres"
        if note not in notes:
            notes.append(note)
        gen = contourpy.contour_generator(z=z, line_type="Separate")
        geoms, elev = [], []
        for v in np.arange(math.ceil(z.min() / ci) * ci, z.max(), ci):
            for a in gen.lines(v):
                if len(a) >= 2:
                    xy = np.column_stack([X0 + (a[:, 0] + 0.5) * CELL, Y0 + L - (a[:, 1] + 0.5) * CELL])
                    geoms.append(shapely.linestrings(xy))
                    elev.append(float(v))
        pyogrio.raw.write(str(gpkg), shapely.to_wkb(np.array(geoms, dtype=object)), [np.array(elev)], ["ELEV"],
                          layer="contour", driver="GPKG", geometry_type="LineString", crs=f"EPSG:{EPSG}")
        how = "contourpy"
    _, _, geoms, _ = pyogrio.raw.read(str(gpkg), columns=["ELEV"])
    g = shapely.from_wkb(geoms)
    nv = int(shapely.get_num_coordinates(g).sum())
    template = d / "template.tif"
    write_template(template, side, L)
    return dict(target=target, seed=seed, terrain_n=n, terrain_cell=CELL, relief=RELIEF, interval=ci,
                contoured_by=how, n_lines=int(len(g)), n_vertices=nv, grid_side=side, cells=side * side,
                resolution=L / side, extent=[X0, Y0, X0 + L, Y0 + L], contours=str(gpkg), template=str(template),
                dir=str(d), prepare_seconds=time.perf_counter() - t0)


# --------------------------------------------------------------------------- one method, in its own process

def peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def one_contourdtm(contours, template, out):
    """The CLI's build, stage by stage (read, prepare, the TIN's stages, grid, write)."""
    import numpy as np
    t_start = time.perf_counter()
    import contourdtm
    from contourdtm import io
    from contourdtm.grid import NODATA as CNODATA, grid_tin
    from contourdtm.pipeline import build_tin, default_spacing, prepare_contours
    from contourdtm._memory import fewer_gc_passes, keep_freed_memory
    keep_freed_memory()  # as the CLI does
    fewer_gc_passes()
    t_import = time.perf_counter() - t_start
    st = {}
    t = time.perf_counter()
    cs = contourdtm.read_contours(contours, field="ELEV")
    spec = io.read_grid_spec(template)
    st["read"] = time.perf_counter() - t
    t = time.perf_counter()
    res = min(spec.resolution)
    cs = prepare_contours(cs, spec.bounds, snap_tolerance=res)  # as the CLI does: repairs, then the checks
    st["prepare"] = time.perf_counter() - t
    def progress(name):  # on stderr as it goes, so that a run killed at the timeout tells how far it got
        print(f"stage {name} started at {time.perf_counter() - t_start:.2f} s", file=sys.stderr, flush=True)
    progress("faces..smoothing (build_tin)")
    tin = build_tin(cs, frame=spec.bounds, spacing=default_spacing(cs, res), densify=0.0,  # as the CLI
                    progress=progress)
    progress("grid")
    st.update(tin.stats["timings"])
    t = time.perf_counter()
    grid = grid_tin(tin, like=spec)
    st["grid"] = time.perf_counter() - t
    t = time.perf_counter()
    io.write_geotiff(out, grid, nodata=CNODATA, overwrite=True)
    st["write"] = time.perf_counter() - t
    return dict(stages=st, import_seconds=t_import, seconds=sum(st.values()), memory_pass=memory_pass(grid.values),
                bare_raster=bare_raster(tin, spec),
                n_input_vertices=int(tin.stats["n_input_vertices"]), n_tin_vertices=int(tin.stats["n_vertices"]),
                n_triangles=int(tin.stats["n_triangles"]), n_faces=int(tin.stats["n_faces"]),
                nan_cells=int(np.isnan(grid.values).sum()))


def bare_raster(tin, spec, repeat=3):
    """Seconds of the bare rasterization of this TIN: its planar triangles sampled at the cell centres
    once, in one call of :func:`contourdtm.grid.rasterize` (the grid stage's first step alone, on all
    cores; no breaks, footprint range, contour fit nor drainage, one window; the least of ``repeat``)."""
    import numpy as np
    from contourdtm.grid import rasterize
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        rasterize(tin.xy, tin.z, tin.triangles, spec, origin=tin.origin)
        best = min(best, time.perf_counter() - t)
    return best


def memory_pass(values, repeat=5):
    """Seconds of one memory-bound pass over the output array (issue 5's yardstick for the grid stage):
    every cell of the grid's values (float64, as the grid stage makes them) read once and written once
    to another array, both already in memory (``np.copyto``; the least of ``repeat``)."""
    import numpy as np
    dst = np.empty_like(values)
    np.copyto(dst, values)  # fault its pages in first
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        np.copyto(dst, values)
        best = min(best, time.perf_counter() - t)
    return best


def one_scipy(contours, template, out):
    """Delaunay TIN of the deduplicated contour vertices, griddata(linear) at the cell centres."""
    import numpy as np
    import pyogrio
    import rasterio
    import shapely
    from scipy.interpolate import griddata
    st = {}
    t = time.perf_counter()
    _, _, geoms, fields = pyogrio.raw.read(str(contours), columns=["ELEV"])
    xy, idx = shapely.get_coordinates(shapely.from_wkb(geoms), return_index=True)
    z = np.asarray(fields[0], dtype=np.float64)[idx]
    with rasterio.open(template) as ds:
        transform, shape = ds.transform, ds.shape
    st["read"] = time.perf_counter() - t
    t = time.perf_counter()
    _, keep = np.unique(np.round(xy, 6), axis=0, return_index=True)
    rows, cols = shape
    xs = transform.c + (np.arange(cols) + 0.5) * transform.a
    ys = transform.f + (np.arange(rows) + 0.5) * transform.e
    zi = griddata(xy[keep], z[keep], tuple(np.meshgrid(xs, ys)), method="linear")
    st["griddata"] = time.perf_counter() - t
    t = time.perf_counter()
    write_tif(out, zi, transform, nodata=NODATA)
    st["write"] = time.perf_counter() - t
    return dict(stages=st, seconds=sum(st.values()), n_unique_vertices=int(len(keep)))


# --------------------------------------------------------------------------- the machine's state

PROBE = "import time\nt = time.perf_counter()\nx = 0\nfor i in range({n}): x += i\nprint(time.perf_counter() - t)"


def core_probe(copies=None, n=10_000_000, rounds=3):
    """How fast this machine's cores are now, apart from the runs: the seconds of a CPU-bound Python
    loop run alone, then as ``copies`` processes at once (default: one per core), ``rounds`` times
    each. On a machine with nothing else to do the copies take as long as the loop alone; on a VM
    whose host is busy the copies beside the first one get less (on the 2-core VM of the README's
    tables, in a slow hour: 0.98-0.99 s alone and, in each of three rounds, one copy 0.97-1.14 s
    and the other 1.47-1.73 s: one core slower than the other), and so does every method that keeps
    the cores busy, more than one that runs on one core."""
    copies = copies or os.cpu_count() or 1

    def run(k):
        ps = [subprocess.Popen([sys.executable, "-c", PROBE.format(n=int(n))], stdout=subprocess.PIPE, text=True)
              for _ in range(k)]
        return [round(float(q.communicate()[0]), 3) for q in ps]

    alone, together = [], []
    for _ in range(rounds):
        alone += run(1)
        together += run(copies)
    return dict(copies=copies, alone_s=alone, together_s=together)


#: A probe whose slowest loop, alone or at once, took more than this many times its fastest: the cores
#: did not run at one speed. (An assumption: on an idle machine the copies at once take what the loop
#: alone takes, within the few per cent of turbo clocks; every probe on the README's VM gave 1.4-2.1.)
UNEVEN = 1.25


def probe_line(when, pr):
    """One line of a :func:`core_probe` result, with its verdict: steady, or uneven (:data:`UNEVEN`), when
    the wall times of the runs beside it tell as much of the host's hour as of the methods."""
    a, t = pr["alone_s"], pr["together_s"]
    spread = max(a + t) / min(a + t)
    verdict = ("steady" if spread <= UNEVEN else
               f"uneven (the slowest loop {spread:.2f} times the fastest, above {UNEVEN}): the cores did not "
               f"run at one speed, and the wall times beside it are the host's as much as the methods'")
    return (f"core probe ({when}): a CPU-bound loop {min(a):.2f}-{max(a):.2f} s alone, {min(t):.2f}-{max(t):.2f} s "
            f"as {pr['copies']} at once ({len(a)} rounds; the slowest at once {max(t) / min(a):.2f} times the "
            f"fastest alone); {verdict}")


# --------------------------------------------------------------------------- running and timing processes

def run_timed(cmd, timeout, cwd=None, env=None):
    """Run ``cmd`` in a new session; (status, wall seconds, peak RSS MiB, stdout, stderr)."""
    with tempfile.TemporaryFile() as fo, tempfile.TemporaryFile() as fe:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=fo, stderr=fe, cwd=cwd, env=env, start_new_session=True)
        status = None
        while True:
            pid, code, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                wall = time.perf_counter() - t0
                p.returncode = os.waitstatus_to_exitcode(code)
                status = status or ("ok" if p.returncode == 0 else f"failed ({p.returncode})")
                break
            if time.perf_counter() - t0 > timeout and status is None:
                status = "timeout"
                with _quiet():
                    os.killpg(p.pid, signal.SIGKILL)
            time.sleep(0.02)
        fo.seek(0)
        fe.seek(0)
        out, err = fo.read().decode(errors="replace"), fe.read().decode(errors="replace")
    return status, wall, ru.ru_maxrss / 1024.0, out, err


class _quiet:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return exc[0] is ProcessLookupError or exc[0] is None


def run_method(method, case, timeout):
    d = Path(case["dir"])
    out = d / f"{method}.tif"
    rec = dict(method=method, target=case["target"], n_vertices=case["n_vertices"], cells=case["cells"])
    if method in ("contourdtm", "scipy_linear_tin"):
        cmd = [sys.executable, str(HERE), "--one", method, case["contours"], case["template"], str(out)]
    elif method == "contourdtm-cli":
        exe = shutil.which("contourdtm") or "contourdtm"
        cmd = [exe, "build", case["contours"], "--field", "ELEV", "--like", case["template"], "-o", str(out),
               "--overwrite", "-q"]
    elif method == "gdal_grid":  # GDAL's Delaunay TIN of the same vertices (issue 34's yardstick)
        xmin, ymin, xmax, ymax = case["extent"]
        n = str(case["grid_side"])
        cmd = ["gdal_grid", "-q", "-a", f"linear:radius=0:nodata={NODATA}", "-zfield", "ELEV", "-txe", repr(xmin),
               repr(xmax), "-tye", repr(ymax), repr(ymin), "-outsize", n, n, "-ot", "Float32", "-of", "GTiff",
               case["contours"], str(out)]
    elif method == "grass_r.surf.contour":
        xmin, ymin, xmax, ymax = case["extent"]
        script = d / "grass_r.surf.contour.sh"
        script.write_text(GRASS_SCRIPT.format(contours=case["contours"], n=repr(ymax), s=repr(ymin), e=repr(xmax),
                                              w=repr(xmin), rows=case["grid_side"], cols=case["grid_side"],
                                              out=out, nodata=NODATA))
        cmd = ["grass", "--tmp-location", f"EPSG:{EPSG}", "--exec", "bash", str(script)]
    else:
        raise ValueError(f"unknown method {method!r}")
    status, wall, rss, so, se = run_timed(cmd, timeout, cwd=str(d))
    rec.update(status=status, wall=wall, peak_rss_mib=rss)
    if status == "ok" and method in ("contourdtm", "scipy_linear_tin"):
        rec.update(json.loads(so.strip().splitlines()[-1]))
    elif status != "ok":
        rec["log"] = (se or so)[-2000:]
        reached = [ln for ln in se.splitlines() if ln.startswith("stage ")]
        if reached:
            rec["last_stage"] = reached[-1]
    return rec


# --------------------------------------------------------------------------- first contact

#: What a run imports before contourdtm's own work: the yardstick of a run's fixed cost.
BARE_IMPORTS = "import numpy, scipy, shapely, rasterio, pyogrio"

#: Four rings at levels 10..40 round a hill, in EPSG:32633; the tiny build grids them onto 100 x 100 cells.
TINY_RINGS = f"""\
import sys
import numpy as np, pyogrio, shapely
t = np.linspace(0, 2 * np.pi, 41)
geoms = [shapely.LineString(np.c_[{X0} + 500 + r * np.cos(t), {Y0} + 500 + r * np.sin(t)]) for r in (400, 300, 200, 100)]
pyogrio.raw.write(sys.argv[1], shapely.to_wkb(geoms), [np.array([10.0, 20.0, 30.0, 40.0])], ["ELEV"],
                  crs="EPSG:{EPSG}", driver="GPKG", geometry_type="LineString")
"""


#: The command line run with each numba dispatcher's compile time recorded (its ``numba:compile`` events;
#: own: less the dispatchers compiled within it), written as JSON to argv[1] at exit; argv[2:]: the
#: command's arguments. (Cache loads are not compiles: they are not counted.)
COMPILE_TIMES = """\
import atexit, json, sys, time
from numba.core import event
own, total, variants, stack = {}, {}, {}, []
class Listener(event.Listener):
    def on_start(self, ev):
        f = ev.data["dispatcher"].py_func
        stack.append([f.__module__ + "." + f.__qualname__, time.perf_counter(), 0.0])
    def on_end(self, ev):
        name, t0, inner = stack.pop()
        dt = time.perf_counter() - t0
        own[name] = own.get(name, 0.0) + dt - inner
        total[name] = total.get(name, 0.0) + dt
        variants[name] = variants.get(name, 0) + 1
        if stack:
            stack[-1][2] += dt
event.register("numba:compile", Listener())
out = sys.argv[1]
atexit.register(lambda: open(out, "w").write(json.dumps(dict(own=own, total=total, variants=variants))))
sys.argv = ["contourdtm"] + sys.argv[2:]
from contourdtm.cli.main import cli
cli(prog_name="contourdtm")
"""


def first_run(out: Path, timeout, repeat=3):
    """A new user's first contact (``--first-run``): records of the install and the runs in a new venv."""
    repo = HERE.parent.parent
    out.mkdir(parents=True, exist_ok=True)
    venv = out / "venv"
    py, exe = venv / "bin" / "python", venv / "bin" / "contourdtm"
    recs = []

    def timed(what, cmd, cwd=None):
        d = Path(tempfile.mkdtemp(prefix="run-", dir=out)) if cwd is None else cwd
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        status, wall, rss, so, se = run_timed([str(c) for c in cmd], timeout, cwd=str(d))
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the run's CPU: less than its wall on a busy host
        cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
        rec = dict(what=what, status=status, wall=wall, cpu=cpu, peak_rss_mib=rss)
        if status != "ok":
            rec["log"] = (se or so)[-2000:]
        recs.append(rec)
        print(f"  {what:58s} {status:10s} {wall:8.2f} s  (cpu {cpu:.2f} s)", flush=True)
        return rec

    timed("python -m venv", [sys.executable, "-m", "venv", venv], cwd=out)
    timed("pip install . (the checkout, into the new venv)", [py, "-m", "pip", "install", "-q", repo], cwd=out)
    compiles = (out / "first-demo-compiles.json").resolve()
    rec = timed("first contourdtm demo", [py, "-c", COMPILE_TIMES, compiles, "demo", "-q"])
    if compiles.exists():
        rec["compiles"] = json.loads(compiles.read_text())
    timed("second contourdtm demo", [exe, "demo", "-q"])
    rings = out / "rings.gpkg"
    timed("(the tiny map: four rings)", [py, "-c", TINY_RINGS, rings], cwd=out)
    build = [exe, "build", rings, "--field", "ELEV", "--resolution", "10", "--extent", X0, Y0, X0 + 1000, Y0 + 1000,
             "-o", "tiny.tif", "-q"]
    timed("tiny build (warm-up)", build)
    for k in range(repeat):
        timed("tiny build: four rings, 100 x 100 cells", build)
        timed(f"bare imports: {BARE_IMPORTS[7:]}", [py, "-c", BARE_IMPORTS])
    return recs


def first_run_table(recs, markdown, top_kernels=12):
    """The first-contact table: each step's wall and CPU time (the medians of the repeated ones), and
    the tiny build above the bare imports."""
    by = {}
    for r in recs:
        ok = r["status"] == "ok"
        by.setdefault(r["what"], []).append((r["wall"] if ok else math.nan, r.get("cpu", math.nan) if ok else math.nan))
    rows = [(w, fmt_s(median(x for x, _ in v)), fmt_s(median(c for _, c in v)), str(len(v)))
            for w, v in by.items() if not w.startswith("(")]
    tiny = [v for w, v in by.items() if w.startswith("tiny build:")]
    bare = [v for w, v in by.items() if w.startswith("bare imports")]
    if tiny and bare:
        rows.append(("fixed cost: tiny build above the bare imports",
                     *(fmt_s(median(x[k] for x in tiny[0]) - median(x[k] for x in bare[0])) for k in (0, 1)), ""))
    lines = _render(["first contact, in a new venv", "wall s", "cpu s", "runs"], rows, markdown)
    comp = next((r["compiles"] for r in recs if "compiles" in r), None)
    if comp:
        own = comp["own"]
        mine = sum(v for k, v in own.items() if k.startswith("contourdtm."))
        top = sorted(own.items(), key=lambda kv: -kv[1])[:top_kernels]
        lines += ["", f"the first demo's compiles: {len(own)} dispatchers, {sum(comp['variants'].values())} "
                      f"compiles, {sum(own.values()):.1f} s (contourdtm's kernels {mine:.1f} s, numba's "
                      "overloads the rest); the longest:"]
        lines += _render(["kernel", "own s", "with the ones within s", "variants"],
                         [(k, f"{v:.2f}", f"{comp['total'][k]:.2f}", str(comp["variants"][k])) for k, v in top],
                         markdown)
    return lines


# --------------------------------------------------------------------------- machine, versions, report

def versions():
    import numba
    return dict(_machine.versions(), numba=numba.__version__, numba_threads=int(numba.config.NUMBA_NUM_THREADS))


def fmt_s(v):
    return "—" if v is None else (f"{v:.2f}" if v < 100 else f"{v:.0f}")


def tables(cases, records, markdown):
    """The methods table and contourdtm's stage table, as lines."""
    lines = []
    head = ["vertices (target)", "vertices", "cells", "method", "status", "wall s", "peak RSS MiB",
            "contourdtm / method"]
    rows = []
    for c in cases:
        recs = [r for r in records if r["target"] == c["target"]]
        by = {}
        for r in recs:
            by.setdefault(r["method"], []).append(r)
        ref = "contourdtm-cli" if "contourdtm-cli" in by else "contourdtm"  # without the CLI run, the other
        for m, rs in by.items():
            r = summary(rs)
            ratio = "—"
            pairs = [(a["wall"], b["wall"], b["status"]) for a in by.get(ref, []) for b in rs
                     if a.get("round", 0) == b.get("round", 0) and a["status"] == "ok" and b["wall"] > 0]
            if pairs and all(st == "ok" for _, _, st in pairs):
                ratio = f"{median([a / b for a, b, _ in pairs]):.2f}"
            elif pairs and any(st == "timeout" for _, _, st in pairs):
                ratio = f"< {max(a / b for a, b, st in pairs if st == 'timeout'):.2f}"
            wall = fmt_s(r["wall"]) if r["status"] != "timeout" else f"> {fmt_s(r['wall'])}"
            if len(rs) > 1 and r["status"] == "ok":
                wall += f" ({fmt_s(min(x['wall'] for x in rs))}-{fmt_s(max(x['wall'] for x in rs))})"
            rows.append([f"{c['target']:.0e}", f"{c['n_vertices']:,}", f"{c['cells']:,}", m, r["status"], wall,
                         f"{r['peak_rss_mib']:.0f}", ratio])
    lines += _render(head, rows, markdown)
    lines.append("")
    shead = (["vertices", "cells"] + list(STAGES) + ["in-process", "import", "TIN vertices", "triangles",
                                                    "memory pass ms", "grid / pass", "bare raster s", "grid / bare"])
    srows = []
    for c in cases:
        rs = [r for r in records if r["target"] == c["target"] and r["method"] == "contourdtm" and r["status"] == "ok"]
        if not rs:
            continue
        r = sorted(rs, key=lambda x: x["seconds"])[(len(rs) - 1) // 2]  # the run of median time
        srows.append([f"{c['n_vertices']:,}", f"{c['cells']:,}"] + [fmt_s(r["stages"].get(s)) for s in STAGES]
                     + [fmt_s(r["seconds"]), fmt_s(r["import_seconds"]), f"{r['n_tin_vertices']:,}",
                        f"{r['n_triangles']:,}", f"{1e3 * r['memory_pass']:.2f}" if "memory_pass" in r else "—",
                        f"{r['stages']['grid'] / r['memory_pass']:.0f}" if r.get("memory_pass") else "—",
                        fmt_s(r["bare_raster"]) if "bare_raster" in r else "—",
                        f"{r['stages']['grid'] / r['bare_raster']:.1f}" if r.get("bare_raster") else "—"])
    if srows:
        lines.append("contourdtm per stage, seconds:" if not markdown else "contourdtm per stage, seconds:\n")
        lines += _render(shead, srows, markdown)
    return lines


def summary(rs):
    """One method's runs on one case as one record: the median wall time of its runs (all of them ok;
    else the first that was not), the largest peak RSS."""
    bad = [r for r in rs if r["status"] != "ok"]
    wall = bad[0]["wall"] if bad else median([r["wall"] for r in rs])
    return dict(status=bad[0]["status"] if bad else "ok", wall=wall, peak_rss_mib=max(r["peak_rss_mib"] for r in rs))


def _render(head, rows, markdown):
    if markdown:
        return (["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
                + ["| " + " | ".join(r) + " |" for r in rows])
    w = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    return ["  ".join(str(x).rjust(k) for x, k in zip(r, w)) for r in [head] + rows]


def plot(path, cases, records):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for m in METHODS:
        pts = []
        for c in cases:
            rs = [r for r in records if r["method"] == m and r["target"] == c["target"]]
            if rs:
                s = summary(rs)
                pts.append((rs[0]["n_vertices"], s["wall"], s["status"]))
        if not pts:
            continue
        ok = [(v, t) for v, t, s in pts if s == "ok"]
        line = None
        if ok:
            line, = ax.plot(*zip(*ok), "o-", label=m)
        to = [(v, t) for v, t, s in pts if s == "timeout"]
        if to:
            ax.plot(*zip(*to), "^", color=line.get_color() if line else None, label=None if line else f"{m} (timeout)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("contour vertices")
    ax.set_ylabel("wall time, s (whole process)")
    ax.set_title("contourdtm speed (cells: " + ", ".join(f"{c['cells']:.3g}" for c in cases) + ")", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def report_runs(paths, markdown, png):
    """The tables and the plot of earlier runs together (``--from``): each run's machine, versions and
    load average are printed; the runs must be of distinct sizes (a size's records are its run's)."""
    cases, records = [], []
    for p in paths:
        try:
            d = json.loads(Path(p).read_text())
            targets = {c["target"] for c in d["cases"]}
            head = (f"{p}: contourdtm {d['versions'].get('contourdtm')}, {d['machine']['cpu']}, "
                    f"{d['machine']['cores']} cores, load average at end "
                    f"{', '.join(f'{x:.2f}' for x in d['load_average_end'])}, sizes "
                    f"{', '.join(f'{t:.0e}' for t in sorted(targets))}")
        except (OSError, ValueError, KeyError, TypeError) as e:
            sys.exit(f"--from: {p} is not a --json file of speed.py ({type(e).__name__}: {e})")
        if targets & {c["target"] for c in cases}:
            sys.exit(f"--from: {p} repeats a size of an earlier file")
        print(head)
        for when, pr in d.get("core_probe", {}).items():  # (runs before the probe have none)
            print("  " + probe_line(when, pr))
        cases += d["cases"]
        records += d["records"]
    print()
    for ln in tables(cases, records, markdown):
        print(ln)
    if png:
        plot(png, cases, records)
    return 0


# --------------------------------------------------------------------------- main

def default_cells(v):
    """1e6 cells up to 1e5 vertices, 16e6 (4000 x 4000) for 1e6, 1e8 (10000 x 10000) for 1e7."""
    if v <= 2e5:
        return 1e6
    if v <= 2e6:
        return 16e6
    return 1e8


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1e4,1e5,1e6", help="target contour vertices (default 1e4,1e5,1e6)")
    ap.add_argument("--cells", default=None,
                    help="grid cells, one for all sizes or one per size (default 1e6 up to 1e5 vertices, "
                         "16e6 for 1e6, 1e8 for 1e7)")
    ap.add_argument("--methods", default=",".join(METHODS), help=f"default {','.join(METHODS)}")
    ap.add_argument("--seed", type=int, default=1, help="terrain seed (default 1)")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per method call (default 600)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds of every method on each case, one method after the other in each round; the "
                         "tables give the median wall time (and the range), the ratio the median of the rounds' "
                         "ratios (default 1)")
    ap.add_argument("--out", default=None, help="work folder (default a new temporary folder; kept)")
    ap.add_argument("--json", default=None, help="write every record, the machine and versions here")
    ap.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    ap.add_argument("--plot", default=None, metavar="PNG", help="time vs vertices, log-log, per method")
    ap.add_argument("--from", dest="runs", default=None, metavar="JSON,...",
                    help="run nothing: the tables (and --plot) of earlier runs' --json files, of distinct sizes")
    ap.add_argument("--first-run", action="store_true",
                    help="time a new user's first contact instead: pip install . into a new venv, the first and "
                         "second contourdtm demo, a tiny build against the bare imports (see above)")
    ap.add_argument("--one", nargs=4, metavar=("METHOD", "CONTOURS", "TEMPLATE", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--make", nargs=4, metavar=("VERTICES", "CELLS", "SEED", "DIR"), help=argparse.SUPPRESS)
    ap.add_argument("--info", action="store_true", help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def byte_compiled():
    """Byte-compile contourdtm's modules where they are installed, as ``pip install`` does, so that no
    run compiles them from source: an editable install with ``PYTHONDONTWRITEBYTECODE`` set (this
    project's development machine) otherwise pays about 0.1 s a process that an installed package
    does not. Returns notes (none when done, or nothing to do)."""
    import importlib.util

    spec = importlib.util.find_spec("contourdtm")  # (finds the package without importing it)
    if spec is None or not spec.submodule_search_locations:
        return ["contourdtm is not importable here: its modules were not byte-compiled"]
    p = subprocess.run([sys.executable, "-m", "compileall", "-q", *spec.submodule_search_locations],
                       capture_output=True, text=True)
    return [] if p.returncode == 0 else [f"byte-compiling contourdtm failed: {(p.stdout + p.stderr)[-300:]}"]


def main(argv=None):
    a = parse_args(argv)
    if a.one:
        method, contours, template, out = a.one
        rec = (one_contourdtm if method == "contourdtm" else one_scipy)(contours, template, out)
        rec["peak_rss_mib_self"] = peak_rss_mib()
        print(json.dumps(rec))
        return 0
    if a.make:  # the case, made in its own process so that this one stays small (see below)
        notes = []
        case = make_case(float(a.make[0]), float(a.make[1]), int(a.make[2]), Path(a.make[3]), notes)
        case["notes"] = notes
        print(json.dumps(case))
        return 0
    if a.info:
        print(json.dumps(dict(machine=_machine.machine(), versions=versions())))
        return 0
    if a.runs:
        return report_runs(a.runs.split(","), a.markdown, a.plot)
    if a.first_run:
        out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="contourdtm-first-"))
        info = json.loads(subprocess.run([sys.executable, str(HERE), "--info"], capture_output=True, text=True,
                                         check=True).stdout)
        mach = info["machine"]
        print(f"machine: {mach['cores']} cores ({mach['cpu']}), {mach['ram_gib']:.0f} GiB RAM, {mach['system']}, "
              f"load average at start {mach['load_average']}")
        print(f"work folder: {out}", flush=True)
        recs = first_run(out, a.timeout)
        print(f"load average at end {', '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
        for ln in first_run_table(recs, a.markdown):
            print(ln)
        if a.json:
            Path(a.json).write_text(json.dumps(dict(machine=mach, first_run=recs,
                                                    load_average_end=os.getloadavg()), indent=1))
        return 0
    # This process only starts and times the others, and imports nothing heavy: Linux keeps a
    # process's peak RSS across exec, and a forked child starts with its parent's RSS, so the
    # children's ru_maxrss include this process's RSS (reported as "driver RSS").
    sizes = [float(s) for s in a.sizes.split(",") if s.strip()]
    if a.cells is None:
        cells = [default_cells(v) for v in sizes]
    else:
        cl = [float(s) for s in a.cells.split(",") if s.strip()]
        cells = cl * len(sizes) if len(cl) == 1 else cl
        if len(cells) != len(sizes):
            sys.exit("--cells: give one value, or one per size")
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    for m in methods:
        if m not in METHODS:
            sys.exit(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
    notes = []
    if "gdal_grid" in methods and shutil.which("gdal_grid") is None:
        notes.append("GDAL's command-line tools (gdal-bin) are not installed: gdal_grid is skipped")
        methods.remove("gdal_grid")
    if "grass_r.surf.contour" in methods and shutil.which("grass") is None:
        notes.append("GRASS (grass-core) is not installed: grass_r.surf.contour is skipped")
        methods.remove("grass_r.surf.contour")
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="contourdtm-speed-"))
    notes += byte_compiled()
    info = json.loads(subprocess.run([sys.executable, str(HERE), "--info"], capture_output=True, text=True,
                                     check=True).stdout)
    mach, vers = info["machine"], info["versions"]
    print(f"machine: {mach['cores']} cores ({mach['cpu']}), {mach['ram_gib']:.0f} GiB RAM, {mach['system']}, "
          f"load average at start {mach['load_average']}")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in vers.items()))
    print(f"work folder: {out}")
    probes = dict(start=core_probe())
    print(probe_line("start", probes["start"]))
    sys.stdout.flush()
    cases, records = [], []
    for v, c in zip(sizes, cells):
        p = subprocess.run([sys.executable, str(HERE), "--make", repr(v), repr(c), str(a.seed), str(out / f"v{v:.0e}")],
                           capture_output=True, text=True)
        if p.returncode:
            sys.exit(f"making the {v:.0e} case failed:\n{p.stderr[-3000:]}")
        case = json.loads(p.stdout.strip().splitlines()[-1])
        notes += [n for n in case.pop("notes") if n not in notes]
        cases.append(case)
        print(f"\n{v:.0e} vertices: terrain {case['terrain_n']}² × {CELL:g} m, CI {case['interval']:.3f} m "
              f"({case['contoured_by']}), {case['n_lines']:,} lines, {case['n_vertices']:,} vertices; grid "
              f"{case['grid_side']}² at {case['resolution']:.3g} m ({case['prepare_seconds']:.1f} s to make)",
              flush=True)
        for k in range(max(1, a.repeat)):
            for m in methods:
                rec = run_method(m, case, a.timeout)
                rec["round"] = k
                records.append(rec)
                print(f"  {m:22s} {rec['status']:10s} {rec['wall']:8.2f} s  {rec['peak_rss_mib']:8.0f} MiB"
                      + (f"  round {k + 1}" if a.repeat > 1 else "")
                      + (f"  (last: {rec['last_stage']})" if rec.get("last_stage") else ""), flush=True)
    driver = peak_rss_mib()
    probes["end"] = core_probe()
    print(f"\ndriver RSS (included in every peak RSS): {driver:.0f} MiB")
    print(f"load average at end {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(probe_line("end", probes["end"]) + "\n")
    for ln in tables(cases, records, a.markdown):
        print(ln)
    for n in notes:
        print(f"note: {n}")
    if a.json:
        Path(a.json).write_text(json.dumps(dict(machine=mach, versions=vers, notes=notes, cases=cases,
                                                records=records, driver_rss_mib=driver,
                                                load_average_end=os.getloadavg(), core_probe=probes), indent=1))
    if a.plot:
        plot(a.plot, cases, records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
