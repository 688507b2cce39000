"""``contourdtm check``: what is wrong with a contour map, and where; what ``build`` would repair and
refuse; with ``--fix``, the contours as ``build`` repairs them, written with their repair log."""
from __future__ import annotations

import contextlib
import logging
import sys

import click

from .options import (field_opt, handle_errors, interval_opt, layer_opt, overwrite_opt, repair_kwargs, repair_opts,
                      setup_logging, verbosity)

#: Without ``--resolution`` or ``--like`` the cell that build's tolerances derive from is this fraction of the
#: diagonal of the map's bounds: a map of 1000 x 1000 cells, finer than most DTMs made from contours, so that the
#: repairs stay smaller than any cell they would be built on.
CELL_OF_DIAGONAL = 1e-3


@click.command()
@click.argument("contours", type=click.Path(dir_okay=False))
@field_opt
@layer_opt
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Write the problems as points to this file, in the vector format the extension names "
                   "(.gpkg, .shp, .geojson, ...).")
@click.option("--fix", "fix", type=click.Path(dir_okay=False), default=None, metavar="OUT",
              help="Repair the contours as build does and write them to OUT, in the vector format the extension "
              "names: LineStrings with the level (in the input's elevation field, or ELEV) and source_fid; and the "
              "repair log as points (kind, feature, other_feature, level, change, message), the layer 'repairs' of "
              "a .gpkg or .sqlite, else the file NAME_repairs.EXT beside OUT. Exit 0 when written, 2 when build would "
              "refuse the map (nothing written).")
@click.option("--like", type=click.Path(dir_okay=False), default=None,
              help="The grid build would be given: the tolerances derive from this raster's cell, the frame is "
              "its extent.")
@click.option("--resolution", type=float, default=None,
              help="The cell build would be given (CRS units; default: a thousandth of the diagonal of the "
              "contours' bounds): the tolerances derive from it.")
@click.option("--snap-tolerance", type=float, default=None,
              help="Line ends of one level closer than this are a gap, and build snaps them (default: 0 for the "
              "problems listed, the cell for the repairs).")
@repair_opts
@click.option("--strict", is_flag=True, help="Refuse the repairs that change the lines (self, overlap, touch, "
              "cross), as build --strict does.")
