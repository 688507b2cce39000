"""Lines of one level that cross or touch themselves or each other, overlap, or meet end to end
(classes ``self``, ``touch``, ``overlap`` and ``join``): noded and traced again."""
from __future__ import annotations

import numpy as np
import shapely

from ..checks import intersecting_lines
from ..contours import ContourSet, Repair
from .common import CLASSES, PULL_BACK, extent, log, merge_distance, rebuilt, say

__all__ = ["rebuild_levels"]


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
        ``contours`` itself when nothing was wrong, or the rebuild changes nothing (lines of one level
        that touch where they are paired: a saddle's two lines); else a new set, the lines rebuilt
        after the others, each keeping the smallest feature id of the lines it is made of, with the
        records in ``log``.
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
    eps = merge_distance(cs)
    new_g, new_l, new_f, records = [], [], [], []
    kept = []  # the levels whose lines come out as they went in (touching where they are paired)
    for lv in np.unique(cs.levels[bad]):
        sel = bad[cs.levels[bad] == lv]
        made = len(new_g)  # this level's lines start here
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
            if not ring or len(src) != 1 or extent(c) >= tolerance:
                continue
            (ln,) = src
            length = float(np.hypot(*np.diff(c, axis=0).T).sum())
            others = [q for q, pc in enumerate(pieces) if q != k and pc is not None and ln in pc[2]]
            if length >= shapely.length(geoms[ln]) * (1 - 1e-9) or not others:
                continue
            records.append(Repair("self", int(cs.fids[ln]), None, *c[0], float(lv),
                                  f"a loop of {extent(c):.3g} across, smaller than the repair tolerance "
                                  f"{tolerance:g}, that the contour made of itself was dropped", extent(c)))
            pieces[k] = None
        for piece in pieces:
            if piece is None:
                continue
            c, ring, src = piece
            new_g.append(shapely.linestrings(np.vstack([c, c[:1]]) if ring and (c[0] != c[-1]).any() else c))
            new_l.append(lv)
            new_f.append(min(int(cs.fids[s]) for s in src))
        if sorted(map(_key, new_g[made:])) == sorted(map(_key, geoms[sel])) and \
                sorted(new_f[made:]) == sorted(int(f) for f in cs.fids[sel]):
            # nothing changed (lines that touch at a vertex where they are paired): no repair, and the
            # rebuild is idempotent (the pipeline runs it again after untangling)
            kept.append(lv)
            del new_g[made:], new_l[made:], new_f[made:]
            records = [r for r in records if r.level != lv]
    for k in np.flatnonzero(~simple):
        g = geoms[k]
        parts = shapely.get_parts(_node([g], eps))
        pts = shapely.get_coordinates(np.concatenate([shapely.get_point(parts, 0), shapely.get_point(parts, -1)]))
        u, cnt = np.unique(pts, axis=0, return_counts=True)
        for p in u[cnt > 2]:
            records.append(Repair("self", int(cs.fids[k]), None, *p, float(cs.levels[k]),
                                  f"the contour of level {cs.levels[k]:g} touched or crossed itself: split there "
                                  "into simple lines or rings", 0.0))
    bad = bad[~np.isin(cs.levels[bad], kept)]
    if not len(bad):
        return cs
    changed = ~np.isin(cs.levels[i], kept)
    records = _pair_records(cs, geoms, i[changed], j[changed]) + records
    records.sort(key=lambda r: (CLASSES.index(r.kind), r.fid, r.x, r.y))
    say(records)
    return rebuilt(cs, bad, new_g, new_l, new_f, records)


def _key(line) -> bytes:
    """A line's vertices in a form that does not depend on where a ring starts or which way a line
    runs: the same key, the same line."""
    c = shapely.get_coordinates(line)
    if len(c) > 3 and (c[0] == c[-1]).all():  # a ring: from its least vertex, the lesser way round
        c = c[:-1]
        k = np.lexsort((c[:, 1], c[:, 0]))[0]
        c = np.roll(c, -k, axis=0)
        back = np.roll(c[::-1], 1, axis=0)
        c = min(c, back, key=lambda v: v.tobytes())
    else:
        c = min(c, c[::-1], key=lambda v: v.tobytes())
    return c.tobytes()
