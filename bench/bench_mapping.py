"""Benchmark: defects mapped into 3-D, against the synthetic truth, and the report's method.

Generates (or reuses) a close two-date synthetic flight (12 MP photos, about 1 mm GSD at
the default 3 m standoff), then for each date builds the mapping stage's inputs from the
truth, so that the figures measure the mapping and nothing upstream of it:

- poses: the true cameras (``growth_truth.truth_sparse_stage``);
- cloud: ``--cloud-points`` points sampled on the true element meshes, 1 mm noise along
  the normal, labelled by element (an ``element_labels`` folder);
- masks: ``truth`` rows use the truth masks (measured by the defect stage's own
  ``measure_defects``, typed by the truth); ``--detector`` adds rows with the defect
  stage's detector on the photos (end to end from the photos, poses and cloud still true).

Each set runs the mapping stage with the z-buffer method (mask and photometric widths,
and photometric widths calibrated to simulated comparator readings, ``--gauges`` cracks
per date: :func:`write_gauges`)
and, on the truth masks, the report's nearest-projected-point method (``--methods``),
and prints one table::

    .venv/bin/python bench/bench_mapping.py                  # truth masks, both methods
    .venv/bin/python bench/bench_mapping.py --detector       # + detector masks

Figures, over the truth defects seen in at least one photo (>= 20 mask px):

- ``found``: share of truth defects with a mapped defect of the same family (crack / area)
  on them (>= 50 % of its centre line within 2 cm of the truth's; areas: centroid within
  5 cm of the truth outline or inside it). ``found_2photos``: the same over the
  ``truth_2photos`` truth defects that at least two photos show (>= 20 mask px each), the
  ones a confirmation across views can confirm. ``precision``: ``on_truth / mapped``.
  ``candidates``: mapped defects the photos did not confirm (mapping/confirm.py);
  ``found_with_candidates``: ``found`` had they been kept.
- ``centroid_mm``: median distance between a found defect's centroid (length-weighted
  over the mapped pieces) and the truth's; cracks and spalls. ``vis_centroid_mm``: the
  same against the centroid of the photographed part of each crack.
- ``len_err``: median |mapped length - true length| / true length of found cracks (the
  pieces on one truth crack summed); ``len_p90`` its 90th percentile. ``vis_len_err``:
  the same against the length the photos show (vertices of the truth centre line that
  some truth mask marks: a crack rising from a girder's soffit round its edge is often
  photographed on one face only).
- ``width_mm``: median |mapped max width - true max width| (cracks), ``width_p90``.
  ``width_1mm`` (``_p90``, ``_n``): the same over the cracks whose finest view has a GSD
  of at most ``FINE_GSD_MM`` (the floor is set "at about 1 mm GSD"; the flight's views
  range from 1.1 to 6 mm); ``width_1mm_bias`` the median signed error there.
- ``element``: share of mapped defects on a truth defect that name its element.
- ``hidden``: mapped defects whose centroid is farther than 5 cm from every true surface
  of their element (mapped onto another surface).
- growth (date 2 rows), through the damage-cube stage: date 2's cubes matched to date
  1's. ``tracked`` / ``mistracked``: matched pairs that are / are not the same truth
  crack; ``dlen_err_mm``: median |reported length change - true change of the
  photographed length| over tracked cracks; ``dlen_rel_err`` the same relative to the
  true change, over the ``grown_n`` cracks whose photographed length changed > 2 cm.
- ``s_per_img``: mapping seconds per photo with defects (mask read, projection of the
  whole cloud, visibility, lifting), from the stage's summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from benchtable import print_table  # noqa: E402
from growth_truth import densify, read_records, truth_sparse_stage  # noqa: E402

DATES = ("2025-09-16", "2026-09-15")
KIND_TO_TYPE = {"crack": "crack", "pattern_cracking": "crack", "spall": "spall"}


def truth_cloud(upload: Path, out: Path, n_points: int, seed: int = 0) -> Path:
    """An ``element_labels``-like folder: points on the true element meshes, labelled."""
    from bridge_pipeline.elements.io import _write_ply

    if (out / "elements.parquet").is_file():
        return out
    rng = np.random.default_rng(seed)
    elements = read_records(upload / "_truth" / "elements.json")
    tris, labels, rows = [], [], []
    for i, e in enumerate(e for e in elements if e.get("is_bridge")):
        v = np.asarray(e["mesh"]["vertices_world_m"], float)
        t = v[np.asarray(e["mesh"]["triangles"], int)]
        tris.append(t)
        labels.append(np.full(len(t), i))
        q = e.get("quantity") or {}
        rows.append({
            "element_index": i, "element_id": e["element_id"], "name": e["name"],
            "type": e["type"], "aashto_element": e.get("aashto_element"),
            "unit": q.get("unit"), "quantity": q.get("value"),
            "quantity_metric": q.get("metric"), "metric_unit": q.get("metric_unit"),
        })  # fmt: skip
    tri = np.concatenate(tris)
    lab = np.concatenate(labels)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(tri), n_points, p=area / area.sum())
    a, b = rng.random((2, n_points))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tri[pick]
    xyz = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    xyz += nrm * rng.normal(0, 0.001, (n_points, 1))
    out.mkdir(parents=True, exist_ok=True)
    rgb = np.full((n_points, 3), 128, np.uint8)
    _write_ply(
        out / "labelled_local.ply",
        xyz,
        nrm.astype(np.float32),
        rgb,
        lab[pick],
        np.full(n_points, 17, np.uint8),
    )
    pd.DataFrame(rows).to_parquet(out / "elements.parquet", index=False)
    return out


def truth_defect_stage(upload: Path, out: Path) -> Path:
    """A ``defect_masks``-like folder from the truth masks (measured like the stage does)."""
    from bridge_pipeline.defects.measure import measure_defects
    from bridge_pipeline.defects.stage import write_defect_table, write_mask_png

    if (out / "defects.parquet").is_file():
        return out
    kinds = {d["mask_value"]: d["kind"] for d in read_records(upload / "_truth" / "defects.json")}
    rows = []
    (out / "masks").mkdir(parents=True, exist_ok=True)
    for path in sorted((upload / "_truth" / "masks").glob("*.png")):
        tm = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        binary = tm > 0
        r = measure_defects(binary, image=path.stem)
        for row in r:
            x, y, w, h = (row[f"bbox_{k}_px"] for k in "xywh")
            vals = tm[y : y + h, x : x + w][tm[y : y + h, x : x + w] > 0]
            kind = kinds.get(int(np.bincount(vals).argmax()), "crack") if len(vals) else "crack"
            row["type"] = KIND_TO_TYPE.get(kind, "other")
        for i, row in enumerate(r):
            row["defect_id"] = i
        rows += r
        write_mask_png(out / "masks" / f"{path.stem}.png", binary)
    write_defect_table(out / "defects.parquet", rows)
    return out


def _visible_length(upload: Path, defects: list[dict]) -> dict[str, float]:
    """Per truth crack, the length of its centre line that some photo shows: a vertex is
    seen when a photo's truth mask (which marks a crack only where its surface is the
    first surface hit) holds the crack's value within 1 px of its projection."""
    from growth_truth import camera_projector

    proj = camera_projector(upload)
    masks = {
        p.stem: cv2.dilate(cv2.imread(str(p), cv2.IMREAD_UNCHANGED), np.ones((3, 3), np.uint8))
        for p in sorted((upload / "_truth" / "masks").glob("*.png"))
    }
    out, centres = {}, {}
    for d in defects:
        if d["kind"] == "spall":
            continue
        total, moment = 0.0, np.zeros(3)
        for line in d["polylines_world_m"]:
            pts = densify(np.asarray(line, float), 0.005)
            seen = np.zeros(len(pts), bool)
            for name, project in proj.items():
                uv, inside = project(pts)
                m = masks.get(Path(name).stem)
                if m is None or not inside.any():
                    continue
                ij = np.floor(uv[inside]).astype(int)
                seen[np.flatnonzero(inside)] |= m[ij[:, 1], ij[:, 0]] == d["mask_value"]
            both = seen[1:] & seen[:-1]
            seg = np.linalg.norm(np.diff(pts, axis=0), axis=1) * both
            total += float(seg.sum())
            moment += (0.5 * (pts[1:] + pts[:-1]) * seg[:, None]).sum(axis=0)
        out[d["defect_id"]] = total
        centres[d["defect_id"]] = moment / total if total > 0 else None
    return out, centres


