"""GIS layers of an inspection: a GeoPackage (OGC 12-128r18, version 1.3) and GeoJSON.

Inputs: the damage cubes (``damage_cubes.parquet``, contract section 2), the element
footprints (:func:`element_footprints` from ``elements.parquet`` and the labelled cloud)
and the georeference. Outputs, each written atomically:

- ``write_geopackage``: a GeoPackage written with the standard library's ``sqlite3``
  (``application_id`` 'GPKG' = 0x47504B47, ``user_version`` 10300), with the layers
  ``defects`` (3-D points in the projected CRS of the georeference), ``defects_wgs84``
  (3-D points in EPSG:4326, x = longitude, y = latitude, as GeoPackage orders axes) and
  ``elements`` (2-D polygons in the projected CRS: the convex hull of each element's
  points in plan). The defect layers carry every damage-cube column (lists as JSON text);
  the elements layer every element-table column. Geometries are GeoPackage binary
  (the ``GP`` header with the ``srs_id`` and, for polygons, the xy envelope) followed by
  ISO WKB, little-endian. ``gpkg_spatial_ref_sys`` holds WKT 1 in ``definition`` and,
  through the ``gpkg_crs_wkt`` extension, the WKT 2 of ``georeference.json`` in
  ``definition_12_063``. No spatial index (R-tree) is written: the layers are small.
- ``write_geojson``: the defects as an RFC 7946 FeatureCollection in WGS 84
  (``[longitude, latitude]``; heights stay a property, ``height_m``, because they are the
  GPS heights of the model, not heights above the WGS 84 ellipsoid that RFC 7946 means).

Heights: as recorded by GPS (see :mod:`bridge_pipeline.reconstruction.crs`); the vertical
datum is not transformed.
"""

from __future__ import annotations

import json
import math
import os
import re
import sqlite3
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import atomic_file, write_text_atomic
from bridge_pipeline.core.layout import SparseLayout
from bridge_pipeline.export._common import (
    GeoInfo,
    check_epsg,
    cube_positions_local,
    geo_info,
    lonlat_from_crs,
    py_value,
    records,
    require_columns,
)

__all__ = [
    "CODE_VERSION",
    "GPKG_APPLICATION_ID",
    "GPKG_USER_VERSION",
    "element_footprints",
    "gpkg_geometry",
    "write_geojson",
    "write_geopackage",
]

# Bumped when a change of code changes what the GeoPackage and GeoJSON writer writes: part of the
# asset's code version (orchestration/versions.py).
CODE_VERSION = "gis-1"

GPKG_APPLICATION_ID = 0x47504B47  # "GPKG"
GPKG_USER_VERSION = 10300  # GeoPackage 1.3.0
_WKB_POINT_Z = 1001
_WKB_POLYGON = 3
_GEOM = "geom"
_FID = "fid"
# GeoJSON coordinates: 8 decimals of a degree is about 1 mm.
_GEOJSON_DECIMALS = 8


def _not_georeferenced(what: str, georeference: Any) -> ValueError:
    why = getattr(georeference, "message", "") if georeference is not None else ""
    return ValueError(
        f"{what} needs a georeferenced model (a projected CRS and the local origin), "
        f"but the georeference is {'missing' if georeference is None else 'not usable'}"
        + (f": {why}" if why else "")
        + "; add GPS positions or ground control points and rerun the sparse reconstruction"
    )


