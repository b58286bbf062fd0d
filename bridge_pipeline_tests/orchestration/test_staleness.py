"""Stale-only reruns: exactly which (asset, inspection) pairs run again, and why.

The graph under test has the project's real shape (every asset key, dependency and code
version from the real Definitions) with the real ``flight_images`` asset at its root, so
uploads, re-uploads and data versions are the real ones; the stages below it are
stand-ins that do nothing, so each scenario runs in seconds on real Dagster runs with a
real SQLite instance.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import subprocess

import pytest
from dagster import (
    AssetKey,
    DagsterRunStatus,
    Definitions,
    build_sensor_context,
    materialize,
)

from bridge_pipeline.core.landing import write_ready
from bridge_pipeline.core.store import LocalArtifactStore
from bridge_pipeline.defects.classifier import ClassifierParams
from bridge_pipeline.defects.config import preset
from bridge_pipeline.definitions import build_definitions
from bridge_pipeline.orchestration.assets import flight_images
from bridge_pipeline.orchestration.backfill import Scope, plan_backfill, run_backfill
from bridge_pipeline.orchestration.jobs import (
    input_checks,
    inspection_targets,
    previous_inspection_deps,
)
from bridge_pipeline.orchestration.partitions import (
    partition_key,
    register_inspection,
)
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline.orchestration.runs import RUN_PID_TAG, process_tags, reap_dead_runs
from bridge_pipeline.orchestration.sensors import flight_upload_sensor, stale_rerun_sensor
from bridge_pipeline.orchestration.staleness import logical_data_version, scan_stale
from bridge_pipeline_tests.factories import make_upload, stand_in_assets, write_jpeg

REAL = build_definitions()
REAL_GRAPH = REAL.resolve_asset_graph()
TARGETS = inspection_targets(REAL_GRAPH)
DOWNSTREAM_OF_IMAGES = {k.to_user_string() for k in TARGETS} - {"flight_images"}
A, B = ("BR-1", "2026-04-01"), ("BR-2", "2026-04-01")


def stand_in(**code_versions: str) -> Definitions:
    """The real graph's shape; ``code_versions`` overrides some assets' code versions."""
    assets = stand_in_assets(REAL_GRAPH, code_versions=code_versions, keep=[flight_images])
    # placeholders: scans only read the graph; runs bind the test's own folders
    nowhere = "/nonexistent/bridge_pipeline"
    return Definitions(
        assets=assets,
        resources={"landing": LandingZone(root=nowhere), "store": StoreResource(root=nowhere)},
    )


@pytest.fixture
def world(instance, tmp_path):
    landing, store = tmp_path / "landing", tmp_path / "store"
    resources = {
        "landing": LandingZone(root=str(landing)),
        "store": StoreResource(root=str(store)),
    }

    def run(defs: Definitions, key, names=None):
        selection = names or [k.to_user_string() for k in TARGETS]
        ik = register_inspection(instance, *key)
        res = materialize(
            list(defs.assets or []),
            partition_key=partition_key(ik),
            instance=instance,
            resources=resources,
            selection=selection,
        )
        assert res.success
        return res

    def scan(defs: Definitions | None = None):
        graph = (defs or stand_in()).resolve_asset_graph()
        return scan_stale(
            instance,
            graph,
            targets=inspection_targets(graph),
            previous_deps=previous_inspection_deps(),
            input_checks=input_checks(LocalArtifactStore(store)),
        )

    for key in (A, B):
        make_upload(landing, *key, n_images=2)
        run(stand_in(), key)
    return {
        "instance": instance,
        "landing": landing,
        "store": store,
        "run": run,
        "scan": scan,
        "resources": resources,
    }


def pairs(scan) -> set[tuple[str, str]]:
    return scan.pairs()


def test_fresh_inspections_are_not_stale_and_the_hash_is_dagsters(world, instance):
    scan = world["scan"]()
    assert scan.inspections_scanned == 2
    assert pairs(scan) == set()
    # The scan's version arithmetic is Dagster's: recompute one asset's recorded version.
    ev = instance.get_latest_materialization_event(AssetKey("sparse_reconstruction"))
    rec = instance.fetch_materializations(AssetKey("flight_images"), limit=10).records
    parent = {r.partition_key: r.asset_materialization.tags["dagster/data_version"] for r in rec}
    pv = hashlib.sha256(parent[ev.dagster_event.partition].encode()).hexdigest()
    code = REAL_GRAPH.get(AssetKey("sparse_reconstruction")).code_version
    assert ev.asset_materialization.tags["dagster/data_version"] == logical_data_version(
        code, {AssetKey("flight_images"): pv}
    )


def test_new_flight_runs_that_inspection_only(world, instance):
    landing = world["landing"]
    make_upload(landing, "BR-3", "2026-04-02", n_images=2)
    ctx = build_sensor_context(
        instance=instance, resources={"landing": LandingZone(root=str(landing))}
    )
    result = flight_upload_sensor(ctx)
    # A fresh cursor sees all three uploads; the two already ingested with the same
    # content are not requested again.
    assert [r.partition_key.keys_by_dimension["bridge"] for r in result.run_requests] == ["BR-3"]
    plan = plan_backfill(instance, stand_in(), landing, Scope())
    assert [(str(s.key), s.whole) for s in plan.steps] == [("BR-3/2026-04-02", True)]
    assert plan.up_to_date == 2
    assert pairs(world["scan"]()) == set()


def test_unchanged_reupload_reruns_nothing_downstream(world):
    up = world["landing"] / "BR-1" / "2026-04-01"
    write_ready(up)  # the same files uploaded again
    world["run"](stand_in(), A, ["flight_images"])
    assert pairs(world["scan"]()) == set()


def test_changed_reupload_reruns_that_inspection_only(world):
    up = world["landing"] / "BR-1" / "2026-04-01"
    write_jpeg(up / "DJI_0099.JPG", seed=99, gps=(46.8773, -96.7898, 280.0))
    write_ready(up)
    world["run"](stand_in(), A, ["flight_images"])
    scan = world["scan"]()
    assert pairs(scan) == {(name, "BR-1|2026-04-01") for name in DOWNSTREAM_OF_IMAGES}
    reasons = {a.asset: a.reason for a in scan.stale[0].assets}
    assert reasons["sparse_reconstruction"] == "upstream flight_images materialized again since"
    assert reasons["dense_reconstruction"] == "upstream sparse_reconstruction re-runs"


def test_detector_change_reruns_defect_stages_and_downstream_only(world):
    changed = dataclasses.replace(preset("default"), classifier=ClassifierParams(threshold=0.61))
    assert changed.config_hash() != preset("default").config_hash()
    defs = stand_in(defect_masks=f"1-{changed.config_hash()}")
    expected = {
        "defect_masks",
        "growth_diffs",
        "mapped_defects",
        "damage_cubes",
        "gis_layers",
        "ifc_export",
        "revit_csv",
        "inspection_report",
    }
    scan = world["scan"](defs)
    assert pairs(scan) == {(n, p) for n in expected for p in ("BR-1|2026-04-01", "BR-2|2026-04-01")}
    assert {a.reason for s in scan.stale for a in s.assets if a.asset == "defect_masks"} == {
        f"code version now 1-{changed.config_hash()}"
    }
    # Run what it asked for; then nothing is stale and the run key would not repeat.
    for s in scan.stale:
        world["run"](defs, (s.key.bridge, s.key.date), [a.asset for a in s.assets])
    assert pairs(world["scan"](defs)) == set()


def test_dense_code_version_reruns_dense_and_downstream_for_every_inspection(world):
    defs = stand_in(dense_reconstruction="2-new-stereo")
    expected = {
        "dense_reconstruction",
        "georeferenced_cloud",
        "element_labels",
        "mapped_defects",
        "damage_cubes",
        "gis_layers",
        "ifc_export",
        "revit_csv",
        "inspection_report",
    }
    scan = world["scan"](defs)
    assert pairs(scan) == {(n, p) for n in expected for p in ("BR-1|2026-04-01", "BR-2|2026-04-01")}
    # The same state gives the same run key (no repeat requests); a change gives a new one.
    again = world["scan"](defs)
    assert [s.run_key for s in again.stale] == [s.run_key for s in scan.stale]
    assert world["scan"](stand_in(dense_reconstruction="3")).stale[0].run_key != (
        scan.stale[0].run_key
    )


def test_inspection_with_a_run_in_flight_is_left_alone_unless_its_process_died(world, instance):
    defs = stand_in(dense_reconstruction="2")
    job = defs.resolve_implicit_global_asset_job_def()
    dead = subprocess.Popen(["true"])
    dead.wait()
    runs = {}
    for partition, pid in (("BR-1|2026-04-01", os.getpid()), ("BR-2|2026-04-01", dead.pid)):
        runs[partition] = instance.create_run_for_job(
            job,
            tags={"dagster/partition": partition, **process_tags(), RUN_PID_TAG: str(pid)},
            status=DagsterRunStatus.STARTED,
        )
    scan = world["scan"](defs)
    assert {p for _, p in scan.pairs()} == {"BR-2|2026-04-01"}
    assert [str(k) for k in scan.in_flight] == ["BR-1/2026-04-01"]
    # The killed one is marked failed, with the reason; the live one is left alone.
    assert [r.run_id for r in reap_dead_runs(instance)] == [runs["BR-2|2026-04-01"].run_id]
    assert instance.get_run_by_id(runs["BR-2|2026-04-01"].run_id).status == (
        DagsterRunStatus.FAILURE
    )
    assert instance.get_run_by_id(runs["BR-1|2026-04-01"].run_id).status == (
        DagsterRunStatus.STARTED
    )


def test_stale_sensor_requests_one_run_per_stale_inspection(world, instance):
    defs = stand_in(dense_reconstruction="2")
    ctx = build_sensor_context(
        instance=instance, definitions=defs, resources={"store": world["resources"]["store"]}
    )
    result = stale_rerun_sensor(ctx)
    assert len(result.run_requests) == 2
    req = result.run_requests[0]
    assert req.partition_key.keys_by_dimension == {"bridge": "BR-1", "inspection_date": A[1]}
    assert {k.to_user_string() for k in req.asset_selection} >= {"dense_reconstruction"}
    assert "sparse_reconstruction" not in {k.to_user_string() for k in req.asset_selection}
    assert req.run_key.startswith("stale|BR-1|2026-04-01|")
    # dense is heavy: the run carries the tag the run queue limits (asset tags do not)
    assert req.tags["bridge_pipeline/heavy"] == "cpu"
    assert REAL.resolve_job_def("inspection_job").tags["bridge_pipeline/heavy"] == "cpu"
    fresh = stale_rerun_sensor(
        build_sensor_context(
            instance=instance,
            definitions=stand_in(),
            resources={"store": world["resources"]["store"]},
        )
    )
    assert fresh.run_requests == [] and "none stale" in fresh.skip_reason.skip_message


def test_backfill_scope_phantoms_and_resume(world, instance):
    landing = world["landing"]
    make_upload(landing, "BR-1", "2026-06-01", n_images=2)
    make_upload(landing, "BR-2", "2026-06-01", n_images=2, ready=False)  # still uploading
    # Phantom cells: BR-1/BR-2 x three dates are registered, five of six are not real.
    register_inspection(instance, "BR-2", "2025-01-01")
    defs = stand_in(dense_reconstruction="2")
    plan = plan_backfill(instance, defs, landing, Scope(start="2026-01-01"))
    assert [(str(s.key), s.whole) for s in plan.steps] == [
        ("BR-1/2026-04-01", False),
        ("BR-1/2026-06-01", True),
        ("BR-2/2026-04-01", False),
    ]
    only = plan_backfill(instance, defs, landing, Scope(bridges=frozenset({"BR-2"})))
    assert [str(s.key) for s in only.steps] == ["BR-2/2026-04-01"]
    dated = plan_backfill(instance, defs, landing, Scope(end="2026-05-01"))
    assert {str(s.key) for s in dated.steps} == {"BR-1/2026-04-01", "BR-2/2026-04-01"}

    # Interrupted after the first inspection: the next plan holds just the rest.
    runnable = dataclass_replace_defs(defs, world["resources"])
    done = run_backfill(type(plan)(plan.steps[:1], 0, []), runnable, instance, progress=False)
    assert [ok for _, ok, _ in done] == [True]
    again = plan_backfill(instance, defs, landing, Scope(start="2026-01-01"))
    assert [str(s.key) for s in again.steps] == ["BR-1/2026-06-01", "BR-2/2026-04-01"]
    run_backfill(again, runnable, instance, progress=False)
    final = plan_backfill(instance, defs, landing, Scope(start="2026-01-01"))
    assert final.steps == [] and final.up_to_date == 3
    # Only real inspections ever ran: no run for a phantom cell.
    ran = {r.tags.get("dagster/partition") for r in instance.get_runs()}
    assert "BR-2|2025-01-01" not in ran and "BR-2|2026-06-01" not in ran


def dataclass_replace_defs(defs: Definitions, resources) -> Definitions:
    """The stand-in graph with the world's resources and an inspection job, as the real
    Definitions have."""
    from dagster import AssetSelection, define_asset_job

    job = define_asset_job("inspection_job", selection=AssetSelection.all())
    return Definitions(assets=list(defs.assets or []), jobs=[job], resources=resources)


def test_cycle_backfill_job_from_the_launchpad_runs_real_inspections_only(
    world, instance, monkeypatch
):
    """The UI path: the ``cycle_backfill`` job of the real Definitions, launched with a
    scope, runs each real inspection as its own run (here the real graph on noise photos:
    ingest and defects succeed, reconstruction refuses them)."""
    from bridge_pipeline.definitions import build_definitions as real_defs

    landing = world["landing"]
    make_upload(landing, "BR-9", "2026-05-02", n_images=2)
    register_inspection(instance, "BR-9", "2026-01-01")  # a phantom cell
    defs = real_defs(world["resources"])
    job = defs.resolve_job_def("cycle_backfill")
    cfg = {"ops": {"backfill_inspections": {"config": {"bridges": ["BR-9"]}}}}
    dry = job.execute_in_process(
        instance=instance,
        run_config={
            "ops": {"backfill_inspections": {"config": {"bridges": ["BR-9"], "dry_run": True}}}
        },
    )
    assert dry.output_for_node("backfill_inspections") == {"planned": 1, "ok": 0, "failed": 0}
    result = job.execute_in_process(instance=instance, run_config=cfg, raise_on_error=False)
    assert not result.success  # sparse reconstruction refuses noise photos: reported failed
    children = [
        r
        for r in instance.get_runs()
        if r.tags.get("bridge_pipeline/backfill_run") == result.run_id
    ]
    assert [r.tags["dagster/partition"] for r in children] == ["BR-9|2026-05-02"]
    assert instance.get_run_by_id(children[0].run_id).job_name == "inspection_job"


def test_a_changed_earlier_inspection_makes_the_later_ones_baseline_stale(world, instance):
    landing = world["landing"]
    make_upload(landing, "BR-1", "2026-06-01", n_images=2)
    world["run"](stand_in(), ("BR-1", "2026-06-01"))
    assert pairs(world["scan"]()) == set()  # processed in date order: all fresh
    # The earlier inspection's photos are uploaded again, changed: it re-runs, and then
    # the later inspection's co-registration (its sparse model is anchored to the earlier
    # one), growth and cube matching have a new baseline.
    up = landing / "BR-1" / "2026-04-01"
    write_jpeg(up / "DJI_0077.JPG", seed=77, gps=(46.8773, -96.7898, 280.0))
    write_ready(up)
    world["run"](stand_in(), A)
    scan = world["scan"]()
    got = {a.asset: a.reason for s in scan.stale for a in s.assets}
    assert {s.partition for s in scan.stale} == {"BR-1|2026-06-01"}
    assert set(got) == {
        "sparse_reconstruction",
        "dense_reconstruction",
        "georeferenced_cloud",
        "element_labels",
        "mapped_defects",
        "growth_diffs",
        "damage_cubes",
        "gis_layers",
        "ifc_export",
        "revit_csv",
        "inspection_report",
    }
    assert got["growth_diffs"].startswith("previous inspection BR-1/2026-04-01 has a newer")
    assert got["damage_cubes"] == "previous inspection BR-1/2026-04-01 has a newer damage_cubes"
    assert got["sparse_reconstruction"] == (
        "previous inspection BR-1/2026-04-01 has a newer sparse_reconstruction"
    )
    assert got["dense_reconstruction"] == "upstream sparse_reconstruction re-runs"
    world["run"](stand_in(), ("BR-1", "2026-06-01"), sorted(got))
    assert pairs(world["scan"]()) == set()


def test_editing_a_bridges_recipe_reruns_its_labelled_inspections(world, instance):
    import json

    from bridge_pipeline.core.layout import ElementsLayout

    world["run"](stand_in(), A, ["element_labels"])
    world["run"](stand_in(), A, sorted({a for a, _ in world["scan"]().pairs()}))
    assert pairs(world["scan"]()) == set()
    # what the real asset leaves in the store: automatic labels, no recipe
    labelled = world["store"] / A[0] / A[1] / "element_labels"
    labelled.mkdir(parents=True, exist_ok=True)
    ElementsLayout(labelled).summary.write_text(
        json.dumps({"recipe_source": None, "recipe_hash": None})
    )
    assert pairs(world["scan"]()) == set()
    (world["store"] / A[0] / "elements.yaml").write_text(
        "steps:\n  - {op: normal_region, name: deck, seed_xyz: [0, 0, 5], angle_deg: 10}\n"
        "labels:\n  deck: {element_id: deck, name: Deck, type: deck}\n"
    )
    scan = world["scan"]()
    got = {a: r for s in scan.stale for a, r in ((x.asset, x.reason) for x in s.assets)}
    assert "elements.yaml was written since" in got["element_labels"]
    assert {p for _, p in scan.pairs()} == {"BR-1|2026-04-01"}  # B was never labelled
    assert {"mapped_defects", "damage_cubes"} <= set(got)
    # the sensor and the backfill plan read the same store
    defs = Definitions(
        assets=list(stand_in().assets or []),
        resources=world["resources"],
    )
    ctx = build_sensor_context(
        instance=instance, definitions=defs, resources={"store": world["resources"]["store"]}
    )
    req = stale_rerun_sensor(ctx)
    assert [r.partition_key.keys_by_dimension["bridge"] for r in req.run_requests] == ["BR-1"]
    plan = plan_backfill(instance, defs, world["landing"], Scope())
    assert [str(s.key) for s in plan.steps] == ["BR-1/2026-04-01"]


def test_every_asset_has_its_own_code_version_from_its_domain():
    from bridge_pipeline.orchestration.versions import code_versions

    versions = code_versions()
    real = {k.to_user_string(): REAL_GRAPH.get(k).code_version for k in TARGETS}
    assert real == versions
    assert len(set(versions.values())) == len(versions)  # no two assets share one


def test_the_ifc_writers_code_version_reruns_exactly_ifc_export_and_what_follows(
    world, monkeypatch
):
    from bridge_pipeline.export import ifc
    from bridge_pipeline.orchestration.versions import code_versions

    before = code_versions()
    monkeypatch.setattr(ifc, "CODE_VERSION", f"{ifc.CODE_VERSION}-changed")
    after = code_versions()
    assert {k for k in after if after[k] != before[k]} == {"ifc_export"}

    def downstream(name: str) -> set[str]:
        out, todo = set(), [AssetKey(name)]
        while todo:
            k = todo.pop()
            out.add(k.to_user_string())
            todo.extend(REAL_GRAPH.get(k).child_keys)
        return out

    expected = downstream("ifc_export")
    assert "damage_cubes" not in expected and "revit_csv" not in expected
    scan = world["scan"](stand_in(ifc_export=after["ifc_export"]))
    assert pairs(scan) == {(n, p) for n in expected for p in ("BR-1|2026-04-01", "BR-2|2026-04-01")}
