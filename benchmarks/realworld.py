"""Real contour maps with the defects users bring (issue 31, point 5).

The clean contours of real maps (``gdal_contour -a ELEV -i CI -f GPKG`` of
the truth, as the shared harness ``../shared/eval`` makes them; the given
lines of OS Terrain 50) are turned into defect variants, the families of
``../shared/notes/real-maps.md``, with parameters relative to the cell size
``c`` (the smaller cell side, the build's default snap tolerance):

* ``dp1c``, ``dp3c``: Douglas-Peucker (``shapely.simplify``,
  ``preserve_topology=False``) at 1c and 3c: adjacent contours cross where
  they run close, tiny rings collapse;
* ``chaikin2``: Chaikin corner cutting twice (rings and open lines, the open
  ends kept): about four times the vertices, lines pulled inside bends;
* ``jitter_c8``, ``jitter_c3``: every vertex moved by N(0, sigma) in x and
  in y, sigma = c/8 and c/3 (rings stay closed): self-crossing noise loops;
* ``sheets``: the lines cut at a grid of 64 x 64-cell sheets (the
  intersection with each sheet, exploded), the pieces in shuffled order, half
  of them reversed;
* ``skimage``, ``contourpy``: the truth re-traced at the same levels with
  ``skimage.measure.find_contours`` (figure-eights at saddles) and with
  ``contourpy.contour_generator`` (matplotlib's tracer); only cases with a
  truth grid;
* ``segmentize``: ``shapely.segmentize`` to c/4 (stream-mode density);

plus ``clean``, the map itself, the reference of the ratios. The random
variants use one fixed seed (``--seed``, default :data:`SEED`) mixed with the
case's and the variant's names, so a run is reproducible.

On each case and variant it runs ``contourdtm build VARIANT --field ELEV
--like GRID_TEMPLATE -o OUT -v`` (one at a time, under GNU ``time`` for the
peak RSS; the clean map is built once untimed before, for numba's compilation;
with ``--repeat N`` each variant is built N times and its time and peak RSS are the medians)
and records its exit status (2 with a one-line error is a refusal:
its message is kept), the repairs it reports (``WARNING: repaired: CLASS: N``),
its TIN's vertices (``INFO: TIN: N triangles, M vertices``), its wall time
and peak memory, its RMSE and P95 against the truth in % CI
(:func:`contourdtm.qc.truth_errors`, the harness's definitions), and the RMSE
of the peers on the same variant: scipy's Delaunay TIN of the deduplicated
vertices (the harness's ``scipy_linear_tin``) and, with ``--peers
scipy,rst``, GRASS ``v.surf.rst`` (the harness's session; slow, about 90 s a
run on jacksboro). The goals of issue 31 are judged in the last column
(:func:`judge`): every variant builds; its RMSE at most :data:`RMSE_LIMIT`
times the clean build's; below every peer's on the same variant; time at
most :data:`TIME_LIMIT` and peak memory at most :data:`MEMORY_LIMIT` times
the clean build's.

Usage::

    python benchmarks/realworld.py --cases jacksboro
    python benchmarks/realworld.py --cases jacksboro,topobathy --variants clean,sheets,skimage --peers scipy,rst
    python benchmarks/realworld.py --markdown --json rw.json --out /tmp/rw --keep
    python benchmarks/realworld.py --from rw.json --markdown

Cases: bigtujunga_srtm30m (CI 50, 30 m cells), jacksboro (CI 20), topobathy
(CI 100), os_terrain50_sk00 (the given contours, 10 m cells, no truth), as
``benchmarks/accuracy.py`` prepares them (its loaders, its ``prepare``);
also accuracy.py's synthetic surfaces (CI 10, 10 m cells; nothing from
``../shared`` needed), for a quick check.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path
from statistics import median

import accuracy  # this folder (the script's) is on sys.path, as accuracy.py imports _machine
import numpy as np
import shapely

#: The default seed of the random variants (jitter, sheets).
SEED = 31
#: Cases, in the order of the table; the interval is the first of accuracy.py's (the harness's).
CASES = ("bigtujunga_srtm30m", "jacksboro", "topobathy", "os_terrain50_sk00")
#: Sheets of this many cells a side.
SHEET_CELLS = 64
#: Goal: a variant's RMSE over the clean build's, at most.
RMSE_LIMIT = {"dp1c": 1.15, "dp3c": 1.35, "chaikin2": 1.15, "jitter_c8": 1.15, "jitter_c3": 1.35, "sheets": 1.05,
              "skimage": 1.05, "contourpy": 1.05, "segmentize": 1.05}
#: Goals: a variant's build time and peak memory over the clean build's, at most.
TIME_LIMIT, MEMORY_LIMIT = 2.0, 1.5
PEERS = ("scipy", "rst")
TIME = "/usr/bin/time"  # GNU time: %M = the command's peak RSS (KiB), as the harness measures it


# --------------------------------------------------------------------------- the variant makers

def _as_lines(lines):
    return np.asarray(list(lines) if not isinstance(lines, np.ndarray) else lines, dtype=object)


def douglas_peucker(lines, levels, tolerance):
    """Douglas-Peucker of each line on its own (``shapely.simplify``,
    ``preserve_topology=False``), as per-line generalisation does: lines may
    cross their neighbours, a small ring may collapse to a zero-length line
    (kept: that is what such a tool writes).

    Parameters
    ----------
    lines : sequence of shapely.LineString
    levels : array_like (n,)
    tolerance : float
        Map units.

    Returns
    -------
    (ndarray of LineString, ndarray of levels)
    """
    return shapely.simplify(_as_lines(lines), tolerance, preserve_topology=False), np.asarray(levels, float).copy()


def _chaikin_once(xy, closed):
    """One round of corner cutting: each segment's points at 1/4 and 3/4."""
    p, q = xy[:-1], xy[1:]
    cut = np.empty((2 * len(p), 2))
    cut[0::2], cut[1::2] = 0.75 * p + 0.25 * q, 0.25 * p + 0.75 * q
    if closed:
        return np.vstack([cut, cut[:1]])
    return np.vstack([xy[:1], cut, xy[-1:]])  # the ends stay where they are (on the frame, on a neighbour)


