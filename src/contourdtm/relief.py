"""The expected surface of a depression that the contours leave open (rule *expected truncated
slope*, :func:`expected_relief`), and the TIN heights that fit it best (:func:`projected_relief`):
the floor rule of :func:`contourdtm.heights.axis_heights` for the section "Tops and Depressions"."""
from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

__all__ = ["expected_relief", "projected_relief"]


def expected_relief(x, interval, cap_z=np.inf):
    """The expected depth of a depression below its contour, at ``x`` = the neighbouring band's slope
    times the distance to the contour: rule *expected truncated slope*.

    The terrain goes on at the band's slope (section "Tops and Depressions": "slopes can be
    extracted and then applied") until it turns at a floor ``D`` below the contour. All the map says
    of ``D`` is that it lies within one interval (``0 < D < I``: a floor below the next level would
    have had its own contour), and with contour levels placed independently of the terrain an
    extreme's level is uniform within the interval it falls in (the uniform quantisation error of a
    value read to a grid of levels). The expected surface, the least-squares estimate, is then
    ``E[min(x, D)] = x - x**2 / (2 I)`` for ``x < I`` and ``I / 2`` beyond: the band's slope at the
    contour, levelling off to a flat floor half an interval below it. Half an interval beyond the
    last contour is also the map reader's rule for the height of an unmarked hilltop or pit. Also
    bounded by ``cap_z``. :func:`axis_heights` gives a depression's axis vertices the heights whose
    TIN fits this surface best (:func:`projected_relief`).

    Parameters
    ----------
    x : array_like
        Slope times distance (>= 0).
    interval : float
        The contour interval ``I`` (not finite: 0, no relief).
    cap_z : float
        An upper bound (the cap of :func:`axis_heights`, times the interval).

    Returns
    -------
    ndarray
        The expected relief, in ``[0, min(I / 2, cap_z)]``.

    Examples
    --------
    >>> expected_relief([0.0, 5.0, 10.0, 30.0], 10.0).tolist()
    [0.0, 3.75, 5.0, 5.0]
    """
    x = np.maximum(np.asarray(x, dtype=np.float64), 0.0)
    if not np.isfinite(interval) or interval <= 0:
        return np.zeros_like(x)
    return np.minimum(np.where(x < interval, x - x * x / (2 * interval), 0.5 * interval), cap_z)


def projected_relief(faces, axis, tree, v, slope, interval, cap_z, point_value):
    """The depths of the axis vertices ``v`` (all the vertices of some one-level faces) that make the
    TIN's surface in their faces fit the expected surface (:func:`expected_relief` of the face's
    ``slope`` times the distance to the contour) best in the least-squares sense: its L2 projection on
    the piecewise-linear surfaces of the TIN, with the contour points at depth 0.

    The expected surface is the least-squares estimate of the terrain, and the TIN can only be linear
    between its vertices, so the vertices' heights that minimise the expected squared error of the
    TIN are those of the projection, not the expected surface's values at the vertices: a compact face
    whose axis is about one vertex is a fan of triangles from the contour to it, and its vertex then
    goes deeper than the expected floor, to give the fan the floor's mean. The triangles are the
    paper's, as :func:`contourdtm.tin.assemble` makes them (contour segment to the axis vertex of its
    triangle, two axis vertices across an edge to each end of it), without its neck and merge cases;
    the integrals by the edge-midpoint rule (exact for quadratics). A small weight on
    ``point_value`` (the expected surface at the vertices) keeps vertices at one place determined.
    Returned within ``[0, cap_z]``."""
    npts = len(faces.points)
    n = len(v)
    loc = np.full(axis.n, -1, dtype=np.int64)
    loc[v] = np.arange(n)
    vid = np.full(len(faces.simplices), -1, dtype=np.int64)
    vid[axis.tri] = np.arange(axis.n)
    t = axis.tri[v]
    S, N, C = faces.simplices[t], faces.neighbors[t], faces.constrained[t]
    own = npts + v
    tris, wts, owner = [], [], []
    for k in range(3):
        a, b = S[:, (k + 1) % 3], S[:, (k + 2) % 3]
        nb = N[:, k]
        vn = np.where(nb >= 0, vid[np.maximum(nb, 0)], -1)
        across = (vn >= 0) & ~C[:, k]
        across[across] = loc[vn[across]] >= 0
        tris.append(np.column_stack([a, b, own])[~across])
        wts.append(np.ones((~across).sum()))
        owner.append(v[~across])
        for e in (a, b):  # each of these is seen from both of its axis vertices: half each time
            tris.append(np.column_stack([own, npts + vn, e])[across])
            wts.append(np.full(across.sum(), 0.5))
            owner.append(v[across])
    tri, w, owner = np.concatenate(tris), np.concatenate(wts), np.concatenate(owner)
    xy = np.vstack([faces.points, axis.xy])
    P = xy[tri]  # (m, 3, 2)
    area = 0.5 * np.abs((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1]) -
                        (P[:, 2, 0] - P[:, 0, 0]) * (P[:, 1, 1] - P[:, 0, 1])) * w
    # the expected depth at the midpoints of the edges (i, j): column k is the edge opposite corner k
    mid = 0.5 * (P[:, [1, 2, 0]] + P[:, [2, 0, 1]])
    s_tri = slope[axis.face[owner]]  # the face of the triangle's own axis vertex
    R = expected_relief(np.repeat(s_tri, 3) * tree.query(mid.reshape(-1, 2), workers=-1)[0], interval,
                        cap_z).reshape(-1, 3)
    unk = np.where(tri >= npts, loc[np.maximum(tri - npts, 0)], -1)  # the unknown of each corner, or -1
    rows, cols, vals = [], [], []
    rhs = np.zeros(n)
    for i in range(3):
        ok = unk[:, i] >= 0
        # the integral of phi_i R: a third of the area times the mean of phi_i over the midpoints
        np.add.at(rhs, unk[ok, i], area[ok] / 6 * (R[ok, (i + 1) % 3] + R[ok, (i + 2) % 3]))
        for j in range(3):
            ok2 = ok & (unk[:, j] >= 0)
            rows.append(unk[ok2, i])
            cols.append(unk[ok2, j])
            vals.append(area[ok2] / 12 * (2.0 if i == j else 1.0))
    M = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    reg = 1e-3 * np.maximum(M.diagonal(), 1e-12 * max(float(M.diagonal().max()), 1e-300))
    h = spsolve(M + sparse.diags(reg), rhs + reg * point_value)
    return np.clip(np.nan_to_num(h, nan=0.0), 0.0, cap_z)
