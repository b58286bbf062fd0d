"""One photo, one identity: growth on uploads with sub-folders and two photos of the same
file name (``a/C1.png``, ``b/C1.png``). Photos are paired and read by their path in the
upload; their defect masks, defect rows and growth outputs go by ``PhotoId.name``
(``a__C1``)."""

from __future__ import annotations

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from bridge_pipeline.core.layout import DefectsLayout, GrowthLayout, PhotoId
from bridge_pipeline.defects.measure import measure_defects
from bridge_pipeline.defects.stage import write_defect_table
from bridge_pipeline.growth import run_growth
from bridge_pipeline.growth.stage import _defect_rows
from bridge_pipeline_tests.growth import scene

SHORT_M, LONG_M = 0.25, 0.40
CUR = scene.look_down((0.0, 0.0, 1.0))
PREV = scene.look_down((0.05, -0.04, 1.1), yaw_deg=8.0, tilt_deg=6.0)
FAR = scene.look_down((5.0, 5.0, 1.0))  # sees nothing of the current footprint


def _inspection(tmp_path, label, photos, origin):
    """``photos``: {path in the upload: (texture, defect mask on the texture, pose)}."""
    base = tmp_path / label
    defects = DefectsLayout(base / "defects")
    defects.masks_dir.mkdir(parents=True)
    rows = []
    for path, (tex, mask, pose) in photos.items():
        photo = PhotoId(path)
        (base / "images" / path).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(base / "images" / path), scene.photo(tex, *pose))
        m = scene.photo(mask.astype(np.uint8) * 255, *pose)
        cv2.imwrite(str(defects.mask(photo)), m)
        rows.extend(measure_defects(m, image=photo.name))
    write_defect_table(defects.table, rows)
    scene.write_sparse(base / "sparse", {p: v[2] for p, v in photos.items()}, origin)
    return base


@pytest.fixture()
def two_inspections(tmp_path):
    tex = scene.texture(0)
    t_prev, m_prev = scene.draw_crack(tex, scene.crack_polyline(SHORT_M))
    t_cur, m_cur = scene.draw_crack(tex, scene.crack_polyline(LONG_M))
    none = np.zeros_like(m_cur)
    prev = _inspection(
        tmp_path,
        "prev",
        # two previous photos named P1.png; only a/P1.png sees the current photos' surface
        {"a/P1.png": (t_prev, m_prev, PREV), "b/P1.png": (t_prev, ~m_prev, FAR)},
        scene.BASE_ORIGIN + np.array([10.0, -5.0, 2.0]),
    )
    cur = _inspection(
        tmp_path,
        "cur",
        # two current photos named C1.png of the same surface: a/ with the grown crack in
        # its mask, b/ with an empty mask (growth is gated by the current mask)
        {"a/C1.png": (t_cur, m_cur, CUR), "b/C1.png": (t_cur, none, CUR)},
        scene.BASE_ORIGIN,
    )
    # a photo of a sub-folder the model did not register
    cv2.imwrite(str(cur / "images" / "b" / "extra.png"), scene.photo(t_cur, *CUR))
    return prev, cur


def test_growth_finds_each_photos_own_mask_and_names_its_outputs_by_it(two_inspections, tmp_path):
    prev, cur = two_inspections
    out = GrowthLayout(tmp_path / "growth")
    res = run_growth(
        cur / "images", cur / "sparse", cur / "defects",
        prev / "images", prev / "sparse", prev / "defects", out,
    )  # fmt: skip
    rows = {r["current_image"]: r for r in pq.read_table(out.pairs).to_pylist()}
    assert set(rows) == {"a/C1.png", "b/C1.png", "b/extra.png"}
    assert (res.n_images, res.n_aligned, res.n_no_pair) == (3, 2, 1)
    assert rows["b/extra.png"]["reason"] == "not registered in the sparse model"
    # paired by pose with the previous photo that sees the surface, not by file name
    assert rows["a/C1.png"]["previous_image"] == rows["b/C1.png"]["previous_image"] == "a/P1.png"
    # each current photo's own mask: growth on a/, none on b/ (its mask is empty)
    assert rows["a/C1.png"]["grown_length_px"] > 20
    assert rows["b/C1.png"]["grown_area_px"] == 0
    grown_a = cv2.imread(str(out.mask(PhotoId("a/C1.png"))), cv2.IMREAD_GRAYSCALE)
    grown_b = cv2.imread(str(out.mask(PhotoId("b/C1.png"))), cv2.IMREAD_GRAYSCALE)
    assert grown_a.any() and not grown_b.any()
    for photo in ("a/C1.png", "b/C1.png"):
        for path in (out.compared(PhotoId(photo)), out.planes(PhotoId(photo))):
            assert path.is_file()
        assert out.overlay(PhotoId(photo)).is_file()
    masks = {p.name for p in (out.dir / "masks").iterdir()}
    assert masks == {"a__C1.png", "b__C1.png"}  # never the bare stem "C1.png"


def test_a_missing_mask_is_named_by_the_photos_own_name(two_inspections, tmp_path):
    prev, cur = two_inspections
    DefectsLayout(cur / "defects").mask(PhotoId("b/C1.png")).unlink()
    with pytest.raises(FileNotFoundError, match=r"masks/b__C1\.png"):
        run_growth(
            cur / "images", cur / "sparse", cur / "defects",
            prev / "images", prev / "sparse", prev / "defects", tmp_path / "growth",
        )  # fmt: skip


def test_defect_rows_are_kept_apart_per_photo(tmp_path):
    defects = DefectsLayout(tmp_path)
    a = np.zeros((40, 60), np.uint8)
    a[10:13, 5:50] = 255
    b = np.zeros((40, 60), np.uint8)
    b[20:35, 20:35] = 255
    rows = measure_defects(a, image="a__C1") + measure_defects(b, image="b__C1")
    # a table that names its photos by their path is read the same way
    rows += [dict(r, image="a/C2.png") for r in measure_defects(a, image="x")]
    write_defect_table(defects.table, rows)
    got = _defect_rows(defects)
    assert set(got) == {"a__C1", "b__C1", "a__C2"}
    assert [r["image"] for r in got["a__C1"]] == ["a__C1"]
    assert len(got["b__C1"]) == 1 and got["b__C1"][0]["type"] != got["a__C1"][0]["type"]
