"""CPU depth maps on real photos: Strecha fountain-P11 with its ground-truth cameras."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bridge_pipeline.dense import PinholeView, depth_from_pair

pytestmark = pytest.mark.shared_data

SCALE = 0.25  # 3072 x 2048 -> 768 x 512


def _camera(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    rows = [[float(v) for v in line.split()] for line in path.read_text().splitlines() if line]
    k = np.array(rows[0:3])
    r_world_from_cam = np.array(rows[4:7])
    centre = np.array(rows[7])
    return k, r_world_from_cam.T, centre, int(rows[8][0]), int(rows[8][1])


def _view(base, name) -> tuple[np.ndarray, PinholeView]:
    k, r, c, w, h = _camera(base / "gt_dense_cameras" / f"{name}.camera")
    k = k.copy()
    k[:2] *= SCALE
    w, h = round(w * SCALE), round(h * SCALE)
    img = cv2.imread(str(base / "images" / name), cv2.IMREAD_GRAYSCALE)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    return img, PinholeView(k, r, -r @ c, w, h)


def test_two_pairs_agree_on_the_fountain(shared_data):
    base = shared_data / "sfm" / "strecha" / "fountain-P11"
    if not base.is_dir():
        pytest.skip(f"{base} not found")
    ref_img, ref = _view(base, "0005.jpg")
    depths = []
    for name in ("0004.jpg", "0006.jpg"):
        img, view = _view(base, name)
        depths.append(depth_from_pair(ref_img, img, ref, view, (4.0, 20.0)))
    both = (depths[0] > 0) & (depths[1] > 0)
    assert both.mean() > 0.4
    rel = np.abs(depths[0][both] - depths[1][both]) / depths[1][both]
    assert np.median(rel) < 0.01
    assert 6.0 < np.median(depths[0][both]) < 14.0  # the fountain is ~8-10 m away
