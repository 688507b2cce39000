"""io.write_tin: the TIN in the format its extension names (GeoPackage, LandXML 1.2, PLY, OBJ), read back
by other software (lxml against the official LandXML 1.2 schema, meshio for PLY and OBJ, pyogrio for the
GeoPackage), and `contourdtm build --tin` with each."""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import meshio
import numpy as np
import pyogrio
import pytest
import shapely
from click.testing import CliRunner
from lxml import etree
from pyproj import CRS

import contourdtm
from contourdtm import io
from contourdtm.cli.main import cli
from contourdtm.errors import InputError
from contourdtm.smooth import split_four

DATA = Path(__file__).parent / "data"
CONE = DATA / "cone.gpkg"
NS = {"lx": "http://www.landxml.org/schema/LandXML-1.2"}
X0, Y0 = 500000.0, 5200000.0  # UTM-sized map coordinates: float32 could not hold them


@pytest.fixture(scope="module")
def schema():
    return etree.XMLSchema(etree.parse(str(DATA / "LandXML-1.2.xsd")))


@pytest.fixture(scope="module")
def smooth_tin():
    """Two nested square contours (100, 110) in EPSG:32633, in a 1 km frame: the smooth TIN, its
    triangles with their breaks (TIN.breaks)."""
    def square(h):
        c = [(X0 + 500 - h, Y0 + 500 - h), (X0 + 500 + h, Y0 + 500 - h), (X0 + 500 + h, Y0 + 500 + h),
             (X0 + 500 - h, Y0 + 500 + h)]
        return shapely.LineString(c + c[:1])
    cs = contourdtm.from_lines([square(400.0), square(250.0)], [100.0, 110.0], crs=CRS.from_epsg(32633))
    return contourdtm.build_tin(cs, frame=(X0, Y0, X0 + 1000.0, Y0 + 1000.0), spacing=50.0)


@pytest.fixture(scope="module")
def tin(smooth_tin):
    """The same, its four triangles for each one made: what the files hold."""
    return split_four(smooth_tin)


def test_breaks_are_written_as_four_triangles(smooth_tin, tin, tmp_path):
    assert smooth_tin.breaks is not None and tin.breaks is None
    assert len(tin.triangles) == 4 * len(smooth_tin.triangles) == smooth_tin.stats["n_triangles"]
    for ext in (".gpkg", ".ply"):
        a, b = tmp_path / f"a{ext}", tmp_path / f"b{ext}"
        io.write_tin(a, smooth_tin)
        io.write_tin(b, tin)
        if ext == ".ply":
            assert a.read_bytes() == b.read_bytes()
        else:
            np.testing.assert_array_equal(io.read_tin(a)[0], io.read_tin(b)[0])


def corners(tin):
    """(m, 3, 3) map x, y, z of the corners of the triangles in the frame: what every format must hold."""
    tri = tin.triangles_in_frame()
    return np.concatenate([tin.xy[tri] + tin.origin, tin.z[tri][:, :, None]], axis=2)


def assert_mesh(points, faces, tin):
    """Shared vertices, each used, and the triangles' corners exactly those of the TIN."""
    faces = np.asarray(faces)
    assert faces.shape == (len(tin.triangles_in_frame()), 3)
    assert len(points) == len(np.unique(tin.triangles_in_frame()))  # one point per TIN vertex used
    assert len(np.unique(faces)) == len(points)
    np.testing.assert_array_equal(np.asarray(points, dtype=np.float64)[faces], corners(tin))


# ------------------------------------------------------------------ the writers


def test_gpkg_is_polygonz_and_reads_back(tin, tmp_path):
    p = tmp_path / "tin.gpkg"
    io.write_tin(p, tin)
    info = pyogrio.read_info(p)
    assert info["geometry_type"] == "Polygon Z" and info["crs"] == "EPSG:32633"
    tri, crs = io.read_tin(p)
    np.testing.assert_array_equal(tri, corners(tin))
    assert CRS.from_user_input(crs).to_epsg() == 32633


