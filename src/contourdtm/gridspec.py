"""The grid's data types: :class:`GridSpec` (where the cells are) and :class:`Grid` (a gridded DTM).

At the bottom of the package's layers, beside the other data types: every stage, the
edges (:mod:`contourdtm.io`, :mod:`contourdtm.xr`) and the checks
(:mod:`contourdtm.qc`) import them without importing a stage. GDAL's
conventions: a grid value is the DTM at its cell's centre; a north-up grid has a
negative cell height.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from affine import Affine

if TYPE_CHECKING:
    import xarray

__all__ = ["GridSpec", "Grid", "spec_from_bounds", "NODATA"]

#: Value of cells no triangle reaches.
NODATA = -9999.0


@dataclass(frozen=True)
class GridSpec:
    """Georeferencing of a grid: affine transform (no rotation), shape, CRS."""

    transform: Affine
    shape: tuple
    crs: object = None

    def __post_init__(self):
        t = self.transform
        if t.b != 0 or t.d != 0:
            raise ValueError("rotated or sheared grids are not supported")
        if t.a <= 0 or t.e == 0:
            raise ValueError("the grid transform must have a positive cell width and a non-zero cell height")
        if len(self.shape) != 2 or min(self.shape) < 1:
            raise ValueError(f"bad grid shape {self.shape}")

    @property
    def bounds(self):
        """(xmin, ymin, xmax, ymax) of the cell edges."""
        t = self.transform
        rows, cols = self.shape
        x0, x1 = t.c, t.c + t.a * cols
        y0, y1 = t.f, t.f + t.e * rows
        return min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)

    @property
    def resolution(self):
        return abs(self.transform.a), abs(self.transform.e)

    def centres(self):
        """x of the column centres, y of the row centres."""
        t = self.transform
        rows, cols = self.shape
        return t.c + t.a * (np.arange(cols) + 0.5), t.f + t.e * (np.arange(rows) + 0.5)


def spec_from_bounds(bounds, resolution, crs=None) -> GridSpec:
    """A north-up grid of square cells ``resolution`` wide covering ``bounds``,
    with its edges snapped outward to multiples of the resolution (as
    ``gdal_rasterize -tap`` does)."""
    r = float(resolution)
    if not r > 0:
        raise ValueError("the resolution must be positive")
    xmin, ymin, xmax, ymax = bounds
    x0 = np.floor(xmin / r) * r
    y0 = np.floor(ymin / r) * r
    x1 = np.ceil(xmax / r) * r
    y1 = np.ceil(ymax / r) * r
    x0, y1 = (x0 - r if x0 > xmin else x0), (y1 + r if y1 < ymax else y1)  # a quotient rounded the wrong way
    cols = max(1, int(round((x1 - x0) / r)))
    rows = max(1, int(round((y1 - y0) / r)))
    cols += int(x0 + r * cols < xmax)  # the edges as GridSpec.bounds computes them cover the bounds
    rows += int(y1 - r * rows > ymin)
    return GridSpec(Affine(r, 0.0, x0, 0.0, -r, y1), (rows, cols), crs)


@dataclass(frozen=True)
class Grid:
    """A gridded DTM: values with their georeferencing (NaN where no triangle)."""

    values: np.ndarray
    spec: GridSpec

    @property
    def transform(self):
        return self.spec.transform

    @property
    def crs(self):
        return self.spec.crs

    def to_xarray(self, *, name: str = "elevation", long_name: str = "elevation",
                  units: str | None = None) -> xarray.DataArray:
        """The grid as a georeferenced xarray DataArray: :func:`contourdtm.xr.to_xarray`, whose
        conventions it follows (needs the ``xarray`` extra)."""
        import rioxarray  # noqa: F401  (registers the .rio accessor)
        import xarray

        xs, ys = self.spec.centres()
        attrs = {"long_name": long_name}
        units = units if units is not None else _vertical_units(self.crs)
        if units is not None:
            attrs["units"] = units
        da = xarray.DataArray(np.asarray(self.values, dtype=np.float64), coords={"y": ys, "x": xs},
                              dims=("y", "x"), name=name, attrs=attrs)
        if self.crs is not None:
            da = da.rio.write_crs(self.crs)
            da = da.rio.write_coordinate_system()
        da = da.rio.write_transform(self.transform)
        return da.rio.write_nodata(np.nan, encoded=False)


def _vertical_units(crs) -> str | None:
    """The unit of the vertical axis of a compound CRS ("m" for metres), or None."""
    if crs is None:
        return None
    from pyproj import CRS

    try:
        c = CRS.from_user_input(crs)
    except Exception:  # noqa: BLE001 (anything pyproj cannot read has no known units)
        return None
    for sub in c.sub_crs_list:
        if sub.is_vertical and sub.axis_info:
            unit = sub.axis_info[0].unit_name
            return {"metre": "m", "foot": "ft", "US survey foot": "US_survey_foot"}.get(unit, unit)
    return None
