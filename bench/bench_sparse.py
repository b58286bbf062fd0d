"""Benchmark: sparse reconstruction and georeferencing on real third-party data.

Rows (each one call of ``bridge_pipeline.reconstruction.run_sparse``, as the asset makes it):

- Strecha fountain-P11 and entry-P10 (``../shared/data/sfm/strecha``; no GPS): with
  pycolmap's defaults (``defaults``: self-calibrated SIMPLE_RADIAL camera), and with the
  ground-truth K given the way a user would, as a ``camera`` block in ``flight.json``,
  either as the starting point that bundle adjustment refines (``known-K``: focal lengths
  refined, principal point kept) or kept fixed (``known-K-fixed``). Scored against
  the ground-truth cameras after a least-squares similarity alignment of the camera
  centres (for scoring only): registered images, median camera-centre error (mm, the GT
  frame is in metres) and median rotation error (deg). Floors: all registered, <= 10 mm,
  <= 0.2 deg.
- OpenSfM lund (``../shared/data/gps/opensfm_lund``; phone GPS): georeferenced from GPS
  alone; GPS residual RMS.
- Synthetic flights (``bridge_pipeline.synthetic``, the default sample's bridge) of N and
  2N images: registered images, scale error and camera-centre error of the georeferenced
  model against the true cameras (GPS alone, and with six GCPs made from the truth:
  upward ground/deck points seen in >= 3 images, 0.5 px click noise), the verified pairs
  that contradict the true epipolar geometry (an input diagnostic), and the N vs 2N
  CPU-time ratio with GPS pairing (linear cost: about 2; CPU seconds of all threads, so
  that other jobs on a shared machine do not distort it).

    .venv/bin/python bench/bench_sparse.py [--only fountain,entry,lund,synthetic]
        [--variants known-K] [--synthetic-sizes 30,60]
        [--max-image-size 3200] [--no-gcps] [--default-only] [--json rows.json]

Reads ``../shared/data`` (or ``$BRIDGE_PIPELINE_SHARED_DATA``); exits with a message when
it is absent. Runs one reconstruction at a time; expect minutes per row on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchtable import Rows, print_table  # noqa: E402

from bridge_pipeline.reconstruction import (  # noqa: E402
    ReconstructionError,
    SparseConfig,
    load_sparse_model,
    run_sparse,
)
from bridge_pipeline.reconstruction.coregister import rotation_angle_deg  # noqa: E402


def shared_data() -> Path:
    return Path(os.environ.get("BRIDGE_PIPELINE_SHARED_DATA", ROOT.parent / "shared" / "data"))


def read_strecha_camera(path: Path) -> dict:
    """Strecha ``.camera`` file: K, distortion, R (camera-to-world), centre C, size."""
    rows = [[float(v) for v in line.split()] for line in path.read_text().splitlines() if line]
    k = np.array(rows[0:3])
    r_world_from_cam = np.array(rows[4:7])
    centre = np.array(rows[7])
    width, height = int(rows[8][0]), int(rows[8][1])
    return {
        "K": k,
        "R_cam_from_world": r_world_from_cam.T,
        "C": centre,
        "width": width,
        "height": height,
    }


def score_against_gt(stage_dir: Path, gt: dict[str, dict]) -> dict:
    """Similarity-align camera centres to the GT (LS) and compare centres and rotations."""
    import pycolmap

    rec = load_sparse_model(stage_dir).reconstruction
    names, est_c, est_r, gt_c, gt_r = [], [], [], [], []
    for image_id in rec.reg_image_ids():
        im = rec.image(image_id)
        if im.name not in gt:
            continue
        names.append(im.name)
        est_c.append(im.projection_center())
        est_r.append(im.cam_from_world().rotation.matrix())
        gt_c.append(gt[im.name]["C"])
        gt_r.append(gt[im.name]["R_cam_from_world"])
    est_c, gt_c = np.array(est_c), np.array(gt_c)
    sim = pycolmap.estimate_sim3d(est_c, gt_c)
    s, r_sim, t = sim.scale, sim.rotation.matrix(), np.asarray(sim.translation)
    aligned = s * est_c @ r_sim.T + t
    centre_err = np.linalg.norm(aligned - gt_c, axis=1)
    rot_err = [
        rotation_angle_deg((re @ r_sim.T) @ rg.T) for re, rg in zip(est_r, gt_r, strict=True)
    ]
    return {
        "scored": len(names),
        "median_centre_error_mm": float(1000 * np.median(centre_err)),
        "max_centre_error_mm": float(1000 * np.max(centre_err)),
        "median_rotation_error_deg": float(np.median(rot_err)),
        "max_rotation_error_deg": float(np.max(rot_err)),
    }


def run_row(images_dir, names, config, **kw) -> tuple[object, Path, float]:
    out = Path(tempfile.mkdtemp(prefix="bench_sparse_"))
    t = time.perf_counter()
    result = run_sparse(images_dir, names, out, config, **kw)
    return result, out, time.perf_counter() - t


def bench_strecha(
    scene: str, config: SparseConfig, rows: list[dict], variants_wanted: set[str] | None = None
) -> None:
    base = shared_data() / "sfm" / "strecha" / scene
    images_dir = base / "images"
    names = sorted(p.name for p in images_dir.glob("*.jpg"))
    gt = {n: read_strecha_camera(base / "gt_dense_cameras" / f"{n}.camera") for n in names}
    k = next(iter(gt.values()))
    w, h = k["width"], k["height"]
    fx, fy, cx, cy = k["K"][0, 0], k["K"][1, 1], k["K"][0, 2], k["K"][1, 2]
    variants = {
        "defaults": {},
        "known-K": {
            "camera": {"model": "PINHOLE", "width": w, "height": h, "params": [fx, fy, cx, cy]}
        },
        "known-K-fixed": {
            "camera": {
                "model": "PINHOLE",
                "width": w,
                "height": h,
                "params": [fx, fy, cx, cy],
                "fixed": True,
            }
        },
    }
    for label, flight in variants.items():
        if variants_wanted and label not in variants_wanted:
            continue
        print(f"... {scene}: {label}", flush=True)
        try:
            result, out, secs = run_row(images_dir, names, config, gps=None, flight=flight)
        except ReconstructionError as exc:
            rows.append({"set": scene, "variant": label, "error": str(exc)})
            continue
        score = score_against_gt(out, gt)
        cam = result.cameras[0]
        rows.append(
            {
                "set": scene,
                "variant": label,
                "registered": f"{result.n_registered}/{result.n_images}",
                **score,
                "mean_reproj_px": result.mean_reprojection_error_px,
                "points": result.n_points3d,
                "mapper": result.mapper,
                "camera": f"{cam['model']} {[round(p, 2) for p in cam['params']]}",
                "time_s": secs,
            }
        )
        shutil.rmtree(out, ignore_errors=True)


def bench_lund(config: SparseConfig, rows: list[dict]) -> None:
    import pandas as pd

    from bridge_pipeline.images import read_image_info

    images_dir = shared_data() / "gps" / "opensfm_lund" / "images"
    names = sorted(p.name for p in images_dir.glob("*.jpg"))
    gps = pd.DataFrame(
        [
            {
                "file": n,
                "gps_latitude": (i := read_image_info(images_dir / n)).gps_latitude,
                "gps_longitude": i.gps_longitude,
                "gps_altitude_m": i.gps_altitude_m,
            }
            for n in names
        ]
    )
    print("... lund: GPS", flush=True)
    try:
        result, out, secs = run_row(images_dir, names, config, gps=gps, flight={})
    except ReconstructionError as exc:
        rows.append({"set": "lund", "variant": "GPS (phone)", "error": str(exc)})
        return
    rows.append(
        {
            "set": "lund",
            "variant": "GPS (phone)",
            "registered": f"{result.n_registered}/{result.n_images}",
            "georeferenced": result.georeferenced,
            "epsg": result.epsg,
            "gps_rms_h_m": result.gps_rms_horizontal_m,
            "gps_rms_v_m": result.gps_rms_vertical_m,
            "gps_outliers": result.gps_n_outliers,
            "roll_uncertainty_deg": result.tilt_uncertainty_deg,
            "mean_reproj_px": result.mean_reprojection_error_px,
            "points": result.n_points3d,
            "mapper": result.mapper,
            "pairing": result.pairing,
            "time_s": secs,
        }
    )
    shutil.rmtree(out, ignore_errors=True)


# --------------------------------------------------------------------------- synthetic


def _triangles_from_obj(path: Path) -> np.ndarray:
    """All faces of an OBJ as triangles (fan), (T, 3, 3)."""
    verts, tris = [], []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("v "):
            verts.append([float(v) for v in line.split()[1:4]])
        elif line.startswith("f "):
            idx = [int(tok.split("/")[0]) - 1 for tok in line.split()[1:]]
            tris += [(idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1)]
    v = np.array(verts)
    return v[np.array(tris)]


def _occluded(origin: np.ndarray, targets: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Whether the segment origin -> target hits a triangle before the target (Moller-Trumbore)."""
    d = targets - origin  # (n, 3)
    e1 = tris[:, 1] - tris[:, 0]
    e2 = tris[:, 2] - tris[:, 0]
    p = np.cross(d[:, None, :], e2[None])  # (n, T, 3)
    det = np.einsum("ntk,tk->nt", p, e1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - tris[:, 0]  # (T, 3)
    u = np.einsum("ntk,tk->nt", p, s) * inv
    q = np.cross(s, e1)  # (T, 3)
    v = np.einsum("nk,tk->nt", d, q) * inv
    t = np.einsum("tk,tk->t", e2, q)[None] * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-4) & (t < 0.995)
    return hit.any(axis=1)


