"""Reading contours and grids, writing DTMs, TINs and axes (the edges of the
pipeline; nothing else in the package touches files).

Every writer writes to a temporary file next to the target and renames it
into place only when it is complete, so a failed run never leaves a partial
or corrupt output behind.
"""
from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely

from .contours import ContourSet, from_lines
from .spots import SpotHeights, from_points
from .errors import InputError
from .fields import ELEVATION_NAMES
from .fields import check_crs as _check_crs
from .fields import first_xy as _first_xy
from .fields import is_number as _is_number
from .fields import pick_field as _pick_field
from .gridspec import NODATA, Grid, GridSpec

if TYPE_CHECKING:
    from .tin import TIN

#: A file name.
PathLike = str | os.PathLike

__all__ = ["read_contours", "read_spot_heights", "read_grid_spec", "write_geotiff", "write_geotiff_tiles", "write_tin",
           "tin_format", "TIN_FORMATS", "read_tin", "write_axis", "write_points", "vector_format", "write_vector",
           "write_offsets", "atomic_output", "check_output", "ELEVATION_NAMES", "contour_field", "write_repaired",
           "repairs_path", "MULTI_LAYER", "REPAIRS_LAYER"]

log = logging.getLogger(__name__)

def _open_layer(path, layer, want):
    """Pick the layer: the one given, or the only layer whose geometry is `want`."""
    import pyogrio
    from pyogrio.errors import DataSourceError

    p = os.fspath(path)
    if not os.path.exists(p) and "://" not in p and not p.startswith("/vsi"):
        raise InputError(f"{p}: no such file")
    try:
        layers = pyogrio.list_layers(p)
    except DataSourceError as e:
        raise InputError(f"{p}: not a vector file GDAL can read ({str(e).splitlines()[0]})") from None
    if len(layers) == 0:
        raise InputError(f"{p}: the file has no layers")
    names = [str(n) for n in layers[:, 0]]
    if layer is not None:
        if str(layer) not in names:
            raise InputError(f"{p}: no layer {layer!r} (layers: {', '.join(names)})")
        return p, str(layer)
    if len(names) == 1:
        return p, names[0]
    fits = [n for n, t in layers if want(str(t))]
    if len(fits) == 1:
        return p, str(fits[0])
    raise InputError(f"{p}: several layers ({', '.join(names)}); choose one with --layer")


def _read_layer(path, field, layer, want, what, type_ids, option):
    """Read one layer: (geometries, values or None, fids, crs, path, layer,
    field). ``what`` names the features in messages ("line", "point"),
    ``type_ids`` are the shapely geometry types accepted, ``option`` the CLI
    option that chooses the field."""
    import pyogrio
    import pyogrio.raw

    p, lyr = _open_layer(path, layer, want)
    info = pyogrio.read_info(p, layer=lyr)
    if info["features"] == 0:
        raise InputError(f"{p}: layer {lyr!r} has no features")
    fname = _pick_field(info, field, p, lyr, option)
    meta, fids, geoms, data = pyogrio.raw.read(p, layer=lyr, columns=[fname] if fname else [], return_fids=True)
    crs = _check_crs(meta.get("crs"), p, geoms)
    with np.errstate(invalid="ignore"):  # NaN coordinates: refused, with where, by from_lines / from_points
        g = shapely.from_wkb(geoms)
    if fids is None:
        fids = np.arange(len(g))
    ok = np.isin(shapely.get_type_id(g), type_ids)
    if not ok.any():
        raise InputError(f"{p}: layer {lyr!r} has no {what} features")
    ok |= shapely.is_missing(g)  # a feature without geometry: skipped (contours) or refused (spot heights) there
    if (~ok).any():
        i = int(np.flatnonzero(~ok)[0])
        raise InputError(f"{p}: not a {what} ({g[i].geom_type if g[i] is not None else 'no geometry'})",
                         fid=int(fids[i]), xy=_first_xy(g[i]))
    values = None
    if fname is not None:
        col = data[0]
        if col.dtype.kind not in "iuf":
            try:
                col = col.astype(np.float64)
            except (TypeError, ValueError):
                bad = next(i for i, v in enumerate(col) if not _is_number(v))
                raise InputError(f"elevation field {fname!r} is not numeric ({col[bad]!r})",
                                 fid=int(fids[bad]), xy=_first_xy(g[bad])) from None
        values = np.asarray(col, dtype=np.float64)
    elif not shapely.has_z(g[~shapely.is_missing(g) & ~shapely.is_empty(g)]).all():  # empty ones are skipped
        raise InputError(f"{p}: no elevation: no field named like an elevation "
                         f"({', '.join(str(f) for f in info['fields']) or 'no fields'}) and the {what}s are 2D; "
                         f"give {option}")
    return g, values, fids, crs, p, lyr, fname


