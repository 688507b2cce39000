"""The expected floor of a depression (contourdtm.relief): the rule's mean against a uniform floor,
and the TIN heights fitted to it face by face."""
import numpy as np
import pytest
from conftest import ring
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

import contourdtm
from contourdtm.relief import expected_relief, projected_relief

FRAME100 = (0, 0, 100, 100)


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 50), st.floats(0.1, 100))
def test_expected_relief_is_the_mean_of_the_slope_truncated_at_a_uniform_floor(x, interval):
    """expected_relief(x, I) = E[min(x, D)] for D uniform on (0, I): the expected surface of a
    depression whose floor lies anywhere within one interval below its ring."""
    D = (np.arange(20000) + 0.5) / 20000 * interval
    g = float(expected_relief(x, interval))
    assert g == pytest.approx(np.minimum(x, D).mean(), abs=1e-6 * interval)
    assert 0 <= g <= min(x, 0.5 * interval) + 1e-12
    assert float(expected_relief(x, interval, cap_z=0.2 * interval)) <= 0.2 * interval
    assert float(expected_relief(x + 0.1, interval)) >= g  # deeper the farther from the ring


def test_expected_relief_without_an_interval_is_flat():
    np.testing.assert_array_equal(expected_relief([0.0, 3.0], np.nan), 0.0)


def test_the_projected_floor_uses_the_slope_of_its_own_face_only():
    """relief.projected_relief integrates each triangle of a face with that face's slope: the slopes
    of the other faces change nothing (a triangle from a contour segment once took the slope of the
    face of whichever axis vertex its contour point's index wrapped to: the DTM changed with the
    extent of the map)."""
    rings = [ring(50, 50, r, n=160) for r in (30.0, 33.0, 36.0)]
    tin = contourdtm.build_tin(rings, [95.0, 100.0, 105.0], frame=FRAME100, spacing=1.0, interval=5.0)
    faces, axis = tin.faces, tin.axis
    lake = int(np.flatnonzero(np.isfinite(faces.face_lo) & (faces.face_lo == 95.0) & (faces.face_hi == 95.0))[0])
    v = np.flatnonzero(axis.face == lake)
    tree = cKDTree(faces.points[faces.line >= 0])
    out = []
    for others in (5.0 / 3.0, 1e-3, 1e3):
        slope = np.full(faces.n_faces, others)
        slope[lake] = 5.0 / 3.0
        out.append(projected_relief(faces, axis, tree, v, slope, 5.0, 4.5, np.full(len(v), 2.5)))
    np.testing.assert_allclose(out[1], out[0], atol=1e-9)
    np.testing.assert_allclose(out[2], out[0], atol=1e-9)
