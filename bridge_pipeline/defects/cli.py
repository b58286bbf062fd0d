"""``bridge-pipeline detect`` and ``bridge-pipeline train-detector``.

``detect IMAGES_DIR --out DIR [--detector NAME] [--model FILE]`` writes one PNG mask per
photo (same file stem, 0 background, 255 defect) with a progress bar, for people who just
want masks; ``--table`` adds ``defects.parquet`` and ``--overlays`` outlined photos.

``train-detector --images DIR --masks DIR --out MODEL_FILE`` trains the default detector
on labelled photos (masks paired by file stem) and writes the model with a JSON sidecar
(``MODEL_FILE`` with suffix ``.json``) recording the data, the command and the scores;
``--synthetic N`` trains on N generated photos instead (how the shipped model is made).
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
import time
from pathlib import Path

from bridge_pipeline.core.atomic import write_text_atomic
from bridge_pipeline.core.landing import IMAGE_SUFFIXES

__all__ = ["register"]

log = logging.getLogger("bridge_pipeline.defects")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``detect`` and ``train-detector`` sub-commands."""
    from bridge_pipeline.defects.config import DETECTORS

    p = subparsers.add_parser(
        "detect",
        help="write a defect mask (PNG, 0/255) for every photo in a folder",
        description="Detect cracks and area defects; one PNG mask per photo, same stem.",
    )
    p.add_argument("images_dir", type=Path, metavar="IMAGES_DIR")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--detector", choices=DETECTORS, default="default")
    p.add_argument(
        "--model",
        type=Path,
        default=None,
        metavar="FILE",
        help="crack model of the default detector (default: the shipped one)",
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="crack probability threshold (default: the model's)",
    )
    p.add_argument(
        "--spalls", action="store_true", help="also flag spalls (heuristic, unvalidated)"
    )
    p.add_argument("--overlays", action="store_true", help="also write outlined photos")
    p.add_argument("--table", action="store_true", help="also write defects.parquet")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_detect)

    t = subparsers.add_parser(
        "train-detector",
        help="train the default crack detector on labelled photos",
        description="Train the two-stage pixel classifier; writes MODEL_FILE and "
        "MODEL_FILE.json (training data, command, scores).",
    )
    src = t.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", type=Path, metavar="DIR", help="labelled photos")
    src.add_argument(
        "--synthetic",
        type=int,
        metavar="N",
        help="train on N generated photos (licence-free; the shipped model)",
    )
    t.add_argument(
        "--masks", type=Path, metavar="DIR", help="crack masks, same file stems as the photos"
    )
    t.add_argument("--out", type=Path, required=True, metavar="MODEL_FILE")
    t.add_argument(
        "--flight-crops",
        type=Path,
        action="append",
        default=[],
        metavar="DATE_DIR",
        help="with --synthetic: also train on crops of a flight made by 'bridge-pipeline "
        "synth' (one date folder, with _truth/; repeatable)",
    )
    t.add_argument(
        "--crack-values",
        default=None,
        metavar="V[,V...]",
        help="mask values that mean crack (default: any nonzero; UAV75: 255)",
    )
    t.add_argument(
        "--val-images",
        type=Path,
        metavar="DIR",
        help="held-out photos to score the model on (recorded in the sidecar)",
    )
    t.add_argument("--val-masks", type=Path, metavar="DIR")
    t.add_argument("--data-note", default="", help="free text about the data and its licence")
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(func=_cmd_train)  # fmt: skip


