"""The faces' data type: the conforming triangulation of contours and frame, split into faces.

Made by :func:`contourdtm.faces.decompose`, read by the stages after it (the
medial axis, the heights, the TIN). A module of its own, which imports no
stage, so that any of them can import it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import numba

__all__ = ["Faces", "FRAME", "SPOT"]

FRAME = -1  #: line label of frame samples
SPOT = -2  #: line label of spot heights


@dataclass(frozen=True)
class Faces:
    """The conforming triangulation of contours and frame, split into faces.

    Attributes
    ----------
    points : ndarray (P, 2)
        All points (local coordinates): the contour sample (in the order of
        :class:`~contourdtm.contours.Samples`), then the frame points (on the
        box that closes the continued contours), then the spot heights, then
        the points added by splitting segments.
    line : ndarray (P,)
        Contour line of each point, or ``FRAME``, or ``SPOT``.
    level : ndarray (P,)
        Level of each contour point, value of each spot height, NaN for frame
        points.
    simplices, neighbors : ndarray (T, 3)
        Delaunay triangles and their neighbours (neighbour k is across the edge
        opposite vertex k), as scipy gives them; the triangles in Z-order of
        their centroids on the map (:func:`contourdtm._sorting.spatial_order`).
    constrained : ndarray (T, 3) of bool
        Whether edge k of a triangle is a contour or frame segment.
    face : ndarray (T,)
        Face of each triangle; -1 for triangles outside the frame.
    face_lo, face_hi : ndarray (F,)
        Lowest and highest level of the contours that bound each face (NaN for
        a face bounded by the frame only); spot heights do not count.
    face_frame : ndarray (F,) of bool
        Whether the face touches the map frame.
    frame : tuple
        (xmin, ymin, xmax, ymax) of the frame, local coordinates.
    n_split : int
        How many segments were split to make the triangulation conforming.
    seg : ndarray (K, 2)
        The contour segments after splitting (point index pairs).
    """

    points: np.ndarray
    line: np.ndarray
    level: np.ndarray
    simplices: np.ndarray
    neighbors: np.ndarray
    constrained: np.ndarray
    face: np.ndarray
    face_lo: np.ndarray
    face_hi: np.ndarray
    face_frame: np.ndarray
    frame: tuple
    n_split: int
    seg: np.ndarray

    @property
    def n_faces(self) -> int:
        return len(self.face_lo)

    def point_face(self) -> np.ndarray:
        """A face of every point (-1: none). A contour point lies between two
        faces and gets one of them; a spot height lies in exactly one."""
        inside = self.face >= 0
        out = np.full(len(self.points), -1, dtype=np.int64)
        out[self.simplices[inside].ravel()] = np.repeat(self.face[inside], 3)
        return out

    def line_faces(self, n_lines: int) -> np.ndarray:
        """(n_lines, 2) faces on either side of each contour line (-1: none).

        A line inside one face only (a dangling line) has that face twice.
        """
        return _line_faces(self.simplices, self.constrained, self.face, self.line, n_lines)


@numba.njit(cache=True)
def _line_faces(simplices, constrained, face, line, n_lines):
    """:meth:`Faces.line_faces`: per line, the least and the greatest face of the triangles with a
    constrained side on it (side k: from corner k + 1, whose line it takes)."""
    out = np.full((n_lines, 2), -1, np.int64)
    for t in range(len(simplices)):
        f = face[t]
        if f < 0:
            continue
        for k in range(3):
            if constrained[t, k]:
                ln = line[simplices[t, (k + 1) % 3]]
                if ln >= 0:
                    if out[ln, 0] < 0 or f < out[ln, 0]:
                        out[ln, 0] = f
                    if f > out[ln, 1]:
                        out[ln, 1] = f
    return out
