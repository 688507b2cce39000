"""What each cell may take: the range of the TIN over the cell's square, within its face's levels.

Every change the contour fit (:mod:`contourdtm.raster.fit`) and the drainage
(:mod:`contourdtm.raster.drainage`) make keeps a cell between the minimum and
the maximum of the TIN over the cell's square
(:func:`contourdtm.raster.sample.footprint_range`), and within the levels of the
face that holds the cell's centre; a cell centred on a contour keeps the
contour's level (:func:`cell_range`). The depression faces give the drainage
its outlets.
"""
from __future__ import annotations

import numpy as np

from .._jit import numba
from ..axis import DEPRESSION, TOP
from ..gridspec import GridSpec
from .sample import CENTRE_EPS, centre_window, footprint_range

__all__ = ["cell_range"]


def cell_range(tin, spec: GridSpec, strips=None):
    """What a cell may take: the minimum and the maximum of the TIN over the
    cell's square, kept within the levels of the face that holds the cell's
    centre (a cell centred on a contour: its level); and the depression
    outlets (see :func:`contourdtm.raster.drainage.enforce_drainage`).

    Parameters
    ----------
    tin : TIN
    spec : GridSpec
    strips : dict, optional
        The triangles' strip order on this grid, if made already
        (:func:`contourdtm.raster.sample.strip_order`).

    Returns
    -------
    (ndarray, ndarray, ndarray of bool), each of ``spec.shape``
        The lower and upper limits, and the depression outlets.
    """
    import concurrent.futures

    rows, cols = spec.shape
    t = spec.transform
    X0, Y0 = t.c - tin.origin[0], t.f - tin.origin[1]
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        # the faces' bounds and the centres on contours (serial kernels that let the GIL go) beside the
        # footprints (a parallel one)
        faces = ex.submit(lambda: (_cell_bounds(tin, spec, X0, Y0), _centres_on_contours(tin, spec)))
        fmin, fmax = footprint_range(np.ascontiguousarray(tin.xy, dtype=np.float64),
                                     np.ascontiguousarray(tin.z, dtype=np.float64),
                                     np.ascontiguousarray(tin.triangles, dtype=np.int64), X0, t.a, Y0, t.e, rows,
                                     cols, breaks=tin.breaks, strips=strips)
        (blo, bhi, dep), (r, c, level) = faces.result()
    lo, hi = np.fmax(fmin.reshape(rows, cols), blo), np.fmin(fmax.reshape(rows, cols), bhi)
    # a cell centred on a contour lies in both faces: it keeps the contour's level
    lo[r, c] = hi[r, c] = level
    return lo, hi, dep


def _centres_on_contours(tin, spec: GridSpec):
    """Cells whose centre lies on a contour segment (within 1e-9 of the cell
    size, or of a few rounding steps of the map coordinates: at 1e7 a step is
    2e-9): rows, columns, levels. In the TIN's local coordinates, as the
    rasterizer works."""
    f = tin.faces
    seg = f.seg[(f.line[f.seg[:, 0]] >= 0) & (f.line[f.seg[:, 0]] == f.line[f.seg[:, 1]])]
    rows, cols = spec.shape
    t = spec.transform
    p, q = f.points[seg[:, 0]], f.points[seg[:, 1]]
    ox, oy = tin.origin
    x0, y0, x1, y1 = spec.bounds
    x0, y0, x1, y1 = x0 - ox, y0 - oy, x1 - ox, y1 - oy
    inside = ((np.maximum(p[:, 0], q[:, 0]) >= x0) & (np.minimum(p[:, 0], q[:, 0]) <= x1) &
              (np.maximum(p[:, 1], q[:, 1]) >= y0) & (np.minimum(p[:, 1], q[:, 1]) <= y1))
    seg, p, q = seg[inside], p[inside], q[inside]
    # within 1e-9 of the cell, or a few rounding steps of the map coordinates (a point given in them is
    # known no better)
    tol = max(1e-9 * min(spec.resolution), 4 * float(np.spacing(np.abs(spec.bounds).max())))
    k, r, c = _on_segments(p, q, t.c - ox, t.a, t.f - oy, t.e, rows, cols, tol)
    return r, c, f.level[seg[k, 0]]


def _on_segments(p, q, X0, ax, Y0, ey, rows, cols, tol):
    """The cell centres within ``tol`` of the segments p-q (the coordinates of X0, Y0): segment, row, column of
    each, by segment, then row, then column. The candidates are the centres in each segment's
    bounding box (widened by ``tol``)."""
    p, q = np.ascontiguousarray(p, np.float64), np.ascontiguousarray(q, np.float64)
    out = np.empty((0, 3), np.int64)
    m = _on_segments_pass(p, q, X0, ax, Y0, ey, rows, cols, tol, out, False)
    out = np.empty((m, 3), np.int64)
    _on_segments_pass(p, q, X0, ax, Y0, ey, rows, cols, tol, out, True)
    return out[:, 0], out[:, 1], out[:, 2]


