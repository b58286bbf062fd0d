"""Stage entry point: defect masks + camera model + cloud in, defects in 3-D out.

``run_mapping`` is what the Dagster asset ``mapped_defects`` calls. It writes into an
empty folder the store swaps in whole (:class:`~bridge_pipeline.core.layout.MappingLayout`):
``table``, one row per confirmed physical defect (columns: DEFECTS3D_COLUMNS);
``candidates``, the defects the photos do not confirm (CANDIDATES_COLUMNS);
``observations``, one row per defect and photo it was lifted from; ``summary``, counts,
timings, config and cloud used; ``preview_top``, the cloud from above with the defects in
red (cracks) / orange (areas).

Photos are known by :class:`~bridge_pipeline.core.layout.PhotoId`: the camera model names
them by their path in the upload, their masks and the defect table's rows by its
file-safe ``name``; the views are keyed by that name.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from bridge_pipeline.core.atomic import atomic_file, write_text_atomic
from bridge_pipeline.core.contracts import (
    CANDIDATES,
    CANDIDATES_COLUMNS,
    DEFECTS,
    DEFECTS3D,
    DEFECTS3D_COLUMNS,
    ELEMENTS,
)
from bridge_pipeline.core.imagefile import write_image_atomic
from bridge_pipeline.core.layout import (
    IMAGE_SUFFIXES,
    UPLOAD_GAUGES_FILE,
    CloudLayout,
    DefectsLayout,
    ElementsLayout,
    ImagesLayout,
    MappingLayout,
    SparseLayout,
    photo_name,
)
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
from bridge_pipeline.mapping.project import CameraView, views_from_reconstruction

__all__ = [
    "DEFECTS3D_COLUMNS",
    "MappingError",
    "MappingResult",
    "defects3d_table",
    "load_cloud",
    "read_candidates",
    "read_defects3d",
    "run_mapping",
]


class MappingError(RuntimeError):
    """The inputs cannot be mapped (message says what to do)."""


@dataclasses.dataclass(frozen=True)
class MappingResult:
    out_dir: Path
    summary: dict[str, Any]
    defects: pd.DataFrame


def load_cloud(
    cloud_dir: CloudLayout | Path, elements_dir: ElementsLayout | Path | None
) -> tuple[Cloud, str]:
    """The labelled cloud of ``element_labels`` when there is one, else the plain cloud."""
    from bridge_pipeline.elements.io import read_inspection_cloud

    elements = None if elements_dir is None else ElementsLayout.of(elements_dir).dir
    try:
        c = read_inspection_cloud(elements, CloudLayout.of(cloud_dir).dir)
    except FileNotFoundError as exc:
        raise MappingError(str(exc)) from exc
    return Cloud(np.ascontiguousarray(c.xyz), c.element_index), c.source


def _read_mask(path: Path) -> np.ndarray:
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise MappingError(f"cannot read the defect mask {path}: rerun defect_masks")
    return m


def _photos_dir(images_dir: ImagesLayout | str | Path | None) -> Path | None:
    """The folder holding the photos under their paths in the upload: the
    ``flight_images`` stage's, or the folder given."""
    if images_dir is None:
        return None
    return images_dir.images_dir if isinstance(images_dir, ImagesLayout) else Path(images_dir)


def _read_photo(photos_dir: Path, view: CameraView) -> np.ndarray | None:
    """The grey photo of a view (at its path in the upload), or None when not found."""
    photo = view.photo
    if photo is None:
        return None
    path = photos_dir / photo.path
    if path.suffix.lower() not in IMAGE_SUFFIXES or not path.is_file():
        return None
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


@dataclasses.dataclass(frozen=True)
class _PhotoContext:
    views: dict[str, CameraView]
    cloud: Cloud
    config: MappingConfig
    defects: DefectsLayout
    photos_dir: Path | None