def chaikin(lines, levels, iterations=2):
    """Chaikin corner cutting, ``iterations`` times (the smoothing of CAD and
    drawing tools). A ring (first vertex equal to the last) is cut all round
    and stays closed; an open line keeps its two ends. Each round about
    doubles the vertices.

    Parameters
    ----------
    lines : sequence of shapely.LineString
    levels : array_like (n,)
    iterations : int

    Returns
    -------
    (ndarray of LineString, ndarray of levels)
    """
    out = []
    for g in _as_lines(lines):
        xy = shapely.get_coordinates(g)
        closed = len(xy) > 3 and np.array_equal(xy[0], xy[-1])
        if len(xy) >= 3:  # a two-vertex line has no corner to cut
            for _ in range(iterations):
                xy = _chaikin_once(xy, closed)
        out.append(shapely.linestrings(xy))
    return np.asarray(out, dtype=object), np.asarray(levels, float).copy()


def jitter(lines, levels, sigma, seed=SEED):
    """Every vertex moved by independent N(0, sigma) in x and in y (digitising
    noise); a ring's last vertex follows its first, so rings stay closed.

    Parameters
    ----------
    lines : sequence of shapely.LineString
    levels : array_like (n,)
    sigma : float
        Map units.
    seed : int, sequence of int or numpy.random.Generator

    Returns
    -------
    (ndarray of LineString, ndarray of levels)
    """
    rng = np.random.default_rng(seed)
    lines = _as_lines(lines)
    xy, idx = shapely.get_coordinates(lines, return_index=True)
    moved = xy + rng.normal(0.0, sigma, xy.shape)
    first = np.r_[0, np.flatnonzero(np.diff(idx)) + 1]
    last = np.r_[first[1:] - 1, len(idx) - 1]
    ring = np.all(xy[first] == xy[last], axis=1) & (last - first >= 3)
    moved[last[ring]] = moved[first[ring]]
    return shapely.linestrings(moved, indices=idx), np.asarray(levels, float).copy()


