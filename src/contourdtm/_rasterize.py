"""The triangle rasteriser: a TIN's value at each cell centre of a grid (:func:`rasterize`), and its
extremes over each cell's square (:func:`footprint_range`); :mod:`contourdtm.raster.sample`, the raster
stage's module of them, re-exports their names.

They are in the bottom layer, below the stages, because :mod:`contourdtm.heights` rasterises the face
numbers onto strips along the frame (``_farthest_in_map``) with :func:`rasterize`, and the raster
stage is above heights (its gridding imports tin, which imports heights).

Section "The Grid from Triangles": "The computation of the grid values from
the triangles, if these are considered planar, is a simple operation". Each
cell takes the plane of the triangle that contains its centre (GDAL's
convention: values are for cell centres; :func:`rasterize`). The minimum and
the maximum of the TIN over each cell's square (:func:`footprint_range`) bound
what the contour fit and the drainage may change a cell to
(:func:`contourdtm.raster.ranges.cell_range`).

Both are compiled numba kernels over strips of rows, in parallel where the
work is large (:func:`contourdtm._jit.kernel`), each strip writing only its own
rows; they visit the triangles in one order (:func:`strip_order`): the short ones by the row they start in, the long ones
(beyond the frame) in every strip they reach. A cell on an edge shared by two
triangles gets the same value from both, and the order is fixed, so the result
does not depend on the number of threads. With the breaks of the optional
smoothing (``TIN.breaks``, :func:`contourdtm.smooth.half_height_breaks`) each
triangle is evaluated as its four, those of :func:`contourdtm.smooth.split_four`,
in place. The two kernels share their per-triangle helpers, so they are kept in
this one module (numba's cache sees changes to the file of a kernel only).
"""
from __future__ import annotations

import numpy as np

from ._jit import inline_in_parallel, kernel, numba
from ._sorting import group
from .gridspec import GridSpec

__all__ = ["rasterize", "footprint_range", "strip_order", "breaks_array", "rasterize_strips", "centre_window",
           "CENTRE_EPS"]

_STRIP = 32
#: Triangles spanning this many rows or more are "long" (those beyond the frame): each strip visits them
#: all, instead of every triangle that starts up to that many rows before it.
_LONG = 64


def rasterize(xy, z, triangles, spec: GridSpec, origin=(0.0, 0.0), out=None, breaks=None) -> np.ndarray:
    """Planar interpolation of a TIN at the cell centres of a grid.

    Parameters
    ----------
    xy : ndarray (n, 2)
        Vertex coordinates, relative to ``origin``.
    z : ndarray (n,)
    triangles : ndarray (m, 3)
    spec : GridSpec
    origin : (float, float)
        What to add to ``xy`` to get map coordinates.
    out : ndarray, optional
        Float array of ``spec.shape`` to fill (default: a new one of NaN).
    breaks : ndarray (m, 3), optional
        The elevations at the midpoints of the triangles' sides (``TIN.breaks``,
        :func:`contourdtm.smooth.half_height_breaks`): each triangle is then
        its four, those of :func:`contourdtm.smooth.split_four`, evaluated in
        place.

    Returns
    -------
    ndarray (rows, cols) float64, NaN where no triangle covers a cell centre.
    """
    rows, cols = spec.shape
    if out is None:
        out = np.full((rows, cols), np.nan)
    t = spec.transform
    X0 = t.c - origin[0]
    Y0 = t.f - origin[1]
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    if len(tri) == 0:
        return out
    return rasterize_strips(xy, z, tri, breaks_array(breaks, len(tri)), X0, t.a, Y0, t.e, out,
                            strip_order(xy, tri, Y0, t.e, rows))


