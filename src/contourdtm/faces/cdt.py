"""The constrained Delaunay triangulation (pythoncdt, exact predicates), and its refusals.

:func:`triangulate` triangulates points with segments as fixed edges: the
whole map, one half of it, or one face. Where pythoncdt refuses (segments that
cross, points that coincide), :func:`crossing_error` and
:func:`check_duplicates` say where, as an :class:`~contourdtm.errors.InputError`.
"""
from __future__ import annotations

import re

import numpy as np
import pythoncdt

from .._jit import numba
from ..errors import InputError
from .segments import segment_index

__all__ = ["triangulate", "crossing_error", "check_duplicates"]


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
    are segments: CSR ``start``, ``partner``, ``which`` of
    :func:`~contourdtm.faces.segments.segment_index`) crossed from the super triangle, found layer by
    layer (a triangle no layer reaches keeps pythoncdt's 65535); and how many of the ``nseg`` segments
    are edges (-1 if an edge is two segments)."""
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
        The points triangulated and their lines (as :class:`~contourdtm.faces.types.Faces`).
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
        The points to triangulate and their lines (as :class:`~contourdtm.faces.types.Faces`).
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
