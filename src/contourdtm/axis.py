"""The Medial Axis of each face, as a graph with its pointers.

Section "The Medial Axis Transformation": the Medial Axis of a region is "a
network of lines whose elements are equidistant from the closest pairs of
elements in the shape", and the Parallel Pairs procedure loads it "with
pointers ... linking its elements to the equidistant edges of the input
polygon". Here each Delaunay triangle of a face (see :mod:`contourdtm.faces`)
gives one axis vertex, its circumcentre: a Voronoi vertex of the dense contour
sample, which lies on the (approximate) Medial Axis. Its three vertices are its
pointers (its nearest contour points) and the circumradius its distance to
them. Two axis vertices are joined when their triangles share an edge that is
not a contour: that is the Voronoi edge between them.

Classification (section "Assigning elevations to the Medial Axis"):

* **main** — the pointers reach contours of two different levels: the axis
  between two successive contours;
* **branch** — the pointers reach one level only: the axis reaching into a lobe
  of one contour, ending in a dangling node;
* **hair** — a branch piece pruned as digitising noise (see
  :func:`medial_axis`); it is still a triangle vertex, but not drawn;
* **top**, **depression**, **level** — the axis of a face bounded by one level
  only (a closed contour with no other contour inside, and its like), set by
  :mod:`contourdtm.heights`;
* **frame** — pointers on the map frame only.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ._jit import inline_in_parallel, kernel, numba
from ._sorting import group
from .faces import FRAME, Faces

__all__ = ["MedialAxis", "medial_axis", "KINDS", "PRUNE_RATIO"]

log = logging.getLogger(__name__)

#: Kind codes of axis vertices, and their names.
KINDS = ("main", "branch", "hair", "top", "depression", "level", "frame")
MAIN, BRANCH, HAIR, TOP, DEPRESSION, LEVEL, FRAMEK = range(7)

#: An axis point is part of a significant branch when the axis beyond it reaches
#: a contour at least this many times farther than the point's own distance to
#: the contour. A piece of branch that stays inside the maximal disc of the
#: point it grows from describes nothing that the disc does not: it is a hair
#: made by digitising noise. The criterion is relative to the local width of the
#: face, so it is scale free.
PRUNE_RATIO = 1.5


@dataclass(frozen=True)
class MedialAxis:
    """The Medial Axis of all faces.

    Attributes
    ----------
    tri : ndarray (V,)
        The Delaunay triangle (index into ``Faces.simplices``) of each vertex.
    xy : ndarray (V, 2)
        Axis vertex coordinates (local).
    radius : ndarray (V,)
        Distance to the pointers.
    pointers : ndarray (V, 3)
        Indices (into ``Faces.points``) of the nearest contour or frame points.
    face : ndarray (V,)
    kind : ndarray (V,) of int8
        Index into :data:`KINDS` (tops and the like are set by the heights stage).
    lo, hi : ndarray (V,)
        Lowest / highest contour level among the pointers (NaN: frame only).
    edges : ndarray (E, 2)
        Axis graph edges (vertex pairs, i < j).
    root : ndarray (V,)
        The vertex each branch hangs from: the nearest main vertex along the
        axis, or, in a face without main line, the face's centre (the vertex
        with the largest radius).
    t : ndarray (V,)
        Distance along the axis from ``root``.
    parent : ndarray (V,)
        Next vertex towards ``root`` (-1 at a root).
    reach : ndarray (V,)
        Distance from the vertex along its branch, away from ``root``, to the
        contour: the paper's "length of the Branch plus the length of the
        shortest edge that connect the dangling end of the Branch with the
        contour", measured from this vertex (the longest such way when the
        branch forks).
    clamped : ndarray (V,) of bool
        Vertices that are the centroid of their triangle, not its circumcentre
        (see :func:`medial_axis`).
    """

    tri: np.ndarray
    xy: np.ndarray
    radius: np.ndarray
    pointers: np.ndarray
    face: np.ndarray
    kind: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    edges: np.ndarray
    root: np.ndarray
    t: np.ndarray
    parent: np.ndarray
    reach: np.ndarray
    clamped: np.ndarray

    @property
    def n_clamped(self) -> int:
        return int(self.clamped.sum())

    @property
    def n(self) -> int:
        return len(self.xy)


def circumcentres(p: np.ndarray):
    """Circumcentres and circumradii of triangles ``p`` (T, 3, 2) (:func:`_centres_and_sides`)."""
    p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 2)
    xy, r, _ = _centres_and_sides(p, np.arange(len(p), dtype=np.int64).reshape(-1, 3))
    return xy, r


@kernel(lambda *a: len(a[1]), error_model="numpy")
def _centres_and_sides(pts, simp):
    """Circumcentres and circumradii of the triangles ``simp`` of ``pts`` (NaN / inf for a degenerate
    one), and per side k (opposite corner k) whether the circumcentre is strictly on corner k's side of
    it."""
    m = len(simp)
    xy, r = np.empty((m, 2)), np.empty(m)
    side_ok = np.empty((m, 3), np.bool_)
    for t in numba.prange(m):
        i0, i1, i2 = simp[t, 0], simp[t, 1], simp[t, 2]
        ax, ay = pts[i0, 0], pts[i0, 1]
        bx, by = pts[i1, 0] - ax, pts[i1, 1] - ay
        cx, cy = pts[i2, 0] - ax, pts[i2, 1] - ay
        d = 2.0 * (bx * cy - by * cx)
        b2 = bx * bx + by * by
        c2 = cx * cx + cy * cy
        ux = (cy * b2 - by * c2) / d
        uy = (bx * c2 - cx * b2) / d
        xy[t, 0], xy[t, 1] = ax + ux, ay + uy
        r[t] = np.hypot(ux, uy)
        for k in range(3):
            o, a, b = simp[t, k], simp[t, (k + 1) % 3], simp[t, (k + 2) % 3]
            ex, ey = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1]
            so = ex * (pts[o, 1] - pts[a, 1]) - ey * (pts[o, 0] - pts[a, 0])
            sc = ex * (xy[t, 1] - pts[a, 1]) - ey * (xy[t, 0] - pts[a, 0])
            side_ok[t, k] = so * sc > 0
    return xy, r, side_ok


@numba.njit(cache=True)
def _reach_and_keep(order, parent, wpar, reach0, seed, radius):
    """Process vertices leaves first: reach[p] = max(reach[p], reach[v] + w)
    (a vertex that reaches no contour keeps its own radius), and propagate
    `keep` to the root so that pruning never disconnects the axis."""
    reach = reach0.copy()
    keep = seed.copy()
    for i in range(len(order)):
        v = order[i]
        p = parent[v]
        if p >= 0:
            r = reach[v] + wpar[v]
            if r > reach[p]:
                reach[p] = r
    for i in range(len(order)):
        v = order[i]
        if not np.isfinite(reach[v]):
            reach[v] = radius[v]
    for i in range(len(order)):
        v = order[i]
        keep[v] = keep[v] or reach[v] > PRUNE_RATIO * radius[v]
        p = parent[v]
        if p >= 0 and keep[v]:
            keep[p] = True
    return reach, keep


@numba.njit(cache=True)
def _level_range(level, simp):
    """The least and the greatest of the levels of each triangle's vertices (NaN: no level)."""
    lo, hi = np.full(len(simp), np.nan), np.full(len(simp), np.nan)
    for t in range(len(simp)):
        for k in range(3):
            v = level[simp[t, k]]
            if not np.isnan(v):
                if np.isnan(lo[t]) or v < lo[t]:
                    lo[t] = v
                if np.isnan(hi[t]) or v > hi[t]:
                    hi[t] = v
    return lo, hi


