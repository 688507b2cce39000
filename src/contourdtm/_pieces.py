"""Lines cut into short pieces, for spatial queries that whole lines make slow.

Nested contours have nested bounding boxes, so an STRtree of whole lines returns nearly every pair,
and GEOS then tests each against a whole line: on ``benchmarks/speed.py``'s 10^6-vertex contours
the crossings of the whole map took 21 s so, 0.6 s by pieces of :data:`PIECE` segments. A line meets a
geometry if and only if one of its pieces does (the pieces cover it, consecutive ones sharing a
vertex), and GEOS tests the pieces exactly.
"""
from __future__ import annotations

import numpy as np
import shapely

__all__ = ["PIECE", "pieces", "LineTree"]

#: Segments of a piece of line.
PIECE = 8


def pieces(geoms, size: int = PIECE):
    """The lines ``geoms`` cut into pieces of ``size`` segments (the last of a line shorter), and the
    index of the line of each: ``(pieces, line)``."""
    xy, idx = shapely.get_coordinates(geoms, return_index=True)
    n = len(xy)
    last = np.r_[idx[1:] != idx[:-1], True]  # the last vertex of each line
    start = np.flatnonzero(np.r_[True, last[:-1]])
    pos = np.arange(n) - np.repeat(start, np.diff(np.r_[start, n]))
    s = np.flatnonzero((pos % size == 0) & ~last)  # the pieces' first vertices
    if not len(s):
        return np.zeros(0, dtype=object), np.zeros(0, np.int64)
    ends = np.flatnonzero(last)
    e = np.minimum(s + size, ends[np.searchsorted(ends, s)])
    k = e - s + 1
    vert = np.repeat(s - np.r_[0, np.cumsum(k)[:-1]], k) + np.arange(k.sum())
    return shapely.linestrings(xy[vert], indices=np.repeat(np.arange(len(s)), k)), idx[s]


class LineTree:
    """An STRtree of the pieces of lines (:func:`pieces`), queried for lines."""

    def __init__(self, geoms):
        self.pieces, self.line = pieces(geoms)
        self.tree = shapely.STRtree(self.pieces)

    def query(self, geoms, predicate: str = "intersects"):
        """The pairs (i, j), sorted, unique, of a geometry ``geoms[i]`` and a line ``j`` for which the
        predicate holds (of a piece of ``j``, which for ``intersects`` is of ``j``)."""
        qi, pj = self.tree.query(geoms, predicate=predicate)
        pairs = np.unique(np.column_stack([qi, self.line[pj]]), axis=0) if len(qi) else np.zeros((0, 2), np.int64)
        return pairs[:, 0], pairs[:, 1]
