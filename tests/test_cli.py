"""The command line, end to end (click's CliRunner), and every bad-input case."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pyogrio
import pyogrio.raw
import pytest
import rasterio
import shapely
from click.testing import CliRunner

import contourdtm
from contourdtm.cli.main import cli
from conftest import nested_squares

DATA = Path(__file__).parent / "data"
CONE = DATA / "cone.gpkg"


@pytest.fixture
def runner():
    return CliRunner()


def run(runner, *args):
    return runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)


def write_lines(path, geoms, fields=None, crs="EPSG:32633", layer="contour", geometry_type="LineString"):
    fields = fields or {}
    pyogrio.raw.write(str(path), shapely.to_wkb(np.array(geoms, dtype=object)), list(fields.values()),
                      list(fields.keys()), layer=layer, driver="GPKG", crs=crs, geometry_type=geometry_type)
    return path


def rings(levels=(100.0, 110.0), x0=500000.0, y0=5200000.0):
    return nested_squares(levels, 150.0, x0, y0)


def assert_clean_error(res, *fragments, outputs=()):
    """Exit 2, one line on stderr starting with 'Error:', no traceback, no output left."""
    assert res.exit_code == 2, (res.exit_code, res.output)
    text = res.output.strip()
    assert "Traceback" not in text
    err_lines = [ln for ln in text.splitlines() if ln.startswith("Error:")]
    assert len(err_lines) == 1, text
    for f in fragments:
        assert f.lower() in err_lines[0].lower(), (f, err_lines[0])
    for o in outputs:
        assert not os.path.exists(o), o
        d = os.path.dirname(str(o)) or "."
        assert not [n for n in os.listdir(d) if ".part" in n], os.listdir(d)


def test_build_end_to_end(runner, tmp_path):
    out, tin, axis = tmp_path / "dtm.tif", tmp_path / "tin.gpkg", tmp_path / "axis.gpkg"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--tin", tin, "--axis", axis)
    assert res.exit_code == 0, res.output
    with rasterio.open(out) as ds:
        assert ds.dtypes[0] == "float32"
        assert ds.nodata == -9999.0
        assert ds.profile["tiled"] and ds.profile["compress"] == "deflate"
        assert ds.crs.to_epsg() == 32633
        a = ds.read(1, masked=True)
        assert ds.res == (10.0, 10.0)
    assert not a.mask.any()  # the TIN covers the whole frame
    # lowest contour 150, interval 5: the frame's corners, extrapolated beyond it, stay within one interval
    assert 150 - 5 <= a.min() and a.max() < 200.0
    info = pyogrio.read_info(tin)
    assert info["geometry_type"] == "Polygon Z" and info["features"] > 1000
    assert pyogrio.read_info(tin)["crs"] == "EPSG:32633"
    _, _, g, f = pyogrio.raw.read(axis, columns=["kind"])
    assert "main" in set(f[0]) and set(f[0]) <= {"main", "branch", "top", "depression", "level", "frame"}
    assert shapely.has_z(shapely.from_wkb(g)).all()


def test_build_surface_linear_and_smooth(runner, tmp_path):
    lin, smo, dflt = tmp_path / "lin.tif", tmp_path / "smo.tif", tmp_path / "default.tif"
    tl, ts = tmp_path / "lin.gpkg", tmp_path / "smo.gpkg"
    assert run(runner, "build", CONE, "-o", lin, "--resolution", 10, "--surface", "linear", "--tin", tl).exit_code == 0
    assert run(runner, "build", CONE, "-o", smo, "--resolution", 10, "--surface", "smooth", "--tin", ts).exit_code == 0
    assert run(runner, "build", CONE, "-o", dflt, "--resolution", 10).exit_code == 0
    with rasterio.open(lin) as a, rasterio.open(smo) as b, rasterio.open(dflt) as c:
        la, sb, dc = a.read(1), b.read(1), c.read(1)
    np.testing.assert_array_equal(sb, dc)  # smooth is the default
    assert 0 < np.abs(sb - la).max() < 5.0  # changed, by less than the interval
    # the TIN written is the surface gridded: four triangles for each planar one
    assert pyogrio.read_info(ts)["features"] > 3.5 * pyogrio.read_info(tl)["features"]
    res = run(runner, "build", CONE, "-o", tmp_path / "x.tif", "--resolution", 10, "--surface", "cubic")
    assert res.exit_code == 2 and "cubic" in res.output


def test_build_grid_adjustments_can_be_turned_off(runner, tmp_path):
    raw, dflt, tl = tmp_path / "raw.tif", tmp_path / "default.tif", tmp_path / "tin.gpkg"
    assert run(runner, "build", CONE, "-o", raw, "--resolution", 10, "--no-contour-fit", "--no-drainage",
               "--tin", tl).exit_code == 0
    assert run(runner, "build", CONE, "-o", dflt, "--resolution", 10).exit_code == 0
    with rasterio.open(raw) as a, rasterio.open(dflt) as b:
        ra, db, tr = a.read(1).astype(float), b.read(1).astype(float), a.transform
    assert 0 < np.abs(ra - db).max() < 5.0
    # without them, a cell is the TIN at its centre: the rasterizer on the written triangles gives it back
    _, _, g, _ = pyogrio.raw.read(tl)
    c = shapely.get_coordinates(shapely.get_exterior_ring(shapely.from_wkb(g)), include_z=True).reshape(-1, 4, 3)
    xy, z = c[:, :3, :2].reshape(-1, 2), c[:, :3, 2].ravel()
    spec = contourdtm.grid.GridSpec(tr, ra.shape)
    v = contourdtm.grid.rasterize(xy, z, np.arange(len(xy)).reshape(-1, 3), spec)
    np.testing.assert_allclose(ra, v.astype(np.float32), rtol=0, atol=1e-3)


def test_build_like(runner, tmp_path):
    ref = tmp_path / "ref.tif"
    with rasterio.open(ref, "w", driver="GTiff", width=37, height=23, count=1, dtype="float32", crs="EPSG:32633",
                       transform=rasterio.transform.from_origin(500100.0, 5200900.0, 20.0, 25.0)) as ds:
        ds.write(np.zeros((1, 23, 37), np.float32))
    out = tmp_path / "dtm.tif"
    res = run(runner, "build", CONE, "-o", out, "--like", ref)
    assert res.exit_code == 0, res.output
    with rasterio.open(out) as a, rasterio.open(ref) as b:
        assert a.transform == b.transform and a.shape == b.shape and a.crs == b.crs
        assert not a.read(1, masked=True).mask.any()


def test_build_extent_and_jobs(runner, tmp_path):
    o1, o2 = tmp_path / "a.tif", tmp_path / "b.tif"
    ext = ("500200", "5200200", "500800", "5200700")
    assert run(runner, "build", CONE, "-o", o1, "--resolution", 10, "--extent", *ext, "-j", 1).exit_code == 0
    assert run(runner, "build", CONE, "-o", o2, "--resolution", 10, "--extent", *ext, "-j", 2).exit_code == 0
    with rasterio.open(o1) as a, rasterio.open(o2) as b:
        assert a.bounds == (500200.0, 5200200.0, 500800.0, 5200700.0)
        np.testing.assert_array_equal(a.read(1), b.read(1))


def test_overwrite(runner, tmp_path):
    out = tmp_path / "dtm.tif"
    out.write_bytes(b"keep me")
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10)
    assert_clean_error(res, "exists", "--overwrite")
    assert out.read_bytes() == b"keep me"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--overwrite")
    assert res.exit_code == 0
    with rasterio.open(out) as ds:
        assert ds.width == 100


def test_missing_file(runner, tmp_path):
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", tmp_path / "nope.gpkg", "-o", out, "--resolution", 10),
                       "no such file", outputs=[out])


def test_unreadable_file(runner, tmp_path):
    bad = tmp_path / "bad.gpkg"
    bad.write_text("this is not a geopackage")
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", bad, "-o", out, "--resolution", 10), "bad.gpkg", outputs=[out])


def test_empty_layer(runner, tmp_path):
    p = write_lines(tmp_path / "empty.gpkg", [], {"ELEV": np.zeros(0)})
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "no features", outputs=[out])


def test_no_line_features(runner, tmp_path):
    p = write_lines(tmp_path / "pts.gpkg", [shapely.Point(500000, 5200000), shapely.Point(500010, 5200000)],
                    {"ELEV": np.array([1.0, 2.0])}, geometry_type="Point")
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "no line features", outputs=[out])


def test_no_elevation_field(runner, tmp_path):
    p = write_lines(tmp_path / "noz.gpkg", rings(), {"name": np.array(["a", "b"], dtype=object)})
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "no elevation", "name",
                       outputs=[out])


def test_ambiguous_field(runner, tmp_path):
    p = write_lines(tmp_path / "amb.gpkg", rings(), {"ELEV": np.array([100.0, 110.0]), "Z": np.array([1.0, 2.0])})
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "ELEV", "Z", "--field",
                       outputs=[out])
    assert run(runner, "build", p, "-o", out, "--resolution", 10, "--field", "ELEV").exit_code == 0


def test_unknown_field(runner, tmp_path):
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", CONE, "-o", out, "--resolution", 10, "--field", "HEIGHTX"),
                       "no field", "ELEV", outputs=[out])


def test_non_numeric_elevation(runner, tmp_path):
    p = write_lines(tmp_path / "txt.gpkg", rings(), {"elevation": np.array(["100", "high"], dtype=object)})
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10, "--field", "elevation"),
                       "not numeric", "feature 2", "at (", outputs=[out])


def test_nan_elevation(runner, tmp_path):
    p = write_lines(tmp_path / "nan.gpkg", rings(), {"ELEV": np.array([100.0, np.nan])})
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "feature 2", "at (650.000"[:4],
                       outputs=[out])


def test_geographic_crs(runner, tmp_path):
    g = [shapely.linestrings([(-1.9, 52.6), (-1.8, 52.6), (-1.8, 52.7), (-1.9, 52.6)])]
    p = write_lines(tmp_path / "geo.gpkg", g, {"ELEV": np.array([100.0])}, crs="EPSG:4326")
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "geographic", "EPSG:32630",
                       outputs=[out])


def test_projected_coordinates_labelled_geographic(runner, tmp_path):
    """Metres in a file that says EPSG:4326: the CRS label is wrong, not the data (no UTM zone to suggest)."""
    g = [shapely.linestrings([(500000.0, 4000000.0), (500100.0, 4000000.0), (500100.0, 4000100.0),
                              (500000.0, 4000000.0)])]
    p = write_lines(tmp_path / "geo.gpkg", g, {"ELEV": np.array([100.0])}, crs="EPSG:4326")
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "geographic", "not degrees",
                       "(500100.000, 4000100.000)", "-a_srs", outputs=[out])


def test_unreadable_like(runner, tmp_path):
    ref = tmp_path / "ref.tif"
    ref.write_text("not a raster")
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", CONE, "-o", out, "--like", ref), "ref.tif", "raster", outputs=[out])


def test_missing_like(runner, tmp_path):
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", CONE, "-o", out, "--like", tmp_path / "none.tif"), "no such raster",
                       outputs=[out])


def test_unwritable_output(runner, tmp_path):
    out = tmp_path / "no" / "such" / "dir" / "o.tif"
    assert_clean_error(run(runner, "build", CONE, "-o", out, "--resolution", 10), "cannot write")


def test_no_grid_given(runner, tmp_path):
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", CONE, "-o", out), "--resolution", outputs=[out])


def test_failure_leaves_no_partial_outputs(runner, tmp_path):
    """A fatal problem found after reading (contours that cross, refused with --strict; by default
    they are cut at the crossing, issue 31) leaves nothing."""
    a = shapely.linestrings([(500000, 5200000), (501000, 5201000)])
    b = shapely.linestrings([(500000, 5201000), (501000, 5200000)])
    p = write_lines(tmp_path / "x.gpkg", [a, b], {"ELEV": np.array([100.0, 110.0])})
    out, tin = tmp_path / "o.tif", tmp_path / "t.gpkg"
    res = run(runner, "build", p, "-o", out, "--tin", tin, "--resolution", 10, "--strict")
    assert_clean_error(res, "cross", "feature", outputs=[out, tin])


def test_demo(runner, tmp_path):
    res = run(runner, "demo", "-o", tmp_path / "demo")
    assert res.exit_code == 0, res.output
    for name in ("DTM.tif", "tin.gpkg", "axis.gpkg", "DTM.png"):
        p = tmp_path / "demo" / name
        assert p.exists() and p.stat().st_size > 1000, name
        assert f"wrote {p}" in res.output
    with rasterio.open(tmp_path / "demo" / "DTM.tif") as ds:
        a = ds.read(1, masked=True)
        assert ds.crs.to_epsg() == 27700 and ds.shape == (400, 400)
        assert not a.mask.any()
        assert 90 < a.min() and a.max() < 190  # levels 100..180, tops and pits within one interval
    # a second run without --overwrite refuses
    assert_clean_error(run(runner, "demo", "-o", tmp_path / "demo"), "exists")


def test_help_and_version(runner):
    assert run(runner, "--help").exit_code == 0
    assert "build" in run(runner, "--help").output
    assert run(runner, "--version").exit_code == 0


@pytest.mark.parametrize("driver,ext", [("ESRI Shapefile", "shp"), ("GeoJSON", "geojson"), ("FlatGeobuf", "fgb")])
def test_other_formats(runner, tmp_path, driver, ext):
    meta, _, g, f = pyogrio.raw.read(CONE, columns=["ELEV"])
    p = tmp_path / f"cone.{ext}"
    pyogrio.raw.write(str(p), g, f, ["ELEV"], driver=driver, crs=meta["crs"], geometry_type="LineString")
    out = tmp_path / "o.tif"
    assert run(runner, "build", p, "-o", out, "--resolution", 10).exit_code == 0
    ref = tmp_path / "ref.tif"
    assert run(runner, "build", CONE, "-o", ref, "--resolution", 10).exit_code == 0
    with rasterio.open(out) as a, rasterio.open(ref) as b:
        np.testing.assert_array_equal(a.read(1), b.read(1))


def test_3d_lines_without_field(runner, tmp_path):
    _, _, g, f = pyogrio.raw.read(CONE, columns=["ELEV"])
    geoms = shapely.from_wkb(g)
    g3 = [shapely.force_3d(x, z) for x, z in zip(geoms, f[0])]
    p = write_lines(tmp_path / "z.gpkg", g3, {"name": np.array(["c"] * len(g3), dtype=object)},
                    geometry_type="LineString Z")
    out, ref = tmp_path / "o.tif", tmp_path / "ref.tif"
    assert run(runner, "build", p, "-o", out, "--resolution", 10).exit_code == 0
    assert run(runner, "build", CONE, "-o", ref, "--resolution", 10).exit_code == 0
    with rasterio.open(out) as a, rasterio.open(ref) as b:
        np.testing.assert_array_equal(a.read(1), b.read(1))


def test_layers(runner, tmp_path):
    meta, _, g, f = pyogrio.raw.read(CONE, columns=["ELEV"])
    p = tmp_path / "two.gpkg"
    for lyr in ("a", "b"):
        pyogrio.raw.write(str(p), g, f, ["ELEV"], layer=lyr, driver="GPKG", crs=meta["crs"],
                          geometry_type="LineString", append=lyr == "b")
    out = tmp_path / "o.tif"
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10), "several layers", "a, b", "--layer",
                       outputs=[out])
    assert_clean_error(run(runner, "build", p, "-o", out, "--resolution", 10, "--layer", "c"), "no layer 'c'",
                       outputs=[out])
    assert run(runner, "build", p, "-o", out, "--resolution", 10, "--layer", "b").exit_code == 0
    # a file with one line layer and one point layer takes the line layer
    q = tmp_path / "mixed.gpkg"
    pyogrio.raw.write(str(q), g, f, ["ELEV"], layer="lines", driver="GPKG", crs=meta["crs"], geometry_type="LineString")
    pyogrio.raw.write(str(q), shapely.to_wkb(np.array([shapely.Point(500500, 5200500)])), [np.array([170.0])],
                      ["ELEV"], layer="spots", driver="GPKG", crs=meta["crs"], geometry_type="Point", append=True)
    assert run(runner, "build", q, "-o", tmp_path / "m.tif", "--resolution", 10).exit_code == 0


def write_spots(path, xy, values, crs="EPSG:32633"):
    pyogrio.raw.write(str(path), shapely.to_wkb(shapely.points(np.asarray(xy, dtype=np.float64))),
                      [np.asarray(values, dtype=np.float64)], ["ELEV"], layer="spots", driver="GPKG", crs=crs,
                      geometry_type="Point")
    return path


def test_build_with_spot_heights(runner, tmp_path):
    """Spot heights are honoured in the DTM; one that contradicts its face (190
    inside the 195 top) is skipped with a located warning, or stops --strict."""
    sp = write_spots(tmp_path / "spots.gpkg", [(500500.0, 5200500.0), (500480.0, 5200500.0)], [199.0, 190.0])
    out = tmp_path / "dtm.tif"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--spot-heights", sp)
    assert res.exit_code == 0, res.output
    assert "1 spot heights skipped: feature 2 (190) at (500480.000, 5200500.000): contradicts its face" in res.output
    with rasterio.open(out) as ds:
        r, c = ds.index(500500.0, 5200500.0)
        assert ds.read(1)[r, c] == 199.0
    strict = tmp_path / "strict.tif"
    assert_clean_error(run(runner, "build", CONE, "-o", strict, "--resolution", 10, "--spot-heights", sp, "--strict"),
                       "spot height 190 contradicts its face", "feature 2", "(500480.000, 5200500.000)",
                       outputs=[strict])
    other = write_spots(tmp_path / "utm32.gpkg", [(500500.0, 5200500.0)], [199.0], crs="EPSG:32632")
    assert_clean_error(run(runner, "build", CONE, "-o", strict, "--resolution", 10, "--spot-heights", other),
                       "spot heights' CRS", outputs=[strict])
    lines = write_lines(tmp_path / "lines.gpkg", rings())
    assert_clean_error(run(runner, "build", CONE, "-o", strict, "--resolution", 10, "--spot-heights", lines),
                       "no point features", outputs=[strict])


def test_build_snaps_small_gaps(runner, tmp_path):
    """A ring with a gap (its closing segment, 23 m, missing) is joined when the
    gap is within --snap-tolerance, and reported; without snapping its two
    ends dangle, which the build reports."""
    _, _, g, f = pyogrio.raw.read(CONE, columns=["ELEV"])
    geoms = list(shapely.from_wkb(g))
    k = int(np.flatnonzero(f[0] == 175.0)[0])
    c = np.asarray(geoms[k].coords)[:-1]  # drop the closing vertex: the ring is open
    gap = float(np.hypot(*(c[-1] - c[0])))
    assert 20 < gap < 30
    geoms[k] = shapely.LineString(c)
    p = write_lines(tmp_path / "gap.gpkg", geoms, {"ELEV": f[0]})
    res = run(runner, "build", p, "-o", tmp_path / "a.tif", "--resolution", 10, "--snap-tolerance", 30)
    assert res.exit_code == 0, res.output
    # the summary counts the repairs by class (issue 31), each repair is one located warning
    assert "repaired: gap: 1" in res.output
    assert "snapped a gap of 21.7607 between the ends of feature 15 (level 175) at (" in res.output
    assert "dangle" not in res.output
    res = run(runner, "build", p, "-o", tmp_path / "b.tif", "--resolution", 10)  # default: one cell, 10 m
    assert res.exit_code == 0, res.output
    assert "2 dangle problems" in res.output and "snapped" not in res.output
    # the ring snapped shut is the original ring: the DTM is the original's
    assert run(runner, "build", CONE, "-o", tmp_path / "ref.tif", "--resolution", 10).exit_code == 0
    with rasterio.open(tmp_path / "a.tif") as a, rasterio.open(tmp_path / "ref.tif") as b:
        np.testing.assert_array_equal(a.read(1), b.read(1))
    chk = run(runner, "check", p, "--snap-tolerance", 30)
    assert chk.exit_code == 1 and "gap: a gap of" in chk.output


# --------------------------------------------------------------------------- large grids: tiles, COG, memory

def test_build_tile_by_tile_is_byte_identical_across_jobs(runner, tmp_path):
    """A grid of several tiles (--tile-size 32 on the 100 x 100 cone) is written window by window;
    the file does not depend on the number of processes, and equals the whole grid (to 1e-4 m: the
    contour fit is cut at the halo)."""
    outs = []
    for jobs in (1, 2):
        out = tmp_path / f"j{jobs}.tif"
        res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--tile-size", 32, "-j", jobs)
        assert res.exit_code == 0, res.output
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    whole = tmp_path / "whole.tif"
    assert run(runner, "build", CONE, "-o", whole, "--resolution", 10).exit_code == 0
    with rasterio.open(tmp_path / "j1.tif") as a, rasterio.open(whole) as b:
        assert a.profile["tiled"] and np.abs(a.read(1) - b.read(1)).max() < 1e-4


def test_build_cog(runner, tmp_path):
    out = tmp_path / "dtm.tif"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 1, "--tile-size", 512, "--cog")
    assert res.exit_code == 0, res.output
    with rasterio.open(out) as ds:
        assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        assert ds.overviews(1) == [2] and ds.block_shapes[0] == (512, 512) and ds.shape == (1000, 1000)
        assert ds.read(1, out_shape=(500, 500)).min() > 140  # the overview: averages, no nodata
    assert [p.name for p in tmp_path.iterdir()] == ["dtm.tif"]


def test_build_memory_limit(runner, tmp_path):
    out = tmp_path / "dtm.tif"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--tile-size", 32, "--memory-limit", "1MB")
    assert res.exit_code == 0 and "below the TIN" in res.output  # one tile at a time, with a warning
    ref = tmp_path / "ref.tif"
    assert run(runner, "build", CONE, "-o", ref, "--resolution", 10, "--tile-size", 32).exit_code == 0
    assert out.read_bytes() == ref.read_bytes()
    for bad in ("lots", "-1GB", "4 XB"):
        assert_clean_error(run(runner, "build", CONE, "-o", tmp_path / "x.tif", "--resolution", 10,
                               "--memory-limit", bad), "--memory-limit", outputs=[tmp_path / "x.tif"])
    assert_clean_error(run(runner, "build", CONE, "-o", tmp_path / "x.tif", "--resolution", 10, "--tile-size", 4),
                       "--tile-size", outputs=[tmp_path / "x.tif"])


@pytest.mark.parametrize("ext,driver", [(".shp", "ESRI Shapefile"), (".geojson", "GeoJSON"), (".gpkg", "GPKG")])
def test_axis_and_check_points_are_written_in_the_format_their_extension_names(runner, tmp_path, ext, driver):
    out, axis = tmp_path / "dtm.tif", tmp_path / f"axis{ext}"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--axis", axis)
    assert res.exit_code == 0, res.output
    info = pyogrio.read_info(axis)
    assert info["driver"] == driver and info["features"] > 0 and info["geometry_type"] in ("LineString Z",
                                                                                           "3D LineString")
    assert "kind" in list(info["fields"])
    a, b = shapely.LineString([(0, 0), (100, 100)]), shapely.LineString([(0, 100), (100, 0)])
    bad = write_lines(tmp_path / "bad.gpkg", [a, b], {"ELEV": np.array([100.0, 110.0])})
    pts = tmp_path / f"problems{ext}"
    assert runner.invoke(cli, ["check", str(bad), "-o", str(pts)]).exit_code == 1
    info = pyogrio.read_info(pts)
    assert info["driver"] == driver and info["features"] == 1 and info["geometry_type"] == "Point"


def test_an_unknown_vector_extension_is_refused_before_any_work(runner, tmp_path):
    out = tmp_path / "dtm.tif"
    for opt, name in (("--axis", "axis.xyz"), ("--offsets", "off.json")):
        res = run(runner, "build", CONE, "-o", out, "--resolution", 10, opt, tmp_path / name)
        assert res.exit_code == 2 and "cannot tell the vector format" in res.output and name in res.output
        assert not out.exists() and not list(tmp_path.iterdir())
    res = runner.invoke(cli, ["check", str(CONE), "-o", str(tmp_path / "p.xyz")])
    assert res.exit_code == 2 and "cannot tell the vector format" in res.output


def test_sigterm_stops_the_build_and_leaves_no_file(tmp_path):
    """kill / timeout / a job scheduler: SIGTERM while gridding exits with 143 and removes the
    temporary output, as an interrupt does."""
    import signal
    import subprocess
    import sys

    out = tmp_path / "dtm.tif"
    # 500 x 500 cells in 16-cell tiles: the first tile's line comes long before the last
    p = subprocess.Popen([sys.executable, "-m", "contourdtm", "build", str(CONE), "-o", str(out), "--resolution", "2",
                          "--tile-size", "16"], stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, CONTOURDTM_PROGRESS="lines"))
    try:
        for line in p.stderr:
            if line.startswith("progress: gridding"):
                p.send_signal(signal.SIGTERM)
                break
        rest = p.stderr.read()
        assert p.wait(timeout=120) == 143, rest
    finally:
        p.kill()
    assert "Traceback" not in rest
    assert not out.exists() and sorted(x.name for x in tmp_path.iterdir()) == []


def test_out_of_memory_is_a_clean_error_naming_the_stage(runner, tmp_path, monkeypatch):
    """Out of memory: one line, exit 2, no output file (also when it comes after the first tile);
    the contour fit names itself and its unknowns, another stage gives numpy's words."""
    import scipy.sparse.linalg
    from contourdtm.raster import fit, window

    fit_changes, calls = window.fit_changes, []

    def no_memory(*a, **k):
        raise MemoryError()

    def second_fails(*a, **k):  # the first tile's fit passes, the second one's solver runs out (dual or primal)
        calls.append(1)
        if len(calls) > 1:
            monkeypatch.setattr(scipy.sparse.linalg, "splu", no_memory)
            monkeypatch.setattr(fit, "_pcg", no_memory)
        return fit_changes(*a, **k)
    monkeypatch.setattr(window, "fit_changes", second_fails)
    out = tmp_path / "dtm.tif"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--tile-size", 16)
    assert len(calls) == 2
    assert_clean_error(res, "out of memory in the contour fit (", "unknowns)", "--tile-size", "--no-contour-fit",
                       outputs=[out])
    assert not list(tmp_path.iterdir())

    def drainage_fails(*a, **k):
        raise MemoryError("Unable to allocate 1.00 GiB for an array with shape (134217728,) and data type float64")
    monkeypatch.setattr(window, "enforce_drainage", drainage_fails)
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--no-contour-fit")
    assert_clean_error(res, "out of memory (Unable to allocate 1.00 GiB", outputs=[out])


