"""Elevations of the Medial Axis and of the map frame.

Section "Assigning elevations to the Medial Axis":

* contour points "can only be given the corresponding contour elevation";
* Main lines get "the mean of the elevations of the contours with which each
  Main line is connected", so that "the triangles on both sides of the Axis
  will have the same slope";
* Branches get "elevations proportional to the distances measured along the
  Branch from the non-dangling node. The proportionality is established between
  the difference in elevation, mean minus contour, and the length of the Branch
  plus the length of the shortest edge that connect the dangling end of the
  Branch with the contour" (its Fig. 7). ``mode="constant"`` gives the Branches
  the Main line's mean instead (its Fig. 6), for comparison.

With ``t`` the distance along the axis from the node the branch hangs from,
and ``reach`` the distance on from the vertex to the contour (see
:class:`~contourdtm.axis.MedialAxis`), that rule is
``z = L + (z_node - L) * reach / (t + reach)``: the node's height at the node,
the contour's level ``L`` at the contour beyond the dangling end, linear in
between.

Faces bounded by one level only (section "Tops and Depressions"): a top or a
depression is decided by the neighbouring faces (the next contour outside is
lower: a top), and the slope of those neighbouring bands is "extracted and then
applied" inside, with ``d`` the distance to the contour and ``slope`` that of
the band along the contour shared with the face, inside the map:

* a top inside the map is a cone on its axis, ``z = L + H * d / d_max``,
  ``H = min(slope * d_max, cap * interval)``, so that the summit never reaches
  the next level (a summit that did would have had its own contour);
* a depression inside the map is that cone too (``z = L - H * d / d_max``)
  where the band's slope carried to its centre stays within the cap: nothing
  says the terrain turns. Where it would not, the terrain must turn inside the
  face, and the depression takes its *expected surface* (rule **expected
  truncated slope**, :func:`contourdtm.relief.expected_relief`): the band's slope carried on
  until the terrain turns at a floor somewhere in ``(L - I, L)``, which the
  map says nothing more of, so uniform there; in expectation
  ``z = L - (x - x**2 / (2 I))`` with ``x = slope * d < I``, flat at
  ``L - I / 2`` beyond. The TIN is linear between its vertices, so the axis
  vertices take the heights whose TIN fits that surface best (its L2
  projection, :func:`contourdtm.relief.projected_relief`), not its values at the vertices: a
  large depression (a lake, a flat-floored basin) comes out below its shore at
  the expected floor on the whole (flat where its axis reaches across it; a
  round face, whose axis is one vertex, is a fan to it with the floor's mean),
  not at the shore's level and not as a cone to the cap; a small one keeps
  nearly the band's slope. Tops keep the cone: measured on the evaluation harness's four
  real cases, the same expected surface for tops (a plateau levelled off half
  an interval up) made the error inside tops larger on every one, while for
  depressions it made it smaller on every one (floors are levelled by water
  and sediment, summits are where the slopes meet).

A one-level face that reaches the frame carries on, ``z = L ± slope * d``, the
slope of the band at the contour nearest to the face's farthest point in the
map, lowered if need be so that this point stays within the cap (a lowland
beyond the last contour too: the expected surface there, the deeper of it and
this ramp, was measured to add closed depressions where the truth drains out
of the map). A lowland's ramp is deeper where the face is wider, so the way out
of the map from each hollow it makes is breached (:func:`_drain_out`): a face
that runs off the map has no closed depression. Where no turn is needed, a face
inside the map and one cut by the frame take the same surface, the band's slope
carried on, so a frame that cuts a face changes it little. Neither depends on
the contours beyond the frame, nor on where the frame is unless it cuts off
that farthest point. With no evidence either way the face stays flat, at its
level, which is the expected surface
when a top and a depression are equally likely, and a warning says where. A
one-level face with spot heights on one side of its level is a top or a
depression by them (and tells its neighbours so); its axis runs between the
contour and the spot heights and takes the main-line and branch rules above,
like a band's (see :mod:`contourdtm.spots`): spot heights decide wherever there
are any.

The map frame has no elevation. Along the frame between the ends of two
contours of different levels the height varies linearly (the ruled surface met
by the frame); elsewhere a frame point takes the mean of the axis points it is
joined to, and in a one-level face the extrapolation above.
"""
from __future__ import annotations

import concurrent.futures
import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree
from scipy.spatial import cKDTree

from ._jit import inline_in_parallel, kernel, numba
from ._rasterize import rasterize
from ._sorting import isin
from .axis import DEPRESSION, HAIR, LEVEL, MAIN, TOP, MedialAxis
from .contours import ContourSet
from .faces import FRAME, SPOT, Faces, frame_ring
from .faces.segments import segment_index
from .relief import expected_relief, projected_relief

__all__ = ["TOP_CAP", "Heights", "axis_heights", "expected_relief", "one_level_sign"]

log = logging.getLogger(__name__)

#: A summit (or the bottom of a depression) stays within this fraction of the
#: interval from the level of its contour.
TOP_CAP = 0.9


@dataclass(frozen=True)
class Heights:
    """Elevations of the triangulation's points.

    Attributes
    ----------
    points : ndarray (P,)
        Elevation of every point of :class:`~contourdtm.faces.Faces`
        (contour points: their level; frame points: extrapolated).
    axis : ndarray (V,)
        Elevation of every axis vertex.
    kind : ndarray (V,)
        Axis classes with tops, depressions and level faces set.
    face_sign : ndarray (F,)
        +1 top, -1 depression, 0 level or not a one-level face.
    """

    points: np.ndarray
    axis: np.ndarray
    kind: np.ndarray
    face_sign: np.ndarray


