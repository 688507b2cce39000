"""Contours of different levels that cross or touch (class ``cross``): moved to the side their
levels demand, or cut, locally."""
from __future__ import annotations

import numpy as np
import shapely

from ..checks import intersecting_lines
from ..contours import MERGE_TOL, ContourSet, Repair
from .common import (CUT, LOCAL, LOCAL_TOLERANCES, ROUNDS, SEPARATION, extent, merge_distance, rebuilt,
                     rebuilt_pieces, say)
from .polyline import cumulative, interpolate, lines, locate, stretches

__all__ = ["untangle", "move_apart", "cut_apart"]


#: A pair of features that touch again after this many hairs (:func:`untangle`) is left to the cuts.
NUDGES = 3

#: A pair of features that cross again after this many moves (:func:`untangle`: a stretch moved off one
#: neighbour onto another that moves in turn) is left to the cuts: a tangle that moves do not undo is cut
#: out, not moved round again. On ``benchmarks/realworld.py``'s jitter by a third of the cell, a pair was
#: moved up to 32 times (topobathy), and RMSE fell with fewer moves (% CI; unlimited, 10, 3, 1):
#: jacksboro 31.46, 31.30, 30.42, 29.81; topobathy 73.50, 71.65, 69.79, 69.19.
MOVES = 1

#: Of two crossing lines, the one with more on the wrong side of the other is moved whole rather than
#: the other with stretches cut out (:func:`untangle`), if that changes at most this many times the
#: length of line: a gap merges the faces of two levels, a long move is no local repair.
WHOLE_MOVE = 4.0


def _cut(c, s, t, cum=None):
    """The polyline ``c`` (vertices) between arc lengths ``s < t`` (``cum``: its cumulative lengths)."""
    return stretches(c, cumulative(c) if cum is None else cum, s, t)[0]


def _at(c, s):
    """The point of the polyline ``c`` at arc length ``s``."""
    return interpolate(c, cumulative(c), s)[0]


def _sider(g_coords, g_closed, span):
    """A function of points: +1 / -1, which side of the line ``g`` each is on (inside / outside of a
    ring; left / right of an open line, at the nearest point of it, the line continued straight by
    ``2 * span`` beyond its ends, so that a point past an end has a side), 0 on it. The geometry is
    made once, for the many points of a repair."""
    c = np.asarray(g_coords, dtype=np.float64)
    on_tol = 1e-9 * max(float(np.ptp(c, axis=0).max()), 1e-300)  # on the line, rounding aside: no side
    if g_closed:
        poly, ring = shapely.Polygon(c), shapely.LinearRing(c)
        shapely.prepare(poly)

        def side(pts):
            p = shapely.points(np.atleast_2d(pts))
            return np.where(shapely.dwithin(ring, p, on_tol), 0, np.where(shapely.contains_properly(poly, p), 1, -1))
        return side
    far = 2.0 * (float(span) + float(np.ptp(c, axis=0).max()) + 1.0)
    t0, t1 = c[0] - c[1], c[-1] - c[-2]
    t0, t1 = t0 / max(float(np.hypot(*t0)), 1e-300), t1 / max(float(np.hypot(*t1)), 1e-300)
    line = np.vstack([c[0] + far * t0, c, c[-1] + far * t1])
    cum = cumulative(line)
    length = float(cum[-1])
    h = 1e-6 * max(length, 1e-12)

    def side(pts):
        pts = np.atleast_2d(pts)
        d = locate(line, pts, cum)
        a, b, q = interpolate(line, cum, np.concatenate([d - h, d + h, d])).reshape(3, len(d), 2)
        cr = (b[:, 0] - a[:, 0]) * (pts[:, 1] - q[:, 1]) - (b[:, 1] - a[:, 1]) * (pts[:, 0] - q[:, 0])
        on = np.abs(cr) <= on_tol * np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
        return np.where(on, 0, np.sign(cr)).astype(int)
    return side


def _span(*coords) -> float:
    lo = np.min([c.min(axis=0) for c in coords], axis=0)
    hi = np.max([c.max(axis=0) for c in coords], axis=0)
    return float((hi - lo).max())


