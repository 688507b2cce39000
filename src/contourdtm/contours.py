"""Contours: the input lines with their levels, cleaned and sampled.

The paper's preprocessing (section "The Contour-to-Grid Proposed Solution",
*Preprocessing of contours*): "all the contours are assumed distinct and without
gaps". This module turns shapely lines and their levels into a compact
:class:`ContourSet` of numpy arrays, repairs what can be repaired without
changing the map (consecutive duplicate vertices, the repeated closing vertex of
a ring), reports it, and refuses what cannot (missing or non-finite levels).

All coordinates are stored relative to a local origin (``origin``), so that
large map coordinates (UTM northings of 5e6, the British grid) cost no
precision in the geometric predicates downstream.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numba
import numpy as np
import shapely
from numpy.typing import ArrayLike

from ._sorting import extent, group
from .errors import InputError
from .fields import check_crs, first_xy, is_number, pick_field

__all__ = ["ContourSet", "Problem", "Repair", "Samples", "from_lines", "detect_interval", "sample_contours", "refine_samples", "clip_contours",
           "extend_to_frame", "separate_touches", "snap_gaps"]

log = logging.getLogger(__name__)

#: The end of the message of a ring kept as a vertex at its level (:func:`from_lines`).
KEPT_AS_VERTEX = "kept as a vertex at its level"

#: Consecutive vertices of a line closer than this fraction of the map's
#: diagonal are merged (and the merge is reported).
MERGE_TOL = 1e-7


@dataclass(frozen=True)
class Problem:
    """One problem of a contour map, in map coordinates (:func:`contourdtm.checks.check_contours`).

    Attributes
    ----------
    kind : str
        What is wrong (:data:`contourdtm.checks.KINDS`).
    fid, other : int, int or None
        The feature, and the other one involved.
    x, y : float
        Where.
    level : float
        The level of ``fid``.
    message : str
        What is wrong, in a few words.
    """

    kind: str
    fid: int
    other: int | None
    x: float
    y: float
    level: float
    message: str

    def __str__(self):
        other = "" if self.other is None else " (two of its pieces)" if self.other == self.fid else f" and {self.other}"
        return f"{self.kind}: {self.message}, feature {self.fid}{other}, at ({self.x:.3f}, {self.y:.3f})"


@dataclass(frozen=True)
class Repair(Problem):
    """One repair of a contour map: a :class:`Problem` that was mended, with by how much.

    ``kind`` is the class of the repair (:data:`contourdtm.repair.CLASSES`): ``self``, ``touch``,
    ``overlap``, ``join``, ``cross``, ``gap``, ``frame``, ``ring`` or ``vertex``; ``message`` says
    what was wrong and what changed.

    Attributes
    ----------
    change : float
        How far the map moved there, in map units (the largest distance of a
        removed or moved piece of line from the repaired line; 0 for a join).
    """

    change: float = 0.0


@dataclass(frozen=True)
class ContourSet:
    """Contour lines as flat arrays.

    Attributes
    ----------
    coords : ndarray (N, 2)
        Vertex coordinates relative to ``origin``. A closed ring does not repeat
        its first vertex at the end; ``closed`` says it wraps.
    offsets : ndarray (M + 1,)
        Line ``i`` is ``coords[offsets[i]:offsets[i + 1]]``.
    levels : ndarray (M,)
        Elevation of each line.
    fids : ndarray (M,)
        Source feature id of each line (parts of a MultiLineString share it).
    closed : ndarray (M,) of bool
        Whether the line is a closed ring.
    origin : ndarray (2,)
        Add it to ``coords`` to get map coordinates.
    crs : object
        Whatever the reader found (a pyproj CRS or None).
    repairs : dict
        What was repaired or skipped while building the set, by kind.
    log : tuple of Repair
        The repairs made so far, one record each, in order.
    """

    coords: np.ndarray
    offsets: np.ndarray
    levels: np.ndarray
    fids: np.ndarray
    closed: np.ndarray
    origin: np.ndarray
    crs: object = None
    repairs: dict = field(default_factory=dict)
    log: tuple = ()

    @property
    def n_lines(self) -> int:
        return len(self.levels)

    @property
    def n_vertices(self) -> int:
        return len(self.coords)

    def line_of_vertex(self) -> np.ndarray:
        """Line index of every vertex."""
        return np.repeat(np.arange(self.n_lines), np.diff(self.offsets))

    def segments(self) -> np.ndarray:
        """Vertex index pairs (K, 2) of all segments, rings wrapped."""
        n = np.diff(self.offsets)
        start = self.offsets[:-1]
        nseg = np.where(self.closed, n, n - 1)
        line = np.repeat(np.arange(self.n_lines), nseg)
        k = np.arange(nseg.sum()) - np.repeat(np.cumsum(nseg) - nseg, nseg)
        a = start[line] + k
        b = np.where(self.closed[line] & (k == n[line] - 1), start[line], a + 1)
        return np.column_stack([a, b])

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) in map coordinates."""
        lo, hi = extent(self.coords)
        lo, hi = lo + self.origin, hi + self.origin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def geometries(self) -> np.ndarray:
        """The lines as shapely LineStrings in map coordinates (rings closed)."""
        if self.n_lines == 0:
            return np.zeros(0, dtype=object)
        # the vertices of each line in order, a closed ring's first one again after its last: one call
        cnt = np.diff(self.offsets) + self.closed
        start = np.r_[0, np.cumsum(cnt)[:-1]]
        idx = np.arange(int(cnt.sum())) - np.repeat(start - self.offsets[:-1], cnt)
        idx[(start + cnt - 1)[self.closed]] = self.offsets[:-1][self.closed]
        return shapely.linestrings(self.coords[idx] + self.origin, indices=np.repeat(np.arange(self.n_lines), cnt))


def _count(repairs, key, n):
    if n:
        repairs[key] = repairs.get(key, 0) + int(n)


def _diagonal(xy) -> float:
    """The length of the diagonal of the points' bounding box."""
    lo, hi = extent(xy)
    return float(np.hypot(*(hi - lo)))


