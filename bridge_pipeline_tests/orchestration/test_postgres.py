"""The production instance (deploy/dagster-postgres.yaml) on a real PostgreSQL server.

The ``postgres_server`` fixture (conftest.py, bridge_pipeline_tests/postgres.py) starts a
throwaway server for the session; each test gets its own database and a DAGSTER_HOME
holding a copy of the production yaml, configured only through the DAGSTER_PG_*
environment variables, as in production.
"""

from __future__ import annotations

import json
import re
import shutil
import uuid

import pytest
import yaml
from dagster import (
    AssetKey,
    DagsterEventType,
    DagsterInstance,
    DagsterInvalidConfigError,
    DagsterRunStatus,
    RunsFilter,
    job,
    op,
)
from dagster._core.remote_origin import (
    InProcessCodeLocationOrigin,
    RemoteJobOrigin,
    RemoteRepositoryOrigin,
)
from dagster._core.run_coordinator import SubmitRunContext
from dagster._core.types.loadable_target_origin import LoadableTargetOrigin

from bridge_pipeline.orchestration.commands import process_upload
from bridge_pipeline_tests.conftest import PROJECT_ROOT
from bridge_pipeline_tests.factories import make_upload

pytestmark = pytest.mark.slow

PROD_YAML = PROJECT_ROOT / "deploy" / "dagster-postgres.yaml"
LOCAL_YAML = PROJECT_ROOT / "dagster.yaml"
PG_VARS = (
    "DAGSTER_PG_USERNAME",
    "DAGSTER_PG_PASSWORD",
    "DAGSTER_PG_HOST",
    "DAGSTER_PG_DB",
    "DAGSTER_PG_PORT",
)


def _load(path):
    return yaml.safe_load(path.read_text(encoding="utf-8"))


@pytest.fixture
def pg_home(tmp_path_factory, monkeypatch, postgres_server):
    """A DAGSTER_HOME with the production yaml, pointed at a fresh database."""
    db = postgres_server.create_database(f"t_{uuid.uuid4().hex[:12]}")
    home = tmp_path_factory.mktemp("dagster_home_pg")
    shutil.copy(PROD_YAML, home / "dagster.yaml")
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    for name, value in db.dagster_env().items():
        monkeypatch.setenv(name, value)
    return home, db


# -- the file itself (no server needed) ---------------------------------------------------


def test_yaml_holds_no_literal_credentials():
    cfg = _load(PROD_YAML)
    db = cfg["storage"]["postgres"]["postgres_db"]
    assert "postgres_url" not in cfg["storage"]["postgres"]
    fields = {"username", "password", "hostname", "db_name", "port"}
    assert fields <= set(db)
    for field in fields:
        assert set(db[field]) == {"env"}, f"{field} must come from the environment"
        assert db[field]["env"].startswith("DAGSTER_PG_")
    assert {db[f]["env"] for f in fields} == set(PG_VARS)
    # the installed driver is psycopg2; a bare `postgresql` scheme means psycopg 3 to SQLAlchemy
    assert db["scheme"] == "postgresql+psycopg2"
    text = PROD_YAML.read_text(encoding="utf-8")
    assert not re.search(r"://[^\s]*@", text), "no connection URL with credentials"
    for line in text.splitlines():
        code = line.split("#", 1)[0]
        assert not re.search(r"\b(password|username)\s*:\s*\S", code), line


def test_yaml_agrees_with_local_instance():
    prod, local = _load(PROD_YAML), _load(LOCAL_YAML)
    for section in ("retention", "telemetry", "concurrency", "run_launcher"):
        assert prod[section] == local[section], section
    assert prod["run_coordinator"]["class"] == local["run_coordinator"]["class"]
    assert prod["run_coordinator"]["class"] == "QueuedRunCoordinator"

    def limits(cfg):
        items = cfg["run_coordinator"]["config"]["tag_concurrency_limits"]
        return {t["key"]: t["limit"] for t in items}

    assert limits(prod)["bridge_pipeline/heavy"] == limits(local)["bridge_pipeline/heavy"] == 1
    assert limits(prod)["bridge_pipeline/gpu"] == 1
    # one run per inspection at a time, in both
    for cfg in (prod, local):
        (per_inspection,) = [
            t
            for t in cfg["run_coordinator"]["config"]["tag_concurrency_limits"]
            if t["key"] == "bridge_pipeline/inspection"
        ]
        assert per_inspection == {
            "key": "bridge_pipeline/inspection",
            "value": {"applyLimitPerUniqueValue": True},
            "limit": 1,
        }
    assert prod["run_coordinator"]["config"]["max_concurrent_runs"] >= 1


