"""The grid from the triangles.

Section "The Grid from Triangles": "The computation of the grid values from
the triangles, if these are considered planar, is a simple operation". Each
cell takes the plane of the triangle that contains its centre (GDAL's
convention: values are for cell centres). The rasterizer is a compiled numba
kernel, parallel over strips of rows; a cell on an edge shared by two
triangles gets the same value from both, and the order in which triangles are
visited is fixed, so the result does not depend on the number of threads.

:func:`enforce_drainage` then removes the closed depressions that sampling
at cell centres makes in valleys narrower than a cell (the TIN itself has
none outside its depression faces), within the range of the TIN over each
cell and the levels of the cell's face.
"""
from __future__ import annotations

import logging
import time

import numba
import numpy as np
from affine import Affine

from ._sorting import group
from .gridspec import NODATA, Grid, GridSpec, spec_from_bounds

__all__ = ["GridSpec", "Grid", "rasterize", "grid_tin", "spec_from_bounds", "enforce_drainage", "fit_to_contours",
           "cell_range", "NODATA"]

log = logging.getLogger(__name__)

_STRIP = 32
#: Triangles spanning this many rows or more are "long" (those beyond the frame): each strip visits them
#: all, instead of every triangle that starts up to that many rows before it.
_LONG = 64
#: Damping of :func:`fit_to_contours` (changes against misfit; the bilinear weights sum to 1).
FIT_DAMP = 0.1
#: Most pairs of equations sharing a cell (the sum over the cells of the square of the number of contour
#: vertices that lean on each; at least the nonzeros of ``AA'``) for which :func:`fit_to_contours` solves
#: its dual system (one unknown per vertex) directly, as it always did. SuperLU's factors of the dual grow
#: much faster than the pairs: jacksboro's 20 m contours on its 30 m grid, 5.3 M pairs: 23 M factor
#: nonzeros, 0.6 GB; densified to 60, 40, 30 m: 6.8 M pairs, 1.7 GB; 15 M, 3.9 GB; 27 M, 7.3 GB, 35 s;
#: to 10 m, 242 M pairs: SuperLU out of memory past 6 GB, then a segmentation fault, which no handler
#: catches (scipy 1.17; scipy issue 24445). The eval cases have 0.05 to 5.3 M. The bound keeps the dual
#: to about 2 GB; beyond it the same solution comes from the primal system (:data:`FIT_DIRECT_CELLS`),
#: whose size is the cells', whatever the density of the vertices.
FIT_DUAL_PAIRS = 8_000_000
#: Most cells in one direct factorization of the primal system ``(A'A + damp^2 I) dz = A'r`` (at most 9
#: nonzeros a row, one per neighbouring cell). Its connected components (cells coupled through a vertex)
#: are independent: they are packed into batches of at most this many cells, each factorized on its own
#: (SuperLU, minimum degree ordering of the symmetric matrix), and a component larger than this is solved
#: by conjugate gradients (:data:`FIT_CG_RTOL`). Measured on grids every cell of which is used (1.5
#: vertices a cell, the worst case): 250 k cells 1.9 s, 0.4 GB; 490 k 4.3 s, 0.8 GB; 1 M 14 s, 1.9 GB
#: (a tile with its halo holds 4.7 M).
FIT_DIRECT_CELLS = 500_000
#: Relative residual ``||A'r - (A'A + damp^2 I) dz|| / ||A'r||`` at which the conjugate gradients of
#: the primal system stop: on jacksboro's contours densified to 10 m (132 k cells, 247 iterations), 1.5e-8 m from the
#: direct solution at most, far below a float32 grid's resolution.
FIT_CG_RTOL = 1e-12
#: Iterations after which the conjugate gradients give up (with a warning, keeping what they reached):
#: Jacobi-preconditioned, they took 118 and 247 on jacksboro's clean and densified contours.
FIT_CG_MAXITER = 20_000


@numba.njit(cache=True, parallel=True, nogil=True)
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


def _strips(xy, tri, Y0, ey, rows):
    """The triangles in strip order, for :func:`_raster_kernel` and :func:`_footprint_kernel` (one
    order serves both; each finds its own rows of a triangle): the rows of each triangle's cells
    (:func:`_row_spans`), and of those that reach the grid the short ones (at most ``_LONG`` rows)
    in order of first row (a counting sort: the triangles' own order within a row) with each row's
    start, and the long ones. ``xy`` float64 and ``tri`` int64, C-contiguous."""
    r0, r1 = np.empty(len(tri), np.int64), np.empty(len(tri), np.int64)
    _row_spans(xy, tri, Y0, ey, rows, r0, r1)
    reach = r0 >= 0
    long = reach & (r1 - r0 >= _LONG)
    short = np.flatnonzero(reach & ~long)
    o, start = group(r0[short], rows)
    order = short[o]
    return dict(r0=r0, r1=r1, order=order, start=start, longs=np.flatnonzero(long), r0o=r0[order], r1o=r1[order])


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
def _raster_element(xy, z, tri, breaks, t, i0, i1, X0, ax, Y0, ey, cols, out, P):
    """Triangle t (its four with breaks, :func:`_piece_value`) at the cell centres of rows i0..i1 it
    holds."""
    n = _nodes(xy, z, tri, breaks, t, P)
    x1, y1, x2, y2, x3, y3 = P[0, 0], P[0, 1], P[1, 0], P[1, 1], P[2, 0], P[2, 1]
    d = (y2 - y3) * (x1 - x3) + (x3 - x2) * (y1 - y3)
    if d == 0.0:
        return
    eps = 1e-9
    va, vb, vc = (y1 - Y0) / ey, (y2 - Y0) / ey, (y3 - Y0) / ey  # the rows of its centres
    i0 = max(i0, int(np.ceil(min(va, vb, vc) - 0.5 - eps)))
    i1 = min(i1, int(np.floor(max(va, vb, vc) - 0.5 + eps)))
    j0 = max(0, int(np.ceil((min(x1, x2, x3) - X0) / ax - 0.5 - eps)))
    j1 = min(cols - 1, int(np.floor((max(x1, x2, x3) - X0) / ax - 0.5 + eps)))
    a1, b1, a2, b2 = (y2 - y3) / d, (x3 - x2) / d, (y3 - y1) / d, (x1 - x3) / d
    for i in range(i0, i1 + 1):
        py = Y0 + ey * (i + 0.5)
        for j in range(j0, j1 + 1):
            px = X0 + ax * (j + 0.5)
            l1 = a1 * (px - x3) + b1 * (py - y3)
            l2 = a2 * (px - x3) + b2 * (py - y3)
            l3 = 1.0 - l1 - l2
            if l1 >= -eps and l2 >= -eps and l3 >= -eps:
                out[i, j] = _piece_value(P, n, l1, l2, l3)