def read_landxml(path):
    doc = etree.parse(str(path))
    pts = doc.findall(".//lx:Surface/lx:Definition/lx:Pnts/lx:P", NS)
    ids = np.array([int(p.get("id")) for p in pts])
    ney = np.array([[float(v) for v in p.text.split()] for p in pts])
    faces = np.array([[int(v) for v in f.text.split()] for f in doc.findall(".//lx:Faces/lx:F", NS)])
    return doc, ids, ney, faces


def test_landxml_is_valid_and_holds_the_tin(tin, tmp_path, schema):
    p = tmp_path / "surface.xml"
    io.write_tin(p, tin)
    doc, ids, ney, faces = read_landxml(p)
    assert schema.validate(doc), schema.error_log
    root = doc.getroot()
    assert root.get("version") == "1.2"
    assert doc.find("lx:Surfaces/lx:Surface", NS).get("name") == "surface"
    assert doc.find(".//lx:Definition", NS).get("surfType") == "TIN"
    assert doc.find("lx:Units/lx:Metric", NS).get("linearUnit") == "meter"
    cs = doc.find("lx:CoordinateSystem", NS)
    assert cs.get("epsgCode") == "32633"
    assert CRS.from_wkt(cs.get("ogcWktCode")).to_epsg() == 32633
    assert doc.find("lx:Application", NS).get("name") == "contourdtm"
    np.testing.assert_array_equal(ids, np.arange(1, len(ids) + 1))  # ids from 1, faces refer to them
    assert faces.min() == 1 and faces.max() == len(ids)
    # P is "northing easting elevation": y x z
    assert_mesh(ney[:, [1, 0, 2]], faces - 1, tin)
    assert (ney[:, 0] > 5e6).all() and (ney[:, 1] < 1e6).all()


def test_landxml_units_follow_the_crs(tin, tmp_path, schema):
    ft = dataclasses.replace(tin, crs=CRS.from_epsg(2227))  # California zone 3, US survey feet
    p = tmp_path / "ft.landxml"
    io.write_tin(p, ft)
    doc = etree.parse(str(p))
    assert schema.validate(doc), schema.error_log
    imp = doc.find("lx:Units/lx:Imperial", NS)
    assert imp.get("linearUnit") == "USSurveyFoot" and imp.get("elevationUnit") == "feet"
    assert doc.find("lx:CoordinateSystem", NS).get("epsgCode") == "2227"
    # no CRS: metres are assumed (as read_contours assumes them), and no CoordinateSystem
    p2 = tmp_path / "nocrs.xml"
    io.write_tin(p2, dataclasses.replace(tin, crs=None))
    doc = etree.parse(str(p2))
    assert schema.validate(doc), schema.error_log
    assert doc.find("lx:CoordinateSystem", NS) is None
    assert doc.find("lx:Units/lx:Metric", NS) is not None


def test_ply_is_binary_float64_and_round_trips(tin, tmp_path):
    p = tmp_path / "tin.ply"
    io.write_tin(p, tin)
    head = p.read_bytes().split(b"end_header\n")[0].decode().splitlines()
    assert head[1] == "format binary_little_endian 1.0"
    assert "comment crs EPSG:32633" in head
    assert [ln for ln in head if ln.startswith("property")] == [
        "property double x", "property double y", "property double z", "property list uchar int vertex_indices"]
    m = meshio.read(p)
    assert m.points.dtype == np.float64
    assert_mesh(m.points, m.cells_dict["triangle"], tin)


def test_obj_round_trips(tin, tmp_path):
    p = tmp_path / "tin.obj"
    io.write_tin(p, tin)
    text = p.read_text()
    assert "# crs EPSG:32633" in text.splitlines()[:3]
    f = [ln.split()[1:] for ln in text.splitlines() if ln.startswith("f ")]
    assert min(int(v) for row in f for v in row) == 1  # OBJ indices start at 1
    m = meshio.read(p)
    assert_mesh(m.points, m.cells_dict["triangle"], tin)


def test_extension_is_case_insensitive(tin, tmp_path):
    p = tmp_path / "TIN.PLY"
    io.write_tin(p, tin)
    m = meshio.read(p, file_format="ply")
    assert_mesh(m.points, m.cells_dict["triangle"], tin)


