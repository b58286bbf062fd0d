"""Benchmark: co-registration of a bridge's second inspection to its first.

On the two inspections of a generated sample flight (the sparse stages of a store,
``SAMPLE-001`` by default), the current (later) stage is copied to a temporary folder and
anchored to the previous one with
:func:`bridge_pipeline.reconstruction.coregister.coregister_to_previous`, as the asset
does. Scored against the generator's true cameras (``<landing>/<bridge>/<date>/_truth/
cameras.json``, world frame = CRS minus the truth origin):

- ``abs_d1_m`` / ``abs_d2_m``: median error of each inspection's camera centres in the
  CRS against their true positions (each flight's GPS bias; what a map sees).
- ``rel_med_m`` / ``rel_max_m``: what tracking sees. The first inspection's frame is a
  similarity of the true world (fitted on its cameras: ``T1``, residual ~2 mm); for each
  second-inspection camera, ``|centre_crs - T1(true position)|`` is how far apart the two
  inspections put the same place.
- the co-registration's own figures: inliers, image pairs used, residual RMS, correction
  (shift of the camera centroid, scale, rotation), seconds.

With ``--cubes`` (default on when the store has them): date 2's mapped defects
(``mapped_defects/defects3d.parquet``) are matched to date 1's damage cubes by
:func:`bridge_pipeline.cubes.build_damage_cubes`, as stored (GPS frames) and moved by the
correction (what re-running the dense and mapping stages on the anchored poses would give
up to their noise: the whole inspection moves by the same similarity): ``matched`` =
date-2 defects that kept a date-1 id, and of those ``true_pairs`` / ``false_pairs`` = both
on the same true defect (>= 50 % of the polyline within 5 cm of one truth defect, in the
true frame) / on different ones.

    .venv/bin/python bench/bench_coregister.py [--store /tmp/bench_orch/store]
        [--landing data/landing] [--bridge SAMPLE-001] [--no-cubes] [--json rows.json]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchtable import Rows, print_table  # noqa: E402

from bridge_pipeline.reconstruction import (  # noqa: E402
    SPARSE_PRESETS,
    Similarity,
    load_sparse_model,
    weighted_similarity,
)
from bridge_pipeline.reconstruction.coregister import coregister_to_previous  # noqa: E402

STAGE = "sparse_reconstruction"


def _default_store() -> Path:
    fresh = Path("/tmp/bench_orch/store")
    return fresh if fresh.is_dir() else ROOT / "data" / "store"


def true_centres_crs(upload: Path) -> dict[str, np.ndarray]:
    meta = json.loads((upload / "_truth" / "truth.json").read_text())
    origin = np.array(meta["frame"]["origin_projected_m"], float)
    cams = json.loads((upload / "_truth" / "cameras.json").read_text())
    return {c["name"]: np.array(c["projection_center_world_m"], float) + origin for c in cams}


def centres_crs(stage: Path) -> dict[str, np.ndarray]:
    m = load_sparse_model(stage)
    o = np.array(m.georeference.origin_crs_m, float)
    return {k: v + o for k, v in m.camera_centres_local().items()}


def frame_of(est: dict, truth: dict, ref: np.ndarray) -> Similarity:
    """``T``: true CRS position -> where this inspection's frame puts it (about ``ref``)."""
    names = sorted(set(est) & set(truth))
    return weighted_similarity(
        np.array([truth[n] for n in names]) - ref, np.array([est[n] for n in names]) - ref
    )


def camera_figures(d1: dict, d2: dict, t1: dict, t2: dict) -> dict:
    ref = np.median(np.array(list(t1.values())), axis=0).round()
    frame1 = frame_of(d1, t1, ref)
    names = sorted(set(d2) & set(t2))
    rel = np.array([np.linalg.norm(d2[n] - ref - frame1.apply(t2[n] - ref)) for n in names])
    return {
        "abs_d1_m": float(np.median([np.linalg.norm(d1[n] - t1[n]) for n in d1 if n in t1])),
        "abs_d2_m": float(np.median([np.linalg.norm(d2[n] - t2[n]) for n in names])),
        "rel_med_m": float(np.median(rel)),
        "rel_max_m": float(np.max(rel)),
    }


# --------------------------------------------------------------------------- cubes