@numba.njit(cache=True, parallel=True, nogil=True)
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


def _breaks_arg(breaks, m):
    """``breaks`` for the kernels: (m, 3) float64, or (0, 3) for none."""
    if breaks is None:
        return np.empty((0, 3))
    breaks = np.ascontiguousarray(breaks, dtype=np.float64)
    if breaks.shape != (m, 3):
        raise ValueError(f"breaks must have one row of three per triangle, not shape {breaks.shape}")
    return breaks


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
    return _rasterize(xy, z, tri, _breaks_arg(breaks, len(tri)), X0, t.a, Y0, t.e, out,
                      _strips(xy, tri, Y0, t.e, rows))


def _rasterize(xy, z, tri, br, X0, ax, Y0, ey, out, strips):
    """:func:`rasterize` in the coordinates of X0, Y0, with the triangles' strip order (:func:`_strips`)."""
    if len(tri):
        k = strips
        _raster_kernel(xy, np.ascontiguousarray(z, dtype=np.float64), tri, br, k["order"], k["start"], k["longs"],
                       k["r0"], k["r1"], k["r0o"], k["r1o"], X0, ax, Y0, ey, out)
    return out


def grid_tin(tin, like=None, *, transform=None, shape=None, crs=None, resolution=None, bounds=None,
             fit_contours=True, drainage=True) -> Grid:
    """Grid a :class:`~contourdtm.tin.TIN`.

    Give one of: ``like`` (a :class:`GridSpec`, or a path to a raster whose
    CRS, transform and shape are taken), ``transform`` and ``shape``, or
    ``resolution`` (with optional ``bounds``, default the TIN's bounds).

    Each cell takes the TIN at its centre; then, by default, the cells next
    to the contours are adjusted so that the grid replicates them
    (:func:`fit_to_contours`), spot heights are burnt in, and the closed
    depressions that sampling makes are drained (:func:`enforce_drainage`).
    Every change keeps a cell within the range of the TIN over the cell's
    square and within the levels of its face (:func:`cell_range`).

    A grid larger than :data:`contourdtm.tiles.TILE` cells a side is computed
    tile by tile (:func:`contourdtm.tiles.grid_tiles`, which also yields the
    tiles one by one, for a writer) and assembled here.

    Parameters
    ----------
    fit_contours, drainage : bool
        The two adjustments (both off: the TIN sampled at cell centres).

    Returns
    -------
    Grid
    """
    if like is not None:
        if isinstance(like, GridSpec):
            spec = like
        else:
            from .io import read_grid_spec
            spec = read_grid_spec(like)
    elif transform is not None:
        spec = GridSpec(Affine(*tuple(transform)[:6]), tuple(shape), crs if crs is not None else tin.crs)
    elif resolution is not None:
        spec = spec_from_bounds(bounds if bounds is not None else tin.bounds, resolution,
                                crs if crs is not None else tin.crs)
    else:
        raise ValueError("give like=, transform= and shape=, or resolution=")
    from .tiles import TILE, grid_tiles

    if max(spec.shape) <= TILE:
        return _grid_whole(tin, spec, fit_contours, drainage)
    vals = np.empty(spec.shape)
    for (r, c, nr, nc), v in grid_tiles(tin, spec, fit_contours=fit_contours, drainage=drainage):
        vals[r:r + nr, c:c + nc] = v
    return Grid(values=vals, spec=spec)


def _grid_whole(tin, spec, fit_contours=True, drainage=True) -> Grid:
    """:func:`grid_tin` of one window, computed whole."""
    return _drained(tin, *_sampled(tin, spec, fit_contours, drainage), drainage)


def _drained(tin, grid, ranges, drainage=True) -> Grid:
    """The second part of :func:`_grid_whole`: the drainage, of serial kernels that let the GIL go
    (:func:`contourdtm.tiles.grid_tiles` runs it beside the next tile's first part)."""
    return enforce_drainage(grid, tin, ranges=ranges) if drainage else grid


def _sampled(tin, spec, fit_contours=True, drainage=True):
    """The first part of :func:`_grid_whole`: the TIN sampled at the cell centres, fitted to the
    contours, with the spots burnt in (a :class:`Grid`), and the cell ranges (:func:`cell_range`; None
    without the fit and the drainage)."""
    import concurrent.futures

    xy = np.ascontiguousarray(tin.xy, dtype=np.float64)
    tri = np.ascontiguousarray(tin.triangles, dtype=np.int64)
    t = spec.transform
    X0, Y0 = t.c - tin.origin[0], t.f - tin.origin[1]
    strips = _strips(xy, tri, Y0, t.e, spec.shape[0])  # one order for the rasterizer and the footprints
    vals = _rasterize(xy, tin.z, tri, _breaks_arg(tin.breaks, len(tri)), X0, t.a, Y0, t.e, np.full(spec.shape, np.nan),
                      strips)
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        # the fit's solve (serial, the GIL let go) beside the cell ranges (the kernels let it go too)
        n = tin.n_input
        fit = ex.submit(_fit_changes, vals, spec, tin.xy[:n] + tin.origin, tin.z[:n]) if fit_contours else None
        ranges = cell_range(tin, spec, strips=strips) if (fit_contours or drainage) else None
        if fit is not None:
            vals = _with_changes(vals, *fit.result(), bounds=ranges[:2])
    _burn_spots(vals, spec, tin)
    return Grid(values=vals, spec=spec), ranges


def _burn_spots(vals, spec, tin):
    """The cell that holds a spot height takes its value (section "Tops and
    Depressions": the surface is given there), unless a contour passes between
    the spot height and the cell's centre (the centre is then in another face,
    and keeps the TIN's value). A cell holds the TIN's value at its centre
    otherwise: a summit spot height off a cell centre would be shaved by up to
    the slope times half a cell diagonal. Of several spot heights in one
    cell, the one nearest the cell's centre wins."""
    from scipy.spatial import cKDTree

    from .tin import SPOT_VERTEX

    sp = np.flatnonzero(tin.vertex_kind == SPOT_VERTEX)
    if not len(sp):
        return
    xy = tin.xy[sp] + tin.origin
    col, row = ~spec.transform @ (xy[:, 0], xy[:, 1])
    c, r = np.floor(col).astype(np.int64), np.floor(row).astype(np.int64)
    ny, nx = spec.shape
    inside = (r >= 0) & (r < ny) & (c >= 0) & (c < nx)
    centre = np.column_stack(spec.transform @ (c + 0.5, r + 0.5)) - tin.origin
    seg = tin.faces.seg
    if len(seg) and inside.any():
        p, q = tin.faces.points[seg[:, 0]], tin.faces.points[seg[:, 1]]
        ln = np.hypot(*(q - p).T)
        # the map's segments (the long ones are the contours' continuations far beyond it)
        short = np.flatnonzero(ln < 4 * np.hypot(*spec.resolution))
        rad = np.hypot(*(centre - tin.xy[sp]).T).max() + 0.5 * (ln[short].max() if len(short) else 0.0)
        for k, cand in enumerate(cKDTree(0.5 * (p + q)[short]).query_ball_point(tin.xy[sp], rad)):
            j = short[cand]
            if len(j) and _crosses(tin.xy[sp[k]], centre[k], p[j], q[j]).any():
                inside[k] = False
    off = np.hypot(col - c - 0.5, row - r - 0.5)
    order = np.lexsort((sp, -off))  # farthest from the centre first: the nearest writes last
    order = order[inside[order]]
    vals[r[order], c[order]] = tin.z[sp[order]]


