"""What the repairs share: the classes, the tolerances' fractions, the records' reporting and the
rebuilding of a :class:`~contourdtm.contours.ContourSet` with mended lines."""
from __future__ import annotations

import logging

import numpy as np
import shapely

from ..contours import MERGE_TOL, ContourSet, from_lines

__all__ = ["CLASSES", "SEPARATION", "PULL_BACK", "LOCAL", "LOCAL_TOLERANCES", "CUT", "ROUNDS", "classes_of", "say",
           "diagonal", "merge_distance", "rebuilt", "extent", "meeting_points"]

log = logging.getLogger("contourdtm.repair")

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


def say(records):
    for r in records:
        log.warning("repaired %s", r)


def diagonal(cs: ContourSet) -> float:
    x0, y0, x1, y1 = cs.bounds()
    return float(np.hypot(x1 - x0, y1 - y0))


def rebuilt_pieces(cs: ContourSet, pieces: dict, records) -> ContourSet:
    """``cs`` with each line ``k`` of ``pieces`` replaced by the lines ``pieces[k]`` (shapely lines in
    map coordinates; none: the line goes), which keep its level and feature id (:func:`rebuilt`)."""
    keys = list(pieces)
    return rebuilt(cs, keys, [g for k in keys for g in pieces[k]], [cs.levels[k] for k in keys for _ in pieces[k]],
                   [cs.fids[k] for k in keys for _ in pieces[k]], records)


def merge_distance(cs: ContourSet) -> float:
    """:data:`contourdtm.contours.MERGE_TOL` of the map's diagonal (at least of 1), in map units: lines
    nearer each other than this meet for the triangulation, in its own coordinates."""
    return MERGE_TOL * max(1.0, diagonal(cs))


def rebuilt(cs: ContourSet, drop, new_geoms, new_levels, new_fids, records) -> ContourSet:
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



def extent(c) -> float:
    """The diagonal of the bounding box of the points ``c``."""
    return float(np.hypot(*np.ptp(c, axis=0)))


def meeting_points(cs: ContourSet, points) -> np.ndarray:
    """Every point where the lines through ``points`` (map coordinates) meet each other.

    The checks report one point per pair of lines that touch or cross
    (:func:`contourdtm.checks.check_contours`); two near-duplicate lines may meet at many. The
    repairs that take points (:func:`contourdtm.contours.separate_touches`,
    :func:`contourdtm.repair.move_apart`) then mend all of them in one round, not one a round.

    Parameters
    ----------
    cs : ContourSet
    points : array_like (n, 2)
        The points the checks reported; a line through one passes within :func:`merge_distance` of it.

    Returns
    -------
    ndarray (m, 2)
        ``points`` and the other points where those lines meet (vertices of shared stretches
        included), unique.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not len(pts) or not cs.n_lines:
        return pts
    geoms = cs.geometries()
    qi, line = shapely.STRtree(geoms).query(shapely.points(pts), predicate="dwithin",
                                           distance=merge_distance(cs))
    out = [pts]
    for k in np.unique(qi):
        near = np.unique(line[qi == k])
        for x in range(len(near)):
            for y in range(x + 1, len(near)):
                out.append(shapely.get_coordinates(shapely.intersection(geoms[near[x]], geoms[near[y]])))
    return np.unique(np.vstack(out), axis=0)
