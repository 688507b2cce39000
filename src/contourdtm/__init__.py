"""contourdtm: contour lines to a medial-axis TIN and a gridded DTM.

The method of A. H. J. Christensen, *Fitting a Triangulation to Contour
Lines*: between two adjacent contours the terrain is a ruled surface; the
Medial Axis of each region between contours carries pointers to its nearest
contour points, gets elevations (main lines: the mean of their two contours;
branches: varying along the branch), and contour points are triangulated
against axis points, so that no triangle crosses a contour and none has its
three vertices on one contour. The grid is computed from the triangles.

Pipeline (one module per stage): :mod:`~contourdtm.contours` ->
:mod:`~contourdtm.faces` -> :mod:`~contourdtm.axis` ->
:mod:`~contourdtm.heights` -> :mod:`~contourdtm.tin` -> :mod:`~contourdtm.raster`;
spot heights in :mod:`~contourdtm.spots`; I/O in :mod:`~contourdtm.io`.
From contours (a file's, shapely lines, a GeoDataFrame) to the grid in one
call: :func:`~contourdtm.pipeline.build`; the grid as an xarray DataArray:
:func:`~contourdtm.xr.to_xarray`.
"""
from ._version import __version__
from .contours import ContourSet, detect_interval, from_lines
from .errors import ContourDTMError, InputError
from .grid import grid_tin
from .gridspec import Grid, GridSpec, spec_from_bounds
from .pipeline import build, build_tin
from .raster.sample import rasterize
from .spots import SpotHeights
from .spots import from_points as spot_heights
from .tin import TIN
from .xr import to_xarray

__all__ = ["ContourSet", "from_lines", "detect_interval", "build", "build_tin", "TIN", "Grid", "GridSpec", "grid_tin",
           "rasterize", "spec_from_bounds", "read_contours", "read_spot_heights", "read_grid_spec", "write_geotiff",
           "write_tin", "write_axis", "SpotHeights", "spot_heights", "InputError", "ContourDTMError", "to_xarray",
           "__version__"]


def __getattr__(name):  # I/O needs GDAL; import it on first use
    if name in ("read_contours", "read_spot_heights", "read_grid_spec", "write_geotiff", "write_tin", "write_axis"):
        from . import io
        return getattr(io, name)
    raise AttributeError(name)
