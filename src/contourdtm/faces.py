"""Faces: the regions of the map bounded by contours and by the map frame.

The paper triangulates "each of the areas enclosed by one or by two successive
contours" separately (section "The Contour-to-Grid Proposed Solution"), and
closes the contours that reach the map borders "beyond map borders" (its
Fig. 8). Here the contours that end on the frame are first continued beyond it
(:func:`close_beyond_frame`) to a box that closes them. The contour sample,
the continuations and the box are then triangulated together by a constrained
Delaunay triangulation (pythoncdt, exact predicates), whose contour segments
near the map are split until each is a Delaunay edge whose diametral circle
holds no other sample (the Gabriel property): a conforming Delaunay
triangulation (:func:`decompose`). The faces are the connected components of
triangles that do not cross a contour or the box; for each face it keeps the
levels that bound it, the contours on either side of each line, and whether
it reaches the frame.

Two facts make this the right substrate for the medial axis:

* the Delaunay triangles are exactly the paper's "Parallel Pairs" pointers: a
  triangle's circumcentre is a Voronoi vertex, i.e. a point of the
  (approximate) Medial Axis, and its three vertices are the nearest contour
  points of that axis point;
* with the Gabriel property, no circumcentre lies across a contour from its
  triangle (Ruppert's lemma), so every axis point stays in its own face.

Faces are independent (the paper's divide and conquer): the whole map is
triangulated once to find the faces (a large one in two halves, divided by a
contour, one beside the other: :func:`_divide`), then every face that needs
splitting is refined on its own, in parallel, and the result does not depend
on how many workers. The later stages work face by face, vectorised over all
faces at once.
"""
from __future__ import annotations

import concurrent.futures
import functools
import logging
import os
import re
from dataclasses import dataclass

import numba
import numpy as np
import pythoncdt
import shapely

from ._sorting import group, spatial_order, unique
from .contours import ContourSet, Samples
from .errors import InputError
from .parallel import kernels_thread_safe, map_ordered

__all__ = ["Faces", "decompose", "close_beyond_frame", "frame_ring", "FRAME", "SPOT"]

log = logging.getLogger(__name__)

FRAME = -1  #: line label of frame samples
SPOT = -2  #: line label of spot heights


@dataclass(frozen=True)
class Faces:
    """The conforming triangulation of contours and frame, split into faces.

    Attributes
    ----------
    points : ndarray (P, 2)
        All points (local coordinates): the contour sample (in the order of
        :class:`~contourdtm.contours.Samples`), then the frame points (on the
        box that closes the continued contours), then the spot heights, then
        the points added by splitting segments.
    line : ndarray (P,)
        Contour line of each point, or ``FRAME``, or ``SPOT``.
    level : ndarray (P,)
        Level of each contour point, value of each spot height, NaN for frame
        points.
    simplices, neighbors : ndarray (T, 3)
        Delaunay triangles and their neighbours (neighbour k is across the edge
        opposite vertex k), as scipy gives them; the triangles in Z-order of
        their centroids on the map (:func:`contourdtm._sorting.spatial_order`).
    constrained : ndarray (T, 3) of bool
        Whether edge k of a triangle is a contour or frame segment.
    face : ndarray (T,)
        Face of each triangle; -1 for triangles outside the frame.
    face_lo, face_hi : ndarray (F,)
        Lowest and highest level of the contours that bound each face (NaN for
        a face bounded by the frame only); spot heights do not count.
    face_frame : ndarray (F,) of bool
        Whether the face touches the map frame.
    frame : tuple
        (xmin, ymin, xmax, ymax) of the frame, local coordinates.
    n_split : int
        How many segments were split to make the triangulation conforming.
    seg : ndarray (K, 2)
        The contour segments after splitting (point index pairs).
    """

    points: np.ndarray
    line: np.ndarray
    level: np.ndarray
    simplices: np.ndarray
    neighbors: np.ndarray
    constrained: np.ndarray
    face: np.ndarray
    face_lo: np.ndarray
    face_hi: np.ndarray
    face_frame: np.ndarray
    frame: tuple
    n_split: int
    seg: np.ndarray

    @property
    def n_faces(self) -> int:
        return len(self.face_lo)

    def point_face(self) -> np.ndarray:
        """A face of every point (-1: none). A contour point lies between two
        faces and gets one of them; a spot height lies in exactly one."""
        inside = self.face >= 0
        out = np.full(len(self.points), -1, dtype=np.int64)
        out[self.simplices[inside].ravel()] = np.repeat(self.face[inside], 3)
        return out

    def line_faces(self, n_lines: int) -> np.ndarray:
        """(n_lines, 2) faces on either side of each contour line (-1: none).

        A line inside one face only (a dangling line) has that face twice.
        """
        return _line_faces(self.simplices, self.constrained, self.face, self.line, n_lines)


