"""Quality control of a DTM made from contours.

The paper's section on the quality of DTMs (the introduction to "Fitting a
Triangulation to Contour Lines") names what to look at:

* "the replication of source contours from the DTM should be a concern":
  :func:`contour_replication` samples the DTM at the source contour vertices
  and re-contours it at the source levels;
* "The display of a grid of first and second differences computed from the
  elevations is an effective test. The differences tend to highlight areas
  where the undulations ... have propagated in linear or areal patterns,
  commonly known as 'unnatural' features. Examples are false dams, false
  depressions and bumps": :func:`differences`;
* the unnatural features themselves, counted and located:
  :func:`depressions` / :func:`unexplained_depressions` (false depressions),
  :func:`flats` and :func:`terraces` (the flat bands and "truncated tops" of
  triangulations with triangles on one contour);
* a strict specification ("Under strict specifications such occurrences must
  be avoided"): :func:`truth_errors`, against a reference DTM, with the
  fraction of cells beyond 3.5 % of the interval;
* the two rules of the method (section "The Triangulation of a Polygon and
  its Medial Axis"): no triangle crosses a contour (a false dam, Fig. 1) and
  none has its three vertices on one contour (a flat triangle):
  :func:`tin_checks`.

Every function is pure (arrays in, a frozen dataclass of arrays out) and
its ``summary()`` gives the numbers as a JSON-ready dict. The definitions
are those of the shared evaluation harness (``eval/metrics.py``), so the
numbers can be compared with it: the same bilinear sampling, the same
re-contouring offsets, the same priority flood, the same flat threshold, the
same key names where the harness has one.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy import ndimage

from ._sorting import group
from .contours import ContourSet
from .gridspec import GridSpec
from .raster.drainage import fill, outlets

__all__ = ["FLAT_SLOPE", "STRICT", "sample_bilinear", "contour_replication", "Replication", "differences",
           "Differences", "fill_depressions", "depressions", "unexplained_depressions", "Depressions", "flats",
           "Flats", "terraces", "Terraces", "truth_errors", "TruthErrors", "tin_checks", "TinChecks"]

#: Horn 3 x 3 slope (m/m) below which a cell is flat (the harness's threshold).
FLAT_SLOPE = 1e-4
#: The strict specification: an error beyond this fraction of the interval fails.
STRICT = 0.035
#: Re-contouring levels are L - d and L + d with d = this fraction of the interval.
RECONTOUR_OFFSET = 1e-3
#: Depressions shallower than this fraction of the interval are ignored.
MIN_DEPTH = 0.01
#: Terraces: flat cells within this fraction of the interval of a source level.
TERRACE_TOLERANCE = 0.005

_EIGHT = np.ones((3, 3), dtype=bool)


def _f(v):
    """A JSON number (None for NaN / missing)."""
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else None


def _cell_xy(spec: GridSpec, rows, cols):
    """Map coordinates of the centres of cells (rows, cols)."""
    t = spec.transform
    cols = np.asarray(cols, dtype=np.float64)
    rows = np.asarray(rows, dtype=np.float64)
    return t.c + t.a * (cols + 0.5), t.f + t.e * (rows + 0.5)


# --------------------------------------------------------------------------- replication

def sample_bilinear(values, spec: GridSpec, x, y):
    """Bilinear interpolation of cell-centre values at map points.

    The harness's ``bilinear``: no extrapolation, so points in the outer half
    cell (outside the grid of cell centres) are NaN, and so is a point whose
    four supporting cells include a NaN.

    Parameters
    ----------
    values : ndarray (rows, cols)
    spec : GridSpec
    x, y : ndarray
        Map coordinates.

    Returns
    -------
    ndarray of the shape of ``x``.
    """
    values = np.asarray(values, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    rows, cols = values.shape
    out = np.full(x.shape, np.nan)
    if rows < 2 or cols < 2:
        return out
    t = spec.transform
    col = (x - t.c) / t.a - 0.5
    row = (y - t.f) / t.e - 0.5
    ok = (col >= 0) & (row >= 0) & (col <= cols - 1) & (row <= rows - 1)
    c0 = np.clip(np.floor(col[ok]).astype(np.int64), 0, cols - 2)
    r0 = np.clip(np.floor(row[ok]).astype(np.int64), 0, rows - 2)
    fc, fr = col[ok] - c0, row[ok] - r0
    out[ok] = (values[r0, c0] * (1 - fc) * (1 - fr) + values[r0, c0 + 1] * fc * (1 - fr)
               + values[r0 + 1, c0] * (1 - fc) * fr + values[r0 + 1, c0 + 1] * fc * fr)
    return out


def recontour(values, spec: GridSpec, levels, interval, offset=RECONTOUR_OFFSET):
    """Contour the DTM at ``L - d`` and ``L + d`` for each level ``L``
    (``d = offset * interval``), on the grid of cell centres (contourpy,
    linear along the grid edges, quads touching a NaN cell skipped).

    The offset is the harness's: a plateau lying exactly at a level (a TIN
    hilltop) still yields its outline.

    Returns
    -------
    list of (L, ndarray (k, 2)) in map coordinates, one per line.
    """
    import contourpy

    xs, ys = spec.centres()
    z = np.ma.masked_invalid(np.asarray(values, dtype=np.float64))
    out = []
    if min(z.shape) < 2 or z.mask.all():
        return out
    gen = contourpy.contour_generator(xs, ys, z, corner_mask=False, line_type="Separate")
    d = offset * float(interval)
    for lev in np.unique(np.asarray(levels, dtype=np.float64)):
        for s in (-d, d):
            for line in gen.lines(lev + s):
                if len(line) >= 2:
                    out.append((float(lev), np.asarray(line, dtype=np.float64)))
    return out


@dataclass(frozen=True)
class Replication:
    """How well the DTM replicates its source contours.

    Attributes
    ----------
    xy : ndarray (N, 2)
        Source contour vertices, map coordinates.
    level : ndarray (N,)
        Their levels.
    value : ndarray (N,)
        The DTM there (bilinear; NaN in the outer half cell or next to nodata).
    distance : ndarray (N,)
        Distance to the nearest vertex of the re-contoured DTM of the same
        level (NaN where ``value`` is NaN or the level is missing).
    lines : list of (level, ndarray (k, 2))
        The re-contoured DTM.
    interval : float
    stats : dict
        The numbers (see :func:`contour_replication`).
    """

    xy: np.ndarray
    level: np.ndarray
    value: np.ndarray
    distance: np.ndarray
    lines: list
    interval: float
    stats: dict

    @property
    def error(self):
        """DTM minus level at each vertex (NaN where not sampled)."""
        return self.value - self.level

    def summary(self) -> dict:
        return dict(self.stats)


def contour_replication(values, spec: GridSpec, contours: ContourSet, interval) -> Replication:
    """The replication of the source contours (the paper: "the replication of
    source contours from the DTM should be a concern").

    Two measures, defined as in the evaluation harness:

    1. *Vertex check.* The DTM is interpolated bilinearly between cell centres
       at every source contour vertex (:func:`sample_bilinear`; vertices in
       the outer half cell, outside the grid of cell centres, or next to a
       nodata cell are skipped). ``error = DTM - level``. Reported: ``cv_n``
       (vertices sampled), ``cv_skipped``, ``cv_bias_pct``, ``cv_mae_pct``,
       ``cv_rmse_pct``, ``cv_max_pct`` (max ``|error|``) as % of the interval,
       and ``cv_frac_gt_3p5pct``: the fraction of vertices with
       ``|error| > 3.5 %`` of the interval (the strict specification).
    2. *Re-contouring.* The DTM is contoured at ``L +- 0.001 * interval`` for
       every source level ``L`` (:func:`recontour`); the lines are
       segmentized to a quarter of the cell size. For each sampled source
       vertex, the distance to the nearest re-contoured vertex of its level:
       ``cdist_mean_m``, ``cdist_median_m``, ``cdist_p95_m``, ``cdist_max_m``;
       the reverse (re-contoured vertices to the nearest source vertex of the
       level, all of them): ``cdist_rev_mean_m``; ``hausdorff_m`` is the
       larger of the two maxima (Hausdorff-like, over the levels present in
       both). ``levels_missing``: source levels the re-contoured DTM lacks,
       among those with a sampled vertex (``levels_outside``: the levels
       with none, whose contours lie outside the DTM's grid of cell centres).
       Being distances to vertices, not to lines, they have a floor of about
       an eighth of a cell even for an exact DTM.

    Parameters
    ----------
    values : ndarray (rows, cols)
        The DTM, NaN for nodata.
    spec : GridSpec
    contours : ContourSet
        The source contours (vertices as stored: a ring's first vertex once).
    interval : float
        The contour interval.

    Returns
    -------
    Replication
    """
    from scipy.spatial import cKDTree

    ci = float(interval)
    xy = contours.coords + contours.origin
    lev = contours.levels[contours.line_of_vertex()]
    val = sample_bilinear(values, spec, xy[:, 0], xy[:, 1])
    use = np.isfinite(val)
    err = val[use] - lev[use]
    ae = np.abs(err)
    st = dict(cv_n=int(use.sum()), cv_skipped=int((~use).sum()),
              cv_bias_pct=_f(100 * err.mean() / ci) if ae.size else None,
              cv_mae_pct=_f(100 * ae.mean() / ci) if ae.size else None,
              cv_rmse_pct=_f(100 * np.sqrt(np.mean(err ** 2)) / ci) if ae.size else None,
              cv_max_pct=_f(100 * ae.max() / ci) if ae.size else None,
              cv_frac_gt_3p5pct=_f((ae > STRICT * ci).mean()) if ae.size else None)
    src_levels = np.unique(lev)
    lines = recontour(values, spec, src_levels, ci)
    dist = np.full(len(lev), np.nan)
    rev = []
    missing = 0
    if lines:
        seg = min(spec.resolution) / 4
        k = np.repeat(np.arange(len(lines)), [len(ln) for _, ln in lines])
        geoms = shapely.segmentize(shapely.linestrings(np.concatenate([ln for _, ln in lines]), indices=k), seg)
        pxy, idx = shapely.get_coordinates(geoms, return_index=True)
        plev = np.array([lv for lv, _ in lines])[idx]
    else:
        pxy, plev = np.zeros((0, 2)), np.zeros(0)
    sampled = np.isin(src_levels, lev[use])
    # each level's source vertices and re-contoured vertices, grouped by level (a stable counting sort:
    # the same points, in the same order, as a mask per level gives them; both take their levels from
    # src_levels)
    nl = len(src_levels)
    src, s_at = group(np.searchsorted(src_levels, lev), nl)
    rec, r_at = group(np.searchsorted(src_levels, plev), nl)
    for k, inside in enumerate(sampled):
        p = rec[r_at[k]:r_at[k + 1]]
        if not len(p):
            missing += int(inside)
            continue
        a = src[s_at[k]:s_at[k + 1]]
        s = a[use[a]]
        # only the distances are used, which do not depend on the tree's shape: sliding-midpoint trees
        # without shrunk nodes build faster (at 1e6 vertices, 28 M re-contoured points: these queries
        # 18.8-19.6 -> 16.5-18.1 s, alternating, three rounds)
        if len(s):
            dist[s] = cKDTree(pxy[p], balanced_tree=False, compact_nodes=False).query(xy[s], workers=-1)[0]
        rev.append(cKDTree(xy[a], balanced_tree=False, compact_nodes=False).query(pxy[p], workers=-1)[0])
    d = dist[np.isfinite(dist)]
    rv = np.concatenate(rev) if rev else np.zeros(0)
    st.update(cdist_mean_m=_f(d.mean()) if d.size else None,
              cdist_median_m=_f(np.median(d)) if d.size else None,
              cdist_p95_m=_f(np.percentile(d, 95)) if d.size else None,
              cdist_max_m=_f(d.max()) if d.size else None,
              cdist_rev_mean_m=_f(rv.mean()) if rv.size else None,
              hausdorff_m=_f(max(d.max() if d.size else 0.0, rv.max() if rv.size else 0.0)),
              levels_missing=int(missing), levels_outside=int((~sampled).sum()), n_levels=int(len(src_levels)),
              n_vertices=int(len(lev)))
    return Replication(xy=xy, level=lev, value=val, distance=dist, lines=lines, interval=ci, stats=st)


# --------------------------------------------------------------------------- differences

@dataclass(frozen=True)
class Differences:
    """First and second differences of a grid (per map unit; NaN where the
    stencil leaves the grid or meets nodata).

    Attributes
    ----------
    dzdx, dzdy : ndarray
        Horn's 3 x 3 gradient, x east, y north (map axes).
    slope : ndarray
        Its magnitude (m/m).
    d2x, d2y : ndarray
        Second differences along the rows and columns,
        ``(z[j+1] - 2 z[j] + z[j-1]) / h**2``.
    laplacian : ndarray
        ``d2x + d2y``: positive in hollows (false depressions, troughs),
        negative on crests (false dams, bumps).
    """

    dzdx: np.ndarray
    dzdy: np.ndarray
    slope: np.ndarray
    d2x: np.ndarray
    d2y: np.ndarray
    laplacian: np.ndarray

    def summary(self) -> dict:
        def pct(a, q):
            a = a[np.isfinite(a)]
            return _f(np.percentile(a, q)) if a.size else None
        lap = np.abs(self.laplacian)
        return dict(slope_median=pct(self.slope, 50), slope_p99=pct(self.slope, 99), slope_max=pct(self.slope, 100),
                    laplacian_abs_median=pct(lap, 50), laplacian_abs_p99=pct(lap, 99),
                    laplacian_abs_max=pct(lap, 100))


def differences(values, spec: GridSpec) -> Differences:
    """Grids of first and second differences (the paper's visual test: "The
    display of a grid of first and second differences computed from the
    elevations is an effective test", where false dams, false depressions
    and bumps show).

    First differences: Horn's (1981) 3 x 3 gradient, the harness's
    ``horn_gradient``, turned to map axes (``dzdy`` northward for a north-up
    grid), and its magnitude, the slope. Second differences: the central
    second difference along each axis and their sum, the discrete
    (5-point) Laplacian.

    Parameters
    ----------
    values : ndarray (rows, cols)
    spec : GridSpec

    Returns
    -------
    Differences
    """
    z = np.asarray(values, dtype=np.float64)
    t = spec.transform
    p = np.pad(z, 1, constant_values=np.nan)
    a, b, c = p[:-2, :-2], p[:-2, 1:-1], p[:-2, 2:]
    d, m, f = p[1:-1, :-2], p[1:-1, 1:-1], p[1:-1, 2:]
    g, h, i = p[2:, :-2], p[2:, 1:-1], p[2:, 2:]
    dzdx = ((c + 2 * f + i) - (a + 2 * d + g)) / (8 * t.a)
    dzdy = ((g + 2 * h + i) - (a + 2 * b + c)) / (8 * t.e)  # row step is t.e in y (negative north-up)
    slope = np.hypot(dzdx, dzdy)
    d2x = (f - 2 * m + d) / (t.a * t.a)
    d2y = (h - 2 * m + b) / (t.e * t.e)
    return Differences(dzdx=dzdx, dzdy=dzdy, slope=slope, d2x=d2x, d2y=d2y, laplacian=d2x + d2y)


# --------------------------------------------------------------------------- depressions

def fill_depressions(values):
    """Fill closed depressions: the priority flood, 8-connected, with the
    grid border and the NaN cells as outlets (the harness's
    ``fill_depressions``, which computes it as a grayscale reconstruction by
    erosion, Soille's; the same surface, value for value: each filled value
    is one of the grid's).

    Computed by the drainage's kernel (:func:`contourdtm.raster.drainage.enforce_drainage`
    uses it): the cells that drain without rising are found by climbing from
    the outlets, the rest by a priority flood. On ``benchmarks/speed.py``'s
    1e6-vertex grid (16 M cells, 19 % of them in depressions: the terrain's
    pits) it takes 4.4 s, scikit-image's reconstruction 11 s.

    Returns
    -------
    ndarray: the filled surface, NaN kept.
    """
    z = np.ascontiguousarray(values, dtype=np.float64)
    valid = np.isfinite(z)
    if not valid.any():
        return z.copy()
    # outlets: the border, and the cells next to nodata (they drain into it at their own level)
    return fill(z, outlets(valid, np.zeros(z.shape, np.bool_)))


def depressions(values, min_depth):
    """Closed depressions (the paper's "false depressions" when the contours
    do not show them).

    A depression is an 8-connected region that the priority flood
    (:func:`fill_depressions`) raises, whose largest fill depth exceeds
    ``min_depth`` (the harness's ``depression_mask``).

    Parameters
    ----------
    values : ndarray (rows, cols)
    min_depth : float
        In the units of the values (the harness uses 1 % of the interval).

    Returns
    -------
    (labels, n): ndarray of int (0 outside, 1..n), and the number of depressions.
    """
    z = np.asarray(values, dtype=np.float64)
    return _deep_regions(np.where(np.isfinite(z), fill_depressions(z) - z, 0.0), min_depth)


def _deep_regions(depth, min_depth):
    """:func:`depressions` of a grid's fill depth."""
    lab, n = ndimage.label(depth > 1e-9, structure=_EIGHT)
    if n == 0:
        return lab, 0
    keep = np.concatenate([[False], _label_max(depth, lab, n) > min_depth])
    lab, n = ndimage.label(keep[lab], structure=_EIGHT)
    return lab, int(n)


def _label_max(values, labels, n):
    """The largest of ``values`` in each label 1..n of ``labels`` (each label present): what
    ``scipy.ndimage.maximum(values, labels, index=1..n)`` gives, in one pass instead of its sort (at
    1e6 contour vertices, 16 M cells and 5542 labels: 2.09 -> 0.08 s)."""
    out = np.full(n + 1, -np.inf)
    np.maximum.at(out, labels.ravel(), np.asarray(values, dtype=np.float64).ravel())
    return out[1:]


@dataclass(frozen=True)
class Depressions:
    """Closed depressions and whether the contours explain them.

    Attributes
    ----------
    labels : ndarray (rows, cols) of int
        0 outside depressions, ``k + 1`` in depression ``k``.
    depth : ndarray (rows, cols)
        Fill depth (filled minus DTM), 0 outside.
    max_depth : ndarray (n,)
    cells : ndarray (n,) of int
    pit_xy : ndarray (n, 2)
        Centre of the lowest cell of each depression.
    pit_z : ndarray (n,)
    explained : ndarray (n,) of bool
        The pit lies inside a depression contour.
    explained_by : ndarray (n,) of int
        Feature id of the innermost depression contour around the pit (-1).
    depression_contours : ndarray of int
        Line indices (into the ContourSet) of the closed contours found to be
        depression contours.
    """

    labels: np.ndarray
    depth: np.ndarray
    max_depth: np.ndarray
    cells: np.ndarray
    pit_xy: np.ndarray
    pit_z: np.ndarray
    explained: np.ndarray
    explained_by: np.ndarray
    depression_contours: np.ndarray
    min_depth: float = 0.0

    @property
    def n(self) -> int:
        return int(len(self.max_depth))

    @property
    def n_unexplained(self) -> int:
        return int((~self.explained).sum())

    def summary(self, limit=1000) -> dict:
        items = [dict(x=_f(self.pit_xy[k, 0]), y=_f(self.pit_xy[k, 1]), z=_f(self.pit_z[k]),
                      depth=_f(self.max_depth[k]), cells=int(self.cells[k]), explained=bool(self.explained[k]),
                      contour_fid=int(self.explained_by[k]) if self.explained_by[k] >= 0 else None)
                 for k in np.argsort(-self.max_depth, kind="stable")[:limit]]
        return dict(depressions=self.n, unexplained_depressions=self.n_unexplained,
                    explained_depressions=self.n - self.n_unexplained,
                    depression_cells=int(self.cells.sum()), min_depth=_f(self.min_depth),
                    depression_contours=int(len(self.depression_contours)), items=items,
                    items_truncated=self.n > limit)


def _ring_area(xy, offsets):
    """Signed area of each ring (shoelace), rings not repeating their first vertex."""
    n = np.diff(offsets)
    nxt = np.arange(len(xy)) + 1
    last = offsets[1:] - 1
    nxt[last] = offsets[:-1]
    cr = xy[:, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[:, 1]
    line = np.repeat(np.arange(len(n)), n)
    return 0.5 * np.bincount(line, weights=cr, minlength=len(n)), nxt


def depression_contours(values, spec: GridSpec, contours: ContourSet):
    """The closed contours whose inside is lower than their level.

    Assumption (the contours carry no "depression" tick marks): a closed
    contour is a depression contour when the DTM *just inside it* is below
    its level. The DTM is sampled bilinearly at the midpoint of every
    segment moved one cell width (the smaller cell side) towards the inside,
    keeping the points that lie inside the ring; the ring is a depression
    contour when most of the valid samples are below the level. A ring too
    small for such points is decided by the DTM at a point inside it
    (shapely's ``point_on_surface``; the nearest cell when the bilinear
    sample is undefined there). Open lines (which end at the frame) enclose
    nothing and are never depression contours.

    Returns
    -------
    (line indices, polygons): the depression contours and their rings as
    polygons in map coordinates.
    """
    closed = np.flatnonzero(contours.closed & (np.diff(contours.offsets) >= 3))
    if not len(closed):
        return np.zeros(0, np.int64), np.zeros(0, dtype=object)
    xy_all = contours.coords + contours.origin
    # the closed rings only, as their own flat arrays
    n = np.diff(contours.offsets)[closed]
    offs = np.concatenate([[0], np.cumsum(n)])
    idx = np.flatnonzero(np.repeat(np.isin(np.arange(contours.n_lines), closed), np.diff(contours.offsets)))
    xy = xy_all[idx]
    area, nxt = _ring_area(xy, offs)
    ring_of = np.repeat(np.arange(len(closed)), n)
    polys = shapely.polygons(shapely.linearrings(xy, indices=ring_of))
    d = xy[nxt] - xy
    ln = np.hypot(d[:, 0], d[:, 1])
    ln[ln == 0] = 1.0
    left = np.column_stack([-d[:, 1], d[:, 0]]) / ln[:, None]
    inward = np.where((area[ring_of] > 0)[:, None], left, -left)
    q = 0.5 * (xy + xy[nxt]) + min(spec.resolution) * inward
    inside = shapely.contains_xy(polys[ring_of], q[:, 0], q[:, 1])
    s = sample_bilinear(values, spec, q[:, 0], q[:, 1])
    lev = contours.levels[closed][ring_of]
    ok = inside & np.isfinite(s)
    below = np.bincount(ring_of[ok], weights=(s[ok] < lev[ok]).astype(np.float64), minlength=len(closed))
    nok = np.bincount(ring_of[ok], minlength=len(closed))
    is_dep = np.zeros(len(closed), bool)
    has = nok > 0
    is_dep[has] = below[has] > 0.5 * nok[has]
    for k in np.flatnonzero(~has):  # rings smaller than a cell: rare
        pt = shapely.point_on_surface(polys[k])
        v = sample_bilinear(values, spec, np.array([pt.x]), np.array([pt.y]))[0]
        if not np.isfinite(v):
            t = spec.transform
            c = int(np.floor((pt.x - t.c) / t.a))
            r = int(np.floor((pt.y - t.f) / t.e))
            if 0 <= r < values.shape[0] and 0 <= c < values.shape[1]:
                v = values[r, c]
        is_dep[k] = bool(np.isfinite(v) and v < contours.levels[closed[k]])
    return closed[is_dep], polys[is_dep]


def unexplained_depressions(values, spec: GridSpec, contours: ContourSet, interval,
                            min_depth=MIN_DEPTH) -> Depressions:
    """Closed depressions that no depression contour explains (the paper's
    "false depressions").

    Depressions are those of :func:`depressions` deeper than
    ``min_depth * interval`` (1 %, the harness's threshold). A depression is
    *explained* when its pit (the centre of its lowest cell) lies inside a
    depression contour: a closed source contour whose inside is lower than
    its level, decided from the DTM itself (see :func:`depression_contours`
    for the assumption). Everything else is unexplained: pits the contours
    do not show, dips behind false dams, hollows in flat areas.

    Parameters
    ----------
    values : ndarray (rows, cols)
    spec : GridSpec
    contours : ContourSet
    interval : float
    min_depth : float
        Fraction of the interval.

    Returns
    -------
    Depressions
    """
    z = np.asarray(values, dtype=np.float64)
    ci = float(interval)
    depth = np.where(np.isfinite(z), fill_depressions(z) - z, 0.0)
    lab, n = _deep_regions(depth, min_depth * ci)
    idx = np.arange(1, n + 1)
    if n:
        maxd = _label_max(depth, lab, n)
        cells = np.bincount(lab.ravel(), minlength=n + 1)[1:]
        zz = np.where(np.isfinite(z), z, np.inf)
        pos = np.array(ndimage.minimum_position(zz, lab, index=idx), dtype=np.int64).reshape(-1, 2)
        px, py = _cell_xy(spec, pos[:, 0], pos[:, 1])
        pit_xy = np.column_stack([px, py])
        pit_z = z[pos[:, 0], pos[:, 1]]
    else:
        maxd, cells = np.zeros(0), np.zeros(0, np.int64)
        pit_xy, pit_z = np.zeros((0, 2)), np.zeros(0)
    dep_lines, polys = depression_contours(z, spec, contours)
    explained = np.zeros(n, bool)
    by = np.full(n, -1, np.int64)
    if n and len(dep_lines):
        tree = shapely.STRtree(polys)
        ip, ir = tree.query(shapely.points(pit_xy), predicate="within")
        if len(ip):
            # the innermost ring around each pit: the one of smallest area
            order = np.lexsort((shapely.area(polys[ir]), ip))
            ip, ir = ip[order], ir[order]
            first = np.unique(ip, return_index=True)[1]
            explained[ip] = True
            by[ip[first]] = contours.fids[dep_lines[ir[first]]]
    return Depressions(labels=lab, depth=depth, max_depth=maxd, cells=cells, pit_xy=pit_xy, pit_z=pit_z,
                       explained=explained, explained_by=by, depression_contours=dep_lines,
                       min_depth=min_depth * ci)


# --------------------------------------------------------------------------- flats and terraces

def _components(mask, spec, min_cells):
    lab, n = ndimage.label(mask, structure=_EIGHT)
    if n == 0:
        return lab, 0, np.zeros(0, np.int64), np.zeros((0, 2))
    cells = np.bincount(lab.ravel(), minlength=n + 1)[1:]
    keep = np.concatenate([[False], cells >= min_cells])
    lab, n = ndimage.label(keep[lab], structure=_EIGHT)
    cells = np.bincount(lab.ravel(), minlength=n + 1)[1:]
    if n:
        cen = np.array(ndimage.center_of_mass(np.ones(mask.shape), lab, np.arange(1, n + 1))).reshape(-1, 2)
        x, y = _cell_xy(spec, cen[:, 0], cen[:, 1])
        xy = np.column_stack([x, y])
    else:
        xy = np.zeros((0, 2))
    return lab, int(n), cells, xy


@dataclass(frozen=True)
class Flats:
    """Flat cells and their 8-connected areas.

    Attributes
    ----------
    mask : ndarray of bool
        Horn slope below the threshold.
    labels : ndarray of int
    cells : ndarray (n,)
    centroid_xy : ndarray (n, 2)
    fraction : float
        Flat cells / cells with a defined slope (the harness's ``flat_pred``).
    threshold : float
    """

    mask: np.ndarray
    labels: np.ndarray
    cells: np.ndarray
    centroid_xy: np.ndarray
    fraction: float
    threshold: float

    @property
    def n(self) -> int:
        return int(len(self.cells))

    def summary(self, limit=1000) -> dict:
        order = np.argsort(-self.cells, kind="stable")[:limit]
        return dict(flat_areas=self.n, flat_cells=int(self.mask.sum()), flat_fraction=_f(self.fraction),
                    slope_threshold=self.threshold,
                    items=[dict(x=_f(self.centroid_xy[k, 0]), y=_f(self.centroid_xy[k, 1]), cells=int(self.cells[k]))
                           for k in order], items_truncated=self.n > limit)


def flats(values, spec: GridSpec, threshold=FLAT_SLOPE, min_cells=1, slope=None) -> Flats:
    """Flat areas: cells whose Horn 3 x 3 slope is below ``threshold``
    (1e-4 m/m, the harness's), grouped 8-connected.

    Flat areas between contours of different levels are what the paper's
    triangulation forbids (a triangle with its three vertices on one contour
    is flat); in a DTM they show as the flat bands and "truncated tops" of
    the paper's section "Tops and Depressions". Cells whose 3 x 3 window
    leaves the grid or meets nodata have no slope and are never flat.

    Parameters
    ----------
    values : ndarray (rows, cols)
    spec : GridSpec
    threshold : float
        Slope, m/m.
    min_cells : int
        Smaller areas are not counted.
    slope : ndarray, optional
        The slope, if already computed (:func:`differences`).

    Returns
    -------
    Flats
    """
    s = differences(values, spec).slope if slope is None else slope
    ok = np.isfinite(s)
    mask = ok & (s < threshold)
    lab, n, cells, xy = _components(mask, spec, min_cells)
    frac = float(mask[ok].mean()) if ok.any() else float("nan")
    return Flats(mask=lab > 0 if min_cells > 1 else mask, labels=lab, cells=cells, centroid_xy=xy, fraction=frac,
                 threshold=float(threshold))


@dataclass(frozen=True)
class Terraces:
    """Flat areas at a source contour level.

    Attributes
    ----------
    labels : ndarray of int
    level : ndarray (n,)
        The source level of each terrace.
    cells : ndarray (n,)
    centroid_xy : ndarray (n, 2)
    tolerance : float
        In the units of the values.
    """

    labels: np.ndarray
    level: np.ndarray
    cells: np.ndarray
    centroid_xy: np.ndarray
    tolerance: float

    @property
    def n(self) -> int:
        return int(len(self.cells))

    @property
    def mask(self):
        return self.labels > 0

    def summary(self, limit=1000) -> dict:
        order = np.argsort(-self.cells, kind="stable")[:limit]
        return dict(terraces=self.n, terrace_cells=int(self.cells.sum()), tolerance=_f(self.tolerance),
                    items=[dict(x=_f(self.centroid_xy[k, 0]), y=_f(self.centroid_xy[k, 1]), level=_f(self.level[k]),
                                cells=int(self.cells[k])) for k in order], items_truncated=self.n > limit)


def terraces(values, spec: GridSpec, levels, interval, tolerance=TERRACE_TOLERANCE, min_cells=1,
             flat=None) -> Terraces:
    """Terraces: flat areas lying at a contour level.

    Definition: the flat cells of :func:`flats` (Horn slope < 1e-4) whose
    value is within ``tolerance * interval`` (0.5 %) of one of the source
    ``levels``, grouped 8-connected; each group is one terrace, given the
    level nearest its median value. These are the flat bands along contours
    of triangulations with triangles on one contour (the paper: "no triangle
    with its three vertices on one contour"), and the steps of grid
    interpolators that "stop" at the contours.

    Parameters
    ----------
    values : ndarray (rows, cols)
    spec : GridSpec
    levels : array_like
        Source contour levels.
    interval : float
    tolerance : float
        Fraction of the interval.
    min_cells : int
    flat : Flats, optional
        Already computed :func:`flats`.

    Returns
    -------
    Terraces
    """
    z = np.asarray(values, dtype=np.float64)
    fl = flats(z, spec) if flat is None else flat
    u = np.unique(np.asarray(levels, dtype=np.float64))
    tol = float(tolerance) * float(interval)
    near = np.zeros(z.shape, bool)
    if len(u):
        zz = np.where(np.isfinite(z), z, np.inf)
        k = np.clip(np.searchsorted(u, zz), 0, len(u) - 1)
        dmin = np.minimum(np.abs(zz - u[k]), np.abs(zz - u[np.maximum(k - 1, 0)]))
        near = dmin <= tol
    lab, n, cells, xy = _components(fl.mask & near, spec, min_cells)
    if n:
        med = np.asarray(ndimage.median(z, lab, np.arange(1, n + 1)), dtype=np.float64)
        level = u[np.abs(med[:, None] - u[None, :]).argmin(axis=1)]
    else:
        level = np.zeros(0)
    return Terraces(labels=lab, level=level, cells=cells, centroid_xy=xy, tolerance=tol)


# --------------------------------------------------------------------------- truth

@dataclass(frozen=True)
class TruthErrors:
    """The DTM against a reference DTM on the same grid.

    Attributes
    ----------
    error : ndarray (rows, cols)
        DTM minus truth, NaN where either is nodata.
    stats : dict
    """

    error: np.ndarray
    stats: dict

    def summary(self) -> dict:
        return dict(self.stats)


def truth_errors(values, truth, interval) -> TruthErrors:
    """Errors against a reference DTM (the paper's strict specifications),
    on the cells where both are valid, as the harness computes them:
    ``error = DTM - truth``; ``rmse_m``, ``mae_m``, ``p95_m`` (95th
    percentile of ``|error|``, linear interpolation), ``max_m`` (of
    ``|error|``), ``bias_m`` (mean error), each also as % of the interval
    (``*_pct``); ``frac_gt_3p5pct``: the fraction of cells with
    ``|error| > 3.5 %`` of the interval; ``coverage``: cells valid in both /
    cells valid in the truth; ``n_cells``.

    Parameters
    ----------
    values, truth : ndarray (rows, cols)
        Same shape, NaN for nodata.
    interval : float

    Returns
    -------
    TruthErrors
    """
    p = np.asarray(values, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    if p.shape != t.shape:
        raise ValueError(f"the DTM {p.shape} and the truth {t.shape} differ in shape")
    ci = float(interval)
    both = np.isfinite(p) & np.isfinite(t)
    err = np.where(both, p - t, np.nan)
    st = dict(coverage=_f(both.sum() / max(int(np.isfinite(t).sum()), 1)), n_cells=int(both.sum()))
    if both.any():
        e = err[both]
        ae = np.abs(e)
        st.update(rmse_m=_f(np.sqrt(np.mean(e ** 2))), mae_m=_f(ae.mean()), p95_m=_f(np.percentile(ae, 95)),
                  max_m=_f(ae.max()), bias_m=_f(e.mean()), frac_gt_3p5pct=_f((ae > STRICT * ci).mean()))
        for k in ("rmse", "mae", "p95", "max", "bias"):
            st[f"{k}_pct"] = _f(100.0 * st[f"{k}_m"] / ci)
    return TruthErrors(error=err, stats=st)


# --------------------------------------------------------------------------- TIN

@dataclass(frozen=True)
class TinChecks:
    """The paper's two rules, checked on a TIN.

    Attributes
    ----------
    n_triangles, n_edges : int
    on_one_contour : ndarray (m,) of bool
        Triangles whose three vertices lie on one contour line.
    crossing_edges : ndarray (k, 2, 2)
        The TIN edges (map xy of their ends) that properly cross a contour.
    crossing_xy : ndarray (k, 2)
        A crossing point of each.
    tolerance : float
    """

    n_triangles: int
    n_edges: int
    on_one_contour: np.ndarray
    crossing_edges: np.ndarray
    crossing_xy: np.ndarray
    tolerance: float
    triangle_xy: np.ndarray | None = field(repr=False, default=None)

    def summary(self, limit=1000) -> dict:
        flat = np.flatnonzero(self.on_one_contour)
        c = self.triangle_xy[flat].mean(axis=1) if self.triangle_xy is not None and len(flat) else np.zeros((0, 2))
        return dict(triangles=int(self.n_triangles), edges=int(self.n_edges),
                    triangles_on_one_contour=int(len(flat)), edges_crossing_contours=int(len(self.crossing_xy)),
                    tolerance=_f(self.tolerance),
                    triangles_on_one_contour_xy=[[_f(x), _f(y)] for x, y in c[:limit]],
                    crossings_xy=[[_f(x), _f(y)] for x, y in self.crossing_xy[:limit]],
                    items_truncated=bool(len(flat) > limit or len(self.crossing_xy) > limit))


def _side(o, d, r):
    """Signed distance of points r from the lines through o along d."""
    ln = np.hypot(d[:, 0], d[:, 1])
    cr = d[:, 0] * (r[:, 1] - o[:, 1]) - d[:, 1] * (r[:, 0] - o[:, 0])
    return cr / np.where(ln > 0, ln, 1.0)


def tin_checks(tin_triangles_xyz, contours: ContourSet, tol=None) -> TinChecks:
    """Check the two rules of the paper's triangulation (section "The
    Triangulation of a Polygon and its Medial Axis"): no triangle crosses a
    contour ("all the contour segments should be selected as triangle edges";
    a crossing is a false dam, Fig. 1), and no triangle has its three
    vertices on one contour (a flat triangle).

    * A vertex is *on* a contour line when it lies within ``tol`` of it (in
      the plane; densification points on a segment count, not only the
      input vertices) and, when the corners have z, carries the line's level
      (within 1e-6 of the largest |level|, at least 1e-9): an axis vertex that
      only touches a contour where the source line nearly meets itself (a
      spike, a neck) is not on it, and its triangle is not flat. A triangle is
      *on one contour* when one line has all three of its vertices.
    * An edge *crosses* a contour when it and a contour segment cross
      properly: each one's ends strictly (by more than ``tol``) on opposite
      sides of the other's line; or when it passes through a contour vertex
      (within ``tol``, away from its own ends) with the contour's previous
      and next vertices strictly on opposite sides of it. Touching at an end,
      or running along a contour, is not crossing.

    Vectorised: shapely STRtrees pair candidates, numpy decides.

    Parameters
    ----------
    tin_triangles_xyz : ndarray (m, 3, 2 or 3)
        Triangle corners in map coordinates (z, if given, is not used).
    contours : ContourSet
    tol : float, optional
        Distance tolerance (default: 1e-7 of the contours' diagonal, at least
        1e-9 of the largest coordinate).

    Returns
    -------
    TinChecks
    """
    tri = np.asarray(tin_triangles_xyz, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1] != 3 or tri.shape[2] < 2:
        raise ValueError("tin_triangles_xyz must be (m, 3, 2 or 3)")
    m = len(tri)
    cxy = contours.coords + contours.origin
    if tol is None:
        x0, y0, x1, y1 = contours.bounds()
        big = max(np.abs(cxy).max() if len(cxy) else 0.0, np.abs(tri[:, :, :2]).max() if m else 0.0)
        tol = max(1e-7 * np.hypot(x1 - x0, y1 - y0), 1e-9 * big)
    tol = float(tol)
    txy = tri[:, :, :2]
    if m == 0:
        return TinChecks(0, 0, np.zeros(0, bool), np.zeros((0, 2, 2)), np.zeros((0, 2)), tol, txy)
    # unique vertices and edges
    vxy, first, inv = np.unique(txy.reshape(-1, 2), axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(m, 3)
    e = np.sort(np.vstack([inv[:, [0, 1]], inv[:, [1, 2]], inv[:, [2, 0]]]), axis=1)
    e = np.unique(e, axis=0)

    # (1) triangles with three vertices on one contour line (vertex-segment pairs: short segments make
    # a tight tree, where whole lines would pair every vertex in a line's bounding box)
    seg = contours.segments()
    a, b = cxy[seg[:, 0]], cxy[seg[:, 1]]
    seg_line = contours.line_of_vertex()[seg[:, 0]]
    stree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1))) if len(seg) else None
    if stree is not None:
        pv, ps = stree.query(shapely.points(vxy), predicate="dwithin", distance=tol)
        pv, pl = np.unique(np.column_stack([pv, seg_line[ps]]), axis=0).T.reshape(2, -1)
    else:
        pv, pl = np.zeros(0, np.int64), np.zeros(0, np.int64)
    if tri.shape[2] >= 3 and len(pv):
        vz = tri[:, :, 2].ravel()[first]
        lev = contours.levels
        ztol = max(1e-6 * float(np.abs(lev).max()), 1e-9)
        same = np.abs(vz[pv] - lev[pl]) <= ztol
        pv, pl = pv[same], pl[same]
    order = np.argsort(pv, kind="stable")
    pv, pl = pv[order], pl[order]
    cnt = np.bincount(pv, minlength=len(vxy))
    start = np.concatenate([[0], np.cumsum(cnt)])[:-1]
    corner_v = inv.ravel()  # (3m,): vertex of corner k of triangle k // 3
    rep = cnt[corner_v]
    corner = np.repeat(np.arange(3 * m), rep)
    k = np.arange(rep.sum()) - np.repeat(np.cumsum(rep) - rep, rep)
    line = pl[start[corner_v[corner]] + k]
    t_of = corner // 3
    # one (triangle, corner, line) each; a triangle is on a line when its 3 corners are
    key = np.unique(np.column_stack([t_of, corner % 3, line]), axis=0)
    tl, n3 = np.unique(key[:, [0, 2]], axis=0, return_counts=True)
    on_one = np.zeros(m, bool)
    on_one[tl[n3 == 3, 0]] = True

    # (2) edges crossing contours
    p, q = vxy[e[:, 0]], vxy[e[:, 1]]
    crossing = np.zeros(len(e), bool)
    where = np.full((len(e), 2), np.nan)
    if len(seg):
        ie, isg = stree.query(shapely.linestrings(np.stack([p, q], axis=1)), predicate="intersects")
        if len(ie):
            P, Q, A, B = p[ie], q[ie], a[isg], b[isg]
            sp, sq = _side(A, B - A, P), _side(A, B - A, Q)
            sa, sb = _side(P, Q - P, A), _side(P, Q - P, B)
            prop = ((((sp > tol) & (sq < -tol)) | ((sp < -tol) & (sq > tol))) &
                    (((sa > tol) & (sb < -tol)) | ((sa < -tol) & (sb > tol))))
            ie, P, Q, sp, sq = ie[prop], P[prop], Q[prop], sp[prop], sq[prop]
            w = (sp / (sp - sq))[:, None]
            crossing[ie] = True
            where[ie] = P + w * (Q - P)
        # through a contour vertex: its neighbours on opposite sides of the edge
        n = np.diff(contours.offsets)
        line_v = contours.line_of_vertex()
        i = np.arange(len(cxy))
        first, last = contours.offsets[:-1][line_v], contours.offsets[1:][line_v] - 1
        closed = contours.closed[line_v]
        prev = np.where(i == first, np.where(closed, last, -1), i - 1)
        nxt = np.where(i == last, np.where(closed, first, -1), i + 1)
        interior = (prev >= 0) & (nxt >= 0) & (n[line_v] >= 3)
        vi = np.flatnonzero(interior)
        if len(vi):
            etree = shapely.STRtree(shapely.linestrings(np.stack([p, q], axis=1)))
            iv, ie2 = etree.query(shapely.points(cxy[vi]), predicate="dwithin", distance=tol)
            if len(iv):
                v = vi[iv]
                P, Q, V = p[ie2], q[ie2], cxy[v]
                away = (np.hypot(*(V - P).T) > tol) & (np.hypot(*(V - Q).T) > tol)
                s1, s2 = _side(P, Q - P, cxy[prev[v]]), _side(P, Q - P, cxy[nxt[v]])
                hit = away & (((s1 > tol) & (s2 < -tol)) | ((s1 < -tol) & (s2 > tol)))
                crossing[ie2[hit]] = True
                where[ie2[hit]] = V[hit]
    ce = np.flatnonzero(crossing)
    return TinChecks(n_triangles=m, n_edges=len(e), on_one_contour=on_one,
                     crossing_edges=np.stack([p[ce], q[ce]], axis=1), crossing_xy=where[ce], tolerance=tol,
                     triangle_xy=txy)