def sheets(lines, levels, size, seed=SEED, origin=None):
    """The lines cut into map sheets: the intersection of every line with each
    rectangle of a grid of ``size`` (exploded into its parts; points where a
    line only touches a sheet edge dropped), then the pieces in random order,
    half of them (chosen at random) reversed.

    Parameters
    ----------
    lines : sequence of shapely.LineString
    levels : array_like (n,)
    size : float or (float, float)
        The sheet's width and height, map units.
    seed : int, sequence of int or numpy.random.Generator
    origin : (x, y), optional
        A corner of the sheet grid (default the lower left of the lines' bounds).

    Returns
    -------
    (ndarray of LineString, ndarray of levels)
    """
    rng = np.random.default_rng(seed)
    lines, levels = _as_lines(lines), np.asarray(levels, float)
    sx, sy = np.broadcast_to(np.asarray(size, float), 2)
    x0, y0, x1, y1 = shapely.total_bounds(lines)
    ox, oy = (x0, y0) if origin is None else origin
    i = np.arange(np.floor((x0 - ox) / sx), np.ceil((x1 - ox) / sx) + (x1 == x0))
    j = np.arange(np.floor((y0 - oy) / sy), np.ceil((y1 - oy) / sy) + (y1 == y0))
    I, J = (a.ravel() for a in np.meshgrid(i, j))
    boxes = shapely.box(ox + I * sx, oy + J * sy, ox + (I + 1) * sx, oy + (J + 1) * sy)
    ib, il = shapely.STRtree(lines).query(boxes, predicate="intersects")
    parts, k = shapely.get_parts(shapely.intersection(lines[il], boxes[ib]), return_index=True)
    keep = (shapely.get_type_id(parts) == shapely.GeometryType.LINESTRING) & (shapely.length(parts) > 0)
    parts, lev = parts[keep], levels[il[k[keep]]]
    order = rng.permutation(len(parts))
    parts, lev = parts[order], lev[order]
    flip = rng.permutation(len(parts))[: len(parts) // 2]
    parts[flip] = shapely.reverse(parts[flip])
    return parts, lev


def segmentize(lines, levels, max_length):
    """Extra vertices so that no segment is longer than ``max_length``
    (``shapely.segmentize``): the density of stream-mode digitising, with no
    more information.

    Returns
    -------
    (ndarray of LineString, ndarray of levels)
    """
    return shapely.segmentize(_as_lines(lines), max_length), np.asarray(levels, float).copy()


def _to_map(transform, col, row):
    """Pixel (column, row) coordinates, 0 at the first cell's centre, to map coordinates."""
    t = transform
    u, v = np.asarray(col) + 0.5, np.asarray(row) + 0.5
    return np.column_stack([t.a * u + t.b * v + t.c, t.d * u + t.e * v + t.f])


def _traced(pieces):
    """(xy, level) pairs to lines and levels, lines of fewer than two distinct vertices dropped."""
    out, lev = [], []
    for xy, z in pieces:
        if len(xy) >= 2 and len(np.unique(xy, axis=0)) >= 2:
            out.append(shapely.linestrings(xy))
            lev.append(z)
    return np.asarray(out, dtype=object), np.asarray(lev, float)


def trace_skimage(z, transform, levels):
    """The grid re-traced at ``levels`` with ``skimage.measure.find_contours``
    (marching squares between cell centres, both saddle diagonals joined at
    one vertex), NaN cells masked.

    Parameters
    ----------
    z : ndarray (rows, cols)
    transform : affine.Affine
        The grid's (cell corners).
    levels : array_like

    Returns
    -------
    (ndarray of LineString, ndarray of levels)
    """
    from skimage import measure
    z = np.asarray(z, float)
    mask = np.isfinite(z) if not np.isfinite(z).all() else None
    zz = np.where(np.isfinite(z), z, np.nanmin(z)) if mask is not None else z
    return _traced((_to_map(transform, rc[:, 1], rc[:, 0]), lev)
                   for lev in np.unique(levels) for rc in measure.find_contours(zz, lev, mask=mask))


def trace_contourpy(z, transform, levels, algorithm=None):
    """The grid re-traced at ``levels`` with ``contourpy.contour_generator``
    (matplotlib's tracer; its default algorithm, or ``algorithm`` such as
    ``"mpl2014"``), NaN cells masked.

    Returns
    -------
    (ndarray of LineString, ndarray of levels)
    """
    import contourpy
    z = np.ma.masked_invalid(np.asarray(z, float))
    gen = contourpy.contour_generator(z=z, **({} if algorithm is None else dict(name=algorithm)))
    return _traced((_to_map(transform, xy[:, 0], xy[:, 1]), lev)
                   for lev in np.unique(levels) for xy in gen.lines(lev))


def _rng(seed, case, variant):
    """The variant's own generator: the run's seed with the case's and the variant's names."""
    return np.random.default_rng([seed, zlib.crc32(case.encode()), zlib.crc32(variant.encode())])


#: name -> (what it is, maker(lines, levels, ctx) with ctx: cell, sheet size, grid origin, truth, transform, rng;
#: whether it needs the truth grid)
VARIANTS = {
    "clean": ("the map itself", None, False),
    "dp1c": ("Douglas-Peucker 1c", lambda g, lev, x: douglas_peucker(g, lev, x["cell"]), False),
    "dp3c": ("Douglas-Peucker 3c", lambda g, lev, x: douglas_peucker(g, lev, 3 * x["cell"]), False),
    "chaikin2": ("Chaikin x2", lambda g, lev, x: chaikin(g, lev, 2), False),
    "jitter_c8": ("jitter sigma c/8", lambda g, lev, x: jitter(g, lev, x["cell"] / 8, x["rng"]), False),
    "jitter_c3": ("jitter sigma c/3", lambda g, lev, x: jitter(g, lev, x["cell"] / 3, x["rng"]), False),
    "sheets": (f"{SHEET_CELLS}-cell sheets", lambda g, lev, x: sheets(g, lev, x["sheet"], x["rng"], x["origin"]),
               False),
    "skimage": ("skimage find_contours", lambda g, lev, x: trace_skimage(x["truth"], x["transform"], lev), True),
    "contourpy": ("contourpy", lambda g, lev, x: trace_contourpy(x["truth"], x["transform"], lev), True),
    "segmentize": ("segmentize c/4", lambda g, lev, x: segmentize(g, lev, x["cell"] / 4), False),
}


# --------------------------------------------------------------------------- running and parsing

def read_lines(gpkg):
    """The lines and levels of a contour GeoPackage in the methods' layout (field ELEV)."""
    import pyogrio
    _, _, geoms, fields = pyogrio.raw.read(str(gpkg), columns=["ELEV"])
    return shapely.from_wkb(geoms), np.asarray(fields[0], dtype=np.float64)


def contourdtm_command():
    """The ``contourdtm`` command: the one beside this Python (a venv not on PATH), else PATH's."""
    here = Path(sys.executable).with_name("contourdtm")
    if here.exists():
        return [str(here)]
    exe = shutil.which("contourdtm")
    return [exe] if exe else [sys.executable, "-m", "contourdtm"]


# Without GNU time: a fresh child Python runs the command and reports its children's peak RSS.
_RUSAGE = ("import resource, subprocess, sys\n"
           "rc = subprocess.call(sys.argv[2:])\n"
           "open(sys.argv[1], 'w').write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))\n"
           "sys.exit(rc if rc >= 0 else 128 - rc)\n")


def run_measured(cmd, timeout, cwd):
    """Run ``cmd`` in its own process group (killed with it at the timeout),
    stdout and stderr together, with its peak RSS.

    Returns
    -------
    dict
        ``rc`` (None on timeout), ``timeout`` (bool), ``wall_s``, ``peak_mib``
        (None where unknown), ``log``.
    """
    with tempfile.NamedTemporaryFile("w+", suffix=".rss") as rss, tempfile.TemporaryFile("w+") as log:
        if os.access(TIME, os.X_OK):
            argv = [TIME, "-q", "-f", "%M", "-o", rss.name, *cmd]
        else:
            argv = [sys.executable, "-c", _RUSAGE, rss.name, *cmd]
        t0 = time.perf_counter()
        p = subprocess.Popen(argv, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            rc, late = p.wait(timeout=timeout), False
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
            rc, late = None, True
        wall = time.perf_counter() - t0
        log.seek(0)
        try:
            peak = float(Path(rss.name).read_text().split()[-1]) / 1024.0
        except (OSError, ValueError, IndexError):
            peak = None
        return dict(rc=rc, timeout=late, wall_s=wall, peak_mib=None if late else peak, log=log.read())


_REPAIRED = re.compile(r"^WARNING: repaired: (.+): (\d+)\s*$", re.M)
_TIN = re.compile(r"^INFO: TIN: (\d+) triangles, (\d+) vertices", re.M)


def parse_log(text):
    """What a ``contourdtm build -v`` log says: the repairs by class, the TIN's
    size, and its last ``Error:`` line (the message of a refusal).

    Returns
    -------
    dict
        ``repairs`` ({class: n}, summed where a class repeats),
        ``tin_triangles``, ``tin_vertices`` (None when absent), ``error``
        (the text after ``Error:``, or None).
    """
    repairs = {}
    for k, n in _REPAIRED.findall(text):
        repairs[k.strip()] = repairs.get(k.strip(), 0) + int(n)
    m = _TIN.findall(text)
    errors = [ln[len("Error:"):].strip() for ln in text.splitlines() if ln.startswith("Error:")]
    return dict(repairs=repairs, tin_triangles=int(m[-1][0]) if m else None,
                tin_vertices=int(m[-1][1]) if m else None, error=errors[-1] if errors else None)


def build_repeated(contours, case, out, timeout, repeat=1):
    """:func:`build` ``repeat`` times, one after the other: the last build's record (the builds are
    deterministic: one DTM), with the median wall time and peak RSS of all and, for more than one,
    each build's (``wall_runs``, ``peak_runs``); a build that does not finish ends the rounds and is
    the record."""
    runs = []
    for _ in range(max(1, repeat)):
        runs.append(build(contours, case, out, timeout))
        if runs[-1]["status"] != "ok":
            return runs[-1]
    rec = runs[-1]
    if len(runs) > 1:
        rec.update(wall_s=median(r["wall_s"] for r in runs), peak_mib=median(r["peak_mib"] for r in runs),
                   wall_runs=[r["wall_s"] for r in runs], peak_runs=[r["peak_mib"] for r in runs])
    return rec


def build(contours, case, out, timeout):
    """``contourdtm build CONTOURS --field ELEV --like TEMPLATE -o OUT -v``, measured.

    Returns
    -------
    dict
        ``status`` ('ok', 'refused' (exit 2), 'failed', 'timeout'), ``exit``,
        ``wall_s``, ``peak_mib``, the parsed log (:func:`parse_log`), ``log`` (all
        of it) and, when the build did not finish, ``log_tail``.
    """
    if out.exists():
        out.unlink()
    cmd = contourdtm_command() + ["build", str(contours), "--field", "ELEV", "--like", str(case.template), "-o",
                                  str(out), "-v"]
    r = run_measured(cmd, timeout, case.dir)
    rec = dict(exit=r["rc"], wall_s=r["wall_s"], peak_mib=r["peak_mib"], log=r["log"], **parse_log(r["log"]))
    if r["timeout"]:
        rec.update(status="timeout", exit="timeout")
    elif r["rc"] == 0 and out.exists():
        rec["status"] = "ok"
    else:
        rec["status"] = "refused" if r["rc"] == 2 else "failed"
        if rec["error"] is None:
            tail = r["log"].strip().splitlines()
            rec["error"] = tail[-1] if tail else f"exit {r['rc']}, no output"
    if rec["status"] != "ok":
        rec["log_tail"] = r["log"][-1500:]
    return rec


def truth_scores(path, case):
    """RMSE and P95 of a prediction against the truth (% CI and m; qc's, the harness's definitions)."""
    from contourdtm import qc
    s = qc.truth_errors(accuracy.read_prediction(path, case.spec), case.truth, case.interval).summary()
    return {k: s.get(k) for k in ("rmse_pct", "p95_pct", "rmse_m", "coverage")}


def run_peer(peer, vcase, out, timeout):
    """One peer on the variant (accuracy.py's runs, the harness's methods), scored."""
    try:
        if peer == "scipy":
            status, wall, text = accuracy.run_scipy(vcase, out)
        else:
            status, wall, text = accuracy.run_grass("grass_v.surf.rst", vcase, out, timeout)
        rec = dict(status=status, wall_s=wall)
        if status == "ok":
            rec.update(truth_scores(out, vcase))
        else:
            rec["error"] = text.strip()[-400:]
    except Exception as e:  # noqa: BLE001 - a peer failing on a defect is a result
        rec = dict(status="failed", wall_s=None, error=f"{type(e).__name__}: {e}"[:400])
    return rec


def count(lines):
    """Lines and vertices of a map."""
    return len(lines), int(shapely.get_num_coordinates(lines).sum())


def run_variant(case, variant, clean, args, notes):
    """Make one variant of a prepared case, build it, score it, run the peers.

    Parameters
    ----------
    case : accuracy.Case
    variant : str
    clean : (lines, levels)
        The case's clean map.
    args : argparse.Namespace
    notes : list of str

    Returns
    -------
    dict
        The record (JSON-ready).
    """
    lines, levels = clean
    spec = case.spec
    cell = float(min(spec.resolution))
    rec = dict(case=case.name, interval=case.interval, variant=variant, cell=cell, has_truth=case.truth is not None)
    vdir = case.dir / variant
    vdir.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    if variant == "clean":
        gpkg = case.contours  # gdal_contour's own file, untouched
        rec.update(zip(("lines", "vertices"), count(lines)))
    else:
        ctx = dict(cell=cell, sheet=(SHEET_CELLS * spec.resolution[0], SHEET_CELLS * spec.resolution[1]),
                   origin=(spec.transform.c, spec.transform.f), truth=case.truth, transform=spec.transform,
                   rng=_rng(args.seed, case.name, variant))
        try:
            vl, vz = VARIANTS[variant][1](lines, levels, ctx)
            gpkg = vdir / "contours.gpkg"
            if gpkg.exists():
                gpkg.unlink()
            accuracy.write_lines(gpkg, vl, vz, case.epsg)
        except Exception as e:  # noqa: BLE001 - a maker's failure is a row, not the end of the run
            rec.update(status="not made", error=f"{type(e).__name__}: {e}")
            return rec
        rec.update(zip(("lines", "vertices"), count(vl)))
    rec["make_s"] = time.perf_counter() - t0
    out = vdir / "pred.tif"
    rec.update(build_repeated(gpkg, case, out, args.timeout, args.repeat))
    if rec["status"] == "ok" and case.truth is not None:
        rec.update(truth_scores(out, case))
    rec["peers"] = {}
    if case.truth is not None:
        vcase = dataclasses.replace(case, contours=gpkg, dir=vdir)
        for peer in args.peers:
            if peer == "rst" and shutil.which("grass") is None:
                note = "GRASS (grass) is not installed: the rst peer is skipped"
                if note not in notes:
                    notes.append(note)
                continue
            rec["peers"][peer] = run_peer(peer, vcase, vdir / f"{peer}.tif", args.timeout)
    if not args.keep:  # the variant's files can be large (chaikin, segmentize); the logs stay
        for f in [vdir / "contours.gpkg", out] + [vdir / f"{p}.tif" for p in PEERS]:
            if f != case.contours and f.exists():
                f.unlink()
    (vdir / "build.log").write_text(rec.pop("log", ""))
    return rec


# --------------------------------------------------------------------------- the goals

def judge(records):
    """The ratios against each case's clean build, and the goals of issue 31,
    added to the records in place.

    ``goals`` maps each goal that applies to True (met), False (missed) or
    None (not measurable, e.g. without a clean build): ``builds``; ``rmse``
    (RMSE / clean RMSE at most :data:`RMSE_LIMIT` of the variant; cases with
    a truth); ``peers`` (RMSE below every peer's that ran on the variant);
    ``time``, ``memory`` (at most :data:`TIME_LIMIT` and :data:`MEMORY_LIMIT`
    times the clean build's; not for the clean row itself).
    """
    clean = {r["case"]: r for r in records if r["variant"] == "clean" and r.get("status") == "ok"}
    for r in records:
        c = clean.get(r["case"])
        ok = r.get("status") == "ok"
        for k, a in (("time_ratio", "wall_s"), ("memory_ratio", "peak_mib"), ("rmse_ratio", "rmse_pct")):
            r[k] = r[a] / c[a] if ok and c is not None and r.get(a) is not None and c.get(a) else None
        if r.get("status") == "not made":
            r["goals"] = {}
            continue
        goals = dict(builds=ok)
        if r["has_truth"] and r["variant"] in RMSE_LIMIT:
            goals["rmse"] = None if r["rmse_ratio"] is None else r["rmse_ratio"] <= RMSE_LIMIT[r["variant"]]
        peer = [p["rmse_pct"] for p in r.get("peers", {}).values() if p.get("rmse_pct") is not None]
        if r.get("peers"):
            goals["peers"] = (r["rmse_pct"] < min(peer)) if ok and peer and r.get("rmse_pct") is not None else None
        if r["variant"] != "clean":
            goals["time"] = None if r["time_ratio"] is None else r["time_ratio"] <= TIME_LIMIT
            goals["memory"] = None if r["memory_ratio"] is None else r["memory_ratio"] <= MEMORY_LIMIT
        if not ok:  # a build that did not finish: its time and memory say nothing
            goals = {k: (v if k == "builds" else None) for k, v in goals.items()}
            goals["builds"] = False
        r["goals"] = goals
    return records


def goals_text(goals):
    """``pass``, ``FAIL builds, rmse`` (the goals missed), and ``n/a ...`` for the unmeasurable."""
    if not goals:
        return "–"
    if goals.get("builds") is False:  # the rest is not measurable then
        return "FAIL builds"
    missed = [k for k, v in goals.items() if v is False]
    unknown = [k for k, v in goals.items() if v is None]
    return (("FAIL " + ", ".join(missed)) if missed else "pass") + (f" (n/a {', '.join(unknown)})" if unknown else "")


# --------------------------------------------------------------------------- the table

def repairs_text(repairs):
    """``self 12, cross 3``: each class by its first word (the whole class where two share one)."""
    if not repairs:
        return "–"
    first = [k.split()[0] for k in repairs]
    return ", ".join(f"{w if first.count(w) == 1 else k} {n}" for (k, n), w in zip(repairs.items(), first))


def _num(v, f):
    return "–" if v is None else f.format(v)


def _peer(r, p):
    q = r.get("peers", {}).get(p)
    if q is None:
        return "–"
    return _num(q.get("rmse_pct"), "{:.2f}") if q["status"] == "ok" else q["status"]


COLUMNS = [
    ("case", lambda r: r["case"]), ("CI", lambda r: f"{r['interval']:g}"), ("variant", lambda r: r["variant"]),
    ("lines", lambda r: _num(r.get("lines"), "{}")), ("vertices", lambda r: _num(r.get("vertices"), "{}")),
    ("exit", lambda r: "–" if r.get("status") == "not made" else str(r.get("exit"))),
    ("repairs", lambda r: repairs_text(r.get("repairs"))),
    ("RMSE %CI", lambda r: _num(r.get("rmse_pct"), "{:.2f}")), ("P95 %CI", lambda r: _num(r.get("p95_pct"), "{:.1f}")),
    ("scipy RMSE %CI", lambda r: _peer(r, "scipy")), ("rst RMSE %CI", lambda r: _peer(r, "rst")),
    ("TIN vertices", lambda r: _num(r.get("tin_vertices"), "{}")),
    ("time s", lambda r: _num(r.get("wall_s"), "{:.1f}")), ("peak MiB", lambda r: _num(r.get("peak_mib"), "{:.0f}")),
    ("time ×", lambda r: _num(r.get("time_ratio"), "{:.2f}")),
    ("mem ×", lambda r: _num(r.get("memory_ratio"), "{:.2f}")),
    ("RMSE ×", lambda r: _num(r.get("rmse_ratio"), "{:.3f}")),
    ("goals", lambda r: goals_text(r.get("goals"))),
]


def table(records, markdown=False):
    """The records as a markdown or a plain, aligned text table."""
    rows = [[c[0] for c in COLUMNS]] + [[f(r) for _, f in COLUMNS] for r in records]
    if markdown:
        lines = ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines[:1] + ["|" + "---|" * len(COLUMNS)] + lines[1:])
    w = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS))]
    left = {0, 2, 6, len(COLUMNS) - 1}
    lines = ["  ".join(v.ljust(w[i]) if i in left else v.rjust(w[i]) for i, v in enumerate(row)).rstrip()
             for row in rows]
    return "\n".join(lines[:1] + ["-" * len(lines[0])] + lines[1:])


