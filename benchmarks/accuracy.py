"""Accuracy of contourdtm against the usual contour-to-DTM methods (issue 4, point 3).

For every case (real DEMs from ``../shared/data`` and matplotlib, synthetic
surfaces with exact answers) and contour interval CI, the truth grid is
contoured with ``gdal_contour -a ELEV -i CI -f GPKG`` (as the shared harness
``../shared/eval`` does), every method gets only those contours and the grid
definition, and its DTM is scored with the functions of
:mod:`contourdtm.qc` (the metrics of ``contourdtm qc``):

* truth errors (:func:`~contourdtm.qc.truth_errors`): RMSE, MAE, P95, max,
  bias in m and % CI, the fraction of cells beyond 3.5 % CI;
* closed depressions deeper than 1 % CI (:func:`~contourdtm.qc.depressions`,
  both grids restricted to the cells valid in both) and the harness's
  *novel* ones: prediction depressions sharing no cell with a truth
  depression;
* the flat fraction (:func:`~contourdtm.qc.flats`: Horn slope < 1e-4);
* contour replication (:func:`~contourdtm.qc.contour_replication`): the
  DTM sampled bilinearly at the source contour vertices, the fraction
  beyond 3.5 % and beyond 0.5 % CI; and the same restricted to the *free*
  vertices, where adjacent contours are more than two cells apart (below);
* for contourdtm, the TIN checks (:func:`~contourdtm.qc.tin_checks`):
  triangles with three vertices on one contour, edges crossing a contour;
* for contourdtm, with a truth, the error inside one-level faces
  (:func:`one_level_errors`): RMSE and bias over the cells of the faces
  bounded by one level only (tops, depressions, lakes, plateaus, lowlands
  beyond the last contour), and their share of the map; the ``lakes`` and
  ``plateaus`` cases hold such faces with flat, exact answers;
* the wall time of one whole call: ``contourdtm build`` in a subprocess (the
  harness's command), scipy's ``griddata(method="linear")`` in-process
  (reading the contours, the TIN, writing the GeoTIFF), the whole
  ``grass --tmp-location EPSG:<epsg> --exec`` session for GRASS.

*Free vertex* (issue 4: "within 0.5 % of the interval wherever adjacent
contours are more than two cells apart; where they are closer, no grid can
hold them"): a source vertex whose distance to the nearest segment of any
*other* contour line (another line of any level) exceeds two cells (the
larger cell side). ``free share`` is the fraction of all source vertices
that are free.

Usage::

    python benchmarks/accuracy.py                      # every case, every method
    python benchmarks/accuracy.py --cases franke,pit --methods contourdtm,contourdtm-tin,scipy_linear_tin
    python benchmarks/accuracy.py --markdown --json acc.json --out /tmp/acc \\
        --figure franke.png franke --compare /work/eval-results/results.jsonl

Methods: contourdtm (the defaults), contourdtm-linear (``--surface linear``),
contourdtm-tin (``--surface linear --no-contour-fit --no-drainage``: the
paper's planar TIN sampled at cell centres), contourdtm-spots (the defaults
with the case's spot heights; only cases that have
them), scipy_linear_tin, grass_r.surf.contour, grass_v.surf.rst.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import _machine  # this folder (the script's) is on sys.path
import contourdtm
import numpy as np
import rasterio
from contourdtm import GridSpec, qc
from contourdtm.contours import clip_contours
from rasterio.transform import from_origin
from scipy import ndimage

SHARED = Path(__file__).resolve().parents[2] / "shared"
NODATA = -99999.0
#: Contour replication tolerance of issue 4 (fraction of the interval).
REPLICATE = 0.005
#: A vertex is free when the nearest other contour is more than this many cells away.
FREE_CELLS = 2.0
#: contourdtm's variants: (build options, the same as run_build keywords)
VARIANTS = {
    "contourdtm": ([], {}),                                       # the defaults
    "contourdtm-linear": (["--surface", "linear"], dict(surface="linear")),
    "contourdtm-tin": (["--surface", "linear", "--no-contour-fit", "--no-drainage"],  # the paper's TIN at centres
                       dict(surface="linear", fit_contours=False, drainage=False)),
    "contourdtm-spots": ([], {}),                                 # the defaults, with the case's spot heights
}
METHODS = ("contourdtm", "contourdtm-linear", "contourdtm-tin", "contourdtm-spots", "scipy_linear_tin",
           "grass_r.surf.contour", "grass_v.surf.rst")
#: Harness method names, for --compare.
HARNESS_NAME = {"contourdtm": "contourdtm"}

# The harness's GRASS session (../shared/eval/methods.py), unchanged.
GRASS_SCRIPT = """\
set -e
export GRASS_OVERWRITE=1
v.in.ogr -o --quiet input={contours} layer=contour output=contours
g.region n={n} s={s} e={e} w={w} rows={rows} cols={cols}
{core}
r.out.gdal -c -f --quiet input=dem output={out} format=GTiff type=Float32 nodata={nodata} createopt=COMPRESS=DEFLATE
"""
GRASS_CORE = {
    "grass_r.surf.contour": ("v.to.rast --quiet input=contours type=line output=crast use=attr attribute_column=ELEV\n"
                             "r.surf.contour input=crast output=dem"),
    "grass_v.surf.rst": "v.surf.rst input=contours zcolumn=ELEV elevation=dem nprocs=2",
}

log = logging.getLogger("accuracy")


# --------------------------------------------------------------------------- cases

def _unit(n):
    """Unit-square coordinates of the cell centres of an n x n grid, row 0 north."""
    c = (np.arange(n) + 0.5) / n
    return np.meshgrid(c, c[::-1])


def _gauss(X, Y, x, y, s):
    return np.exp(-((X - x) ** 2 + (Y - y) ** 2) / (2 * s * s))


def _franke(X, Y):
    """The harness's franke: two hills with a saddle, a ridge, a closed pit, a tilt."""
    return (0.75 * _gauss(X, Y, 0.30, 0.65, 0.09) + 0.60 * _gauss(X, Y, 0.68, 0.62, 0.10)
            + 0.35 * np.exp(-(((X - 0.55) / 0.30) ** 2 + ((Y - 0.25) / 0.07) ** 2) / 2)
            - 0.30 * _gauss(X, Y, 0.25, 0.22, 0.06) + 0.25 * X + 0.10 * Y)


