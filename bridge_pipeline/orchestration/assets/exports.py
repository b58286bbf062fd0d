"""Export assets: the as-built bridge model for BIM and GIS.

Thin adapters over :mod:`bridge_pipeline.export`: ``ifc_export`` (IFC 4.3: bridge,
elements with mesh geometry, each damage cube an ``IfcSurfaceFeature`` DEFECT, map
conversion to the CRS), ``revit_csv`` (the CSV a Dynamo graph reads to place the damage
cubes, docs/revit.md) and ``gis_layers`` (GeoPackage of defects and element footprints in
the CRS and WGS 84, plus GeoJSON). Without ``element_labels`` for the inspection the
files still carry every defect; the elements are missing (metadata says so). The IFC's
bridge name is the upload's (``flight.json``'s ``bridge_name``), else the bridge id.
"""

import numpy as np
from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.contracts import ELEMENTS
from bridge_pipeline.core.layout import (
    ElementsLayout,
    GisLayout,
    IfcLayout,
    InspectionLayout,
    RevitLayout,
)
from bridge_pipeline.cubes import read_damage_cubes, read_element_conditions
from bridge_pipeline.elements.io import EMPTY_ELEMENTS, read_labelled
from bridge_pipeline.export import (
    element_footprints,
    flight_bridge_name,
    write_geojson,
    write_geopackage,
    write_ifc,
    write_revit_csv,
)
from bridge_pipeline.orchestration.assets.damage_cubes import damage_cubes
from bridge_pipeline.orchestration.assets.dense_reconstruction import georeferenced_cloud
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.orchestration.versions import code_version
from bridge_pipeline.reconstruction import read_georeference


def _inputs(lay: InspectionLayout):
    """Cubes, conditions, georeference, element table and labelled points (or empty)."""
    cubes = read_damage_cubes(lay.cubes).damage_cubes
    conditions = read_element_conditions(lay.cubes)
    geo = read_georeference(lay.sparse)
    if lay.has(ElementsLayout):
        elements = ELEMENTS.read(lay.elements.table)
        xyz, index = read_labelled(lay.elements)
    else:
        elements, xyz, index = EMPTY_ELEMENTS, np.zeros((0, 3)), np.zeros(0, np.int32)
    return cubes, conditions, geo, elements, xyz, index


def _elements_note(lay: InspectionLayout) -> str:
    if lay.has(ElementsLayout):
        return ElementsLayout.stage
    return f"none: {ElementsLayout.stage} not materialized (defects only)"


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
    key = lay.key
    cubes, conditions, geo, elements, xyz, index = _inputs(lay)
    with lay.writing(IfcLayout) as out:
        summary = write_ifc(
            out.ifc(key),
            elements=elements,
            points_xyz_local=xyz,
            point_element_index=index,
            cubes=cubes,
            georeference=geo,
            bridge_id=key.bridge,
            bridge_name=flight_bridge_name(lay.images, key.bridge),
            inspection_date=key.date,
            element_conditions=conditions,
        )
    return MaterializeResult(
        metadata={
            **summary.to_metadata(),
            "elements_source": _elements_note(lay),
            "file": MetadataValue.path(str(lay.ifc.ifc(key))),
        }
    )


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
    cubes = read_damage_cubes(lay.cubes).damage_cubes
    geo = read_georeference(lay.sparse)
    cloud = lay.elements.las if lay.has(ElementsLayout) else lay.cloud.las
    las = cloud.relative_to(lay.dir).as_posix()
    with lay.writing(RevitLayout) as out:
        write_revit_csv(out.csv, cubes, point_cloud_file=las, georeference=geo)
    return MaterializeResult(
        metadata={
            "rows": len(cubes),
            "point_cloud_file": las,
            "file": MetadataValue.path(str(lay.revit.csv)),
            "how_to": "docs/revit.md",
        }
    )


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
    cubes, conditions, geo, elements, xyz, index = _inputs(lay)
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
            "elements_source": _elements_note(lay),
            "geopackage": MetadataValue.path(str(lay.gis.gpkg(key))),
            "geojson": MetadataValue.path(str(lay.gis.geojson(key))),
        }
    )