def report(meta, records, markdown=False):
    """The table with its heading (date, machine, command line), the messages
    of the builds that did not finish, and the notes."""
    head = [f"realworld.py, {meta['date']}", f"machine: {meta['machine']}", f"command: {meta['command']}"]
    if "versions" in meta:
        head.append("versions: " + "; ".join(f"{k} {v}" for k, v in meta["versions"].items()))
    out = ([f"**{head[0]}**", ""] + [f"- {h}" for h in head[1:]] + [""]) if markdown else head + [""]
    out.append(table(records, markdown))
    why = [f"{r['case']} {r['variant']}: {r['status']}" + (f" (exit {r['exit']})" if r.get('exit') not in (None, 2)
                                                            else "") + f": {r.get('error')}"
           for r in records if r.get("status") != "ok"]
    peer = [f"{r['case']} {r['variant']}: peer {p} {q['status']}: {q.get('error')}"
            for r in records for p, q in r.get("peers", {}).items() if q["status"] != "ok"]
    if why or peer:
        out += [""] + [("- " if markdown else "") + w for w in why + peer]
    if meta.get("notes"):
        out += [""] + [("- " if markdown else "") + f"note: {n}" for n in meta["notes"]]
    return "\n".join(out)


# --------------------------------------------------------------------------- the run

