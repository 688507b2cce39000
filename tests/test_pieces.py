"""Lines in pieces (:mod:`contourdtm._pieces`): the queries find what a tree of whole lines finds."""
from __future__ import annotations

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from contourdtm._pieces import PIECE, LineTree, pieces


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2 ** 16), n=st.integers(1, 20))
def test_a_tree_of_pieces_finds_the_lines_a_tree_of_whole_lines_finds(seed, n):
    rng = np.random.default_rng(seed)
    lines = []
    for _ in range(n):
        xy = np.round(rng.uniform(0, 10, (rng.integers(2, 4 * PIECE), 2)), 0)  # a lattice: touches happen
        lines.append(shapely.LineString(xy) if len(np.unique(xy, axis=0)) > 1 else shapely.LineString([(0, 0), (1, 0)]))
    g = np.array(lines, dtype=object)
    segs = shapely.linestrings(np.round(rng.uniform(0, 10, (15, 2, 2)), 0))
    qi, qj = shapely.STRtree(g).query(segs, predicate="intersects")
    want = set(zip(qi.tolist(), qj.tolist()))
    i, j = LineTree(g).query(segs)
    assert set(zip(i.tolist(), j.tolist())) == want and len(i) == len(want)
    p, line = pieces(g)
    assert (shapely.get_num_coordinates(p) <= PIECE + 1).all()
    assert np.allclose([shapely.length(p[line == k]).sum() for k in range(n)], shapely.length(g))
