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
frame      line ends within the snap tolerance of the frame: extended to it;
           a last segment on the frame, perpendicular to it and at most the
           snap tolerance long (gdal_contour's border stub): the line continued
           straight to the frame instead (:func:`contourdtm.contours.extend_to_frame`)
ring       a ring too small to triangulate: kept as a vertex at its level;
           one collapsed to a segment: kept as a thin ring around it
           (:func:`contourdtm.contours.from_lines`); a ring no wider than the
           thinning tolerance: kept as a vertex at its level (:func:`thin`)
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

from .common import CLASSES, CUT, LOCAL, LOCAL_TOLERANCES, PULL_BACK, ROUNDS, SEPARATION, classes_of, meeting_points
from .cross import cut_apart, move_apart, untangle
from .levels import rebuild_levels
from .thin import thin

__all__ = ["CLASSES", "SEPARATION", "PULL_BACK", "LOCAL", "LOCAL_TOLERANCES", "CUT", "ROUNDS", "rebuild_levels",
           "untangle", "move_apart", "cut_apart", "thin", "classes_of", "meeting_points"]
