"""Thinning of dense lines (issue 31, point 3): not a repair, a cost."""
from __future__ import annotations

import numpy as np
import shapely

from ..checks import intersecting_lines
from ..contours import ContourSet, from_lines
from .common import log, merge_distance
from .polyline import locate

__all__ = ["thin"]


def thin(contours: ContourSet, tolerance: float) -> ContourSet:
    """Thin the vertices along each line within ``tolerance`` (issue 31, point 3: dense input costs
    what its information costs).

    Douglas–Peucker (``shapely.simplify`` without topology preservation: each vertex dropped lies
    within ``tolerance`` of the segment that replaces it), line by line. Where a line meets another, or
    comes within the merge tolerance of it (where the triangulation sees them meet), its vertices there
    stay and the pieces between them are thinned; a line that the thinning makes meet another more, or
    come nearer it, or cross itself where it did not before, keeps all its vertices. A ring that would
    lose its area keeps its vertices too. Not a repair (nothing was wrong): counted in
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


def _pinned(line, at, tolerance):
    """``line`` thinned (Douglas-Peucker within ``tolerance``) piece by piece between its vertices
    ``at``, which stay."""
    c = shapely.get_coordinates(line)
    cuts = sorted({0, len(c) - 1, *at})
    parts = [shapely.get_coordinates(shapely.simplify(shapely.LineString(c[p:q + 1]), tolerance,
                                                      preserve_topology=False)) for p, q in zip(cuts[:-1], cuts[1:])]
    return shapely.LineString(np.vstack([parts[0]] + [q[1:] for q in parts[1:]]))


def _nearer(geoms, thinned, a, b, eps) -> bool:
    """Whether the thinned lines ``a`` and ``b`` meet more than they did (a longer or a new shared
    stretch, more points in common) or came nearer, within ``eps``."""
    i0, i1 = shapely.intersection(geoms[a], geoms[b]), shapely.intersection(thinned[a], thinned[b])
    if shapely.length(i1) > shapely.length(i0) or \
            shapely.get_num_coordinates(i1) > shapely.get_num_coordinates(i0):
        return True
    return bool(shapely.distance(thinned[a], thinned[b]) < shapely.distance(geoms[a], geoms[b]) - 1e-3 * eps)

