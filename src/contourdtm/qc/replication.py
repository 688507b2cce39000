"""The replication of the source contours from the DTM.

The paper's introduction: "the replication of source contours from the DTM
should be a concern". :func:`contour_replication` samples the DTM at the
source contour vertices (:func:`sample_bilinear`) and re-contours it at the
source levels (:func:`recontour`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from .._sorting import group
from ..contours import ContourSet
from ..gridspec import GridSpec
from ..raster.fit import bilinear_support, bilinear_values
from ._shared import STRICT, json_number

__all__ = ["RECONTOUR_OFFSET", "sample_bilinear", "recontour", "Replication", "contour_replication"]

#: Re-contouring levels are L - d and L + d with d = this fraction of the interval.
RECONTOUR_OFFSET = 1e-3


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
    out = np.full(x.shape, np.nan)
    # the grid of the values' own shape (the support reads only the transform and the shape)
    k, r0, c0, fr, fc = bilinear_support(GridSpec(spec.transform, values.shape, spec.crs),
                                         np.column_stack([x.ravel(), y.ravel()]))
    out.ravel()[k] = bilinear_values(values, r0, c0, fr, fc)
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
              cv_bias_pct=json_number(100 * err.mean() / ci) if ae.size else None,
              cv_mae_pct=json_number(100 * ae.mean() / ci) if ae.size else None,
              cv_rmse_pct=json_number(100 * np.sqrt(np.mean(err ** 2)) / ci) if ae.size else None,
              cv_max_pct=json_number(100 * ae.max() / ci) if ae.size else None,
              cv_frac_gt_3p5pct=json_number((ae > STRICT * ci).mean()) if ae.size else None)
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
    st.update(cdist_mean_m=json_number(d.mean()) if d.size else None,
              cdist_median_m=json_number(np.median(d)) if d.size else None,
              cdist_p95_m=json_number(np.percentile(d, 95)) if d.size else None,
              cdist_max_m=json_number(d.max()) if d.size else None,
              cdist_rev_mean_m=json_number(rv.mean()) if rv.size else None,
              hausdorff_m=json_number(max(d.max() if d.size else 0.0, rv.max() if rv.size else 0.0)),
              levels_missing=int(missing), levels_outside=int((~sampled).sum()), n_levels=int(len(src_levels)),
              n_vertices=int(len(lev)))
    return Replication(xy=xy, level=lev, value=val, distance=dist, lines=lines, interval=ci, stats=st)

