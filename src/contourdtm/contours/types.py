"""The contours stage's data types: :class:`ContourSet` (the lines as flat arrays), the
:class:`Problem` and :class:`Repair` records of a contour map, the dense :class:`Samples`, and the
tolerances the stage shares. It imports no other module of the stage."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from .._sorting import extent

#: The end of the message of a ring kept as a vertex at its level (:func:`from_lines`).
KEPT_AS_VERTEX = "kept as a vertex at its level"

#: A ring that generalisation collapsed to a segment is kept as a thin ring around it, this
#: fraction of the segment's length to either side (:func:`from_lines`); a width in proportion to the
#: length keeps a slit that lies within another one within it.
SLIT_WIDTH = 0.01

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
