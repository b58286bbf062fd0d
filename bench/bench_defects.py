"""Benchmark of the crack detectors on real labelled photos (issue 7's floors).

Prints precision / recall / F1 at 2 and 5 px tolerance (counts summed over each split,
as ../shared/data/README.md prescribes) for the ``report`` detector and the default
detector side by side, and seconds per 12 MP photo.

Splits (a detector is never scored on images it was trained on):

- CrackForest: train on 001-072, test on 073-118 (the 72/46 split used by DeepCrack-style
  papers; only 001-118 have masks).
- UAV75: train on ``train`` (50), test on ``val`` (10); crack = label 255, planking (204)
  is background.

The default detector is trained per dataset at bench time (models go to ``--models-dir``,
never into the package). The shipped model (trained on synthetic photos only) is scored
on both test splits too. The 12 MP photo is 8 x 6 tiles of the UAV75 val photos
(4096 x 3072 px).

Usage::

    .venv/bin/python bench/bench_defects.py [--models-dir DIR] [--retrain] [--skip-report]
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bridge_pipeline.defects import DetectorConfig, detect_defects, load_model, save_model  # noqa: E402
from bridge_pipeline.defects.classifier import crack_probability  # noqa: E402
from bridge_pipeline.defects.scoring import match_counts, summed_scores  # noqa: E402
from bridge_pipeline.defects.train import train_crack_model  # noqa: E402

DATA = Path(os.environ.get("BRIDGE_PIPELINE_SHARED_DATA", ROOT.parent / "shared" / "data"))
CFD = DATA / "cracks" / "crackforest"
UAV = DATA / "cracks" / "uav75"


def crackforest(ids):
    out = []
    for i in ids:
        img = cv2.imread(str(CFD / "image" / f"{i:03d}.jpg"), cv2.IMREAD_UNCHANGED)
        lab = cv2.imread(str(CFD / "masks_png" / f"{i:03d}.png"), cv2.IMREAD_UNCHANGED)
        out.append((f"{i:03d}", img, lab > 127))
    return out


def uav75(split):
    out = []
    for f in sorted(glob.glob(str(UAV / f"{split}_img" / "*.jpg"))):
        name = Path(f).stem
        img = cv2.imread(f, cv2.IMREAD_UNCHANGED)
        lab = cv2.imread(str(UAV / f"{split}_lab" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        out.append((name, img, lab[:, :, 2] == 255))
    return out


def score(config, data, model=None):
    counts = [
        match_counts(detect_defects(img, config, model=model).mask, lab) for _, img, lab in data
    ]
    return summed_scores(counts)


def get_model(name, train, models_dir: Path, retrain: bool):
    path = models_dir / f"{name}.npz"
    if path.is_file() and not retrain:
        try:
            return load_model(path), 0.0
        except ValueError as exc:
            print(f"  ({path} unusable: {exc}; retraining)")
    t0 = time.perf_counter()
    model = train_crack_model(
        [(img, lab) for _, img, lab in train],
        info={"training_data": f"bench: {name}", "command": "bench/bench_defects.py"},
    )
    seconds = time.perf_counter() - t0
    save_model(model, path)
    return model, seconds


def fmt(s):
    return f"{s.precision:5.3f} {s.recall:5.3f} {s.f1:5.3f}"


def tiled_12mp() -> np.ndarray:
    tiles = [img for _, img, _ in uav75("val")]
    rows = [np.hstack([tiles[(r * 8 + c) % len(tiles)] for c in range(8)]) for r in range(6)]
    return np.ascontiguousarray(np.vstack(rows))


def write_sidecar_scores(results) -> None:
    from bridge_pipeline.core.atomic import write_text_atomic
    from bridge_pipeline.defects.model import DEFAULT_MODEL_PATH

    path = DEFAULT_MODEL_PATH.with_suffix(".json")
    side = json.loads(path.read_text())
    evaluation = {}
    last = None
    for name, det, s in results:
        det = det.strip()
        if det.startswith("default (shipped"):
            last = "default (spall flagger off)"
        elif det.startswith("same") and last:
            last = "with spall flagger"
        else:
            last = None
            continue
        evaluation.setdefault(name, {})[last] = {
            f"{tol:g}px": {"precision": round(c.precision, 4), "recall": round(c.recall, 4),
                           "f1": round(c.f1, 4)}
            for tol, c in s.items()
        }  # fmt: skip
    side["evaluation"] = {
        "command": "bench/bench_defects.py --update-sidecar",
        "note": "third-party photos used for evaluation only; the model never saw them",
        "scores": evaluation,
    }
    write_text_atomic(path, json.dumps(side, indent=2) + "\n")
    print(f"scores written to {path}")


def print_table(results) -> None:
    print(
        f"{'test split':22s} {'detector':32s} {'2 px: P     R     F1':22s}   5 px: P     R     F1"
    )
    for name, det, s in results:
        print(f"{name:22s} {det:32s} {fmt(s[2.0])}   {fmt(s[5.0])}")
    print()


def timed(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def stage_throughput(big: np.ndarray, n_photos: int) -> None:
    """The stage as the asset runs it: ``n_photos`` 12 MP JPEGs read, detected, masks,
    overlays and the table written; wall seconds per photo with 1 and 2 workers."""
    from bridge_pipeline.core.workers import RELEASE_MEMORY_ENV
    from bridge_pipeline.defects import process_images

    with tempfile.TemporaryDirectory(prefix="bench_defects_stage_") as tmp:
        paths = []
        for i in range(n_photos):
            # a different crop order per photo, so no two inputs are identical
            photo = np.roll(big, shift=(i * 389, i * 577), axis=(0, 1))
            paths.append(Path(tmp) / f"P{i:03d}.jpg")
            cv2.imwrite(str(paths[-1]), photo, [cv2.IMWRITE_JPEG_QUALITY, 92])
        print(
            f"stage (process_images) on {n_photos} photos of {big.shape[1]}x{big.shape[0]} "
            "(wall time including worker start, JPEG decoding, masks, overlays, table):"
        )
        # 1 worker runs in this process (no worker setup); 2 workers with glibc's default
        # and with freed memory kept (core.workers.keep_freed_memory), side by side and
        # alternating (the machine's speed drifts)
        runs = [(1, False), (2, True), (2, False), (2, True), (2, False)]
        for i, (workers, release) in enumerate(runs):
            env = os.environ.copy()
            if release:
                os.environ[RELEASE_MEMORY_ENV] = "1"
            t0 = time.perf_counter()
            try:
                process_images(paths, Path(tmp) / f"out{i}", workers=workers)
            finally:
                os.environ.clear()
                os.environ.update(env)
            wall = time.perf_counter() - t0
            how = (
                "in this process"
                if workers == 1
                else "freed memory released (glibc default)"
                if release
                else "freed memory kept (default)"
            )
            print(
                f"  {workers} worker(s), {how:38s}: {wall:6.1f} s, {wall / n_photos:5.2f} s/photo"
            )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--models-dir", type=Path, default=Path(tempfile.gettempdir()) / "bp-bench-defects"
    )
    ap.add_argument("--retrain", action="store_true", help="train even if a model is cached")
    ap.add_argument("--skip-report", action="store_true", help="skip the slow report detector")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (median)")
    ap.add_argument("--timing-only", action="store_true", help="only the 12 MP timings")
    ap.add_argument("--stage-photos", type=int, default=16, help="photos in the stage timing")
    ap.add_argument(
        "--update-sidecar",
        action="store_true",
        help="write the shipped model's measured scores into models/default.json",
    )
    args = ap.parse_args(argv)
    if not (CFD.is_dir() and UAV.is_dir()):
        print(
            f"evaluation data not found under {DATA / 'cracks'} (expected crackforest/ and "
            "uav75/); set BRIDGE_PIPELINE_SHARED_DATA to the shared data folder",
            file=sys.stderr,
        )
        return 2
    args.models_dir.mkdir(parents=True, exist_ok=True)
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.1f}")
    sets = {
        "CrackForest 073-118": (crackforest(range(1, 73)), crackforest(range(73, 119))),
        "UAV75 val": (uav75("train"), uav75("val")),
    }
    shipped = load_model()
    report_cfg = DetectorConfig(detector="report")
    default_cfg = DetectorConfig()
    with_spalls = dataclasses.replace(
        default_cfg, spall=dataclasses.replace(default_cfg.spall, enabled=True)
    )
    results = []
    for name, (train, test) in [] if args.timing_only else sets.items():
        key = "crackforest" if name.startswith("Crack") else "uav75"
        model, secs = get_model(key, train, args.models_dir, args.retrain)
        if secs:
            print(f"  trained {key} model on {len(train)} photos in {secs:.0f} s")
        if not args.skip_report:
            results.append((name, "report", score(report_cfg, test)))
        results.append((name, f"default ({key}-trained)", score(default_cfg, test, model)))
        results.append((name, "  same + spall flagger", score(with_spalls, test, model)))
        results.append((name, "default (shipped, synthetic)", score(default_cfg, test, shipped)))
        results.append((name, "  same + spall flagger", score(with_spalls, test, shipped)))
    print()
    if results:
        print_table(results)
    if args.update_sidecar and results:
        write_sidecar_scores(results)
    big = tiled_12mp()
    gray = cv2.cvtColor(big, cv2.COLOR_BGR2GRAY)
    print(
        f"time per photo, {big.shape[1]}x{big.shape[0]} px ({big.size / 3e6:.1f} MP), "
        f"median of {args.repeats} (min):"
    )
    uav_model, _ = get_model("uav75", sets["UAV75 val"][0], args.models_dir, False)
    for label, model in (("shipped", shipped), ("uav75-trained", uav_model)):
        med, low = timed(lambda m=model: crack_probability(gray, m), args.repeats)
        print(f"  default ({label}) crack probability only : {med:6.2f} s ({low:.2f})")
        med, low = timed(lambda m=model: detect_defects(big, default_cfg, model=m), args.repeats)
        print(f"  default ({label}) full detect_defects    : {med:6.2f} s ({low:.2f})")
    if not args.skip_report:
        med, low = timed(lambda: detect_defects(big, report_cfg), 1)
        print(f"  report, full detect_defects               : {med:6.2f} s")
    stage_throughput(big, args.stage_photos)
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
