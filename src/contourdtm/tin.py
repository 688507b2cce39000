"""Triangulation of contour points against Medial Axis points.

Section "The Triangulation of a Polygon and its Medial Axis": "the base of a
triangle is defined by two consecutive points, either from the contours or
from the Axis. If from the contours, then the apex of the triangle is selected
from the Axis, and vice-versa. The pointers in the Axis tell the process from
which entity, contour or Axis, to select the next base."

With the axis of :mod:`contourdtm.axis`, the pointers are the Delaunay
triangles themselves, and the rule becomes, for every edge (a, b) of a Delaunay
triangle with axis vertex v:

* (a, b) is a contour (or frame) segment: the triangle (a, b, v), base on the
  contour, apex on the axis;
* otherwise, with v' the axis vertex across (a, b): the triangles (v, v', a)
  and (v, v', b), base on the axis, apex on a contour. (v, v') is the Voronoi
  edge between a and b, so these triangles tile the Voronoi cells of a and b
  and never fold, even where a Delaunay triangle is obtuse;
* where (a, b) joins two contour points much closer than v and v' are to its
  midpoint m (two contours nearly touch, as gdal_contour's lines of one level
  do at a saddle cell), m is an axis vertex at the mean of a and b, and (v, m),
  (m, v') are the bases: the axis is nearest the contours at m, and the Voronoi
  edge alone would carry the heights of v and v' across the neck.

Hence every triangle has at least one axis vertex (no triangle has its three
vertices on one contour: no flat bands), and no triangle leaves its face (no
triangle crosses a contour: no false dams).
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._jit import inline_in_parallel, kernel, numba
from ._sorting import extent, group, spatial_order
from .axis import MedialAxis
from .faces import SPOT, Faces
from .heights import Heights

if TYPE_CHECKING:
    from .gridspec import Grid

__all__ = ["TIN", "assemble", "register_gridder", "CONTOUR_VERTEX", "FRAME_VERTEX", "AXIS_VERTEX", "SPOT_VERTEX",
           "BREAK_VERTEX"]

log = logging.getLogger(__name__)

CONTOUR_VERTEX, FRAME_VERTEX, AXIS_VERTEX, SPOT_VERTEX, BREAK_VERTEX = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class TIN:
    """A triangulated terrain model.

    Attributes
    ----------
    xy : ndarray (n, 2)
        Vertex coordinates relative to ``origin``. The first ``n_input``
        vertices are the input contour vertices, in input order; then the
        other points of the faces, then the axis vertices, in Z-order on the
        map (:func:`contourdtm._sorting.spatial_order`).
    z : ndarray (n,)
        Vertex elevations.
    triangles : ndarray (m, 3)
        Vertex indices, counter-clockwise; in Z-order of their centroids.
    vertex_kind : ndarray (n,) of int8
        ``CONTOUR_VERTEX``, ``FRAME_VERTEX``, ``AXIS_VERTEX``,
        ``SPOT_VERTEX`` (a spot height, carrying its value) or
        ``BREAK_VERTEX`` (made by :func:`contourdtm.smooth.split_four`).
    vertex_line : ndarray (n,)
        Contour line of contour vertices, -1 otherwise.
    origin : ndarray (2,)
    crs : object
    n_input : int
        Number of input contour vertices.
    axis : MedialAxis
        The axis the triangles were built on.
    axis_z : ndarray
        Elevations of the axis vertices (``axis.xy``).
    axis_kind : ndarray
        Classes of the axis vertices (see :data:`contourdtm.axis.KINDS`).
    faces : Faces
        The face decomposition.
    stats : dict
        Counts of the stages (for logs and reports).
    frame : tuple
        The map frame (xmin, ymin, xmax, ymax), local coordinates.
    breaks : ndarray (m, 3), optional
        The smoothing's breaks (:func:`contourdtm.smooth.half_height_breaks`):
        the elevation at the midpoint of each triangle's side k (corner k to
        corner k + 1). Each triangle then stands for its four (corners 0, 1,
        2, then the middle one, through those midpoints), and the gridding
        evaluates them so without making them;
        :func:`contourdtm.smooth.split_four` makes them (the TIN files hold
        them). None: the triangles are the surface.
    """

    xy: np.ndarray
    z: np.ndarray
    triangles: np.ndarray
    vertex_kind: np.ndarray
    vertex_line: np.ndarray
    origin: np.ndarray
    crs: object
    n_input: int
    axis: MedialAxis
    axis_z: np.ndarray
    axis_kind: np.ndarray
    faces: Faces
    stats: dict
    frame: tuple | None = None
    breaks: np.ndarray | None = None

    def __post_init__(self):
        if self.breaks is not None and np.shape(self.breaks) != (len(self.triangles), 3):
            raise ValueError(f"breaks must have one row of three per triangle ({len(self.triangles)}, 3), not "
                             f"shape {np.shape(self.breaks)}: replace the triangles and their breaks together")

    def in_frame(self, xy: np.ndarray) -> np.ndarray:
        """Whether local points ``xy`` lie in the map frame."""
        if self.frame is None:
            return np.ones(len(xy), bool)
        x0, y0, x1, y1 = self.frame
        return (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)

    def triangles_in_frame(self) -> np.ndarray:
        """The triangles that reach into the map frame (the TIN goes on beyond
        it, where the contours are closed)."""
        if self.frame is None:
            return self.triangles
        x0, y0, x1, y1 = self.frame
        return self.triangles[_reaching(np.ascontiguousarray(self.xy, dtype=np.float64),
                                        np.ascontiguousarray(self.triangles, dtype=np.int64), x0, y0, x1, y1)]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the map frame, in map coordinates (the
        triangles go on beyond it, where the contours are closed)."""
        if self.frame is not None:
            x0, y0, x1, y1 = self.frame
            return (float(x0 + self.origin[0]), float(y0 + self.origin[1]), float(x1 + self.origin[0]),
                    float(y1 + self.origin[1]))
        lo, hi = extent(self.xy)
        lo, hi = lo + self.origin, hi + self.origin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def grid(self, like: Any = None, *, transform: Any = None, shape: tuple[int, int] | None = None, crs: Any = None,
             **kw: Any) -> Grid:
        """Grid the TIN: ``contourdtm.grid_tin(self, ...)``, kept as a method for convenience.

        The TIN stage lies below the raster stage and does not import it: the method calls the
        gridder that :mod:`contourdtm.grid` registers with :func:`register_gridder` when the
        package is imported (its :func:`contourdtm.grid.grid_tin`, which also reads a raster's
        path as ``like``).

        Parameters
        ----------
        like, transform, shape, crs, **kw
            As for :func:`contourdtm.grid.grid_tin`.

        Returns
        -------
        Grid

        Raises
        ------
        RuntimeError
            No gridder is registered (the package's import registers one).
        """
        if _gridder is None:
            raise RuntimeError("no gridder registered: import contourdtm and call contourdtm.grid_tin(tin, ...)")
        return _gridder(self, like=like, transform=transform, shape=shape, crs=crs, **kw)


