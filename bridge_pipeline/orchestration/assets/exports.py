"""Export assets: the as-built bridge model for BIM and GIS.

Thin adapters over :mod:`bridge_pipeline.export`: ``ifc_export`` (IFC 4.3: bridge,
elements with mesh geometry, each damage cube an ``IfcSurfaceFeature`` DEFECT, map
conversion to the CRS), ``revit_csv`` (the CSV a Dynamo graph reads to place the damage
cubes, docs/revit.md) and ``gis_layers`` (GeoPackage of defects and element footprints in
the CRS and WGS 84, plus GeoJSON). Without ``element_labels`` for the inspection the
files still carry every defect; the elements are missing (metadata says so).
"""

from pathlib import Path

import numpy as np
import pandas as pd
from dagster import AssetExecutionContext, MaterializeResult, MetadataValue, asset

from bridge_pipeline.core.store import InspectionKey
from bridge_pipeline.cubes import read_damage_cubes, read_element_conditions
from bridge_pipeline.elements.io import EMPTY_ELEMENTS, read_labelled
from bridge_pipeline.export import (
    element_footprints,
    write_geojson,
    write_geopackage,
    write_ifc,
    write_revit_csv,
)
from bridge_pipeline.orchestration.assets.damage_cubes import STAGE as CUBES_STAGE
from bridge_pipeline.orchestration.assets.damage_cubes import damage_cubes
from bridge_pipeline.orchestration.assets.dense_reconstruction import CLOUD_STAGE
from bridge_pipeline.orchestration.assets.element_labels import STAGE as ELEMENTS_STAGE
from bridge_pipeline.orchestration.assets.sparse_reconstruction import STAGE as SPARSE_STAGE
from bridge_pipeline.orchestration.k8s import stage_op_tags
from bridge_pipeline.orchestration.partitions import inspection_key, inspection_partitions
from bridge_pipeline.orchestration.resources import StoreResource
from bridge_pipeline.reconstruction import read_georeference

IFC_STAGE, CSV_STAGE, GIS_STAGE = "ifc_export", "revit_csv", "gis_layers"


def _inputs(st, key: InspectionKey):
    """Cubes, conditions, georeference, element table and labelled points (or empty)."""
    folder = st.stage_dir(key, CUBES_STAGE)
    cubes = read_damage_cubes(folder).damage_cubes
    conditions = read_element_conditions(folder)
    geo = read_georeference(st.stage_dir(key, SPARSE_STAGE))
    if st.has_stage(key, ELEMENTS_STAGE):
        el_dir = st.stage_dir(key, ELEMENTS_STAGE)
        elements = pd.read_parquet(el_dir / "elements.parquet")
        xyz, index = read_labelled(el_dir)
    else:
        elements, xyz, index = EMPTY_ELEMENTS, np.zeros((0, 3)), np.zeros(0, np.int32)
    return cubes, conditions, geo, elements, xyz, index


def _elements_note(st, key) -> str:
    if st.has_stage(key, ELEMENTS_STAGE):
        return "element_labels"
    return "none: element_labels not materialized (defects only)"


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags("ifc_export"),
    deps=[damage_cubes],
    code_version="1",
    group_name="exports",
    kinds={"ifc"},
    description="IFC 4.3 (IFC4X3_ADD2): IfcBridge, parts, elements with mesh geometry and "
    "quantities, damage cubes as IfcSurfaceFeature DEFECT with every field, IfcMapConversion.",
)
def ifc_export(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    key = inspection_key(context)
    st = store.get()
    cubes, conditions, geo, elements, xyz, index = _inputs(st, key)
    with st.write_stage(key, IFC_STAGE) as out:
        summary = write_ifc(
            out / f"{key.bridge}_{key.date}.ifc",
            elements=elements,
            points_xyz_local=xyz,
            point_element_index=index,
            cubes=cubes,
            georeference=geo,
            bridge_id=key.bridge,
            bridge_name=key.bridge,
            inspection_date=key.date,
            element_conditions=conditions,
        )
    path = st.stage_dir(key, IFC_STAGE) / Path(summary.path).name
    return MaterializeResult(
        metadata={
            **summary.to_metadata(),
            "elements_source": _elements_note(st, key),
            "file": MetadataValue.path(str(path)),
        }
    )


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags("revit_csv"),
    deps=[damage_cubes],
    code_version="1",
    group_name="exports",
    kinds={"csv"},
    description="Revit-ready CSV for the Dynamo graph of the report (Table 5.1 columns, feet "
    "and inches plus metric, shared coordinates); text cells cannot start a formula.",
)
def revit_csv(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    key = inspection_key(context)
    st = store.get()
    cubes, _, geo, _, _, _ = _inputs(st, key)
    las = (
        f"{ELEMENTS_STAGE}/labelled.las"
        if st.has_stage(key, ELEMENTS_STAGE)
        else f"{CLOUD_STAGE}/cloud.las"
    )
    with st.write_stage(key, CSV_STAGE) as out:
        write_revit_csv(
            out / "damage_cubes_revit.csv", cubes, point_cloud_file=las, georeference=geo
        )
    path = st.stage_dir(key, CSV_STAGE) / "damage_cubes_revit.csv"
    return MaterializeResult(
        metadata={
            "rows": len(cubes),
            "point_cloud_file": las,
            "file": MetadataValue.path(str(path)),
            "how_to": "docs/revit.md",
        }
    )


@asset(
    partitions_def=inspection_partitions,
    op_tags=stage_op_tags("gis_layers"),
    deps=[damage_cubes],
    code_version="1",
    group_name="exports",
    kinds={"geopackage", "geojson"},
    description="GeoPackage (defects in the CRS and WGS 84, element footprints) and GeoJSON "
    "(WGS 84) of the inspection, for QGIS and ArcGIS.",
)
def gis_layers(context: AssetExecutionContext, store: StoreResource) -> MaterializeResult:
    key = inspection_key(context)
    st = store.get()
    cubes, conditions, geo, elements, xyz, index = _inputs(st, key)
    footprints = (
        element_footprints(elements, xyz, index, element_conditions=conditions)
        if len(elements)
        else None
    )
    stem = f"{key.bridge}_{key.date}"
    with st.write_stage(key, GIS_STAGE) as out:
        write_geopackage(out / f"{stem}.gpkg", cubes, footprints, geo)
        write_geojson(out / f"{stem}_defects.geojson", cubes, georeference=geo)
    folder = st.stage_dir(key, GIS_STAGE)
    return MaterializeResult(
        metadata={
            "defects": len(cubes),
            "element_footprints": 0 if footprints is None else len(footprints),
            "epsg": int(geo.epsg or 0),
            "elements_source": _elements_note(st, key),
            "geopackage": MetadataValue.path(str(folder / f"{stem}.gpkg")),
            "geojson": MetadataValue.path(str(folder / f"{stem}_defects.geojson")),
        }
    )
