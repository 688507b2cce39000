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


def test_sk00_spot_heights():
    """The tile's 56 spot heights: each one is a TIN vertex with its value and
    holds its 10 m cell, except two that lie within a metre of a contour of
    another value (a 106 next to the 110, a 98 next to the 100: the source's
    generalisation), which are skipped and reported."""
    cs = contourdtm.read_contours(SK00, layer="contours")
    sp = contourdtm.read_spot_heights(SK00, layer="spot_heights")
    assert len(sp) == 56 and sp.crs.to_epsg() == 27700
    frame = (400000, 300000, 410000, 310000)
    tin = contourdtm.build_tin(cs, frame=frame, spacing=10, spots=sp)
    st = tin.stats["spots"]
    assert st["n_kept"] == 54
    assert {s["fid"]: s["reason"].split(" (")[0] for s in st["skipped"]} == {
        45: "on the contour of level 110", 49: "on the contour of level 100"}
    k = tin.vertex_kind == contourdtm.tin.SPOT_VERTEX
    kept = np.isin(sp.fids, [s["fid"] for s in st["skipped"]], invert=True)
    np.testing.assert_allclose(tin.xy[k] + tin.origin, sp.xy[kept], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(tin.z[k], sp.z[kept])
    grid = check_invariants(tin, cs.geometries(), cs.levels, resolution=10)
    col, row = ~grid.spec.transform @ (sp.xy[kept, 0], sp.xy[kept, 1])
    held = grid.values[np.floor(row).astype(int), np.floor(col).astype(int)]
    assert (np.abs(held - sp.z[kept]) <= 1e-6).mean() >= 0.95  # the others: a contour between spot and cell centre


def test_sk00_check_is_clean():
    """`contourdtm check` on the tile: 322 lines and nothing wrong (54 open
    lines all end on the tile's edge; levels on the 10 m interval; no
    adjacent contours more than one interval apart)."""
    from click.testing import CliRunner

    from contourdtm.cli.main import cli

    res = CliRunner().invoke(cli, ["check", str(SK00), "--layer", "contours", "--snap-tolerance", "10"])
    assert res.exit_code == 0, res.output
    assert res.output.strip().splitlines()[-1] == "clean: 322 lines"