def axis_heights(contours: ContourSet, faces: Faces, axis: MedialAxis, interval: float,
                 mode: str = "linear", cap: float = TOP_CAP, map_frame=None, spacing: float = 1.0) -> Heights:
    """Give every axis vertex and every frame point an elevation.

    Parameters
    ----------
    contours, faces, axis
        The earlier stages.
    interval : float
        Contour interval (bounds tops and depressions).
    mode : {"linear", "constant"}
        Branch elevations: the paper's Fig. 7 rule, or its Fig. 6 variant.
    cap : float
        Fraction of the interval a top may rise above its contour.
    map_frame : (xmin, ymin, xmax, ymax), optional
        The map frame (local coordinates), when the faces reach beyond it.
    spacing : float
        Sample spacing (for probing the map frame).
    """
    if mode not in ("linear", "constant"):
        raise ValueError(f"mode must be 'linear' or 'constant', not {mode!r}")
    # the contour points' tree, built in a thread (the build lets the GIL go) beside what does not need it
    contour_pts = np.flatnonzero(faces.line >= 0)
    ex = concurrent.futures.ThreadPoolExecutor(1)
    tree = ex.submit(cKDTree, faces.points[contour_pts])
    ex.shutdown(wait=False)
    nf = faces.n_faces
    lo_f, hi_f = faces.face_lo, faces.face_hi
    one_c = np.isfinite(lo_f) & (lo_f == hi_f)
    # a one-level face with spot heights on one side of its level is a top or a
    # depression with its summit given: its axis is interpolated between the
    # contour and the spot heights like a band's (main lines and branches)
    spot_sign = _spot_sign(faces, one_c)
    one = one_c & (spot_sign == 0)
    z = np.full(axis.n, np.nan)
    main = axis.kind == MAIN
    z[main], width = _main_heights(faces, axis, main)
    kind = axis.kind.copy()

    # --- faces with two levels: branches hang from the main line
    root = axis.root
    two = ~one[axis.face]
    z_root = np.where(main[root], z[root], 0.5 * (lo_f[axis.face] + hi_f[axis.face]))
    br = two & ~main & np.isfinite(axis.lo)
    L = axis.lo[br]
    if mode == "linear":
        den = axis.t[br] + axis.reach[br]
        frac = np.where(den > 0, axis.reach[br] / np.where(den > 0, den, 1), 1.0)
        z[br] = L + (z_root[br] - L) * frac
    else:
        z[br] = z_root[br]

    # --- faces with one level: tops, depressions, level faces
    pface = np.full(len(faces.points), -1, dtype=np.int64)
    pface[axis.pointers.ravel()] = np.repeat(axis.face, 3)
    across = _across_lines(faces, contours)
    sign = _signs(across, nf, spot_sign)
    widths = _line_widths(faces, axis, *_main_in_map(axis, width, map_frame), contours.n_lines)
    slope = _one_level_slope(faces, axis, across, widths, sign)
    in_one = one[axis.face]
    fpts = np.flatnonzero((faces.line == FRAME) & (pface >= 0))
    fpts_one = fpts[one[pface[fpts]]]
    tree = tree.result()
    d_ax = tree.query(axis.xy[in_one], workers=-1)[0] if in_one.any() else np.zeros(0)
    d_fr = tree.query(faces.points[fpts_one], workers=-1)[0] if len(fpts_one) else np.zeros(0)
    dmax = np.zeros(nf)
    np.maximum.at(dmax, axis.face[in_one], d_ax)
    np.maximum.at(dmax, pface[fpts_one], d_fr)
    cap_z = cap * interval if np.isfinite(interval) else 0.0
    if np.isnan(slope).any():  # no neighbouring band to take a slope from: the map's typical one
        typical = np.nanmedian(slope) if np.isfinite(slope).any() else (
            interval / max(float(np.median(dmax[one])) if one.any() else 1.0, 1e-9) if np.isfinite(interval) else 0.0)
        slope = np.where(np.isfinite(slope), slope, typical)
    inner = ~faces.face_frame
    # a face that reaches the frame carries the slope on linearly (so that the
    # large triangles beyond the map interpolate it exactly): the slope of the
    # band at the contour nearest to the face's farthest point inside the map
    # (where the extrapolation matters most; a mean along the whole contour
    # would change wherever the frame cuts it), lowered just enough that this
    # point stays within the cap
    dmap = np.zeros(nf)
    slope_fr = slope
    if map_frame is not None:
        # the farthest point of the face inside the map: on the frame, or on
        # the axis (the distance to the contours peaks on the Medial Axis)
        x0, y0, x1, y1 = map_frame
        ax_in = (axis.xy[in_one, 0] >= x0) & (axis.xy[in_one, 0] <= x1) & \
            (axis.xy[in_one, 1] >= y0) & (axis.xy[in_one, 1] <= y1)
        dmap, far_c = _farthest_in_map(faces, tree, map_frame, spacing, axis.xy[in_one][ax_in],
                                       axis.face[in_one][ax_in])
        pick = np.flatnonzero(faces.face_frame & one & (far_c >= 0))
        if len(pick):
            slope_fr = slope.copy()
            slope_fr[pick] = _local_slope(faces, axis, widths, contours.n_lines, contour_pts[far_c[pick]],
                                          slope[pick])
    with np.errstate(invalid="ignore", divide="ignore"):
        slope_out = np.where(slope_fr * dmap > cap_z, cap_z / np.where(dmap > 0, dmap, 1), slope_fr)

    # a face inside the map where the band's slope carried to its centre would cross the cap: the
    # terrain turns inside the face
    turned_in = slope * dmax > cap_z

    def extrapolate(f, d):
        # a top inside the map: a cone on its axis whose summit is the band's slope carried to the
        # face's centre, capped
        safe = np.where(dmax[f] > 0, dmax[f], 1.0)
        cone = np.minimum(slope[f] * dmax[f], cap_z) * d / safe
        # a depression inside the map: the band's slope carried on, turned at a floor anywhere within
        # the interval, in expectation (expected_relief)
        rel = np.where((sign[f] < 0) & turned_in[f], expected_relief(slope[f] * d, interval, cap_z), cone)
        # a face that reaches the frame: the slope carried on linearly, lowered to keep the map within
        # the cap
        lin = np.where(dmap[f] > 0, slope_out[f] * d, np.minimum(slope[f] * d, cap_z))
        return lo_f[f] + sign[f] * np.where(inner[f], rel, lin)

    f_ax = axis.face[in_one]
    z[in_one] = extrapolate(f_ax, d_ax)
    # the depressions inside the map: the TIN's heights that fit the expected surface best
    dep = one & inner & (sign < 0) & turned_in
    if dep.any() and np.isfinite(interval):
        v = np.flatnonzero(dep[axis.face])
        z[v] = lo_f[axis.face[v]] - projected_relief(faces, axis, tree, v, slope, interval, cap_z,
                                                      lo_f[axis.face[v]] - z[v])
    zp = np.full(len(faces.points), np.nan)
    isc = faces.line >= 0
    zp[isc] = faces.level[isc]
    spot = faces.line == SPOT
    zp[spot] = faces.level[spot]
    zp[fpts_one] = extrapolate(pface[fpts_one], d_fr)
    if map_frame is not None:
        _cap_in_map(faces, axis, z, zp, pface, one & faces.face_frame & (sign != 0), sign, lo_f, cap_z, map_frame)
        _drain_out(faces, axis, z, zp, pface, one & faces.face_frame & (sign < 0), map_frame)
    k_one = np.select([sign > 0, sign < 0], [TOP, DEPRESSION], LEVEL)
    relabel = one_c[axis.face] & (kind != HAIR)
    kind[relabel] = k_one[axis.face[relabel]]
    flat = np.flatnonzero(one & (sign == 0))
    if len(flat):
        where = []
        for f in flat[:5]:
            c = axis.xy[axis.face == f]
            c = c[np.argmax(axis.radius[axis.face == f])] + contours.origin
            where.append(f"level {lo_f[f]:g} at ({c[0]:.1f}, {c[1]:.1f})")
        log.warning("%d faces are bounded by one level only and their neighbours say neither top nor depression: "
                    "left flat (%s%s)", len(flat), "; ".join(where), "; ..." if len(flat) > 5 else "")

    # --- frame points of two-level faces
    fpts_two = fpts[~one[pface[fpts]]]
    if len(fpts_two):
        zp[fpts_two] = _frame_profile(faces, fpts_two, zp, z, axis)
    # --- axis vertices that see only the frame take the mean of their pointers,
    # frame points still without height the mean of their axis vertices; a few
    # rounds reach into frame corners, then the face's mid level
    for _ in range(4):
        fo = np.isnan(z)
        if fo.any():
            pz = zp[axis.pointers[fo]]
            cnt = np.isfinite(pz).sum(axis=1)
            z[fo] = np.where(cnt > 0, np.nansum(np.nan_to_num(pz), axis=1) / np.maximum(cnt, 1), np.nan)
        fp = fpts[np.isnan(zp[fpts])]
        if not len(fp) and not np.isnan(z).any():
            break
        if len(fp):
            zp[fp] = _mean_of_axis(faces, axis, z, fp)
    still = np.isnan(z)
    z[still] = 0.5 * (lo_f[axis.face[still]] + hi_f[axis.face[still]])
    fp = fpts[np.isnan(zp[fpts])]
    zp[fp] = 0.5 * (lo_f[pface[fp]] + hi_f[pface[fp]])
    return Heights(points=zp, axis=z, kind=kind, face_sign=sign.astype(np.int8))