def _crosses(a, b, p, q):
    """Whether segment a-b meets segments p-q (touching counts)."""
    def orient(o, u, v):
        return np.sign((u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) -
                       (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0]))

    a, b = np.broadcast_to(a, p.shape), np.broadcast_to(b, p.shape)
    return (orient(a, b, p) * orient(a, b, q) <= 0) & (orient(p, q, a) * orient(p, q, b) <= 0)


# --------------------------------------------------------------------------- drainage

def enforce_drainage(grid: Grid, tin, *, keep: str = "faces", report: bool = False, ranges=None):
    """Remove the closed depressions that sampling the TIN at cell centres makes.

    The TIN has no pit outside its depression faces (closed contours with
    the lower side inside), but its values at cell centres can have one: in
    a valley narrower than a cell the crease of the valley floor runs
    between the centres, which sample its side slopes, so a cell downstream
    can be higher than one upstream. Each such depression is drained by one
    of two changes, both within the values the TIN takes inside the cells
    changed:

    * **carving** (the default): the cells on a drainage path out of the
      depression are lowered to the depression's level (stream burning /
      breaching). The path follows the TIN's own drainage: every cell may be
      lowered down to ``B``, the minimum of the TIN over the cell's square
      (kept within the levels of the face that holds the cell's centre);
      ``B`` has no pit wherever the TIN has none, and the paths are those of
      a priority flood on ``B``, each cell draining to its lowest neighbour
      (by value) among those already flooded, so that ``B`` never rises
      along a path and no cell goes below its ``B``;
    * **filling**: the cells of the depression are raised to its spill
      level, only where that stays below ``U``, the maximum of the TIN over
      each cell's square (within the face's levels), and only where it
      replicates the contours better than carving (the summed squared misfit
      of the grid, bilinearly sampled at the contour vertices near the
      changed cells, is smaller), or as well with a smaller change (summed
      squares).

    Cells whose centre lies in a depression face, and the cells that hold
    the axis of a depression face that holds no cell centre (a depression
    smaller than a cell), are outlets: real depressions stay. So are the
    grid's border and the cells next to nodata (as for a priority flood),
    and cells that hold a spot height keep its value. A depression that
    cannot be drained within these bounds (a sliver of a band narrower than
    a cell, between cells of the next band) stays as it is; ``report``
    counts its cells.

    Parameters
    ----------
    grid : Grid
        The grid of ``tin`` (:func:`grid_tin`).
    tin : TIN
        The TIN it was computed from.
    keep : {"faces", "grid"}
        Which depression faces are outlets: all of them (``"faces"``), or
        only those that are still a pit of ``B`` at the grid's resolution
        (``"grid"``): a depression contour smaller than a cell next to a
        lower face of its own level (where the contours leave open whether
        the two connect) then drains like any other depression.
    report : bool
        Also return a dict of counts.
    ranges : tuple, optional
        :func:`cell_range` of ``tin`` on this grid, if already computed.

    Returns
    -------
    Grid
        A new grid; with ``report``, ``(grid, dict)``: ``depressions`` (the
        8-connected depressed regions of the input that can be drained, of
        any depth), of which ``carved`` / ``filled``,
        ``lowered`` / ``raised`` (cells), ``max_lowering`` / ``max_raising``
        (map units), ``residual_cells`` (depressed cells left, none drainable
        within the bounds), ``seconds``.
    """
    if keep not in ("faces", "grid"):
        raise ValueError(f"keep must be 'faces' or 'grid', not {keep!r}")
    t0 = time.perf_counter()
    spec = grid.spec
    V = np.asarray(grid.values, dtype=np.float64)
    rows, cols = spec.shape
    valid = np.isfinite(V)
    stats = dict(depressions=0, carved=0, filled=0, lowered=0, raised=0, max_lowering=0.0, max_raising=0.0,
                 residual_cells=0, seconds=0.0)
    if not valid.any():
        out = Grid(values=V.copy(), spec=spec)
        return (out, stats) if report else out
    t = spec.transform
    X0, Y0 = t.c - tin.origin[0], t.f - tin.origin[1]
    B, U, dep = ranges if ranges is not None else cell_range(tin, spec)
    spot = _spot_cells(tin, spec, V, X0, Y0)
    B = np.where(valid, np.where(spot, V, np.minimum(B, V)), np.nan)
    U = np.where(spot, V, np.maximum(U, V))
    if keep == "grid":
        dep &= _fill(B, _outlets(valid, np.zeros(V.shape, np.bool_))) > B
    guide = np.where(valid, V, np.inf)
    outlet = _outlets(valid, dep)
    FB, FV = _fills((B, outlet), (V, outlet))
    tree = _flood_tree(FB, guide, outlet)  # the paths of the carving: a priority flood on B
    # depressed cells that can drain without going below B (FB: the lowest level B lets them drain at)
    depressed = valid & (FV > V) & (FB <= V)
    lab, nreg = _label8(depressed)
    stats["depressions"] = int(nreg)
    V1 = V
    if nreg:
        flat = lab.ravel()
        cells = np.flatnonzero(flat)
        cells = cells[np.argsort(flat[cells], kind="stable")]
        start = np.searchsorted(flat[cells], np.arange(1, nreg + 2))
        cost = _option_costs(cells, start, tree, guide.ravel(), depressed.ravel(),
                             np.where(valid, FV, np.inf).ravel(), *_vertex_support(tin, spec), cols)
        feasible = ~_any_per_label(lab, FV > U, nreg)[1:]
        # fill where it replicates the contours better, or as well with a smaller change
        eps = 1e-9 * (1.0 + np.abs(cost[:, 1]))
        tie = np.abs(cost[:, 3] - cost[:, 1]) <= eps
        better = (cost[:, 3] < cost[:, 1] - eps) | (tie & (cost[:, 2] < cost[:, 0]))
        fill = np.r_[False, feasible & better]
        stats["filled"] = int(fill.sum())
        stats["carved"] = int(nreg - fill.sum())
        V1 = np.where(fill[lab], FV, V)
        # FV stays the filled surface of V1: filling is monotone and idempotent, and V <= V1 <= FV, so
        # fill(V) <= fill(V1) <= fill(FV) = fill(V) (the same outlets; the values are copies, not sums)
        depressed = valid & (FV > V1) & (FB <= V1)
    W = _carve(tree, V1, V, B, valid, depressed)
    d = W - V
    stats.update(lowered=int((d < 0).sum()), raised=int((d > 0).sum()),
                 max_lowering=float(max(0.0, -np.nanmin(d))), max_raising=float(max(0.0, np.nanmax(d))))
    if report or log.isEnabledFor(logging.INFO):
        FW = _fill(W, outlet)
        stats["residual_cells"] = int((valid & (FW > W)).sum())
    stats["seconds"] = time.perf_counter() - t0
    log.info("drainage: %d depressions, %d carved, %d filled (%d cells lowered, by %.3g at most; %d raised, by %.3g "
             "at most), %d cells left depressed, %.2f s", stats["depressions"], stats["carved"], stats["filled"],
             stats["lowered"], stats["max_lowering"], stats["raised"], stats["max_raising"],
             stats["residual_cells"], stats["seconds"])
    out = Grid(values=W, spec=spec)
    return (out, stats) if report else out