def from_lines(geoms: Any, levels: ArrayLike | None = None, fids: ArrayLike | None = None, crs: Any = None,
               origin: ArrayLike | None = None, join: bool = True, *, field: str | None = None) -> ContourSet:
    """Build a :class:`ContourSet` from shapely lines and their levels.

    Parameters
    ----------
    geoms : sequence of shapely LineString / MultiLineString / LinearRing, or a GeoDataFrame or GeoSeries
        The contour lines, in map coordinates. A geopandas GeoDataFrame
        gives its levels from the column ``field`` (default: detected as
        :func:`contourdtm.io.read_contours` detects it: the one numeric
        column named like an elevation, :data:`contourdtm.io.ELEVATION_NAMES`;
        none: the Z of 3D lines), its CRS, and its feature ids from its index
        (an index that is not of integers: the positions 0..n-1). A
        GeoSeries gives its CRS and ids; its levels come from ``levels``
        or Z. A geographic CRS is refused, as by ``read_contours``.
    levels : array_like, optional
        One elevation per geometry. When omitted, the Z of the (3D) lines is
        used; a line whose vertices do not share one Z is refused.
    fids : array_like of int, optional
        Source feature ids, used in messages (default: 0..n-1, or the
        GeoDataFrame's index).
    crs : optional
        Carried along unchanged (default: the GeoDataFrame's or GeoSeries'
        CRS).
    origin : (float, float), optional
        Local origin; default: the lower left corner of the lines' bounds,
        rounded down to a whole number.
    join : bool
        Join lines of one level that meet end to end (reported as a repair).
    field : str, optional
        The level column of a GeoDataFrame (matched exactly, else
        case-insensitively).

    Returns
    -------
    ContourSet

    Raises
    ------
    InputError
        No usable line, a missing or non-finite level, a 2D line without a
        level; for a GeoDataFrame: no column ``field``, several columns named
        like an elevation, a non-numeric level, a geographic CRS.

    Examples
    --------
    >>> import shapely
    >>> cs = from_lines([shapely.LineString([(0, 0), (10, 0)]), shapely.LineString([(0, 5), (10, 5)])],
    ...                 [100.0, 110.0])
    >>> cs.n_lines, cs.levels.tolist()
    (2, [100.0, 110.0])
    """
    if _is_geopandas(geoms):
        geoms, levels, fids, crs = _from_geopandas(geoms, levels, fids, crs, field)
    elif field is not None:
        raise TypeError("field= names a column of a GeoDataFrame; for shapely lines give levels=")
    geoms = np.asarray(geoms, dtype=object)
    n = len(geoms)
    fids = np.arange(n) if fids is None else np.asarray(fids)
    repairs: dict = {}
    if n == 0:
        raise InputError("no line features in the input")
    missing = shapely.is_missing(geoms) | shapely.is_empty(geoms)
    _count(repairs, "empty geometries skipped", missing.sum())
    for j in np.flatnonzero(missing):
        log.warning("skipped feature %s: empty geometry", fids[j])
    types = shapely.get_type_id(geoms)
    ok = ~missing
    bad = ok & ~np.isin(types, [1, 2, 5])  # LineString, LinearRing, MultiLineString
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"not a line geometry ({shapely.get_type_id(geoms[i])} is "
                         f"{geoms[i].geom_type})", fid=fids[i])
    if levels is not None:
        levels = np.asarray(levels, dtype=np.float64)
        if levels.shape != (n,):
            raise InputError(f"{len(levels)} levels for {n} lines")
        nonfinite = ok & ~np.isfinite(levels)
        if nonfinite.any():
            i = int(np.flatnonzero(nonfinite)[0])
            xy = shapely.get_coordinates(geoms[i])[0]
            raise InputError("contour level is missing or not a finite number", fid=fids[i], xy=xy)
    # explode multi-lines into parts
    parts, pidx = shapely.get_parts(geoms[ok], return_index=True)
    src = np.flatnonzero(ok)[pidx]
    has_z = shapely.has_z(parts)
    coords, cidx = shapely.get_coordinates(parts, include_z=levels is None, return_index=True)
    if levels is None:
        if not has_z.all():
            i = src[np.flatnonzero(~has_z)[0]]
            raise InputError("no elevation: the line is 2D and no elevation field was given",
                             fid=fids[i], xy=shapely.get_coordinates(geoms[i])[0])
        z = coords[:, 2]
        coords = coords[:, :2]
        zmin = np.full(len(parts), np.inf)
        zmax = np.full(len(parts), -np.inf)
        np.minimum.at(zmin, cidx, z)
        np.maximum.at(zmax, cidx, z)
        bad = ~np.isfinite(zmin) | ~np.isfinite(zmax) | (zmax - zmin > 1e-9 * np.maximum(1, np.abs(zmax)))
        if bad.any():
            p = int(np.flatnonzero(bad)[0])
            raise InputError("the Z of a contour line is not one finite level",
                             fid=fids[src[p]], xy=coords[cidx == p][0])
        part_level = zmin
    else:
        part_level = levels[src]
    finite = np.isfinite(coords[:, 0]) & np.isfinite(coords[:, 1])  # (numpy's all(axis=1) of pairs is slow)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        p = int(cidx[k])
        near = np.flatnonzero(finite & (cidx == p))  # located at the nearest finite vertex of the line
        xy = coords[near[np.argmin(np.abs(near - k))]] if len(near) else None
        raise InputError(f"non-finite coordinate (vertex {k - int(np.flatnonzero(cidx == p)[0])} is "
                         f"{', '.join(f'{v:g}' for v in coords[k])}) in a contour line", fid=fids[src[p]], xy=xy)
    if origin is None:
        origin = np.floor(extent(coords)[0]) if len(coords) else np.zeros(2)
    origin = np.asarray(origin, dtype=np.float64)
    local = coords - origin

    # rings: first vertex repeated at the end (within the merge tolerance)
    tol = MERGE_TOL * max(1.0, _diagonal(local)) if len(local) else 0.0
    npart = len(parts)
    first = np.r_[0, np.flatnonzero(cidx[1:] != cidx[:-1]) + 1] if len(cidx) else np.zeros(0, int)
    last = np.r_[first[1:] - 1, len(cidx) - 1] if len(cidx) else np.zeros(0, int)
    closed = (np.hypot(*(local[first] - local[last]).T) <= tol) & (last > first)
    part_xy = local[first]  # where a part is, should cleaning leave nothing of it
    drop = np.zeros(len(local), bool)
    drop[last[closed]] = True
    local, cidx = local[~drop], cidx[~drop]
    local, cidx, merged, spikes = _clean(local, cidx, closed, tol)
    for what, at in (("duplicate or near-duplicate consecutive vertices merged", merged),
                     ("spike vertices removed (the line turned back on itself)", spikes)):
        _count(repairs, what, len(at))
        if len(at):
            _report(what, fids[src[at[:, 0].astype(np.int64)]], at[:, 1:] + origin)
    nv = np.bincount(cidx, minlength=npart)
    # a ring of two distinct vertices is a slit at its level: kept as a line of its two vertices
    slit = closed & (nv == 2)
    closed = closed & ~slit
    records = []
    for p in np.flatnonzero(slit):
        a = local[cidx == p]
        records.append(Repair("ring", int(fids[src[p]]), None, *(a[0] + origin), float(part_level[p]),
                              f"a ring of level {part_level[p]:g} collapsed to a segment of "
                              f"{float(np.hypot(*(a[1] - a[0]))):g}: kept as that line"))
    # a line of one distinct vertex (a ring around one cell that is at the level): a top or a pit of the
    # data, kept as a vertex at its level (the pipeline makes it a spot height)
    short = nv < 2
    for p in np.flatnonzero(short):
        records.append(Repair("ring", int(fids[src[p]]), None, *(part_xy[p] + origin), float(part_level[p]),
                              f"a {'ring' if closed[p] else 'line'} of level {part_level[p]:g} smaller than "
                              f"{tol:g}: {KEPT_AS_VERTEX}"))
    _count(repairs, "rings kept as a line or a vertex at their level", len(records))
    if records:
        log.warning("contours: %d rings or lines too small to triangulate kept as a vertex or a segment at their "
                    "level (features %s%s; e.g. at (%.3f, %.3f))", len(records),
                    ", ".join(str(r.fid) for r in records[:10]), ", ..." if len(records) > 10 else "",
                    records[0].x, records[0].y)
    if short.any():
        keepv = ~short[cidx]
        local, cidx = local[keepv], cidx[keepv]
        nv = nv[~short]
        src, part_level, closed = src[~short], part_level[~short], closed[~short]
    if len(nv) == 0:
        raise InputError("no usable line features in the input")
    offsets = np.r_[0, np.cumsum(nv)].astype(np.int64)
    cs = ContourSet(coords=np.ascontiguousarray(local), offsets=offsets, levels=part_level.astype(np.float64),
                    fids=np.asarray(fids)[src], closed=closed, origin=origin, crs=crs, repairs=repairs,
                    log=tuple(records))
    if join:
        cs = _join_end_to_end(cs)
    for k, v in cs.repairs.items():
        log.info("contours: %s: %d", k, v)
    return cs


