"""The whole method: contours -> faces -> medial axis -> heights -> TIN (and,
with :func:`build`, the grid)."""
from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .axis import medial_axis
from .checks import FATAL, check_contours
from .contours import (KEPT_AS_VERTEX, MERGE_TOL, ContourSet, clip_contours, detect_interval, extend_to_frame,
                       from_lines, refine_samples, sample_contours, separate_touches, snap_gaps)
from .faces import Faces, close_beyond_frame, decompose
from .errors import InputError
from .gridspec import Grid, GridSpec
from .heights import TOP_CAP, axis_heights
from .repair import cut_apart, meeting_points, move_apart, rebuild_levels, thin, untangle
from .smooth import half_height_breaks
from .spots import SpotHeights, contradictions
from .spots import prepare as prepare_spots
from .tin import TIN, assemble

__all__ = ["build", "build_tin", "default_spacing", "map_faces", "prepare_contours", "repair_tolerances", "ring_spots",
           "STRICT", "THIN_CELLS"]

#: A map frame or grid extent: (xmin, ymin, xmax, ymax) in map coordinates.
Bounds = Sequence[float]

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


def map_faces(contours: ContourSet, local_frame: Bounds, spacing: float, jobs: int | None = None, spots=None,
              executor=None, densify: float = 0.0) -> Faces:
    """The faces of a map (contours clipped to the frame, local coordinates):
    sample (segments longer than ``densify`` split evenly, none if 0), continue
    beyond the frame, refine, triangulate (see :mod:`contourdtm.faces`);
    ``spots`` are (local xy, values) of spot heights."""
    samples = sample_contours(contours, densify, adaptive=False)
    samples, box, box_spacing, near = close_beyond_frame(contours, samples, local_frame, spacing)
    min_split = spacing / 8
    samples, near = refine_samples(samples, min_piece=min_split, near=near)
    return decompose(contours, samples, box, box_spacing, min_split=min_split, near=near, jobs=jobs, spots=spots,
                     executor=executor)


