"""The real contour map under ../shared/data (OS Terrain 50, tile SK00), end to
end with the paper's invariants. Skipped where ../shared is absent (a user's
clone)."""
from pathlib import Path

import numpy as np
import pytest

import contourdtm
from conftest import check_invariants

SK00 = Path(__file__).resolve().parents[2] / "shared" / "data" / "os_terrain50_sk00_contours" / "SK00_contours.gpkg"

pytestmark = pytest.mark.skipif(not SK00.exists(), reason="../shared/data is not here")


@pytest.fixture(scope="module")
def sk00():
    cs = contourdtm.read_contours(SK00, layer="contours")
    tin = contourdtm.build_tin(cs, frame=(400000, 300000, 410000, 310000), spacing=10)
    return cs, tin


def test_sk00_invariants(sk00):
    cs, tin = sk00
    assert cs.n_lines == 322 and cs.crs.to_epsg() == 27700
    grid = check_invariants(tin, cs.geometries(), cs.levels, resolution=10)
    assert grid.spec.shape == (1000, 1000)
    # the levels of the map, and one interval beyond at most
    assert 80 < np.nanmin(grid.values) and np.nanmax(grid.values) < 190


def test_sk00_replicates_its_contours(sk00):
    """The DTM sampled at the source contour vertices gives their levels
    (bilinear interpolation between cell centres, 10 m cells; the harness'
    contour-vertex check): wherever the surface is planar over the 4 cells
    around a vertex, exactly; overall the fraction beyond 3.5 % of the
    interval stays as small as the cell size allows."""
    cs, tin = sk00
    grid = tin.grid(resolution=10, bounds=(400000, 300000, 410000, 310000))
    xs, ys = grid.spec.centres()
    p = cs.coords + cs.origin
    fx = (p[:, 0] - xs[0]) / 10.0
    fy = (ys[0] - p[:, 1]) / 10.0
    ok = (fx >= 0) & (fx < len(xs) - 1) & (fy >= 0) & (fy < len(ys) - 1)
    j, i = np.floor(fx[ok]).astype(int), np.floor(fy[ok]).astype(int)
    u, w = fx[ok] - j, fy[ok] - i
    v = grid.values
    z = (v[i, j] * (1 - u) * (1 - w) + v[i, j + 1] * u * (1 - w) + v[i + 1, j] * (1 - u) * w
         + v[i + 1, j + 1] * u * w)
    err = np.abs(z - cs.levels[cs.line_of_vertex()][ok]) / 10.0
    assert np.median(err) < 0.01
    assert (err > 0.035).mean() < 0.10  # measured 0.069 with the harness (scipy's TIN: 0.066)