def footprint_range(xy, z, tri, X0, ax, Y0, ey, rows, cols, breaks=None, strips=None):
    """Minimum and maximum of the TIN over each cell's square.

    A plane's extremes over a convex polygon are at its vertices, so those
    over a triangle clipped to a cell are among the triangle's vertices in
    the cell, its edges' crossings of the cell's sides, and the cell's
    corners inside the triangle. Parallel over strips of rows, as
    :func:`rasterize` (each strip writes only its own rows; the long
    triangles, beyond the map, are visited by every strip they reach).
    With ``breaks`` (see :func:`rasterize`), of each triangle's four.
    A side two triangles share is visited by one of them
    (:func:`_fan_sums`): at 1e6 contour vertices (``benchmarks/speed.py``)
    onto 4000 x 4000 in one call, with the crossings found by multiplying
    by inverses, 2.99 -> 2.65 s.

    Parameters
    ----------
    xy : ndarray (n, 2)
        Vertex coordinates (a TIN's, relative to its origin).
    z : ndarray (n,)
    tri : ndarray (m, 3)
    X0, ax, Y0, ey : float
        The grid's transform in the coordinates of ``xy``: the x of its first
        column's left edge and the cell width, the y of its first row's edge
        and the cell height (negative for a north-up grid).
    rows, cols : int
    breaks : ndarray (m, 3), optional
        As for :func:`rasterize`.
    strips : dict, optional
        :func:`strip_order` of these triangles on this grid, if made already.

    Returns
    -------
    (ndarray, ndarray)
        Flat arrays of ``rows * cols``: the minimum and the maximum (+inf and
        -inf where no triangle reaches).
    """
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    tri = np.ascontiguousarray(tri, dtype=np.int64)
    br = breaks_array(breaks, len(tri))
    lo = np.full(rows * cols, np.inf)
    hi = np.full(rows * cols, -np.inf)
    k = strip_order(xy, tri, Y0, ey, rows) if strips is None else strips
    _footprint_kernel(xy, np.ascontiguousarray(z, dtype=np.float64), tri, br, k["order"], k["start"], k["longs"],
                      k["r0"], k["r1"], k["r1o"], X0, ax, Y0, ey, rows, cols, lo, hi, _fan_sums(tri, len(xy)))
    return lo, hi


def strip_order(xy, tri, Y0, ey, rows):
    """The triangles in strip order, for the kernels of :func:`rasterize` and
    :func:`footprint_range` (one order serves both; each finds its own rows of
    a triangle).

    Parameters
    ----------
    xy : ndarray (n, 2) float64, C-contiguous
    tri : ndarray (m, 3) int64, C-contiguous
    Y0, ey : float
        The y of the grid's first row edge and the cell height, in the
        coordinates of ``xy``.
    rows : int

    Returns
    -------
    dict
        ``r0``, ``r1``: the first and last row of each triangle's cells (-1
        where it reaches no row); ``order``: of those that reach the grid,
        the short ones (at most 64 rows) in order of first row (a counting
        sort: the triangles' own order within a row), with ``start``, each
        row's start in it, and ``r0o``, ``r1o``, their rows in that order;
        ``longs``: the long ones.
    """
    r0, r1 = np.empty(len(tri), np.int64), np.empty(len(tri), np.int64)
    _row_spans(xy, tri, Y0, ey, rows, r0, r1)
    reach = r0 >= 0
    long = reach & (r1 - r0 >= _LONG)
    short = np.flatnonzero(reach & ~long)
    o, start = group(r0[short], rows)
    order = short[o]
    return dict(r0=r0, r1=r1, order=order, start=start, longs=np.flatnonzero(long), r0o=r0[order], r1o=r1[order])


def breaks_array(breaks, m):
    """``breaks`` as the kernels take it.

    Parameters
    ----------
    breaks : ndarray (m, 3) or None
        The elevations at the midpoints of the triangles' sides (``TIN.breaks``).
    m : int
        The number of triangles.

    Returns
    -------
    ndarray
        (m, 3) float64, C-contiguous; (0, 3) for none.

    Raises
    ------
    ValueError
        ``breaks`` is not of shape (m, 3).
    """
    if breaks is None:
        return np.empty((0, 3))
    breaks = np.ascontiguousarray(breaks, dtype=np.float64)
    if breaks.shape != (m, 3):
        raise ValueError(f"breaks must have one row of three per triangle, not shape {breaks.shape}")
    return breaks


