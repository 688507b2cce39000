"""Closing line ends: small gaps between line ends of one level snapped shut
(:func:`snap_gaps`), line ends just short of the map frame extended to it, and a tracer's
perpendicular stubs on the frame straightened (:func:`extend_to_frame`)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import shapely

from .._pieces import LineTree
from .build import merge_per_level
from .common import count, log
from .types import MERGE_TOL, ContourSet, Repair

#: The largest angle, in degrees, between a line's last segment and the normal of the side of the
#: frame it ends on for the segment to be a tracer's border stub (:func:`extend_to_frame`):
#: gdal_contour's are exactly perpendicular; a degree leaves room for a reprojection's rounding.
STUB_ANGLE = 1.0

#: A line end is continued straight to the frame (:func:`extend_to_frame`) if that takes at most this
#: many tolerances of line. Measured on accuracy.py's and realworld.py's maps (RMSE % CI; with 4): the
#: plane + cone 1.19 (1.04), topobathy traced by skimage and contourpy 20.13 and 20.14 (20.16, 20.09),
#: the clean maps the same; the simpler rule, and the same for both kinds of end, kept.
REACH = 2.0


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
    """Bring the open lines' ends to the map frame along the lines.

    Contours traced from a grid end half a cell or so inside its extent
    (contourpy, many vectorisers); the paper wants every contour "closed or
    ending on the map frame" (section "Preprocessing of contours"), and a line
    end left inside the map is a dangle the frame rule (Fig. 8) cannot close.
    An open-line end at most ``tolerance`` from the frame (and not on it) gets
    one more vertex on the frame: where its last segment, continued straight,
    meets the frame, if that is within :data:`REACH` tolerances; else the
    nearest point of the frame. No vertex is moved.

    gdal_contour instead reaches the frame with a stub: from the line's last
    point on the outermost cell centres, a segment perpendicular to the
    frame, half a cell long (its border treatment repeats the edge cells'
    values outwards). On a tilted plane the stub lies off the level it
    carries by the plane's gradient times half a cell, and the frame's
    continuation of the line (:func:`contourdtm.faces.close_beyond_frame`)
    carries that offset along the frame into the map (measured on
    ``benchmarks/accuracy.py``'s plane: P95 0.8 % of the interval, all of it
    within 10 cells of the frame, against 0.0 without the stubs). An end on
    the frame whose last segment is at most ``tolerance`` long and within
    :data:`STUB_ANGLE` of the frame's normal, on a line of three vertices or
    more, is taken for such a stub: the end vertex is moved along the frame
    to where the segment before the stub, continued straight, meets the
    frame, if that is within :data:`REACH` tolerances of the stub's inner
    vertex (else the stub stays: it is what the nearest-point rule above
    would make).

    An extension or a straightened stub that would cross or touch another
    contour (or another extension) is not made; a line end left short of the
    frame is reported as a dangle by :func:`contourdtm.checks.check_contours`.
    Each one is logged (INFO) with its feature, where and how long, and
    counted in ``repairs``.

    Parameters
    ----------
    contours : ContourSet
    tolerance : float
        Largest distance from the frame bridged, and longest stub
        straightened, in map units; ``<= 0`` returns ``contours``.
    frame : (xmin, ymin, xmax, ymax)
        The map frame, map coordinates.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing changed; else a new set, with
        ``repairs["line ends within TOL of the frame extended to it"]`` and
        ``repairs["stubs of at most TOL perpendicular to the frame straightened"]``.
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
    e = c[last]
    dist = _frame_distances(e, frame)
    # the stubs: ends on the frame whose last segment is short and along the frame's normal
    long_ = np.repeat(np.diff(o)[op] >= 3, 2)
    stub = c[last] - c[prev]
    length = np.hypot(*stub.T)
    side = dist.argmin(axis=1)
    normal = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])[side]
    along = np.abs(np.einsum("ij,ij->i", stub, normal))
    is_stub = long_ & (np.abs(dist.min(axis=1)) <= ftol) & (length > ftol) & (length <= tolerance) & \
        (along >= np.cos(np.radians(STUB_ANGLE)) * length)
    # the stub's inner vertex takes the end's place: straight on from the segment before the stub
    inner = np.where(is_stub[:, None], c[prev], e)
    d = inner - c[np.where(is_stub, np.clip(np.r_[o[op] + 2, o[op + 1] - 3], 0, len(c) - 1), prev)]
    dist_in = _frame_distances(inner, frame)
    near = ~is_stub & (dist.min(axis=1) > ftol) & (dist.min(axis=1) <= tolerance) & (dist.min(axis=1) >= -ftol)
    if not (near | is_stub).any():
        return cs
    # straight on: the smallest positive step to a side of the frame
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.column_stack([np.where(d[:, 0] < 0, -dist_in[:, 0] / d[:, 0], np.inf),
                             np.where(d[:, 0] > 0, dist_in[:, 1] / d[:, 0], np.inf),
                             np.where(d[:, 1] < 0, -dist_in[:, 2] / d[:, 1], np.inf),
                             np.where(d[:, 1] > 0, dist_in[:, 3] / d[:, 1], np.inf)]).min(axis=1)
    straight = inner + d * np.where(np.isfinite(t), t, 0)[:, None]
    foot = e.copy()
    foot[:, 0] = np.select([side == 0, side == 1], [x0, x1], e[:, 0])
    foot[:, 1] = np.select([side == 2, side == 3], [y0, y1], e[:, 1])
    ok_straight = np.isfinite(t) & (np.hypot(*(straight - inner).T) <= REACH * tolerance)
    target = np.where(ok_straight[:, None], straight, foot)
    # a stub straightened moves its end: only where straight on is allowed and it moves at all
    is_stub &= ok_straight & (np.hypot(*(target - e).T) > ftol)
    geoms = cs.geometries()
    tree = shapely.STRtree(geoms)
    segs: list = []
    moved: dict = {}  # stub end vertex: its new place
    made: list = []   # the ends brought to the frame, in the order of segs
    for k in np.flatnonzero(near | is_stub):
        seg = shapely.linestrings(np.stack([inner[k], target[k]]))
        hit = tree.query(seg, predicate="intersects")
        own = hit == owner[k]
        mine = geoms[owner[k]]
        if is_stub[k]:  # the line without its stub
            lc = c[o[owner[k]]:o[owner[k] + 1]]
            mine = shapely.linestrings(lc[1:] if last[k] == o[owner[k]] else lc[:-1])
        if (~own).any() or shapely.relate(seg, mine)[:2] != "FF" or \
                (segs and shapely.intersects(seg, segs).any()):
            continue
        segs.append(seg)
        made.append(k)
        if is_stub[k]:
            moved[int(last[k])] = target[k]
    if not segs:
        return cs
    records = []
    for k in made:
        ln = owner[k]
        if is_stub[k]:
            shift = float(np.hypot(*(target[k] - e[k])))
            log.info("contours: the stub of feature %s (level %g) on the frame at (%.3f, %.3f), %g long, straightened: "
                     "its end moved %g along the frame", cs.fids[ln], cs.levels[ln], *e[k], length[k], shift)
            records.append(Repair("frame", int(cs.fids[ln]), None, *e[k], float(cs.levels[ln]),
                                  f"a last segment {length[k]:g} long perpendicular to the frame (a tracer's border) "
                                  f"replaced by the line continued straight to the frame: its end moved {shift:g} "
                                  f"along it", shift))
        else:
            gap = float(np.hypot(*(target[k] - e[k])))
            log.info("contours: a line end of feature %s (level %g) %g short of the frame extended to it at "
                     "(%.3f, %.3f)", cs.fids[ln], cs.levels[ln], gap, *e[k])
            records.append(Repair("frame", int(cs.fids[ln]), None, *e[k], float(cs.levels[ln]),
                                  f"a line end {gap:g} short of the frame extended to it", gap))
    log.warning("contours: %d line ends brought to the frame within %g (features %s%s; e.g. at (%.3f, %.3f))",
                len(records), tolerance, ", ".join(str(r.fid) for r in records[:20]),
                ", ..." if len(records) > 20 else "", records[0].x, records[0].y)
    out = cs
    if moved:
        coords = cs.coords.copy()
        at = np.fromiter(moved, dtype=np.int64, count=len(moved))
        coords[at] = np.array(list(moved.values())) - cs.origin
        out = replace(cs, coords=coords, repairs=dict(cs.repairs))
        count(out.repairs, f"stubs of at most {tolerance:g} perpendicular to the frame straightened", len(moved))
    ext = [k for k in made if not is_stub[k]]
    if ext:
        out, _ = merge_per_level(out, np.unique(owner[ext]), [sg for sg, k in zip(segs, made) if not is_stub[k]],
                                 [cs.levels[owner[k]] for k in ext])
        count(out.repairs, f"line ends within {tolerance:g} of the frame extended to it", len(ext))
    return replace(out, log=out.log + tuple(records))


def _frame_distances(p, frame):
    """Distances of the points ``p`` inside the frame to its sides (west, east, south, north)."""
    x0, y0, x1, y1 = map(float, frame)
    return np.column_stack([p[:, 0] - x0, x1 - p[:, 0], p[:, 1] - y0, y1 - p[:, 1]])
