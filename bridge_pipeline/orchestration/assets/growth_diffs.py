"""Asset ``growth_diffs``: crack growth since the previous inspection of the same bridge.

A thin adapter over :func:`bridge_pipeline.growth.run_growth`. The baseline is the latest
earlier inspection of the bridge whose images, sparse model and defect masks all finished
(found through the store); the first inspection of a bridge materializes an explicit
"no baseline" result. The baseline's key is recorded in the metadata: a rerun of an
earlier inspection does not mark this one stale by itself (rematerialize it, or backfill
the bridge's later dates).
"""

from dagster import AssetExecutionContext, Config, Failure, MaterializeResult, MetadataValue, asset
from pydantic import Field

from bridge_pipeline.core.store import InspectionKey
from bridge_pipeline.growth import GROWTH_PRESETS, GrowthError, no_baseline_result, run_growth
from bridge_pipeline.orchestration.assets.defect_masks import STAGE as DEFECTS_STAGE
from bridge_pipeline.orchestration.assets.defect_masks import defect_masks
from bridge_pipeline.orchestration.assets.flight_images import STAGE as IMAGES_STAGE
from bridge_pipeline.orchestration.assets.sparse_reconstruction import STAGE as SPARSE_STAGE
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.presets import preset_with_overrides
from bridge_pipeline.orchestration.resources import StoreResource

STAGE = "growth_diffs"
BASELINE_STAGES = (IMAGES_STAGE, SPARSE_STAGE, DEFECTS_STAGE)


class GrowthDiffsConfig(Config):
    preset: str = Field(default="default", description=f"one of {sorted(GROWTH_PRESETS)}")
    previous_date: str | None = Field(
        default=None,
        description="compare with this inspection date of the same bridge instead of the "
        "latest earlier one",
    )


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags("growth_diffs"),
    deps=[sparse_reconstruction, defect_masks],
    code_version=f"1-{GROWTH_PRESETS['default'].hash[:8]}",
    group_name="defects",
    kinds={"opencv", "parquet"},
    description="Each photo paired (by pose) with the previous inspection's photo of the same "
    "surface, aligned (SIFT + RANSAC homography) and differenced: growth masks, overlays, "
    "pairs.parquet.",
)
def growth_diffs(
    context: AssetExecutionContext, config: GrowthDiffsConfig, store: StoreResource
) -> MaterializeResult:
    cfg = preset_with_overrides(GROWTH_PRESETS, config.preset)
    key = inspection_key(context)
    st = store.get()
    if config.previous_date:
        try:
            prev = InspectionKey(key.bridge, config.previous_date)
        except ValueError as exc:
            raise Failure(str(exc), allow_retries=False) from exc
        missing = [s for s in BASELINE_STAGES if not st.has_stage(prev, s)]
        if prev.date >= key.date or missing:
            raise Failure(
                f"{prev} cannot be the baseline of {key}: "
                + ("it is not earlier" if prev.date >= key.date else f"{missing} not finished"),
                allow_retries=False,
            )
    else:
        prev = st.previous_inspection(key, BASELINE_STAGES)
    try:
        with st.write_stage(key, STAGE) as out:
            if prev is None:
                result = no_baseline_result(
                    out,
                    f"no earlier inspection of {key.bridge} with images, a sparse model and "
                    "defect masks: this is the baseline for the next one",
                    cfg,
                )
            else:
                result = run_growth(
                    st.stage_dir(key, IMAGES_STAGE) / "images",
                    st.stage_dir(key, SPARSE_STAGE),
                    st.stage_dir(key, DEFECTS_STAGE),
                    st.stage_dir(prev, IMAGES_STAGE) / "images",
                    st.stage_dir(prev, SPARSE_STAGE),
                    st.stage_dir(prev, DEFECTS_STAGE),
                    out,
                    cfg,
                    previous_key=str(prev),
                    progress=lambda i, n, name: context.log.debug(f"growth {i}/{n}: {name}"),
                )
    except GrowthError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    folder = st.stage_dir(key, STAGE)
    overlay = next(iter(sorted((folder / "overlays").glob("*.jpg"))), None)
    return MaterializeResult(
        metadata={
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
            "config": f"{config.preset} ({result.config_hash[:8]})",
            "pairs_table": MetadataValue.path(str(folder / "pairs.parquet")),
            **({"overlay": image_md(overlay, max_px=960)} if overlay else {}),
        }
    )