@numba.njit(cache=True, inline=inline_in_parallel)
def _axis_side(neighbors, constrained, vid, side_ok, i, g, k):
    """Side k of face triangle i (``g`` among all): -1 if no axis edge crosses it, else the neighbour
    j's index, plus n(j) if j's circumcentre is not strictly on its side of the edge ("weak"; n(j):
    ``len(side_ok)``)."""
    h = neighbors[g, k]
    if constrained[g, k] or h < 0 or vid[h] < 0:
        return -1
    j = vid[h]
    kb = 0  # j's side towards i (the first)
    for c in range(3):
        if neighbors[h, c] == g:
            kb = c
            break
    return j if side_ok[j, kb] else j + len(side_ok)


@kernel(lambda *a: len(a[2]))
def _axis_graph(neighbors, constrained, inside, vid, side_ok, xy):
    """The axis graph of the face triangles ``inside`` (``vid``: each triangle's index among them, -1 for
    the others): which are bad from the start (a circumcentre not finite, or not strictly on its side of
    a constrained side), the edges across the unconstrained sides (each pair once, ``(i, j)`` with
    ``i < j``, in order of i's side), and the "weak" ones (i, j) in both directions, in that order,
    where j's circumcentre is not strictly on its side of the edge (see :func:`medial_axis`). In
    parallel: one pass counts each triangle's, one fills them in."""
    n = len(inside)
    bad = np.zeros(n, np.bool_)
    ce, cw = np.zeros(n + 1, np.int64), np.zeros(n + 1, np.int64)
    for i in numba.prange(n):
        g = inside[i]
        b = not (np.isfinite(xy[i, 0]) and np.isfinite(xy[i, 1]))
        for k in range(3):
            b = b or (constrained[g, k] and not side_ok[i, k])
            j = _axis_side(neighbors, constrained, vid, side_ok, i, g, k)
            if j >= 0:
                ce[i + 1] += (j % n) > i
                cw[i + 1] += j >= n
        bad[i] = b
    ce, cw = np.cumsum(ce), np.cumsum(cw)
    e, wt, wn = np.empty((ce[n], 2), np.int64), np.empty(cw[n], np.int64), np.empty(cw[n], np.int64)
    for i in numba.prange(n):
        g = inside[i]
        a, w = ce[i], cw[i]
        for k in range(3):
            j = _axis_side(neighbors, constrained, vid, side_ok, i, g, k)
            if j >= 0:
                if (j % n) > i:
                    e[a, 0], e[a, 1] = i, j % n
                    a += 1
                if j >= n:
                    wt[w], wn[w] = i, j - n
                    w += 1
    return bad, e, wt, wn