#: What :meth:`TIN.grid` calls: set by :func:`register_gridder`.
_gridder: Callable[..., Grid] | None = None


def register_gridder(func: Callable[..., Grid]) -> Callable[..., Grid]:
    """Make ``func`` what :meth:`TIN.grid` calls.

    :mod:`contourdtm.grid` registers its :func:`~contourdtm.grid.grid_tin` when the package is
    imported, so that the method grids without the TIN stage importing the raster stage above it.

    Parameters
    ----------
    func : callable
        ``func(tin, like=None, *, transform=None, shape=None, crs=None, **kw) -> Grid``.

    Returns
    -------
    callable
        ``func``, so that this can decorate it.
    """
    global _gridder
    _gridder = func
    return func


@kernel(lambda *a: len(a[1]))
def _reaching(xy, tri, x0, y0, x1, y1):
    """Whether each triangle's bounding box reaches into the box (x0, y0, x1, y1), the corners read one
    triangle at a time (gathered at once, those of 39 M triangles take 1.9 GB)."""
    keep = np.empty(len(tri), np.bool_)
    for t in numba.prange(len(tri)):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        keep[t] = (max(xy[a, 0], xy[b, 0], xy[c, 0]) > x0 and min(xy[a, 0], xy[b, 0], xy[c, 0]) < x1 and
                   max(xy[a, 1], xy[b, 1], xy[c, 1]) > y0 and min(xy[a, 1], xy[b, 1], xy[c, 1]) < y1)
    return keep


#: A side (a, b) between two contour points is a neck when its half length is below this fraction of
#: the distance from its midpoint to the nearer of the two axis vertices across it (see :func:`_fans`).
NECK = 0.1


