"""Benchmark: dense reconstruction on CPU and the cleaned cloud, against ground truth.

Rows (each one call of ``bridge_pipeline.dense.run_dense`` then ``clean_cloud``, as the
assets make them, in a child process so that its peak memory is its own):

- Synthetic flights (``bridge_pipeline.synthetic``, the default sample's bridge, N
  images; the sparse stage is run first and cached under ``--work-dir``). The dense cloud
  is compared with the true scene meshes (``_truth/scene.obj``). Sparse georeferencing
  from GPS alone is off by metres, so for scoring only the cloud is moved by the
  similarity that maps the model's camera centres onto the true ones
  (``pycolmap.estimate_sim3d``); the figures measure the dense stage, not the GPS.
  Reported: ground sampling distance (GSD: true camera-to-surface depth / focal length in
  working-resolution pixels, median over a grid of rays of every camera), median
  distance from the cleaned points to the true surface (floor <= 2 x GSD), share of
  points farther than 10 x GSD (floor < 2 %), completeness (share of the truth's surface
  sample with a dense point within 2 x GSD; floor >= 90 %) over all surfaces, over the
  bridge structure alone (LAS class 17), and over the bridge surface the flight sees
  (the floor's "visible" surface: points in the frame of at least two cameras and not
  occluded, ray-cast against the true meshes; ``seen`` is that share of the bridge's
  surface); the same over the part of that surface whose two best views are within
  60 deg of its normal (``seen_le60``: its share of the seen surface), CPU seconds
  per image and per megapixel (depth maps + fusion, all threads), the 12 MP equivalent
  (floor <= 40 core-seconds), and the child's peak resident memory (floor <= 8 GB for 50
  images).
- Strecha fountain-P11 (``../shared/data/sfm/strecha``; no GPS, so the cloud stays in the
  model frame): sparse stage with the ground-truth K, then dense; point count and
  rendered views (``--figures`` copies them, e.g. to ``docs/img``).

    .venv/bin/python bench/bench_dense.py [--only synthetic,fountain] [--sizes 30,50]
        [--preset default] [--max-image-size PX] [--num-neighbours N] [--set FIELD=VALUE]
        [--truth-poses | --only-truth-poses]
        [--work-dir DIR] [--figures docs/img] [--json rows.json]

Expect minutes per row on 2 cores (the sparse stage dominates the first run).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchtable import Rows, print_table  # noqa: E402

from bridge_pipeline.dense import DENSE_PRESETS, DenseConfig  # noqa: E402


def shared_data() -> Path:
    return Path(os.environ.get("BRIDGE_PIPELINE_SHARED_DATA", ROOT.parent / "shared" / "data"))


# --------------------------------------------------------------------------- preparation


def prepare_synthetic(n_images: int, work: Path) -> tuple[Path, Path]:
    """Generate the sample flight with ``n_images`` and run the sparse stage (cached)."""
    from bridge_pipeline.core.landing import read_flight_json
    from bridge_pipeline.images import build_catalogue
    from bridge_pipeline.reconstruction import SparseConfig, run_sparse
    from bridge_pipeline.synthetic import generate, sample_config

    cfg = sample_config(
        bridge_id=f"BENCH-DENSE-{n_images:03d}", dates=("2025-09-16",), n_images=n_images
    )
    upload = generate(cfg, work / "landing", workers=1)[0]
    sparse = work / "sparse"
    if not (sparse / "model" / "images.bin").is_file():
        names = sorted(p.name for p in upload.iterdir() if p.suffix.lower() == ".jpg")
        catalogue = build_catalogue(upload, names).catalogue
        flight = read_flight_json(upload / "flight.json")
        tmp = work / "sparse.partial"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        print(f"... synthetic {n_images}: sparse stage", flush=True)
        run_sparse(upload, names, tmp, SparseConfig(name="bench"), gps=catalogue, flight=flight)
        tmp.rename(sparse)
    return upload, sparse


def truth_posed_sparse(sparse: Path, upload: Path, out: Path) -> Path:
    """A sparse stage with the TRUE poses and intrinsics, points triangulated from the
    estimated stage's matches (isolates the dense stage from sparse-stage errors)."""
    import pycolmap

    if (out / "model" / "images.bin").is_file():
        return out
    truth = upload / "_truth"
    meta = json.loads((truth / "truth.json").read_text())
    cams = {c["name"]: c for c in json.loads((truth / "cameras.json").read_text())}
    rec = pycolmap.Reconstruction(sparse / "model")
    for cam in rec.cameras.values():
        cam.params = np.array(meta["camera"]["params"], float)
    for iid in rec.reg_image_ids():
        im = rec.image(iid)
        c = cams[im.name]["cam_from_world"]
        rec.frame(im.frame_id).rig_from_world = pycolmap.Rigid3d(
            pycolmap.Rotation3d(np.array(c["rotation_matrix"]).reshape(3, 3)),
            np.array(c["translation"], float),
        )
    (out / "model").mkdir(parents=True, exist_ok=True)
    pycolmap.triangulate_points(rec, sparse / "database.db", upload, out / "model")
    geo = json.loads((sparse / "georeference.json").read_text())
    geo["origin_crs_m"] = list(meta["frame"]["origin_projected_m"])
    geo["method"] = "truth (benchmark only)"
    (out / "georeference.json").write_text(json.dumps(geo))
    return out


