"""Fuzzing ``contourdtm build`` and ``contourdtm check`` with random and
adversarial contour maps (hypothesis), end to end through the CLI.

Every example is a GeoPackage: a random smooth surface contoured by contourpy
at a random interval (:func:`conftest.contour_surface`), at a random scale and
offset (up to UTM-like northings of 9.9e6), with up to three adversarial
mutations (:data:`MUTATIONS`: duplicated points, zero-length segments,
near-duplicate vertices, tiny rings, contours almost touching, spikes, one
contour, one level, crossing contours, lines ending inside the map, mixed
geometry types, NaN/inf coordinates, empty and null geometries, Z-only lines,
duplicated features, a line through its own vertex, an extent cutting the
map). For each, the oracle (:func:`check_outcome`):

* ``build`` exits 0 and its outputs keep the method's invariants: every kept
  contour vertex in the frame is a TIN vertex with its level; no TIN edge
  crosses a contour and no triangle has its three vertices on one contour
  (:func:`contourdtm.qc.tin_checks` on the written TIN); every cell has a
  value, within the levels of its face (:func:`conftest.check_face_levels`);
  a cell centred on a contour has its level; and every input vertex is in
  the TIN or its feature is named in the log (no silent drop, every repair
  and skip reported with the feature id);
* or it exits 2 with one line ``Error: ...`` that names the problem (and,
  for a feature at fault, its id and coordinates), and leaves no output and
  no temporary ``.part`` file;
* never exit 1, a traceback or an "internal error"; each case within
  ``CASE_SECONDS``;
* ``check`` agrees: a map it finds clean builds; a map ``build`` refuses for a
  crossing, overlap, touch or self-intersection is one ``check`` reports.

Determinism: the same input gives byte-identical GeoTIFFs run after run, and
``--jobs 1`` and ``--jobs 2`` give byte-identical GeoTIFFs and TINs, also for
a grid of several tiles (``--tile-size 64``). GDAL stamps a GeoPackage with
the time it was written (``gpkg_contents.last_change``): two TIN files differ
there and nowhere else; with GDAL's ``OGR_CURRENT_DATE`` set they are
byte-identical (tested).

Knobs (environment variables):

``CONTOURDTM_FUZZ``
    ``ci`` (default): few examples, ``derandomize=True`` and no example
    database, so every run tries the same examples (the whole file took 68 s
    on the 2-core VM, 40 of them the 10^5 islands); ``deep``: many random
    examples, shrunk to a minimal one on failure, for local fuzzing
    (``CONTOURDTM_FUZZ=deep pytest tests/test_fuzz.py``).
``CONTOURDTM_FUZZ_EXAMPLES``
    Examples per property test (default: 40 for ``ci``, 300 for ``deep``).
``CONTOURDTM_FUZZ_SECONDS``
    The time bound of one case (default 120 s): no hang, not a speed target
    (those live in ``benchmarks/``).
``CONTOURDTM_FUZZ_KEEP``
    A directory: the input of every failing example is copied there
    (``<hash>.gpkg``, with ``<hash>.txt``: the mutations, the build's
    arguments and the failure; ``<hash>.pkl``: the pickled :class:`Scene`, to
    replay with :func:`check_outcome`).
"""
from __future__ import annotations

import os
import pickle
import re
import signal
import sqlite3
import subprocess
import sys
import tempfile
import textwrap
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pyogrio
import pyogrio.raw
import pytest
import rasterio
import shapely
from click.testing import CliRunner
from conftest import check_face_levels, contour_surface
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from contourdtm import io
from contourdtm.checks import FATAL
from contourdtm.cli.main import cli
from contourdtm.contours import MERGE_TOL, clip_contours, detect_interval, from_lines
from contourdtm.pipeline import THIN_CELLS, prepare_contours
from contourdtm.qc import tin_checks

PROFILE = os.environ.get("CONTOURDTM_FUZZ", "ci")
if PROFILE not in ("ci", "deep"):
    raise ValueError(f"CONTOURDTM_FUZZ must be 'ci' or 'deep', not {PROFILE!r}")
EXAMPLES = int(os.environ.get("CONTOURDTM_FUZZ_EXAMPLES", "40" if PROFILE == "ci" else "300"))
CASE_SECONDS = float(os.environ.get("CONTOURDTM_FUZZ_SECONDS", "120"))
KEEP = os.environ.get("CONTOURDTM_FUZZ_KEEP")
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=PROFILE == "ci", database=None,
                print_blob=PROFILE == "deep",
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large])
CRS = "EPSG:32633"
DATA = Path(__file__).parent / "data"

# --------------------------------------------------------------------------- the maps


@dataclass
class Scene:
    """A contour map to write: one feature per entry (feature id = index + 1,
    as GDAL numbers GeoPackage features), and what the mutations expect."""

    geoms: list
    levels: list
    cell: float
    interval: float
    size: float
    notes: list = field(default_factory=list)
    #: the build must fail (exit 2) with one of these (each a tuple of fragments of the message)
    errors: list = field(default_factory=list)
    #: features the log must name (repaired or skipped)
    named: set = field(default_factory=set)
    #: features given a noise loop (named unless a later generalisation takes the loop out again)
    loops: set = field(default_factory=set)
    z_only: bool = False
    mixed: bool = False
    extent: tuple | None = None

    def __repr__(self):
        return (f"Scene({len(self.geoms)} features, cell {self.cell:g}, interval {self.interval:g}, "
                f"notes {self.notes})")

    def write(self, path):
        geoms = np.array(self.geoms, dtype=object)
        if self.z_only:
            geoms = np.array([g if g is None or shapely.is_empty(g) or shapely.has_z(g) else
                              shapely.force_3d(g, lv) for g, lv in zip(geoms, self.levels)], dtype=object)
            fields, names, gtype = [], [], "LineString Z"
        else:
            fields, names = [np.asarray(self.levels, dtype=np.float64)], ["ELEV"]
            gtype = "Unknown" if self.mixed else "LineString"
        if not self.mixed and not self.z_only and any(g is not None and g.geom_type == "MultiLineString"
                                                      for g in geoms):
            gtype = "Unknown"
        with np.errstate(invalid="ignore"):
            wkb = shapely.to_wkb(geoms)
        pyogrio.raw.write(str(path), wkb, fields, names, layer="contour", driver="GPKG", crs=CRS,
                          geometry_type=gtype)
        return path


def _coords(g):
    return np.asarray(shapely.get_coordinates(g), dtype=np.float64)


def _line_indices(scene, closed=None):
    """Indices of the features that are plain LineStrings (optionally: closed or open ones)."""
    out = []
    for i, g in enumerate(scene.geoms):
        if g is None or g.geom_type != "LineString" or shapely.is_empty(g):
            continue
        c = _coords(g)
        if not np.isfinite(c).all():
            continue
        if closed is None or bool(np.all(c[0] == c[-1])) == closed:
            out.append(i)
    return out


def _log_uniform(draw, lo, hi):
    return float(10 ** draw(st.floats(np.log10(lo), np.log10(hi))))


def _pick(draw, items):
    assume(len(items) > 0)
    return items[draw(st.integers(0, len(items) - 1))]


