"""Shared helpers of the exporters: table contracts, value cleaning, units, georeference.

Nothing here writes files. The damage-cube columns are those of
``damage_cubes/damage_cubes.parquet`` (see the table contracts, section 2).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import uuid
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.contracts import DAMAGE_CUBE_COLUMNS
from bridge_pipeline.core.landing import read_flight_json
from bridge_pipeline.core.layout import ImagesLayout
from bridge_pipeline.core.tables import require_columns
from bridge_pipeline.core.units import FT_PER_M, IN_PER_M, M_PER_FT

__all__ = [
    "CUBE_AXIS_COLUMNS",
    "CUBE_COLUMNS",
    "CUBE_POSITION_COLUMNS",
    "FT_PER_M",
    "IN_PER_M",
    "M_PER_FT",
    "GeoInfo",
    "check_epsg",
    "cube_axes",
    "cube_positions_local",
    "flight_bridge_name",
    "geo_info",
    "json_text",
    "lonlat_from_crs",
    "py_value",
    "records",
    "require_columns",
    "stable_uuid",
]

# International foot (Revit's internal length unit), exactly.

CUBE_POSITION_COLUMNS = ("x_local_m", "y_local_m", "z_local_m")
CUBE_AXIS_COLUMNS = ("u_x", "u_y", "u_z", "v_x", "v_y", "v_z", "w_x", "w_y", "w_z")

# damage_cubes.parquet's columns the exports read: the contract's, less the CRS polyline
# (the exports draw the cube, not the polyline)
CUBE_COLUMNS = tuple(c for c in DAMAGE_CUBE_COLUMNS if c != "polyline_crs_m")

log = logging.getLogger("bridge_pipeline.export")

_UUID_NAMESPACE = uuid.UUID("5b0a3c1e-7d2f-4c8e-9a61-2f0b8e6d4c11")


def stable_uuid(*parts: object) -> uuid.UUID:
    """A UUID derived from ``parts`` (the same parts give the same id in every run)."""
    return uuid.uuid5(_UUID_NAMESPACE, "/".join(str(p) for p in parts))


def _is_missing_scalar(value: Any) -> bool:
    if value is None or value is pd.NA or value is pd.NaT:
        return True
    if isinstance(value, float | np.floating):
        return not math.isfinite(float(value))
    return False


def py_value(value: Any) -> Any:
    """A cell as a plain Python value: ``None`` for NaN/NA/None, lists for arrays.

    Numpy scalars become ``bool``/``int``/``float``; arrays, tuples and lists become lists
    (recursively); mappings become dicts; everything else is returned unchanged. Infinite
    floats count as missing.
    """
    if isinstance(value, np.ndarray):
        return [py_value(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [py_value(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): py_value(v) for k, v in value.items()}
    if _is_missing_scalar(value):
        return None
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value)
    if isinstance(value, pd.Timestamp):
        return value.isoformat()
    return value


def json_text(value: Any) -> str:
    """``value`` (a list or mapping) as compact JSON text; non-finite numbers as null."""
    return json.dumps(py_value(value), ensure_ascii=False, separators=(",", ":"), allow_nan=False)


def _unit(vec: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(vec))
    if not math.isfinite(n) or n < 1e-9:
        return None
    return vec / n


def cube_axes(row: Mapping[str, Any]) -> np.ndarray:
    """Right-handed orthonormal axes of a damage cube: a (3, 3) array with rows u, v, w.

    ``w`` (the surface normal) is kept, ``u`` is made orthogonal to it and ``v = w x u``
    (the contract's ``v = normal x u``). Missing or degenerate axes fall back to the
    local frame's axes, so every cube still gets a valid placement.
    """

    def vec(prefix: str) -> np.ndarray:
        vals = [py_value(row.get(f"{prefix}_{c}")) for c in "xyz"]
        return np.array([np.nan if v is None else float(v) for v in vals])

    w = _unit(vec("w"))
    if w is None:
        u0, v0 = _unit(vec("u")), _unit(vec("v"))
        w = _unit(np.cross(u0, v0)) if u0 is not None and v0 is not None else None
    if w is None:
        w = np.array([0.0, 0.0, 1.0])
    u = _unit(vec("u"))
    if u is not None:
        u = _unit(u - (u @ w) * w)
    if u is None:
        ref = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = _unit(ref - (ref @ w) * w)
    v = np.cross(w, u)
    return np.stack([u, v, w])


@dataclasses.dataclass(frozen=True)
class GeoInfo:
    """What the exporters need of a georeference.

    Attributes
    ----------
    epsg : int
        EPSG code of the projected CRS.
    crs_wkt : str
        Its WKT (WKT2 as stored in ``georeference.json``; may be empty).
    crs_name : str
    origin_crs_m : ndarray, shape (3,)
        The local origin in the CRS (easting, northing, height), metres:
        ``xyz_crs = xyz_local + origin_crs_m``.
    """

    epsg: int
    crs_wkt: str
    crs_name: str
    origin_crs_m: np.ndarray

    def to_crs(self, xyz_local: np.ndarray) -> np.ndarray:
        return np.asarray(xyz_local, dtype=float).reshape(-1, 3) + self.origin_crs_m

    def pyproj_crs(self):
        import pyproj

        if self.crs_wkt:
            return pyproj.CRS.from_wkt(self.crs_wkt)
        return pyproj.CRS.from_epsg(self.epsg)


def geo_info(georeference: Any) -> GeoInfo | None:
    """The CRS and origin of a ``Georeference``, or ``None`` when it does not place the model.

    Accepts :class:`bridge_pipeline.reconstruction.georef.Georeference` or anything with
    ``epsg``, ``crs_wkt`` and ``origin_crs_m`` (and optionally ``georeferenced``,
    ``crs_name``). ``None``, ``georeferenced=False``, a missing EPSG code or origin all
    give ``None``.
    """
    if georeference is None or not getattr(georeference, "georeferenced", True):
        return None
    epsg = getattr(georeference, "epsg", None)
    origin = getattr(georeference, "origin_crs_m", None)
    if epsg is None or origin is None:
        return None
    origin = np.asarray(origin, dtype=float).reshape(3)
    if not np.all(np.isfinite(origin)):
        return None
    return GeoInfo(
        epsg=int(epsg),
        crs_wkt=str(getattr(georeference, "crs_wkt", None) or ""),
        crs_name=str(getattr(georeference, "crs_name", None) or f"EPSG:{int(epsg)}"),
        origin_crs_m=origin,
    )


def lonlat_from_crs(xyz_crs: np.ndarray, geo: GeoInfo) -> np.ndarray:
    """CRS coordinates (n, 3) to WGS 84 longitude, latitude (degrees), height (m), (n, 3)."""
    import pyproj

    xyz = np.asarray(xyz_crs, dtype=float).reshape(-1, 3)
    if len(xyz) == 0:
        return np.zeros((0, 3))
    tr = pyproj.Transformer.from_crs(geo.pyproj_crs(), "EPSG:4326", always_xy=True)
    lon, lat = tr.transform(xyz[:, 0], xyz[:, 1])
    return np.column_stack([np.asarray(lon, float), np.asarray(lat, float), xyz[:, 2]])


def cube_positions_local(cubes: pd.DataFrame) -> np.ndarray:
    """The cube centres ``xyz_local`` (n, 3), metres (NaN where a value is missing)."""
    if len(cubes) == 0:
        return np.zeros((0, 3))
    return np.column_stack(
        [
            pd.to_numeric(cubes[c], errors="coerce").to_numpy(dtype=float)
            for c in CUBE_POSITION_COLUMNS
        ]
    )


def records(df: pd.DataFrame) -> Sequence[dict[str, Any]]:
    """Rows of ``df`` as dicts of plain Python values (see :func:`py_value`)."""
    cols = list(df.columns)
    return [
        {c: py_value(v) for c, v in zip(cols, row, strict=True)}
        for row in df.itertuples(index=False, name=None)
    ]


def check_epsg(cubes: pd.DataFrame, epsg: int) -> None:
    """Raise ``ValueError`` when the cubes carry another EPSG code than ``epsg``."""
    if "epsg" not in cubes.columns or len(cubes) == 0:
        return
    codes = {int(v) for v in pd.to_numeric(cubes["epsg"], errors="coerce").dropna() if v > 0}
    if codes - {epsg}:
        raise ValueError(
            f"the damage cubes are in EPSG {sorted(codes)} but the georeference is EPSG:{epsg}; "
            "pass the georeference of the same inspection"
        )


def flight_bridge_name(images: ImagesLayout | str | os.PathLike[str], bridge_id: str) -> str:
    """The bridge's name for people: ``bridge_name`` of the upload's flight file, kept by
    ``flight_images`` (its folder or layout), for the IFC's ``IfcBridge`` LongName and the
    report's title.

    ``bridge_id`` when the inspection gives no name: no flight file, no or a blank
    ``bridge_name``, or a file that no longer reads (logged as a warning).
    """
    path = ImagesLayout.of(images).flight_json
    if not path.is_file():
        return bridge_id
    try:
        flight = read_flight_json(path)
    except (OSError, ValueError) as exc:
        log.warning(
            "no bridge name from %s (%s): the bridge id %s stands for it", path, exc, bridge_id
        )
        return bridge_id
    name = flight.get("bridge_name")
    return name.strip() if isinstance(name, str) and name.strip() else bridge_id
