"""Stage entry point: defect masks + camera model + cloud in, defects in 3-D out.

``run_mapping`` is what the Dagster asset ``mapped_defects`` calls. It writes into an
empty folder the store swaps in whole::

    out_dir/
        defects3d.parquet     one row per physical defect (columns: DEFECTS3D_COLUMNS)
        observations.parquet  one row per defect and photo it was lifted from
        mapping.json          summary: counts, timings, config, cloud used
        preview_top.png       the cloud from above, defects in red (cracks) / orange (areas)
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import atomic_file, write_text_atomic
from bridge_pipeline.core.contracts import CANDIDATES_COLUMNS, DEFECTS3D_COLUMNS
from bridge_pipeline.core.imagefile import write_image_atomic
from bridge_pipeline.core.workers import n_workers as count_workers
from bridge_pipeline.core.workers import one_thread_per_process
from bridge_pipeline.mapping.config import CODE_VERSION, MappingConfig
from bridge_pipeline.mapping.confirm import (
    Support,
    confirm_defects,
    mask_reader,
    require_element,
)
from bridge_pipeline.mapping.gauges import (
    GAUGES_FILE,
    GaugeError,
    calibrate_defects,
    fit_width_calibration,
    read_crack_gauges,
    reading_rows,
    view_slope,
    widths_at_marks,
)
from bridge_pipeline.mapping.merge import MappedDefect, merge_observations
from bridge_pipeline.mapping.observe import Cloud, Observation, observe_image
from bridge_pipeline.mapping.project import views_from_reconstruction

__all__ = [
    "CANDIDATES_FILE",
    "DEFECTS3D_COLUMNS",
    "DEFECTS3D_FILE",
    "MappingError",
    "MappingResult",
    "defects3d_table",
    "load_cloud",
    "read_candidates",
    "read_defects3d",
    "run_mapping",
]

DEFECTS3D_FILE = "defects3d.parquet"
CANDIDATES_FILE = "candidates.parquet"
OBSERVATIONS_FILE = "observations.parquet"
SUMMARY_FILE = "mapping.json"
PREVIEW_FILE = "preview_top.png"


class MappingError(RuntimeError):
    """The inputs cannot be mapped (message says what to do)."""


@dataclasses.dataclass(frozen=True)
class MappingResult:
    out_dir: Path
    summary: dict[str, Any]
    defects: pd.DataFrame


def load_cloud(cloud_dir: Path, elements_dir: Path | None) -> tuple[Cloud, str]:
    """The labelled cloud of ``element_labels`` when there is one, else the plain cloud."""
    from bridge_pipeline.elements.io import read_inspection_cloud

    try:
        c = read_inspection_cloud(elements_dir, cloud_dir)
    except FileNotFoundError as exc:
        raise MappingError(str(exc)) from exc
    return Cloud(np.ascontiguousarray(c.xyz), c.element_index), c.source


def _read_mask(path: Path) -> np.ndarray:
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise MappingError(f"cannot read the defect mask {path}: rerun defect_masks")
    return m


def _read_photo(images_dir: Path, name: str) -> np.ndarray | None:
    """The grey photo of a mask name (sub-folders appear in names as ``__``)."""
    rel = Path(name.replace("__", "/"))
    for path in sorted((images_dir / rel.parent).glob(f"{rel.name}.*")):
        if path.suffix.lower() in (".jpg", ".jpeg", ".png", ".tif", ".tiff"):
            img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if img is not None:
                return img
    return None


@dataclasses.dataclass(frozen=True)
class _PhotoContext:
    views: dict
    cloud: Cloud
    config: MappingConfig
    defects_dir: Path
    images_dir: Path | None


def _map_photo(ctx: _PhotoContext, name: str, rows: list[dict]):
    """One photo's observations: ``(name, observations, counts, seconds, photo_read_s,
    photo_missing)``; ``photo_missing``: photometric widths wanted the photo and it was
    not found (its cracks then have mask widths)."""
    t1 = time.perf_counter()
    mask = _read_mask(ctx.defects_dir / "masks" / f"{name}.png")
    gray, read_s = None, 0.0
    if (
        ctx.config.width_method == "photometric"
        and ctx.images_dir is not None
        and any(r["type"] == "crack" for r in rows)
    ):
        t_io = time.perf_counter()
        gray = _read_photo(ctx.images_dir, name)
        read_s = time.perf_counter() - t_io
        missing = gray is None
    else:
        missing = False
    obs, c = observe_image(ctx.views[name], mask, rows, ctx.cloud, ctx.config, gray=gray)
    return name, obs, c, time.perf_counter() - t1, read_s, missing


_WORKER: _PhotoContext | None = None


def _worker_init(sparse_dir: Path, cloud: Cloud, cfg: MappingConfig, defects_dir, images_dir):
    from bridge_pipeline.reconstruction import load_sparse_model

    one_thread_per_process()
    global _WORKER
    views = views_from_reconstruction(load_sparse_model(sparse_dir).reconstruction)
    _WORKER = _PhotoContext(views, cloud, cfg, defects_dir, images_dir)


def _map_photo_in_worker(job: tuple[str, list[dict]]):
    assert _WORKER is not None, "worker not initialised"
    return _map_photo(_WORKER, *job)


def _width_method_label(cfg: MappingConfig, images_dir: Path | None, missing: int) -> str:
    if cfg.width_method == "mask":
        return "mask"
    if images_dir is None:
        return "mask (no photos given)"
    if missing:
        return f"photometric ({missing} photos not found: mask widths there)"
    return "photometric"


def _element_rows(elements: pd.DataFrame | None) -> dict[int, dict[str, Any]]:
    if elements is None or elements.empty:
        return {}
    return {int(r["element_index"]): r for r in elements.to_dict("records")}


def defects3d_table(
    defects: list[MappedDefect],
    elements: pd.DataFrame | None = None,
    georeference: Any = None,
    support: list[Support] | None = None,
    *,
    key_prefix: str = "M",
) -> pd.DataFrame:
    """The ``defects3d.parquet`` table of merged defects (see DEFECTS3D_COLUMNS); with
    ``support`` (:func:`~bridge_pipeline.mapping.confirm.confirm_defects`) the photos
    that look at and detect each defect."""
    el = _element_rows(elements)
    rows = []
    georef = bool(georeference is not None and getattr(georeference, "georeferenced", False))
    for i, d in enumerate(defects):
        e = el.get(d.element_index, {})
        best = d.best
        crs = georeference.to_crs(d.centroid[None])[0] if georef else np.full(3, np.nan)
        aashto = e.get("aashto_element")
        rows.append(
            {
                "defect_key": f"{key_prefix}{i + 1:04d}",
                "type": d.type,
                "element_id": str(e.get("element_id", "") or ""),
                "element_name": str(e.get("name", "") or ""),
                "element_type": str(e.get("type", "") or ""),
                "aashto_element": None if aashto is None or pd.isna(aashto) else int(aashto),
                "centroid_x_m": d.centroid[0],
                "centroid_y_m": d.centroid[1],
                "centroid_z_m": d.centroid[2],
                "easting_m": crs[0],
                "northing_m": crs[1],
                "height_m": crs[2],
                "epsg": int(georeference.epsg) if georef and georeference.epsg else 0,
                "normal_x": d.normal[0],
                "normal_y": d.normal[1],
                "normal_z": d.normal[2],
                "box_u_x": d.axis_u[0],
                "box_u_y": d.axis_u[1],
                "box_u_z": d.axis_u[2],
                "box_v_x": d.axis_v[0],
                "box_v_y": d.axis_v[1],
                "box_v_z": d.axis_v[2],
                "box_extent_u_m": d.extent_u_m,
                "box_extent_v_m": d.extent_v_m,
                "length_m": d.length_m,
                "max_width_mm": d.max_width_mm,
                "mean_width_mm": d.mean_width_mm,
                "area_m2": d.area_m2,
                "polyline_local_m": np.round(d.polyline, 5).tolist(),
                "n_views": len(d.observations),
                "length_views": d.length_views,
                "images": sorted({o.image for o in d.observations}),
                "best_image": best.image,
                "best_image_defect_id": best.defect_id,
                "gsd_mm": best.gsd_mm,
                "width_gsd_mm": d.width_gsd_mm,
                "score": max(o.score for o in d.observations),
                "views_looking": len(support[i].looking) if support else 0,
                "views_detecting": len(support[i].detecting) if support else 0,
            }
        )
    df = pd.DataFrame(rows, columns=list(DEFECTS3D_COLUMNS))
    df["aashto_element"] = df["aashto_element"].astype("Int64")
    for c in ("n_views", "length_views", "best_image_defect_id", "epsg"):
        df[c] = df[c].astype("int64")
    for c in ("views_looking", "views_detecting"):
        df[c] = df[c].astype("int64")
    floats = [
        c
        for c in DEFECTS3D_COLUMNS
        if (c.endswith(("_m", "_mm", "_m2")) or c.startswith(("normal_", "box_")) or c == "score")
        and c != "polyline_local_m"
    ]
    df[floats] = df[floats].astype("float64")
    for c in ("defect_key", "type", "element_id", "element_name", "element_type", "best_image"):
        df[c] = df[c].astype(str)
    return df


def candidates_table(
    defects: list[MappedDefect],
    support: list[Support],
    elements: pd.DataFrame | None = None,
    georeference: Any = None,
) -> pd.DataFrame:
    """The ``candidates.parquet`` table (CANDIDATES_COLUMNS): the defects3d columns of the
    unconfirmed defects, keys ``C0001``..., and why each is unconfirmed."""
    df = defects3d_table(defects, elements, georeference, support, key_prefix="C")
    df["confirm_reason"] = pd.Series([s.reason for s in support], dtype=str)
    return df[list(CANDIDATES_COLUMNS)]


def read_defects3d(stage_dir: Path) -> pd.DataFrame:
    return pd.read_parquet(Path(stage_dir) / DEFECTS3D_FILE)


def read_candidates(stage_dir: Path) -> pd.DataFrame:
    """The unconfirmed defects (empty, with the columns, for a stage written before)."""
    path = Path(stage_dir) / CANDIDATES_FILE
    if not path.is_file():
        return pd.DataFrame(columns=list(CANDIDATES_COLUMNS))
    return pd.read_parquet(path)


_CANDIDATE_KINDS = ("too_few_views", "low_share", "off_element")


def _confirmation_summary(cfg: MappingConfig, support: list[Support], seconds: float) -> dict:
    unconfirmed = [s for s in support if not s.confirmed]
    reasons = {k: sum(s.kind == k for s in unconfirmed) for k in _CANDIDATE_KINDS}
    return {
        "rule": (
            f"detected in >= {cfg.confirm_min_views} photos and in >= "
            f"{100 * cfg.confirm_min_share:.0f} % of the photos that see the spot with the "
            f"crack's width >= {cfg.confirm_min_width_gsd} px or the area >= "
            f"{cfg.confirm_min_area_px:.0f} px"
        ),
        "confirmed": len(support) - len(unconfirmed),
        "candidates": len(unconfirmed),
        "candidates_by_reason": reasons,
        "seconds": round(seconds, 3),
    }


def _observation_rows(defects: list[MappedDefect], table: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for d, key in zip(defects, table["defect_key"], strict=True):
        for o in d.observations:
            rows.append(
                {
                    "defect_key": key,
                    "image": o.image,
                    "defect_id": o.defect_id,
                    "type": o.type,
                    "element_index": o.element_index,
                    "element_share": o.element_share,
                    "centroid_x_m": o.centroid[0],
                    "centroid_y_m": o.centroid[1],
                    "centroid_z_m": o.centroid[2],
                    "length_m": o.length_m,
                    "max_width_mm": o.max_width_mm,
                    "mean_width_mm": o.mean_width_mm,
                    "area_m2": o.area_m2,
                    "gsd_mm": o.gsd_mm,
                    "truncated": o.truncated,
                    "plane_rms_mm": o.plane_rms_mm,
                    "width_gsd_mm": o.width_gsd_mm,
                }
            )
    return pd.DataFrame(rows)


def _preview(cloud: Cloud, defects: list[MappedDefect], path: Path, size: int = 1000) -> None:
    xyz = cloud.xyz
    if len(xyz) == 0:
        return
    rng = np.random.default_rng(0)
    pts = xyz[rng.choice(len(xyz), min(len(xyz), 400_000), replace=False)]
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    span = float(max(hi - lo)) or 1.0
    s = (size - 20) / span
    w, h = int((hi[0] - lo[0]) * s) + 20, int((hi[1] - lo[1]) * s) + 20
    img = np.full((h, w, 3), 40, np.uint8)
    px = ((pts[:, :2] - lo) * s + 10).astype(int)
    img[h - 1 - px[:, 1], px[:, 0]] = (150, 150, 150)
    for d in defects:
        colour = (0, 0, 255) if d.type == "crack" else (0, 140, 255)
        line = ((d.polyline[:, :2] - lo) * s + 10).astype(np.int32)
        line[:, 1] = h - 1 - line[:, 1]
        if len(line) >= 2:
            cv2.polylines(img, [line.reshape(-1, 1, 2)], d.type != "crack", colour, 2)
        c = ((d.centroid[:2] - lo) * s + 10).astype(int)
        cv2.circle(img, (int(c[0]), int(h - 1 - c[1])), 4, colour, -1)
    write_image_atomic(path, img)


def _site_readings(
    gauges: pd.DataFrame | None,
    problem: str,
    views: dict[str, Any],
    merged: list[MappedDefect],
    calibrating: bool,
    photos_missing: int,
    images_dir: Path | None,
) -> tuple[list[MappedDefect], dict[str, Any]]:
    """The merged defects, calibrated to the site readings when ``calibrating``, and the
    ``width_calibration`` record of ``mapping.json`` (``problem``: why the readings
    could not be read, when they could not)."""
    if gauges is None:
        why = f"{GAUGES_FILE} not read: {problem}" if problem else f"no {GAUGES_FILE} in the upload"
        return merged, {"applied": False, "why": why}
    photo_mm = widths_at_marks(gauges, views, merged)
    if not calibrating:
        return merged, {
            "applied": False,
            "why": "mask widths are not calibrated (use the photometric preset)",
            "readings": reading_rows(gauges, photo_mm),
        }
    if photos_missing:
        raise MappingError(
            f"{photos_missing} photo(s) with cracks were not found in {images_dir}, so "
            "their widths are mask widths and cannot be calibrated with "
            f"{GAUGES_FILE}: rerun flight_images, or map with mask widths"
        )
    try:
        calibration = fit_width_calibration(gauges, photo_mm, view_slope(merged))
    except GaugeError as exc:
        raise MappingError(str(exc)) from exc
    return calibrate_defects(merged, calibration), {"applied": True, **calibration.to_dict()}


def run_mapping(
    sparse_dir: Path,
    cloud_dir: Path,
    defects_dir: Path,
    out_dir: Path,
    *,
    elements_dir: Path | None = None,
    images_dir: Path | None = None,
    gauges_csv: Path | None = None,
    config: MappingConfig | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> MappingResult:
    """Map the defects of one inspection into 3-D and write ``out_dir``.

    Parameters
    ----------
    sparse_dir : Path
        ``sparse_reconstruction`` folder (model with distortion, ``georeference.json``).
    cloud_dir : Path
        ``georeferenced_cloud`` folder (``cloud_local.ply``).
    defects_dir : Path
        ``defect_masks`` folder (``defects.parquet``, ``masks/<name>.png``).
    out_dir : Path
        Empty folder to write into.
    elements_dir : Path, optional
        ``element_labels`` folder; its labelled cloud is used (and each defect gets its
        element) when it exists.
    images_dir : Path, optional
        The photos (``<name>.*``), read when ``config.width_method`` is ``photometric``.
    gauges_csv : Path, optional
        The upload's ``crack_gauges.csv`` (site readings of crack widths,
        :mod:`bridge_pipeline.mapping.gauges`). With photometric widths they calibrate
        every crack's widths (:func:`~bridge_pipeline.mapping.gauges.fit_width_calibration`);
        with mask widths they are compared only. ``mapping.json`` has each reading and the
        width and GSD the photos gave for its crack.
    workers : int, optional
        Processes mapping photos in parallel (default: the cores, at most 4; 1 maps in this
        process). Each worker loads the model and receives the cloud once.
    """
    from bridge_pipeline.reconstruction import load_sparse_model

    cfg = config or MappingConfig()
    t0 = time.perf_counter()
    try:
        model = load_sparse_model(Path(sparse_dir))
    except FileNotFoundError as exc:
        raise MappingError(str(exc)) from exc
    views = views_from_reconstruction(model.reconstruction)
    cloud, cloud_source = load_cloud(Path(cloud_dir), elements_dir)
    if len(cloud.xyz) == 0:
        raise MappingError(f"the cloud in {cloud_dir} is empty: rerun georeferenced_cloud")
    cloud = cloud.chunked(2.0)
    table_path = Path(defects_dir) / "defects.parquet"
    if not table_path.is_file():
        raise MappingError(f"no defect table at {table_path}: run defect_masks first")
    table = pd.read_parquet(table_path)
    elements = None
    if elements_dir is not None and (Path(elements_dir) / "elements.parquet").is_file():
        elements = pd.read_parquet(Path(elements_dir) / "elements.parquet")
    t_load = time.perf_counter() - t0
    observations: list[Observation] = []
    counts = {
        "mapped": 0,
        "no_surface": 0,
        "grazing": 0,
        "off_plane": 0,
        "no_component": 0,
        "not_registered": 0,
    }
    per_image_s: list[float] = []
    io_s = 0.0
    gauges, gauge_problem = None, ""
    calibrating = cfg.width_method == "photometric" and images_dir is not None
    if gauges_csv is not None and Path(gauges_csv).is_file():
        try:
            gauges = read_crack_gauges(Path(gauges_csv))
        except GaugeError as exc:
            if calibrating:  # the widths would be wrong by the margin: stop
                raise MappingError(str(exc)) from exc
            gauge_problem = str(exc)  # mask widths only compare to them: note and go on
    names = sorted(table["image"].unique()) if len(table) else []
    jobs = []
    for name, group in table.groupby("image", sort=True) if len(table) else ():
        rows = group.to_dict("records")
        if name not in views:
            counts["not_registered"] += len(rows)
            continue
        jobs.append((name, rows))
    t_wall = time.perf_counter()
    ctx = _PhotoContext(
        views, cloud, cfg, Path(defects_dir), Path(images_dir) if images_dir else None
    )
    n_workers = count_workers(workers, len(jobs))
    if n_workers == 1:
        results = (_map_photo(ctx, *job) for job in jobs)
        pool = None
    else:
        import concurrent.futures
        import multiprocessing

        pool = concurrent.futures.ProcessPoolExecutor(
            n_workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
            initargs=(Path(sparse_dir), cloud, cfg, ctx.defects_dir, ctx.images_dir),
        )
        results = pool.map(_map_photo_in_worker, jobs, chunksize=2)
    t_first = None
    photos_missing = 0
    try:
        for i, (name, obs, c, secs, read_s, missing) in enumerate(results):
            if t_first is None:
                t_first = time.perf_counter()
            photos_missing += int(missing)
            per_image_s.append(secs)
            io_s += read_s
            observations.extend(obs)
            for k, v in c.items():
                counts[k] += v
            if progress:
                progress(i + 1, len(jobs), name)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    t_end = time.perf_counter()
    wall_per_image = (t_end - t_wall) / max(len(jobs), 1)
    # after the first photo's result: the workers are up (a long flight's rate)
    steady = (t_end - t_first) / (len(jobs) - 1) if t_first and len(jobs) > 1 else wall_per_image
    t2 = time.perf_counter()
    merged = merge_observations(observations, cfg)
    t_merge = time.perf_counter() - t2
    merged, gauge_summary = _site_readings(
        gauges, gauge_problem, views, merged, calibrating, photos_missing, images_dir
    )
    t3 = time.perf_counter()
    support = confirm_defects(merged, views, cloud, cfg, mask_reader(Path(defects_dir)))
    from bridge_pipeline.elements.io import no_bridge_reason

    no_bridge = no_bridge_reason(elements_dir) if cloud_source == "element_labels" else None
    if cloud_source == "element_labels" and cfg.confirm_on_element:
        support = require_element(merged, support, no_bridge)
    t_confirm = time.perf_counter() - t3
    pairs = list(zip(merged, support, strict=True))
    candidates = candidates_table(
        [d for d, s in pairs if not s.confirmed],
        [s for _, s in pairs if not s.confirmed],
        elements,
        model.georeference,
    )
    merged = [d for d, s in pairs if s.confirmed]
    df = defects3d_table(merged, elements, model.georeference, [s for _, s in pairs if s.confirmed])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_file(out_dir / DEFECTS3D_FILE) as tmp:
        df.to_parquet(tmp, index=False)
    with atomic_file(out_dir / CANDIDATES_FILE) as tmp:
        candidates.to_parquet(tmp, index=False)
    with atomic_file(out_dir / OBSERVATIONS_FILE) as tmp:
        _observation_rows(merged, df).to_parquet(tmp, index=False)
    _preview(cloud, merged, out_dir / PREVIEW_FILE)
    geo = model.georeference
    summary = {
        "defects": len(df),
        "candidates": len(candidates),
        "confirmation": _confirmation_summary(cfg, support, t_confirm),
        "defects_by_type": {k: int(v) for k, v in df["type"].value_counts().items()},
        "defects_without_element": int((df["element_id"] == "").sum()),
        "observations": counts,
        "images_with_defects": len(names),
        "images_mapped": len(per_image_s),
        "seconds": round(time.perf_counter() - t0, 3),
        "seconds_load": round(t_load, 3),
        "seconds_per_image_mean": round(float(np.mean(per_image_s)), 4) if per_image_s else 0.0,
        "seconds_per_image_wall": round(wall_per_image, 4) if per_image_s else 0.0,
        "seconds_per_image_steady": round(steady, 4) if per_image_s else 0.0,
        "workers": n_workers,
        "seconds_photo_read": round(io_s, 3),
        "seconds_merge": round(t_merge, 3),
        "width_method": _width_method_label(cfg, images_dir, photos_missing),
        "width_calibration": gauge_summary,
        "cloud_source": cloud_source,
        "no_bridge": no_bridge,
        "cloud_points": len(cloud.xyz),
        "georeferenced": bool(geo.georeferenced),
        "epsg": geo.epsg,
        "method": cfg.method,
        "config": cfg.to_dict(),
        "config_hash": cfg.hash,
        "code_version": CODE_VERSION,
        "max_width_mm_max": None
        if df.empty or df["max_width_mm"].isna().all()
        else round(float(np.nanmax(df["max_width_mm"])), 3),
        "crack_length_m_total": round(
            float(np.nansum(df.loc[df["type"] == "crack", "length_m"])), 3
        )
        if len(df)
        else 0.0,
    }
    text = json.dumps(summary, indent=1, default=str)
    write_text_atomic(out_dir / SUMMARY_FILE, text)
    # what the file says, so callers and the file agree on every value's type
    return MappingResult(out_dir=out_dir, summary=json.loads(text), defects=df)
