"""The map decomposed into faces (:func:`decompose`).

The contour sample, the box that closes it and the spot heights are
triangulated together (:mod:`contourdtm.faces.cdt`), a large map in two
halves divided by a contour, one beside the other (:func:`_divide`); the faces
are the connected components of triangles that do not cross a segment; those
with encroached segments are refined (:mod:`contourdtm.faces.refine`).
"""
from __future__ import annotations

import concurrent.futures
import functools
import logging

import numpy as np
import shapely

from .._jit import kernel, numba
from .._sorting import spatial_order
from ..contours import ContourSet, Samples
from .cdt import check_duplicates, crossing_error, triangulate
from .frame import frame_points
from .refine import encroached, refine_faces
from .types import FRAME, SPOT, Faces

__all__ = ["decompose", "SPLIT_POINTS", "SPLIT_CANDIDATES"]

log = logging.getLogger(__name__)


def decompose(contours: ContourSet, samples: Samples, frame, spacing: float, max_iter: int = 8,
              min_split: float = 0.0, near=None, jobs=None, spots=None, executor=None) -> Faces:
    """Triangulate the contour sample and the frame, and split it into faces.

    Parameters
    ----------
    contours : ContourSet
    samples : Samples
        The contour sample (see :func:`~contourdtm.contours.sample_contours`).
    frame : (xmin, ymin, xmax, ymax)
        The box that closes the faces (local coordinates): the map frame, or
        the box returned by :func:`~contourdtm.faces.frame.close_beyond_frame`. Every sample must lie
        inside it.
    spacing : float
        Sample spacing along the box.
    near : ndarray of bool, optional
        Per segment of ``samples``: whether it is near the map. Only those are
        split (far beyond the frame, an axis point across a continued contour
        changes nothing in the map; see :func:`~contourdtm.faces.frame.close_beyond_frame`).
    min_split : float
        Segments shorter than this are not split further (where two contours
        come closer than that, no grid of that resolution can tell them apart).
    jobs : int, optional
        Threads for the faces that need splitting (default: all cores; the
        kernels let the GIL go; where numba's threading layer is not
        thread-safe, one after the other).
        Each face is refined on its own, so the result does not depend on
        ``jobs``. Unless 1, the two halves of a large map (see
        :data:`SPLIT_POINTS`) are triangulated one beside the other.
    executor : optional
        Where to refine the faces instead (anything with ``submit``: a
        ``dask.distributed.Client``, each face a task carrying its data).
    spots : (ndarray (S, 2), ndarray (S,)), optional
        Spot heights (local coordinates, values): free vertices of the
        triangulation, inside their face (see :mod:`contourdtm.spots`).
    max_iter : int
        Bound on the segment-splitting rounds of a face. Splitting also stops when no
        more than 0.05 % of the segments are still encroached (a whole
        re-triangulation is not worth a handful). The segments still
        encroached then are kept; the circumcentres that fall across them are
        moved into their triangles by :func:`contourdtm.axis.medial_axis`.

    Returns
    -------
    Faces

    Raises
    ------
    InputError
        Contours that cross (with where), or contour points that coincide.
    """
    xy = samples.xy.copy()
    xmin, ymin, xmax, ymax = frame
    if (xy[:, 0] < xmin - 1e-9).any() or (xy[:, 0] > xmax + 1e-9).any() or \
            (xy[:, 1] < ymin - 1e-9).any() or (xy[:, 1] > ymax + 1e-9).any():
        raise ValueError("contour samples outside the frame: clip the contours first")
    fxy, fseg = frame_points(xy, frame, spacing)
    sxy, sz = (np.zeros((0, 2)), np.zeros(0)) if spots is None else (np.asarray(spots[0], np.float64).reshape(-1, 2),
                                                                     np.asarray(spots[1], np.float64))
    line = np.r_[samples.line, np.full(len(fxy), FRAME), np.full(len(sxy), SPOT)]
    pts = np.vstack([xy, fxy, sxy])
    seg = np.vstack([samples.seg, fseg])
    segframe = np.r_[np.zeros(len(samples.seg), bool), np.ones(len(fseg), bool)]
    segnear = np.r_[np.ones(len(samples.seg), bool) if near is None else np.asarray(near, bool),
                    np.zeros(len(fseg), bool)]
    w, h = xmax - xmin, ymax - ymin
    min_len = max(1e-9 * np.hypot(w, h), min_split)
    # the whole map once: its faces, with what refining them needs. Above SPLIT_POINTS, in two halves along a
    # contour, one beside the other (see _divide; pythoncdt lets the GIL go)
    whole = functools.partial(_triangulated, pts, seg, segnear, min_len)
    halves = _divide(pts, seg, segframe, line, contours) if len(pts) >= SPLIT_POINTS else None
    if halves is None:
        res = whole()
    else:
        tasks = [functools.partial(whole, half=h) for h in halves[:2]]
        if jobs == 1:
            parts = [t() for t in tasks]
        else:
            with concurrent.futures.ThreadPoolExecutor(1) as ex:
                other = ex.submit(tasks[1])
                parts = [tasks[0](), other.result()]
        res = _joined(parts, seg, halves[2], len(pts))
    if res is None or isinstance(res, RuntimeError):
        # pythoncdt raises on coinciding points as on crossing segments: coinciding points are looked for
        # only then, and reported first (located); a half that could not be made, or joined, is made whole
        check_duplicates(pts, line, contours)
        res = whole() if res is None else res
    if isinstance(res, RuntimeError):
        raise crossing_error(res, pts, line, contours) from None
    simplices, neighbors, srow, can, enc, face = res
    constrained = srow >= 0
    n_split = 0
    contour_seg = seg[~segframe]
    if can.sum() > 5e-4 * len(seg):
        # then every face with segments to split, on its own (in parallel)
        simplices, neighbors, constrained, face, pts, line, contour_seg, n_split = refine_faces(
            pts, line, seg, segframe, segnear, simplices, neighbors, srow, face, can, enc, min_len,
            max_iter, jobs, executor)
    neighbors = np.where(constrained, -1, neighbors)  # faces meet only across contours and the box
    if n_split:
        log.info("faces: split %d segments to make the triangulation conforming", n_split)
    level = np.full(len(pts), np.nan)
    isc = line >= 0
    level[isc] = contours.levels[line[isc]]
    nf = int(face.max()) + 1 if len(face) else 0
    lo, hi, fr = _face_levels(simplices, face, level, line, nf)
    level[line == SPOT] = sz
    # the triangles in Z-order on the map (what is near on the map is near in memory for the stages that
    # follow: at 1e6 vertices, benchmarks/speed.py, axis 2.7-3.9 -> 2.0-2.6 s, heights 4.3-4.7 -> 3.3-4.1 s)
    simplices, neighbors, constrained, face = _in_order(simplices, neighbors, constrained, face,
                                                        spatial_order(pts, simplices, bounds=frame))
    return Faces(points=pts, line=line, level=level, simplices=simplices, neighbors=neighbors,
                 constrained=constrained, face=face, face_lo=lo, face_hi=hi, face_frame=fr,
                 frame=tuple(frame), n_split=n_split, seg=contour_seg)


