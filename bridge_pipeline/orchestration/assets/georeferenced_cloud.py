"""Asset ``georeferenced_cloud``: the fused cloud cleaned and placed in the projected CRS.

A thin adapter over :func:`bridge_pipeline.dense.clean_cloud` (the report's density and
distance filters, outliers, ground; PLY in the local frame, LAS 1.4 in the projected
CRS). It takes the dense stage's settings (the cleaning ones), and has its own code
version over them.
"""

from dagster import (
    AssetCheckSpec,
    AssetExecutionContext,
    Failure,
    MaterializeResult,
    MetadataValue,
    asset,
)

from bridge_pipeline.core.layout import CloudLayout
from bridge_pipeline.dense import DenseError, clean_cloud
from bridge_pipeline.orchestration.assets.dense_reconstruction import (
    DenseReconstructionConfig,
    dense_reconstruction,
)
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.metadata import check_result, image_md
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version
from bridge_pipeline.reconstruction import assess_record_tilt, read_sparse_result

_RECORD_TILT = (
    "Whether the model's vertical is fixed to 1 deg (by the gimbal's angles, GCPs or GPS "
    "spread over the site); a failure keeps the cloud but stops the damage record "
    "(elements, defects in 3-D, cubes, exports) for this inspection, since every face and "
    "height in it would lean."
)


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(CloudLayout.stage),
    deps=[dense_reconstruction, sparse_reconstruction],
    code_version=code_version("georeferenced_cloud"),
    group_name="reconstruction",
    kinds={"las", "ply"},
    check_specs=[
        AssetCheckSpec(
            "record_tilt_known", asset=CloudLayout.stage, blocking=True, description=_RECORD_TILT
        )
    ],
    description="The fused cloud cleaned (density, distance, statistical and ground "
    "filters): a PLY in the model frame and a LAS 1.4 file in the projected CRS.",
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
    check = check_result(assess_record_tilt(read_sparse_result(lay.sparse)))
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
        },
        check_results=[check],
    )