def _map_photo(ctx: _PhotoContext, name: str, rows: list[dict]):
    """One photo's observations (``name``: its file-safe name): ``(name, observations,
    counts, seconds, photo_read_s, photo_missing)``; ``photo_missing``: photometric widths
    wanted the photo and it was not found (its cracks then have mask widths)."""
    t1 = time.perf_counter()
    view = ctx.views[name]
    mask = _read_mask(ctx.defects.mask(name))
    gray, read_s = None, 0.0
    if (
        ctx.config.width_method == "photometric"
        and ctx.photos_dir is not None
        and any(r["type"] == "crack" for r in rows)
    ):
        t_io = time.perf_counter()
        gray = _read_photo(ctx.photos_dir, view)
        read_s = time.perf_counter() - t_io
        missing = gray is None
    else:
        missing = False
    obs, c = observe_image(view, mask, rows, ctx.cloud, ctx.config, gray=gray)
    return name, obs, c, time.perf_counter() - t1, read_s, missing


_WORKER: _PhotoContext | None = None


def _worker_init(
    sparse: SparseLayout,
    cloud: Cloud,
    cfg: MappingConfig,
    defects: DefectsLayout,
    photos_dir: Path | None,
):
    from bridge_pipeline.reconstruction import load_sparse_model

    one_thread_per_process()
    global _WORKER
    views = views_from_reconstruction(load_sparse_model(sparse).reconstruction)
    _WORKER = _PhotoContext(views, cloud, cfg, defects, photos_dir)


def _map_photo_in_worker(job: tuple[str, list[dict]]):
    assert _WORKER is not None, "worker not initialised"
    return _map_photo(_WORKER, *job)