def rasterize_strips(xy, z, tri, br, X0, ax, Y0, ey, out, strips):
    """:func:`rasterize` with the triangles' strip order made already.

    Parameters
    ----------
    xy : ndarray (n, 2) float64, C-contiguous
    z : ndarray (n,)
    tri : ndarray (m, 3) int64, C-contiguous
    br : ndarray
        :func:`breaks_array` of the breaks.
    X0, ax, Y0, ey : float
        The grid's transform in the coordinates of ``xy`` (see
        :func:`footprint_range`).
    out : ndarray (rows, cols) float64
        Filled in place where a triangle covers a cell centre.
    strips : dict
        :func:`strip_order` of ``tri`` on this grid.

    Returns
    -------
    ndarray
        ``out``.
    """
    if len(tri):
        k = strips
        _raster_kernel(xy, np.ascontiguousarray(z, dtype=np.float64), tri, br, k["order"], k["start"], k["longs"],
                       k["r0"], k["r1"], k["r0o"], k["r1o"], X0, ax, Y0, ey, out)
    return out


@kernel(lambda *a: len(a[1]), nogil=True)
def _row_spans(xy, tri, Y0, ey, rows, r0, r1):
    """Per triangle, the first and last row its cells can be in: the rows its cell edges' span, one
    more each way (-1, -1: none)."""
    for t in numba.prange(len(tri)):
        vmin, vmax = np.inf, -np.inf
        for k in range(3):
            v = (xy[tri[t, k], 1] - Y0) / ey
            vmin, vmax = min(vmin, v), max(vmax, v)
        a, b = np.floor(vmin) - 1, np.floor(vmax) + 1
        if not (np.isfinite(a) and np.isfinite(b)) or b < 0 or a > rows - 1 or b < a:
            r0[t], r1[t] = -1, -1
        else:
            r0[t], r1[t] = max(0, int(a)), min(rows - 1, int(b))


@numba.njit(cache=True, inline=inline_in_parallel)
def _nodes(xy, z, tri, breaks, t, P):
    """Triangle t's nodes into P (rows x, y, z): its corners, then, with breaks, the midpoints of its
    sides 0-1, 1-2, 2-0 at their breaks (coordinates as :func:`contourdtm.smooth.split_four` makes
    them; its four triangles are nodes 0, 3, 5; 3, 1, 4; 5, 4, 2 and 3, 4, 5). Returns 1 (the
    triangle, nodes 0, 1, 2), or 4."""
    for k in range(3):
        p = tri[t, k]
        P[k, 0], P[k, 1], P[k, 2] = xy[p, 0], xy[p, 1], z[p]
    if breaks.shape[0] == 0:
        return 1
    for k in range(3):
        p, q = tri[t, k], tri[t, (k + 1) % 3]
        P[3 + k, 0], P[3 + k, 1], P[3 + k, 2] = 0.5 * (xy[p, 0] + xy[q, 0]), 0.5 * (xy[p, 1] + xy[q, 1]), breaks[t, k]
    return 4


@numba.njit(cache=True, inline=inline_in_parallel)
def _piece_value(P, n, l1, l2, l3):
    """The TIN at the point of barycentric coordinates l1, l2, l3 in a triangle of nodes P (``_nodes``):
    its plane (n = 1), or with breaks (n = 4) that of the one of its four that holds the point. The
    point's coordinates in each of the four are affine in those in the triangle: in the one at corner 0
    (nodes 0, 3, 5) they are 2 l1 - 1, 2 l2, 2 l3, and the point is in it where l1 >= 1/2 (likewise at
    corners 1 and 2); in the middle one (nodes 3, 4, 5) they are 1 - 2 l3, 1 - 2 l1, 1 - 2 l2. The
    four agree on the sides they share."""
    if n == 1:
        return l1 * P[0, 2] + l2 * P[1, 2] + l3 * P[2, 2]
    if l1 >= 0.5:
        return (2.0 * l1 - 1.0) * P[0, 2] + 2.0 * l2 * P[3, 2] + 2.0 * l3 * P[5, 2]
    if l2 >= 0.5:
        return 2.0 * l1 * P[3, 2] + (2.0 * l2 - 1.0) * P[1, 2] + 2.0 * l3 * P[4, 2]
    if l3 >= 0.5:
        return 2.0 * l1 * P[5, 2] + 2.0 * l2 * P[4, 2] + (2.0 * l3 - 1.0) * P[2, 2]
    return (1.0 - 2.0 * l3) * P[3, 2] + (1.0 - 2.0 * l1) * P[4, 2] + (1.0 - 2.0 * l2) * P[5, 2]


#: A cell centre within this (in cell indices, in barycentric coordinates) of a triangle is in it.
CENTRE_EPS = 1e-9