def _fill(z, seed, level, up):
    """``z`` with the connected region of cells below ``level`` (above it with ``up``) that holds the
    cell ``seed`` set to ``level``: a lake (a plateau) with an exact, flat answer. The region must not
    reach the border (a closed depression, a closed top)."""
    lab, _ = ndimage.label(z > level if up else z < level)
    m = lab == lab[seed]
    if m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any():
        raise ValueError(f"the flat at {level:g} around {seed} reaches the border")
    return np.where(m, level, z)


def _flats(centres, fracs, up, interval=None):
    """A post-scaling step that floods each basin (levels off each hill) at ``centres`` (unit square,
    with a radius). Without ``interval``, its flat lies the fraction ``frac`` of the way from its extreme
    to the lowest (highest) point of the ring 2.5 radii around it, roughly where it would spill. With
    ``interval``, ``frac`` of an interval below (above) the last level of that interval's contours
    before the spill: floors spread evenly over the interval, for a fair test of an expected floor."""
    def post(z, X, Y):
        for (x, y, r), frac in zip(centres, fracs):
            d = np.hypot(X - x, Y - y)
            inner = d < r
            k = np.unravel_index(np.argmax(np.where(inner, z, -np.inf)) if up else
                                 np.argmin(np.where(inner, z, np.inf)), z.shape)
            rim = z[(d > 2.4 * r) & (d < 2.6 * r)]
            edge = rim.max() if up else rim.min()
            if interval is None:
                level = z[k] + frac * (edge - z[k])
            elif up:
                level = interval * np.ceil(edge / interval) + frac * interval
            else:
                level = interval * np.floor(edge / interval) - frac * interval
            if (level - z[k]) * (1 if up else -1) > 0:
                raise ValueError(f"the flat at {level:g} around ({x}, {y}) does not reach its extreme {z[k]:g}")
            z = _fill(z, k, level, up)
        return z
    return post


#: The lakes of :data:`SURFACES`' ``lakes``: (x, y, radius) on the unit square, and their floors'
#: depths below their shores, in intervals of 10 m (the synthetic cases' interval): spread evenly.
LAKES = ([(0.22, 0.70, 0.08), (0.68, 0.40, 0.08), (0.55, 0.82, 0.06), (0.40, 0.35, 0.07), (0.82, 0.75, 0.05)],
         (0.9, 0.1, 0.5, 0.3, 0.7))


def _lakes_post(z, X, Y):
    """The lakes of :data:`LAKES`, and a lowland plain to the frame (south-west) flat at 14 m above
    the map's lowest corner, where no lower contour bounds it."""
    z = _flats(*LAKES, up=False, interval=10.0)(z, X, Y)
    return np.maximum(z, z.min() + 14.0)


def _lakes(X, Y):
    """A tilted plane with the basins of :data:`LAKES`."""
    z = 0.15 * X + 0.10 * Y
    for (x, y, r), depth in zip(LAKES[0], (0.12, 0.11, 0.09, 0.10, 0.08)):
        z = z - depth * _gauss(X, Y, x, y, r)
    return z


def _saddles(X, Y):
    """Gaussian hills and pits on a tilted plane (issue 33): on the 5 km map, hills and pits 200 to 550 m
    across (four standard deviations), one to five intervals high, with passes between them; a fixed
    seed."""
    rng = np.random.default_rng(33)
    z = 0.10 * X + 0.06 * Y
    for _ in range(50):
        x, y = rng.uniform(0.05, 0.95, 2)
        s = rng.uniform(200.0, 550.0) / 4 / 5000.0
        z = z + rng.choice([-1.0, 1.0]) * rng.uniform(0.01, 0.03) * _gauss(X, Y, x, y, s)
    return z


#: Synthetic surfaces on the unit square: (cells a side, z(X, Y)), and optionally a step applied after
#: the scaling to 100..400 m (flats at exact levels). plane, plane_cone and franke are the harness's
#: (same size, same formula). ``lakes``: closed basins on a tilted plane flooded to flat lakes, and a
#: lowland plain; ``plateaus``: hills levelled off to flat tops, beside one dome left round: one-level
#: faces (inside the lowest or highest ring, or beyond the last contour) whose answer is known exactly;
#: ``saddles``: hills and pits on a trend, with the passes between them (benchmarks/fidelity.py).
SURFACES = {
    "plane": (200, lambda X, Y: 0.6 * X + 0.3 * Y),
    "plane_cone": (500, lambda X, Y: 0.30 * X + 0.15 * Y - np.hypot(X - 0.55, Y - 0.45)),
    "hills": (300, lambda X, Y: 0.8 * _gauss(X, Y, 0.32, 0.58, 0.13) + 0.6 * _gauss(X, Y, 0.7, 0.42, 0.11)
              + 0.3 * X + 0.2 * Y),
    "saddle": (300, lambda X, Y: (X - 0.52) ** 2 - 0.8 * (Y - 0.47) ** 2),
    "pit": (300, lambda X, Y: 0.3 * X + 0.2 * Y - 0.6 * _gauss(X, Y, 0.5, 0.5, 0.12)),
    "franke": (500, _franke),
    "lakes": (400, _lakes, _lakes_post),
    "saddles": (500, _saddles),
    "plateaus": (400, lambda X, Y: 0.30 * X + 0.20 * Y + 0.20 * _gauss(X, Y, 0.30, 0.62, 0.10)
                 + 0.16 * _gauss(X, Y, 0.70, 0.38, 0.08) + 0.08 * _gauss(X, Y, 0.62, 0.82, 0.05)
                 + 0.10 * _gauss(X, Y, 0.25, 0.22, 0.06),
                 _flats([(0.30, 0.62, 0.10), (0.70, 0.38, 0.08), (0.62, 0.82, 0.05)], (0.5, 0.3, 0.65), up=True)),
}


