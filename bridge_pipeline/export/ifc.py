"""The inspection as one IFC 4.3 (IFC4X3_ADD2) file: the bridge's elements and its defects.

Inputs: the element table and labelled cloud of ``element_labels``
(``elements.parquet``, ``labelled_local.ply``), the damage cubes
(``damage_cubes/damage_cubes.parquet``, contract section 2), optionally the element
condition record (``element_conditions.parquet``, section 3) and the georeference of the
sparse stage. Output: one ``.ifc`` file, written atomically.

Structure (IFC 4.3 ADD2, built with the ifcopenshell 0.9 api)::

    IfcProject (SI units: metre, m2, m3, radian)
      IfcSite
        IfcBridge                         (GIRDER when the cloud has girders)
          IfcBridgePart SUPERSTRUCTURE    (UsageType VERTICAL): slabs, girders, diaphragms
            IfcBridgePart DECK            (VERTICAL): the deck, railings
          IfcBridgePart SUBSTRUCTURE      (VERTICAL)
            IfcBridgePart PIER            (LONGITUDINAL): columns, pier caps, pier walls
            IfcBridgePart ABUTMENT        (LONGITUDINAL): abutments, wing walls

Element classes (IFC 4.3 predefined-type definitions in brackets):

==========  =========================================================================
deck, slab  IfcSlab FLOOR ("a floor slab or a bridge deck")
girder      IfcBeam GIRDER_SEGMENT (box girders too)
diaphragm   IfcBeam DIAPHRAGM
pier_cap    IfcBeam PIERCAP
column      IfcColumn PIERSTEM
pier_wall,  IfcWall RETAININGWALL (its definition names wing walls, stem walls and pier
abutment,   walls as examples)
wingwall
railing     IfcRailing GUARDRAIL (restraint to errant vehicles)
other       IfcBuildingElementProxy USERDEFINED, ObjectType = the element type
==========  =========================================================================

Each element's body is the convex hull of its points (``IfcTriangulatedFaceSet``, outward
faces); elements with fewer than 4 points or a flat hull get their bounding box. Each
element carries the property set ``BP_Element`` (every column of the element table) and
the quantity set ``BP_ElementQuantities`` (the NBE quantity in its AASHTO unit, sq ft or
ft as conversion-based units, or a count; the metric quantity; the point count).

Each damage cube is an ``IfcSurfaceFeature`` DEFECT attached to its element with
``IfcRelAdheresToElement`` (never spatial containment), with a box body
(``dim_length_m x dim_width_m x dim_depth_m`` along u, v, w, centred on the cube centre)
and the property set ``BP_DamageCube`` holding every damage-cube column (lists as JSON
text; missing values omitted). ``IfcRelAdheresToElement`` requires an ``IfcElement``, so
a bridge part cannot host a defect: defects whose element is empty or not in the element
table adhere to one ``IfcBuildingElementProxy`` named "Unassigned defects" contained in
the ``IfcBridge`` (no geometry of its own).

GlobalIds of the bridge, its elements and its defects are derived from the bridge id,
``element_id`` and ``defect_uid``, so the same defect keeps its GlobalId from one
inspection's file to the next.

Georeferencing: ``IfcMapConversion`` (Eastings, Northings, OrthogonalHeight = the local
origin, no rotation, Scale 1 because the local frame is the CRS minus its origin) to an
``IfcProjectedCRS`` named ``EPSG:<code>``. Without a georeference the file has no map
conversion and coordinates stay in the local frame; :class:`IfcSummary` says so.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.context
import ifcopenshell.api.feature
import ifcopenshell.api.geometry
import ifcopenshell.api.georeference
import ifcopenshell.api.project
import ifcopenshell.api.pset
import ifcopenshell.api.root
import ifcopenshell.api.spatial
import ifcopenshell.api.unit
import ifcopenshell.guid
import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import atomic_file
from bridge_pipeline.core.layout import CubesLayout, ElementsLayout
from bridge_pipeline.export._common import (
    CUBE_AXIS_COLUMNS,
    CUBE_POSITION_COLUMNS,
    GeoInfo,
    cube_axes,
    geo_info,
    json_text,
    lonlat_from_crs,
    py_value,
    records,
    require_columns,
    stable_uuid,
)

__all__ = [
    "CODE_VERSION",
    "DEFECT_PSET",
    "ELEMENT_IFC_CLASSES",
    "ELEMENT_PSET",
    "ELEMENT_QTO",
    "IFC_SCHEMA",
    "UNASSIGNED_HOST_NAME",
    "IfcSummary",
    "compound_angle",
    "write_ifc",
]

# Bumped when a change of code changes what the IFC writer writes: part of the
# asset's code version (orchestration/versions.py).
CODE_VERSION = "ifc-1"

log = logging.getLogger("bridge_pipeline.export")

IFC_SCHEMA = "IFC4X3_ADD2"
DEFECT_PSET = "BP_DamageCube"
ELEMENT_PSET = "BP_Element"
ELEMENT_QTO = "BP_ElementQuantities"
CONDITION_PSET = "BP_ElementCondition"
INSPECTION_PSET = "BP_Inspection"
UNASSIGNED_HOST_NAME = "Unassigned defects"

# element type -> (IFC class, PredefinedType, bridge part that contains it)
ELEMENT_IFC_CLASSES: dict[str, tuple[str, str, str]] = {
    "deck": ("IfcSlab", "FLOOR", "DECK"),
    "slab": ("IfcSlab", "FLOOR", "SUPERSTRUCTURE"),
    "girder": ("IfcBeam", "GIRDER_SEGMENT", "SUPERSTRUCTURE"),
    "box_girder": ("IfcBeam", "GIRDER_SEGMENT", "SUPERSTRUCTURE"),
    "diaphragm": ("IfcBeam", "DIAPHRAGM", "SUPERSTRUCTURE"),
    "railing": ("IfcRailing", "GUARDRAIL", "DECK"),
    "pier_cap": ("IfcBeam", "PIERCAP", "PIER"),
    "column": ("IfcColumn", "PIERSTEM", "PIER"),
    "pier_wall": ("IfcWall", "RETAININGWALL", "PIER"),
    "abutment": ("IfcWall", "RETAININGWALL", "ABUTMENT"),
    "wingwall": ("IfcWall", "RETAININGWALL", "ABUTMENT"),
}
_OTHER_CLASS = ("IfcBuildingElementProxy", "USERDEFINED", "BRIDGE")

# bridge part key -> (PredefinedType, UsageType, parent key, name)
_PARTS: dict[str, tuple[str, str, str, str]] = {
    "SUPERSTRUCTURE": ("SUPERSTRUCTURE", "VERTICAL", "BRIDGE", "Superstructure"),
    "SUBSTRUCTURE": ("SUBSTRUCTURE", "VERTICAL", "BRIDGE", "Substructure"),
    "DECK": ("DECK", "VERTICAL", "SUPERSTRUCTURE", "Deck"),
    "PIER": ("PIER", "LONGITUDINAL", "SUBSTRUCTURE", "Piers"),
    "ABUTMENT": ("ABUTMENT", "LONGITUDINAL", "SUBSTRUCTURE", "Abutments"),
}

# A flat element still needs a closed body: its bounding box gets at least this thickness.
_MIN_BOX_M = 0.01
# Damage cube sides below this (or missing) are raised to it, so the box stays valid.
_MIN_CUBE_M = 0.001
_LABEL_MAX = 255
# Integer columns that parquet may hand over as floats (NaN makes a column float64).
_INTEGER_KEYS = frozenset(
    {
        "element_index",
        "aashto_element",
        "aashto_defect",
        "parent_element",
        "point_count",
        "defect_count",
        "condition_state",
        "n_views",
        "epsg",
        "best_image_defect_id",
    }
)


@dataclasses.dataclass(frozen=True)
class IfcSummary:
    """What :func:`write_ifc` wrote.

    Attributes
    ----------
    path : Path
    schema : str
        ``"IFC4X3_ADD2"``.
    element_count : int
        IFC elements made from the element table.
    hull_count, bbox_count, no_geometry_count : int
        Elements whose body is the convex hull of their points, their bounding box
        (fewer than 4 points or a flat hull), or nothing (no points and no bbox).
    defect_count : int
        ``IfcSurfaceFeature`` DEFECT objects (one per damage cube).
    unassigned_defect_count : int
        Defects whose element was empty or unknown, adhered to the "Unassigned defects"
        proxy in the bridge.
    georeferenced : bool
        True when the file has an ``IfcMapConversion`` to ``IfcProjectedCRS``.
    epsg : int or None
    notes : tuple of str
        Plain sentences for a person (why there is no map conversion, where the
        unassigned defects went, duplicate defect ids).
    """

    path: Path
    schema: str
    element_count: int
    hull_count: int
    bbox_count: int
    no_geometry_count: int
    defect_count: int
    unassigned_defect_count: int
    georeferenced: bool
    epsg: int | None
    notes: tuple[str, ...] = ()

    def to_metadata(self) -> dict[str, Any]:
        """JSON-friendly dict (paths as text)."""
        d = dataclasses.asdict(self)
        d["path"] = str(self.path)
        d["notes"] = list(self.notes)
        return d


class _Writer:
    def __init__(self, *, bridge_id: str, inspection_date: str):
        self.bridge_id = bridge_id
        self.inspection_date = inspection_date
        self.f = ifcopenshell.api.project.create_file(version=IFC_SCHEMA)
        self.used_guids: set[str] = set()
        self.duplicate_ids: list[str] = []

    # -- helpers -------------------------------------------------------------------------
    def guid(self, *parts: object) -> str:
        g = ifcopenshell.guid.compress(stable_uuid(self.bridge_id, *parts).hex)
        if g in self.used_guids:
            self.duplicate_ids.append("/".join(str(p) for p in parts))
            g = ifcopenshell.guid.new()
        self.used_guids.add(g)
        return g

    def create(self, ifc_class: str, predefined_type: str | None, name: str, guid_parts):
        ent = ifcopenshell.api.root.create_entity(
            self.f, ifc_class=ifc_class, predefined_type=predefined_type, name=name
        )
        if guid_parts is not None:
            ent.GlobalId = self.guid(*guid_parts)
        return ent

    def text(self, value: str):
        if len(value) > _LABEL_MAX or "\n" in value:
            return self.f.createIfcText(value)
        return self.f.createIfcLabel(value)

    def ifc_value(self, value: Any):
        """A cell as an IFC value entity, or None to leave the property out."""
        value = py_value(value)
        if value is None:
            return None
        if isinstance(value, bool):
            return self.f.createIfcBoolean(value)
        if isinstance(value, int):
            return self.f.createIfcInteger(value)
        if isinstance(value, float):
            return self.f.createIfcReal(value)
        if isinstance(value, list | dict):
            return self.f.createIfcText(json_text(value))
        return self.text(str(value))

    def add_pset(self, product, name: str, values: Mapping[str, Any]) -> None:
        props = {}
        for key, val in values.items():
            val = py_value(val)
            if key in _INTEGER_KEYS and isinstance(val, float) and val.is_integer():
                val = int(val)
            ifc_val = self.ifc_value(val)
            if ifc_val is not None:
                props[str(key)] = ifc_val
        if not props:
            return
        pset = ifcopenshell.api.pset.add_pset(self.f, product=product, name=name)
        ifcopenshell.api.pset.edit_pset(self.f, pset=pset, properties=props)

    def placement(self, product, matrix: np.ndarray | None = None) -> None:
        ifcopenshell.api.geometry.edit_object_placement(
            self.f, product=product, matrix=np.eye(4) if matrix is None else matrix, is_si=True
        )

    def shape(self, items, rep_type: str):
        return self.f.create_entity(
            "IfcShapeRepresentation",
            ContextOfItems=self.body,
            RepresentationIdentifier="Body",
            RepresentationType=rep_type,
            Items=items,
        )

    # -- structure -----------------------------------------------------------------------
    def project(self, *, bridge_name: str, bridge_type: str) -> None:
        f = self.f
        self.project_ent = self.create(
            "IfcProject",
            None,
            f"{self.bridge_id} inspection {self.inspection_date}",
            ("project", self.inspection_date),
        )
        self.project_ent.Description = "UAV inspection record (bridge_pipeline)"
        units = [
            ifcopenshell.api.unit.add_si_unit(f, unit_type=t)
            for t in ("LENGTHUNIT", "AREAUNIT", "VOLUMEUNIT", "PLANEANGLEUNIT")
        ]
        self.metre = units[0]
        ifcopenshell.api.unit.assign_unit(f, units=units)
        self.model = ifcopenshell.api.context.add_context(f, context_type="Model")
        self.body = ifcopenshell.api.context.add_context(
            f,
            context_type="Model",
            context_identifier="Body",
            target_view="MODEL_VIEW",
            parent=self.model,
        )
        self.site = self.create("IfcSite", None, f"Site of {self.bridge_id}", ("site",))
        self.bridge = self.create("IfcBridge", bridge_type, self.bridge_id, ("bridge",))
        self.bridge.LongName = bridge_name or None
        ifcopenshell.api.aggregate.assign_object(
            f, products=[self.site], relating_object=self.project_ent
        )
        ifcopenshell.api.aggregate.assign_object(
            f, products=[self.bridge], relating_object=self.site
        )
        self.placement(self.site)
        self.placement(self.bridge)
        self.parts: dict[str, Any] = {"BRIDGE": self.bridge}
        self.part("SUPERSTRUCTURE")
        self.part("SUBSTRUCTURE")
        self.sqft = ifcopenshell.api.unit.add_conversion_based_unit(f, name="square foot")
        self.ft = ifcopenshell.api.unit.add_conversion_based_unit(f, name="foot")

    def part(self, key: str):
        if key in self.parts:
            return self.parts[key]
        predefined, usage, parent_key, name = _PARTS[key]
        parent = self.part(parent_key)
        ent = self.create("IfcBridgePart", predefined, name, ("part", key))
        ent.UsageType = usage
        ifcopenshell.api.aggregate.assign_object(self.f, products=[ent], relating_object=parent)
        self.placement(ent)
        self.parts[key] = ent
        return ent

    def georeference(self, geo: GeoInfo) -> None:
        f = self.f
        ifcopenshell.api.georeference.add_georeferencing(f, ifc_class="IfcMapConversion")
        e, n, h = (float(v) for v in geo.origin_crs_m)
        ifcopenshell.api.georeference.edit_georeferencing(
            f,
            projected_crs={
                "Name": f"EPSG:{geo.epsg}",
                "Description": geo.crs_name,
                "MapUnit": self.metre,
            },
            coordinate_operation={
                "Eastings": e,
                "Northings": n,
                "OrthogonalHeight": h,
                "XAxisAbscissa": 1.0,
                "XAxisOrdinate": 0.0,
                "Scale": 1.0,
            },
        )
        # The site's reference position (informative; the map conversion is normative).
        try:
            lon, lat, _ = lonlat_from_crs(geo.origin_crs_m[None, :], geo)[0]
        except Exception as exc:  # pyproj cannot always invert exotic CRSs
            log.warning("no WGS 84 reference position for the IfcSite: %s", exc)
            return
        if math.isfinite(lat) and math.isfinite(lon):
            self.site.RefLatitude = compound_angle(float(lat))
            self.site.RefLongitude = compound_angle(float(lon))
            self.site.RefElevation = h

    # -- elements ------------------------------------------------------------------------
    def element_body(self, pts: np.ndarray, bbox: np.ndarray | None):
        """(representation, origin of the element placement, kind) for an element."""
        if len(pts) >= 4:
            hull = _convex_hull(pts)
            if hull is not None:
                verts, tris = hull
                origin = np.round(verts.mean(axis=0), 3)
                return self.face_set(verts - origin, tris), origin, "hull"
        lo_hi = None
        if len(pts) > 0:
            lo_hi = pts.min(axis=0), pts.max(axis=0)
        elif bbox is not None and np.all(np.isfinite(bbox)):
            lo_hi = bbox[0], bbox[1]
        if lo_hi is None:
            return None, np.zeros(3), "none"
        lo, hi = (np.asarray(a, float) for a in lo_hi)
        centre = (lo + hi) / 2.0
        half = np.maximum((hi - lo) / 2.0, _MIN_BOX_M / 2.0)
        verts, tris = _box_mesh(half)
        origin = np.round(centre, 3)
        return self.face_set(verts + (centre - origin), tris), origin, "bbox"

    def face_set(self, verts: np.ndarray, tris: np.ndarray):
        coords = self.f.create_entity(
            "IfcCartesianPointList3D", CoordList=np.round(verts, 6).tolist()
        )
        fs = self.f.create_entity(
            "IfcTriangulatedFaceSet",
            Coordinates=coords,
            Closed=True,
            CoordIndex=(np.asarray(tris, int) + 1).tolist(),
        )
        return self.shape([fs], "Tessellation")

    def element(self, row: Mapping[str, Any], pts: np.ndarray, conditions: list[dict]):
        etype = str(row.get("type") or "")
        ifc_class, predefined, part_key = ELEMENT_IFC_CLASSES.get(etype, _OTHER_CLASS)
        name = str(row.get("name") or row.get("element_id") or etype or "element")
        key = row.get("element_id") or f"#{row.get('element_index')}"
        ent = self.create(ifc_class, predefined, name, ("element", key))
        if predefined == "USERDEFINED":
            ent.ObjectType = etype.upper() or "UNKNOWN"
        ent.Tag = str(row.get("element_id") or "") or None
        ifcopenshell.api.spatial.assign_container(
            self.f, products=[ent], relating_structure=self.part(part_key)
        )
        bbox = _bbox_of(row)
        rep, origin, kind = self.element_body(pts, bbox)
        m = np.eye(4)
        m[:3, 3] = origin
        self.placement(ent, m)
        if rep is not None:
            ifcopenshell.api.geometry.assign_representation(self.f, product=ent, representation=rep)
        self.add_pset(ent, ELEMENT_PSET, {**row, "geometry_source": kind})
        self.quantities(ent, row)
        self.conditions(ent, conditions)
        return ent, kind

    def quantities(self, ent, row: Mapping[str, Any]) -> None:
        f = self.f
        qs = []
        unit = str(row.get("unit") or "")
        q = _non_negative(row.get("quantity"))
        desc = f"AASHTO National Bridge Element quantity ({unit})"
        if q is not None:
            if unit == "sq ft":
                qs.append(f.createIfcQuantityArea("NBEQuantity", desc, self.sqft, float(q)))
            elif unit == "ft":
                qs.append(f.createIfcQuantityLength("NBEQuantity", desc, self.ft, float(q)))
            elif unit == "each":
                qs.append(f.createIfcQuantityCount("NBEQuantity", desc, None, round(q)))
        qm = _non_negative(row.get("quantity_metric"))
        munit = str(row.get("metric_unit") or "")
        mdesc = f"the NBE quantity in metric units ({munit})"
        if qm is not None:
            if munit == "m2":
                qs.append(f.createIfcQuantityArea("MetricQuantity", mdesc, None, float(qm)))
            elif munit == "m":
                qs.append(f.createIfcQuantityLength("MetricQuantity", mdesc, None, float(qm)))
            elif munit == "each":
                qs.append(f.createIfcQuantityCount("MetricQuantity", mdesc, None, round(qm)))
        pc = _non_negative(row.get("point_count"))
        if pc is not None:
            qs.append(
                f.createIfcQuantityCount(
                    "PointCount", "points of the labelled cloud", None, int(pc)
                )
            )
        if not qs:
            return
        qto = f.create_entity(
            "IfcElementQuantity",
            GlobalId=ifcopenshell.guid.new(),
            Name=ELEMENT_QTO,
            MethodOfMeasurement="AASHTO MBEI quantities measured on the labelled point cloud",
            Quantities=qs,
        )
        f.create_entity(
            "IfcRelDefinesByProperties",
            GlobalId=ifcopenshell.guid.new(),
            RelatedObjects=[ent],
            RelatingPropertyDefinition=qto,
        )

    def conditions(self, ent, rows: list[dict]) -> None:
        keep = (
            "aashto_element",
            "aashto_defect",
            "parent_element",
            "total_quantity",
            "unit",
            "cs1_quantity",
            "cs2_quantity",
            "cs3_quantity",
            "cs4_quantity",
            "defect_count",
        )
        for r in rows:
            defect = py_value(r.get("aashto_defect"))
            name = CONDITION_PSET if defect is None else f"BP_ElementDefect_{int(defect)}"
            self.add_pset(ent, name, {k: r.get(k) for k in keep if k in r})

    def unassigned_host(self):
        if getattr(self, "_unassigned", None) is None:
            ent = self.create(
                "IfcBuildingElementProxy", "NOTDEFINED", UNASSIGNED_HOST_NAME, ("unassigned",)
            )
            ent.Description = "holds the defects that no segmented element was found for"
            ifcopenshell.api.spatial.assign_container(
                self.f, products=[ent], relating_structure=self.bridge
            )
            self.placement(ent)
            self._unassigned = ent
        return self._unassigned

    # -- defects -------------------------------------------------------------------------
    def defect(self, row: Mapping[str, Any], host) -> None:
        f = self.f
        uid = str(row.get("defect_uid") or row.get("defect_key") or "defect")
        ent = self.create("IfcSurfaceFeature", "DEFECT", uid, ("defect", uid))
        comments = row.get("general_comments")
        ent.Description = str(comments) if comments else None
        ent.Tag = str(row.get("defect_key") or "") or None
        axes = cube_axes(row)
        m = np.eye(4)
        m[:3, :3] = axes.T  # columns: u (x), v (y), w (z)
        m[:3, 3] = [float(row[c]) for c in CUBE_POSITION_COLUMNS]
        self.placement(ent, m)
        dims = [_cube_side(row.get(c)) for c in ("dim_length_m", "dim_width_m", "dim_depth_m")]
        profile = f.create_entity(
            "IfcRectangleProfileDef",
            ProfileType="AREA",
            Position=f.createIfcAxis2Placement2D(f.createIfcCartesianPoint((0.0, 0.0))),
            XDim=dims[0],
            YDim=dims[1],
        )
        solid = f.create_entity(
            "IfcExtrudedAreaSolid",
            SweptArea=profile,
            Position=f.createIfcAxis2Placement3D(
                f.createIfcCartesianPoint((0.0, 0.0, -dims[2] / 2))
            ),
            ExtrudedDirection=f.createIfcDirection((0.0, 0.0, 1.0)),
            Depth=dims[2],
        )
        ifcopenshell.api.geometry.assign_representation(
            f, product=ent, representation=self.shape([solid], "SweptSolid")
        )
        ifcopenshell.api.feature.add_feature(f, feature=ent, element=host)
        self.add_pset(ent, DEFECT_PSET, row)


def compound_angle(degrees: float) -> tuple[int, int, int, int]:
    """Decimal degrees as an ``IfcCompoundPlaneAngleMeasure`` (deg, min, s, millionths of s).

    All four components carry the sign of the angle and the millionths stay below
    1,000,000 (rounding is done once, on the total, so 59.9999999 s carries over).
    """
    sign = -1 if degrees < 0 else 1
    total = round(abs(degrees) * 3600 * 1_000_000)
    d, rest = divmod(total, 3600 * 1_000_000)
    m, rest = divmod(rest, 60 * 1_000_000)
    s, us = divmod(rest, 1_000_000)
    return (sign * d, sign * m, sign * s, sign * us)


def _non_negative(value: Any) -> float | None:
    v = py_value(value)
    if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
        return None
    return v


def _cube_side(value: Any) -> float:
    v = py_value(value)
    if v is None or not isinstance(v, int | float) or isinstance(v, bool):
        return 0.05
    return max(float(v), _MIN_CUBE_M)


def _bbox_of(row: Mapping[str, Any]) -> np.ndarray | None:
    keys = [f"bbox_{s}_{a}_m" for s in ("min", "max") for a in "xyz"]
    if not all(k in row for k in keys):
        return None
    vals = [py_value(row[k]) for k in keys]
    if any(v is None for v in vals):
        return None
    return np.array(vals, dtype=float).reshape(2, 3)


def _convex_hull(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices (m, 3) and outward triangles (k, 3) of the hull, or None if degenerate."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):
        return None
    extent = float(np.max(np.ptp(pts, axis=0)))
    if extent <= 0 or hull.volume <= 1e-9 * max(extent, 1.0) ** 3:
        return None
    tris = hull.simplices.copy()
    p = pts[tris]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    flip = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    tris[flip] = tris[flip][:, [0, 2, 1]]
    used, inverse = np.unique(tris.ravel(), return_inverse=True)
    return pts[used], inverse.reshape(-1, 3)


def _box_mesh(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box centred on the origin: 8 vertices and 12 outward triangles."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    verts = signs * half
    # vertex index = 4*ix + 2*iy + iz
    quads = [
        (0, 1, 3, 2),  # x-
        (4, 6, 7, 5),  # x+
        (0, 4, 5, 1),  # y-
        (2, 3, 7, 6),  # y+
        (0, 2, 6, 4),  # z-
        (1, 5, 7, 3),  # z+
    ]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return verts, np.array(tris, int)


def _points_by_element(
    points_xyz_local: np.ndarray, point_element_index: np.ndarray
) -> dict[int, np.ndarray]:
    xyz = np.asarray(points_xyz_local, dtype=float).reshape(-1, 3)
    idx = np.asarray(point_element_index).reshape(-1)
    if len(xyz) != len(idx):
        raise ValueError(
            f"points_xyz_local has {len(xyz)} points but point_element_index has {len(idx)} "
            f"labels; pass the two arrays of the same {ElementsLayout.relative().local_ply.name}"
        )
    keep = idx >= 0
    xyz, idx = xyz[keep], idx[keep].astype(np.int64)
    order = np.argsort(idx, kind="stable")
    xyz, idx = xyz[order], idx[order]
    labels, starts = np.unique(idx, return_index=True)
    chunks = np.split(xyz, starts[1:]) if len(labels) else []
    return {int(k): c for k, c in zip(labels, chunks, strict=True)}


def write_ifc(
    out_path: str | os.PathLike[str],
    *,
    elements: pd.DataFrame,
    points_xyz_local: np.ndarray,
    point_element_index: np.ndarray,
    cubes: pd.DataFrame,
    georeference: Any,
    bridge_id: str,
    bridge_name: str,
    inspection_date: str,
    element_conditions: pd.DataFrame | None = None,
) -> IfcSummary:
    """Write the inspection's bridge elements and damage cubes as one IFC 4.3 file.

    Parameters
    ----------
    out_path : path-like
        The ``.ifc`` file to write (atomically: a failed run leaves no file).
    elements : DataFrame
        ``elements.parquet`` of ``element_labels``: one row per element with
        ``element_index`` (the label in the cloud), ``element_id``, ``name``, ``type``,
        ``aashto_element``, ``unit``, ``quantity``, ``quantity_metric``, ``metric_unit``,
        ``point_count`` and the ``bbox_{min,max}_{x,y,z}_m`` columns (local frame, m).
    points_xyz_local : ndarray, shape (n, 3)
        The labelled cloud in the local frame, metres (``read_labelled``).
    point_element_index : ndarray, shape (n,)
        Each point's ``element_index``; -1 = not bridge.
    cubes : DataFrame
        ``damage_cubes.parquet`` (table contract section 2); may be empty.
    georeference : Georeference or None
        The sparse stage's georeference. ``None`` or not georeferenced: no map
        conversion (the summary's ``georeferenced`` is False and a note says why).
    bridge_id, bridge_name, inspection_date : str
        ``bridge_name`` is the ``IfcBridge``'s LongName (the name the upload's flight
        file gives, :func:`~bridge_pipeline.export.flight_bridge_name`);
        ``inspection_date`` as ``YYYY-MM-DD``.
    element_conditions : DataFrame, optional
        ``element_conditions.parquet`` (contract section 3): each element row becomes the
        property set ``BP_ElementCondition`` and each element-defect row
        ``BP_ElementDefect_<defect number>`` on the element with that ``element_id``.

    Returns
    -------
    IfcSummary

    Raises
    ------
    ValueError
        A table lacks a contract column, the point arrays do not match, or
        ``out_path`` does not end in ``.ifc``.
    """
    out_path = _checked_out_path(out_path)
    _check_tables(elements, cubes)
    by_element = _points_by_element(points_xyz_local, point_element_index)
    geo = geo_info(georeference)
    w, notes = _start_file(
        elements,
        georeference,
        geo,
        bridge_id=bridge_id,
        bridge_name=bridge_name,
        inspection_date=inspection_date,
    )
    conditions = _conditions_by_element(element_conditions)
    hosts, kinds = _add_elements(w, elements, by_element, conditions)
    unassigned = _add_defects(w, cubes, hosts)
    if unassigned:
        notes.append(
            f"{unassigned} defect(s) without a known element adhere to the proxy "
            f"{UNASSIGNED_HOST_NAME!r} in the IfcBridge "
            "(IfcRelAdheresToElement needs an IfcElement, not a bridge part)"
        )
    if w.duplicate_ids:
        notes.append(f"duplicate ids got random GlobalIds: {sorted(set(w.duplicate_ids))[:10]}")

    with atomic_file(out_path) as tmp:
        w.f.write(str(tmp), format=".ifc")
    summary = IfcSummary(
        path=out_path,
        schema=IFC_SCHEMA,
        element_count=len(elements),
        hull_count=kinds["hull"],
        bbox_count=kinds["bbox"],
        no_geometry_count=kinds["none"],
        defect_count=len(cubes),
        unassigned_defect_count=unassigned,
        georeferenced=geo is not None,
        epsg=geo.epsg if geo else None,
        notes=tuple(notes),
    )
    log.info(
        "IFC %s: %d elements (%d hull, %d bbox), %d defects (%d unassigned), georeferenced=%s",
        out_path,
        summary.element_count,
        summary.hull_count,
        summary.bbox_count,
        summary.defect_count,
        unassigned,
        summary.georeferenced,
    )
    return summary


def _checked_out_path(out_path: str | os.PathLike[str]) -> Path:
    """``out_path`` as a Path; ``ValueError`` unless it ends in ``.ifc``."""
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".ifc":
        raise ValueError(f"out_path {out_path} must end in .ifc (STEP physical file)")
    return out_path


def _check_tables(elements: pd.DataFrame, cubes: pd.DataFrame) -> None:
    """``ValueError`` naming the contract columns the element table or the cubes lack."""
    require_columns(elements, ("element_index", "element_id", "name", "type"), "elements")
    require_columns(
        cubes,
        (
            "defect_uid",
            "element_id",
            *CUBE_POSITION_COLUMNS,
            *CUBE_AXIS_COLUMNS,
            "dim_length_m",
            "dim_width_m",
            "dim_depth_m",
        ),
        "cubes",
    )


def _start_file(
    elements: pd.DataFrame,
    georeference: Any,
    geo: GeoInfo | None,
    *,
    bridge_id: str,
    bridge_name: str,
    inspection_date: str,
) -> tuple[_Writer, list[str]]:
    """A new file with the project, site, bridge and its parts, the inspection's property
    set and (when ``geo`` places the model) the map conversion; the notes so far."""
    notes: list[str] = []
    types = set(elements["type"].astype(str))
    w = _Writer(bridge_id=str(bridge_id), inspection_date=str(inspection_date))
    w.project(
        bridge_name=str(bridge_name or ""),
        bridge_type="GIRDER" if types & {"girder", "box_girder"} else "NOTDEFINED",
    )
    w.add_pset(
        w.bridge,
        INSPECTION_PSET,
        {
            "bridge_id": bridge_id,
            "bridge_name": bridge_name,
            "inspection_date": inspection_date,
            "epsg": geo.epsg if geo else None,
            "crs_name": geo.crs_name if geo else None,
            "origin_easting_m": float(geo.origin_crs_m[0]) if geo else None,
            "origin_northing_m": float(geo.origin_crs_m[1]) if geo else None,
            "origin_height_m": float(geo.origin_crs_m[2]) if geo else None,
            "frame": "local: CRS coordinates minus the origin, metres (x east, y north, z up)",
            "source": "bridge_pipeline",
        },
    )
    if geo is not None:
        w.georeference(geo)
    else:
        why = getattr(georeference, "message", "") if georeference is not None else ""
        notes.append(
            "not georeferenced: no IfcMapConversion; coordinates are the local frame in metres"
            + (f" ({why})" if why else "")
        )
    return w, notes


def _conditions_by_element(element_conditions: pd.DataFrame | None) -> dict[str, list[dict]]:
    """The element condition rows (element and element-defect rows) by ``element_id``;
    ``ValueError`` when the table lacks the columns that key them."""
    cond_by_id: dict[str, list[dict]] = {}
    if element_conditions is not None and len(element_conditions):
        require_columns(element_conditions, ("element_id", "aashto_defect"), "element_conditions")
        for r in records(element_conditions):
            cond_by_id.setdefault(str(r.get("element_id") or ""), []).append(r)
    return cond_by_id


def _add_elements(
    w: _Writer,
    elements: pd.DataFrame,
    by_element: dict[int, np.ndarray],
    cond_by_id: dict[str, list[dict]],
) -> tuple[dict[str, Any], dict[str, int]]:
    """One IFC element per row of the element table, its body from its points (local
    frame, m); the first element of each ``element_id`` (the defects' hosts) and the
    count of each kind of body."""
    hosts: dict[str, Any] = {}
    kinds = {"hull": 0, "bbox": 0, "none": 0}
    for row in records(elements):
        idx = py_value(row.get("element_index"))
        pts = by_element.get(int(idx), np.zeros((0, 3))) if idx is not None else np.zeros((0, 3))
        eid = str(row.get("element_id") or "")
        ent, kind = w.element(row, pts, cond_by_id.get(eid, []))
        kinds[kind] += 1
        if eid:
            hosts.setdefault(eid, ent)
    return hosts, kinds


def _add_defects(w: _Writer, cubes: pd.DataFrame, hosts: dict[str, Any]) -> int:
    """One ``IfcSurfaceFeature`` DEFECT per damage cube, adhered to its element's host
    (or the "Unassigned defects" proxy); the number of unassigned defects."""
    unassigned = 0
    for row in records(cubes):
        if any(row.get(c) is None for c in CUBE_POSITION_COLUMNS):
            raise ValueError(
                f"damage cube {row.get('defect_uid')!r} has no centre "
                f"({', '.join(CUBE_POSITION_COLUMNS)}); the {CubesLayout.stage} stage must "
                "place each cube"
            )
        host = hosts.get(str(row.get("element_id") or ""))
        if host is None:
            host = w.unassigned_host()
            unassigned += 1
        w.defect(row, host)
    return unassigned
