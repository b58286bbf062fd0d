"""Faults at the orchestration level: a run killed mid-stage, parallel inspections, an
unwritable store. Real processes (the ``bridge-pipeline`` command) on a real instance."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from dagster import DagsterInstance, DagsterRunStatus, materialize

from bridge_pipeline.core.atomic import TMP_MARK
from bridge_pipeline.core.landing import write_ready
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline.orchestration.assets import flight_images
from bridge_pipeline.orchestration.partitions import partition_key, register_inspection
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline_tests.factories import write_jpeg

CLI = [sys.executable, "-m", "bridge_pipeline.cli"]
pytestmark = pytest.mark.slow


def _upload(landing: Path, bridge: str, date: str, n: int, size=(1600, 1200), seed=0) -> Path:
    up = landing / bridge / date
    up.mkdir(parents=True)
    for i in range(n):
        write_jpeg(
            up / f"DJI_{i:04d}.JPG",
            size=size,
            seed=seed + i,
            gps=(46.8772 + i * 1e-5, -96.7898, 280.0),
        )
    (up / "flight.json").write_text('{"epsg": 32614}', encoding="utf-8")
    write_ready(up, manifest=True)
    return up


def _process(upload: Path, store: Path, env: dict) -> subprocess.Popen:
    return subprocess.Popen(
        [*CLI, "process", str(upload), "--store", str(store)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


@pytest.fixture
def env(dagster_home, tmp_path):
    e = dict(os.environ)
    e["DAGSTER_HOME"] = str(dagster_home)
    e["BRIDGE_PIPELINE_LANDING"] = str(tmp_path / "landing")
    e["BRIDGE_PIPELINE_STORE"] = str(tmp_path / "store")
    return e


def test_sigkill_mid_stage_then_rerun_completes_and_nothing_half_written_is_read(env, tmp_path):
    landing, store = tmp_path / "landing", tmp_path / "store"
    up = _upload(landing, "BR-5", "2026-04-02", n=8)
    folder = store / "BR-5" / "2026-04-02"
    proc = _process(up, store, env)
    deadline = time.monotonic() + 180
    partial = []
    while time.monotonic() < deadline and proc.poll() is None:
        partial = list(folder.glob(f"{TMP_MARK}*-defect_masks")) if folder.is_dir() else []
        if partial:
            break
        time.sleep(0.01)
    assert partial, f"defect_masks never started: {proc.communicate()[0][-2000:]}"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()

    st = LocalArtifactStore(store)
    key = InspectionKey("BR-5", "2026-04-02")
    assert st.has_stage(key, "flight_images")
    assert not st.has_stage(key, "defect_masks")  # the half-written one is not a result
    assert not (folder / "defect_masks").exists()
    with DagsterInstance.get() as inst:
        (run,) = inst.get_runs()
        assert run.status == DagsterRunStatus.STARTED  # nobody left to say otherwise

    again = _process(up, store, env)
    out, _ = again.communicate(timeout=600)
    assert f"run {run.run_id} of an earlier process was killed; marked failed" in out
    assert "defect_masks" in out and "flight_images" in out
    assert st.has_stage(key, "defect_masks"), out
    table = pd.read_parquet(folder / "defect_masks" / "defects.parquet")
    assert set(table["image"]) <= {f"DJI_{i:04d}" for i in range(8)}
    assert len(list((folder / "defect_masks" / "masks").glob("*.png"))) == 8
    assert not list(folder.glob(f"{TMP_MARK}*")), "partials are cleaned up by the rerun"
    with DagsterInstance.get() as inst:
        first = inst.get_run_by_id(run.run_id)
        assert first.status == DagsterRunStatus.FAILURE


def test_two_inspections_in_parallel_do_not_interfere(env, tmp_path):
    landing, store = tmp_path / "landing", tmp_path / "store"
    ups = [
        _upload(landing, "BR-6", "2026-04-02", n=3, size=(640, 480), seed=0),
        _upload(landing, "BR-7", "2026-04-03", n=5, size=(640, 480), seed=10),
    ]
    procs = [_process(u, store, env) for u in ups]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    for (bridge, date, n), out in zip(
        (("BR-6", "2026-04-02", 3), ("BR-7", "2026-04-03", 5)), outs, strict=True
    ):
        folder = store / bridge / date
        assert (folder / "flight_images" / "_COMPLETE").is_file(), out
        cat = pd.read_parquet(folder / "flight_images" / "catalogue.parquet")
        assert len(cat) == n, out
        masks = sorted(p.stem for p in (folder / "defect_masks" / "masks").glob("*.png"))
        assert masks == [f"DJI_{i:04d}" for i in range(n)], out
    with DagsterInstance.get() as inst:
        runs = inst.get_runs()
        assert sorted(r.tags["dagster/partition"] for r in runs) == [
            "BR-6|2026-04-02",
            "BR-7|2026-04-03",
        ]
        assert inst.get_dynamic_partitions("bridge") == ["BR-6", "BR-7"] or sorted(
            inst.get_dynamic_partitions("bridge")
        ) == ["BR-6", "BR-7"]


def test_unwritable_store_fails_the_stage_with_the_reason(instance, tmp_path):
    landing = tmp_path / "landing"
    _upload(landing, "BR-8", "2026-04-02", n=1, size=(64, 48))
    blocker = tmp_path / "store"
    blocker.write_text("a file where the store should be", encoding="utf-8")
    key = register_inspection(instance, "BR-8", "2026-04-02")
    result = materialize(
        [flight_images],
        partition_key=partition_key(key),
        instance=instance,
        resources={
            "landing": LandingZone(root=str(landing)),
            "store": StoreResource(root=str(blocker)),
        },
        raise_on_error=False,
    )
    assert not result.success
    (failure,) = [e for e in result.all_events if e.event_type_value == "STEP_FAILURE"]
    msg = failure.step_failure_data.error.to_string()
    assert "cannot write stage 'flight_images' of BR-8/2026-04-02" in msg
    assert "a file is in the way" in msg
