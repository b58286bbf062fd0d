import importlib

import pandas as pd
import pytest
from dagster import materialize

from bridge_pipeline.orchestration.assets import flight_images
from bridge_pipeline.orchestration.partitions import partition_key, register_inspection
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline_tests.factories import make_upload


def _run(instance, landing, store, bridge="BR-0001", date="2026-05-01", **kw):
    key = register_inspection(instance, bridge, date)
    return materialize(
        [flight_images],
        partition_key=partition_key(key),
        instance=instance,
        resources={
            "landing": LandingZone(root=str(landing)),
            "store": StoreResource(root=str(store)),
        },
        **kw,
    )


def test_materialize_flight_images_for_a_partition(instance, tmp_path):
    landing, store = tmp_path / "landing", tmp_path / "store"
    make_upload(landing, n_images=3)
    result = _run(instance, landing, store)
    assert result.success
    folder = store / "BR-0001" / "2026-05-01" / "flight_images"
    assert len(pd.read_parquet(folder / "catalogue.parquet")) == 3
    assert (folder / "_COMPLETE").is_file()
    mat = result.asset_materializations_for_node("flight_images")[0]
    assert mat.partition == "BR-0001|2026-05-01"
    assert mat.metadata["images"].value == 3
    assert mat.metadata["gps_coverage_pct"].value == 100.0
    assert "data:image/png;base64," in mat.metadata["contact_sheet"].value
    # The data version is the upload's content hash and the ingest code version:
    # unchanged upload, unchanged version.
    tags = mat.tags or {}
    content_hash, _, code = tags.get("dagster/data_version", "").partition("@")
    assert len(content_hash) == 64 and code == "1"
    assert mat.metadata["content_hash"].value == content_hash


def test_failed_ingest_leaves_nothing_that_looks_finished(instance, tmp_path, monkeypatch):
    landing, store = tmp_path / "landing", tmp_path / "store"
    make_upload(landing, n_images=2)
    mod = importlib.import_module("bridge_pipeline.orchestration.assets.flight_images")

    def dying_ingest(upload, out, **kw):
        (out / "catalogue.parquet").write_bytes(b"half")
        raise OSError("killed mid-write")

    monkeypatch.setattr(mod, "ingest_upload", dying_ingest)
    result = _run(instance, landing, store, raise_on_error=False)
    assert not result.success
    inspection = store / "BR-0001" / "2026-05-01"
    assert not (inspection / "flight_images").exists()
    assert [p.name for p in inspection.iterdir()] == []


def test_unusable_upload_fails_with_the_reason(instance, tmp_path):
    landing, store = tmp_path / "landing", tmp_path / "store"
    up = make_upload(landing, n_images=1, ready=False)
    (up / "DJI_0000.JPG").write_text("not a photo")
    (up / "_READY").write_text("")
    result = _run(instance, landing, store, raise_on_error=False)
    assert not result.success
    failure = next(e for e in result.all_events if e.event_type_value == "STEP_FAILURE")
    assert "no usable image" in failure.step_failure_data.error.message


@pytest.mark.parametrize("bridge", ["BR|1", "../x"])
def test_unsafe_keys_never_become_partitions(instance, bridge):
    with pytest.raises(ValueError, match="invalid bridge id"):
        register_inspection(instance, bridge, "2026-05-01")
    assert instance.get_dynamic_partitions("bridge") == []