@pytest.mark.parametrize("name", ["tin.stl", "tin", "tin.xml.gz"])
def test_unknown_extension_is_refused(tin, tmp_path, name):
    p = tmp_path / name
    with pytest.raises(InputError) as e:
        io.write_tin(p, tin)
    msg = str(e.value)
    assert str(p) in msg and ".gpkg" in msg and ".xml" in msg and ".ply" in msg and ".obj" in msg
    assert "\n" not in msg
    assert os.listdir(tmp_path) == []


def test_no_partial_file_and_no_overwrite(tin, tmp_path, monkeypatch):
    p = tmp_path / "tin.xml"
    io.write_tin(p, tin)
    with pytest.raises(InputError, match="exists"):
        io.write_tin(p, tin)
    io.write_tin(p, tin, overwrite=True)

    def fail(f, *a):
        f.write("<LandXML>")
        raise RuntimeError("disk full")
    monkeypatch.setattr(io, "_write_landxml", fail)
    q = tmp_path / "broken.xml"
    with pytest.raises(RuntimeError):
        io.write_tin(q, tin)
    assert sorted(os.listdir(tmp_path)) == ["tin.xml"]  # neither the target nor a temporary file


# ------------------------------------------------------------------ the CLI


@pytest.fixture
def runner():
    return CliRunner()


def run(runner, *args):
    return runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("ext", [".gpkg", ".xml", ".ply", ".obj"])
def test_build_writes_the_tin_format_of_its_extension(runner, tmp_path, schema, ext):
    out, t = tmp_path / "dtm.tif", tmp_path / f"tin{ext}"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--surface", "linear", "--tin", t)
    assert res.exit_code == 0, res.output
    if ext == ".gpkg":
        tri, _ = io.read_tin(t)
        pts = tri.reshape(-1, 3)
    elif ext == ".xml":
        doc, _, ney, _ = read_landxml(t)
        assert schema.validate(doc), schema.error_log
        pts = ney[:, [1, 0, 2]]
    else:
        m = meshio.read(t)
        pts = m.points
        assert len(m.cells_dict["triangle"]) > 1000
    # cone.gpkg: levels 150..195 every 5, in EPSG:32633; every level is in the TIN, the top below the next one
    assert np.isfinite(pts).all()
    assert set(np.arange(150.0, 200.0, 5.0)) <= set(pts[:, 2]) and pts[:, 2].max() < 200
    assert (pts[:, 0] > 1e5).all() and (pts[:, 1] > 1e6).all()  # x easting, y northing, in map coordinates


def test_build_refuses_an_unknown_tin_extension_before_building(runner, tmp_path):
    out, t = tmp_path / "dtm.tif", tmp_path / "tin.stl"
    res = run(runner, "build", CONE, "-o", out, "--resolution", 10, "--tin", t)
    assert res.exit_code == 2, res.output
    err = [ln for ln in res.output.splitlines() if ln.startswith("Error:")]
    assert len(err) == 1 and str(t) in err[0] and ".gpkg" in err[0] and ".xml" in err[0], res.output
    assert os.listdir(tmp_path) == []  # not even the DTM: the check comes first


def test_gpkg_tin_written_in_appended_chunks_is_the_same(tin, tmp_path, monkeypatch):
    """The GeoPackage writer appends the triangles a chunk at a time (a large TIN's polygons are never
    held whole): the same features as one chunk."""
    whole = tmp_path / "whole.gpkg"
    io.write_tin(whole, tin)
    monkeypatch.setattr(io, "_GPKG_CHUNK", 97)
    parts = tmp_path / "parts.gpkg"
    io.write_tin(parts, tin)
    assert len(tin.triangles_in_frame()) > 5 * 97
    a, crs_a = io.read_tin(whole)
    b, crs_b = io.read_tin(parts)
    np.testing.assert_array_equal(a, b)
    assert crs_a == crs_b and pyogrio.read_info(parts)["features"] == len(tin.triangles_in_frame())