def make_gcps_csv(upload: Path, out_csv: Path, *, n_gcps: int = 6, click_px: float = 0.5) -> int:
    """GCPs on upward ground / deck surfaces of a synthetic upload, seen in >= 3 images.

    Positions are the true world points (as if surveyed), converted to WGS 84 with the
    upload's origin and EPSG; pixel observations are the true projections (occlusion
    tested against the truth meshes) plus ``click_px`` of click noise.
    """
    import pandas as pd
    import pyproj

    truth_dir = upload / "_truth"
    meta = json.loads((truth_dir / "truth.json").read_text())
    cams = json.loads((truth_dir / "cameras.json").read_text())
    intr = meta["camera"]
    f, cx, cy, k1 = intr["params"]
    w, h = intr["width"], intr["height"]
    pts = np.load(truth_dir / "surface_points.npz")
    up = pts["normal_world"][:, 2] > 0.9
    cand = pts["xyz_world_m"][up & np.isin(pts["class_code"], [2, 11, 17])]
    rng = np.random.default_rng(0)
    cand = cand[rng.choice(len(cand), min(4000, len(cand)), replace=False)]
    tris = _triangles_from_obj(truth_dir / "scene.obj")
    seen: list[list[tuple[str, float, float]]] = [[] for _ in cand]
    for cam in cams:
        r = np.array(cam["cam_from_world"]["rotation_matrix"]).reshape(3, 3)
        t = np.array(cam["cam_from_world"]["translation"])
        xc = cand @ r.T + t
        z = xc[:, 2]
        xy = xc[:, :2] / np.where(z > 0.1, z, 1.0)[:, None]
        r2 = np.sum(xy**2, axis=1)
        uv = f * xy * (1 + k1 * r2)[:, None] + [cx, cy]
        inside = (z > 0.5) & (uv[:, 0] > 20) & (uv[:, 0] < w - 20)
        inside &= (uv[:, 1] > 20) & (uv[:, 1] < h - 20)
        idx = np.flatnonzero(inside)
        if len(idx) == 0:
            continue
        centre = np.array(cam["projection_center_world_m"])
        vis = idx[~_occluded(centre, cand[idx], tris)]
        for i in vis:
            seen[i].append((cam["name"], float(uv[i, 0]), float(uv[i, 1])))
    good = [i for i, s in enumerate(seen) if len(s) >= 3]
    if len(good) < 3:
        return 0
    chosen = [good[int(np.argmax([len(seen[i]) for i in good]))]]
    while len(chosen) < min(n_gcps, len(good)):  # farthest-point sampling: spread them
        dist = np.min(np.linalg.norm(cand[good][:, None, :] - cand[chosen][None], axis=2), axis=1)
        chosen.append(good[int(np.argmax(dist))])
    e0, n0, h0 = meta["frame"]["origin_projected_m"]
    to_wgs = pyproj.Transformer.from_crs(
        f"EPSG:{meta['frame']['epsg']}", "EPSG:4326", always_xy=True
    )
    rows = []
    for k, i in enumerate(chosen):
        x, y, z = cand[i]
        lon, lat = to_wgs.transform(x + e0, y + n0)
        for name, u, v in seen[i]:
            du, dv = rng.normal(scale=click_px, size=2)
            rows.append(
                {
                    "name": f"GCP{k + 1}",
                    "lat": lat,
                    "lon": lon,
                    "alt": z + h0,
                    "image": name,
                    "x_px": u + du,
                    "y_px": v + dv,
                }
            )
    pd.DataFrame(rows).to_csv(out_csv, index=False, float_format="%.10g")
    return len(chosen)