def read_contours(path: PathLike, field: str | None = None, layer: str | None = None) -> ContourSet:
    """Read contour lines from any vector file GDAL/OGR reads.

    Parameters
    ----------
    path : str or Path
        GeoPackage, Shapefile, GeoJSON, GML, DXF, FlatGeobuf, ...
    field : str, optional
        Elevation attribute. When omitted, the one numeric field named like an
        elevation (:data:`ELEVATION_NAMES`) is used, or else the Z of 3D lines.
    layer : str, optional
        Layer name, for files with several layers (default: the only line layer).

    Returns
    -------
    ContourSet
        With the file's CRS.

    Raises
    ------
    InputError
        Missing, unreadable or empty file; no line features; no elevation field,
        an ambiguous one, or a non-numeric one; a missing or NaN elevation; a
        geographic CRS.
    """
    g, levels, fids, crs, p, lyr, fname = _read_layer(path, field, layer, lambda t: "line" in t.lower(), "line",
                                                      [1, 2, 5], "--field")
    cs = from_lines(g, levels, fids=fids, crs=crs)
    log.info("read %d contour lines (%d vertices) from %s layer %s, elevation %s", cs.n_lines, cs.n_vertices, p, lyr,
             fname or "from Z")
    return cs


def contour_field(path: PathLike, field: str | None = None, layer: str | None = None) -> str | None:
    """The field :func:`read_contours` takes the levels from, given the same
    arguments: ``field`` as the file spells it, the one detected, or None
    (the Z of 3D lines).

    Raises
    ------
    InputError
        As :func:`read_contours` does for the layer and the field.
    """
    import pyogrio

    p, lyr = _open_layer(path, layer, lambda t: "line" in t.lower())
    return _pick_field(pyogrio.read_info(p, layer=lyr), field, p, lyr)


def read_spot_heights(path: PathLike, field: str | None = None, layer: str | None = None) -> SpotHeights:
    """Read spot heights (points, or multipoints) from any vector file GDAL/OGR
    reads, with the same field detection as :func:`read_contours` (default
    layer: the only point layer).

    Raises
    ------
    InputError
        As :func:`read_contours`, for point features.
    """
    g, values, fids, crs, p, lyr, fname = _read_layer(path, field, layer, lambda t: "point" in t.lower(), "point",
                                                      [0, 4], "--spot-field")
    sp = from_points(g, values, fids=fids, crs=crs)
    log.info("read %d spot heights from %s layer %s, elevation %s", len(sp), p, lyr, fname or "from Z")
    return sp


def read_grid_spec(path: PathLike) -> GridSpec:
    """CRS, transform and shape of a raster (for ``--like``)."""
    import rasterio
    from rasterio.errors import RasterioIOError

    p = os.fspath(path)
    if not os.path.exists(p):
        raise InputError(f"{p}: no such raster")
    try:
        with rasterio.open(p) as ds:
            t, shape, crs = ds.transform, (ds.height, ds.width), ds.crs
    except RasterioIOError as e:
        raise InputError(f"{p}: not a raster GDAL can read ({str(e).splitlines()[0]})") from None
    try:
        return GridSpec(t, shape, crs)
    except ValueError as e:
        raise InputError(f"{p}: {e}") from None


def check_output(path: PathLike, overwrite: bool = False) -> None:
    """Refuse an output that exists (without ``overwrite``) or cannot be written."""
    p = os.path.abspath(os.fspath(path))
    if os.path.isdir(p):
        raise InputError(f"{path}: is a directory")
    if os.path.exists(p) and not overwrite:
        raise InputError(f"{path}: exists; use --overwrite to replace it")
    check_parent(path)


def check_parent(path: PathLike) -> None:
    """Refuse an output whose directory is missing or not writable."""
    d = os.path.dirname(os.path.abspath(os.fspath(path)))
    if not os.path.isdir(d):
        raise InputError(f"{path}: cannot write, no directory {d}")
    if not os.access(d, os.W_OK):
        raise InputError(f"{path}: cannot write to {d}")


def same_crs(a: Any, b: Any) -> bool:
    """Whether two CRSs (anything pyproj reads) are the same, axis order aside."""
    from pyproj import CRS
    try:
        a, b = CRS.from_user_input(a), CRS.from_user_input(b)
        return a == b or a.equals(b, ignore_axis_order=True)
    except Exception:  # noqa: BLE001
        return False