def _in_map(xy, map_frame):
    """Whether the points ``xy`` lie in the map frame (to a billionth of its size: on it is in)."""
    x0, y0, x1, y1 = map_frame
    eps = 1e-9 * max(x1 - x0, y1 - y0)
    return (xy[:, 0] >= x0 - eps) & (xy[:, 0] <= x1 + eps) & (xy[:, 1] >= y0 - eps) & (xy[:, 1] <= y1 + eps)


def _tin_edges(faces, axis, ra):
    """The TIN's edges (as :func:`contourdtm.tin.assemble` makes them) from the axis vertices ``ra``:
    each to its three pointers, and to the axis vertex of each neighbouring triangle; both ends
    numbered over the face points then the axis vertices (axis vertex ``v`` is ``len(points) + v``)."""
    npts = len(faces.points)
    vid = np.full(len(faces.simplices), -1, dtype=np.int64)
    vid[axis.tri] = np.arange(axis.n)
    nb = faces.neighbors[axis.tri[ra]]
    nbv = np.where(nb >= 0, vid[np.maximum(nb, 0)], -1).ravel()
    own = np.repeat(npts + ra, 3)
    return np.r_[own, own[nbv >= 0]], np.r_[axis.pointers[ra].ravel(), npts + nbv[nbv >= 0]]