# -- element footprints ------------------------------------------------------------------
def element_footprints(
    elements: pd.DataFrame,
    points_xyz_local: np.ndarray,
    point_element_index: np.ndarray,
    *,
    element_conditions: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Plan footprints of the elements: the 2-D convex hull of each element's points.

    Parameters
    ----------
    elements : DataFrame
        ``elements.parquet`` (``element_index``, ``element_id``, ``name``, ``type``, ...).
    points_xyz_local : ndarray, shape (n, 3)
        The labelled cloud, local frame, metres.
    point_element_index : ndarray, shape (n,)
        ``element_index`` of each point, -1 = not bridge.
    element_conditions : DataFrame, optional
        ``element_conditions.parquet``; its element rows (``aashto_defect`` null) add
        ``total_quantity``, ``cs1_quantity`` ... ``cs4_quantity`` and ``defect_count``.

    Returns
    -------
    DataFrame
        The element columns plus ``footprint_local_m`` (the exterior ring as a list of
        ``[x, y]`` in the local frame, counter-clockwise, closed; ``None`` when the
        element has no points and no bounding box), ``footprint_area_m2``,
        ``footprint_source`` (``"hull"``, ``"bbox"`` for fewer than 3 points or collinear
        points, ``"none"``), ``z_min_m`` and ``z_max_m``.
    """
    require_columns(elements, ("element_index", "element_id"), "elements")
    xyz = np.asarray(points_xyz_local, dtype=float).reshape(-1, 3)
    idx = np.asarray(point_element_index).reshape(-1)
    if len(xyz) != len(idx):
        raise ValueError(
            f"points_xyz_local has {len(xyz)} points but point_element_index has {len(idx)}"
        )
    out = elements.copy()
    rings, areas, sources, zmin, zmax = [], [], [], [], []
    for row in records(elements):
        k = py_value(row.get("element_index"))
        pts = xyz[idx == k] if k is not None else np.zeros((0, 3))
        ring, source = _plan_hull(pts[:, :2]), "hull"
        if ring is None:
            ring, source = _bbox_ring(pts, row), "bbox"
        if ring is None:
            source = "none"
        rings.append(None if ring is None else np.round(ring, 4).tolist())
        areas.append(_ring_area(ring) if ring is not None else math.nan)
        sources.append(source)
        if len(pts):
            zmin.append(float(pts[:, 2].min()))
            zmax.append(float(pts[:, 2].max()))
        else:
            zmin.append(_num(row.get("bbox_min_z_m")))
            zmax.append(_num(row.get("bbox_max_z_m")))
    out["footprint_local_m"] = pd.Series(rings, index=out.index, dtype=object)
    out["footprint_area_m2"] = areas
    out["footprint_source"] = sources
    out["z_min_m"] = zmin
    out["z_max_m"] = zmax
    if element_conditions is not None and len(element_conditions) and len(out):
        require_columns(element_conditions, ("element_id", "aashto_defect"), "element_conditions")
        rows = element_conditions[element_conditions["aashto_defect"].isna()]
        keep = [
            c
            for c in (
                "total_quantity",
                "cs1_quantity",
                "cs2_quantity",
                "cs3_quantity",
                "cs4_quantity",
                "defect_count",
            )
            if c in rows.columns and c not in out.columns
        ]
        cond = rows.drop_duplicates("element_id").set_index("element_id")[keep]
        out = out.join(cond, on="element_id")
    return out


def _num(value: Any) -> float:
    v = py_value(value)
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def _plan_hull(xy: np.ndarray) -> np.ndarray | None:
    from scipy.spatial import ConvexHull, QhullError

    if len(np.unique(np.round(xy, 6), axis=0)) < 3:
        return None
    try:
        hull = ConvexHull(xy)
    except (QhullError, ValueError):
        return None
    if hull.volume <= 1e-12:  # in 2-D, volume is the area
        return None
    ring = xy[hull.vertices]  # counter-clockwise for 2-D hulls
    if _signed_area(ring) < 0:
        ring = ring[::-1]
    return np.vstack([ring, ring[:1]])


def _bbox_ring(pts: np.ndarray, row: Mapping[str, Any]) -> np.ndarray | None:
    if len(pts):
        lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    else:
        lo = np.array([_num(row.get("bbox_min_x_m")), _num(row.get("bbox_min_y_m"))])
        hi = np.array([_num(row.get("bbox_max_x_m")), _num(row.get("bbox_max_y_m"))])
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            return None
    pad = np.where(hi - lo < 0.01, 0.005, 0.0)  # a line or a point still gets an area
    lo, hi = lo - pad, hi + pad
    return np.array(
        [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]]
    )


def _signed_area(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _ring_area(ring: Sequence[Sequence[float]]) -> float:
    return abs(_signed_area(np.asarray(ring, dtype=float)))


# -- GeoPackage binary -------------------------------------------------------------------
def gpkg_geometry(wkb: bytes, srs_id: int, envelope_xy: Sequence[float] | None = None) -> bytes:
    """A GeoPackage binary geometry: the ``GP`` header (version 0, little-endian) + ``wkb``.

    Parameters
    ----------
    wkb : bytes
        ISO well-known binary of the geometry.
    srs_id : int
        ``gpkg_spatial_ref_sys.srs_id`` of the geometry.
    envelope_xy : (minx, maxx, miny, maxy), optional
        Written as envelope type 1; omitted (type 0) when ``None``.
    """
    flags = 0x01  # little-endian header values
    env = b""
    if envelope_xy is not None:
        flags |= 1 << 1
        env = struct.pack("<4d", *envelope_xy)
    return b"GP" + bytes([0, flags]) + struct.pack("<i", int(srs_id)) + env + wkb


def _wkb_point_z(x: float, y: float, z: float) -> bytes:
    return struct.pack("<BI3d", 1, _WKB_POINT_Z, x, y, z)


def _wkb_polygon(ring: np.ndarray) -> bytes:
    ring = np.asarray(ring, dtype="<f8").reshape(-1, 2)
    return struct.pack("<BIII", 1, _WKB_POLYGON, 1, len(ring)) + ring.tobytes()


# -- GeoPackage tables -------------------------------------------------------------------
def _quote(name: str) -> str:
    return '"' + str(name).replace('"', '""') + '"'


def _sql_type(series: pd.Series) -> str:
    dt = series.dtype
    if pd.api.types.is_bool_dtype(dt):
        return "BOOLEAN"
    if pd.api.types.is_integer_dtype(dt):
        return "INTEGER"
    if pd.api.types.is_float_dtype(dt):
        return "REAL"
    vals = [py_value(v) for v in series]
    vals = [v for v in vals if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return "BOOLEAN"
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "INTEGER"
    if vals and all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
        return "REAL"
    return "TEXT"


def _sql_value(value: Any, sql_type: str) -> Any:
    v = py_value(value)
    if v is None:
        return None
    if sql_type == "BOOLEAN":
        return 1 if bool(v) else 0
    if sql_type in ("INTEGER", "REAL"):
        return v if isinstance(v, int | float) else None
    if isinstance(v, list | dict):
        return json.dumps(v, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return str(v)


def _attribute_columns(df: pd.DataFrame, skip: Sequence[str] = ()) -> list[tuple[str, str, str]]:
    """(source column, layer column, SQL type) for the attribute columns of ``df``."""
    out, used = [], {_FID, _GEOM}
    for col in df.columns:
        if col in skip:
            continue
        name = str(col)
        while name.lower() in used:
            name = f"attr_{name}"
        used.add(name.lower())
        out.append((col, name, _sql_type(df[col])))
    return out


_SRS_UNDEFINED = (
    (
        "Undefined cartesian SRS",
        -1,
        "NONE",
        -1,
        "undefined",
        "undefined cartesian coordinate reference system",
    ),
    (
        "Undefined geographic SRS",
        0,
        "NONE",
        0,
        "undefined",
        "undefined geographic coordinate reference system",
    ),
)


def _wkt1(crs) -> str:
    from pyproj.enums import WktVersion

    return crs.to_wkt(WktVersion.WKT1_GDAL) or crs.to_wkt()


def _create_core(con: sqlite3.Connection, geo: GeoInfo) -> None:
    import pyproj

    con.execute(f"PRAGMA application_id = {GPKG_APPLICATION_ID}")
    con.execute(f"PRAGMA user_version = {GPKG_USER_VERSION}")
    con.executescript(
        """
        CREATE TABLE gpkg_spatial_ref_sys (
          srs_name TEXT NOT NULL,
          srs_id INTEGER NOT NULL PRIMARY KEY,
          organization TEXT NOT NULL,
          organization_coordsys_id INTEGER NOT NULL,
          definition TEXT NOT NULL,
          description TEXT,
          definition_12_063 TEXT NOT NULL DEFAULT 'undefined'
        );
        CREATE TABLE gpkg_contents (
          table_name TEXT NOT NULL PRIMARY KEY,
          data_type TEXT NOT NULL,
          identifier TEXT UNIQUE,
          description TEXT DEFAULT '',
          last_change DATETIME NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now')),
          min_x DOUBLE, min_y DOUBLE, max_x DOUBLE, max_y DOUBLE,
          srs_id INTEGER,
          CONSTRAINT fk_gc_r_srs_id FOREIGN KEY (srs_id) REFERENCES gpkg_spatial_ref_sys(srs_id)
        );
        CREATE TABLE gpkg_geometry_columns (
          table_name TEXT NOT NULL,
          column_name TEXT NOT NULL,
          geometry_type_name TEXT NOT NULL,
          srs_id INTEGER NOT NULL,
          z TINYINT NOT NULL,
          m TINYINT NOT NULL,
          CONSTRAINT pk_geom_cols PRIMARY KEY (table_name, column_name),
          CONSTRAINT uk_gc_table_name UNIQUE (table_name),
          CONSTRAINT fk_gc_tn FOREIGN KEY (table_name) REFERENCES gpkg_contents(table_name),
          CONSTRAINT fk_gc_srs FOREIGN KEY (srs_id) REFERENCES gpkg_spatial_ref_sys (srs_id)
        );
        CREATE TABLE gpkg_extensions (
          table_name TEXT,
          column_name TEXT,
          extension_name TEXT NOT NULL,
          definition TEXT NOT NULL,
          scope TEXT NOT NULL,
          CONSTRAINT ge_tce UNIQUE (table_name, column_name, extension_name)
        );
        """
    )
    wgs84 = pyproj.CRS.from_epsg(4326)
    srs_rows = [
        *((*r, "undefined") for r in _SRS_UNDEFINED),
        (
            "WGS 84 geodetic",
            4326,
            "EPSG",
            4326,
            _wkt1(wgs84),
            "longitude/latitude coordinates in decimal degrees on the WGS 84 spheroid",
            wgs84.to_wkt(),
        ),
    ]
    if geo.epsg != 4326:
        crs = geo.pyproj_crs()
        srs_rows.append(
            (
                geo.crs_name,
                geo.epsg,
                "EPSG",
                geo.epsg,
                _wkt1(crs),
                f"projected CRS of the inspection ({SparseLayout.relative().georeference.name})",
                geo.crs_wkt or crs.to_wkt(),
            )
        )
    con.executemany("INSERT INTO gpkg_spatial_ref_sys VALUES (?, ?, ?, ?, ?, ?, ?)", srs_rows)
    con.execute(
        "INSERT INTO gpkg_extensions VALUES (?, ?, ?, ?, ?)",
        (
            "gpkg_spatial_ref_sys",
            "definition_12_063",
            "gpkg_crs_wkt",
            "http://www.geopackage.org/spec130/#extension_crs_wkt",
            "read-write",
        ),
    )


def _write_layer(
    con: sqlite3.Connection,
    table: str,
    *,
    geometry_type: str,
    srs_id: int,
    z: int,
    columns: list[tuple[str, str, str]],
    rows: list[tuple[bytes | None, list[Any]]],
    bounds: tuple[float, float, float, float] | None,
    description: str,
) -> None:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", table):
        raise ValueError(f"layer name {table!r} is not a plain identifier")
    cols_sql = "".join(f", {_quote(name)} {typ}" for _, name, typ in columns)
    con.execute(
        f"CREATE TABLE {_quote(table)} ({_FID} INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL, "
        f"{_GEOM} {geometry_type}{cols_sql})"
    )
    con.execute(
        "INSERT INTO gpkg_contents (table_name, data_type, identifier, description, "
        "min_x, min_y, max_x, max_y, srs_id) VALUES (?, 'features', ?, ?, ?, ?, ?, ?, ?)",
        (table, table, description, *(bounds or (None, None, None, None)), srs_id),
    )
    con.execute(
        "INSERT INTO gpkg_geometry_columns VALUES (?, ?, ?, ?, ?, 0)",
        (table, _GEOM, geometry_type, srs_id, z),
    )
    names = [_GEOM, *(name for _, name, _ in columns)]
    sql = (
        f"INSERT INTO {_quote(table)} ({', '.join(_quote(n) for n in names)}) "
        f"VALUES ({', '.join('?' * len(names))})"
    )
    con.executemany(sql, [(g, *vals) for g, vals in rows])


def _bounds(xy: np.ndarray) -> tuple[float, float, float, float] | None:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if len(xy) == 0:
        return None
    return (
        float(xy[:, 0].min()),
        float(xy[:, 1].min()),
        float(xy[:, 0].max()),
        float(xy[:, 1].max()),
    )


def write_geopackage(
    out_path: str | os.PathLike[str],
    cubes: pd.DataFrame,
    elements_footprints: pd.DataFrame | None,
    georeference: Any,
) -> Path:
    """Write the defects and element footprints of an inspection as a GeoPackage 1.3.

    Parameters
    ----------
    out_path : path-like
        The ``.gpkg`` to write (atomically; an existing file is replaced).
    cubes : DataFrame
        ``damage_cubes.parquet`` (contract section 2); may be empty (empty layers).
    elements_footprints : DataFrame or None
        :func:`element_footprints` output; ``None`` writes an empty ``elements`` layer.
    georeference : Georeference
        Must place the model (projected CRS and origin).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        No usable georeference (GIS layers need real coordinates), missing contract
        columns, or cubes in another EPSG code than the georeference.
    """
    geo = geo_info(georeference)
    if geo is None:
        raise _not_georeferenced("write_geopackage", georeference)
    require_columns(cubes, ("defect_uid", "x_local_m", "y_local_m", "z_local_m"), "cubes")
    check_epsg(cubes, geo.epsg)
    local = cube_positions_local(cubes)
    crs_xyz = geo.to_crs(local) if len(local) else np.zeros((0, 3))
    lonlat = lonlat_from_crs(crs_xyz, geo)
    cube_cols = _attribute_columns(cubes)
    cube_rows = records(cubes)

    def point_rows(xyz: np.ndarray, srs_id: int):
        out = []
        for p, r in zip(xyz, cube_rows, strict=True):
            geom = (
                gpkg_geometry(_wkb_point_z(*map(float, p)), srs_id)
                if np.all(np.isfinite(p))
                else None
            )
            out.append((geom, [_sql_value(r.get(src), typ) for src, _, typ in cube_cols]))
        return out

    fp = elements_footprints if elements_footprints is not None else pd.DataFrame()
    skip = ("footprint_local_m",)
    el_cols = _attribute_columns(fp, skip=skip)
    el_rows, el_xy = [], []
    for r in records(fp):
        ring = r.get("footprint_local_m")
        geom = None
        if ring:
            local_ring = np.asarray(ring, dtype=float).reshape(-1, 2)
            xy = local_ring + geo.origin_crs_m[:2]
            el_xy.append(xy)
            env = (xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(), xy[:, 1].max())
            geom = gpkg_geometry(_wkb_polygon(xy), geo.epsg, env)
        el_rows.append((geom, [_sql_value(r.get(src), typ) for src, _, typ in el_cols]))

    out_path = Path(out_path)
    with atomic_file(out_path) as tmp:
        con = sqlite3.connect(tmp)
        try:
            _create_core(con, geo)
            _write_layer(
                con,
                "defects",
                geometry_type="POINT",
                srs_id=geo.epsg,
                z=1,
                columns=cube_cols,
                rows=point_rows(crs_xyz, geo.epsg),
                bounds=_bounds(crs_xyz[:, :2]),
                description=f"damage cube centres, EPSG:{geo.epsg} (x east, y north, z height)",
            )
            _write_layer(
                con,
                "defects_wgs84",
                geometry_type="POINT",
                srs_id=4326,
                z=1,
                columns=cube_cols,
                rows=point_rows(lonlat, 4326),
                bounds=_bounds(lonlat[:, :2]),
                description="damage cube centres, WGS 84 (x longitude, y latitude, z height)",
            )
            _write_layer(
                con,
                "elements",
                geometry_type="POLYGON",
                srs_id=geo.epsg,
                z=0,
                columns=el_cols,
                rows=el_rows,
                bounds=_bounds(np.concatenate(el_xy)) if el_xy else None,
                description=f"element footprints (plan convex hulls), EPSG:{geo.epsg}",
            )
            con.commit()
        finally:
            con.close()
    return out_path


# -- GeoJSON -----------------------------------------------------------------------------
def _lonlat_columns(cubes: pd.DataFrame) -> np.ndarray:
    if len(cubes) == 0:
        return np.zeros((0, 2))
    return np.column_stack(
        [
            pd.to_numeric(cubes[c], errors="coerce").to_numpy(dtype=float)
            for c in ("lon_deg", "lat_deg")
        ]
    )


def write_geojson(
    out_path: str | os.PathLike[str],
    cubes: pd.DataFrame,
    *,
    georeference: Any = None,
) -> Path:
    """Write the defects as an RFC 7946 GeoJSON FeatureCollection (WGS 84, lon/lat).

    Parameters
    ----------
    out_path : path-like
        The ``.geojson`` to write (atomically).
    cubes : DataFrame
        ``damage_cubes.parquet``. Positions come from its ``lon_deg``/``lat_deg``; with
        ``georeference`` they are computed from the local centre instead.
    georeference : Georeference, optional

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        A georeference that does not place the model, or cubes without any WGS 84
        position (the inspection was not georeferenced).
    """
    if georeference is not None:
        geo = geo_info(georeference)
        if geo is None:
            raise _not_georeferenced("write_geojson", georeference)
        require_columns(cubes, ("x_local_m", "y_local_m", "z_local_m"), "cubes")
        lonlat = lonlat_from_crs(geo.to_crs(cube_positions_local(cubes)), geo)[:, :2]
    else:
        require_columns(cubes, ("lon_deg", "lat_deg"), "cubes")
        lonlat = _lonlat_columns(cubes)
    if len(cubes) and not np.any(np.all(np.isfinite(lonlat), axis=1)):
        raise _not_georeferenced("write_geojson (no cube has lon_deg/lat_deg)", georeference)
    features = []
    for (lon, lat), row in zip(lonlat, records(cubes), strict=True):
        geom = None
        if math.isfinite(lon) and math.isfinite(lat):
            geom = {
                "type": "Point",
                "coordinates": [
                    round(float(lon), _GEOJSON_DECIMALS),
                    round(float(lat), _GEOJSON_DECIMALS),
                ],
            }
        feature: dict[str, Any] = {"type": "Feature", "geometry": geom, "properties": row}
        if row.get("defect_uid"):
            feature["id"] = str(row["defect_uid"])
        features.append(feature)
    doc = {"type": "FeatureCollection", "features": features}
    text = json.dumps(doc, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    return write_text_atomic(out_path, text + "\n")