def _is_geopandas(obj) -> bool:
    """Whether ``obj`` is a geopandas GeoDataFrame or GeoSeries (without importing geopandas)."""
    return any(c.__module__.split(".")[0] == "geopandas" for c in type(obj).__mro__) and hasattr(obj, "geometry")


def _from_geopandas(obj, levels, fids, crs, field):
    """(geometries, levels, fids, crs) of a GeoDataFrame or GeoSeries, for :func:`from_lines`."""
    what = "the GeoDataFrame" if hasattr(obj, "columns") else "the GeoSeries"
    geoms = np.asarray(obj.geometry.array, dtype=object)
    if fids is None:
        fids = obj.index.to_numpy() if obj.index.dtype.kind in "iu" else np.arange(len(obj))
    fids = np.asarray(fids)
    if crs is None and obj.crs is not None:
        crs = check_crs(obj.crs, what, shapely.to_wkb(geoms[:1000]))
    if not hasattr(obj, "columns"):
        if field is not None:
            raise TypeError("a GeoSeries has no columns: give its levels with levels=")
    elif levels is not None:
        if field is not None:
            raise TypeError("give field= (a GeoDataFrame's column) or levels=, not both")
    else:
        cols = [c for c in obj.columns if c != obj.geometry.name]
        info = {"fields": [str(c) for c in cols], "dtypes": [str(obj[c].dtype).lower() for c in cols]}
        name = pick_field(info, field, what, None, option="field=")
        if name is not None:
            col = obj[cols[info["fields"].index(name)]]
            try:
                levels = col.to_numpy(dtype=np.float64, na_value=np.nan)
            except (TypeError, ValueError):
                bad = next(i for i, v in enumerate(col) if not is_number(v))
                raise InputError(f"elevation field {name!r} is not numeric ({col.iloc[bad]!r})", fid=fids[bad],
                                 xy=first_xy(geoms[bad])) from None
    return geoms, levels, fids, crs


def _report(what, fids, xy, shown=10):
    """One warning for a repair of vertices: how many, the features (the first ``shown``; all of them
    at INFO), where the first one was."""
    u = [str(f) for f in dict.fromkeys(np.asarray(fids).tolist())]
    log.warning("contours: %d %s (feature%s %s%s; e.g. at (%.3f, %.3f))", len(xy), what, "s" if len(u) > 1 else "",
                ", ".join(u[:shown]), ", ..." if len(u) > shown else "", *xy[0])
    if len(u) > shown:
        log.info("contours: %s: features %s", what, ", ".join(u))


def _join_end_to_end(cs: ContourSet) -> ContourSet:
    """Join the lines of one level that meet end to end (a contour split into
    several features) into one line, as ``shapely.line_merge`` does; the joined
    line keeps the smallest of their feature ids. Lines that meet three or more
    at a point are left as they are (and refused later, with where)."""
    op = np.flatnonzero(~cs.closed)
    if len(op) < 2:
        return cs
    o = cs.offsets
    ends = np.vstack([cs.coords[o[op]], cs.coords[o[op + 1] - 1]])
    owner = np.r_[op, op]
    key = np.column_stack([ends, cs.levels[owner]])
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    shared = cnt[inv] == 2
    involved = np.unique(owner[shared])
    if not len(involved):
        return cs
    out, n_parts = _merge_per_level(cs, involved, report="lines of one level that meet end to end joined")
    _count(out.repairs, "lines of one level that meet end to end joined", max(len(involved) - n_parts, 0))
    first = np.unique(inv[shared], return_index=True)[1]
    at = np.flatnonzero(shared)[first]
    records = []
    for k in at:  # one per meeting point (its two lines: the two ends there)
        two = np.flatnonzero(shared & (inv == inv[k]))
        a, b = sorted(int(cs.fids[owner[e]]) for e in two)
        records.append(Repair("join", a, b if b != a else None, *(ends[k] + cs.origin), float(cs.levels[owner[k]]),
                              f"pieces of a contour of level {cs.levels[owner[k]]:g} met end to end: joined"))
    return replace(out, log=out.log + tuple(records))


def _merge_per_level(cs: ContourSet, involved, extra=(), extra_levels=(), report=None):
    """Rebuild ``cs`` with its lines ``involved`` (indices), and the lines
    ``extra`` (map coordinates) of levels ``extra_levels``, merged level by
    level with ``shapely.line_merge``; a merged line keeps the smallest feature
    id of the lines it covers. Vertices are not moved. A merged line that
    would cross or run along itself (lines that overlap: a duplicate, or
    one drawn back along another, also where it turns back at the join; or
    a line that crosses itself) is not made: its lines are kept as they were, for
    :func:`contourdtm.checks.check_contours` to report with their feature
    ids (a merge would hide a duplicate in one line, whose spikes
    :func:`from_lines` would then remove).

    With ``report`` (what was done), the features joined are logged.

    Returns (the new set, its repairs those of ``cs`` plus the rebuild's; the
    number of merged lines).
    """
    geoms = cs.geometries()
    extra, extra_levels = np.asarray(extra, dtype=object), np.asarray(extra_levels, dtype=np.float64)
    keep = np.ones(cs.n_lines, bool)
    keep[involved] = False
    new_g, new_l, new_f = list(geoms[keep]), list(cs.levels[keep]), list(cs.fids[keep])
    tree = shapely.STRtree(geoms[involved])
    tol = MERGE_TOL * max(1.0, _diagonal(cs.coords))

    def spiky(part):  # the join turns back on itself (from_lines would remove the spike, and more)
        c = shapely.get_coordinates(part)
        ring = bool(shapely.is_closed(part))
        c = c[:-1] if ring else c
        return len(_clean(c, np.zeros(len(c), np.int64), np.array([ring]), tol, max_rounds=1)[0]) < len(c)

    groups = []
    for lv in np.unique(cs.levels[involved]):
        sel = involved[cs.levels[involved] == lv]
        lines = list(geoms[sel]) + list(extra[extra_levels == lv])
        merged = shapely.get_parts(shapely.line_merge(shapely.multilinestrings(lines)))
        for part in merged:
            hit = involved[tree.query(part, predicate="covers")]
            if len(hit) > 1 and (not shapely.is_simple(part) or spiky(part)):
                new_g.extend(geoms[hit])
                new_l.extend([lv] * len(hit))
                new_f.extend(int(f) for f in cs.fids[hit])
                continue
            new_g.append(part)
            new_l.append(lv)
            new_f.append(int(cs.fids[hit].min()) if len(hit) else int(cs.fids[sel].min()))
            if len(hit) > 1:
                groups.append(" + ".join(str(f) for f in sorted(cs.fids[hit].tolist())))
    if report and groups:
        log.info("contours: %s: features %s%s", report, "; ".join(groups[:10]),
                 f"; ... ({len(groups)} in all)" if len(groups) > 10 else "")
    out = from_lines(np.array(new_g, dtype=object), np.array(new_l), fids=np.array(new_f), crs=cs.crs,
                     origin=cs.origin, join=False)
    rep = dict(cs.repairs)
    for k, v in out.repairs.items():
        rep[k] = rep.get(k, 0) + v
    return replace(out, repairs=rep, log=cs.log + out.log), len(new_g) - int(keep.sum())


