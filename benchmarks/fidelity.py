"""Saddles and the extent: issue 33, goals 5 and 6.

On accuracy.py's cases with a truth (by default the synthetic ``saddles``, ``hills``, ``pit``,
``franke`` and the real truth cases), contoured as accuracy.py does (``gdal_contour``), it runs
``contourdtm build`` (the defaults) twice:

* on the whole map: the error around the saddles of a synthetic truth, the 95th percentile of
  ``|DTM - truth|`` over the cells within one band width of a saddle point, in % of the interval
  (goal 5: at most 10 %). A saddle point is a cell where the truth's gradient is a local minimum
  over 5 x 5 cells, below a tenth of the map's median gradient, and the Hessian's determinant is
  negative (finite differences on the cells). Real truths have saddles at every scale of their
  noise: no saddle column there. With ``--peers``, the same figure for accuracy.py's peers on the
  same contours and grid (one build each), the best of them in its own column.
* on a clip: the contours cut at a frame :data:`INSET` of the map's shorter side inside each side
  (``shapely.clip_by_rect``: a map sheet cut out of the whole, nothing of the contours beyond it)
  and the grid of the same cells. The clip's DTM is compared with the whole map's on the cells more
  than :data:`BANDS` band widths from the new frame (band width: the interval over the truth's
  mean gradient): p99 and max of ``|clip - whole|`` in % of the interval (goal 6: p99 at most 1 %,
  max at most 5 %).

Usage::

    python benchmarks/fidelity.py                         # the default cases
    python benchmarks/fidelity.py --cases saddles,jacksboro --markdown --json fid.json --out /tmp/fid
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import accuracy  # this folder (the script's) is on sys.path
import numpy as np
import pyogrio
import shapely
from contourdtm import GridSpec
from rasterio.transform import from_origin
from scipy import ndimage

#: The clip's frame: this fraction of the map's shorter side inside each side.
INSET = 0.2
#: The clip is compared with the whole map beyond this many band widths from the new frame.
BANDS = 5.0
#: Goals: saddle P95, clip p99 and clip max, in % of the interval, at most.
SADDLE_P95, CLIP_P99, CLIP_MAX = 10.0, 1.0, 5.0
DEFAULT_CASES = ("saddles", "hills", "pit", "franke", "jacksboro", "topobathy", "bigtujunga_srtm30m")


def band_width(z, cell, interval):
    """The mean distance between adjacent contours: the interval over the mean gradient."""
    gy, gx = np.gradient(z, cell)
    return interval / float(np.nanmean(np.hypot(gx, gy)))


def saddle_points(z, cell):
    """(row, col) of the saddle points of a smooth truth ``z`` (see the module's docstring)."""
    gy, gx = np.gradient(z, cell)
    g = np.hypot(gx, gy)
    gyy, gyx = np.gradient(gy, cell)
    gxy, gxx = np.gradient(gx, cell)
    det = gxx * gyy - gxy * gyx
    low = (g == ndimage.minimum_filter(g, size=5)) & (g < 0.1 * np.nanmedian(g)) & (det < 0)
    low[:2], low[-2:], low[:, :2], low[:, -2:] = False, False, False, False
    return np.argwhere(low)


def saddle_cells(z, cell, radius):
    """The cells within ``radius`` of a saddle point of ``z``, and the number of saddle points."""
    pts = saddle_points(z, cell)
    seed = np.zeros(z.shape, bool)
    seed[tuple(pts.T)] = True
    return ndimage.distance_transform_edt(~seed) * cell <= radius, len(pts)


def clip_spec(spec, inset):
    """The grid of the cells of ``spec`` inside a frame ``inset`` of its shorter side inside each side
    (whole cells), and its (row, col) offset in ``spec``."""
    rows, cols = spec.shape
    k = int(round(inset * min(rows, cols)))
    dx, dy = spec.resolution
    x0, _, _, y1 = spec.bounds
    t = from_origin(x0 + k * dx, y1 - k * dy, dx, dy)
    return GridSpec(t, (rows - 2 * k, cols - 2 * k), spec.crs), k


def clipped_case(case, inset):
    """``case`` cut at the frame of :func:`clip_spec`: its contours clipped there (a sheet of the map),
    its template on the clip's cells, in ``case.dir / 'clip'``; and the clip's offset in cells."""
    spec, k = clip_spec(case.spec, inset)
    d = case.dir / "clip"
    d.mkdir(exist_ok=True)
    _, _, wkb, fields = pyogrio.raw.read(str(case.contours), columns=["ELEV"])
    g = shapely.clip_by_rect(shapely.from_wkb(wkb), *spec.bounds)
    parts, idx = shapely.get_parts(g, return_index=True)
    keep = np.isin(shapely.get_type_id(parts), [1, 2]) & ~shapely.is_empty(parts)
    gpkg = d / "contours.gpkg"
    if gpkg.exists():
        gpkg.unlink()
    accuracy.write_lines(gpkg, parts[keep], np.asarray(fields[0], np.float64)[idx[keep]], case.epsg)
    template = d / "grid_template.tif"
    accuracy.write_tif(template, np.zeros(spec.shape), spec, case.epsg)
    truth = None if case.truth is None else case.truth[k:-k, k:-k]
    return dataclasses.replace(case, dir=d, contours=gpkg, template=template, spec=spec, truth=truth), k


def saddle_error(values, case, cells):
    """P95 and mean of the error over the saddle cells ``cells``, in % of the interval."""
    err = (values - case.truth) / case.interval * 100
    return float(np.nanpercentile(np.abs(err[cells]), 95)), float(np.nanmean(err[cells]))


def peer_saddles(case, cells, peers, timeout, notes):
    """The saddle P95 of each of ``peers`` (accuracy.py's methods) on ``case``: {method: % CI}."""
    out = {}
    for method in peers:
        if not accuracy.applicable(method, case, notes):
            continue
        path = case.dir / f"peer_{method}.tif"
        status, _, text = accuracy.run_method(method, case, path, timeout)
        if status != "ok":
            notes.append(f"{case.tag}: {method} failed: {text.strip()[-200:]}")
            continue
        out[method] = saddle_error(accuracy.read_prediction(path, case.spec), case, cells)[0]
    return out


def build(case, name, timeout):
    """``contourdtm build`` (the defaults) on ``case``: (DTM or None, seconds, output)."""
    out = case.dir / f"{name}.tif"
    status, wall, text = accuracy.run_contourdtm("contourdtm", case, out, timeout)
    return (accuracy.read_prediction(out, case.spec) if status == "ok" else None), wall, text


def run_case(case, args, notes):
    """The record of one case: saddle error (and the peers'), clip difference (see the module's
    docstring)."""
    rec = dict(case=case.name, interval=case.interval, rows=case.spec.shape[0], cols=case.spec.shape[1])
    cell = min(case.spec.resolution)
    bw = band_width(case.truth, cell, case.interval)
    rec["band_width_m"] = bw
    whole, rec["whole_s"], text = build(case, "whole", args.timeout)
    if whole is None:
        rec["error"] = text.strip()[-400:]
        return rec
    err = np.abs(whole - case.truth) / case.interval * 100
    rec["rmse_pct"] = float(np.sqrt(np.nanmean(err ** 2)))
    if case.name in accuracy.SURFACES:
        cells, n = saddle_cells(case.truth, cell, bw)
        rec["saddles"] = n
        if n:
            rec["saddle_share"] = float(cells.mean())
            rec["saddle_p95_pct"], rec["saddle_bias_pct"] = saddle_error(whole, case, cells)
            if args.peers:
                rec["peer_saddle_p95_pct"] = peer_saddles(case, cells, args.peers, args.timeout, notes)
    clip, k = clipped_case(case, INSET)
    part, rec["clip_s"], text = build(clip, "clip", args.timeout)
    if part is None:
        rec["clip_error"] = text.strip()[-400:]
        return rec
    diff = np.abs(part - whole[k:-k, k:-k]) / case.interval * 100
    rows, cols = clip.spec.shape
    r, c = np.mgrid[0:rows, 0:cols]
    edge = np.minimum(np.minimum(r + 0.5, rows - r - 0.5), np.minimum(c + 0.5, cols - c - 0.5)) * cell
    far = edge > BANDS * bw
    rec["clip_far_share"] = float(far.mean())
    if far.any():
        rec["clip_p99_pct"] = float(np.nanpercentile(diff[far], 99))
        rec["clip_max_pct"] = float(np.nanmax(diff[far]))
        # where the largest difference is, in band widths from the new frame
        at = np.unravel_index(np.nanargmax(np.where(far, diff, -np.inf)), diff.shape)
        rec["clip_max_at_bw"] = float(edge[at] / bw)
    return rec


def _f(v, fmt):
    return "–" if v is None else fmt.format(v)


COLUMNS = [
    ("case", lambda r: r["case"]), ("CI", lambda r: f"{r['interval']:g}"),
    ("band width m", lambda r: _f(r.get("band_width_m"), "{:.0f}")),
    ("RMSE %CI", lambda r: _f(r.get("rmse_pct"), "{:.2f}")),
    ("saddles", lambda r: _f(r.get("saddles"), "{}")),
    ("saddle P95 %CI", lambda r: _f(r.get("saddle_p95_pct"), "{:.1f}")),
    ("saddle bias %CI", lambda r: _f(r.get("saddle_bias_pct"), "{:+.1f}")),
    ("best peer's saddle P95 %CI", lambda r: _best_peer(r.get("peer_saddle_p95_pct"))),
    (f"clip p99 %CI (>{BANDS:g} bw)", lambda r: _f(r.get("clip_p99_pct"), "{:.2f}")),
    ("clip max %CI", lambda r: _f(r.get("clip_max_pct"), "{:.2f}")),
    ("max at bw", lambda r: _f(r.get("clip_max_at_bw"), "{:.1f}")),
    ("goals", lambda r: judge(r)),
]


def _best_peer(p95):
    if not p95:
        return "–"
    method = min(p95, key=p95.get)
    return f"{p95[method]:.1f} ({method})"


def judge(r):
    """'pass', or the goals missed."""
    if "error" in r or "clip_error" in r:
        return "FAIL builds"
    miss = []
    if r.get("saddle_p95_pct", 0) > SADDLE_P95:
        miss.append("saddles")
    if r.get("clip_p99_pct", 0) > CLIP_P99 or r.get("clip_max_pct", 0) > CLIP_MAX:
        miss.append("extent")
    return "FAIL " + ", ".join(miss) if miss else "pass"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES),
                    help=f"comma-separated accuracy.py cases with a truth (default {','.join(DEFAULT_CASES)})")
    ap.add_argument("--out", type=Path, help="work folder (default: a new temporary folder)")
    ap.add_argument("--json", type=Path, help="write the records (and the machine, versions, notes) here")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per build (default 600)")
    ap.add_argument("--peers", default="", help="comma-separated accuracy.py methods whose saddle P95 is measured "
                    "too, on the synthetic cases (default none; e.g. scipy_linear_tin,grass_r.surf.contour,"
                    "grass_v.surf.rst)")
    args = ap.parse_args(argv)
    args.peers = [m for m in args.peers.split(",") if m]
    unknown = sorted(set(args.peers) - set(accuracy.METHODS))
    if unknown:
        ap.error(f"unknown peers: {', '.join(unknown)} (accuracy.py's methods: {', '.join(accuracy.METHODS)})")
    out = args.out or Path(tempfile.mkdtemp(prefix="contourdtm-fidelity-"))
    out.mkdir(parents=True, exist_ok=True)
    meta = dict(machine=accuracy.machine(), versions=accuracy.versions(), out=str(out.resolve()),
                command="python benchmarks/fidelity.py " + " ".join(argv if argv is not None else sys.argv[1:]))
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; machine: {meta['machine']}")
    print(f"command: {meta['command']}", flush=True)
    notes, records = [], []
    for name in args.cases.split(","):
        loaded = accuracy.load(name, notes)
        if loaded is None or loaded[0] is None:
            notes.append(f"{name}: no truth, skipped") if loaded is not None else None
            continue
        for ci in (accuracy.REAL[name][0] if name in accuracy.REAL else accuracy.SYNTHETIC_CI):
            case = accuracy.prepare(name, ci, out, loaded)
            rec = run_case(case, args, notes)
            records.append(rec)
            print(f"  {case.tag}: {judge(rec)}", file=sys.stderr, flush=True)
    print()
    print(accuracy.table(records, args.markdown, COLUMNS, left=2))
    for n in notes:
        print(f"note: {n}")
    if args.json:
        args.json.write_text(json.dumps(dict(meta=meta, records=records, notes=notes), indent=1))


if __name__ == "__main__":
    main()
