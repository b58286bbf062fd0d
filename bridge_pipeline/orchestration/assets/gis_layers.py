"""Asset ``gis_layers``: the inspection for QGIS and ArcGIS.

A thin adapter over :mod:`bridge_pipeline.export`'s GeoPackage (defects in the CRS and
WGS 84, element footprints) and GeoJSON writers.
"""

from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.layout import (
    GisLayout,
)
from bridge_pipeline.export import (
    element_footprints,
    write_geojson,
    write_geopackage,
)
from bridge_pipeline.orchestration.assets._export_inputs import elements_note, export_inputs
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
    key = lay.key
    cubes, conditions, geo, elements, xyz, index = export_inputs(lay)
    footprints = (
        element_footprints(elements, xyz, index, element_conditions=conditions)
        if len(elements)
        else None
    )
    with lay.writing(GisLayout) as out:
        write_geopackage(out.gpkg(key), cubes, footprints, geo)
        write_geojson(out.geojson(key), cubes, georeference=geo)
    return MaterializeResult(
        metadata={
            "defects": len(cubes),
            "element_footprints": 0 if footprints is None else len(footprints),
            "epsg": int(geo.epsg or 0),
            "elements_source": elements_note(lay),
            "geopackage": MetadataValue.path(str(lay.gis.gpkg(key))),
            "geojson": MetadataValue.path(str(lay.gis.geojson(key))),
        }
    )
