"""Asset ``mapped_defects``: every defect on the surface in 3-D, measured in m and mm.

A thin adapter over :func:`bridge_pipeline.mapping.run_mapping`. It uses the element
labels of the same inspection when ``element_labels`` has been materialized (each defect
then names its element); without them the defects are mapped and measured, and their
element is left empty (metadata says so).
"""

from dagster import (
    AssetCheckResult,
    AssetCheckSeverity,
    AssetCheckSpec,
    AssetExecutionContext,
    Config,
    Failure,
    MaterializeResult,
    MetadataValue,
    asset,
)
from pydantic import Field

from bridge_pipeline.core.layout import UPLOAD_GAUGES_FILE, ElementsLayout, MappingLayout
from bridge_pipeline.mapping import MAPPING_PRESETS, MappingError, run_mapping
from bridge_pipeline.orchestration.assets.defect_masks import defect_masks
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.georeferenced_cloud import georeferenced_cloud
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.presets import preset_with_overrides
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


class MappedDefectsConfig(Config):
    preset: str = Field(default="default", description=f"one of {sorted(MAPPING_PRESETS)}")
    cell_px: int | None = Field(default=None, description="visibility cell (px); 0 = automatic")


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(MappingLayout.stage),
    deps=[flight_images, sparse_reconstruction, georeferenced_cloud, defect_masks, element_labels],
    code_version=code_version("mapped_defects"),
    group_name="damage",
    kinds={"numpy", "parquet"},
    check_specs=[
        AssetCheckSpec(
            "mapped_share",
            asset=MappingLayout.stage,
            blocking=False,
            description="At least half the defects detected in the photos found a surface in "
            "the point cloud; a failure means a sparse or misaligned cloud, and the defects "
            "that found none are missing from the 3-D record.",
        ),
        AssetCheckSpec(
            "width_calibration",
            asset=MappingLayout.stage,
            blocking=False,
            description="Photometric crack widths are calibrated to the site comparator "
            f"readings ({UPLOAD_GAUGES_FILE}); a failure means the widths, and the condition "
            "states that depend on them, read the crack as photographed, margin included.",
        ),
    ],
    description="Defects lifted from each photo onto the surface it sees (z-buffered cloud, "
    "plane under each defect), merged over photos, measured in m / mm / m2, with element.",
)
def mapped_defects(
    context: AssetExecutionContext, config: MappedDefectsConfig, store: StoreResource
) -> MaterializeResult:
    cfg = preset_with_overrides(MAPPING_PRESETS, config.preset, cell_px=config.cell_px)
    lay = store.layout(inspection_key(context))
    elements = lay.elements if lay.has(ElementsLayout) else None

    def progress(done: int, total: int, name: str) -> None:
        if done % 10 == 0 or done == total:
            context.log.info(f"mapping: {done}/{total} photos ({name})")

    try:
        with lay.writing(MappingLayout) as out:
            result = run_mapping(
                lay.sparse,
                lay.cloud,
                lay.defects,
                out,
                elements_dir=elements,
                images_dir=lay.images,
                gauges_csv=lay.images.gauges_csv,
                config=cfg,
                progress=progress,
            )
    except MappingError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    s = result.summary
    done = lay.mapping
    preview = done.preview_top
    return MaterializeResult(
        metadata={
            "defects": s["defects"],
            "candidates": s["candidates"],
            "confirmation": MetadataValue.json(s["confirmation"]),
            "defects_by_type": MetadataValue.json(s["defects_by_type"]),
            "without_element": s["defects_without_element"],
            "elements": "element_labels"
            if elements is not None
            else "none (element_labels not materialized)",
            "observations": MetadataValue.json(s["observations"]),
            "crack_length_m_total": s["crack_length_m_total"],
            "seconds_per_image": s["seconds_per_image_mean"],
            "width_method": s["width_method"],
            "width_calibration": MetadataValue.json(_calibration_md(s["width_calibration"])),
            "epsg": s["epsg"] or 0,
            "config": f"{config.preset} ({s['config_hash'][:8]})",
            "table": MetadataValue.path(str(done.table)),
            **(
                {"preview": image_md(preview, title="defects from above")}
                if preview.is_file()
                else {}
            ),
        },
        check_results=[_mapped_share_check(s), _calibration_check(s)],
    )


def _mapped_share_check(s: dict) -> AssetCheckResult:
    """WARN when fewer than half the photo defects found a surface in the cloud (a sparse
    or misaligned cloud): the mapped ones stand, the others are missing from 3-D."""
    o = s["observations"]
    total = sum(o.values())
    share = o["mapped"] / total if total else 1.0
    return AssetCheckResult(
        check_name="mapped_share",
        passed=share >= 0.5,
        severity=AssetCheckSeverity.WARN,
        description=f"{o['mapped']} of {total} photo defects mapped ({100 * share:.0f} %), "
        f"{s['defects'] + s['candidates']} defects after merging ({s['defects']} confirmed "
        f"across views, {s['candidates']} candidates); {o['no_surface']} had no surface under them "
        f"in the cloud, {o['grazing']} were seen edge-on, {o['not_registered']} were on "
        "photos the model did not register",
        metadata={"mapped_share": round(share, 3), **{k: int(v) for k, v in o.items()}},
    )


def _calibration_md(cal: dict) -> dict:
    """The site-reading calibration without the per-reading lists (in the summary)."""
    return {k: v for k, v in cal.items() if not isinstance(v, list | tuple)}


def _calibration_check(s: dict) -> AssetCheckResult:
    """WARN when crack widths are photometric but not calibrated to site readings: on
    their own they read the crack as photographed, margin included (docs/mapping.md)."""
    cal = s["width_calibration"]
    photometric = s["width_method"].startswith("photometric")
    ok = not photometric or bool(cal.get("applied"))
    if cal.get("applied"):
        text = (
            f"photometric widths calibrated to {cal['used']} of {cal['readings']} site "
            f"readings ({cal['model']}; median residual {cal['residual_median_mm']:.2f} mm)"
        )
    elif photometric:
        text = (
            f"photometric widths are not calibrated ({cal['why']}): they include the "
            f"crack's darkened margin and read too wide; add {UPLOAD_GAUGES_FILE} to the upload"
        )
    else:
        text = f"mask widths (whole pixels); {cal['why']}"
    return AssetCheckResult(
        check_name="width_calibration",
        passed=ok,
        severity=AssetCheckSeverity.WARN,
        description=text,
    )