def _width_method_label(cfg: MappingConfig, photos_dir: Path | None, missing: int) -> str:
    if cfg.width_method == "mask":
        return "mask"
    if photos_dir is None:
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
    """The 3-D defect table of merged defects (``MappingLayout.table``, DEFECTS3D_COLUMNS); with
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
    """The candidate table (``MappingLayout.candidates``, CANDIDATES_COLUMNS): the 3-D
    defect columns of the unconfirmed defects, keys ``C0001``..., and why each is
    unconfirmed."""
    df = defects3d_table(defects, elements, georeference, support, key_prefix="C")
    df["confirm_reason"] = pd.Series([s.reason for s in support], dtype=str)
    return df[list(CANDIDATES_COLUMNS)]


def read_defects3d(stage_dir: MappingLayout | Path) -> pd.DataFrame:
    """The confirmed 3-D defects of a ``mapped_defects`` stage (checked: DEFECTS3D)."""
    return DEFECTS3D.read(MappingLayout.of(stage_dir).table)


def read_candidates(stage_dir: MappingLayout | Path) -> pd.DataFrame:
    """The unconfirmed defects (empty, with the columns, for a stage written before)."""
    path = MappingLayout.of(stage_dir).candidates
    if not path.is_file():
        return pd.DataFrame(columns=list(CANDIDATES_COLUMNS))
    return CANDIDATES.read(path)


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
    photos_dir: Path | None,
) -> tuple[list[MappedDefect], dict[str, Any]]:
    """The merged defects, calibrated to the site readings when ``calibrating``, and the
    ``width_calibration`` record of the summary (``problem``: why the readings could not
    be read, when they could not)."""
    if gauges is None:
        why = (
            f"{UPLOAD_GAUGES_FILE} not read: {problem}"
            if problem
            else f"no {UPLOAD_GAUGES_FILE} in the upload"
        )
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
            f"{photos_missing} photo(s) with cracks were not found in {photos_dir}, so "
            "their widths are mask widths and cannot be calibrated with "
            f"{UPLOAD_GAUGES_FILE}: rerun flight_images, or map with mask widths"
        )
    try:
        calibration = fit_width_calibration(gauges, photo_mm, view_slope(merged))
    except GaugeError as exc:
        raise MappingError(str(exc)) from exc
    return calibrate_defects(merged, calibration), {"applied": True, **calibration.to_dict()}


@dataclasses.dataclass(frozen=True)
class _Inputs:
    """What one inspection's mapping reads: the camera model and its views (by photo
    name), the cloud (local frame, chunked in 2 m cubes), the defect table and the
    element table (None without element labels)."""

    model: Any
    views: dict[str, CameraView]
    cloud: Cloud
    cloud_source: str
    table: pd.DataFrame
    elements: pd.DataFrame | None


def _load_inputs(
    sparse: SparseLayout,
    cloud_dir: CloudLayout,
    defects: DefectsLayout,
    elements_dir: ElementsLayout | None,
) -> _Inputs:
    """Read the model, the cloud, the defect table and the element table."""
    from bridge_pipeline.reconstruction import load_sparse_model

    try:
        model = load_sparse_model(sparse)
    except FileNotFoundError as exc:
        raise MappingError(str(exc)) from exc
    views = views_from_reconstruction(model.reconstruction)
    cloud, cloud_source = load_cloud(cloud_dir, elements_dir)
    if len(cloud.xyz) == 0:
        raise MappingError(f"the cloud in {cloud_dir.dir} is empty: rerun georeferenced_cloud")
    cloud = cloud.chunked(2.0)
    if not defects.table.is_file():
        raise MappingError(f"no defect table at {defects.table}: run defect_masks first")
    table = DEFECTS.read(defects.table)
    elements = None
    if elements_dir is not None and elements_dir.table.is_file():
        elements = ELEMENTS.read(elements_dir.table)
    return _Inputs(model, views, cloud, cloud_source, table, elements)


def _read_gauges(gauges_csv: Path | None, calibrating: bool) -> tuple[pd.DataFrame | None, str]:
    """The site readings of crack widths (None without the file) and why they could not
    be read (empty when they could). A bad file stops photometric widths (they would be
    wrong by the margin); mask widths only compare to the readings: noted, mapping goes on."""
    if gauges_csv is None or not Path(gauges_csv).is_file():
        return None, ""
    try:
        return read_crack_gauges(Path(gauges_csv)), ""
    except GaugeError as exc:
        if calibrating:
            raise MappingError(str(exc)) from exc
        return None, str(exc)


def _photo_jobs(
    table: pd.DataFrame, views: dict[str, CameraView]
) -> tuple[list[tuple[str, list[dict]]], dict[str, int]]:
    """One job per photo with defects and a view: ``(photo name, its table rows)``, and
    the observation counts, ``not_registered`` holding the rows of photos without one."""
    counts = {
        "mapped": 0,
        "no_surface": 0,
        "grazing": 0,
        "off_plane": 0,
        "no_component": 0,
        "not_registered": 0,
    }
    jobs = []
    for image, group in table.groupby("image", sort=True) if len(table) else ():
        rows = group.to_dict("records")
        name = photo_name(image)
        if name not in views:
            counts["not_registered"] += len(rows)
            continue
        jobs.append((name, rows))
    return jobs, counts


@dataclasses.dataclass(frozen=True)
class _Mapped:
    """The photos' observations, and how the mapping of the photos went (seconds)."""

    observations: list[Observation]
    per_image_s: list[float]
    io_s: float
    photos_missing: int
    workers: int
    wall_per_image: float
    steady: float


def _map_photos(
    ctx: _PhotoContext,
    jobs: list[tuple[str, list[dict]]],
    counts: dict[str, int],
    sparse: SparseLayout,
    workers: int | None,
    progress: Callable[[int, int, str], None] | None,
) -> _Mapped:
    """Every job's photo mapped, in this process or in ``workers`` processes (each loads
    the model and receives the cloud once); ``counts`` gains the observation counts."""
    t_wall = time.perf_counter()
    n_workers = count_workers(workers, len(jobs))
    if n_workers == 1:
        results: Iterable = (_map_photo(ctx, *job) for job in jobs)
        pool = None
    else:
        import concurrent.futures
        import multiprocessing

        pool = concurrent.futures.ProcessPoolExecutor(
            n_workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
            initargs=(sparse, ctx.cloud, ctx.config, ctx.defects, ctx.photos_dir),
        )
        results = pool.map(_map_photo_in_worker, jobs, chunksize=2)
    observations: list[Observation] = []
    per_image_s: list[float] = []
    io_s = 0.0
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
    return _Mapped(
        observations, per_image_s, io_s, photos_missing, n_workers, wall_per_image, steady
    )