@numba.njit(cache=True)
def _line_faces(simplices, constrained, face, line, n_lines):
    """:meth:`Faces.line_faces`: per line, the least and the greatest face of the triangles with a
    constrained side on it (side k: from corner k + 1, whose line it takes)."""
    out = np.full((n_lines, 2), -1, np.int64)
    for t in range(len(simplices)):
        f = face[t]
        if f < 0:
            continue
        for k in range(3):
            if constrained[t, k]:
                ln = line[simplices[t, (k + 1) % 3]]
                if ln >= 0:
                    if out[ln, 0] < 0 or f < out[ln, 0]:
                        out[ln, 0] = f
                    if f > out[ln, 1]:
                        out[ln, 1] = f
    return out


def close_beyond_frame(contours: ContourSet, samples: Samples, frame, spacing: float):
    """Continue the contours that end on the map frame beyond it (Fig. 8).

    The paper: contours "that reach the map borders must be turned into closed
    lines ... such that the nested polygons would have the proper orientation
    when crossing the map borders". Each end on the frame is continued straight
    on, in the direction of the last stretch of the line, out to a box around
    the map, which closes the faces. Near the frame (1.5 times the larger gap
    from the end to its neighbours along the frame: the local band width) the
    continuation is sampled as densely as the contours, so there the Medial
    Axis is the one the map would have had if it went on: a tilted plane is
    reproduced exactly up to the frame, and the result inside the map does not
    depend on where the frame is. The straight legs end on a line parallel to
    the frame (as far out as the widest local band); from there every
    continuation goes on perpendicular to its side of the frame: parallel on a
    side and diverging at the corners, these never cross. Farther out the
    sample thins out geometrically (nothing there reaches the map).

    The direction is that of the line's last 8 spacings (at least 4 input
    segments): it depends on the line near its end only, not on its length or
    on where its other end is, so a frame cut far away changes nothing here.

    The two continuations of one line that would cross meet at the crossing
    (the line is closed there). Where continuations of different lines would
    cross, straight legs are cut short (halved, until nothing crosses): a
    straight leg that runs into another's perpendicular leg is the one cut,
    two straight legs that cross are both cut.

    Parameters
    ----------
    contours, samples
        The contours (clipped to ``frame``) and their sample.
    frame : (xmin, ymin, xmax, ymax)
        The map frame, local coordinates.
    spacing : float
        Sample spacing.

    Returns
    -------
    (Samples, box, box_spacing, near)
        The sample with the continuation points appended (with the level of
        their line); the box (xmin, ymin, xmax, ymax); the spacing of frame
        points along it; and, per segment of the new sample, whether it is
        near the map (only those need the triangulation's refinement).
    """
    xmin, ymin, xmax, ymax = frame
    size = max(xmax - xmin, ymax - ymin)
    tol = 1e-7 * np.hypot(xmax - xmin, ymax - ymin)
    ends, dirs, norms, lines, vidx = _frame_ends(contours, frame, tol, spacing)
    near_all = np.ones(len(samples.seg), bool)
    if not len(ends):
        m = max(0.1 * size, 10 * spacing)
        return samples, (xmin - m, ymin - m, xmax + m, ymax + m), max(spacing, m / 10), near_all
    dirs = _outward(dirs, norms)
    # local band width: the larger gap to the neighbouring ends along the frame
    par = perimeter_param(ends[:, 0], ends[:, 1], frame, tol)
    o = np.argsort(par, kind="stable")
    per = 2 * ((xmax - xmin) + (ymax - ymin))
    ps = par[o]
    gap_next = np.diff(np.r_[ps, ps[0] + per]) if len(ps) > 1 else np.array([per])
    gap = np.empty(len(ps))
    gap[o] = np.maximum(gap_next, np.roll(gap_next, 1))
    near_len = np.clip(1.5 * gap, 3 * spacing, size)
    margin = 2 * float(near_len.max())
    box = (xmin - margin, ymin - margin, xmax + margin, ymax + margin)
    snap = 2e-7 * np.hypot(box[2] - box[0], box[3] - box[1])  # twice frame_points' tolerance on the box
    # an end at a corner of the frame leaves by the side its direction favours
    corner = (norms != 0).all(axis=1)
    if corner.any():
        ax = np.where(np.abs(dirs[corner, 0]) >= np.abs(dirs[corner, 1]), 0, 1)
        n2 = np.zeros((corner.sum(), 2))
        n2[np.arange(len(ax)), ax] = np.sign(norms[corner][np.arange(len(ax)), ax])
        norms[corner] = n2
        dirs = _outward(dirs, norms)

    def box_distance(p, d):
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(d[:, 0] > 0, (box[2] - p[:, 0]) / d[:, 0],
                          np.where(d[:, 0] < 0, (box[0] - p[:, 0]) / d[:, 0], np.inf))
            ty = np.where(d[:, 1] > 0, (box[3] - p[:, 1]) / d[:, 1],
                          np.where(d[:, 1] < 0, (box[1] - p[:, 1]) / d[:, 1], np.inf))
        return np.maximum(np.minimum(tx, ty), 0)

    # first leg: straight on for the local band width (or to the box, if nearer)
    s = np.minimum(near_len, box_distance(ends, dirs))
    joined = np.full(len(ends), -1)  # partner of a continuation that meets its line's other end
    nr = len(ends)

    def knees(s):
        knee = ends + dirs * s[:, None]
        return knee, np.where(joined < 0, box_distance(knee, norms), 0)

    def legs(s):
        knee, t2 = knees(s)
        first = shapely.linestrings(np.stack([ends, knee], axis=1))
        second = shapely.linestrings(np.stack([knee, knee + norms * t2[:, None]], axis=1))
        return np.r_[first, second]

    for rnd in range(24):
        g = legs(s)
        i, j = shapely.STRtree(g).query(g, predicate="intersects")
        ri, rj = i % nr, j % nr
        keep = (i < j) & (ri != rj)
        # two continuations that meet touch only there: their straight legs end at the meeting point, and
        # their second legs are that point (of length 0; it may or may not lie exactly on the other's
        # straight leg, so that the meeting would otherwise be undone by chance)
        keep &= ~(joined[ri] == rj)
        zero = (s[ri] == 0) & (i < nr) | (s[rj] == 0) & (j < nr)
        keep &= ~zero
        i, j, ri, rj = i[keep], j[keep], ri[keep], rj[keep]
        if not len(i):
            break
        if rnd == 23:  # give up on the straight legs of whatever still crosses
            s[ri] = 0.0
            s[rj] = 0.0
            joined[ri] = joined[rj] = -1
            continue
        both_first = (i < nr) & (j < nr)
        same = both_first & (lines[ri] == lines[rj]) & (joined[ri] < 0) & (joined[rj] < 0)
        done = np.zeros(nr, bool)
        for a, b in zip(ri[same], rj[same]):
            if done[a] or done[b]:
                continue
            p = shapely.get_coordinates(shapely.intersection(g[a], g[b]))
            if len(p):
                s[a] = float(np.hypot(*(p[0] - ends[a])))
                s[b] = float(np.hypot(*(p[0] - ends[b])))
                joined[a], joined[b] = b, a
                done[a] = done[b] = True
        # every other crossing: the straight legs involved turn out earlier. A
        # straight leg that runs into another continuation's perpendicular leg
        # is the one that does (that continuation has turned out already: its
        # straight leg stays as long as its own neighbourhood makes it, not
        # shorter because some longer leg from farther away reaches it); two
        # straight legs, or two perpendicular ones, that cross both do
        other = ~same
        fi, fj = i < nr, j < nr
        for r in np.unique(np.r_[ri[other & (fi | ~fj)], rj[other & (fj | ~fi)]]):
            if done[r]:
                continue
            if joined[r] >= 0:  # a joined pair that is crossed comes apart
                joined[joined[r]] = -1
                joined[r] = -1
            s[r] *= 0.5
            if s[r] < spacing:
                s[r] = 0.0
    knee, t2 = knees(s)
    xy, line, seg, near = _continuations(ends, dirs, norms, knee, s, s + t2, near_len, joined, lines, vidx,
                                         len(samples.xy), spacing, 1e-9 * size, snap)
    out = Samples(xy=np.vstack([samples.xy, xy]), line=np.r_[samples.line, line],
                  seg=np.vstack([samples.seg, seg]).astype(np.int64, copy=False), n_vertices=samples.n_vertices)
    return out, box, max(spacing, margin / 20), np.r_[near_all, near]


