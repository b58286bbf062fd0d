"""Asset ``inspection_report``: the inspection summary page and the offline 3-D viewer.

A thin adapter over :func:`bridge_pipeline.report.run_report`: ``index.html`` (element
condition record, growth, worst defects with thumbnails, links to the exports) and
``viewer.html`` (cloud by element, damage cubes, click for properties, filters, the
previous inspection's cubes behind a toggle). Both open offline by double-click. The
summary's title names the bridge as the upload does (``flight.json``'s ``bridge_name``),
else by its id.
"""

from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.layout import ReportLayout
from bridge_pipeline.orchestration.assets.damage_cubes import damage_cubes
from bridge_pipeline.orchestration.assets.defect_masks import defect_masks
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.georeferenced_cloud import georeferenced_cloud
from bridge_pipeline.orchestration.assets.gis_layers import gis_layers
from bridge_pipeline.orchestration.assets.ifc_export import ifc_export
from bridge_pipeline.orchestration.assets.mapped_defects import mapped_defects
from bridge_pipeline.orchestration.assets.revit_csv import revit_csv
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.previous import previous_inspection
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version
from bridge_pipeline.report.stage import report_inspection


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(ReportLayout.stage),
    deps=[
        flight_images,
        defect_masks,
        sparse_reconstruction,
        georeferenced_cloud,
        element_labels,
        mapped_defects,
        damage_cubes,
        ifc_export,
        revit_csv,
        gis_layers,
    ],
    code_version=code_version("inspection_report"),
    group_name="exports",
    kinds={"html"},
    description="Offline HTML: the inspection summary (element condition record, growth, "
    "worst defects) and a WebGL viewer of the cloud with the damage cubes.",
)
def inspection_report(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    prev = previous_inspection("inspection_report", lay)
    with lay.writing(ReportLayout) as out:
        result = report_inspection(lay, out, previous=prev)
    return MaterializeResult(
        metadata={
            "report": MetadataValue.path(str(lay.report.index)),
            "viewer": MetadataValue.path(str(lay.report.viewer)),
            "thumbnails": result.thumbnails,
            "points_in_viewer": min(result.points, 300_000),
            "previous_inspection": str(prev.key) if prev else "none",
        }
    )