@numba.njit(cache=True, inline=inline_in_parallel)
def centre_window(x1, y1, x2, y2, x3, y3, X0, ax, Y0, ey, rows, cols):
    """The rows ``i0..i1`` and columns ``j0..j1`` of the grid's cell centres (origin ``X0, Y0``, steps
    ``ax, ey``) within the triangle's box, and the coefficients ``a1, b1, a2, b2`` of its first two
    barycentric coordinates about its third corner (``l1 = a1 (x - x3) + b1 (y - y3)``, likewise
    ``l2``). A degenerate triangle has an empty window (``i0 > i1``)."""
    d = (y2 - y3) * (x1 - x3) + (x3 - x2) * (y1 - y3)
    if d == 0.0:
        return 0, -1, 0, -1, 0.0, 0.0, 0.0, 0.0
    eps = CENTRE_EPS
    va, vb, vc = (y1 - Y0) / ey, (y2 - Y0) / ey, (y3 - Y0) / ey  # the rows of its centres
    i0 = max(0, int(np.ceil(min(va, vb, vc) - 0.5 - eps)))
    i1 = min(rows - 1, int(np.floor(max(va, vb, vc) - 0.5 + eps)))
    j0 = max(0, int(np.ceil((min(x1, x2, x3) - X0) / ax - 0.5 - eps)))
    j1 = min(cols - 1, int(np.floor((max(x1, x2, x3) - X0) / ax - 0.5 + eps)))
    return i0, i1, j0, j1, (y2 - y3) / d, (x3 - x2) / d, (y3 - y1) / d, (x1 - x3) / d


@numba.njit(cache=True, inline=inline_in_parallel)
def _raster_element(xy, z, tri, breaks, t, i0, i1, X0, ax, Y0, ey, cols, out, P):
    """Triangle t (its four with breaks, :func:`_piece_value`) at the cell centres of rows i0..i1 it
    holds."""
    n = _nodes(xy, z, tri, breaks, t, P)
    x1, y1, x2, y2, x3, y3 = P[0, 0], P[0, 1], P[1, 0], P[1, 1], P[2, 0], P[2, 1]
    w0, w1, j0, j1, a1, b1, a2, b2 = centre_window(x1, y1, x2, y2, x3, y3, X0, ax, Y0, ey, out.shape[0], cols)
    i0, i1 = max(i0, w0), min(i1, w1)
    eps = CENTRE_EPS
    for i in range(i0, i1 + 1):
        py = Y0 + ey * (i + 0.5)
        for j in range(j0, j1 + 1):
            px = X0 + ax * (j + 0.5)
            l1 = a1 * (px - x3) + b1 * (py - y3)
            l2 = a2 * (px - x3) + b2 * (py - y3)
            l3 = 1.0 - l1 - l2
            if l1 >= -eps and l2 >= -eps and l3 >= -eps:
                out[i, j] = _piece_value(P, n, l1, l2, l3)


@kernel(lambda *a: len(a[2]) + a[15].size, nogil=True)
def _raster_kernel(xy, z, tri, breaks, order, start, longs, r0, r1, r0o, r1o, X0, ax, Y0, ey, out):
    """Strips of ``_STRIP`` rows in parallel; in each, the short triangles that start in the strip
    or up to ``_LONG`` rows before it, in order, then the long ones."""
    rows, cols = out.shape
    nstrip = (rows + _STRIP - 1) // _STRIP
    for s in numba.prange(nstrip):
        R0 = s * _STRIP
        R1 = min(rows, R0 + _STRIP)
        P = np.empty((6, 3))
        for ii in range(start[max(0, R0 - _LONG)], start[R1]):
            if r1o[ii] >= R0:  # the rows in strip order: read in sequence, the triangle only when needed
                _raster_element(xy, z, tri, breaks, order[ii], max(r0o[ii], R0), min(r1o[ii], R1 - 1), X0, ax, Y0,
                                ey, cols, out, P)
        for t in longs:
            if r1[t] >= R0 and r0[t] < R1:
                _raster_element(xy, z, tri, breaks, t, max(r0[t], R0), min(r1[t], R1 - 1), X0, ax, Y0, ey, cols, out,
                                P)