def _frame_ends(contours, frame, tol, spacing, reach=64):
    """The ends of the open lines on the frame, in the order of the lines, each one's last vertex before
    its first: (ends, directions, outward normals, lines, vertex indices).

    An end's direction is that of the line's last stretch (see :func:`close_beyond_frame`): toward the
    end from the vertex where the distance along the line from the end (summed from the end, segment by
    segment) first reaches 8 spacings, but 4 segments from the end at least and the line's other end at
    most. The sums are taken over the first ``reach`` vertices of all the ends at once, over the whole
    line for the few that fall short there."""
    xmin, ymin, xmax, ymax = frame
    op = np.flatnonzero(~contours.closed)
    a, b = contours.offsets[op].astype(np.int64), contours.offsets[op + 1].astype(np.int64)
    vidx = np.column_stack([b - 1, a]).ravel()
    lines = np.repeat(op, 2)
    step = np.tile(np.array([-1, 1], np.int64), len(op))  # from the end into the line
    length = np.repeat(b - a, 2)
    e = contours.coords[vidx]
    outward = np.column_stack([-1.0 * (e[:, 0] <= xmin + tol) + (e[:, 0] >= xmax - tol),
                               -1.0 * (e[:, 1] <= ymin + tol) + (e[:, 1] >= ymax - tol)])
    on = (outward != 0).any(axis=1)  # the others are dangling ends inside the map
    e, vidx, lines, step, length, outward = e[on], vidx[on], lines[on], step[on], length[on], outward[on]
    nrm = outward / np.hypot(outward[:, 0], outward[:, 1])[:, None]
    span = 8 * spacing
    k = np.arange(reach)
    back = contours.coords[vidx[:, None] + step[:, None] * np.minimum(k, length[:, None] - 1)]
    piece = np.hypot(*np.diff(back, axis=1).transpose(2, 0, 1))
    piece[k[:-1] >= length[:, None] - 1] = np.inf  # past the line's other end
    dist = np.concatenate([np.zeros((len(e), 1)), np.cumsum(piece, axis=1)], axis=1)
    j = (dist < span).sum(axis=1)  # np.searchsorted(dist, span) of each row
    for r in np.flatnonzero((length > reach) & (dist[:, -1] < span)):  # the few that fall short: the whole line
        whole = contours.coords[vidx[r] + step[r] * np.arange(length[r])]
        j[r] = np.searchsorted(np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(whole, axis=0).T)))), span)
    j = np.minimum(np.maximum(j, 4), length - 1)
    d = np.where((j > 0)[:, None], e - contours.coords[vidx + step * j], nrm)
    ln = np.hypot(d[:, 0], d[:, 1])
    dirs = np.where((ln > 0)[:, None], d / np.where(ln > 0, ln, 1.0)[:, None], nrm)
    return e, dirs, nrm, lines, vidx


