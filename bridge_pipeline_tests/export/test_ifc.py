import json
import logging
import math
import warnings

import ifcopenshell
import ifcopenshell.geom
import ifcopenshell.util.element
import ifcopenshell.util.geolocation
import ifcopenshell.util.placement
import ifcopenshell.validate
import numpy as np
import pandas as pd
import pytest

from bridge_pipeline.export import IfcSummary, write_ifc
from bridge_pipeline.export.ifc import (
    DEFECT_PSET,
    ELEMENT_IFC_CLASSES,
    ELEMENT_PSET,
    ELEMENT_QTO,
    UNASSIGNED_HOST_NAME,
    _box_mesh,
    _convex_hull,
    compound_angle,
)
from bridge_pipeline.reconstruction.georef import Georeference
from bridge_pipeline_tests.export import data


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(level=logging.DEBUG)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)


def validation_errors(path) -> list[str]:
    """Every message ``ifcopenshell.validate`` logs at ERROR (schema and EXPRESS rules)."""
    logger = logging.getLogger(f"ifc-validate-{id(path)}")
    logger.propagate = False
    logger.setLevel(logging.DEBUG)
    handler = _Collect()
    logger.addHandler(handler)
    try:
        with warnings.catch_warnings():
            # ifcopenshell's rule executor reads its rule module with an unclosed open()
            warnings.simplefilter("ignore", ResourceWarning)
            ifcopenshell.validate.validate(str(path), logger, express_rules=True)
    finally:
        logger.removeHandler(handler)
    return [r.getMessage() for r in handler.records if r.levelno >= logging.ERROR]


def _write(tmp_path, bridge, *, name="bridge.ifc", cubes=None, georeference="default", **kw):
    geo = bridge["georeference"] if georeference == "default" else georeference
    return write_ifc(
        tmp_path / name,
        elements=bridge["elements"],
        points_xyz_local=bridge["xyz"],
        point_element_index=bridge["labels"],
        cubes=bridge["cubes"] if cubes is None else cubes,
        georeference=geo,
        bridge_id="BR-0042",
        bridge_name="Main Street over Red River",
        inspection_date="2026-05-01",
        **kw,
    )