def _truth_table(upload: Path, min_px: int = 20) -> list[dict]:
    """Truth defects seen in at least one photo, with centre line / outline and centroid."""
    seen: dict[int, int] = {}
    photos: dict[int, int] = {}  # photos that show it with >= min_px
    for path in sorted((upload / "_truth" / "masks").glob("*.png")):
        tm = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        vals, counts = np.unique(tm[tm > 0], return_counts=True)
        for v, c in zip(vals, counts, strict=True):
            seen[int(v)] = max(seen.get(int(v), 0), int(c))
            photos[int(v)] = photos.get(int(v), 0) + int(c >= min_px)
    out = []
    records = [
        d
        for d in read_records(upload / "_truth" / "defects.json")
        if seen.get(d["mask_value"], 0) >= min_px
    ]
    visible, visible_centres = _visible_length(upload, records)
    for d in records:
        if d["kind"] == "spall":
            ring = np.asarray(d["polygon_world_m"], float)
            pts = densify(np.vstack([ring, ring[:1]]), 0.002)
            centroid = pts.mean(axis=0)
        else:
            lines = [densify(np.asarray(p, float), 0.002) for p in d["polylines_world_m"]]
            pts = np.concatenate(lines)
            seg = np.concatenate([np.linalg.norm(np.diff(x, axis=0), axis=1) for x in lines])
            mids = np.concatenate([0.5 * (x[1:] + x[:-1]) for x in lines])
            centroid = (mids * seg[:, None]).sum(axis=0) / max(seg.sum(), 1e-9)
        out.append(
            {
                **d,
                "photos": photos.get(d["mask_value"], 0),
                "visible_length_m": visible.get(d["defect_id"], math.nan),
                "visible_centroid": visible_centres.get(d["defect_id"]),
                "pts": pts,
                "centroid": centroid,
                "family": "crack" if d["kind"] != "spall" else "area",
            }
        )
    return out