def test_build_repairs_a_self_crossing_line_and_strict_refuses_it(runner, tmp_path):
    """Issue 31: a figure-eight at a saddle is split into two rings by default, with one located
    warning and the count in the summary; --strict refuses it, exit 2, located, and writes nothing."""
    f8 = shapely.linestrings([(500030, 5200050), (500040, 5200060), (500050, 5200050), (500060, 5200040),
                              (500070, 5200050), (500060, 5200060), (500050, 5200050), (500040, 5200040),
                              (500030, 5200050)])
    outer = shapely.Point(500050, 5200050).buffer(40).exterior
    p = write_lines(tmp_path / "f8.gpkg", [outer, f8], {"ELEV": np.array([10.0, 20.0])})
    res = run(runner, "build", p, "-o", tmp_path / "a.tif", "--resolution", 2)
    assert res.exit_code == 0, res.output
    assert "repaired self: the contour of level 20 touched or crossed itself" in res.output
    assert "at (500050.000, 5200050.000)" in res.output and "repaired: self: 1" in res.output
    out = tmp_path / "b.tif"
    res = run(runner, "build", p, "-o", out, "--resolution", 2, "--strict")
    assert_clean_error(res, "self", "[refused: self]", "at (500050.000, 5200050.000)", outputs=[out])