@st.composite
def surfaces(draw):
    """A smooth random surface (a tilt and up to four Gaussian bumps or pits)
    over [0, L]^2, contoured with contourpy at a random interval; or a plane
    whose straight contours run through cell centres."""
    size = draw(st.sampled_from([1.0, 100.0, 5000.0]))
    ncell = draw(st.integers(12, 40))
    cell = size / ncell
    if draw(st.integers(0, 9)) == 0:  # a plane in x, one contour every other column of cell centres
        k = 2
        geoms = [shapely.LineString([((j + 0.5) * cell, 0.0), ((j + 0.5) * cell, size)]) for j in range(0, ncell, k)]
        levels = [100.0 + j for j in range(0, ncell, k)]
        return Scene(geoms, levels, cell, float(k), size, notes=["plane"])
    tilt = draw(st.tuples(st.floats(-1, 1), st.floats(-1, 1)))
    bumps = draw(st.lists(st.tuples(st.floats(-1, 1), st.floats(0, 1), st.floats(0, 1), st.floats(0.05, 0.4)),
                          max_size=4))

    def f(X, Y):
        u, v = X / size, Y / size
        z = tilt[0] * u + tilt[1] * v
        for a, cx, cy, s in bumps:
            z = z + a * np.exp(-((u - cx) ** 2 + (v - cy) ** 2) / (2 * s * s))
        return 100.0 + 50.0 * z

    n = draw(st.integers(12, 36))
    x = np.linspace(0, size, n + 1)
    Z = f(*np.meshgrid(x, x))
    assume(np.ptp(Z) > 0.5)
    interval = float(np.ptp(Z) / draw(st.floats(1.5, 12.0)))
    geoms, levels, _ = contour_surface(f, n, size, interval)
    assume(len(geoms) >= 1)
    return Scene(list(geoms), [float(v) for v in levels], cell, interval, size,
                 notes=[f"surface n={n} bumps={len(bumps)}"])


def m_duplicate(draw, s):
    """Consecutive duplicate vertices (zero-length segments)."""
    i = _pick(draw, _line_indices(s))
    c = _coords(s.geoms[i])
    k = draw(st.integers(0, len(c) - 1))
    c = np.insert(c, k, np.repeat(c[k:k + 1], draw(st.integers(1, 3)), axis=0), axis=0)
    s.geoms[i] = shapely.LineString(c)
    s.notes.append(f"duplicate vertex {k} of feature {i + 1}")


def m_near_duplicate(draw, s):
    """A vertex inserted 1e-12..1e-3 cells from another, in any direction."""
    i = _pick(draw, _line_indices(s))
    c = _coords(s.geoms[i])
    k = draw(st.integers(0, len(c) - 2))
    eps = _log_uniform(draw, 1e-12, 1e-3) * s.cell
    t = draw(st.floats(0, 2 * np.pi))
    c = np.insert(c, k + 1, c[k] + eps * np.array([np.cos(t), np.sin(t)]), axis=0)
    s.geoms[i] = shapely.LineString(c)
    s.notes.append(f"near-duplicate ({eps / s.cell:.1e} cell) after vertex {k} of feature {i + 1}")


def m_tiny_ring(draw, s):
    """A ring of 3..8 vertices, area 1e-8..1e-4 of a cell, at a level of the map (or one interval off)."""
    area = _log_uniform(draw, 1e-8, 1e-4) * s.cell ** 2
    nv = draw(st.integers(3, 8))
    r = np.sqrt(area / (0.5 * nv * np.sin(2 * np.pi / nv)))
    cx, cy = draw(st.floats(0.02, 0.98)) * s.size, draw(st.floats(0.02, 0.98)) * s.size
    t = np.linspace(0, 2 * np.pi, nv, endpoint=False) + draw(st.floats(0, 1))
    c = np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])
    lv = _pick(draw, sorted(set(s.levels))) + draw(st.sampled_from([0.0, 0.0, s.interval, -s.interval]))
    s.geoms.append(shapely.LineString(np.vstack([c, c[:1]])))
    s.levels.append(lv)
    s.notes.append(f"tiny ring feature {len(s.geoms)} (r {r / s.cell:.1e} cell) level {lv:g}")


def _vertex_and_nearest_line(draw, s):
    """A vertex v of a line a, and the nearest other line b: (a, v, b)."""
    idx = _line_indices(s)
    assume(len(idx) >= 2)
    a = _pick(draw, idx)
    ca = _coords(s.geoms[a])
    v = shapely.Point(ca[draw(st.integers(0, len(ca) - 1))])
    others = [j for j in idx if j != a]
    b = others[int(np.argmin([shapely.distance(v, s.geoms[j]) for j in others]))]
    return a, v, b


def _insert_beside(line, v, q):
    """``line`` with the point q inserted where v projects on it."""
    cb = _coords(line)
    cum = np.r_[0, np.cumsum(np.hypot(*np.diff(cb, axis=0).T))]
    k = int(np.clip(np.searchsorted(cum, shapely.line_locate_point(line, v)), 1, len(cb) - 1))
    return shapely.LineString(np.insert(cb, k, q, axis=0))


def m_almost_touching(draw, s):
    """A vertex pulled out of a line to 1e-9..1e-3 cells from the nearest other line."""
    a, v, b = _vertex_and_nearest_line(draw, s)
    gap = _log_uniform(draw, 1e-9, 1e-3) * s.cell
    lb = s.geoms[b]
    p = shapely.line_interpolate_point(lb, shapely.line_locate_point(lb, v))
    vp = np.asarray(p.coords[0]) - np.asarray(v.coords[0])
    dist = float(np.hypot(*vp))
    assume(dist > 2 * gap)
    s.geoms[b] = _insert_beside(lb, v, np.asarray(v.coords[0]) + vp / dist * gap)
    s.notes.append(f"feature {b + 1} pulled to {gap / s.cell:.1e} cell of feature {a + 1}")


def m_touching(draw, s):
    """A vertex of a line put on the nearest other line: they touch there (two lines of one level: a
    saddle at the level, which build moves apart; of two levels: a crossing, refused)."""
    a, v, b = _vertex_and_nearest_line(draw, s)
    if draw(st.booleans()):
        # (a copy of b, of m_duplicate_feature, goes with it: a line drawn twice at two levels is a
        # contradiction, refused)
        for j, g in enumerate(s.geoms):
            if j != b and g is not None and s.geoms[b] is not None and shapely.equals(g, s.geoms[b]):
                s.levels[j] = s.levels[a]
        s.levels[b] = s.levels[a]
    s.geoms[b] = _insert_beside(s.geoms[b], v, np.asarray(v.coords[0]))
    s.notes.append(f"feature {b + 1} (level {s.levels[b]:g}) made to touch feature {a + 1} (level {s.levels[a]:g})")


