"""Benchmark: feature extraction size against accuracy and CPU cost of the sparse stage.

Each row is one call of ``run_sparse`` (as the asset makes it, pycolmap's SIFT on the
CPU) with ``max_image_size_px`` set to one of ``--sizes`` (the longer image side SIFT
sees; photos larger than it are downscaled first, as ODM's ``feature-quality`` levels
do: ultra = full size, high = 1/2, medium = 1/4, low = 1/8). On the real sets in
``../shared/data``:

- Strecha fountain-P11 and entry-P10 (3072x2048, no GPS, self-calibrated camera): camera
  centres against the ground truth after a similarity fit (mm), rotation error (deg) and
  the self-calibrated focal length against the true one (%).
- Sceaux castle (2832x2128, no GPS): registered images and the focal length against the
  given K (%).
- OpenSfM lund (1024x768, phone GPS): registered images and the GPS residual RMS.

Cost columns: wall seconds of features and of matching, and CPU seconds of all threads
per photo for the whole stage (``cpu_total_s`` / images; the issue's unit is core-seconds
per 12 MP photo: above the size limit a photo costs the same whatever its size).

    .venv/bin/python bench/bench_features.py [--sizes 1024,1600,2048,3200]
        [--only fountain,entry,sceaux,lund] [--json rows.json] [--markdown table.md]

Reads ``../shared/data`` (or ``$BRIDGE_PIPELINE_SHARED_DATA``); exits with a message when
it is absent. One reconstruction at a time (the stage's ``num_threads``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sparse import (
    read_strecha_camera,
    run_row,
    score_against_gt,
    shared_data,
)
from benchtable import markdown_table, print_table

from bridge_pipeline.reconstruction import ReconstructionError, SparseConfig


def _focal_error_pct(result, true_f: float) -> float:
    cam = result.cameras[0]
    return 100.0 * (float(cam["params"][0]) / true_f - 1.0)


def _cost(result) -> dict:
    t = result.timings_s
    return {
        "features_s": t.get("features_s"),
        "matching_s": t.get("matching_s"),
        "cpu_s_per_photo": t.get("cpu_total_s", 0.0) / max(result.n_images, 1),
    }


def row_strecha(scene: str, config: SparseConfig) -> dict:
    base = shared_data() / "sfm" / "strecha" / scene
    images_dir = base / "images"
    names = sorted(p.name for p in images_dir.glob("*.jpg"))
    gt = {n: read_strecha_camera(base / "gt_dense_cameras" / f"{n}.camera") for n in names}
    true_f = float(np.mean(next(iter(gt.values()))["K"][[0, 1], [0, 1]]))
    result, out, _ = run_row(images_dir, names, config, gps=None, flight={})
    try:
        score = score_against_gt(out, gt)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {
        "registered": f"{result.n_registered}/{result.n_images}",
        "centre_err_mm": score["median_centre_error_mm"],
        "rot_err_deg": score["median_rotation_error_deg"],
        "focal_err_pct": _focal_error_pct(result, true_f),
        **_cost(result),
    }


def row_sceaux(config: SparseConfig) -> dict:
    images_dir = shared_data() / "sfm" / "sceaux_castle" / "images"
    names = sorted(p.name for p in images_dir.glob("*.JPG"))
    k = np.loadtxt(images_dir / "K.txt")
    result, out, _ = run_row(images_dir, names, config, gps=None, flight={})
    shutil.rmtree(out, ignore_errors=True)
    return {
        "registered": f"{result.n_registered}/{result.n_images}",
        "focal_err_pct": _focal_error_pct(result, float(k[0, 0])),
        **_cost(result),
    }


def row_lund(config: SparseConfig) -> dict:
    import pandas as pd

    from bridge_pipeline.images import read_image_info

    images_dir = shared_data() / "gps" / "opensfm_lund" / "images"
    names = sorted(p.name for p in images_dir.glob("*.jpg"))
    infos = {n: read_image_info(images_dir / n) for n in names}
    gps = pd.DataFrame(
        [
            {
                "file": n,
                "gps_latitude": i.gps_latitude,
                "gps_longitude": i.gps_longitude,
                "gps_altitude_m": i.gps_altitude_m,
            }
            for n, i in infos.items()
        ]
    )
    result, out, _ = run_row(images_dir, names, config, gps=gps, flight={})
    shutil.rmtree(out, ignore_errors=True)
    return {
        "registered": f"{result.n_registered}/{result.n_images}",
        "gps_rms_h_m": result.gps_rms_horizontal_m,
        **_cost(result),
    }


SETS = {
    "fountain": lambda c: row_strecha("fountain-P11", c),
    "entry": lambda c: row_strecha("entry-P10", c),
    "sceaux": row_sceaux,
    "lund": row_lund,
}


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default="1024,1600,2048,3200", help="max_image_size_px values")
    ap.add_argument("--only", default=",".join(SETS), help="comma-separated sets")
    ap.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    ap.add_argument("--markdown", type=Path, help="also write the table as Markdown")
    args = ap.parse_args()
    if not shared_data().is_dir():
        print(
            f"third-party evaluation data not found at {shared_data()}; set "
            "BRIDGE_PIPELINE_SHARED_DATA to its folder (see the project README)",
            file=sys.stderr,
        )
        return 2
    sizes = [int(s) for s in args.sizes.split(",") if s]
    wanted = [s for s in args.only.split(",") if s]
    unknown = set(wanted) - set(SETS)
    if unknown:
        print(f"unknown sets {sorted(unknown)}; choose from {', '.join(SETS)}", file=sys.stderr)
        return 2
    rows = []
    for name in wanted:
        for size in sizes:
            config = SparseConfig(name=f"bench-{size}", max_image_size_px=size)
            print(f"... {name} at {size} px", flush=True)
            try:
                row = SETS[name](config)
            except ReconstructionError as exc:
                row = {"error": str(exc)}
            rows.append({"set": name, "max_image_size_px": size, **row})
            if args.json:
                args.json.write_text(json.dumps(rows, indent=1))
    print_table(rows)
    if args.markdown:
        args.markdown.write_text(markdown_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