# --------------------------------------------------------------------------- check --fix (issue 31, point 2)

def defects(path):
    """A figure-eight at a saddle (level 20, inside a 10 ring) and, beside them, a 40 ring with one
    vertex pushed out across the 30 ring around it; the level in a field named HEIGHT."""
    f8 = shapely.linestrings([(500030, 5200050), (500040, 5200060), (500050, 5200050), (500060, 5200040),
                              (500070, 5200050), (500060, 5200060), (500050, 5200050), (500040, 5200040),
                              (500030, 5200050)])
    outer = shapely.Point(500050, 5200050).buffer(40).exterior
    r30 = shapely.Point(500200, 5200050).buffer(40, quad_segs=16).exterior
    c = np.asarray(shapely.Point(500200, 5200050).buffer(25, quad_segs=16).exterior.coords)
    c[0] = c[-1] = (500245, 5200050)  # 5 beyond the 30 ring
    return write_lines(path, [outer, f8, r30, shapely.LineString(c)], {"HEIGHT": np.array([10.0, 20.0, 30.0, 40.0])})


def test_check_fix_writes_the_repaired_contours_and_their_log_in_one_geopackage(runner, tmp_path):
    from contourdtm import io
    from contourdtm.checks import FATAL, check_contours
    from contourdtm.grid import spec_from_bounds
    from contourdtm.pipeline import prepare_contours, repair_tolerances

    p, out = defects(tmp_path / "m.gpkg"), tmp_path / "fixed.gpkg"
    res = run(runner, "check", p, "--fix", out, "--resolution", 2)
    assert res.exit_code == 0, res.output
    assert "cell 2 (--resolution): snap tolerance 2, repair tolerance 2" in res.output
    assert "repaired: self: 1" in res.output and re.search(r"repaired: cross: \d+", res.output)
    assert [list(x) for x in pyogrio.list_layers(out)] == [["fixed", "LineString"], ["repairs", "Point"]]
    assert sorted(q.name for q in tmp_path.iterdir()) == ["fixed.gpkg", "m.gpkg"]  # one file, no temporary left
    # the lines: the input's level field and the feature ids kept; nothing fatal is left
    info = pyogrio.read_info(out, layer="fixed")
    assert list(info["fields"]) == ["HEIGHT", "source_fid"] and info["crs"] == "EPSG:32633"
    _, _, g, (lv, src) = pyogrio.raw.read(out, layer="fixed", columns=["HEIGHT", "source_fid"])
    fixed = io.read_contours(out, layer="fixed")
    assert not [q for q in check_contours(fixed) if q.kind in FATAL]
    assert set(src) == {1, 2, 3, 4} and sorted(set(lv)) == [10, 20, 30, 40]
    assert (src[lv == 20] == 2).all() and (lv == 20).sum() >= 2  # the figure-eight: two rings of feature 2
    # exactly build's repairs (the same tolerances from the cell), one point each, where it was made
    cs = io.read_contours(p)
    want = prepare_contours(cs, spec_from_bounds(cs.bounds(), 2, cs.crs).bounds, **repair_tolerances(2.0)).log
    _, _, pts, f = pyogrio.raw.read(out, layer="repairs",
                                    columns=["kind", "feature", "other_feature", "level", "change", "message"])
    xy = shapely.get_coordinates(shapely.from_wkb(pts))
    assert len(xy) == len(want) and list(f[0]) == [r.kind for r in want]
    np.testing.assert_allclose(xy, [(r.x, r.y) for r in want])
    assert list(f[2]) == [-1 if r.other is None else r.other for r in want] and list(f[5]) == [r.message for r in want]
    k = list(f[0]).index("self")
    assert tuple(xy[k]) == (500050, 5200050) and f[1][k] == 2 and f[2][k] == -1 and f[3][k] == 20
    k = list(f[0]).index("cross")
    assert {f[1][k], f[2][k]} == {3, 4} and 4.9 < f[4][k] < 5.1  # the vertex 5 beyond the 30 ring, moved back
    assert np.hypot(xy[k, 0] - 500240, xy[k, 1] - 5200050) < 2  # where it crossed the 30 ring