def prepare_fountain(work: Path) -> tuple[Path, Path]:
    from bench_sparse import read_strecha_camera

    from bridge_pipeline.reconstruction import SparseConfig, run_sparse

    base = shared_data() / "sfm" / "strecha" / "fountain-P11"
    images = base / "images"
    sparse = work / "sparse"
    if not (sparse / "model" / "images.bin").is_file():
        names = sorted(p.name for p in images.glob("*.jpg"))
        k = read_strecha_camera(base / "gt_dense_cameras" / f"{names[0]}.camera")
        fx, fy, cx, cy = k["K"][0, 0], k["K"][1, 1], k["K"][0, 2], k["K"][1, 2]
        flight = {
            "camera": {
                "model": "PINHOLE",
                "width": k["width"],
                "height": k["height"],
                "params": [fx, fy, cx, cy],
                "fixed": True,
            }
        }
        tmp = work / "sparse.partial"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        print("... fountain-P11: sparse stage", flush=True)
        run_sparse(images, names, tmp, SparseConfig(name="bench"), gps=None, flight=flight)
        tmp.rename(sparse)
    return images, sparse


# --------------------------------------------------------------------------- child run


def child(sparse: Path, images: Path, out: Path, config_json: str) -> None:
    """Run the two stages in this (fresh) process; print the results and peak memory."""
    from bridge_pipeline.dense import DenseError, clean_cloud, run_dense

    config = DenseConfig(**json.loads(config_json))
    dense_dir, cloud_dir = out / "dense", out / "cloud"
    for d in (dense_dir, cloud_dir):
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
    try:
        dense = run_dense(sparse, images, dense_dir, config)
        cloud = clean_cloud(dense_dir, sparse, cloud_dir, config)
    except DenseError as exc:
        print("result: " + json.dumps({"error": str(exc)}))
        return
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        "result: "
        + json.dumps({"dense": dense.to_dict(), "cloud": cloud.to_dict(), "peak_kb": peak_kb})
    )


def run_child(sparse: Path, images: Path, out: Path, config: DenseConfig) -> dict:
    cmd = [
        sys.executable,
        __file__,
        "--child",
        str(sparse),
        str(images),
        str(out),
        json.dumps(config.to_dict()),
    ]
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    for line in proc.stdout.splitlines():
        if line.startswith("result: "):
            res = json.loads(line[len("result: ") :])
            res["child_wall_s"] = wall
            return res
    raise RuntimeError(f"child failed ({proc.returncode}):\n{proc.stderr[-3000:]}")


# --------------------------------------------------------------------------- scoring


