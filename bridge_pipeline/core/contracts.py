"""Columns of the tables one stage writes and another reads, defined once (light: no
stage package is imported to read them)."""

from __future__ import annotations

__all__ = ["CANDIDATES_COLUMNS", "DEFECTS3D_COLUMNS"]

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
