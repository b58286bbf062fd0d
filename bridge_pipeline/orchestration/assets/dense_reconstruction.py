"""Assets ``dense_reconstruction`` and ``georeferenced_cloud``.

Thin adapters over :func:`bridge_pipeline.dense.run_dense` (depth maps on CPU, or CUDA
when pycolmap has it, fused into a coloured cloud with normals) and
:func:`bridge_pipeline.dense.clean_cloud` (the report's density and distance filters,
outliers, ground; PLY in the local frame, LAS 1.4 in the projected CRS).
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

from bridge_pipeline.core.layout import CloudLayout, DenseLayout
from bridge_pipeline.dense import DENSE_PRESETS, DenseError, clean_cloud, run_dense
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.presets import preset_with_overrides
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version

# imported by the assets downstream (elements, mapping, exports, report)
STAGE = DenseLayout.stage
CLOUD_STAGE = CloudLayout.stage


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
    op_tags=stage_op_tags(STAGE),
    pool="gpu",
    deps=[sparse_reconstruction, flight_images],  # the model, and the photos it undistorts
    code_version=code_version("dense_reconstruction"),
    group_name="reconstruction",
    kinds={"colmap", "opencv"},
    tags={"bridge_pipeline/heavy": "cpu"},
    description="Depth map per registered image (rectified pairs, semi-global matching on "
    "CPU; COLMAP PatchMatch on CUDA), checked across views and fused into fused.ply.",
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


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(CLOUD_STAGE),
    deps=[dense_reconstruction, sparse_reconstruction],
    code_version=code_version("georeferenced_cloud"),
    group_name="reconstruction",
    kinds={"las", "ply"},
    description="The fused cloud cleaned (density, distance, statistical and ground "
    "filters): cloud_local.ply in the model frame, cloud.las (LAS 1.4) in the projected CRS.",
)
def georeferenced_cloud(
    context: AssetExecutionContext, config: DenseReconstructionConfig, store: StoreResource
) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    cfg = config.build()
    try:
        with lay.writing(CloudLayout) as out:
            result = clean_cloud(lay.dense, lay.sparse, out, cfg)
    except DenseError as exc:
        raise Failure(str(exc), allow_retries=False) from exc
    cloud = lay.cloud
    if result.message:
        context.log.warning(result.message)
    renders = {
        name: image_md(path, title=f"{name} view")
        for name, path in (("top", cloud.top_png), ("side", cloud.side_png))
        if path.is_file()
    }
    return MaterializeResult(
        metadata={
            "points": result.n_points,
            "points_fused": result.n_points_in,
            "density_pts_per_m2": round(result.density_pts_per_m2, 1),
            "filters": MetadataValue.json(
                [
                    {"filter": f.name, "removed": f.removed, "left": f.remaining}
                    for f in result.filters
                ]
            ),
            "epsg": result.epsg or 0,
            "extent_crs_m": MetadataValue.json(result.extent_crs_m or {}),
            "extent_local_m": MetadataValue.json(result.extent_local_m),
            "las": MetadataValue.path(str(cloud.las))
            if "las" in result.files
            else "not written (not georeferenced)",
            **({"note": result.message} if result.message else {}),
            **renders,
        }
    )