def _continuations(ends, dirs, norms, knee, s, total, near_len, joined, lines, vidx, base, spacing, eps, snap):
    """The sample of the continuations (see :func:`close_beyond_frame`): their points (numbered on from
    ``base``), the line of each, their segments (the first from the line's end, vertex ``vidx``) and
    whether each segment is near the map.

    Each continuation runs straight on for ``s`` (to its knee), then along ``norms`` out to ``total``. It
    is sampled every spacing up to ``near_len`` (short of the knee), then at steps growing by 1.25 times
    from the spacing, with a point at the knee, no point within ``snap`` of the next. Of two that meet
    (``joined``), the first keeps its last point and the second ends on it."""
    n = len(ends)
    # evenly near the frame: k spacings, k = 1, 2, ..., short of the knee
    K = np.ceil(np.minimum(near_len, s) / spacing).astype(np.int64)
    row = np.repeat(np.arange(n), K)
    tv = (np.arange(K.sum()) - np.repeat(np.cumsum(K) - K, K) + 1) * spacing
    keep = tv < (s - eps)[row]
    row, tv = row[keep], tv[keep]
    count = np.bincount(row, minlength=n)
    last0 = np.zeros(n)
    last0[count > 0] = tv[np.cumsum(count)[count > 0] - 1]
    # then at steps growing geometrically, last = min(last + step, total) while total - last > eps: the
    # sums taken one after the other, as in a loop
    steps = [spacing * 1.25]
    while True:
        lv = np.minimum(np.cumsum(np.column_stack([last0, np.broadcast_to(np.array(steps), (n, len(steps)))]),
                                  axis=1)[:, 1:], total[:, None])
        if not (total - lv[:, -1] > eps).any():
            break
        for _ in range(len(steps)):
            steps.append(steps[-1] * 1.25)
    prev = np.column_stack([last0, lv[:, :-1]])
    runs = (total[:, None] - prev) > eps
    # the knee, before the first of these past it, unless the point before is within eps of it
    past = runs & (lv > s[:, None])
    first = np.argmax(past, axis=1)
    at = np.arange(n)
    knee_in = past[at, first] & (s > eps) & (((first == 0) & (count == 0)) | (prev[at, first] < s - eps))
    rr, cc = np.nonzero(runs)
    row = np.r_[row, rr, at[knee_in]]
    tv = np.r_[tv, lv[rr, cc], s[knee_in]]
    # each continuation's points in order, once each, none within snap of the next (decompose snaps a point
    # that near the box onto it: two points at one place, refused as contours that touch)
    o = np.lexsort((tv, row))
    row, tv = row[o], tv[o]
    new = np.r_[True, (row[1:] != row[:-1]) | (tv[1:] != tv[:-1])]
    row, tv = row[new], tv[new]
    last = np.r_[row[1:] != row[:-1], True]
    keep = last | (np.r_[np.diff(tv), 0.0] > snap)
    row, tv, last = row[keep], tv[keep], last[keep]
    # of two continuations that meet, the second (in order) ends on the first one's last point instead
    tip, drop = np.zeros(n, bool), np.zeros(n, bool)
    for r in np.flatnonzero(joined >= 0):
        if tip[joined[r]]:
            drop[r] = True
        else:
            tip[r] = True
    keep = ~(last & drop[row])
    row, tv = row[keep], tv[keep]
    end = np.cumsum(np.bincount(row, minlength=n))
    xy = np.where((tv <= s[row])[:, None], ends[row] + dirs[row] * np.minimum(tv, s[row])[:, None],
                  knee[row] + norms[row] * (tv - s[row])[:, None])
    idx = base + np.arange(len(tv))
    head = np.r_[True, row[1:] != row[:-1]][:len(row)]
    seg = np.column_stack([np.where(head, vidx[row], idx - 1), idx])
    near = tv <= near_len[row]
    tail = np.where(np.diff(np.r_[0, end]) > 0, base + end - 1, vidx)  # each continuation's last point
    meet = np.flatnonzero(drop)
    meet = meet[tail[meet] != tail[joined[meet]]]
    seg = np.insert(seg, end[meet], np.column_stack([tail[meet], tail[joined[meet]]]), axis=0)
    near = np.insert(near, end[meet], s[meet] <= near_len[meet])
    return xy, lines[row], seg, near


