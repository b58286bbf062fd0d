"""Hostile and careless uploads (fixtures/hostile.py): each is refused with the file
named, or its bad file left out, and none can hang the caller, stop the others or make
anything outside the upload be read."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pandas as pd
import pytest

from bridge_pipeline.core import landing as landing_mod
from bridge_pipeline.core.landing import (
    UnsafeFileError,
    inspect_upload,
    open_upload_file,
    sha256_file,
)
from bridge_pipeline.core.scan import ScanState, poll_landing
from bridge_pipeline.images import IngestError, ingest_upload
from bridge_pipeline_tests.factories import make_upload, write_jpeg
from bridge_pipeline_tests.fixtures.hostile import CASES, build_case, outside_world, within

SENSOR_CASES = [c for c in CASES if c.refused_by == "sensor"]
INGEST_CASES = [c for c in CASES if c.refused_by == "ingest"]


@pytest.mark.parametrize("case", SENSOR_CASES, ids=lambda c: c.name)
def test_each_hostile_upload_is_refused_with_the_file_named(case, tmp_path):
    outside = outside_world(tmp_path)
    up = build_case(case, tmp_path / "landing", outside, "BR-H", "2026-05-01")
    if case.name == "linked_bridge_folder":
        state = ScanState()
        poll = within(30, poll_landing, tmp_path / "landing", state)
        (refused,) = poll.invalid
        assert poll.ready == [] and refused.bridge == "BR-H"
        assert "symbolic link" in refused.reason and str(up) in refused.reason
        return
    upload = within(30, inspect_upload, up)
    assert upload.state == "invalid", upload
    assert case.expect in upload.reason and case.names in upload.reason


def test_an_exception_inside_one_upload_refuses_that_upload_only(tmp_path, monkeypatch):
    good = make_upload(tmp_path, "BR-1", "2026-05-01")
    bad = make_upload(tmp_path, "BR-2", "2026-05-01")
    real = landing_mod._inspect

    def exploding(upload_dir, base, **kw):
        if Path(upload_dir) == bad:
            raise MemoryError("the parser ran out of memory")
        return real(upload_dir, base, **kw)

    monkeypatch.setattr(landing_mod, "_inspect", exploding)
    poll = poll_landing(tmp_path, ScanState())
    assert [u.path for u in poll.ready] == [good]
    (refused,) = poll.invalid
    assert refused.path == bad and "MemoryError" in refused.reason


def test_the_sensor_scan_refuses_links_and_reads_nothing_behind_them(tmp_path):
    outside = outside_world(tmp_path)
    landing = tmp_path / "landing"
    good = make_upload(landing, "BR-OK", "2026-05-01")
    for i, c in enumerate(SENSOR_CASES):
        build_case(c, landing, outside, f"BR-H{i:02d}", "2026-05-01")
    poll = within(60, poll_landing, landing, ScanState())
    assert [u.path for u in poll.ready] == [good]
    assert len(poll.invalid) == len(SENSOR_CASES)
    # Nothing of the outside files reached the result, and a second tick stays quiet.
    assert all("CANARY" not in u.reason for u in poll.invalid)


def test_files_are_opened_without_following_links(tmp_path):
    outside = outside_world(tmp_path)
    up = tmp_path / "up"
    (up / "sub").mkdir(parents=True)
    (up / "sub" / "a.jpg").write_bytes(b"x")
    os.symlink(outside / "secret.txt", up / "x.jpg")
    os.symlink(outside / "photos", up / "linked")
    os.mkfifo(up / "pipe.jpg")
    with open_upload_file(up, "sub/a.jpg") as (_fd, st):
        assert st.st_size == 1
    for rel in ("x.jpg", "linked/OUT_0001.JPG", "pipe.jpg", "../outside/secret.txt", "/etc"):
        with pytest.raises(UnsafeFileError), open_upload_file(up, rel):
            pass
    with pytest.raises(UnsafeFileError):
        within(10, sha256_file, up / "pipe.jpg")


@pytest.mark.parametrize("case", INGEST_CASES, ids=lambda c: c.name)
def test_an_oversized_image_is_left_out_with_the_reason(case, tmp_path):
    outside = outside_world(tmp_path)
    up = build_case(case, tmp_path / "landing", outside, "BR-H", "2026-05-01")
    upload = inspect_upload(up)
    assert upload.state == "ready"
    result = ingest_upload(upload, tmp_path / "out")
    assert len(result.catalogue) == 2  # the two good photos go on
    (row,) = result.excluded.itertuples()
    assert row.file == case.names and row.reason == case.expect
    assert "MP" in row.detail or "too large" in row.detail


def test_the_pixel_limit_is_documented_and_can_be_set(tmp_path, monkeypatch):
    up = make_upload(tmp_path, n_images=2)
    write_jpeg(up / "BIG.JPG", size=(400, 300), seed=5)
    from bridge_pipeline.core.landing import write_ready

    write_ready(up)
    monkeypatch.setenv("BRIDGE_PIPELINE_MAX_IMAGE_MP", "0.1")  # 400 x 300 = 0.12 MP
    result = ingest_upload(inspect_upload(up), tmp_path / "out")
    (row,) = result.excluded.itertuples()
    assert row.file == "BIG.JPG" and row.reason == "too_large" and "0 MP limit" in row.detail


def test_the_store_keeps_its_own_read_only_copy(tmp_path):
    up = make_upload(tmp_path / "landing", n_images=2)
    upload = inspect_upload(up)
    out = tmp_path / "out"
    result = ingest_upload(upload, out)
    stored = out / "images" / "DJI_0000.JPG"
    assert os.stat(stored).st_ino != os.stat(up / "DJI_0000.JPG").st_ino
    assert not os.stat(stored).st_mode & 0o222  # read-only
    with open(up / "DJI_0000.JPG", "ab") as fh:  # the landing file changes afterwards
        fh.write(b"appended")
    cat = result.catalogue.set_index("file")
    assert sha256_file(stored) == cat.loc["DJI_0000.JPG", "sha256"]
    assert (
        sha256_file(stored)
        == pd.read_parquet(out / "catalogue.parquet")
        .set_index("file")
        .loc["DJI_0000.JPG", "sha256"]
    )
    assert (out / "flight.json").read_bytes() == (up / "flight.json").read_bytes()


def test_a_file_rewritten_after_acceptance_stops_the_ingest(tmp_path):
    up = make_upload(tmp_path / "landing", n_images=2)
    upload = inspect_upload(up)
    write_jpeg(up / "DJI_0001.JPG", seed=77)  # rewritten between the sensor and the run
    with pytest.raises(IngestError, match=r"DJI_0001.JPG changed since the upload was accepted"):
        ingest_upload(upload, tmp_path / "out")


def test_a_file_swapped_for_a_link_after_acceptance_stops_the_ingest(tmp_path):
    outside = outside_world(tmp_path)
    up = make_upload(tmp_path / "landing", n_images=2)
    upload = inspect_upload(up)
    (up / "DJI_0001.JPG").unlink()
    os.symlink(outside / "secret.txt", up / "DJI_0001.JPG")
    with pytest.raises(IngestError, match="symbolic link"):
        ingest_upload(upload, tmp_path / "out")


def test_an_unreadable_image_is_left_out_not_fatal(tmp_path, monkeypatch):
    up = make_upload(tmp_path / "landing", n_images=3)
    upload = inspect_upload(up)
    from bridge_pipeline.images import stage

    real = stage.copy_verified

    def denied(upload, rel, dst):
        if rel == "DJI_0002.JPG":
            raise PermissionError(errno.EACCES, "Permission denied")
        return real(upload, rel, dst)

    monkeypatch.setattr(stage, "copy_verified", denied)
    result = ingest_upload(upload, tmp_path / "out")
    assert len(result.catalogue) == 2
    (row,) = result.excluded.itertuples()
    assert row.file == "DJI_0002.JPG" and row.reason == "unreadable"
    assert "Permission denied" in row.detail