def _confirm(
    merged: list[MappedDefect],
    inputs: _Inputs,
    cfg: MappingConfig,
    defects: DefectsLayout,
    elements_dir: ElementsLayout | None,
) -> tuple[list[Support], str | None]:
    """What the photos say about each merged defect (on a labelled cloud, a defect on no
    element is a candidate too), and why the element stage found no bridge (or None)."""
    from bridge_pipeline.elements.io import no_bridge_reason

    support = confirm_defects(merged, inputs.views, inputs.cloud, cfg, mask_reader(defects))
    labelled = inputs.cloud_source == "element_labels"
    no_bridge = (
        no_bridge_reason(None if elements_dir is None else elements_dir.dir) if labelled else None
    )
    if labelled and cfg.confirm_on_element:
        support = require_element(merged, support, no_bridge)
    return support, no_bridge


def _write_outputs(
    out: MappingLayout,
    df: pd.DataFrame,
    candidates: pd.DataFrame,
    confirmed: list[MappedDefect],
    cloud: Cloud,
) -> None:
    """The three tables and the preview (the summary is written last)."""
    out.dir.mkdir(parents=True, exist_ok=True)
    with atomic_file(out.table) as tmp:
        df.to_parquet(tmp, index=False)
    with atomic_file(out.candidates) as tmp:
        candidates.to_parquet(tmp, index=False)
    with atomic_file(out.observations) as tmp:
        _observation_rows(confirmed, df).to_parquet(tmp, index=False)
    _preview(cloud, confirmed, out.preview_top)