def _outward(d, nrm, min_sin=0.26):
    """Turn directions ``d`` so that they leave the map (outward normals
    ``nrm``) at 15 degrees at least."""
    along = (d * nrm).sum(axis=1)
    low = along < min_sin
    if low.any():
        tang = d[low] - along[low, None] * nrm[low]
        tl = np.hypot(*tang.T)
        tang = np.where(tl[:, None] > 0, tang / np.where(tl > 0, tl, 1)[:, None] * np.sqrt(1 - min_sin ** 2), 0)
        d = d.copy()
        d[low] = tang + min_sin * nrm[low]
        d[low] /= np.hypot(*d[low].T)[:, None]
    return d


def perimeter_param(px, py, frame, tol):
    """Position along the frame, counter-clockwise from its lower left corner."""
    xmin, ymin, xmax, ymax = frame
    w, h = xmax - xmin, ymax - ymin
    return np.select(
        [np.isclose(py, ymin, atol=tol) & (px < xmax - tol), np.isclose(px, xmax, atol=tol) & (py < ymax - tol),
         np.isclose(py, ymax, atol=tol) & (px > xmin + tol)],
        [px - xmin, w + (py - ymin), w + h + (xmax - px)],
        2 * w + h + (ymax - py))


def frame_ring(faces: "Faces"):
    """Points on the frame (frame points and contour ends), in order along it.

    Returns (indices, perimeter positions).
    """
    xmin, ymin, xmax, ymax = faces.frame
    tol = 1e-7 * np.hypot(xmax - xmin, ymax - ymin)
    x, y = faces.points[:, 0], faces.points[:, 1]
    on = (faces.line >= FRAME) & ((np.abs(x - xmin) <= tol) | (np.abs(x - xmax) <= tol) |
                                   (np.abs(y - ymin) <= tol) | (np.abs(y - ymax) <= tol))
    idx = np.flatnonzero(on)
    par = perimeter_param(x[idx], y[idx], faces.frame, tol)
    o = np.argsort(par, kind="stable")
    return idx[o], par[o]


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


