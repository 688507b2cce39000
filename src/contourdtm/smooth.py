"""The paper's optional smoothing: triangles broken at their half heights.

Section "The Grid from Triangles": "if some smoothing is still wanted, it will
be enough to break the triangles at their half heights, and to assign to the
breaks elevations that reflect a curvature along lines of maximum gradient. Of
course, in directions normal to these lines, any smoothing would be still more
superfluous."

Every edge of the TIN is broken at its midpoint (its half height: on an edge
from a contour to the axis, the midpoint is where the planar surface is half
way between them), and every triangle becomes four. The break's elevation is
that of a monotone cubic (PCHIP, Fritsch and Carlson 1980) along the line of
the edge, through the edge's two ends, with slopes at the ends taken, as PCHIP
does, as the harmonic mean of the slope of the edge and the slope of the
triangle beyond the end in the same direction (zero where the two differ in
sign: a crest or a trough across an axis). On a line of maximum gradient this
is the curvature of the profile from one band into the next; along a contour
both slopes are zero and the break keeps the contour's level, so nothing is
smoothed in that direction. Hence:

* the surface still passes through the contours exactly: a contour segment's
  break has the contour's level, and no other vertex of the bands beside it
  has that level;
* no new extrema: a break lies strictly between the elevations of its edge's
  ends (a quarter to three quarters of the way, since a harmonic mean is at
  most twice the smaller slope), so it has a higher and a lower neighbour,
  unless the edge is level, when the break has its level;
* where the profile is straight (a plane, a cone), the slopes agree, and the
  breaks lie on the planar surface: nothing changes.

Assumptions: where no triangle lies beyond an end (the outer boundary of the
TIN), the end takes the edge's own slope (no curvature there). An edge with an
end beyond the map frame keeps its planar midpoint, and a triangle reaching
beyond it gives no slope (the end is then a boundary): out there the surface
is a construction (the contours continued, Fig. 8), not terrain to be curved.
"""
from __future__ import annotations

import dataclasses

import numba
import numpy as np

from ._sorting import group
from .tin import BREAK_VERTEX, TIN

__all__ = ["break_at_half_heights"]


def _gradients(xy, z, tri):
    """Gradient (dz/dx, dz/dy) of each triangle's plane."""
    p = xy[tri]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    dz1, dz2 = z[tri[:, 1]] - z[tri[:, 0]], z[tri[:, 2]] - z[tri[:, 0]]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    det = np.where(det != 0, det, np.inf)
    gx = (dz1 * e2[:, 1] - dz2 * e1[:, 1]) / det
    gy = (dz2 * e1[:, 0] - dz1 * e2[:, 0]) / det
    return np.column_stack([gx, gy])


@numba.njit(cache=True, parallel=True)
def _beyond_kernel(xy, tri, start, corner, qv, qd, out):
    for q in numba.prange(len(qv)):
        v = qv[q]
        wx, wy = qd[q, 0], qd[q, 1]
        out[q] = -1
        for c in corner[start[v]:start[v + 1]]:
            t, k = c // 3, c % 3
            a, b = tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]
            d1x, d1y = xy[a, 0] - xy[v, 0], xy[a, 1] - xy[v, 1]
            d2x, d2y = xy[b, 0] - xy[v, 0], xy[b, 1] - xy[v, 1]
            eps = 1e-12 * (abs(d1x) + abs(d1y) + abs(d2x) + abs(d2y))
            # counter-clockwise triangle: the corner's sector runs from d1 to d2 (less than pi)
            if d1x * wy - d1y * wx >= -eps and wx * d2y - wy * d2x >= -eps:
                out[q] = t
                break


@numba.njit(cache=True)
def _edges(tri, n):
    """The edges of the triangles, sorted by (lower vertex, higher vertex) as ``np.unique`` of their
    codes ``lo * n + hi`` sorts them: (lo, hi) of each, and the edge of each side k (corner k to
    corner k + 1) of each triangle. Sides are grouped by their lower vertex (a counting sort), and each
    vertex's few sides are sorted and merged."""
    m = len(tri)
    lo = np.empty(3 * m, np.int64)
    for t in range(m):
        for k in range(3):
            lo[3 * t + k] = min(tri[t, k], tri[t, (k + 1) % 3])
    order, start = group(lo, n)
    side_edge = np.empty(3 * m, np.int64)
    ea = np.empty(3 * m, np.int64)
    eb = np.empty(3 * m, np.int64)
    ne = 0
    for v in range(n):
        grp = order[start[v]:start[v + 1]]
        hi = np.empty(len(grp), np.int64)
        for i in range(len(grp)):
            t, k = grp[i] // 3, grp[i] % 3
            hi[i] = max(tri[t, k], tri[t, (k + 1) % 3])
        o = np.argsort(hi)
        prev = -1
        for i in o:
            if hi[i] != prev:
                ea[ne], eb[ne] = v, hi[i]
                ne += 1
                prev = hi[i]
            side_edge[grp[i]] = ne - 1
    return ea[:ne], eb[:ne], side_edge.reshape(m, 3)


