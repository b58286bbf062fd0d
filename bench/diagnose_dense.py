"""Where the dense cloud misses the bridge, and why: a breakdown of a true-pose row of
``bench_dense.py``.

Reads what ``bench_dense.py --truth-poses --work-dir DIR`` left in
``DIR/synthetic-N/out-1`` (the dense stage run on the true poses, so the model frame is
the truth's world frame) and the flight's truth. For every sample of the bridge's true
surface (``surface_points.npz``) that at least two cameras see (in the frame, not
occluded), it finds the views that see it, the incidence angle of each view (from the
sample's normal) and whether that view's depth map holds the right depth there (within
2 GSD of the true depth). Printed:

- per surface (deck top, soffit, girder webs and bottoms, ...): the seen samples, the
  share the cleaned cloud covers within 2 GSD, and for the missed ones the share whose
  depth is right in no view, in one view (fusion needs two), in two or more (lost in
  fusion or cleaning);
- completeness by the incidence angle of each sample's second-best view: how much of
  the shortfall is surface the flight sees only at grazing angles.

    .venv/bin/python bench/diagnose_dense.py --work-dir /tmp/dense_bench [--size 30]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_dense import (  # noqa: E402
    _truth_scene,
    keep_two_best_incidences,
    synthetic_gsd_m,
    visible_from,
)
from benchtable import print_table  # noqa: E402

BANDS = (0.0, 45.0, 60.0, 70.0, 80.0, 90.01)


def surface_group(element_id: str, normal_z: float) -> str:
    """A name for the part of the bridge a truth sample lies on."""
    kind = element_id.split("-")[0]
    if kind == "deck":
        return "deck top" if normal_z > 0.5 else "deck soffit" if normal_z < -0.5 else "deck edge"
    if kind == "girder":
        return "girder bottom" if normal_z < -0.5 else "girder web"
    if kind == "pier":
        if "cap" in element_id:
            return "pier cap bottom" if normal_z < -0.5 else "pier cap"
        return "column"
    return kind


def per_view(out: Path, gt: np.ndarray, normals: np.ndarray, scene, gsd_m: float):
    """Per sample: views seeing it, views whose depth map is right there, and the
    incidence angle of its second-best view."""
    import pycolmap

    from bridge_pipeline.core.layout import DenseLayout
    from bridge_pipeline.dense import read_colmap_array

    rec = pycolmap.Reconstruction(out / "dense" / "sparse")
    n_seen = np.zeros(len(gt), int)
    n_right = np.zeros(len(gt), int)
    best = np.full((2, len(gt)), 90.0)
    for image_id in rec.reg_image_ids():
        im = rec.image(image_id)
        cam = rec.camera(im.camera_id)
        k = np.asarray(cam.calibration_matrix())
        pose = im.cam_from_world()
        r, t = np.asarray(pose.rotation.matrix()), np.asarray(pose.translation).reshape(3)
        path = DenseLayout(out / "dense").depth_map(im.name)
        depth = np.array(read_colmap_array(path)) if path.is_file() else None
        pc = gt @ r.T + t
        z = np.where(pc[:, 2] > 0.1, pc[:, 2], np.inf)
        u, v = k[0, 0] * pc[:, 0] / z + k[0, 2], k[1, 1] * pc[:, 1] / z + k[1, 2]
        idx = np.flatnonzero(
            np.isfinite(z) & (u >= 0) & (u < cam.width - 1) & (v >= 0) & (v < cam.height - 1)
        )
        vis, rays = visible_from(gt, idx, -r.T @ t, scene)
        seen = idx[vis]
        n_seen[seen] += 1
        keep_two_best_incidences(best, seen, rays[vis], normals)
        if depth is not None:
            got = depth[np.round(v[seen]).astype(int), np.round(u[seen]).astype(int)]
            right = (got > 0) & (np.abs(got - z[seen]) <= 2 * gsd_m)
            n_right[seen[right]] += 1
    return n_seen, n_right, best[1]


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--work-dir", type=Path, required=True, help="bench_dense.py's --work-dir")
    ap.add_argument("--size", type=int, default=30, help="images of the synthetic flight")
    args = ap.parse_args()
    import open3d as o3d
    import pycolmap

    from bridge_pipeline.dense import read_ply

    base = args.work_dir / f"synthetic-{args.size}"
    out = base / "out-1"
    uploads = sorted((base / "landing").glob("*/*/_truth"))
    if not (out / "cloud" / "cloud_local.ply").is_file() or not uploads:
        print(f"no true-pose row in {base}: run bench_dense.py --truth-poses first")
        return 2
    upload = uploads[0].parent
    urec = pycolmap.Reconstruction(out / "dense" / "sparse")
    focal = float(np.mean([c.focal_length_x for c in urec.cameras.values()]))
    scene = _truth_scene(upload)
    gsd = synthetic_gsd_m(upload, focal, scene)
    sample = np.load(upload / "_truth" / "surface_points.npz")
    gt, normals = sample["xyz_world_m"], sample["normal_world"].astype(float)
    elements = sample["element_ids"][sample["element_index"]]
    groups = np.array([surface_group(str(e), n[2]) for e, n in zip(elements, normals, strict=True)])
    xyz, _, _ = read_ply(out / "cloud" / "cloud_local.ply")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    near = np.asarray(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(gt)).compute_point_cloud_distance(cloud)
    )
    n_seen, n_right, second = per_view(out, gt, normals, scene, gsd)
    seen = (sample["class_code"] == 17) & (n_seen >= 2)
    missed = seen & (near > 2 * gsd)
    rows = []
    for name in [*sorted(set(groups[seen])), "all"]:
        m = seen & ((groups == name) if name != "all" else True)
        x = missed & m
        rows.append(
            {
                "surface": name,
                "seen_samples": int(m.sum()),
                "complete_pct": 100 * float(np.mean(~missed[m])),
                "views_seeing": float(n_seen[m].mean()),
                "missed_right_in_0_pct": 100 * float(np.mean(n_right[x] == 0)) if x.any() else 0,
                "missed_right_in_1_pct": 100 * float(np.mean(n_right[x] == 1)) if x.any() else 0,
                "missed_right_in_2+_pct": 100 * float(np.mean(n_right[x] >= 2)) if x.any() else 0,
            }
        )
    print(f"synthetic-{args.size}, true poses: GSD {1000 * gsd:.1f} mm; bridge surface seen")
    print_table(rows)
    bands = []
    for lo, hi in itertools.pairwise(BANDS):
        m = seen & (second >= lo) & (second < hi)
        bands.append(
            {
                "second_best_incidence_deg": f"{lo:.0f}-{min(hi, 90):.0f}",
                "share_of_seen_pct": 100 * float(m.sum() / seen.sum()),
                "complete_pct": 100 * float(np.mean(~missed[m])) if m.any() else 0.0,
            }
        )
    print("\nby the incidence angle of each sample's second-best view")
    print_table(bands)
    print(json.dumps({"rows": rows, "bands": bands}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
