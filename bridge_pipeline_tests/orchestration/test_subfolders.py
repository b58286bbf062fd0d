"""An upload with sub-folders, and two photos with the same file name in different
folders, through every stage (slow: a few minutes).

A photo is known by its path in the upload (``a/DJI_0001.JPG``) and its files by one
file-safe name derived from it (``a__DJI_0001``): ``bridge_pipeline.core.layout.PhotoId``.
Here the generated flight's photos are split over two folders so that ``a/`` and ``b/``
hold photos of the same names; every stage must still find each photo's own mask,
camera and pair.
"""

from __future__ import annotations

import shutil

import pandas as pd
import pycolmap
import pytest

from bridge_pipeline.core.landing import READY_FILE, write_ready
from bridge_pipeline.core.layout import InspectionLayout, PhotoId
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline.orchestration.commands import process_upload
from bridge_pipeline_tests.factories import small_flight


def _split_into_folders(upload) -> dict[str, str]:
    """Move the photos into ``a/`` (first half) and ``b/`` (second half, renamed to the
    first half's names); return new path -> old name."""
    photos = sorted(p for p in upload.iterdir() if p.suffix.upper() == ".JPG")
    half = len(photos) // 2
    moved = {}
    for i, p in enumerate(photos):
        folder, twin = ("a", p.name) if i < half else ("b", photos[i - half].name)
        (upload / folder).mkdir(exist_ok=True)
        shutil.move(p, upload / folder / twin)
        moved[f"{folder}/{twin}"] = p.name
    (upload / READY_FILE).unlink()
    write_ready(upload)
    return moved


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    ups = small_flight(tmp_path_factory.mktemp("landing"), "T-SUB-1")
    return ups, [_split_into_folders(u) for u in ups]


@pytest.mark.slow
def test_sub_folders_and_same_names_pass_every_stage(flight, instance, tmp_path):
    ups, moved = flight
    for up in ups:
        summary = process_upload(up, store_root=tmp_path, instance=instance)
        assert summary["success"], summary
    store = LocalArtifactStore(tmp_path)
    later = InspectionLayout(store, InspectionKey("T-SUB-1", "2025-05-06"))
    cat = pd.read_parquet(later.images.catalogue)
    assert set(cat["file"]) == set(moved[1])  # every photo, under its folder
    same = {p.split("/", 1)[1] for p in moved[1] if p.startswith("a/")} & {
        p.split("/", 1)[1] for p in moved[1] if p.startswith("b/")
    }
    assert same  # the upload does hold photos of the same name in both folders

    # defect masks: one per photo, named by its path, none overwritten
    masks = {p.stem for p in later.defects.masks_dir.glob("*.png")}
    assert masks == {PhotoId(f).name for f in cat["file"]}

    # the camera model names photos by their path in the upload
    model = pycolmap.Reconstruction(later.sparse.model_dir)
    registered = {im.name for im in model.images.values()}
    assert registered <= set(cat["file"]) and len(registered) >= 0.8 * len(cat)

    # mapping lifted defects (confirmed or candidates) from photos of both folders, each
    # through a registered camera of its own name
    lifted = pd.concat(
        [pd.read_parquet(later.mapping.table), pd.read_parquet(later.mapping.candidates)]
    )
    assert not lifted.empty
    names = {n for imgs in lifted["images"] for n in imgs}
    assert names <= {PhotoId(f).name for f in registered}
    assert {n.split("__", 1)[0] for n in names} == {"a", "b"}

    # growth paired photos across the dates by pose, and found each one's own mask
    pairs = pd.read_parquet(later.growth.pairs)
    aligned = pairs[pairs["status"] == "aligned"]
    assert not aligned.empty, pairs[["current_image", "status", "reason"]]
    for r in aligned.itertuples():
        assert later.growth.mask(PhotoId(r.current_image)).is_file()
    first = InspectionLayout(store, InspectionKey("T-SUB-1", "2024-05-02"))
    previous = set(pd.read_parquet(first.images.catalogue)["file"])
    assert set(aligned["previous_image"]) <= previous
    assert {str(i).split("/", 1)[0] for i in aligned["current_image"]} == {"a", "b"}

    # and the record is complete: every stage finished for both inspections
    for up in ups:
        lay = InspectionLayout(store, InspectionKey("T-SUB-1", up.name))
        assert lay.has(type(lay.report)) and lay.report.index.is_file()