@pytest.mark.parametrize("ext,driver", [(".shp", "ESRI Shapefile"), (".geojson", "GeoJSON")])
def test_check_fix_writes_the_log_beside_a_single_layer_format(runner, tmp_path, ext, driver):
    p, out = defects(tmp_path / "m.gpkg"), tmp_path / f"fixed{ext}"
    side = tmp_path / f"fixed_repairs{ext}"
    res = run(runner, "check", p, "--fix", out)
    assert res.exit_code == 0, res.output
    # no grid given: the cell is a thousandth of the map's diagonal, and said
    x0, y0, x1, y1 = contourdtm.io.read_contours(p).bounds()
    assert f"cell {np.hypot(x1 - x0, y1 - y0) / 1000:g} (a thousandth of the map's diagonal" in res.output
    assert f"repairs to {side}" in res.output
    lines, log = pyogrio.read_info(out), pyogrio.read_info(side)
    assert lines["driver"] == driver == log["driver"] and lines["geometry_type"] == "LineString"
    assert "HEIGHT" in list(lines["fields"]) and "source_fid" in list(lines["fields"])
    assert log["geometry_type"] == "Point" and log["features"] >= 2
    assert {"kind", "feature", "level", "change", "message"} <= set(log["fields"])
    assert not [n for n in os.listdir(tmp_path) if ".part" in n]


