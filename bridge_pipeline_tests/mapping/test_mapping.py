"""Mapping defects into 3-D: visibility, measurement on the surface, merging views."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pycolmap
import pytest

from bridge_pipeline.defects.measure import measure_defects
from bridge_pipeline.mapping import (
    CameraView,
    Cloud,
    MappingConfig,
    fit_plane,
    merge_observations,
    observe_image,
)

W, H, F = 1200, 900, 1000.0


def _view(name: str, centre, look_at, up=(0.0, 0.0, 1.0)) -> CameraView:
    centre, look_at = np.asarray(centre, float), np.asarray(look_at, float)
    z = look_at - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    cam = pycolmap.Camera(model="SIMPLE_PINHOLE", width=W, height=H, params=[F, W / 2, H / 2])
    return CameraView(name=name, camera=cam, rotation=r, translation=-r @ centre)


def _wall(y: float, x_range, z_range, spacing: float, label: int, hole=None, rng=None):
    """Points on the plane y = const (normal along -y toward cameras at y < wall)."""
    xs = np.arange(x_range[0], x_range[1], spacing)
    zs = np.arange(z_range[0], z_range[1], spacing)
    gx, gz = np.meshgrid(xs, zs)
    pts = np.stack([gx.ravel(), np.full(gx.size, y), gz.ravel()], axis=1)
    if rng is not None:
        pts[:, 1] += rng.normal(0, 0.001, len(pts))
    if hole is not None:
        (hx0, hx1), (hz0, hz1) = hole
        keep = ~((pts[:, 0] > hx0) & (pts[:, 0] < hx1) & (pts[:, 2] > hz0) & (pts[:, 2] < hz1))
        pts = pts[keep]
    return pts, np.full(len(pts), label, np.int64)


def _crack_mask(view: CameraView, p0, p1, width_m: float) -> np.ndarray:
    """Render a straight crack of a given width on the wall into a mask."""
    n = 2000
    t = np.linspace(0, 1, n)[:, None]
    line = np.asarray(p0) * (1 - t) + np.asarray(p1) * t
    mask = np.zeros((H, W), np.uint8)
    # Sample the crack's area densely and splat: exact enough at a few px width.
    across = np.linspace(-width_m / 2, width_m / 2, 41)
    pts = (line[:, None, :] + across[None, :, None] * np.array([0, 0, 1.0])).reshape(-1, 3)
    uv = np.asarray(view.camera.img_from_cam(view.to_camera(pts)), float)
    ij = np.floor(uv).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < W) & (ij[:, 1] >= 0) & (ij[:, 1] < H)
    mask[ij[ok, 1], ij[ok, 0]] = 255
    return mask


def _rows(mask: np.ndarray, image: str):
    rows = measure_defects(mask, image=image)
    for r in rows:
        r["type"] = "crack" if r["length_px"] > 5 * r["mean_width_px"] else r["type"]
    return rows


def test_fit_plane_recovers_a_noisy_plane_with_outliers():
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(-1, 1, (300, 2)), np.full(300, 5.0)]
    pts[:, 2] += rng.normal(0, 0.002, 300)
    pts[:40, 2] -= 1.0  # an occluder in front
    plane = fit_plane(pts, inlier_m=0.01, rng=rng)
    assert plane is not None
    assert abs(abs(plane.normal[2]) - 1.0) < 1e-3
    assert plane.normal[2] < 0  # towards the camera at the origin
    assert abs(abs(plane.offset) - 5.0) < 0.003
    assert not np.isin(np.arange(40), plane.inliers).any()


def test_crack_length_and_width_measured_on_the_surface_square_and_oblique():
    rng = np.random.default_rng(2)
    xyz, lab = _wall(3.0, (-2, 2), (0, 3), 0.01, 0, rng=rng)
    cloud = Cloud(xyz, lab)
    p0, p1 = (-0.3, 3.0, 1.2), (0.3, 3.0, 1.5)
    true_len = math.dist(p0, p1)
    for view in (
        _view("square", (0, 0, 1.35), (0, 3, 1.35)),
        _view("oblique", (-1.6, 0.5, 1.35), (0, 3, 1.35)),
    ):
        mask = _crack_mask(view, p0, p1, 0.004)
        rows = _rows(mask, view.name)
        assert len(rows) == 1
        obs, counts = observe_image(view, mask, rows, cloud, MappingConfig())
        assert counts["mapped"] == 1
        o = obs[0]
        assert abs(o.length_m - true_len) / true_len < 0.05, (view.name, o.length_m)
        mid = (np.asarray(p0) + np.asarray(p1)) / 2
        assert np.linalg.norm(o.centroid - mid) < 0.01
        # A 4 mm crack at ~3 mm/px: widths are whole pixels, so allow a pixel.
        assert abs(o.max_width_mm - 4.0) < 1.5 * o.gsd_mm, (view.name, o.max_width_mm, o.gsd_mm)
        assert o.element_index == 0
        assert abs(abs(o.normal[1]) - 1.0) < 0.01


def _occluded_scene():
    """A far wall (element 1) and a near panel (element 0) in front of it; the panel's
    cloud has a gap (as dense clouds have on plain concrete) right where a crack on the
    panel is, so through that gap only the far wall's points project."""
    rng = np.random.default_rng(3)
    far, lab_far = _wall(6.0, (-3, 3), (0, 3), 0.02, 1, rng=rng)
    hole = ((-0.07, 0.07), (1.28, 1.42))
    near, lab_near = _wall(3.0, (-0.8, 0.8), (0.6, 2.1), 0.02, 0, hole=hole, rng=rng)
    cloud = Cloud(np.concatenate([far, near]), np.concatenate([lab_far, lab_near]))
    view = _view("v", (0, 0, 1.35), (0, 3, 1.35))
    mask = _crack_mask(view, (-0.05, 3.0, 1.33), (0.05, 3.0, 1.37), 0.004)
    return cloud, view, mask


