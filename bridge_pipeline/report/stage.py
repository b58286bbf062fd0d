"""Stage entry point: the viewer, the summary page and its thumbnails for one inspection.

``run_report`` is what the Dagster asset ``inspection_report`` calls. It writes into an
empty folder the store swaps in whole (file names of
:class:`~bridge_pipeline.core.layout.ReportLayout`): the inspection summary (what damage
cubes link as their report), the offline 3-D viewer, and crops of the worst defects'
overlays in the thumbnails folder.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path, PurePosixPath

import pandas as pd

from bridge_pipeline.core.contracts import DEFECTS
from bridge_pipeline.core.layout import (
    IMAGE_SUFFIXES,
    CloudLayout,
    DefectsLayout,
    ElementsLayout,
    InspectionLayout,
    PhotoId,
    ReportLayout,
)
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline.cubes import read_damage_cubes, read_element_conditions
from bridge_pipeline.elements.io import no_bridge_reason, read_inspection_cloud
from bridge_pipeline.export import flight_bridge_name
from bridge_pipeline.mapping import read_candidates, read_defects3d
from bridge_pipeline.reconstruction import read_georeference
from bridge_pipeline.report.summary import make_thumbnail, worst_defects, write_report
from bridge_pipeline.report.viewer import write_viewer

__all__ = ["CODE_VERSION", "ReportResult", "export_links", "report_inspection", "run_report"]

# Bumped when a change of code changes what the report and the viewer show: part of the
# asset's code version (orchestration/versions.py).
CODE_VERSION = "report-3"


@dataclasses.dataclass(frozen=True)
class ReportResult:
    out_dir: Path
    report: Path
    viewer: Path
    thumbnails: int
    points: int


def _export_files(inspection: InspectionLayout) -> tuple[tuple[str, Path], ...]:
    """The files the summary page links, as (label, path), in the page's order."""
    key = inspection.key
    return (
        ("Damage cubes (CSV)", inspection.cubes.csv),
        ("Element condition record (CSV)", inspection.cubes.conditions_csv),
        ("IFC 4.3 model", inspection.ifc.ifc(key)),
        ("Revit / Dynamo CSV", inspection.revit.csv),
        ("GeoPackage", inspection.gis.gpkg(key)),
    )


def export_links(inspection: InspectionLayout | Path) -> dict[str, str]:
    """Links from the summary page (one folder below the inspection) to the export files
    the inspection has.

    ``inspection`` is the inspection's layout, or its folder in a store
    (``<store>/<bridge>/<date>``).
    """
    if not isinstance(inspection, InspectionLayout):
        folder = Path(inspection)
        inspection = InspectionLayout(
            LocalArtifactStore(folder.parent.parent), InspectionKey(folder.parent.name, folder.name)
        )
    return {
        label: f"../{path.relative_to(inspection.dir).as_posix()}"
        for label, path in _export_files(inspection)
        if path.is_file()
    }


def _overlay(defects: DefectsLayout, photo: object) -> Path | None:
    """The defect stage's overlay of a per-photo table's photo (its upload path, or
    already its file-safe name), or None when the value names no photo."""
    s = str(photo)
    try:
        if "/" in s or PurePosixPath(s).suffix.lower() in IMAGE_SUFFIXES:
            return defects.overlay(PhotoId(s))
        return defects.overlay(s)
    except ValueError:
        return None


def _thumbnails(
    out: ReportLayout,
    defects: DefectsLayout,
    cubes: pd.DataFrame,
    mapped: pd.DataFrame,
    max_thumbnails: int,
) -> dict[str, Path]:
    """Crops of the worst defects' overlays (the mapped defect's best photo, around the
    defect's box in it, px), by ``defect_uid``; defects without an overlay get none."""
    thumbs: dict[str, Path] = {}
    table_path = defects.table
    boxes = DEFECTS.read(table_path) if table_path.is_file() else pd.DataFrame()
    best = mapped.set_index("defect_key") if len(mapped) else None
    for _, cube in worst_defects(cubes, n=max_thumbnails).iterrows():
        if best is None or cube["defect_key"] not in best.index:
            continue
        m = best.loc[cube["defect_key"]]
        overlay = _overlay(defects, m["best_image"])
        if overlay is None or not overlay.is_file() or boxes.empty:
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
            overlay, out.thumbnails_dir / f"{cube['defect_uid']}.jpg", bbox_px=bbox
        )
    return thumbs