@numba.njit(cache=True, inline=inline_in_parallel)
def _neck(pxy, pline, axy, a, b, i, j, delta):
    """Whether side (a, b), between the axis vertices i and j, is a neck (see :func:`_fans`)."""
    if pline[a] < 0 or pline[b] < 0:
        return False
    mx, my = 0.5 * (pxy[a, 0] + pxy[b, 0]), 0.5 * (pxy[a, 1] + pxy[b, 1])
    ux, uy, wx, wy = axy[i, 0] - mx, axy[i, 1] - my, axy[j, 0] - mx, axy[j, 1] - my
    if ux * wx + uy * wy >= 0:  # the Voronoi edge does not cross the side
        return False
    h = 0.5 * np.hypot(pxy[b, 0] - pxy[a, 0], pxy[b, 1] - pxy[a, 1])
    return h < delta * min(np.hypot(ux, uy), np.hypot(wx, wy))


@kernel(lambda *a: len(a[0]))
def _fans(at, simp, con, nb, vid, clamped, ax_id, pxy, pline, axy, delta, neck_id):
    """The triangles of the axis triangles' sides (see the module's notes): for each side k (edge
    opposite corner k, from corner k + 1 to k + 2) of each axis triangle i (axis vertex ``ax_id[i]``,
    its neighbour across that side ``nb[at[i], k]``, whose axis triangle is ``vid[nb]``):

    * a contour or frame segment, a side without a neighbour, or a side of or next to a clamped
      triangle: (a, b, v), base on the contour (or the edge), apex on the axis;
    * otherwise, once per pair (from the lower axis triangle): (a, v, v') and (b, v, v'), base on
      the axis (the Voronoi edge v v'), apex on a contour point;
    * except at a neck: a side between two contour points, crossed by its Voronoi edge, and shorter
      than ``2 delta`` times the distance from its midpoint m to v or v'. There two contours come
      close (at a saddle, gdal_contour's lines of one level pass micrometres apart), the axis is
      nearest them at m, and the Voronoi edge alone would carry the heights of v and v' across
      it; m becomes an axis vertex (``neck_id`` on, in order) and the four (a, v, m), (a, m, v'),
      (b, v, m), (b, m, v') replace the two.

    Rows: for k = 0, 1, 2 in turn, the first kind, then the (a, v, v') ones, then the (b, v, v') ones,
    each in the order of the axis triangles; then the necks' four each. Also returns the necks'
    sides (a, b): row q is that of the neck vertex ``neck_id + q``.

    In parallel over blocks of axis triangles: a first pass classifies the sides and counts each
    block's rows of each kind, a second writes them where those counts put them (the same rows, in
    the same order, as one pass in turn would). ``simp``, ``con`` and ``nb`` are the faces' triangles'
    vertices, constrained sides and neighbours, read in place: axis triangle i is face triangle
    ``at[i]``."""
    n = len(at)
    kind = np.zeros((n, 3), np.int8)
    nblk = max(1, min(n, 512))
    bs = (n + nblk - 1) // nblk
    cnt = np.zeros((3, nblk, 3), np.int64)  # per side k and block: rows of each kind (1, 2 and 3: a neck)
    for blk in numba.prange(nblk):
        for k in range(3):
            for i in range(blk * bs, min(n, (blk + 1) * bs)):
                t = at[i]
                has = nb[t, k] >= 0
                j = vid[max(nb[t, k], 0)]
                if con[t, k] or not has or clamped[i] or clamped[j]:
                    kind[i, k] = 1
                elif j > i:
                    if _neck(pxy, pline, axy, simp[t, (k + 1) % 3], simp[t, (k + 2) % 3], i, j, delta):
                        kind[i, k] = 3
                    else:
                        kind[i, k] = 2
                if kind[i, k]:
                    cnt[k, blk, kind[i, k] - 1] += 1
    # each block's first row of each kind: per k, the first kind, then the (a, v, v'), then the (b, v, v');
    # then the necks' four each, in the order of k, then of the axis triangles
    first = np.empty((3, nblk, 3), np.int64)
    pos = 0
    for k in range(3):
        n1, n2 = cnt[k, :, 0].sum(), cnt[k, :, 1].sum()
        o, p1 = pos, pos + n1
        for blk in range(nblk):
            first[k, blk, 0], first[k, blk, 1] = o, p1
            o += cnt[k, blk, 0]
            p1 += cnt[k, blk, 1]
        pos += n1 + 2 * n2
    n_neck = cnt[:, :, 2].sum()
    q = 0
    for k in range(3):
        for blk in range(nblk):
            first[k, blk, 2] = q
            q += cnt[k, blk, 2]
    out = np.empty((pos + 4 * n_neck, 3), np.int64)
    necks = np.empty((n_neck, 2), np.int64)
    for blk in numba.prange(nblk):
        for k in range(3):
            o, p1, q = first[k, blk, 0], first[k, blk, 1], first[k, blk, 2]
            p2 = p1 + cnt[k, :, 1].sum()
            p4 = pos + 4 * q
            for i in range(blk * bs, min(n, (blk + 1) * bs)):
                t = at[i]
                a, b, v = simp[t, (k + 1) % 3], simp[t, (k + 2) % 3], ax_id[i]
                if kind[i, k] == 1:
                    out[o, 0], out[o, 1], out[o, 2] = a, b, v
                    o += 1
                elif kind[i, k] == 2:
                    vv = ax_id[vid[nb[t, k]]]
                    out[p1, 0], out[p1, 1], out[p1, 2] = a, v, vv
                    out[p2, 0], out[p2, 1], out[p2, 2] = b, v, vv
                    p1 += 1
                    p2 += 1
                elif kind[i, k] == 3:
                    vv, m = ax_id[vid[nb[t, k]]], neck_id + q
                    necks[q, 0], necks[q, 1] = a, b
                    out[p4, 0], out[p4, 1], out[p4, 2] = a, v, m
                    out[p4 + 1, 0], out[p4 + 1, 1], out[p4 + 1, 2] = a, m, vv
                    out[p4 + 2, 0], out[p4 + 2, 1], out[p4 + 2, 2] = b, v, m
                    out[p4 + 3, 0], out[p4 + 3, 1], out[p4 + 3, 2] = b, m, vv
                    p4 += 4
                    q += 1
    return out, necks