@contextlib.contextmanager
def atomic_output(path: PathLike, overwrite: bool = False) -> Iterator[str]:
    """Yield a temporary path beside ``path``; rename it to ``path`` on success,
    remove it on failure."""
    check_output(path, overwrite)
    p = os.path.abspath(os.fspath(path))
    base, ext = os.path.splitext(os.path.basename(p))
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=f".part{ext}", dir=os.path.dirname(p))
    os.close(fd)
    os.unlink(tmp)  # GDAL drivers want to create the file themselves
    try:
        yield tmp
        os.replace(tmp, p)
    finally:
        for f in (tmp, tmp + "-journal", tmp + "-wal", tmp + "-shm"):
            if os.path.exists(f):
                os.unlink(f)


def write_geotiff(path: PathLike, grid: Grid, nodata: float = NODATA, overwrite: bool = False,
                  cog: bool = False) -> int:
    """Write a grid as a Float32 GeoTIFF (see :func:`write_geotiff_tiles`)."""
    rows, cols = grid.spec.shape
    return write_geotiff_tiles(path, grid.spec, [((0, 0, rows, cols), grid.values)], nodata=nodata,
                               overwrite=overwrite, cog=cog)


def write_geotiff_tiles(path: PathLike, spec: GridSpec, tiles: Iterable[tuple[tuple[int, int, int, int], np.ndarray]],
                        nodata: float = NODATA, overwrite: bool = False,
                        cog: bool = False) -> int:
    """Write a grid window by window as a Float32 GeoTIFF: tiled 256 x 256,
    DEFLATE with the floating point predictor (compressed in a thread per
    core, GDAL's ``NUM_THREADS``: the same bytes, 1.0 -> 0.6 s for 16e6
    cells), BigTIFF when needed, ``nodata`` set where a value is NaN. The
    writer holds one window at a time.

    Parameters
    ----------
    tiles : iterable of ((row, col, rows, cols), ndarray)
        The windows (as :func:`contourdtm.raster.tiles.grid_tiles` yields them).
    cog : bool
        A Cloud-Optimized GeoTIFF: the file is then copied by GDAL's COG
        driver (512 x 512 blocks, overviews by averaging, down to one block),
        which streams it block by block.

    Returns
    -------
    int
        How many cells are nodata.
    """
    import rasterio
    import rasterio.shutil
    from rasterio.windows import Window

    rows, cols = spec.shape
    profile = dict(driver="GTiff", height=rows, width=cols, count=1, dtype="float32", crs=spec.crs,
                   transform=spec.transform, nodata=nodata, tiled=True, blockxsize=256, blockysize=256,
                   compress="deflate", predictor=3, BIGTIFF="IF_SAFER", NUM_THREADS="ALL_CPUS")
    missing = 0
    with atomic_output(path, overwrite) as tmp:
        first = tmp + ".tiles.tif" if cog else tmp
        try:
            with rasterio.open(first, "w", **profile) as ds:
                for (r, c, nr, nc), v in tiles:
                    bad = ~np.isfinite(v)
                    missing += int(bad.sum())
                    ds.write(np.where(bad, nodata, v).astype(np.float32), 1, window=Window(c, r, nc, nr))
            if cog:
                rasterio.shutil.copy(first, tmp, driver="COG", COMPRESS="DEFLATE", PREDICTOR="FLOATING_POINT",
                                     BLOCKSIZE=512, OVERVIEWS="AUTO", RESAMPLING="AVERAGE", BIGTIFF="IF_SAFER")
        finally:
            if cog and os.path.exists(first):
                os.unlink(first)
    log.info("wrote %s (%d x %d%s)", path, cols, rows, ", COG" if cog else "")
    return missing


def write_points(path: PathLike, geoms: Any, fields: list, names: list, crs: Any, overwrite: bool = False) -> None:
    """Write points with attributes in the vector format the extension names (:func:`write_vector`)."""
    write_vector(path, np.asarray(geoms, dtype=object), fields, names, crs, "Point", overwrite=overwrite)


#: The TIN formats :func:`write_tin` writes, by file extension (case-insensitive).
TIN_FORMATS = {".gpkg": "GeoPackage", ".xml": "LandXML 1.2", ".landxml": "LandXML 1.2", ".ply": "PLY", ".obj": "OBJ"}

#: Rows formatted at a time by the text writers (LandXML, OBJ): bounds their memory.
_CHUNK = 1 << 16
#: Triangles made into polygons and appended at a time by the GeoPackage TIN writer.
_GPKG_CHUNK = 1 << 20
#: Above this many triangles the GeoPackage TIN writer warns that it is slow (measured: 26.8 s for
#: 4 M triangles; 39 M had not finished after 10 min, 7.9 GB written).
_GPKG_LARGE = 5_000_000


