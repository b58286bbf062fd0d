"""Asset ``dense_reconstruction``: the registered photos to a fused, coloured cloud.

A thin adapter over :func:`bridge_pipeline.dense.run_dense` (depth maps on CPU, or CUDA
when pycolmap has it, fused into a coloured cloud with normals).
"""

from dagster import (
    AssetExecutionContext,
    Config,
    Failure,
    MaterializeResult,
    MetadataValue,
    asset,
)
from pydantic import Field

from bridge_pipeline.core.layout import DenseLayout
from bridge_pipeline.dense import DENSE_PRESETS, DenseError, run_dense
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.presets import preset_with_overrides
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


class DenseReconstructionConfig(Config):
    preset: str = Field(default="default", description=f"one of {sorted(DENSE_PRESETS)}")
    method: str | None = Field(default=None, description="auto | cpu | cuda (override)")
    max_image_size_px: int | None = Field(
        default=None, description="working resolution, longest side (override)"
    )

    def build(self):
        return preset_with_overrides(
            DENSE_PRESETS,
            self.preset,
            method=self.method,
            max_image_size_px=self.max_image_size_px,
        )


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(DenseLayout.stage),
    pool="gpu",
    deps=[sparse_reconstruction, flight_images],  # the model, and the photos it undistorts
    code_version=code_version("dense_reconstruction"),
    group_name="reconstruction",
    kinds={"colmap", "opencv"},
    tags={"bridge_pipeline/heavy": "cpu"},
    description="Depth map per registered image (rectified pairs, semi-global matching on "
    "CPU; COLMAP PatchMatch on CUDA), checked across views and fused into one coloured "
    "cloud with normals (PLY).",
)
def dense_reconstruction(
    context: AssetExecutionContext, config: DenseReconstructionConfig, store: StoreResource
) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    cfg = config.build()
    try:
        with lay.writing(DenseLayout) as out:
            result = run_dense(lay.sparse, lay.images.images_dir, out, cfg)
    except DenseError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    t = result.timings_s
    return MaterializeResult(
        metadata={
            "method": result.method,
            "depth_maps": f"{result.n_depth_maps} of {result.n_images}",
            "images_without_neighbours": MetadataValue.json(
                list(result.images_without_neighbours)[:50]
            ),
            "working_size_px": f"{result.image_size_px[0]}x{result.image_size_px[1]}",
            "valid_depth_pct": round(100 * result.valid_depth_fraction, 1),
            "fused_points": result.n_points,
            "cpu_s_per_image": round(t.get("cpu_per_image_s", float("nan")), 2),
            "cpu_s_per_megapixel": round(t.get("cpu_per_megapixel_s", float("nan")), 2),
            "config": f"{result.config_name} ({result.config_hash[:8]})",
            "folder": MetadataValue.path(str(lay.dense.dir)),
        }
    )
