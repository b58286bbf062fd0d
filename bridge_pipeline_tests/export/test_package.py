"""The export package as a whole: public API, purity, and tables as parquet hands them over."""

import subprocess
import sys

import ifcopenshell
import ifcopenshell.util.element
import pandas as pd

import bridge_pipeline.export as export
from bridge_pipeline_tests.conftest import PROJECT_ROOT


def test_public_api():
    assert set(export.__all__) == {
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
    }
    for name in export.__all__:
        assert getattr(export, name) is not None


def test_export_never_imports_dagster():
    code = (
        "import sys, importlib, pkgutil\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'dagster' or name.startswith(('dagster.', 'dagster_')):\n"
        "            raise ImportError('domain code imported ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "pkg = importlib.import_module('bridge_pipeline.export')\n"
        "for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "    importlib.import_module(m.name)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=PROJECT_ROOT
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_writers_accept_tables_read_back_from_parquet(tmp_path, bridge):
    # parquet turns list columns into numpy arrays and keeps nullable Int64 / bool dtypes
    bridge["cubes"].to_parquet(tmp_path / "damage_cubes.parquet", index=False)
    bridge["elements"].to_parquet(tmp_path / "elements.parquet", index=False)
    cubes = pd.read_parquet(tmp_path / "damage_cubes.parquet")
    elements = pd.read_parquet(tmp_path / "elements.parquet")
    geo = bridge["georeference"]
    summary = export.write_ifc(
        tmp_path / "b.ifc",
        elements=elements,
        points_xyz_local=bridge["xyz"],
        point_element_index=bridge["labels"],
        cubes=cubes,
        georeference=geo,
        bridge_id="BR-0042",
        bridge_name="",
        inspection_date="2026-05-01",
    )
    model = ifcopenshell.open(str(summary.path))
    feat = next(f for f in model.by_type("IfcSurfaceFeature") if f.Name == "BR-0042-D0001")
    props = ifcopenshell.util.element.get_psets(feat)["BP_DamageCube"]
    assert props["images"] == '["DJI_0004","DJI_0005"]' and props["aashto_element"] == 12
    assert props["cracking"] is True
    csv_path = export.write_revit_csv(
        tmp_path / "r.csv", cubes, point_cloud_file="labelled.las", georeference=geo
    )
    assert "DJI_0004 DJI_0005" in csv_path.read_text(encoding="utf-8")
    fp = export.element_footprints(elements, bridge["xyz"], bridge["labels"])
    export.write_geopackage(tmp_path / "g.gpkg", cubes, fp, geo)
    export.write_geojson(tmp_path / "g.geojson", cubes)


def test_the_exports_read_the_columns_the_cube_writer_writes_both_the_contracts(tmp_path, bridge):
    """CUBE_COLUMNS (what the exporters read), the cube stage's writer and the table
    contract name the same columns in the same order: one definition, in core.contracts."""
    from bridge_pipeline.core.contracts import DAMAGE_CUBES
    from bridge_pipeline.cubes import DAMAGE_CUBE_COLUMNS, write_cubes
    from bridge_pipeline.export._common import (
        CUBE_AXIS_COLUMNS,
        CUBE_COLUMNS,
        CUBE_POSITION_COLUMNS,
    )
    from bridge_pipeline_tests.cubes.test_io import _result

    assert DAMAGE_CUBES.columns == DAMAGE_CUBE_COLUMNS
    assert tuple(c for c in DAMAGE_CUBES.columns if c != "polyline_crs_m") == CUBE_COLUMNS
    assert set(CUBE_POSITION_COLUMNS) | set(CUBE_AXIS_COLUMNS) <= set(CUBE_COLUMNS)
    files = write_cubes(_result(), tmp_path / "damage_cubes")
    written = pd.read_parquet(files["cubes_parquet"])
    assert tuple(written.columns) == DAMAGE_CUBES.columns
    assert [c for c in written.columns if c in CUBE_COLUMNS] == list(CUBE_COLUMNS)
    # and what the writer wrote is what the exporters take
    summary = export.write_ifc(
        tmp_path / "w.ifc",
        elements=bridge["elements"],
        points_xyz_local=bridge["xyz"],
        point_element_index=bridge["labels"],
        cubes=written,
        georeference=None,
        bridge_id="B1",
        bridge_name="",
        inspection_date="2024-05-01",
    )
    assert summary.defect_count == len(written)
    text = export.write_revit_csv(
        tmp_path / "w.csv", written, point_cloud_file="x.las", georeference=None
    )
    assert len(text.read_text(encoding="utf-8").splitlines()) == len(written) + 1
