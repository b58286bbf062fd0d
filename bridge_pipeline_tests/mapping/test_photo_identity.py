"""One photo, one identity: an upload with sub-folders and two photos of the same file
name (``a/DJI_0001.JPG``, ``b/DJI_0001.JPG``). The camera model names them by their path,
their masks and defect rows by ``PhotoId.name`` (``a__DJI_0001``); mapping must give each
mask its own camera."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pandas as pd
import pycolmap
import pytest

from bridge_pipeline.core.layout import (
    CloudLayout,
    DefectsLayout,
    ImagesLayout,
    MappingLayout,
    PhotoId,
    SparseLayout,
)
from bridge_pipeline.defects.measure import measure_defects
from bridge_pipeline.defects.stage import write_defect_table
from bridge_pipeline.mapping import MappingConfig, run_mapping, views_from_reconstruction
from bridge_pipeline.mapping.confirm import mask_reader
from bridge_pipeline.reconstruction.georef import Georeference

W, H, F = 1200, 900, 1000.0
PHOTOS = ("a/DJI_0001.JPG", "b/DJI_0001.JPG")
# the two photos of one name look at the same crack from different places
CENTRES = {"a/DJI_0001.JPG": (-0.6, 0.0, 1.35), "b/DJI_0001.JPG": (0.5, 0.4, 1.30)}
LOOK_AT = (0.0, 3.0, 1.35)
CRACK = ((-0.3, 3.0, 1.2), (0.3, 3.0, 1.5))  # on the wall y = 3 m


def _pose(centre, look_at, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """``cam_from_world`` (R, t) of a camera at ``centre`` looking at ``look_at``."""
    c, z = np.asarray(centre, float), np.asarray(look_at, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    r = np.stack([x, np.cross(z, x), z])
    return r, -r @ c


def _model(tmp_path) -> pycolmap.Reconstruction:
    """A COLMAP model of the two photos (names with their folders)."""
    text = tmp_path / "text"
    text.mkdir()
    (text / "cameras.txt").write_text(f"1 SIMPLE_PINHOLE {W} {H} {F} {W / 2} {H / 2}\n")
    lines = []
    for i, name in enumerate(PHOTOS, start=1):
        r, t = _pose(CENTRES[name], LOOK_AT)
        q = pycolmap.Rotation3d(r).quat  # xyzw
        lines.append(f"{i} {q[3]} {q[0]} {q[1]} {q[2]} {t[0]} {t[1]} {t[2]} 1 {name}\n\n")
    (text / "images.txt").write_text("".join(lines))
    (text / "points3D.txt").write_text("")
    return pycolmap.Reconstruction(text)


def _crack_mask(view, width_m: float = 0.004) -> np.ndarray:
    """The crack rendered into a view's mask (255 on the crack)."""
    t = np.linspace(0, 1, 2000)[:, None]
    line = np.asarray(CRACK[0]) * (1 - t) + np.asarray(CRACK[1]) * t
    across = np.linspace(-width_m / 2, width_m / 2, 41)
    pts = (line[:, None, :] + across[None, :, None] * np.array([0, 0, 1.0])).reshape(-1, 3)
    uv = np.asarray(view.camera.img_from_cam(view.to_camera(pts)), float)
    ij = np.floor(uv).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < W) & (ij[:, 1] >= 0) & (ij[:, 1] < H)
    mask = np.zeros((H, W), np.uint8)
    mask[ij[ok, 1], ij[ok, 0]] = 255
    return mask