def m_spike(draw, s):
    """A vertex far out and back (exactly back, or back to a point just beside)."""
    i = _pick(draw, _line_indices(s))
    c = _coords(s.geoms[i])
    k = draw(st.integers(1, len(c) - 2)) if len(c) > 2 else 0
    t = draw(st.floats(0, 2 * np.pi))
    tip = c[k] + draw(st.floats(0.05, 0.5)) * s.size * np.array([np.cos(t), np.sin(t)])
    back = c[k] if draw(st.booleans()) else c[k] + (c[min(k + 1, len(c) - 1)] - c[k]) * 1e-6
    c = np.insert(c, k + 1, [tip, back], axis=0)
    s.geoms[i] = shapely.LineString(c)
    s.named.add(i + 1)  # the tip is dropped (a spike) or the line crosses something: either way, named
    s.notes.append(f"spike at vertex {k} of feature {i + 1}")


def m_single(draw, s):
    """Only one contour."""
    i = draw(st.integers(0, len(s.geoms) - 1))
    s.geoms, s.levels = [s.geoms[i]], [s.levels[i]]
    s.errors, s.named = [], set()
    s.notes.append("single contour")


def m_one_level(draw, s):
    """All contours at one level."""
    s.levels = [s.levels[0]] * len(s.levels)
    s.notes.append("one level")


def m_crossing(draw, s):
    """A straight line across the map at a level of its own."""
    y0, y1 = draw(st.floats(0.1, 0.9)), draw(st.floats(0.1, 0.9))
    line = shapely.LineString([(0.05 * s.size, y0 * s.size), (0.95 * s.size, y1 * s.size)])
    lv = min(s.levels) + 0.5 * s.interval
    crossed = [j + 1 for j, g in enumerate(s.geoms) if g is not None and not shapely.is_empty(g)
               and np.isfinite(_coords(g)).all() and s.levels[j] != lv and shapely.intersects(line, g)]
    s.geoms.append(line)
    s.levels.append(lv)
    if crossed:  # mended (issue 31 (d)): cut where it crosses, and named
        s.named.add(len(s.geoms))
    s.notes.append(f"crossing line feature {len(s.geoms)} over {crossed[:5]}")


