"""Spot heights burnt into the grid.

Section "Tops and Depressions": the surface is given at a spot height, so the
cell that holds one takes its value (:func:`burn_spots`), and the drainage
keeps it (:func:`spot_cells`).
"""
from __future__ import annotations

import numpy as np

from ..gridspec import GridSpec
from ..tin import SPOT_VERTEX

__all__ = ["burn_spots", "spot_cells"]


def burn_spots(vals, spec: GridSpec, tin) -> None:
    """The cell that holds a spot height takes its value (section "Tops and
    Depressions": the surface is given there), unless a contour passes between
    the spot height and the cell's centre (the centre is then in another face,
    and keeps the TIN's value). A cell holds the TIN's value at its centre
    otherwise: a summit spot height off a cell centre would be shaved by up to
    the slope times half a cell diagonal. Of several spot heights in one
    cell, the one nearest the cell's centre wins.

    Parameters
    ----------
    vals : ndarray (rows, cols)
        The grid's values, changed in place.
    spec : GridSpec
    tin : TIN
        The TIN they come from (its spot vertices, and its faces' segments).
    """
    from scipy.spatial import cKDTree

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


def spot_cells(tin, spec: GridSpec, V, X0, Y0):
    """Cells that hold a spot height with its value (see :func:`burn_spots`).

    Parameters
    ----------
    tin : TIN
    spec : GridSpec
    V : ndarray (rows, cols)
        The grid's values.
    X0, Y0 : float
        The grid's top-left corner in the TIN's coordinates (relative to its
        origin).

    Returns
    -------
    ndarray of bool (rows, cols)
        The cells that hold a spot height and have its value.
    """
    out = np.zeros(spec.shape, bool)
    sp = np.flatnonzero(tin.vertex_kind == SPOT_VERTEX)
    if not len(sp):
        return out
    t = spec.transform
    c = np.floor((tin.xy[sp, 0] - X0) / t.a).astype(np.int64)
    r = np.floor((tin.xy[sp, 1] - Y0) / t.e).astype(np.int64)
    ok = (c >= 0) & (c < spec.shape[1]) & (r >= 0) & (r < spec.shape[0])
    r, c, z = r[ok], c[ok], tin.z[sp[ok]]
    held = V[r, c] == z
    out[r[held], c[held]] = True
    return out