def score_synthetic(stage_dir: Path, upload: Path) -> dict:
    """Georeferenced camera centres against the true ones, both in the CRS (metres)."""
    import pycolmap

    meta = json.loads((upload / "_truth" / "truth.json").read_text())
    origin_true = np.array(meta["frame"]["origin_projected_m"])
    truth = {c["name"]: c for c in json.loads((upload / "_truth" / "cameras.json").read_text())}
    model = load_sparse_model(stage_dir)
    if not model.georeferenced:
        return {"georeferenced": False}
    origin = np.array(model.georeference.origin_crs_m)
    centres = model.camera_centres_local()
    names = sorted(centres)
    ours = np.array([centres[n] + origin for n in names]) - origin_true
    true = np.array([truth[n]["projection_center_world_m"] for n in names])
    err = np.linalg.norm(ours - true, axis=1)
    sim = pycolmap.estimate_sim3d(ours, true)
    # tilt: the true up direction, seen by each camera, in the model's frame
    z = np.array([0.0, 0.0, 1.0])
    by_name = {im.name: im for im in model.reconstruction.images.values()}
    ups = []
    for n in names:
        r_model = by_name[n].cam_from_world().rotation.matrix()
        r_true = np.array(truth[n]["cam_from_world"]["rotation_matrix"]).reshape(3, 3)
        ups.append(r_model.T @ (r_true @ z))
    up = np.mean(ups, axis=0)
    tilt = float(np.degrees(np.arccos(np.clip(up @ z / np.linalg.norm(up), -1.0, 1.0))))
    lev = model.georeference.levelling or {}
    return {
        "georeferenced": True,
        "scale_error_pct": 100 * abs(1.0 / float(sim.scale) - 1.0),
        "median_centre_error_m": float(np.median(err)),
        "max_centre_error_m": float(np.max(err)),
        "tilt_error_deg": tilt,
        "levelled": bool(lev.get("applied")),
        "gps_error_model": (model.georeference.gps or {}).get("error_model"),
    }