@numba.njit(cache=True, nogil=True)
def _on_segments_pass(p, q, X0, ax, Y0, ey, rows, cols, tol, out, fill):
    """Counts (``fill`` False) or lists the centres on the segments (see :func:`_on_segments`)."""
    m = 0
    for s in range(len(p)):
        ux, uy, vx, vy = p[s, 0], p[s, 1], q[s, 0], q[s, 1]
        ca = (min(ux, vx) - tol - X0) / ax - 0.5
        cb = (max(ux, vx) + tol - X0) / ax - 0.5
        ra = (min(uy, vy) - tol - Y0) / ey - 0.5
        rb = (max(uy, vy) + tol - Y0) / ey - 0.5
        j0, j1 = max(0, int(np.ceil(min(ca, cb)))), min(cols - 1, int(np.floor(max(ca, cb))))
        i0, i1 = max(0, int(np.ceil(min(ra, rb)))), min(rows - 1, int(np.floor(max(ra, rb))))
        dx, dy = vx - ux, vy - uy
        l2 = dx * dx + dy * dy
        for i in range(i0, i1 + 1):
            y = Y0 + ey * (i + 0.5)
            for j in range(j0, j1 + 1):
                x = X0 + ax * (j + 0.5)
                w = ((x - ux) * dx + (y - uy) * dy) / l2 if l2 > 0 else 0.0
                w = min(1.0, max(0.0, w))
                if np.hypot(x - ux - w * dx, y - uy - w * dy) <= tol:
                    if fill:
                        out[m, 0], out[m, 1], out[m, 2] = s, i, j
                    m += 1
    return m


def _cell_bounds(tin, spec, X0, Y0):
    """Bounds of each cell from the face that holds its centre (lo, hi; -inf / inf where none), and the
    depression outlets: cells whose centre lies in a depression face inside the map, and the cells that
    hold the axis vertices of such a face that holds no cell centre."""
    rows, cols = spec.shape
    t = spec.transform
    faces = tin.faces
    loc = _locate(np.ascontiguousarray(faces.points, dtype=np.float64),
                  np.ascontiguousarray(faces.simplices, dtype=np.int64), X0, t.a, Y0, t.e, rows, cols)
    nf = faces.n_faces
    cf = np.where(loc >= 0, np.r_[faces.face, -1][loc], -1).reshape(rows, cols)
    cf = np.where(cf >= 0, cf, nf)  # nf: no face
    sign = np.zeros(nf + 1, np.int8)
    sign[np.unique(tin.axis.face[tin.axis_kind == DEPRESSION])] = -1
    sign[np.unique(tin.axis.face[tin.axis_kind == TOP])] = 1
    interval = float(tin.stats.get("interval", np.nan))
    lo = np.r_[faces.face_lo, np.nan]
    hi = np.r_[faces.face_hi, np.nan]
    one = lo == hi
    reach = interval if np.isfinite(interval) else np.inf
    flo = np.where(one & (sign < 0), lo - reach, lo)  # a depression goes below its level, a top above
    fhi = np.where(one & (sign > 0), hi + reach, hi)
    flo = np.where(np.isfinite(flo), flo, -np.inf)
    fhi = np.where(np.isfinite(fhi), fhi, np.inf)
    # a lowland that runs off the map (a one-level depression face that reaches the frame) drains out of
    # it (contourdtm.heights, "_drain_out"): no outlet
    closed = ~np.r_[faces.face_frame, True]
    dep = (sign[cf] < 0) & closed[cf]
    # a depression smaller than a cell, whose face holds no cell centre: the cells that hold its axis
    has_centre = np.zeros(nf + 1, bool)
    has_centre[cf[dep]] = True
    av = (tin.axis_kind == DEPRESSION) & ~has_centre[tin.axis.face] & closed[tin.axis.face]
    if av.any():
        xy = tin.axis.xy[av]
        c = np.floor((xy[:, 0] - X0) / t.a).astype(np.int64)
        r = np.floor((xy[:, 1] - Y0) / t.e).astype(np.int64)
        ok = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
        dep[r[ok], c[ok]] = True
    return flo[cf], fhi[cf], dep


@numba.njit(cache=True, nogil=True)
def _locate(xy, tri, X0, ax, Y0, ey, rows, cols):
    """Index of the triangle that holds each cell centre (-1: none; the last one on a shared edge)."""
    out = np.full(rows * cols, -1, np.int64)
    for t in range(len(tri)):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        x1, y1, x2, y2, x3, y3 = xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1]
        i0, i1, j0, j1, a1, b1, a2, b2 = centre_window(x1, y1, x2, y2, x3, y3, X0, ax, Y0, ey, rows, cols)
        for i in range(i0, i1 + 1):
            py = Y0 + ey * (i + 0.5)
            for j in range(j0, j1 + 1):
                px = X0 + ax * (j + 0.5)
                l1 = a1 * (px - x3) + b1 * (py - y3)
                l2 = a2 * (px - x3) + b2 * (py - y3)
                if l1 >= -CENTRE_EPS and l2 >= -CENTRE_EPS and 1.0 - l1 - l2 >= -CENTRE_EPS:
                    out[i * cols + j] = t
    return out
