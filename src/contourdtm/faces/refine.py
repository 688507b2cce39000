"""The refinement: the contour segments of every face split until they are Gabriel edges.

A segment is encroached where a triangle beside it has an angle of 90 degrees
or more opposite it (:func:`encroached`): its diametral circle holds another
point. :func:`refine_faces` splits the encroached segments near the map, face
by face, each face on its own (in threads, or as tasks on an executor), until
none is left or a round is not worth it: then no circumcentre lies across a
contour from its triangle (Ruppert's lemma; see :mod:`contourdtm.faces`). The
split points are inserted into the face's triangles with Lawson's flips, by
floating-point predicates with Shewchuk's error bounds; where those cannot be
certain, each round is a new triangulation of the face
(:func:`contourdtm.faces.cdt.triangulate`).
"""
from __future__ import annotations

import concurrent.futures
import os

import numpy as np

from .._jit import kernel, numba
from .._sorting import group, unique
from ..parallel import kernels_thread_safe, map_ordered
from .cdt import triangulate
from .segments import side_segments
from .types import FRAME

__all__ = ["encroached", "refine_faces"]


def encroached(pts, seg, simplices, segnear, min_len):
    """The segments of a triangulation that are not Gabriel edges, to split.

    A segment is encroached where a triangle on either side of it has an
    angle opposite it of 90 degrees or more (that vertex lies in the
    segment's diametral circle).

    Parameters
    ----------
    pts : ndarray (P, 2)
        Points.
    seg : ndarray (K, 2) of int
        Segments (point index pairs), each a side of the triangles.
    simplices : ndarray (T, 3) of int
        Counter-clockwise triangles.
    segnear : ndarray (K,) of bool
        Whether each segment is near the map (only those are split).
    min_len : float
        Segments no longer than this are not split.

    Returns
    -------
    srow : ndarray (T, 3) of int64
        The segment row of each side of the triangles (see
        :func:`~contourdtm.faces.segments.side_segments`).
    split : ndarray (K,) of bool
        The segments to split: encroached, near the map and longer than
        ``min_len``.
    sides : (ndarray, ndarray)
        The encroached sides: triangles, and their segment sides (side k: the
        edge opposite vertex k) whose opposite angle is 90 degrees or more, in
        row-major order (near the map or not, long or not).
    """
    simplices = np.ascontiguousarray(simplices, np.int64)
    srow = side_segments(simplices, seg, len(pts))
    t, k = _encroaching(np.ascontiguousarray(pts, dtype=np.float64), simplices, srow >= 0)
    bad = np.zeros(len(seg), bool)
    bad[srow[t, k]] = True
    seglen = np.hypot(*(pts[seg[:, 1]] - pts[seg[:, 0]]).T)
    return srow, bad & (seglen > min_len) & segnear, (t, k)


@numba.njit(cache=True, inline="always")
def _encroaches(pts, o, p, q):
    """Whether vertex o sees the side p-q at 90 degrees or more (it lies in the side's diametral
    circle)."""
    ux, uy = pts[p, 0] - pts[o, 0], pts[p, 1] - pts[o, 1]
    vx, vy = pts[q, 0] - pts[o, 0], pts[q, 1] - pts[o, 1]
    dx, dy = pts[p, 0] - pts[q, 0], pts[p, 1] - pts[q, 1]
    return ux * vx + uy * vy <= 1e-12 * (dx * dx + dy * dy)


@numba.njit(cache=True, nogil=True)
def _encroaching(pts, simplices, constrained):
    """The constrained sides (triangle, side k: the edge opposite vertex k) whose opposite angle is 90
    degrees or more, in row-major order."""
    n = 0
    tt = np.empty(constrained.sum(), np.int64)
    kk = np.empty(len(tt), np.int64)
    for t in range(len(simplices)):
        for k in range(3):
            if constrained[t, k] and _encroaches(pts, simplices[t, k], simplices[t, (k + 1) % 3],
                                                 simplices[t, (k + 2) % 3]):
                tt[n], kk[n] = t, k
                n += 1
    return tt[:n], kk[:n]


#: what the threads of refine_faces read
_SHARED: dict = {}