def count_false_pairs(db_path: Path, upload: Path, *, max_error_px: float = 4.0) -> str:
    """Verified pairs whose inliers mostly violate the TRUE epipolar geometry ("k/n").

    A diagnostic of the input, not of the pipeline: repeated texture makes SIFT match one
    element to another, and such pairs pass two-view verification.
    """
    import pycolmap

    truth = {c["name"]: c for c in json.loads((upload / "_truth" / "cameras.json").read_text())}
    db = pycolmap.Database.open(db_path)
    try:
        images = {im.image_id: im.name for im in db.read_all_images()}
        cam = db.read_all_cameras()[0]
        focal = float(np.mean([cam.focal_length_x, cam.focal_length_y]))
        pair_ids, geoms = db.read_two_view_geometries()
        false = total = 0
        for pair_id, geom in zip(pair_ids, geoms, strict=True):
            m = geom.inlier_matches
            if len(m) < 15:
                continue
            a, b = pycolmap.pair_id_to_image_pair(pair_id)
            pa = truth[images[a]]["cam_from_world"]
            pb = truth[images[b]]["cam_from_world"]
            ra, ta = np.array(pa["rotation_matrix"]).reshape(3, 3), np.array(pa["translation"])
            rb, tb = np.array(pb["rotation_matrix"]).reshape(3, 3), np.array(pb["translation"])
            r = rb @ ra.T
            t = tb - r @ ta
            e = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ r
            xa = cam.cam_from_img(db.read_keypoints(a)[m[:, 0], :2])
            xb = cam.cam_from_img(db.read_keypoints(b)[m[:, 1], :2])
            xa = np.column_stack([xa, np.ones(len(xa))])
            xb = np.column_stack([xb, np.ones(len(xb))])
            ex, etx = xa @ e.T, xb @ e
            num = np.sum(xb * ex, axis=1) ** 2
            den = ex[:, 0] ** 2 + ex[:, 1] ** 2 + etx[:, 0] ** 2 + etx[:, 1] ** 2
            sampson_px = np.sqrt(num / np.maximum(den, 1e-30)) * focal
            total += 1
            false += int(np.mean(sampson_px < max_error_px) < 0.5)
        return f"{false}/{total}"
    finally:
        db.close()


