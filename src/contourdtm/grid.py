"""The grid from the triangles: the names this module had, from where they now live.

The raster stage is the package :mod:`contourdtm.raster` (sampling, cell
ranges, the contour fit, drainage, tiles), and the grid's data types are in
:mod:`contourdtm.gridspec`. This module keeps ``from contourdtm.grid import
grid_tin, GridSpec`` and the rest working:

| name | where it lives |
|---|---|
| `GridSpec`, `Grid`, `spec_from_bounds`, `NODATA` | :mod:`contourdtm.gridspec` |
| `rasterize` | :mod:`contourdtm.raster.sample` |
| `cell_range` | :mod:`contourdtm.raster.ranges` |
| `fit_to_contours`, `FIT_DAMP` and the fit's other bounds | :mod:`contourdtm.raster.fit` |
| `enforce_drainage` | :mod:`contourdtm.raster.drainage` |
| `grid_tin` | :mod:`contourdtm.raster.gridding`, with a raster's path as ``like`` read here |

The constants are read where they live: to change one (e.g. ``FIT_DUAL_PAIRS``),
set it on :mod:`contourdtm.raster.fit`.
"""
from __future__ import annotations

from typing import Any

from .gridspec import NODATA, Grid, GridSpec, spec_from_bounds
from .io import read_grid_spec
from .raster import gridding
from .raster.drainage import enforce_drainage
from .raster.fit import FIT_CG_MAXITER, FIT_CG_RTOL, FIT_DAMP, FIT_DUAL_PAIRS, fit_to_contours
from .raster.ranges import cell_range
from .raster.sample import rasterize
from .tin import register_gridder

__all__ = ["GridSpec", "Grid", "rasterize", "grid_tin", "spec_from_bounds", "enforce_drainage", "fit_to_contours",
           "cell_range", "NODATA", "FIT_DAMP", "FIT_DUAL_PAIRS", "FIT_CG_RTOL", "FIT_CG_MAXITER"]


@register_gridder
def grid_tin(tin, like: Any = None, *, transform: Any = None, shape: tuple[int, int] | None = None, crs: Any = None,
             resolution: float | None = None, bounds: Any = None, fit_contours: bool = True,
             drainage: bool = True) -> Grid:
    """Grid a :class:`~contourdtm.tin.TIN`: :func:`contourdtm.raster.gridding.grid_tin`, whose
    ``like`` may also be a path to a raster whose CRS, transform and shape are taken
    (:func:`contourdtm.io.read_grid_spec`).

    Give one of: ``like`` (a :class:`GridSpec`, or a path to a raster),
    ``transform`` and ``shape``, or ``resolution`` (with optional ``bounds``,
    default the TIN's bounds).

    Parameters
    ----------
    tin : TIN
    like : GridSpec or path, optional
    transform, shape, crs, resolution, bounds, fit_contours, drainage
        As for :func:`contourdtm.raster.gridding.grid_tin`.

    Returns
    -------
    Grid

    Raises
    ------
    InputError
        ``like`` is a path GDAL cannot read as a raster.
    """
    if like is not None and not isinstance(like, GridSpec):
        like = read_grid_spec(like)
    return gridding.grid_tin(tin, like, transform=transform, shape=shape, crs=crs, resolution=resolution,
                             bounds=bounds, fit_contours=fit_contours, drainage=drainage)