@numba.njit(cache=True, inline=inline_in_parallel)
def _widen(lo, hi, R0, R1, cols, i, j, v):
    if R0 <= i < R1 and 0 <= j < cols:
        k = i * cols + j
        if v < lo[k]:
            lo[k] = v
        if v > hi[k]:
            hi[k] = v


@numba.njit(cache=True, inline=inline_in_parallel)
def _footprint_element(xy, z, tri, breaks, t, R0, R1, X0, ax, Y0, ey, rows, cols, lo, hi, P, U, V, S):
    """Triangle t's extremes, or its four's with breaks, over the cells of rows R0..R1-1: its nodes, its
    sides' crossings of the cell edges (with breaks, each side in its two halves, then the middle one's
    sides), and the cells' corners inside it (each at the value of the one of the four that holds it).
    A side a-b with a > b is left to the triangle across it (where it is b-a) unless vertex a's fan
    sum ``S`` (:func:`_fan_sums`) is not 0: a TIN's side is met once, or twice where that fan is open
    or not oriented one way. A NaN value widens nothing."""
    n = _nodes(xy, z, tri, breaks, t, P)
    iax, iey = 1.0 / ax, 1.0 / ey
    nn = 3 * (n > 1) + 3
    for k in range(nn):
        U[k] = (P[k, 0] - X0) * iax  # column and row coordinates of the cell edges
        V[k] = (P[k, 1] - Y0) * iey
    if max(U[0], U[1], U[2]) < 0 or max(V[0], V[1], V[2]) < 0 or min(U[0], U[1], U[2]) > cols or \
            min(V[0], V[1], V[2]) > rows:
        return
    for k in range(nn):
        _widen(lo, hi, R0, R1, cols, int(np.floor(V[k])), int(np.floor(U[k])), P[k, 2])
    for k in range(3):
        a, b = k, (k + 1) % 3
        if tri[t, a] > tri[t, b] and S[tri[t, a]] == 0:
            continue
        if n > 1:
            m = 3 + k
            _footprint_segment(R0, R1, cols, lo, hi, U[a], V[a], P[a, 2], U[m], V[m], P[m, 2])
            _footprint_segment(R0, R1, cols, lo, hi, U[m], V[m], P[m, 2], U[b], V[b], P[b, 2])
        else:
            _footprint_segment(R0, R1, cols, lo, hi, U[a], V[a], P[a, 2], U[b], V[b], P[b, 2])
    if n > 1:
        for k in range(3):
            a, b = 3 + k, 3 + (k + 1) % 3
            _footprint_segment(R0, R1, cols, lo, hi, U[a], V[a], P[a, 2], U[b], V[b], P[b, 2])
    _footprint_corners(R0, R1, cols, lo, hi, U[0], U[1], U[2], V[0], V[1], V[2], P, n)


@numba.njit(cache=True, inline=inline_in_parallel)
def _footprint_segment(R0, R1, cols, lo, hi, ua, va, za, ub, vb, zb):
    """A straight segment's crossings of the cell edges, over the cells of rows R0..R1-1 (see
    :func:`footprint_range`): its ends' column and row coordinates u, v (of the cell edges) and
    elevations z."""
    if ua != ub:
        g0, g1 = max(int(np.ceil(min(ua, ub))), 0), min(int(np.floor(max(ua, ub))), cols)
        iu = 1.0 / (ub - ua)
        for g in range(g0, g1 + 1):
            f = (g - ua) * iu
            i = int(np.floor(va + f * (vb - va)))
            if i < R0 or i >= R1:
                continue
            zz = za + f * (zb - za)
            _widen(lo, hi, R0, R1, cols, i, g - 1, zz)
            _widen(lo, hi, R0, R1, cols, i, g, zz)
    if va != vb:
        g0, g1 = max(int(np.ceil(min(va, vb))), R0), min(int(np.floor(max(va, vb))), R1)
        iv = 1.0 / (vb - va)
        for g in range(g0, g1 + 1):
            f = (g - va) * iv
            j = int(np.floor(ua + f * (ub - ua)))
            zz = za + f * (zb - za)
            _widen(lo, hi, R0, R1, cols, g - 1, j, zz)
            _widen(lo, hi, R0, R1, cols, g, j, zz)