@pytest.mark.parametrize("missing", PG_VARS)
def test_missing_env_var_is_named_when_the_instance_loads(tmp_path, monkeypatch, missing):
    shutil.copy(PROD_YAML, tmp_path / "dagster.yaml")
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path))
    for name in PG_VARS:
        monkeypatch.setenv(name, "5432" if name == "DAGSTER_PG_PORT" else "x")
    monkeypatch.delenv(missing)
    with pytest.raises(DagsterInvalidConfigError) as err:
        DagsterInstance.get()
    assert f'environment variable "{missing}" which is not set' in str(err.value)


@pytest.mark.parametrize("ci", [None, "true"])
def test_missing_server_skips_locally_and_fails_in_ci(monkeypatch, ci):
    from bridge_pipeline_tests import postgres

    monkeypatch.setattr(postgres, "find_postgres_bin", lambda: None)
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    expected = pytest.skip.Exception if ci is None else pytest.fail.Exception
    with pytest.raises(expected) as err, postgres.postgres_or_skip():
        pass
    assert "`postgresql` package" in str(err.value)
    assert ("CI is set" in str(err.value)) == (ci is not None)


# -- on the server ------------------------------------------------------------------------


def test_inspection_graph_runs_on_postgres(pg_home, tmp_path, postgres_server, capsys):
    home, db = pg_home
    up = make_upload(tmp_path / "landing", "BR-9", "2026-04-02", n_images=2)
    store = tmp_path / "store"
    with DagsterInstance.get() as inst:
        assert type(inst.run_storage).__name__ == "PostgresRunStorage"
        assert type(inst.event_log_storage).__name__ == "PostgresEventLogStorage"
        summary = process_upload(up, store_root=store, instance=inst)
    out = capsys.readouterr().out
    # random noise: ingest and defect detection work, reconstruction refuses the photos
    assert not summary["success"]
    assert re.search(r"flight_images\s+ok", out) and re.search(r"defect_masks\s+ok", out)
    assert re.search(r"sparse_reconstruction\s+FAILED", out) and "do not overlap" in out
    run_id = summary["run_id"]

    # a fresh instance from the same DAGSTER_HOME reads it all back from the server
    with DagsterInstance.get() as inst:
        runs = inst.get_runs()
        assert [r.run_id for r in runs] == [run_id]
        run = runs[0]
        assert run.job_name == "inspection_job" and run.status == DagsterRunStatus.FAILURE
        assert run.tags["bridge_pipeline/source"] == "cli"
        assert run.tags["dagster/partition"] == "BR-9|2026-04-02"
        assert inst.get_dynamic_partitions("bridge") == ["BR-9"]
        assert inst.get_dynamic_partitions("inspection_date") == ["2026-04-02"]

        fi = inst.fetch_materializations(AssetKey("flight_images"), limit=5).records
        assert len(fi) == 1 and fi[0].run_id == run_id
        mat = fi[0].asset_materialization
        assert mat.partition == "BR-9|2026-04-02"
        assert mat.metadata["images"].value == 2
        assert mat.metadata["gps_coverage_pct"].value == 100.0
        assert len(mat.metadata["content_hash"].value) >= 16
        dm = inst.fetch_materializations(AssetKey("defect_masks"), limit=5).records
        assert len(dm) == 1 and dm[0].asset_materialization.metadata["images"].value == 2
        assert not inst.fetch_materializations(AssetKey("sparse_reconstruction"), limit=5).records
        assert inst.get_materialized_partitions(AssetKey("flight_images")) == {"BR-9|2026-04-02"}

        # the stale scan reads the same indexed tags from PostgreSQL: the failed stage
        # and what follows it are due, what finished is not
        from bridge_pipeline.definitions import defs as real_defs
        from bridge_pipeline.orchestration.jobs import inspection_targets
        from bridge_pipeline.orchestration.staleness import scan_stale

        graph = real_defs.resolve_asset_graph()
        scan = scan_stale(inst, graph, targets=inspection_targets(graph))
        due = {a.asset: a.reason for s in scan.stale for a in s.assets}
        assert scan.inspections_scanned == 1
        assert due["sparse_reconstruction"] == "never materialized"
        assert due["dense_reconstruction"] == "upstream sparse_reconstruction re-runs"
        assert "flight_images" not in due and "defect_masks" not in due

        all_logs = inst.all_logs(run_id)
        events = [e for e in all_logs if e.is_dagster_event]
        by_type: dict[DagsterEventType, list[str]] = {}
        for e in events:
            by_type.setdefault(e.dagster_event_type, []).append(e.step_key or "")
        assert by_type[DagsterEventType.STEP_FAILURE] == ["sparse_reconstruction"]
        failure = next(e for e in events if e.dagster_event_type == DagsterEventType.STEP_FAILURE)
        assert "do not overlap" in failure.dagster_event.step_failure_data.error.message
        assert by_type[DagsterEventType.RUN_FAILURE] == [""]
        # everything downstream of the reconstruction was planned but never started
        planned = set(by_type[DagsterEventType.ASSET_MATERIALIZATION_PLANNED])
        assert {"dense_reconstruction", "inspection_report", "ifc_export"} <= planned
        started = sorted(by_type[DagsterEventType.STEP_START])
        assert started == ["defect_masks", "flight_images", "sparse_reconstruction"]
        materialized = sorted(by_type[DagsterEventType.ASSET_MATERIALIZATION])
        assert materialized == ["defect_masks", "flight_images"]

    # ... and the rows really are in PostgreSQL, in this test's database
    rows = postgres_server.psql(
        f"SELECT run_id, pipeline_name, status FROM runs WHERE run_id = '{run_id}'",
        db=db.db_name,
        as_app=True,
    )
    assert rows == [(run_id, "inspection_job", "FAILURE")]
    rows = postgres_server.psql(
        "SELECT partitions_def_name, partition FROM dynamic_partitions ORDER BY 1",
        db=db.db_name,
    )
    assert rows == [("bridge", "BR-9"), ("inspection_date", "2026-04-02")]
    rows = postgres_server.psql(
        "SELECT asset_key, partition, event FROM event_logs "
        f"WHERE run_id = '{run_id}' AND dagster_event_type = 'ASSET_MATERIALIZATION' "
        "ORDER BY asset_key",
        db=db.db_name,
    )
    assert [(json.loads(k), p) for k, p, _ in rows] == [
        (["defect_masks"], "BR-9|2026-04-02"),
        (["flight_images"], "BR-9|2026-04-02"),
    ]
    assert '"gps_coverage_pct"' in rows[1][2] and '"content_hash"' in rows[1][2]
    (n_events,) = postgres_server.psql(
        f"SELECT count(*) FROM event_logs WHERE run_id = '{run_id}'", db=db.db_name
    )[0]
    assert int(n_events) == len(all_logs) > 10
    # nothing fell back to SQLite in DAGSTER_HOME
    assert not [p for p in home.rglob("*") if p.suffix in (".db", ".sqlite")]


