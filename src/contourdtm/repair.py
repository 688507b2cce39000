"""Repairs of the contour maps people have: mend what can be mended, and say where.

The paper assumes that "all the contours are assumed distinct and without gaps"
(section "The Contour-to-Grid Proposed Solution", *Preprocessing of
contours*). Real maps are not: generalised and smoothed lines cross their
neighbours, digitized lines cross themselves, tracers draw a figure-eight at a
saddle, map sheets cut contours into pieces. Each class of defect is mended
here by the smallest local change that gives the paper's input, and each
repair is one :class:`~contourdtm.contours.Repair` record (located, with the
features and how much changed), logged as a warning and kept in
``ContourSet.log``:

=========  ====================================================================
class      what is mended, and how
=========  ====================================================================
self       a line that touches or crosses itself: split at the crossing into
           simple lines or rings (:func:`rebuild_levels`); a loop smaller
           than the repair tolerance is dropped
touch      lines of one level that touch or cross at points: re-paired at the
           point so that none crosses, then moved apart by a hair
           (:func:`contourdtm.contours.separate_touches`)
overlap    lines of one level that run along each other: the shared stretch
           kept once
join       pieces of one contour that meet end to end, in any order and
           direction, three or more at a point too: joined (the straightest
           continuation first; an end left over stays an open end)
cross      contours of different levels that cross: the stretch of the line
           that is on the wrong side of the other (the shorter of the two, so
           the smaller change) is moved onto the other's side, a hair
           (:data:`SEPARATION` of the tolerance) from it (:func:`untangle`)
gap        line ends of one level within the snap tolerance: joined
           (:func:`contourdtm.contours.snap_gaps`)
frame      line ends within the snap tolerance of the frame: extended to it
           (:func:`contourdtm.contours.extend_to_frame`)
ring       a ring too small to triangulate: kept as a vertex (or a segment)
           at its level (:func:`contourdtm.contours.from_lines`)
vertex     consecutive vertices within the merge tolerance, spikes: merged
           (:func:`contourdtm.contours.from_lines`; one warning for all)
=========  ====================================================================

Assumptions, named: the *repair tolerance* is in map units, by default the
output's cell (``contourdtm build --repair-tolerance``); the noding of
intersecting lines is GEOS's (``shapely.node``), exact up to its rounding; at a
point where several pieces of one level meet, the pairing that crosses no
line, keeps a loop a loop and a line's own pieces together, and turns least is
taken. The result does not depend on the order of the features.
"""
from __future__ import annotations

import logging

import numpy as np
import shapely

from .checks import intersecting_lines
from .contours import MERGE_TOL, ContourSet, Repair, from_lines

__all__ = ["CLASSES", "SEPARATION", "LOCAL", "LOCAL_TOLERANCES", "rebuild_levels", "untangle", "move_apart", "thin", "classes_of"]

log = logging.getLogger(__name__)

#: The repair classes, in the order the repairs run.
CLASSES = ("vertex", "ring", "self", "overlap", "touch", "join", "cross", "gap", "frame")

#: How far a stretch moved by :func:`untangle` stays from the line it crossed: this fraction of the
#: repair tolerance (a hair: the grid cannot see it, the triangulation can).
SEPARATION = 0.01

#: How far an end left over where three or more pieces of one level meet is pulled back from the meeting
#: point (fraction of the repair tolerance), so that it does not touch the line that goes on there.
PULL_BACK = 0.01

#: A crossing is mended by moving (or cutting out) the stretches of one line that lie on the wrong side
#: of the other where they are local: at most this fraction of the line, or at most
#: :data:`LOCAL_TOLERANCES` repair tolerances (cells) long. Two lines that cross in an X, each half on
#: either side of the other, have no side: both are cut at the crossing (:func:`_cut_crossings`).
LOCAL = 0.45
LOCAL_TOLERANCES = 4.0

#: The half-width of the gap :func:`untangle` cuts around a crossing that its rounds left, as a fraction
#: of the repair tolerance.
CUT = 0.05

#: Rounds of :func:`untangle` (a stretch moved may meet a third line, a line cut is looked at again: both
#: are mended in the next round).
ROUNDS = 40


def classes_of(records) -> dict:
    """The number of repairs of each class, in the order of :data:`CLASSES`."""
    n = {}
    for r in records:
        n[r.kind] = n.get(r.kind, 0) + 1
    return {k: n[k] for k in CLASSES if k in n} | {k: v for k, v in n.items() if k not in CLASSES}


def _say(records):
    for r in records:
        log.warning("repaired %s", r)


def _diag(cs: ContourSet) -> float:
    x0, y0, x1, y1 = cs.bounds()
    return float(np.hypot(x1 - x0, y1 - y0))


def _rebuilt(cs: ContourSet, drop, new_geoms, new_levels, new_fids, records) -> ContourSet:
    """``cs`` without its lines ``drop``, with the new lines (map coordinates) after the others."""
    keep = np.ones(cs.n_lines, bool)
    keep[list(drop)] = False
    geoms = np.concatenate([cs.geometries()[keep], np.array(new_geoms, dtype=object)])
    out = from_lines(geoms, np.r_[cs.levels[keep], new_levels], fids=np.r_[cs.fids[keep], new_fids].astype(np.int64),
                     crs=cs.crs, origin=cs.origin, join=False)
    rep = dict(cs.repairs)
    for k, v in out.repairs.items():
        rep[k] = rep.get(k, 0) + v
    return ContourSet(out.coords, out.offsets, out.levels, out.fids, out.closed, out.origin, out.crs, rep,
                      cs.log + out.log + tuple(records))


