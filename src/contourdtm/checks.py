"""Checks of a contour map: what is wrong with it, where, and on which features.

The paper assumes that "all the contours are assumed distinct and without gaps"
(section "Preprocessing of contours"). These checks say where a map is not:

* ``cross`` — contours of different levels that cross or touch, or come within a rounding
  (:data:`ROUNDING` of the map's diagonal) of each other: the triangulation, in coordinates
  relative to an origin, may take them for crossing;
* ``self`` — a contour that crosses itself;
* ``overlap`` — two contours of one level that run along each other (duplicates);
* ``touch`` — two contours of one level that touch at a point (not end to end);
* ``gap`` — two line ends of one level closer than the snap tolerance;
* ``dangle`` — a line end inside the map (neither closed nor on the frame);
* ``off-interval`` — a level that is not a multiple of the interval;
* ``jump`` — adjacent contours whose levels differ by more than one interval,
  or nestings that contradict each other (a 120 ring between two 100s with no
  110): a face of the map bounded by levels more than an interval apart
  (needs the faces, :func:`check_faces`).

Each problem is a :class:`Problem` with its kind, the feature ids, a point and a
one-line message.
"""
from __future__ import annotations

import numpy as np
import shapely

from ._pieces import pieces as cut_in_pieces
from .contours import ContourSet, Problem, detect_interval

__all__ = ["Problem", "check_contours", "check_faces", "intersecting_lines", "KINDS", "FATAL"]

KINDS = ("cross", "self", "overlap", "touch", "gap", "dangle", "off-interval", "jump")

#: Contours of different levels nearer than this fraction of the map's diagonal are a ``cross``:
#: a few units in the last place of map coordinates (1e-15 relative), with room to spare.
ROUNDING = 1e-9

#: Problems that make a map unusable: ``build`` stops on them.
FATAL = ("cross", "self", "overlap", "touch")


