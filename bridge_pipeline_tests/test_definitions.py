import subprocess
import sys

import pytest
from dagster import Definitions, MultiPartitionsDefinition

from bridge_pipeline.definitions import defs
from bridge_pipeline.orchestration.partitions import inspection_partitions
from bridge_pipeline_tests.conftest import PROJECT_ROOT

DOMAIN_PACKAGES = sorted(
    p.name
    for p in (PROJECT_ROOT / "bridge_pipeline").iterdir()
    if p.is_dir() and (p / "__init__.py").exists() and p.name != "orchestration"
)


def test_definitions_load_and_validate():
    Definitions.validate_loadable(defs)
    job = defs.resolve_job_def("inspection_job")
    assert job.partitions_def == inspection_partitions
    assert defs.resolve_sensor_def("flight_upload_sensor").job_name == "inspection_job"
    in_job = {k.to_user_string() for k in job.asset_layer.executable_asset_keys}
    assert {"flight_images", "sparse_reconstruction", "dense_reconstruction"} <= in_job
    assert {"georeferenced_cloud", "defect_masks", "growth_diffs"} <= in_job
    assert {"mapped_defects", "damage_cubes", "ifc_export", "revit_csv", "gis_layers"} <= in_job
    assert "element_labels" in in_job  # every run names the elements (or says no bridge)


def test_backfill_and_process_run_the_graph_the_code_location_serves():
    """`process`, `backfill` and the cycle_backfill op build the graph with their own
    resources; it must be the code location's graph, less the control plane."""
    from bridge_pipeline.orchestration.graph import inspection_definitions

    graph = inspection_definitions().resolve_asset_graph()
    served = defs.resolve_asset_graph()
    assert graph.get_all_asset_keys() == served.get_all_asset_keys()
    assert graph.asset_check_keys == served.asset_check_keys
    for key in served.get_all_asset_keys():
        assert graph.get(key).code_version == served.get(key).code_version, key
    named = {j.name for j in defs.resolve_all_job_defs() if not j.name.startswith("__")}
    assert named == {"inspection_job", "cycle_backfill"}


def test_every_stage_asset_uses_the_inspection_partitions():
    specs = list(defs.resolve_all_asset_specs())
    assert specs
    for spec in specs:
        assert spec.partitions_def == inspection_partitions, spec.key
    assert isinstance(inspection_partitions, MultiPartitionsDefinition)
    assert {d.name for d in inspection_partitions.partitions_defs} == {"bridge", "inspection_date"}


@pytest.mark.parametrize("package", DOMAIN_PACKAGES)
def test_domain_packages_never_import_dagster(package):
    code = (
        "import sys, importlib, pkgutil\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'dagster' or name.startswith(('dagster.', 'dagster_')):\n"
        "            raise ImportError('domain code imported ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        f"pkg = importlib.import_module('bridge_pipeline.{package}')\n"
        "for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "    importlib.import_module(m.name)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=PROJECT_ROOT
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_every_asset_check_has_a_description():
    graph = defs.resolve_asset_graph()
    specs = [spec for ad in graph.assets_defs for spec in ad.check_specs]
    assert {s.key for s in specs} == set(graph.asset_check_keys)
    assert any(s.asset_key.to_user_string() == "sparse_reconstruction" for s in specs)
    missing = [s.key.to_user_string() for s in specs if not (s.description or "").strip()]
    assert missing == []
