"""``contourdtm qc``: the quality control report of a DTM made from contours.

The measures are those of :mod:`contourdtm.qc` (the paper's QC section);
this module reads the inputs, draws the figures and writes the report
directory (``index.html``, ``qc.json``, PNGs), atomically: it is built in a
temporary directory beside the target and renamed into place when complete.
"""
from __future__ import annotations

import html
import json
import logging
import os
import shutil
import tempfile
import time

import click

from .options import field_opt, handle_errors, interval_opt, layer_opt, overwrite_opt, setup_logging, verbosity

log = logging.getLogger("contourdtm")

#: Largest side, in pixels, of a grid drawn in a figure (larger grids are decimated for display).
MAX_DISPLAY = 1600


# --------------------------------------------------------------------------- inputs

def read_raster(path, what="raster"):
    """Band 1 of a raster as float64 with NaN for nodata (the nodata tag,
    and non-finite values), and its :class:`~contourdtm.grid.GridSpec`."""
    import numpy as np
    import rasterio
    from rasterio.errors import RasterioIOError

    from ..errors import InputError
    from ..gridspec import GridSpec

    p = os.fspath(path)
    if not os.path.exists(p):
        raise InputError(f"{p}: no such {what}")
    try:
        with rasterio.open(p) as ds:
            a = ds.read(1, masked=True).astype(np.float64).filled(np.nan)
            t, shape, crs = ds.transform, (ds.height, ds.width), ds.crs
    except RasterioIOError as e:
        raise InputError(f"{p}: not a raster GDAL can read ({str(e).splitlines()[0]})") from None
    try:
        spec = GridSpec(t, shape, crs)
    except ValueError as e:
        raise InputError(f"{p}: {e}") from None
    a[~np.isfinite(a)] = np.nan
    if min(shape) < 3:
        raise InputError(f"{p}: the {what} is {shape[1]} x {shape[0]} cells; qc needs at least 3 x 3")
    if not np.isfinite(a).any():
        raise InputError(f"{p}: the {what} has no valid cell (all nodata)")
    if crs is not None and crs.is_geographic:
        raise InputError(f"{p}: the {what}'s CRS is geographic (degrees); qc needs a projected grid")
    return a, spec


def _crs_name(c):
    try:
        from pyproj import CRS
        return CRS.from_user_input(c).name
    except Exception:  # noqa: BLE001
        return str(c)


# --------------------------------------------------------------------------- the report directory

def check_report_dir(path, overwrite):
    """Refuse a report directory that exists (without ``overwrite``), that is
    a file, that is not a previous qc report, or that cannot be written."""
    from ..errors import InputError
    from ..io import check_parent

    p = os.path.abspath(os.fspath(path))
    if os.path.exists(p) and not os.path.isdir(p):
        raise InputError(f"{path}: exists and is not a directory")
    if os.path.isdir(p):
        if not overwrite:
            raise InputError(f"{path}: exists; use --overwrite to replace it")
        names = set(os.listdir(p))
        if names and "qc.json" not in names:
            raise InputError(f"{path}: exists and is not a qc report (no qc.json); not replacing it")
    check_parent(path)


class atomic_dir:
    """Context manager: a temporary directory beside ``path``, renamed to
    ``path`` (replacing a previous report) on success, removed on failure."""

    def __init__(self, path, overwrite=False):
        check_report_dir(path, overwrite)
        self.path = os.path.abspath(os.fspath(path))

    def __enter__(self):
        d, base = os.path.split(self.path)
        self.tmp = tempfile.mkdtemp(prefix=f".{base}.", suffix=".part", dir=d)
        os.chmod(self.tmp, 0o777 & ~_umask())
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                if os.path.isdir(self.path):
                    old = tempfile.mkdtemp(prefix=f".{os.path.basename(self.path)}.", suffix=".old",
                                           dir=os.path.dirname(self.path))
                    os.rmdir(old)
                    os.rename(self.path, old)
                    os.rename(self.tmp, self.path)
                    shutil.rmtree(old, ignore_errors=True)
                else:
                    os.rename(self.tmp, self.path)
        finally:
            if os.path.exists(self.tmp):
                shutil.rmtree(self.tmp, ignore_errors=True)
        return False


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


# --------------------------------------------------------------------------- figures