def _truth_scene(upload: Path):
    """Open3D ray-casting scene of the true meshes (world frame)."""
    import open3d as o3d
    from bench_sparse import _triangles_from_obj

    tris = _triangles_from_obj(upload / "_truth" / "scene.obj").reshape(-1, 3)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(tris.astype(np.float32)),
        o3d.core.Tensor(np.arange(len(tris), dtype=np.uint32).reshape(-1, 3)),
    )
    return scene


def synthetic_gsd_m(upload: Path, focal_px: float, scene=None) -> float:
    """Median true depth of the surfaces the cameras see / focal length (pixels)."""
    import open3d as o3d

    scene = scene or _truth_scene(upload)
    meta = json.loads((upload / "_truth" / "truth.json").read_text())
    cams = json.loads((upload / "_truth" / "cameras.json").read_text())
    f, cx, cy, _ = meta["camera"]["params"]
    w, h = meta["camera"]["width"], meta["camera"]["height"]
    u, v = np.meshgrid(np.linspace(0, w, 24), np.linspace(0, h, 18))
    rays_cam = np.stack([(u - cx) / f, (v - cy) / f, np.ones_like(u)], -1).reshape(-1, 3)
    depths = []
    for cam in cams:
        r = np.array(cam["cam_from_world"]["rotation_matrix"]).reshape(3, 3)
        c = np.array(cam["projection_center_world_m"])
        d_world = rays_cam @ r  # R^T @ ray
        rays = np.hstack([np.tile(c, (len(d_world), 1)), d_world]).astype(np.float32)
        t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        ok = np.isfinite(t_hit)
        depths.append(t_hit[ok])  # rays have z = 1 in the camera frame: t is the depth
    return float(np.median(np.concatenate(depths)) / focal_px)