def m_open_inside(draw, s):
    """A ring cut open, or a line shortened, so that it ends inside the map."""
    i = _pick(draw, _line_indices(s))
    c = _coords(s.geoms[i])
    assume(len(c) >= 5)
    m = draw(st.integers(1, max(1, len(c) // 3)))
    c = c[:-m] if draw(st.booleans()) else c[m:]
    s.geoms[i] = shapely.LineString(c)
    s.notes.append(f"feature {i + 1} cut by {m} vertices")


def _renumber(s, new_id):
    """Feature ids changed (``new_id``: old id -> new id): what the mutations expect follows."""
    s.named = {new_id(f) for f in s.named}
    s.loops = {new_id(f) for f in s.loops}
    s.errors = [tuple(re.sub(r"feature (\d+)", lambda m: f"feature {new_id(int(m[1]))}", x) for x in e)
                for e in s.errors]


def _insert(s, k, geom):
    """Insert a feature before index ``k`` (its id k + 1)."""
    s.geoms.insert(k, geom)
    s.levels.insert(k, s.levels[0])
    _renumber(s, lambda f: f if f <= k else f + 1)


def m_mixed(draw, s):
    """A point or a polygon among the lines."""
    x, y = draw(st.floats(0, 1)) * s.size, draw(st.floats(0, 1)) * s.size
    g = draw(st.sampled_from([shapely.Point(x, y), shapely.box(x, y, x + s.cell, y + s.cell)]))
    _insert(s, 0, g)
    s.mixed = True
    s.errors.append(("not a line", "feature 1", "at ("))
    s.notes.append(f"{g.geom_type} feature 1")


def m_multi(draw, s):
    """Two lines of one level as one MultiLineString feature."""
    idx = _line_indices(s)
    assume(len(idx) >= 2)
    a = _pick(draw, idx)
    b = _pick(draw, [j for j in idx if j != a and s.levels[j] == s.levels[a]] or [None])
    assume(b is not None)
    s.geoms[a] = shapely.MultiLineString([s.geoms[a], s.geoms[b]])
    del s.geoms[b], s.levels[b]
    _renumber(s, lambda f: a + 1 if f == b + 1 else f if f <= b else f - 1)
    s.notes.append(f"features {a + 1} and {b + 1} as one MultiLineString")


def m_nonfinite(draw, s):
    """A NaN or infinite coordinate."""
    i = _pick(draw, _line_indices(s))
    c = _coords(s.geoms[i])
    k = draw(st.integers(0, len(c) - 1))
    c[k, draw(st.integers(0, 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    with np.errstate(invalid="ignore"):
        s.geoms[i] = shapely.LineString(c)
    s.errors.append(("non-finite", f"feature {i + 1}", "at ("))
    s.notes.append(f"non-finite vertex {k} of feature {i + 1}")


def m_empty(draw, s):
    """An empty LineString or a feature without geometry."""
    k = draw(st.integers(0, len(s.geoms)))
    _insert(s, k, draw(st.sampled_from([shapely.LineString(), None])))
    s.named.add(k + 1)
    s.notes.append(f"empty feature {k + 1}")


def m_z_only(draw, s):
    """3D lines with the level as Z, no elevation field (one line's Z may vary)."""
    if s.mixed:
        return
    s.z_only = True
    s.notes.append("Z only")
    if draw(st.integers(0, 3)) == 0:
        i = _pick(draw, _line_indices(s))
        c = _coords(s.geoms[i])
        z = np.full(len(c), s.levels[i])
        z[-1] += s.interval
        s.geoms[i] = shapely.LineString(np.column_stack([c, z]))
        s.errors.append(("not one finite level", f"feature {i + 1}", "at ("))
        s.notes.append(f"varying Z on feature {i + 1}")


def m_duplicate_feature(draw, s):
    """A line given twice (maybe reversed)."""
    i = _pick(draw, [j for j in _line_indices(s) if s.geoms[j].length > 1e-3 * s.cell])
    g = s.geoms[i]
    s.geoms.append(g.reverse() if draw(st.booleans()) else g)
    s.levels.append(s.levels[i])
    s.named.update({i + 1, len(s.geoms)})  # kept once (issue 31 (b)), both named
    s.notes.append(f"feature {i + 1} repeated as {len(s.geoms)}")


def m_revisit(draw, s):
    """A line that comes back to one of its vertices (a duplicate point, not consecutive)."""
    i = _pick(draw, _line_indices(s))
    c = _coords(s.geoms[i])
    assume(len(c) >= 5)
    k = draw(st.integers(0, len(c) - 4))
    s.geoms[i] = shapely.LineString(np.insert(c, k + 3, c[k], axis=0))
    s.notes.append(f"feature {i + 1} revisits its vertex {k}")


def m_extent(draw, s):
    """An --extent that cuts the map (and may reach beyond it)."""
    x0, y0 = draw(st.floats(-0.2, 0.5)), draw(st.floats(-0.2, 0.5))
    w, h = draw(st.floats(0.3, 0.9)), draw(st.floats(0.3, 0.9))
    s.extent = (x0 * s.size, y0 * s.size, (x0 + w) * s.size, (y0 + h) * s.size)
    s.notes.append(f"extent {s.extent}")


# the defect families of real maps (issue 31): build mends them, and names what it changed


def m_jitter(draw, s):
    """Every vertex moved by N(0, sigma), sigma 1/50..1/3 of a cell (hand digitizing): self-crossings,
    crossings of neighbours where contours are close."""
    sigma = _log_uniform(draw, 0.02, 0.33) * s.cell
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 31)))
    for i in _line_indices(s):
        c = _coords(s.geoms[i])
        closed = len(c) > 3 and (c[0] == c[-1]).all()
        c = c + rng.normal(0, sigma, c.shape)
        if closed:
            c[-1] = c[0]
        s.geoms[i] = shapely.LineString(c)
    s.notes.append(f"jitter {sigma / s.cell:.2f} cell")


def m_generalise(draw, s):
    """Douglas-Peucker of every line at 0.5..3 cells (generalised lines: crossings, touches, rings
    collapsed to a segment or a point)."""
    tol = draw(st.floats(0.5, 3.0)) * s.cell
    for i in _line_indices(s):
        g = shapely.simplify(s.geoms[i], tol, preserve_topology=False)
        if not shapely.is_empty(g) and shapely.get_num_coordinates(g) >= 2:
            s.geoms[i] = g
            if i + 1 in s.loops and shapely.is_simple(g):  # the loop generalised away: nothing to mend
                s.named.discard(i + 1)
    s.notes.append(f"Douglas-Peucker {tol / s.cell:.1f} cell")


def m_pieces(draw, s):
    """A line cut in 2..6 pieces, in shuffled order, some reversed (map sheets), three ends at a point
    where a piece is given twice at its end."""
    i = _pick(draw, [j for j in _line_indices(s) if len(_coords(s.geoms[j])) >= 8])
    c = _coords(s.geoms[i])
    n = draw(st.integers(2, min(6, len(c) // 3)))
    cuts = sorted(draw(st.lists(st.integers(1, len(c) - 2), min_size=n - 1, max_size=n - 1, unique=True)))
    pieces = [c[a:b + 1] for a, b in zip([0] + cuts, cuts + [len(c) - 1])]
    order = draw(st.permutations(range(len(pieces))))
    new = [shapely.LineString(pieces[k][::-1] if draw(st.booleans()) else pieces[k]) for k in order]
    s.geoms[i] = new[0]
    for g in new[1:]:
        s.geoms.append(g)
        s.levels.append(s.levels[i])
    s.notes.append(f"feature {i + 1} in {len(new)} pieces")


def m_noise_loop(draw, s):
    """A small loop (1/20..2 cells) that a line makes of itself, crossing itself."""
    i = _pick(draw, _line_indices(s))
    c = _coords(s.geoms[i])
    assume(len(c) >= 4)
    k = draw(st.integers(1, len(c) - 3))
    d = c[k + 1] - c[k]
    n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-300)
    r = _log_uniform(draw, 0.05, 2.0) * s.cell
    loop = [c[k] + 0.75 * d + r * n, c[k] + 0.25 * d + r * n]  # out past the next segment and back across it
    s.geoms[i] = shapely.LineString(np.insert(c, k + 1, [c[k] + 0.5 * d, *loop, c[k] + 0.6 * d], axis=0))
    s.named.add(i + 1)
    s.loops.add(i + 1)
    s.notes.append(f"noise loop of {r / s.cell:.2f} cell in feature {i + 1}")


MUTATIONS = {"duplicate": m_duplicate, "near_duplicate": m_near_duplicate, "tiny_ring": m_tiny_ring,
             "almost_touching": m_almost_touching, "touching": m_touching, "spike": m_spike, "single": m_single,
             "one_level": m_one_level,
             "crossing": m_crossing, "open_inside": m_open_inside, "mixed": m_mixed, "multi": m_multi,
             "nonfinite": m_nonfinite, "empty": m_empty, "z_only": m_z_only, "duplicate_feature": m_duplicate_feature,
             "revisit": m_revisit, "extent": m_extent, "jitter": m_jitter, "generalise": m_generalise,
             "pieces": m_pieces, "noise_loop": m_noise_loop}
#: mutations applied last (they renumber or re-encode the features)
LATE = ("mixed", "empty", "z_only", "extent")


@st.composite
def scenes(draw, mutations=tuple(MUTATIONS), max_mutations=3, offsets=True):
    """A surface, moved to a random offset, with up to ``max_mutations`` mutations."""
    s = draw(surfaces())
    names = draw(st.lists(st.sampled_from(mutations), max_size=max_mutations, unique=True)) if mutations else []
    names = sorted(names, key=lambda n: (n in LATE, LATE.index(n) if n in LATE else 0))
    for name in names:
        MUTATIONS[name](draw, s)
    off = np.array(draw(st.sampled_from([(0.0, 0.0), (0.0, 0.0), (500000.0, 9.9e6), (9.9e6, 9.9e6)]))
                   if offsets else (0.0, 0.0))
    if off.any():
        s.geoms = [g if g is None else shapely.transform(g, lambda c: c + np.r_[off, 0.0][:c.shape[1]], include_z=None)
                   for g in s.geoms]
        if s.extent:
            s.extent = tuple(float(v) for v in np.add(s.extent, np.r_[off, off]))
        s.notes.append(f"offset {tuple(off.tolist())}")
    return s


# --------------------------------------------------------------------------- running and judging


class CaseTimeout(BaseException):
    """A case ran past CASE_SECONDS (a BaseException: the CLI's error handler must not catch it)."""


@contextmanager
def time_limit(seconds):
    """Raise CaseTimeout in Python code after ``seconds``; a hang in compiled code (where the
    signal waits) ends the test process after twice that (faulthandler), with its traceback."""
    import faulthandler

    def on_alarm(signum, frame):
        raise CaseTimeout(f"more than {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    faulthandler.dump_traceback_later(2 * seconds, exit=True)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        faulthandler.cancel_dump_traceback_later()


def run_cli(*args):
    """The CLI in this process (click's CliRunner); (exit code, output with stderr, seconds)."""
    t = time.perf_counter()
    with time_limit(CASE_SECONDS):
        res = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    return res.exit_code, res.output, time.perf_counter() - t


def error_line(code, text):
    """Assert a clean failure (exit 2, one line 'Error: ...', nothing internal) and return the line."""
    assert "Traceback" not in text and "internal error" not in text, text
    errs = [ln for ln in text.splitlines() if ln.startswith("Error:")]
    assert code == 2 and len(errs) == 1, (code, text)
    return errs[0]


def named_features(text):
    """Feature ids named in the log ('feature 3', 'features 3, 7 and 9', 'features 1, 2, ...')."""
    out = set()
    for m in re.finditer(r"\bfeatures? (\d+(?:(?:, | and )\d+)*)", text):
        out.update(int(x) for x in re.findall(r"\d+", m.group(1)))
    return out


def _features(problem):
    """The feature ids a problem line names, as a set ('feature 3 and 7' -> {3, 7})."""
    m = re.search(r", feature (\d+)(?: and (\d+))?, at \(", problem)
    return {int(x) for x in m.groups() if x is not None} if m else set()


def build_args(src, d, scene, *extra):
    args = ["build", src, "-o", d / "dtm.tif", "--resolution", repr(scene.cell), "--tin", d / "tin.gpkg", "-v"]
    if scene.extent:
        args += ["--extent", *(repr(float(v)) for v in scene.extent)]
    return args + list(extra)


def check_outcome(scene, d):
    """Run build and check on ``scene`` in directory ``d`` and judge them (see the module docstring);
    a failing example's input is kept in ``CONTOURDTM_FUZZ_KEEP``."""
    src = scene.write(d / "contours.gpkg")
    try:
        return _check_outcome(scene, src, d)
    except (AssertionError, CaseTimeout) as e:
        if KEEP:
            import hashlib
            import shutil

            os.makedirs(KEEP, exist_ok=True)
            h = hashlib.sha1(src.read_bytes()).hexdigest()[:12]
            shutil.copy(src, os.path.join(KEEP, f"{h}.gpkg"))
            Path(KEEP, f"{h}.txt").write_text(f"{scene.notes}\n{build_args(src, d, scene)}\n{str(e)[:5000]}\n")
            Path(KEEP, f"{h}.pkl").write_bytes(pickle.dumps(scene))  # replay: check_outcome(pickle.load(...), dir)
        raise


def _check_outcome(scene, src, d):
    code, text, secs = run_cli(*build_args(src, d, scene))
    outs = [d / "dtm.tif", d / "tin.gpkg"]
    ccode, ctext, _ = run_cli("check", src)
    assert "Traceback" not in ctext and "internal error" not in ctext, ctext
    assert ccode in (0, 1, 2), ctext
    if code != 0:
        line = error_line(code, text)
        assert not any(p.exists() for p in outs), [p.name for p in d.iterdir()]
        assert not [p for p in d.iterdir() if ".part" in p.name], [p.name for p in d.iterdir()]
        kind = line.split()[1].rstrip(":")
        if scene.errors:  # the first problem found is reported: any fatal problem stands for another
            assert any(all(f.lower() in line.lower() for f in e) or (e[0] in FATAL and kind in FATAL)
                       for e in scene.errors), (line, scene.errors)
        if "feature" in line:
            assert re.search(r"feature \d+", line) and "at (" in line, line
        if kind in FATAL:  # check finds the problem: the same kind, the same features (the place may differ
            # where build's repairs joined lines: the first of several crossings)
            pair = _features(line)
            assert ccode == 1 and any(ln.startswith(kind + ":") and _features(ln) == pair
                                      for ln in ctext.splitlines()), (line, ctext)
        elif ccode == 2:  # unusable input: the same message
            assert error_line(ccode, ctext) == line
        if not scene.extent:  # (check has no --extent)
            assert ccode != 0, f"check finds the map clean, build refuses it: {line}"
        return "error", line
    assert not scene.errors, f"build accepted a map with {scene.errors}: {text[-2000:]}"
    assert ccode in (0, 1), ctext
    check_outputs(scene, src, d, text)
    return "ok", f"{secs:.1f} s"


def check_outputs(scene, src, d, text):
    """The invariants, on the written files."""
    spec = io.read_grid_spec(d / "dtm.tif")
    with rasterio.open(d / "dtm.tif") as ds:
        values = ds.read(1).astype(np.float64)
        nodata = ds.nodata
    assert (values != nodata).all() and np.isfinite(values).all(), "nodata in the frame"
    frame = spec.bounds
    res = min(spec.resolution)
    cs0 = io.read_contours(src)
    # the contours as build sees them (its defaults, from the cell): repaired, gaps snapped, ends extended
    # to the frame, thinned, touches of one level moved apart, clipped to it
    thin_tol = THIN_CELLS * res
    cs = clip_contours(prepare_contours(cs0, frame, snap_tolerance=res, repair_tolerance=res,
                                        thin_tolerance=thin_tol), frame)
    tri, _ = io.read_tin(d / "tin.gpkg")
    txyz = np.unique(tri.reshape(-1, 3), axis=0)
    size = max(frame[2] - frame[0], frame[3] - frame[1])
    big = max(np.abs(frame).max(), 1.0)
    tol = 8 * np.spacing(big) + 1e-12 * size
    tree = cKDTree(txyz[:, :2])

    # every kept contour vertex in the frame is a TIN vertex with its level
    xy = cs.coords + cs.origin
    lev = cs.levels[cs.line_of_vertex()]
    dist, j = tree.query(xy)
    assert (dist <= tol).all(), f"{(dist > tol).sum()} contour vertices are not TIN vertices, e.g. {xy[dist > tol][0]}"
    bad = np.flatnonzero(txyz[j, 2] != lev)
    if len(bad):  # a TIN vertex there with another z: only where another contour vertex shares the place
        others = cKDTree(xy).query_ball_point(xy[bad], tol)
        assert all(len(set(lev[o])) > 1 for o in others), f"contour vertex {xy[bad[0]]} has z {txyz[j[bad[0]], 2]}"

    # no silent drop (issue 31): every input vertex in the frame is in the TIN (within the merge tolerance),
    # or within the thinning tolerance of a TIN contour edge at its level (the lines of cs, whose vertices
    # are TIN vertices and whose segments TIN edges, (a) below), or its feature is named in the log
    _, fids, wkb, _ = pyogrio.raw.read(src, return_fids=True, columns=[])
    row_level = np.asarray(scene.levels, dtype=np.float64)  # the features are in the scene's order
    with np.errstate(invalid="ignore"):
        g = shapely.from_wkb(wkb)
    c, k = shapely.get_coordinates(g, return_index=True)
    inside = ((c[:, 0] > frame[0]) & (c[:, 0] < frame[2]) & (c[:, 1] > frame[1]) & (c[:, 1] < frame[3]))
    near, _ = tree.query(c[inside]) if inside.any() else (np.zeros(0), None)
    mtol = MERGE_TOL * max(1.0, float(np.hypot(*np.ptp(cs0.coords, axis=0)))) + tol
    far = np.flatnonzero(inside)[near > mtol]
    lines = cs.geometries()
    for lv in np.unique(row_level[k[far]]) if len(far) else []:
        mine = far[row_level[k[far]] == lv]
        own = lines[cs.levels == lv]
        d = (shapely.distance(shapely.multilinestrings(own), shapely.points(c[mine])) if len(own)
             else np.full(len(mine), np.inf))
        far = far[~np.isin(far, mine[d <= thin_tol + mtol])]
    lost = {int(f) for f in fids[k[far]]}
    assert lost <= named_features(text), f"features {sorted(lost - named_features(text))} lost vertices silently"
    assert scene.named <= named_features(text), (sorted(scene.named - named_features(text)), text[-2000:])

    # the paper's two rules on the written TIN
    # (tin_checks' default tolerance, 1e-9 of the coordinates, is a third of a cell on a 1 m map at 1e7; the
    # contours' own points lie on them to within rounding, and almost touching contours are 1e-9 cells apart)
    chk = tin_checks(tri, cs, tol=tol)
    # a triangle on one contour has the contour's level at its three corners, exactly (tin_checks takes a
    # corner within 1e-6 of the level: the sliver between two almost touching contours would count)
    # (a map of one level is flat, with a warning: every triangle is flat there)
    flat = chk.on_one_contour & (np.ptp(tri[:, :, 2], axis=1) == 0) & np.isfinite(detect_interval(cs.levels))
    assert not flat.any(), f"{flat.sum()} triangles on one contour, e.g. {tri[flat][0].tolist()}"
    assert not len(chk.crossing_xy), f"{len(chk.crossing_xy)} TIN edges cross a contour, e.g. at {chk.crossing_xy[0]}"

    # grid values within the levels of their face; a cell centred on a contour has its level
    check_face_levels(SimpleNamespace(values=values, spec=spec), cs.geometries(), cs.levels, frame, detect_interval(cs.levels),
                      ztol=1e-6 * max(1.0, np.abs(cs.levels).max()), strict_contact=True)
    seg = cs.segments()
    segs = shapely.linestrings(np.stack([xy[seg[:, 0]], xy[seg[:, 1]]], axis=1))
    xs, ys = spec.centres()
    X, Y = np.meshgrid(xs, ys)
    pi, si = shapely.STRtree(segs).query(shapely.points(X.ravel(), Y.ravel()), predicate="dwithin",
                                         distance=0.5e-9 * res)
    if len(pi):
        lv = cs.levels[cs.line_of_vertex()[seg[si, 0]]]
        for p in np.unique(pi):
            mine = np.unique(lv[pi == p])
            if len(mine) == 1:
                assert values.ravel()[p] == np.float32(mine[0]), (X.ravel()[p], Y.ravel()[p], values.ravel()[p], mine)


# --------------------------------------------------------------------------- the property tests


@FUZZ
@given(scene=scenes(mutations=(), offsets=True))
def test_random_surfaces_build_and_keep_the_invariants(scene):
    """Unmutated random maps (any scale, offsets up to 1e7) must build."""
    with tempfile.TemporaryDirectory() as d:
        outcome, what = check_outcome(scene, Path(d))
    assert outcome == "ok", what


@FUZZ
@given(scene=scenes(mutations=("jitter", "generalise", "pieces", "noise_loop", "duplicate_feature", "touching",
                               "crossing"), max_mutations=2))
def test_maps_with_the_defects_of_real_maps_build(scene):
    """Issue 31: random surfaces' contours with the defect families of real maps (jitter, generalisation,
    pieces, noise loops, duplicates, touches, a crossing line) build, exit 0; the invariants hold on the
    repaired contours, and every feature that lost a vertex is named in the log (check_outputs)."""
    with tempfile.TemporaryDirectory() as d:
        outcome, what = check_outcome(scene, Path(d))
    assert outcome == "ok", what


@FUZZ
@given(scene=scenes())
def test_adversarial_maps_build_cleanly_or_fail_cleanly(scene):
    """Mutated maps: the invariants hold, or a clean, located error (the oracle: check_outcome)."""
    with tempfile.TemporaryDirectory() as d:
        outcome, what = check_outcome(scene, Path(d))
    event(outcome if outcome == "ok" else f"error: {what.split()[1].rstrip(':')}")


# --------------------------------------------------------------------------- regressions (minimal examples)
# Each bug the fuzzing found, as the smallest example that showed it, through the CLI and the oracle.


def _scene(geoms, levels, cell=1.0, size=10.0, **kw):
    geoms = [shapely.LineString(g) if isinstance(g, list) else g for g in geoms]
    return Scene(geoms, list(map(float, levels)), cell, 1.0, size, **kw)


def _square(x0, y0, h):
    return [(x0, y0), (x0 + h, y0), (x0 + h, y0 + h), (x0, y0 + h), (x0, y0)]


def _one_copy(geoms, levels, level, coords):
    """The contours as build prepares them hold the line ``coords`` of ``level`` once, whole."""
    cs = prepare_contours(from_lines(geoms, levels), (0.0, 0.0, 10.0, 10.0), snap_tolerance=1.0)
    own = cs.geometries()[cs.levels == level]
    assert len(own) == 1 and shapely.equals(own[0], shapely.LineString(coords)), own
    assert [r.kind for r in cs.log if r.kind in ("overlap", "join", "touch")]


@pytest.mark.parametrize("reverse", [False, True])
def test_a_duplicated_line_is_kept_once_and_reported(tmp_path, reverse):
    """A line given twice met itself end to end: the two were joined into one line that went out and
    back, whose spikes the cleaning then removed: both features gone, the build 'succeeded'. Then it
    was refused; now (issue 31 (b)) the shared stretch is kept once, and both features are named."""
    a = [(0.0, 2.0), (5.0, 3.0), (10.0, 2.0)]
    geoms = [a, _square(2, 5, 3), a[::-1] if reverse else a]
    s = _scene(geoms, [1, 2, 1], named={1, 3})
    assert check_outcome(s, tmp_path)[0] == "ok"
    _one_copy(s.geoms, s.levels, 1.0, a)


def test_a_line_drawn_back_along_another_is_kept_once(tmp_path):
    """Two lines of one level meeting at one end and running back along each other (a copy, reversed,
    with a near-duplicate vertex merged at the other end): joined, they made a spike, removed with
    the rest of both lines. Now the stretch is kept once, both features named."""
    x = 9900208.333333334
    a = [(x, 9900000.0), (x + 3.3e-8, 9900000.0), (x, 9905000.0)]
    s = _scene([a, [(x + 800, 9900000.0), (x + 800, 9905000.0)], a[::-1]], [100, 100, 100], cell=416.0, size=5000.0,
               named={1, 3})
    assert check_outcome(s, tmp_path)[0] == "ok"


def test_parts_of_one_feature_that_overlap_are_kept_once_and_reported(tmp_path):
    """Parts of one MultiLineString were never compared: a part given twice reached the
    triangulation (an error located beyond the frame). Now it is kept once, the feature named."""
    a = shapely.LineString([(0.0, 2.0), (5.0, 3.0), (10.0, 2.0)])
    s = _scene([shapely.MultiLineString([a, a]), _square(2, 5, 3)], [1, 2], named={1})
    assert check_outcome(s, tmp_path)[0] == "ok"
    _one_copy(s.geoms, s.levels, 1.0, shapely.get_coordinates(a))


def test_an_extent_without_contours_is_a_clear_error(tmp_path):
    """--extent away from every contour: 'no line features in the input' (from a clipping that left
    nothing)."""
    s = _scene([_square(0, 0, 10), _square(2, 2, 6)], [1, 2], extent=(50.0, 50.0, 60.0, 60.0))
    outcome, line = check_outcome(s, tmp_path)
    assert outcome == "error" and "no contour line reaches the map frame (50, 50, 60, 60)" in line


def test_null_geometry_is_skipped_and_named(tmp_path):
    """A feature without geometry (a deleted shape) was refused ('not a line'); an empty one was
    skipped. Both are skipped now, with the feature id."""
    s = _scene([_square(0, 0, 10), None, _square(2, 2, 6)], [1, 1, 2], named={2})
    assert check_outcome(s, tmp_path)[0] == "ok"


def test_z_lines_with_an_empty_feature(tmp_path):
    """3D lines (levels from Z) with one empty feature: 'no elevation: the lines are 2D' (the empty
    geometry has no Z)."""
    s = _scene([_square(0, 0, 10), shapely.LineString(), _square(2, 2, 6)], [1, 1, 2], z_only=True, named={2})
    assert check_outcome(s, tmp_path)[0] == "ok"


def test_nonfinite_coordinate_is_located(tmp_path):
    """A NaN vertex: the error had the feature id, not where (now: the nearest finite vertex)."""
    c = np.array(_square(2, 2, 6), dtype=float)
    c[2, 1] = np.nan
    with np.errstate(invalid="ignore"):
        bad = shapely.LineString(c)
    s = _scene([_square(0, 0, 10), bad], [1, 2], errors=[("non-finite", "feature 2", "at (8.000, 2.000)")])
    assert check_outcome(s, tmp_path)[0] == "error"


def test_repairs_name_their_features(tmp_path):
    """Duplicate vertices merged and a spike removed were counted, not located: a vertex dropped with
    no feature named."""
    b = [(2, 2), (2, 2), (8, 2), (8, 8), (8, 9), (8, 8), (2, 8), (2, 2)]  # a duplicate and a spike
    s = _scene([_square(0, 0, 10), b], [1, 2], named={2})
    assert check_outcome(s, tmp_path)[0] == "ok"


def test_levels_a_rounding_apart_are_one_level_for_the_interval():
    """A level computed twice (128.59890313074624 - 25.719780626151255 and 102.87912250459698 differ in
    the last digit): the interval detected was 0 (the most common of the differences 0 and 25.7), so
    tops were left flat and the checks of levels were off."""
    assert detect_interval([102.87912250459698, 128.59890313074624 - 25.719780626151255, 128.59890313074624]) == \
        pytest.approx(25.7197806, abs=1e-6)


def test_a_top_cut_by_the_frame_stays_below_the_next_level(tmp_path):
    """Found on an unmutated random surface: a 148.583 top cut by the frame, wider beyond the frame
    than in it; the slope carried on beyond the frame made a TIN edge from the map (at the cap) to a
    point beyond carry the map to 154.293, above the next level (154.086; the cap is 0.9 interval)."""
    a = [(36.988, 0.0), (37.893, 4.348), (36.979, 8.696), (34.783, 12.446), (34.153, 13.043), (30.435, 15.773),
         (26.087, 16.933), (21.739, 16.258), (17.776, 13.043), (17.391, 12.414), (16.035, 8.696), (16.1, 4.348),
         (17.391, 0.889), (17.764, 0.0)]
    b = [(0.0, 49.122), (1.637, 47.826), (4.348, 46.251), (8.696, 45.816), (13.043, 47.421), (13.528, 47.826),
         (17.364, 52.174), (17.391, 52.232), (18.802, 56.522), (18.916, 60.87), (17.656, 65.217), (17.391, 65.672),
         (13.849, 69.565), (13.043, 70.18), (8.696, 71.561), (4.348, 71.024), (1.83, 69.565), (0.0, 68.123)]
    c = [(32.232, 0.0), (33.776, 4.348), (31.819, 8.696), (30.435, 10.014), (26.087, 10.993), (21.997, 8.696),
         (21.739, 8.155), (20.969, 4.348), (21.739, 2.313), (23.197, 0.0)]
    s = _scene([a, b, c], [148.583, 148.583, 154.086], cell=2.5, size=40.0)
    assert check_outcome(s, tmp_path)[0] == "ok"  # the face levels are part of the oracle; and by hand:
    with rasterio.open(tmp_path / "dtm.tif") as ds:
        values = ds.read(1)
        X, Y = np.meshgrid(*io.read_grid_spec(tmp_path / "dtm.tif").centres())
    top = shapely.contains_xy(shapely.Polygon(b), X, Y)  # the top closed by the frame (x = 0)
    assert top.sum() > 50 and values[top].max() <= 148.583 + 0.9 * (154.086 - 148.583) + 1e-4


def test_check_accepts_a_map_whose_continuations_end_near_the_box(tmp_path):
    """An unmutated random map (5000 m, 6 contours ending on the frame): ``check`` refused it, "contours
    touch, feature 5, at (4408.866, -9086.669)", a place 9 km beyond the frame: the last two samples
    of a continuation fell 0.003 apart at the box, within the box's snapping tolerance, and the
    snapping made them one point."""
    rows = [ln.split("\t") for ln in (DATA / "box_snap.wkt").read_text().splitlines()]
    s = _scene([shapely.from_wkt(w) for _, w in rows], [float(lv) for lv, _ in rows], cell=5000 / 12, size=5000.0)
    assert check_outcome(s, tmp_path)[0] == "ok"


# --------------------------------------------------------------------------- determinism


def _read(path):
    with rasterio.open(path) as ds:
        return ds.read(1)


def _gpkg_stamps(path):
    with sqlite3.connect(path) as con:
        return con.execute("select last_change from gpkg_contents").fetchall()


@settings(FUZZ, max_examples=min(EXAMPLES, 4))
@given(scene=scenes(mutations=("duplicate", "near_duplicate", "tiny_ring", "open_inside", "spike"),
                    max_mutations=2))
def test_same_input_gives_byte_identical_outputs(scene):
    """Built twice: the same GeoTIFF bytes; the TIN files differ only in GDAL's timestamp."""
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        src = scene.write(d / "contours.gpkg")
        outs = []
        for run in ("a", "b"):
            (d / run).mkdir()
            code, text, _ = run_cli(*build_args(src, d / run, scene))
            if code != 0:
                error_line(code, text)
                return
            outs.append(d / run)
            time.sleep(0.01)  # GDAL's stamp has milliseconds
        a, b = outs
        np.testing.assert_array_equal(_read(a / "dtm.tif"), _read(b / "dtm.tif"))
        assert (a / "dtm.tif").read_bytes() == (b / "dtm.tif").read_bytes()
        ta, tb = (a / "tin.gpkg").read_bytes(), (b / "tin.gpkg").read_bytes()
        assert len(ta) == len(tb)
        if ta != tb:  # GDAL's timestamp, and nothing else
            assert _gpkg_stamps(a / "tin.gpkg") != _gpkg_stamps(b / "tin.gpkg")
            diff = np.flatnonzero(np.frombuffer(ta, np.uint8) != np.frombuffer(tb, np.uint8))
            stamp = _gpkg_stamps(a / "tin.gpkg")[0][0].encode()
            where = [m.start() for m in re.finditer(re.escape(stamp), ta)]
            assert all(any(w <= i < w + len(stamp) for w in where) for i in diff), diff


@pytest.fixture
def fixed_gpkg_date():
    """GDAL's OGR_CURRENT_DATE: the GeoPackage's timestamp fixed, so two runs can be compared byte by byte."""
    old = pyogrio.get_gdal_config_option("OGR_CURRENT_DATE")
    pyogrio.set_gdal_config_options({"OGR_CURRENT_DATE": "2000-01-01T00:00:00Z"})
    yield
    pyogrio.set_gdal_config_options({"OGR_CURRENT_DATE": old})


def _hills(size=1000.0):
    def f(X, Y):
        return (100 + 0.02 * X + 40 * np.exp(-((X - 350) ** 2 + (Y - 600) ** 2) / (2 * 120 ** 2))
                - 25 * np.exp(-((X - 700) ** 2 + (Y - 300) ** 2) / (2 * 90 ** 2)))
    geoms, levels, _ = contour_surface(f, 60, size, 5.0)
    return list(geoms), [float(v) for v in levels]


def _refined():
    """Narrow Vs and a wavy line (tests/test_faces.py's refinement case) with --spacing 3: encroached
    segments in several faces, refined face by face, in the threads of --jobs."""
    x = np.linspace(0, 10, 41)
    geoms = [shapely.LineString([(1, 1), (9, 1.6), (1, 2.2)]), shapely.LineString([(9, 8), (1, 7.5), (9, 7.0)]),
             shapely.LineString(np.column_stack([x, 4.5 + 0.3 * np.sin(3 * x)]))]
    return geoms, [1.0, 3.0, 2.0]


@pytest.mark.parametrize("case", ["hills", "hills-tiles-of-64", "refined-faces-tiles-of-64"])
def test_jobs_give_byte_identical_outputs(tmp_path, fixed_gpkg_date, case):
    """--jobs 1 and --jobs 2: the same GeoTIFF and TIN bytes, on one tile and tile by tile (150 x 150
    cells in tiles of 64: 9 tiles; 100 x 100: 4), with the faces refined in 2 threads, and the same
    again at a UTM-like offset."""
    if case.startswith("hills"):
        (geoms, levels), size, cell, extra = _hills(), 1000.0, 1000.0 / 150, []
    else:
        (geoms, levels), size, cell, extra = _refined(), 10.0, 0.1, ["--spacing", 3]
    if "tiles" in case:
        extra += ["--tile-size", 64]
    off = np.array([500000.0, 9.9e6])
    for name, o in (("local", np.zeros(2)), ("utm", off)):
        gs = [shapely.transform(g, lambda c, o=o: c + o) for g in geoms]
        src = Scene(gs, levels, cell, 1.0, size).write(tmp_path / f"{name}.gpkg")
        runs = []
        for jobs in (1, 2):
            d = tmp_path / f"{name}-j{jobs}"
            d.mkdir()
            args = ["build", src, "-o", d / "dtm.tif", "--resolution", cell, "--tin", d / "tin.gpkg", "-v",
                    "--extent", *np.r_[o, o + size], "--jobs", jobs] + extra
            code, text, _ = run_cli(*args)
            assert code == 0, text
            assert ("faces: split" in text) == case.startswith("refined")  # the threads had work
            runs.append(d)
        a, b = runs
        with rasterio.open(a / "dtm.tif") as ds:
            assert ds.shape == (round(size / cell),) * 2
        np.testing.assert_array_equal(_read(a / "dtm.tif"), _read(b / "dtm.tif"))
        assert (a / "dtm.tif").read_bytes() == (b / "dtm.tif").read_bytes()
        assert (a / "tin.gpkg").read_bytes() == (b / "tin.gpkg").read_bytes()


# --------------------------------------------------------------------------- 10^5 tiny islands

ISLANDS = textwrap.dedent("""
    import sys
    import numpy as np, pyogrio.raw, shapely
    n, out = int(sys.argv[1]), sys.argv[2]
    size = 1000.0
    # a tilted plane: straight contours every 100 m across x (levels 110..190), and n tiny rings
    # (6 vertices, area 1e-6 of a 1 m cell) on a jittered lattice, each at the level of the contour
    # below it: tiny tops
    lines = [shapely.LineString([(x, 0.0), (x, size)]) for x in np.arange(100.0, size, 100.0)]
    levels = [100.0 + x / 10 for x in np.arange(100.0, size, 100.0)]
    rng = np.random.default_rng(5)
    k = int(np.ceil(np.sqrt(n)))
    g = (np.arange(k) + 0.5) * size / k
    cx, cy = [a.ravel()[:n] for a in np.meshgrid(g, g)]
    cx = cx + rng.uniform(-0.2, 0.2, n) * size / k
    cy = cy + rng.uniform(-0.2, 0.2, n) * size / k
    d = cx % 100.0  # off the contour lines
    cx = np.where(d < 0.01, cx + 0.02, np.where(d > 99.99, cx - 0.02, cx))
    r = np.sqrt(1e-6 / (1.5 * np.sqrt(3)))
    t = np.linspace(0, 2 * np.pi, 7)
    xy = np.stack([cx[:, None] + r * np.cos(t), cy[:, None] + r * np.sin(t)], axis=2)
    xy[:, -1] = xy[:, 0]
    rings = shapely.linestrings(xy.reshape(-1, 2), indices=np.repeat(np.arange(n), 7))
    geoms = np.concatenate([np.array(lines, dtype=object), rings])
    lv = np.concatenate([levels, 100.0 + 10 * np.floor(cx / 100.0)])
    pyogrio.raw.write(out, shapely.to_wkb(geoms), [lv], ["ELEV"], layer="contour", driver="GPKG",
                      crs="EPSG:32633", geometry_type="LineString")
""")


def _cli_subprocess(*args, timeout):
    """The CLI in a process of its own, killed after ``timeout`` s; (result, seconds)."""
    t = time.perf_counter()
    try:
        res = subprocess.run([sys.executable, "-c", "from contourdtm.cli.main import cli; cli()", *map(str, args)],
                             capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail(f"contourdtm {args[0]}: no result after {timeout} s")
    return res, time.perf_counter() - t


def test_1e5_tiny_islands_finish_or_fail_in_bounded_time(tmp_path):
    """10^5 rings of a millionth of a cell (600 018 vertices), each kept as a vertex at its level:
    build and check finish, or fail cleanly, within 300 s each (a no-hang bound, in a subprocess with a timeout; speed targets live in
    benchmarks/). Measured on the 2-core VM: build 26 s (1.9 GB), check 9 s (0.6 GB; it was 82 s and
    4.8 GB, the faces sampled at the tiny rings' median segment)."""
    src = tmp_path / "islands.gpkg"
    subprocess.run([sys.executable, "-c", ISLANDS, "100000", str(src)], check=True, timeout=120)
    res, secs = _cli_subprocess("check", src, timeout=300)
    # each ring, no wider than the thinning tolerance, is kept as a vertex at its level (a repair, listed)
    assert res.returncode == 1 and "build would repair 100000 (ring 100000)" in res.stderr, res.stderr[-2000:]
    out = tmp_path / "dtm.tif"
    res, secs = _cli_subprocess("build", src, "-o", out, "--resolution", 1, "-q", timeout=300)
    print(f"10^5 tiny islands: exit {res.returncode} in {secs:.0f} s")
    if res.returncode != 0:  # a clean failure would do, but the map is valid: say why it failed
        error_line(res.returncode, res.stderr)
        assert not out.exists()
    assert res.returncode == 0, res.stderr
    with rasterio.open(out) as ds:
        v = ds.read(1)
        assert ds.shape[1] >= 999 and ds.shape[0] >= 999 and (v != ds.nodata).all()