BORDER_PX = 100


def write_gauges(upload: Path, sparse: Path, truth: list[dict], n: int, seed: int, out: Path):
    """``crack_gauges.csv`` as an inspector would take it: ``n`` cracks drawn at random
    (``seed``), each read once with a comparator card at its widest point (to the card's
    0.05 mm steps) and marked on the closest photo whose truth mask shows that point at
    least ``BORDER_PX`` from the photo's edge.
    Returns the truth ids read."""
    from bridge_pipeline.mapping import views_from_reconstruction
    from bridge_pipeline.reconstruction import load_sparse_model

    views = views_from_reconstruction(load_sparse_model(sparse).reconstruction)
    masks: dict[str, np.ndarray] = {}
    cracks = [t for t in truth if t["kind"] == "crack"]
    rng = np.random.default_rng(seed)
    lines, read = ["image,x_px,y_px,width_mm"], []
    for k in rng.permutation(len(cracks)):
        if len(read) >= n:
            break
        t = cracks[k]
        best = None
        for line, widths in zip(t["polylines_world_m"], t["widths_mm"], strict=True):
            i = int(np.argmax(widths))
            if best is None or widths[i] > best[1]:
                best = (np.asarray(line[i], float), float(widths[i]))
        xyz, width = best
        chosen = None
        for name, v in views.items():
            cam = v.to_camera(xyz[None])
            if cam[0, 2] <= 0:
                continue
            x, y = np.asarray(v.camera.img_from_cam(cam), float)[0]
            if not (BORDER_PX <= x < v.width - BORDER_PX and BORDER_PX <= y < v.height - BORDER_PX):
                continue
            if name not in masks:
                masks[name] = cv2.imread(str(upload / "_truth" / "masks" / f"{name}.png"),
                                         cv2.IMREAD_UNCHANGED)  # fmt: skip
            if masks[name][int(y), int(x)] != t["mask_value"]:
                continue
            if chosen is None or cam[0, 2] < chosen[0]:
                chosen = (cam[0, 2], name, x, y)
        if chosen is None:
            continue
        _, name, x, y = chosen
        lines.append(f"{name}.JPG,{x:.1f},{y:.1f},{max(0.05, round(width / 0.05) * 0.05):.2f}")
        read.append(t["defect_id"])
    out.write_text("\n".join(lines) + "\n")
    return read


def _element_surfaces(upload: Path):
    """Per element id: a scene to measure distances to that element's true surfaces."""
    import open3d as o3d

    scenes = {}
    for e in read_records(upload / "_truth" / "elements.json"):
        v = np.asarray(e["mesh"]["vertices_world_m"], np.float32)
        t = np.asarray(e["mesh"]["triangles"], np.uint32)
        s = o3d.t.geometry.RaycastingScene()
        s.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(t))
        scenes[e["element_id"]] = s
    return scenes