#: Points from which the whole map is triangulated in two halves, one beside the other (:func:`_divide`).
SPLIT_POINTS = 100_000
#: The contours from box to box that :func:`_divide` weighs (those that look most even).
SPLIT_CANDIDATES = 4


def _divide(pts, seg, segframe, line, contours):
    """Two halves of the map, divided by a contour that runs from box to box.

    Such a contour and the box on either side of it close a region, and the
    constrained Delaunay triangulation of the map restricted to one is that
    region's own (no point beyond the contour is visible from a triangle on
    this side of it), up to the choice among cocircular points. So the two
    halves are triangulated apart, one beside the other (pythoncdt lets the
    GIL go), and joined (:func:`_joined`); on ``benchmarks/speed.py``'s 1e6
    case, 1.41 M points, the whole map in one took 2.3-2.9 s, the halves
    (554 k and 862 k points) 1.0-1.2 and 1.6-1.8 s beside each other.

    Of the :data:`SPLIT_CANDIDATES` contours from box to box that look the
    most even (counting the points of the lines that reach the box, by where
    they do, and the box's own), the one that leaves the most points on its
    smaller side is taken, the contours (by a vertex off the box) and the
    spot heights on each side found by a point-in-polygon test. A contour
    that makes a ring beyond the map (its two continuations meet) does not
    reach the box.

    Returns
    -------
    ((points, segment rows, rows of its boundary), the same for the other half, the dividing contour's
    segment rows), or None where no contour runs from box to box, or where the smaller half would hold
    fewer than a quarter of the points.
    """
    n = len(pts)
    frows = np.flatnonzero(segframe)
    ring = seg[frows, 0]  # the box's points in order; frame segment frows[k] runs from ring[k] to ring[k + 1]
    on_box = line[ring]
    nl = contours.n_lines
    size = np.bincount(line[line >= 0], minlength=nl)
    p = np.flatnonzero(on_box >= 0)
    lines, first_at, ends = np.unique(on_box[p], return_index=True, return_counts=True)
    last_at = len(p) - 1 - np.unique(on_box[p][::-1], return_index=True)[1]
    i_of, j_of = p[first_at], p[last_at]  # each line's first and last place on the box
    cand = np.flatnonzero(ends == 2)
    if len(cand) == 0:
        return None
    # the points on either side, counting only the lines that reach the box and the box's points: a line
    # is on the side of its first place on the box
    w = (line[ring] == FRAME).astype(np.int64)
    w[i_of] += size[lines]
    cum = np.r_[0, np.cumsum(w)]
    inner = cum[j_of[cand]] - cum[i_of[cand] + 1]
    known = cum[-1] - size[lines[cand]]
    cand = cand[np.argsort(-np.minimum(inner, known - inner), kind="stable")[:SPLIT_CANDIDATES]]
    pos = np.full(n, -1, np.int64)
    pos[ring] = np.arange(len(ring))
    crow = np.flatnonzero(~segframe)
    cline = line[seg[crow, 0]]
    # a point of each line off the box (its first vertex, unless the box is the map frame and that is on it)
    first = np.array(contours.offsets[:-1], np.int64)
    on = np.flatnonzero(pos[first] >= 0)
    if len(on):
        off = np.flatnonzero(np.isin(line, on) & (pos < 0))
        have, at = np.unique(line[off], return_index=True)
        if len(have) < len(on):
            return None  # a line along the box
        first[have] = off[at]
    reps = pts[first]
    spots = np.flatnonzero(line == SPOT)
    frame_pts = np.flatnonzero(line == FRAME)
    best = None
    for c, i, j in zip(lines[cand], i_of[cand], j_of[cand]):
        rows = crow[cline == c]
        merged = shapely.line_merge(shapely.multilinestrings(shapely.linestrings(pts[seg[rows]])))
        if shapely.get_type_id(merged) != 1:  # not one LineString
            continue
        path = shapely.get_coordinates(merged)
        if not (path[0] == pts[ring[j]]).all():
            path = path[::-1]
        if not ((path[0] == pts[ring[j]]).all() and (path[-1] == pts[ring[i]]).all()):
            continue
        poly = shapely.Polygon(np.vstack([pts[ring[i:j + 1]], path[1:]]))
        if not poly.is_valid:
            continue
        shapely.prepare(poly)
        side = shapely.contains_xy(poly, reps[:, 0], reps[:, 1])
        side[c] = False
        fin = (pos[frame_pts] > i) & (pos[frame_pts] < j)
        sin = shapely.contains_xy(poly, pts[spots, 0], pts[spots, 1])
        count = int(size[side].sum() + fin.sum() + sin.sum())
        small = min(count, n - size[c] - count)
        if best is None or small > best[0]:
            best = (small, c, rows, i, j, side, fin, sin)
    if best is None or best[0] < n / 4:
        return None
    small, c, rows, i, j, side, fin, sin = best
    inside = np.zeros(n, bool)  # half 0: the side the box's points i..j are on
    isc = line >= 0
    inside[isc] = side[line[isc]]
    inside[frame_pts[fin]] = True
    inside[spots[sin]] = True
    divide = line == c
    k = np.arange(len(frows))
    box0 = (k >= i) & (k < j)
    seg0 = np.zeros(len(seg), bool)
    seg0[crow] = side[cline]
    seg0[frows] = box0
    halves = []
    for mine, srows, box in ((inside, seg0, box0), (~inside, ~seg0, ~box0)):
        srows = srows.copy()
        srows[rows] = True
        halves.append((np.flatnonzero(mine | divide), np.flatnonzero(srows), np.r_[rows, frows[box]]))
    return halves[0], halves[1], rows


