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


def _store_with_cloud(tmp_path):
    """A store whose inspection has a finished georeferenced cloud (a synthetic girder
    bridge's surfaces, no rendering) and sparse georeference."""
    import json

    import numpy as np
    import open3d as o3d
    import pyproj

    from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
    from bridge_pipeline.synthetic.bridges import build_scene
    from bridge_pipeline.synthetic.truth import surface_points

    scene = build_scene("girder", np.random.default_rng(3))
    sp = surface_points(scene, np.random.default_rng(0), density_per_m2=100.0)
    store = LocalArtifactStore(tmp_path / "store")
    key = InspectionKey("BR-0001", "2026-05-01")
    with store.write_stage(key, "georeferenced_cloud") as out:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sp["xyz_world_m"]))
        pcd.normals = o3d.utility.Vector3dVector(sp["normal_world"].astype(float))
        pcd.colors = o3d.utility.Vector3dVector(np.full((len(sp["xyz_world_m"]), 3), 0.5))
        o3d.io.write_point_cloud(str(out / "cloud_local.ply"), pcd)
    with store.write_stage(key, "sparse_reconstruction") as out:
        geo = {
            "georeferenced": True,
            "epsg": 32613,
            "crs_wkt": pyproj.CRS.from_epsg(32613).to_wkt(),
            "origin_crs_m": [500000.0, 4400000.0, 1500.0],
        }
        (out / "georeference.json").write_text(json.dumps(geo))
    return store.stage_dir(key, "element_labels")


def test_element_labels_auto_path_and_a_bad_recipe(instance, tmp_path):
    from bridge_pipeline.orchestration.assets import element_labels

    folder = _store_with_cloud(tmp_path)
    result = _materialize(instance, tmp_path, [element_labels])
    assert result.success
    meta = result.asset_materializations_for_node("element_labels")[0].metadata
    assert meta["method"].value == "auto" and meta["elements"].value >= 10
    table = pd.read_parquet(folder / "elements.parquet")
    assert 12 in set(table["aashto_element"].dropna().astype(int))  # the deck
    bad = _materialize(
        instance,
        tmp_path,
        [element_labels],
        run_config={
            "ops": {"element_labels": {"config": {"recipe_yaml": "steps:\n  - {op: kmeans}\n"}}}
        },
        raise_on_error=False,
    )
    assert not bad.success
    failure = next(e for e in bad.all_events if e.event_type_value == "STEP_FAILURE")
    assert "kmeans" in failure.step_failure_data.error.message
    assert (folder / "elements.parquet").is_file()  # the earlier result is kept
