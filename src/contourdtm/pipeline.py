"""The whole method: contours -> faces -> medial axis -> heights -> TIN."""
from __future__ import annotations

import logging
import time

import numpy as np

from .axis import medial_axis
from .contours import ContourSet, clip_contours, detect_interval, from_lines, refine_samples, sample_contours
from .faces import close_beyond_frame, decompose
from .errors import InputError
from .heights import TOP_CAP, axis_heights
from .smooth import break_at_half_heights
from .spots import contradictions
from .spots import prepare as prepare_spots
from .tin import TIN, assemble

__all__ = ["build_tin", "map_faces"]

log = logging.getLogger(__name__)


def default_spacing(contours: ContourSet, resolution: float = 0.0) -> float:
    """The median length of the input segments, and at least ``resolution``
    (the output's cell size).

    Densifying a contour adds no information about it (its vertices are kept
    as they are): the samples are there for the medial axis, and the faces'
    refinement (:func:`contourdtm.faces.decompose`) already splits every
    segment the axis needs split. Densifying to a cell finer than the input
    made the TIN follow the grid: on ``benchmarks/speed.py``'s 1e5-vertex
    terrain, 5.12 m cells, 8.9 m median segment, spacing 5.12 m gave 2.52 M
    TIN vertices and RMSE 1.521 m, 8.9 m gave 1.93 M and 1.520 m."""
    seg = contours.segments()
    lens = np.hypot(*(contours.coords[seg[:, 1]] - contours.coords[seg[:, 0]]).T)
    return max(float(np.median(lens)) if len(lens) else 1.0, float(resolution))


def map_faces(contours: ContourSet, local_frame, spacing: float, jobs=None, spots=None, executor=None):
    """The faces of a map (contours clipped to the frame, local coordinates):
    sample, continue beyond the frame, refine, triangulate (see
    :mod:`contourdtm.faces`); ``spots`` are (local xy, values) of spot heights."""
    samples = sample_contours(contours, spacing, adaptive=False)
    samples, box, box_spacing, near = close_beyond_frame(contours, samples, local_frame, spacing)
    min_split = spacing / 8
    samples, near = refine_samples(samples, min_piece=min_split, near=near)
    return decompose(contours, samples, box, box_spacing, min_split=min_split, near=near, jobs=jobs, spots=spots,
                     executor=executor)


def build_tin(contours, levels=None, *, frame=None, spacing=None, interval=None, axis_heights_mode="linear",
              top_cap=TOP_CAP, jobs=None, progress=None, spots=None, strict=False, surface="smooth",
              executor=None) -> TIN:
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
    executor : optional
        Refine the faces there instead (a ``dask.distributed.Client``, or any
        executor with ``submit``; see :mod:`contourdtm.parallel`). The
        result is the same.
    progress : callable, optional
        Called with the name of each stage as it starts.
    spots : SpotHeights, optional
        Spot heights (see :mod:`contourdtm.spots`): each one kept is a TIN
        vertex with its value. Those that cannot be (outside the frame, on a
        contour, at the place of another) and those that contradict their
        face are skipped with a warning, listed in ``stats["spots"]``.
    strict : bool
        A spot height that contradicts its face raises :class:`InputError`
        instead.
    surface : {"smooth", "linear"}
        Triangles broken at their half heights with breaks that follow the
        curvature along the lines of maximum gradient (section "The Grid
        from Triangles"; see :func:`contourdtm.smooth.break_at_half_heights`),
        the default since it is the more accurate on every case of
        ``benchmarks/accuracy.py``; or planar triangles (the paper's choice).

    Returns
    -------
    TIN
    """
    if surface not in ("linear", "smooth"):
        raise ValueError(f"surface must be 'linear' or 'smooth', not {surface!r}")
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
    spot_stats = None
    if spots is not None and len(spots):
        keep, skipped = prepare_spots(spots, contours, (xmin, ymin, xmax, ymax), spacing / 8)
    else:
        keep, skipped = np.zeros(0, np.int64), []
    while True:  # twice at most: the faces do not depend on the spot heights, nor the contradictions
        faces = map_faces(contours, local_frame, spacing, jobs=jobs, executor=executor,
                          spots=(spots.xy[keep] - contours.origin, spots.z[keep]) if len(keep) else None)
        bad = contradictions(faces, contours, interval) if len(keep) else []
        if not bad:
            break
        if strict:
            k, why = bad[0]
            i = keep[k]
            raise InputError(f"spot height {spots.z[i]:g} contradicts its face: {why}", fid=int(spots.fids[i]),
                             xy=spots.xy[i])
        skipped = sorted(skipped + [(int(keep[k]), "contradicts its face: " + why) for k, why in bad])
        keep = np.delete(keep, [k for k, _ in bad])
    if spots is not None and len(spots):
        spot_stats = dict(n_input=len(spots), n_kept=int(len(keep)),
                          skipped=[dict(fid=int(spots.fids[i]), x=float(spots.xy[i, 0]), y=float(spots.xy[i, 1]),
                                        z=float(spots.z[i]), reason=why) for i, why in skipped])
        _report_spots(spot_stats)
    stage("axis")
    axis = medial_axis(faces)
    stage("heights")
    h = axis_heights(contours, faces, axis, interval, mode=axis_heights_mode, cap=top_cap, map_frame=local_frame,
                     spacing=spacing)
    stage("triangulation")
    tin = assemble(faces, axis, h, crs=contours.crs, origin=contours.origin, n_input=contours.n_vertices,
                   stats=dict(interval=interval, spacing=spacing, n_lines=contours.n_lines,
                              n_input_vertices=contours.n_vertices, repairs=dict(contours.repairs),
                              spots=spot_stats),
                   frame=local_frame)
    if surface == "smooth":
        stage("smoothing")
        tin = break_at_half_heights(tin)
    stage(None)
    tin.stats["timings"] = timings
    log.info("TIN: %d triangles, %d vertices (%d axis), %d faces", tin.stats["n_triangles"],
             tin.stats["n_vertices"], tin.stats["n_axis_vertices"], tin.stats["n_faces"])
    return tin


def _report_spots(st):
    """One warning for the spot heights skipped, with the first few located."""
    sk = st["skipped"]
    log.info("spot heights: %d of %d are TIN vertices", st["n_kept"], st["n_input"])
    if sk:
        shown = "; ".join(f"feature {s['fid']} ({s['z']:g}) at ({s['x']:.3f}, {s['y']:.3f}): {s['reason']}"
                          for s in sk[:5])
        log.warning("%d spot heights skipped: %s%s", len(sk), shown, "; ..." if len(sk) > 5 else "")
        for s in sk[5:]:
            log.info("spot height skipped: feature %d (%g) at (%.3f, %.3f): %s", s["fid"], s["z"], s["x"], s["y"],
                     s["reason"])