def test_occluder_defect_stays_on_the_front_surface():
    cloud, view, mask = _occluded_scene()
    rows = _rows(mask, "v")
    obs, _ = observe_image(view, mask, rows, cloud, MappingConfig())
    assert len(obs) == 1
    assert obs[0].element_index == 0
    assert abs(obs[0].centroid[1] - 3.0) < 0.01


def test_the_reports_nearest_point_method_puts_it_on_the_hidden_wall():
    # The same scene through the report's method: hidden points take the defect. This is
    # the failure the z-buffer exists to avoid (and shows the occluder test can fail).
    cloud, view, mask = _occluded_scene()
    rows = _rows(mask, "v")
    obs, _ = observe_image(view, mask, rows, cloud, MappingConfig(method="nearest"))
    assert len(obs) == 1
    assert obs[0].element_index == 1
    assert obs[0].centroid[1] > 5.0


def test_views_of_one_crack_merge_and_the_union_spans_both():
    rng = np.random.default_rng(4)
    xyz, lab = _wall(3.0, (-3, 3), (0, 3), 0.01, 0, rng=rng)
    cloud = Cloud(xyz, lab)
    p0, p1 = (-1.2, 3.0, 1.3), (1.2, 3.0, 1.4)  # longer than either view shows
    obs_all = []
    for name, x in (("a", -0.9), ("b", 0.9)):
        view = _view(name, (x, 0.8, 1.35), (x, 3, 1.35))
        mask = _crack_mask(view, p0, p1, 0.004)
        rows = _rows(mask, name)
        obs, _ = observe_image(view, mask, rows, cloud, MappingConfig())
        assert len(obs) == 1 and obs[0].truncated
        obs_all += obs
    merged = merge_observations(obs_all, MappingConfig())
    assert len(merged) == 1
    d = merged[0]
    true_len = math.dist(p0, p1)
    assert abs(d.length_m - true_len) / true_len < 0.05, d.length_m
    assert len(d.observations) == 2


def test_two_cracks_on_different_elements_do_not_merge():
    rng = np.random.default_rng(5)
    a, la = _wall(3.0, (-3, 0), (0, 3), 0.01, 0, rng=rng)
    b, lb = _wall(3.0, (0, 3), (0, 3), 0.01, 1, rng=rng)
    cloud = Cloud(np.concatenate([a, b]), np.concatenate([la, lb]))
    view = _view("v", (0, 0, 1.35), (0, 3, 1.35))
    m1 = _crack_mask(view, (-0.5, 3.0, 1.3), (-0.05, 3.0, 1.35), 0.004)
    m2 = _crack_mask(view, (0.05, 3.0, 1.35), (0.5, 3.0, 1.3), 0.004)
    mask = np.maximum(m1, m2)
    rows = _rows(mask, "v")
    obs, _ = observe_image(view, mask, rows, cloud, MappingConfig())
    assert sorted(o.element_index for o in obs) == [0, 1]
    assert len(merge_observations(obs, MappingConfig())) == 2


