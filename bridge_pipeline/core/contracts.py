"""The tables one stage writes and another reads: their columns, defined once.

Light on purpose (no stage package is imported to read them). Each table's contract is
a :class:`TableContract`: its file in the stage folder (named in
:mod:`bridge_pipeline.core.layout`), its columns in order, and, where a stage writes it
with explicit types, the kind of each column. Writers conform their frames to it and
readers check what they read against it, so a table that does not follow its contract
fails where it is read, with a message naming the missing columns.

Kinds (``docs/cubes.md``, "Table contracts"): ``"str"`` text, ``"f8"`` float64, ``"i8"``
int64, ``"Int64"`` nullable int64, ``"bool"``, ``"list_str"`` and ``"list_list_f8"``
Python lists (parquet ``list<string>`` / ``list<list<double>>``; JSON text in CSV).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path

__all__ = [
    "CANDIDATES",
    "CANDIDATES_COLUMNS",
    "CATALOGUE",
    "CATALOGUE_COLUMNS",
    "DAMAGE_CUBES",
    "DAMAGE_CUBE_COLUMNS",
    "DAMAGE_CUBE_SCHEMA",
    "DEFECTS",
    "DEFECTS3D",
    "DEFECTS3D_COLUMNS",
    "DEFECT_COLUMNS",
    "ELEMENTS",
    "ELEMENTS_COLUMNS",
    "ELEMENT_CONDITIONS",
    "ELEMENT_CONDITION_COLUMNS",
    "ELEMENT_CONDITION_SCHEMA",
    "TABLE_CONTRACTS",
    "TableContract",
]

_F = "f8"
_XYZ = ("x", "y", "z")


@dataclasses.dataclass(frozen=True)
class TableContract:
    """One table that crosses stages.

    Attributes
    ----------
    name : str
        What the table is and which stage writes it (for messages).
    columns : tuple of str
        Every column, in order.
    required : tuple of str
        The columns a reader needs (all of ``columns`` unless the contract says some are
        optional).
    """

    name: str
    columns: tuple[str, ...]
    required: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.required:
            object.__setattr__(self, "required", self.columns)

    def missing(self, columns: Iterable[str]) -> list[str]:
        have = set(columns)
        return [c for c in self.required if c not in have]

    def check(self, df, what: str | Path | None = None) -> None:
        """Raise ``ValueError`` naming the required columns ``df`` lacks."""
        missing = self.missing(df.columns)
        if missing:
            where = f" ({what})" if what else ""
            raise ValueError(
                f"{self.name}{where} is missing column(s) {missing}; it does not follow the "
                f"table contract (it has {list(df.columns)}): rerun the stage that writes it"
            )

    def read(self, path: str | Path):
        """Read the table at ``path`` (Parquet) and check it against the contract."""
        import pandas as pd

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no {self.name} at {path}: run the stage that writes it first")
        df = pd.read_parquet(path)
        self.check(df, path)
        return df


# flight_images/catalogue.parquet: one row per usable photo (docs/ingest.md)
CATALOGUE_COLUMNS = (
    "file", "sha256", "bytes", "width", "height", "camera_make", "camera_model",
    "focal_length_mm", "focal_length_35mm", "capture_time", "gps_latitude",
    "gps_longitude", "gps_altitude_m", "relative_altitude_m", "gimbal_pitch_deg",
    "gimbal_yaw_deg", "gimbal_roll_deg", "flight_yaw_deg", "bit_depth", "mode", "has_gps",
)  # fmt: skip

# defect_masks/defects.parquet: one row per connected defect in a photo (docs/defects.md)
DEFECT_COLUMNS = (
    "image", "defect_id", "type", "score", "area_px", "length_px", "max_width_px",
    "mean_width_px", "orientation_deg", "bbox_x_px", "bbox_y_px", "bbox_w_px", "bbox_h_px",
    "centroid_x_px", "centroid_y_px", "contour_xy_px",
)  # fmt: skip

# element_labels/elements.parquet: one row per bridge element (docs/elements.md)
ELEMENTS_COLUMNS = (
    "element_index", "element_id", "name", "type", "aashto_element", "unit", "quantity",
    "quantity_metric", "metric_unit", "point_count", "bbox_min_x_m", "bbox_max_x_m",
    "bbox_min_y_m", "bbox_max_y_m", "bbox_min_z_m", "bbox_max_z_m",
)  # fmt: skip

# mapped_defects/defects3d.parquet, one row per physical defect (docs/mapping.md)
DEFECTS3D_COLUMNS = (
    "defect_key", "type", "element_id", "element_name", "element_type", "aashto_element",
    "centroid_x_m", "centroid_y_m", "centroid_z_m", "easting_m", "northing_m", "height_m",
    "epsg", "normal_x", "normal_y", "normal_z",
    "box_u_x", "box_u_y", "box_u_z", "box_v_x", "box_v_y", "box_v_z",
    "box_extent_u_m", "box_extent_v_m", "length_m", "max_width_mm", "mean_width_mm",
    "area_m2", "polyline_local_m", "n_views", "length_views", "images", "best_image",
    "best_image_defect_id", "gsd_mm", "width_gsd_mm", "score",
    "views_looking", "views_detecting",
)  # fmt: skip

# mapped_defects/candidates.parquet: defects not confirmed across views (not in the
# record), the same columns and why each is a candidate
CANDIDATES_COLUMNS = (*DEFECTS3D_COLUMNS, "confirm_reason")

# damage_cubes/damage_cubes.parquet (docs/cubes.md, section 2; report Table 5.1)
DAMAGE_CUBE_SCHEMA: tuple[tuple[str, str], ...] = (
    ("bridge_id", "str"),
    ("inspection_date", "str"),
    ("defect_uid", "str"),
    ("defect_key", "str"),
    ("status", "str"),
    ("previous_inspection_date", "str"),
    ("previous_defect_key", "str"),
    ("general_comments", "str"),
    ("area_in2", _F),
    ("width_in", _F),
    ("cracking", "bool"),
    ("delamination", "bool"),
    ("spalling", "bool"),
    ("dim_length_m", _F),
    ("dim_width_m", _F),
    ("dim_depth_m", _F),
    ("component", "str"),
    ("element_id", "str"),
    ("element_type", "str"),
    ("aashto_element", "Int64"),
    ("aashto_element_name", "str"),
    ("aashto_defect", "i8"),
    ("aashto_defect_name", "str"),
    ("condition_state", "i8"),
    ("condition_basis", "str"),
    ("x_local_m", _F),
    ("y_local_m", _F),
    ("z_local_m", _F),
    ("easting_m", _F),
    ("northing_m", _F),
    ("height_m", _F),
    ("epsg", "i8"),
    ("lat_deg", _F),
    ("lon_deg", _F),
    *((f"{a}_{c}", _F) for a in "uvw" for c in _XYZ),
    ("length_m", _F),
    ("max_width_mm", _F),
    ("mean_width_mm", _F),
    ("area_m2", _F),
    ("quantity", _F),
    ("quantity_unit", "str"),
    ("length_change_m", _F),
    ("max_width_change_mm", _F),
    ("area_change_m2", _F),
    ("original_image", "str"),
    ("detected_image", "str"),
    ("linked_report", "str"),
    ("n_views", "i8"),
    ("images", "list_str"),
    ("polyline_crs_m", "list_list_f8"),
)
DAMAGE_CUBE_COLUMNS: tuple[str, ...] = tuple(c for c, _ in DAMAGE_CUBE_SCHEMA)

ELEMENT_CONDITION_SCHEMA: tuple[tuple[str, str], ...] = (
    ("bridge_id", "str"),
    ("inspection_date", "str"),
    ("element_id", "str"),
    ("element_name", "str"),
    ("element_type", "str"),
    ("aashto_element", "Int64"),
    ("aashto_defect", "Int64"),
    ("parent_element", "Int64"),
    ("total_quantity", _F),
    ("unit", "str"),
    ("cs1_quantity", _F),
    ("cs2_quantity", _F),
    ("cs3_quantity", _F),
    ("cs4_quantity", _F),
    ("defect_count", "i8"),
    ("note", "str"),
)
ELEMENT_CONDITION_COLUMNS: tuple[str, ...] = tuple(c for c, _ in ELEMENT_CONDITION_SCHEMA)


CATALOGUE = TableContract("the photo catalogue of flight_images", CATALOGUE_COLUMNS, ("file",))
DEFECTS = TableContract("the defect table of defect_masks", DEFECT_COLUMNS)
ELEMENTS = TableContract(
    "the element table of element_labels",
    ELEMENTS_COLUMNS,
    ("element_id", "name", "type", "aashto_element", "unit", "quantity"),
)
DEFECTS3D = TableContract("the 3-D defect table of mapped_defects", DEFECTS3D_COLUMNS)
CANDIDATES = TableContract("the candidate table of mapped_defects", CANDIDATES_COLUMNS)
DAMAGE_CUBES = TableContract("the damage-cube table of damage_cubes", DAMAGE_CUBE_COLUMNS)
ELEMENT_CONDITIONS = TableContract(
    "the element condition table of damage_cubes", ELEMENT_CONDITION_COLUMNS
)

# every table that crosses stages (the contract test writes and reads each)
TABLE_CONTRACTS: tuple[TableContract, ...] = (
    CATALOGUE,
    DEFECTS,
    ELEMENTS,
    DEFECTS3D,
    CANDIDATES,
    DAMAGE_CUBES,
    ELEMENT_CONDITIONS,
)
