"""The map frame: the contours that end on it closed beyond it, and the points on it.

The paper closes the contours that reach the map borders "beyond map borders"
(its Fig. 8): :func:`close_beyond_frame` continues each end on the frame out
to a box around the map, which closes the faces. :func:`frame_points` samples
the box for the triangulation, and :func:`frame_ring` finds a triangulation's
points on the frame, in order along it (:func:`perimeter_param`).
"""
from __future__ import annotations

import numpy as np
import shapely

from ..contours import ContourSet, Samples
from .types import FRAME, Faces

__all__ = ["close_beyond_frame", "frame_points", "frame_ring", "perimeter_param"]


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


def frame_ring(faces: Faces):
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