def test_no_points_under_a_defect_is_reported_not_invented():
    xyz, lab = _wall(3.0, (2, 3), (0, 3), 0.02, 0)  # the wall is beside the crack
    view = _view("v", (0, 0, 1.35), (0, 3, 1.35))
    mask = _crack_mask(view, (-0.2, 3.0, 1.3), (0.2, 3.0, 1.4), 0.004)
    obs, counts = observe_image(view, mask, _rows(mask, "v"), Cloud(xyz, lab), MappingConfig())
    assert obs == [] and counts["no_surface"] == 1


def test_mask_of_the_wrong_size_is_refused():
    view = _view("v", (0, 0, 1.35), (0, 3, 1.35))
    xyz, lab = _wall(3.0, (-1, 1), (0, 3), 0.05, 0)
    with pytest.raises(ValueError, match="do not belong"):
        observe_image(view, np.zeros((10, 10), np.uint8), [], Cloud(xyz, lab))


def test_config_validation_names_the_bad_value():
    with pytest.raises(ValueError, match="occlusion_cells"):
        MappingConfig(occlusion_cells=4)
    with pytest.raises(ValueError, match="method"):
        MappingConfig(method="magic")  # type: ignore[arg-type]
    assert MappingConfig().hash != MappingConfig(method="nearest").hash


def test_cv2_is_used_for_masks_only_as_uint8():
    # guard: a bool mask is accepted the same as 0/255
    view = _view("v", (0, 0, 1.35), (0, 3, 1.35))
    xyz, lab = _wall(3.0, (-2, 2), (0, 3), 0.01, 0)
    mask = _crack_mask(view, (-0.2, 3.0, 1.3), (0.2, 3.0, 1.4), 0.004)
    rows = _rows(mask, "v")
    a, _ = observe_image(view, mask, rows, Cloud(xyz, lab))
    b, _ = observe_image(view, mask > 0, rows, Cloud(xyz, lab))
    assert len(a) == len(b) == 1 and abs(a[0].length_m - b[0].length_m) < 1e-9
    assert cv2.countNonZero(mask) > 0


def test_oblique_far_wall_beside_a_near_panel_keeps_its_front_points():
    # A wall seen at about 70 degrees from 6-9 m, a near panel beside the crack. Under a
    # fixed 9 x 9-cell min filter the wall's depth changes by more than the tolerance, so
    # it hides itself, and the panel hides a band of it 4 cells wide: the crack finds no
    # surface under it. Each point now hides only what lies within its own reach (1.5
    # point spacings at its depth), and the hole test sees the wall on one side only.
    rng = np.random.default_rng(6)
    wall, lab_wall = _wall(3.0, (-2, 12), (0, 3), 0.02, 1, rng=rng)
    panel, lab_panel = _wall(1.0, (0.3, 1.0), (0.8, 2.0), 0.02, 0, rng=rng)
    cloud = Cloud(np.concatenate([wall, panel]), np.concatenate([lab_wall, lab_panel]))
    view = _view("oblique", (0.0, 0.0, 1.4), (6.0, 3.0, 1.4))
    p0, p1 = np.array([6.0, 3.0, 1.30]), np.array([6.4, 3.0, 1.50])
    mask = _crack_mask(view, p0, p1, 0.01)
    rows = _rows(mask, "oblique")
    assert len(rows) == 1
    obs, counts = observe_image(view, mask, rows, cloud, MappingConfig())
    assert counts["mapped"] == 1, counts
    o = obs[0]
    assert o.element_index == 1
    assert np.linalg.norm(o.centroid - (p0 + p1) / 2) < 0.03
    assert abs(o.length_m - np.linalg.norm(p1 - p0)) / np.linalg.norm(p1 - p0) < 0.1


