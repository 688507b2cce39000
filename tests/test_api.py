"""The Python entry points: contourdtm.build in one call, and GeoDataFrame / GeoSeries inputs."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
import shapely
from pyproj import CRS

import contourdtm
from conftest import nested_squares
from contourdtm.cli.build import run_build
from contourdtm.errors import InputError
from contourdtm.grid import spec_from_bounds

CONE = Path(__file__).parent / "data" / "cone.gpkg"


def squares(levels=(100.0, 110.0, 120.0), x0=500000.0, y0=5200000.0):
    return nested_squares(levels, 120.0, x0, y0)


def frame(columns, index=None, crs="EPSG:32633", geoms=None):
    gpd = pytest.importorskip("geopandas")
    geoms = squares() if geoms is None else geoms
    return gpd.GeoDataFrame(columns, geometry=geoms, crs=crs, index=index)


def test_build_is_the_dtm_the_cli_writes(tmp_path):
    out = tmp_path / "cli.tif"
    run_build(CONE, out, resolution=20, progress=False)
    cs = contourdtm.read_contours(CONE)
    grid = contourdtm.build(cs, resolution=20)
    with rasterio.open(out) as ds:
        assert grid.transform == ds.transform and grid.values.shape == (ds.height, ds.width)
        assert grid.crs == ds.crs
        np.testing.assert_array_equal(grid.values.astype(np.float32), ds.read(1))


def test_build_like_a_spec_and_refuses_another_crs(tmp_path):
    lines, levels = squares(), [100.0, 110.0, 120.0]
    spec = spec_from_bounds((500000, 5200000, 501000, 5201000), 25.0)
    grid = contourdtm.build(lines, levels, like=spec)
    assert grid.spec == spec and np.isfinite(grid.values).all()
    assert 100 - 10 < grid.values.min() and grid.values.max() < 120 + 10  # within an interval of the levels
    cs = contourdtm.from_lines(lines, levels, crs=CRS("EPSG:32633"))
    with pytest.raises(InputError, match="differs from the contours"):
        contourdtm.build(cs, like=spec_from_bounds(spec.bounds, 25.0, "EPSG:27700"))
    with pytest.raises(TypeError, match="give the grid: like="):
        contourdtm.build(lines, levels)


def test_geodataframe_gives_levels_crs_and_ids():
    gdf = frame({"name": ["a", "b", "c"], "Elevation": [100, 110, 120]}, index=[11, 12, 13])
    cs = contourdtm.from_lines(gdf)
    assert cs.levels.tolist() == [100.0, 110.0, 120.0]  # the one numeric column named like an elevation
    assert cs.fids.tolist() == [11, 12, 13]
    assert cs.crs.to_epsg() == 32633
    same = contourdtm.from_lines(squares(), [100.0, 110.0, 120.0])
    np.testing.assert_array_equal(cs.coords + cs.origin, same.coords + same.origin)
    # chosen by name, case-insensitively; a column the detection would not take
    cs2 = contourdtm.from_lines(frame({"h": [1.0, 2.0, 3.0], "ELEV": [100.0, 110.0, 120.0]}), field="H")
    assert cs2.levels.tolist() == [1.0, 2.0, 3.0]


def test_geodataframe_field_errors_name_the_problem():
    with pytest.raises(InputError, match=r"several elevation fields \(ELEV, z\); choose one with field="):
        contourdtm.from_lines(frame({"ELEV": [100.0, 110.0, 120.0], "z": [1.0, 2.0, 3.0]}))
    with pytest.raises(InputError, match=r"has no field 'HEIGHTX' \(fields: ELEV\)"):
        contourdtm.from_lines(frame({"ELEV": [100.0, 110.0, 120.0]}), field="HEIGHTX")
    with pytest.raises(InputError, match=r"not numeric \('high'\), feature 22, at \("):
        contourdtm.from_lines(frame({"ELEV": ["100", "high", "120"]}, index=[21, 22, 23]), field="ELEV")
    with pytest.raises(InputError, match=r"missing or not a finite number, feature 23, at \("):
        contourdtm.from_lines(frame({"ELEV": [100.0, 110.0, None]}, index=[21, 22, 23]))
    with pytest.raises(InputError, match="no elevation: the line is 2D"):
        contourdtm.from_lines(frame({"name": ["a", "b", "c"]}))
    with pytest.raises(TypeError, match="not both"):
        contourdtm.from_lines(frame({"ELEV": [100.0, 110.0, 120.0]}), [1.0, 2.0, 3.0], field="ELEV")


def test_geodataframe_geographic_crs_is_refused():
    g = [shapely.linestrings([(-1.9, 52.6), (-1.8, 52.6), (-1.8, 52.7), (-1.9, 52.6)])]
    with pytest.raises(InputError, match="geographic.*EPSG:32630"):
        contourdtm.from_lines(frame({"ELEV": [100.0]}, crs="EPSG:4326", geoms=g))


def test_geoseries_with_levels_and_an_index_of_labels():
    gpd = pytest.importorskip("geopandas")
    gs = gpd.GeoSeries(squares(), crs="EPSG:32633", index=["a", "b", "c"])
    cs = contourdtm.from_lines(gs, [100.0, 110.0, 120.0])
    assert cs.crs.to_epsg() == 32633
    assert cs.fids.tolist() == [0, 1, 2]  # labels that are not integers: the positions
    with pytest.raises(TypeError, match="GeoSeries has no columns"):
        contourdtm.from_lines(gs, field="ELEV")
    with pytest.raises(TypeError, match="GeoDataFrame"):
        contourdtm.from_lines(squares(), [100.0, 110.0, 120.0], field="ELEV")


def test_build_tin_and_build_take_a_geodataframe():
    gpd = pytest.importorskip("geopandas")
    gdf = gpd.read_file(CONE)
    tin = contourdtm.build_tin(gdf)
    assert tin.crs.to_epsg() == 32633
    ref = contourdtm.build_tin(contourdtm.read_contours(CONE))
    np.testing.assert_array_equal(tin.triangles, ref.triangles)
    np.testing.assert_array_equal(tin.z, ref.z)
    grid = contourdtm.build(gdf, field="ELEV", resolution=20)
    assert grid.crs.to_epsg() == 32633
    np.testing.assert_array_equal(grid.values, contourdtm.build(contourdtm.read_contours(CONE), resolution=20).values)


def test_errors_of_the_method_name_the_index_ids():
    # two contours of different levels that cross: build (strict: by default it cuts them there, issue 31)
    # refuses them with both ids from the index
    a = shapely.linestrings([(500000, 5200400), (501000, 5200600)])
    b = shapely.linestrings([(500000, 5200600), (501000, 5200400)])
    gdf = frame({"ELEV": [100.0, 110.0]}, index=[7, 42], geoms=[a, b])
    with pytest.raises(InputError, match=r"feature 7 and 42, at \(500500\.000, 5200500\.000\)"):
        contourdtm.build(gdf, resolution=50, strict=True)
