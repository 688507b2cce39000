"""The dense sample of the contours (the paper's contour points): every segment cut to the
spacing (:func:`sample_contours`), then into pieces no longer than their distance to the nearest
sample of another stretch of contour (:func:`refine_samples`), with the nearest-other queries
behind it (a uniform grid of the samples, numba kernels)."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._jit import inline_in_parallel, kernel, numba
from .._sorting import extent, group
from .types import ContourSet, Samples


def _feature_size(xy, line, seg, k=8, bound=None, grid=None):
    """For each segment, the distance from its midpoint to the nearest sample
    that is not one of its own ends or their next neighbours on the same line
    (i.e. nearer the midpoint than 1.5 segment lengths), among its ``k``
    nearest samples (inf if all are); and the distance to the k-th of them
    (inf if there are fewer samples).

    With ``bound`` (one distance per segment), only the samples at or within
    the segment's bound are looked at: a distance beyond it comes back inf,
    and the second array is then the radius searched (the k-th distance, or
    the bound where fewer than k samples lie within it). The samples are
    binned in a uniform grid (:func:`_bin_points`; ``grid``: that of ``xy``,
    if already made) and each segment looks at the cells its disc overlaps,
    keeping its k nearest (on ``benchmarks/speed.py``'s 1e6 case, the first
    pass's 0.99 M segments: 0.33 s with the grid's making, against 1.3 s
    for a KD tree queried in four classes of bound). Without a bound, a KD
    tree (scipy) answers."""
    mid, length = _mid_length(xy, seg)
    seg_line = np.ascontiguousarray(line[seg[:, 0]])
    if bound is not None:
        pts, order, start, x0, y0, h, nx, ny = _bin_points(xy) if grid is None else grid
        return _bounded_nearest_other(mid, np.ascontiguousarray(bound, dtype=np.float64), seg_line, length, pts,
                                      np.ascontiguousarray(line[order]), start, x0, y0, h, nx, ny, k)
    from scipy.spatial import cKDTree

    kk = min(k, len(xy))
    d, j = cKDTree(xy).query(mid, k=kk, workers=-1)
    d, j = d.reshape(len(mid), -1), j.reshape(len(mid), -1)
    kth = d[:, -1] if kk == k else np.full(len(mid), np.inf)
    return _nearest_other(d, j, np.ascontiguousarray(line), seg_line, length), kth


@kernel(lambda *a: len(a[1]), nogil=True)
def _mid_length(xy, seg):
    """The midpoints and the lengths of the segments ``seg`` (pairs of rows of ``xy``)."""
    mid, length = np.empty((len(seg), 2)), np.empty(len(seg))
    for i in numba.prange(len(seg)):
        a, b = seg[i, 0], seg[i, 1]
        mid[i, 0], mid[i, 1] = 0.5 * (xy[a, 0] + xy[b, 0]), 0.5 * (xy[a, 1] + xy[b, 1])
        length[i] = np.hypot(xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1])
    return mid, length


def _bin_points(pts, per_point=1.0, finest=0.0):
    """``pts`` sorted into a uniform grid of about ``per_point`` cells per point (4 M cells at most),
    cells no smaller than ``finest``: (sorted points, their order (rows of ``pts``), the start of each
    cell's in it (cells by row, then column; one more at the end), x0, y0, cell size, columns, rows)."""
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    if len(pts) == 0:
        return pts, np.zeros(0, np.int64), np.zeros(2, np.int64), 0.0, 0.0, 1.0, 1, 1
    lo, hi = extent(pts)
    ext = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    h = max(float(finest), ext / np.sqrt(min(per_point * len(pts), 4e6)))
    h = h if h > 0 else 1.0  # the points all at one place: one cell
    nx, ny = int((hi[0] - lo[0]) / h) + 1, int((hi[1] - lo[1]) / h) + 1
    cell = (np.minimum(((pts[:, 1] - lo[1]) / h).astype(np.int64), ny - 1) * nx +
            np.minimum(((pts[:, 0] - lo[0]) / h).astype(np.int64), nx - 1))
    order, start = group(cell, nx * ny)
    return pts[order], order, start, float(lo[0]), float(lo[1]), h, nx, ny


@numba.njit(cache=True, inline=inline_in_parallel)
def _disc_cells(x, y, r, x0, y0, h, nx, ny):
    """The columns and rows of the cells a disc overlaps (c0 > c1 or r0 > r1: none), clamped in floating
    point first (a quotient may be huge, or the radius infinite)."""
    c0 = int(max(0.0, np.floor((x - r - x0) / h)))
    c1 = int(min(nx - 1.0, np.floor((x + r - x0) / h)))
    r0 = int(max(0.0, np.floor((y - r - y0) / h)))
    r1 = int(min(ny - 1.0, np.floor((y + r - y0) / h)))
    return c0, c1, r0, r1


_CHUNK = 4096


@kernel(lambda *a: len(a[0]), nogil=True)
def _bounded_nearest_other(mid, bound, seg_line, length, pts, pline, start, x0, y0, h, nx, ny, k):
    """:func:`_feature_size` with a bound: per segment, its k nearest samples at or within its bound
    (an insertion into a sorted buffer; of equal distances the first met stays), then the nearest of
    them not on its own line within 1.5 lengths, and the k-th distance (or the bound)."""
    m = len(mid)
    fs, kth = np.empty(m), np.empty(m)
    for b in numba.prange((m + _CHUNK - 1) // _CHUNK):
        bd = np.empty(k)
        bx = np.empty(k, np.bool_)  # excluded: on the segment's own line within 1.5 lengths
        for i in range(b * _CHUNK, min(m, (b + 1) * _CHUNK)):
            x, y, r = mid[i, 0], mid[i, 1], bound[i]
            cnt = 0
            if r >= 0:
                c0, c1, r0, r1 = _disc_cells(x, y, r, x0, y0, h, nx, ny)
                if c0 <= c1:
                    for row in range(r0, r1 + 1):
                        for t in range(start[row * nx + c0], start[row * nx + c1 + 1]):
                            dx, dy = pts[t, 0] - x, pts[t, 1] - y
                            d = np.sqrt(dx * dx + dy * dy)
                            if d > r or (cnt == k and d >= bd[k - 1]):
                                continue
                            e = pline[t] == seg_line[i] and d <= 1.5 * length[i]
                            c = cnt if cnt < k else k - 1
                            while c > 0 and bd[c - 1] > d:
                                bd[c], bx[c] = bd[c - 1], bx[c - 1]
                                c -= 1
                            bd[c], bx[c] = d, e
                            cnt = min(cnt + 1, k)
            f = np.inf
            for c in range(cnt):
                if not bx[c]:
                    f = bd[c]
                    break
            fs[i] = f
            kth[i] = bd[k - 1] if cnt == k else r
    return fs, kth


@kernel(lambda *a: len(a[0]))
def _nearest_other(d, j, line, seg_line, length):
    """Per row: the least of the distances ``d`` to the samples ``j`` that are not on the segment's own
    line within 1.5 segment lengths (inf if none)."""
    out = np.empty(len(d))
    for i in numba.prange(len(d)):
        m = np.inf
        for c in range(d.shape[1]):
            if d[i, c] < m and not (line[j[i, c]] == seg_line[i] and d[i, c] <= 1.5 * length[i]):
                m = d[i, c]
        out[i] = m
    return out


def _any_within(xy, radius, pts):
    """Whether some point of ``pts`` lies within ``radius`` (one per row of ``xy``, inclusive, with a
    margin of 1e-9 of it: a doubt counts as near) of each row of ``xy``. The points are binned in a
    uniform grid of about 16 cells per point (4 M at most; the points cluster where contours come
    close), no finer than the median radius, and each row looks at the cells its disc overlaps: one
    pass over the rows (refine_samples' check of the segments a new sample may have come near; on
    ``benchmarks/speed.py``'s 1e6 case, 1.3 M rows against 6 k to 348 k points)."""
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    if len(pts) == 0 or len(xy) == 0:
        return np.zeros(len(xy), bool)
    r = radius[np.isfinite(radius)]
    pts, _, start, x0, y0, h, nx, ny = _bin_points(pts, per_point=16.0, finest=float(np.median(r)) if len(r) else 0.0)
    return _any_within_kernel(xy, radius, pts, start, x0, y0, h, nx, ny)


@kernel(lambda *a: len(a[0]), nogil=True)
def _any_within_kernel(xy, radius, pts, start, x0, y0, h, nx, ny):
    out = np.zeros(len(xy), np.bool_)
    for i in numba.prange(len(xy)):
        x, y, r = xy[i, 0], xy[i, 1], radius[i]
        if not r >= 0:
            continue
        c0, c1, r0, r1 = _disc_cells(x, y, r, x0, y0, h, nx, ny)
        if c0 > c1 or r0 > r1:
            continue
        rr = r * r * (1.0 + 1e-9)
        found = False
        for row in range(r0, r1 + 1):
            for k in range(start[row * nx + c0], start[row * nx + c1 + 1]):
                dx, dy = pts[k, 0] - x, pts[k, 1] - y
                if dx * dx + dy * dy <= rr:
                    found = True
                    break
            if found:
                break
        out[i] = found
    return out


def _subdivide(xy, line, seg, piece, with_parent=False):
    """Cut each segment into ceil(length / piece) equal pieces; new points are
    appended. Returns (xy, line, seg), and with ``with_parent`` the index of
    the old segment each new one is a piece of."""
    length = _mid_length(xy, seg)[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        npieces = np.where(piece > 0, np.ceil(length / piece), 1)
    npieces = np.clip(np.nan_to_num(npieces, nan=1, posinf=1), 1, 1e6).astype(np.int64)
    nnew = npieces - 1
    total_new = int(nnew.sum())
    if total_new == 0:
        return (xy, line, seg, np.arange(len(seg))) if with_parent else (xy, line, seg)
    xy, line, seg, parent = _subdivide_kernel(np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(line),
                                              np.ascontiguousarray(seg, dtype=np.int64), npieces, total_new)
    return (xy, line, seg, parent) if with_parent else (xy, line, seg)


@kernel(lambda *a: len(a[0]) + len(a[2]), nogil=True)
def _subdivide_kernel(xy, line, seg, npieces, total_new):
    """:func:`_subdivide`'s arrays: the new points appended in segment order (point k of a segment's
    npieces - 1 at k / npieces of the way), each segment replaced by its pieces in order (in parallel
    over segments, each writing where the running sums of the pieces put it)."""
    n0, m = len(xy), len(seg)
    oxy = np.empty((n0 + total_new, 2))
    oline = np.empty(n0 + total_new, line.dtype)
    for i in numba.prange(n0):
        oxy[i, 0], oxy[i, 1], oline[i] = xy[i, 0], xy[i, 1], line[i]
    first = np.empty(m + 1, np.int64)  # each segment's first piece
    first[0] = 0
    for i in range(m):
        first[i + 1] = first[i] + npieces[i]
    oseg = np.empty((m + total_new, 2), np.int64)
    parent = np.empty(m + total_new, np.int64)
    for i in numba.prange(m):
        a, b = seg[i, 0], seg[i, 1]
        px, py, qx, qy = xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1]
        s = first[i]
        v = n0 + s - i  # the new points before it: its pieces before it less one per segment
        prev = a
        for k in range(1, npieces[i]):
            t = k / npieces[i]
            oxy[v, 0], oxy[v, 1] = px + (qx - px) * t, py + (qy - py) * t
            oline[v] = line[a]
            oseg[s, 0], oseg[s, 1], parent[s] = prev, v, i
            prev = v
            v += 1
            s += 1
        oseg[s, 0], oseg[s, 1], parent[s] = prev, b, i
    return oxy, oline, oseg, parent


def sample_contours(contours: ContourSet, spacing: float, adaptive: bool = True, passes: int = 4) -> Samples:
    """Densify the contours so that no segment is longer than ``spacing``.

    Every input vertex is kept (with its index), and points are inserted evenly
    on each longer segment. A dense sample is what lets the Voronoi vertices of
    the contour points approximate the Medial Axis (section "The Medial Axis
    Transformation"). With ``adaptive``, segments are then cut further, in a
    few vectorised passes, into pieces no longer than their distance to the
    nearest sample of another stretch of contour, so that most segments are
    already Gabriel edges of the triangulation (see :mod:`contourdtm.faces`).
    """
    xy = contours.coords
    line = contours.line_of_vertex()
    seg = contours.segments()
    xy, line, seg = _subdivide(xy, line, seg, np.full(len(seg), spacing if spacing > 0 else np.inf))
    s = Samples(xy=xy, line=line.astype(np.int64), seg=seg, n_vertices=contours.n_vertices)
    return refine_samples(s, passes)[0] if adaptive else s


def refine_samples(samples: Samples, passes: int = 4, min_piece: float = 0.0,
                   near: ArrayLike | None = None) -> tuple[Samples, np.ndarray]:
    """Cut segments into pieces no longer than their distance to the nearest
    sample of another stretch of contour (a few vectorised passes), but not
    shorter than ``min_piece``; only the segments flagged ``near`` (default:
    all). Returns the new sample and the ``near`` flags of its segments.

    A distance is sought only as far as length / 0.9 (beyond it, the
    segment is not cut). After the first pass, a segment that was not cut
    keeps its distance unless a new sample comes within the radius its
    search covered (its k-th nearest sample, or its bound) and within
    length / 0.9 (a sample farther cannot make it cut): only the new pieces
    and those segments are measured again, with the same result as
    measuring all (:func:`_any_within` finds them; on ``benchmarks/speed.py``'s
    1e6 case the three checks took 0.35 s, against 1.3 s for a KD tree of the
    new samples queried at every kept segment, and the second pass measured
    765 k segments instead of 881 k). The next pass's grid is made beside
    that check (its counting sort, :func:`contourdtm._sorting.group`, lets the GIL go)."""
    import concurrent.futures

    def reach(length):
        # a segment is cut where 0.9 x its distance is below its length: only a distance below length / 0.9
        # need be found (the margin is far above the rounding of that test)
        return length / 0.9 * (1 + 1e-6)

    xy, line, seg = samples.xy, samples.line, samples.seg
    flags = np.ones(len(seg), bool) if near is None else np.asarray(near, bool)
    fs, kth = np.full(len(seg), np.inf), np.full(len(seg), np.inf)
    todo = flags.copy()
    grid = None
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        for i in range(passes):
            if todo.any():
                s = seg[todo]
                bound = reach(_mid_length(xy, s)[1])
                fs[todo], kth[todo] = _feature_size(xy, line, s, bound=bound,
                                                    grid=None if grid is None else grid.result())
            piece = np.where(flags, 0.9 * np.maximum(fs, min_piece / 0.9), np.inf)
            n0 = len(xy)
            xy, line, seg, parent = _subdivide(xy, line, seg, piece, with_parent=True)
            if len(xy) == n0:
                break
            if i + 1 == passes:  # no pass is left to measure anything again
                flags = flags[parent]
                break
            grid = ex.submit(_bin_points, xy)
            cut = (np.bincount(parent, minlength=len(piece)) > 1)[parent]
            flags, fs, kth = flags[parent], fs[parent], kth[parent]
            todo = flags & cut
            keep = np.flatnonzero(flags & ~cut)
            mid, length = _mid_length(xy, seg[keep])
            # a new sample farther than the segment's bound cannot make it cut (its distance stays at or
            # beyond the bound, or stays what it was), so the radius checked is the lesser of the two
            radius = np.minimum(kth[keep], reach(length))
            todo[keep[_any_within(mid, radius, xy[n0:])]] = True
    return Samples(xy=xy, line=line, seg=seg, n_vertices=samples.n_vertices), flags