def tin_format(path: PathLike) -> str:
    """The extension of a TIN output, lower case, if :func:`write_tin` writes
    it (one of :data:`TIN_FORMATS`).

    Raises
    ------
    InputError
        Any other extension (checked before a build starts, as GDAL's tools
        check ``-of`` before they work).
    """
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in TIN_FORMATS:
        raise InputError(f"{os.fspath(path)}: cannot tell the TIN format from the extension "
                         f"{ext or '(none)'}; use {', '.join(TIN_FORMATS)}")
    return ext


def write_tin(path: PathLike, tin: TIN, overwrite: bool = False) -> None:
    """Write the TIN's triangles in the format the extension of ``path`` names
    (:data:`TIN_FORMATS`), in the input's CRS and map coordinates (``tin.xy +
    tin.origin``, float64), each vertex with its elevation. Only the triangles
    that reach into the map frame are written (the TIN goes on beyond the
    frame, where the contours are closed; see
    :func:`contourdtm.faces.close_beyond_frame`). Written atomically
    (:func:`atomic_output`). A TIN with breaks (the smoothing's) is
    written as its four triangles for each one (:func:`contourdtm.smooth.split_four`).

    ``.gpkg``
        A GeoPackage layer of PolygonZ, one feature per triangle (layer: the
        file's name), which QGIS and every OGR client open; :func:`read_tin`
        reads it back (``contourdtm qc --tin``). Not a "TIN Z" layer:
        pyogrio refuses that geometry type ("Geometry type is not supported",
        pyogrio 0.13 with GDAL 3.12), and PolygonZ is what every reader opens.
    ``.xml``, ``.landxml``
        LandXML 1.2: one ``Surface`` whose ``Definition surfType="TIN"`` has
        one ``P`` per vertex of those triangles (ids from 1) and one ``F``
        (three ``P`` ids) per triangle. The schema's ``P`` text is "northing
        easting elevation", so a point is written ``y x z`` (as the LandXML
        examples in Trimble's and Autodesk's documentation have it). Faces
        keep the TIN's vertex order: counter-clockwise in map view (x east,
        y north); the schema says nothing of it. Units
        and ``CoordinateSystem`` (name, ``epsgCode``, ``ogcWktCode``) come from
        the CRS; elevations are taken to be in the CRS's linear unit.
    ``.ply``
        Binary little-endian PLY: ``vertex`` with ``double`` x, y, z (map
        coordinates such as 5 200 000 keep only decimetres in float32) and
        ``face`` with ``list uchar int vertex_indices`` (from 0); a ``comment
        crs`` line gives the CRS (EPSG code, else WKT).
    ``.obj``
        Wavefront OBJ: ``v x y z`` lines, then ``f i j k`` lines (indices from
        1); ``# crs`` in the header.

    The text formats write the shortest decimal that reads back as the same
    float64 (``repr``), so every format round-trips the coordinates exactly.

    Raises
    ------
    InputError
        An extension not in :data:`TIN_FORMATS`; an output that exists
        (without ``overwrite``) or cannot be written.
    """
    from .smooth import split_four

    ext = tin_format(path)
    tin = split_four(tin)
    if ext == ".gpkg":
        tri = tin.triangles_in_frame()
        if len(tri) > _GPKG_LARGE:
            log.warning("%s: %d triangles as GeoPackage polygons take minutes and about 200 bytes each; .ply "
                        "writes them some 30 times faster and smaller", path, len(tri))

        xy, z, origin = tin.xy, tin.z, tin.origin

        def chunks():  # a million triangles at a time: the polygons of a large TIN are never held whole
            for i in range(0, max(len(tri), 1), _GPKG_CHUNK):
                t = tri[i:i + _GPKG_CHUNK]
                p = np.concatenate([xy[t] + origin, z[t][:, :, None]], axis=2)
                yield shapely.polygons(np.concatenate([p, p[:, :1]], axis=1)), []
        write_vector(path, chunks(), [], [], tin.crs, "Polygon Z", overwrite=overwrite)
        log.info("wrote %s (%d triangles)", path, len(tri))
        return
    crs = tin.crs
    xyz, faces = _tin_mesh(tin)
    del tin  # the four triangles made for the file go before it is written
    name = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    with atomic_output(path, overwrite) as tmp:
        if ext == ".ply":
            with open(tmp, "wb") as f:
                _write_ply(f, xyz, faces, crs)
        else:
            with open(tmp, "w", encoding="utf-8", newline="\n") as f:
                if ext == ".obj":
                    _write_obj(f, xyz, faces, crs)
                else:
                    _write_landxml(f, xyz, faces, crs, name)
    log.info("wrote %s (%s, %d vertices, %d triangles)", path, TIN_FORMATS[ext], len(xyz), len(faces))