def snap_gaps(contours: ContourSet, tolerance: float, frame: Sequence[float] | None = None) -> ContourSet:
    """Close the small gaps between line ends of one level.

    The paper's preprocessing (section "The Contour-to-Grid Proposed
    Solution", *Preprocessing of contours*) assumes the contours "distinct and
    without gaps": every contour closed or ending on the map frame. A contour
    broken by a small gap (a digitising slip) is repaired here: two open-line
    ends of the same level at most ``tolerance`` apart are joined by a segment
    between them. No vertex is moved: the two lines become one (which keeps
    the smaller feature id), or a line whose own ends are that close is
    closed into a ring.

    Each end is joined at most once, to its nearest candidate: candidate
    pairs are taken greedily by distance (ties by end index), so the result
    is deterministic. A join whose segment would cross or touch another
    contour (or another joining segment, or its own lines other than at the
    two ends) is not made, and the gap is left to be reported by
    :func:`contourdtm.checks.check_contours`. Ends on the frame, and ends that
    coincide with another end of their level (lines meeting three at a
    point), are never joined.

    Parameters
    ----------
    contours : ContourSet
        The contours (lines that meet end to end already joined, as
        :func:`from_lines` does).
    tolerance : float
        Largest gap closed, in map units; ``<= 0`` returns ``contours``.
    frame : (xmin, ymin, xmax, ymax), optional
        The map frame in map coordinates (default: ``contours.bounds()``);
        ends within ``MERGE_TOL`` times its diagonal of it are on the frame.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing was joined; else a new set, with
        ``repairs["gaps between line ends of one level snapped shut (<= TOL)"]``
        counting the joins (each is also logged, with where).
    """
    cs = contours
    op = np.flatnonzero(~cs.closed)
    if not tolerance > 0 or not len(op):
        return cs
    from scipy.spatial import cKDTree

    o = cs.offsets
    ends = np.vstack([cs.coords[o[op]], cs.coords[o[op + 1] - 1]]) + cs.origin
    owner = np.r_[op, op]
    lv = cs.levels[owner]
    x0, y0, x1, y1 = frame if frame is not None else cs.bounds()
    ftol = MERGE_TOL * np.hypot(x1 - x0, y1 - y0)
    usable = ((np.abs(ends[:, 0] - x0) > ftol) & (np.abs(ends[:, 0] - x1) > ftol) &
              (np.abs(ends[:, 1] - y0) > ftol) & (np.abs(ends[:, 1] - y1) > ftol))
    _, inv, cnt = np.unique(np.column_stack([ends, lv]), axis=0, return_inverse=True, return_counts=True)
    usable &= cnt[inv.ravel()] == 1
    a, b = cKDTree(ends).query_pairs(tolerance, output_type="ndarray").reshape(-1, 2).T
    # same level, and a line closing on itself needs three vertices
    ok = usable[a] & usable[b] & (lv[a] == lv[b]) & ((owner[a] != owner[b]) | (np.diff(o)[owner[a]] >= 3))
    a, b = a[ok], b[ok]
    d = np.hypot(*(ends[a] - ends[b]).T)
    geoms = cs.geometries()
    tree = shapely.STRtree(geoms)
    used = np.zeros(len(ends), bool)
    segs: list = []
    seg_levels: list = []
    records: list = []
    for k in np.lexsort((b, a, d)):
        i, j = a[k], b[k]
        if used[i] or used[j]:
            continue
        seg = shapely.linestrings(ends[[i, j]])
        hit = tree.query(seg, predicate="intersects")
        own = np.isin(hit, owner[[i, j]])
        # its own lines may only be met at the two ends (DE-9IM: interior of seg x interior, boundary of line)
        if (~own).any() or any(shapely.relate(seg, g)[:2] != "FF" for g in geoms[hit[own]]) or \
                (segs and shapely.intersects(seg, segs).any()):
            continue
        used[[i, j]] = True
        segs.append(seg)
        seg_levels.append(lv[i])
        fa, fb = cs.fids[owner[i]], cs.fids[owner[j]]
        who = (f"the ends of feature {fa}" if owner[i] == owner[j] else f"two pieces of feature {fa}" if fa == fb
               else f"features {min(fa, fb)} and {max(fa, fb)}")
        p = 0.5 * (ends[i] + ends[j])
        log.warning("contours: snapped a gap of %g between %s (level %g) at (%.3f, %.3f)", d[k], who, lv[i], *p)
        records.append(Repair("gap", int(min(fa, fb)), int(max(fa, fb)) if fa != fb else None, *p,
                              float(lv[i]), f"a gap of {d[k]:g} between line ends of level {lv[i]:g} snapped shut",
                              float(d[k])))
    if not segs:
        return cs
    out, _ = _merge_per_level(cs, np.unique(owner[used]), segs, seg_levels)
    _count(out.repairs, f"gaps between line ends of one level snapped shut (<= {tolerance:g})", len(segs))
    return replace(out, log=out.log + tuple(records))


#: How far :func:`separate_touches` moves a vertex: this fraction of the shorter of its two segments.
TOUCH_SHIFT = 1e-4