def _cap_in_map(faces, axis, z, zp, pface, capped, sign, level, cap_z, map_frame):
    """Lower, in place, the heights of the vertices beyond the map frame of the one-level faces
    ``capped`` just enough that no TIN edge from a vertex in the map to them rises above the cap
    (``cap_z`` above or below the face's level, by ``sign``) where it leaves the map: the rule of
    section "Tops and Depressions" (a summit that reached the next level would have had its own
    contour) inside the map, also where the face reaches the frame.

    The slope carried on beyond the frame keeps the map within the cap at the face's farthest point in
    the map; but a face can be wider beyond the frame than in it (the contours continued straight on
    diverge), and an edge from a point in the map near the cap to a point beyond, farther from the
    contour than any point in the map, then carries the map above the cap (on a random surface: to
    the next level). The TIN's edges are those :func:`contourdtm.tin.assemble` makes: axis vertex to
    its three pointers, and axis vertex to the axis vertex of each neighbouring triangle. A linear
    function over a triangle peaks at a vertex or where an edge crosses the frame, so bounding those
    crossings bounds the map (but for a triangle wholly beyond a corner of the frame that cuts it).
    Axis vertices at one place (one TIN vertex) take the lowest bound of any of them."""
    npts = len(faces.points)
    x0, y0, x1, y1 = map_frame
    xy = np.vstack([faces.points, axis.xy])
    Z = np.r_[zp, z]
    face = np.r_[pface, axis.face]
    inside = _in_map(xy, map_frame)
    # adjustable: axis vertices and frame points beyond the map, in a capped face
    free = ~inside & (face >= 0) & capped[np.maximum(face, 0)]
    free[:npts] &= faces.line == FRAME
    if not free.any():
        return
    # the edges with a free end: those of the free axis vertices and of the axis vertices with a free
    # pointer (an axis-to-axis edge is one of both ends'; the bound below is a minimum, whatever the order)
    a, b = _tin_edges(faces, axis, np.flatnonzero(free[npts:] | _any_pointer(free, axis.pointers)))
    # the edges (p, q) from a vertex in the map to a free one beyond it, either way round
    fwd, bwd = inside[a] & free[b], inside[b] & free[a]
    p, q = np.r_[a[fwd], b[bwd]], np.r_[b[fwd], a[bwd]]
    if not len(p):
        return
    f = face[q]
    s, L = sign[f], level[f]
    up, uq = s * (Z[p] - L), s * (Z[q] - L)
    d = xy[q] - xy[p]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.column_stack([np.where(d[:, 0] > 0, (x1 - xy[p, 0]) / d[:, 0], np.inf),
                               np.where(d[:, 0] < 0, (x0 - xy[p, 0]) / d[:, 0], np.inf),
                               np.where(d[:, 1] > 0, (y1 - xy[p, 1]) / d[:, 1], np.inf),
                               np.where(d[:, 1] < 0, (y0 - xy[p, 1]) / d[:, 1], np.inf)]).min(axis=1)
        bound = up + (cap_z - up) / lam
    hit = (uq > cap_z) & (lam > 0) & (lam < 1) & np.isfinite(bound) & (bound < uq)
    if not hit.any():
        return
    u = np.full(len(Z), np.inf)
    np.minimum.at(u, q[hit], bound[hit])
    # axis vertices at one place are one TIN vertex (assemble merges them, with the same rounding)
    # (only the places of the vertices bounded here matter: the others' groups have no bound)
    scale = max(faces.frame[2] - faces.frame[0], faces.frame[3] - faces.frame[1])
    key = np.round(axis.xy / (1e-9 * scale)).astype(np.int64)
    cand = np.flatnonzero(isin(key[:, 0], key[np.isfinite(u[npts:]), 0]))
    _, grp = np.unique(key[cand], axis=0, return_inverse=True)
    grp = grp.ravel()
    gmin = np.full(grp.max() + 1 if len(cand) else 0, np.inf)
    np.minimum.at(gmin, grp, u[npts + cand])
    u[npts + cand] = gmin[grp]
    k = np.flatnonzero(np.isfinite(u))
    fk = face[k]
    Z[k] = np.where(sign[fk] * (Z[k] - level[fk]) > u[k], level[fk] + sign[fk] * u[k], Z[k])
    zp[:] = Z[:npts]
    z[:] = Z[npts:]
    log.debug("heights: %d vertices beyond the frame lowered to keep the map within the cap", len(k))


