"""Stage 2: sparse reconstruction. Drone photos to a georeferenced COLMAP camera model.

Implements section 3.2 of the research report (SIFT features, approximate-nearest-neighbour
matching, RANSAC verification, camera poses by structure from motion) with COLMAP through
pycolmap instead of Meshroom, and the report's scaling and georeferencing "using GPS
ground-truth points" (sections 3.3 and 5) as an explicit, checked similarity.

Steps (:func:`run_sparse`):

1. SIFT features (``max_image_size_px``); a calibration in ``flight.json`` (see
   :mod:`.camera`) fixes the camera model and starting intrinsics.
2. Image pairs: GPS proximity (spatial matching, cost linear in the number of images)
   when most images have GPS; else exhaustive (small flights) or sequential; two-view
   geometric verification.
3. Incremental (or global) mapping; the largest model is kept, the images left out are
   listed with the reason.
4. Georeferencing (:mod:`.georef`): GPS converted with pyproj to the flight's projected
   CRS (``epsg`` in ``flight.json``, else the UTM zone), ground control points from
   ``gcps.csv`` triangulated from the registered cameras (:mod:`.gcps`), a robust
   similarity applied to the model, residuals reported.

Outputs in ``out_dir``::

    model/               COLMAP binary model (cameras, images, points3D, rigs, frames .bin),
                         coordinates in the local CRS frame (metres, x east, y north, z up,
                         relative to georeference.json's origin_crs_m); opens in COLMAP's GUI
    georeference.json    CRS (EPSG, WKT), origin, similarity, residuals (see Georeference)
    summary.json         the SparseResult (counts, quality figures, images left out)
    cameras_over_gps.png top-down plot of camera positions over GPS positions
    database.db          COLMAP database (features, matches, metric GPS priors)
    colmap.log           COLMAP's log

Without GPS and GCPs the model cannot be placed or scaled: it is still written, in the
mapper's arbitrary frame and units, with ``georeferenced: false`` in georeference.json and
the result (the stage's checks turn this into a blocking error).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pycolmap
from PIL import Image

from bridge_pipeline.reconstruction import colmap
from bridge_pipeline.reconstruction.camera import camera_from_flight
from bridge_pipeline.reconstruction.config import SPARSE_PRESETS, SparseConfig
from bridge_pipeline.reconstruction.crs import (
    ProjectedCRS,
    choose_crs,
    grid_scale_factor,
    lonlat_from_crs,
    wgs84_to_crs,
)
from bridge_pipeline.reconstruction.errors import ReconstructionError
from bridge_pipeline.reconstruction.gcps import TriangulatedGCP, read_gcps_csv, triangulate_gcps
from bridge_pipeline.reconstruction.georef import (
    ControlFit,
    Georeference,
    georeference_reconstruction,
    residual_stats,
)
from bridge_pipeline.reconstruction.levelling import LevellingResult, level_fit
from bridge_pipeline.reconstruction.plot import plot_positions

__all__ = ["LeftOutImage", "SparseResult", "read_sparse_result", "run_sparse"]

log = logging.getLogger(__name__)

MODEL_DIR = "model"
GEOREFERENCE_FILE = "georeference.json"
SUMMARY_FILE = "summary.json"
PLOT_FILE = "cameras_over_gps.png"
DATABASE_FILE = "database.db"
LOG_FILE = "colmap.log"
PAIRS_FILE = "pairs_without_gps.txt"
_MAPPER_DIR = "_mapper"

NOT_GEOREFERENCED = (
    "the model is not georeferenced: no image has GPS and there are no ground control points "
    "(gcps.csv), so the model cannot be placed on the map or scaled (its units are arbitrary). "
    "Fly with the drone's GPS on (positions in the image EXIF) or add gcps.csv to the upload."
)


@dataclasses.dataclass(frozen=True)
class LeftOutImage:
    """An input image that is not in the kept model.

    Attributes
    ----------
    name : str
    reason : str
        ``no_features``, ``no_verified_match``, ``smaller_model`` or ``not_registered``.
    detail : str
        What happened and what to check.
    """

    name: str
    reason: str
    detail: str


@dataclasses.dataclass(frozen=True)
class SparseResult:
    """What :func:`run_sparse` made (also written as ``summary.json``).

    Counts are images; errors and residuals are in pixels (``_px``) or metres (``_m``).
    GPS residual figures are over the GPS inliers; ``None`` where not applicable.
    ``files`` holds paths relative to the stage folder (the folder may be renamed after
    the run, so absolute paths would go stale).
    """

    n_images: int
    n_registered: int
    n_points3d: int
    mean_reprojection_error_px: float
    mean_track_length: float
    georeferenced: bool
    georeference_method: str
    message: str
    epsg: int | None
    scale: float | None
    n_images_with_gps: int
    gps_n_used: int
    gps_n_outliers: int
    gps_rms_horizontal_m: float | None
    gps_rms_vertical_m: float | None
    gcp_n_given: int
    gcp_n_used: int
    gcp_rms_horizontal_m: float | None
    gcp_rms_vertical_m: float | None
    gcp_max_check_error_m: float | None
    control_spread_m: tuple[float, float, float] | None
    tilt_uncertainty_deg: float | None
    model_sizes: tuple[int, ...]
    left_out: tuple[LeftOutImage, ...]
    pairing: str
    mapper: str
    known_camera: bool
    cameras: tuple[dict[str, Any], ...]
    timings_s: dict[str, float]
    config_name: str
    config_hash: str
    files: dict[str, str]
    levelling: dict[str, Any] | None = None

    @property
    def registered_fraction(self) -> float:
        return self.n_registered / self.n_images if self.n_images else 0.0

    @property
    def n_models(self) -> int:
        return len(self.model_sizes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["registered_fraction"] = self.registered_fraction
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SparseResult:
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        kw["left_out"] = tuple(LeftOutImage(**x) for x in kw.get("left_out", ()))
        kw["model_sizes"] = tuple(kw.get("model_sizes", ()))
        kw["cameras"] = tuple(kw.get("cameras", ()))
        if kw.get("control_spread_m") is not None:
            kw["control_spread_m"] = tuple(kw["control_spread_m"])
        return cls(**kw)


def read_sparse_result(stage_dir: Path) -> SparseResult:
    """Read ``summary.json`` of a finished stage folder."""
    path = Path(stage_dir) / SUMMARY_FILE
    return SparseResult.from_dict(json.loads(path.read_text(encoding="utf-8")))


# --------------------------------------------------------------------------- inputs


def _gps_table(gps: pd.DataFrame | None, names: Sequence[str]) -> pd.DataFrame:
    """Per image name: ``lat, lon, alt`` (NaN where unknown)."""
    table = pd.DataFrame(index=pd.Index(list(names), name="file"), columns=["lat", "lon", "alt"])
    table = table.astype(float)
    if gps is None or len(gps) == 0:
        return table
    needed = {"file", "gps_latitude", "gps_longitude", "gps_altitude_m"}
    missing = needed - set(gps.columns)
    if missing:
        raise ValueError(f"the gps table lacks column(s) {sorted(missing)}")
    g = gps.drop_duplicates("file").set_index("file")
    g = g.reindex(table.index)
    table["lat"] = pd.to_numeric(g["gps_latitude"], errors="coerce")
    table["lon"] = pd.to_numeric(g["gps_longitude"], errors="coerce")
    table["alt"] = pd.to_numeric(g["gps_altitude_m"], errors="coerce")
    return table


def capture_order(
    names: Sequence[str], catalogue: pd.DataFrame | None
) -> tuple[dict[str, int], str]:
    """Each image's position in capture order (0-based) and what the order rests on.

    By the catalogue's ``capture_time`` (EXIF DateTimeOriginal; ties by file name) when
    every image has one, else by file name (drones number their photos in order).
    """
    order = sorted(names)
    by = "file name"
    if catalogue is not None and {"file", "capture_time"} <= set(catalogue) and len(names):
        c = catalogue.drop_duplicates("file").set_index("file").reindex(list(names))
        times = pd.to_datetime(c["capture_time"], errors="coerce", utc=True)
        if times.notna().all():
            order = sorted(names, key=lambda n: (times[n], n))
            by = "capture time"
    return {n: k for k, n in enumerate(order)}, by


def _level_with_gimbal(
    rec: pycolmap.Reconstruction,
    fit: ControlFit,
    fit_names: Sequence[str],
    gps_local: Mapping[str, np.ndarray],
    catalogue: pd.DataFrame | None,
    config: SparseConfig,
) -> tuple[ControlFit, LevellingResult]:
    """:func:`~bridge_pipeline.reconstruction.levelling.level_fit` for the fit's images,
    with the gimbal angles of the catalogue (NaN where a photo records none)."""
    pitch = np.full(len(fit_names), np.nan)
    roll = np.full(len(fit_names), np.nan)
    if catalogue is not None and {"gimbal_pitch_deg", "gimbal_roll_deg"} <= set(catalogue):
        g = catalogue.drop_duplicates("file").set_index("file").reindex(list(fit_names))
        pitch = pd.to_numeric(g["gimbal_pitch_deg"], errors="coerce").to_numpy(float)
        roll = pd.to_numeric(g["gimbal_roll_deg"], errors="coerce").to_numpy(float)
    by_name = {rec.image(i).name: rec.image(i) for i in rec.reg_image_ids()}
    images = [by_name[n] for n in fit_names]
    cam = np.array([im.projection_center() for im in images], dtype=float)
    rot = np.array([im.cam_from_world().rotation.matrix() for im in images], dtype=float)
    gps = np.array([gps_local[n] for n in fit_names], dtype=float)
    return level_fit(fit, cam, gps, rot, pitch, roll, config.levelling)


def _image_size(images_dir: Path, names: Sequence[str]) -> tuple[int, int]:
    sizes: dict[tuple[int, int], list[str]] = {}
    for name in names:
        with Image.open(images_dir / name) as im:
            sizes.setdefault(im.size, []).append(name)
    if len(sizes) > 1:
        listing = ", ".join(
            f"{w}x{h} ({len(v)} images, e.g. {v[0]})" for (w, h), v in sizes.items()
        )
        raise ReconstructionError(
            f"flight.json gives one camera calibration, but the images have several sizes: "
            f"{listing}. Remove the odd images or drop the calibration from flight.json."
        )
    return next(iter(sizes))


def _choose_pairing(config: SparseConfig, n_images: int, n_gps: int) -> str:
    if config.pairing != "auto":
        if config.pairing == "spatial" and n_gps < 2:
            raise ReconstructionError(
                f"spatial matching was asked for, but only {n_gps} of {n_images} images have "
                "GPS; use pairing='auto', 'sequential' or 'exhaustive'"
            )
        return config.pairing
    if n_gps >= max(2, math.ceil(config.min_gps_fraction * n_images)):
        return "spatial"
    return "exhaustive" if n_images <= config.exhaustive_max_images else "sequential"


# --------------------------------------------------------------------------- reporting


def _left_out(
    names: Sequence[str],
    kept: pycolmap.Reconstruction,
    others: Sequence[pycolmap.Reconstruction],
    stats: Mapping[str, Mapping[str, int]],
) -> list[LeftOutImage]:
    in_kept = {kept.image(i).name for i in kept.reg_image_ids()}
    in_other: dict[str, int] = {}
    for rec in others:
        for i in rec.reg_image_ids():
            in_other.setdefault(rec.image(i).name, rec.num_reg_images())
    out = []
    for name in names:
        if name in in_kept:
            continue
        s = stats.get(name, {"keypoints": 0, "verified_pairs": 0})
        if name in in_other:
            out.append(
                LeftOutImage(
                    name,
                    "smaller_model",
                    f"registered in a separate model of {in_other[name]} images that shares no "
                    "geometry with the kept model; fly more overlap between the two parts",
                )
            )
        elif s["keypoints"] == 0:
            out.append(
                LeftOutImage(
                    name,
                    "no_features",
                    "no SIFT features found (blank, over-exposed or very blurred image?)",
                )
            )
        elif s["verified_pairs"] == 0:
            out.append(
                LeftOutImage(
                    name,
                    "no_verified_match",
                    f"{s['keypoints']} features, but no verified match with any other image; "
                    "check its overlap with its neighbours (>= 60 % recommended) and focus",
                )
            )
        else:
            out.append(
                LeftOutImage(
                    name,
                    "not_registered",
                    f"matched with {s['verified_pairs']} image(s), but its pose could not be "
                    "estimated from the model (too few matches to reconstructed points)",
                )
            )
    return out


def _too_few_message(n_reg: int, n: int, left_out: Sequence[LeftOutImage]) -> str:
    counts: dict[str, list[str]] = {}
    for item in left_out:
        counts.setdefault(item.reason, []).append(item.name)
    words = {
        "no_verified_match": "share no verified match with any other image",
        "no_features": "have no features",
        "smaller_model": "form separate smaller models",
        "not_registered": "were matched but could not be registered",
    }
    parts = []
    for reason, items in counts.items():
        example = ", ".join(items[:3]) + (", ..." if len(items) > 3 else "")
        parts.append(f"{len(items)} {words.get(reason, reason)} ({example})")
    return (
        f"only {n_reg} of {n} images registered in the largest model: {'; '.join(parts)}. "
        "Check that the images overlap (>= 60 % between neighbours), are sharp and show "
        "textured surfaces; a flight in separate parts needs linking images."
    )


def _camera_dicts(rec: pycolmap.Reconstruction) -> tuple[dict[str, Any], ...]:
    return tuple(
        {
            "camera_id": int(cid),
            "model": cam.model_name,
            "width": int(cam.width),
            "height": int(cam.height),
            "params": [float(p) for p in cam.params],
            "params_info": cam.params_info,
        }
        for cid, cam in sorted(rec.cameras.items())
    )


def _gcp_report(
    tri: Sequence[TriangulatedGCP], used: Sequence[TriangulatedGCP], fit: ControlFit
) -> dict[str, Any]:
    per: list[dict[str, Any]] = []
    idx = {g.name: k for k, g in enumerate(used)}
    for g in tri:
        row: dict[str, Any] = {
            "name": g.name,
            "lat_deg": g.lat_deg,
            "lon_deg": g.lon_deg,
            "alt_m": g.alt_m,
            "triangulated": g.xyz_sfm is not None,
            "images_used": list(g.images_used),
            "images_dropped": list(g.images_dropped),
            "reprojection_error_px": None
            if math.isnan(g.reprojection_error_px)
            else g.reprojection_error_px,
            "note": g.note,
        }
        if g.name in idx and fit.local_from_sfm is not None:
            r = fit.gcp_residuals_local[idx[g.name]]
            loo = fit.gcp_loo_error_m[idx[g.name]]
            row.update(
                residual_east_m=float(r[0]),
                residual_north_m=float(r[1]),
                residual_up_m=float(r[2]),
                check_error_m=None if math.isnan(loo) else float(loo),
            )
        per.append(row)
    stats = residual_stats(fit.gcp_residuals_local if fit.local_from_sfm else np.zeros((0, 3)))
    finite = fit.gcp_loo_error_m[np.isfinite(fit.gcp_loo_error_m)]
    return {
        **stats,
        "n_given": len(tri),
        "max_check_error_m": float(finite.max()) if len(finite) else None,
        "per_gcp": per,
    }


def _gps_report(names: Sequence[str], fit: ControlFit, ordered_by: str) -> dict[str, Any]:
    ok = fit.local_from_sfm is not None
    stats = residual_stats(fit.gps_residuals_local[fit.gps_inliers] if ok else np.zeros((0, 3)))
    per = []
    for k, name in enumerate(names):
        r = fit.gps_residuals_local[k]
        per.append(
            {
                "image": name,
                "inlier": bool(fit.gps_inliers[k]),
                "residual_east_m": float(r[0]) if ok else None,
                "residual_north_m": float(r[1]) if ok else None,
                "residual_up_m": float(r[2]) if ok else None,
            }
        )
    return {
        **stats,
        "n_registered_with_gps": len(names),
        "n_outliers": int(len(names) - fit.gps_inliers.sum()) if ok else 0,
        "error_model": fit.gps_error_model,
        "ordered_by": ordered_by if fit.gps_covariance is not None else None,
        "per_image": per,
    }


# --------------------------------------------------------------------------- entry point


def run_sparse(
    images_dir: Path,
    image_names: Sequence[str],
    out_dir: Path,
    config: SparseConfig = SPARSE_PRESETS["default"],
    *,
    gps: pd.DataFrame | None = None,
    flight: Mapping[str, Any] | None = None,
    gcps_csv: Path | None = None,
    log_path: Path | None = None,
) -> SparseResult:
    """Reconstruct and georeference the cameras of one flight (see the module docstring).

    Parameters
    ----------
    images_dir : Path
        Folder holding the images.
    image_names : sequence of str
        Image paths relative to ``images_dir`` (the catalogue's ``file`` column).
    out_dir : Path
        Stage folder to write into (created if needed). The caller should pass a
        temporary folder that it renames into place only when this returns.
    config : SparseConfig
    gps : DataFrame, optional
        Columns ``file, gps_latitude, gps_longitude, gps_altitude_m`` (WGS 84 degrees,
        metres; NaN where absent), e.g. the ingest catalogue. It is the only source of GPS
        used (EXIF GPS that COLMAP reads itself is replaced); images without all three
        values count as without GPS.
    flight : mapping, optional
        ``flight.json``: ``epsg`` (projected CRS, metres) and ``camera`` (see
        :mod:`~bridge_pipeline.reconstruction.camera`) are used.
    gcps_csv : Path, optional
        Ground control points (see :mod:`~bridge_pipeline.reconstruction.gcps`).
    log_path : Path, optional
        COLMAP's log; default ``out_dir / "colmap.log"``.

    Returns
    -------
    SparseResult
        Also written to ``out_dir / "summary.json"``.

    Raises
    ------
    ReconstructionError
        Fewer than two images, missing files, a bad ``flight.json`` camera block, EPSG or
        ``gcps.csv``, no overlapping image pair, or no model with at least
        ``max(min_model_images, min_model_fraction * n)`` images. Nothing is written to
        ``out_dir / "model"`` then.
    """
    timings: dict[str, float] = {}
    t_start, cpu_start = time.perf_counter(), time.process_time()
    images_dir, out_dir = Path(images_dir), Path(out_dir)
    names = [str(n) for n in image_names]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ReconstructionError(f"image names repeat: {dup[:5]}")
    if len(names) < 2:
        raise ReconstructionError(
            f"a reconstruction needs at least 2 overlapping images; got {len(names)}"
            + (f" ({names[0]})" if names else "")
            + ". Upload the whole flight."
        )
    missing = [n for n in names if not (images_dir / n).is_file()]
    if missing:
        raise ReconstructionError(
            f"{len(missing)} image(s) not found in {images_dir}: {missing[:5]}"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    log_path = Path(log_path) if log_path is not None else out_dir / LOG_FILE

    # ---- inputs: calibration, GPS, GCPs, CRS
    try:
        known = camera_from_flight(flight)
        if known is not None:
            known = known.for_image_size(*_image_size(images_dir, names))
    except ValueError as exc:
        raise ReconstructionError(f"flight.json camera block: {exc}") from exc
    try:
        table = _gps_table(gps, names)
    except ValueError as exc:
        raise ReconstructionError(str(exc)) from exc
    has_gps = table[["lat", "lon", "alt"]].notna().all(axis=1)
    gcp_df = None
    if gcps_csv is not None:
        try:
            gcp_df = read_gcps_csv(Path(gcps_csv))
        except ValueError as exc:
            raise ReconstructionError(f"ground control points: {exc}") from exc
    crs: ProjectedCRS | None = None
    origin = None
    gps_local: dict[str, np.ndarray] = {}
    if has_gps.any() or (gcp_df is not None and len(gcp_df)):
        ref = table[has_gps] if has_gps.any() else gcp_df
        lat0, lon0 = float(np.median(ref["lat"])), float(np.median(ref["lon"]))
        try:
            crs = choose_crs(flight, lat0, lon0)
        except ValueError as exc:
            raise ReconstructionError(str(exc)) from exc
        if has_gps.any():
            fixes = table[has_gps]
            xyz = wgs84_to_crs(fixes["lat"], fixes["lon"], fixes["alt"], crs)
        else:
            g = gcp_df.drop_duplicates("name")
            xyz = wgs84_to_crs(g["lat"], g["lon"], g["alt"], crs)
        origin = np.round(np.median(xyz, axis=0))
        if has_gps.any():
            gps_local = {n: p - origin for n, p in zip(fixes.index, xyz, strict=True)}

    # ---- features and matches
    db_path = out_dir / DATABASE_FILE
    db_path.unlink(missing_ok=True)
    pairing = _choose_pairing(config, len(names), len(gps_local))
    log.info(
        "sparse: %d images (%d with GPS), pairing %s, mapper %s, %s camera",
        len(names),
        len(gps_local),
        pairing,
        config.mapper,
        "known" if known else "self-calibrated",
    )
    t = time.perf_counter()
    with colmap.colmap_log(log_path):
        colmap.extract_features(db_path, images_dir, names, config, known)
    timings["features_s"] = time.perf_counter() - t
    colmap.write_position_priors(db_path, gps_local, config.gps_sigma_m)
    t = time.perf_counter()
    extra_pairs: list[tuple[str, str]] = []
    if pairing == "spatial":  # images without GPS: pair with their neighbours in name order
        k = config.sequential_overlap
        for i, name in enumerate(names):
            if name not in gps_local:
                lo, hi = max(0, i - k), min(len(names), i + k + 1)
                extra_pairs += [(name, names[j]) for j in range(lo, hi) if j != i]
        # COLMAP's pair list is space-separated: names with whitespace cannot be listed
        extra_pairs = sorted(
            {(min(a, b), max(a, b)) for a, b in extra_pairs if not any(" " in x for x in (a, b))}
        )
    with colmap.colmap_log(log_path):
        colmap.match_images(
            db_path, pairing, config, extra_pairs=extra_pairs, pairs_path=out_dir / PAIRS_FILE
        )
    timings["matching_s"] = time.perf_counter() - t
    stats = colmap.pair_statistics(db_path, config.min_num_inliers)
    n_pairs = sum(s["verified_pairs"] for s in stats.values()) // 2
    if n_pairs == 0:
        raise ReconstructionError(
            f"no two of the {len(names)} images share enough features (0 verified image pairs "
            f"with >= {config.min_num_inliers} inlier matches, {pairing} pairing): the images "
            "do not overlap, or show no texture. Check that neighbouring images overlap by "
            f">= 60 % and are sharp."
        )

    # ---- mapping
    t = time.perf_counter()
    mapper_dir = out_dir / _MAPPER_DIR
    mapper = config.mapper
    with colmap.colmap_log(log_path):
        models = colmap.map_images(db_path, images_dir, mapper_dir, config, known)
    ranked = sorted(models.values(), key=lambda r: r.num_reg_images(), reverse=True)
    best = ranked[0].num_reg_images() if ranked else 0
    if (
        config.mapper == "incremental"
        and config.fallback_mapper
        and best < config.fallback_below_fraction * len(names)
    ):
        log.info("sparse: incremental mapping registered %d/%d; trying global", best, len(names))
        shutil.rmtree(mapper_dir, ignore_errors=True)
        with colmap.colmap_log(log_path):
            fallback = colmap.map_images(
                db_path, images_dir, mapper_dir, config, known, mapper="global"
            )
        ranked_g = sorted(fallback.values(), key=lambda r: r.num_reg_images(), reverse=True)
        if ranked_g and ranked_g[0].num_reg_images() > best:
            ranked, mapper = ranked_g, "global"
    timings["mapping_s"] = time.perf_counter() - t
    shutil.rmtree(mapper_dir, ignore_errors=True)
    if not ranked:
        left = _left_out(names, pycolmap.Reconstruction(), [], stats)
        raise ReconstructionError(
            f"no model could be started from the {len(names)} images ({n_pairs} verified "
            "pairs, none good enough to initialise: too little parallax or too few matches). "
            + _too_few_message(0, len(names), left)
        )
    rec, others = ranked[0], ranked[1:]
    n_reg = rec.num_reg_images()
    left_out = _left_out(names, rec, others, stats)
    needed = max(config.min_model_images, math.ceil(config.min_model_fraction * len(names)))
    if n_reg < needed:
        raise ReconstructionError(_too_few_message(n_reg, len(names), left_out))

    # ---- georeferencing
    t = time.perf_counter()
    tri: list[TriangulatedGCP] = []
    if gcp_df is not None and crs is not None:
        tri = triangulate_gcps(
            rec, gcp_df, max_reprojection_error_px=config.gcp_max_reprojection_error_px
        )
    used = [g for g in tri if g.xyz_sfm is not None]
    gcp_sfm = np.array([g.xyz_sfm for g in used]).reshape(-1, 3)
    gcp_local = np.zeros((0, 3))
    if used:
        gcp_local = (
            wgs84_to_crs(
                np.array([g.lat_deg for g in used]),
                np.array([g.lon_deg for g in used]),
                np.array([g.alt_m for g in used]),
                crs,
            )
            - origin
        )
    gps_order, gps_ordered_by = capture_order(list(gps_local), gps)
    fit, fit_names = georeference_reconstruction(
        rec,
        gps_local,
        gcp_sfm,
        gcp_local,
        gps_sigma_m=config.gps_sigma_m,
        gcp_sigma_m=config.gcp_sigma_m,
        ransac_max_error_m=config.gps_ransac_max_error_m,
        seed=config.seed,
        gps_order=gps_order,
        gps_noise=config.gps_noise,
    )
    levelling = None
    if config.level_with_gimbal and fit.local_from_sfm is not None and fit_names:
        fit, levelling = _level_with_gimbal(rec, fit, fit_names, gps_local, gps, config)
        log.info(
            "sparse: levelling %s",
            f"turned the model by {levelling.correction_deg:.2f} deg"
            if levelling.applied
            else f"not applied: {levelling.reason}",
        )
    georef = _georeference(
        fit,
        fit_names,
        tri,
        used,
        crs,
        origin,
        has_control=crs is not None,
        levelling=levelling,
        gps_ordered_by=gps_ordered_by,
    )
    if fit.local_from_sfm is not None:
        rec.transform(fit.local_from_sfm.to_pycolmap())
    timings["georeference_s"] = time.perf_counter() - t

    # ---- outputs (the model last: a folder that exists is complete)
    files = {
        "model": MODEL_DIR,
        "georeference": GEOREFERENCE_FILE,
        "summary": SUMMARY_FILE,
        "plot": PLOT_FILE,
        "database": DATABASE_FILE,
        "log": str(log_path.relative_to(out_dir)) if log_path.is_relative_to(out_dir) else "",
    }
    _plot(out_dir / PLOT_FILE, rec, gps_local, fit, fit_names, used, gcp_local, georef, names)
    (out_dir / GEOREFERENCE_FILE).write_text(
        json.dumps(georef.to_dict(), indent=2), encoding="utf-8"
    )
    tmp_model = out_dir / f".{MODEL_DIR}.partial"
    shutil.rmtree(tmp_model, ignore_errors=True)
    tmp_model.mkdir()
    rec.write(tmp_model)
    shutil.rmtree(out_dir / MODEL_DIR, ignore_errors=True)
    tmp_model.rename(out_dir / MODEL_DIR)
    timings["total_s"] = time.perf_counter() - t_start
    # CPU seconds of all threads: a cost figure that a busy shared machine does not inflate
    timings["cpu_total_s"] = time.process_time() - cpu_start

    gps_rep, gcp_rep = georef.gps or {}, georef.gcps or {}
    result = SparseResult(
        n_images=len(names),
        n_registered=n_reg,
        n_points3d=rec.num_points3D(),
        mean_reprojection_error_px=float(rec.compute_mean_reprojection_error()),
        mean_track_length=float(rec.compute_mean_track_length()),
        georeferenced=georef.georeferenced,
        georeference_method=georef.method,
        message=georef.message,
        epsg=georef.epsg,
        scale=georef.scale,
        n_images_with_gps=len(gps_local),
        gps_n_used=int(gps_rep.get("n") or 0),
        gps_n_outliers=int(gps_rep.get("n_outliers") or 0),
        gps_rms_horizontal_m=gps_rep.get("rms_horizontal_m"),
        gps_rms_vertical_m=gps_rep.get("rms_vertical_m"),
        gcp_n_given=len(tri),
        gcp_n_used=len(used) if georef.georeferenced else 0,
        gcp_rms_horizontal_m=gcp_rep.get("rms_horizontal_m"),
        gcp_rms_vertical_m=gcp_rep.get("rms_vertical_m"),
        gcp_max_check_error_m=gcp_rep.get("max_check_error_m"),
        control_spread_m=georef.control_spread_m,
        tilt_uncertainty_deg=georef.tilt_uncertainty_deg,
        model_sizes=tuple(r.num_reg_images() for r in ranked),
        left_out=tuple(left_out),
        pairing=pairing,
        mapper=mapper,
        known_camera=known is not None,
        cameras=_camera_dicts(rec),
        timings_s={k: round(v, 3) for k, v in timings.items()},
        config_name=config.name,
        config_hash=config.hash,
        files=files,
        levelling=georef.levelling,
    )
    (out_dir / SUMMARY_FILE).write_text(json.dumps(result.to_dict(), indent=2), encoding="utf-8")
    log.info(
        "sparse: %d/%d registered, %d points, %s",
        n_reg,
        len(names),
        result.n_points3d,
        f"georeferenced ({georef.method}, EPSG:{georef.epsg})"
        if georef.georeferenced
        else "NOT georeferenced",
    )
    return result


def _georeference(
    fit: ControlFit,
    fit_names: Sequence[str],
    tri: Sequence[TriangulatedGCP],
    used: Sequence[TriangulatedGCP],
    crs: ProjectedCRS | None,
    origin: np.ndarray | None,
    *,
    has_control: bool,
    levelling: LevellingResult | None = None,
    gps_ordered_by: str = "file name",
) -> Georeference:
    if not has_control or crs is None or origin is None:
        return Georeference(georeferenced=False, message=NOT_GEOREFERENCED)
    gps_rep = _gps_report(fit_names, fit, gps_ordered_by) if fit_names else None
    gcp_rep = _gcp_report(tri, used, fit) if tri else None
    crs_fields = {
        "epsg": crs.epsg,
        "crs_name": crs.name,
        "crs_wkt": crs.wkt,
        "crs_source": crs.source,
        "origin_crs_m": (float(origin[0]), float(origin[1]), float(origin[2])),
    }
    if fit.local_from_sfm is None:
        return Georeference(
            georeferenced=False,
            message="the model is not georeferenced: "
            + (fit.message or "the control does not determine a similarity")
            + ". Check the GPS of the images, or add ground control points (gcps.csv).",
            gps=gps_rep,
            gcps=gcp_rep,
            **crs_fields,
        )
    lon, lat, _ = lonlat_from_crs(origin[None, :], crs)[0]
    return Georeference(
        georeferenced=True,
        message=fit.message,
        local_from_sfm=fit.local_from_sfm,
        scale=float(fit.local_from_sfm.scale),
        grid_scale_factor=grid_scale_factor(crs, float(lat), float(lon)),
        method=fit.method,
        gps=gps_rep,
        gcps=gcp_rep,
        control_spread_m=fit.spread_m,
        tilt_uncertainty_deg=fit.tilt_uncertainty_deg,
        levelling=levelling.to_dict() if levelling is not None else None,
        **crs_fields,
    )


def _plot(
    path: Path,
    rec: pycolmap.Reconstruction,
    gps_local: Mapping[str, np.ndarray],
    fit: ControlFit,
    fit_names: Sequence[str],
    used: Sequence[TriangulatedGCP],
    gcp_local: np.ndarray,
    georef: Georeference,
    names: Sequence[str],
) -> None:
    centres = {rec.image(i).name: rec.image(i).projection_center() for i in rec.reg_image_ids()}
    order = [n for n in names if n in centres]
    cam = np.array([centres[n] for n in order]).reshape(-1, 3)
    n_reg = len(order)
    if not georef.georeferenced:
        plot_positions(
            path,
            cam[:, :2],
            title=(
                f"{n_reg}/{len(names)} images registered",
                "NOT GEOREFERENCED: model axes, arbitrary units",
            ),
            units="units",
        )
        return
    gps = np.array([gps_local.get(n, np.full(3, np.nan)) for n in order]).reshape(-1, 3)
    inlier_by_name = dict(zip(fit_names, fit.gps_inliers, strict=True))
    inl = np.array([bool(inlier_by_name.get(n, False)) for n in order])
    gcp_model = None
    if used:
        gcp_model = fit.local_from_sfm.apply(np.array([g.xyz_sfm for g in used]))[:, :2]
    gps_rep = georef.gps or {}
    lines = [f"{n_reg}/{len(names)} images registered  EPSG:{georef.epsg}  ({georef.method})"]
    if gps_rep.get("rms_horizontal_m") is not None:
        lines.append(
            f"GPS residual RMS: horizontal {gps_rep['rms_horizontal_m']:.2f} m, "
            f"vertical {gps_rep['rms_vertical_m']:.2f} m, {gps_rep['n_outliers']} outliers"
        )
    gcp_rep = georef.gcps or {}
    if gcp_rep.get("rms_horizontal_m") is not None:
        lines.append(
            f"GCP residual RMS: horizontal {gcp_rep['rms_horizontal_m']:.3f} m, "
            f"vertical {gcp_rep['rms_vertical_m']:.3f} m ({gcp_rep['n']} GCPs)"
        )
    plot_positions(
        path,
        cam[:, :2],
        gps_xy=gps[:, :2] if gps_local else None,
        gps_inliers=inl,
        gcp_xy=gcp_local[:, :2] if used else None,
        gcp_model_xy=gcp_model,
        title=lines,
    )
