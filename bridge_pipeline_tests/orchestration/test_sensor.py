import json
import time

import pytest
from dagster import build_sensor_context

from bridge_pipeline.core.landing import write_ready
from bridge_pipeline.orchestration.resources import LandingZone
from bridge_pipeline.orchestration.sensors import flight_upload_sensor
from bridge_pipeline_tests.factories import make_upload, write_jpeg


def _tick(instance, landing, cursor=None):
    ctx = build_sensor_context(
        instance=instance, cursor=cursor, resources={"landing": LandingZone(root=str(landing))}
    )
    result = flight_upload_sensor(ctx)
    # What the daemon does before submitting: add the requested partitions.
    for req in result.dynamic_partitions_requests:
        instance.add_dynamic_partitions(req.partitions_def_name, list(req.partition_keys))
    return result


def test_new_upload_registers_partitions_and_requests_one_run(instance, tmp_path):
    make_upload(tmp_path, "BR-7", "2026-05-01")
    res = _tick(instance, tmp_path)
    assert len(res.run_requests) == 1
    req = res.run_requests[0]
    assert req.partition_key.keys_by_dimension == {
        "bridge": "BR-7",
        "inspection_date": "2026-05-01",
    }
    assert req.run_key.startswith("BR-7|2026-05-01|")
    assert instance.get_dynamic_partitions("bridge") == ["BR-7"]
    assert instance.get_dynamic_partitions("inspection_date") == ["2026-05-01"]
    # The next tick sees nothing new and adds nothing.
    res2 = _tick(instance, tmp_path, res.cursor)
    assert res2.run_requests == [] and res2.dynamic_partitions_requests == []


def test_incomplete_waits_then_runs(instance, tmp_path):
    up = make_upload(tmp_path, "BR-7", ready=False)
    res = _tick(instance, tmp_path)
    assert res.run_requests == [] and "incomplete" in res.skip_reason.skip_message
    assert instance.get_dynamic_partitions("bridge") == []
    write_ready(up)
    res = _tick(instance, tmp_path, res.cursor)
    assert len(res.run_requests) == 1


def test_reupload_unchanged_keeps_run_key_changed_gets_new(instance, tmp_path):
    up = make_upload(tmp_path, "BR-7")
    res = _tick(instance, tmp_path)
    key1 = res.run_requests[0].run_key
    time.sleep(0.01)
    write_ready(up)  # re-upload of identical files
    cursor = json.loads(res.cursor)
    cursor["seen"] = {}  # force re-inspection: the run key alone must dedupe it
    res = _tick(instance, tmp_path, json.dumps(cursor))
    assert [r.run_key for r in res.run_requests] == [key1]  # Dagster never runs a run key twice
    write_jpeg(up / "DJI_0002.JPG", seed=123)
    write_ready(up)
    res = _tick(instance, tmp_path, res.cursor)
    assert len(res.run_requests) == 1 and res.run_requests[0].run_key != key1


def test_bad_id_and_manifest_mismatch_are_refused_and_not_registered(instance, tmp_path):
    make_upload(tmp_path, "BR|1")
    up = make_upload(tmp_path, "BR-8", manifest=True)
    (up / "DJI_0001.JPG").write_bytes(b"\xff\xd8 truncated")
    res = _tick(instance, tmp_path)
    assert res.run_requests == []
    assert "invalid bridge id 'BR|1'" in res.skip_reason.skip_message
    assert (
        "manifest mismatch" in res.skip_reason.skip_message
        and "DJI_0001.JPG" in res.skip_reason.skip_message
    )
    assert instance.get_dynamic_partitions("bridge") == []


@pytest.mark.slow
def test_an_upload_the_command_line_processed_is_not_run_again(
    instance, tmp_path, monkeypatch, capsys
):
    # `make demo` then `make ui`: the daemon's first tick saw both uploads as new and
    # re-ran them from scratch.
    from bridge_pipeline.cli import main

    monkeypatch.setenv("BRIDGE_PIPELINE_LANDING", str(tmp_path))
    up = make_upload(tmp_path, "BR-7", "2026-05-01", n_images=1)
    main(["process", str(up), "--store", str(tmp_path / "store")])  # sparse fails: 1 photo
    capsys.readouterr()
    (run,) = instance.get_runs()
    res = _tick(instance, tmp_path)
    assert res.run_requests == []
    assert (
        f"already processed with the same content: BR-7/2026-05-01 (ingested by run "
        f"{run.run_id})" in res.skip_reason.skip_message
    )
    # Changed content runs.
    write_jpeg(up / "DJI_0009.JPG", seed=9)
    write_ready(up)
    res = _tick(instance, tmp_path, res.cursor)
    assert len(res.run_requests) == 1
