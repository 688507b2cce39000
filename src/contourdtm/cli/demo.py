"""``contourdtm demo``: build the DTM of the small real contour map shipped
with the package (an excerpt of OS Terrain 50, tile SK00)."""
from __future__ import annotations

import logging
import os
from importlib import resources

import click

from .options import handle_errors, overwrite_opt, setup_logging, verbosity

log = logging.getLogger("contourdtm")

#: The excerpt's square (EPSG:27700) and the demo's cell size.
DEMO_EXTENT = (403000.0, 302000.0, 407000.0, 306000.0)
DEMO_RESOLUTION = 10.0


def demo_data_path() -> str:
    return str(resources.files("contourdtm") / "data" / "sk00_excerpt.gpkg")


def render_png(path, grid, contours, title):
    """Hillshade of the DTM with the source contours drawn over it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LightSource

    z = grid.values
    dx, dy = grid.spec.resolution
    ls = LightSource(azdeg=315, altdeg=45)
    zz = np.where(np.isfinite(z), z, np.nanmin(z))
    rgb = ls.shade(zz, cmap=plt.get_cmap("terrain"), vert_exag=3, dx=dx, dy=dy, blend_mode="soft",
                   vmin=np.nanmin(z) - 0.3 * np.ptp(zz), vmax=np.nanmax(z))
    x0, y0, x1, y1 = grid.spec.bounds
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    ax.imshow(rgb, extent=(x0, x1, y0, y1), origin="upper" if grid.spec.transform.e < 0 else "lower")
    for g in contours.geometries():
        xy = np.asarray(g.coords)
        ax.plot(xy[:, 0], xy[:, 1], color="k", lw=0.5)
    ax.set_title(title, fontsize=10)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


@click.command()
@click.option("-o", "--outdir", default="contourdtm-demo", show_default=True, type=click.Path(file_okay=False),
              help="Folder to write into (made if missing).")
@overwrite_opt
@verbosity
@handle_errors
def demo(outdir, overwrite, verbose, quiet):
    """Build the DTM of a small real contour map shipped with the package.

    Data: an excerpt of Ordnance Survey OS Terrain 50 (tile SK00). Contains
    OS data (c) Crown copyright and database right 2013, Open Government
    Licence v3.
    """
    setup_logging(verbose, quiet)
    from ..io import atomic_output, read_contours
    from .build import run_build

    os.makedirs(outdir, exist_ok=True)
    src = demo_data_path()
    dtm, tin_p, axis_p, png = (os.path.join(outdir, n) for n in ("DTM.tif", "tin.gpkg", "axis.gpkg", "DTM.png"))
    tin, grid, written = run_build(src, dtm, layer="contours", resolution=DEMO_RESOLUTION, extent=DEMO_EXTENT,
                                   tin_path=tin_p, axis_path=axis_p, overwrite=overwrite)
    with atomic_output(png, overwrite) as tmp:
        render_png(tmp + ".png", grid, read_contours(src, layer="contours"),
                   "contourdtm demo: OS Terrain 50 SK00 excerpt, 10 m contours, 10 m DTM\n"
                   "Contains OS data © Crown copyright and database right 2013")
        os.replace(tmp + ".png", tmp)
    written.append(png)
    click.echo(f"contourdtm demo: {tin.stats['n_input_vertices']} contour vertices -> "
               f"{tin.stats['n_triangles']} triangles, {grid.spec.shape[1]} x {grid.spec.shape[0]} grid")
    for p in written:
        click.echo(f"wrote {p}")
