"""Spot heights: points of known elevation among the contours.

Section "Tops and Depressions": inside a top contour the axis elevations come
from "spot heights" where the map has them, and are extrapolated from the
slopes of the neighbouring bands where it has none. Here every spot height
kept is a vertex of the triangulation of its face (a free point, like a contour
of one point: see :func:`contourdtm.faces.decompose`). The Medial Axis then
runs between it and the contours around it, the Main-line rule gives the axis
there the mean of the contour's level and the spot height's value (weighted by
the distances, as for two contours), and the triangles around the spot height
fan out to it: the surface passes through it exactly, and the axis and the
triangles change only in the spot height's own neighbourhood (its Voronoi cell).

A spot height must agree with its face (:func:`contradictions`): between the
levels of a face bounded by two levels; in a top (a face bounded by one level
``L`` whose neighbours say the terrain is above ``L``) in ``(L, L + interval]``,
in a depression in ``[L - interval, L)``, and within one interval of ``L`` in a
one-level face the neighbours say nothing of. One that does not is reported
and skipped (or stops the run: ``strict``).
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely
from numpy.typing import ArrayLike

from .contours import ContourSet
from .errors import InputError
from .faces import SPOT
from .heights import one_level_sign

if TYPE_CHECKING:
    from .faces import Faces

__all__ = ["SpotHeights", "from_points", "prepare", "contradictions"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SpotHeights:
    """Spot heights in map coordinates.

    Attributes
    ----------
    xy : ndarray (n, 2)
    z : ndarray (n,)
    fids : ndarray (n,)
        Feature id of each point in its source layer.
    crs : object
    """

    xy: np.ndarray
    z: np.ndarray
    fids: np.ndarray
    crs: object = None

    def __len__(self) -> int:
        return len(self.z)

    def take(self, idx) -> "SpotHeights":
        return SpotHeights(self.xy[idx], self.z[idx], self.fids[idx], self.crs)


def from_points(points: Any, values: ArrayLike | None = None, fids: ArrayLike | None = None,
                crs: Any = None) -> SpotHeights:
    """Spot heights from shapely Points (2D, or 3D with the value as Z) or an
    (n, 2) array, with their values.

    MultiPoints give one spot height per part, each with the feature's id.

    Raises
    ------
    InputError
        A missing or empty geometry, or a missing or NaN value (with the
        feature id and where).
    """
    if isinstance(points, np.ndarray) and points.dtype != object:
        xy = np.asarray(points, dtype=np.float64).reshape(len(points), -1)
        geoms = shapely.points(xy[:, :2]) if len(xy) else np.array([], dtype=object)
        if values is None and xy.shape[1] >= 3:
            values = xy[:, 2]
    else:
        geoms = np.asarray(list(points), dtype=object)
    n = len(geoms)
    fids = np.arange(n) if fids is None else np.asarray(fids)
    for i in np.flatnonzero(shapely.is_missing(geoms) | shapely.is_empty(geoms)):
        raise InputError("a spot height has no geometry", fid=int(fids[i]))
    parts, src = shapely.get_parts(geoms, return_index=True)
    coords = shapely.get_coordinates(parts, include_z=values is None)
    if values is None:
        if not shapely.has_z(parts).all():
            raise InputError("spot heights have no value: no elevation field and the points are 2D")
        z = coords[:, 2]
    else:
        z = np.asarray(values, dtype=np.float64)[src]
    for i in np.flatnonzero(~np.isfinite(z)):
        raise InputError("a spot height has no value", fid=int(fids[src[i]]), xy=coords[i, :2])
    return SpotHeights(np.ascontiguousarray(coords[:, :2]), z.astype(np.float64), fids[src], crs)


def prepare(spots: SpotHeights, contours: ContourSet, frame: Sequence[float],
            min_dist: float) -> tuple[np.ndarray, list[tuple[int, str]]]:
    """The spot heights that can be triangulation vertices, and why the others
    cannot.

    Skipped (and returned with the reason): spot heights outside the map
    frame; a second spot height at the place of an earlier one (closer than
    ``min_dist``); spot heights closer than ``min_dist`` to a contour (there
    the contour gives the height; the message says whether the values agree).

    Parameters
    ----------
    spots : SpotHeights
    contours : ContourSet
        The contours, clipped to ``frame``.
    frame : (xmin, ymin, xmax, ymax)
        The map frame, map coordinates.
    min_dist : float
        The closest a spot height may be to a contour or another spot height
        (the pipeline uses the smallest segment split, one eighth of the
        spacing).

    Returns
    -------
    (ndarray of int, list of (int, str))
        Indices of the spot heights kept, in input order; and (index, reason)
        of each one skipped.
    """
    from scipy.spatial import cKDTree

    x0, y0, x1, y1 = frame
    x, y = spots.xy[:, 0], spots.xy[:, 1]
    skipped = [(int(i), "outside the map frame")
               for i in np.flatnonzero((x < x0) | (x > x1) | (y < y0) | (y > y1))]
    ok = np.ones(len(spots), bool)
    ok[[i for i, _ in skipped]] = False
    idx = np.flatnonzero(ok)
    if len(idx) > 1:
        for a, b in sorted(cKDTree(spots.xy[idx]).query_pairs(min_dist)):
            i, j = idx[a], idx[b]
            if ok[i] and ok[j]:
                ok[j] = False
                skipped.append((int(j), f"at the place of spot height {spots.fids[i]} "
                                        f"({spots.z[i]:g}{' too' if spots.z[i] == spots.z[j] else ''})"))
    idx = np.flatnonzero(ok)
    if len(idx) and contours.n_lines:
        geoms = contours.geometries()
        pts = shapely.points(spots.xy[idx])
        hit, line = shapely.STRtree(geoms).query_nearest(pts, max_distance=min_dist, all_matches=False)
        for h, li in zip(hit, line):
            i = idx[h]
            lv = contours.levels[li]
            agree = "its value agrees" if abs(spots.z[i] - lv) <= 1e-9 * max(1.0, abs(lv)) else \
                f"its value {spots.z[i]:g} does not"
            ok[i] = False
            skipped.append((int(i), f"on the contour of level {lv:g} (feature {contours.fids[li]}; {agree})"))
    return np.flatnonzero(ok), sorted(skipped)


def contradictions(faces: Faces, contours: ContourSet, interval: float) -> list[tuple[int, str]]:
    """The spot heights of ``faces`` that contradict the face they lie in.

    The bounds are those of the module docstring; the top-or-depression
    evidence is the neighbours' (:func:`contourdtm.heights.one_level_sign`),
    not the spot heights'. In a one-level face the neighbours say nothing of,
    spot heights on both sides of its level contradict each other (a contour
    at that level would run between them): all but those on the side of the
    first one are reported.

    Returns
    -------
    list of (int, str)
        (rank among the spot heights of ``faces``, reason), in rank order.
    """
    sp = np.flatnonzero(faces.line == SPOT)
    if not len(sp):
        return []
    f = faces.point_face()[sp]
    z = faces.level[sp]
    lo, hi = faces.face_lo[f], faces.face_hi[f]
    one = np.isfinite(lo) & (lo == hi)
    sign = one_level_sign(faces, contours)[f]
    iv = interval if np.isfinite(interval) else np.inf
    out = []
    first_side: dict[int, float] = {}
    for k in range(len(sp)):
        if not np.isfinite(lo[k]):
            continue
        L = lo[k]
        if not one[k]:
            if not lo[k] <= z[k] <= hi[k]:
                out.append((k, f"outside the levels {lo[k]:g} and {hi[k]:g} of the contours around it"))
        elif sign[k] > 0 and not L < z[k] <= L + iv:
            out.append((k, f"not above its top contour {L:g} (and within one interval of it)"))
        elif sign[k] < 0 and not L - iv <= z[k] < L:
            out.append((k, f"not below its depression contour {L:g} (and within one interval of it)"))
        elif sign[k] == 0:
            if not L - iv <= z[k] <= L + iv:
                out.append((k, f"more than one interval from the level {L:g} of the contours around it"))
            elif z[k] != L:
                side = first_side.setdefault(int(f[k]), np.sign(z[k] - L))
                if np.sign(z[k] - L) != side:
                    out.append((k, f"on the other side of level {L:g} from another spot height in a face "
                                   "bounded by that level only (a contour is missing between them)"))
    return out
