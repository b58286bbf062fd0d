"""The damage cubes as a CSV that a Dynamo graph reads to place them in Revit.

Input: ``damage_cubes/damage_cubes.parquet`` (table contract section 2) and the
georeference. Output: one CSV, written atomically, one row per damage cube, with

- the report's Table 5.1 columns (General Comments, Area of Defect (in2), Width of
  Defect (in), Cracking, Delamination, Spalling, Dimension for Visualization, Location -
  Component, Location - Global, Original Image from UAV, Damage Detected Image, Linked
  Report) in Revit's imperial units;
- numeric placement columns in feet: ``X (ft)``, ``Y (ft)``, ``Z (ft)`` (the cube centre
  relative to the local origin, which the Revit project's internal origin is set to),
  ``Easting (ft)``, ``Northing (ft)``, ``Elevation (ft)`` (shared coordinates), the cube's
  size along its own axes and a plan box (``Box Length/Width/Height (ft)``,
  ``Rotation (deg)`` about the vertical) that a generic-model family can take;
- the metric columns of the contract, ``defect_uid``, the AASHTO element, defect and
  condition state, the CRS (``CRS``, ``EPSG``, the origin) and ``Point Cloud File``.

Written for Dynamo's ``Data.ImportCSV``, which splits every line at commas without
honouring quotes and turns a cell into a number when it parses as one (a cell with a
``.`` as a double, else as an integer, else text). So: no text cell contains a comma
(replaced by ``;``), a double quote (replaced by ``'``) or a line break (replaced by a
space); every float is written in fixed notation with a ``.``; booleans are ``1``/``0``;
missing values are empty cells. Units: international feet (0.3048 m) and inches.

Spreadsheet safety (CSV injection): a text cell that starts with ``=``, ``+``, ``-``,
``@``, a tab or a carriage return (or with one of the visible ones after leading blanks,
or their full-width forms) gets a leading ``'``. Numeric columns only ever hold numbers,
so a negative coordinate stays a number.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import write_text_atomic
from bridge_pipeline.export._common import (
    CUBE_POSITION_COLUMNS,
    FT_PER_M,
    check_epsg,
    cube_axes,
    geo_info,
    py_value,
    records,
    require_columns,
)

__all__ = ["CODE_VERSION", "REVIT_COLUMNS", "TABLE_5_1_COLUMNS", "safe_csv_text", "write_revit_csv"]

# Bumped when a change of code changes what the Revit CSV writer writes: part of the
# asset's code version (orchestration/versions.py).
CODE_VERSION = "revit-1"

TABLE_5_1_COLUMNS = (
    "General Comments",
    "Area of Defect (in2)",
    "Width of Defect (in)",
    "Cracking",
    "Delamination",
    "Spalling",
    "Dimension for Visualization",
    "Location - Component",
    "Location - Global",
    "Original Image from UAV",
    "Damage Detected Image",
    "Linked Report",
)

_FORMULA_START = ("=", "+", "-", "@", "\t", "\r", "＝", "＋", "－", "＠")
_REPLACE = {",": ";", '"': "'", "\r\n": " ", "\r": " ", "\n": " ", "\t": " "}


def safe_csv_text(value: Any) -> str:
    """Text for one CSV cell that neither a spreadsheet nor ``Data.ImportCSV`` misreads.

    ``None``/NaN give ``""``. Commas become ``;``, double quotes ``'``, line breaks and
    tabs spaces, other control characters are dropped; a value that starts with a formula
    character (``= + - @``, tab, CR, also after leading blanks) gets a leading ``'``.
    """
    value = py_value(value)
    if value is None:
        return ""
    if isinstance(value, list):
        value = " ".join(str(v) for v in value if v is not None)
    s = str(value)
    escape = s[:1] in _FORMULA_START or s.lstrip(" \t\r\n")[:1] in _FORMULA_START
    for old, new in _REPLACE.items():
        s = s.replace(old, new)
    s = "".join(ch for ch in s if ch >= " " or ch == "\t")
    return "'" + s if escape else s


def _num(value: Any, decimals: int) -> str:
    v = py_value(value)
    if v is None or isinstance(v, str | list | dict):
        try:
            v = float(v) if isinstance(v, str) else None
        except ValueError:
            v = None
    if v is None or not math.isfinite(float(v)):
        return ""
    v = float(v)
    if abs(v) < 0.5 * 10.0**-decimals:
        v = 0.0
    return f"{v:.{decimals}f}"


def _int(value: Any) -> str:
    v = py_value(value)
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float) and math.isfinite(v) and v == round(v):
        return str(round(v))
    return ""


def _flag(value: Any) -> str:
    v = py_value(value)
    if v is None:
        return ""
    if isinstance(v, str):
        return {"true": "1", "false": "0", "1": "1", "0": "0"}.get(v.strip().lower(), "")
    return "1" if bool(v) else "0"


def _f(row: Mapping[str, Any], key: str) -> float:
    v = py_value(row.get(key))
    if isinstance(v, bool) or not isinstance(v, int | float):
        return math.nan
    return float(v)


def _plan_box(row: Mapping[str, Any]) -> tuple[float, float, float, float]:
    """Rotation about z (deg) and the plan box (m) that holds the oriented cube.

    The rotation is the azimuth of the cube's most horizontal axis; the box extents are
    the cube's extents along that direction, across it and vertically (exact when one
    cube axis is vertical, as on a deck, a soffit or a vertical face).
    """
    axes = cube_axes(row)  # rows u, v, w
    dims = np.array([_f(row, k) for k in ("dim_length_m", "dim_width_m", "dim_depth_m")])
    dims = np.where(np.isfinite(dims), dims, 0.0)
    k = int(np.argmin(np.abs(axes[:, 2])))
    az = math.atan2(axes[k, 1], axes[k, 0])
    a = np.array([math.cos(az), math.sin(az), 0.0])
    b = np.array([-math.sin(az), math.cos(az), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    ext = [float(np.sum(dims * np.abs(axes @ d))) for d in (a, b, z)]
    deg = math.degrees(az)
    return deg, ext[0], ext[1], ext[2]


_Getter = Callable[[Mapping[str, Any], dict[str, Any]], str]


def _text(key: str) -> _Getter:
    return lambda r, c: safe_csv_text(r.get(key))


def _numcol(key: str, decimals: int, scale: float = 1.0) -> _Getter:
    return lambda r, c: _num(_f(r, key) * scale, decimals)


def _ctx(key: str, decimals: int | None = None) -> _Getter:
    if decimals is None:
        return lambda r, c: safe_csv_text(c.get(key))
    return lambda r, c: _num(c.get(key), decimals)


def _dimension_text(r: Mapping[str, Any], c: dict[str, Any]) -> str:
    dims = [_f(r, k) * FT_PER_M for k in ("dim_length_m", "dim_width_m", "dim_depth_m")]
    if not all(math.isfinite(d) for d in dims):
        return ""
    return "{:.3f} x {:.3f} x {:.3f} ft (length x width x depth)".format(*dims)


def _global_text(r: Mapping[str, Any], c: dict[str, Any]) -> str:
    e, n, h = c["enh_ft"]
    if all(math.isfinite(v) for v in (e, n, h)):
        return safe_csv_text(
            f"E {e:.3f} N {n:.3f} Elev {h:.3f} ft ({c['crs'] or 'CRS unknown'}; shared coordinates)"
        )
    x, y, z = (_f(r, k) * FT_PER_M for k in CUBE_POSITION_COLUMNS)
    if all(math.isfinite(v) for v in (x, y, z)):
        return f"X {x:.3f} Y {y:.3f} Z {z:.3f} ft (local frame; not georeferenced)"
    return ""


# (header, getter); the order of the CSV.
REVIT_COLUMNS: tuple[tuple[str, _Getter], ...] = (
    ("defect_uid", _text("defect_uid")),
    ("General Comments", _text("general_comments")),
    ("Area of Defect (in2)", _numcol("area_in2", 3)),
    ("Width of Defect (in)", _numcol("width_in", 4)),
    ("Cracking", lambda r, c: _flag(r.get("cracking"))),
    ("Delamination", lambda r, c: _flag(r.get("delamination"))),
    ("Spalling", lambda r, c: _flag(r.get("spalling"))),
    ("Dimension for Visualization", _dimension_text),
    ("Location - Component", _text("component")),
    ("Location - Global", _global_text),
    ("Original Image from UAV", _text("original_image")),
    ("Damage Detected Image", _text("detected_image")),
    ("Linked Report", _text("linked_report")),
    ("X (ft)", _numcol("x_local_m", 4, FT_PER_M)),
    ("Y (ft)", _numcol("y_local_m", 4, FT_PER_M)),
    ("Z (ft)", _numcol("z_local_m", 4, FT_PER_M)),
    ("Easting (ft)", lambda r, c: _num(c["enh_ft"][0], 4)),
    ("Northing (ft)", lambda r, c: _num(c["enh_ft"][1], 4)),
    ("Elevation (ft)", lambda r, c: _num(c["enh_ft"][2], 4)),
    ("Cube Length (ft)", _numcol("dim_length_m", 4, FT_PER_M)),
    ("Cube Width (ft)", _numcol("dim_width_m", 4, FT_PER_M)),
    ("Cube Depth (ft)", _numcol("dim_depth_m", 4, FT_PER_M)),
    ("Box Length (ft)", lambda r, c: _num(c["box_m"][1] * FT_PER_M, 4)),
    ("Box Width (ft)", lambda r, c: _num(c["box_m"][2] * FT_PER_M, 4)),
    ("Box Height (ft)", lambda r, c: _num(c["box_m"][3] * FT_PER_M, 4)),
    ("Rotation (deg)", lambda r, c: _num(c["box_m"][0], 3)),
    ("AASHTO Element", lambda r, c: _int(r.get("aashto_element"))),
    ("AASHTO Element Name", _text("aashto_element_name")),
    ("AASHTO Defect", lambda r, c: _int(r.get("aashto_defect"))),
    ("AASHTO Defect Name", _text("aashto_defect_name")),
    ("Condition State", lambda r, c: _int(r.get("condition_state"))),
    ("Condition Basis", _text("condition_basis")),
    ("Quantity", _numcol("quantity", 3)),
    ("Quantity Unit", _text("quantity_unit")),
    ("Status", _text("status")),
    ("Element ID", _text("element_id")),
    ("Element Type", _text("element_type")),
    ("Bridge ID", _text("bridge_id")),
    ("Inspection Date", _text("inspection_date")),
    ("Defect Key", _text("defect_key")),
    ("Previous Inspection Date", _text("previous_inspection_date")),
    ("Previous Defect Key", _text("previous_defect_key")),
    ("Views", lambda r, c: _int(r.get("n_views"))),
    ("Images", _text("images")),
    ("x_local_m", _numcol("x_local_m", 4)),
    ("y_local_m", _numcol("y_local_m", 4)),
    ("z_local_m", _numcol("z_local_m", 4)),
    ("easting_m", _numcol("easting_m", 4)),
    ("northing_m", _numcol("northing_m", 4)),
    ("height_m", _numcol("height_m", 4)),
    ("lat_deg", _numcol("lat_deg", 9)),
    ("lon_deg", _numcol("lon_deg", 9)),
    ("dim_length_m", _numcol("dim_length_m", 4)),
    ("dim_width_m", _numcol("dim_width_m", 4)),
    ("dim_depth_m", _numcol("dim_depth_m", 4)),
    ("box_length_m", lambda r, c: _num(c["box_m"][1], 4)),
    ("box_width_m", lambda r, c: _num(c["box_m"][2], 4)),
    ("box_height_m", lambda r, c: _num(c["box_m"][3], 4)),
    ("length_m", _numcol("length_m", 4)),
    ("max_width_mm", _numcol("max_width_mm", 3)),
    ("mean_width_mm", _numcol("mean_width_mm", 3)),
    ("area_m2", _numcol("area_m2", 6)),
    ("length_change_m", _numcol("length_change_m", 4)),
    ("max_width_change_mm", _numcol("max_width_change_mm", 3)),
    ("area_change_m2", _numcol("area_change_m2", 6)),
    *((k, _numcol(k, 6)) for k in ("u_x", "u_y", "u_z", "v_x", "v_y", "v_z", "w_x", "w_y", "w_z")),
    ("CRS", _ctx("crs")),
    ("EPSG", lambda r, c: _int(c.get("epsg"))),
    ("Origin Easting (m)", _ctx("origin_e_m", 4)),
    ("Origin Northing (m)", _ctx("origin_n_m", 4)),
    ("Origin Height (m)", _ctx("origin_h_m", 4)),
    ("Origin Easting (ft)", lambda r, c: _num(c.get("origin_e_m", math.nan) * FT_PER_M, 4)),
    ("Origin Northing (ft)", lambda r, c: _num(c.get("origin_n_m", math.nan) * FT_PER_M, 4)),
    ("Origin Elevation (ft)", lambda r, c: _num(c.get("origin_h_m", math.nan) * FT_PER_M, 4)),
    ("Point Cloud File", _ctx("point_cloud_file")),
)


def write_revit_csv(
    out_path: str | os.PathLike[str],
    cubes: pd.DataFrame,
    *,
    point_cloud_file: str,
    georeference: Any,
) -> Path:
    """Write the damage cubes as the CSV a Dynamo graph reads (see ``docs/revit.md``).

    Parameters
    ----------
    out_path : path-like
        The ``.csv`` to write (atomically). UTF-8, CRLF line ends, one header row.
    cubes : DataFrame
        ``damage_cubes.parquet`` (table contract section 2); may be empty (header only).
    point_cloud_file : str
        The point cloud the cubes belong to, as the Revit user will find it (e.g.
        ``"element_labels/labelled.las"``); written in every row's ``Point Cloud File``.
    georeference : Georeference or None
        Gives ``CRS``/``EPSG``, the origin columns and the shared coordinates (feet).
        Without it those cells are empty and ``Location - Global`` is local.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ValueError
        Missing contract columns, a ``point_cloud_file`` that ``Data.ImportCSV`` would
        split (comma, quote or line break), or cubes in another EPSG code than the
        georeference.
    """
    require_columns(
        cubes,
        ("defect_uid", *CUBE_POSITION_COLUMNS, "dim_length_m", "dim_width_m", "dim_depth_m"),
        "cubes",
    )
    if any(ch in str(point_cloud_file) for ch in ',"\r\n'):
        raise ValueError(
            f"point_cloud_file {point_cloud_file!r} contains a comma, quote or line break, "
            "which Dynamo's Data.ImportCSV would split; move or rename the file"
        )
    geo = geo_info(georeference)
    ctx: dict[str, Any] = {"point_cloud_file": str(point_cloud_file), "crs": "", "epsg": None}
    if geo is not None:
        check_epsg(cubes, geo.epsg)
        ctx.update(
            crs=f"EPSG:{geo.epsg}",
            epsg=geo.epsg,
            origin_e_m=float(geo.origin_crs_m[0]),
            origin_n_m=float(geo.origin_crs_m[1]),
            origin_h_m=float(geo.origin_crs_m[2]),
        )
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\r\n", quoting=csv.QUOTE_MINIMAL)
    writer.writerow([h for h, _ in REVIT_COLUMNS])
    for row in records(cubes):
        local = np.array([_f(row, k) for k in CUBE_POSITION_COLUMNS])
        if geo is not None:
            enh_m = geo.to_crs(local)[0]
        else:
            enh_m = np.array([_f(row, k) for k in ("easting_m", "northing_m", "height_m")])
        c = {**ctx, "enh_ft": tuple(enh_m * FT_PER_M), "box_m": _plan_box(row)}
        writer.writerow([get(row, c) for _, get in REVIT_COLUMNS])
    return write_text_atomic(out_path, buf.getvalue())