def score(
    mapped: pd.DataFrame, truth: list[dict], scenes, gauged: frozenset = frozenset()
) -> tuple[dict, dict]:
    """Figures of one mapping run and, per truth defect id, its mapped length. Width
    figures leave out the cracks in ``gauged`` (read on site and used to calibrate)."""
    import open3d as o3d

    assign: dict[int, list[int]] = {}
    assigned_to: dict[int, str] = {}
    trees = {t["defect_id"]: cKDTree(t["pts"]) for t in truth}
    for i, m in mapped.iterrows():
        fam = "crack" if m["type"] == "crack" else "area"
        line = np.array([list(p) for p in m["polyline_local_m"]], float).reshape(-1, 3)
        c = np.array([m["centroid_x_m"], m["centroid_y_m"], m["centroid_z_m"]])
        best, best_s = None, 0.0
        for t in truth:
            if t["family"] != fam or np.linalg.norm(t["centroid"] - c) > 3.0:
                continue
            if fam == "crack":
                d, _ = trees[t["defect_id"]].query(line, k=1)
                s = float(np.mean(d < 0.02)) if len(d) else 0.0
            else:
                d, _ = trees[t["defect_id"]].query(c[None], k=1)
                s = 1.0 if d[0] < 0.05 or np.linalg.norm(c - t["centroid"]) < 0.05 else 0.0
            if s > best_s:
                best, best_s = t["defect_id"], s
        if best is not None and best_s >= 0.5:
            assign.setdefault(best, []).append(i)
            assigned_to[i] = best
    cen_err, vis_cen, len_err, vis_err, w_err, el_ok, el_n = [], [], [], [], [], 0, 0
    w_fine: list[float] = []
    lengths = {}
    for t in truth:
        idx = assign.get(t["defect_id"], [])
        if not idx:
            continue
        rows = mapped.loc[idx]
        for _, r in rows.iterrows():
            el_n += 1
            el_ok += int(r["element_id"] == t["element_id"])
        if t["family"] == "crack":
            L = rows["length_m"].to_numpy()
            c = (
                rows[["centroid_x_m", "centroid_y_m", "centroid_z_m"]].to_numpy() * L[:, None]
            ).sum(axis=0) / L.sum()
            lengths[t["defect_id"]] = float(L.sum())
            if t["kind"] == "crack":
                len_err.append(abs(L.sum() - t["length_m"]) / t["length_m"])
                if t["visible_length_m"] > 0.05:
                    vis_err.append(abs(L.sum() - t["visible_length_m"]) / t["visible_length_m"])
                dw = float(rows["max_width_mm"].max()) - t["max_width_mm"]
                if t["defect_id"] not in gauged and math.isfinite(dw):  # NaN: no width read
                    w_err.append(abs(dw))
                    if float(rows["gsd_mm"].min()) <= FINE_GSD_MM:
                        w_fine.append(dw)
                cen_err.append(np.linalg.norm(c - t["centroid"]))
                if t["visible_centroid"] is not None:
                    vis_cen.append(np.linalg.norm(c - t["visible_centroid"]))
        else:
            r = rows.iloc[int(np.argmax(rows["area_m2"].to_numpy()))]
            c = np.array([r["centroid_x_m"], r["centroid_y_m"], r["centroid_z_m"]])
            cen_err.append(np.linalg.norm(c - t["centroid"]))
            vis_cen.append(cen_err[-1])
    hidden = 0
    for _, r in mapped.iterrows():
        s = scenes.get(r["element_id"])
        if s is None:
            continue
        c = np.array([[r["centroid_x_m"], r["centroid_y_m"], r["centroid_z_m"]]], np.float32)
        if float(s.compute_distance(o3d.core.Tensor(c)).numpy()[0]) > 0.05:
            hidden += 1

    def med(a):
        return float(np.median(a)) if a else math.nan

    def p90(a):
        return float(np.percentile(a, 90)) if a else math.nan

    figs = {
        "truth": len(truth),
        "found": len(assign) / max(len(truth), 1),
        "found_2photos": sum(1 for t in truth if t["photos"] >= 2 and t["defect_id"] in assign)
        / max(sum(1 for t in truth if t["photos"] >= 2), 1),
        "truth_2photos": sum(1 for t in truth if t["photos"] >= 2),
        "mapped": len(mapped),
        "on_truth": len(assigned_to),
        "precision": len(assigned_to) / len(mapped) if len(mapped) else math.nan,
        "centroid_mm": 1000 * med(cen_err),
        "centroid_p90": 1000 * p90(cen_err),
        "vis_centroid_mm": 1000 * med(vis_cen),
        "vis_centroid_p90": 1000 * p90(vis_cen),
        "len_err": med(len_err),
        "len_p90": p90(len_err),
        "vis_len_err": med(vis_err),
        "vis_len_p90": p90(vis_err),
        "width_mm": med(w_err),
        "width_p90": p90(w_err),
        "width_1mm": med([abs(e) for e in w_fine]),
        "width_1mm_p90": p90([abs(e) for e in w_fine]),
        "width_1mm_bias": med(w_fine),
        "width_1mm_n": len(w_fine),
        "element": el_ok / max(el_n, 1),
        "hidden": hidden,
    }
    return figs, lengths


