"""BIM and GIS exports of an inspection's damage record (pure domain code, no dagster).

Inputs: ``element_labels`` (the element table and the labelled cloud), the damage cubes
(``damage_cubes``, table contract section 2), optionally the element condition record
(section 3), the georeference of the sparse stage, and the bridge's name
(:func:`flight_bridge_name`). Outputs:

- :func:`write_ifc`: one IFC 4.3 ADD2 file (bridge, bridge parts, elements with convex-hull
  bodies and AASHTO quantities, each defect an ``IfcSurfaceFeature`` DEFECT adhered to its
  element, ``IfcMapConversion`` to the projected CRS), see :mod:`.ifc`;
- :func:`write_revit_csv`: the CSV a Dynamo graph reads to place "Damage Cube" families
  (report Table 5.1 columns in feet and inches, plus metric columns), see :mod:`.revit`
  and ``docs/revit.md``;
- :func:`write_geopackage` and :func:`write_geojson`: GIS layers, see :mod:`.gis`.

Every writer writes atomically (:mod:`bridge_pipeline.core.atomic`).
"""

from bridge_pipeline.export._common import flight_bridge_name
from bridge_pipeline.export.gis import element_footprints, write_geojson, write_geopackage
from bridge_pipeline.export.ifc import IfcSummary, write_ifc
from bridge_pipeline.export.revit import (
    REVIT_COLUMNS,
    TABLE_5_1_COLUMNS,
    safe_csv_text,
    write_revit_csv,
)

__all__ = [
    "REVIT_COLUMNS",
    "TABLE_5_1_COLUMNS",
    "IfcSummary",
    "element_footprints",
    "flight_bridge_name",
    "safe_csv_text",
    "write_geojson",
    "write_geopackage",
    "write_ifc",
    "write_revit_csv",
]