def separate_touches(contours: ContourSet, points: ArrayLike) -> ContourSet:
    """Move apart, by a hair, contours of one level that touch at a point.

    At a saddle exactly at a contour level the level's lines meet in an X,
    and a contour map may draw it as two lines touching there (gdal_contour
    moves the DEM's values off the level instead, so that its lines pass
    micrometres apart). The paper's preprocessing wants the contours
    "distinct" (section "Preprocessing of contours"): each vertex exactly at
    one of ``points`` (touches, map coordinates, as
    :func:`contourdtm.checks.check_contours` reports them) is moved by
    :data:`TOUCH_SHIFT` of its shorter segment towards the midpoint of its
    two neighbours: into its own line's turn, off the line it touched (a
    vertex of both lines moves on each, apart). The faces then have a neck
    there, which the triangulation gives the level (:mod:`contourdtm.tin`).

    A touch is left as it is (for the checks to refuse) where a line ends
    at it, or where no line has a vertex there that can move (two segments
    that cross, a vertex between two collinear segments); if the lines still
    meet after the move, the checks refuse them too.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing was moved; else a new set, with
        ``repairs["vertices where contours of one level touched moved apart"]``.
    """
    cs = contours
    pts = np.unique(np.asarray(points, dtype=np.float64).reshape(-1, 2), axis=0)
    if not len(pts) or not cs.n_vertices:
        return cs
    c = cs.coords + cs.origin  # as cs.geometries() has them, and so the checks' points
    line = cs.line_of_vertex()
    o = cs.offsets
    from scipy.spatial import cKDTree

    near = cKDTree(c).query_ball_point(pts, r=0.0)
    new = cs.coords.copy()
    moved: list = []
    for at, ks in zip(pts, near):
        ks = [k for k in ks if (c[k] == at).all()]
        lines = line[ks]
        ends = (~cs.closed[lines]) & ((np.asarray(ks) == o[lines]) | (np.asarray(ks) == o[lines + 1] - 1))
        if not ks or ends.any():
            continue
        for k, ln in zip(ks, lines):
            a, b = o[ln], o[ln + 1]
            prev, nxt = (k - 1 if k > a else b - 1), (k + 1 if k < b - 1 else a)  # rings wrap
            d = 0.5 * (c[prev] + c[nxt]) - c[k]
            nd = float(np.hypot(*d))
            if nd == 0:
                continue
            step = TOUCH_SHIFT * min(float(np.hypot(*(c[prev] - c[k]))), float(np.hypot(*(c[nxt] - c[k]))))
            new[k] = cs.coords[k] + d * (step / nd)
            moved.append(k)
    if not moved:
        return cs
    records = tuple(Repair("touch", int(cs.fids[line[k]]), None, *c[k], float(cs.levels[line[k]]),
                           f"contours of level {cs.levels[line[k]]:g} touched at a vertex: moved apart by "
                           f"{float(np.hypot(*(new[k] - cs.coords[k]))):.3g}", float(np.hypot(*(new[k] - cs.coords[k]))))
                    for k in moved)
    out = replace(cs, coords=new, repairs=dict(cs.repairs), log=cs.log + records)
    what = "vertices where contours of one level touched moved apart"
    _report(f"{what} (by {TOUCH_SHIFT:g} of a segment)", cs.fids[line[moved]], c[moved])
    _count(out.repairs, what, len(moved))
    return out


def extend_to_frame(contours: ContourSet, tolerance: float, frame: Sequence[float]) -> ContourSet:
    """Extend the open lines that end just short of the map frame to it.

    Contours traced from a grid end half a cell or so inside its extent
    (contourpy, many vectorisers); the paper wants every contour "closed or
    ending on the map frame" (section "Preprocessing of contours"), and a line
    end left inside the map is a dangle the frame rule (Fig. 8) cannot close.
    An open-line end at most ``tolerance`` from the frame (and not on it) gets
    one more vertex on the frame: where its last segment, continued straight,
    meets the frame, if that is within ``2 * tolerance``; else the nearest
    point of the frame. No vertex is moved. An extension that would cross or
    touch another contour (or another extension) is not made, and the end is
    left to be reported as a dangle by :func:`contourdtm.checks.check_contours`.

    Parameters
    ----------
    contours : ContourSet
    tolerance : float
        Largest distance from the frame bridged, in map units; ``<= 0``
        returns ``contours``.
    frame : (xmin, ymin, xmax, ymax)
        The map frame, map coordinates.

    Returns
    -------
    ContourSet
        ``contours`` itself when nothing was extended; else a new set, with
        ``repairs["line ends within TOL of the frame extended to it"]``.
    """
    cs = contours
    op = np.flatnonzero(~cs.closed)
    if not tolerance > 0 or not len(op):
        return cs
    x0, y0, x1, y1 = map(float, frame)
    ftol = MERGE_TOL * np.hypot(x1 - x0, y1 - y0)
    o = cs.offsets
    c = cs.coords + cs.origin
    last = np.r_[o[op], o[op + 1] - 1]             # the end vertex
    prev = np.r_[o[op] + 1, o[op + 1] - 2]         # its neighbour on the line
    owner = np.r_[op, op]
    e, d = c[last], c[last] - c[prev]
    dist = np.column_stack([e[:, 0] - x0, x1 - e[:, 0], e[:, 1] - y0, y1 - e[:, 1]])
    near = (dist.min(axis=1) > ftol) & (dist.min(axis=1) <= tolerance) & (dist.min(axis=1) >= -ftol)
    if not near.any():
        return cs
    # straight on: the smallest positive step to a side of the frame
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.column_stack([np.where(d[:, 0] < 0, -dist[:, 0] / d[:, 0], np.inf),
                             np.where(d[:, 0] > 0, dist[:, 1] / d[:, 0], np.inf),
                             np.where(d[:, 1] < 0, -dist[:, 2] / d[:, 1], np.inf),
                             np.where(d[:, 1] > 0, dist[:, 3] / d[:, 1], np.inf)]).min(axis=1)
    straight = e + d * np.where(np.isfinite(t), t, 0)[:, None]
    foot = e.copy()
    side = dist.argmin(axis=1)
    foot[:, 0] = np.select([side == 0, side == 1], [x0, x1], e[:, 0])
    foot[:, 1] = np.select([side == 2, side == 3], [y0, y1], e[:, 1])
    ok_straight = np.isfinite(t) & (np.hypot(*(straight - e).T) <= 2 * tolerance)
    target = np.where(ok_straight[:, None], straight, foot)
    geoms = cs.geometries()
    tree = shapely.STRtree(geoms)
    segs: list = []
    seg_levels: list = []
    who: list = []
    for k in np.flatnonzero(near):
        seg = shapely.linestrings(np.stack([e[k], target[k]]))
        hit = tree.query(seg, predicate="intersects")
        own = hit == owner[k]
        if (~own).any() or shapely.relate(seg, geoms[owner[k]])[:2] != "FF" or \
                (segs and shapely.intersects(seg, segs).any()):
            continue
        segs.append(seg)
        seg_levels.append(cs.levels[owner[k]])
        who.append(owner[k])
    if not segs:
        return cs
    records = []
    for seg, ln in zip(segs, who):
        (ax, ay), (bx, by) = shapely.get_coordinates(seg)
        d = float(np.hypot(bx - ax, by - ay))
        log.info("contours: a line end of feature %s (level %g) %g short of the frame extended to it at (%.3f, %.3f)",
                 cs.fids[ln], cs.levels[ln], d, ax, ay)
        records.append(Repair("frame", int(cs.fids[ln]), None, ax, ay, float(cs.levels[ln]),
                              f"a line end {d:g} short of the frame extended to it", d))
    log.warning("contours: %d line ends within %g of the frame extended to it (features %s%s; e.g. at (%.3f, %.3f))",
                len(records), tolerance, ", ".join(str(r.fid) for r in records[:20]),
                ", ..." if len(records) > 20 else "", records[0].x, records[0].y)
    out, _ = _merge_per_level(cs, np.unique(who), segs, seg_levels)
    _count(out.repairs, f"line ends within {tolerance:g} of the frame extended to it", len(segs))
    return replace(out, log=out.log + tuple(records))