def _excursions(m, m_closed, side, pts):
    """The stretches of the line ``m`` on the wrong side of a line ``g`` (``side``: its side function,
    :func:`_sider`), the side where less of ``m`` lies, between its crossings ``pts`` with ``g``:
    ((start, end) arc lengths, side wanted, length). The side is 0 when no part of ``m`` is off ``g``
    (drawn on it): ``m`` then has no side."""
    mm = np.vstack([m, m[:1]]) if m_closed else np.asarray(m)
    cum = cumulative(mm)
    L = float(cum[-1])
    s = np.unique(locate(mm, pts, cum))
    if m_closed:
        lo, hi = s, np.concatenate([s[1:], s[:1] + L])
    else:
        lo, hi = np.concatenate([[0.0], s]), np.concatenate([s, [L]])
    keep = hi - lo > 0
    lo, hi = lo[keep], hi[keep]
    if not len(lo):
        return [], 0, L
    sides = side(interpolate(mm, cum, ((lo + hi) / 2) % L if m_closed else (lo + hi) / 2))
    length = hi - lo
    plus, minus = length[sides > 0].sum(), length[sides < 0].sum()
    if plus == minus == 0:
        return [], 0, L
    right = 1 if plus >= minus else -1
    eps = MERGE_TOL * max(1.0, L)
    exc = [(float(a), float(b)) for a, b, sd in zip(lo, hi, sides) if sd == -right and b - a > eps]
    return exc, right, L


def _offset(paths, d, p):
    """The offset curves by ``d`` of the polylines ``paths`` (of ``shapely.offset_curve``, the
    longest part), each from its end nearer its point of ``p`` (k × 2); None where there is none."""
    parts, idx = shapely.get_parts(shapely.offset_curve(lines(paths), d, quad_segs=2), return_index=True)
    out = [None] * len(paths)
    if not len(parts):
        return out
    order = np.lexsort((-shapely.length(parts), idx))  # stable: the first of the longest, as argmax
    first = order[np.concatenate([[True], idx[order][1:] != idx[order][:-1]])]
    xy, k = shapely.get_coordinates(parts[first], return_index=True)
    for e, oc in zip(idx[first], np.split(xy, np.searchsorted(k, np.arange(1, len(first))))):
        if len(oc) < 2:
            continue
        out[e] = oc[::-1] if np.hypot(*(oc[0] - p[e])) > np.hypot(*(oc[-1] - p[e])) else oc
    return out


def _line_of(m, m_closed, exc, L):
    """The line ``m`` as a polyline (a ring closed), and its excursions ``exc`` along it; a ring
    starts halfway along the stretch on the right side after its last excursion, so that none wraps
    and its start is no crossing (a moved ring keeps that point)."""
    if not m_closed:
        return m, exc
    mm = np.vstack([m, m[:1]])
    first, last = min(a for a, _ in exc), max(b for _, b in exc)
    start = (0.5 * (last + first + L)) % L
    if start > 0:
        cum = cumulative(mm)
        mm = np.vstack([_cut(mm, start, L, cum), _cut(mm, 0, start, cum)[1:]])
    return mm, [((a - start) % L, (a - start) % L + (b - a)) for a, b in exc]


def _pieces_of(mm, cm, start, stop, a, b, paths, cut, delta, closed):
    """The pieces of the polyline ``mm`` (``cm``: its cumulative lengths) from ``start`` to ``stop``,
    each stretch ``a[k]..b[k]`` replaced by ``paths[k]`` or, where ``cut[k]``, cut out with ``delta``
    more at either end. Returns the pieces (vertex arrays; a ring's last and first, which meet at its
    start, joined) and, for each of their vertices, the stretch it replaces (-1: a vertex of ``mm``)."""
    pieces, labels, cur, lab = [], [], [], []
    pos, keep_first = start, True

    def add(c, k):
        cur.append(c)
        lab.append(np.full(len(c), k))

    for k in range(len(a)):
        lo = a[k] - delta if cut[k] else a[k]
        if lo > pos:  # the stretch of m before it (without the crossing at either end)
            s = _cut(mm, pos, lo, cm)
            add(s[(0 if keep_first else 1):(len(s) if cut[k] else -1)], -1)
        if cut[k]:
            if cur:
                pieces.append(np.vstack(cur))
                labels.append(np.concatenate(lab))
            cur, lab = [], []
            pos, keep_first = b[k] + delta, True
        else:
            add(paths[k], k)
            pos, keep_first = b[k], False
    if stop > pos:
        add(_cut(mm, pos, stop, cm)[(0 if keep_first else 1):], -1)
    if cur:
        pieces.append(np.vstack(cur))
        labels.append(np.concatenate(lab))
    if closed and len(pieces) > 1 and np.hypot(*(pieces[-1][-1] - pieces[0][0])) <= 1e-12 * extent(mm):
        pieces[0] = np.vstack([pieces.pop()[:-1], pieces[0]])
        labels[0] = np.concatenate([labels.pop()[:-1], labels[0]])
    return pieces, labels