def check_contours(contours: ContourSet, frame=None, snap_tolerance: float = 0.0, interval=None) -> list:
    """Find the problems of a contour map.

    Parameters
    ----------
    contours : ContourSet
    frame : (xmin, ymin, xmax, ymax), optional
        The map frame (default: the contours' bounds); line ends on it or
        beyond it are not dangling.
    snap_tolerance : float
        Line ends of one level closer than this are reported as a gap.
    interval : float, optional
        Contour interval (default: detected).

    Returns
    -------
    list of Problem, in a stable order (by kind, then feature).
    """
    geoms = contours.geometries()
    levels = contours.levels
    fids = contours.fids
    out = []
    x0, y0, x1, y1 = frame if frame is not None else contours.bounds()
    near = ROUNDING * float(np.hypot(x1 - x0, y1 - y0))
    i, j = intersecting_lines(geoms, distance=near, near_only=levels)
    for a, b in zip(i, j):
        inter = shapely.intersection(geoms[a], geoms[b])
        if shapely.is_empty(inter):  # a near miss: a problem only between levels
            if levels[a] != levels[b]:
                p = shapely.get_coordinates(shapely.shortest_line(geoms[a], geoms[b]))[0]
                d = float(shapely.distance(geoms[a], geoms[b]))
                out.append(Problem("cross", int(fids[a]), int(fids[b]), *p, float(levels[a]),
                                   f"contours of levels {levels[a]:g} and {levels[b]:g} come within {d:.3g} "
                                   f"of each other (a rounding: taken for touching)"))
            continue
        # two parts of one MultiLineString (one level) that overlap or touch: a problem of that feature
        other, parts = (None, " (two parts of one feature)") if fids[a] == fids[b] else (int(fids[b]), "")
        if levels[a] != levels[b]:
            p = shapely.get_coordinates(inter)[0]
            out.append(Problem("cross", int(fids[a]), other, *p, float(levels[a]),
                               f"contours of levels {levels[a]:g} and {levels[b]:g} cross or touch"))
        elif shapely.length(inter) > 0:
            p = shapely.get_coordinates(shapely.point_on_surface(inter))[0]
            out.append(Problem("overlap", int(fids[a]), other, *p, float(levels[a]),
                               f"contours of level {levels[a]:g} overlap (duplicate lines){parts}"))
        else:
            p = shapely.get_coordinates(inter)[0]
            out.append(Problem("touch", int(fids[a]), other, *p, float(levels[a]),
                               f"contours of level {levels[a]:g} touch{parts}"))
    for k in np.flatnonzero(~_halves(shapely.is_simple, geoms)):
        p = _self_crossing(geoms[k])
        out.append(Problem("self", int(fids[k]), None, *p, float(levels[k]), "the contour crosses itself"))
    # open ends: gaps (to another end of the level) and dangles (inside the map)
    op = np.flatnonzero(~contours.closed)
    if len(op):
        o = contours.offsets
        ends = np.vstack([contours.coords[o[op]], contours.coords[o[op + 1] - 1]]) + contours.origin
        owner = np.r_[op, op]
        tol = 1e-7 * np.hypot(x1 - x0, y1 - y0)
        # on the frame, or beyond it (the build clips the line there)
        on_frame = ((ends[:, 0] <= x0 + tol) | (ends[:, 0] >= x1 - tol) |
                    (ends[:, 1] <= y0 + tol) | (ends[:, 1] >= y1 - tol))
        gapped = np.zeros(len(ends), bool)
        if snap_tolerance > 0:
            from scipy.spatial import cKDTree
            for a, b in sorted(cKDTree(ends).query_pairs(snap_tolerance)):
                if levels[owner[a]] != levels[owner[b]] or on_frame[a] or on_frame[b]:
                    continue
                gapped[[a, b]] = True
                p = 0.5 * (ends[a] + ends[b])
                d = float(np.hypot(*(ends[a] - ends[b])))
                out.append(Problem("gap", int(fids[owner[a]]), int(fids[owner[b]]), *p, float(levels[owner[a]]),
                                   f"a gap of {d:g} between two ends of level {levels[owner[a]]:g}"))
        for e in np.flatnonzero(~on_frame & ~gapped):
            out.append(Problem("dangle", int(fids[owner[e]]), None, *ends[e], float(levels[owner[e]]),
                               f"a contour of level {levels[owner[e]]:g} ends inside the map"))
    iv = detect_interval(levels) if interval is None else float(interval)
    if np.isfinite(iv) and iv > 0:
        base = np.min(levels)
        off = np.abs((levels - base) / iv - np.round((levels - base) / iv)) > 1e-6
        for k in np.flatnonzero(off):
            p = contours.coords[contours.offsets[k]] + contours.origin
            out.append(Problem("off-interval", int(fids[k]), None, *p, float(levels[k]),
                               f"level {levels[k]:g} is not on the {iv:g} interval"))
    out.sort(key=lambda p: (KINDS.index(p.kind), p.fid, -1 if p.other is None else p.other, p.x, p.y))
    return out


def intersecting_lines(geoms, distance: float = 0.0, near_only=None, among=None):
    """The pairs (i < j, sorted) of lines that intersect (with ``distance``: that come within it of
    each other; with ``near_only``, a key per line such as its level, only lines of different keys
    count as near; with ``among``, indices of lines, only the pairs with one of them), found piece
    by piece (:mod:`contourdtm._pieces`: by single segments 2.0 s at 10^6 vertices, of which 1.4 s
    to make a million geometries; by pieces 0.6 s, the same pairs). Two lines intersect if and only
    if a piece of one meets a piece of the other."""
    pieces, line = cut_in_pieces(geoms)
    if not len(pieces):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # the pairs whose boxes meet, of two lines (most are a line's own consecutive pieces, which touch),
    # then those that intersect: the same pairs as the query with the predicate, 3 times faster
    # (with a distance, the boxes grown by it; the distance is tested only where the pieces do not meet,
    # between the lines of ``near_only`` that differ: at 1e6 vertices 1.2 s, the STRtree's dwithin 2.7 s)
    asked = np.arange(len(pieces)) if among is None else np.flatnonzero(np.isin(line, among))
    if distance > 0:
        x0, y0, x1, y1 = shapely.bounds(pieces[asked]).T
        boxes = shapely.box(x0 - distance, y0 - distance, x1 + distance, y1 + distance)
        si, sj = shapely.STRtree(pieces).query(boxes)
    else:
        si, sj = shapely.STRtree(pieces).query(pieces[asked])
    si = asked[si]
    if among is None:
        keep = line[si] < line[sj]
    else:  # a pair of two lines asked comes twice, once each way: kept once
        keep = (line[si] != line[sj]) & ~(np.isin(line[sj], among) & (line[si] > line[sj]))
    si, sj = si[keep], sj[keep]
    hit = _halves(shapely.intersects, pieces[si], pieces[sj])
    if distance > 0:
        test = ~hit if near_only is None else ~hit & (near_only[line[si]] != near_only[line[sj]])
        hit[test] = _halves(shapely.dwithin, pieces[si[test]], pieces[sj[test]], np.full(test.sum(), distance))
    li, lj = line[si[hit]], line[sj[hit]]
    li, lj = np.minimum(li, lj), np.maximum(li, lj)
    pairs = np.unique(np.column_stack([li, lj]), axis=0) if len(li) else np.zeros((0, 2), np.int64)
    return pairs[:, 0], pairs[:, 1]