def _clean(local, cidx, closed, tol, max_rounds=10):
    """Merge consecutive vertices closer than ``tol`` and remove spikes (a
    vertex where the line turns back on itself), until none is left.

    Returns (local, cidx, merged, spikes): ``merged`` and ``spikes`` are the
    (part index, local x, local y) of the vertices dropped, for the report.
    """
    dropped = {"dup": [], "spike": []}
    closed = np.ascontiguousarray(closed, np.bool_)
    for _ in range(max_rounds):
        if len(local) == 0:
            break
        dup, spike = _clean_marks(np.ascontiguousarray(local, np.float64), np.ascontiguousarray(cidx, np.int64),
                                  closed, float(tol))
        drop = dup | spike
        if not drop.any():
            break
        for key, m in (("dup", dup), ("spike", spike)):
            dropped[key].append(np.column_stack([cidx[m], local[m]]))
        local, cidx = local[~drop], cidx[~drop]
    merged, spikes = (np.vstack(dropped[k]) if dropped[k] else np.zeros((0, 3)) for k in ("dup", "spike"))
    return local, cidx, merged, spikes


@numba.njit(cache=True, error_model="numpy")
def _clean_marks(local, cidx, closed, tol):
    """One round of :func:`_clean`, in one pass (numpy's twenty passes over the 1 M vertices at 1e6 took
    0.37 s a round): the vertices within ``tol`` of the one before them on their part (the last one's
    for the first of a ring), and the spikes (the line turns back by more than 179.7 degrees: cos <
    -0.99999) among the others with a vertex before and after, of two adjacent spikes the first."""
    n = len(local)
    dup = np.zeros(n, np.bool_)
    spike = np.zeros(n, np.bool_)
    first = 0
    while first < n:
        last = first
        while last + 1 < n and cidx[last + 1] == cidx[first]:
            last += 1
        ring = closed[cidx[first]]
        for i in range(first, last + 1):
            prev = (last if ring else -1) if i == first else i - 1
            nxt = (first if ring else -1) if i == last else i + 1
            if prev < 0:
                continue
            ux, uy = local[i, 0] - local[prev, 0], local[i, 1] - local[prev, 1]
            nu = np.hypot(ux, uy)
            dup[i] = nu <= tol and prev != i
            if nxt >= 0 and prev != nxt and not dup[i]:
                wx, wy = local[nxt, 0] - local[i, 0], local[nxt, 1] - local[i, 1]
                spike[i] = (ux * wx + uy * wy) / (nu * np.hypot(wx, wy)) < -0.99999
        for i in range(last, first, -1):  # of two adjacent spikes on a part, one per round
            if spike[i - 1]:
                spike[i] = False
        first = last + 1
    return dup, spike


def detect_interval(levels: ArrayLike) -> float:
    """The contour interval: the most common difference between adjacent levels.

    Levels within 1e-9 of each other (a level computed twice, rounded
    differently) count as one. Returns ``nan`` when there is only one level.
    """
    u = np.unique(np.asarray(levels, dtype=np.float64))
    d = np.round(np.diff(u), 9)
    d = d[d > 0]
    if not len(d):
        return float("nan")
    vals, counts = np.unique(d, return_counts=True)
    return float(vals[np.argmax(counts)])


@dataclass(frozen=True)
class Samples:
    """A dense sample of the contours (the paper's contour points).

    Attributes
    ----------
    xy : ndarray (S, 2)
        Sample coordinates (local). The first ``n_vertices`` rows are the input
        vertices in their order; densification points follow.
    line : ndarray (S,)
        Contour line index of each sample.
    seg : ndarray (K, 2)
        Sample index pairs: the contour segments after densification.
    n_vertices : int
        Number of input vertices (they keep their index).
    """

    xy: np.ndarray
    line: np.ndarray
    seg: np.ndarray
    n_vertices: int


def _feature_size(xy, line, seg, k=8, bound=None, grid=None):
    """For each segment, the distance from its midpoint to the nearest sample
    that is not one of its own ends or their next neighbours on the same line
    (i.e. nearer the midpoint than 1.5 segment lengths), among its ``k``
    nearest samples (inf if all are); and the distance to the k-th of them
    (inf if there are fewer samples).

    With ``bound`` (one distance per segment), only the samples at or within
    the segment's bound are looked at: a distance beyond it comes back inf,
    and the second array is then the radius searched (the k-th distance, or
    the bound where fewer than k samples lie within it). The samples are
    binned in a uniform grid (:func:`_bin_points`; ``grid``: that of ``xy``,
    if already made) and each segment looks at the cells its disc overlaps,
    keeping its k nearest (on ``benchmarks/speed.py``'s 1e6 case, the first
    pass's 0.99 M segments: 0.33 s with the grid's making, against 1.3 s
    for a KD tree queried in four classes of bound). Without a bound, a KD
    tree (scipy) answers."""
    mid, length = _mid_length(xy, seg)
    seg_line = np.ascontiguousarray(line[seg[:, 0]])
    if bound is not None:
        pts, order, start, x0, y0, h, nx, ny = _bin_points(xy) if grid is None else grid
        return _bounded_nearest_other(mid, np.ascontiguousarray(bound, dtype=np.float64), seg_line, length, pts,
                                      np.ascontiguousarray(line[order]), start, x0, y0, h, nx, ny, k)
    from scipy.spatial import cKDTree

    kk = min(k, len(xy))
    d, j = cKDTree(xy).query(mid, k=kk, workers=-1)
    d, j = d.reshape(len(mid), -1), j.reshape(len(mid), -1)
    kth = d[:, -1] if kk == k else np.full(len(mid), np.inf)
    return _nearest_other(d, j, np.ascontiguousarray(line), seg_line, length), kth


@numba.njit(cache=True, parallel=True, nogil=True)
def _mid_length(xy, seg):
    """The midpoints and the lengths of the segments ``seg`` (pairs of rows of ``xy``)."""
    mid, length = np.empty((len(seg), 2)), np.empty(len(seg))
    for i in numba.prange(len(seg)):
        a, b = seg[i, 0], seg[i, 1]
        mid[i, 0], mid[i, 1] = 0.5 * (xy[a, 0] + xy[b, 0]), 0.5 * (xy[a, 1] + xy[b, 1])
        length[i] = np.hypot(xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1])
    return mid, length


def _bin_points(pts, per_point=1.0, finest=0.0):
    """``pts`` sorted into a uniform grid of about ``per_point`` cells per point (4 M cells at most),
    cells no smaller than ``finest``: (sorted points, their order (rows of ``pts``), the start of each
    cell's in it (cells by row, then column; one more at the end), x0, y0, cell size, columns, rows)."""
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    if len(pts) == 0:
        return pts, np.zeros(0, np.int64), np.zeros(2, np.int64), 0.0, 0.0, 1.0, 1, 1
    lo, hi = extent(pts)
    ext = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    h = max(float(finest), ext / np.sqrt(min(per_point * len(pts), 4e6)))
    h = h if h > 0 else 1.0  # the points all at one place: one cell
    nx, ny = int((hi[0] - lo[0]) / h) + 1, int((hi[1] - lo[1]) / h) + 1
    cell = (np.minimum(((pts[:, 1] - lo[1]) / h).astype(np.int64), ny - 1) * nx +
            np.minimum(((pts[:, 0] - lo[0]) / h).astype(np.int64), nx - 1))
    order, start = group(cell, nx * ny)
    return pts[order], order, start, float(lo[0]), float(lo[1]), h, nx, ny