def _triangulated(pts, seg, segnear, min_len, half=None):
    """The whole map's triangulation, or a half's (``half``: points, segment rows and boundary rows, from
    :func:`_divide`), with what :func:`decompose` needs of it: (simplices, neighbors, the segment row of
    each side (of ``seg``; -1: none), the segments to split (of ``seg``), the encroaching sides
    (triangles, sides), the face labels), the points in the map's numbering (a half's triangles and
    neighbours its own). pythoncdt's RuntimeError (a crossing) is returned; so is None where a half's
    boundary is not all edges."""
    if half is None:
        rows = np.arange(len(seg))
        try:
            simplices, neighbors = triangulate(pts, seg)
        except RuntimeError as e:
            return e
    else:
        idx, rows, bounds = half
        local = np.full(len(pts), -1, np.int64)
        local[idx] = np.arange(len(idx))
        try:
            res = triangulate(pts[idx], local[seg[rows]], within=local[seg[bounds]])
        except RuntimeError as e:
            return e
        if res is None:
            return None
        simplices, neighbors = idx[res[0]], res[1]
    srow, bad, enc = encroached(pts, seg[rows], simplices, segnear[rows], min_len)
    srow = np.where(srow >= 0, rows[srow], -1)  # rows of seg
    can = np.zeros(len(seg), bool)
    can[rows] = bad
    return simplices, neighbors, srow, can, enc, _label(neighbors, srow >= 0)


