"""A :class:`~contourdtm.gridspec.Grid` as an xarray DataArray georeferenced by rioxarray.

The optional extra ``xarray`` (``pip install 'contourdtm[xarray]'``) brings
xarray and rioxarray; they are imported when :func:`to_xarray` is called, not
with the package. The conversion itself is the method
:meth:`~contourdtm.gridspec.Grid.to_xarray` of the data type,
which imports no module above it; this function is its public name.

Conventions (those of rioxarray, and of the GeoTIFF :func:`contourdtm.io.write_geotiff`
writes): dimensions ``("y", "x")``, coordinates at the cell centres (GDAL's
convention: a grid value is the DTM at its cell's centre), rows from the
grid's first (the top of a north-up grid) down; the CRS and the affine
transform in the ``spatial_ref`` coordinate (``rio.write_crs``,
``rio.write_transform``), so ``da.rio.transform()`` is the grid's transform
exactly; cells no triangle reaches are NaN, declared as the nodata value
(``_FillValue`` NaN, ``rio.write_nodata``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from .gridspec import Grid

if TYPE_CHECKING:
    import xarray

__all__ = ["to_xarray"]


def to_xarray(grid: Grid, *, name: str = "elevation", long_name: str = "elevation",
              units: str | None = None) -> xarray.DataArray:
    """The grid as a georeferenced :class:`xarray.DataArray`.

    Parameters
    ----------
    grid : Grid
        A gridded DTM (:func:`contourdtm.build`, :meth:`contourdtm.TIN.grid`).
    name, long_name : str
        The DataArray's name and its ``long_name`` attribute.
    units : str, optional
        The ``units`` attribute of the elevations. Default: the unit of the
        vertical part of the grid's CRS when it is a compound CRS (e.g.
        ``EPSG:27700+5701``: ``"m"``); otherwise none is set, since contour
        levels carry no unit of their own.

    Returns
    -------
    xarray.DataArray
        float64, dimensions ``("y", "x")`` with coordinates at cell centres,
        the grid's CRS and transform (``da.rio.crs``, ``da.rio.transform()``),
        nodata NaN. ``da.rio.to_raster(path)`` writes it as a GeoTIFF.

    Examples
    --------
    >>> import numpy as np
    >>> from affine import Affine
    >>> from contourdtm import Grid, GridSpec
    >>> grid = Grid(np.arange(6.0).reshape(2, 3), GridSpec(Affine(10, 0, 500000, 0, -10, 200020), (2, 3), "EPSG:27700"))
    >>> da = to_xarray(grid, units="m")
    >>> da.x.values.tolist(), da.y.values.tolist()
    ([500005.0, 500015.0, 500025.0], [200015.0, 200005.0])
    >>> da.rio.crs.to_epsg(), da.rio.transform() == grid.transform
    (27700, True)
    """
    return grid.to_xarray(name=name, long_name=long_name, units=units)