def move_defects(d3: pd.DataFrame, sim: Similarity, origin: np.ndarray) -> pd.DataFrame:
    """defects3d moved by ``sim`` (the current local frame): positions, axes, sizes."""
    d = d3.copy()
    c = sim.apply(d[["centroid_x_m", "centroid_y_m", "centroid_z_m"]].to_numpy(float))
    d[["centroid_x_m", "centroid_y_m", "centroid_z_m"]] = c
    d[["easting_m", "northing_m", "height_m"]] = c + origin
    for v in ("normal", "box_u", "box_v"):
        cols = [f"{v}_{a}" for a in "xyz"]
        d[cols] = d[cols].to_numpy(float) @ sim.rotation.T
    for col in ("box_extent_u_m", "box_extent_v_m", "length_m"):
        d[col] = d[col] * sim.scale
    d["area_m2"] = d["area_m2"] * sim.scale**2
    d["polyline_local_m"] = [
        sim.apply(np.asarray([list(p) for p in line], float).reshape(-1, 3)).tolist()
        for line in d["polyline_local_m"]
    ]
    return d


def _truth_points(upload: Path) -> dict[str, np.ndarray]:
    from growth_truth import densify, read_records

    meta = json.loads((upload / "_truth" / "truth.json").read_text())
    origin = np.array(meta["frame"]["origin_projected_m"], float)
    out = {}
    for d in read_records(upload / "_truth" / "defects.json"):
        lines = [np.asarray(p, float) for p in d.get("polylines_world_m") or []]
        if d.get("polygon_world_m"):
            ring = np.asarray(d["polygon_world_m"], float)
            lines.append(np.vstack([ring, ring[:1]]))
        pts = [densify(line, 0.005) for line in lines if len(line) >= 2]
        if pts:
            out[d["defect_id"]] = np.vstack(pts) + origin
    return out


def _truth_id(poly_crs: np.ndarray, to_true: Similarity, ref, trees) -> str | None:
    if len(poly_crs) == 0:
        return None
    world = to_true.apply(poly_crs - ref) + ref
    best = max(((float(np.mean(t.query(world)[0] < 0.05)), k) for k, t in trees.items()))
    return best[1] if best[0] >= 0.5 else None


def cube_figures(
    defects2: pd.DataFrame, geo2, cubes1_dir: Path, frames: tuple, trees: dict, preset: str
) -> dict:
    from scipy.spatial import cKDTree

    from bridge_pipeline.cubes import CUBES_PRESETS, build_damage_cubes, read_damage_cubes

    prev = read_damage_cubes(cubes1_dir)
    res = build_damage_cubes(
        defects2,
        bridge_id=str(prev.damage_cubes["bridge_id"].iloc[0]),
        inspection_date=str(defects2.attrs.get("date")),
        georeference=geo2,
        previous=prev,
        config=CUBES_PRESETS[preset],
    )
    c = res.cubes
    matched = c[c["previous_defect_key"].notna()]
    ref, inv1, inv2 = frames
    tol = CUBES_PRESETS[preset].match_tolerance_m
    prev_df = prev.damage_cubes.set_index("defect_key")
    crs = ["easting_m", "northing_m", "height_m"]
    true1 = inv1.apply(prev_df[crs].to_numpy(float) - ref) + ref
    true2 = inv2.apply(c[crs].to_numpy(float) - ref) + ref
    # what a perfect co-registration could match: a date-1 cube within the tolerance of
    # the date-2 cube's centre, both placed in the true frame
    near = cKDTree(true1).query(true2, distance_upper_bound=tol)[0]
    row_of = {k: i for i, k in enumerate(prev_df.index)}
    same = good = bad = 0
    for i, row in matched.iterrows():
        j = row_of[row["previous_defect_key"]]
        same += bool(np.linalg.norm(true2[c.index.get_loc(i)] - true1[j]) <= tol)
        a = _truth_id(np.asarray(row["polyline_crs_m"], float).reshape(-1, 3), inv2, ref, trees)
        line1 = np.asarray(list(prev_df["polyline_crs_m"].iloc[j]), float).reshape(-1, 3)
        b = _truth_id(line1, inv1, ref, trees)
        if a is not None and a == b:
            good += 1
        elif a is not None or b is not None:
            bad += 1
    return {
        "defects_d2": len(c),
        "same_place_possible": int(np.isfinite(near).sum()),
        "matched": len(matched),
        "matched_same_place": same,
        "on_truth_defect": good,
        "truth_mismatch": bad,
    }