def synthetic(kind):
    """A synthetic truth as the harness makes it: 10 m cells, scaled to 100..400 m,
    placed in EPSG:32633 at (500000, 4000000).

    Returns
    -------
    (z, GridSpec, epsg)
    """
    n, f, *post = SURFACES[kind]
    X, Y = _unit(n)
    z = f(X, Y)
    z = (z - z.min()) / (z.max() - z.min()) * 300.0 + 100.0
    for p in post:
        z = p(z, X, Y)
    cell = 10.0
    return z, GridSpec(from_origin(500000.0, 4000000.0 + n * cell, cell, cell), (n, n), None), 32633


def _utm_epsg(lon, lat):
    return (32600 if lat >= 0 else 32700) + math.floor((lon + 180.0) / 6.0) + 1


def load_npz(name):
    """A matplotlib sample DEM as the harness loads it: geographic cells turned
    into metres at the centre latitude (non-square cells), placed in the UTM
    zone of the centre.

    Returns
    -------
    (z, GridSpec, epsg)
    """
    from matplotlib import cbook
    from rasterio.warp import transform as warp

    d = cbook.get_sample_data(name)
    if "elevation" in d:
        z = d["elevation"].astype(np.float64)
        lon_w, lat_n, lat_s = float(d["xmin"]), max(float(d["ymin"]), float(d["ymax"])), min(float(d["ymin"]),
                                                                                             float(d["ymax"]))
        lon_e, dlon, dlat = float(d["xmax"]), float(d["dx"]), float(d["dy"])
    else:
        z = d["topo"].astype(np.float64)
        lat, lon = np.asarray(d["latitude"], float), np.asarray(d["longitude"], float)
        lon = np.where(lon > 180, lon - 360, lon)
        if lat[0] < lat[-1]:
            z, lat = z[::-1], lat[::-1]
        dlat, dlon = abs(lat[0] - lat[-1]) / (len(lat) - 1), abs(lon[-1] - lon[0]) / (len(lon) - 1)
        lat_n, lat_s, lon_w, lon_e = lat[0] + dlat / 2, lat[-1] - dlat / 2, lon[0] - dlon / 2, lon[-1] + dlon / 2
    latc, lonc = 0.5 * (lat_n + lat_s), 0.5 * (lon_w + lon_e)
    epsg = _utm_epsg(lonc, latc)
    dx, dy = dlon * 111132.0 * math.cos(math.radians(latc)), dlat * 111132.0
    x0, y0 = warp("EPSG:4326", f"EPSG:{epsg}", [lon_w], [lat_n])
    return z, GridSpec(from_origin(float(round(x0[0])), float(round(y0[0])), dx, dy), z.shape, None), epsg


def load_geotiff(path):
    """A GeoTIFF truth (projected CRS), nodata as NaN."""
    with rasterio.open(path) as ds:
        z = ds.read(1, masked=True).astype(np.float64).filled(np.nan)
        return z, GridSpec(ds.transform, z.shape, None), ds.crs.to_epsg()


def contours_grid(path, layer, cell, epsg):
    """No truth: a grid of ``cell`` m over the contours' bounds, snapped outward."""
    import pyogrio
    b = pyogrio.read_info(path, layer=layer)["total_bounds"]
    return None, contourdtm.spec_from_bounds(b, cell), epsg


def _shared(*p):
    return SHARED.joinpath(*p)


#: name -> (intervals, loader, needs) with ``needs`` the file the case reads (None: always there).
REAL = {
    "jacksboro": ((20, 40), lambda: load_npz("jacksboro_fault_dem.npz"), None),
    "topobathy": ((100,), lambda: load_npz("topobathy.npz"), None),
    "bigtujunga_srtm30m": ((50,), lambda: load_geotiff(_shared("data", "bigtujunga_srtm30m", "bigtujunga.tif")),
                           ("data", "bigtujunga_srtm30m", "bigtujunga.tif")),
    "os_terrain50_sk00": ((10,), lambda: contours_grid(_shared("data", "os_terrain50_sk00_contours",
                                                               "SK00_contours.gpkg"), "contours", 10.0, 27700),
                          ("data", "os_terrain50_sk00_contours", "SK00_contours.gpkg")),
}
#: Given contours (instead of contours of the truth): case -> (layer, field, spot heights layer).
GIVEN = {"os_terrain50_sk00": ("contours", "propertyValue", "spot_heights")}
CASES = list(REAL) + list(SURFACES)
#: Intervals of the synthetic cases (those of the harness).
SYNTHETIC_CI = (10,)


@dataclass
class Case:
    """One case at one interval, prepared in its work folder."""

    name: str
    interval: float
    truth: np.ndarray | None
    spec: GridSpec
    epsg: int
    dir: Path
    contours: Path
    template: Path
    contouring: str
    spots: tuple | None = None
    cache: dict = field(default_factory=dict)

    @property
    def tag(self):
        return f"{self.name} CI {self.interval:g}"


def write_tif(path, z, spec, epsg, nodata=None):
    """Float32 GeoTIFF (deflate), NaN written as ``nodata``."""
    z = np.asarray(z, dtype=np.float64)
    prof = dict(driver="GTiff", height=spec.shape[0], width=spec.shape[1], count=1, dtype="float32",
                crs=f"EPSG:{epsg}", transform=spec.transform, compress="deflate")
    if nodata is not None:
        prof["nodata"] = nodata
        z = np.where(np.isfinite(z), z, nodata)
    with rasterio.open(path, "w", **prof) as ds:
        ds.write(z.astype(np.float32), 1)