def test_hidden_cells_fills_a_hole_but_not_a_silhouette_or_a_slope():
    from bridge_pipeline.mapping.project import hidden_cells

    far = np.full((40, 40), 10.0)
    # A plane seen obliquely: 1 / depth linear across the image, 8 m to 12 m.
    slope = 1.0 / np.linspace(1 / 8.0, 1 / 12.0, 40)[None, :].repeat(40, axis=0)
    assert not hidden_cells(slope, 1, occlusion_cells=9).any()
    # A near surface (3 m) on the left half: the far surface beside it stays visible
    # beyond the near points' reach (2 cells here), the near one too.
    z = far.copy()
    z[:, :20] = 3.0
    h = hidden_cells(z, np.where(z < 5, 2, 1), occlusion_cells=9, reach_past_silhouettes=True)
    assert h[:, 20:22].all() and not h[:, 22:].any() and not h[:, :20].any()
    # Stopping at the near surface's outermost points (the stage's default), the far
    # surface is visible right up to the silhouette...
    assert not hidden_cells(z, np.where(z < 5, 2, 1), occlusion_cells=9).any()
    # ...and the gaps between a near surface's points are still filled: near points on
    # every other cell of a 3 m panel in front of the far wall hide the far points
    # between them (but not beside the panel).
    z = far.copy()
    z[10:30:2, 10:30:2] = 3.0
    h = hidden_cells(z, np.where(z < 5, 2, 1), occlusion_cells=9)
    inner = np.zeros_like(h)
    inner[10:29, 10:29] = True
    assert h[inner & (z > 5)].all() and not h[~inner].any()
    # A hole of 6 x 6 cells in a near surface whose points reach 1 cell: the far points
    # seen through it are hidden (both sides of every one of them are near).
    z = np.full((40, 40), 3.0)
    z[17:23, 17:23] = 10.0
    assert hidden_cells(z, 1, occlusion_cells=9)[17:23, 17:23].all()


def test_merged_widths_come_from_the_finest_views():
    # Widths are read to about a pixel: a view from twice as far must not pull the
    # merged width towards its coarser reading.
    rng = np.random.default_rng(6)
    xyz, lab = _wall(3.0, (-2, 2), (0, 3), 0.01, 0, rng=rng)
    cloud = Cloud(xyz, lab)
    p0, p1 = (-0.15, 3.0, 1.3), (0.15, 3.0, 1.4)
    obs_all = []
    for name, y in (("near", 1.5), ("far", -1.0), ("far2", -1.2)):
        view = _view(name, (0, y, 1.35), (0, 3, 1.35))
        mask = _crack_mask(view, p0, p1, 0.004)
        obs, _ = observe_image(view, mask, _rows(mask, name), cloud, MappingConfig())
        assert len(obs) == 1 and not obs[0].truncated
        obs_all += obs
    near = obs_all[0]
    assert min(o.gsd_mm for o in obs_all[1:]) > 1.25 * near.gsd_mm
    assert all(o.max_width_mm != near.max_width_mm for o in obs_all[1:])
    merged = merge_observations(obs_all, MappingConfig())
    assert len(merged) == 1
    assert merged[0].max_width_mm == near.max_width_mm
    assert merged[0].mean_width_mm == near.mean_width_mm


def test_width_resolution_is_the_pixel_across_the_crack_on_the_surface():
    # A vertical crack seen 50 deg off square, from the side: across the crack one pixel
    # spans 1 / cos(50 deg) = 1.56 times what it spans square on, at the same GSD. The
    # merged widths come from the view that reads the crack finest across it.
    rng = np.random.default_rng(7)
    xyz, lab = _wall(3.0, (-3, 3), (0, 3), 0.01, 0, rng=rng)
    cloud = Cloud(xyz, lab)
    p0, p1 = (0.0, 3.0, 1.2), (0.0, 3.0, 1.5)
    a = math.radians(50.0)
    views = {
        "square": _view("square", (0, 0.5, 1.35), (0, 3, 1.35)),
        "oblique": _view("oblique", (-2.5 * math.sin(a), 3 - 2.5 * math.cos(a), 1.35),
                         (0, 3, 1.35)),
    }  # fmt: skip
    obs = {}
    for name, view in views.items():
        mask = _crack_mask(view, p0, p1, 0.004)
        got, _ = observe_image(view, mask, _rows(mask, name), cloud, MappingConfig())
        assert len(got) == 1 and not got[0].truncated
        obs[name] = got[0]
    sq, ob = obs["square"], obs["oblique"]
    assert sq.gsd_mm == pytest.approx(ob.gsd_mm, rel=0.03)  # same distance
    assert sq.width_gsd_mm == pytest.approx(sq.gsd_mm, rel=0.05)
    assert 1.4 < ob.width_gsd_mm / ob.gsd_mm < 1.7, (ob.width_gsd_mm, ob.gsd_mm)
    assert ob.max_width_mm != sq.max_width_mm
    merged = merge_observations([ob, sq], MappingConfig())
    assert len(merged) == 1
    assert merged[0].max_width_mm == sq.max_width_mm
    from bridge_pipeline.mapping.gauges import width_gsd_mm

    assert width_gsd_mm(merged[0]) == pytest.approx(sq.width_gsd_mm)