def frame_points(samples_xy, frame, spacing):
    """Frame samples, contour samples that lie on the frame, and frame segments.

    Contour ends within a tiny tolerance of the frame are snapped onto it (in
    place, in ``samples_xy``). The frame is sampled every ``spacing`` or less,
    less the frame points that coincide with a contour point on it.

    Parameters
    ----------
    samples_xy : ndarray (N, 2)
        The contour sample (local coordinates); changed in place.
    frame : (xmin, ymin, xmax, ymax)
        The box that closes the faces.
    spacing : float
        Sample spacing along the box.

    Returns
    -------
    new_points : ndarray (M, 2)
        The frame points.
    seg : ndarray (K, 2) of int
        The frame segments, in order along the frame (counter-clockwise from
        its lower left corner), from each point on it to the next: indices
        below ``len(samples_xy)`` are contour samples on the frame, the others
        ``len(samples_xy)`` plus a row of ``new_points``.
    """
    xmin, ymin, xmax, ymax = frame
    w, h = xmax - xmin, ymax - ymin
    tol = 1e-7 * np.hypot(w, h)
    x, y = samples_xy[:, 0], samples_xy[:, 1]
    d = np.stack([x - xmin, xmax - x, y - ymin, ymax - y])
    on = (np.abs(d) <= tol).any(axis=0)
    on_idx = np.flatnonzero(on)
    # snap onto the nearest side
    side = np.argmin(np.abs(d[:, on_idx]), axis=0)
    px, py = x[on_idx].copy(), y[on_idx].copy()
    px[side == 0] = xmin
    px[side == 1] = xmax
    py[side == 2] = ymin
    py[side == 3] = ymax
    samples_xy[on_idx, 0] = px
    samples_xy[on_idx, 1] = py

    per = 2 * (w + h)
    nside = [max(1, int(np.ceil(s / spacing))) for s in (w, h, w, h)]
    tx = [np.linspace(xmin, xmax, nside[0] + 1)[:-1], np.full(nside[1], xmax),
          np.linspace(xmax, xmin, nside[2] + 1)[:-1], np.full(nside[3], xmin)]
    ty = [np.full(nside[0], ymin), np.linspace(ymin, ymax, nside[1] + 1)[:-1],
          np.full(nside[2], ymax), np.linspace(ymax, ymin, nside[3] + 1)[:-1]]
    fx, fy = np.concatenate(tx), np.concatenate(ty)
    fp = perimeter_param(fx, fy, frame, tol)
    cp = perimeter_param(px, py, frame, tol)
    # drop frame points that coincide with a contour point on the frame
    if len(cp):
        cs = np.sort(cp)
        j = np.searchsorted(cs, fp)
        near = np.zeros(len(fp), bool)
        for jj in (j - 1, j):
            jj = np.clip(jj, 0, len(cs) - 1)
            dd = np.abs(cs[jj] - fp)
            near |= np.minimum(dd, per - dd) <= max(tol, 1e-3 * spacing)
        keep = ~near
        fx, fy, fp = fx[keep], fy[keep], fp[keep]
    n0 = len(samples_xy)
    ids = np.r_[on_idx, n0 + np.arange(len(fx))]
    allp = np.r_[cp, fp]
    order = np.argsort(allp, kind="stable")
    ring = ids[order]
    fseg = np.column_stack([ring, np.roll(ring, -1)])
    return np.column_stack([fx, fy]), fseg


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
        the box returned by :func:`close_beyond_frame`. Every sample must lie
        inside it.
    spacing : float
        Sample spacing along the box.
    near : ndarray of bool, optional
        Per segment of ``samples``: whether it is near the map. Only those are
        split (far beyond the frame, an axis point across a continued contour
        changes nothing in the map; see :func:`close_beyond_frame`).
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


@numba.njit(cache=True, parallel=True)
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
        :func:`side_segments`).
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
        The points of the whole map and their lines (as :class:`Faces`).
    seg : ndarray (K, 2) of int
        Every segment: contour, continuation and box segments.
    segframe, segnear : ndarray (K,) of bool
        Whether each segment is on the box, and whether it is near the map.
    simplices, neighbors : ndarray (T, 3) of int
        The whole map's constrained Delaunay triangulation.
    srow : ndarray (T, 3) of int
        The segment row of each side of the triangles (-1: none; see
        :func:`side_segments`).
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


@numba.njit(cache=True, parallel=True)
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