@numba.njit(cache=True)
def _widest(face, r, skip):
    """Per face not ``skip``-ped (in order of face), its triangle of largest radius ``r`` (the first of
    equal ones; NaN only where all are): ``np.lexsort((-r, face))``'s first of each face."""
    best = np.full(len(skip), -1, np.int64)
    for i in range(len(face)):
        f = face[i]
        if not skip[f]:
            b = best[f]
            if b < 0 or r[i] > r[b] or (np.isnan(r[b]) and not np.isnan(r[i])):
                best[f] = i
    return best[best >= 0]


@kernel(lambda *a: len(a[1]))
def _any_on(line, simp, value):
    """Whether any vertex of each triangle has ``line`` value ``value``."""
    out = np.zeros(len(simp), np.bool_)
    for t in numba.prange(len(simp)):
        out[t] = line[simp[t, 0]] == value or line[simp[t, 1]] == value or line[simp[t, 2]] == value
    return out


@kernel(lambda *a: len(a[1]))
def _lengths(xy, a, b):
    """``hypot(xy[a] - xy[b])`` per pair (0 where ``b`` is negative)."""
    out = np.zeros(len(a))
    for i in numba.prange(len(a)):
        if b[i] >= 0:
            out[i] = np.hypot(xy[a[i], 0] - xy[b[i], 0], xy[a[i], 1] - xy[b[i], 1])
    return out


def _nearest_root(xy, e, roots, n, scale):
    """Per axis vertex, the length of the shortest path along the axis edges ``e`` to a root, its
    predecessor on that path (-1 at a root) and the root (Dijkstra from all roots at once).

    No shortest path runs along an edge between two roots (the second root is nearer), so only the
    edges with an end that is not a root are searched, from the roots at their ends: at 10^6 vertices
    (benchmarks/speed.py) 0.6 M of the 2.8 M edges. The search runs on the 0.75 M vertices they touch,
    renumbered in their order (so that ties break as on the whole graph), as a directed graph (the
    matrix holds each edge both ways): 0.62 -> 0.45 s. The other roots have length 0 and no
    predecessor, as Dijkstra gives them; vertices no root reaches get an infinite length."""
    root = np.zeros(n, bool)
    root[roots] = True
    e = e[~(root[e[:, 0]] & root[e[:, 1]])]
    t, pred, src = np.full(n, np.inf), np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    t[roots], src[roots] = 0.0, roots
    touched = np.zeros(n, bool)
    touched[e.ravel()] = True
    sources = roots[touched[roots]]
    if len(sources):
        sub = np.flatnonzero(touched)
        renum = np.full(n, -1, np.int64)
        renum[sub] = np.arange(len(sub))
        w = np.maximum(_lengths(xy, e[:, 0], e[:, 1]), 1e-12 * scale)
        ts, ps, ss = dijkstra(_graph(renum[e], w, len(sub)), directed=True, indices=renum[sources], min_only=True,
                              return_predecessors=True)
        reached = np.isfinite(ts)
        v = sub[reached]
        t[v], src[v] = ts[reached], sub[ss[reached]]
        ps = ps[reached]
        pred[v] = np.where(ps >= 0, sub[np.maximum(ps, 0)], -1)
    return t, pred, src


def _graph(e, w, n):
    """The symmetric sparse matrix of the undirected edges ``e`` (each pair once) with weights ``w``: the
    CSR matrix ``coo_matrix((w, w), (e, e reversed)).tocsr()`` makes (columns ascending in each row), made
    by a counting sort and a sort of each row's few columns."""
    rows, cols, data = np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]], np.r_[w, w]
    o, start = group(rows, n)
    o = _sort_rows(o, start, cols)
    return csr_matrix((data[o], cols[o], start), shape=(n, n))