def bench_synthetic(
    config: SparseConfig,
    rows: list[dict],
    sizes: list[int],
    *,
    with_gcps: bool = True,
    default_only: bool = False,
) -> None:
    try:
        from bridge_pipeline.synthetic import generate, sample_config
    except ImportError as exc:  # the generator is optional for this bench
        rows.append({"set": "synthetic", "error": f"bridge_pipeline.synthetic unavailable: {exc}"})
        return
    from bridge_pipeline.core.landing import read_flight_json
    from bridge_pipeline.images import build_catalogue

    landing = Path(tempfile.mkdtemp(prefix="bench_sparse_landing_"))
    times: dict[int, float] = {}
    for n in sizes:
        print(f"... synthetic: generating {n} images", flush=True)
        cfg = sample_config(bridge_id=f"BENCH-{n:04d}", dates=("2025-09-16",), n_images=n)
        try:
            upload = generate(cfg, landing)[0]
        except Exception as exc:  # the generator is another team's moving code
            rows.append({"set": f"synthetic-{n}", "error": f"generator failed: {exc!r}"})
            continue
        names = sorted(p.name for p in upload.iterdir() if p.suffix.lower() == ".jpg")
        catalogue = build_catalogue(upload, names).catalogue
        flight = read_flight_json(upload / "flight.json")
        variants = [("GPS", None)]
        if n == sizes[0] and not default_only:
            # side by side: without the gimbal levelling, and with the GPS
            # errors taken as independent (weighted least squares)
            variants.append(("GPS, independent errors", None))
            variants.append(("GPS, not levelled", None))
        if with_gcps and n == sizes[0] and not default_only:
            gcps = upload.parent / f"gcps-{n}.csv"
            if make_gcps_csv(upload, gcps):
                variants.append(("GPS + GCPs", gcps))
        for label, gcps_csv in variants:
            print(f"... synthetic {n}: {label}", flush=True)
            try:
                cfg_row = config.replace(
                    level_with_gimbal=label != "GPS, not levelled",
                    gps_noise=config.gps_noise.replace(
                        correlated=label != "GPS, independent errors"
                    ),
                )
                result, out, secs = run_row(
                    upload, names, cfg_row, gps=catalogue, flight=flight, gcps_csv=gcps_csv
                )
            except ReconstructionError as exc:
                rows.append({"set": f"synthetic-{n}", "variant": label, "error": str(exc)})
                continue
            if label == "GPS":
                times[n] = result.timings_s["cpu_total_s"]
            rows.append(
                {
                    "set": f"synthetic-{n}",
                    "variant": label,
                    "registered": f"{result.n_registered}/{result.n_images}",
                    **score_synthetic(out, upload),
                    "false_pairs": count_false_pairs(out / "database.db", upload),
                    "gps_rms_h_m": result.gps_rms_horizontal_m,
                    "gps_rms_v_m": result.gps_rms_vertical_m,
                    "gps_outliers": result.gps_n_outliers,
                    "roll_uncertainty_deg": result.tilt_uncertainty_deg,
                    "gcp_rms_h_m": result.gcp_rms_horizontal_m,
                    "gcp_rms_v_m": result.gcp_rms_vertical_m,
                    "mean_reproj_px": result.mean_reprojection_error_px,
                    "mapper": result.mapper,
                    "pairing": result.pairing,
                    "time_s": secs,
                    "cpu_s": result.timings_s.get("cpu_total_s"),
                    "features_s": result.timings_s.get("features_s"),
                    "matching_s": result.timings_s.get("matching_s"),
                    "mapping_s": result.timings_s.get("mapping_s"),
                }
            )
            shutil.rmtree(out, ignore_errors=True)
    if len(times) == 2:
        a, b = sorted(times)
        rows.append(
            {
                "set": f"synthetic {a} vs {b}",
                "variant": "CPU-time ratio (GPS pairing)",
                "cpu_s": times[b] / times[a],
            }
        )
    shutil.rmtree(landing, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--only", default="fountain,entry,lund,synthetic", help="comma-separated row groups"
    )
    ap.add_argument("--max-image-size", type=int, default=SparseConfig().max_image_size_px)
    ap.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    ap.add_argument(
        "--synthetic-sizes",
        default="30,60",
        help="images per synthetic flight: N,2N (the cost ratio is reported)",
    )
    ap.add_argument("--no-gcps", action="store_true", help="synthetic: skip the GCP row")
    ap.add_argument(
        "--default-only",
        action="store_true",
        help="synthetic: only the default GPS row per size (e.g. for the cost ratio)",
    )
    ap.add_argument(
        "--variants",
        default="",
        help="Strecha variants: defaults,known-K,known-K-fixed (default all)",
    )
    args = ap.parse_args()
    data = shared_data()
    if not data.is_dir():
        print(
            f"third-party evaluation data not found at {data}; set BRIDGE_PIPELINE_SHARED_DATA "
            "to its folder (see the project README)",
            file=sys.stderr,
        )
        return 2
    config = SparseConfig(name="bench", max_image_size_px=args.max_image_size)
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    rows: list[dict] = Rows()
    variants = {v.strip() for v in args.variants.split(",") if v.strip()} or None
    if "fountain" in only:
        bench_strecha("fountain-P11", config, rows, variants)
    if "entry" in only:
        bench_strecha("entry-P10", config, rows, variants)
    if "lund" in only:
        bench_lund(config, rows)
    if "synthetic" in only:
        sizes = [int(v) for v in args.synthetic_sizes.split(",")]
        bench_synthetic(
            config, rows, sizes, with_gcps=not args.no_gcps, default_only=args.default_only
        )
    print(f"\nsparse reconstruction, max_image_size_px={config.max_image_size_px}")
    print_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