def _fills(*args):
    """:func:`_fill` of each argument tuple, in threads (the kernel releases the GIL)."""
    import concurrent.futures
    with concurrent.futures.ThreadPoolExecutor(len(args)) as ex:
        return [f.result() for f in [ex.submit(_fill, *a) for a in args]]


def _label8(mask):
    from scipy import ndimage
    return ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))


# --------------------------------------------------------------------------- replication

def fit_to_contours(values, spec: GridSpec, xy, levels, *, damp: float = FIT_DAMP, bounds=None):
    """Adjust the cells next to the contours so that the grid, read the way
    GIS software reads a grid (bilinear interpolation between cell centres),
    gives back every contour vertex at its level.

    The paper's first test of a DTM is that it replicates its source contours
    (section "Quality control"). Sampled at cell centres, a TIN that bends at
    a contour (the bands on either side have different slopes) does not: the
    bilinear value at the contour is off by up to a quarter of the cell size
    times the change of slope. Here every contour vertex inside the grid of
    centres gives one equation (the bilinear weights of its four cells, its
    level), and the changes ``dz`` of the cell values solve

        min ||A dz - r||^2 + damp^2 ||dz||^2,    r = levels - A values

    (damped least squares, solved exactly through the normal equations of
    its dual, ``dz = A'y`` with ``(AA' + damp^2 I) y = r``, sparse and
    positive definite, by scipy's SuperLU; the same solution as
    ``(A'A + damp^2 I) dz = A'r``, since ``A'(AA' + damp^2 I) =
    (A'A + damp^2 I)A'``, with one unknown per equation instead of one per
    cell it uses: on a tile of ``benchmarks/speed.py``'s 1e6 terrain, 0.27 M
    against 0.94 M unknowns, 0.2 s against 0.9 s, the two 9e-15 m apart;
    LSQR to 1e-10 was 3.5x slower still): the smallest changes that replicate
    the contours, confined to the cells around them (a cell no vertex uses
    keeps its value). Where contours are closer than a cell the equations
    conflict and are met in the least-squares sense. Where vertices are
    many times denser than the cells (the dual's factors grow with the
    square of the vertices a cell, :data:`FIT_DUAL_PAIRS`), the same
    solution comes from the primal system, one unknown per cell, component
    by component (:func:`_fit_primal`). The result is clipped
    to ``bounds`` (per-cell lower and upper limits: the levels of the face
    that holds the cell's centre; see :func:`cell_range`).

    Parameters
    ----------
    values : ndarray (rows, cols)
        The grid (NaN: nodata, left alone, and no equation uses it).
    spec : GridSpec
    xy : ndarray (n, 2)
        The contour vertices, map coordinates.
    levels : ndarray (n,)
        Their levels.
    damp : float
        Weight of the changes against the misfit (the equations' weights sum
        to 1); must be positive (the normal equations are then regular).
    bounds : (ndarray, ndarray), optional
        Lower and upper limits per cell.

    Returns
    -------
    ndarray
        The adjusted grid (a new array).
    """
    return _with_changes(values, *_fit_changes(values, spec, xy, levels, damp), bounds=bounds)


def _with_changes(values, used, z, bounds=None):
    """A copy of ``values`` with the cells ``used`` (flat indices) set to ``z``, clipped to ``bounds``
    (per-cell lower and upper limits)."""
    out = values.copy()
    if bounds is not None:
        z = np.clip(z, bounds[0].ravel()[used], bounds[1].ravel()[used])
    out.ravel()[used] = z
    return out


def _fit_changes(values, spec: GridSpec, xy, levels, damp: float = FIT_DAMP):
    """:func:`fit_to_contours` before the bounds: the cells it changes (flat indices) and their new
    values. Pure numpy and scipy (SuperLU lets the GIL go): it runs in a thread beside the numba
    kernels of :func:`cell_range` (see :func:`_grid_whole`)."""
    import scipy.sparse as sp

    rows, cols = values.shape
    none = np.zeros(0, np.int64), np.zeros(0)
    xy, lv = np.asarray(xy, dtype=np.float64).reshape(-1, 2), np.asarray(levels, dtype=np.float64)
    if rows < 2 or cols < 2 or len(lv) == 0:
        return none
    k, r0, c0, fr, fc = _bilinear_support(spec, xy)
    lv = lv[k]
    cells = np.column_stack([r0 * cols + c0, r0 * cols + c0 + 1, (r0 + 1) * cols + c0, (r0 + 1) * cols + c0 + 1])
    w = np.column_stack([(1 - fc) * (1 - fr), fc * (1 - fr), (1 - fc) * fr, fc * fr])
    flat = values.ravel()
    fv = flat[cells]
    # the four columns one by one (numpy reduces an (n, 4) array along its rows slowly; the same sums)
    use = np.isfinite(fv[:, 0]) & np.isfinite(fv[:, 1]) & np.isfinite(fv[:, 2]) & np.isfinite(fv[:, 3])
    cells, w, lv, fv = cells[use], w[use], lv[use], fv[use]
    if not len(lv):
        return none
    # unknowns: only the cells some equation uses (np.unique with its inverse, by a table of the cells)
    mark = np.zeros(rows * cols, bool)
    mark[cells.ravel()] = True
    used = np.flatnonzero(mark)
    renum = np.empty(rows * cols, np.int64)
    renum[used] = np.arange(len(used))
    a = sp.csr_matrix((w.ravel(), (np.repeat(np.arange(len(lv)), 4), renum[cells.ravel()])),
                      shape=(len(lv), len(used)))
    del mark, renum
    r = lv - (fv[:, 0] * w[:, 0] + fv[:, 1] * w[:, 1] + fv[:, 2] * w[:, 2] + fv[:, 3] * w[:, 3])
    if not damp > 0:
        raise ValueError(f"damp must be positive, not {damp!r}")
    return used, flat[used] + _fit_solve(a, r, damp)