def parse_args(argv=None):
    extra = list(accuracy.SURFACES)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", help=f"comma-separated subset of: {', '.join(CASES)} (default all); also "
                                    f"accuracy.py's synthetic {', '.join(extra)}")
    ap.add_argument("--variants", help=f"comma-separated subset of: {', '.join(VARIANTS)} (default all; "
                                       "clean is always run first, the ratios need it)")
    ap.add_argument("--peers", default="scipy", help="comma-separated peers among scipy, rst, or 'none' "
                                                     "(default scipy; rst is slow)")
    ap.add_argument("--out", type=Path, help="work folder (default: a new temporary folder)")
    ap.add_argument("--json", type=Path, help="write the records (and the machine, versions, notes) here")
    ap.add_argument("--from", dest="from_", type=Path, metavar="FILE.json",
                    help="run nothing: print the table of an earlier run's --json")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per build or peer (default 600)")
    ap.add_argument("--keep", action="store_true", help="keep the variants' contours and DTMs (default: only logs)")
    ap.add_argument("--seed", type=int, default=SEED, help=f"seed of the random variants (default {SEED})")
    ap.add_argument("--repeat", type=int, default=1, help="builds of each variant; time and peak memory are their "
                                                          "medians (default 1)")
    args = ap.parse_args(argv)
    args.cases = args.cases.split(",") if args.cases else list(CASES)
    args.variants = args.variants.split(",") if args.variants else list(VARIANTS)
    args.peers = [] if args.peers in ("", "none") else args.peers.split(",")
    for kind, got, known in (("case", args.cases, list(CASES) + extra), ("variant", args.variants, list(VARIANTS)),
                             ("peer", args.peers, PEERS)):
        bad = [v for v in got if v not in known]
        if bad:
            ap.error(f"unknown {kind} {', '.join(bad)}; choose from {', '.join(known)}")
    args.variants = ["clean"] + [v for v in args.variants if v != "clean"]
    return args