def contour_truth(truth_tif, gpkg, z, spec, epsg, interval):
    """Contours of the truth: ``gdal_contour -a ELEV -i CI -f GPKG`` (the
    harness's call), else contourpy on the cell centres (no extension into the
    outer half cell, so not the harness's contours). Returns which was used."""
    if gpkg.exists():
        gpkg.unlink()
    if shutil.which("gdal_contour"):
        subprocess.run(["gdal_contour", "-q", "-a", "ELEV", "-i", repr(float(interval)), "-f", "GPKG",
                        str(truth_tif), str(gpkg)], check=True, capture_output=True)
        return "gdal_contour"
    import contourpy
    import shapely
    xs, ys = spec.centres()
    gen = contourpy.contour_generator(xs, ys, np.ma.masked_invalid(z), corner_mask=False, line_type="Separate")
    lines, levels = [], []
    for lev in np.arange(np.ceil(np.nanmin(z) / interval), np.floor(np.nanmax(z) / interval) + 1) * interval:
        for ln in gen.lines(lev):
            if len(ln) >= 2:
                lines.append(shapely.linestrings(ln))
                levels.append(lev)
    write_lines(gpkg, lines, levels, epsg)
    return "contourpy"


def write_lines(gpkg, lines, levels, epsg):
    """Lines in the methods' layout: layer ``contour``, LineString, float field ELEV."""
    import pyogrio
    import shapely
    pyogrio.raw.write(str(gpkg), shapely.to_wkb(np.asarray(lines, dtype=object)),
                      [np.asarray(levels, dtype=np.float64)], ["ELEV"], layer="contour", driver="GPKG",
                      geometry_type="LineString", crs=f"EPSG:{epsg}")


def convert_given(src, layer, fld, gpkg, epsg):
    """Given contours to the methods' layout (multi-lines exploded, geometry and
    values untouched), as the harness's ``convert_contours``."""
    import pyogrio
    import shapely
    _, _, geoms, fields = pyogrio.raw.read(str(src), layer=layer, columns=[fld])
    parts, idx = shapely.get_parts(shapely.from_wkb(geoms), return_index=True)
    keep = ~shapely.is_empty(parts)
    if gpkg.exists():
        gpkg.unlink()
    write_lines(gpkg, parts[keep], np.asarray(fields[0], dtype=np.float64)[idx[keep]], epsg)


def prepare(name, interval, out, loaded):
    """Write truth.tif, grid_template.tif and the contours of one case and interval.

    Parameters
    ----------
    name : str
    interval : float
    out : Path
        The work folder; the case goes to ``out/<name>/ci<CI>``.
    loaded : (z or None, GridSpec, epsg)

    Returns
    -------
    Case
    """
    z, spec, epsg = loaded
    cdir = out / name
    idir = cdir / f"ci{interval:g}"
    idir.mkdir(parents=True, exist_ok=True)
    template = cdir / "grid_template.tif"
    write_tif(template, np.zeros(spec.shape), spec, epsg)
    gpkg = idir / "contours.gpkg"
    spots = None
    if name in GIVEN:
        layer, fld, spot_layer = GIVEN[name]
        src = _shared(*REAL[name][2])
        convert_given(src, layer, fld, gpkg, epsg)
        how, spots = "given", (src, spot_layer)
    else:
        truth_tif = cdir / "truth.tif"
        write_tif(truth_tif, z, spec, epsg, nodata=NODATA if np.isnan(z).any() else None)
        how = contour_truth(truth_tif, gpkg, z, spec, epsg, interval)
    return Case(name, float(interval), z, spec, epsg, idir, gpkg, template, how, spots)


def load(name, notes):
    """The case's truth, grid and EPSG, or None (with a note) when its data is absent."""
    if name in SURFACES:
        return synthetic(name)
    need = REAL[name][2]
    if need is not None and not _shared(*need).exists():
        notes.append(f"{name}: skipped, {_shared(*need)} is absent")
        return None
    try:
        return REAL[name][1]()
    except (OSError, ValueError) as e:
        notes.append(f"{name}: skipped, cannot load its data ({e})")
        return None


# --------------------------------------------------------------------------- methods