FINE_GSD_MM = 1.5


def _truth_ids(mapped: pd.DataFrame, truth: list[dict]) -> dict[str, str]:
    """defect_key -> truth defect id (the truth crack most of its centre line lies on)."""
    out = {}
    trees = {t["defect_id"]: cKDTree(t["pts"]) for t in truth if t["family"] == "crack"}
    for _, m in mapped[mapped["type"] == "crack"].iterrows():
        line = np.array([list(p) for p in m["polyline_local_m"]], float).reshape(-1, 3)
        best = max(
            ((float(np.mean(tr.query(line)[0] < 0.02)), k) for k, tr in trees.items()),
            default=(0.0, None),
        )
        if best[0] >= 0.5:
            out[m["defect_key"]] = best[1]
    return out


def _growth_figures(work: Path, ups, masks: str, method: str, widths: str) -> dict:
    """Track date 2's defects to date 1's with the damage-cube stage and score it."""
    from bridge_pipeline.cubes import build_damage_cubes
    from bridge_pipeline.cubes.tracking import PreviousCubes
    from bridge_pipeline.reconstruction import read_georeference

    results, ids, truths = [], [], []
    previous = None
    for up in ups:
        st = work / "stages" / up.name
        mapped = pd.read_parquet(
            work / "mapped" / up.name / f"{masks}-{method}-{widths}" / "defects3d.parquet"
        )
        truth = _truth_table(up)
        res = build_damage_cubes(
            mapped, bridge_id="MAP-BENCH", inspection_date=up.name,
            georeference=read_georeference(st / "truth_sparse"),
            elements=pd.read_parquet(st / "elements" / "elements.parquet"), previous=previous,
        )  # fmt: skip
        c = res.cubes
        previous = PreviousCubes(
            c, [np.asarray(p, float).reshape(-1, 3) for p in c["polyline_crs_m"]]
        )
        results.append(res)
        ids.append(_truth_ids(mapped, truth))
        truths.append({t["defect_id"]: t for t in truth})
    c1 = results[1].cubes
    right = wrong = 0
    errs, rel = [], []
    for _, cube in c1[c1["previous_defect_key"].notna()].iterrows():
        t_now = ids[1].get(cube["defect_key"])
        t_then = ids[0].get(cube["previous_defect_key"])
        if t_now is None or t_then is None:
            continue
        if t_now != t_then:
            wrong += 1
            continue
        right += 1
        d0, d1 = truths[0].get(t_now), truths[1].get(t_now)
        if d0 is None or d1 is None or d1["kind"] != "crack":
            continue
        true_dl = d1["visible_length_m"] - d0["visible_length_m"]
        errs.append(abs(cube["length_change_m"] - true_dl))
        if abs(true_dl) > 0.02:
            rel.append(abs(cube["length_change_m"] - true_dl) / abs(true_dl))
    return {
        "tracked": right,
        "mistracked": wrong,
        "dlen_err_mm": 1000 * float(np.median(errs)) if errs else math.nan,
        "dlen_rel_err": float(np.median(rel)) if rel else math.nan,
        "grown_n": len(rel),
    }


def _timing(work: Path, ups) -> int:
    """Seconds per photo of the whole stage, 1 and 2 worker processes, side by side."""
    from bridge_pipeline.mapping import run_mapping

    rows = []
    for up in ups:
        st = work / "stages" / up.name
        if not (st / "defects_truth" / "defects.parquet").is_file():
            print(f"run the bench once without --timing first ({st} is missing)")
            return 1
        for workers in (1, 2):
            out = work / "timing" / f"{up.name}-w{workers}"
            if out.exists():
                import shutil

                shutil.rmtree(out)
            t = time.perf_counter()
            s = run_mapping(st / "truth_sparse", st / "no_cloud", st / "defects_truth", out,
                            elements_dir=st / "elements", workers=workers).summary  # fmt: skip
            rows.append({
                "date": up.name, "workers": workers, "photos": s["images_mapped"],
                "cpu_s_per_photo": s["seconds_per_image_mean"],
                "wall_s_per_photo": s["seconds_per_image_wall"],
                "after_start_s_per_photo": s["seconds_per_image_steady"],
                "stage_s": round(time.perf_counter() - t, 2),
            })  # fmt: skip
            print_table(rows[-1:])
    print()
    print_table(rows)
    return 0


