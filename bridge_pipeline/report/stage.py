"""Stage entry point: the viewer, the summary page and its thumbnails for one inspection.

``run_report`` is what the Dagster asset ``inspection_report`` calls. It writes into an
empty folder the store swaps in whole::

    out_dir/
        index.html        the inspection summary (what damage cubes link as their report)
        viewer.html       the offline 3-D viewer
        thumbnails/*.jpg  crops of the worst defects' overlays
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from bridge_pipeline.elements.io import no_bridge_reason, read_inspection_cloud
from bridge_pipeline.report.summary import make_thumbnail, worst_defects, write_report
from bridge_pipeline.report.viewer import write_viewer

__all__ = ["EXPORT_FILES", "ReportResult", "export_links", "run_report"]

# The files the summary page links, as (label, pattern in the inspection folder).
EXPORT_FILES = (
    ("Damage cubes (CSV)", "damage_cubes/damage_cubes.csv"),
    ("Element condition record (CSV)", "damage_cubes/element_conditions.csv"),
    ("IFC 4.3 model", "ifc_export/*.ifc"),
    ("Revit / Dynamo CSV", "revit_csv/*.csv"),
    ("GeoPackage", "gis_layers/*.gpkg"),
)


@dataclasses.dataclass(frozen=True)
class ReportResult:
    out_dir: Path
    report: Path
    viewer: Path
    thumbnails: int
    points: int


def export_links(inspection_dir: Path) -> dict[str, str]:
    """Links from the summary page (one folder below the inspection) to the export files
    the inspection has."""
    inspection_dir = Path(inspection_dir)
    return {
        label: f"../{path.relative_to(inspection_dir).as_posix()}"
        for label, pattern in EXPORT_FILES
        for path in sorted(inspection_dir.glob(pattern))[:1]
    }


def run_report(
    out_dir: Path,
    *,
    bridge_id: str,
    inspection_date: str,
    cubes: pd.DataFrame,
    conditions: pd.DataFrame,
    mapped: pd.DataFrame,
    defects_dir: Path,
    cloud_dir: Path,
    elements_dir: Path | None = None,
    origin_crs_m: tuple[float, float, float] | None = None,
    previous_cubes: pd.DataFrame | None = None,
    previous_date: str | None = None,
    files: Mapping[str, str] | None = None,
    max_thumbnails: int = 12,
    candidates: pd.DataFrame | None = None,
) -> ReportResult:
    """Write the summary page, the viewer and the worst defects' thumbnails.

    Parameters
    ----------
    cubes, conditions : DataFrame
        ``damage_cubes.parquet`` and ``element_conditions.parquet``.
    mapped : DataFrame
        ``mapped_defects/defects3d.parquet`` (the best photo of each defect).
    defects_dir : Path
        ``defect_masks`` (its ``defects.parquet`` boxes and ``overlays/``).
    cloud_dir, elements_dir : Path
        ``georeferenced_cloud`` and, when materialized, ``element_labels``.
    files : mapping of label to href relative to ``out_dir``
        Export files to link from the page.
    candidates : DataFrame, optional
        ``mapped_defects/candidates.parquet``, listed on the page as unconfirmed.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cloud = read_inspection_cloud(elements_dir, Path(cloud_dir))
    viewer = write_viewer(
        out_dir / "viewer.html",
        points_xyz_local=cloud.xyz,
        point_element_index=cloud.element_index,
        elements=cloud.elements,
        cubes=cubes,
        previous_cubes=previous_cubes,
        title=f"{bridge_id} {inspection_date}",
        points_rgb=cloud.rgb,
        origin_crs_m=origin_crs_m,
    )
    thumbs: dict[str, Path] = {}
    table_path = Path(defects_dir) / "defects.parquet"
    boxes = pd.read_parquet(table_path) if table_path.is_file() else pd.DataFrame()
    best = mapped.set_index("defect_key") if len(mapped) else None
    for _, cube in worst_defects(cubes, n=max_thumbnails).iterrows():
        if best is None or cube["defect_key"] not in best.index:
            continue
        m = best.loc[cube["defect_key"]]
        overlay = Path(defects_dir) / "overlays" / f"{m['best_image']}.jpg"
        if not overlay.is_file() or boxes.empty:
            continue
        row = boxes[
            (boxes["image"] == m["best_image"]) & (boxes["defect_id"] == m["best_image_defect_id"])
        ]
        bbox = None
        if len(row):
            r = row.iloc[0]
            x0, y0 = float(r["bbox_x_px"]), float(r["bbox_y_px"])
            bbox = [x0, y0, x0 + float(r["bbox_w_px"]), y0 + float(r["bbox_h_px"])]
        thumbs[cube["defect_uid"]] = make_thumbnail(
            overlay, out_dir / "thumbnails" / f"{cube['defect_uid']}.jpg", bbox_px=bbox
        )
    report = write_report(
        out_dir / "index.html",
        bridge_id=bridge_id,
        inspection_date=inspection_date,
        cubes=cubes,
        conditions=conditions,
        previous_date=previous_date,
        thumbnails=thumbs,
        viewer_href="viewer.html",
        files=files,
        candidates=candidates,
        no_bridge=no_bridge_reason(elements_dir),
    )
    return ReportResult(out_dir, report, viewer, len(thumbs), len(cloud.xyz))
