"""Asset ``revit_csv``: the CSV a Dynamo graph reads to place the damage cubes in Revit.

A thin adapter over :func:`bridge_pipeline.export.stage.export_revit_csv` (docs/revit.md).
"""

from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.layout import (
    RevitLayout,
)
from bridge_pipeline.export.stage import export_revit_csv
from bridge_pipeline.orchestration.assets.damage_cubes import damage_cubes
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.georeferenced_cloud import georeferenced_cloud
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(RevitLayout.stage),
    deps=[damage_cubes, element_labels, georeferenced_cloud, sparse_reconstruction],
    code_version=code_version("revit_csv"),
    group_name="exports",
    kinds={"csv"},
    description="Revit-ready CSV for the Dynamo graph of the report (Table 5.1 columns, feet "
    "and inches plus metric, shared coordinates); text cells cannot start a formula.",
)
def revit_csv(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    with lay.writing(RevitLayout) as out:
        written = export_revit_csv(lay, out)
    return MaterializeResult(
        metadata={
            **written,
            "file": MetadataValue.path(str(lay.revit.csv)),
            "how_to": "docs/revit.md",
        }
    )