def refine_faces(pts, line, seg, segframe, segnear, simplices, neighbors, srow, face, can, enc, min_len,
                  max_iter, jobs, executor=None):
    """Make every face whose segments are encroached conforming, face by face:
    its own constrained Delaunay triangulation of its own points and segments
    (which is the whole map's, restricted to the face: its triangles in it),
    split until Gabriel (:func:`_refine_face`). A contour segment between two
    faces may so be split on one side only; the surface stays continuous
    (both sides are at the contour's level).

    A face is refined only where its own first round would split: where more
    than 0.05 % of its segments are encroached from inside it (``enc``: the
    whole map's encroaching triangle sides; the face's own triangulation is
    the same triangles). The others keep the whole map's triangles: at 1e6
    vertices (benchmarks/speed.py), 476 of the 1171 faces with an encroached
    segment, 2.1 M of their 2.4 M vertices, which split nothing.

    Parameters
    ----------
    pts, line : ndarray (P, 2), ndarray (P,)
        The points of the whole map and their lines (as :class:`~contourdtm.faces.types.Faces`).
    seg : ndarray (K, 2) of int
        Every segment: contour, continuation and box segments.
    segframe, segnear : ndarray (K,) of bool
        Whether each segment is on the box, and whether it is near the map.
    simplices, neighbors : ndarray (T, 3) of int
        The whole map's constrained Delaunay triangulation.
    srow : ndarray (T, 3) of int
        The segment row of each side of the triangles (-1: none; see
        :func:`~contourdtm.faces.segments.side_segments`).
    face : ndarray (T,) of int
        Face of each triangle.
    can : ndarray (K,) of bool
        The segments to split (see :func:`encroached`).
    enc : (ndarray, ndarray)
        The encroaching triangle sides (triangles, sides; see
        :func:`encroached`).
    min_len : float
        Segments no longer than this are not split.
    max_iter : int
        Bound on the splitting rounds of a face.
    jobs : int or None
        Threads (None: all cores; one after the other where numba's
        threading layer is not thread-safe).
    executor : optional
        Where to refine the faces instead (anything with ``submit``, such as
        a ``dask.distributed.Client``; each face a task carrying its data).

    Returns
    -------
    simplices, neighbors : ndarray (T', 3) of int64
        The triangles, those of the faces kept first (in order), then each
        refined face's; neighbours renumbered (-1: none, or across a
        refined face's boundary).
    constrained : ndarray (T', 3) of bool
        Whether each side is a segment.
    face : ndarray (T',)
        Face of each triangle.
    pts, line : ndarray
        The points, with the split points appended, face after face.
    contour_seg : ndarray (K', 2) of int64
        The contour segments after splitting, each (lower, higher point
        index), sorted.
    n_split : int
        How many segments were split.
    """
    n = len(pts)
    simplices = np.ascontiguousarray(simplices, np.int64)
    constrained = srow >= 0
    nf = int(face.max()) + 1
    # each face's segments: its constrained sides, less one of the two of each segment inside it (a dangling
    # line has the face on both sides)
    n_seg = _segment_counts(constrained, neighbors, face, nf)
    # the segments to split, per face, from inside it: the distinct (face, segment) of the encroaching sides
    r = srow[enc]
    fe, r = face[enc[0]][r >= 0], r[r >= 0]
    code = unique(fe[can[r]] * np.int64(len(seg)) + r[can[r]])
    n_can = np.bincount(code // len(seg), minlength=nf)
    cand = unique(code // len(seg))  # the faces with a segment to split from inside them
    todo = cand[(n_can[cand] > 5e-4 * n_seg[cand]) & (max_iter > 0)]
    # the vertices and the segments (ascending) of those refined, for all of them at once: sorted (face, item)
    # pairs (face labels are small integers: a lookup table)
    in_todo = np.isin(face, todo, kind="table")
    tt = np.flatnonzero(in_todo)
    verts, vstart = _pairs(np.repeat(face[tt], 3), simplices[tt].ravel(), todo)
    con = srow[tt]
    rows, kstart = _pairs(np.repeat(face[tt], (con >= 0).sum(axis=1)), con[con >= 0], todo)
    del con
    # the first round's splits, as each face's own triangulation would find them (the same triangles): the
    # segments encroached from inside it, as positions in its segment rows
    first = _first_splits(rows, kstart, todo, code, len(seg))
    # each face's triangles (in order), in its own numbering: its vertices' positions in its vertices, its
    # neighbours' in its triangles (-1 across its boundary)
    o, tstart = group(face[tt], nf)
    tt = tt[o]
    tstart = tstart[np.r_[todo, todo[-1] + 1]] if len(todo) else np.zeros(1, np.int64)
    rank = np.repeat(np.arange(len(todo)), np.diff(tstart))
    pos = np.full(len(simplices), -1, np.int64)
    pos[tt] = np.arange(len(tt)) - tstart[rank]
    loc_simp = _local_vertices(verts, vstart, simplices, tt, tstart, n)
    nbt = neighbors[tt]
    loc_nb = np.where((nbt >= 0) & (face[np.maximum(nbt, 0)] == face[tt][:, None]), pos[np.maximum(nbt, 0)], -1)
    del pos, nbt, rank
    tasks = [(int(f), verts[vstart[i]:vstart[i + 1]], rows[kstart[i]:kstart[i + 1]], first[i],
              loc_simp[tstart[i]:tstart[i + 1]], loc_nb[tstart[i]:tstart[i + 1]]) for i, f in enumerate(todo)]
    # the contour segments of the faces kept as they are (beside the faces' threads, if they run in threads)
    def kept_segments():
        kept = np.zeros(len(seg), bool)
        r = srow[~in_todo]
        kept[r[r >= 0]] = True
        return kept & ~segframe

    kept_seg = None
    if executor is not None:  # each task carries its face's data (a Dask cluster's workers share nothing)
        results = map_ordered(executor, _refine_face, [_face_data(tk, pts, line, seg, segframe, segnear, min_len,
                                                                   max_iter) for tk in tasks])
    else:
        _SHARED.update(pts=pts, line=line, seg=seg, segframe=segframe, segnear=segnear, min_len=min_len,
                       max_iter=max_iter)
        jobs = (os.cpu_count() or 1) if jobs is None else max(1, int(jobs))
        try:
            if jobs > 1 and len(tasks) > 1 and kernels_thread_safe():
                # the kernel lets the GIL go: the faces in threads, the results in order
                with concurrent.futures.ThreadPoolExecutor(jobs) as ex:
                    running = ex.map(_refine_face, tasks)
                    kept_seg = kept_segments()
                    results = list(running)
            else:
                results = [_refine_face(tk) for tk in tasks]
        finally:
            _SHARED.clear()
    # put the refined faces in place of their first triangulation: the kept triangles first (in order), then
    # each refined face's, written once into arrays of the final size
    keep = ~in_todo
    renum = np.cumsum(keep) - 1
    ntri = int(renum[-1]) + 1 if len(renum) else 0
    total = ntri + sum(len(res[2]) for res in results)
    out_simp, out_nb = np.empty((total, 3), np.int64), np.empty((total, 3), np.int64)
    out_con, out_face = np.empty((total, 3), np.bool_), np.empty(total, face.dtype)
    _put_kept(simplices, neighbors, constrained, face, keep, renum, out_simp, out_nb, out_con, out_face)
    # contour segments: those of the faces kept as they were, and the refined faces' own
    kept_seg = kept_segments() if kept_seg is None else kept_seg
    add_pts, add_line, segs, n_split = [], [], [seg[kept_seg]], 0
    base = n
    for (f, verts, *_), (loc_pts, loc_line, loc_simp, loc_nb, loc_con, loc_seg, loc_split) in zip(tasks, results):
        gid = np.r_[verts, base + np.arange(len(loc_pts))]
        base += len(loc_pts)
        add_pts.append(loc_pts)
        add_line.append(loc_line)
        rows = slice(ntri, ntri + len(loc_simp))
        out_simp[rows], out_nb[rows] = gid[loc_simp], np.where(loc_nb >= 0, loc_nb + ntri, -1)
        out_con[rows], out_face[rows] = loc_con, f
        segs.append(gid[loc_seg])
        ntri += len(loc_simp)
        n_split += loc_split
    pts = np.vstack([pts] + add_pts)
    line = np.concatenate([line] + add_line)
    s = np.vstack(segs)
    # the rows' unique, as np.unique(axis=0) sorts them, each row's ends in order (np.sort(axis=1) of pairs is
    # slow)
    code = unique(np.minimum(s[:, 0], s[:, 1]) * np.int64(len(pts)) + np.maximum(s[:, 0], s[:, 1]))
    contour_seg = np.column_stack([code // len(pts), code % len(pts)])
    return out_simp, out_nb, out_con, out_face, pts, line, contour_seg, n_split


@numba.njit(cache=True, nogil=True)
def _local_vertices(verts, vstart, simplices, tt, tstart, n):
    """Face i's triangles ``simplices[tt[tstart[i]:tstart[i + 1]]]`` in its own numbering: their vertices'
    positions in its vertices ``verts[vstart[i]:vstart[i + 1]]`` (a table of the map's vertices, filled
    face by face; a binary search of every vertex took 0.1 s at 1e6)."""
    where = np.empty(n, np.int64)
    out = np.empty((len(tt), 3), np.int64)
    for i in range(len(vstart) - 1):
        for k in range(vstart[i], vstart[i + 1]):
            where[verts[k]] = k - vstart[i]
        for r in range(tstart[i], tstart[i + 1]):
            for c in range(3):
                out[r, c] = where[simplices[tt[r], c]]
    return out


@kernel(lambda *a: len(a[0]))
def _put_kept(simplices, neighbors, constrained, face, keep, renum, out_simp, out_nb, out_con, out_face):
    """The triangles ``keep`` into rows ``renum`` of the outputs, their neighbours renumbered (-1: one not
    kept, or none)."""
    for t in numba.prange(len(simplices)):
        if keep[t]:
            r = renum[t]
            for k in range(3):
                h = neighbors[t, k]
                out_simp[r, k], out_con[r, k] = simplices[t, k], constrained[t, k]
                out_nb[r, k] = renum[h] if h >= 0 and keep[h] else -1
            out_face[r] = face[t]


@numba.njit(cache=True)
def _segment_counts(constrained, neighbors, face, nf):
    """Per face (of the triangles in one, ``face`` >= 0), its constrained sides, less half of those with
    a neighbour in the same face."""
    n_side, n_inner = np.zeros(nf, np.int64), np.zeros(nf, np.int64)
    for t in range(len(face)):
        for k in range(3 if face[t] >= 0 else 0):
            if constrained[t, k]:
                n_side[face[t]] += 1
                h = neighbors[t, k]
                if h >= 0 and face[h] == face[t]:
                    n_inner[face[t]] += 1
    return n_side - n_inner // 2


def _pairs(labels, item, groups):
    """The distinct items of each group (ascending), for the groups ``groups`` (ascending, non-negative
    integers; ``labels``: each item's group): the items one group after the other, and each group's
    start."""
    n = int(max(labels.max(initial=-1), groups.max(initial=-1))) + 1
    o, start = group(labels, n)  # the items by group (a stable counting sort)
    return _pairs_kernel(np.ascontiguousarray(item, np.int64), o, start, np.ascontiguousarray(groups, np.int64))


@kernel(lambda *a: len(a[0]))
def _pairs_kernel(item, o, start, groups):
    """The groups in parallel: each one's distinct items where its items were, then packed."""
    ng = len(groups)
    buf = np.empty(len(item), np.int64)
    count = np.zeros(ng + 1, np.int64)
    for i in numba.prange(ng):
        g = groups[i]
        v = np.sort(item[o[start[g]:start[g + 1]]])
        c = 0
        for k in range(len(v)):
            if k == 0 or v[k] != v[k - 1]:
                buf[start[g] + c] = v[k]
                c += 1
        count[i + 1] = c
    gstart = np.cumsum(count)
    out = np.empty(gstart[ng], np.int64)
    for i in numba.prange(ng):
        g = groups[i]
        for k in range(count[i + 1]):
            out[gstart[i] + k] = buf[start[g] + k]
    return out, gstart


def _first_splits(rows, kstart, todo, code, nseg):
    """Per face of ``todo`` (its segment rows ``rows[kstart[i]:kstart[i + 1]]``), the positions in them of
    the segments to split first: those of ``code`` (face * nseg + row, ascending) of the face."""
    face_of = np.repeat(np.asarray(todo, np.int64), np.diff(kstart))
    key = face_of * np.int64(nseg) + rows
    o = np.argsort(key, kind="stable")
    want = code[np.isin(code // nseg, todo, kind="table")] if len(code) else code
    at = np.sort(o[np.searchsorted(key, want, sorter=o)])  # ascending, so one face's after the other's
    starts = np.searchsorted(at, kstart)
    return [at[starts[i]:starts[i + 1]] - kstart[i] for i in range(len(todo))]


def _face_data(task, pts, line, seg, segframe, segnear, min_len, max_iter):
    """A face's task with its own data (see :func:`_refine_face`)."""
    f, verts, rows, first, simp, nb = task
    # the segments' ends among the face's vertices (ascending; every end is one of them)
    return dict(pts=pts[verts], line=line[verts], seg=np.searchsorted(verts, seg[rows]), segframe=segframe[rows],
                segnear=segnear[rows], min_len=min_len, max_iter=max_iter, first=first, simp=simp, nb=nb)


def _refine_face(task):
    """One face, on its own: see :func:`refine_faces`. ``task``: its data
    (:func:`_face_data`), or (face, vertices, segment rows, the positions in
    those of the segments to split first, its triangles and their
    neighbours in the face, in its numbering) of the data in ``_SHARED``.
    Returns its new points (coordinates and lines), triangles, neighbours
    and constrained flags in local numbering (its old points first, then the
    new ones), its contour segments, and how many it split.

    The split points are inserted into the face's triangles by
    :func:`_refine_kernel`, with floating-point predicates; where one of
    those cannot be certain of its sign (four points on one circle, or
    nearly: at 1e6 vertices, benchmarks/speed.py, 2 of the 1049 faces), the
    face is refined by :func:`_refine_face_exactly`, each round a new
    constrained Delaunay triangulation of it (pythoncdt, exact predicates):
    the same triangulation, up to the choice of a diagonal between four
    points on one circle. (pythoncdt cannot start from given triangles: a
    face's, out of the whole map's.)"""
    g = task if isinstance(task, dict) else _face_data(task, **_SHARED)
    c = np.ascontiguousarray
    pts, seg, simp = c(g["pts"], np.float64), c(g["seg"], np.int64), c(g["simp"], np.int64)
    out = _refine_kernel(pts, c(g["line"], np.int64), seg, c(g["segframe"], np.bool_), c(g["segnear"], np.bool_),
                         simp, c(g["nb"], np.int64), side_segments(simp, seg, len(pts)), c(g["first"], np.int64),
                         float(g["min_len"]), int(g["max_iter"]))
    return out[:-1] if out[-1] else _refine_face_exactly(g)


def _refine_face_exactly(g):
    """:func:`_refine_face` of the face's data ``g``, each round a new triangulation of the whole face."""
    pts, line, seg, segframe, segnear = g["pts"], g["line"], g["seg"], g["segframe"], g["segnear"]
    n0 = len(pts)
    n_split = 0
    for it in range(g["max_iter"] + 1):
        if it == 0:  # the whole map's triangles in the face are its own: their encroached segments
            idx = np.asarray(g["first"], np.int64)
        else:
            simp, nb = triangulate(pts, seg, holes=True)
            con, can, _ = encroached(pts, seg, simp, segnear, g["min_len"])
            con = con >= 0
            if can.sum() <= 5e-4 * len(seg) or it == g["max_iter"]:
                break
            idx = np.flatnonzero(can)
        pts, line, seg, segframe, segnear = _split_segments(pts, line, seg, segframe, segnear,
                                                            np.asarray(idx, np.int64), n0)[:5]
        n_split += len(idx)
    return pts[n0:], line[n0:], simp, nb, con, seg[~segframe], n_split


@numba.njit(cache=True, nogil=True)
def _refine_kernel(pts, line, seg, segframe, segnear, simp, nb, srow, first, min_len, max_iter):
    """A face's refinement (see :func:`refine_faces`): its points (and
    their lines), its segments (rows of point pairs, with whether each is
    on the box and near the map), its triangles and their neighbours in the
    face (counter-clockwise, the whole map's in it: its constrained Delaunay
    triangulation), the segment row of each of their sides
    (:func:`~contourdtm.faces.segments.side_segments`), and the segments to split first (rows).

    Round by round, the segments to split are split (:func:`_split_at`),
    each at its new point inserted where it lies (:func:`_split_kernel`),
    and the face's triangulation is so kept its constrained Delaunay
    triangulation, which a new triangulation of the whole face gave before
    (at 1e6 vertices, benchmarks/speed.py: 1049 faces, 441 k vertices, for
    2391 splits). The first round's are given: those the whole map's
    triangles find encroached from inside the face. Each later round splits
    the segments it finds encroached (:func:`_encroached_rows`), unless they
    are no more than 0.05 % of the face's segments (a whole re-triangulation
    was not worth a handful), or ``max_iter`` rounds have split. Serial (see
    :func:`~contourdtm.faces.segments.side_segments`). Returns (the new points, their lines,
    triangles, neighbours, constrained sides, the contour segments, the
    number of splits, and whether every predicate was certain: if not, it
    stops there, and the rest is not to be used)."""
    n0 = len(pts)
    idx = first
    n_split = 0
    for it in range(max_iter + 1):
        if it > 0:
            idx = np.flatnonzero(_encroached_rows(pts, simp, srow, seg, segnear, min_len))
            if len(idx) <= 5e-4 * len(seg) or it == max_iter:
                break
        ns = len(seg)
        pts, line, seg, segframe, segnear, a, new = _split_segments(pts, line, seg, segframe, segnear, idx, n0)
        simp, nb, srow, certain = _split_kernel(pts, simp, nb, srow, idx, new, a, ns)
        if not certain:
            return pts[n0:], line[n0:], simp, nb, srow >= 0, seg[~segframe], n_split, False
        n_split += len(idx)
    return pts[n0:], line[n0:], simp, nb, srow >= 0, seg[~segframe], n_split, True


@numba.njit(cache=True, nogil=True)
def _split_segments(pts, line, seg, segframe, segnear, idx, n_initial):
    """The segments ``idx`` (rows of ``seg``) split at new points (:func:`_split_at`), appended to the
    points (and their lines: the box's, or the contour's): each row keeps its half at its first end,
    the other halves are appended to the rows (with their flags). Returns the new (points, lines,
    segments, box flags, near flags), and the split segments' first ends and new points."""
    k, ns = len(idx), len(seg)
    a, b = np.empty(k, np.int64), np.empty(k, np.int64)
    for i in range(k):
        a[i], b[i] = seg[idx[i], 0], seg[idx[i], 1]
    new = len(pts) + np.arange(k)
    nl = np.empty(k, np.int64)
    for i in range(k):
        nl[i] = FRAME if segframe[idx[i]] else line[a[i]]
    grown = np.empty((ns + k, 2), np.int64)
    grown[:ns] = seg
    for i in range(k):
        grown[idx[i], 1] = new[i]
        grown[ns + i, 0], grown[ns + i, 1] = new[i], b[i]
    return (np.concatenate((pts, _split_at(pts, a, b, n_initial))), np.concatenate((line, nl)), grown,
            np.concatenate((segframe, segframe[idx])), np.concatenate((segnear, segnear[idx])), a, new)


@numba.njit(cache=True, nogil=True)
def _encroached_rows(pts, simp, srow, seg, segnear, min_len):
    """The segments to split (as :func:`encroached` finds them): near the map, longer than ``min_len``,
    with a triangle beside them whose angle opposite them is 90 degrees or more."""
    out = np.zeros(len(seg), np.bool_)
    for t in range(len(simp)):
        for k in range(3):
            r = srow[t, k]
            if r >= 0 and not out[r]:
                out[r] = _encroaches(pts, simp[t, k], simp[t, (k + 1) % 3], simp[t, (k + 2) % 3])
    for r in range(len(seg)):
        if out[r]:
            a, b = seg[r, 0], seg[r, 1]
            out[r] = segnear[r] and np.hypot(pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1]) > min_len
    return out


@numba.njit(cache=True, nogil=True)
def _split_at(pts, a, b, n_initial):
    """Where to split the segments a-b: the midpoint, except that a segment with one end at an initial
    point (below ``n_initial``) and the other at a split point is split at a power of two distance
    from the initial point ("concentric shells", as in Ruppert's and Shewchuk's refinement), so that
    the splits of two segments meeting at a sharp angle match and do not encroach on each other
    without end."""
    out = np.empty((len(a), 2))
    for i in range(len(a)):
        ax, ay, bx, by = pts[a[i], 0], pts[a[i], 1], pts[b[i], 0], pts[b[i], 1]
        length = np.hypot(bx - ax, by - ay)
        d = 2.0 ** np.round(np.log2(max(length, 1e-300) / 2))
        ia, ib = a[i] < n_initial, b[i] < n_initial
        f = 0.5
        if ia and not ib:
            f = d / length
        elif ib and not ia:
            f = 1 - d / length
        out[i, 0], out[i, 1] = ax + (bx - ax) * f, ay + (by - ay) * f
    return out


#: Relative error bounds of the floating-point in-circle and orientation determinants (Shewchuk's
#: ``iccerrboundA`` and ``ccwerrboundA``, eps = 2^-53): beyond them, their signs are exact.
_INCIRCLE_ERR = (10.0 + 96.0 * 2.0 ** -53) * 2.0 ** -53
_ORIENT_ERR = (3.0 + 16.0 * 2.0 ** -53) * 2.0 ** -53


@numba.njit(cache=True, inline="always")
def _incircle(pts, a, b, c, d):
    """The sign of the in-circle determinant of d against the counter-clockwise a, b, c (1: inside),
    where the floating-point value is certain of it; 0 where it is not."""
    adx, ady = pts[a, 0] - pts[d, 0], pts[a, 1] - pts[d, 1]
    bdx, bdy = pts[b, 0] - pts[d, 0], pts[b, 1] - pts[d, 1]
    cdx, cdy = pts[c, 0] - pts[d, 0], pts[c, 1] - pts[d, 1]
    bc, cb = bdx * cdy, cdx * bdy
    ca, ac = cdx * ady, adx * cdy
    ab, ba = adx * bdy, bdx * ady
    al, bl, cl = adx * adx + ady * ady, bdx * bdx + bdy * bdy, cdx * cdx + cdy * cdy
    det = al * (bc - cb) + bl * (ca - ac) + cl * (ab - ba)
    bound = _INCIRCLE_ERR * ((abs(bc) + abs(cb)) * al + (abs(ca) + abs(ac)) * bl + (abs(ab) + abs(ba)) * cl)
    return 1 if det > bound else (-1 if det < -bound else 0)


@numba.njit(cache=True, inline="always")
def _orient(pts, a, b, c):
    """The sign of the orientation of a, b, c (1: counter-clockwise), where certain; 0 where not."""
    u = (pts[b, 0] - pts[a, 0]) * (pts[c, 1] - pts[a, 1])
    v = (pts[b, 1] - pts[a, 1]) * (pts[c, 0] - pts[a, 0])
    bound = _ORIENT_ERR * (abs(u) + abs(v))
    return 1 if u - v > bound else (-1 if u - v < -bound else 0)


@numba.njit(cache=True, inline="always")
def _side_to(nb, t, u):
    """The side of triangle t across which u lies."""
    for k in range(3):
        if nb[t, k] == u:
            return k
    return -1


@numba.njit(cache=True, inline="always")
def _set(simp, nb, srow, own, t, v, n, r):
    """Triangle t: vertices v, neighbours n, segment rows r (side k opposite vertex k); the segments'
    owners (``own``: a triangle and side of each segment row) follow."""
    for k in range(3):
        simp[t, k], nb[t, k], srow[t, k] = v[k], n[k], r[k]
        if r[k] >= 0:
            own[r[k], 0], own[r[k], 1] = t, k


@numba.njit(cache=True, inline="always")
def _repoint(nb, t, old, new):
    """Triangle t's neighbour ``old`` is now ``new`` (nothing if t is none)."""
    if t >= 0:
        k = _side_to(nb, t, old)
        if k >= 0:
            nb[t, k] = new


@numba.njit(cache=True, nogil=True)
def _split_kernel(pts, simp, nb, srow, idx, new, first_end, nrow):
    """Split the segments ``idx`` (rows) of a face's constrained Delaunay
    triangulation (counter-clockwise triangles ``simp``, neighbours ``nb`` in
    the face, -1 for none; ``srow``: the segment row of each side, -1 for
    none) at their new points ``new`` (in ``pts``), one after the other: row
    ``idx[i]`` keeps its half at ``first_end[i]`` (its first end), its other
    half is row ``nrow + i``. The triangle beside the segment (both, where
    the face lies on both sides) becomes two, then the sides opposite the new
    point are flipped while its opposite vertex is inside their circle
    (Lawson's flips), never a segment's. Serial (see
    :func:`~contourdtm.faces.segments.side_segments`). Returns new arrays (the old triangles
    first, in place; the new ones after), and whether every in-circle and
    orientation test was certain of its sign in floating point
    (:func:`_incircle`, :func:`_orient`; it stops at the first that is
    not)."""
    m0 = len(simp)
    cap = m0 + 2 * len(idx)
    S, N, R = np.empty((cap, 3), np.int64), np.empty((cap, 3), np.int64), np.empty((cap, 3), np.int64)
    S[:m0], N[:m0], R[:m0] = simp, nb, srow
    own = np.full((nrow + len(idx), 2), -1, np.int64)
    for t in range(m0):
        for k in range(3):
            if srow[t, k] >= 0:
                own[srow[t, k], 0], own[srow[t, k], 1] = t, k
    m = m0
    stack = np.empty((64, 2), np.int64)
    for i in range(len(idx)):
        r, p, rn = idx[i], new[i], nrow + i
        t, k = own[r, 0], own[r, 1]
        o, a, b = S[t, k], S[t, (k + 1) % 3], S[t, (k + 2) % 3]
        r_ap, r_pb = (r, rn) if a == first_end[i] else (rn, r)
        u = N[t, k]  # the face on both sides of the segment (a line that ends in it): the triangle beyond
        nA, sA, nB, sB = N[t, (k + 1) % 3], R[t, (k + 1) % 3], N[t, (k + 2) % 3], R[t, (k + 2) % 3]
        t2 = m
        m += 1
        if u >= 0:
            j = _side_to(N, u, t)
            q = S[u, j]  # u is (q, b, a)
            nUa, sUa, nUb, sUb = N[u, (j + 1) % 3], R[u, (j + 1) % 3], N[u, (j + 2) % 3], R[u, (j + 2) % 3]
            u2 = m
            m += 1
            _set(S, N, R, own, u, (q, b, p), (t2, u2, nUb), (r_pb, -1, sUb))
            _set(S, N, R, own, u2, (q, p, a), (t, nUa, u), (r_ap, sUa, -1))
            _repoint(N, nUa, u, u2)
        else:
            u2 = -1
        _set(S, N, R, own, t, (o, a, p), (u2, t2, nB), (r_ap, -1, sB))
        _set(S, N, R, own, t2, (o, p, b), (u, nA, t), (r_pb, sA, -1))
        _repoint(N, nA, t, t2)
        # Lawson's flips about p: the sides opposite it
        ns = 0
        for x, kx in ((t, 2), (t2, 1), (u, 2), (u2, 1)):
            if x >= 0:
                stack[ns, 0], stack[ns, 1] = x, kx
                ns += 1
        while ns:
            ns -= 1
            x, kx = stack[ns, 0], stack[ns, 1]
            y = N[x, kx]
            if S[x, kx] != p or R[x, kx] >= 0 or y < 0:
                continue
            c, s = S[x, (kx + 1) % 3], S[x, (kx + 2) % 3]  # x is (p, c, s); y, across c-s, is (d, s, c)
            jy = _side_to(N, y, x)
            d = S[y, jy]
            inside = _incircle(pts, p, c, s, d)
            if inside < 0:
                continue
            if inside == 0 or _orient(pts, p, c, d) <= 0 or _orient(pts, p, d, s) <= 0:
                return S[:m], N[:m], R[:m], False  # not certain in floating point: see _refine_face
            X1, S1, X2, S2 = N[x, (kx + 1) % 3], R[x, (kx + 1) % 3], N[x, (kx + 2) % 3], R[x, (kx + 2) % 3]
            Y1, R1, Y2, R2 = N[y, (jy + 1) % 3], R[y, (jy + 1) % 3], N[y, (jy + 2) % 3], R[y, (jy + 2) % 3]
            _set(S, N, R, own, x, (p, c, d), (Y1, y, X2), (R1, -1, S2))
            _set(S, N, R, own, y, (p, d, s), (Y2, X1, x), (R2, S1, -1))
            _repoint(N, Y1, y, x)
            _repoint(N, X1, x, y)
            if ns + 2 > len(stack):
                grown = np.empty((2 * len(stack), 2), np.int64)
                grown[:ns] = stack[:ns]
                stack = grown
            stack[ns, 0], stack[ns, 1] = x, 0
            stack[ns + 1, 0], stack[ns + 1, 1] = y, 0
            ns += 2
    return S[:m], N[:m], R[:m], True
