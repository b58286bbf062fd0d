"""Ground truth for the growth bench, from a synthetic upload's ``_truth/`` folder.

- :func:`truth_sparse_stage` writes the true cameras as a sparse-reconstruction stage
  folder (``model/`` + ``georeference.json``) with the labelled surface points as sparse
  points, so pairing and growth run without the slow reconstruction.
- :func:`grown_polylines_world` gives, per crack, the parts that are new at the later date
  (tips that grew, and whole new cracks) in world coordinates.
- :func:`project_polylines` projects world polylines into a photo with its true pose and
  keeps the visible samples.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pycolmap

from bridge_pipeline.reconstruction.georef import Georeference


def read_records(path: Path) -> list[dict]:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def truth_sparse_stage(
    upload: Path, stage_dir: Path, *, origin_shift_m=(0.0, 0.0, 0.0), max_points: int = 60000
) -> Path:
    """Write the true model of ``upload`` as a georeferenced sparse stage folder.

    ``origin_shift_m`` moves the local origin (the model is shifted the other way), to
    exercise pairing across models with different local origins.
    """
    truth = upload / "_truth"
    meta = json.loads((truth / "truth.json").read_text(encoding="utf-8"))
    shift = np.asarray(origin_shift_m, float)
    rec = pycolmap.Reconstruction(truth / "colmap")
    pts = np.load(truth / "surface_points.npz")
    xyz = pts["xyz_world_m"]
    bridge = pts["class_code"] == 17
    xyz = xyz[bridge]
    rng = np.random.default_rng(0)
    if len(xyz) > max_points:
        xyz = xyz[rng.choice(len(xyz), max_points, replace=False)]
    for p in xyz - shift:
        rec.add_point3D(p, pycolmap.Track(), np.array([128, 128, 128], np.uint8))
    if np.any(shift):
        rec.transform(pycolmap.Sim3d(1.0, pycolmap.Rotation3d(), -shift))
    (stage_dir / "model").mkdir(parents=True, exist_ok=True)
    rec.write(stage_dir / "model")
    origin = np.asarray(meta["frame"]["origin_projected_m"], float) + shift
    geo = Georeference(
        georeferenced=True,
        epsg=int(meta["frame"]["epsg"]),
        crs_name=f"EPSG:{meta['frame']['epsg']}",
        crs_source="synthetic truth",
        origin_crs_m=tuple(origin.tolist()),
        method="truth",
    )
    (stage_dir / "georeference.json").write_text(json.dumps(geo.to_dict(), indent=1))
    return stage_dir


def _find_run(later: np.ndarray, earlier: np.ndarray) -> tuple[int, int] | None:
    """Start and stop of ``earlier`` as a contiguous run of ``later`` (either direction)."""
    if len(earlier) == 0:
        return None
    d = np.linalg.norm(later - earlier[0], axis=1)
    i = int(np.argmin(d))
    if d[i] > 1e-4:
        return None
    j = i + len(earlier)
    if j <= len(later) and np.allclose(later[i:j], earlier, atol=1e-4):
        return i, j
    j = i - len(earlier) + 1
    if j >= 0 and np.allclose(later[j : i + 1][::-1], earlier, atol=1e-4):
        return j, i + 1
    return None


def grown_polylines_world(
    previous_defects: list[dict], current_defects: list[dict], *, with_widths: bool = False
) -> dict:
    """``{defect_id: [polyline (n, 3)]}``: crack parts present now and not before.

    Tips added to a crack (the earlier polyline is an exact run of the later one) and
    every polyline of a new crack. Area defects (spalls, pattern cracking) are left out:
    the floors are on crack length. With ``with_widths`` each part is a pair
    ``(polyline (n, 3), widths_mm (n,))``, the current date's opening at each vertex.
    """
    prev = {d["defect_id"]: d for d in previous_defects}
    out: dict[str, list] = {}
    for d in current_defects:
        if d["kind"] != "crack":
            continue
        lines = [np.asarray(p, float) for p in d["polylines_world_m"]]
        widths = [np.asarray(w, float) for w in d["widths_mm"]]
        if d["defect_id"] not in prev:
            grown = list(zip(lines, widths, strict=True))
        else:
            before = [np.asarray(p, float) for p in prev[d["defect_id"]]["polylines_world_m"]]
            grown = []
            for k, (line, w) in enumerate(zip(lines, widths, strict=True)):
                if k >= len(before):
                    grown.append((line, w))
                    continue
                run = _find_run(line, before[k])
                if run is None:
                    continue
                i, j = run
                if i > 0:
                    grown.append((line[: i + 1], w[: i + 1]))
                if j < len(line):
                    grown.append((line[j - 1 :], w[j - 1 :]))
        grown = [g for g in grown if len(g[0]) >= 2]
        if grown:
            out[d["defect_id"]] = grown if with_widths else [g[0] for g in grown]
    return out


def camera_projector(upload: Path):
    """``{name: project(xyz_world) -> (uv_px (n, 2), inside (n,))}`` with true poses."""
    rec = pycolmap.Reconstruction(upload / "_truth" / "colmap")
    out = {}
    for iid in rec.reg_image_ids():
        im = rec.image(iid)
        cam = rec.camera(im.camera_id)
        pose = im.cam_from_world()
        r = np.asarray(pose.rotation.matrix())
        t = np.asarray(pose.translation)

        def project(xyz, r=r, t=t, cam=cam):
            c = np.asarray(xyz, float) @ r.T + t
            uv = np.full((len(c), 2), np.nan)
            front = c[:, 2] > 1e-3
            if front.any():
                uv[front] = np.asarray(cam.img_from_cam(c[front]))
            inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width)
            inside &= (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
            return uv, inside

        out[im.name] = project
    return out


def densify(line: np.ndarray, step_m: float = 0.002, values: np.ndarray | None = None):
    """Points every ``step_m`` along ``line``; with ``values`` (one per vertex) also those
    values interpolated linearly, as ``(points, values)``."""
    seg = np.diff(line, axis=0)
    out = [line[:1]]
    vals = [] if values is None else [np.asarray(values[:1], float)]
    for k, (a, s) in enumerate(zip(line[:-1], seg, strict=True)):
        n = max(1, int(np.ceil(np.linalg.norm(s) / step_m)))
        t = np.arange(1, n + 1) / n
        out.append(a + s * t[:, None])
        if values is not None:
            vals.append(values[k] + (values[k + 1] - values[k]) * t)
    pts = np.concatenate(out)
    return pts if values is None else (pts, np.concatenate(vals))


def truth_growth_widths(
    grown: dict,
    mask_values: dict[str, int],
    project,
    truth_mask: np.ndarray,
    shape: tuple[int, int],
) -> np.ndarray:
    """A thin (1 px) raster of the grown crack parts visible in one photo, each pixel the
    crack's opening there (mm, float32; 0 = no grown part).

    ``grown`` comes from :func:`grown_polylines_world` with ``with_widths=True``. A sample
    counts as visible when the truth mask holds its defect at or next to the pixel.
    """
    out = np.zeros(shape, np.float32)
    h, w = shape
    near = cv2.dilate(truth_mask.astype(np.uint16), np.ones((5, 5), np.uint8))
    for did, parts in grown.items():
        mv = mask_values[did]
        for line, widths in parts:
            xyz, wmm = densify(line, values=widths)
            uv, inside = project(xyz)
            if not inside.any():
                continue
            px = np.floor(uv[inside]).astype(int)
            wmm = wmm[inside]
            vis = near[px[:, 1].clip(0, h - 1), px[:, 0].clip(0, w - 1)] == mv
            r, c = px[vis, 1], px[vis, 0]
            np.maximum.at(out, (r, c), np.maximum(wmm[vis], 1e-3).astype(np.float32))
    return out
