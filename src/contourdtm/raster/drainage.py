"""The closed depressions that sampling at cell centres makes, drained.

:func:`enforce_drainage` removes the closed depressions that sampling at cell
centres makes in valleys narrower than a cell (the TIN itself has none outside
its depression faces), within the range of the TIN over each cell and the
levels of the cell's face (:func:`contourdtm.raster.ranges.cell_range`), by
carving or by filling, whichever replicates the contours better. Its priority
flood is public as :func:`fill` and :func:`outlets` (the depressions of
:mod:`contourdtm.qc` are read with it).
"""
from __future__ import annotations

import logging
import time

import numpy as np

from .._jit import numba
from ..gridspec import Grid
from .burn import spot_cells
from .fit import bilinear_support
from .ranges import cell_range

__all__ = ["enforce_drainage", "fill", "outlets"]

log = logging.getLogger(__name__)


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

    Cells whose centre lies in a depression face inside the map, and the
    cells that hold the axis of such a face that holds no cell centre (a
    depression smaller than a cell), are outlets: real depressions stay (a
    one-level depression face that reaches the frame is a lowland that runs
    off the map, with no hollow in the TIN: it drains like any other face).
    So are the grid's border and the cells next to nodata (as for a priority
    flood), and cells that hold a spot height keep its value. A depression that
    cannot be drained within these bounds (a sliver of a band narrower than
    a cell, between cells of the next band) stays as it is; ``report``
    counts its cells.

    Parameters
    ----------
    grid : Grid
        The grid of ``tin`` (:func:`contourdtm.raster.gridding.grid_tin`).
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
    spot = spot_cells(tin, spec, V, X0, Y0)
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


def _vertex_support(tin, spec):
    """The input contour vertices that bilinear interpolation between cell centres reaches, with their
    four cells: (their first cells, ascending, with the vertices in that order (a stable sort), and the
    row, col, row and col fractions and level of each). The vertices that read cell c are those whose
    first cell is c, c - 1, c - cols or c - cols - 1 (a first cell is never in the last column): a
    binary search each, for the few cells the drainage changes, where a table of every cell's vertices
    took 0.13-0.19 s a tile at 1e6 (benchmarks/speed.py)."""
    cols = spec.shape[1]
    n = int(tin.n_input)
    k, r0, c0, fr, fc = bilinear_support(spec, tin.xy[:n] + tin.origin)
    base = r0 * cols + c0
    o = np.argsort(base, kind="stable")
    return base[o], o, r0, c0, fr, fc, np.ascontiguousarray(tin.z[:n][k], dtype=np.float64)


def outlets(valid, seed):
    """The cells a flood drains from.

    Parameters
    ----------
    valid : ndarray of bool (rows, cols)
        The cells with a value.
    seed : ndarray of bool (rows, cols)
        Cells that drain in any case (e.g. those of a depression face).

    Returns
    -------
    ndarray of bool (rows, cols)
        The valid seed cells, the valid cells of the grid's border and those next to an invalid
        cell.
    """
    return _outlets(valid, seed)


def fill(key, outlet):
    """The filled surface of ``key``: the lowest level at which each cell drains (8-connected) to an
    ``outlet`` cell, the minimum over the paths of their highest cell.

    A compiled priority flood (Wang and Liu 2006), climbing first from the outlets along the paths
    that never rise; the values are copies of ``key``'s.

    Parameters
    ----------
    key : ndarray (rows, cols) float64
        The surface (NaN cells are skipped and stay NaN).
    outlet : ndarray of bool (rows, cols)
        The cells it drains from (:func:`outlets`).

    Returns
    -------
    ndarray (rows, cols) float64
        At least ``key`` everywhere; above it in the depressions.
    """
    return _fill(key, outlet)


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
