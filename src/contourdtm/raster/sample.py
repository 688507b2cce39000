"""The TIN sampled on the grid: its value at each cell centre (:func:`rasterize`), and its extremes
over each cell's square (:func:`footprint_range`), section "The Grid from Triangles".

The functions and their compiled kernels, and the rules they follow, are in
:mod:`contourdtm._rasterize`, in the bottom layer: :mod:`contourdtm.heights`, below the raster stage,
rasterises with :func:`rasterize` too. This module, the raster stage's, re-exports their names.
"""
from __future__ import annotations

from .._rasterize import (CENTRE_EPS, breaks_array, centre_window, footprint_range, rasterize, rasterize_strips,
                          strip_order)

__all__ = ["rasterize", "footprint_range", "strip_order", "breaks_array", "rasterize_strips", "centre_window",
           "CENTRE_EPS"]