def _list_images(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise FileNotFoundError(f"image folder not found: {folder}")
    paths = sorted(
        p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )
    if not paths:
        raise ValueError(f"no photos ({', '.join(sorted(IMAGE_SUFFIXES))}) in {folder}")
    return paths


def _cmd_detect(args: argparse.Namespace) -> int:
    import dataclasses

    from tqdm import tqdm

    from bridge_pipeline.defects.config import DetectorConfig
    from bridge_pipeline.defects.detect import cached_model, detect_defects
    from bridge_pipeline.defects.imageio import read_image
    from bridge_pipeline.defects.stage import (
        draw_overlay,
        write_defect_table,
        write_mask_png,
    )

    config = DetectorConfig(
        detector=args.detector, model_path=str(args.model) if args.model else None
    )
    config = dataclasses.replace(
        config,
        classifier=dataclasses.replace(config.classifier, threshold=args.threshold),
        spall=dataclasses.replace(config.spall, enabled=args.spalls),
    )
    paths = _list_images(args.images_dir)
    model = cached_model(config.resolved_model_path) if config.detector == "default" else None
    args.out.mkdir(parents=True, exist_ok=True)
    rows, failed = [], []
    t0 = time.perf_counter()
    bar = tqdm(paths, unit="photo", disable=args.no_progress, file=sys.stderr)
    for path in bar:
        bar.set_postfix_str(path.name, refresh=False)
        try:
            image = read_image(path)
        except ValueError as exc:
            failed.append(path.name)
            tqdm.write(f"skipped: {exc}", file=sys.stderr)
            continue
        det = detect_defects(image, config, name=path.stem, model=model)
        write_mask_png(args.out / f"{path.stem}.png", det.mask)
        if args.overlays:
            import cv2

            from bridge_pipeline.core.atomic import write_bytes_atomic

            ok, buf = cv2.imencode(".jpg", draw_overlay(image, det), [cv2.IMWRITE_JPEG_QUALITY, 90])
            if ok:
                write_bytes_atomic(args.out / f"{path.stem}_overlay.jpg", buf.tobytes())
        rows.extend(det.defects)
    if args.table:
        from bridge_pipeline.core.layout import DefectsLayout

        write_defect_table(DefectsLayout(args.out).table, rows)  # the stage's table, by name
    done = len(paths) - len(failed)
    print(
        f"{done} masks written to {args.out} ({len(rows)} defects, "
        f"{time.perf_counter() - t0:.1f} s)"
        + (f"; {len(failed)} unreadable photos skipped: {', '.join(failed[:5])}" if failed else "")
    )
    return 1 if failed else 0


def _cmd_train(args: argparse.Namespace) -> int:
    from bridge_pipeline.defects.model import (
        MODEL_FORMAT,
        MODEL_FORMAT_VERSION,
        file_sha256,
        save_model,
    )
    from bridge_pipeline.defects.train import (
        TrainingParams,
        find_pairs,
        load_training_pairs,
        train_crack_model,
    )

    crack_values = (
        tuple(int(v) for v in args.crack_values.split(",")) if args.crack_values else None
    )
    command = "bridge-pipeline " + shlex.join(sys.argv[1:]) if sys.argv else ""
    if args.synthetic is not None:
        from bridge_pipeline.defects.synthetic import synthetic_training_set

        if args.synthetic < 2:
            raise ValueError(f"--synthetic needs at least 2 photos, got {args.synthetic}")
        from bridge_pipeline.defects.synthetic import flight_crops

        pairs = synthetic_training_set(args.synthetic, seed=args.seed)
        crops = [c for d in args.flight_crops for c in flight_crops(d, seed=args.seed)]
        data = {
            "kind": "synthetic",
            "n_images": args.synthetic + len(crops),
            "generator": "bridge_pipeline.defects.synthetic.synthetic_training_set",
            "seed": args.seed,
            "licence": "generated by this project's own code (Apache-2.0); no third-party data",
        }
        if crops:
            data["flight_crops"] = {
                "generator": "bridge_pipeline.defects.synthetic.flight_crops",
                "flights": [str(d) for d in args.flight_crops],
                "n_crops": len(crops),
            }
        pairs = crops + pairs
    else:
        if args.flight_crops:
            raise ValueError("--flight-crops goes with --synthetic N")
        if args.masks is None:
            raise ValueError("--images needs --masks (a folder of masks with the same stems)")
        file_pairs = find_pairs(args.images, args.masks)
        pairs = load_training_pairs(file_pairs, crack_values)
        data = {
            "kind": "labelled photos",
            "images_dir": str(args.images),
            "masks_dir": str(args.masks),
            "n_images": len(pairs),
            "crack_values": list(crack_values) if crack_values else "nonzero",
        }
    if args.data_note:
        data["note"] = args.data_note
    t0 = time.perf_counter()
    model = train_crack_model(
        pairs,
        training=TrainingParams(seed=args.seed),
        info={"training_data": data, "command": command},
        progress=lambda d, n, m: log.info("training %d/%d: %s", d, n, m),
    )
    seconds = time.perf_counter() - t0
    scores = {}
    if args.val_images:
        if args.val_masks is None:
            raise ValueError("--val-images needs --val-masks")
        scores = score_model_on_folder(model, args.val_images, args.val_masks, crack_values)
    save_model(model, args.out)
    sidecar = {
        "model_file": args.out.name,
        "model_sha256": file_sha256(args.out),
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "training_data": data,
        "command": command,
        "training_seconds": round(seconds, 1),
        "threshold": model.threshold,
        "training_summary": {k: v for k, v in model.info.items() if k not in ("command",)},
        "held_out_scores": scores,
    }
    write_text_atomic(args.out.with_suffix(".json"), json.dumps(sidecar, indent=2) + "\n")
    print(f"model written to {args.out} (threshold {model.threshold}, {seconds:.0f} s)")
    if scores:
        for tol, s in scores["scores"].items():
            print(f"  held out, {tol}: P {s['precision']:.3f} R {s['recall']:.3f} F1 {s['f1']:.3f}")
    return 0


def score_model_on_folder(model, images_dir: Path, masks_dir: Path, crack_values) -> dict:
    """Score a crack model on labelled photos (2 and 5 px tolerance, summed)."""
    from bridge_pipeline.defects.config import DetectorConfig
    from bridge_pipeline.defects.detect import detect_defects
    from bridge_pipeline.defects.scoring import match_counts, summed_scores
    from bridge_pipeline.defects.train import find_pairs, load_training_pairs

    pairs = load_training_pairs(find_pairs(images_dir, masks_dir), crack_values)
    config = DetectorConfig()
    counts = [match_counts(detect_defects(g, config, model=model).mask, m) for g, m in pairs]
    total = summed_scores(counts)
    return {
        "images_dir": str(images_dir),
        "n_images": len(pairs),
        "scores": {
            f"{tol:g}px": {
                "precision": round(c.precision, 4),
                "recall": round(c.recall, 4),
                "f1": round(c.f1, 4),
            }
            for tol, c in total.items()
        },
    }