def _fit_solve(a, r, damp):
    """The changes ``dz`` of :func:`fit_to_contours`: ``min ||A dz - r||^2 +
    damp^2 ||dz||^2``, by the dual system ``(AA' + damp^2 I) y = r``,
    ``dz = A'y`` (SuperLU), while it has at most :data:`FIT_DUAL_PAIRS`
    pairs of equations sharing a cell; else by the primal system (the same
    solution, :func:`_fit_primal`).

    The dual is decided on before anything is factorized: its fill grows
    with the square of the vertices a cell (every two vertices that lean on
    a cell are coupled), and SuperLU, out of memory, ends the process. A
    MemoryError on either path names the contour fit and its unknowns.
    """
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    m, n = a.shape
    uses = np.bincount(a.indices, minlength=n).astype(np.int64)  # equations per cell
    pairs = int(uses @ uses)
    dual = pairs <= FIT_DUAL_PAIRS
    try:
        if dual:
            return a.T @ spsolve((a @ a.T + damp ** 2 * sp.identity(m, format="csr")).tocsc(), r)
        log.info("contour fit: %d equations, %d pairs of them on shared cells (more than %d): solved for "
                 "its %d cells instead", m, pairs, FIT_DUAL_PAIRS, n)
        return _fit_primal(a, r, damp)
    except MemoryError as e:
        raise MemoryError(f"out of memory in the contour fit ({m if dual else n} unknowns); try a smaller "
                          "--tile-size or --no-contour-fit") from e


def _fit_primal(a, r, damp):
    """``(A'A + damp^2 I) dz = A'r``, the normal equations of
    :func:`fit_to_contours`'s damped least squares (the solution of its
    dual, see there), one unknown per cell: symmetric positive definite, at
    most 9 nonzeros a row whatever the density of the vertices.

    The cells coupled through vertices fall into connected components that
    are independent systems: those up to :data:`FIT_DIRECT_CELLS` cells are
    packed into batches of at most that many, each one factorized (exact;
    fill never crosses components, so a batch costs what its components
    do); a larger one is solved by conjugate gradients (:func:`_pcg`, to
    :data:`FIT_CG_RTOL`).
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse.linalg import splu

    n = a.shape[1]
    at = a.T.tocsr()
    nm = (at @ a + damp ** 2 * sp.identity(n, format="csr")).tocsr()
    b = at @ r
    del at
    ncomp, label = connected_components(nm, directed=False)
    size = np.bincount(label, minlength=ncomp)
    batch = np.empty(ncomp, np.int64)
    k, filled = 0, 0
    for c in range(ncomp):  # greedy, in label order; a component too large for a batch is alone in its own
        if filled and filled + size[c] > FIT_DIRECT_CELLS:
            k, filled = k + 1, 0
        batch[c], filled = k, filled + size[c]
    of_cell = batch[label]
    order = np.argsort(of_cell, kind="stable")
    ends = np.cumsum(np.bincount(of_cell, minlength=k + 1))
    dz = np.zeros(n)
    iterative = 0
    for idx in np.split(order, ends[:-1]):
        sub = nm[idx][:, idx]
        if len(idx) <= FIT_DIRECT_CELLS:
            # symmetric positive definite: no pivoting needed; minimum degree on the matrix's own graph
            lu = splu(sub.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options=dict(SymmetricMode=True))
            dz[idx] = lu.solve(b[idx])
            del lu
        else:
            dz[idx] = _pcg(sub, b[idx], FIT_CG_RTOL, FIT_CG_MAXITER)
            iterative += len(idx)
    log.info("contour fit: %d cells in %d components, %d batches, %d cells by conjugate gradients", n, ncomp,
             k + 1, iterative)
    return dz


def _pcg(m, b, rtol, maxiter):
    """Conjugate gradients with the Jacobi preconditioner (Saad, "Iterative
    Methods for Sparse Linear Systems", algorithm 9.1, ``M = diag(m)``) for
    the symmetric positive definite ``m x = b``, from ``x = 0``, until
    ``||b - m x|| <= rtol ||b||``. Past ``maxiter`` iterations a warning,
    and the last iterate. (scipy's ``cg`` names its tolerance ``tol`` or
    ``rtol`` depending on its version.)"""
    dinv = 1.0 / m.diagonal()
    x = np.zeros_like(b)
    res = b.copy()
    stop = rtol * np.linalg.norm(b)
    if not np.linalg.norm(res) > stop:
        return x
    z = dinv * res
    p = z.copy()
    rz = res @ z
    for it in range(maxiter):
        q = m @ p
        alpha = rz / (p @ q)
        x += alpha * p
        res -= alpha * q
        if np.linalg.norm(res) <= stop:
            log.debug("contour fit: conjugate gradients, %d unknowns, %d iterations", len(b), it + 1)
            return x
        z = dinv * res
        rz, rz0 = res @ z, rz
        p *= rz / rz0
        p += z
    log.warning("contour fit: conjugate gradients stopped after %d iterations at a relative residual of %.2g "
                "(asked: %.2g)", maxiter, np.linalg.norm(res) / np.linalg.norm(b), rtol)
    return x


def cell_range(tin, spec: GridSpec, strips=None):
    """What a cell may take: the minimum and the maximum of the TIN over the
    cell's square, kept within the levels of the face that holds the cell's
    centre (a cell centred on a contour: its level); and the depression
    outlets (see :func:`enforce_drainage`). ``strips``: the triangles' strip
    order, if made already (``_strips``).

    Returns
    -------
    (ndarray, ndarray, ndarray of bool), each of ``spec.shape``
    """
    import concurrent.futures

    rows, cols = spec.shape
    t = spec.transform
    X0, Y0 = t.c - tin.origin[0], t.f - tin.origin[1]
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        # the faces' bounds and the centres on contours (serial kernels that let the GIL go) beside the
        # footprints (a parallel one)
        faces = ex.submit(lambda: (_cell_bounds(tin, spec, X0, Y0), _centres_on_contours(tin, spec)))
        fmin, fmax = _footprint_range(np.ascontiguousarray(tin.xy, dtype=np.float64),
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
    depression outlets: cells whose centre lies in a depression face, and the cells that hold the axis
    vertices of a depression face that holds no cell centre."""
    from .axis import DEPRESSION, TOP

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
    dep = sign[cf] < 0
    # a depression smaller than a cell, whose face holds no cell centre: the cells that hold its axis
    has_centre = np.zeros(nf + 1, bool)
    has_centre[cf[dep]] = True
    av = (tin.axis_kind == DEPRESSION) & ~has_centre[tin.axis.face]
    if av.any():
        xy = tin.axis.xy[av]
        c = np.floor((xy[:, 0] - X0) / t.a).astype(np.int64)
        r = np.floor((xy[:, 1] - Y0) / t.e).astype(np.int64)
        ok = (c >= 0) & (c < cols) & (r >= 0) & (r < rows)
        dep[r[ok], c[ok]] = True
    return flo[cf], fhi[cf], dep


def _spot_cells(tin, spec, V, X0, Y0):
    """Cells that hold a spot height with its value (see :func:`_burn_spots`)."""
    from .tin import SPOT_VERTEX

    out = np.zeros(spec.shape, bool)
    sp = np.flatnonzero(tin.vertex_kind == SPOT_VERTEX)
    if not len(sp):
        return out
    t = spec.transform
    c = np.floor((tin.xy[sp, 0] - X0) / t.a).astype(np.int64)
    r = np.floor((tin.xy[sp, 1] - Y0) / t.e).astype(np.int64)
    ok = (c >= 0) & (c < spec.shape[1]) & (r >= 0) & (r < spec.shape[0])
    r, c, z = r[ok], c[ok], tin.z[sp[ok]]
    held = V[r, c] == z
    out[r[held], c[held]] = True
    return out


def _vertex_support(tin, spec):
    """The input contour vertices that bilinear interpolation between cell centres reaches, with their
    four cells: (their first cells, ascending, with the vertices in that order (a stable sort), and the
    row, col, row and col fractions and level of each). The vertices that read cell c are those whose
    first cell is c, c - 1, c - cols or c - cols - 1 (a first cell is never in the last column): a
    binary search each, for the few cells the drainage changes, where a table of every cell's vertices
    took 0.13-0.19 s a tile at 1e6 (benchmarks/speed.py)."""
    cols = spec.shape[1]
    n = int(tin.n_input)
    k, r0, c0, fr, fc = _bilinear_support(spec, tin.xy[:n] + tin.origin)
    base = r0 * cols + c0
    o = np.argsort(base, kind="stable")
    return base[o], o, r0, c0, fr, fc, np.ascontiguousarray(tin.z[:n][k], dtype=np.float64)


def _bilinear_support(spec: GridSpec, xy):
    """Of the map points ``xy``, those inside the grid of cell centres (where
    bilinear interpolation reaches them): their indices, the row and column
    of the first of their four cells, and their fractions towards the next
    row and column."""
    rows, cols = spec.shape
    t = spec.transform
    col = (xy[:, 0] - t.c) / t.a - 0.5
    row = (xy[:, 1] - t.f) / t.e - 0.5
    ok = (col >= 0) & (row >= 0) & (col <= cols - 1) & (row <= rows - 1) & (rows > 1) & (cols > 1)
    k = np.flatnonzero(ok)
    c0 = np.minimum(np.floor(col[k]).astype(np.int64), cols - 2)
    r0 = np.minimum(np.floor(row[k]).astype(np.int64), rows - 2)
    return k, r0, c0, row[k] - r0, col[k] - c0


@numba.njit(cache=True, nogil=True)
def _locate(xy, tri, X0, ax, Y0, ey, rows, cols):
    """Index of the triangle that holds each cell centre (-1: none; the last one on a shared edge)."""
    out = np.full(rows * cols, -1, np.int64)
    for t in range(len(tri)):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        x1, y1, x2, y2, x3, y3 = xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1]
        d = (y2 - y3) * (x1 - x3) + (x3 - x2) * (y1 - y3)
        if d == 0.0:
            continue
        u0 = (min(x1, x2, x3) - X0) / ax - 0.5
        u1 = (max(x1, x2, x3) - X0) / ax - 0.5
        va, vb, vc = (y1 - Y0) / ey - 0.5, (y2 - Y0) / ey - 0.5, (y3 - Y0) / ey - 0.5
        j0 = max(int(np.ceil(u0 - 1e-9)), 0)
        j1 = min(int(np.floor(u1 + 1e-9)), cols - 1)
        i0 = max(int(np.ceil(min(va, vb, vc) - 1e-9)), 0)
        i1 = min(int(np.floor(max(va, vb, vc) + 1e-9)), rows - 1)
        a1, b1, a2, b2 = (y2 - y3) / d, (x3 - x2) / d, (y3 - y1) / d, (x1 - x3) / d
        for i in range(i0, i1 + 1):
            py = Y0 + ey * (i + 0.5)
            for j in range(j0, j1 + 1):
                px = X0 + ax * (j + 0.5)
                l1 = a1 * (px - x3) + b1 * (py - y3)
                l2 = a2 * (px - x3) + b2 * (py - y3)
                if l1 >= -1e-9 and l2 >= -1e-9 and 1.0 - l1 - l2 >= -1e-9:
                    out[i * cols + j] = t
    return out