def run_command(cmd, timeout, cwd):
    """Run ``cmd`` in its own process group, killed with it at the timeout.

    Returns
    -------
    (status 'ok' | 'failed' | 'timeout', wall seconds, output)
    """
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out:
        p = subprocess.Popen(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            status = "ok" if p.wait(timeout=timeout) == 0 else "failed"
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            status = "timeout"
        wall = time.perf_counter() - t0
        out.seek(0)
        return status, wall, out.read()


def contourdtm_options(method, case):
    """Extra ``contourdtm build`` options of a variant, and the same as
    ``run_build`` keywords (for the in-process TIN checks)."""
    args, kw = VARIANTS[method]
    args, kw = list(args), dict(kw)
    if method == "contourdtm-spots":
        src, layer = case.spots
        args += ["--spot-heights", str(src), "--spot-layer", layer]
        kw.update(spots_path=str(src), spot_layer=layer)
    return args, kw


def run_contourdtm(method, case, out, timeout):
    """``contourdtm build {contours} --field ELEV --like {template} -o {out}`` (the
    harness's command) plus the variant's options, timed as one subprocess."""
    exe = shutil.which("contourdtm")
    if exe is None:
        return "failed", None, "the contourdtm command is not on PATH"
    cmd = [exe, "build", str(case.contours), "--field", "ELEV", "--like", str(case.template), "-o", str(out),
           "--overwrite", "-q"] + contourdtm_options(method, case)[0]
    return run_command(cmd, timeout, case.dir)


def read_vertices(gpkg):
    """All vertices of the contour lines and their levels (the harness's reader)."""
    import pyogrio
    import shapely
    _, _, geoms, fields = pyogrio.raw.read(str(gpkg), columns=["ELEV"])
    xy, idx = shapely.get_coordinates(shapely.from_wkb(geoms), return_index=True)
    return xy, np.asarray(fields[0], dtype=np.float64)[idx]


def run_scipy(case, out):
    """Delaunay TIN of the (deduplicated) contour vertices, ``griddata(method="linear")``
    at the cell centres, NaN outside the convex hull; timed in-process from reading
    the contours to writing the GeoTIFF."""
    from scipy.interpolate import griddata
    t0 = time.perf_counter()
    xy, z = read_vertices(case.contours)
    _, keep = np.unique(np.round(xy, 6), axis=0, return_index=True)
    xs, ys = case.spec.centres()
    zi = griddata(xy[keep], z[keep], tuple(np.meshgrid(xs, ys)), method="linear")
    write_tif(out, zi, case.spec, case.epsg, nodata=NODATA)
    return "ok", time.perf_counter() - t0, f"{len(keep)} unique vertices"


def run_grass(method, case, out, timeout):
    """The harness's GRASS session: ``grass --tmp-location EPSG:<epsg> --exec``
    with v.in.ogr, g.region from numbers, the module, r.out.gdal; timed whole."""
    xmin, ymin, xmax, ymax = case.spec.bounds
    script = case.dir / f"{method}.sh"
    script.write_text(GRASS_SCRIPT.format(contours=case.contours, n=repr(ymax), s=repr(ymin), e=repr(xmax),
                                          w=repr(xmin), rows=case.spec.shape[0], cols=case.spec.shape[1],
                                          core=GRASS_CORE[method], out=out, nodata=NODATA))
    return run_command(["grass", "--tmp-location", f"EPSG:{case.epsg}", "--exec", "bash", str(script)], timeout,
                       case.dir)


def run_method(method, case, out, timeout):
    """Run one method; returns (status, wall seconds, log)."""
    if method.startswith("contourdtm"):
        return run_contourdtm(method, case, out, timeout)
    if method == "scipy_linear_tin":
        return run_scipy(case, out)
    return run_grass(method, case, out, timeout)


def applicable(method, case, notes):
    """Whether the method runs on the case (a note says why not)."""
    if method == "contourdtm-spots":
        return case.spots is not None
    if method.startswith("grass") and shutil.which("grass") is None:
        note = "GRASS (Debian's grass-core) is not installed: the grass_* methods are skipped"
        if note not in notes:
            notes.append(note)
        return False
    return True


def read_prediction(path, spec):
    """A method's DTM as float64 with NaN for nodata; it must be on the case's grid."""
    with rasterio.open(path) as ds:
        z = ds.read(1, masked=True).astype(np.float64).filled(np.nan)
        t = ds.transform
    if z.shape != spec.shape or not t.almost_equals(spec.transform, precision=1e-3 * min(spec.resolution)):
        raise ValueError(f"{path}: written on another grid ({z.shape}, {tuple(t)[:6]})")
    z[(z <= NODATA + 1) | (np.abs(z) > 1e30)] = np.nan
    return z


# --------------------------------------------------------------------------- metrics

def free_vertices(cs, spec):
    """Source vertices whose nearest *other* contour line (any level) is more than
    :data:`FREE_CELLS` cells (the larger cell side) away, in the order of
    ``cs``'s vertices (that of :func:`contourdtm.qc.contour_replication`)."""
    import shapely
    xy = cs.coords + cs.origin
    line = cs.line_of_vertex()
    seg = cs.segments()
    tree = shapely.STRtree(shapely.linestrings(np.stack([xy[seg[:, 0]], xy[seg[:, 1]]], axis=1)))
    iv, isg = tree.query(shapely.points(xy), predicate="dwithin", distance=FREE_CELLS * max(spec.resolution))
    crowded = np.zeros(len(xy), bool)
    crowded[iv[line[seg[isg, 0]] != line[iv]]] = True
    return ~crowded


def _frac(mask):
    return float(mask.mean()) if mask.size else None


def replication(values, case, cs, free):
    """Contour replication at the source vertices: qc's numbers, plus the
    fractions beyond 0.5 % CI and both fractions on the free vertices."""
    ci = case.interval
    rep = qc.contour_replication(values, case.spec, cs, ci)
    err = np.abs(rep.error)
    ok = np.isfinite(err)
    r = {k: v for k, v in rep.summary().items()}
    r.update(cv_frac_gt_0p5pct=_frac(err[ok] > REPLICATE * ci),
             free_share=_frac(free), free_n=int((ok & free).sum()),
             free_frac_gt_3p5pct=_frac(err[ok & free] > qc.STRICT * ci),
             free_frac_gt_0p5pct=_frac(err[ok & free] > REPLICATE * ci))
    return r


def depression_counts(values, case):
    """Closed depressions deeper than 1 % CI, and (with a truth) the truth's and
    the novel ones (sharing no cell with a truth depression), both grids
    restricted to the cells valid in both, as the harness counts them."""
    depth = qc.MIN_DEPTH * case.interval
    if case.truth is None:
        return dict(depressions=qc.depressions(values, depth)[1])
    both = np.isfinite(values) & np.isfinite(case.truth)
    key = hash(both.tobytes())
    if key not in case.cache:
        case.cache[key] = qc.depressions(np.where(both, case.truth, np.nan), depth)
    tlab, tn = case.cache[key]
    plab, pn = qc.depressions(np.where(both, values, np.nan), depth)
    hit = ndimage.maximum((tlab > 0).astype(np.int8), plab, index=np.arange(1, pn + 1)) if pn else np.zeros(0)
    return dict(depressions=pn, depressions_truth=tn, novel_depressions=int((np.asarray(hit) == 0).sum()))


def score(values, case, cs, free):
    """All the metrics of one DTM (a dict, JSON-ready)."""
    r = qc.truth_errors(values, case.truth, case.interval).summary() if case.truth is not None else {}
    r.update(depression_counts(values, case))
    r["flat_fraction"] = qc.flats(values, case.spec).fraction
    r.update(replication(values, case, cs, free))
    return r


def one_level_cells(tin, spec):
    """The cells inside one-level faces of ``tin``: faces bounded by one level only (tops, depressions,
    lakes, plateaus, lowlands beyond the last contour), where the contours say least (section "Tops and
    Depressions")."""
    from contourdtm.raster.sample import rasterize

    f = tin.faces
    one = np.isfinite(f.face_lo) & (f.face_lo == f.face_hi)
    xy = f.points[f.simplices].reshape(-1, 2)
    v = rasterize(xy, np.repeat(one[f.face].astype(np.float64), 3), np.arange(len(xy)).reshape(-1, 3), spec,
                  origin=tin.origin)
    return np.nan_to_num(v) > 0.5


def one_level_errors(values, case, cells):
    """RMSE and bias (m and % CI) of ``values`` over the ``cells`` inside one-level faces, and their
    share of the valid cells."""
    ok = np.isfinite(values) & np.isfinite(case.truth)
    e = (values - case.truth)[ok & cells]
    r = dict(one_level_share=float((ok & cells).sum() / max(ok.sum(), 1)))
    if len(e):
        r.update(one_level_rmse_m=float(np.sqrt(np.mean(e ** 2))), one_level_bias_m=float(e.mean()))
        r.update(one_level_rmse_pct=100 * r["one_level_rmse_m"] / case.interval,
                 one_level_bias_pct=100 * r["one_level_bias_m"] / case.interval)
    return r


def tin_checks(method, case, cs, values=None):
    """qc's TIN checks on the TIN ``contourdtm build`` makes, built in-process with
    the CLI's own ``run_build`` (same options as the timed run), against the contours the
    TIN was fitted to: ``cs`` as ``build`` repairs and thins them (the variants take the default
    tolerances). Against the source lines, a thinned vertex is up to the thinning tolerance off
    the TIN's contour edge, and an edge may cross the source line there. With a truth and
    ``values``, also the error inside one-level faces (:func:`one_level_errors`)."""
    from contourdtm.cli.build import run_build
    from contourdtm.cli.options import repair_kwargs
    from contourdtm.pipeline import prepare_contours
    tin, _, _ = run_build(str(case.contours), str(case.dir / "tin_check.tif"), field="ELEV", like=str(case.template),
                          overwrite=True, progress=False, **contourdtm_options(method, case)[1])
    tri = tin.triangles_in_frame()
    xyz = np.concatenate([tin.xy[tri] + tin.origin, tin.z[tri][:, :, None]], axis=2)  # with z, as qc reads --tin
    prepared = prepare_contours(cs, case.spec.bounds, **repair_kwargs(min(case.spec.resolution)))
    s = qc.tin_checks(xyz, clip_contours(prepared, case.spec.bounds)).summary()
    r = dict(tin_triangles=s["triangles"], tin_on_one_contour=s["triangles_on_one_contour"],
             tin_crossing_edges=s["edges_crossing_contours"])
    if case.truth is not None and values is not None:
        r.update(one_level_errors(values, case, one_level_cells(tin, case.spec)))
    return r


# --------------------------------------------------------------------------- the run

def evaluate(method, case, cs, free, args, notes):
    """Run and score one method on one case: the record, and the DTM (or None)."""
    out = case.dir / f"pred_{method}.tif"
    if out.exists():
        out.unlink()
    rec = dict(case=case.name, interval=case.interval, method=method, rows=case.spec.shape[0],
               cols=case.spec.shape[1], dx=case.spec.resolution[0], dy=case.spec.resolution[1], epsg=case.epsg,
               contours=case.contouring, n_vertices=cs.n_vertices)
    try:
        status, wall, text = run_method(method, case, out, args.timeout)
    except Exception as e:  # noqa: BLE001 - a method's failure is a row, not a crash
        status, wall, text = "failed", None, f"{type(e).__name__}: {e}"
    rec.update(status=status, wall_s=wall)
    values = None
    if status == "ok":
        try:
            values = read_prediction(out, case.spec)
            t0 = time.perf_counter()
            rec.update(score(values, case, cs, free))
            rec["metrics_s"] = time.perf_counter() - t0
        except Exception as e:  # noqa: BLE001
            rec["status"], text = "failed", f"{text}\n{type(e).__name__}: {e}"
    if rec["status"] != "ok":
        rec["error"] = text.strip()[-800:] or f"{status} (no output)"
        return rec, None
    if method.startswith("contourdtm"):
        if cs.n_vertices <= args.tin_checks_max_vertices:
            try:
                t0 = time.perf_counter()
                rec.update(tin_checks(method, case, cs, values))
                rec["tin_checks_s"] = time.perf_counter() - t0
            except Exception as e:  # noqa: BLE001
                rec["tin_error"] = f"{type(e).__name__}: {e}"
        else:
            note = (f"{case.tag}: TIN checks skipped ({cs.n_vertices} contour vertices > "
                    f"--tin-checks-max-vertices {args.tin_checks_max_vertices})")
            if note not in notes:
                notes.append(note)
    return rec, values


def run_case(case, methods, args, notes, keep):
    """All methods on one case: records, and the DTMs when ``keep``."""
    cs = contourdtm.read_contours(case.contours, field="ELEV")
    free = free_vertices(cs, case.spec)
    recs, preds = [], {}
    for m in methods:
        if not applicable(m, case, notes):
            continue
        rec, values = evaluate(m, case, cs, free, args, notes)
        recs.append(rec)
        if keep and values is not None:
            preds[m] = values
        times = ", ".join(f"{k} {rec[k]:.1f} s" for k in ("wall_s", "metrics_s", "tin_checks_s") if rec.get(k))
        print(f"  {case.tag}: {m} {rec['status']} ({times})", file=sys.stderr, flush=True)
    return recs, preds


# --------------------------------------------------------------------------- output

def _num(v, f):
    return "–" if v is None else f.format(v)


def _m_pct(r, k):
    return "–" if r.get(f"{k}_m") is None else f"{r[k + '_m']:.3g} ({r[k + '_pct']:.1f})"


def _depr(r):
    if r.get("depressions") is None:
        return "–"
    return f"{r['depressions']}" + (f" ({r['depressions_truth']})" if "depressions_truth" in r else "")


COLUMNS = [
    ("case", lambda r: r["case"]), ("CI", lambda r: f"{r['interval']:g}"), ("method", lambda r: r["method"]),
    ("status", lambda r: r["status"]), ("time s", lambda r: _num(r.get("wall_s"), "{:.1f}")),
    ("RMSE m (%CI)", lambda r: _m_pct(r, "rmse")), ("MAE", lambda r: _m_pct(r, "mae")),
    ("P95", lambda r: _m_pct(r, "p95")), ("max", lambda r: _m_pct(r, "max")), ("bias", lambda r: _m_pct(r, "bias")),
    ("cells >3.5%CI", lambda r: _num(r.get("frac_gt_3p5pct"), "{:.3f}")),
    ("depr. (truth)", _depr), ("novel", lambda r: _num(r.get("novel_depressions"), "{}")),
    ("flat", lambda r: _num(r.get("flat_fraction"), "{:.3f}")),
    ("cv >3.5%", lambda r: _num(r.get("cv_frac_gt_3p5pct"), "{:.3f}")),
    ("cv >0.5%", lambda r: _num(r.get("cv_frac_gt_0p5pct"), "{:.3f}")),
    ("free share", lambda r: _num(r.get("free_share"), "{:.3f}")),
    ("free >3.5%", lambda r: _num(r.get("free_frac_gt_3p5pct"), "{:.3f}")),
    ("free >0.5%", lambda r: _num(r.get("free_frac_gt_0p5pct"), "{:.3f}")),
    ("one-level share", lambda r: _num(r.get("one_level_share"), "{:.3f}")),
    ("one-level RMSE", lambda r: _m_pct(r, "one_level_rmse")), ("one-level bias", lambda r: _m_pct(r, "one_level_bias")),
    ("TIN flat tri.", lambda r: _num(r.get("tin_on_one_contour"), "{}")),
    ("TIN crossings", lambda r: _num(r.get("tin_crossing_edges"), "{}")),
]


def table(records, markdown=False, columns=None, left=4):
    """The records as a markdown or a plain, aligned text table of ``columns`` ((title, function of a
    record) pairs, default :data:`COLUMNS`), the first ``left`` of them left-aligned."""
    columns = COLUMNS if columns is None else columns
    rows = [[c[0] for c in columns]] + [[f(r) for _, f in columns] for r in records]
    if markdown:
        lines = ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines[:1] + ["|" + "---|" * len(columns)] + lines[1:])
    w = [max(len(row[i]) for row in rows) for i in range(len(columns))]
    lines = ["  ".join(v.ljust(w[i]) if i < left else v.rjust(w[i]) for i, v in enumerate(row)) for row in rows]
    return "\n".join(lines[:1] + ["-" * len(lines[0])] + lines[1:])