@pytest.fixture(scope="module")
def written(bridge, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ifc")
    summary = _write(tmp, bridge, element_conditions=bridge["conditions"])
    return summary, ifcopenshell.open(str(summary.path))


def test_validator_reports_zero_errors(written):
    summary, _ = written
    assert validation_errors(summary.path) == []


def test_validator_logger_does_catch_errors(tmp_path, written):
    # the check above is only worth something if a broken file fails it
    _, model = written
    broken = ifcopenshell.file.from_string(model.to_string())
    broken.by_type("IfcBridgePart")[0].UsageType = None
    site = broken.by_type("IfcSite")[0]
    site.RefLatitude = (41, 59, 34, 1_000_000)
    broken.write(str(tmp_path / "broken.ifc"))
    errors = validation_errors(tmp_path / "broken.ifc")
    assert any("MicrosecondsInRange" in e for e in errors)
    assert any("UsageType" in e for e in errors)


def test_summary_counts_and_schema(written):
    summary, model = written
    assert isinstance(summary, IfcSummary)
    assert model.schema_identifier == "IFC4X3_ADD2"
    assert summary.schema == "IFC4X3_ADD2"
    assert (summary.element_count, summary.hull_count, summary.bbox_count) == (11, 8, 2)
    assert summary.no_geometry_count == 1
    assert (summary.defect_count, summary.unassigned_defect_count) == (4, 2)
    assert summary.georeferenced and summary.epsg == data.EPSG
    assert any(UNASSIGNED_HOST_NAME in n for n in summary.notes)
    meta = summary.to_metadata()
    assert json.loads(json.dumps(meta))["path"] == str(summary.path)


def test_spatial_structure_and_units(written):
    _, model = written
    project = model.by_type("IfcProject")[0]
    units = {u.UnitType: u for u in project.UnitsInContext.Units}
    assert units["LENGTHUNIT"].Name == "METRE" and units["LENGTHUNIT"].Prefix is None
    (site,) = model.by_type("IfcSite")
    (bridge,) = model.by_type("IfcBridge")
    assert bridge.PredefinedType == "GIRDER"
    assert ifcopenshell.util.element.get_aggregate(site) == project
    assert ifcopenshell.util.element.get_aggregate(bridge) == site
    parts = {p.PredefinedType: p for p in model.by_type("IfcBridgePart")}
    assert set(parts) == {"SUPERSTRUCTURE", "SUBSTRUCTURE", "DECK", "PIER", "ABUTMENT"}
    assert all(p.UsageType for p in parts.values())
    assert ifcopenshell.util.element.get_aggregate(parts["DECK"]) == parts["SUPERSTRUCTURE"]
    assert ifcopenshell.util.element.get_aggregate(parts["PIER"]) == parts["SUBSTRUCTURE"]
    assert ifcopenshell.util.element.get_aggregate(parts["SUPERSTRUCTURE"]) == bridge
    pset = ifcopenshell.util.element.get_psets(bridge)["BP_Inspection"]
    assert pset["inspection_date"] == "2026-05-01" and pset["epsg"] == data.EPSG


def _elements_by_id(model):
    out = {}
    for el in model.by_type("IfcElement"):
        ps = ifcopenshell.util.element.get_psets(el).get(ELEMENT_PSET)
        if ps and ps.get("element_id"):
            out[ps["element_id"]] = el
    return out


def test_element_classes_predefined_types_and_containers(written, bridge):
    _, model = written
    by_id = _elements_by_id(model)
    assert set(by_id) == set(bridge["elements"]["element_id"])
    part_of = {
        "DECK": "DECK",
        "SUPERSTRUCTURE": "SUPERSTRUCTURE",
        "PIER": "PIER",
        "ABUTMENT": "ABUTMENT",
    }
    for row in bridge["elements"].itertuples():
        el = by_id[row.element_id]
        ifc_class, predefined, part = ELEMENT_IFC_CLASSES[row.type]
        assert el.is_a() == ifc_class and el.PredefinedType == predefined, row.type
        container = ifcopenshell.util.element.get_container(el)
        assert container.is_a("IfcBridgePart") and container.PredefinedType == part_of[part]
        assert el.Name == row.name  # hostile text survives the STEP encoding
    assert by_id["E04"].is_a("IfcColumn") and by_id["E04"].PredefinedType == "PIERSTEM"
    assert by_id["E02"].PredefinedType == "GIRDER_SEGMENT"
    assert by_id["E05"].PredefinedType == "PIERCAP"
    assert by_id["E07"].is_a("IfcRailing")
    assert by_id["E11"].Representation is None  # no points, no bbox


def test_element_quantities_and_properties(written, bridge):
    _, model = written
    by_id = _elements_by_id(model)
    deck = ifcopenshell.util.element.get_psets(by_id["E01"])
    assert deck[ELEMENT_PSET]["aashto_element"] == 12
    assert deck[ELEMENT_PSET]["unit"] == "sq ft"
    assert deck[ELEMENT_PSET]["geometry_source"] == "hull"
    qto = deck[ELEMENT_QTO]
    assert qto["NBEQuantity"] == pytest.approx(1722.2)
    assert qto["MetricQuantity"] == pytest.approx(160.0)
    assert qto["PointCount"] == 4000
    # the NBE quantity is in square feet, the metric one in the project's m2
    rel = next(
        r for r in by_id["E01"].IsDefinedBy if r.RelatingPropertyDefinition.Name == ELEMENT_QTO
    )
    q = {x.Name: x for x in rel.RelatingPropertyDefinition.Quantities}
    assert q["NBEQuantity"].is_a("IfcQuantityArea") and q["NBEQuantity"].Unit.Name == "square foot"
    assert q["MetricQuantity"].Unit is None
    girder = {
        x.Name: x
        for x in next(
            r for r in by_id["E02"].IsDefinedBy if r.RelatingPropertyDefinition.Name == ELEMENT_QTO
        ).RelatingPropertyDefinition.Quantities
    }
    assert (
        girder["NBEQuantity"].is_a("IfcQuantityLength")
        and girder["NBEQuantity"].Unit.Name == "foot"
    )
    column = ifcopenshell.util.element.get_psets(by_id["E04"])
    assert column[ELEMENT_QTO]["NBEQuantity"] == 1
    # element_conditions: element rows and element-defect rows
    assert deck["BP_ElementCondition"]["cs1_quantity"] == pytest.approx(1722.2)
    assert deck["BP_ElementDefect_1130"]["cs2_quantity"] == pytest.approx(1.87)
    assert (
        ifcopenshell.util.element.get_psets(by_id["E09"])[ELEMENT_PSET]["geometry_source"] == "bbox"
    )


def test_round_trip_recovers_every_defect_its_properties_and_position(written, bridge):
    _, model = written
    cubes = bridge["cubes"]
    features = {f.Name: f for f in model.by_type("IfcSurfaceFeature")}
    assert set(features) == set(cubes["defect_uid"])
    by_id = _elements_by_id(model)
    for row in cubes.to_dict("records"):
        feat = features[row["defect_uid"]]
        assert feat.PredefinedType == "DEFECT"
        # adhered, never contained
        assert not feat.ContainedInStructure
        (rel,) = feat.AdheresToElement
        assert rel.is_a("IfcRelAdheresToElement")
        host = rel.RelatingElement
        if row["element_id"] in by_id:
            assert host == by_id[row["element_id"]]
        else:
            assert host.Name == UNASSIGNED_HOST_NAME
            assert ifcopenshell.util.element.get_container(host).is_a("IfcBridge")
        props = ifcopenshell.util.element.get_psets(feat)[DEFECT_PSET]
        for col, value in row.items():
            if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
                assert col not in props, col
            elif isinstance(value, list):
                assert json.loads(props[col]) == value, col
            elif isinstance(value, float):
                assert props[col] == pytest.approx(value, rel=1e-12, abs=1e-12), col
            else:
                assert props[col] == value, col
        # placement + map conversion give the CRS position within 1 mm
        m = ifcopenshell.util.placement.get_local_placement(feat.ObjectPlacement)
        enh = ifcopenshell.util.geolocation.auto_xyz2enh(model, *m[:3, 3])
        np.testing.assert_allclose(
            enh, [row["easting_m"], row["northing_m"], row["height_m"]], atol=1e-3, rtol=0
        )
        # the cube's axes are the placement's axes
        np.testing.assert_allclose(m[:3, 0], [row["u_x"], row["u_y"], row["u_z"]], atol=1e-9)
        np.testing.assert_allclose(m[:3, 2], [row["w_x"], row["w_y"], row["w_z"]], atol=1e-9)


def test_defect_box_geometry_has_the_cube_size(written, bridge):
    _, model = written
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    cubes = bridge["cubes"].set_index("defect_uid")
    for feat in model.by_type("IfcSurfaceFeature"):
        shape = ifcopenshell.geom.create_shape(settings, feat)
        verts = np.array(shape.geometry.verts).reshape(-1, 3)
        row = cubes.loc[feat.Name]
        centre = row[["x_local_m", "y_local_m", "z_local_m"]].to_numpy(float)
        np.testing.assert_allclose(verts.mean(axis=0), centre, atol=1e-6)
        axes = row[["u_x", "u_y", "u_z", "v_x", "v_y", "v_z", "w_x", "w_y", "w_z"]]
        axes = axes.to_numpy(float).reshape(3, 3)
        extents = np.ptp((verts - centre) @ axes.T, axis=0)
        np.testing.assert_allclose(
            extents, row[["dim_length_m", "dim_width_m", "dim_depth_m"]].to_numpy(float), atol=1e-6
        )


def test_element_bodies_are_closed_and_outward(written, bridge):
    _, model = written
    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    by_id = _elements_by_id(model)
    xyz, labels = bridge["xyz"], bridge["labels"]
    for row in bridge["elements"].itertuples():
        el = by_id[row.element_id]
        if el.Representation is None:
            continue
        shape = ifcopenshell.geom.create_shape(settings, el)
        v = np.array(shape.geometry.verts).reshape(-1, 3)
        t = np.array(shape.geometry.faces).reshape(-1, 3)
        volume = np.einsum("ij,ij->i", v[t[:, 0]], np.cross(v[t[:, 1]], v[t[:, 2]])).sum() / 6
        assert volume > 0, row.element_id
        pts = xyz[labels == row.element_index]
        # every point lies inside the body's box (hulls are tight, bbox fallbacks padded)
        assert np.all(pts.min(axis=0) >= v.min(axis=0) - 1e-3)
        assert np.all(pts.max(axis=0) <= v.max(axis=0) + 1e-3)


def test_convex_hull_helper():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (500, 3))
    verts, tris = _convex_hull(pts)
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    from scipy.spatial import ConvexHull

    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    assert vol == pytest.approx(ConvexHull(pts).volume)
    assert _convex_hull(np.c_[pts[:, :2], np.zeros(500)]) is None  # flat
    assert _convex_hull(np.zeros((5, 3))) is None  # one point
    bv, bt = _box_mesh(np.array([1.0, 2.0, 3.0]))
    a, b, c = bv[bt[:, 0]], bv[bt[:, 1]], bv[bt[:, 2]]
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6 == pytest.approx(48.0)


