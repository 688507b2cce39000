"""Cleaning the vertices of lines: consecutive vertices that (nearly) coincide merged, spikes (a
vertex where the line turns back on itself) removed (:func:`clean`)."""
from __future__ import annotations

import numpy as np

from .._jit import numba


def clean(local, cidx, closed, tol, max_rounds=10):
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
    """One round of :func:`clean`, in one pass (numpy's twenty passes over the 1 M vertices at 1e6 took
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
