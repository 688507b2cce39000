"""Faces: the regions of the map bounded by contours and by the map frame.

The paper triangulates "each of the areas enclosed by one or by two successive
contours" separately (section "The Contour-to-Grid Proposed Solution"), and
closes the contours that reach the map borders "beyond map borders" (its
Fig. 8). Here the contours that end on the frame are first continued beyond it
(:func:`close_beyond_frame`) to a box that closes them. The contour sample,
the continuations and the box are then triangulated together by a constrained
Delaunay triangulation (pythoncdt, exact predicates), whose contour segments
near the map are split until each is a Delaunay edge whose diametral circle
holds no other sample (the Gabriel property): a conforming Delaunay
triangulation (:func:`decompose`). The faces are the connected components of
triangles that do not cross a contour or the box; for each face it keeps the
levels that bound it, the contours on either side of each line, and whether
it reaches the frame.

Two facts make this the right substrate for the medial axis:

* the Delaunay triangles are exactly the paper's "Parallel Pairs" pointers: a
  triangle's circumcentre is a Voronoi vertex, i.e. a point of the
  (approximate) Medial Axis, and its three vertices are the nearest contour
  points of that axis point;
* with the Gabriel property, no circumcentre lies across a contour from its
  triangle (Ruppert's lemma), so every axis point stays in its own face.

Faces are independent (the paper's divide and conquer): the whole map is
triangulated once to find the faces (a large one in two halves, divided by a
contour, one beside the other: :func:`~contourdtm.faces.decomposition._divide`), then every face that needs
splitting is refined on its own, in parallel, and the result does not depend
on how many workers. The later stages work face by face, vectorised over all
faces at once.

The package's modules, one responsibility each:

* :mod:`~contourdtm.faces.types`: the :class:`Faces` data type, and the line
  labels of frame points and spot heights (it imports no stage);
* :mod:`~contourdtm.faces.frame`: the contours continued beyond the frame
  (:func:`close_beyond_frame`), and the points on the frame;
* :mod:`~contourdtm.faces.cdt`: the constrained Delaunay triangulation
  (pythoncdt), and the errors for contours that cross or touch;
* :mod:`~contourdtm.faces.refine`: the faces' refinement, each face on its
  own, until its segments are Gabriel edges;
* :mod:`~contourdtm.faces.segments`: the index of a triangulation's segments
  that the others share;
* :mod:`~contourdtm.faces.decomposition`: :func:`decompose`, which puts them
  together.
"""
from __future__ import annotations

from .decomposition import decompose
from .frame import close_beyond_frame, frame_ring, perimeter_param
from .types import FRAME, SPOT, Faces

__all__ = ["Faces", "decompose", "close_beyond_frame", "frame_ring", "FRAME", "SPOT"]
