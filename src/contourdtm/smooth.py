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

The breaks are kept per side of each triangle (``TIN.breaks``, made by
:func:`half_height_breaks`): the gridding evaluates each triangle's four in
place (:func:`contourdtm.raster.sample.rasterize`), four times fewer triangles to bin,
cut into tiles and visit, and 2.5 times less memory for the TIN;
:func:`split_four` makes the four triangles and the break vertices, for the
TIN files.

Assumptions: where no triangle lies beyond an end (the outer boundary of the
TIN), the end takes the edge's own slope (no curvature there). An edge with an
end beyond the map frame keeps its planar midpoint, and a triangle reaching
beyond it gives no slope (the end is then a boundary, unless the ray beyond
the end runs along a side whose other triangle lies inside: that one gives
it, whatever the order of the triangles): out there the surface is a
construction (the contours continued, Fig. 8), not terrain to be curved.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ._jit import inline_in_parallel, kernel, numba
from ._sorting import group, spatial_order
from .tin import BREAK_VERTEX, TIN

__all__ = ["half_height_breaks", "split_four", "break_at_half_heights"]


@kernel(lambda *a: len(a[1]))
def _triangles_in(inside, tri):
    """Whether each triangle has its three vertices ``inside``."""
    out = np.empty(len(tri), np.bool_)
    for t in numba.prange(len(tri)):
        out[t] = inside[tri[t, 0]] and inside[tri[t, 1]] and inside[tri[t, 2]]
    return out


@numba.njit(cache=True, inline=inline_in_parallel)
def _beyond(xy, tri, start, corner, v, wx, wy, tri_in):
    """The triangle whose corner at vertex v contains the ray from v in direction (wx, wy), or -1; with
    ``tri_in`` (per triangle; empty: all count), only a triangle with ``tri_in`` counts.
    Where the ray runs along a side, both triangles on it contain it: the first in ``corner``'s order
    is taken, and the filter, applied in the search, makes that choice independent of the order
    wherever the triangles on either side have the same slope along the ray (they share that side)."""
    for c in corner[start[v]:start[v + 1]]:
        t, k = c // 3, c % 3
        if len(tri_in) and not tri_in[t]:
            continue
        a, b = tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]
        d1x, d1y = xy[a, 0] - xy[v, 0], xy[a, 1] - xy[v, 1]
        d2x, d2y = xy[b, 0] - xy[v, 0], xy[b, 1] - xy[v, 1]
        eps = 1e-12 * (abs(d1x) + abs(d1y) + abs(d2x) + abs(d2y))
        # counter-clockwise triangle: the corner's sector runs from d1 to d2 (less than pi)
        if d1x * wy - d1y * wx >= -eps and wx * d2y - wy * d2x >= -eps:
            return t
    return -1


@kernel(lambda *a: len(a[4]))
def _beyond_kernel(xy, tri, start, corner, qv, qd, out):
    every = np.zeros(0, np.bool_)  # no frame filter
    for q in numba.prange(len(qv)):
        out[q] = _beyond(xy, tri, start, corner, qv[q], qd[q, 0], qd[q, 1], every)


@numba.njit(cache=True, inline=inline_in_parallel)
def _slope_along(xy, z, tri, t, ux, uy):
    """The slope of triangle t's plane in direction (ux, uy)."""
    p0, p1, p2 = tri[t, 0], tri[t, 1], tri[t, 2]
    e1x, e1y = xy[p1, 0] - xy[p0, 0], xy[p1, 1] - xy[p0, 1]
    e2x, e2y = xy[p2, 0] - xy[p0, 0], xy[p2, 1] - xy[p0, 1]
    dz1, dz2 = z[p1] - z[p0], z[p2] - z[p0]
    det = e1x * e2y - e1y * e2x
    if det == 0:
        det = np.inf
    gx = (dz1 * e2y - dz2 * e1y) / det
    gy = (dz2 * e1x - dz1 * e2x) / det
    return gx * ux + gy * uy