def _halves(func, *arrays):
    """A shapely function of arrays (of one length), on their two halves in two threads (shapely lets
    the GIL go): at 1e6 vertices (benchmarks/speed.py) the 0.22 M tests of pieces that meet 0.34 ->
    0.20 s, the same result."""
    import concurrent.futures

    h = len(arrays[0]) // 2
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        first = ex.submit(func, *(a[:h] for a in arrays))
        second = func(*(a[h:] for a in arrays))
        return np.concatenate([first.result(), second])


def _self_crossing(line):
    """A point where a line crosses or touches itself."""
    noded = shapely.node(line)
    segs = shapely.get_parts(noded)
    pts = np.vstack([shapely.get_coordinates(shapely.get_point(segs, 0)),
                     shapely.get_coordinates(shapely.get_point(segs, -1))])
    u, cnt = np.unique(pts, axis=0, return_counts=True)
    hit = u[cnt > 2]
    if len(hit):
        return hit[0]
    return shapely.get_coordinates(line)[0]


def check_faces(contours: ContourSet, faces, interval=None) -> list:
    """Faces bounded by levels more than one interval apart (see ``jump``),
    located at a triangle of the face that touches both levels."""
    iv = detect_interval(contours.levels) if interval is None else float(interval)
    if not np.isfinite(iv) or iv <= 0:
        return []
    out = []
    jump = np.flatnonzero(faces.face_hi - faces.face_lo > iv * (1 + 1e-6))
    # the triangles of the jump faces, by face (each face's in their order): one pass over the triangles,
    # not one a face (a jittered map has hundreds of jump faces and millions of triangles)
    sel = np.flatnonzero(np.isin(faces.face, jump))
    sel = sel[np.argsort(faces.face[sel], kind="stable")]
    first = np.searchsorted(faces.face[sel], jump, side="left")
    last = np.searchsorted(faces.face[sel], jump, side="right")
    for f, a, b in zip(jump, first, last):
        lo, hi = faces.face_lo[f], faces.face_hi[f]
        mine = sel[a:b]
        lv = faces.level[faces.simplices[mine]]
        both = mine[(lv == lo).any(axis=1) & (lv == hi).any(axis=1)]
        tri = both[0] if len(both) else mine[0]
        v = faces.simplices[tri]
        c = faces.points[v].mean(axis=0) + contours.origin
        ln = faces.line[v]
        a = ln[np.flatnonzero(faces.level[v] == lo)[:1]] if (faces.level[v] == lo).any() else ln[:1]
        b = ln[np.flatnonzero(faces.level[v] == hi)[:1]] if (faces.level[v] == hi).any() else ln[:1]
        out.append(Problem("jump", int(contours.fids[a[0]]), int(contours.fids[b[0]]), float(c[0]), float(c[1]),
                           float(lo), f"adjacent contours {lo:g} and {hi:g} differ by more than the {iv:g} interval"))
    return out
