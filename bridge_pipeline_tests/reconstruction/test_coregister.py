"""Co-registration of an inspection's sparse model to the previous inspection's.

Two tiny synthetic inspections of one textured wall (a stand-in for a bridge face): the
same 3-D points with the same descriptors, photographed from different camera positions,
each stored as a sparse stage folder (COLMAP model, database.db, georeference.json,
summary.json) the way ``run_sparse`` writes one. The current inspection's frame is the
true one moved by a known similarity (its "GPS bias"), so the correction to find is
known exactly.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pycolmap
import pyproj
import pytest

from bridge_pipeline.reconstruction import (
    Georeference,
    Similarity,
    SparseConfig,
    load_sparse_model,
    read_sparse_result,
)
from bridge_pipeline.reconstruction.config import CoregisterConfig
from bridge_pipeline.reconstruction.coregister import (
    coregister_to_previous,
    estimate_coregistration,
    rotation_angle_deg,
)
from bridge_pipeline_tests.reconstruction.results import make_result

EPSG = 32613
BASE_CRS = np.array([492850.0, 4492720.0, 1500.0])  # world point (0, 0, 0) in the CRS
WIDTH, HEIGHT, FOCAL = 800, 600, 600.0


def _rotation(axis, deg: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


# The current flight's GPS bias: 1 % scale, 2 deg, metres of shift (about the wall).
BIAS = Similarity(1.01, _rotation([0.3, 0.2, 1.0], 2.0), np.array([1.5, -1.0, 2.0]))


# What the GPS fit recorded as local_from_sfm (the mapper's frame is not simulated).
MAPPER_TO_LOCAL = Similarity(3.5, _rotation([1.0, 0.0, 0.5], 30.0), np.array([1.0, 2.0, 3.0]))


def wall_points(rng: np.random.Generator, n: int = 900) -> np.ndarray:
    """A 30 m x 5 m wall face at y = 0 with 0.4 m of relief (world frame, metres)."""
    x = rng.uniform(0.0, 30.0, n)
    z = rng.uniform(0.0, 5.0, n)
    y = 0.2 * np.sin(x) + rng.uniform(-0.2, 0.2, n)
    return np.column_stack([x, y, z])


def _cam_from_world(centre: np.ndarray, yaw_deg: float) -> pycolmap.Rigid3d:
    # camera x right = world +x, y down = world -z, z forward = world +y (facing the wall)
    r0 = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    r = r0 @ _rotation([0, 0, 1], yaw_deg).T
    return pycolmap.Rigid3d(pycolmap.Rotation3d(r), -r @ centre)


def write_inspection(
    stage: Path,
    points_world: np.ndarray,
    descriptors: np.ndarray,
    centres_world: np.ndarray,
    *,
    frame: Similarity,
    origin_crs: np.ndarray,
    rng: np.random.Generator,
    method: str = "gps",
    visible: np.ndarray | None = None,
) -> Path:
    """A sparse stage folder of a flight along the wall.

    The model's frame: ``xyz_local = frame(xyz_world) + BASE_CRS - origin_crs``. Every
    point seen by >= 2 photos is triangulated (track = its observations); each photo also
    has untriangulated keypoints with random descriptors. GPS = true centre + 0.3 m noise.
    """
    stage.mkdir(parents=True)
    cam = pycolmap.Camera.create_from_model_id(
        1, pycolmap.CameraModelId.SIMPLE_RADIAL, FOCAL, WIDTH, HEIGHT
    )
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(cam)
    db = pycolmap.Database.open(str(stage / "database.db"))
    db.write_camera(cam, use_camera_id=True)
    visible = np.ones(len(points_world), bool) if visible is None else visible
    obs: dict[int, list[tuple[int, int]]] = {}
    for i, c in enumerate(centres_world):
        pose = _cam_from_world(c, rng.uniform(-8, 8))
        xc = points_world @ pose.rotation.matrix().T + pose.translation
        uv = FOCAL * xc[:, :2] / xc[:, 2:3] + [WIDTH / 2, HEIGHT / 2]
        seen = np.flatnonzero(
            visible
            & (xc[:, 2] > 0.5)
            & (uv[:, 0] > 1)
            & (uv[:, 0] < WIDTH - 1)
            & (uv[:, 1] > 1)
            & (uv[:, 1] < HEIGHT - 1)
            & (rng.random(len(points_world)) < 0.85)
        )
        n_extra = 60
        kp = np.vstack(
            [
                uv[seen] + rng.normal(0, 0.3, (len(seen), 2)),
                rng.random((n_extra, 2)) * [WIDTH, HEIGHT],
            ]
        )
        desc = np.vstack(
            [
                descriptors[seen] + rng.integers(-3, 4, (len(seen), 128)),
                rng.integers(0, 120, (n_extra, 128)),
            ]
        )
        image_id = i + 1
        name = f"IMG_{i:03d}.JPG"
        image = pycolmap.Image(
            name=name, keypoints=kp.astype(float), camera_id=1, image_id=image_id
        )
        rec.add_image_with_trivial_frame(image, pose)
        db.write_image(image, use_image_id=True)
        db.write_keypoints(image_id, kp.astype(np.float32))
        db.write_descriptors(
            image_id,
            pycolmap.FeatureDescriptors(
                pycolmap.FeatureExtractorType.SIFT, np.clip(desc, 0, 255).astype(np.uint8)
            ),
        )
        for k, p in enumerate(seen):
            obs.setdefault(int(p), []).append((image_id, k))
    db.close()
    for p, track in obs.items():
        if len(track) < 2:
            continue
        pid = rec.add_point3D(points_world[p], pycolmap.Track(), np.zeros(3, np.uint8))
        for image_id, k in track:
            rec.add_observation(pid, pycolmap.TrackElement(image_id, k))
    # into the inspection's local frame
    to_local = Similarity(frame.scale, frame.rotation, frame.translation + BASE_CRS - origin_crs)
    rec.transform(to_local.to_pycolmap())
    (stage / "model").mkdir()
    rec.write(stage / "model")

    names, per_image = [], []
    res = []
    for image_id in sorted(rec.reg_image_ids()):
        im = rec.image(image_id)
        gps = centres_world[image_id - 1] + BASE_CRS - origin_crs + rng.normal(0, 0.3, 3)
        r = np.asarray(im.projection_center()) - gps
        res.append(r)
        names.append(im.name)
        per_image.append(
            {
                "image": im.name,
                "inlier": True,
                "residual_east_m": float(r[0]),
                "residual_north_m": float(r[1]),
                "residual_up_m": float(r[2]),
            }
        )
    res = np.array(res)
    rms_h = float(np.sqrt(np.mean(res[:, 0] ** 2 + res[:, 1] ** 2)))
    rms_v = float(np.sqrt(np.mean(res[:, 2] ** 2)))
    crs = pyproj.CRS.from_epsg(EPSG)
    geo = Georeference(
        georeferenced=True,
        epsg=EPSG,
        crs_name=crs.name,
        crs_wkt=crs.to_wkt(),
        crs_source="flight.json",
        origin_crs_m=tuple(float(v) for v in origin_crs),
        local_from_sfm=MAPPER_TO_LOCAL,
        scale=MAPPER_TO_LOCAL.scale,
        grid_scale_factor=0.9996,
        method=method,
        gps={
            "n": len(names),
            "rms_horizontal_m": rms_h,
            "rms_vertical_m": rms_v,
            "n_registered_with_gps": len(names),
            "n_outliers": 0,
            "per_image": per_image,
        },
        control_spread_m=(8.0, 0.5, 0.3),
        tilt_uncertainty_deg=1.5,
    )
    (stage / "georeference.json").write_text(json.dumps(geo.to_dict(), indent=2))
    result = make_result(
        n_images=len(names),
        n_registered=len(names),
        n_points3d=rec.num_points3D(),
        mean_reprojection_error_px=0.4,
        mean_track_length=float(rec.compute_mean_track_length()),
        georeference_method=method,
        epsg=EPSG,
        scale=1.0,
        n_images_with_gps=len(names),
        gps_n_used=len(names),
        gps_n_outliers=0,
        gps_rms_horizontal_m=rms_h,
        gps_rms_vertical_m=rms_v,
        control_spread_m=(8.0, 0.5, 0.3),
        tilt_uncertainty_deg=1.5,
        model_sizes=(len(names),),
    )
    (stage / "summary.json").write_text(json.dumps(result.to_dict(), indent=2))
    return stage


@dataclasses.dataclass
class Pair:
    previous: Path
    current: Path
    true_centres_world: np.ndarray  # current flight, world frame
    origin_current: np.ndarray
    origin_previous: np.ndarray


def make_pair(
    tmp_path: Path,
    *,
    bias: Similarity = BIAS,
    previous_x: tuple[float, float] = (1.0, 29.0),
    method: str = "gps",
    seed: int = 0,
) -> Pair:
    """A previous inspection in the true frame and a current one in ``bias(true)``."""
    rng = np.random.default_rng(seed)
    pts = wall_points(rng)
    desc = rng.integers(0, 200, (len(pts), 128))
    o_prev = np.array([492865.0, 4492712.0, 1502.0])
    o_cur = np.array([492866.0, 4492714.0, 1503.0])
    prev_c = np.column_stack([np.linspace(*previous_x, 14), np.full(14, -8.0), np.full(14, 2.5)])
    cur_c = np.column_stack([np.linspace(2.0, 28.0, 14), np.full(14, -7.5), np.full(14, 2.8)])
    visible = None
    if previous_x != (1.0, 29.0):  # the previous flight saw only its stretch of the wall
        visible = (pts[:, 0] >= previous_x[0] - 1) & (pts[:, 0] <= previous_x[1] + 1)
    previous = write_inspection(
        tmp_path / "previous",
        pts,
        desc,
        prev_c,
        frame=Similarity(1.0, np.eye(3), np.zeros(3)),
        origin_crs=o_prev,
        rng=rng,
        visible=visible,
    )
    current = write_inspection(
        tmp_path / "current", pts, desc, cur_c, frame=bias, origin_crs=o_cur, rng=rng, method=method
    )
    return Pair(previous, current, cur_c, o_cur, o_prev)


def _centres_crs(stage: Path) -> dict[str, np.ndarray]:
    m = load_sparse_model(stage)
    o = np.asarray(m.georeference.origin_crs_m)
    return {k: v + o for k, v in m.camera_centres_local().items()}


def _true_crs(pair: Pair) -> dict[str, np.ndarray]:
    return {f"IMG_{i:03d}.JPG": c + BASE_CRS for i, c in enumerate(pair.true_centres_world)}


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> Pair:
    return make_pair(tmp_path_factory.mktemp("coreg"))


def test_recovers_the_known_correction(pair):
    before = _centres_crs(pair.current)
    truth = _true_crs(pair)
    err_before = np.median([np.linalg.norm(before[n] - truth[n]) for n in truth])
    assert err_before > 2.0  # the bias is really there

    result = estimate_coregistration(
        load_sparse_model(pair.current), load_sparse_model(pair.previous), previous_key="B/1"
    )
    assert result.valid, result.reason
    assert not result.applied and result.previous == "B/1"
    assert result.n_inliers >= 300 and result.n_pairs_used >= 10
    assert result.residual_rms_m < 0.01
    # the correction undoes the bias: scale 1/1.01, rotation 2 deg
    assert result.scale == pytest.approx(1 / 1.01, abs=2e-4)
    assert result.rotation_deg == pytest.approx(2.0, abs=0.05)
    assert rotation_angle_deg(result.correction.rotation @ BIAS.rotation) < 0.05
    o = pair.origin_current
    fixed = {n: result.correction.apply(c - o) + o for n, c in before.items()}
    assert max(np.linalg.norm(fixed[n] - truth[n]) for n in truth) < 0.01
    assert result.shift_norm_m == pytest.approx(
        np.linalg.norm(np.mean([truth[n] - before[n] for n in truth], axis=0)), abs=0.01
    )


def test_apply_anchors_the_model_and_records_it(tmp_path):
    p = make_pair(tmp_path)
    gps_before = json.loads((p.current / "georeference.json").read_text())["gps"]
    before = _centres_crs(p.current)
    result = coregister_to_previous(p.current, p.previous, previous_key="BR-1/2025-01-01")
    assert result.applied, result.reason
    truth = _true_crs(p)
    after = _centres_crs(p.current)
    assert max(np.linalg.norm(after[n] - truth[n]) for n in truth) < 0.01

    geo = json.loads((p.current / "georeference.json").read_text())
    assert geo["anchored_to"] == "BR-1/2025-01-01"
    assert geo["method"] == "anchored"
    c = geo["coregistration"]
    assert c["applied"] and c["n_inliers"] == result.n_inliers
    assert c["n_pairs_used"] >= 3 and c["residual_rms_m"] < 0.01
    assert c["correction"]["scale"] == pytest.approx(1 / 1.01, abs=2e-4)
    assert c["gps_before"]["rms_horizontal_m"] == pytest.approx(gps_before["rms_horizontal_m"])
    # GPS residuals after anchoring: the moved camera centres against the same fixes
    res_before = {r["image"]: _residual(r) for r in gps_before["per_image"]}
    for r in geo["gps"]["per_image"]:
        fix = before[r["image"]] - res_before[r["image"]]
        assert np.allclose(_residual(r), after[r["image"]] - fix, atol=1e-6)
    # the fixes are the true centres + 0.3 m noise: anchored to the true frame, small
    assert geo["gps"]["rms_horizontal_m"] < 0.8 < gps_before["rms_horizontal_m"]
    assert c["gps_after"]["rms_vertical_m"] == pytest.approx(geo["gps"]["rms_vertical_m"])
    # local_from_sfm: the correction after the GPS similarity
    local_from_sfm = Similarity.from_dict(geo["local_from_sfm"])
    x_sfm = np.random.default_rng(1).normal(size=(5, 3))
    expected = result.correction.apply(MAPPER_TO_LOCAL.apply(x_sfm))
    assert np.allclose(local_from_sfm.apply(x_sfm), expected, atol=1e-9)
    assert geo["scale"] == pytest.approx(3.5 * result.scale)
    # the later stages' readers still work and see the anchored frame
    summary = read_sparse_result(p.current)
    assert summary.georeference_method == "anchored"
    assert summary.scale == pytest.approx(3.5 * result.scale)
    assert summary.gps_rms_horizontal_m == pytest.approx(geo["gps"]["rms_horizontal_m"])
    assert json.loads((p.current / "summary.json").read_text())["anchored_to"] == geo["anchored_to"]
    assert load_sparse_model(p.current).georeference.georeferenced
    assert (p.current / "cameras_over_gps.png").is_file()


def _residual(row: dict) -> np.ndarray:
    return np.array([row["residual_east_m"], row["residual_north_m"], row["residual_up_m"]])


def _assert_untouched(stage: Path, before: dict[str, np.ndarray]) -> dict:
    after = _centres_crs(stage)
    assert all(np.allclose(after[n], before[n], atol=1e-9) for n in before)
    geo = json.loads((stage / "georeference.json").read_text())
    assert geo["anchored_to"] is None and geo["method"] != "anchored"
    return geo


def test_one_patch_of_overlap_is_refused(tmp_path):
    # the previous flight saw only 3 m of the 30 m wall: a fit, but no proof for the rest
    p = make_pair(tmp_path, previous_x=(1.0, 4.0))
    before = _centres_crs(p.current)
    result = coregister_to_previous(p.current, p.previous, previous_key="B/1")
    assert not result.applied and not result.valid
    assert "one patch" in result.reason
    geo = _assert_untouched(p.current, before)
    assert "one patch" in geo["coregistration"]["reason"]


def test_too_few_correspondences_are_refused(tmp_path):
    p = make_pair(tmp_path)
    cfg = SparseConfig(coregistration=CoregisterConfig(min_inliers=100_000))
    before = _centres_crs(p.current)
    result = coregister_to_previous(p.current, p.previous, cfg, previous_key="B/1")
    assert not result.applied and "inliers <" in result.reason
    _assert_untouched(p.current, before)


@pytest.mark.parametrize(
    "limits, words",
    [
        ({"max_shift_m": 1.0}, "shift"),
        ({"max_scale_change": 0.005}, "scale change"),
        ({"max_rotation_deg": 1.0}, "rotation"),
    ],
)
def test_an_implausible_correction_is_refused(pair, limits, words):
    cfg = CoregisterConfig(**limits)
    result = estimate_coregistration(
        load_sparse_model(pair.current), load_sparse_model(pair.previous), cfg
    )
    assert not result.valid and words in result.reason
    assert len(result.failed_checks) == 1


def test_no_shared_structure_fails_soft(tmp_path):
    # a 40 m bias: the candidate previous photos show another part of the wall
    far = Similarity(1.0, np.eye(3), np.array([40.0, 0.0, 0.0]))
    p = make_pair(tmp_path, bias=far)
    before = _centres_crs(p.current)
    result = coregister_to_previous(p.current, p.previous, previous_key="B/1")
    assert not result.applied and result.n_pairs_matched == 0
    assert "no similarity found" in result.reason
    _assert_untouched(p.current, before)


def test_gcps_win_and_the_coregistration_is_only_reported(tmp_path):
    p = make_pair(tmp_path, method="gps+gcps")
    before = _centres_crs(p.current)
    result = coregister_to_previous(p.current, p.previous, previous_key="B/1")
    assert result.valid and not result.applied
    assert "ground control points" in result.reason
    geo = _assert_untouched(p.current, before)
    assert geo["method"] == "gps+gcps"
    assert geo["coregistration"]["n_inliers"] > 300  # reported all the same


def test_first_inspection_and_switched_off(tmp_path):
    p = make_pair(tmp_path)
    before = _centres_crs(p.current)
    first = coregister_to_previous(p.current, None)
    assert not first.applied and "first inspection" in first.reason
    off = coregister_to_previous(p.current, p.previous, SparseConfig(coregister=False))
    assert not off.applied and "switched off" in off.reason
    geo = _assert_untouched(p.current, before)
    assert "switched off" in geo["coregistration"]["reason"]


def test_config_hash_covers_coregistration():
    base = SparseConfig()
    assert base.replace(coregister=False).hash != base.hash
    tighter = base.replace(coregistration=CoregisterConfig(max_error_m=0.1))
    assert tighter.hash != base.hash
    assert SparseConfig(coregistration=base.coregistration.to_dict()) == base
    with pytest.raises(ValueError, match="ratio_test"):
        CoregisterConfig(ratio_test=1.5)


def test_previous_model_in_another_crs_is_not_used(tmp_path):
    p = make_pair(tmp_path)
    geo_path = p.previous / "georeference.json"
    geo = json.loads(geo_path.read_text())
    geo["epsg"] = 32614
    geo_path.write_text(json.dumps(geo))
    result = coregister_to_previous(p.current, p.previous, previous_key="B/1")
    assert not result.applied and "different CRSs" in result.reason


def test_the_asset_anchors_to_the_previous_inspection(tmp_path, monkeypatch):
    """``sparse_reconstruction`` on a second inspection: ``anchored_to`` the first one, in
    georeference.json and in the metadata (``run_sparse`` replaced by a copy of the
    synthetic current stage: the SfM itself is tested elsewhere)."""
    import importlib
    import shutil

    import pandas as pd
    from dagster import DagsterInstance, materialize

    from bridge_pipeline.core.store import InspectionKey, LocalArtifactStore
    from bridge_pipeline.orchestration.partitions import partition_key, register_inspection
    from bridge_pipeline.orchestration.resources import StoreResource

    # the package exports the asset under the module's name
    asset_module = importlib.import_module(
        "bridge_pipeline.orchestration.assets.sparse_reconstruction"
    )
    stage_module = importlib.import_module("bridge_pipeline.reconstruction.stage")
    p = make_pair(tmp_path / "made")
    store = LocalArtifactStore(tmp_path / "store")
    first, second = InspectionKey("BR-0007", "2025-05-01"), InspectionKey("BR-0007", "2026-05-01")
    with store.write_stage(first, "sparse_reconstruction") as out:
        shutil.copytree(p.previous, out, dirs_exist_ok=True)
    with store.write_stage(second, "flight_images") as out:
        (out / "images").mkdir()
        pd.DataFrame({"file": [f"IMG_{i:03d}.JPG" for i in range(14)]}).to_parquet(
            out / "catalogue.parquet"
        )
    seen = {}

    def fake_run_sparse(images_dir, names, out_dir, config, **kw):
        seen["config"] = config
        shutil.copytree(p.current, out_dir, dirs_exist_ok=True)
        return read_sparse_result(out_dir)

    # the asset's one domain call runs run_sparse, then co-registration (which is real)
    monkeypatch.setattr(stage_module, "run_sparse", fake_run_sparse)
    with DagsterInstance.ephemeral() as instance:  # disposed: no stray temp dir
        for k in (first, second):
            register_inspection(instance, k.bridge, k.date)
        result = materialize(
            [asset_module.sparse_reconstruction],
            partition_key=partition_key(second),
            instance=instance,
            resources={"store": StoreResource(root=str(tmp_path / "store"))},
        )
    assert result.success
    assert seen["config"].coregister
    meta = result.asset_materializations_for_node("sparse_reconstruction")[0].metadata
    assert meta["anchored_to"].value == "BR-0007/2025-05-01"
    assert meta["coregistration_applied"].value is True
    assert meta["coregistration_inliers"].value > 300
    assert meta["coregistration_residual_rms_m"].value < 0.01
    assert meta["scale"].value == pytest.approx(3.5 / 1.01, abs=1e-3)  # the anchored summary
    folder = store.stage_dir(second, "sparse_reconstruction")
    geo = json.loads((folder / "georeference.json").read_text())
    assert geo["anchored_to"] == "BR-0007/2025-05-01" and geo["method"] == "anchored"
    truth = _true_crs(p)
    after = _centres_crs(folder)
    assert max(np.linalg.norm(after[n] - truth[n]) for n in truth) < 0.01


def test_a_previous_stage_without_model_or_database_fails_soft(tmp_path):
    p = make_pair(tmp_path)
    (p.previous / "database.db").unlink()
    result = coregister_to_previous(p.current, p.previous, previous_key="B/1")
    assert not result.applied and "cannot read the features" in result.reason
    empty = tmp_path / "empty"
    empty.mkdir()
    result = coregister_to_previous(p.current, empty, previous_key="B/1")
    assert not result.applied and "no sparse model" in result.reason


def test_the_domain_module_never_imports_dagster():
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['dagster'] = None\n"
        "import bridge_pipeline.reconstruction.coregister\n"
        "assert 'dagster' not in {m.split('.')[0] for m, v in sys.modules.items() if v}\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
