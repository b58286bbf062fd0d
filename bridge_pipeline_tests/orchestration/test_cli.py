import re

import pandas as pd
import pytest

from bridge_pipeline.cli import main
from bridge_pipeline_tests.factories import make_upload


@pytest.fixture(autouse=True)
def landing_zone(tmp_path, monkeypatch):
    monkeypatch.setenv("BRIDGE_PIPELINE_LANDING", str(tmp_path / "landing"))
    return tmp_path / "landing"


def test_process_runs_the_graph_on_the_configured_instance(dagster_home, tmp_path, capsys):
    # Random-noise photos: ingest and defect detection work, reconstruction must refuse
    # them, and the command must say so and exit non-zero.
    up = make_upload(tmp_path / "landing", "BR-9", "2026-04-02", n_images=2)
    store = tmp_path / "store"
    assert main(["process", str(up), "--store", str(store)]) == 1
    out = capsys.readouterr().out
    assert re.search(r"flight_images\s+ok", out) and re.search(r"defect_masks\s+ok", out)
    assert re.search(r"sparse_reconstruction\s+FAILED", out) and "do not overlap" in out
    assert f"results: {store / 'BR-9' / '2026-04-02'}" in out
    cat = pd.read_parquet(store / "BR-9" / "2026-04-02" / "flight_images" / "catalogue.parquet")
    assert len(cat) == 2
    from dagster import DagsterInstance

    with DagsterInstance.get() as inst:
        assert inst.get_dynamic_partitions("bridge") == ["BR-9"]
        runs = inst.get_runs()
        assert len(runs) == 1 and runs[0].job_name == "inspection_job"


def test_process_refuses_incomplete_upload(dagster_home, tmp_path, capsys):
    up = make_upload(tmp_path / "landing", ready=False)
    assert main(["process", str(up)]) == 2
    assert "incomplete: no _READY" in capsys.readouterr().err


def test_process_refuses_bad_id(dagster_home, tmp_path, capsys):
    up = make_upload(tmp_path / "landing", "bad id")
    assert main(["process", str(up)]) == 2
    assert "invalid bridge id 'bad id'" in capsys.readouterr().err


def test_process_refuses_an_upload_outside_the_landing_zone(dagster_home, tmp_path, capsys):
    up = make_upload(tmp_path / "elsewhere", "BR-9", "2026-04-02", ready=False)
    assert main(["process", str(up)]) == 2
    err = capsys.readouterr().err
    assert "not an upload folder of the landing zone" in err and "--anywhere" in err
    # Asked for, it goes on to check the upload itself.
    assert main(["process", str(up), "--anywhere"]) == 2
    assert "incomplete: no _READY" in capsys.readouterr().err


@pytest.mark.parametrize("bridge", ["_hidden", "CON", "nul.1", "BR-1."])
def test_process_refuses_ids_the_landing_scan_or_windows_cannot_take(
    dagster_home, landing_zone, bridge, capsys
):
    up = make_upload(landing_zone, bridge)
    assert main(["process", str(up)]) == 2
    assert f"invalid bridge id {bridge!r}" in capsys.readouterr().err


def test_process_refuses_an_inspection_another_process_holds(
    dagster_home, landing_zone, tmp_path, capsys
):
    from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore

    up = make_upload(landing_zone, "BR-9", "2026-04-02", n_images=1)
    store = LocalArtifactStore(tmp_path / "store")
    with store.inspection_lock(InspectionKey("BR-9", "2026-04-02")):
        assert main(["process", str(up), "--store", str(store.root)]) == 2
    err = capsys.readouterr().err
    assert "inspection BR-9/2026-04-02 is busy" in err and "Nothing was changed" in err
    assert not (store.root / "BR-9").exists()


def test_process_refuses_while_a_run_of_the_inspection_is_in_progress(
    dagster_home, landing_zone, tmp_path, capsys
):
    from dagster import DagsterInstance, DagsterRun, DagsterRunStatus

    up = make_upload(landing_zone, "BR-9", "2026-04-02", n_images=1)
    with DagsterInstance.get() as inst:
        inst.add_run(
            DagsterRun(
                job_name="inspection_job",
                status=DagsterRunStatus.STARTED,
                tags={
                    "dagster/partition": "BR-9|2026-04-02",
                    "dagster/partition/bridge": "BR-9",
                    "dagster/partition/inspection_date": "2026-04-02",
                },
            )
        )
    assert main(["process", str(up), "--store", str(tmp_path / "store")]) == 2
    err = capsys.readouterr().err
    assert "BR-9/2026-04-02 already has a run in progress" in err and "STARTED" in err


def test_process_prints_the_underlying_error_and_what_to_do(
    dagster_home, landing_zone, tmp_path, capsys, monkeypatch
):
    import importlib

    asset_module = importlib.import_module("bridge_pipeline.orchestration.assets.flight_images")

    def broken(upload, out, **kw):
        raise MemoryError("cannot allocate 1.9 GB")  # not a Failure, not a StoreError

    monkeypatch.setattr(asset_module, "ingest_upload", broken)
    up = make_upload(landing_zone, "BR-9", "2026-04-02", n_images=1)
    assert main(["process", str(up), "--store", str(tmp_path / "store")]) == 1
    out = capsys.readouterr().out
    assert "Error occurred while executing" not in out
    assert "MemoryError: cannot allocate 1.9 GB" in out and "ran out of memory" in out


def test_a_blocking_check_that_failed_is_said_with_its_reason():
    """`process` names the ERROR check that stopped the stages after it (a folded model
    stops everything after sparse_reconstruction) and says why."""
    from dagster import (
        AssetCheckResult,
        AssetCheckSeverity,
        AssetCheckSpec,
        AssetSelection,
        Definitions,
        MaterializeResult,
        asset,
        define_asset_job,
    )

    from bridge_pipeline.orchestration.commands import failed_error_checks

    @asset(check_specs=[AssetCheckSpec("fits", asset="model", blocking=True)])
    def model():
        return MaterializeResult(
            check_results=[
                AssetCheckResult(
                    check_name="fits",
                    passed=False,
                    severity=AssetCheckSeverity.ERROR,
                    description="part of the model is displaced",
                )
            ]
        )

    @asset(
        check_specs=[AssetCheckSpec("minor", asset="other"), AssetCheckSpec("said", asset="other")]
    )
    def other():
        return MaterializeResult(
            check_results=[
                AssetCheckResult(
                    check_name="minor", passed=False, severity=AssetCheckSeverity.WARN
                ),
                # an ERROR that blocks nothing (element_labels.bridge_found): said, no more
                AssetCheckResult(
                    check_name="said",
                    passed=False,
                    severity=AssetCheckSeverity.ERROR,
                    description="no bridge found",
                ),
            ]
        )

    @asset(deps=[model])
    def record():
        return None

    defs = Definitions(
        assets=[model, other, record], jobs=[define_asset_job("j", AssetSelection.all())]
    )
    result = defs.resolve_job_def("j").execute_in_process(raise_on_error=False)
    assert not result.success  # the blocked stage is not run
    assert sorted(failed_error_checks(result.all_events)) == [
        "model.fits failed: part of the model is displaced; the stages after it did not run",
        "other.said failed: no bridge found",
    ]