def test_compound_angle_never_rounds_to_a_million_microseconds():
    assert compound_angle(14.999999999999) == (15, 0, 0, 0)
    assert compound_angle(-41.5) == (-41, -30, 0, 0)
    d, m, s, us = compound_angle(41.99302230)
    assert 0 <= us < 1_000_000 and d + m / 60 + (s + us / 1e6) / 3600 == pytest.approx(41.9930223)


def test_map_conversion_and_projected_crs(written):
    _, model = written
    (conv,) = model.by_type("IfcMapConversion")
    assert (conv.Eastings, conv.Northings, conv.OrthogonalHeight) == data.ORIGIN
    assert conv.Scale == 1.0 and conv.XAxisAbscissa == 1.0 and conv.XAxisOrdinate == 0.0
    assert conv.TargetCRS.is_a("IfcProjectedCRS") and conv.TargetCRS.Name == f"EPSG:{data.EPSG}"
    assert conv.SourceCRS.is_a("IfcGeometricRepresentationContext")


def test_no_georeference_gives_a_valid_file_without_map_conversion(tmp_path, bridge):
    summary = _write(tmp_path, bridge, georeference=None)
    assert not summary.georeferenced and summary.epsg is None
    assert any("not georeferenced" in n for n in summary.notes)
    model = ifcopenshell.open(str(summary.path))
    assert not model.by_type("IfcMapConversion") and not model.by_type("IfcProjectedCRS")
    assert len(model.by_type("IfcSurfaceFeature")) == 4
    failed = Georeference(georeferenced=False, message="only 2 GPS fixes")
    summary = _write(tmp_path, bridge, name="failed.ifc", georeference=failed)
    assert not summary.georeferenced
    assert any("only 2 GPS fixes" in n for n in summary.notes)
    assert validation_errors(summary.path) == []