@numba.njit(cache=True, parallel=True)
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
    (:func:`side_segments`), and the segments to split first (rows).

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
    :func:`side_segments`). Returns (the new points, their lines,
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
    :func:`side_segments`). Returns new arrays (the old triangles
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


def triangulate(pts, seg, holes=False, within=None):
    """Constrained Delaunay triangulation (pythoncdt, exact predicates) of the
    points with the segments as fixed edges.

    Parameters
    ----------
    pts : ndarray (P, 2)
        Points.
    seg : ndarray (K, 2) of int
        Segments (point index pairs), the triangulation's fixed edges.
    holes : bool
        Without it, everything inside the convex hull is kept (the box is
        convex: that is the map and its continuation); with it, only what is
        inside the segments' outer boundary and not in a hole (one face on
        its own).
    within : ndarray (J, 2) of int, optional
        Some of the segments, closing a region: only what is inside those is
        kept.

    Returns
    -------
    (simplices, neighbors) or None
        Triangles (counter-clockwise) and their neighbours, neighbour k across
        the edge opposite vertex k (-1: none), int64; None, with ``within``,
        if one of those segments is not an edge.

    Raises
    ------
    RuntimeError
        pythoncdt's, where segments cross or points coincide (see
        :func:`crossing_error` and :func:`check_duplicates`).
    """
    t = pythoncdt.Triangulation(pythoncdt.VertexInsertionOrder.AUTO,
                                pythoncdt.IntersectingConstraintEdges.NOT_ALLOWED, 0.0)
    # copies: pythoncdt refuses the arrays a Dask worker receives ("expected a double array"), not their copies
    t.insert_vertices(np.array(pts, dtype=np.float64, order="C"))
    t.insert_edges(np.array(seg, dtype=np.uint32, order="C"))
    tr = t.triangles_array()
    vert, nbr = tr["vertices"], tr["neighbors"]
    # what erase_super_triangle, or erase_outer_triangles_and_holes, does, here: the triangles that touch the
    # super triangle's vertices go, or those of even depth (0 outside, 1 inside, 2 in a hole, ...); the others
    # keep their order, renumbered, the vertices shifted down by 3 (twice, and 1.5 times, as fast)
    if within is not None:
        keep = _odd_depth(vert, nbr, pythoncdt.NO_NEIGHBOR, *segment_index(within, len(pts)), len(within))
        if keep is None:
            return None
    elif not holes:
        keep = _off_super(vert)
    else:
        keep = _odd_depth(vert, nbr, pythoncdt.NO_NEIGHBOR, *segment_index(seg, len(pts)), len(seg))
        if keep is None:  # a segment pythoncdt split at a point on it, or one given twice: its own rule
            t.erase_outer_triangles_and_holes()
            tr = t.triangles_array()
            return _cdt_arrays(tr["vertices"], tr["neighbors"], pythoncdt.NO_NEIGHBOR,
                               np.ones(len(tr), np.bool_), 0)
    return _cdt_arrays(vert, nbr, pythoncdt.NO_NEIGHBOR, keep, 3)


@numba.njit(cache=True, nogil=True)
def _off_super(vert):
    """pythoncdt's triangles that do not touch its super triangle (vertices 0, 1, 2)."""
    out = np.empty(len(vert), np.bool_)
    for t in range(len(vert)):
        out[t] = vert[t, 0] >= 3 and vert[t, 1] >= 3 and vert[t, 2] >= 3
    return out


def _odd_depth(vert, nbr, none, start, partner, which, nseg):
    """pythoncdt's triangles of odd depth (:func:`_depths`), or None where that is not pythoncdt's rule:
    a segment that is not one edge of the triangulation, or one given twice (pythoncdt counts a crossing
    of it twice)."""
    depth, found = _depths(vert, nbr, none, start, partner, which, nseg)
    return None if found != nseg else (depth % 2 == 1)


@numba.njit(cache=True, nogil=True)
def _depths(vert, nbr, none, start, partner, which, nseg):
    """Each triangle's depth, as pythoncdt's ``calculate_triangle_depths`` gives it where every segment
    is one edge, given once: the fewest segments (the edges between the points of ``vert`` less 3 that
    are segments: CSR ``start``, ``partner``, ``which`` of :func:`segment_index`) crossed from the super
    triangle, found layer by layer (a triangle no layer reaches keeps pythoncdt's 65535); and how many
    of the ``nseg`` segments are edges (-1 if an edge is two segments)."""
    m = len(vert)
    side = np.zeros((m, 3), np.bool_)  # whether side i (vertices i, i + 1) is a segment
    seen = np.zeros(nseg, np.bool_)
    twice = False
    for t in range(m):
        for i in range(3):
            a, b = np.int64(vert[t, i]) - 3, np.int64(vert[t, (i + 1) % 3]) - 3
            if a >= 0 and b >= 0:
                for j in range(start[a], start[a + 1]):
                    if partner[j] == b:
                        twice |= side[t, i]
                        side[t, i] = True
                        seen[which[j]] = True
    depth = np.full(m, 65535, np.int64)
    stack, nxt = np.empty(3 * m + 1, np.int64), np.empty(3 * m + 1, np.int64)  # a triangle goes in thrice at most
    n = 0
    for t in range(m):
        if vert[t, 0] < 3 or vert[t, 1] < 3 or vert[t, 2] < 3:
            stack[n] = t
            n += 1
    d = 0
    while n:
        nn = 0
        while n:  # layer d: what its seeds reach without crossing a segment; beyond one, the next layer's seeds
            n -= 1
            t = stack[n]
            if depth[t] <= d:
                continue
            depth[t] = d
            for i in range(3):
                u = nbr[t, i]
                if u == none or depth[u] <= d:
                    continue
                if side[t, i]:
                    nxt[nn] = u
                    nn += 1
                else:
                    stack[n] = u
                    n += 1
        stack[:nn] = nxt[:nn]
        n = nn
        d += 1
    return depth, -1 if twice else seen.sum()


@numba.njit(cache=True, nogil=True)
def _cdt_arrays(vert, nbr, none, keep, shift):
    """pythoncdt's triangles ``keep`` as (simplices, neighbors), int64, -1 for no neighbour (or one not
    kept), neighbour k across the edge opposite vertex k (pythoncdt's neighbour i is across (v_i, v_i+1),
    i.e. opposite v_i+2); in their order, renumbered, the vertices shifted down by ``shift``."""
    m = len(vert)
    renum = np.empty(m, np.int64)
    k = 0
    for t in range(m):
        if keep[t]:
            renum[t] = k
            k += 1
        else:
            renum[t] = -1
    simplices = np.empty((k, 3), np.int64)
    nb = np.empty((k, 3), np.int64)
    for t in range(m):
        i = renum[t]
        if i < 0:
            continue
        for c in range(3):
            simplices[i, c] = np.int64(vert[t, c]) - shift
            u = nbr[t, (c + 1) % 3]
            nb[i, c] = -1 if u == none else renum[u]
    return simplices, nb


def crossing_error(err, pts, line, contours):
    """The located error for segments that cross.

    Parameters
    ----------
    err : RuntimeError
        pythoncdt's, "(a, b) intersects (c, d)" (point indices).
    pts, line : ndarray (P, 2), ndarray (P,)
        The points triangulated and their lines (as :class:`Faces`).
    contours : ContourSet

    Returns
    -------
    InputError
        "contours cross" (their levels and features, where they cross, in
        map coordinates), or "a contour crosses the map frame".
    """
    m = re.search(r"\((\d+), (\d+)\) intersects \((\d+), (\d+)\)", str(err))
    if not m:
        return InputError(f"contours cross or overlap ({err})")
    a, b, c, d = (int(x) for x in m.groups())
    l1, l2 = line[a], line[c]
    # where the two segments cross
    p, r = pts[a], pts[b] - pts[a]
    q, u = pts[c], pts[d] - pts[c]
    den = r[0] * u[1] - r[1] * u[0]
    tpar = ((q - p)[0] * u[1] - (q - p)[1] * u[0]) / den if den != 0 else 0.0
    where = p + np.clip(tpar, 0, 1) * r + contours.origin
    if l1 >= 0 and l2 >= 0:
        what = (f"contours cross (levels {contours.levels[l1]:g} and {contours.levels[l2]:g}, "
                f"features {contours.fids[l1]} and {contours.fids[l2]})")
        return InputError(what, fid=int(contours.fids[l1]), xy=where)
    return InputError("a contour crosses the map frame", fid=_fid(contours, line, a if l1 >= 0 else c), xy=where)


def _fid(contours, line, i):
    if i < len(line) and line[i] >= 0:
        return int(contours.fids[line[i]])
    return None


def check_duplicates(pts, line, contours):
    """Refuse coinciding points (pythoncdt takes them for segments that cross).

    Parameters
    ----------
    pts, line : ndarray (P, 2), ndarray (P,)
        The points to triangulate and their lines (as :class:`Faces`).
    contours : ContourSet

    Raises
    ------
    InputError
        At the first two points that coincide (in the order of x, then y):
        contours that touch (of different levels: that touch or cross), or a
        contour that touches the frame.

    Notes
    -----
    The points are sorted by (x, y) as complex numbers: the order of
    ``np.lexsort``, in one sort (0.39 -> 0.25 s at 1e6 vertices).
    """
    c = np.empty(len(pts), np.complex128)
    c.real, c.imag = pts[:, 0], pts[:, 1]
    order = np.argsort(c, kind="stable")
    sp = pts[order]
    same = (sp[1:] == sp[:-1]).all(axis=1)
    if same.any():
        j = int(np.flatnonzero(same)[0])
        i1, i2 = order[j], order[j + 1]
        l1, l2 = line[i1], line[i2]
        what = "contours touch" if (l1 >= 0 and l2 >= 0) else "a contour touches the frame at a shared point"
        if l1 >= 0 and l2 >= 0 and contours.levels[l1] != contours.levels[l2]:
            what = (f"contours of different levels ({contours.levels[l1]:g} and {contours.levels[l2]:g}) "
                    "touch or cross")
        raise InputError(what, fid=_fid(contours, line, int(i1)), xy=pts[i1] + contours.origin)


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
