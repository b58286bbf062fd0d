"""Asset ``gis_layers``: the inspection for QGIS and ArcGIS.

A thin adapter over :func:`bridge_pipeline.export.stage.export_gis_layers`: the
GeoPackage (defects in the CRS and WGS 84, element footprints) and the GeoJSON.
"""

from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.layout import (
    GisLayout,
)
from bridge_pipeline.export.stage import elements_source, export_gis_layers
from bridge_pipeline.orchestration.assets.damage_cubes import damage_cubes
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags(GisLayout.stage),
    deps=[damage_cubes, element_labels, sparse_reconstruction],
    code_version=code_version("gis_layers"),
    group_name="exports",
    kinds={"geopackage", "geojson"},
    description="GeoPackage (defects in the CRS and WGS 84, element footprints) and GeoJSON "
    "(WGS 84) of the inspection, for QGIS and ArcGIS.",
)
def gis_layers(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    lay = store.layout(inspection_key(context))
    with lay.writing(GisLayout) as out:
        written = export_gis_layers(lay, out)
    return MaterializeResult(
        metadata={
            **written,
            "elements_source": elements_source(lay),
            "geopackage": MetadataValue.path(str(lay.gis.gpkg(lay.key))),
            "geojson": MetadataValue.path(str(lay.gis.geojson(lay.key))),
        }
    )