class _Plot:
    """Shared drawing of one report: display arrays, extent, contours."""

    def __init__(self, values, spec, contours):
        import numpy as np

        self.np = np
        self.spec = spec
        rows, cols = values.shape
        self.step = max(1, int(np.ceil(max(rows, cols) / MAX_DISPLAY)))
        t = spec.transform
        self.extent = (t.c, t.c + t.a * cols, t.f + t.e * rows, t.f)
        self.bounds = spec.bounds
        self.values = values
        # lines are drawn simplified to a quarter of a display cell (the grid's cell times the decimation),
        # below what the figures show (at 1e6 contour vertices, 7.5 M re-contoured ones: the figures 11.6-13.0 ->
        # 9.9-11.9 s, alternating, four rounds of the command)
        self.tolerance = self.step * min(spec.resolution) / 4
        self.segments = self.simplified([np.asarray(g.coords)[:, :2] for g in contours.geometries()])
        self._hs = None

    def simplified(self, lines):
        """The lines (arrays of x, y), each simplified (Douglas-Peucker) to ``self.tolerance``."""
        import shapely
        np = self.np
        if not lines:
            return []
        n = np.array([len(ln) for ln in lines])
        g = shapely.simplify(shapely.linestrings(np.concatenate(lines), indices=np.repeat(np.arange(len(n)), n)),
                             self.tolerance, preserve_topology=False)
        xy, idx = shapely.get_coordinates(g, return_index=True)
        return np.split(xy, np.searchsorted(idx, np.arange(1, len(n))))

    def d(self, a):
        """Decimated for display."""
        return a[::self.step, ::self.step]

    def hillshade(self):
        if self._hs is None:
            from matplotlib.colors import LightSource
            np = self.np
            z = self.d(self.values)
            zz = np.where(np.isfinite(z), z, np.nanmin(z))
            dx, dy = self.spec.resolution
            hs = LightSource(azdeg=315, altdeg=45).hillshade(zz, vert_exag=1.0, dx=dx * self.step, dy=dy * self.step)
            self._hs = np.where(np.isfinite(z), hs, np.nan)
        return self._hs

    def figure(self, ncols=1, width=7.5):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        x0, y0, x1, y1 = self.bounds
        aspect = (y1 - y0) / max(x1 - x0, 1e-12)
        w = width if ncols == 1 else 5.0 * ncols
        h = min(max(2.5, 0.85 * (w / ncols) * aspect + 0.7), 12)
        fig = Figure(figsize=(w, h), dpi=110)
        FigureCanvasAgg(fig)
        axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
        return fig, axes

    def image(self, ax, a, raw=False, **kw):
        im = ax.imshow(a if raw else self.d(a), extent=self.extent, origin="upper", interpolation="nearest", **kw)
        x0, y0, x1, y1 = self.bounds
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ax.ticklabel_format(useOffset=False, style="plain")
        return im

    def shade(self, ax, alpha=1.0):
        return self.image(ax, self.hillshade(), raw=True, cmap="gray", vmin=0, vmax=1, alpha=alpha)

    def contours(self, ax, color="k", lw=0.4, alpha=0.8, segments=None):
        from matplotlib.collections import LineCollection
        ax.add_collection(LineCollection(self.segments if segments is None else segments, colors=color,
                                         linewidths=lw, alpha=alpha))

    @staticmethod
    def save(fig, path, title=None):
        if title:
            fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        fig.savefig(path)


def _sym(a, q=99.0):
    """Symmetric colour limit: the q-th percentile of |a| (non-zero)."""
    import numpy as np
    v = np.abs(a[np.isfinite(a)])
    if not v.size:
        return 1.0
    lim = float(np.percentile(v, q))
    return lim if lim > 0 else (float(v.max()) or 1.0)


def _colorbar(fig, ax, im, label):
    cb = fig.colorbar(im, ax=ax, shrink=0.8, pad=0.02)
    cb.ax.tick_params(labelsize=6)
    cb.set_label(label, fontsize=7)