# ------------------------------------------------------------------ one level: self, touch, overlap, join

def _angle(c, at_start):
    """Direction (radians) in which an edge leaves its start (or its end, going backwards)."""
    d = c[1] - c[0] if at_start else c[-2] - c[-1]
    return float(np.arctan2(d[1], d[0]))


def _pairing(half, ang, edge_of, source_of):
    """The pairs of half-edges that meet at one node (see the module's assumptions): of the pairings of
    angularly consecutive half-edges (these cross no line), the one with the most loops closed, then the
    most pairs of one source line, then the least turning. With an odd number, one half-edge is left
    over. Returns (pairs, leftover or None)."""
    order = [half[k] for k in np.argsort(ang, kind="stable")]
    a = dict(zip(half, ang))
    n = len(order)
    cands = []
    for left in (range(n) if n % 2 else [None]):
        rest = order if left is None else order[left + 1:] + order[:left]
        for off in (0, 1):
            if off and len(rest) == 2:
                continue
            r = rest[off:] + rest[:off]
            cands.append(([(r[2 * m], r[2 * m + 1]) for m in range(len(r) // 2)], None if left is None else order[left]))
    best, key = None, None
    for pairs, left in cands:
        loops = sum(edge_of[p] == edge_of[q] for p, q in pairs)
        same = sum(bool(source_of[edge_of[p]] & source_of[edge_of[q]]) for p, q in pairs)
        turn = sum(np.pi - abs((a[p] - a[q] + np.pi) % (2 * np.pi) - np.pi) for p, q in pairs) / np.pi
        k = (-10 * loops - 4 * same + turn)
        if key is None or k < key - 1e-12:
            best, key = (pairs, left), k
    return best


def _trace(edges, pair):
    """The lines and rings through the edges, paired at their nodes: (list of (edge, forward) chains,
    closed flags). ``pair[h]`` is the half-edge that ``h`` (2 * edge + end) continues into, or -1."""
    seen = np.zeros(len(edges), bool)
    chains, closed = [], []

    def walk(h):
        chain = []
        while True:
            e = h >> 1
            if seen[e]:
                return chain, True
            seen[e] = True
            chain.append((e, h & 1 == 0))
            nxt = pair[h ^ 1]
            if nxt < 0:
                return chain, False
            h = nxt

    for h in range(2 * len(edges)):
        if pair[h] < 0 and not seen[h >> 1]:
            chains.append(walk(h)[0])
            closed.append(False)
    for e in range(len(edges)):
        if not seen[e]:
            chains.append(walk(2 * e)[0])
            closed.append(True)
    return chains, closed


def _pull_back(c, d, at_start):
    """The polyline ``c`` shortened by ``d`` at one end (by at most half its length)."""
    if not at_start:
        return _pull_back(c[::-1], d, True)[::-1]
    seg = np.hypot(*np.diff(c, axis=0).T)
    d = min(d, 0.5 * seg.sum())
    s = np.r_[0, np.cumsum(seg)]
    k = int(np.searchsorted(s, d, side="right"))
    t = (d - s[k - 1]) / seg[k - 1] if seg[k - 1] > 0 else 0.0
    p = c[k - 1] + t * (c[k] - c[k - 1])
    return np.vstack([p, c[k:]])


def _split_pinches(c, ring):
    """A traced line or ring that passes twice through a point (a node where it was paired with itself),
    split there: the loops come out as rings, in order. Returns [(coords, closed)]."""
    path, pos, out = [], {}, []
    pts = c[:-1] if ring and len(c) > 1 and (c[0] == c[-1]).all() else c
    for v in map(tuple, pts):
        if v in pos:
            i = pos[v]
            loop = path[i:]
            for w in loop[1:]:
                del pos[w]
            path = path[:i + 1]
            if len(loop) >= 3:
                out.append((np.array(loop), True))
            continue
        pos[v] = len(path)
        path.append(v)
    if ring and len(path) >= 3:
        out.append((np.array(path), True))
    elif not ring and len(path) >= 2:
        out.append((np.array(path), False))
    return out


def _extent(c) -> float:
    return float(np.hypot(*np.ptp(c, axis=0)))


def _pair_records(cs, geoms, i, j):
    """One record per place where two lines of one level meet: an overlap (with its length), a join of
    two ends, or a touch."""
    out = []
    o = cs.offsets
    c = cs.coords + cs.origin
    for a, b in zip(i, j):
        inter = shapely.intersection(geoms[a], geoms[b])
        lv, fa, fb = float(cs.levels[a]), int(cs.fids[a]), int(cs.fids[b])
        lines = shapely.get_parts(inter)
        length = float(shapely.length(inter))
        if length > 0:
            p = shapely.get_coordinates(shapely.point_on_surface(inter))[0]
            out.append(Repair("overlap", fa, fb, *p, lv, f"contours of level {lv:g} ran along each other for "
                              f"{length:.3g}: the stretch kept once", 0.0))
        ends = {tuple(c[k]) for ln in (a, b) if not cs.closed[ln] for k in (o[ln], o[ln + 1] - 1)}
        for p in shapely.get_coordinates(lines[shapely.get_type_id(lines) == 0]):
            if tuple(p) in ends:
                out.append(Repair("join", fa, fb, *p, lv, f"pieces of a contour of level {lv:g} met end to end: "
                                  "joined", 0.0))
            else:
                out.append(Repair("touch", fa, fb, *p, lv, f"contours of level {lv:g} touched or crossed: "
                                  "re-paired there so that neither crosses the other", 0.0))
    return out


def _node(lines, eps):
    """The lines noded (split where they meet, a shared stretch once): GEOS's floating-point noding, or,
    where that does not converge (lines that meet many times at tiny angles), its snap-rounding noding
    on a grid of ``eps``, which always does."""
    try:
        return shapely.node(shapely.multilinestrings(lines))
    except shapely.errors.GEOSException:
        log.info("contours: noding on a grid of %g (floating-point noding did not converge)", eps)
        return shapely.unary_union(lines, grid_size=eps)


def rebuild_levels(contours: ContourSet, tolerance: float) -> ContourSet:
    """Mend the lines of one level that cross or touch themselves or each other, overlap, or meet end to
    end (classes ``self``, ``touch``, ``overlap`` and ``join`` of the module).

    The lines involved are noded (``shapely.node``: split at every point where they meet, a shared
    stretch kept once) and traced again into simple lines and rings: at each node the pieces are paired
    as :func:`_pairing` says, so that no line crosses another or itself. A line end left over where an
    odd number of pieces meet is pulled back by :data:`PULL_BACK` of the tolerance; a loop that a line
    made of itself and that is smaller than ``tolerance`` (its bounding box's diagonal) is dropped,
    unless it is all that is left of its line. Lines that touch where they are paired are left touching:
    :func:`contourdtm.contours.separate_touches` moves them apart.

    Parameters
    ----------
    contours : ContourSet
    tolerance : float
        The repair tolerance, map units.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing was wrong; else a new set, the lines rebuilt after the others,
        each keeping the smallest feature id of the lines it is made of, with the records in ``log``.
    """
    cs = contours
    if cs.n_lines == 0:
        return cs
    geoms = cs.geometries()
    i, j = intersecting_lines(geoms)
    same = cs.levels[i] == cs.levels[j]
    i, j = i[same], j[same]
    simple = shapely.is_simple(geoms)
    bad = np.union1d(np.union1d(i, j), np.flatnonzero(~simple)).astype(np.int64)
    if not len(bad):
        return cs
    records = _pair_records(cs, geoms, i, j)
    eps = MERGE_TOL * max(1.0, _diag(cs))
    new_g, new_l, new_f = [], [], []
    for lv in np.unique(cs.levels[bad]):
        sel = bad[cs.levels[bad] == lv]
        edges = list(shapely.get_parts(_node(geoms[sel], eps)))
        ec = [shapely.get_coordinates(e) for e in edges]
        # which of the lines each edge lies on (several where they overlap)
        mids = shapely.line_interpolate_point(np.array(edges, dtype=object), 0.5, normalized=True)
        ie, il = shapely.STRtree(geoms[sel]).query(mids, predicate="dwithin", distance=eps)
        source_of = [set() for _ in edges]
        for e, k in zip(ie, il):
            source_of[e].add(int(sel[k]))
        for e in range(len(edges)):
            if not source_of[e]:  # rounding of the noding: the nearest line
                source_of[e].add(int(sel[np.argmin(shapely.distance(geoms[sel], mids[e]))]))
        # the nodes: the edges' ends, exactly (GEOS gives a node one coordinate)
        ends = np.array([c[[0, -1]] for c in ec]).reshape(-1, 2)
        key, node = np.unique(ends, axis=0, return_inverse=True)
        node = node.ravel()
        pair = np.full(2 * len(edges), -1, np.int64)
        crowded = set()
        edge_of = {h: h >> 1 for h in range(2 * len(edges))}
        order = np.argsort(node, kind="stable")
        bounds = np.r_[0, np.flatnonzero(np.diff(node[order])) + 1, len(order)]
        for s, t in zip(bounds[:-1], bounds[1:]):
            half = [int(h) for h in order[s:t]]
            if len(half) == 1:
                continue
            if len(half) == 2:
                pair[half[0]], pair[half[1]] = half[1], half[0]
                continue
            ang = [_angle(ec[h >> 1], h & 1 == 0) for h in half]
            pairs, left = _pairing(half, ang, edge_of, source_of)
            for p, q in pairs:
                pair[p], pair[q] = q, p
            if left is not None:
                crowded.add(int(left))
        chains, closed = _trace(ec, pair)
        pieces = []
        for chain, ring in zip(chains, closed):
            parts = [ec[e] if fwd else ec[e][::-1] for e, fwd in chain]
            c = np.vstack([parts[0]] + [p[1:] for p in parts[1:]])
            src = set().union(*(source_of[e] for e, _ in chain))
            first, last = chain[0], chain[-1]
            if not ring:  # pull back the ends left over at a crowded node
                h0 = 2 * first[0] + (0 if first[1] else 1)
                h1 = 2 * last[0] + (1 if last[1] else 0)
                if h0 in crowded:
                    c = _pull_back(c, PULL_BACK * tolerance, True)
                if h1 in crowded:
                    c = _pull_back(c, PULL_BACK * tolerance, False)
            pieces.extend((c2, ring2, src) for c2, ring2 in _split_pinches(c, ring))
        # a loop a line made of itself, smaller than the tolerance, is dropped (not the last of its line)
        for k in range(len(pieces)):
            c, ring, src = pieces[k]
            if not ring or len(src) != 1 or _extent(c) >= tolerance:
                continue
            (ln,) = src
            length = float(np.hypot(*np.diff(c, axis=0).T).sum())
            others = [q for q, pc in enumerate(pieces) if q != k and pc is not None and ln in pc[2]]
            if length >= shapely.length(geoms[ln]) * (1 - 1e-9) or not others:
                continue
            records.append(Repair("self", int(cs.fids[ln]), None, *c[0], float(lv),
                                  f"a loop of {_extent(c):.3g} across, smaller than the repair tolerance "
                                  f"{tolerance:g}, that the contour made of itself was dropped", _extent(c)))
            pieces[k] = None
        for piece in pieces:
            if piece is None:
                continue
            c, ring, src = piece
            new_g.append(shapely.linestrings(np.vstack([c, c[:1]]) if ring and (c[0] != c[-1]).any() else c))
            new_l.append(lv)
            new_f.append(min(int(cs.fids[s]) for s in src))
    for k in np.flatnonzero(~simple):
        g = geoms[k]
        parts = shapely.get_parts(_node([g], eps))
        pts = shapely.get_coordinates(np.concatenate([shapely.get_point(parts, 0), shapely.get_point(parts, -1)]))
        u, cnt = np.unique(pts, axis=0, return_counts=True)
        for p in u[cnt > 2]:
            records.append(Repair("self", int(cs.fids[k]), None, *p, float(cs.levels[k]),
                                  f"the contour of level {cs.levels[k]:g} touched or crossed itself: split there "
                                  "into simple lines or rings", 0.0))
    records.sort(key=lambda r: (CLASSES.index(r.kind), r.fid, r.x, r.y))
    _say(records)
    return _rebuilt(cs, bad, new_g, new_l, new_f, records)


# ------------------------------------------------------------------ different levels: cross

def _cum(c):
    return np.r_[0, np.cumsum(np.hypot(*np.diff(c, axis=0).T))]


def _cut(c, s, t):
    """The polyline ``c`` (vertices) between arc lengths ``s < t``."""
    cum = _cum(c)
    inner = c[(cum > s) & (cum < t)]
    ps = _at(c, cum, s)
    pt = _at(c, cum, t)
    return np.vstack([ps, inner, pt])


def _at(c, cum, s):
    k = int(np.clip(np.searchsorted(cum, s, side="right"), 1, len(c) - 1))
    seg = cum[k] - cum[k - 1]
    u = (s - cum[k - 1]) / seg if seg > 0 else 0.0
    return c[k - 1] + u * (c[k] - c[k - 1])


def _sider(g_coords, g_closed, span):
    """A function of points: +1 / -1, which side of the line ``g`` each is on (inside / outside of a
    ring; left / right of an open line, at the nearest point of it, the line continued straight by
    ``2 * span`` beyond its ends, so that a point past an end has a side), 0 on it. The geometry is
    made once, for the many points of a repair."""
    c = np.asarray(g_coords, dtype=np.float64)
    if g_closed:
        poly, ring = shapely.Polygon(c), shapely.LinearRing(c)
        shapely.prepare(poly)

        def side(pts):
            p = shapely.points(np.atleast_2d(pts))
            return np.where(shapely.dwithin(ring, p, 0.0), 0, np.where(shapely.contains_properly(poly, p), 1, -1))
        return side
    far = 2.0 * (float(span) + float(np.ptp(c, axis=0).max()) + 1.0)
    t0, t1 = c[0] - c[1], c[-1] - c[-2]
    t0, t1 = t0 / max(float(np.hypot(*t0)), 1e-300), t1 / max(float(np.hypot(*t1)), 1e-300)
    line = shapely.LineString(np.vstack([c[0] + far * t0, c, c[-1] + far * t1]))
    length = float(shapely.length(line))
    h = 1e-6 * max(length, 1e-12)

    def side(pts):
        pts = np.atleast_2d(pts)
        d = shapely.line_locate_point(line, shapely.points(pts))
        a = shapely.get_coordinates(shapely.line_interpolate_point(line, np.maximum(d - h, 0)))
        b = shapely.get_coordinates(shapely.line_interpolate_point(line, np.minimum(d + h, length)))
        q = shapely.get_coordinates(shapely.line_interpolate_point(line, d))
        cr = (b[:, 0] - a[:, 0]) * (pts[:, 1] - q[:, 1]) - (b[:, 1] - a[:, 1]) * (pts[:, 0] - q[:, 0])
        return np.sign(cr).astype(int)
    return side


def _span(*coords) -> float:
    return float(np.ptp(np.vstack(coords), axis=0).max())


def _excursions(m, m_closed, g, g_closed, pts):
    """The stretches of the line ``m`` on the wrong side of ``g`` (the side where less of ``m`` lies),
    between its crossings ``pts`` with ``g``: ((start, end) arc lengths, side wanted, length)."""
    mline = shapely.LineString(np.vstack([m, m[:1]]) if m_closed else m)
    L = float(shapely.length(mline))
    s = np.unique(shapely.line_locate_point(mline, shapely.points(pts)))
    if m_closed:
        lo, hi = s, np.r_[s[1:], s[0] + L]
    else:
        lo, hi = np.r_[0.0, s], np.r_[s, L]
    keep = hi - lo > 0
    lo, hi = lo[keep], hi[keep]
    if not len(lo):
        return [], 0, mline, L
    mid = shapely.get_coordinates(shapely.line_interpolate_point(mline, ((lo + hi) / 2) % L if m_closed
                                                                 else (lo + hi) / 2))
    side = _sider(g, g_closed, _span(m, g))(mid)
    length = hi - lo
    plus, minus = length[side > 0].sum(), length[side < 0].sum()
    right = 1 if plus >= minus else -1
    eps = MERGE_TOL * max(1.0, L)
    exc = [(float(a), float(b)) for a, b, sd in zip(lo, hi, side) if sd == -right and b - a > eps]
    return exc, right, mline, L


def _moved(m, m_closed, g, g_closed, exc, right, L, delta):
    """``m`` with each excursion replaced by the stretch of ``g`` between its crossings, ``delta`` to the
    side ``right`` of ``g``; an excursion at an open line's end is cut off, ``delta`` before the
    crossing (a dangle there). Returns (new vertices, the largest distance moved), or (None, 0)."""
    mm = np.vstack([m, m[:1]]) if m_closed else m
    gg = np.vstack([g, g[:1]]) if g_closed else g
    gline = shapely.LineString(gg)
    Lg = float(shapely.length(gline))
    side = _sider(g, g_closed, _span(m, g))
    if m_closed:  # start the ring in a stretch on the right side, so that the excursions do not wrap
        start = sorted(exc)[-1][1] % L
        mm = np.vstack([_cut(mm, start, L), _cut(mm, 0, start)[1:]]) if start > 0 else mm
        exc = [((a - start) % L, (a - start) % L + (b - a)) for a, b in exc]
    end = float(_cum(mm)[-1])
    tiny = 1e-9 * end  # shapely's lengths and ours differ in the last bits
    out, pos, skip, change = [], 0.0, 0, 0.0
    for a, b in sorted(exc):
        old = _cut(mm, a, b)
        if not m_closed and a <= tiny:  # the line's start is on the wrong side: cut off
            change = max(change, float(np.hypot(*(old - old[-1]).T).max()))
            pos, skip = min(b + delta, end), 0
            continue
        if not m_closed and b >= end - tiny:  # its end is: cut off
            change = max(change, float(np.hypot(*(old - old[0]).T).max()))
            if a - delta > pos:
                out.append(_cut(mm, pos, a - delta)[skip:])
            pos = end
            break
        if a > pos:  # without the crossings at its ends: the new line must not touch g there
            out.append(_cut(mm, pos, a)[skip:-1])
        p, q = old[0], old[-1]
        tp, tq = (float(shapely.line_locate_point(gline, shapely.Point(x))) for x in (p, q))
        lo, hi = min(tp, tq), max(tp, tq)
        if g_closed and hi - lo > Lg / 2:  # the shorter way round the ring
            path = np.vstack([_cut(gg, hi, Lg), _cut(gg, 0, lo)[1:]])
            path = path if tp > tq else path[::-1]
        else:
            path = _cut(gg, lo, hi)
            path = path[::-1] if tp > tq else path
        best = None
        for d in (delta, -delta):
            parts = shapely.get_parts(shapely.offset_curve(shapely.LineString(path), d, quad_segs=2))
            if not len(parts):
                continue
            oc = shapely.get_coordinates(parts[np.argmax(shapely.length(parts))])
            if len(oc) < 2:
                continue
            if np.hypot(*(oc[0] - p)) > np.hypot(*(oc[-1] - p)):
                oc = oc[::-1]
            if side(oc[len(oc) // 2])[0] == right:
                best = oc
                break
        if best is None:
            return None, 0.0
        change = max(change, float(shapely.hausdorff_distance(shapely.LineString(old), shapely.LineString(best))))
        out.append(best)
        pos, skip = b, 1
    if pos < end:
        out.append(_cut(mm, pos, end)[skip:])
    out = [c for c in out if len(c)]
    if not out:
        return None, 0.0
    c = np.vstack(out)
    if m_closed and len(c) > 1 and (c[0] == c[-1]).all():
        c = c[:-1]
    return c, change


def _cut_out(m, m_closed, exc, L, delta):
    """The pieces of ``m`` left when each excursion, and ``delta`` more at either end, is cut out
    (open lines, each of two vertices at least)."""
    mm = np.vstack([m, m[:1]]) if m_closed else m
    if m_closed:  # start in a stretch on the right side
        start = sorted(exc)[-1][1] % L
        mm = np.vstack([_cut(mm, start, L), _cut(mm, 0, start)[1:]]) if start > 0 else mm
        exc = [((a - start) % L, (a - start) % L + (b - a)) for a, b in exc]
    end = float(_cum(mm)[-1])
    keep, pos = [], 0.0
    for a, b in sorted(exc):
        if a - delta > pos:
            keep.append((pos, a - delta))
        pos = max(pos, b + delta)
    if pos < end:
        keep.append((pos, end))
    return [c for c in (_cut(mm, s, t) for s, t in keep) if len(c) >= 2 and _extent(c) > 0]


def _nudged(m, m_closed, g, g_closed, right, delta, eps):
    """``m`` with its vertices that lie on ``g`` (within ``eps``) moved ``delta`` off it, to the side
    ``right``: lines of different levels that touch, or run along each other, without crossing."""
    pts = shapely.points(m)
    gline = shapely.LineString(np.vstack([g, g[:1]]) if g_closed else g)
    on = np.flatnonzero(shapely.distance(gline, pts) <= eps)
    if not len(on):
        return None
    d = shapely.line_locate_point(gline, pts[on])
    h = 1e-6 * float(shapely.length(gline))
    a = shapely.get_coordinates(shapely.line_interpolate_point(gline, np.maximum(d - h, 0)))
    b = shapely.get_coordinates(shapely.line_interpolate_point(gline, np.minimum(d + h, shapely.length(gline))))
    t = b - a
    n = np.column_stack([-t[:, 1], t[:, 0]]) / np.maximum(np.hypot(*t.T), 1e-300)[:, None]
    side = _sider(g, g_closed, _span(m, g))
    new = m.copy()
    for k, v, nv in zip(on, m[on], n):
        for sgn in (1, -1):
            cand = v + sgn * delta * nv
            if side(cand)[0] == right:
                new[k] = cand
                break
    return new


def _pairs(geoms, among=None):
    """The pairs (i < j) of lines that intersect: all (:func:`contourdtm.checks.intersecting_lines`),
    or those with one of the lines ``among`` (the lines a round changed, which :func:`_rebuilt` puts
    last)."""
    if among is None:
        return intersecting_lines(geoms)
    qi, qj = shapely.STRtree(geoms).query(geoms[among], predicate="intersects")
    a, b = among[qi], qj
    keep = a != b
    pairs = np.unique(np.sort(np.column_stack([a[keep], b[keep]]), axis=1), axis=0).reshape(-1, 2)
    return pairs[:, 0], pairs[:, 1]


def untangle(contours: ContourSet, tolerance: float) -> ContourSet:
    """Untangle contours of different levels that cross (class ``cross`` of the module).

    Two lines that cross swap sides over a stretch: between two crossings each lies on the side of the
    other that its level forbids (the side where the lesser part of it lies). Of the two, the line whose
    stretches on the wrong side are shorter is mended: each such stretch is replaced by the other
    line's stretch between the same crossings, moved :data:`SEPARATION` of ``tolerance`` to the right
    side (``shapely.offset_curve``); a stretch at an open line's end is cut off. The surface across it
    then stays between the two levels. A third line that the moved stretch meets is mended in the next
    round (:data:`ROUNDS` at most); what is left crossing is cut at the crossings
    (:func:`_cut_crossings`).

    Returns
    -------
    ContourSet
        ``contours`` itself when no contours of different levels cross; else a new set, with one
        record per stretch moved in ``log``.
    """
    cs = contours
    among = None
    for _ in range(ROUNDS):
        geoms = cs.geometries()
        i, j = _pairs(geoms, among)
        diff = cs.levels[i] != cs.levels[j]
        i, j = i[diff], j[diff]
        if not len(i):
            break
        o = cs.offsets
        coords = {k: cs.coords[o[k]:o[k + 1]] + cs.origin for k in np.union1d(i, j)}
        changed: dict = {}
        pieces: dict = {}
        records = []
        delta = SEPARATION * tolerance
        eps = MERGE_TOL * max(1.0, _diag(cs))
        for a, b in zip(i, j):
            a, b = int(a), int(b)
            ga, gb = (shapely.LineString(np.vstack([coords[k], coords[k][:1]]) if cs.closed[k] else coords[k])
                      for k in (a, b))
            inter = shapely.intersection(ga, gb)
            pts = shapely.get_coordinates(inter)
            if not len(pts):
                continue
            if shapely.length(inter) > LOCAL * min(shapely.length(ga), shapely.length(gb)):
                continue  # one drawn on the other, at another level: a contradiction, left to refuse
            plans, sides, clear = [], {}, []
            for m, g in ((a, b), (b, a)):
                exc, right, _, L = _excursions(coords[m], cs.closed[m], coords[g], cs.closed[g], pts)
                sides[m] = right
                cost = sum(t - s for s, t in exc)
                if not exc:
                    clear.append((m, g))
                if exc and (cost <= LOCAL * L or cost <= LOCAL_TOLERANCES * tolerance):
                    plans.append((cost, m, g, exc, right, L))
            if not plans and not clear:  # neither has a side: cut at the crossing, after the rounds
                continue
            if not plans:  # one lies on one side of the other, and touches it (an end on it, a tangent),
                # or they run along each other: moved apart by a hair
                for m, g in clear:
                    new = _nudged(coords[m], cs.closed[m], coords[g], cs.closed[g], sides[m], delta, eps)
                    if new is not None:
                        changed[m] = coords[m] = new
                        records.append(Repair("cross", int(cs.fids[m]), int(cs.fids[g]), *pts[0],
                                              float(cs.levels[m]), f"contours of levels {cs.levels[m]:g} and "
                                              f"{cs.levels[g]:g} touched: moved apart by {delta:.3g}", delta))
                continue
            if a in pieces or b in pieces:  # cut this round: the next one sees its pieces
                continue
            done = False
            for cost, m, g, exc, right, L in sorted(plans):
                new, change = _moved(coords[m], cs.closed[m], coords[g], cs.closed[g], exc, right, L, delta)
                if new is None or len(new) < (3 if cs.closed[m] else 2):
                    continue
                line = shapely.linestrings(np.vstack([new, new[:1]]) if cs.closed[m] else new)
                if not shapely.is_simple(line) or shapely.intersects(line, gb if m == a else ga):
                    continue
                old = coords[m]
                changed[m] = coords[m] = new
                ring = np.vstack([old, old[:1]]) if cs.closed[m] else old
                p = _at(ring, _cum(ring), exc[0][0])
                records.append(Repair("cross", int(cs.fids[m]), int(cs.fids[g]), *p, float(cs.levels[m]),
                                      f"contours of levels {cs.levels[m]:g} and {cs.levels[g]:g} crossed over "
                                      f"{cost:.3g} of line: that stretch moved to the side of feature "
                                      f"{cs.fids[g]} its level demands, by {change:.3g} at most", change))
                done = True
                break
            if not done:  # no move that is simple and clear of the other line: cut the stretches out
                cost, m, g, exc, right, L = sorted(plans)[0]
                pieces[m] = _cut_out(coords[m], cs.closed[m], exc, L, delta)
                changed[m] = None
                ring = np.vstack([coords[m], coords[m][:1]]) if cs.closed[m] else coords[m]
                p = _at(ring, _cum(ring), exc[0][0])
                records.append(Repair("cross", int(cs.fids[m]), int(cs.fids[g]), *p, float(cs.levels[m]),
                                      f"contours of levels {cs.levels[m]:g} and {cs.levels[g]:g} crossed over "
                                      f"{cost:.3g} of line: that stretch cut out of feature {cs.fids[m]}, an open "
                                      f"gap of {cost + 2 * delta:.3g} in it", cost))
        if not changed:
            break
        _say(records)
        new_g, new_l, new_f = [], [], []
        for k, c in changed.items():
            lines = [shapely.linestrings(p) for p in pieces[k]] if k in pieces else \
                [shapely.linestrings(np.vstack([c, c[:1]]) if cs.closed[k] else c)]
            new_g += lines
            new_l += [cs.levels[k]] * len(lines)
            new_f += [cs.fids[k]] * len(lines)
        cs = _rebuilt(cs, list(changed), new_g, new_l, new_f, records)
        among = np.arange(cs.n_lines - len(new_g), cs.n_lines)  # the next round looks at these only
    return _cut_crossings(cs, tolerance)


def move_apart(contours: ContourSet, points, tolerance: float) -> ContourSet:
    """Move apart lines that still touch at ``points`` (map coordinates, as the checks report them)
    where :func:`contourdtm.contours.separate_touches` cannot: the touch is not at a vertex of both,
    or the lines meet again after its hair. Of each pair of lines through a point, the vertices of
    one within :data:`SEPARATION` of ``tolerance`` of the other are moved that far off it, to the
    side where the rest of the line lies, and the other's likewise (class ``touch`` for one level,
    ``cross`` for two).

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing moved; else a new set with one record per line moved.
    """
    cs = contours
    pts = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)
    if not len(pts) or not cs.n_lines:
        return cs
    geoms = cs.geometries()
    delta = SEPARATION * tolerance
    eps = MERGE_TOL * max(1.0, _diag(cs))
    o = cs.offsets
    coords: dict = {}
    records = []
    tree = shapely.STRtree(geoms)
    for p in pts:
        near = np.sort(tree.query(shapely.Point(p), predicate="dwithin", distance=max(eps, delta)))
        for x in range(len(near)):
            for y in range(x + 1, len(near)):
                for m, g in ((int(near[x]), int(near[y])), (int(near[y]), int(near[x]))):
                    cm = coords.get(m, cs.coords[o[m]:o[m + 1]] + cs.origin)
                    cg = coords.get(g, cs.coords[o[g]:o[g + 1]] + cs.origin)
                    side = _sider(cg, cs.closed[g], _span(cm, cg))(cm)
                    right = 1 if (side > 0).sum() >= (side < 0).sum() else -1
                    new = _nudged(cm, cs.closed[m], cg, cs.closed[g], right, delta, delta)
                    if new is None:
                        continue
                    coords[m] = new
                    same = cs.levels[m] == cs.levels[g]
                    records.append(Repair("touch" if same else "cross", int(cs.fids[m]), int(cs.fids[g]), *p,
                                          float(cs.levels[m]), f"contours of levels {cs.levels[m]:g} and "
                                          f"{cs.levels[g]:g} touched: vertices within {delta:.3g} of the other "
                                          f"moved {delta:.3g} off it", delta))
    if not coords:
        return cs
    _say(records)
    new_g = [shapely.linestrings(np.vstack([c, c[:1]]) if cs.closed[k] else c) for k, c in coords.items()]
    return _rebuilt(cs, list(coords), new_g, cs.levels[list(coords)], cs.fids[list(coords)], records)


def _has_side(cs, a, b, pts, tolerance) -> bool:
    """Whether one of the lines ``a`` and ``b``, crossing at ``pts``, has a side of the other: no
    stretch on the wrong side of it (they touch), or local ones (:data:`LOCAL`)."""
    o = cs.offsets
    for m, g in ((a, b), (b, a)):
        cm, cg = (cs.coords[o[k]:o[k + 1]] + cs.origin for k in (m, g))
        exc, _, _, L = _excursions(cm, cs.closed[m], cg, cs.closed[g], pts)
        cost = sum(t - s for s, t in exc)
        if not exc or cost <= LOCAL * L or cost <= LOCAL_TOLERANCES * tolerance:
            return True
    return False


def _cut_crossings(cs: ContourSet, tolerance: float) -> ContourSet:
    """What :func:`untangle`'s rounds leave crossing: the shorter line is cut around each crossing point
    (a gap of ``2 * CUT`` of the tolerance, widened twice if the cut pieces still cross), both lines
    where neither has a side of the other (:func:`_has_side`)."""
    for r in (CUT, 4 * CUT, 16 * CUT):
        geoms = cs.geometries()
        i, j = intersecting_lines(geoms)
        diff = cs.levels[i] != cs.levels[j]
        i, j = i[diff], j[diff]
        if not len(i):
            return cs
        cut: dict = {}
        records = []
        for a, b in zip(i, j):
            la, lb = float(shapely.length(geoms[a])), float(shapely.length(geoms[b]))
            m, g = (int(a), int(b)) if la <= lb else (int(b), int(a))
            if m in cut or g in cut:
                continue
            inter = shapely.intersection(geoms[m], geoms[g])
            pts = shapely.get_coordinates(inter)
            if not len(pts) or shapely.length(inter) > LOCAL * min(la, lb):
                continue
            hole = shapely.union_all(shapely.buffer(shapely.points(pts), r * tolerance))
            # where neither line has a side of the other (an X), both are cut: the issue's "cutting the
            # crossing stretch out of both lines", the stretch being the crossing itself
            for k, other in ((m, g), (g, m)) if not _has_side(cs, m, g, pts, tolerance) else ((m, g),):
                rest = shapely.get_parts(shapely.difference(geoms[k], hole))
                cut[k] = [p for p in rest if shapely.get_type_id(p) in (1, 2) and shapely.length(p) > 0]
                records.append(Repair("cross", int(cs.fids[k]), int(cs.fids[other]), *pts[0],
                                      float(cs.levels[k]), f"contours of levels {cs.levels[k]:g} and "
                                      f"{cs.levels[other]:g} crossed at {len(pts)} point{'s' if len(pts) > 1 else ''}: feature {cs.fids[k]} "
                                      f"cut there (gaps of {2 * r * tolerance:.3g})", r * tolerance))
        if not cut:
            return cs
        _say(records)
        new_g = [p for k in cut for p in cut[k]]
        new_l = [cs.levels[k] for k in cut for _ in cut[k]]
        new_f = [cs.fids[k] for k in cut for _ in cut[k]]
        cs = _rebuilt(cs, list(cut), new_g, new_l, new_f, records)
    return cs


# ------------------------------------------------------------------ thinning

def thin(contours: ContourSet, tolerance: float) -> ContourSet:
    """Thin the vertices along each line within ``tolerance`` (issue 31, point 3: dense input costs
    what its information costs).

    Douglas–Peucker (``shapely.simplify`` without topology preservation: each vertex dropped lies
    within ``tolerance`` of the segment that replaces it), line by line; a line that crosses or touches
    another line after the thinning, or itself where it did not before, keeps all its vertices. A ring that
    would lose its area keeps its vertices too. Not a repair (nothing was wrong): counted in
    ``repairs["vertices thinned"]``, not logged per vertex.

    Returns
    -------
    ContourSet
        ``contours`` itself when no vertex goes; else a new set with the same lines, in the same order.
    """
    cs = contours
    if not tolerance > 0 or cs.n_lines == 0:
        return cs
    geoms = cs.geometries()
    thinned = shapely.simplify(geoms, tolerance, preserve_topology=False)
    nv0 = shapely.get_num_coordinates(geoms)
    nv1 = shapely.get_num_coordinates(thinned)
    ok = ~shapely.is_empty(thinned) & (nv1 >= np.where(cs.closed, 4, 2))
    thinned = np.where(ok, thinned, geoms)
    if not (shapely.get_num_coordinates(thinned) < nv0).any():
        return cs
    was_simple = shapely.is_simple(geoms)
    for _ in range(4):
        # a line that meets another keeps its vertices: where they touch (to be moved apart by a hair) the
        # touching vertex must stay a vertex of both
        i, j = intersecting_lines(thinned)
        new = list(i) + list(j) + list(np.flatnonzero(was_simple & ~shapely.is_simple(thinned)))
        back = np.unique(np.array(new, dtype=np.int64))
        back = back[shapely.get_num_coordinates(thinned[back]) < nv0[back]]
        if not len(back):
            break
        thinned[back] = geoms[back]
    n_drop = int(nv0.sum() - shapely.get_num_coordinates(thinned).sum())
    if n_drop <= 0:
        return cs
    out = from_lines(thinned, cs.levels, fids=cs.fids, crs=cs.crs, origin=cs.origin, join=False)
    rep = dict(cs.repairs)
    rep[f"vertices thinned (within {tolerance:g})"] = n_drop
    log.info("contours: %d of %d vertices thinned within %g along their lines", n_drop, cs.n_vertices, tolerance)
    return ContourSet(out.coords, out.offsets, out.levels, out.fids, out.closed, out.origin, out.crs, rep, cs.log)
