"""The fields and the CRS of a vector source, shared by :mod:`contourdtm.io` (files) and
:mod:`contourdtm.contours` (GeoDataFrames): which field holds the elevation, whether a value is a
number, a geometry's first point, and the refusal of geographic CRSs.

A bottom-layer module (see ``docs/architecture.md``): it imports only :mod:`contourdtm.errors`,
so the contours stage can use it without importing :mod:`contourdtm.io`.
"""
from __future__ import annotations

import logging

import numpy as np
import shapely

from .errors import InputError

# the messages are those of reading a file: logged as contourdtm.io's, as they were
log = logging.getLogger("contourdtm.io")

__all__ = ["ELEVATION_NAMES", "pick_field", "is_number", "first_xy", "check_crs"]

#: Field names taken for the elevation when ``field`` is not given (case-insensitive).
ELEVATION_NAMES = ("elev", "elevation", "z", "height", "contour", "propertyvalue", "level", "alt", "altitude",
                   "hoehe", "elev_m", "height_m", "value")


def pick_field(info, field, path, layer, option="--field"):
    """The elevation field: ``field`` (exact, else case-insensitive), or the
    one numeric field named like an elevation (:data:`ELEVATION_NAMES`), or
    None. ``info`` has the ``fields`` and their ``dtypes`` (as
    ``pyogrio.read_info`` gives them); ``path`` and ``layer`` (None: no layer)
    name the source in messages, ``option`` what chooses the field."""
    fields = [str(f) for f in info["fields"]]
    dtypes = [str(d) for d in info["dtypes"]]
    numeric = [f for f, d in zip(fields, dtypes) if d.startswith(("int", "float", "uint"))]
    if field is not None:
        match = [f for f in fields if f == field] or [f for f in fields if f.lower() == str(field).lower()]
        if not match:
            where = f"{path}: layer {layer!r}" if layer is not None else str(path)
            raise InputError(f"{where} has no field {field!r} (fields: {', '.join(fields) or 'none'})")
        return match[0]
    cands = [f for f in numeric if f.lower() in ELEVATION_NAMES]
    if len(cands) == 1:
        return cands[0]
    if len(cands) > 1:
        raise InputError(f"{path}: several elevation fields ({', '.join(cands)}); choose one with {option}")
    return None


def is_number(v):
    """Whether ``v`` converts to a float."""
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False


def first_xy(geom):
    """The first point of ``geom``, or None (no coordinates, or not a geometry)."""
    try:
        return shapely.get_coordinates(geom)[0]
    except Exception:  # noqa: BLE001
        return None


def check_crs(crs, path, geoms):
    """Refuse geographic CRSs (degrees), suggesting the UTM zone."""
    if not crs:
        log.warning("%s has no CRS: coordinates are taken as metres", path)
        return None
    from pyproj import CRS

    c = CRS.from_user_input(crs)
    if c.is_geographic:
        sugg = ""
        try:
            g = shapely.from_wkb(geoms[:1000])
            xy = shapely.get_coordinates(g)
            lon, lat = xy.mean(axis=0)
            if (np.abs(xy[:, 0]) > 180).any() or (np.abs(xy[:, 1]) > 90).any():
                x, y = xy[np.argmax(np.abs(xy).max(axis=1))]
                raise InputError(f"{path}: the CRS ({c.name}) is geographic, but coordinates such as ({x:.3f}, {y:.3f}) "
                                 "are not degrees: the file's CRS is wrong; assign the right one, e.g. with "
                                 "ogr2ogr -a_srs")
            zone = int((lon + 180) // 6) + 1
            sugg = f" such as EPSG:{(32600 if lat >= 0 else 32700) + zone} (UTM zone {zone})"
        except InputError:
            raise
        except Exception:  # noqa: BLE001
            pass
        raise InputError(f"{path}: the CRS ({c.name}) is geographic (degrees); reproject the contours to a "
                         f"projected CRS{sugg}, e.g. with ogr2ogr -t_srs")
    return c
