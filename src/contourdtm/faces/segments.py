"""The segments of a triangulation, indexed: each vertex's segments, and the segment on each side.

Shared by the triangulation (:mod:`contourdtm.faces.cdt`), the refinement
(:mod:`contourdtm.faces.refine`) and the heights (:mod:`contourdtm.heights`).
"""
from __future__ import annotations

import numpy as np

from .._jit import numba
from .._sorting import group

__all__ = ["segment_index", "side_segments"]


def segment_index(seg, n):
    """Each vertex's segments, as compressed sparse rows (CSR, by a stable counting sort).

    Parameters
    ----------
    seg : ndarray (K, 2) of int
        Segments (point index pairs).
    n : int
        Number of points.

    Returns
    -------
    start, partner, which : ndarray of int64
        For the segments at vertex v, ``partner[start[v]:start[v + 1]]`` are their other ends and
        ``which[start[v]:start[v + 1]]`` their rows in ``seg``: first the rows where v is the first
        end, then those where it is the second, each in the order of the rows.
    """
    return _segment_csr(np.ascontiguousarray(seg, np.int64).reshape(-1, 2), n)


@numba.njit(cache=True, nogil=True)
def _segment_csr(seg, n):
    """:func:`segment_index` of int64 segments."""
    o, start = group(np.concatenate((seg[:, 0], seg[:, 1])), n)
    return start, np.concatenate((seg[:, 1], seg[:, 0]))[o], o % max(len(seg), 1)


def side_segments(simplices, seg, n):
    """The segment on each side of each triangle.

    Parameters
    ----------
    simplices : ndarray (T, 3) of int
        Triangles (point indices).
    seg : ndarray (K, 2) of int
        Segments (point index pairs).
    n : int
        Number of points.

    Returns
    -------
    ndarray (T, 3) of int64
        The row in ``seg`` of side k of each triangle (the edge opposite vertex k), or -1 where that
        side is no segment (of a segment given twice, the first row).

    Notes
    -----
    Serial, and it lets the GIL go: the faces' refinement runs it in threads, one face beside the
    other.
    """
    return _side_segments(np.ascontiguousarray(simplices, np.int64), *segment_index(seg, n))


@numba.njit(cache=True, nogil=True)
def _side_segments(simplices, start, partner, which):
    """:func:`side_segments`, from each vertex's segments (``partner``, ``which``: CSR, see
    :func:`segment_index`)."""
    out = np.full(simplices.shape, -1, np.int64)
    for t in range(len(simplices)):
        for k in range(3):
            a, b = simplices[t, (k + 1) % 3], simplices[t, (k + 2) % 3]
            for i in range(start[a], start[a + 1]):
                if partner[i] == b:
                    out[t, k] = which[i]
                    break
    return out