def _summary(
    cfg: MappingConfig,
    inputs: _Inputs,
    df: pd.DataFrame,
    candidates: pd.DataFrame,
    confirmation: dict[str, Any],
    counts: dict[str, int],
    mapped: _Mapped,
    *,
    seconds: float,
    seconds_load: float,
    seconds_merge: float,
    width_method: str,
    width_calibration: dict[str, Any],
    no_bridge: str | None,
) -> dict[str, Any]:
    """The stage's summary record (``MappingLayout.summary``); times in seconds."""
    per_image_s = mapped.per_image_s
    geo = inputs.model.georeference
    table = inputs.table
    return {
        "defects": len(df),
        "candidates": len(candidates),
        "confirmation": confirmation,
        "defects_by_type": {k: int(v) for k, v in df["type"].value_counts().items()},
        "defects_without_element": int((df["element_id"] == "").sum()),
        "observations": counts,
        "images_with_defects": len(table["image"].unique()) if len(table) else 0,
        "images_mapped": len(per_image_s),
        "seconds": round(seconds, 3),
        "seconds_load": round(seconds_load, 3),
        "seconds_per_image_mean": round(float(np.mean(per_image_s)), 4) if per_image_s else 0.0,
        "seconds_per_image_wall": round(mapped.wall_per_image, 4) if per_image_s else 0.0,
        "seconds_per_image_steady": round(mapped.steady, 4) if per_image_s else 0.0,
        "workers": mapped.workers,
        "seconds_photo_read": round(mapped.io_s, 3),
        "seconds_merge": round(seconds_merge, 3),
        "width_method": width_method,
        "width_calibration": width_calibration,
        "cloud_source": inputs.cloud_source,
        "no_bridge": no_bridge,
        "cloud_points": len(inputs.cloud.xyz),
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


def run_mapping(
    sparse_dir: SparseLayout | Path,
    cloud_dir: CloudLayout | Path,
    defects_dir: DefectsLayout | Path,
    out_dir: MappingLayout | Path,
    *,
    elements_dir: ElementsLayout | Path | None = None,
    images_dir: ImagesLayout | Path | None = None,
    gauges_csv: Path | None = None,
    config: MappingConfig | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> MappingResult:
    """Map the defects of one inspection into 3-D and write ``out_dir``.

    Parameters
    ----------
    sparse_dir : SparseLayout or Path
        ``sparse_reconstruction`` stage (model with distortion, georeference).
    cloud_dir : CloudLayout or Path
        ``georeferenced_cloud`` stage (its cloud in the local frame).
    defects_dir : DefectsLayout or Path
        ``defect_masks`` stage (the defect table, a mask per photo by ``PhotoId.name``).
    out_dir : MappingLayout or Path
        Empty folder to write into.
    elements_dir : ElementsLayout or Path, optional
        ``element_labels`` stage; its labelled cloud is used (and each defect gets its
        element) when it exists.
    images_dir : ImagesLayout or Path, optional
        The ``flight_images`` stage (its photos), or a folder holding the photos under
        their paths in the upload; read when ``config.width_method`` is ``photometric``.
    gauges_csv : Path, optional
        The upload's crack gauges file (``ImagesLayout.gauges_csv``: site readings of
        crack widths, :mod:`bridge_pipeline.mapping.gauges`). With photometric widths
        they calibrate every crack's widths
        (:func:`~bridge_pipeline.mapping.gauges.fit_width_calibration`); with mask widths
        they are compared only. The summary has each reading and the width and GSD the
        photos gave for its crack.
    workers : int, optional
        Processes mapping photos in parallel (default: the cores, at most 4; 1 maps in this
        process). Each worker loads the model and receives the cloud once.
    """
    cfg = config or MappingConfig()
    t0 = time.perf_counter()
    sparse, defects = SparseLayout.of(sparse_dir), DefectsLayout.of(defects_dir)
    elements = None if elements_dir is None else ElementsLayout.of(elements_dir)
    photos_dir = _photos_dir(images_dir)
    inputs = _load_inputs(sparse, CloudLayout.of(cloud_dir), defects, elements)
    t_load = time.perf_counter() - t0
    calibrating = cfg.width_method == "photometric" and photos_dir is not None
    gauges, gauge_problem = _read_gauges(gauges_csv, calibrating)
    jobs, counts = _photo_jobs(inputs.table, inputs.views)
    ctx = _PhotoContext(inputs.views, inputs.cloud, cfg, defects, photos_dir)
    mapped = _map_photos(ctx, jobs, counts, sparse, workers, progress)
    t2 = time.perf_counter()
    merged = merge_observations(mapped.observations, cfg)
    t_merge = time.perf_counter() - t2
    merged, gauge_summary = _site_readings(
        gauges, gauge_problem, inputs.views, merged, calibrating, mapped.photos_missing, photos_dir
    )
    t3 = time.perf_counter()
    support, no_bridge = _confirm(merged, inputs, cfg, defects, elements)
    t_confirm = time.perf_counter() - t3
    pairs = list(zip(merged, support, strict=True))
    geo = inputs.model.georeference
    candidates = candidates_table(
        [d for d, s in pairs if not s.confirmed],
        [s for _, s in pairs if not s.confirmed],
        inputs.elements,
        geo,
    )
    confirmed = [d for d, s in pairs if s.confirmed]
    df = defects3d_table(confirmed, inputs.elements, geo, [s for _, s in pairs if s.confirmed])
    out = MappingLayout.of(out_dir)
    _write_outputs(out, df, candidates, confirmed, inputs.cloud)
    summary = _summary(
        cfg,
        inputs,
        df,
        candidates,
        _confirmation_summary(cfg, support, t_confirm),
        counts,
        mapped,
        seconds=time.perf_counter() - t0,
        seconds_load=t_load,
        seconds_merge=t_merge,
        width_method=_width_method_label(cfg, photos_dir, mapped.photos_missing),
        width_calibration=gauge_summary,
        no_bridge=no_bridge,
    )
    text = json.dumps(summary, indent=1, default=str)
    write_text_atomic(out.summary, text)
    # what the file says, so callers and the file agree on every value's type
    return MappingResult(out_dir=out.dir, summary=json.loads(text), defects=df)
