"""``contourdtm build``: contours -> DTM GeoTIFF (+ TIN and axis)."""
from __future__ import annotations

import contextlib
import logging
import os
import sys

import click

from .options import (field_opt, handle_errors, interval_opt, layer_opt, overwrite_opt, repair_kwargs, repair_opts,
                      setup_logging, verbosity)

log = logging.getLogger("contourdtm")

STAGES = ("contours", "faces", "axis", "heights", "triangulation")


def run_build(contours_path, output, *, field=None, layer=None, like=None, resolution=None, extent=None,
              tin_path=None, axis_path=None, jobs=None, overwrite=False, interval=None, spacing=None,
              axis_heights="linear", nodata=None, progress=True, spots_path=None, spot_field=None, spot_layer=None,
              strict=False, snap_tolerance=None, surface="smooth", fit_contours=True, drainage=True,
              memory_limit=None, cog=False, executor=None, tile=None, offsets_path=None, offset_step=None,
              repair_tolerance=None, thin_tolerance=None, refuse=None):
    """The build command's work, callable from Python (used by the demo).

    ``executor``: where the per-face and per-tile tasks run (a
    ``dask.distributed.Client``; see :mod:`contourdtm.parallel`), with as
    many tiles in flight as ``memory_limit`` holds beside the TIN; default:
    here, the faces in ``jobs`` threads, the tiles one after the other
    (their kernels use ``jobs`` threads: a pool of processes measured slower,
    185 s against 167 s on benchmarks/speed.py's 1e6 case, for the sub-TINs
    it must pickle). Returns ``(tin, grid, written)`` (``tin`` without the
    axis' tree, :func:`~contourdtm.raster.tiles.gridding_tin`, unless an axis or
    offsets file is written);
    ``grid`` is None when the grid was written tile by tile (larger than one
    tile, :data:`contourdtm.tiles.TILE`)."""
    import numba

    from .. import io
    from ..errors import InputError
    from ..checks import check_faces
    from ..contours import clip_contours
    from ..gridspec import NODATA, Grid, spec_from_bounds
    from ..pipeline import like_spec
    from ..pipeline import build_tin, prepare_contours, ring_spots
    from ..repair import classes_of
    from ..raster.tiles import TILE, grid_tiles, gridding_tin, tile_windows

    outs = [p for p in (output, tin_path, axis_path, offsets_path) if p is not None]
    if len(set(map(str, outs))) != len(outs):
        raise InputError("the outputs must be different files")
    if offset_step is not None and not offset_step > 0:
        raise InputError(f"--offset-step must be positive, not {offset_step:g}")
    for p in outs:
        io.check_output(p, overwrite)
    if tin_path is not None:
        io.tin_format(tin_path)  # an unknown extension stops the build before it starts
    for p in (axis_path, offsets_path):
        if p is not None:
            io.vector_format(p)
    if jobs:
        numba.set_num_threads(max(1, min(int(jobs), numba.config.NUMBA_NUM_THREADS)))
    cs = io.read_contours(contours_path, field=field, layer=layer)
    spots = None
    if spots_path is not None:
        spots = io.read_spot_heights(spots_path, field=spot_field, layer=spot_layer)
        if spots.crs is not None and cs.crs is not None and not io.same_crs(spots.crs, cs.crs):
            raise InputError(f"{spots_path}: the spot heights' CRS ({spots.crs.name}) differs from the contours' "
                             f"({cs.crs.name}); reproject one of them")
    if like is not None:
        spec = like_spec(like, cs.crs)
    else:
        if resolution is None:
            raise InputError("give the output grid: --like REF.tif, or --resolution R [--extent ...]")
        if not resolution > 0:
            raise InputError(f"--resolution must be positive, not {resolution:g}")
        bounds = extent if extent is not None else cs.bounds()
        if extent is not None and not (extent[2] > extent[0] and extent[3] > extent[1]):
            raise InputError(f"--extent {' '.join(f'{v:g}' for v in extent)} is empty (give XMIN YMIN XMAX YMAX)")
        spec = spec_from_bounds(bounds, resolution, cs.crs)
    res = min(spec.resolution)
    cs = prepare_contours(cs, spec.bounds, interval=interval,
                          **repair_kwargs(res, snap_tolerance=snap_tolerance, repair_tolerance=repair_tolerance,
                                          thin_tolerance=thin_tolerance, strict=strict, refuse=refuse))
    spots = ring_spots(cs, spots)
    bar = None
    lines = progress and os.environ.get("CONTOURDTM_PROGRESS") == "lines"
    bars = progress and sys.stderr.isatty() and not log.isEnabledFor(logging.DEBUG)
    if lines or bars:
        bar = (ProgressLines if lines else click.progressbar)(length=len(STAGES) + (surface == "smooth"),
                                                              label="building", file=sys.stderr)
        bar.__enter__()
    try:
        tin = build_tin(cs, frame=spec.bounds, spacing=spacing or res, densify=spacing or 0.0,
                        interval=interval, jobs=jobs, axis_heights_mode=axis_heights,
                        progress=(lambda s: bar.update(1, s)) if bar else None, spots=spots, strict=strict,
                        surface=surface, executor=executor)
    finally:
        if bar:
            bar.__exit__(None, None, None)
    # the faces are those of the contours clipped to the frame (build_tin clips them): their line numbers
    jumps = check_faces(clip_contours(cs, spec.bounds), tin.faces, interval=interval)
    if jumps:
        log.warning("%d faces are bounded by levels more than one interval apart: %s%s (contourdtm check lists "
                    "them)", len(jumps), jumps[0], "; ..." if len(jumps) > 1 else "")
    if not (axis_path or offsets_path):  # the rest of the axis is not held while the grid is made
        tin = gridding_tin(tin)
    tile = TILE if tile is None else int(tile)
    if tile < 16:
        raise InputError(f"--tile-size must be at least 16 cells, not {tile}")
    windows = tile_windows(spec.shape, tile)
    show = lines or (bars and len(windows) > 1)
    kept = []
    # here, the tiles one after the other (the kernels use every core), each one's drainage beside the next
    # one if the memory limit holds two; on a cluster, as many in flight as it holds here
    in_flight = _in_flight(memory_limit, tin, len(windows), tile)
    tiles = grid_tiles(tin, spec, fit_contours=fit_contours, drainage=drainage, tile=tile, executor=executor,
                       in_flight=in_flight)
    if len(windows) == 1:  # one tile: the grid is small, keep it for the caller
        tiles = kept = list(tiles)
    with ((ProgressLines if lines else click.progressbar)(tiles, length=len(windows), label="gridding",
                                                          file=sys.stderr) if show
          else contextlib.nullcontext(tiles)) as it:
        missing = io.write_geotiff_tiles(output, spec, it, nodata=NODATA if nodata is None else nodata,
                                         overwrite=overwrite, cog=cog)
    grid = Grid(values=kept[0][1], spec=spec) if kept else None
    if missing:
        log.warning("%d cells are not covered by the TIN and are nodata", missing)
    written = [output]
    if tin_path:
        io.write_tin(tin_path, tin, overwrite=overwrite)
        written.append(tin_path)
    if axis_path:
        io.write_axis(axis_path, tin, overwrite=overwrite)
        written.append(axis_path)
    if offsets_path:
        from ..offsets import face_offsets
        io.write_offsets(offsets_path, face_offsets(tin, offset_step), tin.crs, overwrite=overwrite)
        written.append(offsets_path)
    for k, v in tin.stats.get("repairs", {}).items():
        log.info("repaired: %s: %d", k, v)
    for k, v in classes_of(cs.log).items():
        log.warning("repaired: %s: %d", k, v)
    log.info("timings: %s", ", ".join(f"{k} {v:.2f}s" for k, v in tin.stats["timings"].items()))
    return tin, grid, written


