"""Thinning of dense lines (issue 31, point 3): not a repair, a cost; and the rings no wider than its
tolerance, kept as vertices at their level (class ``ring``)."""
from __future__ import annotations

import numpy as np
import shapely

from ..checks import intersecting_lines
from .._jit import numba
from ..contours import KEPT_AS_VERTEX, ContourSet, Repair, from_lines
from .common import log, merge_distance, rebuilt
from .polyline import locate

__all__ = ["thin"]

#: The side of the lattice, in tolerances, whose lines anchor the thinning (:func:`thin`): 10 cells at
#: build's default tolerance, a hundredth of the cell.
LATTICE = 1000


def thin(contours: ContourSet, tolerance: float) -> ContourSet:
    """Thin the vertices along each line within ``tolerance`` (issue 31, point 3: dense input costs
    what its information costs).

    Douglas–Peucker (``shapely.simplify`` without topology preservation: each vertex dropped lies
    within ``tolerance`` of the segment that replaces it), line by line, piece by piece between the
    vertices where a line enters a new square of a lattice of :data:`LATTICE` tolerances in map
    coordinates, which stay. Douglas–Peucker starts from a line's ends, so that a line cut shorter (a
    sheet cut from the map) kept other vertices all along: benchmarks/fidelity.py's franke, clipped,
    differed from the whole map by up to 5.9 % of the interval 9.7 band widths inside the sheet (0.0
    at that cell without the thinning), where the smooth surface curved other triangles. The
    lattice's squares are the same for any extent. Where a line meets another, or
    comes within the merge tolerance of it (where the triangulation sees them meet), its vertices there
    stay and the pieces between them are thinned; a line that the thinning makes meet another more, or
    come nearer it, or cross itself where it did not before, keeps all its vertices. A ring that would
    lose its area keeps its vertices too. The thinning is not a repair (nothing was wrong): counted in
    ``repairs["vertices thinned"]``, not logged per vertex.

    A ring no wider than ``tolerance`` (its box's diagonal) says no more than a vertex at its level,
    and is kept as one (class ``ring``, as :func:`contourdtm.contours.from_lines` keeps the rings too
    small to triangulate: the pipeline makes it a spot height). Else whether such a ring stayed a
    ring would depend on the map's extent: from_lines merges vertices within the merge tolerance, a
    fraction of the map's diagonal, so a ring of a few millimetres (gdal_contour's, around a cell at
    the level) became a vertex in a whole map and stayed a ring of three vertices in a sheet cut
    from it (benchmarks/fidelity.py's hills: the top's summit 1 m apart, 5.4 % of the interval, 5
    band widths inside the sheet's frame).

    Returns
    -------
    ContourSet
        ``contours`` itself when no vertex goes; else a new set with the same lines, in the same order.
    """
    cs = contours
    if not tolerance > 0 or cs.n_lines == 0:
        return cs
    cs = _tiny_rings(cs, tolerance)
    geoms = cs.geometries()
    thinned = _simplified(geoms, tolerance)
    nv0 = shapely.get_num_coordinates(geoms)
    nv1 = shapely.get_num_coordinates(thinned)
    ok = ~shapely.is_empty(thinned) & (nv1 >= np.where(cs.closed, 4, 2))
    thinned = np.where(ok, thinned, geoms)
    if not (shapely.get_num_coordinates(thinned) < nv0).any():
        return cs
    # only the lines thinned can come to meet another, or cross themselves: the searches are theirs
    # (at 10^6 vertices, a fifth of the lines)
    cand = np.flatnonzero(shapely.get_num_coordinates(thinned) < nv0)
    was_simple = np.ones(len(geoms), bool)
    was_simple[cand] = shapely.is_simple(geoms[cand])
    eps = merge_distance(cs)  # nearer than this, the triangulation sees lines meet
    # lines that meet or nearly meet (a saddle's two lines, micrometres apart) keep the vertices where
    # they do: thinning must not straighten a line under the other's vertex
    ni, nj = intersecting_lines(geoms, distance=eps, among=cand)
    before = set(zip(ni.tolist(), nj.tolist()))
    pins: dict = {}
    for a, b in before:
        for m, g in ((a, b), (b, a)):
            if shapely.get_num_coordinates(thinned[m]) < nv0[m]:
                _, dist = locate(shapely.get_coordinates(geoms[g]), shapely.get_coordinates(geoms[m]), distance=True)
                pins.setdefault(m, set()).update(np.flatnonzero(dist <= eps).tolist())
    for m, at in pins.items():
        t = _pinned(geoms[m], sorted(at), tolerance)
        thinned[m] = t if shapely.get_num_coordinates(t) >= (4 if cs.closed[m] else 2) else geoms[m]
    for _ in range(4):
        # a line that comes to meet another (or nearer than eps), or meets it more, only by the thinning
        # keeps all its vertices
        moved = np.flatnonzero(shapely.get_num_coordinates(thinned) < nv0)
        i, j = intersecting_lines(thinned, distance=eps, among=moved)
        new_pair = np.array([(a, b) not in before or (a in pins or b in pins) and _nearer(geoms, thinned, a, b, eps)
                             for a, b in zip(i.tolist(), j.tolist())], dtype=bool)
        new = list(i[new_pair]) + list(j[new_pair]) + \
            list(moved[was_simple[moved] & ~shapely.is_simple(thinned[moved])])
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


