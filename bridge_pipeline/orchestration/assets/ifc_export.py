"""Asset ``ifc_export``: the as-built bridge model for BIM (IFC 4.3, IFC4X3_ADD2).

A thin adapter over :func:`bridge_pipeline.export.stage.export_ifc`: bridge, elements with mesh
geometry, each damage cube an ``IfcSurfaceFeature`` DEFECT, map conversion to the CRS.
Without ``element_labels`` the file still carries every defect (metadata says so). The
bridge's name is the upload's (``flight.json``'s ``bridge_name``), else the bridge id.
"""

from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.layout import (
    IfcLayout,
)
from bridge_pipeline.export.stage import elements_source, export_ifc
from bridge_pipeline.orchestration.assets.damage_cubes import damage_cubes
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(IfcLayout.stage),
    deps=[damage_cubes, element_labels, sparse_reconstruction, flight_images],
    code_version=code_version("ifc_export"),
    group_name="exports",
    kinds={"ifc"},
    description="IFC 4.3 (IFC4X3_ADD2): IfcBridge, parts, elements with mesh geometry and "
    "quantities, damage cubes as IfcSurfaceFeature DEFECT with every field, IfcMapConversion.",
)
def ifc_export(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    with lay.writing(IfcLayout) as out:
        summary = export_ifc(lay, out)
    return MaterializeResult(
        metadata={
            **summary.to_metadata(),
            "elements_source": elements_source(lay),
            "file": MetadataValue.path(str(lay.ifc.ifc(lay.key))),
        }
    )