@interval_opt
@overwrite_opt
@verbosity
@handle_errors
def check(contours, field, layer, output, fix, like, resolution, snap_tolerance, refuse, repair_tolerance,
          thin_tolerance, strict, interval, overwrite, verbose, quiet):
    """Check CONTOURS: contours that cross or touch, self-intersections,
    duplicates, gaps, dangling ends, levels off the interval; and what build
    would repair (one line per repair) and refuse.

    Build's tolerances derive from the cell of --resolution or --like, as in
    build; without them, from a cell of a thousandth of the map's diagonal.

    Exit status 0 when clean, 1 when problems or repairs were found, 2 for
    unusable input. With --fix OUT: the repaired contours written, exit 0; 2
    when build would refuse them.
    """
    setup_logging(verbose, quiet)
    if fix is not None and output is not None:
        raise click.UsageError("give --fix (the repaired contours) or -o (the problems), not both")
    if like is not None and resolution is not None:
        raise click.UsageError("give either --like or --resolution, not both")
    import numpy as np
    import shapely

    from .. import io
    from ..checks import FATAL, check_contours, check_faces
    from ..errors import InputError
    from ..pipeline import default_spacing, map_faces, prepare_contours
    from ..repair import classes_of

    if output is not None:
        io.check_output(output, overwrite)
        io.vector_format(output)
    if fix is not None:  # refused before any work, as build refuses its outputs
        io.check_output(fix, overwrite)
        io.check_output(io.repairs_path(fix), overwrite)
    cs = io.read_contours(contours, field=field, layer=layer)
    frame, cell, why = _grid(cs, like, resolution)
    kw = repair_kwargs(cell, snap_tolerance=snap_tolerance, repair_tolerance=repair_tolerance,
                       thin_tolerance=thin_tolerance, strict=strict, refuse=refuse)
    if not quiet:
        click.echo(f"cell {cell:g} ({why}): snap tolerance {kw['snap_tolerance']:g}, repair tolerance "
                   f"{kw['repair_tolerance']:g}, thin tolerance {kw['thin_tolerance']:g}", err=True)

    if fix is not None:
        name = io.contour_field(contours, field=field, layer=layer) or "ELEV"
        fixed = prepare_contours(cs, frame, interval=interval, **kw)  # a refusal: exit 2, nothing written
        written = io.write_repaired(fix, fixed, field=name, overwrite=overwrite)
        if not quiet:  # each repair was logged as it was made (a warning); the count by class, as build says it
            for k, v in classes_of(fixed.log).items():
                click.echo(f"repaired: {k}: {v}", err=True)
            click.echo(f"wrote {fixed.n_lines} lines to {written[0]}, {len(fixed.log)} repairs to "
                       + (f"{written[1]}" if len(written) > 1 else f"its layer {io.REPAIRS_LAYER!r}"), err=True)
        return

    problems = check_contours(cs, snap_tolerance=0.0 if snap_tolerance is None else snap_tolerance,
                              interval=interval)
    if not any(p.kind in FATAL for p in problems):  # the faces can be made: check their levels
        x0, y0, x1, y1 = cs.bounds()
        ox, oy = cs.origin
        # the faces do not depend on the spacing (every contour segment is an edge): at least a thousandth
        # of the map, or a map of tiny rings (a median segment of 1e-3 m) samples its long lines a million times
        faces = map_faces(cs, (x0 - ox, y0 - oy, x1 - ox, y1 - oy),
                          default_spacing(cs, 1e-3 * float(np.hypot(x1 - x0, y1 - y0))))
        problems += check_faces(cs, faces, interval=interval)
    for k, v in cs.repairs.items():
        click.echo(f"repairable: {k}: {v}", err=True)
    for p in problems:
        click.echo(str(p))
    if output is not None:
        geoms = shapely.points(np.array([[p.x, p.y] for p in problems]).reshape(-1, 2))
        fields = [np.array([p.kind for p in problems], dtype=object),
                  np.array([p.fid for p in problems], dtype=np.int64),
                  np.array([-1 if p.other is None else p.other for p in problems], dtype=np.int64),
                  np.array([p.level for p in problems], dtype=np.float64),
                  np.array([p.message for p in problems], dtype=object)]
        io.write_points(output, geoms, fields, ["kind", "feature", "other_feature", "level", "message"], cs.crs,
                        overwrite=overwrite)

    # what build would do: its repairs with every class allowed, so that all those it would refuse are
    # listed, not only the first (build stops there)
    refused_classes = set(kw.pop("refuse"))
    refusal = None
    with _muted(not verbose):  # each repair is listed below: not logged as well
        try:
            records = prepare_contours(cs, frame, interval=interval, refuse=(), **kw).log
        except InputError as e:  # a contradiction no repair mends: build stops at the first
            records, refusal = (), str(e)
    refused = [r for r in records if r.kind in refused_classes]
    for r in records:
        click.echo(f"{'refused' if r.kind in refused_classes else 'repairable'} {r}", err=True)
    if refusal is not None:
        click.echo(f"refused: {refusal}", err=True)
        click.echo("build would refuse the map (its repairs are not listed: build stops at the refusal)",
                   err=True)
    elif records:
        repaired = [r for r in records if r.kind not in refused_classes]
        say = [f"{what} {len(rs)} ({_count(classes_of(rs))})" for what, rs in (("repair", repaired),
                                                                              ("refuse", refused)) if rs]
        click.echo("build would " + " and ".join(say), err=True)
    click.echo(f"{len(problems)} problems in {cs.n_lines} lines" if problems or records or refusal
               else f"clean: {cs.n_lines} lines", err=True)
    sys.exit(1 if problems or records or refusal else 0)


def _grid(cs, like, resolution):
    """The frame build would be given, its cell, and where the cell came from."""
    import numpy as np

    from ..errors import InputError
    from ..gridspec import spec_from_bounds
    from ..pipeline import like_spec

    if like is not None:
        spec = like_spec(like, cs.crs)
        return spec.bounds, min(spec.resolution), f"--like {like}"
    if resolution is not None:
        if not resolution > 0:
            raise InputError(f"--resolution must be positive, not {resolution:g}")
        return spec_from_bounds(cs.bounds(), resolution, cs.crs).bounds, float(resolution), "--resolution"
    x0, y0, x1, y1 = frame = cs.bounds()
    return frame, CELL_OF_DIAGONAL * float(np.hypot(x1 - x0, y1 - y0)), (
        "a thousandth of the map's diagonal; --resolution or --like sets it")


def _count(by_class):
    return ", ".join(f"{k} {v}" for k, v in by_class.items())


@contextlib.contextmanager
def _muted(on):
    """The package's warnings held back (its errors still said) while ``on``."""
    lg = logging.getLogger("contourdtm")
    old = lg.level
    if on:
        lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        lg.setLevel(old)
