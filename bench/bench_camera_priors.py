"""Benchmark: the focal length and heights of nadir-only flights whose EXIF is wrong.

Generated mapping surveys (``bridge_pipeline.synthetic``, ``bridge=False``, camera
straight down, ``flight.json`` without intrinsics) whose EXIF focal length is off by
``--errors`` (fractions); each flown for every ``--seeds``. Each row is one ``run_sparse``
(as the asset makes it) with the stage's defaults (self-calibration from the EXIF prior,
the nadir height treatment of ``refocus.py``), and once more with the focal length held
at the EXIF prior (``refine_focal_length=False``: a site where self-calibration cannot
move it, e.g. flat ground), where only the heights can correct it.

Columns: the EXIF prior's error, the final focal length's error against the truth (%),
whether the height correction ran, the camera heights against RelativeAltitude (ratio),
and the vertical offset of the camera centres from the true ones (median, metres; GPS
alone, so it carries the flight's GPS height bias, drawn with 2.5 m sigma).

    .venv/bin/python bench/bench_camera_priors.py [--seeds 11,12] [--errors 0.05,-0.05]
        [--images 16] [--width 1024] [--height 768] [--json rows.json] [--markdown t.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchtable import markdown_table, print_table  # noqa: E402

from bridge_pipeline.images import read_image_info  # noqa: E402
from bridge_pipeline.reconstruction import (  # noqa: E402
    SPARSE_PRESETS,
    ReconstructionError,
    load_sparse_model,
    run_sparse,
    wgs84_to_crs,
)
from bridge_pipeline.reconstruction.crs import choose_crs  # noqa: E402
from bridge_pipeline.synthetic import SynthConfig, generate  # noqa: E402


def _vertical_offset_m(stage: Path, upload: Path) -> float:
    """Median height of the model's camera centres above the true ones (metres)."""
    model = load_sparse_model(stage)
    origin = np.array(model.georeference.origin_crs_m)
    centres = model.camera_centres_local()
    truth = json.loads((upload / "_truth" / "cameras.json").read_text())
    flight = json.loads((upload / "flight.json").read_text())
    first = truth[0]["gps_true"]
    crs = choose_crs(flight, first["lat_deg"], first["lon_deg"])
    dz = []
    for cam in truth:
        if cam["name"] not in centres:
            continue
        g = cam["gps_true"]
        xyz = wgs84_to_crs([g["lat_deg"]], [g["lon_deg"]], [g["height_m"]], crs)[0]
        dz.append(centres[cam["name"]][2] + origin[2] - xyz[2])
    return float(np.median(dz))


def one_row(upload: Path, config, label: str) -> dict:
    names = sorted(p.name for p in upload.glob("*.JPG"))
    catalogue = pd.DataFrame([{**read_image_info(upload / n).as_row(), "file": n} for n in names])
    flight = json.loads((upload / "flight.json").read_text())
    true_f = json.loads((upload / "_truth" / "truth.json").read_text())["camera"]["focal_length_px"]
    with tempfile.TemporaryDirectory(prefix="bench_priors_") as tmp:
        stage = Path(tmp) / "sparse"
        try:
            result = run_sparse(upload, names, stage, config, gps=catalogue, flight=flight)
        except ReconstructionError as exc:
            return {"run": label, "error": str(exc)}
        prior = result.camera_priors[0]
        fc = result.focal_correction or {}
        h = result.heights or {}
        return {
            "run": label,
            "registered": f"{result.n_registered}/{result.n_images}",
            "prior_err_pct": 100 * (prior["prior_focal_px"] / true_f - 1),
            "focal_err_pct": 100 * (result.cameras[0]["params"][0] / true_f - 1),
            "corrected": bool(fc.get("applied")),
            "height_ratio": h.get("ratio"),
            "vertical_offset_m": _vertical_offset_m(stage, upload),
            "cpu_s": result.timings_s.get("cpu_total_s"),
        }


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", default="11,12")
    ap.add_argument("--errors", default="0.05,-0.05", help="EXIF focal errors (fractions)")
    ap.add_argument("--images", type=int, default=16)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--height", type=int, default=768)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args()
    rows = []
    default = SPARSE_PRESETS["default"]
    held = dataclasses.replace(default, name="held-at-exif", refine_focal_length=False)
    with tempfile.TemporaryDirectory(prefix="bench_priors_landing_") as landing:
        for seed in (int(s) for s in args.seeds.split(",")):
            for err in (float(e) for e in args.errors.split(",")):
                cfg = SynthConfig(
                    bridge_id=f"NADIR-{seed}",
                    dates=("2025-06-01",),
                    seed=seed,
                    bridge=False,
                    survey_pitch_deg=-90.0,
                    exif_focal_error=err,
                    calibration_in_flight_json=False,
                    n_images=args.images,
                    width_px=args.width,
                    height_px=args.height,
                )
                upload = generate(cfg, Path(landing) / f"e{err:+.2f}")[0]
                for config, label in ((default, "default"), (held, "held at EXIF")):
                    print(f"... seed {seed}, EXIF {100 * err:+.0f} %: {label}", flush=True)
                    rows.append({"seed": seed, "exif_error_pct": 100 * err,
                                 **one_row(upload, config, label)})  # fmt: skip
                    if args.json:
                        args.json.write_text(json.dumps(rows, indent=1))
    print_table(rows)
    if args.markdown:
        args.markdown.write_text(markdown_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
