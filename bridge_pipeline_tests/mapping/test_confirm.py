"""Confirmation across views (mapping/confirm.py): which photos see a defect's spot at
adequate resolution, which detect it, and the rule that makes it a defect of the record."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest

from bridge_pipeline.mapping import MappingConfig
from bridge_pipeline.mapping.confirm import confirm_defects
from bridge_pipeline.mapping.merge import MappedDefect
from bridge_pipeline.mapping.observe import Cloud, Observation
from bridge_pipeline.mapping.project import CameraView

W, H, F = 800, 600, 800.0


def _view(name: str, centre, target) -> CameraView:
    z = np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    cam = pycolmap.Camera(model="SIMPLE_PINHOLE", width=W, height=H, params=[F, W / 2, H / 2])
    return CameraView(name, cam, r, -r @ np.asarray(centre, float))


def _wall(z: float, half: float = 3.0, step: float = 0.01) -> np.ndarray:
    g = np.arange(-half, half, step)
    xx, yy = np.meshgrid(g, g)
    return np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)], axis=1)


def _crack(image: str, width_mm: float = 2.0) -> MappedDefect:
    """A 20 cm crack on the wall z = 0 around the origin, seen by ``image``."""
    pts = np.stack([np.linspace(-0.1, 0.1, 50), np.zeros(50), np.zeros(50)], axis=1)
    n = np.array([0.0, 0.0, -1.0])  # the wall faces the cameras at z < 0
    obs = Observation(image, 1, "crack", 0.9, -1, 0.0, pts.mean(0), n, pts, pts, 0.2,
                      width_mm, width_mm / 2, 0.0, 1.0, False, 0.5)  # fmt: skip
    u, v = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    return MappedDefect("crack", -1, pts.mean(0), n, u, v, 0.2, 0.002, 0.2, width_mm,
                        width_mm / 2, 0.0, pts, pts.mean(0), [obs])  # fmt: skip


def _mask_with_crack(view: CameraView, defect: MappedDefect) -> np.ndarray:
    mask = np.zeros((H, W), np.uint8)
    xc = view.to_camera(defect.observations[0].samples)
    uv = np.asarray(view.camera.img_from_cam(xc), float)
    for u, v in uv.astype(int):
        mask[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2] = 255
    return mask


@pytest.fixture()
def scene():
    wall = _wall(0.0)
    cloud = Cloud(wall, np.full(len(wall), -1)).chunked(2.0)
    views = {
        "A": _view("A", [-0.3, 0.0, -2.0], [0, 0, 0]),
        "B": _view("B", [0.3, 0.0, -2.0], [0, 0, 0]),
        "C": _view("C", [0.0, 0.3, -2.0], [0, 0, 0]),
    }
    return cloud, views


def test_two_photos_that_mark_it_of_three_that_see_it_confirm_it(scene):
    cloud, views = scene
    d = _crack("A")
    masks = {"A": _mask_with_crack(views["A"], d), "B": _mask_with_crack(views["B"], d)}
    (s,) = confirm_defects([d], views, cloud, MappingConfig(), masks.get)
    assert s.looking == ("A", "B", "C") and s.detecting == ("A", "B")
    assert s.confirmed and s.reason == ""


def test_one_photo_of_three_is_a_candidate_with_the_reason(scene):
    cloud, views = scene
    d = _crack("A")
    masks = {"A": _mask_with_crack(views["A"], d)}
    (s,) = confirm_defects([d], views, cloud, MappingConfig(), masks.get)
    assert s.detecting == ("A",) and len(s.looking) == 3
    assert not s.confirmed and s.reason.startswith("detected in 1 photo(s), 2 needed; 3 photo(s)")
    # Two of five: detected twice, but most photos of the spot show nothing there.
    views = {**views, "D": _view("D", [0.0, -0.3, -2.0], [0, 0, 0]),
             "E": _view("E", [0.2, 0.2, -2.0], [0, 0, 0])}  # fmt: skip
    masks["B"] = _mask_with_crack(views["B"], d)
    (s,) = confirm_defects([d], views, cloud, MappingConfig(), masks.get)
    assert s.detecting == ("A", "B") and len(s.looking) == 5
    assert not s.confirmed and "40 %" in s.reason
    # The rule turned off keeps it.
    off = MappingConfig(confirm_min_views=1, confirm_min_share=0.0)
    assert confirm_defects([d], views, cloud, off, masks.get)[0].confirmed


def test_photos_that_cannot_see_or_resolve_the_spot_do_not_count(scene):
    cloud, views = scene
    d = _crack("A")
    near_wall = _wall(-1.0, half=0.5)  # a surface between camera F and the crack
    xyz = np.concatenate([cloud.xyz, near_wall])
    cloud = Cloud(xyz, np.full(len(xyz), -1)).chunked(2.0)
    views = {
        "A": views["A"],
        "F": _view("F", [0.0, 0.0, -2.0], [0, 0, 0]),  # behind the near wall
        "G": _view("G", [0.0, 0.0, -2.0], [3.0, 0, 0]),  # looks elsewhere
        "I": _view("I", [-1.9, 0.0, -0.3], [0, 0, 0]),  # 81 deg to the wall's normal
        "K": _view("K", [0.0, 0.0, -40.0], [0, 0, 0]),  # 50 mm per px: a 2 mm crack is lost
    }
    (s,) = confirm_defects([d], views, cloud, MappingConfig(), {}.get)
    assert s.looking == ("A",)


def test_on_a_labelled_cloud_a_defect_on_no_element_is_a_candidate(scene):
    import dataclasses

    from bridge_pipeline.mapping.confirm import require_element

    cloud, views = scene
    off = _crack("A")
    on = dataclasses.replace(off, element_index=0)
    masks = {n: _mask_with_crack(views[n], off) for n in ("A", "B")}
    support = confirm_defects([off, on], views, cloud, MappingConfig(), masks.get)
    assert all(s.confirmed for s in support)
    s_off, s_on = require_element([off, on], support, None)
    assert s_on == support[1]
    assert not s_off.confirmed and s_off.kind == "off_element"
    assert s_off.reason.startswith("on no bridge element")
    assert s_off.detecting == support[0].detecting  # what the photos said is kept
    why = "no bridge found in the point cloud: no deck soffit found"
    s_off, s_on = require_element([off, on], support, why)
    assert s_off.reason.startswith(why) and s_on.confirmed
