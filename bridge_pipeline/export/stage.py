"""Stages ``ifc_export``, ``revit_csv`` and ``gis_layers``: an inspection's record out to
BIM and GIS.

Each entry reads what it needs from the inspection's layout (the damage cubes and the
element condition record, the georeference, the element table and labelled points when
``element_labels`` ran: without them the files still carry every defect, and the
elements are missing) and writes its files into the stage's folder.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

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
from bridge_pipeline.export._common import flight_bridge_name
from bridge_pipeline.export.gis import element_footprints, write_geojson, write_geopackage
from bridge_pipeline.export.ifc import IfcSummary, write_ifc
from bridge_pipeline.export.revit import write_revit_csv
from bridge_pipeline.reconstruction import Georeference, read_georeference

__all__ = ["elements_source", "export_gis_layers", "export_ifc", "export_revit_csv"]


@dataclasses.dataclass(frozen=True)
class _Inputs:
    cubes: pd.DataFrame
    conditions: pd.DataFrame
    georeference: Georeference
    elements: pd.DataFrame
    xyz_local_m: np.ndarray  # (n, 3) labelled points, local frame
    element_index: np.ndarray  # (n,) their element (-1: not bridge)


def _inputs(lay: InspectionLayout) -> _Inputs:
    """Cubes, conditions, georeference, element table and labelled points (or empty)."""
    if lay.has(ElementsLayout):
        elements = ELEMENTS.read(lay.elements.table)
        xyz, index = read_labelled(lay.elements)
    else:
        elements, xyz, index = EMPTY_ELEMENTS, np.zeros((0, 3)), np.zeros(0, np.int32)
    return _Inputs(
        cubes=read_damage_cubes(lay.cubes).damage_cubes,
        conditions=read_element_conditions(lay.cubes),
        georeference=read_georeference(lay.sparse),
        elements=elements,
        xyz_local_m=xyz,
        element_index=index,
    )


def elements_source(lay: InspectionLayout) -> str:
    """Where the exports' elements come from, for people."""
    if lay.has(ElementsLayout):
        return ElementsLayout.stage
    return f"none: {ElementsLayout.stage} not materialized (defects only)"


def export_ifc(lay: InspectionLayout, out: IfcLayout) -> IfcSummary:
    """The inspection as IFC 4.3 (:func:`~bridge_pipeline.export.ifc.write_ifc`); the
    bridge's name is the upload's (``flight.json``'s ``bridge_name``), else its id."""
    i, key = _inputs(lay), lay.key
    return write_ifc(
        out.ifc(key),
        elements=i.elements,
        points_xyz_local=i.xyz_local_m,
        point_element_index=i.element_index,
        cubes=i.cubes,
        georeference=i.georeference,
        bridge_id=key.bridge,
        bridge_name=flight_bridge_name(lay.images, key.bridge),
        inspection_date=key.date,
        element_conditions=i.conditions,
    )


def export_revit_csv(lay: InspectionLayout, out: RevitLayout) -> dict:
    """The Revit/Dynamo CSV (:func:`~bridge_pipeline.export.revit.write_revit_csv`); it
    names the labelled cloud (the plain one without element labels) to link. Returns the
    row count and that cloud's path relative to the inspection folder."""
    cubes = read_damage_cubes(lay.cubes).damage_cubes
    cloud = lay.elements.las if lay.has(ElementsLayout) else lay.cloud.las
    las = cloud.relative_to(lay.dir).as_posix()
    write_revit_csv(
        out.csv, cubes, point_cloud_file=las, georeference=read_georeference(lay.sparse)
    )
    return {"rows": len(cubes), "point_cloud_file": las}


def export_gis_layers(lay: InspectionLayout, out: GisLayout) -> dict:
    """The GeoPackage (defects, element footprints) and the GeoJSON of the inspection.
    Returns the counts and the EPSG code."""
    i, key = _inputs(lay), lay.key
    footprints = (
        element_footprints(
            i.elements, i.xyz_local_m, i.element_index, element_conditions=i.conditions
        )
        if len(i.elements)
        else None
    )
    write_geopackage(out.gpkg(key), i.cubes, footprints, i.georeference)
    write_geojson(out.geojson(key), i.cubes, georeference=i.georeference)
    return {
        "defects": len(i.cubes),
        "element_footprints": 0 if footprints is None else len(footprints),
        "epsg": int(i.georeference.epsg or 0),
    }
