"""Closing line ends: small gaps between line ends of one level snapped shut
(:func:`snap_gaps`), line ends just short of the map frame extended to it
(:func:`extend_to_frame`)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import shapely

from .._pieces import LineTree
from .build import merge_per_level
from .common import count, log
from .types import MERGE_TOL, ContourSet, Repair


def snap_gaps(contours: ContourSet, tolerance: float, frame: Sequence[float] | None = None) -> ContourSet:
    """Close the small gaps between line ends of one level.

    The paper's preprocessing (section "The Contour-to-Grid Proposed
    Solution", *Preprocessing of contours*) assumes the contours "distinct and
    without gaps": every contour closed or ending on the map frame. A contour
    broken by a small gap (a digitising slip) is repaired here: two open-line
    ends of the same level at most ``tolerance`` apart are joined by a segment
    between them. No vertex is moved: the two lines become one (which keeps
    the smaller feature id), or a line whose own ends are that close is
    closed into a ring.

    Each end is joined at most once, to its nearest candidate: candidate
    pairs are taken greedily by distance (ties by end index), so the result
    is deterministic. A join whose segment would cross or touch another
    contour (or another joining segment, or its own lines other than at the
    two ends) is not made, and the gap is left to be reported by
    :func:`contourdtm.checks.check_contours`. Ends on the frame, and ends that
    coincide with another end of their level (lines meeting three at a
    point), are never joined.

    Parameters
    ----------
    contours : ContourSet
        The contours (lines that meet end to end already joined, as
        :func:`from_lines` does).
    tolerance : float
        Largest gap closed, in map units; ``<= 0`` returns ``contours``.
    frame : (xmin, ymin, xmax, ymax), optional
        The map frame in map coordinates (default: ``contours.bounds()``);
        ends within ``MERGE_TOL`` times its diagonal of it are on the frame.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing was joined; else a new set, with
        ``repairs["gaps between line ends of one level snapped shut (<= TOL)"]``
        counting the joins (each is also logged, with where).
    """
    cs = contours
    op = np.flatnonzero(~cs.closed)
    if not tolerance > 0 or not len(op):
        return cs
    from scipy.spatial import cKDTree

    o = cs.offsets
    ends = np.vstack([cs.coords[o[op]], cs.coords[o[op + 1] - 1]]) + cs.origin
    owner = np.r_[op, op]
    lv = cs.levels[owner]
    x0, y0, x1, y1 = frame if frame is not None else cs.bounds()
    ftol = MERGE_TOL * np.hypot(x1 - x0, y1 - y0)
    usable = ((np.abs(ends[:, 0] - x0) > ftol) & (np.abs(ends[:, 0] - x1) > ftol) &
              (np.abs(ends[:, 1] - y0) > ftol) & (np.abs(ends[:, 1] - y1) > ftol))
    _, inv, cnt = np.unique(np.column_stack([ends, lv]), axis=0, return_inverse=True, return_counts=True)
    usable &= cnt[inv.ravel()] == 1
    a, b = cKDTree(ends).query_pairs(tolerance, output_type="ndarray").reshape(-1, 2).T
    # same level, and a line closing on itself needs three vertices
    ok = usable[a] & usable[b] & (lv[a] == lv[b]) & ((owner[a] != owner[b]) | (np.diff(o)[owner[a]] >= 3))
    a, b = a[ok], b[ok]
    d = np.hypot(*(ends[a] - ends[b]).T)
    geoms = cs.geometries()
    # the lines each candidate segment meets, all in one query of the lines' pieces (a segment tested
    # against whole lines costs their length: 1.7 s for 3000 candidates on a digitized map)
    cand = shapely.linestrings(np.stack([ends[a], ends[b]], axis=1))
    qi, qj = LineTree(geoms).query(cand)
    met = np.split(qj, np.searchsorted(qi, np.arange(1, len(cand)))) if len(cand) else []
    used = np.zeros(len(ends), bool)
    segs: list = []
    seg_levels: list = []
    records: list = []
    for k in np.lexsort((b, a, d)):
        i, j = a[k], b[k]
        if used[i] or used[j]:
            continue
        seg, hit = cand[k], met[k]
        own = np.isin(hit, owner[[i, j]])
        # its own lines may only be met at the two ends (DE-9IM: interior of seg x interior, boundary of line)
        if (~own).any() or any(shapely.relate(seg, g)[:2] != "FF" for g in geoms[hit[own]]) or \
                (segs and shapely.intersects(seg, segs).any()):
            continue
        used[[i, j]] = True
        segs.append(seg)
        seg_levels.append(lv[i])
        fa, fb = cs.fids[owner[i]], cs.fids[owner[j]]
        who = (f"the ends of feature {fa}" if owner[i] == owner[j] else f"two pieces of feature {fa}" if fa == fb
               else f"features {min(fa, fb)} and {max(fa, fb)}")
        p = 0.5 * (ends[i] + ends[j])
        log.warning("contours: snapped a gap of %g between %s (level %g) at (%.3f, %.3f)", d[k], who, lv[i], *p)
        records.append(Repair("gap", int(min(fa, fb)), int(max(fa, fb)) if fa != fb else None, *p,
                              float(lv[i]), f"a gap of {d[k]:g} between line ends of level {lv[i]:g} snapped shut",
                              float(d[k])))
    if not segs:
        return cs
    out, _ = merge_per_level(cs, np.unique(owner[used]), segs, seg_levels)
    count(out.repairs, f"gaps between line ends of one level snapped shut (<= {tolerance:g})", len(segs))
    return replace(out, log=out.log + tuple(records))


def extend_to_frame(contours: ContourSet, tolerance: float, frame: Sequence[float]) -> ContourSet:
    """Extend the open lines that end just short of the map frame to it.

    Contours traced from a grid end half a cell or so inside its extent
    (contourpy, many vectorisers); the paper wants every contour "closed or
    ending on the map frame" (section "Preprocessing of contours"), and a line
    end left inside the map is a dangle the frame rule (Fig. 8) cannot close.
    An open-line end at most ``tolerance`` from the frame (and not on it) gets
    one more vertex on the frame: where its last segment, continued straight,
    meets the frame, if that is within ``2 * tolerance``; else the nearest
    point of the frame. No vertex is moved. An extension that would cross or
    touch another contour (or another extension) is not made, and the end is
    left to be reported as a dangle by :func:`contourdtm.checks.check_contours`.

    Parameters
    ----------
    contours : ContourSet
    tolerance : float
        Largest distance from the frame bridged, in map units; ``<= 0``
        returns ``contours``.
    frame : (xmin, ymin, xmax, ymax)
        The map frame, map coordinates.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing was extended; else a new set, with
        ``repairs["line ends within TOL of the frame extended to it"]``.
    """
    cs = contours
    op = np.flatnonzero(~cs.closed)
    if not tolerance > 0 or not len(op):
        return cs
    x0, y0, x1, y1 = map(float, frame)
    ftol = MERGE_TOL * np.hypot(x1 - x0, y1 - y0)
    o = cs.offsets
    c = cs.coords + cs.origin
    last = np.r_[o[op], o[op + 1] - 1]             # the end vertex
    prev = np.r_[o[op] + 1, o[op + 1] - 2]         # its neighbour on the line
    owner = np.r_[op, op]
    e, d = c[last], c[last] - c[prev]
    dist = np.column_stack([e[:, 0] - x0, x1 - e[:, 0], e[:, 1] - y0, y1 - e[:, 1]])
    near = (dist.min(axis=1) > ftol) & (dist.min(axis=1) <= tolerance) & (dist.min(axis=1) >= -ftol)
    if not near.any():
        return cs
    # straight on: the smallest positive step to a side of the frame
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.column_stack([np.where(d[:, 0] < 0, -dist[:, 0] / d[:, 0], np.inf),
                             np.where(d[:, 0] > 0, dist[:, 1] / d[:, 0], np.inf),
                             np.where(d[:, 1] < 0, -dist[:, 2] / d[:, 1], np.inf),
                             np.where(d[:, 1] > 0, dist[:, 3] / d[:, 1], np.inf)]).min(axis=1)
    straight = e + d * np.where(np.isfinite(t), t, 0)[:, None]
    foot = e.copy()
    side = dist.argmin(axis=1)
    foot[:, 0] = np.select([side == 0, side == 1], [x0, x1], e[:, 0])
    foot[:, 1] = np.select([side == 2, side == 3], [y0, y1], e[:, 1])
    ok_straight = np.isfinite(t) & (np.hypot(*(straight - e).T) <= 2 * tolerance)
    target = np.where(ok_straight[:, None], straight, foot)
    geoms = cs.geometries()
    tree = shapely.STRtree(geoms)
    segs: list = []
    seg_levels: list = []
    who: list = []
    for k in np.flatnonzero(near):
        seg = shapely.linestrings(np.stack([e[k], target[k]]))
        hit = tree.query(seg, predicate="intersects")
        own = hit == owner[k]
        if (~own).any() or shapely.relate(seg, geoms[owner[k]])[:2] != "FF" or \
                (segs and shapely.intersects(seg, segs).any()):
            continue
        segs.append(seg)
        seg_levels.append(cs.levels[owner[k]])
        who.append(owner[k])
    if not segs:
        return cs
    records = []
    for seg, ln in zip(segs, who):
        (ax, ay), (bx, by) = shapely.get_coordinates(seg)
        d = float(np.hypot(bx - ax, by - ay))
        log.info("contours: a line end of feature %s (level %g) %g short of the frame extended to it at (%.3f, %.3f)",
                 cs.fids[ln], cs.levels[ln], d, ax, ay)
        records.append(Repair("frame", int(cs.fids[ln]), None, ax, ay, float(cs.levels[ln]),
                              f"a line end {d:g} short of the frame extended to it", d))
    log.warning("contours: %d line ends within %g of the frame extended to it (features %s%s; e.g. at (%.3f, %.3f))",
                len(records), tolerance, ", ".join(str(r.fid) for r in records[:20]),
                ", ..." if len(records) > 20 else "", records[0].x, records[0].y)
    out, _ = merge_per_level(cs, np.unique(who), segs, seg_levels)
    count(out.repairs, f"line ends within {tolerance:g} of the frame extended to it", len(segs))
    return replace(out, log=out.log + tuple(records))
