"""The stage assets on a temporary instance, beyond ingest."""

import pandas as pd
from dagster import materialize

from bridge_pipeline.orchestration.assets import defect_masks, flight_images, sparse_reconstruction
from bridge_pipeline.orchestration.partitions import partition_key, register_inspection
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline_tests.factories import make_upload


def _materialize(instance, tmp_path, assets, **kw):
    key = register_inspection(instance, "BR-0001", "2026-05-01")
    return materialize(
        assets,
        partition_key=partition_key(key),
        instance=instance,
        resources={
            "landing": LandingZone(root=str(tmp_path / "landing")),
            "store": StoreResource(root=str(tmp_path / "store")),
        },
        **kw,
    )


def test_defect_masks_write_a_mask_per_photo_and_a_table(instance, tmp_path):
    make_upload(tmp_path / "landing", n_images=2)
    result = _materialize(instance, tmp_path, [flight_images, defect_masks])
    assert result.success
    folder = tmp_path / "store" / "BR-0001" / "2026-05-01" / "defect_masks"
    assert sorted(p.name for p in (folder / "masks").iterdir()) == ["DJI_0000.png", "DJI_0001.png"]
    table = pd.read_parquet(folder / "defects.parquet")
    assert {"image", "type", "area_px", "length_px", "max_width_px"} <= set(table.columns)
    mat = result.asset_materializations_for_node("defect_masks")[0]
    assert mat.metadata["images"].value == 2


def test_non_overlapping_photos_fail_sparse_but_not_defects(instance, tmp_path):
    # Random noise photos share no features: reconstruction must refuse, plainly.
    make_upload(tmp_path / "landing", n_images=3)
    result = _materialize(
        instance,
        tmp_path,
        [flight_images, sparse_reconstruction, defect_masks],
        raise_on_error=False,
    )
    assert not result.success
    failures = {
        e.step_key: e.step_failure_data.error.message
        for e in result.all_events
        if e.event_type_value == "STEP_FAILURE"
    }
    assert set(failures) == {"sparse_reconstruction"}
    assert "do not overlap" in failures["sparse_reconstruction"]
    inspection = tmp_path / "store" / "BR-0001" / "2026-05-01"
    assert not (inspection / "sparse_reconstruction").exists()
    assert (inspection / "defect_masks" / "defects.parquet").is_file()


def test_first_inspection_of_a_bridge_materializes_an_explicit_no_baseline(instance, tmp_path):
    from bridge_pipeline.orchestration.assets import growth_diffs

    result = _materialize(instance, tmp_path, [growth_diffs])
    assert result.success
    meta = result.asset_materializations_for_node("growth_diffs")[0].metadata
    assert meta["status"].value == "no_baseline"
    assert meta["previous_inspection"].value == "none"
    folder = tmp_path / "store" / "BR-0001" / "2026-05-01" / "growth_diffs"
    assert (folder / "_COMPLETE").is_file()
    assert pd.read_parquet(folder / "pairs.parquet").empty


def test_growth_against_an_unfinished_inspection_is_refused(instance, tmp_path):
    from bridge_pipeline.orchestration.assets import growth_diffs

    result = _materialize(
        instance,
        tmp_path,
        [growth_diffs],
        run_config={"ops": {"growth_diffs": {"config": {"previous_date": "2025-05-01"}}}},
        raise_on_error=False,
    )
    assert not result.success
    failure = next(e for e in result.all_events if e.event_type_value == "STEP_FAILURE")
    assert "cannot be the baseline" in failure.step_failure_data.error.message
    assert not (tmp_path / "store" / "BR-0001" / "2026-05-01" / "growth_diffs").exists()
