"""Growth stage tests on an exact planar scene (see ``scene.py``): fast, no rendering."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from bridge_pipeline.growth import (
    GROWTH_PRESETS,
    PAIR_SCHEMA,
    GrowthConfig,
    GrowthError,
    compare_pair,
    no_baseline_result,
    pair_images,
    run_growth,
    skeleton_length_px,
)
from bridge_pipeline_tests.growth import scene

SHORT_M, LONG_M = 0.25, 0.40  # the crack grows by 0.15 m = 75 texture px


@pytest.fixture(scope="module")
def tex():
    return scene.texture(0)


def _photos(tex, prev_pose, cur_pose, *, grow=True):
    t_prev, m_prev = scene.draw_crack(tex, scene.crack_polyline(SHORT_M))
    t_cur, m_cur = scene.draw_crack(tex, scene.crack_polyline(LONG_M if grow else SHORT_M))
    return (
        scene.photo(t_prev, *prev_pose),
        scene.photo(t_cur, *cur_pose),
        scene.photo(m_prev.astype(np.uint8) * 255, *prev_pose),
        scene.photo(m_cur.astype(np.uint8) * 255, *cur_pose),
    )


CUR = scene.look_down((0.0, 0.0, 1.0))
PREV = scene.look_down((0.05, -0.04, 1.1), yaw_deg=8.0, tilt_deg=6.0)


def _grown_length_px(pose) -> float:
    """Length of the added crack part in the photo (px)."""
    line = scene.crack_polyline(LONG_M)
    added = line[line[:, 0] > -0.3 + SHORT_M]
    h = scene.image_from_tex(*pose)
    uv = cv2.perspectiveTransform(scene.tex_from_world(added)[None].astype(np.float64), h)[0]
    return float(np.linalg.norm(np.diff(uv, axis=0), axis=1).sum())


@pytest.mark.parametrize("model", ["homography", "affine"])
def test_growth_found_and_aligned(tex, model):
    prev, cur, m_prev, m_cur = _photos(tex, PREV, CUR)
    cmp = compare_pair(prev, cur, GrowthConfig(alignment_model=model),
                       previous_defect=m_prev, current_defect=m_cur)  # fmt: skip
    assert cmp.alignment.ok, cmp.alignment.reason
    assert cmp.alignment.residual_px_median < 1.0
    truth = _grown_length_px(CUR)
    assert cmp.growth is not None
    # the tolerance band eats up to tolerance_px at the old tip
    assert truth - 8 <= cmp.growth.grown_length_px <= truth + 4
    # growth lies on the added part only (x beyond the old tip)
    _, xs = np.nonzero(cmp.growth.mask)
    tip = cv2.perspectiveTransform(
        scene.tex_from_world(np.array([[-0.3 + SHORT_M, -0.1]]))[None], scene.image_from_tex(*CUR)
    )[0, 0]
    assert xs.min() >= tip[0] - 2


def test_homography_beats_affine_on_a_tilted_plane(tex):
    prev, cur, _, _ = _photos(tex, PREV, CUR)
    h = compare_pair(prev, cur, GrowthConfig(response="blackhat", min_inliers=10))
    a = compare_pair(prev, cur, GrowthConfig(alignment_model="affine", response="blackhat",
                                             max_residual_px=5.0))  # fmt: skip
    assert h.alignment.residual_px_median < a.alignment.residual_px_median


def test_identical_pair_has_no_growth(tex):
    prev, cur, m_prev, m_cur = _photos(tex, CUR, CUR, grow=False)
    cmp = compare_pair(prev, cur, GrowthConfig(), previous_defect=m_prev, current_defect=m_cur)
    assert cmp.alignment.ok
    assert cmp.alignment.residual_px_median < 0.1
    assert cmp.growth.grown_area_px == 0 and cmp.growth.grown_length_px == 0.0


def test_unrelated_photos_are_not_aligned(tex):
    other = scene.texture(1)
    a = scene.photo(tex, *CUR)
    b = scene.photo(other, *CUR)
    cmp = compare_pair(b, a, GrowthConfig(response="blackhat"))
    assert not cmp.alignment.ok
    assert cmp.growth is None
    assert "too few" in cmp.alignment.reason


def test_skeleton_length_of_a_line():
    m = np.zeros((20, 60), bool)
    m[9:12, 5:45] = True
    assert skeleton_length_px(m) == pytest.approx(39, abs=3)
    assert skeleton_length_px(np.zeros((5, 5), bool)) == 0.0


def test_config_hash_and_presets():
    a, b = GrowthConfig(), GrowthConfig(alignment_model="affine")
    assert a.hash == GrowthConfig().hash and a.hash != b.hash and len(a.hash) == 16
    assert json.dumps(a.to_dict())
    assert set(GROWTH_PRESETS) >= {"default", "report"}
    with pytest.raises(ValueError, match="alignment_model"):
        GrowthConfig(alignment_model="perspective")  # type: ignore[arg-type]


def _inspection(tmp_path, label, tex_img, mask_img, poses, origin):
    base = tmp_path / label
    (base / "images").mkdir(parents=True)
    (base / "defects" / "masks").mkdir(parents=True)
    for name, pose in poses.items():
        cv2.imwrite(str(base / "images" / name), scene.photo(tex_img, *pose))
        cv2.imwrite(str(base / "defects" / "masks" / name.replace(".png", ".png")),
                    scene.photo(mask_img.astype(np.uint8) * 255, *pose))  # fmt: skip
    scene.write_sparse(base / "sparse", poses, origin)
    return base


@pytest.fixture()
def two_inspections(tmp_path, tex):
    t_prev, m_prev = scene.draw_crack(tex, scene.crack_polyline(SHORT_M))
    t_cur, m_cur = scene.draw_crack(tex, scene.crack_polyline(LONG_M))
    prev_poses = {
        "P1.png": PREV,
        "P2.png": scene.look_down((5.0, 5.0, 1.0)),  # sees nothing of the current footprint
        "P3.png": scene.look_down((0.0, 0.0, 1.0), tilt_deg=50.0),  # too oblique
    }
    cur_poses = {"C1.png": CUR, "C2.png": scene.look_down((0.75, 0.75, 1.0))}
    # the two models have different local origins in the same CRS
    prev = _inspection(tmp_path, "prev", t_prev, m_prev, prev_poses,
                       scene.BASE_ORIGIN + np.array([10.0, -5.0, 2.0]))  # fmt: skip
    cur = _inspection(tmp_path, "cur", t_cur, m_cur, cur_poses, scene.BASE_ORIGIN)
    return prev, cur


def test_pairing_uses_poses_across_origins(two_inspections):
    prev, cur = two_inspections
    pairs = {p.current_image: p for p in pair_images(cur / "sparse", prev / "sparse")}
    assert pairs["C1.png"].previous_image == "P1.png"
    assert pairs["C1.png"].overlap > 0.5 and pairs["C1.png"].view_angle_deg < 15
    assert pairs["C2.png"].previous_image is None
    assert "no previous photo" in pairs["C2.png"].reason


def test_run_growth_writes_the_stage(two_inspections, tmp_path):
    prev, cur = two_inspections
    out = tmp_path / "growth"
    res = run_growth(
        cur / "images", cur / "sparse", cur / "defects", prev / "images", prev / "sparse",
        prev / "defects", out, previous_key="B-1/2025-01-01",
    )  # fmt: skip
    assert res.status == "compared" and res.previous_key == "B-1/2025-01-01"
    assert (res.n_images, res.n_aligned, res.n_no_pair) == (2, 1, 1)
    assert res.residual_px_median < 1.0
    table = pq.read_table(out / "pairs.parquet")
    assert table.schema.equals(PAIR_SCHEMA)
    rows = {r["current_image"]: r for r in table.to_pylist()}
    assert rows["C1.png"]["status"] == "aligned" and rows["C1.png"]["grown_length_px"] > 20
    assert rows["C2.png"]["status"] == "no_pair" and rows["C2.png"]["previous_image"] is None
    assert (out / "masks" / "C1.png").is_file() and (out / "overlays" / "C1.jpg").is_file()
    assert not (out / "masks" / "C2.png").exists()
    assert json.loads((out / "growth.json").read_text())["config_hash"] == GrowthConfig().hash


def test_failed_run_leaves_nothing(two_inspections, tmp_path):
    prev, cur = two_inspections
    (prev / "defects" / "masks" / "P1.png").unlink()
    out = tmp_path / "growth"
    with pytest.raises(FileNotFoundError, match="rerun defect_masks"):
        run_growth(cur / "images", cur / "sparse", cur / "defects", prev / "images",
                   prev / "sparse", prev / "defects", out)  # fmt: skip
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".partial-")]


def test_not_georeferenced_is_an_error(two_inspections):
    prev, cur = two_inspections
    geo = json.loads((prev / "sparse" / "georeference.json").read_text())
    geo.update(georeferenced=False, origin_crs_m=None, message="no GPS")
    (prev / "sparse" / "georeference.json").write_text(json.dumps(geo))
    with pytest.raises(GrowthError, match="not georeferenced"):
        pair_images(cur / "sparse", prev / "sparse")


def test_no_baseline_result(tmp_path):
    out = tmp_path / "growth"
    res = no_baseline_result(out, "first inspection of B-1")
    assert res.status == "no_baseline" and res.reason == "first inspection of B-1"
    table = pq.read_table(out / "pairs.parquet")
    assert table.num_rows == 0 and table.schema.equals(PAIR_SCHEMA)
    assert json.loads((out / "growth.json").read_text())["status"] == "no_baseline"
    assert (out / "masks").is_dir()


def test_growth_never_imports_dagster():
    code = (
        "import sys; sys.modules['dagster'] = None\n"
        "import bridge_pipeline.growth, bridge_pipeline.growth.stage\n"
        "assert not any(k.startswith('dagster') and sys.modules[k] is not None "
        "for k in sys.modules)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_second_face_is_compared_under_its_own_transform(tex):
    """Two faces in one photo, moved differently between the dates (a homography fits one
    plane): the crack grows on the smaller face, which one transform cannot align."""
    other = scene.texture(2)
    cur_b = scene.look_down((-0.35, 0.0, 1.0))
    prev_b = scene.look_down((-0.32, 0.05, 0.95), yaw_deg=-6.0, tilt_deg=-5.0)
    t_prev, m_prev = scene.draw_crack(other, scene.crack_polyline(SHORT_M))
    t_cur, m_cur = scene.draw_crack(other, scene.crack_polyline(LONG_M))
    seam = int(0.6 * scene.W)

    def compose(left, right):
        out = left.copy()
        out[:, seam:] = right[:, seam:]
        return out

    prev = compose(scene.photo(tex, *PREV), scene.photo(t_prev, *prev_b))
    cur = compose(scene.photo(tex, *CUR), scene.photo(t_cur, *cur_b))
    blank = np.zeros((scene.H, scene.W), np.uint8)
    mp = compose(blank, scene.photo(m_prev.astype(np.uint8) * 255, *prev_b))
    mc = compose(blank, scene.photo(m_cur.astype(np.uint8) * 255, *cur_b))
    truth = _grown_length_px(cur_b)
    single = compare_pair(prev, cur, GrowthConfig(max_planes=1, min_inliers=20),
                          previous_defect=mp, current_defect=mc)  # fmt: skip
    multi = compare_pair(prev, cur, GrowthConfig(min_inliers=20),
                         previous_defect=mp, current_defect=mc)  # fmt: skip
    assert single.alignment.ok and multi.alignment.ok
    # the larger face is fitted first; the second face gets its own transform
    assert len(single.planes) == 1 and len(multi.planes) >= 2
    right = np.s_[:, seam + 8 :]
    assert single.valid[right].mean() < 0.2
    assert multi.valid[right].mean() > 0.6
    assert (multi.plane_labels[right] == 1).mean() > 0.6
    assert multi.growth.grown_length_px == pytest.approx(truth, abs=10)
    assert single.growth.grown_length_px < 0.3 * truth


def test_growth_on_an_area_defect_is_area_not_crack_length():
    from bridge_pipeline.growth import growth_mask
    from bridge_pipeline.growth.stage import area_defect_mask

    cur = np.zeros((80, 120), np.float32)
    cur[20, 10:60] = 1.0  # a new crack, 1 px wide
    cur[40:70, 80:110] = 1.0  # a new spall
    valid = np.ones(cur.shape, bool)
    spall_row = {"type": "spall", "contour_xy_px": [[80, 40], [109, 40], [109, 69], [80, 69]]}
    crack_row = {"type": "crack", "contour_xy_px": [[10, 20], [59, 20]]}
    area = area_defect_mask([spall_row, crack_row], cur > 0, cur.shape)
    assert area.sum() == 30 * 30 and not area[20].any()
    g = growth_mask(cur, np.zeros_like(cur), valid, GrowthConfig(), current_defect=cur > 0,
                    current_area_defect=area)  # fmt: skip
    assert g.grown_area_px == 50 + 900 and g.grown_area_defect_px == 900
    assert g.grown_length_px == pytest.approx(49, abs=1)  # the crack only
    # a 1-px-wide new crack survives: binary masks are not blurred before the threshold
    assert g.crack_mask[20, 10:60].all()


def test_previous_probability_gate_keeps_a_crack_missed_then_out_of_growth(tex, monkeypatch):
    from bridge_pipeline.growth import stage

    # the previous photo shows the long crack, but its mask only had the short part
    _, cur, m_prev, m_cur = _photos(tex, PREV, CUR)
    _, prev_img_long, _, _ = _photos(tex, CUR, PREV)  # the long crack seen from PREV
    seen = {}

    def fake_probability(gray):
        seen["calls"] = seen.get("calls", 0) + 1
        return (gray < np.percentile(gray, 2)).astype(np.float32) * 0.5  # darkest pixels

    monkeypatch.setattr(stage, "probability_response", fake_probability)
    off = compare_pair(prev_img_long, cur, GrowthConfig(previous_probability_gate=0.0),
                       previous_defect=m_prev, current_defect=m_cur)  # fmt: skip
    assert "calls" not in seen  # gate 0: no probability map
    on = compare_pair(prev_img_long, cur, GrowthConfig(previous_probability_gate=0.3),
                      previous_defect=m_prev, current_defect=m_cur)  # fmt: skip
    assert seen["calls"] == 1
    assert off.growth.grown_length_px > 40
    assert on.growth.grown_length_px < 0.5 * off.growth.grown_length_px