def _drain_out(faces, axis, z, zp, pface, lowland, map_frame):
    """Lower, in place, the heights of the axis vertices and frame points of the one-level faces
    ``lowland`` (depressions that reach the frame: lowlands that run off the map) on the way out of
    the map from a closed hollow of the TIN, to the hollow's floor.

    Such a face takes the band's slope carried on, ``z = L - slope * d`` (the distance ``d`` to its
    contour): deeper where the face is wider, so a valley that narrows on its way out of the map, or
    a lake whose shore reaches the frame, gets closed hollows along its floor. The contours say none:
    a depression inside the map would have had its own contour, and the face drains out beyond the
    frame. The paths out are those of the priority flood of the TIN's edges within the face (axis
    vertex to its pointers on the frame, axis vertex to the axis vertex of each neighbouring
    triangle, as in :func:`_cap_in_map`) from the vertices beyond the map frame (Barnes, Lehman and
    Mulla, "Priority-flood", Computers & Geosciences 62, 2014): the minimax paths of a minimum
    spanning tree of the edges weighted by their higher end (Hu, "The maximum capacity route
    problem", Operations Research 9, 1961; scipy's ``minimum_spanning_tree``). Each vertex in the map
    is lowered to the lowest height in the map that drains through it (breaching, as Lindsay,
    "Efficient hybrid breaching-filling sink removal methods", Hydrological Processes 30, 2016, does
    on grids): the heights never rise on the way out. Breaching, not filling: raising the hollows to
    their spill level made jacksboro's 40 m map 1.2 % worse in RMSE (valleys that still descend
    beyond the narrows), breaching changed it by 0.07 %; both removed the same closed depressions."""
    ra = np.flatnonzero(lowland[axis.face])
    if not len(ra):
        return
    npts = len(faces.points)
    xy = np.vstack([faces.points, axis.xy])
    Z = np.r_[zp, z]
    face = np.r_[np.where(faces.line == FRAME, pface, -1), axis.face]
    a, b = _tin_edges(faces, axis, ra)
    keep = (face[b] == face[a]) & np.isfinite(Z[a]) & np.isfinite(Z[b])
    a, b = a[keep], b[keep]
    if not len(a):
        return
    nodes, ab = np.unique(np.r_[a, b], return_inverse=True)
    a, b = ab[:len(a)], ab[len(a):]
    beyond = ~_in_map(xy[nodes], map_frame)
    if not beyond.any() or beyond.all():
        return
    zn = Z[nodes]
    m = len(nodes)
    # edge weight: the higher end (shifted positive: a zero is no edge); a root (m) joined to every
    # vertex beyond the frame, below every edge
    pair = np.unique(np.sort(np.column_stack([a, b]), axis=1), axis=0)
    pair = pair[pair[:, 0] != pair[:, 1]]
    out = np.flatnonzero(beyond)
    w = np.maximum(zn[pair[:, 0]], zn[pair[:, 1]]) - zn.min() + 1.0
    g = coo_matrix((np.r_[w, np.full(len(out), 0.5)], (np.r_[pair[:, 0], np.full(len(out), m)],
                                                        np.r_[pair[:, 1], out])), shape=(m + 1, m + 1))
    order, pred = breadth_first_order(minimum_spanning_tree(g.tocsr()), m, directed=False)
    # the lowest height in the map among the vertices that drain through each one: children first
    low = np.where(beyond, np.inf, zn).tolist() + [np.inf]
    parent = pred.tolist()
    for v in order[:0:-1].tolist():
        if low[v] < low[parent[v]]:
            low[parent[v]] = low[v]
    low = np.asarray(low[:m])
    down = ~beyond & (low < zn)
    if not down.any():
        return
    Z[nodes[down]] = low[down]
    zp[:] = Z[:npts]
    z[:] = Z[npts:]
    log.debug("heights: %d vertices of lowlands that run off the map lowered on their way out", int(down.sum()))


@numba.njit(cache=True, inline=inline_in_parallel)
def _segment_distance(vx, vy, px, py, qx, qy):
    """Distance from (vx, vy) to the segment p-q."""
    dx, dy = qx - px, qy - py
    l2 = dx * dx + dy * dy
    t = min(max(((vx - px) * dx + (vy - py) * dy) / (l2 if l2 > 0 else 1.0), 0.0), 1.0)
    return np.hypot(vx - px - dx * t, vy - py - dy * t)


@kernel(lambda *a: len(a[0]))
def _level_distances(rows, v, ptr, level, lo, hi, pts, start, partner):
    """Per axis vertex of ``rows``, the distance to the contour of level ``lo`` and to that of ``hi``
    among its pointers: each pointer's point and the contour segments from it to its first and its last
    neighbour (CSR ``start``, ``partner`` of :func:`contourdtm.faces.segments.segment_index`). Read in place (no
    gathered copies of the rows)."""
    dlo = np.full(len(rows), np.inf)
    dhi = np.full(len(rows), np.inf)
    for i in numba.prange(len(rows)):
        r = rows[i]
        vx, vy = v[r, 0], v[r, 1]
        for k in range(3):
            p = ptr[r, k]
            d = np.hypot(vx - pts[p, 0], vy - pts[p, 1])
            if start[p] < start[p + 1]:
                for q in (partner[start[p]], partner[start[p + 1] - 1]):
                    d = min(d, _segment_distance(vx, vy, pts[p, 0], pts[p, 1], pts[q, 0], pts[q, 1]))
            if level[p] == lo[r]:
                dlo[i] = min(dlo[i], d)
            if level[p] == hi[r]:
                dhi[i] = min(dhi[i], d)
    return dlo, dhi


def _main_heights(faces, axis, main):
    """Main line heights: the mean of the two levels where the axis point is
    equidistant from both contours, as the paper has it. An axis vertex of a
    discrete sample is only nearly equidistant, so the height is the mean
    weighted by the distances ``d_lo``, ``d_hi`` to the two contours
    (``(lo * d_hi + hi * d_lo) / (d_lo + d_hi)``), which is the mean on the
    exact axis and keeps a tilted plane exact."""
    start, partner, _ = segment_index(faces.seg, len(faces.points))
    rows = np.flatnonzero(main)
    dlo, dhi = _level_distances(rows, np.ascontiguousarray(axis.xy, dtype=np.float64),
                                np.ascontiguousarray(axis.pointers, dtype=np.int64),
                                np.ascontiguousarray(faces.level, dtype=np.float64),
                                np.ascontiguousarray(axis.lo, dtype=np.float64),
                                np.ascontiguousarray(axis.hi, dtype=np.float64),
                                np.ascontiguousarray(faces.points, dtype=np.float64), start, partner)
    lo, hi = axis.lo[rows], axis.hi[rows]
    den = dlo + dhi
    return np.where(den > 0, (lo * dhi + hi * dlo) / np.where(den > 0, den, 1), 0.5 * (lo + hi)), den