def test_check_fix_strict_refuses_and_writes_nothing(runner, tmp_path):
    p = defects(tmp_path / "m.gpkg")
    for out in (tmp_path / "fixed.gpkg", tmp_path / "fixed.shp"):
        res = run(runner, "check", p, "--fix", out, "--strict")
        assert_clean_error(res, "self", "[refused: self]", "at (500050.000, 5200050.000)",
                           outputs=[out, tmp_path / "fixed_repairs.shp", tmp_path / "fixed.dbf"])
    res = run(runner, "check", p, "--fix", tmp_path / "fixed.gpkg", "--refuse", "cross")
    assert_clean_error(res, "[refused: cross]", "feature 4", outputs=[tmp_path / "fixed.gpkg"])
    assert sorted(q.name for q in tmp_path.iterdir()) == ["m.gpkg"]
    # an unknown extension, and --fix with -o: refused before any work
    res = run(runner, "check", p, "--fix", tmp_path / "fixed.xyz")
    assert res.exit_code == 2 and "cannot tell the vector format" in res.output
    res = run(runner, "check", p, "--fix", tmp_path / "a.gpkg", "-o", tmp_path / "b.gpkg")
    assert res.exit_code == 2 and "not both" in res.output
    assert sorted(q.name for q in tmp_path.iterdir()) == ["m.gpkg"]


