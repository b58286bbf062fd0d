"""The store under a full disk, a read-only or blocked path: a clear error, nothing kept."""

import errno

import pytest

from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore, StoreError

KEY = InspectionKey("BR-1", "2026-04-01")


def _write(store, text="result"):
    with store.write_stage(KEY, "defect_masks") as out:
        (out / "table.csv").write_text(text, encoding="utf-8")


def test_a_real_full_disk_error_is_explained_and_the_old_result_stays(tmp_path):
    store = LocalArtifactStore(tmp_path / "store")
    _write(store, "old")
    with pytest.raises(StoreError) as err, store.write_stage(KEY, "defect_masks") as out:
        (out / "table.csv").write_text("new", encoding="utf-8")
        with open("/dev/full", "wb") as full:  # the kernel's own ENOSPC
            full.write(b"x" * 65536)
            full.flush()
    msg = str(err.value)
    assert "the disk is full" in msg and "'defect_masks' of BR-1/2026-04-01" in msg
    assert "run the stage again" in msg
    assert isinstance(err.value.__cause__, OSError) and err.value.__cause__.errno == errno.ENOSPC
    folder = store.stage_dir(KEY, "defect_masks")
    assert (folder / "table.csv").read_text(encoding="utf-8") == "old"
    assert [p.name for p in folder.parent.iterdir()] == ["defect_masks"]  # no partials


def test_a_file_in_the_way_of_the_store_is_explained(tmp_path):
    blocker = tmp_path / "store"
    blocker.write_text("not a folder", encoding="utf-8")
    store = LocalArtifactStore(blocker)
    with pytest.raises(StoreError, match="a file is in the way"):
        _write(store)
    assert not store.has_stage(KEY, "defect_masks")


def test_too_little_free_space_stops_before_the_stage_starts(tmp_path, monkeypatch):
    monkeypatch.setenv("BRIDGE_PIPELINE_STORE_MIN_FREE_MB", str(10**12))
    store = LocalArtifactStore(tmp_path / "store")
    ran = []
    with (
        pytest.raises(StoreError, match=r"MB free, below the \d+ MB"),
        store.write_stage(KEY, "defect_masks"),
    ):
        ran.append(True)
    assert ran == [] and not store.has_stage(KEY, "defect_masks")


def test_other_errors_are_not_disguised(tmp_path):
    store = LocalArtifactStore(tmp_path / "store")
    with pytest.raises(ValueError, match="stage bug"), store.write_stage(KEY, "defect_masks"):
        raise ValueError("stage bug")
    assert not store.has_stage(KEY, "defect_masks")