def _tin_mesh(tin):
    """The triangles in the frame as a shared-vertex mesh: (xyz (n, 3) float64
    in map coordinates, faces (m, 3) indices from 0, int32 when they fit), the
    vertices those triangles use, in the TIN's order."""
    tri = tin.triangles_in_frame()
    used = np.zeros(len(tin.xy), bool)
    used[tri.ravel()] = True
    # a vertex's index among those used (O(n); np.unique sorts, 15 times slower), in 32 bits when they fit
    new = (np.cumsum(used) - 1).astype(np.int32 if used.sum() < 2 ** 31 else np.int64)
    xyz = np.column_stack([tin.xy[used] + tin.origin, tin.z[used]]).astype(np.float64, copy=False)
    if not np.isfinite(xyz).all():  # the TIN's promise (every vertex in the frame has an elevation)
        raise ValueError("the TIN has vertices without elevation in the frame")
    return xyz, new[tri]  # (the large TINs' arrays are not copied again)


def _crs_fields(crs):
    """(name, EPSG code or None, WKT) of a CRS (None: no CRS)."""
    if crs is None:
        return None, None, None
    from pyproj import CRS
    c = CRS.from_user_input(crs)
    try:
        wkt = c.to_wkt("WKT1_GDAL")  # what older LandXML readers (and GDAL) take
    except Exception:  # noqa: BLE001 - a CRS that WKT1 cannot express
        wkt = c.to_wkt()
    return c.name, c.to_epsg(), wkt


def _crs_comment(crs):
    name, epsg, wkt = _crs_fields(crs)
    return "unknown" if name is None else f"EPSG:{epsg}" if epsg else wkt


def _write_rows(f, fmt, rows):
    """Write ``fmt`` (one line, ``%`` fields) for each row of ``rows``, a
    chunk of rows per string operation."""
    for i in range(0, len(rows), _CHUNK):
        chunk = rows[i:i + _CHUNK]
        f.write((fmt * len(chunk)) % tuple(chunk.ravel().tolist()))


def _write_ply(f, xyz, faces, crs):
    f.write("\n".join(["ply", "format binary_little_endian 1.0", "comment contourdtm TIN, map coordinates",
                       f"comment crs {_crs_comment(crs)}", f"element vertex {len(xyz)}", "property double x",
                       "property double y", "property double z", f"element face {len(faces)}",
                       "property list uchar int vertex_indices", "end_header", ""]).encode("utf-8"))
    f.write(memoryview(np.ascontiguousarray(xyz, dtype="<f8")).cast("B"))
    rec = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])  # packed: 13 bytes a face
    rec["n"] = 3
    rec["v"] = faces
    f.write(memoryview(rec).cast("B"))


def _write_obj(f, xyz, faces, crs):
    f.write(f"# contourdtm TIN, map coordinates\n# crs {_crs_comment(crs)}\n")
    _write_rows(f, "v %r %r %r\n", xyz)
    _write_rows(f, "f %d %d %d\n", faces + 1)


#: LandXML Units by the CRS's linear unit (pyproj's unit name); elevations are taken to be in the same unit.
_LANDXML_UNITS = {
    "metre": '<Metric areaUnit="squareMeter" linearUnit="meter" volumeUnit="cubicMeter" temperatureUnit="celsius" '
             'pressureUnit="milliBars" elevationUnit="meter"/>',
    "foot": '<Imperial areaUnit="squareFoot" linearUnit="foot" volumeUnit="cubicFeet" temperatureUnit="fahrenheit" '
            'pressureUnit="inHG" elevationUnit="feet"/>',
    "US survey foot": '<Imperial areaUnit="squareFoot" linearUnit="USSurveyFoot" volumeUnit="cubicFeet" '
                      'temperatureUnit="fahrenheit" pressureUnit="inHG" elevationUnit="feet"/>',
}