# --------------------------------------------------------------------------- main


def bench(store: Path, landing: Path, bridge: str, rows: list, *, cubes: bool) -> None:
    dates = sorted(
        d.name for d in (store / bridge).iterdir() if (d / STAGE / "_COMPLETE").is_file()
    )
    if len(dates) < 2:
        rows.append({"store": str(store), "error": f"{bridge} has < 2 sparse stages"})
        return
    d1, d2 = dates[-2], dates[-1]
    prev_stage, cur_src = store / bridge / d1 / STAGE, store / bridge / d2 / STAGE
    t1, t2 = true_centres_crs(landing / bridge / d1), true_centres_crs(landing / bridge / d2)
    work = Path(tempfile.mkdtemp(prefix="bench_coreg_"))
    try:
        cur = work / STAGE
        shutil.copytree(cur_src, cur)
        c1, c2 = centres_crs(prev_stage), centres_crs(cur)
        label = f"{store.parent.name}/{bridge} {d2} -> {d1}"
        rows.append(
            {"inspections": label, "poses": "GPS (as stored)", **camera_figures(c1, c2, t1, t2)}
        )
        t = time.perf_counter()
        res = coregister_to_previous(
            cur, prev_stage, SPARSE_PRESETS["default"], previous_key=f"{bridge}/{d1}"
        )
        secs = time.perf_counter() - t
        row = {"inspections": label, "poses": "anchored" if res.applied else "not anchored"}
        row.update(camera_figures(c1, centres_crs(cur), t1, t2))
        row.update(
            inliers=res.n_inliers,
            pairs=f"{res.n_pairs_used}/{res.n_candidate_pairs}",
            corr=res.n_correspondences,
            rms_m=res.residual_rms_m,
            shift_m=res.shift_norm_m,
            scale=res.scale,
            rot_deg=res.rotation_deg,
            gps_rms_h_m=(res.gps_after or {}).get("rms_horizontal_m"),
            gps_rms_v_m=(res.gps_after or {}).get("rms_vertical_m"),
            time_s=secs,
            match_s=res.timings_s.get("match_s"),
        )
        if not res.applied:
            row["reason"] = res.reason
        rows.append(row)
        if not cubes:
            return
        cubes1 = store / bridge / d1 / "damage_cubes"
        mapped2 = store / bridge / d2 / "mapped_defects" / "defects3d.parquet"
        if not (cubes1 / "_COMPLETE").is_file() or not mapped2.is_file():
            rows.append({"inspections": label, "poses": "cubes", "error": "no cubes / defects"})
            return
        from scipy.spatial import cKDTree

        from bridge_pipeline.reconstruction import read_georeference

        trees = {k: cKDTree(v) for k, v in _truth_points(landing / bridge / d2).items()}
        ref = np.median(np.array(list(t1.values())), axis=0).round()
        inv1 = frame_of(c1, t1, ref).inverse()
        defects = pd.read_parquet(mapped2)
        defects.attrs["date"] = d2
        geo_gps, geo_anch = read_georeference(cur_src), read_georeference(cur)
        moved = move_defects(defects, res.correction, np.array(geo_gps.origin_crs_m, float))
        moved.attrs["date"] = d2
        for preset in ("default", "gps_only"):
            for poses, d, g, est in (
                ("GPS (as stored)", defects, geo_gps, c2),
                ("anchored", moved, geo_anch, centres_crs(cur)),
            ):
                if poses == "anchored" and not res.applied:
                    continue
                inv2 = frame_of(est, t2, ref).inverse()
                figs = cube_figures(d, g, cubes1, (ref, inv1, inv2), trees, preset)
                rows.append({"inspections": label, "poses": f"cubes {preset}: {poses}", **figs})
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--store", type=Path, action="append")
    ap.add_argument("--landing", type=Path, default=ROOT / "data" / "landing")
    ap.add_argument("--bridge", default="SAMPLE-001")
    ap.add_argument("--no-cubes", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows = Rows()
    for store in args.store or [_default_store()]:
        print(f"... {store}", flush=True)
        bench(store, args.landing, args.bridge, rows, cubes=not args.no_cubes)
    print()
    print_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
