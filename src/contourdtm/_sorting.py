"""A compiled counting sort, shared by the stages that group elements by a small integer key, and the
Z-order (Morton) order of points or elements on the map, made with it; and the extent of points."""
from __future__ import annotations

import numpy as np

from ._jit import kernel, numba

#: Keys from which :func:`group` sorts in two chunks in parallel (a count per key and chunk: 16 bytes a key).
PARALLEL_KEYS = 1 << 20

@numba.njit(cache=True, nogil=True)
def group(keys, n):
    """A stable counting sort of keys in [0, n): the order (``np.argsort(keys, kind="stable")``) and
    each key's start in it (CSR: the elements of key k are ``order[start[k]:start[k + 1]]``). Many keys
    are sorted in chunks in parallel (each chunk's elements of a key go after the earlier chunks'),
    with the same result."""
    if len(keys) >= PARALLEL_KEYS:
        return _group_chunks(keys, n, 2)
    return _group(keys, n)


@numba.njit(cache=True, nogil=True)
def _group(keys, n):
    start = np.zeros(n + 1, np.int64)
    for k in keys:
        start[k + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    order = np.empty(len(keys), np.int64)
    for i in range(len(keys)):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return order, start


@numba.njit(cache=True, parallel=True, nogil=True)
def _group_chunks(keys, n, nchunk):
    m = len(keys)
    size = (m + nchunk - 1) // nchunk
    count = np.zeros((nchunk, n), np.int64)
    for c in numba.prange(nchunk):
        for i in range(c * size, min(m, (c + 1) * size)):
            count[c, keys[i]] += 1
    # each chunk's first place for each key: the key's start, then the earlier chunks' counts
    start = np.zeros(n + 1, np.int64)
    for k in range(n):
        s = start[k]
        for c in range(nchunk):
            x = count[c, k]
            count[c, k] = s
            s += x
        start[k + 1] = s
    order = np.empty(m, np.int64)
    for c in numba.prange(nchunk):
        fill = count[c]
        for i in range(c * size, min(m, (c + 1) * size)):
            order[fill[keys[i]]] = i
            fill[keys[i]] += 1
    return order, start


#: Bits per axis of the Z-order grid of :func:`spatial_order` (2^10 x 2^10 cells over the bounds).
Z_BITS = 10


@kernel(lambda *a: len(a[1]))
def _z_codes(xy, el, x0, y0, sx, sy, bits):
    """The Z-order code (x and y cell bits interleaved, x in the even bits) of the mean of each row's
    points ``xy[el[i]]``, on a grid of 2^bits cells a side (``sx``, ``sy``: cells per map unit)."""
    out = np.empty(len(el), np.int64)
    top = (1 << bits) - 1
    for i in numba.prange(len(el)):
        x, y = 0.0, 0.0
        for k in range(el.shape[1]):
            x += xy[el[i, k], 0]
            y += xy[el[i, k], 1]
        u = min(max(int((x / el.shape[1] - x0) * sx), 0), top)
        v = min(max(int((y / el.shape[1] - y0) * sy), 0), top)
        c = 0
        for b in range(bits):
            c |= ((u >> b) & 1) << (2 * b)
            c |= ((v >> b) & 1) << (2 * b + 1)
        out[i] = c
    return out


def spatial_order(xy, el=None, bounds=None, bits: int = Z_BITS):
    """The order of the points ``xy`` (or of the elements ``el``, rows of point indices, by their
    centroids) along a Z-order curve over ``bounds`` (xmin, ymin, xmax, ymax; default the points'),
    on a grid of ``2^bits`` cells a side (what lies outside counts in the nearest cell); within a
    cell, their own order (a stable counting sort): what is near on the map is near in the order,
    and the order is deterministic."""
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    el = np.arange(len(xy), dtype=np.int64)[:, None] if el is None else np.ascontiguousarray(el, dtype=np.int64)
    if not len(el):
        return np.zeros(0, np.int64)
    if bounds is None:
        lo, hi = extent(xy)
    else:
        lo, hi = np.asarray(bounds[:2], np.float64), np.asarray(bounds[2:], np.float64)
    span = np.where(hi > lo, hi - lo, 1.0) * (1 + 1e-12)
    codes = _z_codes(xy, el, lo[0], lo[1], (1 << bits) / span[0], (1 << bits) / span[1], bits)
    return group(codes, 1 << (2 * bits))[0]


def extent(xy):
    """The least and the greatest x and y of the points ``xy`` (n, 2): ``(lo, hi)``, arrays of two.
    Column by column: numpy reduces an (n, 2) array along its rows 16 times as slowly (0.14 s for 4 M
    points)."""
    xy = np.asarray(xy)
    lo = np.array([xy[:, 0].min(), xy[:, 1].min()])
    hi = np.array([xy[:, 0].max(), xy[:, 1].max()])
    return lo, hi


def unique(a):
    """``np.unique`` of a 1-D integer array, by a sort: numpy 2's hashing ``np.unique`` takes 40 times
    as long on millions of distinct values."""
    s = np.sort(np.asarray(a).ravel())
    return s[np.r_[True, s[1:] != s[:-1]]] if len(s) else s


def isin(a, b):
    """``np.isin(a, b)`` of integer arrays by a binary search in ``b`` sorted: numpy sorts ``a`` and
    ``b`` together, 6 times as long for millions of ``a`` and few ``b``."""
    a = np.asarray(a)
    s = unique(b)
    if not len(s):
        return np.zeros(a.shape, bool)
    pos = np.minimum(np.searchsorted(s, a), len(s) - 1)
    return s[pos] == a
