"""Benchmark of crack-growth detection on a synthetic two-date flight with known growth.

Generates (or reuses) a two-date synthetic flight, runs the defect stage on both dates,
then the growth stage with each alignment model (homography, affine) and each response
(``mask``, optionally ``probability`` and ``blackhat``), and scores every aligned pair
against the truth, printing one table::

    .venv/bin/python bench/bench_growth.py                      # close flight, true poses
    .venv/bin/python bench/bench_growth.py --responses mask,probability,blackhat
    .venv/bin/python bench/bench_growth.py --sparse             # also real SfM poses

Figures (pooled over the aligned pairs):

- ``resid_px``: median of the pairs' median inlier residuals (what the stage reports).
- ``true_err_px``: median transfer error of the fitted transform at the current date's
  crack points, measured with the true poses (a point seen in both photos, projected
  into each, the previous pixel mapped by the transform).
- ``recall``: grown crack length (tips that grew and new cracks, projected with the true
  pose, visible, inside the compared region) within ``--tol`` px of the growth mask.
- ``false``: growth-mask skeleton length farther than ``--tol`` px from any grown crack,
  as a fraction of the growth-mask skeleton length.
- ``det_recall``: the same recall for the current defect mask (the ceiling the detector
  sets), ``coverage``: grown length inside the compared region over grown length in the
  paired photos.
- ``recall_by_width``, ``det_recall_by_width``: ``recall`` and ``det_recall`` by the
  grown part's opening (the truth width at the current date, mm) in the bands of
  :data:`WIDTH_BANDS_MM` (< 0.2, 0.2-0.3, 0.3-0.5, 0.5-1, >= 1 mm), ``/``-separated;
  ``grown_px_by_width`` how many grown pixels (inside the compared region) each band has.

The true-pose rows write the synthetic truth cameras (and labelled surface points as
sparse points) as sparse stage folders, the previous one with a shifted local origin;
``--sparse`` adds rows with the real reconstruction (``run_sparse``, minutes per date).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from bench_mapping import truth_defect_stage  # noqa: E402
from growth_truth import (  # noqa: E402
    camera_projector,
    densify,
    grown_polylines_world,
    read_records,
    truth_growth_widths,
    truth_sparse_stage,
)

DATES = ("2025-09-16", "2026-09-15")
# openings (mm) by which recall is broken down: [lo, hi)
WIDTH_BANDS_MM = ((0.0, 0.2), (0.2, 0.3), (0.3, 0.5), (0.5, 1.0), (1.0, float("inf")))


def _cams(upload: Path) -> dict:
    return {c["name"]: c for c in read_records(upload / "_truth" / "cameras.json")}


def score_run(out_dir: Path, prev_up: Path, cur_up: Path, cur_defects: Path, tol: int) -> dict:
    """Score one growth run against the truth (see the module doc)."""
    pairs = pq.read_table(out_dir / "pairs.parquet").to_pylist()
    d_prev = read_records(prev_up / "_truth" / "defects.json")
    d_cur = read_records(cur_up / "_truth" / "defects.json")
    grown = grown_polylines_world(d_prev, d_cur, with_widths=True)
    mvals = {d["defect_id"]: d["mask_value"] for d in d_cur}
    proj_cur, proj_prev = camera_projector(cur_up), camera_projector(prev_up)
    cracks = [densify(np.asarray(p, float), 0.01) for d in d_cur if d["kind"] == "crack"
              for p in d["polylines_world_m"]]  # fmt: skip
    crack_xyz = np.concatenate(cracks) if cracks else np.zeros((0, 3))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * tol + 1, 2 * tol + 1))
    tot = {"gt": 0, "hit": 0, "det_hit": 0, "gt_paired": 0, "skel": 0, "false": 0}
    nb = len(WIDTH_BANDS_MM)
    band_gt, band_hit, band_det = np.zeros(nb, int), np.zeros(nb, int), np.zeros(nb, int)
    errs, resid = [], []
    from bridge_pipeline.defects.measure import skeletonize

    for row in pairs:
        if row["previous_image"] is None:
            continue
        name = row["current_image"]
        stem = Path(name).stem
        tmask = cv2.imread(str(cur_up / "_truth" / "masks" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
        gt_w = truth_growth_widths(grown, mvals, proj_cur[name], tmask, tmask.shape)
        gt = gt_w > 0
        tot["gt_paired"] += int(gt.sum())
        if row["status"] != "aligned":
            continue
        resid.append(row["residual_px_median"])
        comp = cv2.imread(str(out_dir / "compared" / f"{stem}.png"), 0) > 0
        det = cv2.imread(str(out_dir / "masks" / f"{stem}.png"), 0) == 255  # crack growth
        cur_def = cv2.imread(str(cur_defects / "masks" / f"{stem}.png"), 0) > 0
        gt_in = gt & comp
        tot["gt"] += int(gt_in.sum())
        hit = gt_in & (cv2.dilate(det.view(np.uint8), k) > 0)
        det_hit = gt_in & (cv2.dilate(cur_def.view(np.uint8), k) > 0)
        tot["hit"] += int(hit.sum())
        tot["det_hit"] += int(det_hit.sum())
        for b, (lo, hi) in enumerate(WIDTH_BANDS_MM):
            band = (gt_w >= lo) & (gt_w < hi)
            band_gt[b] += int((gt_in & band).sum())
            band_hit[b] += int((hit & band).sum())
            band_det[b] += int((det_hit & band).sum())
        skel = skeletonize(det).astype(bool) if det.any() else det
        near_gt = cv2.dilate(gt.view(np.uint8), k) > 0
        tot["skel"] += int(skel.sum())
        tot["false"] += int((skel & ~near_gt).sum())
        # true transfer error at crack points seen in both photos, inside the compared region
        uv_c, in_c = proj_cur[name](crack_xyz)
        uv_p, in_p = proj_prev[row["previous_image"]](crack_xyz)
        ok = in_c & in_p
        if ok.any():
            pmask = cv2.imread(
                str(prev_up / "_truth" / "masks" / f"{Path(row['previous_image']).stem}.png"),
                cv2.IMREAD_UNCHANGED,
            )
            pc = np.floor(uv_c[ok]).astype(int)
            pp = np.floor(uv_p[ok]).astype(int)
            # seen in both photos (a crack pixel in both truth masks), inside the compared region
            keep = comp[pc[:, 1], pc[:, 0]] & (tmask[pc[:, 1], pc[:, 0]] > 0)
            keep &= pmask[pp[:, 1], pp[:, 0]] > 0
            if keep.any():
                # each point under the transform its pixel was compared with
                lab_path = out_dir / "planes" / f"{stem}.png"
                mats = row.get("plane_matrices") or [row["current_from_previous"]]
                k_of = np.zeros(int(keep.sum()), int)
                if lab_path.is_file():
                    lab = cv2.imread(str(lab_path), cv2.IMREAD_UNCHANGED)
                    k_of = lab[pc[keep][:, 1], pc[keep][:, 0]].astype(int) - 1
                src = uv_p[ok][keep] - 0.5  # COLMAP pixel centres to OpenCV positions
                dst = uv_c[ok][keep] - 0.5
                for plane, m in enumerate(mats):
                    sel = k_of == plane
                    if not sel.any():
                        continue
                    hm = np.asarray(m, float).reshape(3, 3)
                    h = np.c_[src[sel], np.ones(int(sel.sum()))] @ hm.T
                    errs.append(np.linalg.norm(h[:, :2] / h[:, 2:] - dst[sel], axis=1))
    n_al = sum(r["status"] == "aligned" for r in pairs)
    e = np.concatenate(errs) if errs else np.zeros(0)

    def by_band(hits: np.ndarray) -> str:
        return "/".join(f"{h / g:.2f}" if g else "-" for h, g in zip(hits, band_gt, strict=True))

    return {
        "paired": sum(r["previous_image"] is not None for r in pairs),
        "aligned": n_al,
        "resid_px": float(np.median(resid)) if resid else float("nan"),
        "true_err_px": float(np.median(e)) if e.size else float("nan"),
        "true_err_p90": float(np.percentile(e, 90)) if e.size else float("nan"),
        "gt_grown_px": tot["gt"],
        "coverage": tot["gt"] / max(tot["gt_paired"], 1),
        "recall": tot["hit"] / max(tot["gt"], 1),
        "false": tot["false"] / max(tot["skel"], 1),
        "det_recall": tot["det_hit"] / max(tot["gt"], 1),
        "grown_px_by_width": "/".join(str(int(g)) for g in band_gt),
        "recall_by_width": by_band(band_hit),
        "det_recall_by_width": by_band(band_det),
        "grown_len_px": tot["skel"],
    }


def _table(rows: list[dict]) -> str:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)  # noqa: E731
    cells = [[fmt(r.get(c, "")) for c in cols] for r in rows]
    width = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
    lines = [" | ".join(c.ljust(w) for c, w in zip(cols, width, strict=True))]
    lines.append("-|-".join("-" * w for w in width))
    lines += [" | ".join(x.ljust(w) for x, w in zip(r, width, strict=True)) for r in cells]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "bench_growth")
    ap.add_argument("--bridge", default="GROWTH-BENCH", help="bridge id of the flight")
    ap.add_argument("--standoff", type=float, default=4.0, help="side-pass standoff (m)")
    ap.add_argument("--width", type=int, default=1600, help="photo width (px); height is 3/4")
    ap.add_argument("--images", type=int, default=60, help="photos per date")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--cracks", type=int, default=40, help="cracks at the first date")
    ap.add_argument("--new-cracks", type=int, default=10, help="new cracks at the second")
    ap.add_argument("--tol", type=int, default=3, help="scoring tolerance (px)")
    ap.add_argument("--models", default="homography,affine")
    ap.add_argument("--responses", default="mask")
    ap.add_argument("--planes", default="4", help="max_planes values to compare, e.g. 1,4")
    ap.add_argument(
        "--gates", default="0",
        help="previous_probability_gate values to compare (response mask), e.g. 0,0.3",
    )  # fmt: skip
    ap.add_argument(
        "--masks", default="detector",
        help="defect masks differenced: detector (the defect stage), truth (the truth masks: "
        "the growth stage's own figures), or both",
    )  # fmt: skip
    ap.add_argument("--sparse", action="store_true", help="also rows with real SfM poses")
    args = ap.parse_args(argv)

    from bridge_pipeline.defects import process_images
    from bridge_pipeline.growth import GrowthConfig, run_growth
    from bridge_pipeline.synthetic import generate, sample_config

    work = args.work
    t0 = time.perf_counter()
    cfg = sample_config(bridge_id=args.bridge, seed=args.seed, n_images=args.images,
                        width_px=args.width, height_px=args.width * 3 // 4,
                        standoff_m=args.standoff, cracks=args.cracks,
                        new_cracks_per_date=args.new_cracks)  # fmt: skip
    ups = generate(cfg, work / "landing", workers=2)
    print(f"... flight ready ({time.perf_counter() - t0:.0f} s): {ups}", flush=True)
    prev_up, cur_up = ups[0], ups[1]
    stages = {}
    mask_sets = ["detector", "truth"] if args.masks == "both" else args.masks.split(",")
    for up in ups:
        d = work / "stages" / up.name
        if "detector" in mask_sets and not (d / "defects" / "summary.json").is_file():
            process_images(sorted(up.glob("*.JPG")), d / "defects", workers=2)
        if "truth" in mask_sets:
            truth_defect_stage(up, d / "defects_truth")
        if not (d / "truth_sparse" / "georeference.json").is_file():
            shift = (3.0, -2.0, 1.0) if up == prev_up else (0.0, 0.0, 0.0)
            truth_sparse_stage(up, d / "truth_sparse", origin_shift_m=shift)
        stages[up.name] = d
    pose_sets = [("true", "truth_sparse")]
    if args.sparse:
        pose_sets.append(("sfm", _real_sparse(ups, stages)))
    rows = []
    p, c = stages[prev_up.name], stages[cur_up.name]
    for poses, sub in pose_sets:
        if sub is None:
            continue
        for masks in mask_sets:
            ddir = {"detector": "defects", "truth": "defects_truth"}[masks]
            for response in args.responses.split(","):
                variants = [
                    (int(pl), float(g))
                    for pl in args.planes.split(",")
                    for g in (args.gates.split(",") if response == "mask" else ["0"])
                ]
                for planes, gate in variants:
                    for model in args.models.split(","):
                        gc = GrowthConfig(
                            alignment_model=model, response=response, max_planes=planes,
                            previous_probability_gate=gate,
                            threshold={"mask": 0.5, "probability": 0.3, "blackhat": 0.2}[response],
                        )  # fmt: skip
                        name = f"{poses}-{masks}-{model}-{response}-p{planes}-g{gate}"
                        out = work / "growth" / name
                        t = time.perf_counter()
                        res = run_growth(cur_up, c / sub, c / ddir, prev_up, p / sub,
                                         p / ddir, out, gc)  # fmt: skip
                        secs = time.perf_counter() - t
                        row = {"poses": poses, "masks": masks, "model": model,
                               "response": response, "planes": planes, "gate": gate}  # fmt: skip
                        row.update(score_run(out, prev_up, cur_up, c / ddir, args.tol))
                        row["s_per_pair"] = secs / max(res.n_paired, 1)
                        rows.append(row)
                        print(_table(rows[-1:]), flush=True)
    print()
    print(f"flight: standoff {args.standoff} m, {args.images} photos per date of "
          f"{args.width} px, seed {args.seed}; tolerance {args.tol} px")  # fmt: skip
    print(_table(rows))
    (work / "bench_growth.json").write_text(json.dumps(rows, indent=1))
    return 0


def _real_sparse(ups, stages) -> str | None:
    from bridge_pipeline.core.landing import read_flight_json
    from bridge_pipeline.images import build_catalogue
    from bridge_pipeline.reconstruction import SparseConfig, run_sparse

    for up in ups:
        out = stages[up.name] / "sfm_sparse"
        if (out / "georeference.json").is_file():
            continue
        names = sorted(p.name for p in up.iterdir() if p.suffix.lower() == ".jpg")
        catalogue = build_catalogue(up, names).catalogue
        flight = read_flight_json(up / "flight.json")
        t = time.perf_counter()
        try:
            run_sparse(up, names, out, SparseConfig(), gps=catalogue, flight=flight)
        except Exception as exc:  # a failed reconstruction is a row, not a crash
            print(f"... sparse reconstruction of {up} failed: {exc}", flush=True)
            return None
        print(f"... sparse {up.name}: {time.perf_counter() - t:.0f} s", flush=True)
    return "sfm_sparse"


if __name__ == "__main__":
    raise SystemExit(main())
