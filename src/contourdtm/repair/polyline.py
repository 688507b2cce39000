"""Points along a polyline by arc length: the repairs' measures of where a line is, in numpy and a
compiled kernel.

GEOS's linear referencing (``shapely.line_locate_point``, ``shapely.line_interpolate_point``) walks
the whole line on each call, from Python, one call per few points: on the crossings of a digitized
map (``benchmarks/realworld.py``'s jitter at a third of the cell, jacksboro), the 130 000 calls
that :func:`contourdtm.repair.untangle` made took 17 s of its 36. Here a line's cumulative lengths
are computed once (:func:`cumulative`), a point at an arc length is a binary search in them
(:func:`interpolate`), and the nearest point to many points is one pass of a compiled loop over the
segments (:func:`locate`). They measure as GEOS does: the first nearest segment, lengths as sums of
``sqrt(dx² + dy²)``.
"""
from __future__ import annotations

import numpy as np
import shapely

from .._jit import numba

__all__ = ["cumulative", "locate", "interpolate", "stretches", "lines"]


def cumulative(c) -> np.ndarray:
    """The arc length at each vertex of the polyline ``c`` (n × 2), from 0."""
    c = np.ascontiguousarray(c, dtype=np.float64)
    out = np.zeros(len(c))
    _cumulative(c, out)
    return out


# The two below are called some 10^5 times on a digitized map, with a few points or lengths each:
# numpy's overheads for small arrays (ten calls at a few microseconds each) were most of their time.
@numba.njit(cache=True, nogil=True)
def _cumulative(c, out):  # pragma: no cover - compiled
    for k in range(1, c.shape[0]):
        dx, dy = c[k, 0] - c[k - 1, 0], c[k, 1] - c[k - 1, 1]
        out[k] = out[k - 1] + np.sqrt(dx * dx + dy * dy)  # sequential, as numpy's cumsum


@numba.njit(cache=True, nogil=True)
def _interpolate(c, cum, d, out):  # pragma: no cover - compiled
    n = c.shape[0]
    for i in range(d.shape[0]):
        x = min(max(d[i], 0.0), cum[n - 1])
        k = min(max(np.searchsorted(cum, x, side="right") - 1, 0), n - 2)
        seg = cum[k + 1] - cum[k]
        u = (x - cum[k]) / seg if seg > 0.0 else 0.0
        out[i, 0] = c[k, 0] + u * (c[k + 1, 0] - c[k, 0])
        out[i, 1] = c[k, 1] + u * (c[k + 1, 1] - c[k, 1])


@numba.njit(cache=True, nogil=True)
def _locate(c, cum, pts, at, dist2):  # pragma: no cover - compiled
    n = c.shape[0]
    for i in range(pts.shape[0]):
        px, py = pts[i, 0], pts[i, 1]
        best, where = np.inf, 0.0
        for k in range(n - 1):
            x0, y0 = c[k, 0], c[k, 1]
            vx, vy = c[k + 1, 0] - x0, c[k + 1, 1] - y0
            wx, wy = px - x0, py - y0
            vv = vx * vx + vy * vy
            t = 0.0
            if vv > 0.0:
                t = min(max((wx * vx + wy * vy) / vv, 0.0), 1.0)
            dx, dy = wx - t * vx, wy - t * vy
            d2 = dx * dx + dy * dy
            if d2 < best:
                best, where = d2, cum[k] + t * (cum[k + 1] - cum[k])
        at[i], dist2[i] = where, best


def locate(c, pts, cum=None, distance=False):
    """The arc length along the polyline ``c`` of its point nearest each of ``pts`` (m × 2, or one
    point), as ``shapely.line_locate_point``; ``cum``: :func:`cumulative` of ``c``, if at hand.
    With ``distance``, also the distance of each point from the line."""
    c = np.ascontiguousarray(c, dtype=np.float64)
    pts = np.ascontiguousarray(np.atleast_2d(pts), dtype=np.float64)
    cum = cumulative(c) if cum is None else cum
    at, dist2 = np.zeros(len(pts)), np.full(len(pts), np.inf)
    if len(c) > 1:
        _locate(c, cum, pts, at, dist2)
    elif len(c):
        dist2 = ((pts - c[0]) ** 2).sum(axis=1)
    return (at, np.sqrt(dist2)) if distance else at


def interpolate(c, cum, d) -> np.ndarray:
    """The points (m × 2) of the polyline ``c`` at arc lengths ``d`` (clipped to the line), as
    ``shapely.line_interpolate_point``; ``cum``: :func:`cumulative` of ``c``."""
    c = np.ascontiguousarray(c, dtype=np.float64)
    d = np.ascontiguousarray(d, dtype=np.float64).reshape(-1)
    if len(c) < 2:
        return np.repeat(c[:1], len(d), axis=0)
    out = np.empty((len(d), 2))
    _interpolate(c, cum, d, out)
    return out


def stretches(c, cum, s, t) -> list:
    """The stretches of the polyline ``c`` between arc lengths ``s[k] < t[k]``: for each, its points
    there and the vertices strictly between."""
    s, t = (np.asarray(x, dtype=np.float64).reshape(-1) for x in (s, t))
    ends = interpolate(c, cum, np.concatenate([s, t]))
    i, j = np.searchsorted(cum, s, side="right"), np.searchsorted(cum, t, side="left")
    n = len(s)
    return [np.vstack([ends[k:k + 1], c[i[k]:j[k]], ends[n + k:n + k + 1]]) for k in range(n)]


def lines(paths) -> np.ndarray:
    """shapely LineStrings of a list of vertex arrays (each of two vertices at least), in one call."""
    return shapely.linestrings(np.vstack(paths), indices=np.repeat(np.arange(len(paths)), [len(q) for q in paths]))