def _write_landxml(f, xyz, faces, crs, name):
    import datetime
    from xml.sax.saxutils import quoteattr

    from ._version import __version__

    unit = "metre"
    if crs is not None:
        from pyproj import CRS
        unit = CRS.from_user_input(crs).axis_info[0].unit_name
        if unit not in _LANDXML_UNITS:
            log.warning("LandXML: the CRS's unit %r has no LandXML unit; the file says metres", unit)
            unit = "metre"
    crs_name, epsg, wkt = _crs_fields(crs)
    now = datetime.datetime.now().replace(microsecond=0)
    f.write('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<LandXML xmlns="http://www.landxml.org/schema/LandXML-1.2" '
            'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation='
            '"http://www.landxml.org/schema/LandXML-1.2 http://www.landxml.org/schema/LandXML-1.2/LandXML-1.2.xsd" '
            f'version="1.2" date="{now.date().isoformat()}" time="{now.time().isoformat()}">\n'
            f'<Units>{_LANDXML_UNITS[unit]}</Units>\n')
    if crs_name is not None:
        f.write(f'<CoordinateSystem name={quoteattr(crs_name)}' + (f' epsgCode="{epsg}"' if epsg else "")
                + f' ogcWktCode={quoteattr(wkt)}/>\n')
    f.write(f'<Application name="contourdtm" version="{__version__}" desc="medial-axis TIN from contour lines '
            '(Christensen, Fitting a Triangulation to Contour Lines)"/>\n'
            f'<Surfaces>\n<Surface name={quoteattr(name)}>\n<Definition surfType="TIN" '
            f'elevMin="{float(xyz[:, 2].min())!r}" elevMax="{float(xyz[:, 2].max())!r}">\n<Pnts>\n')
    ids = np.arange(1, len(xyz) + 1, dtype=np.float64)[:, None]
    _write_rows(f, '<P id="%d">%r %r %r</P>\n', np.hstack([ids, xyz[:, [1, 0, 2]]]))  # northing easting elevation
    f.write("</Pnts>\n<Faces>\n")
    _write_rows(f, "<F>%d %d %d</F>\n", faces + 1)
    f.write("</Faces>\n</Definition>\n</Surface>\n</Surfaces>\n</LandXML>\n")


def read_tin(path: PathLike) -> tuple[np.ndarray, Any]:
    """Read the triangles of a TIN layer (as :func:`write_tin` writes them:
    PolygonZ, one triangle each).

    Returns
    -------
    ndarray (m, 3, 3)
        Triangle corners in map coordinates (z NaN if the layer has none).
    crs
        The layer's CRS (None if it has none).
    """
    import pyogrio.raw

    p, lyr = _open_layer(path, None, lambda t: "polygon" in t.lower())
    meta, fids, geoms, _ = pyogrio.raw.read(p, layer=lyr, columns=[], return_fids=True)
    g = shapely.from_wkb(geoms)
    if len(g) == 0:
        raise InputError(f"{p}: layer {lyr!r} has no features")
    if fids is None:
        fids = np.arange(len(g))
    crs = _check_crs(meta.get("crs"), p, geoms)
    parts, src = shapely.get_parts(g, return_index=True)
    ok = (shapely.get_type_id(parts) == 3)
    ring = shapely.get_exterior_ring(np.where(ok, parts, None))
    ok &= shapely.get_num_coordinates(ring) == 4
    ok &= shapely.get_num_interior_rings(np.where(ok, parts, None)) == 0
    if len(parts) == 0 or not ok.all():
        i = int(np.flatnonzero(~ok)[0]) if len(parts) else 0
        gi = parts[i] if len(parts) else g[0]
        raise InputError(f"{p}: not a triangle ({gi.geom_type if gi is not None else 'no geometry'}); --tin wants "
                         f"the triangles as written by contourdtm build --tin", fid=int(fids[src[i]] if len(parts)
                                                                                              else fids[0]))
    c = shapely.get_coordinates(ring, include_z=True).reshape(-1, 4, 3)[:, :3]
    if not shapely.has_z(parts).all():
        c[:, :, 2] = np.nan
    return c, crs


def write_axis(path: PathLike, tin: TIN, overwrite: bool = False) -> None:
    """Write the Medial Axis as LineStringZ features with a ``kind`` attribute
    (main, branch, top, depression, level, frame), in the vector format the
    extension names (:func:`write_vector`); pruned hairs are left out."""
    from .axis import HAIR, KINDS

    ax = tin.axis
    e = ax.edges
    k = tin.axis_kind
    ke = np.where(k[e[:, 0]] == k[e[:, 1]], k[e[:, 0]], np.maximum(k[e[:, 0]], k[e[:, 1]]))
    drop = (k[e[:, 0]] == HAIR) | (k[e[:, 1]] == HAIR)
    geoms, kinds = [], []
    xyz = np.column_stack([ax.xy + tin.origin, tin.axis_z])
    inside = tin.in_frame(ax.xy)
    for code in np.unique(ke[~drop]):
        sel = (ke == code) & ~drop & (inside[e[:, 0]] | inside[e[:, 1]])
        if not sel.any():
            continue
        ml = shapely.multilinestrings(list(xyz[e[sel]]))
        merged = shapely.line_merge(ml)
        parts = shapely.get_parts(merged)
        geoms.extend(parts)
        kinds.extend([KINDS[code]] * len(parts))
    write_vector(path, np.array(geoms, dtype=object), [np.array(kinds, dtype=object)], ["kind"], tin.crs,
                 "LineString Z", overwrite=overwrite)
    log.info("wrote %s (%d axis lines)", path, len(geoms))