def test_check_lists_what_build_would_repair_and_refuse(runner, tmp_path, monkeypatch):
    p = defects(tmp_path / "m.gpkg")
    res = run(runner, "check", p, "--resolution", 2)
    assert res.exit_code == 1
    lines = res.output.splitlines()
    # today's problems, as they were, and one line per repair build would make
    assert any(ln.startswith("self: the contour crosses itself, feature 2") for ln in lines)
    assert any(ln.startswith("cross: contours of levels 30 and 40 cross or touch, feature 3 and 4") for ln in lines)
    rep = [ln for ln in lines if ln.startswith("repairable ")]
    assert ("repairable self: the contour of level 20 touched or crossed itself: split there into simple lines or "
            "rings, feature 2, at (500050.000, 5200050.000)") in rep
    # of the two rings, the one with less line on the wrong side of the other is moved: the 30 ring, round
    # the 40 ring's spike
    assert any(ln.startswith("repairable cross: contours of levels 30 and 40 crossed over 1.23 of line: that "
                             "stretch moved") for ln in rep)
    summary = [ln for ln in lines if ln.startswith("build would ")]
    assert len(summary) == 1 and summary[0].startswith(f"build would repair {len(rep)} (self 1, ")
    assert lines[-1] == "2 problems in 4 lines"
    # --fix writes the repairs check lists: as many points
    out = tmp_path / "fixed.gpkg"
    assert run(runner, "check", p, "--resolution", 2, "--fix", out).exit_code == 0
    assert pyogrio.read_info(out, layer="repairs")["features"] == len(rep)
    # what --strict / --refuse would refuse, each repair named
    res = run(runner, "check", p, "--resolution", 2, "--refuse", "cross")
    assert res.exit_code == 1
    assert [ln for ln in res.output.splitlines() if ln.startswith("refused ")] == [
        "refused " + ln[len("repairable "):] for ln in rep if ln.startswith("repairable cross:")]
    n_cross = sum(ln.startswith("repairable cross:") for ln in rep)
    assert n_cross >= 1
    assert f"build would repair {len(rep) - n_cross} (self 1, " in res.output
    assert f"refuse {n_cross} (cross {n_cross})" in res.output
    # a contradiction no repair mends (which ones are is the repairs' business: one is made up here):
    # refused, as build says it, and found (exit 1), not unusable
    import contourdtm.pipeline
    from contourdtm.errors import InputError

    def contradiction(*a, **k):
        raise InputError("cross: contours of levels 30 and 40 contradict each other", fid=4, xy=(500240, 5200050))
    with monkeypatch.context() as m:
        m.setattr(contourdtm.pipeline, "prepare_contours", contradiction)
        res = run(runner, "check", p)
    assert res.exit_code == 1 and "build would refuse the map" in res.output
    assert ("refused: cross: contours of levels 30 and 40 contradict each other, feature 4, at (500240.000, "
            "5200050.000)") in res.output.splitlines()
    assert "repairable " not in res.output and res.output.splitlines()[-1] == "2 problems in 4 lines"
    # repairs and no problem (pieces of a ring, joined): found, exit 1; a clean map: 0
    ring = np.asarray(shapely.Point(500050, 5200050).buffer(40).exterior.coords)
    half = write_lines(tmp_path / "half.gpkg", [shapely.LineString(ring[:20]), shapely.LineString(ring[19:])],
                       {"ELEV": np.array([10.0, 10.0])})
    res = run(runner, "check", half)
    assert res.exit_code == 1 and "build would repair 2 (join 2)" in res.output  # where they meet, both ends
    assert len([ln for ln in res.output.splitlines() if ln.startswith("repairable join: ")]) == 2
    assert res.output.splitlines()[-1] == "0 problems in 1 lines"
    res = run(runner, "check", CONE)
    assert res.exit_code == 0 and res.output.splitlines()[-1].startswith("clean: ")
    assert "repairable " not in res.output and "build would" not in res.output


