"""Column contracts of the damage-cube tables and the checks on the stage's inputs.

:data:`DAMAGE_CUBE_SCHEMA` and :data:`ELEMENT_CONDITION_SCHEMA` are the sections 2 and 3
of the table contracts (``docs/cubes.md``), in column order, each column with its kind:

``"str"``
    text (pandas ``str``; missing values allowed only where the contract says "or null")
``"f8"``, ``"i8"``, ``"Int64"``, ``"bool"``
    float64, int64, nullable Int64, bool
``"list_str"``, ``"list_list_f8"``
    Python lists (parquet ``list<string>`` / ``list<list<double>>``; JSON text in CSV)

Additions to the contract: ``polyline_crs_m`` (last column of the damage cubes: the
defect's polyline or outline in CRS coordinates, what the next inspection matches
against) and ``note`` (last column of the element conditions: why a row was capped or
has no quantity; empty otherwise).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from bridge_pipeline.core.contracts import (
    DAMAGE_CUBE_COLUMNS,
    DAMAGE_CUBE_SCHEMA,
    DEFECTS3D_COLUMNS,
    ELEMENT_CONDITION_COLUMNS,
    ELEMENT_CONDITION_SCHEMA,
    ELEMENTS,
)
from bridge_pipeline.core.tables import require_columns

__all__ = [
    "DAMAGE_CUBE_COLUMNS",
    "DAMAGE_CUBE_SCHEMA",
    "DEFECTS3D_REQUIRED",
    "ELEMENTS_REQUIRED",
    "ELEMENT_CONDITION_COLUMNS",
    "ELEMENT_CONDITION_SCHEMA",
    "PREVIOUS_REQUIRED",
    "arrow_schema",
    "conform",
    "empty_frame",
    "require_columns",
    "to_csv_frame",
]

_XYZ = ("x", "y", "z")


# What mapped_defects writes, less what this stage can do without.
_DEFECTS3D_OPTIONAL = (
    "easting_m",
    "northing_m",
    "height_m",
    "epsg",
    "length_views",
    "best_image_defect_id",
    "gsd_mm",
    "width_gsd_mm",
    "score",
    "views_looking",
    "views_detecting",
)
DEFECTS3D_REQUIRED: tuple[str, ...] = tuple(
    c for c in DEFECTS3D_COLUMNS if c not in _DEFECTS3D_OPTIONAL
)
"""Columns of ``defects3d.parquet`` the stage reads (the CRS columns are optional)."""

ELEMENTS_REQUIRED: tuple[str, ...] = ELEMENTS.required
"""Columns of the element table the stage reads (the ELEMENTS contract's required ones;
bbox columns optional, for "ft")."""

PREVIOUS_REQUIRED: tuple[str, ...] = (
    "bridge_id",
    "inspection_date",
    "defect_uid",
    "defect_key",
    "element_id",
    "component",
    "aashto_defect",
    "condition_state",
    "easting_m",
    "northing_m",
    "height_m",
    "epsg",
    *(f"{a}_{c}" for a in "uvw" for c in _XYZ),
    "length_m",
    "max_width_mm",
    "area_m2",
)
"""Columns of a previous ``damage_cubes.parquet`` used for matching."""

_ARROW = {
    "str": pa.string(),
    "f8": pa.float64(),
    "i8": pa.int64(),
    "Int64": pa.int64(),
    "bool": pa.bool_(),
    "list_str": pa.list_(pa.string()),
    "list_list_f8": pa.list_(pa.list_(pa.float64())),
}
_PANDAS = {"str": "str", "f8": "float64", "i8": "int64", "Int64": "Int64", "bool": "bool"}


def arrow_schema(schema: Sequence[tuple[str, str]]) -> pa.Schema:
    """The pyarrow schema of a table contract (explicit, so empty tables keep list types)."""
    return pa.schema([pa.field(c, _ARROW[k]) for c, k in schema])


def empty_frame(schema: Sequence[tuple[str, str]]) -> pd.DataFrame:
    """A table with no rows and every column of ``schema`` in its dtype."""
    return conform(pd.DataFrame({c: [] for c, _ in schema}), schema)


def _as_list(v: Any) -> list:
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return []
    if isinstance(v, str):
        return json.loads(v)
    return [_as_list(x) if isinstance(x, (list, tuple, np.ndarray)) else x for x in v]


def conform(df: pd.DataFrame, schema: Sequence[tuple[str, str]]) -> pd.DataFrame:
    """``df``'s columns of ``schema``, in its order and dtypes (lists as Python lists).

    Raises
    ------
    ValueError
        Naming a missing column or one whose values do not fit its kind.
    """
    require_columns(df, [c for c, _ in schema], "table")
    out: dict[str, Any] = {}
    for col, kind in schema:
        s = df[col]
        try:
            if kind == "str":
                out[col] = s.astype(object).where(s.notna(), None).astype("str")
            elif kind in ("list_str", "list_list_f8"):
                vals = [_as_list(v) for v in s.tolist()]
                out[col] = pd.Series(vals, index=df.index, dtype=object)
            elif kind == "bool":
                out[col] = s.astype(bool)
            elif kind == "i8":
                out[col] = pd.to_numeric(s).astype("int64")
            elif kind == "Int64":
                out[col] = pd.to_numeric(s.astype(object).where(s.notna(), None)).astype("Int64")
            else:
                out[col] = pd.to_numeric(s).astype(_PANDAS[kind])
        except (TypeError, ValueError, json.JSONDecodeError) as exc:
            raise ValueError(f"column {col!r} does not hold {kind} values: {exc}") from exc
    return pd.DataFrame({c: v.reset_index(drop=True) for c, v in out.items()})


def to_csv_frame(df: pd.DataFrame, schema: Sequence[tuple[str, str]]) -> pd.DataFrame:
    """A copy for CSV: list columns as JSON text."""
    out = df.copy()
    for col, kind in schema:
        if kind in ("list_str", "list_list_f8"):
            out[col] = [json.dumps(v) for v in out[col].tolist()]
    return out
