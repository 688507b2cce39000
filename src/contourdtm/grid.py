"""The grid from the triangles.

Section "The Grid from Triangles": "The computation of the grid values from
the triangles, if these are considered planar, is a simple operation". Each
cell takes the plane of the triangle that contains its centre (GDAL's
convention: values are for cell centres). The rasterizer is a compiled numba
kernel, parallel over strips of rows; a cell on an edge shared by two
triangles gets the same value from both, and the order in which triangles are
visited is fixed, so the result does not depend on the number of threads.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from affine import Affine

__all__ = ["GridSpec", "Grid", "rasterize", "grid_tin", "spec_from_bounds", "NODATA"]

#: Value of cells no triangle reaches.
NODATA = -9999.0
_STRIP = 32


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
    cols = max(1, int(round((x1 - x0) / r)))
    rows = max(1, int(round((y1 - y0) / r)))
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


@numba.njit(cache=True, parallel=True)
def _raster_kernel(xy, z, tri, order, r0, r1, c0, c1, maxspan, X0, ax, Y0, ey, out):
    rows, cols = out.shape
    nstrip = (rows + _STRIP - 1) // _STRIP
    nt = len(order)
    for s in numba.prange(nstrip):
        R0 = s * _STRIP
        R1 = min(rows, R0 + _STRIP)
        # first triangle whose r0 >= R0 - maxspan (r0 sorted ascending along order)
        lo, hi = 0, nt
        target = R0 - maxspan
        while lo < hi:
            mid = (lo + hi) // 2
            if r0[order[mid]] < target:
                lo = mid + 1
            else:
                hi = mid
        for ii in range(lo, nt):
            t = order[ii]
            if r0[t] >= R1:
                break
            if r1[t] < R0:
                continue
            a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
            x1, y1, x2, y2, x3, y3 = xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1], xy[c, 0], xy[c, 1]
            d = (y2 - y3) * (x1 - x3) + (x3 - x2) * (y1 - y3)
            if d == 0.0:
                continue
            z1, z2, z3 = z[a], z[b], z[c]
            eps = 1e-9
            for i in range(max(r0[t], R0), min(r1[t] + 1, R1)):
                py = Y0 + ey * (i + 0.5)
                for j in range(c0[t], c1[t] + 1):
                    px = X0 + ax * (j + 0.5)
                    l1 = ((y2 - y3) * (px - x3) + (x3 - x2) * (py - y3)) / d
                    l2 = ((y3 - y1) * (px - x3) + (x1 - x3) * (py - y3)) / d
                    l3 = 1.0 - l1 - l2
                    if l1 >= -eps and l2 >= -eps and l3 >= -eps:
                        out[i, j] = l1 * z1 + l2 * z2 + l3 * z3


def rasterize(xy, z, triangles, spec: GridSpec, origin=(0.0, 0.0), out=None) -> np.ndarray:
    """Planar interpolation of a TIN at the cell centres of a grid.

    Parameters
    ----------
    xy : ndarray (n, 2)
        Vertex coordinates, relative to ``origin``.
    z : ndarray (n,)
    triangles : ndarray (m, 3)
    spec : GridSpec
    origin : (float, float)
        What to add to ``xy`` to get map coordinates.
    out : ndarray, optional
        Float array of ``spec.shape`` to fill (default: a new one of NaN).

    Returns
    -------
    ndarray (rows, cols) float64, NaN where no triangle covers a cell centre.
    """
    rows, cols = spec.shape
    if out is None:
        out = np.full((rows, cols), np.nan)
    t = spec.transform
    X0 = t.c - origin[0]
    Y0 = t.f - origin[1]
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    if len(tri) == 0:
        return out
    p = xy[tri]
    xmin, xmax = p[:, :, 0].min(axis=1), p[:, :, 0].max(axis=1)
    ymin, ymax = p[:, :, 1].min(axis=1), p[:, :, 1].max(axis=1)
    c0 = np.ceil((xmin - X0) / t.a - 0.5 - 1e-9)
    c1 = np.floor((xmax - X0) / t.a - 0.5 + 1e-9)
    ra = (ymax - Y0) / t.e - 0.5
    rb = (ymin - Y0) / t.e - 0.5
    r0 = np.ceil(np.minimum(ra, rb) - 1e-9)
    r1 = np.floor(np.maximum(ra, rb) + 1e-9)
    c0 = np.clip(c0, 0, cols - 1).astype(np.int64)
    c1 = np.clip(c1, -1, cols - 1).astype(np.int64)
    r0 = np.clip(r0, 0, rows).astype(np.int64)
    r1 = np.clip(r1, -1, rows - 1).astype(np.int64)
    live = (c1 >= c0) & (r1 >= r0)
    order = np.flatnonzero(live)
    order = order[np.argsort(r0[order], kind="stable")]
    maxspan = int((r1[order] - r0[order]).max()) + 1 if len(order) else 1
    _raster_kernel(xy, np.ascontiguousarray(z, dtype=np.float64), tri, order, r0, r1, c0, c1, maxspan,
                   X0, t.a, Y0, t.e, out)
    return out


def grid_tin(tin, like=None, *, transform=None, shape=None, crs=None, resolution=None, bounds=None) -> Grid:
    """Grid a :class:`~contourdtm.tin.TIN`.

    Give one of: ``like`` (a :class:`GridSpec`, or a path to a raster whose
    CRS, transform and shape are taken), ``transform`` and ``shape``, or
    ``resolution`` (with optional ``bounds``, default the TIN's bounds).

    Returns
    -------
    Grid
    """
    if like is not None:
        if isinstance(like, GridSpec):
            spec = like
        else:
            from .io import read_grid_spec
            spec = read_grid_spec(like)
    elif transform is not None:
        spec = GridSpec(Affine(*tuple(transform)[:6]), tuple(shape), crs if crs is not None else tin.crs)
    elif resolution is not None:
        spec = spec_from_bounds(bounds if bounds is not None else tin.bounds, resolution,
                                crs if crs is not None else tin.crs)
    else:
        raise ValueError("give like=, transform= and shape=, or resolution=")
    vals = rasterize(tin.xy, tin.z, tin.triangles, spec, origin=tin.origin)
    _burn_spots(vals, spec, tin)
    return Grid(values=vals, spec=spec)


def _burn_spots(vals, spec, tin):
    """The cell that holds a spot height takes its value (section "Tops and
    Depressions": the surface is given there), unless a contour passes between
    the spot height and the cell's centre (the centre is then in another face,
    and keeps the TIN's value). A cell holds the TIN's value at its centre
    otherwise: a summit spot height off a cell centre would be shaved by up to
    the slope times half a cell diagonal. Of several spot heights in one
    cell, the one nearest the cell's centre wins."""
    from scipy.spatial import cKDTree

    from .tin import SPOT_VERTEX

    sp = np.flatnonzero(tin.vertex_kind == SPOT_VERTEX)
    if not len(sp):
        return
    xy = tin.xy[sp] + tin.origin
    col, row = ~spec.transform @ (xy[:, 0], xy[:, 1])
    c, r = np.floor(col).astype(np.int64), np.floor(row).astype(np.int64)
    ny, nx = spec.shape
    inside = (r >= 0) & (r < ny) & (c >= 0) & (c < nx)
    centre = np.column_stack(spec.transform @ (c + 0.5, r + 0.5)) - tin.origin
    seg = tin.faces.seg
    if len(seg) and inside.any():
        p, q = tin.faces.points[seg[:, 0]], tin.faces.points[seg[:, 1]]
        ln = np.hypot(*(q - p).T)
        # the map's segments (the long ones are the contours' continuations far beyond it)
        short = np.flatnonzero(ln < 4 * np.hypot(*spec.resolution))
        rad = np.hypot(*(centre - tin.xy[sp]).T).max() + 0.5 * (ln[short].max() if len(short) else 0.0)
        for k, cand in enumerate(cKDTree(0.5 * (p + q)[short]).query_ball_point(tin.xy[sp], rad)):
            j = short[cand]
            if len(j) and _crosses(tin.xy[sp[k]], centre[k], p[j], q[j]).any():
                inside[k] = False
    off = np.hypot(col - c - 0.5, row - r - 0.5)
    order = np.lexsort((sp, -off))  # farthest from the centre first: the nearest writes last
    order = order[inside[order]]
    vals[r[order], c[order]] = tin.z[sp[order]]


def _crosses(a, b, p, q):
    """Whether segment a-b meets segments p-q (touching counts)."""
    def orient(o, u, v):
        return np.sign((u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) -
                       (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0]))

    a, b = np.broadcast_to(a, p.shape), np.broadcast_to(b, p.shape)
    return (orient(a, b, p) * orient(a, b, q) <= 0) & (orient(p, q, a) * orient(p, q, b) <= 0)
