"""Asset ``growth_diffs``: crack growth since the previous inspection of the same bridge.

A thin adapter over :func:`bridge_pipeline.growth.run_growth`. The baseline is the latest
earlier inspection of the bridge whose images, sparse model and defect masks all finished
(``orchestration.previous``: the one rule, through ``InspectionLayout.previous``), or the
date given in the config; the first inspection of a bridge materializes an explicit
"no baseline" result. The baseline's key is recorded in the metadata: a rerun of an
earlier inspection does not mark this one stale by itself (rematerialize it, or backfill
the bridge's later dates).
"""

from dagster import AssetExecutionContext, Config, Failure, MaterializeResult, MetadataValue, asset
from pydantic import Field

from bridge_pipeline.core.layout import GrowthLayout
from bridge_pipeline.growth import (
    GROWTH_PRESETS,
    GrowthError,
    GrowthResult,
    no_baseline_result,
    run_growth,
)
from bridge_pipeline.orchestration.assets.defect_masks import defect_masks
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.presets import preset_with_overrides
from bridge_pipeline.orchestration.previous import previous_inspection
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


class GrowthDiffsConfig(Config):
    preset: str = Field(default="default", description=f"one of {sorted(GROWTH_PRESETS)}")
    previous_date: str | None = Field(
        default=None,
        description="compare with this inspection date of the same bridge instead of the "
        "latest earlier one",
    )


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(GrowthLayout.stage),
    deps=[flight_images, sparse_reconstruction, defect_masks],
    code_version=code_version("growth_diffs"),
    group_name="defects",
    kinds={"opencv", "parquet"},
    description="Each photo paired (by pose) with the previous inspection's photo of the same "
    "surface, aligned (SIFT + RANSAC homography) and differenced: growth masks, overlays, "
    "a pair table.",
)
def growth_diffs(
    context: AssetExecutionContext, config: GrowthDiffsConfig, store: StoreResource
) -> MaterializeResult:
    cfg = preset_with_overrides(GROWTH_PRESETS, config.preset)
    lay = store.layout(inspection_key(context))
    try:
        prev = previous_inspection(GrowthLayout.stage, lay, config.previous_date)
    except ValueError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    try:
        with lay.writing(GrowthLayout) as out:
            if prev is None:
                result = no_baseline_result(
                    out,
                    f"no earlier inspection of {lay.key.bridge} with images, a sparse model "
                    "and defect masks: this is the baseline for the next one",
                    cfg,
                )
            else:
                result = run_growth(
                    lay.images,
                    lay.sparse,
                    lay.defects,
                    prev.images,
                    prev.sparse,
                    prev.defects,
                    out,
                    cfg,
                    previous_key=str(prev.key),
                    progress=lambda i, n, name: context.log.debug(f"growth {i}/{n}: {name}"),
                )
    except GrowthError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    return MaterializeResult(metadata=_metadata(result, lay.growth, config.preset))


def _metadata(result: GrowthResult, done: GrowthLayout, preset: str) -> dict:
    """The asset's metadata: the result's figures, the pair table, one overlay."""
    overlay = next(iter(sorted(done.overlays_dir.glob("*.jpg"))), None)
    return {
        "status": result.status,
        "previous_inspection": result.previous_key or "none",
        **({"reason": result.reason} if result.reason else {}),
        "pairs": f"{result.n_paired} of {result.n_images} photos paired, "
        f"{result.n_aligned} aligned",
        "not_aligned": result.n_not_aligned,
        "no_pair": result.n_no_pair,
        "residual_px_median": result.residual_px_median
        if result.residual_px_median is not None
        else float("nan"),
        "grown_length_px": round(result.grown_length_px, 1),
        "grown_area_px": result.grown_area_px,
        "grown_area_defect_px": result.grown_area_defect_px,
        "alignment_model": result.alignment_model,
        "config": f"{preset} ({result.config_hash[:8]})",
        "pairs_table": MetadataValue.path(str(done.pairs)),
        **({"overlay": image_md(overlay, max_px=960)} if overlay else {}),
    }