@numba.njit(cache=True, inline="always")
def _disc_cells(x, y, r, x0, y0, h, nx, ny):
    """The columns and rows of the cells a disc overlaps (c0 > c1 or r0 > r1: none), clamped in floating
    point first (a quotient may be huge, or the radius infinite)."""
    c0 = int(max(0.0, np.floor((x - r - x0) / h)))
    c1 = int(min(nx - 1.0, np.floor((x + r - x0) / h)))
    r0 = int(max(0.0, np.floor((y - r - y0) / h)))
    r1 = int(min(ny - 1.0, np.floor((y + r - y0) / h)))
    return c0, c1, r0, r1


_CHUNK = 4096


@numba.njit(cache=True, parallel=True, nogil=True)
def _bounded_nearest_other(mid, bound, seg_line, length, pts, pline, start, x0, y0, h, nx, ny, k):
    """:func:`_feature_size` with a bound: per segment, its k nearest samples at or within its bound
    (an insertion into a sorted buffer; of equal distances the first met stays), then the nearest of
    them not on its own line within 1.5 lengths, and the k-th distance (or the bound)."""
    m = len(mid)
    fs, kth = np.empty(m), np.empty(m)
    for b in numba.prange((m + _CHUNK - 1) // _CHUNK):
        bd = np.empty(k)
        bx = np.empty(k, np.bool_)  # excluded: on the segment's own line within 1.5 lengths
        for i in range(b * _CHUNK, min(m, (b + 1) * _CHUNK)):
            x, y, r = mid[i, 0], mid[i, 1], bound[i]
            cnt = 0
            if r >= 0:
                c0, c1, r0, r1 = _disc_cells(x, y, r, x0, y0, h, nx, ny)
                if c0 <= c1:
                    for row in range(r0, r1 + 1):
                        for t in range(start[row * nx + c0], start[row * nx + c1 + 1]):
                            dx, dy = pts[t, 0] - x, pts[t, 1] - y
                            d = np.sqrt(dx * dx + dy * dy)
                            if d > r or (cnt == k and d >= bd[k - 1]):
                                continue
                            e = pline[t] == seg_line[i] and d <= 1.5 * length[i]
                            c = cnt if cnt < k else k - 1
                            while c > 0 and bd[c - 1] > d:
                                bd[c], bx[c] = bd[c - 1], bx[c - 1]
                                c -= 1
                            bd[c], bx[c] = d, e
                            cnt = min(cnt + 1, k)
            f = np.inf
            for c in range(cnt):
                if not bx[c]:
                    f = bd[c]
                    break
            fs[i] = f
            kth[i] = bd[k - 1] if cnt == k else r
    return fs, kth


@numba.njit(cache=True, parallel=True)
def _nearest_other(d, j, line, seg_line, length):
    """Per row: the least of the distances ``d`` to the samples ``j`` that are not on the segment's own
    line within 1.5 segment lengths (inf if none)."""
    out = np.empty(len(d))
    for i in numba.prange(len(d)):
        m = np.inf
        for c in range(d.shape[1]):
            if d[i, c] < m and not (line[j[i, c]] == seg_line[i] and d[i, c] <= 1.5 * length[i]):
                m = d[i, c]
        out[i] = m
    return out


def _any_within(xy, radius, pts):
    """Whether some point of ``pts`` lies within ``radius`` (one per row of ``xy``, inclusive, with a
    margin of 1e-9 of it: a doubt counts as near) of each row of ``xy``. The points are binned in a
    uniform grid of about 16 cells per point (4 M at most; the points cluster where contours come
    close), no finer than the median radius, and each row looks at the cells its disc overlaps: one
    pass over the rows (refine_samples' check of the segments a new sample may have come near; on
    ``benchmarks/speed.py``'s 1e6 case, 1.3 M rows against 6 k to 348 k points)."""
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    if len(pts) == 0 or len(xy) == 0:
        return np.zeros(len(xy), bool)
    r = radius[np.isfinite(radius)]
    pts, _, start, x0, y0, h, nx, ny = _bin_points(pts, per_point=16.0, finest=float(np.median(r)) if len(r) else 0.0)
    return _any_within_kernel(xy, radius, pts, start, x0, y0, h, nx, ny)


@numba.njit(cache=True, parallel=True, nogil=True)
def _any_within_kernel(xy, radius, pts, start, x0, y0, h, nx, ny):
    out = np.zeros(len(xy), np.bool_)
    for i in numba.prange(len(xy)):
        x, y, r = xy[i, 0], xy[i, 1], radius[i]
        if not r >= 0:
            continue
        c0, c1, r0, r1 = _disc_cells(x, y, r, x0, y0, h, nx, ny)
        if c0 > c1 or r0 > r1:
            continue
        rr = r * r * (1.0 + 1e-9)
        found = False
        for row in range(r0, r1 + 1):
            for k in range(start[row * nx + c0], start[row * nx + c1 + 1]):
                dx, dy = pts[k, 0] - x, pts[k, 1] - y
                if dx * dx + dy * dy <= rr:
                    found = True
                    break
            if found:
                break
        out[i] = found
    return out


def _subdivide(xy, line, seg, piece, with_parent=False):
    """Cut each segment into ceil(length / piece) equal pieces; new points are
    appended. Returns (xy, line, seg), and with ``with_parent`` the index of
    the old segment each new one is a piece of."""
    length = _mid_length(xy, seg)[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        npieces = np.where(piece > 0, np.ceil(length / piece), 1)
    npieces = np.clip(np.nan_to_num(npieces, nan=1, posinf=1), 1, 1e6).astype(np.int64)
    nnew = npieces - 1
    total_new = int(nnew.sum())
    if total_new == 0:
        return (xy, line, seg, np.arange(len(seg))) if with_parent else (xy, line, seg)
    xy, line, seg, parent = _subdivide_kernel(np.ascontiguousarray(xy, dtype=np.float64), np.ascontiguousarray(line),
                                              np.ascontiguousarray(seg, dtype=np.int64), npieces, total_new)
    return (xy, line, seg, parent) if with_parent else (xy, line, seg)


@numba.njit(cache=True, parallel=True, nogil=True)
def _subdivide_kernel(xy, line, seg, npieces, total_new):
    """:func:`_subdivide`'s arrays: the new points appended in segment order (point k of a segment's
    npieces - 1 at k / npieces of the way), each segment replaced by its pieces in order (in parallel
    over segments, each writing where the running sums of the pieces put it)."""
    n0, m = len(xy), len(seg)
    oxy = np.empty((n0 + total_new, 2))
    oline = np.empty(n0 + total_new, line.dtype)
    for i in numba.prange(n0):
        oxy[i, 0], oxy[i, 1], oline[i] = xy[i, 0], xy[i, 1], line[i]
    first = np.empty(m + 1, np.int64)  # each segment's first piece
    first[0] = 0
    for i in range(m):
        first[i + 1] = first[i] + npieces[i]
    oseg = np.empty((m + total_new, 2), np.int64)
    parent = np.empty(m + total_new, np.int64)
    for i in numba.prange(m):
        a, b = seg[i, 0], seg[i, 1]
        px, py, qx, qy = xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1]
        s = first[i]
        v = n0 + s - i  # the new points before it: its pieces before it less one per segment
        prev = a
        for k in range(1, npieces[i]):
            t = k / npieces[i]
            oxy[v, 0], oxy[v, 1] = px + (qx - px) * t, py + (qy - py) * t
            oline[v] = line[a]
            oseg[s, 0], oseg[s, 1], parent[s] = prev, v, i
            prev = v
            v += 1
            s += 1
        oseg[s, 0], oseg[s, 1], parent[s] = prev, b, i
    return oxy, oline, oseg, parent


def sample_contours(contours: ContourSet, spacing: float, adaptive: bool = True, passes: int = 4) -> Samples:
    """Densify the contours so that no segment is longer than ``spacing``.

    Every input vertex is kept (with its index), and points are inserted evenly
    on each longer segment. A dense sample is what lets the Voronoi vertices of
    the contour points approximate the Medial Axis (section "The Medial Axis
    Transformation"). With ``adaptive``, segments are then cut further, in a
    few vectorised passes, into pieces no longer than their distance to the
    nearest sample of another stretch of contour, so that most segments are
    already Gabriel edges of the triangulation (see :mod:`contourdtm.faces`).
    """
    xy = contours.coords
    line = contours.line_of_vertex()
    seg = contours.segments()
    xy, line, seg = _subdivide(xy, line, seg, np.full(len(seg), spacing if spacing > 0 else np.inf))
    s = Samples(xy=xy, line=line.astype(np.int64), seg=seg, n_vertices=contours.n_vertices)
    return refine_samples(s, passes)[0] if adaptive else s


def refine_samples(samples: Samples, passes: int = 4, min_piece: float = 0.0,
                   near: ArrayLike | None = None) -> tuple[Samples, np.ndarray]:
    """Cut segments into pieces no longer than their distance to the nearest
    sample of another stretch of contour (a few vectorised passes), but not
    shorter than ``min_piece``; only the segments flagged ``near`` (default:
    all). Returns the new sample and the ``near`` flags of its segments.

    A distance is sought only as far as length / 0.9 (beyond it, the
    segment is not cut). After the first pass, a segment that was not cut
    keeps its distance unless a new sample comes within the radius its
    search covered (its k-th nearest sample, or its bound) and within
    length / 0.9 (a sample farther cannot make it cut): only the new pieces
    and those segments are measured again, with the same result as
    measuring all (:func:`_any_within` finds them; on ``benchmarks/speed.py``'s
    1e6 case the three checks took 0.35 s, against 1.3 s for a KD tree of the
    new samples queried at every kept segment, and the second pass measured
    765 k segments instead of 881 k). The next pass's grid is made beside
    that check (its counting sort, :func:`contourdtm._sorting.group`, lets the GIL go)."""
    import concurrent.futures

    def reach(length):
        # a segment is cut where 0.9 x its distance is below its length: only a distance below length / 0.9
        # need be found (the margin is far above the rounding of that test)
        return length / 0.9 * (1 + 1e-6)

    xy, line, seg = samples.xy, samples.line, samples.seg
    flags = np.ones(len(seg), bool) if near is None else np.asarray(near, bool)
    fs, kth = np.full(len(seg), np.inf), np.full(len(seg), np.inf)
    todo = flags.copy()
    grid = None
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        for i in range(passes):
            if todo.any():
                s = seg[todo]
                bound = reach(_mid_length(xy, s)[1])
                fs[todo], kth[todo] = _feature_size(xy, line, s, bound=bound,
                                                    grid=None if grid is None else grid.result())
            piece = np.where(flags, 0.9 * np.maximum(fs, min_piece / 0.9), np.inf)
            n0 = len(xy)
            xy, line, seg, parent = _subdivide(xy, line, seg, piece, with_parent=True)
            if len(xy) == n0:
                break
            if i + 1 == passes:  # no pass is left to measure anything again
                flags = flags[parent]
                break
            grid = ex.submit(_bin_points, xy)
            cut = (np.bincount(parent, minlength=len(piece)) > 1)[parent]
            flags, fs, kth = flags[parent], fs[parent], kth[parent]
            todo = flags & cut
            keep = np.flatnonzero(flags & ~cut)
            mid, length = _mid_length(xy, seg[keep])
            # a new sample farther than the segment's bound cannot make it cut (its distance stays at or
            # beyond the bound, or stays what it was), so the radius checked is the lesser of the two
            radius = np.minimum(kth[keep], reach(length))
            todo[keep[_any_within(mid, radius, xy[n0:])]] = True
    return Samples(xy=xy, line=line, seg=seg, n_vertices=samples.n_vertices), flags


def clip_contours(contours: ContourSet, bounds: Sequence[float]) -> ContourSet:
    """Clip the contours to ``bounds`` (map coordinates), reporting what is cut.

    Lines wholly inside are returned unchanged (same vertices, same order).
    """
    xmin, ymin, xmax, ymax = bounds
    c = contours.coords + contours.origin
    inside = (c[:, 0] >= xmin) & (c[:, 0] <= xmax) & (c[:, 1] >= ymin) & (c[:, 1] <= ymax)
    if inside.all():
        return contours
    geoms = contours.geometries()
    clipped = shapely.clip_by_rect(geoms, xmin, ymin, xmax, ymax)
    n_out = int((~inside).sum())
    log.warning("%d contour vertices lie outside the map frame and were clipped off", n_out)
    # the lines of each clipped line (a line that only touches the frame may give a point), their pieces
    # merged (clip_by_rect may return them apart)
    parts, owner = shapely.get_parts(clipped, return_index=True)
    line = np.isin(shapely.get_type_id(parts), [1, 2])
    keep = np.zeros(len(geoms), bool)
    keep[owner[line]] = True
    if not keep.any():
        x0, y0, x1, y1 = contours.bounds()
        raise InputError(f"no contour line reaches the map frame ({xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}); the "
                         f"contours lie within ({x0:g}, {y0:g}, {x1:g}, {y1:g})")
    clipped = np.array([shapely.line_merge(shapely.multilinestrings(parts[line & (owner == i)]))
                        for i in np.flatnonzero(keep)], dtype=object)
    out = from_lines(clipped, contours.levels[keep], fids=contours.fids[keep], crs=contours.crs,
                     origin=contours.origin)
    if (~keep).any():
        gone = [str(f) for f in contours.fids[~keep]]
        log.info("contours: %d lines wholly outside the frame dropped (features %s%s)", len(gone),
                 ", ".join(gone[:20]), ", ..." if len(gone) > 20 else "")
    rep = dict(contours.repairs)
    rep["vertices outside the frame clipped"] = n_out
    rep["lines wholly outside the frame dropped"] = int((~keep).sum())
    return ContourSet(out.coords, out.offsets, out.levels, out.fids, out.closed, out.origin, out.crs, rep,
                      contours.log + out.log)
