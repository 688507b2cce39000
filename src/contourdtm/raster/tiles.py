"""The grid, tile by tile.

A grid larger than one tile (:data:`TILE` cells a side) is computed tile by
tile: each tile sees the TIN over itself and a halo of :data:`HALO` cells on
every side (the part of the TIN that reaches that window, :func:`window_tin`),
is gridded as :func:`contourdtm.raster.gridding.grid_tin` grids a whole grid
(:func:`contourdtm.raster.window.grid_whole`), and keeps its core. The contour
fit and the drainage of :func:`~contourdtm.raster.gridding.grid_tin`
are local (the fit's changes are confined to the cells next to the contours;
the depressions that sampling makes are a few cells wide), so the halo holds
what they need (the fit's damping is chosen once, on one window, for all tiles:
:func:`_fit_damping`); their result is defined by this fixed tiling, which does not
depend on the memory budget, the number of processes or the scheduler: the
same input gives the same grid, byte for byte, run in one process, in
several, or as tasks on a Dask cluster. A grid of one tile is computed whole,
as before tiling existed.

The tiles' computations are independent: :func:`grid_tiles` runs them in
order (each one's drainage in a thread beside the next one's sampling), or
in parallel on an executor (a process pool, or a
``dask.distributed`` client), with a bounded number in flight, and yields
them in row-major order so that a writer can put each window in place and
let it go: the whole grid is never held.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
from collections import deque
from concurrent.futures import ThreadPoolExecutor

from affine import Affine
import numpy as np

from .._jit import kernel, numba
from .._sorting import extent
from ..axis import DEPRESSION, TOP
from ..gridspec import GridSpec
from ..parallel import submit
from .fit import FIT_DAMP, fit_damping
from .window import drained, fit_tolerance, grid_whole, sampled

__all__ = ["TILE", "HALO", "tile_windows", "window_tin", "gridding_tin", "grid_tiles", "tile_bytes"]

log = logging.getLogger(__name__)

#: Cells a side of a tile's core.
TILE = 2048
#: Cells a side of the window on which a grid of several tiles chooses its contour fit's damping
#: (:func:`_fit_damping`): at about a vertex a cell, a quarter of a million vertices.
CV_WINDOW = 512
#: Cells on each side of a tile that its computation also sees.
HALO = 64
#: Bytes per cell that gridding a window holds at its peak, temporaries per triangle included (measured:
#: peak RSS growth of the whole-grid step on benchmarks/speed.py's 1e5-vertex terrain, 1000 x 1000 cells,
#: 3.8 M triangles: 623 bytes per cell).
BYTES_PER_CELL = 640


def tile_bytes(tile: int = TILE, halo: int = HALO) -> int:
    """Peak memory of one tile's computation (its window with the halo), without the TIN."""
    return (tile + 2 * halo) ** 2 * BYTES_PER_CELL


def tile_windows(shape, tile: int = TILE):
    """The tiles of a grid: ``(row, col, rows, cols)`` of each, row-major."""
    rows, cols = shape
    return [(r, c, min(tile, rows - r), min(tile, cols - c))
            for r in range(0, rows, tile) for c in range(0, cols, tile)]


def _sub_spec(spec: GridSpec, r0, c0, nr, nc) -> GridSpec:
    t = spec.transform
    return GridSpec(t @ Affine.translation(c0, r0), (nr, nc), spec.crs)


@kernel(lambda *a: len(a[1]))
def _bin_count(xy, el, X0, ax, Y0, ey, tile, halo, ntr, ntc, rows, cols, lo, hi):
    """Per element (rows of ``el``: vertex indices), the range of tiles whose window (with the halo and
    one cell more) its bounding box meets: lo = (tile row, tile col), hi likewise; -1 where none."""
    for t in numba.prange(el.shape[0]):
        umin, umax, vmin, vmax = np.inf, -np.inf, np.inf, -np.inf
        for k in range(el.shape[1]):
            p = el[t, k]
            u = (xy[p, 0] - X0) / ax
            v = (xy[p, 1] - Y0) / ey
            umin, umax, vmin, vmax = min(umin, u), max(umax, u), min(vmin, v), max(vmax, v)
        if umax < -1 or vmax < -1 or umin > cols + 1 or vmin > rows + 1:
            lo[t, 0] = -1
            continue
        m = halo + 1
        lo[t, 0] = max(0, int(np.floor((vmin - m) / tile)))
        hi[t, 0] = min(ntr - 1, int(np.floor((vmax + m) / tile)))
        lo[t, 1] = max(0, int(np.floor((umin - m) / tile)))
        hi[t, 1] = min(ntc - 1, int(np.floor((umax + m) / tile)))