@numba.njit(cache=True, inline=inline_in_parallel)
def _footprint_corners(R0, R1, cols, lo, hi, u0, u1, u2, v0, v1, v2, P, n):
    """The cells' corners inside a triangle of nodes P (``_nodes``; corner coordinates u, v of the cell
    edges), at its values (:func:`_piece_value`), over the cells of rows R0..R1-1 (a NaN value widens
    nothing). The caller has left out a triangle off the grid."""
    umin, umax = min(u0, u1, u2), max(u0, u1, u2)
    vmin, vmax = min(v0, v1, v2), max(v0, v1, v2)
    d = (v1 - v2) * (u0 - u2) + (u2 - u1) * (v0 - v2)
    if d == 0.0:
        return
    a1, b1, a2, b2 = (v1 - v2) / d, (u2 - u1) / d, (v2 - v0) / d, (u0 - u2) / d
    for gv in range(max(int(np.ceil(vmin)), R0), min(int(np.floor(vmax)), R1) + 1):
        for gu in range(max(int(np.ceil(umin)), 0), min(int(np.floor(umax)), cols) + 1):
            l1 = a1 * (gu - u2) + b1 * (gv - v2)
            l2 = a2 * (gu - u2) + b2 * (gv - v2)
            l3 = 1.0 - l1 - l2
            if l1 >= -1e-12 and l2 >= -1e-12 and l3 >= -1e-12:
                zz = _piece_value(P, n, l1, l2, l3)
                _widen(lo, hi, R0, R1, cols, gv - 1, gu - 1, zz)
                _widen(lo, hi, R0, R1, cols, gv - 1, gu, zz)
                _widen(lo, hi, R0, R1, cols, gv, gu - 1, zz)
                _widen(lo, hi, R0, R1, cols, gv, gu, zz)


@numba.njit(cache=True, inline=inline_in_parallel)
def _mix(v):
    """A 64-bit hash of the integer v (splitmix64's finalizer)."""
    x = np.uint64(v) + np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _fan_sums(tri, n):
    """Per vertex a, the sum (modulo 2^64) of the hashes of b over the sides a-b that leave it, less
    those over the sides b-a that reach it. In a fan that closes round a with its triangles oriented
    one way, each neighbour's side leaves a once and reaches it once: the sum is 0, and each side at
    a has a triangle across it in the other direction. At a vertex on the TIN's edge, or where the
    triangles turn both ways, it is not 0 but by chance (odds 2^-64). Parallel over parts of the
    triangles (one per thread, 65536 triangles at least), each summed apart, then added: the same
    sums for any number of threads."""
    return _fan_sums_kernel(tri, n, max(1, min(numba.get_num_threads(), len(tri) // 65536)))


@kernel(lambda *a: len(a[0]), nogil=True)
def _fan_sums_kernel(tri, n, parts):
    acc = np.zeros((parts, n), np.uint64)
    for c in numba.prange(parts):
        for t in range(c * len(tri) // parts, (c + 1) * len(tri) // parts):
            for k in range(3):
                a, b = tri[t, k], tri[t, (k + 1) % 3]
                acc[c, a] += _mix(b)
                acc[c, b] -= _mix(a)
    out = acc[0].copy()
    for c in range(1, parts):
        out += acc[c]
    return out


@kernel(lambda *a: len(a[2]) + len(a[16]), nogil=True)
def _footprint_kernel(xy, z, tri, breaks, order, start, longs, r0, r1, r1o, X0, ax, Y0, ey, rows, cols, lo, hi, S):
    nstrip = (rows + _STRIP - 1) // _STRIP
    for s in numba.prange(nstrip):
        R0 = s * _STRIP
        R1 = min(rows, R0 + _STRIP)
        P, U, V = np.empty((6, 3)), np.empty(6), np.empty(6)
        a0, a1 = start[max(0, R0 - _LONG)], start[R1]
        for ii in range(a0, a1 + len(longs)):  # the short triangles, then the long ones: one call site
            if ii < a1:
                if r1o[ii] < R0:
                    continue
                t = order[ii]
            else:
                t = longs[ii - a1]
                if r1[t] < R0 or r0[t] >= R1:
                    continue
            _footprint_element(xy, z, tri, breaks, t, R0, R1, X0, ax, Y0, ey, rows, cols, lo, hi, P, U, V, S)