def _across_lines(faces, contours):
    """For every contour line between two faces, both ways: the face ``F``, the
    face ``G`` across the line, and the side of ``G`` relative to the line's
    level when ``G`` is bounded by two levels (+1 above: the line is ``G``'s
    lower level; -1 below; 0 for a one-level ``G``), whether each face is
    bounded by one level, and the line between ``F`` and ``G``."""
    lf = faces.line_faces(contours.n_lines)
    lines = np.flatnonzero((lf[:, 0] >= 0) & (lf[:, 0] != lf[:, 1]))
    F = np.r_[lf[lines, 0], lf[lines, 1]]
    G = np.r_[lf[lines, 1], lf[lines, 0]]
    L = np.r_[contours.levels[lines], contours.levels[lines]]
    lo, hi = faces.face_lo, faces.face_hi
    one = np.isfinite(lo) & (lo == hi)
    side_two = np.where(np.isclose(lo[G], L) & ~one[G], 1, np.where(np.isclose(hi[G], L) & ~one[G], -1, 0))
    return F, G, side_two, one, np.r_[lines, lines]


def one_level_sign(faces: Faces, contours: ContourSet, fixed=None) -> np.ndarray:
    """Top (+1), depression (-1) or unknown (0) for every face bounded by one
    level (0 for the other faces), by the evidence of the neighbours.

    Section "Tops and Depressions": a contour at level L has the terrain above
    L on one side and below it on the other. A face between two levels lo < hi
    is above lo and below hi; so a one-level face across a contour from it is
    on the other side of that level (next contour outside lower: a top). The
    evidence is carried on through chains of one-level faces (a 320 ring
    inside a 320 top is a depression). Contradicting evidence (a saddle)
    leaves the sign 0.

    Parameters
    ----------
    fixed : ndarray (F,), optional
        Signs known otherwise (from spot heights), kept as they are and
        carried on to the neighbours.
    """
    return _signs(_across_lines(faces, contours), faces.n_faces, fixed)


def _signs(across, nf, fixed=None):
    """:func:`one_level_sign` from :func:`_across_lines`."""
    F, G, side_two, one, _ = across
    fixed = np.zeros(nf, dtype=np.int64) if fixed is None else np.asarray(fixed, dtype=np.int64)
    sign = fixed.copy()
    todo = one[F]
    for _ in range(nf + 1):
        side = np.where(one[G], sign[G], side_two)
        vote = todo & (side != 0)
        pos = np.bincount(F[vote & (side < 0)], minlength=nf)
        neg = np.bincount(F[vote & (side > 0)], minlength=nf)
        new = np.where((pos > 0) & (neg == 0), 1, np.where((neg > 0) & (pos == 0), -1, 0))
        new = np.where(fixed != 0, fixed, np.where(one, new, 0))
        if np.array_equal(new, sign):
            break
        sign = new
    return sign


def _one_level_slope(faces, axis, across, widths, sign):
    """The slope of the neighbouring bands, for every face bounded by one
    level: the level difference over the mean band width of the two-level
    faces across its contours, carried on through chains of one-level faces
    (NaN where there is none).

    The band width is the distance between the two contours across each main
    axis vertex, averaged over the vertices inside the map that point at the
    contour shared with the one-level face: the band along that contour, not
    the whole band, which may run on far off, and beyond the frame, where the
    contours are continued and the band is not the terrain's. ``across``:
    :func:`_across_lines`; ``widths``: :func:`_line_widths` of those vertices."""
    nf = faces.n_faces
    F, G, side_two, one, lines = across
    lo, hi = faces.face_lo, faces.face_hi
    mv, wv, lsum, lcnt = widths
    # the whole band's, where no main vertex in the map points at the contour
    wsum = np.bincount(axis.face[mv], weights=wv, minlength=nf)
    wcnt = np.bincount(axis.face[mv], minlength=nf)
    with np.errstate(invalid="ignore", divide="ignore"):
        band = np.where(one, np.nan, (hi - lo) / (wsum / wcnt))
        across = np.where(lcnt[lines] > 0, (hi[G] - lo[G]) / (lsum[lines] / lcnt[lines]), band[G])
    vote = one[F] & (np.where(one[G], sign[G], side_two) != 0)
    slope = band
    for _ in range(nf + 1):
        sg = np.where(one[G], slope[G], across)
        s_ok = vote & np.isfinite(sg)
        ssum = np.bincount(F[s_ok], weights=sg[s_ok], minlength=nf)
        scnt = np.bincount(F[s_ok], minlength=nf)
        with np.errstate(invalid="ignore", divide="ignore"):
            new = np.where(np.isnan(slope) & (scnt > 0), ssum / np.maximum(scnt, 1), slope)
        if np.array_equal(np.isfinite(new), np.isfinite(slope)):
            break
        slope = new
    return np.where(one, slope, np.nan)


