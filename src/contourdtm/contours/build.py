"""Building a :class:`~contourdtm.contours.types.ContourSet` from shapely lines or a geopandas
frame (:func:`from_lines`), and rebuilding one with lines of one level merged
(:func:`merge_per_level`, also behind the joins of lines that meet end to end)."""
from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike

from .._sorting import extent
from ..errors import InputError
from ..fields import check_crs, first_xy, is_number, pick_field
from .cleaning import clean
from .common import count, diagonal, log, report
from .types import KEPT_AS_VERTEX, MERGE_TOL, SLIT_WIDTH, ContourSet, Repair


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
    count(repairs, "empty geometries skipped", missing.sum())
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
    tol = MERGE_TOL * max(1.0, diagonal(local)) if len(local) else 0.0
    npart = len(parts)
    first = np.r_[0, np.flatnonzero(cidx[1:] != cidx[:-1]) + 1] if len(cidx) else np.zeros(0, int)
    last = np.r_[first[1:] - 1, len(cidx) - 1] if len(cidx) else np.zeros(0, int)
    closed = (np.hypot(*(local[first] - local[last]).T) <= tol) & (last > first)
    part_xy = local[first]  # where a part is, should cleaning leave nothing of it
    drop = np.zeros(len(local), bool)
    drop[last[closed]] = True
    local, cidx = local[~drop], cidx[~drop]
    local, cidx, merged, spikes = clean(local, cidx, closed, tol)
    for what, at in (("duplicate or near-duplicate consecutive vertices merged", merged),
                     ("spike vertices removed (the line turned back on itself)", spikes)):
        count(repairs, what, len(at))
        if len(at):
            report(what, fids[src[at[:, 0].astype(np.int64)]], at[:, 1:] + origin)
    nv = np.bincount(cidx, minlength=npart)
    # a ring of two distinct vertices (generalisation took its area) is a ring still: a thin one around
    # its segment, as wide as SLIT_WIDTH of its length, so that nested slits stay nested. As a line it
    # would have open ends that the gap rules snap to other lines or extend to the frame.
    pair = np.flatnonzero((closed & (nv == 2))[cidx]).reshape(-1, 2)
    seg = local[pair[:, 1]] - local[pair[:, 0]]
    length = np.hypot(seg[:, 0], seg[:, 1])
    wide = SLIT_WIDTH * length > 10 * tol  # a thinner ring would be rounding: its first vertex stands for it
    slit = np.zeros(npart, bool)
    slit[cidx[pair[wide, 0]]] = True
    nv[cidx[pair[~wide, 0]]] = 1
    size = np.full(npart, tol)
    size[cidx[pair[~wide, 0]]] = 10 * tol / SLIT_WIDTH
    a, b = local[pair[:, 0]], local[pair[:, 1]]
    side = SLIT_WIDTH * np.column_stack([-seg[:, 1], seg[:, 0]])
    ring = np.stack([a, (a + b) / 2 + side, b, (a + b) / 2 - side], axis=1)[wide].reshape(-1, 2)
    rest = np.ones(len(cidx), bool)
    rest[pair.ravel()] = False
    new_c = np.r_[cidx[rest], np.repeat(cidx[pair[wide, 0]], 4), cidx[pair[~wide, 0]]]
    order = np.argsort(new_c, kind="stable")
    local, cidx = np.vstack([local[rest], ring, a[~wide]])[order], new_c[order]
    nv[slit] = 4
    records = []
    for p, xy, d in zip(np.flatnonzero(slit), a[wide], length[wide]):  # (the parts in order, as the pairs)
        records.append(Repair("ring", int(fids[src[p]]), None, *(xy + origin), float(part_level[p]),
                              f"a ring of level {part_level[p]:g} collapsed to a segment of {d:g}: "
                              f"kept as a ring {2 * SLIT_WIDTH * d:g} wide around it", 2 * SLIT_WIDTH * d))
    # a line of one distinct vertex (a ring around one cell that is at the level): a top or a pit of the
    # data, kept as a vertex at its level (the pipeline makes it a spot height)
    short = nv < 2
    for p in np.flatnonzero(short):
        records.append(Repair("ring", int(fids[src[p]]), None, *(part_xy[p] + origin), float(part_level[p]),
                              f"a {'ring' if closed[p] else 'line'} of level {part_level[p]:g} smaller than "
                              f"{size[p]:g}: {KEPT_AS_VERTEX}"))
    count(repairs, "rings kept as a thin ring or a vertex at their level", len(records))
    if records:
        log.warning("contours: %d rings or lines too small to triangulate kept as a vertex or a thin ring at their "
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
    out, n_parts = merge_per_level(cs, involved, report="lines of one level that meet end to end joined")
    count(out.repairs, "lines of one level that meet end to end joined", max(len(involved) - n_parts, 0))
    first = np.unique(inv[shared], return_index=True)[1]
    at = np.flatnonzero(shared)[first]
    records = []
    for k in at:  # one per meeting point (its two lines: the two ends there)
        two = np.flatnonzero(shared & (inv == inv[k]))
        a, b = sorted(int(cs.fids[owner[e]]) for e in two)
        records.append(Repair("join", a, b if b != a else None, *(ends[k] + cs.origin), float(cs.levels[owner[k]]),
                              f"pieces of a contour of level {cs.levels[owner[k]]:g} met end to end: joined"))
    return replace(out, log=out.log + tuple(records))


def merge_per_level(cs: ContourSet, involved, extra=(), extra_levels=(), report=None):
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
    tol = MERGE_TOL * max(1.0, diagonal(cs.coords))

    def spiky(part):  # the join turns back on itself (from_lines would remove the spike, and more)
        c = shapely.get_coordinates(part)
        ring = bool(shapely.is_closed(part))
        c = c[:-1] if ring else c
        return len(clean(c, np.zeros(len(c), np.int64), np.array([ring]), tol, max_rounds=1)[0]) < len(c)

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