@numba.njit(cache=True, inline=inline_in_parallel)
def _pchip_slope(before, edge, boundary):
    """PCHIP's slope at a node: the harmonic mean of the slopes on either side,
    zero where they differ in sign (or one is zero), the edge's own slope at a
    boundary."""
    if boundary:
        return edge
    if before * edge > 0:
        return 2 * before * edge / (before + edge)
    return 0.0


@kernel(lambda *a: len(a[1]))
def _side_breaks(zm, side_edge):
    """``zm[side_edge]``: each side's break from its edge's (gathered in parallel)."""
    out = np.empty(side_edge.shape)
    for t in numba.prange(len(side_edge)):
        for k in range(3):
            out[t, k] = zm[side_edge[t, k]]
    return out


@kernel(lambda *a: len(a[3]))
def _break_kernel(xy, z, tri, ea, eb, start, corner, inside, tri_in, zm):
    """The elevation of each edge's break (see :func:`break_at_half_heights`)."""
    for e in numba.prange(len(ea)):
        a, b = ea[e], eb[e]
        mid = 0.5 * (z[a] + z[b])
        if z[a] == z[b]:                # a level edge keeps its level exactly
            zm[e] = z[a]
            continue
        if not (inside[a] and inside[b]):
            # beyond the map frame the contours' continuations are a construction (Fig. 8), not terrain: an
            # edge that leaves the map keeps its planar midpoint, so its triangles' part in the map is as in
            # the planar TIN
            zm[e] = mid
            continue
        dx, dy = xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1]
        h = np.hypot(dx, dy)
        hh = h if h > 0 else 1.0
        ux, uy = dx / hh, dy / hh
        slope = (z[b] - z[a]) / hh
        # the triangles beyond a (coming towards it along the edge) and beyond b (going on past it); one with
        # a vertex beyond the map frame does not count
        ta = _beyond(xy, tri, start, corner, a, -ux, -uy, tri_in)
        tb = _beyond(xy, tri, start, corner, b, ux, uy, tri_in)
        ma = _pchip_slope(_slope_along(xy, z, tri, ta, ux, uy) if ta >= 0 else 0.0, slope, ta < 0)
        mb = _pchip_slope(_slope_along(xy, z, tri, tb, ux, uy) if tb >= 0 else 0.0, slope, tb < 0)
        zm[e] = mid + h * (ma - mb) / 8.0


@kernel(lambda *a: len(a[0]))
def _split_four(tri, side_edge, n):
    """Each triangle's four (corners 0, 1, 2, then the middle one), from the breaks ``n + side_edge`` on
    its sides (0, 1), (1, 2), (2, 0): the triangles of corner k are rows k * m ... (k + 1) * m - 1."""
    m = len(tri)
    new = np.empty((4 * m, 3), np.int64)
    for t in numba.prange(m):
        p0, p1, p2 = tri[t, 0], tri[t, 1], tri[t, 2]
        m0, m1, m2 = n + side_edge[t, 0], n + side_edge[t, 1], n + side_edge[t, 2]
        new[t, 0], new[t, 1], new[t, 2] = p0, m0, m2
        new[m + t, 0], new[m + t, 1], new[m + t, 2] = m0, p1, m1
        new[2 * m + t, 0], new[2 * m + t, 1], new[2 * m + t, 2] = m2, m1, p2
        new[3 * m + t, 0], new[3 * m + t, 1], new[3 * m + t, 2] = m0, m1, m2
    return new


@kernel(lambda *a: len(a[1]))
def _midpoints(xy, ea, eb, out):
    for e in numba.prange(len(ea)):
        out[e, 0] = 0.5 * (xy[ea[e], 0] + xy[eb[e], 0])
        out[e, 1] = 0.5 * (xy[ea[e], 1] + xy[eb[e], 1])


