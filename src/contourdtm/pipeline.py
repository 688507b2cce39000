"""The whole method: contours -> faces -> medial axis -> heights -> TIN."""
from __future__ import annotations

import logging
import time

import numpy as np

from .axis import medial_axis
from .contours import ContourSet, clip_contours, detect_interval, from_lines, refine_samples, sample_contours
from .faces import close_beyond_frame, decompose
from .heights import TOP_CAP, axis_heights
from .tin import TIN, assemble

__all__ = ["build_tin", "map_faces"]

log = logging.getLogger(__name__)


def default_spacing(contours: ContourSet) -> float:
    """The median length of the input segments."""
    seg = contours.segments()
    lens = np.hypot(*(contours.coords[seg[:, 1]] - contours.coords[seg[:, 0]]).T)
    return float(np.median(lens)) if len(lens) else 1.0


def map_faces(contours: ContourSet, local_frame, spacing: float, jobs=None):
    """The faces of a map (contours clipped to the frame, local coordinates):
    sample, continue beyond the frame, refine, triangulate (see
    :mod:`contourdtm.faces`)."""
    samples = sample_contours(contours, spacing, adaptive=False)
    samples, box, box_spacing, near = close_beyond_frame(contours, samples, local_frame, spacing)
    min_split = spacing / 8
    samples, near = refine_samples(samples, min_piece=min_split, near=near)
    return decompose(contours, samples, box, box_spacing, min_split=min_split, near=near, jobs=jobs)


def build_tin(contours, levels=None, *, frame=None, spacing=None, interval=None, axis_heights_mode="linear",
              top_cap=TOP_CAP, jobs=None, progress=None) -> TIN:
    """Fit a triangulation to contour lines (the paper's whole method).

    Parameters
    ----------
    contours : ContourSet or sequence of shapely lines
        The contours; with shapely lines give ``levels`` too (or 3D lines).
    levels : array_like, optional
        One level per line, when ``contours`` are shapely lines.
    frame : (xmin, ymin, xmax, ymax), optional
        The map frame, in map coordinates (default: the contours' bounds).
        Contours are clipped to it; contours that reach it are closed along it
        (section "Preprocessing of contours", Fig. 8).
    spacing : float, optional
        Densify contours so that no segment is longer than this (default: the
        median length of the input segments). Segments are split further
        wherever the triangulation needs it.
    interval : float, optional
        Contour interval (default: detected, the most common difference
        between adjacent levels).
    axis_heights_mode : {"linear", "constant"}
        Branch elevations: paper's Fig. 7 (default) or Fig. 6.
    top_cap : float
        Tops and depressions stay within this fraction of the interval.
    jobs : int, optional
        Processes for the faces that need refining (default: all cores);
        faces are refined independently, so the result does not depend on it.
    progress : callable, optional
        Called with the name of each stage as it starts.

    Returns
    -------
    TIN
    """
    t0 = time.perf_counter()
    timings = {}

    def stage(name):
        nonlocal t0
        t = time.perf_counter()
        if stage.last is not None:
            timings[stage.last] = t - t0
        t0 = t
        stage.last = name
        if progress is not None and name is not None:
            progress(name)
        if name is not None:
            log.debug("stage %s", name)
    stage.last = None

    if not isinstance(contours, ContourSet):
        contours = from_lines(contours, levels)
    if frame is None:
        frame = contours.bounds()
    xmin, ymin, xmax, ymax = map(float, frame)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"empty map frame {frame}")
    stage("contours")
    contours = clip_contours(contours, (xmin, ymin, xmax, ymax))
    if interval is None:
        interval = detect_interval(contours.levels)
    if spacing is None:
        spacing = default_spacing(contours)
    ox, oy = contours.origin
    local_frame = (xmin - ox, ymin - oy, xmax - ox, ymax - oy)
    stage("faces")
    faces = map_faces(contours, local_frame, spacing, jobs=jobs)
    stage("axis")
    axis = medial_axis(faces)
    stage("heights")
    h = axis_heights(contours, faces, axis, interval, mode=axis_heights_mode, cap=top_cap, map_frame=local_frame,
                     spacing=spacing)
    stage("triangulation")
    tin = assemble(faces, axis, h, crs=contours.crs, origin=contours.origin, n_input=contours.n_vertices,
                   stats=dict(interval=interval, spacing=spacing, n_lines=contours.n_lines,
                              n_input_vertices=contours.n_vertices, repairs=dict(contours.repairs)),
                   frame=local_frame)
    stage(None)
    tin.stats["timings"] = timings
    log.info("TIN: %d triangles, %d vertices (%d axis), %d faces", tin.stats["n_triangles"],
             tin.stats["n_vertices"], tin.stats["n_axis_vertices"], tin.stats["n_faces"])
    return tin