def vector_format(path: PathLike) -> str:
    """The OGR driver :func:`write_vector` writes ``path`` with, from its
    extension (checked before a build starts, as for :func:`tin_format`).

    Raises
    ------
    InputError
        An extension that names no vector format, or several.
    """
    import pyogrio.raw

    p = os.fspath(path)
    try:
        return pyogrio.raw.detect_write_driver(p)
    except ValueError as e:
        why = " (several formats use it)" if "multiple" in str(e) else ""
        raise InputError(f"{p}: cannot tell the vector format from the extension{why}; use .gpkg, .shp, .geojson "
                         "or .fgb, for example") from None


def write_vector(path: PathLike, geoms: Any, fields: list, names: list, crs: Any, geometry_type: str, *,
                 layer: str | None = None, overwrite: bool = False) -> None:
    """Write features in the vector format the file's extension names, as OGR
    (through pyogrio) knows them: ``.gpkg``, ``.shp``, ``.geojson``, ``.fgb``,
    ``.gml``, ``.tab``, ``.sqlite``, ``.csv``, ``.dxf`` ... (the format
    ``gdal_contour -f`` would be given). The layer is ``layer`` (default: the
    file's name without extension). Written atomically (:func:`atomic_output`);
    the side files of a multi-file format (a shapefile's ``.dbf``, ``.shx``,
    ``.prj``) are renamed beside it.

    ``geoms`` may also be an iterator of ``(geometries, fields)`` chunks (at
    least one), written one after the other (appended: a large layer is
    never held whole; for the formats OGR appends to, such as GeoPackage).

    Raises
    ------
    InputError
        An extension that names no vector format, or several (``.json``,
        ``.kml``).
    """
    import collections.abc
    import warnings

    import pyogrio.raw

    p = os.fspath(path)
    driver = vector_format(p)
    name = layer or os.path.splitext(os.path.basename(p))[0]
    chunks = geoms if isinstance(geoms, collections.abc.Iterator) else iter([(geoms, fields)])
    if crs is None:
        log.warning("%s: no CRS (the source has none)", p)
    with atomic_output(p, overwrite) as tmp, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="'crs' was not provided")  # said above
        for i, (g, f) in enumerate(chunks):
            pyogrio.raw.write(tmp, shapely.to_wkb(np.asarray(g, dtype=object)), f, names, driver=driver,
                              geometry_type=geometry_type, crs=crs.to_wkt() if hasattr(crs, "to_wkt") else crs,
                              layer=name, append=i > 0)
        _move_side_files(tmp, p)


def _move_side_files(tmp, path):
    """Rename the side files GDAL wrote beside ``tmp`` (a shapefile's ``.dbf``, ``.shx``, ``.prj``) beside
    ``path``; ``tmp`` itself is renamed by :func:`atomic_output`."""
    import glob

    tbase, pbase = os.path.splitext(tmp)[0], os.path.splitext(os.path.abspath(os.fspath(path)))[0]
    for side in glob.glob(glob.escape(tbase) + ".*"):
        if side != tmp:
            os.replace(side, pbase + side[len(tbase):])


def write_offsets(path: PathLike, offsets: Any, crs: Any, overwrite: bool = False) -> None:
    """Write nested offset polygons (:class:`contourdtm.offsets.Offsets`) as
    MultiPolygon features with ``face`` (the face's number) and ``offset``
    (the distance from the face's boundary), in the format the extension
    names (:func:`write_vector`)."""
    parts, idx = shapely.get_parts(np.asarray(offsets.geoms, dtype=object), return_index=True)
    g = shapely.multipolygons(parts, indices=idx) if len(parts) else np.zeros(0, dtype=object)
    write_vector(path, g, [np.asarray(offsets.face, dtype=np.int64), np.asarray(offsets.distance, dtype=np.float64)],
                 ["face", "offset"], crs, "MultiPolygon", overwrite=overwrite)
    log.info("wrote %s (%d offset polygons, step %g)", path, len(offsets), offsets.step)