def test_empty_cubes_give_a_valid_file_with_zero_defects(tmp_path, bridge):
    summary = _write(tmp_path, bridge, cubes=bridge["cubes"].iloc[0:0])
    assert summary.defect_count == 0 and summary.unassigned_defect_count == 0
    model = ifcopenshell.open(str(summary.path))
    assert len(model.by_type("IfcSurfaceFeature")) == 0
    assert validation_errors(summary.path) == []


def test_global_ids_are_stable_across_runs(tmp_path, bridge):
    a = ifcopenshell.open(str(_write(tmp_path, bridge, name="a.ifc").path))
    b = ifcopenshell.open(str(_write(tmp_path, bridge, name="b.ifc").path))
    ga = {f.Name: f.GlobalId for f in a.by_type("IfcSurfaceFeature")}
    gb = {f.Name: f.GlobalId for f in b.by_type("IfcSurfaceFeature")}
    assert ga == gb
    assert a.by_type("IfcBridge")[0].GlobalId == b.by_type("IfcBridge")[0].GlobalId
    ids = [e.GlobalId for e in a.by_type("IfcRoot")]
    assert len(ids) == len(set(ids))


def test_bad_inputs_raise_value_errors(tmp_path, bridge):
    with pytest.raises(ValueError, match=r"\.ifc"):
        _write(tmp_path, bridge, name="bridge.txt")
    with pytest.raises(ValueError, match="point_element_index"):
        write_ifc(
            tmp_path / "x.ifc",
            elements=bridge["elements"],
            points_xyz_local=bridge["xyz"],
            point_element_index=bridge["labels"][:-1],
            cubes=bridge["cubes"],
            georeference=None,
            bridge_id="B",
            bridge_name="",
            inspection_date="2026-05-01",
        )
    with pytest.raises(ValueError, match="dim_depth_m"):
        _write(tmp_path, bridge, cubes=bridge["cubes"].drop(columns=["dim_depth_m"]))
    cubes = bridge["cubes"].copy()
    cubes.loc[0, "x_local_m"] = np.nan
    with pytest.raises(ValueError, match="no centre"):
        _write(tmp_path, bridge, cubes=cubes)
    assert not (tmp_path / "bridge.ifc").exists()  # nothing half-written