def _bins(xy, el, spec: GridSpec, origin, tile, halo):
    """The elements (triangles, segments) that reach each tile's window: CSR ``(start, ids)`` over the
    tiles in row-major order, ids ascending within a tile (the elements' own order)."""
    rows, cols = spec.shape
    ntr, ntc = -(-rows // tile), -(-cols // tile)
    t = spec.transform
    lo = np.empty((len(el), 2), np.int32)  # tile rows and columns (int32: the TIN's triangles are many)
    hi = np.empty((len(el), 2), np.int32)
    _bin_count(np.ascontiguousarray(xy, np.float64), np.ascontiguousarray(el, np.int64), t.c - origin[0], t.a,
               t.f - origin[1], t.e, tile, halo, ntr, ntc, rows, cols, lo, hi)
    return _bin_fill(lo, hi, ntr, ntc)


@numba.njit(cache=True)
def _bin_fill(lo, hi, ntr, ntc):
    """CSR of the elements per tile from their tile ranges (a counting sort: ids ascending per tile)."""
    start = np.zeros(ntr * ntc + 1, np.int64)
    for t in range(len(lo)):
        if lo[t, 0] >= 0:
            for r in range(lo[t, 0], hi[t, 0] + 1):
                for c in range(lo[t, 1], hi[t, 1] + 1):
                    start[r * ntc + c + 1] += 1
    for k in range(ntr * ntc):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    ids = np.empty(start[-1], np.int64)
    for t in range(len(lo)):
        if lo[t, 0] >= 0:
            for r in range(lo[t, 0], hi[t, 0] + 1):
                for c in range(lo[t, 1], hi[t, 1] + 1):
                    ids[fill[r * ntc + c]] = t
                    fill[r * ntc + c] += 1
    return start, ids


def window_tin(tin, tri, ftri, seg):
    """The part of a TIN that one window's gridding needs: the triangles
    ``tri``, the face triangles ``ftri`` and the contour segments ``seg``
    (indices, ascending) that reach the window, their vertices (the input
    contour vertices first, as in the TIN), and of the axis vertices only
    those the gridding reads (:func:`contourdtm.raster.ranges.cell_range`): the
    depression vertices of the window, and one of each top or depression
    face (which tells the face's kind). For
    :func:`contourdtm.raster.window.grid_whole` only: the axis' tree, its other
    vertices and the triangles' neighbours are left out."""
    # vertices: those the triangles use, in the TIN's order (the input contour vertices first)
    used, (triangles,) = _subset(len(tin.xy), (tin.triangles, tri))
    xy = tin.xy[used]
    f = tin.faces
    fused, (fsimp, fseg) = _subset(len(f.points), (f.simplices, ftri), (f.seg, seg))
    faces = dataclasses.replace(f, points=f.points[fused], line=f.line[fused], level=f.level[fused],
                                simplices=fsimp, neighbors=_no_neighbours(len(ftri)),
                                constrained=f.constrained[ftri], face=f.face[ftri], seg=fseg)
    # axis vertices: the depression ones in the window's triangles' bounding box, one per top or depression face
    ax = tin.axis
    kinds = np.flatnonzero((tin.axis_kind == DEPRESSION) | (tin.axis_kind == TOP))
    keep = np.zeros(len(kinds), bool)
    if len(used):
        (x0, y0), (x1, y1) = extent(xy)
        kx, ky = ax.xy[kinds, 0], ax.xy[kinds, 1]
        keep = (tin.axis_kind[kinds] == DEPRESSION) & (kx >= x0) & (kx <= x1) & (ky >= y0) & (ky <= y1)
    _, first = np.unique(ax.face[kinds], return_index=True)
    keep[first] = True
    return dataclasses.replace(tin, xy=xy, z=tin.z[used], triangles=triangles,
                               breaks=tin.breaks[tri] if tin.breaks is not None else None,
                               vertex_kind=tin.vertex_kind[used], vertex_line=tin.vertex_line[used],
                               n_input=int(np.searchsorted(used, tin.n_input)), faces=faces,
                               stats=dict(interval=tin.stats.get("interval", np.nan)), **_axis_rows(tin, kinds[keep]))


def gridding_tin(tin):
    """The TIN with only what the gridding reads: of the axis vertices the
    depression and top ones (of which :func:`window_tin` takes each
    window's), without the axis' tree; the face triangles without their
    neighbours.

    The grid of either TIN is the same, byte for byte. A build that holds
    this one, not the whole, while it grids holds 0.45 GB less at 10^6
    vertices (``benchmarks/speed.py``): the axis is a third of the TIN.
    Give the whole one to :func:`contourdtm.io.write_axis` and
    :func:`contourdtm.offsets.face_offsets`.
    """
    keep = np.flatnonzero((tin.axis_kind == DEPRESSION) | (tin.axis_kind == TOP))
    return dataclasses.replace(tin, faces=dataclasses.replace(tin.faces, neighbors=_no_neighbours(len(
        tin.faces.simplices))), **_axis_rows(tin, keep))


def _axis_rows(tin, keep):
    """The TIN's axis fields with the axis vertices ``keep`` only, and no axis edges."""
    ax = tin.axis
    axis = dataclasses.replace(ax, **{k: getattr(ax, k)[keep] for k in (
        "tri", "xy", "radius", "pointers", "face", "kind", "lo", "hi", "root", "t", "parent", "reach", "clamped")},
        edges=np.zeros((0, 2), np.int64))
    return dict(axis=axis, axis_z=tin.axis_z[keep], axis_kind=tin.axis_kind[keep])


def _no_neighbours(n):
    """Face triangles' neighbours for a gridding, which reads none: -1 for each of ``n`` (a read-only view
    of one value, no memory)."""
    return np.broadcast_to(np.int64(-1), (n, 3))


def _subset(n, *parts):
    """Of the elements ``el[sel]`` of each part (el, sel) (rows of vertex indices in [0, n)): the
    vertices they use, together (ascending, once each), and each part's elements renumbered to them
    (``np.searchsorted(used, el[sel])``)."""
    parts = [(np.ascontiguousarray(el), np.ascontiguousarray(sel, np.int64)) for el, sel in parts]
    mark = np.zeros(n, np.bool_)
    for el, sel in parts:
        _mark_used(el, sel, mark)
    used = np.flatnonzero(mark)
    renum = np.empty(n, np.int64)
    renum[used] = np.arange(len(used))
    return used, tuple(_renumbered(el, sel, renum) for el, sel in parts)


@kernel(lambda *a: len(a[1]))
def _mark_used(el, sel, mark):
    for i in numba.prange(len(sel)):
        for k in range(el.shape[1]):
            mark[el[sel[i], k]] = True


@kernel(lambda *a: len(a[1]))
def _renumbered(el, sel, renum):
    out = np.empty((len(sel), el.shape[1]), np.int64)
    for i in numba.prange(len(sel)):
        for k in range(el.shape[1]):
            out[i, k] = renum[el[sel[i], k]]
    return out


def _grid_window(task):
    """One tile: its window's grid, cut to the core (a task for an executor)."""
    sub, spec, core, kw = task
    return _core(grid_whole(sub, spec, **kw).values, core)


def _core(vals, core):
    (r0, r1), (c0, c1) = core
    return np.ascontiguousarray(vals[r0:r1, c0:c1])


def _drained_core(sub, grid, ranges, drainage, core):
    return _core(drained(sub, grid, ranges, drainage).values, core)


def _drain_beside(ex, task):
    """One tile's first part here (its sampling and ranges: parallel kernels), its drainage (serial
    kernels that let the GIL go) submitted to ``ex``, a thread, to run beside the next tile's first
    part: a future of what :func:`_grid_window` returns."""
    sub, spec, core, kw = task
    grid, ranges = sampled(sub, spec, **kw)
    # the drainage reads the TIN's vertices only (its ranges are given): the window's triangles, their
    # breaks and its faces are let go now (about 0.16 GB a tile at 1e6)
    sub = dataclasses.replace(sub, triangles=np.zeros((0, 3), np.int64), breaks=None, faces=None)
    return ex.submit(_drained_core, sub, grid, ranges, kw["drainage"], core)


def _tasks(tin, spec, windows, tile, halo, kw):
    rows, cols = spec.shape
    tb = _bins(tin.xy, tin.triangles, spec, tin.origin, tile, halo)
    f = tin.faces
    fb = _bins(f.points, f.simplices, spec, tin.origin, tile, halo)
    sb = _bins(f.points, f.seg, spec, tin.origin, tile, halo)
    ntc = -(-cols // tile)
    for (r, c, nr, nc) in windows:
        k = (r // tile) * ntc + c // tile
        r0, c0 = max(0, r - halo), max(0, c - halo)
        r1, c1 = min(rows, r + nr + halo), min(cols, c + nc + halo)
        sub = window_tin(tin, *(b[1][b[0][k]:b[0][k + 1]] for b in (tb, fb, sb)))
        yield sub, _sub_spec(spec, r0, c0, r1 - r0, c1 - c0), ((r - r0, r - r0 + nr), (c - c0, c - c0 + nc)), kw


def _fit_damping(tin, spec, halo):
    """The contour fit's damping for a grid of several tiles, chosen once
    (:func:`contourdtm.raster.fit.fit_damping`) on the window of :data:`CV_WINDOW` cells a side (in
    the fixed tiling of that size) that holds the most contour vertices, with its halo, so that every
    tile fits with the same one: no seam where two tiles meet, and a choice that does not depend on
    the tile size (assumed: the contours are about as noisy everywhere on the map)."""
    n, t = tin.n_input, spec.transform
    windows = tile_windows(spec.shape, CV_WINDOW)
    ntr, ntc = -(-spec.shape[0] // CV_WINDOW), -(-spec.shape[1] // CV_WINDOW)
    col = np.floor((tin.xy[:n, 0] + tin.origin[0] - t.c) / t.a / CV_WINDOW)
    row = np.floor((tin.xy[:n, 1] + tin.origin[1] - t.f) / t.e / CV_WINDOW)
    inside = (col >= 0) & (row >= 0) & (col < ntc) & (row < ntr)
    if not inside.any():
        return FIT_DAMP
    k = int(np.argmax(np.bincount((row[inside] * ntc + col[inside]).astype(np.int64), minlength=len(windows))))
    sub, sub_spec, _, _ = next(_tasks(tin, spec, [windows[k]], CV_WINDOW, halo, {}))
    grid, _ = sampled(sub, sub_spec, fit_contours=False, drainage=False)
    m = sub.n_input
    return fit_damping(grid.values, sub_spec, sub.xy[:m] + sub.origin, sub.z[:m], fit_tolerance(sub))


def grid_tiles(tin, spec: GridSpec, *, fit_contours=True, drainage=True, tile: int = TILE, halo: int = HALO,
               executor=None, in_flight: int = 2):
    """Grid a TIN tile by tile (see the module's notes).

    Parameters
    ----------
    tin : TIN
    spec : GridSpec
    fit_contours, drainage : bool
        As for :func:`contourdtm.raster.gridding.grid_tin`.
    tile, halo : int
        Cells a side of a tile's core, and of the halo it also sees. The
        result depends on them (and on nothing else of this function's).
    executor : optional
        Anything with ``submit(fn, arg)`` returning a future with
        ``result()``: a :class:`concurrent.futures.Executor`, or a
        ``dask.distributed.Client`` (each tile a task; the tile's part of the
        TIN travels with it). None: one after the other, here.
    in_flight : int
        Tiles submitted and not yet yielded, at most (bounds the memory).
        Without an executor, 2 or more: each tile drains in a thread beside
        the next one's first part (two tiles held at once); 1: one tile at a
        time.

    Yields
    ------
    ((row, col, rows, cols), ndarray)
        Each tile's window and values, row-major. A grid of one tile is
        :func:`contourdtm.raster.window.grid_whole` of the whole grid.
    """
    kw = dict(fit_contours=fit_contours, drainage=drainage)
    windows = tile_windows(spec.shape, tile)
    if len(windows) == 1:
        yield windows[0], grid_whole(tin, spec, **kw).values
        return
    if fit_contours:
        kw["damp"] = _fit_damping(tin, spec, halo)
    tasks = _tasks(tin, spec, windows, tile, halo, kw)
    if executor is None and in_flight < 2:
        for w, task in zip(windows, tasks):
            yield w, _grid_window(task)
        return
    with contextlib.ExitStack() as stack:
        if executor is None:  # here, each tile draining beside the next one's first part: two held at once
            start, limit = functools.partial(_drain_beside, stack.enter_context(ThreadPoolExecutor(1))), 2
        else:
            start, limit = functools.partial(submit, executor, _grid_window), max(1, in_flight)
        pending = deque()
        for w, task in zip(windows, tasks):
            pending.append((w, start(task)))
            del task  # (its window's TIN: what the tile still needs, its future holds)
            if len(pending) >= limit:
                w0, fut = pending.popleft()
                yield w0, fut.result()
        while pending:
            w0, fut = pending.popleft()
            yield w0, fut.result()