def run_report(
    out_dir: ReportLayout | Path,
    *,
    bridge_id: str,
    inspection_date: str,
    cubes: pd.DataFrame,
    conditions: pd.DataFrame,
    mapped: pd.DataFrame,
    defects_dir: DefectsLayout | Path,
    cloud_dir: CloudLayout | Path,
    elements_dir: ElementsLayout | Path | None = None,
    origin_crs_m: tuple[float, float, float] | None = None,
    previous_cubes: pd.DataFrame | None = None,
    previous_date: str | None = None,
    files: Mapping[str, str] | None = None,
    max_thumbnails: int = 12,
    candidates: pd.DataFrame | None = None,
    bridge_name: str | None = None,
) -> ReportResult:
    """Write the summary page, the viewer and the worst defects' thumbnails.

    Parameters
    ----------
    out_dir : ReportLayout or Path
        The (empty) folder to write into.
    cubes, conditions : DataFrame
        The damage cubes and the element condition record (``damage_cubes``).
    mapped : DataFrame
        The mapped defects (``mapped_defects``: the best photo of each defect).
    defects_dir : DefectsLayout or Path
        ``defect_masks`` (its defect table's boxes and its overlays).
    cloud_dir, elements_dir : CloudLayout, ElementsLayout or Path
        ``georeferenced_cloud`` and, when materialized, ``element_labels``.
    files : mapping of label to href relative to ``out_dir``
        Export files to link from the page.
    candidates : DataFrame, optional
        ``mapped_defects``' candidates, listed on the page as unconfirmed.
    bridge_name : str, optional
        The bridge's name for the page's title (see
        :func:`~bridge_pipeline.export.flight_bridge_name`); the bridge id without it.
    """
    out = ReportLayout.of(out_dir)
    out.dir.mkdir(parents=True, exist_ok=True)
    cloud = read_inspection_cloud(elements_dir, cloud_dir)
    viewer = write_viewer(
        out.viewer,
        points_xyz_local=cloud.xyz,
        point_element_index=cloud.element_index,
        elements=cloud.elements,
        cubes=cubes,
        previous_cubes=previous_cubes,
        title=f"{bridge_id} {inspection_date}",
        points_rgb=cloud.rgb,
        origin_crs_m=origin_crs_m,
    )
    thumbs = _thumbnails(out, DefectsLayout.of(defects_dir), cubes, mapped, max_thumbnails)
    report = write_report(
        out.index,
        bridge_id=bridge_id,
        inspection_date=inspection_date,
        cubes=cubes,
        conditions=conditions,
        previous_date=previous_date,
        thumbnails=thumbs,
        viewer_href=out.viewer.relative_to(out.dir).as_posix(),
        files=files,
        candidates=candidates,
        no_bridge=no_bridge_reason(elements_dir),
        bridge_name=bridge_name,
    )
    return ReportResult(out.dir, report, viewer, len(thumbs), len(cloud.xyz))


def report_inspection(
    lay: InspectionLayout, out: ReportLayout, *, previous: InspectionLayout | None = None
) -> ReportResult:
    """The inspection's report and viewer from its layout (:func:`run_report`): the cubes,
    condition record, mapped defects and candidates, the defect overlays, the cloud and
    elements, the exports' links, and ``previous``'s cubes behind the viewer's toggle."""
    geo = read_georeference(lay.sparse)
    return run_report(
        out,
        bridge_id=lay.key.bridge,
        inspection_date=lay.key.date,
        cubes=read_damage_cubes(lay.cubes).damage_cubes,
        conditions=read_element_conditions(lay.cubes),
        mapped=read_defects3d(lay.mapping),
        candidates=read_candidates(lay.mapping),
        defects_dir=lay.defects,
        cloud_dir=lay.cloud,
        elements_dir=lay.elements if lay.has(ElementsLayout) else None,
        origin_crs_m=geo.origin_crs_m if geo.georeferenced else None,
        previous_cubes=read_damage_cubes(previous.cubes).damage_cubes if previous else None,
        previous_date=previous.key.date if previous else None,
        files=export_links(lay),
        bridge_name=flight_bridge_name(lay.images, lay.key.bridge),
    )