def draw_figures(outdir, values, spec, contours, interval, rep, dif, dep, fl, te, tru=None, tinc=None):
    """Write the PNGs; return {name: (file, caption)}."""
    import numpy as np
    from matplotlib.lines import Line2D

    P = _Plot(values, spec, contours)
    figs = {}
    ci = float(interval)

    # the DTM
    fig, (ax,) = P.figure()
    P.shade(ax)
    im = P.image(ax, values, cmap="terrain", alpha=0.55)
    P.contours(ax)
    _colorbar(fig, ax, im, "elevation")
    P.save(fig, os.path.join(outdir, "dtm.png"), "DTM (hillshade and elevation) with the source contours")
    figs["dtm"] = ("dtm.png", "The DTM, hillshaded, with the source contours (black).")

    # (a) replication
    fig, (ax,) = P.figure()
    P.shade(ax, alpha=0.6)
    P.contours(ax, color="k", lw=0.6)
    P.contours(ax, color="tab:red", lw=0.5, alpha=0.9, segments=P.simplified([ln for _, ln in rep.lines]))
    err = rep.error
    bad = np.isfinite(err) & (np.abs(err) > 0.035 * ci)
    if bad.any():
        lim = max(float(np.abs(err[bad]).max()), 0.035 * ci)
        sc = ax.scatter(rep.xy[bad, 0], rep.xy[bad, 1], c=100 * err[bad] / ci, cmap="RdBu_r", vmin=-100 * lim / ci,
                        vmax=100 * lim / ci, s=8, edgecolors="k", linewidths=0.2, zorder=5)
        _colorbar(fig, ax, sc, "DTM − level at the vertex, % of the interval")
    ax.legend(handles=[Line2D([], [], color="k", lw=0.8, label="source contours"),
                       Line2D([], [], color="tab:red", lw=0.8, label="DTM re-contoured (L ± 0.001 CI)"),
                       Line2D([], [], color="w", marker="o", markeredgecolor="k", markerfacecolor="tab:blue", lw=0,
                              label=f"vertices beyond 3.5 % CI ({int(bad.sum())})")],
              fontsize=6, loc="upper right", framealpha=0.8)
    P.save(fig, os.path.join(outdir, "replication.png"), "Replication of the source contours")
    figs["replication"] = ("replication.png", "Source contours (black) and the DTM re-contoured at their levels "
                           "(red); the source vertices where the DTM is more than 3.5 % of the interval off the "
                           "level are dotted, coloured by the error.")

    # (b) first differences
    fig, axes = P.figure(3)
    for ax, a, name in ((axes[0], dif.dzdx, "dz/dx (east)"), (axes[1], dif.dzdy, "dz/dy (north)")):
        lim = _sym(a)
        im = P.image(ax, a, cmap="RdBu_r", vmin=-lim, vmax=lim)
        _colorbar(fig, ax, im, name + ", m/m")
        ax.set_title(name, fontsize=8)
    s = dif.slope
    v = s[np.isfinite(s)]
    im = P.image(axes[2], s, cmap="viridis", vmin=0, vmax=float(np.percentile(v, 99)) if v.size and
                 np.percentile(v, 99) > 0 else None)
    _colorbar(fig, axes[2], im, "slope |grad z|, m/m")
    axes[2].set_title("slope (Horn 3×3)", fontsize=8)
    P.save(fig, os.path.join(outdir, "first_differences.png"),
           "First differences (Horn 3×3 gradient); colour scales clipped at the 99th percentile")
    figs["first_differences"] = ("first_differences.png", "Grids of first differences: the gradient along x and y "
                                 "and its magnitude. Stripes, steps and rims show where the surface is not ruled "
                                 "between the contours; false dams show as ridges across valleys.")

    # (b) second differences
    fig, axes = P.figure(3)
    for ax, a, name in ((axes[0], dif.d2x, "d²z/dx²"), (axes[1], dif.d2y, "d²z/dy²"),
                        (axes[2], dif.laplacian, "Laplacian")):
        lim = _sym(a)
        im = P.image(ax, a, cmap="RdBu_r", vmin=-lim, vmax=lim)
        _colorbar(fig, ax, im, name + ", 1/m")
        ax.set_title(name, fontsize=8)
    P.save(fig, os.path.join(outdir, "second_differences.png"),
           "Second differences (red: hollows, false depressions; blue: crests, false dams and bumps); "
           "colour scales symmetric, clipped at the 99th percentile of |value|")
    figs["second_differences"] = ("second_differences.png", "Grids of second differences along x, y and their "
                                  "sum (the discrete Laplacian). Positive (red) in hollows, negative (blue) on "
                                  "crests: isolated spots are bumps and pits, lines are dams and troughs.")

    # (c) depressions
    fig, (ax,) = P.figure()
    P.shade(ax, alpha=0.7)
    lab = dep.labels
    if dep.n:
        une = np.concatenate([[False], ~dep.explained])[lab]
        exp = np.concatenate([[False], dep.explained])[lab]
        depth = dep.depth
        lim = float(depth[lab > 0].max()) if (lab > 0).any() else 1.0
        if exp.any():
            P.image(ax, np.where(exp, depth, np.nan), cmap="Blues", vmin=0, vmax=lim, alpha=0.8)
        if une.any():
            im = P.image(ax, np.where(une, depth, np.nan), cmap="Reds", vmin=0, vmax=lim, alpha=0.9)
            _colorbar(fig, ax, im, "fill depth of unexplained depressions")
        u = ~dep.explained
        ax.scatter(dep.pit_xy[u, 0], dep.pit_xy[u, 1], marker="v", s=14, c="red", edgecolors="k", linewidths=0.3,
                   zorder=5)
        ax.scatter(dep.pit_xy[~u, 0], dep.pit_xy[~u, 1], marker="v", s=14, c="tab:blue", edgecolors="k",
                   linewidths=0.3, zorder=5)
    P.contours(ax, lw=0.4)
    if len(dep.depression_contours):
        P.contours(ax, color="tab:blue", lw=1.0, alpha=1.0,
                   segments=[P.segments[i] for i in dep.depression_contours])
    ax.legend(handles=[Line2D([], [], color="red", marker="v", lw=0, label=f"unexplained ({dep.n_unexplained})"),
                       Line2D([], [], color="tab:blue", marker="v", lw=0,
                              label=f"inside a depression contour ({dep.n - dep.n_unexplained})"),
                       Line2D([], [], color="tab:blue", lw=1.0, label="depression contours")],
              fontsize=6, loc="upper right", framealpha=0.8)
    P.save(fig, os.path.join(outdir, "depressions.png"), "Closed depressions (priority flood, deeper than 1 % CI)")
    figs["depressions"] = ("depressions.png", "Closed depressions found by priority flood (fill depth), red where no "
                           "depression contour explains them, blue inside a depression contour; triangles mark "
                           "their lowest cells.")

    # (c) flats and terraces
    fig, (ax,) = P.figure()
    P.shade(ax, alpha=0.7)
    from matplotlib.colors import ListedColormap
    if fl.mask.any():
        P.image(ax, np.where(fl.mask, 1.0, np.nan), cmap=ListedColormap(["gold"]), vmin=0, vmax=1, alpha=0.8)
    if te.n:
        P.image(ax, np.where(te.mask, 1.0, np.nan), cmap=ListedColormap(["magenta"]), vmin=0, vmax=1, alpha=0.9)
    P.contours(ax, lw=0.4)
    from matplotlib.patches import Patch
    ax.legend(handles=[Patch(color="gold", label=f"flat, slope < 1e-4 ({fl.n} areas)"),
                       Patch(color="magenta", label=f"terrace at a contour level ({te.n})")],
              fontsize=6, loc="upper right", framealpha=0.8)
    P.save(fig, os.path.join(outdir, "flats.png"), "Flat areas and terraces")
    figs["flats"] = ("flats.png", "Flat cells (Horn slope below 1e-4, yellow) and terraces: flat areas within 0.5 % "
                     "of the interval of a contour level (magenta).")

    # (d) error against the truth
    if tru is not None:
        fig, (ax,) = P.figure()
        e = tru.error
        lim = _sym(e)
        P.shade(ax, alpha=0.5)
        im = P.image(ax, e, cmap="RdBu_r", vmin=-lim, vmax=lim, alpha=0.9)
        P.contours(ax, lw=0.3, alpha=0.6)
        _colorbar(fig, ax, im, f"DTM − truth (±{lim:.3g}, the P99 of |error|)")
        P.save(fig, os.path.join(outdir, "error.png"), "Error against the truth (symmetric diverging scale)")
        figs["error"] = ("error.png", "DTM minus truth, one symmetric diverging scale clipped at the 99th "
                         "percentile of the absolute error (red: DTM too high).")

    # (e) TIN
    if tinc is not None:
        fig, (ax,) = P.figure()
        P.shade(ax, alpha=0.5)
        if tinc.n_triangles <= 50000:
            from matplotlib.collections import PolyCollection
            ax.add_collection(PolyCollection(tinc.triangle_xy, facecolors="none", edgecolors="0.5",
                                             linewidths=0.15))
        flat = np.flatnonzero(tinc.on_one_contour)
        if len(flat):
            from matplotlib.collections import PolyCollection
            ax.add_collection(PolyCollection(tinc.triangle_xy[flat], facecolors="orange", edgecolors="k",
                                             linewidths=0.3, zorder=4))
        P.contours(ax, lw=0.6)
        if len(tinc.crossing_xy):
            ax.scatter(tinc.crossing_xy[:, 0], tinc.crossing_xy[:, 1], marker="x", s=16, c="red", linewidths=0.8,
                       zorder=6)
        ax.legend(handles=[Patch(color="orange", label=f"three vertices on one contour ({len(flat)})"),
                           Line2D([], [], color="red", marker="x", lw=0,
                                  label=f"edge crossing a contour ({len(tinc.crossing_xy)})")],
                  fontsize=6, loc="upper right", framealpha=0.8)
        P.save(fig, os.path.join(outdir, "tin.png"), "TIN checks")
        figs["tin"] = ("tin.png", "The TIN's triangles (grey), those with their three vertices on one contour "
                       "(orange) and the edges that cross a contour (red crosses).")
    return figs