@kernel(lambda *a: len(a[0]))
def _sort_rows(o, start, cols):
    """``o`` with each row's entries (``o[start[v]:start[v + 1]]``) sorted by column (insertion sort)."""
    for v in numba.prange(len(start) - 1):
        for i in range(start[v] + 1, start[v + 1]):
            x = o[i]
            j = i - 1
            while j >= start[v] and cols[o[j]] > cols[x]:
                o[j + 1] = o[j]
                j -= 1
            o[j + 1] = x
    return o


def medial_axis(faces: Faces) -> MedialAxis:
    """Compute the Medial Axis graph of every face, with pointers and classes.

    Implements section "The Medial Axis Transformation" (axis and pointers) and
    the classification of "Assigning elevations to the Medial Axis" (main
    lines, branches, dangling nodes). Hairs made by digitising noise are
    pruned by :data:`PRUNE_RATIO`; a vertex is kept whenever any vertex beyond
    it is kept, so pruning only ever removes the ends of branches and never
    disconnects the axis.
    """
    inside = np.flatnonzero(faces.face >= 0)
    simp = faces.simplices[inside]
    xy, r, side_ok = _centres_and_sides(np.ascontiguousarray(faces.points, dtype=np.float64),
                                        np.ascontiguousarray(simp, dtype=np.int64))
    # Where splitting could not make a segment Gabriel (contours closer than
    # the smallest split), a circumcentre can fall across a contour or the
    # frame. Such a triangle ("clamped") takes its centroid instead, and its
    # edges are triangulated from each side separately (see
    # contourdtm.tin.assemble); a neighbour across an ordinary edge whose own
    # circumcentre is not strictly on its side of that edge is clamped too,
    # until none is left, so that no triangle folds over another.
    # the axis graph: triangles adjacent across an unconstrained edge (its edges e, each pair once)
    vid = np.full(len(faces.simplices), -1, dtype=np.int64)
    vid[inside] = np.arange(len(inside))
    bad, e, wt, wn = _axis_graph(faces.neighbors, faces.constrained, inside, vid, side_ok, xy)
    for _ in range(1000):  # only the weak edges can spread it
        spread = bad[wt] & ~bad[wn]
        if not spread.any():
            break
        bad[wn[spread]] = True
    n_clamped = int(bad.sum())
    if n_clamped:
        p = faces.points[simp[bad]]
        cen = p.mean(axis=1)
        xy[bad] = cen
        r[bad] = np.min(np.hypot(*(p - cen[:, None, :]).transpose(2, 0, 1)), axis=1)
        log.info("axis: %d triangles clamped (circumcentre across a contour) and centred on their centroid",
                 n_clamped)
    lo, hi = _level_range(np.ascontiguousarray(faces.level, dtype=np.float64), np.ascontiguousarray(simp, np.int64))
    face = faces.face[inside]
    main = hi > lo
    n = len(inside)
    # roots: main vertices; in faces without a main vertex, the vertex of largest radius
    has_main = np.zeros(faces.n_faces, bool)
    has_main[face[main]] = True
    centre = _widest(face, r, has_main)
    roots = np.r_[np.flatnonzero(main), centre]
    if n == 0:
        empty = np.zeros(0, np.int64)
        return MedialAxis(inside, xy, r, simp, face, np.zeros(0, np.int8), lo, hi, np.zeros((0, 2), np.int64),
                          empty, np.zeros(0), empty, np.zeros(0), np.zeros(0, bool))
    t, pred, src = _nearest_root(xy, e, roots, n, max(faces.frame[2] - faces.frame[0],
                                                       faces.frame[3] - faces.frame[1]))
    unreached = ~np.isfinite(t)
    if unreached.any():  # cannot happen for a connected face; keep them as their own roots
        t[unreached] = 0.0
        src[unreached] = np.flatnonzero(unreached)
    wpar = _lengths(xy, np.arange(n), pred)
    # np.argsort(-t, kind="stable"), sorting only the lengths that are not 0 (most vertices are roots)
    far = np.flatnonzero(t > 0)
    order = np.r_[far[np.argsort(-t[far], kind="stable")], np.flatnonzero(t <= 0)]
    seed = main.copy()
    seed[roots] = True
    # a dangling end on the box that closes the continued contours is not an
    # end at a contour: it does not count for the reach of its branch
    on_box = _any_on(faces.line, simp, FRAME)
    reach, keep = _reach_and_keep(order, pred, wpar, np.where(on_box, -np.inf, r), seed, r)
    kind = np.full(n, BRANCH, dtype=np.int8)
    kind[main] = MAIN
    kind[~keep] = HAIR
    kind[np.isnan(lo)] = FRAMEK
    return MedialAxis(tri=inside, xy=xy, radius=r, pointers=simp, face=face, kind=kind, lo=lo, hi=hi, edges=e,
                      root=src, t=t, parent=pred, reach=reach, clamped=bad)