def _joined(parts, seg, divide, n):
    """The two halves' :func:`_triangulated` as one (the second's triangles after the first's), neighbours
    across the dividing segments (rows ``divide`` of ``seg``) joined, the faces numbered on (no face
    crosses the divide); None if a half is missing or a dividing segment is not one side of a triangle
    on either side."""
    if any(p is None or isinstance(p, RuntimeError) for p in parts):
        return None
    (s0, n0, c0, can0, e0, f0), (s1, n1, c1, can1, e1, f1) = parts
    m = len(s0)
    simplices = np.vstack([s0, s1])
    n1[n1 >= 0] += m
    neighbors = np.vstack([n0, n1])
    d = seg[divide]
    keys = np.sort(np.minimum(d[:, 0], d[:, 1]) * n + np.maximum(d[:, 0], d[:, 1]))
    t, k = np.nonzero(neighbors < 0)  # the sides on the box, and those on the divide
    a, b = simplices[t, (k + 1) % 3], simplices[t, (k + 2) % 3]
    e = np.minimum(a, b) * n + np.maximum(a, b)
    on = np.isin(e, keys)
    t, k, e = t[on], k[on], e[on]
    o = np.argsort(e, kind="stable")
    t, k, e = t[o], k[o], e[o]
    if len(e) != 2 * len(keys) or not (e[0::2] == keys).all() or not (e[1::2] == keys).all():
        return None
    t0, k0, t1, k1 = t[0::2], k[0::2], t[1::2], k[1::2]
    if ((t0 < m) == (t1 < m)).any():
        return None
    neighbors[t0, k0] = t1
    neighbors[t1, k1] = t0
    face = np.r_[f0, f1 + (int(f0.max()) + 1 if len(f0) else 0)]
    enc = (np.r_[e0[0], e1[0] + m], np.r_[e0[1], e1[1]])
    return simplices, neighbors, np.vstack([c0, c1]), can0 | can1, enc, face


