"""Piecewise-planar depth: plane detection and the plane sweep, on known geometry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bridge_pipeline.dense import DenseConfig, PinholeView
from bridge_pipeline.dense.planes import Plane, coplanar_groups, detect_planes, plane_sweep_depth
from bridge_pipeline_tests.dense import scene


def _grid(x: tuple[float, float], y: tuple[float, float], step: float) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(*x, step), np.arange(*y, step))
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


@pytest.mark.parametrize("sample", [20000, 1000])  # RANSAC on all the points / a subset
def test_detect_planes_finds_faces_and_splits_coplanar_patches(sample):
    rng = np.random.default_rng(0)
    # two separate patches of the ground z = 0 and a wall y = 3 standing on neither
    left = _grid((0, 2), (0, 2), 0.02)
    right = _grid((4, 6), (0, 2), 0.02)
    ground = np.vstack([left, right])
    ground = np.column_stack([ground, np.zeros(len(ground))])
    wall = _grid((0, 6), (0.5, 2.5), 0.02)
    wall = np.column_stack([wall[:, 0], np.full(len(wall), 3.0), wall[:, 1]])
    noise = rng.uniform([0, 0, 0], [6, 3, 2.5], (500, 3))
    pts = np.vstack([ground, wall]) + rng.normal(0, 0.003, (len(ground) + len(wall), 3))
    planes = detect_planes(
        np.vstack([pts, noise]), voxel_m=0.04, distance_m=0.015, margin_m=0.0, sample=sample
    )
    assert len(planes) == 3
    normals = np.abs([p.normal for p in planes])
    vertical = [p for p, n in zip(planes, normals, strict=True) if n[2] > 0.999]
    facing_y = [p for p, n in zip(planes, normals, strict=True) if n[1] > 0.999]
    assert len(vertical) == 2 and len(facing_y) == 1
    # each ground patch is bounded by its own points (2 x 2 m), not by the other patch
    for p in vertical:
        assert abs(p.offset) < 0.005
        area = float(np.prod(p.extent[:, 1] - p.extent[:, 0]))
        assert 3.5 < area < 9.0  # a rectangle around 2 x 2 m; both patches: >= 12 m2
    assert {round(p.centre[0]) for p in vertical} == {1, 5}
    assert abs(abs(facing_y[0].offset) - 3.0) < 0.005
    assert all(p.rms_m < 0.005 for p in planes)


def test_detect_planes_in_widely_spaced_points_needs_a_wide_patch_radius():
    # sparse-model points: a 6 x 2 m face sampled every 0.3 m (a few dozen points)
    face = _grid((0, 6), (0, 2), 0.3)
    pts = np.column_stack([face, np.full(len(face), 5.0)])
    tight = detect_planes(pts, voxel_m=0.01, distance_m=0.02, min_support=30)
    wide = detect_planes(pts, voxel_m=0.01, distance_m=0.02, min_support=30, patch_radius_m=1.0)
    assert tight == []  # no two points within 3 voxels: every patch is noise
    assert len(wide) == 1 and abs(abs(wide[0].offset) - 5.0) < 1e-6


def test_a_plane_in_several_small_patches_needs_a_small_patch_support():
    # the bottoms of a row of five girders, 2.5 m apart: one plane z = 4.33, a few
    # sparse points on each bottom (8 along 3 m, 40 in all), next to a wall with many
    rng = np.random.default_rng(1)
    bottoms = [
        np.column_stack([np.linspace(0, 3, 8), rng.uniform(0, 0.4, 8) + 2.5 * k]) for k in range(5)
    ]
    bottom = np.column_stack([np.vstack(bottoms), np.full(40, 4.33)])
    wall = _grid((0, 8), (0, 4), 0.25)
    wall = np.column_stack([wall[:, 0], np.full(len(wall), -1.0), wall[:, 1]])
    pts = np.vstack([bottom, wall])
    kw = {"voxel_m": 0.01, "distance_m": 0.02, "min_support": 30, "patch_radius_m": 1.0}
    whole = detect_planes(pts, **kw)
    pieces = detect_planes(pts, **kw, min_patch_support=5)
    horizontal = [p for p in pieces if abs(p.normal[2]) > 0.999]
    assert not [p for p in whole if abs(p.normal[2]) > 0.999]  # 8 points a patch < 30
    assert len(horizontal) == 5
    assert all(abs(abs(p.offset) - 4.33) < 1e-6 for p in horizontal)
    assert sorted(round(p.centre[1] / 2.5) for p in horizontal) == [0, 1, 2, 3, 4]
    assert len(pieces) == len(whole) + 5  # the wall is found as before


def test_detect_planes_on_too_few_points_is_empty():
    assert detect_planes(np.zeros((10, 3)), voxel_m=0.05, distance_m=0.02) == []


def _views(n: int, spacing: float) -> list[tuple[np.ndarray, PinholeView]]:
    textures = (scene._texture(3), scene._texture(4))
    out = []
    for _, r, t in scene.cameras(n, spacing):
        img = scene.render(r, t, textures)
        out.append((img, PinholeView(scene.K(), r, t, scene.WIDTH, scene.HEIGHT_PX)))
    return out


def _bounded(normal, offset, centre, axes, extent) -> Plane:
    return Plane(
        normal=np.asarray(normal, float),
        offset=float(offset),
        centre=np.asarray(centre, float),
        axes=np.asarray(axes, float),
        extent=np.asarray(extent, float),
        support=1000,
        rms_m=0.0,
    )


GROUND = _bounded([0, 0, 1], 0.0, [0, 1.5, 0], [[1, 0, 0], [0, 1, 0]], [[-20, 20], [-20, 1.5]])
WALL = _bounded(
    [0, 1, 0], -scene.WALL_Y, [0, scene.WALL_Y, 1.25], [[1, 0, 0], [0, 0, 1]],
    [[-20, 20], [-1.25, 1.25]],
)  # fmt: skip


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_plane_sweep_recovers_the_depth_of_the_faces(scale):
    views = _views(5, 0.75)  # 0.75-1.5 m apart at about 6 m: 7-14 deg
    (ref_img, ref), sources = views[2], views[:2] + views[3:]
    result = plane_sweep_depth(
        ref_img, ref, sources, [GROUND, WALL], (2.0, 15.0), score_scale=scale
    )
    hit, sid = scene.raycast(ref.R, ref.t)
    true_depth = ((hit - ref.centre_world) @ ref.R.T)[..., 2]
    surface = sid >= 0
    got = result.depth > 0
    assert got[surface].mean() > 0.8
    rel = np.abs(result.depth[got] - true_depth[got]) / true_depth[got]
    # a plane's depth is exact; the only errors are pixels given the other face
    assert np.median(rel) < 1e-4
    assert np.mean(rel > 0.01) < 0.02
    # the plane index and the normal match the face each pixel sees
    wall_px = got & (sid == 1)
    assert np.mean(result.plane[wall_px] == 1) > 0.97
    n_wall = result.normals[wall_px]
    assert np.median(n_wall @ (ref.R @ np.array([0, -1.0, 0]))) > 0.999  # faces the camera
    assert np.all(result.score[got] >= 0.6)


def test_plane_sweep_rejects_a_plane_that_is_not_there():
    views = _views(3, 1.5)
    (ref_img, ref), sources = views[1], [views[0], views[2]]
    wrong = _bounded(
        [0, 0, 1], -0.3, [0, 1.5, 0.3], [[1, 0, 0], [0, 1, 0]], [[-20, 20], [-20, 1.5]]
    )
    result = plane_sweep_depth(ref_img, ref, sources, [wrong], (2.0, 15.0))
    assert np.mean(result.depth > 0) < 0.03  # the true ground: about 55 %


def test_plane_sweep_needs_texture_and_enough_views():
    views = _views(3, 1.5)
    (ref_img, ref), sources = views[1], [views[0], views[2]]
    flat = np.full_like(ref_img, 128)
    blank = plane_sweep_depth(flat, ref, sources, [GROUND, WALL], (2.0, 15.0))
    assert not np.any(blank.depth > 0)
    # fewer neighbours than min_views: the ones there are decide; none: nothing
    one = plane_sweep_depth(ref_img, ref, sources[:1], [GROUND, WALL], (2.0, 15.0))
    assert np.mean(one.depth > 0) > 0.5
    none = plane_sweep_depth(ref_img, ref, [], [GROUND, WALL], (2.0, 15.0))
    assert not np.any(none.depth > 0)


def test_plane_sweep_interior_drops_the_rim_of_a_face():
    views = _views(3, 1.5)
    (ref_img, ref), sources = views[1], [views[0], views[2]]
    full = plane_sweep_depth(ref_img, ref, sources, [GROUND, WALL], (2.0, 15.0))
    inner = plane_sweep_depth(ref_img, ref, sources, [GROUND, WALL], (2.0, 15.0), interior_px=2)
    assert np.all(inner.depth[inner.depth > 0] == full.depth[inner.depth > 0])
    assert 0.7 * np.sum(full.depth > 0) < np.sum(inner.depth > 0) < np.sum(full.depth > 0)
    # no kept pixel borders the other face within the radius
    lab = inner.plane
    edge = (lab[:, 1:] >= 0) & (lab[:, :-1] >= 0) & (lab[:, 1:] != lab[:, :-1])
    assert not edge.any()


def _tilted(plane: Plane, *, lift_m: float, tilt_deg: float) -> Plane:
    """The plane raised by ``lift_m`` and turned by ``tilt_deg`` about its first axis."""
    a = np.radians(tilt_deg)
    n = np.cos(a) * plane.normal + np.sin(a) * plane.axes[1]
    v = np.cos(a) * plane.axes[1] - np.sin(a) * plane.normal
    centre = plane.centre + lift_m * plane.normal
    return _bounded(n, -n @ centre, centre, [plane.axes[0], v], plane.extent)


def test_coplanar_groups_joins_the_same_face_found_twice():
    ground_again = _tilted(GROUND, lift_m=0.004, tilt_deg=0.005)  # within 1 cm everywhere
    raised = _tilted(GROUND, lift_m=0.3, tilt_deg=0.0)  # a parallel face 30 cm up
    far = _bounded([0, 0, 1], 0.0, [100, 1.5, 0], [[1, 0, 0], [0, 1, 0]], [[-5, 5], [-5, 5]])
    steep = _tilted(GROUND, lift_m=0.0, tilt_deg=2.0)  # 2 deg: 70 cm off at 20 m
    planes = [GROUND, WALL, ground_again, raised, far, steep]
    groups = coplanar_groups(planes, 0.01)
    assert groups[2] == groups[0]
    assert len({groups[k] for k in (0, 1, 3, 4, 5)}) == 5
    assert list(coplanar_groups([], 0.01)) == []


def test_plane_sweep_interior_counts_the_same_face_twice_as_one():
    # the ground found twice, 0.5 mm apart: neighbouring pixels take either copy, so the
    # interior test that compares plane indices keeps only scattered pixels of it
    views = _views(3, 1.5)
    (ref_img, ref), sources = views[1], [views[0], views[2]]
    twice = [GROUND, WALL, _tilted(GROUND, lift_m=0.0005, tilt_deg=0.0)]
    once = plane_sweep_depth(ref_img, ref, sources, [GROUND, WALL], (2.0, 15.0), interior_px=2)
    by_index = plane_sweep_depth(ref_img, ref, sources, twice, (2.0, 15.0), interior_px=2)
    by_surface = plane_sweep_depth(
        ref_img, ref, sources, twice, (2.0, 15.0), interior_px=2,
        surfaces=coplanar_groups(twice, 0.01),
    )  # fmt: skip
    n_once = np.sum(once.depth > 0)
    assert np.sum(by_index.depth > 0) < 0.8 * n_once
    assert abs(np.sum(by_surface.depth > 0) - n_once) < 0.02 * n_once


def test_plane_sweep_takes_a_single_neighbour_only_where_asked_and_strictly():
    views = _views(3, 1.5)
    (ref_img, ref), (src_img, src) = views[1], views[0]
    # the second neighbour has flown 1 km sideways: the scene is out of its frame
    away = dataclasses.replace(src, t=src.t + np.array([1000.0, 0.0, 0.0]))
    sources = [(src_img, src), (src_img, away)]
    planes = [GROUND, WALL]
    strict = plane_sweep_depth(ref_img, ref, sources, planes, (2.0, 15.0))
    assert not np.any(strict.depth > 0)  # two views needed, one sees the surface
    single = plane_sweep_depth(ref_img, ref, sources, planes, (2.0, 15.0), single_view_ncc=0.7)
    pair = plane_sweep_depth(ref_img, ref, sources[:1], planes, (2.0, 15.0))  # one neighbour
    got = single.depth > 0
    assert got.mean() > 0.5
    assert np.all(single.score[got] >= 0.7)
    # the same pixels a single-neighbour sweep keeps at NCC >= 0.7, with the same depth
    assert np.array_equal(got, (pair.depth > 0) & (pair.score >= 0.7))
    assert np.array_equal(single.depth[got], pair.depth[got])


def test_config_checks_the_plane_settings():
    with pytest.raises(ValueError, match="plane_window_px"):
        DenseConfig(plane_window_px=4)
    with pytest.raises(ValueError, match="plane_single_view_ncc"):
        DenseConfig(plane_single_view_ncc=1.0)
    assert DenseConfig(plane_single_view_ncc=None).plane_single_view_ncc is None
    with pytest.raises(ValueError, match="plane_score_scale"):
        DenseConfig(plane_score_scale=2.0)
    with pytest.raises(ValueError, match="plane_voxel_gsd"):
        DenseConfig(plane_voxel_gsd=0.0)
    with pytest.raises(ValueError, match="plane_sparse_min_patch_support"):
        DenseConfig(plane_sparse_min_patch_support=2)
    with pytest.raises(ValueError, match="plane_sparse_min_patch_support"):
        DenseConfig(plane_sparse_min_support=10, plane_sparse_min_patch_support=12)
    with pytest.raises(ValueError, match="plane_ransac_sample"):
        DenseConfig(plane_ransac_sample=10)
    assert DenseConfig().hash != DenseConfig(planes=False).hash