def _truth_inputs(work: Path, up: Path, cloud_points: int) -> tuple[Path, Path, Path]:
    """The stage folder of a date, with the true poses as a sparse stage and the labelled
    cloud sampled on the true surfaces (made once): ``(stage, sparse, elements)``."""
    st = work / "stages" / up.name
    sparse = st / "truth_sparse"
    if not (sparse / "georeference.json").is_file():
        truth_sparse_stage(up, sparse)
    return st, sparse, truth_cloud(up, st / "elements", cloud_points)


def _visibility(work: Path, ups, every: int) -> int:
    """Score the z-buffer's visibility against ray-cast truth (``--visibility``).

    Per photo (every ``every``-th of each date) and z-buffer cell with a projected point:
    the true depth of the cell centre's ray (cast against the true element meshes, the
    surfaces the cloud is sampled on). A cell's nearest point is *visible* when its depth
    is within the stage's depth tolerance of the true depth, *hidden* when it lies farther
    than that behind the first surface. Printed: the share of hidden cells the buffer
    keeps and the share of visible cells it drops, over all cells and over those within
    3 cells of a silhouette (a jump in true depth beyond the tolerance), with both ways of
    filling the near surface: reaching past its silhouettes
    (``reach_past_silhouettes=True``, the earlier default) or stopping at its outermost
    points (the default).
    """
    import open3d as o3d

    from bridge_pipeline.mapping import MappingConfig, views_from_reconstruction
    from bridge_pipeline.mapping.project import front_buffer, point_spacing, project_cloud
    from bridge_pipeline.mapping.stage import load_cloud
    from bridge_pipeline.reconstruction import load_sparse_model

    cfg = MappingConfig()
    rows = []
    for up in ups:
        st = work / "stages" / up.name
        cloud, _ = load_cloud(st / "no_cloud", st / "elements")
        spacing = point_spacing(cloud.xyz)
        scene = o3d.t.geometry.RaycastingScene()
        for e in read_records(up / "_truth" / "elements.json"):
            if not e.get("is_bridge"):
                continue
            scene.add_triangles(
                o3d.core.Tensor(np.asarray(e["mesh"]["vertices_world_m"], np.float32)),
                o3d.core.Tensor(np.asarray(e["mesh"]["triangles"], np.uint32)),
            )
        views = views_from_reconstruction(load_sparse_model(st / "truth_sparse").reconstruction)
        for name in sorted(views)[::every]:
            view = views[name]
            idx, uv, dep = project_cloud(view, cloud.xyz, chunks=cloud.chunks)
            if len(idx) == 0:
                continue
            raw = front_buffer(view, idx, uv, dep, occlusion_cells=1)  # no hidden test
            c = raw.cell_px
            gh, gw = raw.index.shape
            yy, xx = np.mgrid[0:gh, 0:gw]
            uvc = np.stack([(xx.ravel() + 0.5) * c, (yy.ravel() + 0.5) * c], axis=1)
            uvc = np.minimum(uvc, [view.width - 0.5, view.height - 0.5])
            rays_w = view.rays(uvc) @ view.rotation  # z = 1 in the camera: t is the depth
            origin = np.repeat(view.centre_local[None], len(rays_w), axis=0)
            hit = scene.cast_rays(o3d.core.Tensor(np.c_[origin, rays_w].astype(np.float32)))
            t = hit["t_hit"].numpy().reshape(gh, gw)
            tol = cfg.depth_tolerance_rel * t + cfg.depth_tolerance_m
            has = (raw.index >= 0) & np.isfinite(t)
            with np.errstate(invalid="ignore"):  # empty cells and rays that hit nothing
                visible = has & (np.abs(raw.depth - t) <= tol)
                hidden = has & (raw.depth > t + tol)
            tt = np.where(np.isfinite(t), t, 1e6).astype(np.float32)
            k3 = np.ones((3, 3), np.uint8)
            jump = cv2.dilate(tt, k3) - cv2.erode(tt, k3) > 0.05 + 0.02 * tt
            edge = cv2.dilate(jump.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
            row = {"hidden": int(hidden.sum()), "visible": int(visible.sum()),
                   "visible_edge": int((visible & edge).sum()),
                   "hidden_edge": int((hidden & edge).sum())}  # fmt: skip
            for label, past in (("reach", True), ("stop", False)):
                fb = front_buffer(view, idx, uv, dep, cell_px=c,
                                  occlusion_cells=cfg.occlusion_cells,
                                  depth_tolerance_rel=cfg.depth_tolerance_rel,
                                  depth_tolerance_m=cfg.depth_tolerance_m,
                                  point_spacing_m=spacing,
                                  max_incidence_deg=cfg.max_incidence_deg,
                                  reach_past_silhouettes=past)  # fmt: skip
                kept = fb.index >= 0
                row[f"{label}_kh"] = int((kept & hidden).sum())
                row[f"{label}_dv"] = int((~kept & visible).sum())
                row[f"{label}_kh_edge"] = int((kept & hidden & edge).sum())
                row[f"{label}_dv_edge"] = int((~kept & visible & edge).sum())
            rows.append(row)
    tot = {k: sum(r[k] for r in rows) for k in rows[0]}

    def pct(a: str, b: str) -> float:
        return 100.0 * tot[a] / max(tot[b], 1)

    table = [
        {"fill": label, "photos": len(rows), "visible": tot["visible"], "hidden": tot["hidden"],
         "kept_hidden_pct": pct(f"{label}_kh", "hidden"),
         "dropped_visible_pct": pct(f"{label}_dv", "visible"),
         "kept_hidden_at_silhouettes_pct": pct(f"{label}_kh_edge", "hidden_edge"),
         "dropped_visible_at_silhouettes_pct": pct(f"{label}_dv_edge", "visible_edge")}
        for label in ("reach", "stop")
    ]  # fmt: skip
    print_table(table)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "bench_mapping")
    ap.add_argument("--images", type=int, default=48, help="photos per date")
    ap.add_argument("--width", type=int, default=4000, help="photo width (px); height is 3/4")
    ap.add_argument("--standoff", type=float, default=3.0, help="side-pass standoff (m)")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--cracks", type=int, default=30)
    ap.add_argument("--cloud-points", type=int, default=1_000_000)
    ap.add_argument("--methods", default="zbuffer,nearest")
    ap.add_argument("--detector", action="store_true", help="also rows with detector masks")
    ap.add_argument(
        "--widths", default="mask,photometric",
        help="width methods of the z-buffer rows (mask, photometric; gauged rows follow --gauges)",
    )  # fmt: skip
    ap.add_argument(
        "--gauges", type=int, default=5,
        help="cracks read on site per date to calibrate photometric widths (0: no such row); "
        "width figures of every row leave them out",
    )  # fmt: skip
    ap.add_argument(
        "--timing", action="store_true",
        help="only time the stage (truth masks) with 1 and 2 worker processes",
    )  # fmt: skip
    ap.add_argument(
        "--visibility", type=int, default=0, metavar="EVERY",
        help="only score the z-buffer's visibility against ray-cast truth, on every "
        "EVERY-th photo of each date",
    )  # fmt: skip
    ap.add_argument(
        "--gauge-seed", default="1",
        help="which cracks are read on site: a seed, or seeds (1,2,3,4: one calibrated row each)",
    )  # fmt: skip
    ap.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE",
        help="override a MappingConfig field of every row (JSON value), repeatable",
    )  # fmt: skip
    args = ap.parse_args(argv)

    from bridge_pipeline.mapping import MappingConfig, MappingError, run_mapping
    from bridge_pipeline.synthetic import generate, sample_config

    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in {f.name for f in dataclasses.fields(MappingConfig)}:
            ap.error(f"--set {item}: MappingConfig has no field {key!r}")
        overrides[key] = json.loads(value)
    work = args.work
    t0 = time.perf_counter()
    cfg = sample_config(bridge_id="MAP-BENCH", seed=args.seed, n_images=args.images,
                        width_px=args.width, height_px=args.width * 3 // 4,
                        standoff_m=args.standoff, cracks=args.cracks,
                        new_cracks_per_date=6)  # fmt: skip
    ups = generate(cfg, work / "landing", workers=2)
    print(f"... flight ready ({time.perf_counter() - t0:.0f} s)", flush=True)
    if args.timing:
        return _timing(work, ups)
    if args.visibility:
        for up in ups:  # the stages' true poses and labelled cloud, as the other rows use
            _truth_inputs(work, up, args.cloud_points)
        return _visibility(work, ups, args.visibility)
    sets = ["truth"] + (["detector"] if args.detector else [])
    rows, lengths = [], {}
    for up in ups:
        st, sparse, cloud = _truth_inputs(work, up, args.cloud_points)
        truth = _truth_table(up)
        scenes = _element_surfaces(up)
        for masks in sets:
            if masks == "truth":
                ddir = truth_defect_stage(up, st / "defects_truth")
            else:
                ddir = st / "defects_detector"
                if not (ddir / "defects.parquet").is_file():
                    from bridge_pipeline.defects import process_images

                    process_images(sorted(up.glob("*.JPG")), ddir, workers=2)
            runs = [(m, "mask") for m in args.methods.split(",")]
            if "mask" not in args.widths.split(","):
                runs = [r for r in runs if r[0] != "zbuffer"]
            if "photometric" in args.widths.split(","):
                runs.insert(
                    1 if runs and runs[0][0] == "zbuffer" else 0, ("zbuffer", "photometric")
                )
            # One calibrated row per draw of read cracks (the first draw's cracks are also
            # left out of the other rows' width figures).
            draws: dict[str, tuple[Path, frozenset]] = {}
            if args.gauges > 0:
                for i, seed in enumerate(int(x) for x in str(args.gauge_seed).split(",")):
                    label = "gauged" if i == 0 else f"gauged-s{seed}"
                    csv = st / ("crack_gauges.csv" if i == 0 else f"crack_gauges_s{seed}.csv")
                    draws[label] = (
                        csv,
                        frozenset(write_gauges(up, sparse, truth, args.gauges, seed, csv)),
                    )
                    runs.insert(2 + i, ("zbuffer", label))
            first_draw = next(iter(draws.values()), (None, frozenset()))[1]
            if masks == "detector":  # the report's method on the truth masks says enough
                runs = [r for r in runs if r[0] != "nearest"]
            for method, widths in runs:
                out = work / "mapped" / up.name / f"{masks}-{method}-{widths}"
                if out.exists():
                    import shutil

                    shutil.rmtree(out)
                cfg = MappingConfig(
                    method=method,
                    width_method="photometric" if widths in draws else widths,
                    **overrides,
                )
                gcsv, gauged = draws.get(widths, (None, first_draw))
                try:
                    res = run_mapping(sparse, st / "no_cloud", ddir, out, elements_dir=cloud,
                                      images_dir=up, config=cfg, gauges_csv=gcsv)  # fmt: skip
                except MappingError as exc:
                    if widths not in draws:
                        raise
                    # too few readings on mapped cracks: the stage stops, as it should
                    rows.append({"date": up.name, "masks": masks, "method": method,
                                 "widths": widths, "failed": str(exc)[:90]})  # fmt: skip
                    print_table(rows[-1:])
                    continue
                figs, lens = score(res.defects, truth, scenes, gauged)
                cands = pd.read_parquet(out / "candidates.parquet")
                figs["candidates"] = len(cands)
                if len(cands):  # what the confirmation cost in recall
                    both = pd.concat([res.defects, cands], ignore_index=True)
                    figs["found_with_candidates"] = score(both, truth, scenes, gauged)[0]["found"]
                else:
                    figs["found_with_candidates"] = figs["found"]
                if widths in draws:
                    cal = res.summary["width_calibration"]
                    figs.update(cal_model=cal["model"], per_gsd_from=cal.get("per_gsd_source"),
                                offset_mm=cal["offset_mm"],
                                per_gsd=cal["per_gsd"], gauges_used=cal["used"],
                                gauge_resid_mm=cal["residual_median_mm"])  # fmt: skip
                lengths[(up.name, masks, method, widths)] = lens
                s = res.summary
                row = {"date": up.name, "masks": masks, "method": method, "widths": widths,
                       **figs,
                       "s_per_img": s["seconds_per_image_mean"],
                       "photo_read_s": s["seconds_photo_read"] / max(s["images_mapped"], 1),
                       **{k: s["observations"][k]
                          for k in ("no_surface", "grazing", "off_plane")}}  # fmt: skip
                rows.append(row)
                print_table(rows[-1:])
    # Growth through the damage-cube stage itself: date 2's cubes matched to date 1's.
    for row in rows:
        if row["date"] != ups[1].name or "failed" in row:
            continue
        first = work / "mapped" / ups[0].name / f"{row['masks']}-{row['method']}-{row['widths']}"
        if not (first / "defects3d.parquet").is_file():
            continue  # that set's first date did not map (see its row)
        row.update(_growth_figures(work, ups, row["masks"], row["method"], row["widths"]))
    print()
    gsd = 1000 * args.standoff / (args.width * 0.75)
    print(f"flight: {args.images} photos per date at {args.width} px, standoff {args.standoff} m "
          f"(about {gsd:.1f} mm GSD), seed {args.seed}; cloud {args.cloud_points:,} points "
          "on the true surfaces; true poses")  # fmt: skip
    print_table(rows)
    (work / "bench_mapping.json").write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