@numba.njit(cache=True)
def _face_levels(simplices, face, level, line, nf):
    """Per face: the least and the greatest level of its triangles' contour points (NaN: none), and
    whether a triangle of it has a frame point."""
    lo, hi = np.full(nf, np.inf), np.full(nf, -np.inf)
    fr = np.zeros(nf, np.bool_)
    for t in range(len(simplices)):
        f = face[t]
        for k in range(3 if f >= 0 else 0):
            v = simplices[t, k]
            if line[v] >= 0 and np.isfinite(level[v]):
                lo[f], hi[f] = min(lo[f], level[v]), max(hi[f], level[v])
            fr[f] |= line[v] == FRAME
    for f in range(nf):
        if not np.isfinite(lo[f]):
            lo[f] = hi[f] = np.nan
    return lo, hi, fr


def _in_order(simplices, neighbors, constrained, face, order):
    """The triangles in ``order``, their neighbours renumbered."""
    return _in_order_kernel(np.ascontiguousarray(simplices, np.int64), np.ascontiguousarray(neighbors, np.int64),
                            np.ascontiguousarray(constrained), np.ascontiguousarray(face, np.int64),
                            np.ascontiguousarray(order, np.int64))


@kernel(lambda *a: len(a[4]))
def _in_order_kernel(simplices, neighbors, constrained, face, order):
    """:func:`_in_order` in one parallel pass (numpy's gathers of the 2.9 M triangles at 1e6 vertices: 0.63 s)."""
    m = len(order)
    where = np.empty(m, np.int64)
    for i in numba.prange(m):
        where[order[i]] = i
    simp, nb = np.empty_like(simplices), np.empty_like(neighbors)
    con, fc = np.empty_like(constrained), np.empty_like(face)
    for i in numba.prange(m):
        t = order[i]
        fc[i] = face[t]
        for k in range(3):
            simp[i, k] = simplices[t, k]
            con[i, k] = constrained[t, k]
            u = neighbors[t, k]
            nb[i, k] = where[u] if u >= 0 else -1
    return simp, nb, con, fc


def _label(neighbors, constrained):
    """Connected components of triangles, not crossing constrained edges,
    numbered 0.. in the order of their first triangle."""
    return _label_kernel(np.ascontiguousarray(neighbors, np.int64), np.ascontiguousarray(constrained))


@numba.njit(cache=True)
def _label_kernel(neighbors, constrained):
    """:func:`_label`: each unlabelled triangle, in order, starts a component, filled through its
    unconstrained edges (a depth-first walk)."""
    lab = np.full(len(neighbors), -1, np.int64)
    stack = np.empty(len(neighbors), np.int64)
    nlab = 0
    for t0 in range(len(neighbors)):
        if lab[t0] >= 0:
            continue
        lab[t0] = nlab
        stack[0] = t0
        top = 1
        while top:
            top -= 1
            t = stack[top]
            for k in range(3):
                u = neighbors[t, k]
                if u >= 0 and not constrained[t, k] and lab[u] < 0:
                    lab[u] = nlab
                    stack[top] = u
                    top += 1
        nlab += 1
    return lab