@numba.njit(cache=True, inline="always")
def _widen(lo, hi, R0, R1, cols, i, j, v):
    if R0 <= i < R1 and 0 <= j < cols:
        k = i * cols + j
        if v < lo[k]:
            lo[k] = v
        if v > hi[k]:
            hi[k] = v


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
def _footprint_segment(R0, R1, cols, lo, hi, ua, va, za, ub, vb, zb):
    """A straight segment's crossings of the cell edges, over the cells of rows R0..R1-1 (see
    :func:`_footprint_range`): its ends' column and row coordinates u, v (of the cell edges) and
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


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, parallel=True, nogil=True)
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


@numba.njit(cache=True, parallel=True, nogil=True)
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


def _footprint_range(xy, z, tri, X0, ax, Y0, ey, rows, cols, breaks=None, strips=None):
    """Minimum and maximum of the TIN over each cell's square (flat arrays, +inf / -inf where no
    triangle reaches).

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
    by inverses, 2.99 -> 2.65 s."""
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    tri = np.ascontiguousarray(tri, dtype=np.int64)
    br = _breaks_arg(breaks, len(tri))
    lo = np.full(rows * cols, np.inf)
    hi = np.full(rows * cols, -np.inf)
    k = _strips(xy, tri, Y0, ey, rows) if strips is None else strips
    _footprint_kernel(xy, np.ascontiguousarray(z, dtype=np.float64), tri, br, k["order"], k["start"], k["longs"],
                      k["r0"], k["r1"], k["r1o"], X0, ax, Y0, ey, rows, cols, lo, hi, _fan_sums(tri, len(xy)))
    return lo, hi


@numba.njit(cache=True, inline="always")
def _heap_push(hk, hi, n, key, idx):
    """Push (key, idx) on the binary heap of the n items hk[:n], hi[:n], ordered by (key, idx) (the hole
    moves up, the item is written once); returns n + 1."""
    pos = n
    while pos > 0:
        up = (pos - 1) >> 1
        if hk[up] < key or (hk[up] == key and hi[up] < idx):
            break
        hk[pos], hi[pos] = hk[up], hi[up]
        pos = up
    hk[pos], hi[pos] = key, idx
    return n + 1


@numba.njit(cache=True, inline="always")
def _heap_pop(hk, hi, n):
    """The idx of the least item of the heap of n items, removed (n - 1 remain: the hole moves down
    and the last item fills it)."""
    top = hi[0]
    n -= 1
    key, idx = hk[n], hi[n]
    pos = 0
    while True:
        c = 2 * pos + 1
        if c >= n:
            break
        if c + 1 < n and (hk[c + 1] < hk[c] or (hk[c + 1] == hk[c] and hi[c + 1] < hi[c])):
            c += 1
        if key < hk[c] or (key == hk[c] and idx < hi[c]):
            break
        hk[pos], hi[pos] = hk[c], hi[c]
        pos = c
    hk[pos], hi[pos] = key, idx
    return top


@numba.njit(cache=True, nogil=True)
def _outlets(valid, seed):
    """The cells a flood drains from: the valid seed cells, the border and the cells next to nodata."""
    rows, cols = valid.shape
    ok, sd = valid.ravel(), seed.ravel()
    out = np.zeros(rows * cols, np.bool_)
    for i in range(rows * cols):
        if not ok[i]:
            continue
        r, c = i // cols, i % cols
        s = sd[i] or r == 0 or c == 0 or r == rows - 1 or c == cols - 1
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                if not s and not ok[(r + dr) * cols + c + dc]:
                    s = True
        out[i] = s
    return out.reshape(rows, cols)


_DR = np.array([-1, -1, -1, 0, 0, 1, 1, 1])  # the 8 neighbours, row by row
_DC = np.array([-1, 0, 1, -1, 1, -1, 0, 1])


@numba.njit(cache=True, nogil=True)
def _fill(key, outlet):
    """The filled surface of ``key``: the lowest level at which each cell drains (8-connected) to an
    ``outlet`` cell (:func:`_outlets`; NaN cells are skipped), the minimum over the paths of their
    highest cell.

    A cell with a path to an outlet that never rises drains at its own level: those are found first,
    climbing from the outlets (a stack, no order needed). A priority flood (Wang and Liu 2006) then
    fills the rest (the depressions, and the few cells whose every way down runs into one) from the
    cells found round them. At 1e6 contour vertices (benchmarks/speed.py), in a tile of 4.5 M cells,
    2.6 % of the cells of the grid and 0.1 % of those of its lower bound ``B`` are left to the flood;
    each fills in 0.2 s, against 1.7 s with every cell through the heap. The values are the same
    (each is a copy of one of ``key``)."""
    rows, cols = key.shape
    n = rows * cols
    k = key.ravel()
    o = outlet.ravel()
    filled = k.copy()
    done = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    sn = 0
    for i in range(n):
        if np.isnan(k[i]):
            done[i] = True
        elif o[i]:
            done[i] = True
            stack[sn] = i
            sn += 1
    while sn:  # the climb
        sn -= 1
        i = stack[sn]
        r, c = i // cols, i % cols
        inner = 0 < r < rows - 1 and 0 < c < cols - 1
        for q in range(8):
            if inner or (0 <= r + _DR[q] < rows and 0 <= c + _DC[q] < cols):
                j = (r + _DR[q]) * cols + c + _DC[q]
                if not done[j] and k[j] >= k[i]:
                    done[j] = True
                    stack[sn] = j
                    sn += 1
    hk, hi = np.empty(n), np.empty(n, np.int64)  # the flood's heap: the cells round the rest, then the rest
    queued = np.zeros(n, np.bool_)
    hn = 0
    for i in range(n):
        if done[i]:
            continue
        r, c = i // cols, i % cols
        for q in range(8):
            if 0 <= r + _DR[q] < rows and 0 <= c + _DC[q] < cols:
                j = (r + _DR[q]) * cols + c + _DC[q]
                if done[j] and not queued[j] and not np.isnan(k[j]):
                    queued[j] = True
                    hn = _heap_push(hk, hi, hn, k[j], j)
    while hn:
        i = _heap_pop(hk, hi, hn)
        hn -= 1
        r, c = i // cols, i % cols
        for q in range(8):
            if 0 <= r + _DR[q] < rows and 0 <= c + _DC[q] < cols:
                j = (r + _DR[q]) * cols + c + _DC[q]
                if not done[j]:
                    done[j] = True
                    filled[j] = max(k[j], filled[i])
                    hn = _heap_push(hk, hi, hn, filled[j], j)
    return filled.reshape(rows, cols)


@numba.njit(cache=True, nogil=True)
def _rank_flat(tree, i):
    """Number the cells of i's flat (8-connected, of one filled level) in the order a priority flood
    on the filled surface takes them: it reaches the flat at its outlets and its cells next to a lower
    one, and then takes the least cell index of those reached, first."""
    F, g, o, parent, rank, buf, hk, hi, rows, cols = tree
    L = F[i]
    buf[0] = i
    rank[i] = -3  # -3: in the flat, -4: reached
    nb, h = 1, 0
    while h < nb:
        x = buf[h]
        h += 1
        r, c = x // cols, x % cols
        for q in range(8):
            if 0 <= r + _DR[q] < rows and 0 <= c + _DC[q] < cols:
                j = (r + _DR[q]) * cols + c + _DC[q]
                if rank[j] == -1 and F[j] == L:
                    rank[j] = -3
                    buf[nb] = j
                    nb += 1
    hn = 0
    for t in range(nb):
        x = buf[t]
        r, c = x // cols, x % cols
        entry = o[x]
        for q in range(8):
            if not entry and 0 <= r + _DR[q] < rows and 0 <= c + _DC[q] < cols:
                entry = F[(r + _DR[q]) * cols + c + _DC[q]] < L
        if entry:
            rank[x] = -4
            hn = _heap_push(hk, hi, hn, 0.0, x)
    m = 0
    while hn:
        x = _heap_pop(hk, hi, hn)
        hn -= 1
        rank[x] = m
        m += 1
        r, c = x // cols, x % cols
        for q in range(8):
            if 0 <= r + _DR[q] < rows and 0 <= c + _DC[q] < cols:
                j = (r + _DR[q]) * cols + c + _DC[q]
                if rank[j] == -3:
                    rank[j] = -4
                    hn = _heap_push(hk, hi, hn, 0.0, j)


@numba.njit(cache=True, nogil=True)
def _parent(tree, i):
    """Cell i's parent in the tree of a priority flood on the filled surface (-1 for an outlet): among
    its neighbours flooded before it, the one of the lowest ``guide``, the first of them (row by row)
    on a tie. Found when first asked, and kept."""
    F, g, o, parent, rank, buf, hk, hi, rows, cols = tree
    if parent[i] != -2:
        return parent[i]
    if o[i]:
        parent[i] = -1
        return -1
    r, c = i // cols, i % cols
    for sweep in range(2):  # the neighbours below i, then (if one on i's flat could win) the flat's order
        best, p, flat = np.inf, -1, False
        for q in range(8):
            if 0 <= r + _DR[q] < rows and 0 <= c + _DC[q] < cols:
                j = (r + _DR[q]) * cols + c + _DC[q]
                if F[j] < F[i] or (sweep == 1 and F[j] == F[i] and rank[j] < rank[i]):
                    if p < 0 or g[j] < best:
                        best, p = g[j], j
                elif F[j] == F[i] and (p < 0 or g[j] < best):
                    flat = True  # flooded before i, it would be the parent so far
        if not flat or sweep == 1:
            break
        if rank[i] < 0:
            _rank_flat(tree, i)
    parent[i] = p
    return p


def _flood_tree(F, guide, outlet):
    """The lazily found parents of a priority flood on the filled surface ``F`` (see :func:`_parent`)."""
    n = F.size
    return (F.ravel(), guide.ravel(), outlet.ravel(), np.full(n, -2, np.int64), np.full(n, -1, np.int64),
            np.empty(n, np.int64), np.empty(n), np.empty(n, np.int64), *F.shape)


@numba.njit(cache=True, nogil=True)
def _carve(tree, V1, V, B, valid, depressed):
    """The carved grid: each valid cell lowered to M, the lowest value of a depressed cell upstream of
    it along the flood's tree (passed on from a cell to its parent while the cell is depressed or
    lowered by it: a cell that drains at its own value stops it), but not below B:
    ``where(valid, maximum(minimum(V1, M), B), V)``. Walked from each depressed cell, until a value
    as low has passed already."""
    v1, b, val, dep = V1.ravel(), B.ravel(), valid.ravel(), depressed.ravel()
    n = len(v1)
    M = np.full(n, np.inf)
    for s in range(n):
        if not dep[s] or M[s] <= v1[s]:
            continue
        m = v1[s]
        M[s] = m
        x = s
        while dep[x] or m < v1[x]:
            x = _parent(tree, x)
            if x < 0 or M[x] <= m:
                break
            M[x] = m
    W = V.copy().ravel()
    for i in range(n):
        if val[i]:  # V1, B and M are not NaN there
            W[i] = max(min(v1[i], M[i]), b[i])
    return W.reshape(V.shape)


@numba.njit(cache=True, nogil=True)
def _any_per_label(lab, flag, n):
    """Per label 0..n, whether ``flag`` holds in some cell of it."""
    out = np.zeros(n + 1, np.bool_)
    lb, fl = lab.ravel(), flag.ravel()
    for i in range(len(lb)):
        if fl[i]:
            out[lb[i]] = True
    return out


@numba.njit(cache=True, inline="always")
def _readers(vbase, c, cols, q):
    """The positions in ``vbase`` (:func:`_vertex_support`) of the vertices that read cell c through
    their q-th cell (q = 0..3: c is their first cell, the next, the one below, below and next)."""
    b = c - (0, 1, cols, cols + 1)[q]
    lo = np.searchsorted(vbase, b)
    hi = lo
    while hi < len(vbase) and vbase[hi] == b:
        hi += 1
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _misfit_change(cells, vals, n, w, v, vbase, vlist, vr, vc, vfr, vfc, vz, cols, mark):
    """Change of the summed squared misfit at the contour vertices when ``cells[:n]`` take ``vals[:n]``
    (``w``: a scratch copy of ``v``, restored on return)."""
    for k in range(n):
        w[cells[k]] = vals[k]
    d = 0.0
    for k in range(n):
        for r in range(4):
            lo, hi = _readers(vbase, cells[k], cols, r)
            for q in range(lo, hi):
                p = vlist[q]
                if mark[p]:
                    continue
                mark[p] = True
                i = vr[p] * cols + vc[p]
                a, b = vfr[p], vfc[p]
                s1 = (w[i] * (1 - a) * (1 - b) + w[i + 1] * (1 - a) * b + w[i + cols] * a * (1 - b) +
                      w[i + cols + 1] * a * b)
                s0 = (v[i] * (1 - a) * (1 - b) + v[i + 1] * (1 - a) * b + v[i + cols] * a * (1 - b) +
                      v[i + cols + 1] * a * b)
                d += (s1 - vz[p]) ** 2 - (s0 - vz[p]) ** 2
    for k in range(n):
        w[cells[k]] = v[cells[k]]
        for r in range(4):
            lo, hi = _readers(vbase, cells[k], cols, r)
            for q in range(lo, hi):
                mark[vlist[q]] = False
    return d


@numba.njit(cache=True, nogil=True)
def _option_costs(region_cells, region_start, tree, v, depressed, fv, vbase, vlist, vr, vc, vfr, vfc, vz, cols):
    """For each depression (cells ``region_cells[region_start[r]:region_start[r + 1]]``) alone: summed
    squared change and contour-vertex misfit change of carving it (columns 0, 1) and of filling it
    (2, 3)."""
    nreg = len(region_start) - 1
    out = np.zeros((nreg, 4))
    low = np.full(len(v), np.inf)
    touched = np.empty(len(v), np.int64)
    vals = np.empty(len(v))
    w = v.copy()
    mark = np.zeros(len(vz), np.bool_)
    for r in range(nreg):
        nt = 0
        for q in range(region_start[r], region_start[r + 1]):
            s = region_cells[q]
            m = v[s]
            x = _parent(tree, s)
            while x >= 0:
                if v[x] <= m and not depressed[x]:
                    break  # drains at its own value
                if low[x] <= m:
                    break  # carved at least this low from here on already
                if low[x] == np.inf:
                    touched[nt] = x
                    nt += 1
                low[x] = m
                m = min(m, v[x])
                x = _parent(tree, x)
        c = 0.0
        n = 0
        for k in range(nt):
            x = touched[k]
            lx = low[x]
            low[x] = np.inf
            if v[x] > lx:
                c += (v[x] - lx) ** 2
                touched[n] = x
                vals[n] = lx
                n += 1
        out[r, 0] = c
        out[r, 1] = _misfit_change(touched, vals, n, w, v, vbase, vlist, vr, vc, vfr, vfc, vz, cols, mark)
        n = 0
        c = 0.0
        for q in range(region_start[r], region_start[r + 1]):
            s = region_cells[q]
            touched[n] = s
            vals[n] = fv[s]
            c += (fv[s] - v[s]) ** 2
            n += 1
        out[r, 2] = c
        out[r, 3] = _misfit_change(touched, vals, n, w, v, vbase, vlist, vr, vc, vfr, vfc, vz, cols, mark)
    return out