class ProgressLines:
    """``CONTOURDTM_PROGRESS=lines``: instead of the terminal's bars, a line
    ``progress: LABEL K/N [ITEM]`` on stderr at every step (for a caller that
    reads stderr, such as the QGIS plugin): ``building K/N ITEM``, stage K of
    N (ITEM) started; ``gridding K/N``, K of N tiles written. Same interface
    as the click bar it replaces."""

    def __init__(self, iterable=None, length=None, label="", file=None):
        self.iterable, self.length, self.label, self.file, self.k = iterable, length, label, file, 0

    def __enter__(self):
        self._say()
        return self

    def __exit__(self, *exc):
        return False

    def __iter__(self):
        for x in self.iterable:
            yield x
            self.update(1)

    def update(self, n_steps, current_item=None):
        self.k += n_steps
        self._say(current_item)

    def _say(self, item=None):
        click.echo(f"progress: {self.label} {self.k}/{self.length}" + (f" {item}" if item else ""), file=self.file)


def _in_flight(memory_limit, tin, n_tiles, tile):
    """How many tiles may be in flight beside the TIN within the memory limit (at least one)."""
    from ..raster.tiles import tile_bytes

    limit = memory_limit if memory_limit is not None else default_memory_limit()
    tin_bytes = sum(a.nbytes for a in (tin.xy, tin.z, tin.triangles, tin.faces.points, tin.faces.simplices,
                                       tin.breaks) if a is not None)
    fit = int((limit - tin_bytes) // tile_bytes(tile))
    if n_tiles > 1 and fit < 1:
        log.warning("the memory limit (%s) is below the TIN (%s) and one tile (%s): gridding one tile at a time",
                    _fmt_bytes(limit), _fmt_bytes(tin_bytes), _fmt_bytes(tile_bytes(tile)))
    return max(1, fit)


def default_memory_limit() -> int:
    """Half the machine's physical memory."""
    import os
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2


_UNITS = {"": 1, "b": 1, "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9, "t": 1e12, "tb": 1e12,
          "kib": 2 ** 10, "mib": 2 ** 20, "gib": 2 ** 30, "tib": 2 ** 40}


def parse_bytes(text: str) -> int:
    """'4GB', '500 MiB', '2e9' -> bytes (decimal and binary units, as dask reads them)."""
    import re
    from ..errors import InputError
    m = re.fullmatch(r"\s*([0-9.]+(?:e[0-9]+)?)\s*([a-z]*)\s*", str(text).lower())
    if not m or m.group(2) not in _UNITS or float(m.group(1)) <= 0:
        raise InputError(f"--memory-limit {text!r}: give a size such as 4GB, 512MiB or 2e9")
    return int(float(m.group(1)) * _UNITS[m.group(2)])


def _fmt_bytes(n):
    return f"{n / 2 ** 30:.1f} GiB" if n >= 2 ** 30 else f"{n / 2 ** 20:.0f} MiB"


@click.command()
@click.argument("contours", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="DTM GeoTIFF to write.")
@field_opt
@layer_opt
@click.option("--like", type=click.Path(dir_okay=False), default=None,
              help="Take CRS, transform and shape of the grid from this raster.")
@click.option("--resolution", type=float, default=None, help="Cell size, in CRS units.")
@click.option("--extent", type=float, nargs=4, default=None, metavar="XMIN YMIN XMAX YMAX",
              help="Grid extent (default: the contours' bounds), snapped outward to the resolution.")
@click.option("--tin", "tin_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the triangles, format by extension: .gpkg (PolygonZ), .xml/.landxml (LandXML 1.2 "
              "TIN surface), .ply (binary, float64), .obj.")
@click.option("--axis", "axis_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the medial axis (LineStringZ with 'kind'), in the vector format the extension "
                   "names (.gpkg, .shp, .geojson, .fgb, ...).")
@click.option("--offsets", "offsets_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the paper's parallel pairs (Fig. 3, 4): each face's nested inward offset polygons, "
              "whose envelope is the medial axis (MultiPolygon with 'face' and 'offset'; format by extension).")
@click.option("--offset-step", type=float, default=None, metavar="D",
              help="Distance between successive offsets (default: the contour sample spacing).")
@interval_opt
@click.option("--spacing", type=float, default=None,
              help="Densify contours to this spacing first (default: none, the contours' own vertices; the "
                   "triangulation splits segments where the Medial Axis needs it).")
@click.option("--axis-heights", type=click.Choice(["linear", "constant"]), default="linear", show_default=True,
              help="Branch elevations: varying along the branch (paper Fig. 7) or constant (Fig. 6).")
@click.option("--surface", type=click.Choice(["linear", "smooth"]), default="smooth", show_default=True,
              help="Planar triangles, or triangles broken at half height following the curvature along the "
              "lines of maximum gradient (paper, 'The Grid from Triangles').")
@click.option("--no-contour-fit", "fit_contours", flag_value=False, default=True,
              help="Keep the TIN's value at every cell centre (default: the cells next to the contours are adjusted "
              "so that the grid, interpolated bilinearly, replicates them).")
@click.option("--no-drainage", "drainage", flag_value=False, default=True,
              help="Keep the closed depressions that sampling the TIN at cell centres makes in valleys narrower than "
              "a cell (default: drained, within the TIN's range over each cell).")
@click.option("--nodata", type=float, default=None, help="Nodata value (default -9999).")
@click.option("--spot-heights", "spots_path", type=click.Path(dir_okay=False), default=None,
              help="Spot heights (points, any OGR format): each is a TIN vertex with its value.")
@click.option("--spot-field", default=None, help="Elevation field of the spot heights (default: detected, or Z).")
@click.option("--spot-layer", default=None, help="Layer of the spot heights (default: the only point layer).")
@click.option("--strict", is_flag=True, help="Refuse (exit 2, located) the contours' repairs that change their lines "
              "(self, overlap, touch, cross) and a spot height that contradicts its face, instead of repairing or "
              "skipping them with a warning.")
@repair_opts
@click.option("--snap-tolerance", type=float, default=None,
              help="Join line ends of one level closer than this, extend ends this close to the frame to it, and "
              "straighten last segments this short perpendicular to it (gdal_contour's border stubs) (default: the "
              "cell size; 0: never).")
@click.option("-j", "--jobs", type=int, default=None,
              help="Threads for the faces and for the grid's kernels (default: all cores).")
@click.option("--memory-limit", default=None, metavar="SIZE",
              help="Memory for the grid's tiles beside the TIN (e.g. 4GB, 512MiB; default: half the RAM): bounds the "
              "tiles in flight on a Dask cluster, and warns when one tile does not fit. A grid larger than one tile "
              "(2048 x 2048) is always computed and written tile by tile; the output does not depend on it.")
@click.option("--tile-size", "tile", type=int, default=None, metavar="CELLS",
              help="Cells a side of the tiles a larger grid is computed in (default 2048). The result depends on it "
              "(the contour fit and the drainage see a tile and 64 cells around it), on nothing else of the run's.")
@click.option("--cog", is_flag=True, help="Write a Cloud-Optimized GeoTIFF (with overviews).")
@click.option("--dask", "dask_local", is_flag=True,
              help="Run the per-face and per-tile tasks on a local Dask cluster (one process per core).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run them on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT).")
@overwrite_opt
@verbosity
@handle_errors
def build(contours, output, field, layer, like, resolution, extent, tin_path, axis_path, interval, spacing,
          axis_heights, surface, fit_contours, drainage, nodata, spots_path, spot_field, spot_layer, strict,
          snap_tolerance, jobs, memory_limit, tile, cog, dask_local, scheduler, offsets_path, offset_step, overwrite,
          verbose, quiet, refuse, repair_tolerance, thin_tolerance):
    """Build a DTM (and optionally its TIN and medial axis) from CONTOURS."""
    setup_logging(verbose, quiet)
    if like is not None and (resolution is not None or extent):
        raise click.UsageError("give either --like or --resolution/--extent, not both")
    if dask_local and scheduler:
        raise click.UsageError("give either --dask or --scheduler, not both")
    if offset_step is not None and offsets_path is None:
        raise click.UsageError("--offset-step needs --offsets")
    limit = parse_bytes(memory_limit) if memory_limit is not None else None
    with contextlib.ExitStack() as stack:
        executor = None
        if dask_local or scheduler:
            from ..parallel import dask_client
            executor = stack.enter_context(dask_client(scheduler, workers=jobs))
        run_build(contours, output, field=field, layer=layer, like=like, resolution=resolution,
                  extent=tuple(extent) if extent else None, tin_path=tin_path, axis_path=axis_path, jobs=jobs,
                  overwrite=overwrite, interval=interval, spacing=spacing, axis_heights=axis_heights, nodata=nodata,
                  surface=surface, fit_contours=fit_contours, drainage=drainage,
                  spots_path=spots_path, spot_field=spot_field, spot_layer=spot_layer, strict=strict,
                  snap_tolerance=snap_tolerance, memory_limit=limit, cog=cog, executor=executor, tile=tile,
                  offsets_path=offsets_path, offset_step=offset_step, refuse=refuse,
                  repair_tolerance=repair_tolerance, thin_tolerance=thin_tolerance)