@op
def _noop():
    return 1


@job(tags={"bridge_pipeline/heavy": "cpu"})
def _tiny_job():
    _noop()


def _origin(job_name: str) -> RemoteJobOrigin:
    # where a real deployment's runs come from: the project's code location
    location = InProcessCodeLocationOrigin(
        LoadableTargetOrigin(module_name="bridge_pipeline.definitions"),
        location_name="bridge_pipeline",
    )
    return RemoteJobOrigin(RemoteRepositoryOrigin(location, "__repository__"), job_name)


def test_two_instances_share_one_database(pg_home):
    # the webserver and the daemon are separate processes, each with its own instance
    home, _ = pg_home
    webserver = DagsterInstance.get()
    daemon = DagsterInstance.from_config(str(home))
    try:
        # the queue limits of the yaml are what the daemon's run queue applies
        queue = daemon.get_concurrency_config().run_queue_config
        assert queue.max_concurrent_runs == 4
        assert {(t["key"], t["limit"]) for t in queue.tag_concurrency_limits} == {
            ("bridge_pipeline/heavy", 1),
            ("bridge_pipeline/gpu", 1),
            ("bridge_pipeline/inspection", 1),
        }
        assert type(daemon.run_coordinator).__name__ == "QueuedRunCoordinator"

        # a run executed through one is visible, with its events, through the other
        result = _tiny_job.execute_in_process(instance=webserver)
        assert result.success
        run = daemon.get_run_by_id(result.run_id)
        assert run is not None and run.status == DagsterRunStatus.SUCCESS
        assert run.tags["bridge_pipeline/heavy"] == "cpu"
        types = {e.dagster_event_type for e in daemon.all_logs(result.run_id) if e.is_dagster_event}
        assert DagsterEventType.RUN_SUCCESS in types

        # a run the webserver submits waits in the queue the daemon reads, and the
        # daemon's decision is what the webserver then shows
        run = webserver.create_run_for_job(
            _tiny_job, remote_job_origin=_origin(_tiny_job.name), tags={"bridge_pipeline/gpu": "1"}
        )
        webserver.run_coordinator.submit_run(SubmitRunContext(run, workspace=None))
        seen = daemon.get_runs(filters=RunsFilter(statuses=[DagsterRunStatus.QUEUED]))
        assert [r.run_id for r in seen] == [run.run_id]
        assert seen[0].tags["bridge_pipeline/gpu"] == "1"
        assert daemon.run_coordinator.cancel_run(run.run_id)
        assert webserver.get_run_by_id(run.run_id).status == DagsterRunStatus.CANCELED

        # partitions and pool slots are shared state too
        daemon.add_dynamic_partitions("bridge", ["BR-77"])
        assert webserver.get_dynamic_partitions("bridge") == ["BR-77"]
        webserver.event_log_storage.set_concurrency_slots("gpu", 1)
        assert daemon.event_log_storage.get_concurrency_info("gpu").slot_count == 1
    finally:
        webserver.dispose()
        daemon.dispose()
