"""``contourdtm check``: what is wrong with a contour map, and where."""
from __future__ import annotations

import sys

import click

from .options import field_opt, handle_errors, interval_opt, layer_opt, overwrite_opt, setup_logging, verbosity


@click.command()
@click.argument("contours", type=click.Path(dir_okay=False))
@field_opt
@layer_opt
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Write the problems as points to this file, in the vector format the extension names "
                   "(.gpkg, .shp, .geojson, ...).")
@click.option("--snap-tolerance", type=float, default=0.0, show_default=True,
              help="Line ends of one level closer than this are a gap.")
@interval_opt
@overwrite_opt
@verbosity
@handle_errors
def check(contours, field, layer, output, snap_tolerance, interval, overwrite, verbose, quiet):
    """Check CONTOURS: contours that cross or touch, self-intersections,
    duplicates, gaps, dangling ends, levels off the interval.

    Exit status 0 when clean, 1 when problems were found, 2 for unusable input.
    """
    setup_logging(verbose, quiet)
    import numpy as np
    import shapely

    from .. import io
    from ..checks import FATAL, check_contours, check_faces
    from ..pipeline import default_spacing, map_faces

    if output is not None:
        io.check_output(output, overwrite)
        io.vector_format(output)
    cs = io.read_contours(contours, field=field, layer=layer)
    problems = check_contours(cs, snap_tolerance=snap_tolerance, interval=interval)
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
    click.echo(f"{len(problems)} problems in {cs.n_lines} lines" if problems else f"clean: {cs.n_lines} lines",
               err=True)
    sys.exit(1 if problems else 0)