def _index_type(n, m):
    """The integer type of the edges' indices for ``n`` vertices and ``m`` triangles: int32 where every
    vertex, side and edge index fits (at 1e6 contour vertices, ``benchmarks/speed.py``, the edges'
    arrays then take 0.4 GB less at the smoothing's peak), int64 otherwise."""
    return np.int32 if max(n, 3 * m) < 2 ** 31 else np.int64


def _edges(tri, n):
    """:func:`_edges_kernel`, its indices of :func:`_index_type`."""
    return _edges_kernel(tri, n, np.empty(0, _index_type(n, len(tri))))


@kernel(lambda *a: len(a[0]))
def _edges_kernel(tri, n, like):
    """The edges of the triangles, sorted by (lower vertex, higher vertex) as ``np.unique`` of their
    codes ``lo * n + hi`` sorts them: (lo, hi) of each, and the edge of each side k (corner k to
    corner k + 1) of each triangle. Sides are grouped by their lower vertex (a counting sort), their
    higher vertices gathered in that order (so that what follows reads in sequence); each vertex's few
    sides are sorted by their higher vertex in place (insertion sort; a sort for a vertex with many)
    and merged, the vertices in parallel: a first pass counts each one's edges, a second writes them.
    Its vertex and edge indices have the type of ``like`` (``group``'s order and starts stay int64)."""
    m = len(tri)
    lo = np.empty(3 * m, like.dtype)
    for t in numba.prange(m):
        for k in range(3):
            lo[3 * t + k] = min(tri[t, k], tri[t, (k + 1) % 3])
    order, start = group(lo, n)
    hs = lo  # done with: it now holds the higher vertices in that order (read in sequence below)
    for i in numba.prange(3 * m):
        t, k = order[i] // 3, order[i] % 3
        hs[i] = max(tri[t, k], tri[t, (k + 1) % 3])
    count = np.zeros(n + 1, np.int64)
    for v in numba.prange(n):
        s0, s1 = start[v], start[v + 1]
        if s1 - s0 > 32:
            o = np.argsort(hs[s0:s1], kind="mergesort")
            hs[s0:s1], order[s0:s1] = hs[s0:s1][o], order[s0:s1][o]
        else:
            for i in range(s0 + 1, s1):
                x, hx = order[i], hs[i]
                j = i - 1
                while j >= s0 and hs[j] > hx:
                    order[j + 1], hs[j + 1] = order[j], hs[j]
                    j -= 1
                order[j + 1], hs[j + 1] = x, hx
        c, prev = 0, -1
        for i in range(s0, s1):
            if hs[i] != prev:
                c += 1
                prev = hs[i]
        count[v + 1] = c
    for v in range(n):
        count[v + 1] += count[v]
    ea = np.empty(count[n], like.dtype)
    eb = np.empty(count[n], like.dtype)
    side_edge = np.empty(3 * m, like.dtype)
    for v in numba.prange(n):
        ne, prev = count[v] - 1, -1
        for i in range(start[v], start[v + 1]):
            h = hs[i]
            if h != prev:
                ne += 1
                ea[ne], eb[ne] = v, h
                prev = h
            side_edge[order[i]] = ne
    return ea, eb, side_edge.reshape(m, 3)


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