def _clashes(piece, label, closed, g_line, kin, eps):
    """The replaced stretches (``label``, :func:`_pieces_of`) whose new vertices, or the segments that
    join them to the line, meet ``g_line``, or come within ``eps`` of ``kin`` (lines of the piece's
    level, or None) or of a stretch of ``piece`` more than ``2 eps`` away along it (the triangulation,
    in its own coordinates, would take such a near miss for a crossing)."""
    c = np.vstack([piece, piece[:1]]) if closed else piece
    lab = np.concatenate([label, label[:1]]) if closed else label
    owner = np.maximum(lab[:-1], lab[1:])  # a joining segment belongs to the stretch at either end
    mine = np.flatnonzero(owner >= 0)
    if not len(mine):
        return []
    # the segments in the box of the replaced ones, grown by eps (a superset of those within eps of them): the
    # rest of a long line needs no geometry
    b0, b1 = np.minimum(c[:-1], c[1:]), np.maximum(c[:-1], c[1:])  # the segments' boxes
    lo, hi = b0[mine].min(axis=0) - eps, b1[mine].max(axis=0) + eps
    near = np.flatnonzero((b1 >= lo).all(axis=1) & (b0 <= hi).all(axis=1))
    segs = shapely.linestrings(np.stack([c[near], c[near + 1]], axis=1))
    own = segs[np.searchsorted(near, mine)]
    hit = shapely.intersects(g_line, own)
    if kin is not None:
        hit |= shapely.dwithin(kin, own, eps)
    bad = set(owner[mine[hit]].tolist())
    qi, qj = shapely.STRtree(segs).query(own, predicate="dwithin", distance=eps)
    qi, qj = mine[qi], near[qj]
    cum = cumulative(c)
    lo, hi = np.minimum(qi, qj), np.maximum(qi, qj)
    along = cum[hi] - cum[lo + 1]  # between the two segments, along the piece
    if closed:
        along = np.minimum(along, cum[-1] - (cum[hi + 1] - cum[lo]))
    far = along > 2 * eps
    bad |= set(owner[qi[far]].tolist()) | set(owner[qj[far]][owner[qj[far]] >= 0].tolist())
    return sorted(bad)


