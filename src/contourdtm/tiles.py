"""The grid, tile by tile: the names this module had, from :mod:`contourdtm.raster.tiles`, where they
now live (``from contourdtm.tiles import grid_tiles`` keeps working)."""
from __future__ import annotations

from .raster.tiles import BYTES_PER_CELL, HALO, TILE, grid_tiles, tile_bytes, tile_windows, window_tin

__all__ = ["TILE", "HALO", "tile_windows", "window_tin", "grid_tiles", "tile_bytes", "BYTES_PER_CELL"]