# --------------------------------------------------------------------------- HTML

def _fmt(v, nd=3):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.{nd}g}" if abs(v) < 1e5 else f"{v:.0f}"
    return html.escape(str(v))


def _table(rows):
    body = "\n".join(f"<tr><th>{html.escape(k)}</th><td>{_fmt(v)}</td><td class=d>{html.escape(d)}</td></tr>"
                     for k, v, d in rows)
    return f"<table>\n{body}\n</table>"


def _img(figs, name):
    if name not in figs:
        return ""
    f, cap = figs[name]
    return (f'<figure><a href="{html.escape(f)}"><img src="{html.escape(f)}" alt="{html.escape(name)}"></a>'
            f"<figcaption>{html.escape(cap)}</figcaption></figure>")


def render_html(report, figs):
    r = report
    inp = r["inputs"]
    a, b, c = r["replication"], r["differences"], r["unnatural_features"]
    parts = [f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>contourdtm qc: {html.escape(os.path.basename(inp['dtm']))}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em;color:#222}}
table{{border-collapse:collapse;margin:0.5em 0 1em}}th,td{{border:1px solid #ccc;padding:2px 8px;text-align:left;
font-size:90%}}th{{background:#f4f4f4;font-weight:normal;font-family:monospace}}td.d{{color:#555}}
img{{max-width:100%;border:1px solid #ddd}}figure{{margin:0.5em 0 1.5em}}figcaption{{font-size:85%;color:#444}}
h2{{border-bottom:1px solid #ccc}}</style></head><body>
<h1>Quality control of {html.escape(os.path.basename(inp['dtm']))}</h1>
<p>After A. H. J. Christensen, <i>Fitting a triangulation to contour lines</i>: the replication of the source
contours, the grids of first and second differences, and the unnatural features (false dams, false depressions,
bumps, flat areas). All numbers are in <a href="qc.json">qc.json</a>. CI = contour interval.</p>
""", _table([("dtm", inp["dtm"], ""), ("contours", inp["contours"], f"{inp['n_lines']} lines, "
                                                                      f"{inp['n_vertices']} vertices"),
             ("grid", f"{inp['cols']} x {inp['rows']} cells of {inp['dx']:g} x {inp['dy']:g}",
              f"{inp['valid_cells']} valid cells"),
             ("crs", inp["crs"], ""), ("interval", inp["interval"], inp["interval_source"]),
             ("truth", inp.get("truth"), ""), ("tin", inp.get("tin"), "")]),
        _img(figs, "dtm"),
        "<h2>a. Replication of the source contours</h2>",
        "<p>The paper: &ldquo;the replication of source contours from the DTM should be a concern&rdquo;. The DTM is "
        "interpolated bilinearly between cell centres at every source vertex (vertices in the outer half cell are "
        "skipped), and re-contoured at every source level L (at L ± 0.001 CI).</p>",
        _table([("cv_n", a["cv_n"], "source vertices sampled"),
                ("cv_skipped", a["cv_skipped"], "outside the grid of cell centres or next to nodata"),
                ("cv_bias_pct", a["cv_bias_pct"], "mean of DTM − level, % CI"),
                ("cv_mae_pct", a["cv_mae_pct"], "mean |DTM − level|, % CI"),
                ("cv_rmse_pct", a["cv_rmse_pct"], "RMS of DTM − level, % CI"),
                ("cv_max_pct", a["cv_max_pct"], "max |DTM − level|, % CI"),
                ("cv_frac_gt_3p5pct", a["cv_frac_gt_3p5pct"], "fraction of vertices with |DTM − level| > 3.5 % CI"),
                ("cdist_mean_m", a["cdist_mean_m"], "source vertex → nearest re-contoured vertex of its level, mean"),
                ("cdist_median_m", a["cdist_median_m"], "median"), ("cdist_p95_m", a["cdist_p95_m"], "95th percentile"),
                ("cdist_max_m", a["cdist_max_m"], "maximum"),
                ("cdist_rev_mean_m", a["cdist_rev_mean_m"], "re-contoured vertex → nearest source vertex, mean"),
                ("hausdorff_m", a["hausdorff_m"], "the larger maximum of the two directions"),
                ("levels_missing", a["levels_missing"], f"of {a['n_levels']} source levels, absent from the "
                                                        "re-contoured DTM"),
                ("levels_outside", a["levels_outside"], "source levels with no vertex on the DTM's grid of cell "
                                                        "centres (not counted as missing)")]),
        _img(figs, "replication"),
        "<h2>b. First and second differences</h2>",
        "<p>The paper: &ldquo;The display of a grid of first and second differences computed from the elevations is "
        "an effective test&rdquo;: false dams, false depressions and bumps show in them.</p>",
        _table([(k, v, "") for k, v in b.items()]),
        _img(figs, "first_differences"), _img(figs, "second_differences"),
        "<h2>c. Unnatural features</h2>",
        _table([("depressions", c["depressions"]["depressions"], "closed depressions deeper than 1 % CI (priority "
                                                                  "flood; grid border and nodata drain)"),
                ("unexplained_depressions", c["depressions"]["unexplained_depressions"],
                 "of them, not inside a depression contour (a closed contour whose inside the DTM has lower)"),
                ("depression_contours", c["depressions"]["depression_contours"], "closed contours found to enclose "
                                                                                  "lower ground"),
                ("flat_areas", c["flats"]["flat_areas"], "8-connected areas of Horn slope < 1e-4"),
                ("flat_fraction", c["flats"]["flat_fraction"], "flat cells / cells with a slope"),
                ("terraces", c["terraces"]["terraces"], "flat areas within 0.5 % CI of a source level"),
                ("terrace_cells", c["terraces"]["terrace_cells"], "")]),
        _items_table("Unexplained depressions (deepest first)",
                     [d for d in c["depressions"]["items"] if not d["explained"]], ("x", "y", "z", "depth", "cells")),
        _img(figs, "depressions"),
        _items_table("Terraces (largest first)", c["terraces"]["items"], ("x", "y", "level", "cells")),
        _img(figs, "flats")]
    if "truth" in r:
        t = r["truth"]
        parts += ["<h2>d. Errors against the truth</h2>",
                  "<p>On the cells valid in both; error = DTM − truth. The paper's strict specifications: the "
                  "fraction of cells beyond 3.5 % of the interval.</p>",
                  _table([(k, t.get(k), d) for k, d in (
                      ("n_cells", "cells compared"), ("coverage", "cells valid in both / valid in the truth"),
                      ("rmse_m", ""), ("rmse_pct", "% CI"), ("mae_m", ""), ("mae_pct", "% CI"),
                      ("p95_m", "95th percentile of |error|"), ("p95_pct", "% CI"), ("max_m", "max |error|"),
                      ("max_pct", "% CI"), ("bias_m", "mean error"), ("bias_pct", "% CI"),
                      ("frac_gt_3p5pct", "fraction of cells with |error| > 3.5 % CI"))]),
                  _img(figs, "error")]
    if "tin" in r:
        t = r["tin"]
        parts += ["<h2>e. TIN</h2>",
                  "<p>The paper's two rules: no triangle crosses a contour (a false dam), none has its three "
                  "vertices on one contour (a flat triangle).</p>",
                  _table([("triangles", t["triangles"], ""), ("edges", t["edges"], ""),
                          ("triangles_on_one_contour", t["triangles_on_one_contour"], "three vertices on one line"),
                          ("edges_crossing_contours", t["edges_crossing_contours"], "edges that properly cross a "
                                                                                     "contour")]),
                  _img(figs, "tin")]
    parts.append(f"<p style='color:#777;font-size:80%'>contourdtm {html.escape(r['version'])}, "
                 f"{html.escape(r['created'])}</p></body></html>\n")
    return "\n".join(parts)


def _items_table(title, items, keys, limit=50):
    if not items:
        return ""
    head = "".join(f"<th>{k}</th>" for k in keys)
    rows = "\n".join("<tr>" + "".join(f"<td>{_fmt(it.get(k), 10 if k in ('x', 'y') else 4)}</td>" for k in keys)
                     + "</tr>" for it in items[:limit])
    more = f"<p>… and {len(items) - limit} more in qc.json</p>" if len(items) > limit else ""
    return f"<h3>{html.escape(title)}</h3><table><tr>{head}</tr>\n{rows}\n</table>{more}"


# --------------------------------------------------------------------------- the command

def default_report_dir(dtm):
    """``<dtm without extension>-qc`` beside the DTM."""
    p = os.path.abspath(os.fspath(dtm))
    return os.path.splitext(p)[0] + "-qc"


def run_qc(dtm, contours_path, *, field=None, layer=None, tin_path=None, truth_path=None, report_dir=None,
           interval=None, overwrite=False, thin_tolerance=None):
    """The qc command's work, callable from Python: returns (report dict, report directory).
    ``thin_tolerance``: the one the TIN was built with (default: build's, a fraction
    :data:`contourdtm.pipeline.THIN_CELLS` of the DTM's cell)."""
    import datetime

    import numpy as np

    from .. import __version__, io, qc
    from ..pipeline import THIN_CELLS, prepare_contours
    from ..contours import clip_contours, detect_interval
    from ..errors import InputError

    report_dir = os.fspath(report_dir) if report_dir is not None else default_report_dir(dtm)
    check_report_dir(report_dir, overwrite)
    values, spec = read_raster(dtm, "DTM")
    cs = io.read_contours(contours_path, field=field, layer=layer)
    if spec.crs is not None and cs.crs is not None and not io.same_crs(spec.crs, cs.crs):
        raise InputError(f"{dtm}: the DTM's CRS ({_crs_name(spec.crs)}) differs from the contours' "
                         f"({_crs_name(cs.crs)}); reproject one of them")
    src = "given (--interval)"
    if interval is None:
        interval = detect_interval(cs.levels)
        src = "detected (most common difference between adjacent levels)"
        if not np.isfinite(interval):
            raise InputError(f"{contours_path}: the contours have one level only; give --interval")
    if not interval > 0:
        raise InputError(f"--interval must be positive, not {interval:g}")
    truth = None
    if truth_path is not None:
        truth, tspec = read_raster(truth_path, "truth")
        if tspec.shape != spec.shape or not spec.transform.almost_equals(tspec.transform,
                                                                          precision=1e-6 * min(spec.resolution)):
            raise InputError(f"{truth_path}: the truth is on another grid ({tspec.shape[1]} x {tspec.shape[0]} cells, "
                             f"origin ({tspec.transform.c:g}, {tspec.transform.f:g}), cell {tspec.resolution[0]:g}) "
                             f"than the DTM ({spec.shape[1]} x {spec.shape[0]}, origin ({spec.transform.c:g}, "
                             f"{spec.transform.f:g}), cell {spec.resolution[0]:g}); resample it onto the DTM's grid")
        if tspec.crs is not None and spec.crs is not None and not io.same_crs(tspec.crs, spec.crs):
            raise InputError(f"{truth_path}: the truth's CRS ({_crs_name(tspec.crs)}) differs from the DTM's "
                             f"({_crs_name(spec.crs)})")
    tri = None
    if tin_path is not None:
        tri, tcrs = io.read_tin(tin_path)
        ref = cs.crs if cs.crs is not None else spec.crs
        if tcrs is not None and ref is not None and not io.same_crs(tcrs, ref):
            raise InputError(f"{tin_path}: the TIN's CRS ({_crs_name(tcrs)}) differs from the contours' "
                             f"({_crs_name(ref)})")

    t0 = time.perf_counter()
    timings = {}

    def lap(name):
        nonlocal t0
        t = time.perf_counter()
        timings[name] = round(t - t0, 3)
        log.info("qc: %s in %.2f s", name, t - t0)
        t0 = t

    rep = qc.contour_replication(values, spec, cs, interval)
    lap("replication")
    dif = qc.differences(values, spec)
    lap("differences")
    dep = qc.unexplained_depressions(values, spec, cs, interval)
    lap("depressions")
    fl = qc.flats(values, spec, slope=dif.slope)
    te = qc.terraces(values, spec, cs.levels, interval, flat=fl)
    lap("flats and terraces")
    tru = qc.truth_errors(values, truth, interval) if truth is not None else None
    tinc = None
    if tri is not None:
        x0, y0, x1, y1 = cs.bounds()
        X0, Y0, X1, Y1 = spec.bounds
        if x1 < X0 or x0 > X1 or y1 < Y0 or y0 > Y1:
            raise InputError(f"{contours_path}: no contour reaches into the DTM's extent")
        # the TIN's rules hold for the contours as build prepared them (repaired, thinned): the same
        # preparation, with build's defaults from the DTM's cell; a map build would refuse is checked as given
        res = min(spec.resolution)
        thin = THIN_CELLS * res if thin_tolerance is None else thin_tolerance
        try:
            prepared = prepare_contours(cs, spec.bounds, snap_tolerance=res, repair_tolerance=res,
                                        thin_tolerance=thin, interval=interval)
        except InputError:
            prepared = cs
        tinc = qc.tin_checks(tri, clip_contours(prepared, spec.bounds))
        lap("tin checks")

    dx, dy = spec.resolution
    report = dict(
        version=__version__, created=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        inputs=dict(dtm=os.path.abspath(os.fspath(dtm)), contours=os.path.abspath(os.fspath(contours_path)),
                    field=field, layer=layer, truth=os.path.abspath(truth_path) if truth_path else None,
                    tin=os.path.abspath(tin_path) if tin_path else None, rows=int(spec.shape[0]),
                    cols=int(spec.shape[1]), dx=float(dx), dy=float(dy), bounds=list(map(float, spec.bounds)),
                    crs=_crs_name(spec.crs) if spec.crs is not None else None,
                    valid_cells=int(np.isfinite(values).sum()), interval=float(interval), interval_source=src,
                    n_lines=int(cs.n_lines), n_vertices=int(cs.n_vertices),
                    levels=[float(v) for v in np.unique(cs.levels)]),
        replication=rep.summary(),
        differences=dif.summary(),
        unnatural_features=dict(depressions=dep.summary(), flats=fl.summary(), terraces=te.summary()),
    )
    if tru is not None:
        report["truth"] = tru.summary()
    if tinc is not None:
        report["tin"] = tinc.summary()
    with atomic_dir(report_dir, overwrite) as tmp:
        figs = draw_figures(tmp, values, spec, cs, interval, rep, dif, dep, fl, te, tru, tinc)
        lap("figures")
        report["figures"] = {k: dict(file=f, caption=c) for k, (f, c) in figs.items()}
        report["timings_s"] = timings
        with open(os.path.join(tmp, "qc.json"), "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=1, allow_nan=False)
        with open(os.path.join(tmp, "index.html"), "w", encoding="utf-8") as fh:
            fh.write(render_html(report, figs))
    log.info("wrote %s", report_dir)
    return report, report_dir


def summary_lines(report, report_dir):
    """The few lines printed to stdout."""
    def f(v, fmt="{:.3g}"):
        return "–" if v is None else fmt.format(v)
    a = report["replication"]
    u = report["unnatural_features"]
    out = [f"replication: {a['cv_n']} vertices, max {f(a['cv_max_pct'])} % CI, "
           f"{f(a['cv_frac_gt_3p5pct'] * 100 if a['cv_frac_gt_3p5pct'] is not None else None)} % beyond 3.5 % CI; "
           f"re-contoured: mean {f(a['cdist_mean_m'])} m, max {f(a['cdist_max_m'])} m, "
           f"Hausdorff {f(a['hausdorff_m'])} m, {a['levels_missing']} of {a['n_levels'] - a['levels_outside']} "
           f"levels missing",
           f"depressions: {u['depressions']['depressions']} ({u['depressions']['unexplained_depressions']} "
           f"unexplained); flat areas: {u['flats']['flat_areas']} "
           f"({f(100 * u['flats']['flat_fraction'] if u['flats']['flat_fraction'] is not None else None)} % of "
           f"cells); terraces: {u['terraces']['terraces']}"]
    if "truth" in report:
        t = report["truth"]
        if t.get("rmse_m") is not None:
            out.append(f"truth: RMSE {f(t['rmse_m'])} m ({f(t['rmse_pct'])} % CI), MAE {f(t['mae_m'])} m, "
                       f"P95 {f(t['p95_m'])} m, max {f(t['max_m'])} m, bias {f(t['bias_m'])} m; "
                       f"{f(100 * t['frac_gt_3p5pct'])} % of cells beyond 3.5 % CI")
        else:
            out.append("truth: no cell valid in both")
    if "tin" in report:
        t = report["tin"]
        out.append(f"tin: {t['triangles']} triangles, {t['triangles_on_one_contour']} with three vertices on one "
                   f"contour, {t['edges_crossing_contours']} edges crossing a contour")
    out.append(f"report: {os.path.join(report_dir, 'index.html')}")
    return out


@click.command()
@click.argument("dtm", type=click.Path(dir_okay=False))
@click.argument("contours", type=click.Path(dir_okay=False))
@field_opt
@layer_opt
@click.option("--tin", "tin_path", type=click.Path(dir_okay=False), default=None,
              help="Also check this TIN (GeoPackage of triangles, as build --tin writes).")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False), default=None,
              help="Reference DTM on the same grid: error statistics and an error map.")
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None,
              help="Report directory to write (default: <DTM without extension>-qc beside the DTM).")
@click.option("--thin-tolerance", type=float, default=None, metavar="D",
              help="The --thin-tolerance the TIN was built with (default: build's, a hundredth of the DTM's cell): "
              "its contour edges lie within it of the input lines.")
@interval_opt
@overwrite_opt
@verbosity
@handle_errors
def qc(dtm, contours, field, layer, tin_path, truth_path, report_dir, thin_tolerance, interval, overwrite, verbose,
       quiet):
    """Quality control of DTM against its source CONTOURS (Christensen's QC):
    replication of the contours, grids of first and second differences,
    unnatural features (depressions, flats, terraces); with --truth the
    errors, with --tin the triangulation's rules.

    Writes DIR/index.html, DIR/qc.json and PNG figures (DIR: --report) and
    prints a summary. Exit status 0, 2 for unusable input (no report left).
    """
    setup_logging(verbose, quiet)
    report, rdir = run_qc(dtm, contours, field=field, layer=layer, tin_path=tin_path, truth_path=truth_path,
                          report_dir=report_dir, interval=interval, overwrite=overwrite,
                          thin_tolerance=thin_tolerance)
    for line in summary_lines(report, rdir):
        click.echo(line)