@kernel(lambda *a: len(a[1]))
def _orient(xy, tri, rel):
    """The triangles with three distinct vertices and twice their area above ``rel`` times the sum of
    its two products' magnitudes (its rounding error is below 4e-16 of that sum, Shewchuk's bound), in
    order, those clockwise turned counter-clockwise (``tri`` is changed in place; the rows kept are a
    new array, written in one pass: numpy's ``tri[keep]`` of the 9.7 M rows at 1e6 vertices took 0.6 s).
    The test is relative to the triangle, not to the map: the needles of a neck, micrometres wide
    and metres long, stay (a tolerance of 1e-14 of the map's size squared dropped them on a 47 km
    map, and left a hole)."""
    keep = np.empty(len(tri), np.bool_)
    for t in numba.prange(len(tri)):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        p = (xy[b, 0] - xy[a, 0]) * (xy[c, 1] - xy[a, 1])
        q = (xy[b, 1] - xy[a, 1]) * (xy[c, 0] - xy[a, 0])
        area2 = p - q
        keep[t] = a != b and b != c and a != c and abs(area2) > rel * (abs(p) + abs(q))
        if keep[t] and area2 < 0:
            tri[t, 1], tri[t, 2] = c, b
    out = np.empty((keep.sum(), 3), tri.dtype)
    m = 0
    for t in range(len(tri)):
        if keep[t]:
            out[m, 0], out[m, 1], out[m, 2] = tri[t, 0], tri[t, 1], tri[t, 2]
            m += 1
    return out


@kernel(lambda *a: len(a[1]))
def _renumbered(tri, order, where):
    """``where[tri[order]]``: the rows in that order, their vertices renumbered (in parallel)."""
    out = np.empty((len(order), 3), np.int64)
    for i in numba.prange(len(order)):
        for k in range(3):
            out[i, k] = where[tri[order[i], k]]
    return out


@numba.njit(cache=True)
def _hash_keys(q, bits):
    """A ``bits``-bit hash of each integer row (x, y) (Fibonacci hashing of the two, mixed)."""
    out = np.empty(len(q), np.int64)
    shift, ma, mb = np.uint64(64 - bits), np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F)
    for i in range(len(q)):
        out[i] = np.int64(((np.uint64(q[i, 0]) * ma) ^ (np.uint64(q[i, 1]) * mb)) >> shift)
    return out


@kernel(lambda *a: len(a[1]))
def _heads(q, order, start):
    """Per row of ``q``, the least index of a row equal to it, the rows grouped by hash (``order``,
    ``start``: CSR, indices ascending within a group); equal rows share a group."""
    head = np.arange(len(q))
    for g in numba.prange(len(start) - 1):
        for a in range(start[g], start[g + 1]):
            i = order[a]
            for b in range(start[g], a):
                j = order[b]
                if q[j, 0] == q[i, 0] and q[j, 1] == q[i, 1]:
                    head[i] = head[j]
                    break
    return head


