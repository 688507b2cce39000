"""One window of the grid, computed whole: the TIN sampled, fitted to the contours, spots burnt in, drained.

:func:`grid_whole` is what :func:`contourdtm.raster.gridding.grid_tin` computes
for a grid of one tile, and what :mod:`contourdtm.raster.tiles` computes for
each tile's window. It is in two parts, :func:`sampled` (parallel kernels, and
the contour fit's solve in a thread beside the cell ranges) and
:func:`drained` (serial kernels that let the GIL go), so that the tiles can run
one tile's drainage beside the next one's first part.
"""
from __future__ import annotations

import numpy as np

from ..gridspec import Grid, GridSpec
from .burn import burn_spots
from .drainage import enforce_drainage
from .fit import FIT_TOLERANCE, fit_changes, with_changes
from .ranges import cell_range
from .sample import breaks_array, rasterize_strips, strip_order

__all__ = ["grid_whole", "sampled", "drained", "fit_tolerance"]


def grid_whole(tin, spec: GridSpec, fit_contours: bool = True, drainage: bool = True, damp: float | None = None
               ) -> Grid:
    """:func:`contourdtm.raster.gridding.grid_tin` of one window, computed whole.

    Parameters
    ----------
    tin : TIN
        The TIN, or the part of it that reaches the window
        (:func:`contourdtm.raster.tiles.window_tin`).
    spec : GridSpec
        The window.
    fit_contours, drainage : bool
        As for :func:`contourdtm.raster.gridding.grid_tin`.
    damp : float, optional
        The contour fit's damping (default: chosen on this window,
        :func:`contourdtm.raster.fit.fit_damping`).

    Returns
    -------
    Grid
    """
    return drained(tin, *sampled(tin, spec, fit_contours, drainage, damp), drainage)


def drained(tin, grid: Grid, ranges, drainage: bool = True) -> Grid:
    """The second part of :func:`grid_whole`: the drainage, of serial kernels that let the GIL go
    (:func:`contourdtm.raster.tiles.grid_tiles` runs it beside the next tile's first part).

    Parameters
    ----------
    tin : TIN
        As for :func:`grid_whole` (its vertices and spot heights are read).
    grid, ranges
        What :func:`sampled` returns.
    drainage : bool
        False: ``grid`` as it is.

    Returns
    -------
    Grid
    """
    return enforce_drainage(grid, tin, ranges=ranges) if drainage else grid


def fit_tolerance(tin) -> float | None:
    """The robust contour fit's scale for this TIN: :data:`FIT_TOLERANCE` of its contour interval
    (None without one: least squares)."""
    iv = float(tin.stats.get("interval", np.nan))
    return FIT_TOLERANCE * iv if np.isfinite(iv) and iv > 0 else None


def sampled(tin, spec: GridSpec, fit_contours: bool = True, drainage: bool = True, damp: float | None = None):
    """The first part of :func:`grid_whole`: the TIN sampled at the cell centres, fitted to the
    contours, with the spots burnt in.

    Parameters
    ----------
    tin, spec, fit_contours, drainage, damp
        As for :func:`grid_whole`.

    Returns
    -------
    (Grid, tuple or None)
        The grid, and the cell ranges (:func:`contourdtm.raster.ranges.cell_range`; None without
        the fit and the drainage).
    """
    import concurrent.futures

    xy = np.ascontiguousarray(tin.xy, dtype=np.float64)
    tri = np.ascontiguousarray(tin.triangles, dtype=np.int64)
    t = spec.transform
    X0, Y0 = t.c - tin.origin[0], t.f - tin.origin[1]
    strips = strip_order(xy, tri, Y0, t.e, spec.shape[0])  # one order for the rasterizer and the footprints
    vals = rasterize_strips(xy, tin.z, tri, breaks_array(tin.breaks, len(tri)), X0, t.a, Y0, t.e,
                            np.full(spec.shape, np.nan), strips)
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        # the fit's solve (serial, the GIL let go) beside the cell ranges (the kernels let it go too)
        n = tin.n_input
        fit = ex.submit(fit_changes, vals, spec, tin.xy[:n] + tin.origin, tin.z[:n], damp,
                        fit_tolerance(tin)) if fit_contours else None
        ranges = cell_range(tin, spec, strips=strips) if (fit_contours or drainage) else None
        if fit is not None:
            vals = with_changes(vals, *fit.result(), bounds=ranges[:2])
    burn_spots(vals, spec, tin)
    return Grid(values=vals, spec=spec), ranges
