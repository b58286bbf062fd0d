"""Asset ``inspection_report``: the inspection summary page and the offline 3-D viewer.

A thin adapter over :func:`bridge_pipeline.report.run_report`: ``index.html`` (element
condition record, growth, worst defects with thumbnails, links to the exports) and
``viewer.html`` (cloud by element, damage cubes, click for properties, filters, the
previous inspection's cubes behind a toggle). Both open offline by double-click. The
summary's title names the bridge as the upload does (``flight.json``'s ``bridge_name``),
else by its id.
"""

from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.layout import ElementsLayout, ReportLayout
from bridge_pipeline.cubes import read_damage_cubes, read_element_conditions
from bridge_pipeline.export import flight_bridge_name
from bridge_pipeline.mapping import read_candidates, read_defects3d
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
from bridge_pipeline.reconstruction import read_georeference
from bridge_pipeline.report import export_links, run_report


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
    geo = read_georeference(lay.sparse)
    with lay.writing(ReportLayout) as out:
        result = run_report(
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
            previous_cubes=read_damage_cubes(prev.cubes).damage_cubes if prev else None,
            previous_date=prev.key.date if prev else None,
            files=export_links(lay),
            bridge_name=flight_bridge_name(lay.images, lay.key.bridge),
        )
    return MaterializeResult(
        metadata={
            "report": MetadataValue.path(str(lay.report.index)),
            "viewer": MetadataValue.path(str(lay.report.viewer)),
            "thumbnails": result.thumbnails,
            "points_in_viewer": min(result.points, 300_000),
            "previous_inspection": str(prev.key) if prev else "none",
        }
    )
