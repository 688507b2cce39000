"""The counting sort the stages share, serial and in chunks, against numpy."""
import numpy as np
from hypothesis import given, settings, strategies as st

from contourdtm._sorting import PARALLEL_KEYS, _group, _group_chunks, group, isin, unique


@settings(max_examples=50, deadline=None)
@given(n=st.integers(1, 50), m=st.integers(0, 300), nchunk=st.integers(1, 5), seed=st.integers(0, 2**32 - 1))
def test_group_is_a_stable_argsort_with_the_starts(n, m, nchunk, seed):
    keys = np.random.default_rng(seed).integers(0, n, m)
    expect = np.argsort(keys, kind="stable")
    starts = np.r_[0, np.cumsum(np.bincount(keys, minlength=n))]
    for order, start in (_group(keys, n), _group_chunks(keys, n, nchunk)):
        assert np.array_equal(order, expect)
        assert np.array_equal(start, starts)


def test_group_of_many_keys_is_the_serial_sort():
    keys = np.random.default_rng(1).integers(0, 1000, PARALLEL_KEYS + 7)
    for a, b in zip(group(keys, 1000), _group(keys, 1000)):
        assert np.array_equal(a, b)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(-2**40, 2**40), max_size=200))
def test_unique_is_numpys(values):
    a = np.array(values, dtype=np.int64)
    assert np.array_equal(unique(a), np.unique(a))


@settings(max_examples=50, deadline=None)
@given(n=st.integers(0, 300), m=st.integers(0, 40), span=st.integers(1, 2**40), seed=st.integers(0, 2**32 - 1))
def test_isin_is_numpys(n, m, span, seed):
    rng = np.random.default_rng(seed)
    b = rng.integers(-span, span, m)
    a = np.r_[rng.integers(-span, span, n), b[: m // 2]]  # some members
    assert np.array_equal(isin(a, b), np.isin(a, b))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 300), seed=st.integers(0, 2**32 - 1), bits=st.integers(1, 10))
def test_spatial_order_is_the_z_order_of_the_cells(n, seed, bits):
    """spatial_order: a permutation, by the Z-order (Morton) code of each point's cell on a 2^bits grid
    over the bounds, ties in input order; elements by their centroids."""
    from contourdtm._sorting import spatial_order

    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2)) * [300.0, 40.0] + [1e5, -7.0]
    o = spatial_order(xy, bits=bits)
    assert np.array_equal(np.sort(o), np.arange(n))
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    cell = np.clip(((xy - lo) / (np.where(hi > lo, hi - lo, 1) * (1 + 1e-12)) * 2**bits).astype(np.int64), 0,
                   2**bits - 1)
    code = sum(((cell[:, 0] >> b) & 1) << (2 * b) | ((cell[:, 1] >> b) & 1) << (2 * b + 1) for b in range(bits))
    assert np.array_equal(o, np.argsort(code, kind="stable"))
    el = rng.integers(0, n, (50, 3))
    centroid = xy[el].mean(axis=1)
    inside = spatial_order(np.vstack([xy, centroid]), np.c_[np.arange(n, n + 50)], bounds=(*lo, *hi), bits=bits)
    assert np.array_equal(spatial_order(xy, el, bounds=(*lo, *hi), bits=bits), inside)


def test_a_parallel_sort_reached_first_from_a_compiled_kernel_runs():
    """A fresh process whose first numba work is a serial kernel calling group's parallel path (the
    faces' segment index of 1.2 M ends): numba's threads must already be started (it crashed the
    process before)."""
    import subprocess
    import sys

    code = ("import numpy as np\n"
            "from contourdtm.faces.segments import segment_index\n"
            "seg = np.random.default_rng(0).integers(0, 10 ** 6, (600000, 2))\n"
            "start, partner, which = segment_index(seg, 10 ** 6)\n"
            "print(int(start[-1]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["1200000"]