def test_crack_centroid_is_the_length_weighted_centre_line_of_its_whole_views():
    from bridge_pipeline.mapping.skeleton import crack_on_plane

    # Two photos lift the same crack a few mm apart where one of them sees only a part
    # of it: the cells along that part hold two means side by side, which pulls a
    # plain mean of the cells towards it; the tree weighted by length much less.
    u, v = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    a = math.radians(27.0)
    d, n = math.cos(a) * u + math.sin(a) * v, -math.sin(a) * u + math.cos(a) * v
    full = np.linspace(-0.4, 0.4, 4000)[:, None] * d
    part = np.linspace(0.1, 0.4, 1500)[:, None] * d + 0.003 * n
    length, cells, centroid = crack_on_plane(np.vstack([full, part]), u, v, cell_m=0.02)
    assert abs(length - 0.8) < 0.03
    assert np.linalg.norm(centroid) < 0.002, centroid
    assert np.linalg.norm(cells.mean(axis=0)) > 0.005  # the plain mean of the cells
    # Merged over photos: the median of the whole views' own centroids.
    rng = np.random.default_rng(8)
    xyz, lab = _wall(3.0, (-2, 2), (0, 3), 0.01, 0, rng=rng)
    cloud = Cloud(xyz, lab)
    p0, p1 = (-0.35, 3.0, 1.1), (0.35, 3.0, 1.55)
    obs = []
    for name, centre in (("a", (0, 1.0, 1.35)), ("b", (-0.8, 1.2, 1.3)), ("c", (0.7, 0.9, 1.4))):
        view = _view(name, centre, (0, 3, 1.33))
        mask = _crack_mask(view, p0, p1, 0.003)
        got, _ = observe_image(view, mask, _rows(mask, name), cloud, MappingConfig())
        assert len(got) == 1 and not got[0].truncated
        obs += got
    merged = merge_observations(obs, MappingConfig())
    assert len(merged) == 1 and merged[0].length_views == 3
    mid = (np.asarray(p0) + np.asarray(p1)) / 2
    assert np.linalg.norm(merged[0].centroid - mid) < 0.003, merged[0].centroid - mid


def test_width_options_are_validated():
    with pytest.raises(ValueError, match="max_width_quantile"):
        MappingConfig(max_width_quantile=0.2)
    with pytest.raises(ValueError, match="width_window_mm"):
        MappingConfig(width_window_mm=0.0)
    with pytest.raises(ValueError, match="photometric_margin_px"):
        MappingConfig(photometric_margin_px=0.0)
    assert MappingConfig().hash != MappingConfig(max_width_quantile=1.0).hash


def test_photos_that_see_part_of_a_crack_do_not_shorten_it():
    # Two photos show the whole crack; three see only its left half (a pipe in front of
    # the rest, say: their masks stop there). The length is the whole photos' reading, not
    # the median over all five views, which would be a half's.
    rng = np.random.default_rng(7)
    xyz, lab = _wall(3.0, (-2, 2), (0, 3), 0.01, 0, rng=rng)
    cloud = Cloud(xyz, lab)
    p0, p1 = np.array([-0.3, 3.0, 1.3]), np.array([0.3, 3.0, 1.4])
    half = 0.5 * (p0 + p1)
    obs_all = []
    for name, x, end in (
        ("whole1", -0.1, p1),
        ("whole2", 0.1, p1),
        ("part1", -0.3, half),
        ("part2", 0.0, half),
        ("part3", 0.3, half),
    ):
        view = _view(name, (x, 1.0, 1.35), (x, 3, 1.35))
        mask = _crack_mask(view, p0, end, 0.004)
        obs, _ = observe_image(view, mask, _rows(mask, name), cloud, MappingConfig())
        assert len(obs) == 1 and not obs[0].truncated
        obs_all += obs
    merged = merge_observations(obs_all, MappingConfig())
    assert len(merged) == 1
    true_len = float(np.linalg.norm(p1 - p0))
    assert abs(merged[0].length_m - true_len) / true_len < 0.03, merged[0].length_m
    assert merged[0].length_views == 2
    # With the partial views only, each shows all that any photo shows: half the crack.
    only = merge_observations(obs_all[2:], MappingConfig())
    assert abs(only[0].length_m - 0.5 * true_len) / (0.5 * true_len) < 0.05
    assert only[0].length_views == 3