def _flight(tmp_path, **fields):
    """A ``flight_images`` stage folder whose flight file holds ``fields``."""
    from bridge_pipeline.core.layout import ImagesLayout

    images = ImagesLayout(tmp_path / "flight_images")
    images.dir.mkdir(parents=True, exist_ok=True)
    images.flight_json.write_text(json.dumps(fields), encoding="utf-8")
    return images


def test_flight_bridge_name_falls_back_to_the_bridge_id(tmp_path):
    from bridge_pipeline.export import flight_bridge_name

    named = _flight(tmp_path / "a", bridge_name="  Main Street over Red River ", epsg=32633)
    assert flight_bridge_name(named, "BR-0042") == "Main Street over Red River"
    assert flight_bridge_name(named.dir, "BR-0042") == "Main Street over Red River"
    assert flight_bridge_name(_flight(tmp_path / "b", epsg=32633), "BR-0042") == "BR-0042"
    assert flight_bridge_name(_flight(tmp_path / "c", bridge_name=" "), "BR-0042") == "BR-0042"
    assert flight_bridge_name(_flight(tmp_path / "d", bridge_name=7), "BR-0042") == "BR-0042"
    assert flight_bridge_name(tmp_path / "none", "BR-0042") == "BR-0042"  # no flight file
    broken = _flight(tmp_path / "e")
    broken.flight_json.write_text("{not json", encoding="utf-8")
    assert flight_bridge_name(broken, "BR-0042") == "BR-0042"


def test_the_flight_files_bridge_name_is_the_ifc_bridges_long_name(tmp_path, bridge):
    from bridge_pipeline.export import flight_bridge_name

    images = _flight(tmp_path, bridge_name="Main Street over Red River")

    def write(name: str):
        return write_ifc(
            tmp_path / name,
            elements=bridge["elements"],
            points_xyz_local=bridge["xyz"],
            point_element_index=bridge["labels"],
            cubes=bridge["cubes"],
            georeference=bridge["georeference"],
            bridge_id="BR-0042",
            bridge_name=flight_bridge_name(images, "BR-0042"),
            inspection_date="2026-05-01",
        )

    s = write("named.ifc")
    model = ifcopenshell.open(str(s.path))  # kept: its entities live in it
    (ifc_bridge,) = model.by_type("IfcBridge")
    assert ifc_bridge.Name == "BR-0042" and ifc_bridge.LongName == "Main Street over Red River"
    pset = ifcopenshell.util.element.get_psets(ifc_bridge)["BP_Inspection"]
    assert pset["bridge_id"] == "BR-0042" and pset["bridge_name"] == "Main Street over Red River"
    # without a name in the flight file the bridge id stands for it
    images.flight_json.write_text(json.dumps({"epsg": 32633}), encoding="utf-8")
    s2 = write("unnamed.ifc")
    model2 = ifcopenshell.open(str(s2.path))
    (ifc_bridge,) = model2.by_type("IfcBridge")
    assert ifc_bridge.LongName == "BR-0042"