def build_tin(contours: Any, levels: ArrayLike | None = None, *, field: str | None = None, frame: Bounds | None = None,
              spacing: float | None = None, interval: float | None = None, axis_heights_mode: str = "linear",
              top_cap: float = TOP_CAP, jobs: int | None = None, progress: Callable[[str], Any] | None = None,
              spots: SpotHeights | None = None, strict: bool = False, surface: str = "smooth",
              executor: Any = None, densify: float | None = None) -> TIN:
    """Fit a triangulation to contour lines (the paper's whole method).

    Parameters
    ----------
    contours : ContourSet, sequence of shapely lines, or a GeoDataFrame or GeoSeries
        The contours; with shapely lines give ``levels`` too (or 3D lines).
        A geopandas GeoDataFrame brings its levels (column ``field``), CRS
        and feature ids (see :func:`contourdtm.contours.from_lines`).
    levels : array_like, optional
        One level per line, when ``contours`` are shapely lines or a GeoSeries.
    field : str, optional
        The level column of a GeoDataFrame (default: detected as
        :func:`contourdtm.io.read_contours` detects it).
    frame : (xmin, ymin, xmax, ymax), optional
        The map frame, in map coordinates (default: the contours' bounds).
        Contours are clipped to it; contours that reach it are closed along it
        (section "Preprocessing of contours", Fig. 8).
    spacing : float, optional
        The scale of the contour sample (default: the median length of the
        input segments): segments are not split below an eighth of it, and
        the box beyond the frame is sampled at it.
    densify : float, optional
        Densify contours so that no segment is longer than this before
        anything else (default: ``spacing`` when it is given, else none: the
        contours' own vertices, then the refinement of
        :func:`contourdtm.contours.refine_samples` and
        :func:`contourdtm.faces.decompose`, which split segments wherever the
        Medial Axis needs it). Measured on the evaluation harness's seven
        truth cases, no densification gave a lower RMSE on six (the plane
        0.07234 → 0.07248 m), and 13 % fewer triangles on the 10^6-vertex
        speed case.
    interval : float, optional
        Contour interval (default: detected, the most common difference
        between adjacent levels).
    axis_heights_mode : {"linear", "constant"}
        Branch elevations: paper's Fig. 7 (default) or Fig. 6.
    top_cap : float
        Tops and depressions stay within this fraction of the interval.
    jobs : int, optional
        Threads for the faces that need refining (default: all cores);
        faces are refined independently, so the result does not depend on
        it.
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
        from Triangles"; see :func:`contourdtm.smooth.half_height_breaks`),
        the default since it is the more accurate on every case of
        ``benchmarks/accuracy.py``; or planar triangles (the paper's choice).

    Returns
    -------
    TIN
        With ``surface="smooth"``, the planar triangles and their breaks
        (``TIN.breaks``): the gridding evaluates each triangle's four as they
        are, :func:`contourdtm.io.write_tin` writes them, and
        :func:`contourdtm.smooth.split_four` makes them.
    """
    if surface not in ("linear", "smooth"):
        raise ValueError(f"surface must be 'linear' or 'smooth', not {surface!r}")
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    last: str | None = None

    def stage(name):
        nonlocal t0, last
        t = time.perf_counter()
        if last is not None:
            timings[last] = t - t0
        t0 = t
        last = name
        if progress is not None and name is not None:
            progress(name)
        if name is not None:
            log.debug("stage %s", name)

    if not isinstance(contours, ContourSet):
        contours = from_lines(contours, levels, field=field)
    if frame is None:
        frame = contours.bounds()
    xmin, ymin, xmax, ymax = map(float, frame)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"empty map frame {frame}")
    stage("contours")
    contours = clip_contours(contours, (xmin, ymin, xmax, ymax))
    if interval is None:
        interval = detect_interval(contours.levels)
    if densify is None:
        densify = 0.0 if spacing is None else spacing
    if spacing is None:
        spacing = default_spacing(contours)
    ox, oy = contours.origin
    local_frame = (xmin - ox, ymin - oy, xmax - ox, ymax - oy)
    stage("faces")
    spot_stats = None
    if spots is None:
        spots = SpotHeights(np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64))
    if len(spots):
        keep, skipped = prepare_spots(spots, contours, (xmin, ymin, xmax, ymax), spacing / 8)
    else:
        keep, skipped = np.zeros(0, np.int64), []
    while True:  # twice at most: the faces do not depend on the spot heights, nor the contradictions
        faces = map_faces(contours, local_frame, spacing, jobs=jobs, executor=executor, densify=densify,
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
    if len(spots):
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
        tin = half_height_breaks(tin)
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


#: The repair classes that ``strict=True`` (``--strict``) refuses: those that change the map's lines
#: (not the merge of vertices within floating-point noise, nor the snapping within ``snap_tolerance``,
#: which has its own switch, nor a ring kept as a vertex).
STRICT = ("self", "overlap", "touch", "cross")

#: The default thinning tolerance, as a fraction of the cell: "far below the cell" (issue 31). Thinning moves
#: the TIN's contours by up to it, which the grid sees through the slope: on the harness's jacksboro 20 m
#: contours (74 m cells) a twentieth of the cell raised the RMSE by 5 %, a hundredth by about 1 %, while a
#: hundredth still halves twice-Chaikin-smoothed lines.
THIN_CELLS = 1 / 100


def repair_tolerances(cell: float, snap_tolerance: float | None = None, repair_tolerance: float | None = None,
                      thin_tolerance: float | None = None) -> dict:
    """The tolerances of :func:`prepare_contours` that ``build`` derives from
    the output's cell, each one given (not None) kept as it is.

    One place for the defaults, so that ``build``, ``check --fix`` and
    :func:`build` repair a map alike.

    Parameters
    ----------
    cell : float
        The cell size (map units; the smaller side of a rectangular cell).
    snap_tolerance, repair_tolerance : float, optional
        Default: the cell.
    thin_tolerance : float, optional
        Default: :data:`THIN_CELLS` of the cell.

    Returns
    -------
    dict
        ``snap_tolerance``, ``repair_tolerance`` and ``thin_tolerance``, the
        keyword arguments of :func:`prepare_contours`.

    Examples
    --------
    >>> repair_tolerances(10.0, snap_tolerance=0.0)["snap_tolerance"], repair_tolerances(10.0)["repair_tolerance"]
    (0.0, 10.0)
    """
    cell = float(cell)
    return dict(snap_tolerance=cell if snap_tolerance is None else float(snap_tolerance),
                repair_tolerance=cell if repair_tolerance is None else float(repair_tolerance),
                thin_tolerance=THIN_CELLS * cell if thin_tolerance is None else float(thin_tolerance))


def prepare_contours(contours: ContourSet, frame: Bounds, *, snap_tolerance: float,
                     interval: float | None = None, repair_tolerance: float | None = None,
                     thin_tolerance: float = 0.0, refuse: Sequence[str] = ()) -> ContourSet:
    """What ``contourdtm build`` does to the contours before the method.

    The paper's preprocessing assumes the contours "distinct and without
    gaps" (section "The Contour-to-Grid Proposed Solution", *Preprocessing of
    contours*). The maps people have are mended here (:mod:`contourdtm.repair`,
    each repair a located record in the result's ``log``, logged as a
    warning): lines of one level that cross or touch themselves or each other,
    overlap or meet end to end are rebuilt
    (:func:`contourdtm.repair.rebuild_levels`); contours of different levels
    that cross are untangled (:func:`contourdtm.repair.untangle`); gaps between
    line ends of one level at most ``snap_tolerance`` apart are closed
    (:func:`contourdtm.contours.snap_gaps`), line ends at most
    ``snap_tolerance`` short of the frame are extended to it, and a tracer's
    perpendicular stubs on the frame straightened
    (:func:`contourdtm.contours.extend_to_frame`); the lines are thinned within
    ``thin_tolerance`` (:func:`contourdtm.repair.thin`). Then the checks of
    ``contourdtm check`` (:func:`contourdtm.checks.check_contours`) run;
    contours of one level that still touch at a vertex are moved apart by a
    hair there (:func:`contourdtm.contours.separate_touches`) and checked
    again; lines that meet again are moved apart
    (:func:`contourdtm.repair.move_apart`), then cut apart
    (:func:`contourdtm.repair.cut_apart`). What is still wrong (contours that cross, touch, overlap or cross
    themselves) raises :class:`InputError` with the first one's location; the
    other problems are logged as warnings.

    Parameters
    ----------
    repair_tolerance : float, optional
        Map units (default: ``snap_tolerance``, the cell in ``build``): a loop
        that a line makes of itself smaller than this is dropped; a moved
        stretch stays :data:`contourdtm.repair.SEPARATION` of it from the line
        it crossed.
    thin_tolerance : float
        Map units; 0: no thinning.
    refuse : sequence of str
        Repair classes (:data:`contourdtm.repair.CLASSES`) to refuse instead:
        the first such repair raises :class:`InputError`, located.

    Returns
    -------
    ContourSet
        The repaired contours.
    """
    rtol = snap_tolerance if repair_tolerance is None else repair_tolerance
    if not rtol > 0:
        x0, y0, x1, y1 = frame
        rtol = MERGE_TOL * float(np.hypot(x1 - x0, y1 - y0))
    n0 = len(contours.log)
    with _held(bool(refuse)) as held:  # with refusals, the repairs are said only if none is refused
        # one level, then different levels; a stretch moved may come to touch a line of its own level
        cs = rebuild_levels(contours, rtol)
        untangled = untangle(cs, rtol, frame)
        cs = cs if untangled is cs else rebuild_levels(untangled, rtol)
        cs = extend_to_frame(snap_gaps(cs, snap_tolerance, frame=frame), snap_tolerance, frame)
        cs = thin(cs, thin_tolerance)
        problems = check_contours(cs, frame=frame, interval=interval)
        for k in range(8):  # a pair of lines may touch again where a round moved them apart
            # the checks give one point per pair of lines: the repairs get every point where they meet
            touches = meeting_points(cs, [(p.x, p.y) for p in problems if p.kind == "touch"])
            moved = separate_touches(cs, touches) if len(touches) else cs
            if moved is cs or k >= 3:  # not at a vertex of both, or touching again: moved apart there
                near = meeting_points(moved, [(p.x, p.y) for p in problems if p.kind in ("touch", "cross", "overlap")])
                apart = move_apart(moved, near, rtol) if len(near) and k < 4 else moved
                if apart is moved and len(near):  # moving did not part them: cut them apart
                    apart = cut_apart(moved, near, rtol)
                moved = apart
            if moved is cs:
                break
            cs = moved
            problems = check_contours(cs, frame=frame, interval=interval)
        refused = [r for r in contours.log + cs.log[n0:] if r.kind in set(refuse)]
        if refused:
            held.clear()
            more = f" (and {len(refused) - 1} more; contourdtm check lists them)" if len(refused) > 1 else ""
            raise InputError(f"{refused[0]} [refused: {refused[0].kind}]{more}")
    fatal = [p for p in problems if p.kind in FATAL]
    if fatal:
        more = f" (and {len(fatal) - 1} more; contourdtm check lists them)" if len(fatal) > 1 else ""
        raise InputError(f"{fatal[0]}{more}")
    by_kind: dict[str, list] = {}
    for p in problems:
        by_kind.setdefault(p.kind, []).append(p)
    for kind, ps in by_kind.items():
        log.warning("%d %s problems, e.g. %s", len(ps), kind, ps[0])
    return cs


@contextlib.contextmanager
def _held(hold: bool):
    """Hold back what the repairs log (the loggers of :mod:`contourdtm.repair` and
    :mod:`contourdtm.contours`) until the block ends, then log it; a block that clears the list (a
    refusal) logs none of it: the refusal's one line says what is wrong."""
    held: list = []
    if not hold:
        yield held
        return
    loggers = [logging.getLogger(n) for n in ("contourdtm.repair", "contourdtm.contours")]

    def keep(record):
        held.append(record)
        return False

    for lg in loggers:
        lg.addFilter(keep)
    try:
        yield held
    finally:
        for lg in loggers:
            lg.removeFilter(keep)
        for record in held:
            logging.getLogger(record.name).handle(record)


def ring_spots(contours: ContourSet, spots: SpotHeights | None = None) -> SpotHeights | None:
    """``spots`` and the rings too small to triangulate, each a vertex at its level (issue 31 (f): a small
    ring is a top or a pit of the data and stays; :func:`contourdtm.contours.from_lines` records them).
    Their feature ids are the contours' (negated minus one, so that they do not collide with the spot
    heights' own)."""
    rings = [r for r in contours.log if r.kind == "ring" and r.message.endswith(KEPT_AS_VERTEX)]
    if not rings:
        return spots
    xy = np.array([(r.x, r.y) for r in rings])
    z = np.array([r.level for r in rings])
    f = -1 - np.array([r.fid for r in rings], dtype=np.int64)
    if spots is None or not len(spots):
        return SpotHeights(xy, z, f, contours.crs)
    return SpotHeights(np.vstack([spots.xy, xy]), np.r_[spots.z, z], np.r_[spots.fids, f], spots.crs)


def build(contours: Any, levels: ArrayLike | None = None, *, field: str | None = None,
          resolution: float | None = None, bounds: Bounds | None = None, like: Any = None,
          spots: SpotHeights | None = None, snap_tolerance: float | None = None, interval: float | None = None,
          spacing: float | None = None, surface: str = "smooth", axis_heights_mode: str = "linear",
          fit_contours: bool = True, drainage: bool = True, strict: bool = False, jobs: int | None = None,
          executor: Any = None, repair_tolerance: float | None = None, thin_tolerance: float | None = None,
          refuse: Sequence[str] | None = None) -> Grid:
    """Contours in, gridded DTM out, in one call: the DTM ``contourdtm build``
    writes, as a :class:`~contourdtm.grid.Grid`.

    The contours are repaired and checked (:func:`prepare_contours`), the
    TIN is fitted to them over the grid's extent (:func:`build_tin`) and
    gridded (:func:`contourdtm.grid.grid_tin`), with the CLI's defaults.

    Parameters
    ----------
    contours : ContourSet, sequence of shapely lines, or a GeoDataFrame or GeoSeries
        As for :func:`build_tin`.
    levels : array_like, optional
        One level per line, for shapely lines or a GeoSeries.
    field : str, optional
        The level column of a GeoDataFrame (default: detected).
    resolution : float, optional
        Cell size of a north-up grid over ``bounds`` (default: the
        contours' bounds), edges snapped outward to multiples of it.
    bounds : (xmin, ymin, xmax, ymax), optional
        With ``resolution``: the grid's extent.
    like : GridSpec or path, optional
        Instead of ``resolution``: the grid of this spec or raster (CRS,
        transform, shape). Its CRS, when it has one, must be the contours'.
    spots : SpotHeights, optional
        Spot heights (:func:`contourdtm.spots.from_points`,
        :func:`contourdtm.io.read_spot_heights`).
    snap_tolerance : float, optional
        Gaps and ends short of the frame closed up to this distance
        (default: the cell size; 0: never).
    interval, spacing, surface, axis_heights_mode, jobs, executor
        As for :func:`build_tin` (``spacing`` default: the cell size, so that
        the refinement's smallest split, an eighth of it, follows the cell and
        not the input's vertex spacing (issue 31); the contours are densified
        to ``spacing`` only when it is given).
    strict : bool
        Refuse the repairs of :data:`STRICT` (and, as for :func:`build_tin`,
        a spot height that contradicts its face) instead of making them.
    repair_tolerance : float, optional
        As for :func:`prepare_contours` (default: the cell size).
    thin_tolerance : float, optional
        Vertices are thinned along each line within this (default:
        :data:`THIN_CELLS` of the cell; 0: none).
    refuse : sequence of str, optional
        Repair classes to refuse (default: :data:`STRICT` when ``strict``,
        else none).
    fit_contours, drainage : bool
        As for :func:`contourdtm.grid.grid_tin`.

    Returns
    -------
    Grid
        In the contours' CRS (or ``like``'s).

    Raises
    ------
    InputError
        Bad contours (see :func:`contourdtm.contours.from_lines` and
        :func:`prepare_contours`), a ``like`` raster GDAL cannot read or in
        another CRS than the contours.

    Examples
    --------
    >>> import shapely
    >>> rings = [shapely.Point(50, 50).buffer(r).exterior for r in (10, 20, 30)]
    >>> grid = build(rings, [130.0, 120.0, 110.0], resolution=5, bounds=(0, 0, 100, 100))
    >>> grid.values.shape
    (20, 20)
    >>> bool(130 < grid.values.max() < 140)  # a top inside the 130 ring, below the next level
    True
    """
    from .gridspec import spec_from_bounds
    from .raster.gridding import grid_tin
    from .raster.tiles import gridding_tin

    cs = contours if isinstance(contours, ContourSet) else from_lines(contours, levels, field=field)
    if like is not None:
        if resolution is not None or bounds is not None:
            raise TypeError("give like= or resolution= (with bounds=), not both")
        spec = like_spec(like, cs.crs)
    elif resolution is not None:
        spec = spec_from_bounds(bounds if bounds is not None else cs.bounds(), resolution, cs.crs)
    else:
        raise TypeError("give the grid: like= (a GridSpec or a raster), or resolution= (and bounds=)")
    res = min(spec.resolution)
    cs = prepare_contours(cs, spec.bounds, interval=interval,
                          refuse=(STRICT if strict else ()) if refuse is None else refuse,
                          **repair_tolerances(res, snap_tolerance, repair_tolerance, thin_tolerance))
    tin = build_tin(cs, frame=spec.bounds, spacing=spacing or res, densify=spacing or 0.0,
                    interval=interval, axis_heights_mode=axis_heights_mode, jobs=jobs, spots=ring_spots(cs, spots),
                    strict=strict, surface=surface, executor=executor)
    tin = gridding_tin(tin)  # the rest of the axis is not held while the grid is made
    return grid_tin(tin, like=spec, fit_contours=fit_contours, drainage=drainage)


def like_spec(like, crs) -> GridSpec:
    """The grid of ``like`` (a GridSpec or a raster's path) in the contours' CRS ``crs``."""
    from pyproj import CRS

    from .io import read_grid_spec, same_crs

    spec = like if isinstance(like, GridSpec) else read_grid_spec(like)
    if spec.crs is None:
        return GridSpec(spec.transform, spec.shape, crs)
    if CRS.from_user_input(spec.crs).is_geographic:
        raise InputError(f"{like if not isinstance(like, GridSpec) else 'like='}: the grid's CRS is geographic "
                         "(degrees); use a projected grid")
    if crs is not None and not same_crs(spec.crs, crs):
        raise InputError(f"{like if not isinstance(like, GridSpec) else 'like='}: the grid's CRS ({spec.crs}) differs "
                         f"from the contours' ({getattr(crs, 'name', crs)}); reproject one of them")
    return spec
