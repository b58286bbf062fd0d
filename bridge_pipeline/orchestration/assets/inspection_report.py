"""Asset ``inspection_report``: the inspection summary page and the offline 3-D viewer.

A thin adapter over :func:`bridge_pipeline.report.run_report`: ``index.html`` (element
condition record, growth, worst defects with thumbnails, links to the exports) and
``viewer.html`` (cloud by element, damage cubes, click for properties, filters, the
previous inspection's cubes behind a toggle). Both open offline by double-click.
"""

from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.cubes import read_damage_cubes, read_element_conditions
from bridge_pipeline.mapping import read_candidates, read_defects3d
from bridge_pipeline.orchestration.assets.damage_cubes import STAGE as CUBES_STAGE
from bridge_pipeline.orchestration.assets.defect_masks import STAGE as DEFECTS_STAGE
from bridge_pipeline.orchestration.assets.dense_reconstruction import CLOUD_STAGE
from bridge_pipeline.orchestration.assets.element_labels import STAGE as ELEMENTS_STAGE
from bridge_pipeline.orchestration.assets.exports import gis_layers, ifc_export, revit_csv
from bridge_pipeline.orchestration.assets.mapped_defects import STAGE as MAPPED_STAGE
from bridge_pipeline.orchestration.assets.sparse_reconstruction import STAGE as SPARSE_STAGE
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.reconstruction import read_georeference
from bridge_pipeline.report import export_links, run_report

STAGE = "inspection_report"


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags("inspection_report"),
    deps=[ifc_export, revit_csv, gis_layers],
    code_version="3",
    group_name="exports",
    kinds={"html"},
    description="Offline HTML: the inspection summary (element condition record, growth, "
    "worst defects) and a WebGL viewer of the cloud with the damage cubes.",
)
def inspection_report(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    key = inspection_key(context)
    st = store.get()
    cubes_dir = st.stage_dir(key, CUBES_STAGE)
    prev = st.previous_inspection(key, (CUBES_STAGE,))
    geo = read_georeference(st.stage_dir(key, SPARSE_STAGE))
    with st.write_stage(key, STAGE) as out:
        result = run_report(
            out,
            bridge_id=key.bridge,
            inspection_date=key.date,
            cubes=read_damage_cubes(cubes_dir).damage_cubes,
            conditions=read_element_conditions(cubes_dir),
            mapped=read_defects3d(st.stage_dir(key, MAPPED_STAGE)),
            candidates=read_candidates(st.stage_dir(key, MAPPED_STAGE)),
            defects_dir=st.stage_dir(key, DEFECTS_STAGE),
            cloud_dir=st.stage_dir(key, CLOUD_STAGE),
            elements_dir=st.stage_dir(key, ELEMENTS_STAGE)
            if st.has_stage(key, ELEMENTS_STAGE)
            else None,
            origin_crs_m=geo.origin_crs_m if geo.georeferenced else None,
            previous_cubes=read_damage_cubes(st.stage_dir(prev, CUBES_STAGE)).damage_cubes
            if prev
            else None,
            previous_date=prev.date if prev else None,
            files=export_links(st.stage_dir(key, STAGE).parent),
        )
    folder = st.stage_dir(key, STAGE)
    return MaterializeResult(
        metadata={
            "report": MetadataValue.path(str(folder / "index.html")),
            "viewer": MetadataValue.path(str(folder / "viewer.html")),
            "thumbnails": result.thumbnails,
            "points_in_viewer": min(result.points, 300_000),
            "previous_inspection": str(prev) if prev else "none",
        }
    )