def _tiny_rings(cs: ContourSet, tolerance: float) -> ContourSet:
    """``cs`` without its rings no wider than ``tolerance``, each recorded as kept as a vertex at its
    level (at its first vertex) (:func:`thin`)."""
    o = cs.offsets
    lo = np.minimum.reduceat(cs.coords, o[:-1], axis=0) if cs.n_vertices else np.zeros((0, 2))
    hi = np.maximum.reduceat(cs.coords, o[:-1], axis=0) if cs.n_vertices else np.zeros((0, 2))
    tiny = cs.closed & (np.hypot(*(hi - lo).T) <= tolerance)
    if not tiny.any():
        return cs
    records = tuple(Repair("ring", int(cs.fids[k]), None, *(cs.coords[o[k]] + cs.origin), float(cs.levels[k]),
                           f"a ring of level {cs.levels[k]:g} no wider than {tolerance:g}: {KEPT_AS_VERTEX}")
                    for k in np.flatnonzero(tiny))
    log.warning("contours: %d rings no wider than %g kept as a vertex at their level (features %s%s; e.g. at "
                "(%.3f, %.3f))", len(records), tolerance, ", ".join(str(r.fid) for r in records[:10]),
                ", ..." if len(records) > 10 else "", records[0].x, records[0].y)
    out = rebuilt(cs, np.flatnonzero(tiny), [], [], [], records)
    key = "rings kept as a thin ring or a vertex at their level"
    out.repairs[key] = out.repairs.get(key, 0) + len(records)  # rebuilt's dict: the set's own
    return out


def _lattice_starts(xy, index, tolerance):
    """Whether each vertex ``xy`` (of the lines ``index``) begins a piece of :func:`thin`: the first
    of its line, or the first in a new square of the lattice."""
    sq = np.floor(xy / (LATTICE * tolerance))
    return np.r_[True, (sq[1:] != sq[:-1]).any(axis=1) | (index[1:] != index[:-1])]


def _simplified(geoms, tolerance, pins=None):
    """Douglas–Peucker within ``tolerance`` of each line of ``geoms``, piece by piece between the
    vertices of :func:`_lattice_starts` and the vertices ``pins`` (a mask of their coordinates, if
    given), each piece ending where the next begins (:func:`_douglas_peucker`: GEOS's, on all the
    pieces in one pass rather than a geometry per piece)."""
    xy, li = shapely.get_coordinates(geoms, return_index=True)
    if not len(xy):
        return geoms
    begins = _lattice_starts(xy, li, tolerance)
    start = np.flatnonzero(begins if pins is None else begins | pins)
    last = np.r_[start[1:] - 1, len(xy) - 1]  # the piece's last vertex of its own square
    end = np.where(np.r_[li[start[1:]] == li[start[1:] - 1], False], last + 1, last)  # ends where the next begins
    keep = np.ones(len(xy), np.bool_)
    _douglas_peucker(np.ascontiguousarray(xy, dtype=np.float64), start, end, float(tolerance), keep)
    return shapely.linestrings(xy[keep], indices=li[keep])


@numba.njit(cache=True, nogil=True)
def _douglas_peucker(xy, start, end, tol, keep):  # pragma: no cover - compiled
    """Clear ``keep`` at the vertices that Douglas–Peucker within ``tol`` drops from each piece
    ``start[p]..end[p]`` of ``xy``, as GEOS's DouglasPeuckerLineSimplifier does: a vertex farthest
    from the section's chord (the distance to the segment) splits it unless within ``tol``."""
    stack = np.empty((max(len(xy), 1), 2), np.int64)
    for p in range(len(start)):
        top = 0
        stack[0, 0], stack[0, 1] = start[p], end[p]
        top = 1
        while top:
            top -= 1
            i, j = stack[top, 0], stack[top, 1]
            if j - i < 2:
                continue
            ax, ay, bx, by = xy[i, 0], xy[i, 1], xy[j, 0], xy[j, 1]
            dx, dy = bx - ax, by - ay
            len2 = dx * dx + dy * dy
            dmax, kmax = -1.0, i
            for k in range(i + 1, j):
                px, py = xy[k, 0], xy[k, 1]
                if len2 == 0.0:
                    d = np.hypot(px - ax, py - ay)
                else:
                    r = ((px - ax) * dx + (py - ay) * dy) / len2
                    if r <= 0.0:
                        d = np.hypot(px - ax, py - ay)
                    elif r >= 1.0:
                        d = np.hypot(px - bx, py - by)
                    else:
                        d = abs(((ay - py) * dx - (ax - px) * dy) / len2) * np.sqrt(len2)
                if d > dmax:
                    dmax, kmax = d, k
            if dmax <= tol:
                for k in range(i + 1, j):
                    keep[k] = False
            else:
                stack[top, 0], stack[top, 1] = i, kmax
                stack[top + 1, 0], stack[top + 1, 1] = kmax, j
                top += 2


def _pinned(line, at, tolerance):
    """``line`` thinned as :func:`_simplified` thins it, its vertices ``at`` staying too."""
    pins = np.zeros(shapely.get_num_coordinates(line), np.bool_)
    pins[list(at)] = True
    return _simplified(np.array([line]), tolerance, pins)[0]


def _nearer(geoms, thinned, a, b, eps) -> bool:
    """Whether the thinned lines ``a`` and ``b`` meet more than they did (a longer or a new shared
    stretch, more points in common) or came nearer, within ``eps``."""
    i0, i1 = shapely.intersection(geoms[a], geoms[b]), shapely.intersection(thinned[a], thinned[b])
    if shapely.length(i1) > shapely.length(i0) or \
            shapely.get_num_coordinates(i1) > shapely.get_num_coordinates(i0):
        return True
    return bool(shapely.distance(thinned[a], thinned[b]) < shapely.distance(geoms[a], geoms[b]) - 1e-3 * eps)