def run_case(name, args, out, notes):
    """Every variant of one case: its records (empty when its data is absent)."""
    loaded = accuracy.load(name, notes)
    if loaded is None:
        return []
    ci = accuracy.REAL[name][0][0] if name in accuracy.REAL else accuracy.SYNTHETIC_CI[0]
    case = accuracy.prepare(name, ci, out, loaded)
    if case.contouring != "gdal_contour" and case.contouring != "given":
        notes.append(f"{case.tag}: gdal_contour not found, contoured with {case.contouring} (not the harness's)")
    if case.truth is None:
        notes.append(f"{case.tag}: no truth grid: no RMSE, no peers, no tracers")
    clean = read_lines(case.contours)
    # one build of the clean map first, not timed: numba compiles afresh after any change to the
    # sources (30 s against 5 s on jacksboro), which would inflate the clean build, the ratios' base
    warm = case.dir / "warmup.tif"
    w = build(case.contours, case, warm, args.timeout)
    warm.unlink(missing_ok=True)
    print(f"  {case.tag}: warm-up build {w['status']}, {w['wall_s']:.1f} s", file=sys.stderr, flush=True)
    recs = []
    for v in args.variants:
        if VARIANTS[v][2] and case.truth is None:
            continue
        r = run_variant(case, v, clean, args, notes)
        if v == "clean":
            r["warmup_s"] = w["wall_s"]
        recs.append(r)
        peers = ", ".join(f"{p} {q['status']} {_num(q.get('rmse_pct'), '{:.2f}')}"
                          for p, q in r.get("peers", {}).items())
        print(f"  {case.tag} {v}: {r['status']} (exit {r.get('exit')}, {_num(r.get('wall_s'), '{:.1f}')} s, "
              f"RMSE {_num(r.get('rmse_pct'), '{:.2f}')} %CI{'; ' + peers if peers else ''})"
              + (f": {r['error']}" if r.get("error") else ""), file=sys.stderr, flush=True)
    return recs


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if args.from_:
        try:
            d = json.loads(args.from_.read_text())
            meta, records = d["meta"], d["records"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            sys.exit(f"{args.from_} is not a --json file of realworld.py ({e})")
        if any("goals" not in r for r in records):  # judged as it was run, else now
            judge(records)
        print(report(meta, records, args.markdown))
        return
    out = args.out or Path(tempfile.mkdtemp(prefix="contourdtm-realworld-"))
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()  # the builds and GRASS run in the case's folder
    meta = dict(date=dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), machine=accuracy.machine(),
                command=shlex.join(["python", "benchmarks/realworld.py", *argv]), versions=accuracy.versions(),
                seed=args.seed, out=str(out))
    print(f"work folder: {meta['out']}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    notes, records = [], []
    for name in args.cases:
        records += run_case(name, args, out, notes)
    judge(records)
    meta.update(total_s=time.perf_counter() - t0, notes=notes)
    print(report(meta, records, args.markdown))
    print(f"\ntotal {meta['total_s']:.0f} s; outputs in {meta['out']}")
    if args.json:
        args.json.write_text(json.dumps(dict(meta=meta, records=records), indent=1))


if __name__ == "__main__":
    main()