def _moved(m, m_closed, g, g_closed, g_line, kin, eps, exc, right, L, delta, side):
    """``m`` with each excursion replaced by the stretch of ``g`` between its crossings, ``delta`` to the
    side ``right`` of ``g`` (``side``: its side function, ``g_line``: its geometry). An excursion at an
    open line's end is cut off, ``delta`` before the crossing (a dangle there); one whose moved stretch
    would meet ``g`` or come within ``eps`` of the rest of ``m`` (a digitized line zigzags within
    ``delta`` of ``g``; two excursions may be moved onto one stretch of it) or of ``kin`` (the other
    lines of ``m``'s level near it, or None: two lines of one level that crossed ``g`` there would be
    moved onto one offset of it) is cut out, ``delta`` beyond its crossings (an open gap), the others
    moved all the same. Returns (the new line's pieces, vertex arrays: one unless a stretch was cut
    out; the largest distance moved; the number of stretches cut out), or (None, 0, 0). The
    excursions are handled together (a digitized line crosses its neighbour tens of times); where
    ``m`` meets ``g`` elsewhere (a touch), the next round of :func:`untangle` sees it."""
    gg = np.vstack([g, g[:1]]) if g_closed else g
    cg = cumulative(gg)
    Lg = float(cg[-1])
    mm, exc = _line_of(m, m_closed, exc, L)
    exc = sorted(exc)
    cm = cumulative(mm)
    end = float(cm[-1])
    tiny = 1e-9 * end  # shapely's lengths and ours differ in the last bits
    head = not m_closed and exc[0][0] <= tiny  # the line's start is on the wrong side: cut off
    tail = not m_closed and len(exc) > head and exc[-1][1] >= end - tiny  # and its end
    change = 0.0
    for (s, t), at in [(exc[0], -1)] * head + [(exc[-1], 0)] * tail:  # how far from the new end
        old = _cut(mm, s, t, cm)
        change = max(change, float(np.hypot(*(old - old[at]).T).max()))
    start = exc[0][1] + delta if head else 0.0
    stop = exc[-1][0] - delta if tail else end
    inner = exc[int(head):len(exc) - int(tail)]
    a, b = (np.array(inner, dtype=np.float64).reshape(-1, 2).T)
    best = [None] * len(inner)
    if inner:
        olds = stretches(mm, cm, a, b)
        p = np.array([o[0] for o in olds])
        tp, tq = locate(gg, np.vstack([p, [o[-1] for o in olds]]), cg).reshape(2, -1)
        lo, hi = np.minimum(tp, tq), np.maximum(tp, tq)
        wrap = (hi - lo > Lg / 2) if g_closed else np.zeros(len(inner), bool)  # the shorter way round a ring
        paths = stretches(gg, cg, np.where(wrap, 0, lo), np.where(wrap, lo, hi))
        if wrap.any():
            for k, head_ in zip(np.flatnonzero(wrap), stretches(gg, cg, hi[wrap], np.full(wrap.sum(), Lg))):
                paths[k] = np.vstack([head_, paths[k][1:]])[::-1]
        paths = [q[::-1] if t_p > t_q else q for q, t_p, t_q in zip(paths, tp, tq)]
        todo = np.arange(len(inner))
        for d in (delta, -delta):  # the side ``right`` of g: one of the two offsets
            cand = _offset([paths[k] for k in todo], d, p[todo])
            got = [x for x, oc in enumerate(cand) if oc is not None]
            if got:
                ok = side(np.array([cand[x][len(cand[x]) // 2] for x in got])) == right
                for x in np.array(got)[ok]:
                    best[todo[x]] = cand[x]
            todo = np.array([k for k in todo if best[k] is None], dtype=np.int64)
            if not len(todo):
                break
    cut = np.array([q is None for q in best], dtype=bool)
    shapely.prepare(g_line)  # tested against each line that crosses it (a prepared first argument): indexed once
    for _ in range(3):  # the stretches that clash are cut out; then those that clash with what is left
        pieces, labels = _pieces_of(mm, cm, start, stop, a, b, best, cut, delta, m_closed)
        ring = m_closed and not cut.any()
        if ring and len(pieces[0]) > 1 and (pieces[0][0] == pieces[0][-1]).all():
            pieces[0], labels[0] = pieces[0][:-1], labels[0][:-1]
        # a stub shorter than the gap beside it says nothing the gap does not: dropped with the stretch
        keep = [k for k, c in enumerate(pieces) if len(c) >= (3 if ring else 2) and
                (not cut.any() or extent(c) > 2 * delta)]
        pieces, labels = [pieces[k] for k in keep], [labels[k] for k in keep]
        if not pieces:
            return None, 0.0, 0
        bad = [k for c, lab in zip(pieces, labels) for k in _clashes(c, lab, ring, g_line, kin, eps)]
        if not bad:  # where m's own stretches meet g (a touch, a crossing shorter than the merge tolerance),
            # the next round sees them
            if shapely.is_simple(shapely.multilinestrings(lines([np.vstack([c, c[:1]]) if ring else c
                                                                 for c in pieces]))):
                break
            return None, 0.0, 0
        cut[bad] = True
    else:
        return None, 0.0, 0
    moved = np.flatnonzero(~cut)
    if len(moved):
        olds = stretches(mm, cm, a[moved], b[moved])
        change = max(change, float(shapely.hausdorff_distance(lines(olds), lines([best[k] for k in moved])).max()))
    return pieces, change, int(cut.sum())


def _cut_out(m, m_closed, exc, L, delta):
    """The pieces of ``m`` left when each excursion, and ``delta`` more at either end, is cut out
    (open lines, each of two vertices at least)."""
    mm, exc = _line_of(m, m_closed, exc, L)
    cm = cumulative(mm)
    a, b = np.array(sorted(exc), dtype=np.float64).reshape(-1, 2).T
    pieces, _ = _pieces_of(mm, cm, 0.0, float(cm[-1]), a, b, [None] * len(a), np.ones(len(a), bool), delta, m_closed)
    # a stub shorter than the gap beside it says nothing the gap does not: dropped with the stretch
    return [c for c in pieces if len(c) >= 2 and extent(c) > 2 * delta]


def _nudged(m, m_closed, g, g_closed, right, delta, eps, side=None):
    """``m`` with its vertices that lie on ``g`` (within ``eps``) moved ``delta`` off it, to the side
    ``right`` (``side``: the side function of ``g``, if at hand): lines of different levels that
    touch, or run along each other, without crossing. None when no vertex is on ``g``, or when the
    move would make ``m`` cross itself."""
    gg = np.vstack([g, g[:1]]) if g_closed else np.asarray(g)
    cg = cumulative(gg)
    # the vertices near g, by GEOS's index of g (a margin above the rounding), then measured along it
    line = shapely.linestrings(gg)
    shapely.prepare(line)
    near = np.flatnonzero(shapely.dwithin(line, shapely.points(m), 2 * eps))
    d, dist = locate(gg, m[near], cg, distance=True)
    on, d = near[dist <= eps], d[dist <= eps]
    if not len(on):
        return None
    h = 1e-6 * float(cg[-1])
    a, b = interpolate(gg, cg, np.concatenate([d - h, d + h])).reshape(2, len(d), 2)
    t = b - a
    n = np.column_stack([-t[:, 1], t[:, 0]]) / np.maximum(np.hypot(*t.T), 1e-300)[:, None]
    side = _sider(g, g_closed, _span(m, g)) if side is None else side
    new = m.copy()
    plus, minus = m[on] + delta * n, m[on] - delta * n  # each vertex to one side or the other: the first right
    ok = side(np.vstack([plus, minus])).reshape(2, -1) == right
    new[on[ok[0]]] = plus[ok[0]]
    new[on[~ok[0] & ok[1]]] = minus[~ok[0] & ok[1]]
    if not _simple(new, m_closed) and _simple(m, m_closed):  # moved across its own next stretch: no mend
        return None
    return new


def _simple(c, closed) -> bool:
    return bool(shapely.is_simple(shapely.LineString(np.vstack([c, c[:1]]) if closed else c)))


def _pairs(geoms, levels, eps, among=None):
    """The pairs (i < j) of lines of different ``levels`` that intersect or come within ``eps`` of
    each other (the triangulation, in its own coordinates, takes such a near miss for a crossing):
    all, or those with one of the lines ``among`` (the lines a round changed)
    (:func:`contourdtm.checks.intersecting_lines`)."""
    i, j = intersecting_lines(geoms, distance=eps, near_only=levels, among=among)
    diff = levels[i] != levels[j]
    return i[diff], j[diff]


def _once_more(tries: dict, key, limit: int) -> bool:
    """Whether ``key`` has been tried fewer than ``limit`` times in ``tries``; if so, counts this try."""
    if tries.get(key, 0) >= limit:
        return False
    tries[key] = tries.get(key, 0) + 1
    return True


def untangle(contours: ContourSet, tolerance: float, frame=None) -> ContourSet:
    """Untangle contours of different levels that cross (class ``cross`` of the module).

    Two lines that cross swap sides over a stretch: between two crossings each lies on the side of the
    other that its level forbids (the side where the lesser part of it lies). Of the two, the line whose
    stretches on the wrong side are shorter is mended: each such stretch is replaced by the other
    line's stretch between the same crossings, moved :data:`SEPARATION` of ``tolerance`` to the right
    side (``shapely.offset_curve``); a stretch at an open line's end is cut off. The surface across it
    then stays between the two levels. A third line that the moved stretch meets is mended in the next
    round (:data:`ROUNDS` at most); two lines that cross again after :data:`MOVES` moves, and what is
    left crossing after the rounds, are cut at the crossings (:func:`_cut_crossings`). Lines that come
    within the merge tolerance of each other without crossing are moved apart by the same hair, and so
    are lines that run along each other (a cliff, or neighbours that generalisation merged), each to
    the side where the rest of it lies. A short
    line lying wholly on a long one of another level is dropped, and so is the shorter one's stretch
    where two run along the ``frame`` (map coordinates). Two lines drawn on each other all along,
    neither with a side, are a contradiction, left to refuse.

    Returns
    -------
    ContourSet
        ``contours`` itself when no contours of different levels cross; else a new set, with one
        record per stretch moved in ``log``.
    """
    cs = contours
    among = None
    edge = None  # the frame's outline (map coordinates), within the merge tolerance
    if frame is not None:
        edge = shapely.box(*frame).exterior.buffer(merge_distance(cs))
    nudges: dict = {}  # (feature, feature): how often moved apart by a hair
    moves: dict = {}  # (feature, feature): how often one was moved off the other
    for _ in range(ROUNDS):
        geoms = cs.geometries()
        eps = merge_distance(cs)
        i, j = _pairs(geoms, cs.levels, eps, among)
        if not len(i) and among is None:  # nothing crosses, nor comes near: nothing to cut either
            return cs
        if not len(i):
            break
        o = cs.offsets
        coords = {k: cs.coords[o[k]:o[k + 1]] + cs.origin for k in np.union1d(i, j)}
        changed: dict = {}
        moved_at: dict = {}  # level: the lines of ``changed`` of that level, in their order (kin_of's lookup)
        pieces: dict = {}
        records = []
        delta = SEPARATION * tolerance
        # each line's geometry and side function, made once a round and again when the line moves (a
        # digitized line crosses tens of others); an open line is continued by the map's extent
        lines_now, siders = dict(enumerate(geoms)), {}
        tree = shapely.STRtree(geoms)  # the lines of m's level that a move might bring it onto

        def mark(m, value):
            if m not in changed:
                moved_at.setdefault(cs.levels[m], []).append(m)
            return value

        def kin_of(m, g):
            # where m may come to lie: round itself and g; the lines moved this round, where they are now
            bm, bg = shapely.bounds(lines_now[m]), shapely.bounds(lines_now[g])
            lo, hi = np.minimum(bm, bg)[:2] - 2 * delta, np.maximum(bm, bg)[2:] + 2 * delta
            box = shapely.box(*lo, *hi)  # of both, grown by 2 delta: no overlay
            moved = np.array(moved_at.get(cs.levels[m], ()), np.int64)
            near = np.union1d(tree.query(box), moved[shapely.intersects(box, [lines_now[k] for k in moved])]
                              if len(moved) else moved)
            near = near[(cs.levels[near] == cs.levels[m]) & (near != m)]
            if not len(near):
                return None
            kin = shapely.multilinestrings([lines_now[int(k)] for k in near])
            shapely.prepare(kin)
            return kin
        span = _span(cs.coords)

        def sider(k):
            if k not in siders:
                siders[k] = _sider(coords[k], cs.closed[k], span)
            return siders[k]

        for a, b in zip(i, j):
            a, b = int(a), int(b)
            if a in pieces or b in pieces:  # cut this round: the next one sees its pieces
                continue
            ga, gb = lines_now[a], lines_now[b]
            inter = shapely.intersection(ga, gb)
            pts = shapely.get_coordinates(inter)
            if not len(pts):  # a near miss: where they come closest
                pts = shapely.get_coordinates(shapely.shortest_line(ga, gb))
            la, lb, run = shapely.length(ga), shapely.length(gb), float(shapely.length(inter))
            whole = (1 - 1e-9) * min(la, lb) <= run <= LOCAL * max(la, lb)
            on_frame = edge is not None and run > LOCAL * min(la, lb) and \
                shapely.length(shapely.intersection(inter, edge)) >= (1 - 1e-6) * run
            if whole or on_frame:
                # a short line lying wholly on a long one of another level is dropped (it says nothing
                # the long one does not), and along the frame, which closes the faces there anyway, the
                # shorter one's stretch goes. Elsewhere two lines that run along each other (a cliff,
                # or generalisation that merged neighbours) are moved apart below, to the side that the
                # rest of each line is on, like any other touch.
                m, g = (a, b) if la <= lb else (b, a)
                rest = shapely.get_parts(shapely.difference(ga if m == a else gb, inter.buffer(delta)))
                pieces[m] = [shapely.get_coordinates(p) for p in rest
                             if shapely.get_type_id(p) in (1, 2) and shapely.length(p) > 0]
                changed[m] = mark(m, None)
                where = " on the frame" if on_frame else ""
                records.append(Repair("cross", int(cs.fids[m]), int(cs.fids[g]), *pts[0], float(cs.levels[m]),
                                      f"contours of levels {cs.levels[m]:g} and {cs.levels[g]:g} ran along each "
                                      f"other{where} for {run:.3g}: that stretch of feature "
                                      f"{cs.fids[m]} dropped", run))
                continue
            plans, sides, clear = [], {}, []
            for m, g in ((a, b), (b, a)):
                exc, right, L = _excursions(coords[m], cs.closed[m], sider(g), pts)
                sides[m] = right
                if right == 0:  # drawn on the other all along: no side to move it to
                    continue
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
                    if not _once_more(nudges, (int(cs.fids[m]), int(cs.fids[g])), NUDGES):
                        continue  # it came back each time: left to the cuts
                    new = _nudged(coords[m], cs.closed[m], coords[g], cs.closed[g], sides[m], delta, eps, sider(g))
                    if new is not None:
                        changed[m] = coords[m] = mark(m, new)
                        lines_now[m] = shapely.linestrings(np.vstack([new, new[:1]]) if cs.closed[m] else new)
                        siders.pop(m, None)
                        how = f"ran along each other for {run:.3g}" if run > 0 else "touched"
                        records.append(Repair("cross", int(cs.fids[m]), int(cs.fids[g]), *pts[0],
                                              float(cs.levels[m]), f"contours of levels {cs.levels[m]:g} and "
                                              f"{cs.levels[g]:g} {how}: moved apart by {delta:.3g}", delta))
                continue
            if not _once_more(moves, tuple(sorted((int(cs.fids[a]), int(cs.fids[b])))), MOVES):
                continue  # crossing again after its moves: left to the cuts
            # of the two lines, the one with less on the wrong side is moved, its stretches that would clash
            # cut out; the other's whole move rather, if it changes at most WHOLE_MOVE times as much line
            tried = []
            for cost, m, g, exc, right, L in sorted(plans, key=lambda plan: plan[:2]):
                new, change, n_cut = _moved(coords[m], cs.closed[m], coords[g], cs.closed[g], lines_now[g],
                                            kin_of(m, g), eps, exc, right, L, delta, sider(g))
                if new is not None:
                    tried.append(((new, change, n_cut), (cost, m, g, exc, right, L)))
                    if not n_cut:
                        break
            chosen = tried[0] if tried else None
            if len(tried) == 2 and tried[1][1][0] <= WHOLE_MOVE * tried[0][1][0]:
                chosen = tried[1]
            if chosen is not None:
                (new, change, n_cut), (cost, m, g, exc, right, L) = chosen
                ring = np.vstack([coords[m], coords[m][:1]]) if cs.closed[m] else coords[m]
                p = _at(ring, exc[0][0])
                if n_cut:
                    pieces[m] = new
                    changed[m] = mark(m, None)
                    cuts = f"; {n_cut} of its {len(exc)} stretches, which would meet a line if moved, cut out " \
                           f"instead (open gaps)"
                else:
                    changed[m] = coords[m] = mark(m, new[0])
                    lines_now[m] = shapely.linestrings(np.vstack([new[0], new[0][:1]]) if cs.closed[m] else new[0])
                    siders.pop(m, None)
                    cuts = ""
                records.append(Repair("cross", int(cs.fids[m]), int(cs.fids[g]), *p, float(cs.levels[m]),
                                      f"contours of levels {cs.levels[m]:g} and {cs.levels[g]:g} crossed over "
                                      f"{cost:.3g} of line: that stretch moved to the side of feature "
                                      f"{cs.fids[g]} its level demands, by {change:.3g} at most{cuts}", change))
            else:  # no move that is simple and clear of the other line: cut the stretches out
                cost, m, g, exc, right, L = min(plans, key=lambda plan: plan[:2])
                pieces[m] = _cut_out(coords[m], cs.closed[m], exc, L, delta)
                changed[m] = mark(m, None)
                ring = np.vstack([coords[m], coords[m][:1]]) if cs.closed[m] else coords[m]
                p = _at(ring, exc[0][0])
                records.append(Repair("cross", int(cs.fids[m]), int(cs.fids[g]), *p, float(cs.levels[m]),
                                      f"contours of levels {cs.levels[m]:g} and {cs.levels[g]:g} crossed over "
                                      f"{cost:.3g} of line: that stretch cut out of feature {cs.fids[m]}, an open "
                                      f"gap of {cost + 2 * delta:.3g} in it", cost))
        if not changed:
            break
        say(records)
        replaced = {k: [shapely.linestrings(p) for p in pieces[k]] if k in pieces else
                      [shapely.linestrings(np.vstack([c, c[:1]]) if cs.closed[k] else c)] for k, c in changed.items()}
        cs = rebuilt_pieces(cs, replaced, records)
        among = np.arange(cs.n_lines - sum(map(len, replaced.values())), cs.n_lines)  # the next round: these only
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
    eps = merge_distance(cs)
    o = cs.offsets
    coords: dict = {}
    records = []
    tree = shapely.STRtree(geoms)
    for p in pts:
        near = np.sort(tree.query(shapely.Point(p), predicate="dwithin", distance=max(eps, delta)))
        for x in range(len(near)):
            for y in range(x + 1, len(near)):
                a, b = geoms[near[x]], geoms[near[y]]
                if cs.levels[near[x]] != cs.levels[near[y]] and \
                        shapely.length(shapely.intersection(a, b)) >= (1 - 1e-9) * min(shapely.length(a),
                                                                                       shapely.length(b)):
                    continue  # one drawn on the other all along (untangle): a contradiction, left to refuse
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
    say(records)
    new_g = [shapely.linestrings(np.vstack([c, c[:1]]) if cs.closed[k] else c) for k, c in coords.items()]
    return rebuilt(cs, list(coords), new_g, cs.levels[list(coords)], cs.fids[list(coords)], records)


def cut_apart(contours: ContourSet, points, tolerance: float) -> ContourSet:
    """The last resort for lines that still cross or touch at ``points`` (map coordinates, as the
    checks report them) when neither moving (:func:`untangle`, :func:`move_apart`,
    :func:`contourdtm.contours.separate_touches`) nor cutting the shorter line
    (:func:`_cut_crossings`) parted them: the issue's "cutting the crossing stretch out of both
    lines". Where two lines run along each other, the shorter one's shared stretch is cut out (the
    other keeps it); where lines of different levels meet at a point, each is cut where it comes
    within :data:`CUT` of ``tolerance`` of the other around the point (at a small angle, that is a
    long stretch), and where two of one level meet, the shorter is (class ``cross``, or ``touch``
    for one level). A feature that lies wholly on another of another level (a contour
    drawn twice with two levels: no stretch of it says which it is) is left as it is, to refuse.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing was cut; else a new set with one record per line cut.
    """
    cs = contours
    pts = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)
    if not len(pts) or not cs.n_lines:
        return cs
    geoms = cs.geometries()
    eps = max(merge_distance(cs), SEPARATION * tolerance)
    r = CUT * tolerance
    length = shapely.length(geoms)
    feature_length = {f: float(length[cs.fids == f].sum()) for f in np.unique(cs.fids)}
    tree = shapely.STRtree(geoms)
    holes: dict = {}
    records = []
    for p in pts:
        near = np.sort(tree.query(shapely.Point(p), predicate="dwithin", distance=eps))
        for x in range(len(near)):
            for y in range(x + 1, len(near)):
                a, b = int(near[x]), int(near[y])
                same = cs.levels[a] == cs.levels[b]
                m, g = (a, b) if (length[a], a) <= (length[b], b) else (b, a)
                inter = shapely.intersection(geoms[a], geoms[b])
                run = float(shapely.length(inter))
                if run > 0:  # along each other: the shorter line's stretch goes
                    if not same and run >= (1 - 1e-9) * feature_length[cs.fids[m]]:
                        continue  # the whole feature on the other: a contradiction, left to refuse
                    cuts = [(m, g, inter.buffer(eps), f"ran along each other for {run:.3g}: that stretch "
                             f"cut out of feature {cs.fids[m]}", run)]
                else:  # the stretch of each within CUT of the other, around the point (two lines at a
                    # small angle come near over a long stretch: a gap at the point only moves the crossing)
                    cuts = []
                    for k, o in ((m, g),) if same else ((m, g), (g, m)):
                        zone = shapely.get_parts(shapely.intersection(geoms[k], shapely.buffer(geoms[o], r)))
                        zone = zone[shapely.dwithin(zone, shapely.Point(p), eps)]
                        hole = shapely.union_all(np.r_[shapely.buffer(zone, eps), shapely.Point(p).buffer(r)])
                        cut = float(shapely.length(shapely.intersection(geoms[k], hole)))
                        cuts.append((k, o, hole, f"still met: feature {cs.fids[k]} cut there over {cut:.3g}, "
                                     f"where it is within {r:.3g} of the other", cut))
                for k, o, hole, how, change in cuts:
                    holes[k] = shapely.union(holes[k], hole) if k in holes else hole
                    records.append(Repair("touch" if same else "cross", int(cs.fids[k]), int(cs.fids[o]), *p,
                                          float(cs.levels[k]), f"contours of levels {cs.levels[k]:g} and "
                                          f"{cs.levels[o]:g} {how}", change))
    if not holes:
        return cs
    say(records)
    return rebuilt_pieces(cs, {k: [q for q in shapely.get_parts(shapely.difference(geoms[k], hole))
                                   if shapely.get_type_id(q) in (1, 2) and shapely.length(q) > r]
                               for k, hole in holes.items()}, records)


def _has_side(cs, a, b, pts, tolerance) -> bool:
    """Whether one of the lines ``a`` and ``b``, crossing at ``pts``, has a side of the other: no
    stretch on the wrong side of it (they touch), or local ones (:data:`LOCAL`)."""
    o = cs.offsets
    for m, g in ((a, b), (b, a)):
        cm, cg = (cs.coords[o[k]:o[k + 1]] + cs.origin for k in (m, g))
        exc, right, L = _excursions(cm, cs.closed[m], _sider(cg, cs.closed[g], _span(cm, cg)), pts)
        cost = sum(t - s for s, t in exc)
        if right == 0:
            continue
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
                cut[k] = [p for p in rest if shapely.get_type_id(p) in (1, 2) and shapely.length(p) > 2 * r * tolerance]
                records.append(Repair("cross", int(cs.fids[k]), int(cs.fids[other]), *pts[0],
                                      float(cs.levels[k]), f"contours of levels {cs.levels[k]:g} and "
                                      f"{cs.levels[other]:g} crossed at {len(pts)} point{'s' if len(pts) > 1 else ''}: feature {cs.fids[k]} "
                                      f"cut there (gaps of {2 * r * tolerance:.3g})", r * tolerance))
        if not cut:
            return cs
        say(records)
        cs = rebuilt_pieces(cs, cut, records)
    return cs