def half_height_breaks(tin: TIN) -> TIN:
    """The breaks of every triangle at its half heights (section "The Grid
    from Triangles", the optional smoothing), without making the four
    triangles of each.

    Each edge gets a break at its midpoint, whose elevation follows a
    monotone (PCHIP) cubic along the edge's line, so that the surface curves
    along the lines of maximum gradient from one band into the next, while it
    still passes through every contour exactly and has no extremum the
    planar TIN has not (see the module's notes).

    Parameters
    ----------
    tin : TIN
        A planar TIN (``tin.breaks`` None; one with breaks is returned as it is).

    Returns
    -------
    TIN
        ``tin`` with ``breaks`` set: each triangle stands for its four. The
        gridding evaluates them as they are (:func:`contourdtm.raster.sample.rasterize`);
        :func:`split_four` makes them. ``stats`` counts the TIN they make
        (``n_triangles``, ``n_vertices``, ``n_breaks``: one per edge).
    """
    xy, z, tri = tin.xy, tin.z, tin.triangles
    n, m = len(xy), len(tri)
    if m == 0 or tin.breaks is not None:
        return tin
    # the kernels see the vertices renumbered in Z-order on the map: the faces' points come in the order of
    # their contours, far in memory from their neighbours across a band (at 1e6 vertices,
    # benchmarks/speed.py: the edges and the breaks 2.3-2.4 -> 1.5-1.7 s; the renumbering takes 0.2 s and its
    # copies 0.3 GB). The triangles, and the corners of each, keep their order: the breaks of their sides are
    # the same
    order = spatial_order(xy)
    where = np.empty(n, _index_type(n, m))
    where[order] = np.arange(n)
    xy, z = np.ascontiguousarray(xy[order], dtype=np.float64), np.ascontiguousarray(z[order], dtype=np.float64)
    tri = where[tri]
    del order, where
    # side k of a triangle runs from corner k to corner k + 1; inv: the edge of each side
    a, b, inv = _edges(tri, n)
    # the triangles beyond a (coming towards it along the edge) and beyond b (going on past it); one with a
    # vertex beyond the map frame does not count (see the module's notes)
    inside = tin.in_frame(xy)
    corner, start = group(tri.ravel(), n)
    zm = np.empty(len(a))
    _break_kernel(xy, z, tri, a, b, start, corner, inside, _triangles_in(inside, tri), zm)
    del corner, start, tri  # the TIN is large: what is done with goes before the breaks are made
    st = dict(tin.stats)
    st.update(n_triangles=4 * m, n_vertices=int(n + len(a)), n_breaks=len(a))
    return dataclasses.replace(tin, breaks=_side_breaks(zm, inv), stats=st)


def split_four(tin: TIN) -> TIN:
    """The four triangles of each triangle of a TIN with breaks
    (:func:`half_height_breaks`), made.

    Returns
    -------
    TIN
        Without ``breaks``: four triangles for each one of ``tin`` (those of
        corner k of every triangle, k = 0, 1, 2, then the middle ones), the
        old vertices first, unchanged, then one ``BREAK_VERTEX`` per edge, at
        its midpoint (a break on a contour segment is a ``CONTOUR_VERTEX`` of
        that contour, at its level). A TIN without breaks is returned as it is.
    """
    if tin.breaks is None:
        return tin
    xy, tri = tin.xy, np.ascontiguousarray(tin.triangles, dtype=np.int64)
    n = len(xy)
    a, b, inv = _edges(tri, n)
    zm = np.empty(len(a))
    zm[inv.ravel()] = tin.breaks.ravel()  # an edge's two sides have the same break
    code = a * np.int64(n) + b                     # ascending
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
    del code, on_seg, same, inherit

    new = _split_four(tri, inv, n)
    del inv
    xy2 = np.empty((n + len(a), 2))
    xy2[:n] = xy
    _midpoints(xy, a, b, xy2[n:])
    return dataclasses.replace(
        tin, xy=xy2, z=np.r_[tin.z, zm], triangles=new, breaks=None,
        vertex_kind=np.r_[tin.vertex_kind, kind], vertex_line=np.r_[tin.vertex_line, line])


def break_at_half_heights(tin: TIN) -> TIN:
    """Break every triangle at its half heights into four:
    :func:`split_four` of :func:`half_height_breaks`.

    Parameters
    ----------
    tin : TIN

    Returns
    -------
    TIN
        A new TIN with four triangles for each one of ``tin`` (see
        :func:`split_four`). ``stats["n_breaks"]`` counts the breaks.
    """
    return split_four(half_height_breaks(tin))