def summary(records):
    """One markdown row per case and interval: contourdtm (the defaults) against the best peer (the
    other method with the lowest RMSE): RMSE, their ratio, P95 and the novel depressions, and
    contourdtm's RMSE inside one-level faces (all in % CI)."""
    head = ("| case | CI | RMSE contourdtm | best peer | RMSE peer | ratio | P95 contourdtm | P95 peers' best | "
            "novel depr. contourdtm / peers' fewest | one-level RMSE |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    keys = list(dict.fromkeys((r["case"], r["interval"]) for r in records))
    for case, ci in keys:
        rows = [r for r in records if (r["case"], r["interval"]) == (case, ci) and r["status"] == "ok"]
        ours = next((r for r in rows if r["method"] == "contourdtm"), None)
        peers = [r for r in rows if not r["method"].startswith("contourdtm") and r.get("rmse_pct") is not None]
        if ours is None or ours.get("rmse_pct") is None or not peers:
            continue
        best = min(peers, key=lambda r: r["rmse_pct"])
        lines.append(f"| {case} | {ci:g} | {ours['rmse_pct']:.1f} | {best['method']} | {best['rmse_pct']:.1f} | "
                     f"{ours['rmse_pct'] / best['rmse_pct']:.2f} | {ours['p95_pct']:.1f} | "
                     f"{min(r['p95_pct'] for r in peers):.1f} | {ours.get('novel_depressions', '–')} / "
                     f"{min(r.get('novel_depressions', 0) for r in peers)} | "
                     f"{_num(ours.get('one_level_rmse_pct'), '{:.1f}')} |")
    return "\n".join(lines)


def figure(path, case, preds):
    """The methods' error maps (prediction − truth) side by side, one symmetric
    diverging colour scale (the largest P99.5 of |error| over the methods)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    errs = {m: v - case.truth for m, v in preds.items()}
    lim = max([float(np.nanpercentile(np.abs(e), 99.5)) for e in errs.values() if np.isfinite(e).any()] or [1.0])
    x0, y0, x1, y1 = case.spec.bounds
    ext = [0, (x1 - x0) / 1000, 0, (y1 - y0) / 1000]
    n = max(len(errs), 1)
    fig = Figure(figsize=(3.3 * n + 1.0, 3.3 * ext[3] / ext[1] + 0.9), dpi=110, constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, n, i + 1) for i in range(n)]
    im = None
    for ax, (m, e) in zip(axes, errs.items()):
        im = ax.imshow(e, extent=ext, cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
        ax.set_title(f"{m}\nRMSE {np.sqrt(np.nanmean(e ** 2)):.2f} m", fontsize=8)
        ax.tick_params(labelsize=6)
    if im is not None:
        fig.colorbar(im, ax=axes, shrink=0.8, label="prediction − truth, m")
    fig.suptitle(f"{case.tag} m: error maps (km; scale ±{lim:.2f} m = {100 * lim / case.interval:.0f} % CI)",
                 fontsize=9)
    fig.savefig(path)


def compare(records, jsonl):
    """Side by side with the shared harness's records of the same case, CI and method."""
    with open(jsonl) as f:
        theirs = {(r["case"], float(r["interval"]), r["method"]): r for r in map(json.loads, f)}
    keys = [("rmse_m", "{:.3f}"), ("p95_m", "{:.3f}"), ("novel_depressions", "{}"), ("cv_frac_gt_3p5pct", "{:.4f}"),
            ("wall_s", "{:.1f}")]
    out = ["| case | CI | method | " + " | ".join(f"{k} ours / harness" for k, _ in keys) + " |",
           "|" + "---|" * (3 + len(keys))]
    for r in records:
        h = theirs.get((r["case"], r["interval"], HARNESS_NAME.get(r["method"], r["method"])))
        if h is None or r["status"] != "ok":
            continue
        cells = [f"{_num(r.get(k), f)} / {_num(h.get(k), f)}" for k, f in keys]
        out.append(f"| {r['case']} | {r['interval']:g} | {r['method']} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def machine():
    """Cores, RAM, CPU model and load of this machine."""
    m = _machine.machine()
    return f"{m['cores']} cores ({m['cpu']}), {m['ram_gib']:.0f} GiB RAM, load average {m['load_average']}"


def versions():
    """Versions of contourdtm (with its git commit) and of the tools compared."""
    import matplotlib
    return dict(_machine.versions(), rasterio=rasterio.__version__, matplotlib=matplotlib.__version__)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", help=f"comma-separated subset of: {', '.join(CASES)}")
    ap.add_argument("--methods", help=f"comma-separated subset of: {', '.join(METHODS)}")
    ap.add_argument("--out", type=Path, help="work folder (default: a new temporary folder); outputs are kept")
    ap.add_argument("--json", type=Path, help="write all records (and the machine, versions, notes) here")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--summary", action="store_true",
                    help="also print the summary, contourdtm against the best peer per case (markdown)")
    ap.add_argument("--from", dest="from_json", type=Path, metavar="FILE.json",
                    help="run nothing: print the tables of an earlier run's --json")
    ap.add_argument("--figure", nargs=2, metavar=("PNG", "CASE"),
                    help="draw the error maps of one case (NAME, or NAME:CI; default its first interval)")
    ap.add_argument("--compare", type=Path, metavar="JSONL", help="the shared harness's results.jsonl to compare with")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per method call (default 300)")
    ap.add_argument("--tin-checks-max-vertices", type=int, default=2_000_000,
                    help="TIN checks only on cases with at most this many contour vertices (default 60000: "
                         "qc.tin_checks takes minutes on larger ones)")
    args = ap.parse_args(argv)
    args.cases = args.cases.split(",") if args.cases else list(CASES)
    args.methods = args.methods.split(",") if args.methods else list(METHODS)
    for kind, got, known in (("case", args.cases, CASES), ("method", args.methods, METHODS)):
        bad = [v for v in got if v not in known]
        if bad:
            ap.error(f"unknown {kind} {', '.join(bad)}; choose from {', '.join(known)}")
    if args.figure:
        name, _, ci = args.figure[1].partition(":")
        if name not in args.cases:
            ap.error(f"--figure: case {name} is not among --cases")
        if name in GIVEN:
            ap.error(f"--figure: case {name} has no truth, hence no error map")
        args.figure = (Path(args.figure[0]), name, float(ci) if ci else None)
    return args


def main(argv=None):
    args = parse_args(argv)
    if args.from_json:
        run = json.loads(args.from_json.read_text())
        print(f"machine: {run['meta']['machine']}")
        print(table(run["records"], args.markdown))
        if args.summary:
            print("\n" + summary(run["records"]))
        if args.compare:
            print("\ncompared with the shared harness (" + str(args.compare) + "):\n" + compare(run["records"], args.compare))
        return
    logging.basicConfig(level=logging.ERROR)
    out = args.out or Path(tempfile.mkdtemp(prefix="contourdtm-accuracy-"))
    out.mkdir(parents=True, exist_ok=True)
    meta = dict(machine=machine(), versions=versions(), out=str(out.resolve()))
    print(f"machine: {meta['machine']}")
    print("versions: " + "; ".join(f"{k} {v}" for k, v in meta["versions"].items()))
    print(f"work folder: {meta['out']}", flush=True)
    t0 = time.perf_counter()
    notes, records, fig = [], [], None
    for name in args.cases:
        loaded = load(name, notes)
        if loaded is None:
            continue
        for ci in (REAL[name][0] if name in REAL else SYNTHETIC_CI):
            case = prepare(name, ci, out, loaded)
            if case.contouring == "contourpy":
                notes.append(f"{case.tag}: gdal_contour not found, contoured with contourpy (not the harness's "
                             "contours: no extension into the outer half cell)")
            want = bool(args.figure) and args.figure[1] == name and args.figure[2] in (None, case.interval)
            recs, preds = run_case(case, args.methods, args, notes, keep=want and fig is None)
            records += recs
            if preds:
                figure(args.figure[0], case, preds)
                fig = args.figure[0]
    meta.update(total_s=time.perf_counter() - t0, notes=notes)
    print()
    print(table(records, args.markdown))
    if args.summary:
        print("\n" + summary(records))
    for r in records:
        if r["status"] != "ok" or "tin_error" in r:
            why = f"{r.get('error', '')}{r.get('tin_error', '')}".replace("\n", "\n    ")
            print(f"\n{r['case']} CI {r['interval']:g} {r['method']}: {why}")
    for n in notes:
        print(f"note: {n}")
    if fig:
        print(f"figure: {fig}")
    if args.compare:
        print("\ncompared with the shared harness (" + str(args.compare) + "):\n" + compare(records, args.compare))
    if args.json:
        args.json.write_text(json.dumps(dict(meta=meta, records=records), indent=1))
    print(f"\ntotal {meta['total_s']:.0f} s; outputs in {meta['out']}")


if __name__ == "__main__":
    main()
