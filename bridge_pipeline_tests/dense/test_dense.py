"""Dense stage on a tiny ray-cast scene with known geometry (ground plane and wall)."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import laspy
import numpy as np
import pycolmap
import pytest

from bridge_pipeline.core.layout import DenseLayout
from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
from bridge_pipeline.dense import (
    DENSE_PRESETS,
    CloudResult,
    DenseConfig,
    DenseError,
    DenseResult,
    PinholeView,
    clean_cloud,
    depth_from_pair,
    filter_cloud,
    normals_from_depth,
    point_classes,
    read_cloud_result,
    read_colmap_array,
    read_dense_result,
    read_ply,
    render_view,
    run_dense,
    select_neighbours,
    write_colmap_array,
)
from bridge_pipeline_tests.dense import scene

CONFIG = DenseConfig(name="test", max_image_size_px=400, render_size_px=300)
GSD_M = scene.HEIGHT / scene.FOCAL  # about 18 mm at the nearest surface


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("dense_scene")
    images, sparse = scene.write_scene(root)
    dense, cloud = root / "dense", root / "cloud"
    dense.mkdir()
    cloud.mkdir()
    result = run_dense(sparse, images, dense, CONFIG)
    cloud_result = clean_cloud(dense, sparse, cloud, CONFIG)
    return {
        "root": root,
        "images": images,
        "sparse": sparse,
        "dense": dense,
        "cloud": cloud,
        "result": result,
        "cloud_result": cloud_result,
    }


# --------------------------------------------------------------------------- units


def test_colmap_array_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    for shape in [(7, 5), (4, 6, 3)]:
        arr = rng.random(shape).astype(np.float32)
        write_colmap_array(tmp_path / "a.bin", arr)
        np.testing.assert_array_equal(read_colmap_array(tmp_path / "a.bin"), arr)
    # COLMAP's own header layout: width&height&channels&
    assert (tmp_path / "a.bin").read_bytes().startswith(b"6&4&3&")


def test_config_hash_presets_and_validation():
    assert DenseConfig().hash == DenseConfig().hash
    assert DenseConfig().hash != DenseConfig(max_image_size_px=800).hash
    assert set(DENSE_PRESETS) >= {"default", "fast"}
    assert json.loads(json.dumps(DenseConfig().to_dict()))["method"] == "auto"
    with pytest.raises(ValueError, match="method"):
        DenseConfig(method="opencl")
    with pytest.raises(ValueError, match="odd"):
        DenseConfig(sgbm_block_size_px=4)
    with pytest.raises(ValueError, match="num_neighbours"):
        DenseConfig(num_neighbours=0)


def test_depth_from_pair_recovers_plane_depth():
    textures = (scene._texture(3), scene._texture(4))
    (_, r1, t1), (_, r2, t2) = scene.cameras(2, 1.0)
    views = [
        PinholeView(scene.K(), r, t, scene.WIDTH, scene.HEIGHT_PX) for r, t in ((r1, t1), (r2, t2))
    ]
    depth = depth_from_pair(
        scene.render(r1, t1, textures), scene.render(r2, t2, textures), *views, (3.0, 12.0)
    )
    hit, sid = scene.raycast(r1, t1)
    true_depth = ((hit - views[0].centre_world) @ r1.T)[..., 2]
    ok = (depth > 0) & (sid >= 0)
    assert ok.mean() > 0.5
    rel = np.abs(depth[ok] - true_depth[ok]) / true_depth[ok]
    assert np.median(rel) < 0.006  # about 0.3 px of disparity, 2 mm at 6 m
    assert np.mean(rel > 0.02) < 0.02


def test_normals_from_depth_of_a_plane_face_the_camera():
    k = scene.K()
    u, v = np.meshgrid(np.arange(40.0), np.arange(30.0))
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1)
    n_true = np.array([0.0, np.sin(0.3), -np.cos(0.3)])  # plane n.x = -5 seen from the origin
    depth = (-5.0 / (rays @ n_true)).astype(np.float32)
    normals = normals_from_depth(depth, k)
    inner = normals[3:-3, 3:-3].reshape(-1, 3)
    np.testing.assert_allclose(inner, np.tile(n_true, (len(inner), 1)), atol=1e-3)


def test_neighbours_prefer_overlap_and_parallax(tiny):
    rec = pycolmap.Reconstruction(tiny["sparse"] / "model")
    nbs = select_neighbours(
        rec,
        num_neighbours=2,
        min_shared_points=15,
        min_angle_deg=3.0,
        max_angle_deg=45.0,
        best_angle_deg=12.0,
    )
    assert all(len(v) == 2 for v in nbs.values())
    for v in nbs.values():
        assert [n.score for n in v] == sorted((n.score for n in v), reverse=True)
    # 1 m apart at 6 m gives about 9 deg, below the preferred 12 deg: 2 m apart wins
    assert {n.name for n in nbs["IMG_02.png"]} == {"IMG_00.png", "IMG_04.png"}
    assert all(n.triangulation_angle_deg >= 3.0 for v in nbs.values() for n in v)


def test_filters_remove_what_they_should():
    rng = np.random.default_rng(0)
    # structure: a dense horizontal slab at z = 5 (a deck), 4 x 4 m, 2 cm spacing
    g = np.arange(0, 4, 0.02)
    x, y = np.meshgrid(g, g)
    deck = np.column_stack([x.ravel(), y.ravel(), 5 + rng.normal(0, 0.002, x.size)])
    sparse_noise = rng.uniform([-2, -2, 3], [6, 6, 7], (300, 3))  # isolated points
    far = rng.uniform([60, 60, 0], [70, 70, 10], (400, 3))  # a dense far-away blob
    far = far[:, None, :] + rng.normal(0, 0.01, (400, 10, 3))
    ground = np.column_stack(
        [rng.uniform(0, 4, 40000), rng.uniform(0, 4, 40000), rng.normal(0, 0.01, 40000)]
    )
    xyz = np.vstack([deck, sparse_noise, far.reshape(-1, 3), ground])
    labels = np.repeat([0, 1, 2, 3], [len(deck), len(sparse_noise), 4000, len(ground)])
    cams = np.array([[2.0, -5.0, 6.0], [2.0, 9.0, 6.0]])
    keep, steps, removed_by = filter_cloud(xyz, DenseConfig(), camera_centres=cams)
    kept = np.bincount(labels[keep], minlength=4)
    assert kept[0] > 0.98 * len(deck)  # the deck stays
    assert kept[1] < 0.05 * len(sparse_noise)  # isolated points: density / statistical
    assert kept[2] == 0  # the far blob: distance from the centre
    assert kept[3] == 0  # the ground plane 5 m below
    by_name = {s.name: s for s in steps}
    assert [s.name for s in steps] == ["density", "distance", "statistical", "ground"]
    assert by_name["distance"].removed >= 4000 - 50
    assert by_name["ground"].parameters["found"] is True
    assert sum(s.removed for s in steps) == len(xyz) - len(keep)
    # nothing is lost: each point set aside is marked with the filter that did it, and
    # classified by it (ASPRS: ground 2, noise 7, unclassified 1)
    assert (removed_by[keep] == -1).all() and (removed_by >= 0).sum() == len(xyz) - len(keep)
    for i, s in enumerate(steps):
        assert (removed_by == i).sum() == s.removed
    classes = point_classes(steps, removed_by)
    assert (classes[keep] == 1).all()
    assert (classes[labels == 3] == 2).mean() > 0.95  # the ground plane (its edge: noise)
    assert (classes[labels == 1] == 7).mean() > 0.9  # isolated points: noise


def test_render_view_nearest_point_wins():
    xyz = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]])
    rgb = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    axes = (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    img = render_view(xyz, rgb, axes, size_px=50)
    colours = {tuple(c) for c in img.reshape(-1, 3)}
    assert (0, 255, 0) in colours and (255, 0, 0) not in colours  # z = 1 hides z = 0


# --------------------------------------------------------------------------- stage


def test_dense_points_lie_on_the_true_surface(tiny):
    result: DenseResult = tiny["result"]
    assert result.method == "cpu"
    assert result.n_images == 5 and result.n_depth_maps == 5
    assert result.valid_depth_fraction > 0.3
    xyz, normals, _ = read_ply(tiny["dense"] / "fused.ply")
    assert len(xyz) == result.n_points > 5000
    d = scene.distance_to_surface(xyz)
    assert np.median(d) < 0.5 * GSD_M
    assert np.mean(d > 10 * GSD_M) < 0.02
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-3)
    # both surfaces are reconstructed
    assert np.mean(xyz[:, 1] > scene.WALL_Y - 0.05) > 0.1
    assert np.mean(xyz[:, 2] < 0.05) > 0.1


def test_planes_of_the_scene_are_found_and_take_the_pixels(tiny):
    planes = tiny["result"].planes
    assert planes["n_planes"] >= 2 and planes["plane_share"] > 0.3
    normals = np.abs([p["normal"] for p in planes["planes"]])
    # the ground (z up) and the wall (y) are among them, each fitted within millimetres
    assert normals[:, 2].max() > 0.999 and normals[:, 1].max() > 0.999
    assert all(p["rms_m"] < GSD_M for p in planes["planes"][:2])
    # the sparse model's points give planes of their own (faces matching may miss)
    assert planes["n_sparse_planes"] >= 1


def test_without_planes_the_stage_still_runs_on_matching_alone(tiny, tmp_path):
    out = tmp_path / "dense"
    out.mkdir()
    result = run_dense(tiny["sparse"], tiny["images"], out, CONFIG.replace(planes=False))
    assert result.planes == {}
    assert result.n_points > 1000
    xyz, _, _ = read_ply(out / "fused.ply")
    assert np.median(scene.distance_to_surface(xyz)) < 0.5 * GSD_M


def test_depth_maps_are_kept_in_colmap_format(tiny):
    for name in ["IMG_00.png", "IMG_04.png"]:
        depth = read_colmap_array(DenseLayout(tiny["dense"]).depth_map(name))
        normals = read_colmap_array(DenseLayout(tiny["dense"]).normal_map(name))
        assert depth.shape == (scene.HEIGHT_PX, scene.WIDTH)
        assert normals.shape == (scene.HEIGHT_PX, scene.WIDTH, 3)
        ok = depth > 0
        assert 3.0 < np.median(depth[ok]) < 10.0
    summary = read_dense_result(tiny["dense"])
    assert summary == tiny["result"]
    assert summary.timings_s["cpu_per_megapixel_s"] > 0
    assert (tiny["dense"] / "images" / "IMG_00.png").is_file()
    assert (tiny["dense"] / "sparse" / "images.bin").is_file()


def test_finished_dense_folder_holds_nothing_temporary(tiny):
    """Fusion writes under a temporary name (and COLMAP writes ``<output>.vis`` beside
    it): none of it may be left in the finished stage folder."""
    left = [
        p.relative_to(tiny["dense"]).as_posix()
        for p in tiny["dense"].rglob("*")
        if p.name.startswith(".") or "partial" in p.name or p.suffix in {".vis", ".sh"}
    ]
    assert left == []
    assert (tiny["dense"] / "fused.ply").is_file()


def test_las_reads_back_in_the_crs(tiny):
    cloud: CloudResult = tiny["cloud_result"]
    assert read_cloud_result(tiny["cloud"]) == cloud
    xyz_local, _, rgb = read_ply(tiny["cloud"] / "cloud_local.ply")
    las = laspy.read(tiny["cloud"] / "cloud.las")
    assert las.header.version.major == 1 and las.header.version.minor == 4
    assert las.header.point_format.id == 7
    assert las.header.global_encoding.wkt
    assert las.header.parse_crs().to_epsg() == scene.EPSG
    np.testing.assert_allclose(las.header.scales, [0.001] * 3)
    assert np.all(np.abs(las.header.offsets - np.array(scene.ORIGIN)) < 1.0)
    # the LAS keeps every fused point; those the filters set aside are classified
    xyz_las = np.column_stack([las.x, las.y, las.z])
    xyz_fused, _, rgb_fused = read_ply(tiny["dense"] / "fused.ply")
    np.testing.assert_allclose(xyz_las, xyz_fused + np.array(scene.ORIGIN), atol=6e-4)
    np.testing.assert_array_equal(np.asarray(las.red) // 257, rgb_fused[:, 0])
    assert len(las.points) == cloud.n_points_in
    removed = {f.name: f.removed for f in cloud.filters}
    cls = np.asarray(las.classification)
    assert (cls == 7).sum() == removed["density"] + removed["statistical"]
    assert (cls == 2).sum() == removed.get("ground", 0)
    assert (cls == 1).sum() == cloud.n_points + removed.get("distance", 0)
    # the kept points (what the later stages read) are the unclassified ones, in order
    kept = xyz_las[cls == 1]
    assert len(xyz_local) == cloud.n_points <= len(kept)
    assert np.isin(
        np.round(xyz_local + np.array(scene.ORIGIN), 3)[:, 0], np.round(kept, 3)[:, 0]
    ).all()
    assert len(rgb) == len(xyz_local)
    assert cloud.georeferenced and cloud.epsg == scene.EPSG
    assert cloud.extent_crs_m["min"][0] > scene.ORIGIN[0] - 10
    assert cloud.density_pts_per_m2 > 100
    assert (tiny["cloud"] / "top.png").stat().st_size > 1000
    assert (tiny["cloud"] / "side.png").stat().st_size > 1000
    # the LAZ backend is a dependency: the compressed copy is written and reads back the same
    assert laspy.LazBackend.detect_available()
    assert cloud.laz_written and "LAZ" not in cloud.message
    laz = laspy.read(tiny["cloud"] / "cloud.laz")
    assert laz.header.are_points_compressed and laz.header.parse_crs().to_epsg() == scene.EPSG
    np.testing.assert_array_equal(np.asarray(laz.X), np.asarray(las.X))
    assert (tiny["cloud"] / "cloud.laz").stat().st_size < (
        tiny["cloud"] / "cloud.las"
    ).stat().st_size


# --------------------------------------------------------------------------- bad input


def _keep_images(sparse: Path, out: Path, names: set[str]) -> Path:
    rec = pycolmap.Reconstruction(sparse / "model")
    for image_id in list(rec.reg_image_ids()):
        if rec.image(image_id).name not in names:
            rec.deregister_frame(rec.image(image_id).frame_id)
    (out / "model").mkdir(parents=True)
    rec.write(out / "model")
    (out / "georeference.json").write_text((sparse / "georeference.json").read_text())
    return out


def test_one_registered_image_is_a_clear_error(tiny, tmp_path):
    sparse = _keep_images(tiny["sparse"], tmp_path / "sparse1", {"IMG_00.png"})
    (tmp_path / "out").mkdir()
    with pytest.raises(DenseError, match="1 registered image"):
        run_dense(sparse, tiny["images"], tmp_path / "out", CONFIG)


def test_no_overlap_is_a_clear_error(tmp_path):
    # cameras 30 m apart share no sparse point
    images, sparse = scene.write_scene(tmp_path, n_images=3, spacing_m=30.0)
    (tmp_path / "out").mkdir()
    with pytest.raises(DenseError, match="overlap"):
        run_dense(sparse, images, tmp_path / "out", CONFIG)


def test_cuda_without_cuda_is_a_clear_error(tiny, tmp_path):
    if pycolmap.has_cuda:
        pytest.skip("this pycolmap has CUDA")
    with pytest.raises(DenseError, match="CUDA"):
        run_dense(tiny["sparse"], tiny["images"], tmp_path, CONFIG.replace(method="cuda"))


def test_failed_stage_leaves_nothing_that_looks_finished(tiny, tmp_path):
    sparse = _keep_images(tiny["sparse"], tmp_path / "sparse1", {"IMG_00.png"})
    store = LocalArtifactStore(tmp_path / "store")
    key = InspectionKey("BR-0001", "2026-05-01")
    with pytest.raises(DenseError), store.write_stage(key, "dense_reconstruction") as out:
        run_dense(sparse, tiny["images"], out, CONFIG)
    assert not store.has_stage(key, "dense_reconstruction")
    assert not store.stage_dir(key, "dense_reconstruction").exists()


def test_not_georeferenced_writes_local_cloud_and_says_why_no_las(tiny, tmp_path):
    sparse = tmp_path / "sparse"
    (sparse / "model").mkdir(parents=True)
    pycolmap.Reconstruction(tiny["sparse"] / "model").write(sparse / "model")
    (sparse / "georeference.json").write_text(
        json.dumps({"georeferenced": False, "message": "no GPS and no GCPs"})
    )
    out = tmp_path / "cloud"
    result = clean_cloud(tiny["dense"], sparse, out, CONFIG)
    assert not result.georeferenced and result.epsg is None
    assert "not georeferenced" in result.message
    assert (out / "cloud_local.ply").is_file() and not (out / "cloud.las").exists()
    with pytest.raises(DenseError, match="not georeferenced"):
        clean_cloud(tiny["dense"], sparse, tmp_path / "c2", CONFIG, require_georeference=True)


def test_dense_package_never_imports_dagster():
    root = Path(__file__).resolve().parents[2] / "bridge_pipeline" / "dense"
    for path in root.glob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            assert not any(n.split(".")[0] == "dagster" for n in names), path