def _write_ply(path, xyz: np.ndarray) -> None:
    head = (
        f"ply\nformat ascii 1.0\nelement vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    body = "\n".join(f"{p[0]:.5f} {p[1]:.5f} {p[2]:.5f}" for p in xyz)
    path.write_text(head + body + "\n")


@pytest.fixture()
def inspection(tmp_path):
    """Stage folders of one inspection: images (in sub-folders), sparse model, cloud (a
    wall), defect masks and table (named by ``PhotoId.name``)."""
    rec = _model(tmp_path)
    sparse = SparseLayout(tmp_path / "sparse")
    sparse.model_dir.mkdir(parents=True)
    rec.write(sparse.model_dir)
    geo = Georeference(georeferenced=False, message="local test frame", method="none")
    sparse.georeference.write_text(json.dumps(geo.to_dict()))
    cloud = CloudLayout(tmp_path / "cloud")
    cloud.dir.mkdir()
    gx, gz = np.meshgrid(np.arange(-1.5, 1.5, 0.01), np.arange(0.3, 2.4, 0.01))
    rng = np.random.default_rng(0)
    wall = np.c_[gx.ravel(), 3.0 + rng.normal(0, 0.001, gx.size), gz.ravel()]
    _write_ply(cloud.local_ply, wall)
    views = views_from_reconstruction(rec)
    defects = DefectsLayout(tmp_path / "defects")
    defects.masks_dir.mkdir(parents=True)
    images = ImagesLayout(tmp_path / "images")
    rows = []
    for path in PHOTOS:
        photo = PhotoId(path)
        mask = _crack_mask(views[photo.name])
        cv2.imwrite(str(defects.mask(photo)), mask)
        for r in measure_defects(mask, image=photo.name):
            r["type"] = "crack"
            rows.append(r)
        images.image(photo).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(images.image(photo)), np.where(mask > 0, 40, 170).astype(np.uint8))
    write_defect_table(defects.table, rows)
    return sparse, cloud, defects, images


def test_views_are_keyed_by_the_photos_file_safe_name(tmp_path):
    views = views_from_reconstruction(_model(tmp_path))
    assert set(views) == {"a__DJI_0001", "b__DJI_0001"}
    for path in PHOTOS:
        v = views[PhotoId(path).name]
        assert v.name == PhotoId(path).name and v.path == path and v.photo == PhotoId(path)
        assert np.allclose(v.centre_local, CENTRES[path])  # each name has its own camera


def test_each_mask_is_read_by_its_own_photos_name(inspection):
    _, _, defects, _ = inspection
    read = mask_reader(defects)
    a, b = read("a__DJI_0001"), read("b__DJI_0001")
    assert a is not None and b is not None and not np.array_equal(a, b)
    assert read("DJI_0001") is None  # the bare file stem names no photo of this upload


@pytest.mark.parametrize("width_method", ["mask", "photometric"])
def test_mapping_gives_each_mask_its_own_camera(inspection, tmp_path, width_method):
    sparse, cloud, defects, images = inspection
    out = MappingLayout(tmp_path / "mapped")
    res = run_mapping(
        sparse,
        cloud,
        defects,
        out,
        images_dir=images,
        config=MappingConfig(width_method=width_method),
        workers=1,
    )
    s = res.summary
    assert s["observations"]["not_registered"] == 0
    assert s["observations"]["mapped"] == 2 and s["images_mapped"] == 2
    assert s["width_method"] == width_method  # photometric: both photos found
    # one crack, confirmed by both photos, each lifted through its own camera: the two
    # views agree on where it is (a mask through the other photo's camera would not)
    assert len(res.defects) == 1
    d = res.defects.iloc[0]
    assert list(d["images"]) == ["a__DJI_0001", "b__DJI_0001"]
    assert d["views_detecting"] == 2
    mid = (np.asarray(CRACK[0]) + np.asarray(CRACK[1])) / 2
    centroid = d[["centroid_x_m", "centroid_y_m", "centroid_z_m"]].to_numpy(float)
    assert np.linalg.norm(centroid - mid) < 0.01
    assert abs(d["length_m"] - math.dist(*CRACK)) / math.dist(*CRACK) < 0.05
    obs = pd.read_parquet(out.observations)
    assert sorted(obs["image"]) == ["a__DJI_0001", "b__DJI_0001"]
    for _, o in obs.iterrows():
        c = o[["centroid_x_m", "centroid_y_m", "centroid_z_m"]].to_numpy(float)
        assert np.linalg.norm(c - mid) < 0.01, o["image"]
