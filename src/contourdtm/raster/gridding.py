"""A TIN to a Grid: the grid's specification, then the grid whole or tile by tile.

:func:`grid_tin` is the raster stage's entry point: each cell takes the TIN at its centre
(:mod:`~contourdtm.raster.sample`), the cells next to the contours are fitted to
them (:mod:`~contourdtm.raster.fit`), spot heights are burnt in
(:mod:`~contourdtm.raster.burn`) and the closed depressions that sampling makes
are drained (:mod:`~contourdtm.raster.drainage`), every change within the cell's
range (:mod:`~contourdtm.raster.ranges`); a grid larger than a tile is computed
tile by tile (:mod:`~contourdtm.raster.tiles`).

The stage reads no file: ``like`` is a :class:`~contourdtm.gridspec.GridSpec`
here. :func:`contourdtm.grid_tin` (that is, :func:`contourdtm.grid.grid_tin`)
and :meth:`contourdtm.tin.TIN.grid` also take a raster's path, which they read
with :func:`contourdtm.io.read_grid_spec`.
"""
from __future__ import annotations

import numpy as np
from affine import Affine

from ..gridspec import Grid, GridSpec, spec_from_bounds
from .tiles import TILE, grid_tiles
from .window import grid_whole

__all__ = ["grid_tin"]


def grid_tin(tin, like=None, *, transform=None, shape=None, crs=None, resolution=None, bounds=None,
             fit_contours=True, drainage=True) -> Grid:
    """Grid a :class:`~contourdtm.tin.TIN`.

    Give one of: ``like`` (a :class:`GridSpec`), ``transform`` and ``shape``,
    or ``resolution`` (with optional ``bounds``, default the TIN's bounds).
    For a raster's path as ``like``, call :func:`contourdtm.grid.grid_tin`.

    Each cell takes the TIN at its centre; then, by default, the cells next
    to the contours are adjusted so that the grid replicates them
    (:func:`contourdtm.raster.fit.fit_to_contours`), spot heights are burnt
    in, and the closed depressions that sampling makes are drained
    (:func:`contourdtm.raster.drainage.enforce_drainage`). Every change keeps
    a cell within the range of the TIN over the cell's square and within the
    levels of its face (:func:`contourdtm.raster.ranges.cell_range`).

    A grid larger than :data:`contourdtm.raster.tiles.TILE` cells a side is
    computed tile by tile (:func:`contourdtm.raster.tiles.grid_tiles`, which
    also yields the tiles one by one, for a writer) and assembled here.

    Parameters
    ----------
    tin : TIN
    like : GridSpec, optional
    transform : Affine or sequence of 6 floats, optional
        With ``shape``: the grid's transform.
    shape : (int, int), optional
    crs : optional
        The grid's CRS with ``transform`` or ``resolution`` (default: the
        TIN's).
    resolution : float, optional
        The cell size of a north-up grid over ``bounds``, its edges snapped
        outward to multiples of it (:func:`contourdtm.gridspec.spec_from_bounds`).
    bounds : (xmin, ymin, xmax, ymax), optional
    fit_contours, drainage : bool
        The two adjustments (both off: the TIN sampled at cell centres).

    Returns
    -------
    Grid

    Raises
    ------
    TypeError
        ``like`` is not a GridSpec.
    ValueError
        No grid given.
    """
    if like is not None:
        if not isinstance(like, GridSpec):
            raise TypeError(f"like= must be a GridSpec here, not {type(like).__name__}; for a raster's path call "
                            "contourdtm.grid_tin, or read it with contourdtm.io.read_grid_spec")
        spec = like
    elif transform is not None:
        spec = GridSpec(Affine(*tuple(transform)[:6]), tuple(shape), crs if crs is not None else tin.crs)
    elif resolution is not None:
        spec = spec_from_bounds(bounds if bounds is not None else tin.bounds, resolution,
                                crs if crs is not None else tin.crs)
    else:
        raise ValueError("give like=, transform= and shape=, or resolution=")
    if max(spec.shape) <= TILE:
        return grid_whole(tin, spec, fit_contours, drainage)
    vals = np.empty(spec.shape)
    for (r, c, nr, nc), v in grid_tiles(tin, spec, fit_contours=fit_contours, drainage=drainage):
        vals[r:r + nr, c:c + nc] = v
    return Grid(values=vals, spec=spec)
