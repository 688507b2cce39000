"""A compiled counting sort, shared by the stages that group elements by a small integer key."""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def group(keys, n):
    """A stable counting sort of keys in [0, n): the order (``np.argsort(keys, kind="stable")``) and
    each key's start in it (CSR: the elements of key k are ``order[start[k]:start[k + 1]]``)."""
    start = np.zeros(n + 1, np.int64)
    for k in keys:
        start[k + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    order = np.empty(len(keys), np.int64)
    for i in range(len(keys)):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return order, start


def unique(a):
    """``np.unique`` of a 1-D integer array, by a sort: numpy 2's hashing ``np.unique`` takes 40 times
    as long on millions of distinct values."""
    s = np.sort(np.asarray(a).ravel())
    return s[np.r_[True, s[1:] != s[:-1]]] if len(s) else s