def visible_from(points: np.ndarray, idx: np.ndarray, centre: np.ndarray, scene):
    """Which of ``points[idx]`` (in a camera's frame) the camera at ``centre`` sees, not
    occluded by the true meshes: ``(visible (len(idx),) bool, unit rays (len(idx), 3))``."""
    import open3d as o3d

    d = points[idx] - centre
    dist = np.linalg.norm(d, axis=1)
    unit = d / dist[:, None]
    rays = np.hstack([np.tile(centre, (len(d), 1)), unit]).astype(np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return np.abs(t_hit - dist) < 0.02, unit


def keep_two_best_incidences(
    best: np.ndarray, sel: np.ndarray, rays: np.ndarray, normals: np.ndarray
) -> None:
    """Fold the incidence angles (deg) of ``rays`` on ``normals[sel]`` into ``best``
    ((2, n): the two smallest so far per point), in place."""
    cos = np.abs(np.sum(rays * normals[sel], axis=1))
    inc = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    lo, hi = np.minimum(best[0, sel], inc), np.maximum(best[0, sel], inc)
    best[1, sel] = np.minimum(best[1, sel], hi)
    best[0, sel] = lo


def views_seeing(
    points: np.ndarray, upload: Path, scene, normals: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """How many of the flight's cameras see each point (in the frame, not occluded), and
    the incidence angle (deg, from the surface normal) of its second-best view (90 where
    fewer than two cameras see it, or without ``normals``)."""
    meta = json.loads((upload / "_truth" / "truth.json").read_text())
    cams = json.loads((upload / "_truth" / "cameras.json").read_text())
    f, cx, cy, _ = meta["camera"]["params"]
    w, h = meta["camera"]["width"], meta["camera"]["height"]
    count = np.zeros(len(points), int)
    best = np.full((2, len(points)), 90.0)  # the two smallest incidence angles
    for cam in cams:
        r = np.array(cam["cam_from_world"]["rotation_matrix"]).reshape(3, 3)
        c = np.array(cam["projection_center_world_m"])
        pc = (points - c) @ r.T
        z = np.where(pc[:, 2] > 0.1, pc[:, 2], np.inf)
        u, v = f * pc[:, 0] / z + cx, f * pc[:, 1] / z + cy
        idx = np.flatnonzero(np.isfinite(z) & (u >= 0) & (u < w) & (v >= 0) & (v < h))
        vis, rays = visible_from(points, idx, c, scene)
        count[idx[vis]] += 1
        if normals is not None:
            keep_two_best_incidences(best, idx[vis], rays[vis], normals)
    return count, best[1]


def score_synthetic(cloud_dir: Path, sparse: Path, upload: Path, gsd_m: float) -> dict:
    import open3d as o3d
    import pycolmap

    from bridge_pipeline.dense import read_ply
    from bridge_pipeline.reconstruction import load_sparse_model

    meta = json.loads((upload / "_truth" / "truth.json").read_text())
    origin_true = np.array(meta["frame"]["origin_projected_m"])
    truth = {c["name"]: c for c in json.loads((upload / "_truth" / "cameras.json").read_text())}
    model = load_sparse_model(sparse)
    origin = np.array(model.georeference.origin_crs_m)
    centres = model.camera_centres_local()
    names = sorted(centres)
    ours = np.array([centres[n] for n in names]) + origin - origin_true
    true = np.array([truth[n]["projection_center_world_m"] for n in names])
    sim = pycolmap.estimate_sim3d(ours, true)
    s, r, t = float(sim.scale), np.array(sim.rotation.matrix()), np.array(sim.translation)
    xyz, _, _ = read_ply(cloud_dir / "cloud_local.ply")
    pts = s * (xyz + origin - origin_true) @ r.T + t
    scene = _truth_scene(upload)
    dist = scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    sample = np.load(upload / "_truth" / "surface_points.npz")
    gt = sample["xyz_world_m"]
    pcd_gt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(gt))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    nn = np.asarray(pcd_gt.compute_point_cloud_distance(pcd))
    bridge = sample["class_code"] == 17
    n_views, second_incidence = views_seeing(gt, upload, scene, sample["normal_world"])
    seen = n_views >= 2
    # the same, for the surface whose two best views are within 60 deg of its normal
    square = seen & (second_incidence <= 60.0)
    return {
        "gsd_mm": 1000 * gsd_m,
        "median_dist_mm": float(1000 * np.median(dist)),
        "median_dist_gsd": float(np.median(dist) / gsd_m),
        "far_10gsd_pct": float(100 * np.mean(dist > 10 * gsd_m)),
        "complete_all_pct": float(100 * np.mean(nn <= 2 * gsd_m)),
        "complete_bridge_pct": float(100 * np.mean(nn[bridge] <= 2 * gsd_m)),
        "complete_bridge_5gsd_pct": float(100 * np.mean(nn[bridge] <= 5 * gsd_m)),
        "seen_bridge_pct": float(100 * np.mean(seen[bridge])),
        "complete_seen_bridge_pct": float(100 * np.mean(nn[bridge & seen] <= 2 * gsd_m)),
        "seen_le60_pct": float(100 * np.mean(square[bridge]) / max(np.mean(seen[bridge]), 1e-9)),
        "complete_seen_le60_pct": float(100 * np.mean(nn[bridge & square] <= 2 * gsd_m)),
        "align_scale": s,
    }


def _row(label: str, res: dict) -> dict:
    if "error" in res:
        return {"set": label, "error": res["error"]}
    d, c, t = res["dense"], res["cloud"], res["dense"]["timings_s"]
    return {
        "set": label,
        "images": d["n_images"],
        "depth_maps": d["n_depth_maps"],
        "size_px": "x".join(str(v) for v in d["image_size_px"]),
        "valid_px_pct": 100 * d["valid_depth_fraction"],
        "planes": d.get("planes", {}).get("n_planes", "-"),
        "plane_px_pct": 100 * d.get("planes", {}).get("plane_share", 0.0),
        "fused": d["n_points"],
        "points": c["n_points"],
        "density_m2": c["density_pts_per_m2"],
        "removed": ",".join(f"{f['name'][:4]}-{f['removed']}" for f in c["filters"]),
        "cpu_img_s": t["cpu_per_image_s"],
        "cpu_mp_s": t["cpu_per_megapixel_s"],
        "cpu_12mp_s": 12 * t["cpu_per_megapixel_s"],
        "wall_s": res["child_wall_s"],
        "peak_gb": res["peak_kb"] / 1024**2,
    }


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--only", default="synthetic,fountain", help="comma-separated row groups")
    ap.add_argument("--sizes", default="30,50", help="images per synthetic flight")
    ap.add_argument("--preset", default="default", help=f"one of {sorted(DENSE_PRESETS)}")
    ap.add_argument("--max-image-size", type=int, help="override the preset's working size")
    ap.add_argument("--num-neighbours", type=int, help="override the preset's neighbours")
    ap.add_argument("--work-dir", type=Path, help="cache of generated flights and sparse models")
    ap.add_argument("--figures", type=Path, help="copy the renders here")
    ap.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    ap.add_argument(
        "--truth-poses", action="store_true", help="synthetic: also run on the true poses"
    )
    ap.add_argument(
        "--only-truth-poses", action="store_true", help="synthetic: run on the true poses only"
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a DenseConfig field (JSON value), repeatable",
    )
    args = ap.parse_args()
    if args.child:
        sparse, images, out, cfg = args.child
        child(Path(sparse), Path(images), Path(out), cfg)
        return 0
    work = args.work_dir or Path(tempfile.mkdtemp(prefix="bench_dense_"))
    overrides = {
        k: v
        for k, v in {
            "max_image_size_px": args.max_image_size,
            "num_neighbours": args.num_neighbours,
        }.items()
        if v is not None
    }
    for item in args.set:
        field, _, value = item.partition("=")
        overrides[field] = json.loads(value)
    config = DENSE_PRESETS[args.preset].replace(name=f"bench-{args.preset}", **overrides)
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    rows: list[dict] = Rows()
    if "synthetic" in only:
        import pycolmap

        for n in (int(v) for v in args.sizes.split(",")):
            base = work / f"synthetic-{n}"
            upload, sparse_est = prepare_synthetic(n, base)
            variants = [] if args.only_truth_poses else [("estimated poses", sparse_est)]
            if args.truth_poses or args.only_truth_poses:
                variants.append(
                    ("true poses", truth_posed_sparse(sparse_est, upload, base / "sparse-truth"))
                )
            for k, (label, sparse) in enumerate(variants):
                print(f"... synthetic {n} ({label}): dense", flush=True)
                out = base / ("out-1" if label == "true poses" else "out-0")
                res = run_child(sparse, upload, out, config)
                row = {"poses": label, **_row(f"synthetic-{n}", res)}
                if "error" not in res:
                    urec = pycolmap.Reconstruction(out / "dense" / "sparse")
                    focal = float(np.mean([c.focal_length_x for c in urec.cameras.values()]))
                    gsd = synthetic_gsd_m(upload, focal)
                    row.update(score_synthetic(out / "cloud", sparse, upload, gsd))
                rows.append(row)
                if args.figures and "error" not in res:
                    for view in ("top", "side"):
                        src = out / "cloud" / f"{view}.png"
                        shutil.copy(src, args.figures / f"dense_synthetic_{n}_{k}_{view}.png")
    if "fountain" in only:
        if not shared_data().is_dir():
            rows.append({"set": "fountain-P11", "error": f"{shared_data()} not found"})
        else:
            images, sparse = prepare_fountain(work / "fountain")
            print("... fountain-P11: dense", flush=True)
            res = run_child(sparse, images, work / "fountain" / "out", config)
            rows.append(_row("fountain-P11", res))
            if args.figures and "error" not in res:
                for view in ("top", "side"):
                    src = work / "fountain" / "out" / "cloud" / f"{view}.png"
                    shutil.copy(src, args.figures / f"dense_fountain_{view}.png")
    print(f"\ndense reconstruction, {config.name}: {json.dumps(config.to_dict())}")
    print_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
