"""``contourdtm contours``: contour lines derived from a DTM, as ``gdal_contour`` derives them."""
from __future__ import annotations

import logging
import os

import click

from .options import handle_errors, overwrite_opt, setup_logging, verbosity

log = logging.getLogger("contourdtm")


def read_band(path, band=1, nodata=None):
    """One band of a raster as float64, its nodata value (``nodata`` if
    given, else the band's), transform and CRS."""
    import numpy as np
    import rasterio
    from rasterio.errors import RasterioIOError

    from ..errors import InputError

    p = os.fspath(path)
    if not os.path.exists(p):
        raise InputError(f"{p}: no such raster")
    try:
        with rasterio.open(p) as ds:
            if not 1 <= band <= ds.count:
                raise InputError(f"{p}: no band {band} (the raster has {ds.count})")
            values = ds.read(band).astype(np.float64)
            nd = ds.nodatavals[band - 1] if nodata is None else nodata
            return values, nd, ds.transform, ds.crs
    except RasterioIOError as e:
        raise InputError(f"{p}: not a raster GDAL can read ({str(e).splitlines()[0]})") from None


def _levels(texts):
    """``-fl`` values: each a number or a comma- or space-separated list."""
    from ..errors import InputError

    out = []
    for t in texts:
        for v in t.replace(",", " ").split():
            try:
                out.append(float(v))
            except ValueError:
                raise InputError(f"-fl {t!r}: not a number ({v!r})") from None
    return out


@click.command()
@click.argument("dtm", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Lines to write; the format is the extension's (.gpkg, .shp, .geojson, .fgb, ...).")
@click.option("-i", "--interval", type=float, default=None, help="Elevation interval between contours.")
@click.option("-off", "--offset", type=float, default=0.0, show_default=True,
              help="Levels are OFFSET + k x INTERVAL.")
@click.option("-fl", "--fixed-levels", "fixed", multiple=True, metavar="LEVELS",
              help="Contour these levels instead (repeat, or separate by commas: -fl 100,150,200).")
@click.option("-a", "--attribute", default="ELEV", show_default=True, help="Name of the level attribute.")
@click.option("-b", "--band", type=int, default=1, show_default=True, help="Band of the raster.")
@click.option("-snodata", "--src-nodata", "nodata", type=float, default=None,
              help="Cells with this value are nodata (default: the band's nodata value).")
@click.option("-nln", "--layer", default=None, help="Layer name (default: the output's name without extension).")
@overwrite_opt
@verbosity
@handle_errors
def contours(dtm, output, interval, offset, fixed, attribute, band, nodata, layer, overwrite, verbose, quiet):
    """Derive contour lines from DTM (any raster GDAL reads), as gdal_contour does.

    Values are at cell centres; the lines are straight within each square of
    four cell centres (linear interpolation along its sides) and go on to the
    edge of the raster and of nodata cells. LineStrings in the raster's CRS,
    with an ID and the level (-a). Give -i (with -off) or -fl.
    """
    setup_logging(verbose, quiet)
    import numpy as np

    from .. import io
    from ..derive import contour_lines
    from ..errors import InputError

    if (interval is None) == (not fixed):
        raise click.UsageError("give the levels: -i INTERVAL [-off OFFSET], or -fl LEVELS (not both)")
    if attribute.upper() == "ID":
        raise click.BadParameter("ID is the lines' identifier; name the level otherwise", param_hint="-a")
    fixed = _levels(fixed) if fixed else None
    io.check_output(output, overwrite)
    io.vector_format(output)  # an unknown extension stops before the work
    values, nd, transform, crs = read_band(dtm, band, nodata)
    try:
        lines, levels = contour_lines(values, transform, interval=interval, offset=offset, levels=fixed, nodata=nd)
    except InputError as e:
        raise InputError(f"{dtm}: {e}") from None
    io.write_vector(output, lines, [np.arange(len(lines), dtype=np.int64), levels], ["ID", attribute], crs,
                    "LineString", layer=layer, overwrite=overwrite)
    if len(lines):
        log.info("wrote %s: %d lines at %d levels", output, len(lines), len(np.unique(levels)))
    else:
        log.warning("%s: no contour line (the levels cross no square of cell centres); %s has none", dtm, output)