def _main_in_map(axis, width, map_frame):
    """The main axis vertices inside the map (all with no ``map_frame``) that
    have a band width: their indices, and their widths (``width`` holds one
    per main vertex, in order)."""
    mv = np.flatnonzero(axis.kind == MAIN)
    ok = np.isfinite(width)
    if map_frame is not None:
        x0, y0, x1, y1 = map_frame
        xy = axis.xy[mv]
        ok &= (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    return mv[ok], width[ok]


def _line_widths(faces, axis, mv, wv, n_lines):
    """Per contour line: the sum and the count of the band widths ``wv`` of
    the main vertices ``mv`` that point at it (a vertex once per line); returned
    after ``mv`` and ``wv``."""
    lsum, lcnt = _line_sums(np.ascontiguousarray(axis.pointers, dtype=np.int64), np.asarray(mv, dtype=np.int64),
                            np.ascontiguousarray(faces.line), np.ascontiguousarray(wv, dtype=np.float64), n_lines)
    return mv, wv, lsum, lcnt


@numba.njit(cache=True)
def _line_sums(ptr, mv, line, wv, n_lines):
    """:func:`_line_widths`' sums, in the order ``np.bincount`` of the lines of pointer 0, then 1, then 2
    of each vertex makes them (a pointer to a line an earlier one of the vertex points at is left out)."""
    lsum = np.zeros(n_lines)
    lcnt = np.zeros(n_lines)
    for k in range(3):
        for i in range(len(mv)):
            lk = line[ptr[mv[i], k]]
            if lk < 0:
                continue
            seen = False
            for j in range(k):
                seen |= line[ptr[mv[i], j]] == lk
            if not seen:
                lsum[lk] += wv[i]
                lcnt[lk] += 1.0
    return lsum, lcnt


def _any_pointer(mask, pointers, rows=slice(None)):
    """Whether any of the three pointers of each axis vertex (of ``rows``) is ``mask``-ed: column by
    column (numpy's ``any(axis=1)`` on (n, 3) rows is several times slower)."""
    return mask[pointers[rows, 0]] | mask[pointers[rows, 1]] | mask[pointers[rows, 2]]


def _local_slope(faces, axis, widths, n_lines, c, fallback):
    """The slope of the band across each contour point ``c`` (indices into
    ``faces.points``): the level difference over the band width of the main
    vertices inside the map that point at the line of ``c``, weighted by a
    Gaussian of their distance to ``c`` as wide as the line's mean band width
    (``fallback`` where there is none); ``widths``: :func:`_line_widths` of the
    main vertices inside the map (:func:`_main_in_map`)."""
    out = np.array(fallback, dtype=np.float64, copy=True)
    mv, wv, lsum, lcnt = widths
    if not len(mv) or not len(c):
        return out
    lc = faces.line[c]
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = lsum[lc] / lcnt[lc]
    has = np.flatnonzero(np.isfinite(sigma) & (sigma > 0))
    if not len(has):
        return out
    cx = faces.points[c[has]]
    # only the main vertices that point at one of these lines can count (below): the tree holds those
    # (in their order, so that the hits and their sums are in the same order as among all)
    on_line = np.zeros(n_lines, bool)
    on_line[lc[has]] = True
    at = (faces.line >= 0) & on_line[np.maximum(faces.line, 0)]  # per contour point
    sub = np.flatnonzero(_any_pointer(at, axis.pointers, mv))
    mv, wv = mv[sub], wv[sub]
    hits = cKDTree(axis.xy[mv]).query_ball_point(cx, r=3 * sigma[has])
    cnt = np.array([len(h) for h in hits])
    ci = np.repeat(np.arange(len(has)), cnt)
    mi = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits]) if cnt.sum() else np.zeros(0, np.int64)
    same = (faces.line[axis.pointers[mv[mi]]] == lc[has][ci][:, None]).any(axis=1)
    ci, mi = ci[same], mi[same]
    w = np.exp(-0.5 * ((axis.xy[mv[mi]] - cx[ci]) ** 2).sum(axis=1) / sigma[has][ci] ** 2)
    dl = axis.hi[mv[mi]] - axis.lo[mv[mi]]
    ws = np.bincount(ci, weights=w * wv[mi], minlength=len(has))
    wd = np.bincount(ci, weights=w * dl, minlength=len(has))
    ok = ws > 0
    out[has[ok]] = wd[ok] / ws[ok]
    return out


def _spot_sign(faces, one):
    """+1 / -1 for the one-level faces whose spot heights are all above / all
    below their level (0 otherwise)."""
    sign = np.zeros(faces.n_faces, dtype=np.int64)
    sp = np.flatnonzero(faces.line == SPOT)
    if len(sp):
        f = faces.point_face()[sp]
        d = faces.level[sp] - faces.face_lo[f]
        up = np.bincount(f[d > 0], minlength=faces.n_faces)
        down = np.bincount(f[d < 0], minlength=faces.n_faces)
        sign = np.where(one & (up > 0) & (down == 0), 1, np.where(one & (down > 0) & (up == 0), -1, 0))
    return sign


@numba.njit(cache=True)
def _straddle(pts, simp, x0, y0, x1, y1, w):
    """Whether each triangle's bounding box meets the strip of width ``w`` inside a side of the frame."""
    out = np.zeros(len(simp), np.bool_)
    for t in range(len(simp)):
        a, b, c = simp[t, 0], simp[t, 1], simp[t, 2]
        lx, hx = min(pts[a, 0], pts[b, 0], pts[c, 0]), max(pts[a, 0], pts[b, 0], pts[c, 0])
        ly, hy = min(pts[a, 1], pts[b, 1], pts[c, 1]), max(pts[a, 1], pts[b, 1], pts[c, 1])
        out[t] = ((lx <= x0 + w and hx >= x0) or (lx <= x1 and hx >= x1 - w) or
                  (ly <= y0 + w and hy >= y0) or (ly <= y1 and hy >= y1 - w))
    return out