def test_check_fix_overwrite(runner, tmp_path):
    p = defects(tmp_path / "m.gpkg")
    out, side = tmp_path / "fixed.shp", tmp_path / "fixed_repairs.shp"
    assert run(runner, "check", p, "--fix", out).exit_code == 0
    dbf = tmp_path / "fixed_repairs.dbf"
    before = out.read_bytes(), dbf.read_bytes()
    res = run(runner, "check", p, "--fix", out, "--resolution", 2)
    assert_clean_error(res, "fixed.shp: exists", "--overwrite")
    assert (out.read_bytes(), dbf.read_bytes()) == before
    out.unlink()  # the log alone left: refused too, not overwritten
    res = run(runner, "check", p, "--fix", out, "--resolution", 2)
    assert_clean_error(res, "fixed_repairs.shp: exists", outputs=[out])
    assert dbf.read_bytes() == before[1]
    res = run(runner, "check", p, "--fix", out, "--resolution", 2, "--overwrite")
    assert res.exit_code == 0, res.output
    assert out.exists() and dbf.read_bytes() != before[1]  # the log of the other tolerances
    gp = tmp_path / "fixed.gpkg"
    assert run(runner, "check", p, "--fix", gp).exit_code == 0
    assert_clean_error(run(runner, "check", p, "--fix", gp), "exists")
    res = run(runner, "check", p, "--fix", gp, "--overwrite", "--resolution", 2)
    assert res.exit_code == 0 and [str(n) for n, _ in pyogrio.list_layers(gp)] == ["fixed", "repairs"]