#: The OGR drivers whose files hold several layers: :func:`write_repaired` puts the repair log in the same file.
MULTI_LAYER = ("GPKG", "SQLite")

#: The name of the repair log's layer (and of its sidecar's suffix) that :func:`write_repaired` writes.
REPAIRS_LAYER = "repairs"


def repairs_path(path: PathLike) -> str:
    """Where :func:`write_repaired` writes the repair log of ``path``:
    ``path`` itself for a format of :data:`MULTI_LAYER` (a second layer),
    else the sidecar ``<stem>_repairs<ext>`` beside it.

    Raises
    ------
    InputError
        An extension that names no vector format (:func:`vector_format`).
    """
    p = os.fspath(path)
    if vector_format(p) in MULTI_LAYER:
        return p
    stem, ext = os.path.splitext(p)
    return f"{stem}_{REPAIRS_LAYER}{ext}"


def write_repaired(path: PathLike, contours: ContourSet, field: str = "ELEV", overwrite: bool = False) -> list:
    """Write repaired contours and their repair log, as GRASS ``v.clean``
    writes a cleaned map and its error points, in the vector format the
    extension names (:func:`write_vector`).

    The lines are LineString features (a ring closed) with the level in
    ``field`` and the feature id they were repaired from in ``source_fid``;
    their layer is named as the file (``contours`` if that is
    :data:`REPAIRS_LAYER`). The log (``contours.log``) is one point per
    repair, where it was made, with ``kind`` (the class,
    :data:`contourdtm.repair.CLASSES`), ``feature``, ``other_feature`` (-1
    for none), ``level``, ``change`` (how far the map moved there, map units)
    and ``message``: layer :data:`REPAIRS_LAYER` of the same file for a
    format of :data:`MULTI_LAYER`, else the sidecar :func:`repairs_path`
    (written even when empty, so that a file and its log always go
    together). Everything is written atomically (:func:`atomic_output`):
    nothing is left of either file when one fails.

    Returns
    -------
    list of str
        The files written.

    Raises
    ------
    InputError
        An unknown extension; an output that exists (without
        ``overwrite``) or cannot be written.
    """
    import warnings

    import pyogrio.raw

    p = os.fspath(path)
    driver = vector_format(p)
    side = repairs_path(p)
    outs = [p] if side == p else [p, side]
    for o in outs:  # both refused before anything is written
        check_output(o, overwrite)
    name = os.path.splitext(os.path.basename(p))[0]
    name = "contours" if name == REPAIRS_LAYER else name
    log_ = contours.log
    lines = (contours.geometries(), [np.asarray(contours.levels, dtype=np.float64),
                                     np.asarray(contours.fids, dtype=np.int64)], [field, "source_fid"], "LineString",
             name)
    points = (shapely.points(np.array([(r.x, r.y) for r in log_], dtype=np.float64).reshape(-1, 2)),
              [np.array([r.kind for r in log_], dtype=object), np.array([r.fid for r in log_], dtype=np.int64),
               np.array([-1 if r.other is None else r.other for r in log_], dtype=np.int64),
               np.array([r.level for r in log_], dtype=np.float64),
               np.array([r.change for r in log_], dtype=np.float64),
               np.array([r.message for r in log_], dtype=object)],
              ["kind", "feature", "other_feature", "level", "change", "message"], "Point", REPAIRS_LAYER)
    crs = contours.crs
    if crs is None:
        log.warning("%s: no CRS (the source has none)", p)
    with contextlib.ExitStack() as stack, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="'crs' was not provided")  # said above
        # a shapefile's names have 10 characters at most (other_feature: other_feat); said in the docs
        warnings.filterwarnings("ignore", message="Normalized/laundered field name")
        tmps = [stack.enter_context(atomic_output(o, overwrite)) for o in outs]
        for tmp, (g, f, names, gtype, layer) in zip([tmps[0], tmps[-1]], (lines, points)):
            # a second layer into the same file: GDAL adds it beside the first
            pyogrio.raw.write(tmp, shapely.to_wkb(np.asarray(g, dtype=object)), f, names, driver=driver,
                              geometry_type=gtype, crs=crs.to_wkt() if hasattr(crs, "to_wkt") else crs, layer=layer)
        for tmp, o in zip(tmps, outs):
            _move_side_files(tmp, o)
    log.info("wrote %s (%d contour lines) and its %d repairs%s", p, contours.n_lines, len(log_),
             "" if side == p else f" in {side}")
    return outs