def _farthest_in_map(faces, tree, map_frame, spacing, xy_in=None, face_in=None):
    """Per face, the largest distance to a contour of a point of the map frame
    in that face, or of a point ``xy_in`` (in the map, in faces ``face_in``),
    and the contour point nearest to that farthest point (index into
    ``tree``); 0 and -1 for faces that reach neither.

    The faces along the frame are read by rasterising the triangles' face
    numbers (constant per triangle) onto four one-cell-wide strips just inside
    the frame's sides."""
    from affine import Affine

    from .gridspec import GridSpec

    x0, y0, x1, y1 = map_frame
    eps = 1e-6 * max(x1 - x0, y1 - y0)
    # only the triangles that straddle a side of the frame
    on = _straddle(np.ascontiguousarray(faces.points, dtype=np.float64),
                   np.ascontiguousarray(faces.simplices, dtype=np.int64), x0, y0, x1, y1, 2 * eps)
    xy = faces.points[faces.simplices[on]].reshape(-1, 2)
    fid = np.repeat(faces.face[on].astype(np.float64), 3)
    tri = np.arange(len(xy)).reshape(-1, 3)
    nx = max(2, int(np.ceil((x1 - x0) / spacing)))
    ny = max(2, int(np.ceil((y1 - y0) / spacing)))
    dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
    strips = [  # (transform, shape): cell centres eps inside each side
        (Affine(dx, 0, x0, 0, -2 * eps, y0 + 2 * eps), (1, nx)),
        (Affine(dx, 0, x0, 0, -2 * eps, y1), (1, nx)),
        (Affine(2 * eps, 0, x0, 0, -dy, y1), (ny, 1)),
        (Affine(2 * eps, 0, x1 - 2 * eps, 0, -dy, y1), (ny, 1)),
    ]
    ds, cs, fs = [], [], []
    for t, shape in strips:
        spec = GridSpec(t, shape)
        f = rasterize(xy, fid, tri, spec).ravel()
        xs, ys = spec.centres()
        px, py = np.meshgrid(xs, ys)
        ok = np.isfinite(f)
        d, c = tree.query(np.column_stack([px.ravel()[ok], py.ravel()[ok]]), workers=-1)
        ds.append(d)
        cs.append(c)
        fs.append(np.rint(f[ok]).astype(np.int64))
    if xy_in is not None and len(xy_in):
        d, c = tree.query(xy_in, workers=-1)
        ds.append(d)
        cs.append(c)
        fs.append(np.asarray(face_in, dtype=np.int64))
    d, c, f = np.concatenate(ds), np.concatenate(cs).astype(np.int64), np.concatenate(fs)
    out = np.zeros(faces.n_faces)
    near = np.full(faces.n_faces, -1, dtype=np.int64)
    o = np.lexsort((-d, f))  # per face, the farthest first
    first = o[np.r_[True, f[o][1:] != f[o][:-1]]] if len(o) else o
    out[f[first]] = d[first]
    near[f[first]] = c[first]
    return out, near


def _mean_of_axis(faces, axis, z_axis, pts):
    """For the points ``pts``, the mean height of the axis vertices (with a height) they are a pointer
    of (NaN: none). Only the axis vertices that point at one of them are summed, in one pass in their
    order (the sums ``np.bincount`` makes of their pointers)."""
    need = np.zeros(len(faces.points), np.bool_)
    need[pts] = True
    return _axis_means(np.ascontiguousarray(axis.pointers, dtype=np.int64),
                       np.ascontiguousarray(z_axis, dtype=np.float64), need, np.asarray(pts, dtype=np.int64))


@numba.njit(cache=True)
def _axis_means(ptr, z, need, pts):
    """:func:`_mean_of_axis`' means: the axis vertices with a height and a pointer ``need``-ed, summed in order."""
    s = np.zeros(len(need))
    c = np.zeros(len(need))
    for r in range(len(ptr)):
        if np.isfinite(z[r]) and (need[ptr[r, 0]] or need[ptr[r, 1]] or need[ptr[r, 2]]):
            for k in range(3):
                s[ptr[r, k]] += z[r]
                c[ptr[r, k]] += 1.0
    out = np.empty(len(pts))
    for i in range(len(pts)):
        out[i] = s[pts[i]] / c[pts[i]] if c[pts[i]] > 0 else np.nan
    return out


def _frame_profile(faces, fpts, zp, z_axis, axis):
    """Heights of frame points in two-level faces (see module docstring)."""
    ring, par = frame_ring(faces)
    known = faces.line[ring] >= 0
    out = np.full(len(faces.points), np.nan)
    mean_adj = np.full(len(faces.points), np.nan)
    used = np.union1d(ring, fpts)  # the points whose mean is read below
    mean_adj[used] = _mean_of_axis(faces, axis, z_axis, used)
    if known.any():
        m = len(ring)
        per = 2 * ((faces.frame[2] - faces.frame[0]) + (faces.frame[3] - faces.frame[1]))
        kpos = np.flatnonzero(known)
        # previous and next known entry, cyclically
        idx = np.arange(m)
        prev = kpos[np.searchsorted(kpos, idx, side="right") - 1]
        nxt_i = np.searchsorted(kpos, idx, side="left")
        nxt = kpos[nxt_i % len(kpos)]
        ppar = par[prev]
        ppar = np.where(prev > idx, ppar - per, ppar)  # wrapped (searchsorted -1 -> last)
        npar = par[nxt]
        npar = np.where(nxt < idx, npar + per, npar)
        zprev = zp[ring[prev]]
        znext = zp[ring[nxt]]
        span = npar - ppar
        with np.errstate(invalid="ignore", divide="ignore"):
            lin = zprev + (znext - zprev) * np.where(span > 0, (par - ppar) / span, 0.0)
        use_lin = znext != zprev
        val = np.where(use_lin, lin, mean_adj[ring])
        out[ring] = val
    res = out[fpts]
    miss = np.isnan(res)
    res[miss] = mean_adj[fpts[miss]]
    return res