def _triangle_in_direction(xy, tri, vertex, direction):
    """For each (vertex, direction), the triangle whose corner at the vertex
    contains the ray from it in that direction, or -1 (a boundary vertex whose
    triangles leave a gap there). Corners are grouped by vertex (CSR), and a
    compiled loop tests each query's few corners."""
    corner, start = group(np.ascontiguousarray(tri, dtype=np.int64).ravel(), len(xy))
    out = np.empty(len(vertex), np.int64)
    _beyond_kernel(np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(tri, dtype=np.int64), start,
                   corner, np.ascontiguousarray(vertex, dtype=np.int64),
                   np.ascontiguousarray(direction, dtype=np.float64), out)
    return out


def _pchip_slope(before, edge, boundary):
    """PCHIP's slope at a node: the harmonic mean of the slopes on either side,
    zero where they differ in sign (or one is zero), the edge's own slope at a
    boundary."""
    same = (before * edge) > 0
    h = np.where(same, 2 * before * edge / np.where(same, before + edge, 1.0), 0.0)
    return np.where(boundary, edge, h)


def break_at_half_heights(tin: TIN) -> TIN:
    """Break every triangle at its half heights into four (section "The Grid
    from Triangles", the optional smoothing).

    Each edge gets a vertex at its midpoint, whose elevation follows a monotone
    (PCHIP) cubic along the edge's line, so that the surface curves along the
    lines of maximum gradient from one band into the next, while it still
    passes through every contour exactly and has no extremum the planar TIN
    has not (see the module's notes).

    Parameters
    ----------
    tin : TIN

    Returns
    -------
    TIN
        A new TIN with four triangles for each one of ``tin``: the old
        vertices first, unchanged, then one ``BREAK_VERTEX`` per edge (a break
        on a contour segment is a ``CONTOUR_VERTEX`` of that contour, at its
        level). ``stats["n_breaks"]`` counts the breaks.
    """
    xy, z, tri = tin.xy, tin.z, tin.triangles
    n, m = len(xy), len(tri)
    if m == 0:
        return tin
    # side k of a triangle runs from corner k to corner k + 1; inv: the edge of each side
    a, b, inv = _edges(np.ascontiguousarray(tri, dtype=np.int64), n)
    code = a * np.int64(n) + b                     # ascending
    d = xy[b] - xy[a]
    h = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(h > 0, h, 1.0)[:, None]
    slope = (z[b] - z[a]) / np.where(h > 0, h, 1.0)
    g = _gradients(xy, z, tri)
    # the triangles beyond a (coming towards it along the edge) and beyond b (going on past it); one with a
    # vertex beyond the map frame does not count (see below)
    inside = tin.in_frame(xy)
    ta, tb = np.split(_triangle_in_direction(xy, tri, np.r_[a, b], np.vstack([-u, u])), 2)
    tri_in = inside[tri].all(axis=1)
    ta, tb = np.where(tri_in[ta], ta, -1), np.where(tri_in[tb], tb, -1)
    before = np.einsum("ij,ij->i", g[np.maximum(ta, 0)], u)
    after = np.einsum("ij,ij->i", g[np.maximum(tb, 0)], u)
    ma = _pchip_slope(before, slope, ta < 0)
    mb = _pchip_slope(after, slope, tb < 0)
    zm = 0.5 * (z[a] + z[b]) + h * (ma - mb) / 8.0
    zm = np.where(z[a] == z[b], z[a], zm)          # a level edge keeps its level exactly
    # beyond the map frame the contours' continuations are a construction (Fig. 8), not terrain: an edge that
    # leaves the map keeps its planar midpoint, so its triangles' part in the map is as in the planar TIN
    zm = np.where(inside[a] & inside[b], zm, 0.5 * (z[a] + z[b]))

    # a contour segment's break is on the contour
    seg = tin.faces.seg
    s = np.sort(seg, axis=1) if len(seg) else np.zeros((0, 2), np.int64)
    sc = s[:, 0] * np.int64(n) + s[:, 1]
    pos = np.minimum(np.searchsorted(code, sc), len(code) - 1)
    on_seg = np.zeros(len(code), bool)
    on_seg[pos[code[pos] == sc]] = True
    same = (tin.vertex_kind[a] == tin.vertex_kind[b]) & (tin.vertex_line[a] == tin.vertex_line[b])
    inherit = on_seg & same
    kind = np.where(inherit, tin.vertex_kind[a], BREAK_VERTEX).astype(np.int8)
    line = np.where(inherit, tin.vertex_line[a], -1)

    mid = n + inv                                   # (m, 3): break on side (0,1), (1,2), (2,0)
    new = np.empty((4 * m, 3), np.int64)            # corners 0, 1, 2, then the middle triangle
    for k, cols in enumerate(((tri[:, 0], mid[:, 0], mid[:, 2]), (mid[:, 0], tri[:, 1], mid[:, 1]),
                              (mid[:, 2], mid[:, 1], tri[:, 2]), (mid[:, 0], mid[:, 1], mid[:, 2]))):
        for j, c in enumerate(cols):
            new[k * m:(k + 1) * m, j] = c
    st = dict(tin.stats)
    st.update(n_triangles=int(len(new)), n_vertices=int(n + len(code)), n_breaks=int(len(code)))
    return dataclasses.replace(
        tin, xy=np.vstack([xy, 0.5 * (xy[a] + xy[b])]), z=np.r_[z, zm], triangles=new,
        vertex_kind=np.r_[tin.vertex_kind, kind], vertex_line=np.r_[tin.vertex_line, line], stats=st)
