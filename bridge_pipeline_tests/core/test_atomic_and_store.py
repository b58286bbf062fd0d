import pytest

from bridge_pipeline.core.atomic import TMP_MARK, atomic_dir, write_text_atomic
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore


def test_atomic_file_replaces_whole(tmp_path):
    p = tmp_path / "a" / "x.txt"
    write_text_atomic(p, "one")
    write_text_atomic(p, "two")
    assert p.read_text() == "two"
    assert [q.name for q in p.parent.iterdir()] == ["x.txt"]


def test_atomic_dir_failure_keeps_old_result(tmp_path):
    target = tmp_path / "stage"
    with atomic_dir(target) as d:
        (d / "f").write_text("old")
    with pytest.raises(RuntimeError), atomic_dir(target) as d:
        (d / "f").write_text("half")
        raise RuntimeError("killed")
    assert (target / "f").read_text() == "old"
    assert not any(TMP_MARK in p.name for p in tmp_path.iterdir())


def test_store_stage_complete_only_after_clean_exit(tmp_path):
    store = LocalArtifactStore(tmp_path)
    key = InspectionKey("BR-1", "2026-05-01")
    with pytest.raises(ValueError), store.write_stage(key, "flight_images") as d:
        (d / "catalogue.parquet").write_bytes(b"partial")
        raise ValueError("disk full")
    assert not store.has_stage(key, "flight_images")
    assert not store.stage_dir(key, "flight_images").exists()
    with store.write_stage(key, "flight_images") as d:
        (d / "catalogue.parquet").write_bytes(b"ok")
    assert store.has_stage(key, "flight_images")
    assert (
        store.stage_dir(key, "flight_images") == tmp_path / "BR-1" / "2026-05-01" / "flight_images"
    )


def test_store_refuses_unsafe_keys(tmp_path):
    store = LocalArtifactStore(tmp_path)
    with pytest.raises(ValueError):
        InspectionKey("../etc", "2026-05-01")
    with pytest.raises(ValueError):
        store.stage_dir(InspectionKey("B", "2026-05-01"), "../x")


def test_previous_inspection_is_the_latest_earlier_date_with_finished_stages(tmp_path):
    store = LocalArtifactStore(tmp_path)
    now = InspectionKey("BR-7", "2026-09-15")
    assert store.previous_inspection(now) is None
    for date in ("2023-05-01", "2024-05-02", "2025-05-03", "2026-11-30"):
        with store.write_stage(InspectionKey("BR-7", date), "defect_masks"):
            pass
    with store.write_stage(InspectionKey("BR-8", "2026-01-01"), "defect_masks"):
        pass  # another bridge
    # 2025's sparse stage was killed: only a partial folder, so 2024 is the baseline
    with store.write_stage(InspectionKey("BR-7", "2024-05-02"), "sparse_reconstruction"):
        pass
    (tmp_path / "BR-7" / "2025-05-03" / ".partial-x-sparse_reconstruction").mkdir()
    (tmp_path / "BR-7" / "notes").mkdir()  # not an inspection folder
    assert store.previous_inspection(now) == InspectionKey("BR-7", "2025-05-03")
    both = ("defect_masks", "sparse_reconstruction")
    assert store.previous_inspection(now, both) == InspectionKey("BR-7", "2024-05-02")
    assert store.previous_inspection(InspectionKey("BR-7", "2023-05-01")) is None