def _coinciding(q):
    """Of integer rows (n, 2): for each, the least index of a row equal to it (what ``np.unique(q,
    axis=0, return_index=True, return_inverse=True)`` gives as ``index[inverse]``), by a counting sort
    on a hash of the rows (expected O(n); a sort of 2.8 M rows took 0.3 s)."""
    q = np.ascontiguousarray(q, np.int64)
    if not len(q):
        return np.zeros(0, np.int64)
    bits = max(1, int(np.ceil(np.log2(len(q)))) - 1)  # two rows a group, on average
    order, start = group(_hash_keys(q, bits), 1 << bits)
    return _heads(q, order, start)


def assemble(faces: Faces, axis: MedialAxis, heights: Heights, *, crs=None, origin=None, n_input=0,
             stats=None, frame=None) -> TIN:
    """Build the paper's triangles from the faces, the axis and the heights."""
    npts = len(faces.points)
    n_ax = axis.n
    # axis vertices that coincide (co-circular samples) are merged
    scale = max(faces.frame[2] - faces.frame[0], faces.frame[3] - faces.frame[1])
    q = np.round(axis.xy / (1e-9 * scale)).astype(np.int64)
    # merged vertices in first-appearance order (deterministic): each one's first, and its place among them
    head = _coinciding(q)
    mark = head == np.arange(len(q))
    rep = np.flatnonzero(mark)
    ax_id = npts + (np.cumsum(mark) - 1)[head]

    vid = np.full(len(faces.simplices), -1, dtype=np.int64)
    vid[axis.tri] = np.arange(n_ax)
    tri, necks = _fans(np.ascontiguousarray(axis.tri, dtype=np.int64),
                       np.ascontiguousarray(faces.simplices, dtype=np.int64), np.ascontiguousarray(faces.constrained),
                       np.ascontiguousarray(faces.neighbors, dtype=np.int64), vid,
                       np.ascontiguousarray(axis.clamped), ax_id,
                       np.ascontiguousarray(faces.points, dtype=np.float64), np.ascontiguousarray(faces.line),
                       np.ascontiguousarray(axis.xy, dtype=np.float64), NECK, npts + len(rep))
    # a neck's vertex: the midpoint of its side, at the mean of its two contour points (the paper's
    # main-line rule; of one level, that level)
    xy = np.vstack([faces.points[:npts], axis.xy[rep], faces.points[necks].mean(axis=1)])
    z = np.r_[heights.points[:npts], heights.axis[rep], heights.points[necks].mean(axis=1)]
    # drop degenerate triangles (merged vertices, zero area), the others counter-clockwise
    tri = _orient(xy, tri, 1e-12)
    # the axis vertices (after the faces' points, which keep their order, the input vertices first) and the
    # triangles in Z-order on the map, so that what is near on the map is near in memory for the stages that
    # follow (at 1e6 vertices, benchmarks/speed.py: smoothing 4.7-5.0 -> 2.6-3.2 s, gridding 20-26 -> 17-18 s)
    order, torder = spatial_order(xy[npts:], bounds=faces.frame), spatial_order(xy, tri, bounds=faces.frame)
    where = np.arange(len(xy))
    where[npts + order] = np.arange(npts, len(xy))
    xy[npts:], z[npts:] = xy[npts:][order], z[npts:][order]
    tri = _renumbered(tri, torder, where)
    kind = np.r_[np.select([faces.line[:npts] >= 0, faces.line[:npts] == SPOT], [CONTOUR_VERTEX, SPOT_VERTEX],
                           FRAME_VERTEX),
                 np.full(len(rep) + len(necks), AXIS_VERTEX)].astype(np.int8)
    vline = np.r_[np.where(faces.line[:npts] >= 0, faces.line[:npts], -1), np.full(len(rep) + len(necks), -1)]
    st = dict(stats or {})
    st.update(n_triangles=int(len(tri)), n_vertices=int(len(xy)), n_axis_vertices=int(len(rep) + len(necks)),
              n_necks=int(len(necks)),
              n_faces=int(faces.n_faces), n_split=int(faces.n_split), n_clamped=int(axis.n_clamped))
    return TIN(xy=xy, z=z, triangles=tri, vertex_kind=kind, vertex_line=vline,
               origin=np.asarray(origin if origin is not None else np.zeros(2)), crs=crs, n_input=n_input,
               axis=axis, axis_z=heights.axis, axis_kind=heights.kind, faces=faces, stats=st,
               frame=tuple(frame) if frame is not None else None)
