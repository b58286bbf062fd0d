"""The store under a full disk, a read-only or blocked path: a clear error, nothing kept."""

import errno
import os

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


def test_a_second_writer_of_the_same_stage_is_refused_and_the_first_completes(tmp_path):
    # Before the lock, the second writer's cleanup deleted the first one's folder in
    # progress, and the first failed at its rename.
    from bridge_pipeline.core.store import StoreBusyError

    store = LocalArtifactStore(tmp_path / "store")
    with store.write_stage(KEY, "defect_masks") as first:
        (first / "table.csv").write_text("first", encoding="utf-8")
        with pytest.raises(StoreBusyError) as err, store.write_stage(KEY, "defect_masks"):
            pass
        assert first.is_dir()  # untouched
        (first / "more.csv").write_text("still writing", encoding="utf-8")
    msg = str(err.value)
    assert "stage 'defect_masks' of BR-1/2026-04-01 is busy" in msg
    assert f"pid {os.getpid()}" in msg and "Nothing was changed" in msg
    folder = store.stage_dir(KEY, "defect_masks")
    assert (folder / "table.csv").read_text(encoding="utf-8") == "first"
    assert store.has_stage(KEY, "defect_masks")
    # Other stages and other inspections are not held up.
    with store.write_stage(KEY, "defect_masks") as out:
        (out / "table.csv").write_text("again", encoding="utf-8")
        with store.write_stage(KEY, "growth_diffs"):
            pass
        with store.write_stage(InspectionKey("BR-1", "2026-05-01"), "defect_masks"):
            pass


def test_a_killed_writer_leaves_no_lock_behind(tmp_path):
    import subprocess
    import sys

    store = LocalArtifactStore(tmp_path / "store")
    code = (
        "import os, signal\n"
        "from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore\n"
        f"s = LocalArtifactStore({str(store.root)!r})\n"
        "with s.write_stage(InspectionKey('BR-1', '2026-04-01'), 'defect_masks') as out:\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], check=False)
    assert proc.returncode == -9
    _write(store, "after the kill")
    assert store.has_stage(KEY, "defect_masks")
    # The lock files live outside the inspection folder a bridge owner archives.
    assert sorted(p.name for p in store.inspection_dir(KEY).iterdir()) == ["defect_masks"]
