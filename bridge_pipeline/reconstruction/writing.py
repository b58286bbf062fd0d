"""Sparse stage, step 4: the outputs, written into the stage folder.

``cameras_over_gps.png``, ``georeference.json``, the model (written under a temporary
name and renamed: a model folder that exists is complete) and ``summary.json``, the
:class:`~.result.SparseResult` (:func:`write_outputs`, :func:`sparse_result`,
:func:`write_summary`).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from bridge_pipeline.core.layout import SparseLayout
from bridge_pipeline.reconstruction.camera import KnownCamera
from bridge_pipeline.reconstruction.config import SparseConfig
from bridge_pipeline.reconstruction.gcps import TriangulatedGCP
from bridge_pipeline.reconstruction.georef import ControlFit, Georeference
from bridge_pipeline.reconstruction.georeferencing import GeoreferencedModel
from bridge_pipeline.reconstruction.heights import HeightComparison
from bridge_pipeline.reconstruction.inputs import SparseInputs
from bridge_pipeline.reconstruction.mapping import MappedModel
from bridge_pipeline.reconstruction.matching import Matches
from bridge_pipeline.reconstruction.plot import plot_positions
from bridge_pipeline.reconstruction.priors import CameraPrior
from bridge_pipeline.reconstruction.refocus import FocalCorrection
from bridge_pipeline.reconstruction.result import SparseResult

__all__ = ["sparse_result", "write_outputs", "write_summary"]


def write_outputs(
    out: SparseLayout,
    rec: pycolmap.Reconstruction,
    names: Sequence[str],
    inputs: SparseInputs,
    geo: GeoreferencedModel,
) -> None:
    """The plot, ``georeference.json`` and the model (last: a model folder is complete)."""
    _plot(
        out.cameras_over_gps,
        rec,
        inputs.gps_local,
        geo.fit,
        geo.fit_names,
        geo.used,
        geo.gcp_local,
        geo.georef,
        names,
    )
    out.georeference.write_text(json.dumps(geo.georef.to_dict(), indent=2), encoding="utf-8")
    tmp_model = out.partial(out.model_dir.name)
    shutil.rmtree(tmp_model, ignore_errors=True)
    tmp_model.mkdir()
    rec.write(tmp_model)
    shutil.rmtree(out.model_dir, ignore_errors=True)
    tmp_model.rename(out.model_dir)


def sparse_result(
    out: SparseLayout,
    names: Sequence[str],
    inputs: SparseInputs,
    matches: Matches,
    mapped: MappedModel,
    geo: GeoreferencedModel,
    config: SparseConfig,
    *,
    known: KnownCamera | None,
    log_path: Path,
    timings: Mapping[str, float],
    heights: HeightComparison | None = None,
    focal_correction: FocalCorrection | None = None,
) -> SparseResult:
    """The run's :class:`SparseResult` (counts, quality figures, timings rounded to ms)."""
    rec, georef = mapped.rec, geo.georef
    gps_rep, gcp_rep = georef.gps or {}, georef.gcps or {}
    return SparseResult(
        n_images=len(names),
        n_registered=rec.num_reg_images(),
        n_points3d=rec.num_points3D(),
        mean_reprojection_error_px=float(rec.compute_mean_reprojection_error()),
        mean_track_length=float(rec.compute_mean_track_length()),
        georeferenced=georef.georeferenced,
        georeference_method=georef.method,
        message=georef.message,
        epsg=georef.epsg,
        scale=georef.scale,
        n_images_with_gps=len(inputs.gps_local),
        gps_n_used=int(gps_rep.get("n") or 0),
        gps_n_outliers=int(gps_rep.get("n_outliers") or 0),
        gps_rms_horizontal_m=gps_rep.get("rms_horizontal_m"),
        gps_rms_vertical_m=gps_rep.get("rms_vertical_m"),
        gcp_n_given=len(geo.tri),
        gcp_n_used=len(geo.used) if georef.georeferenced else 0,
        gcp_rms_horizontal_m=gcp_rep.get("rms_horizontal_m"),
        gcp_rms_vertical_m=gcp_rep.get("rms_vertical_m"),
        gcp_max_check_error_m=gcp_rep.get("max_check_error_m"),
        control_spread_m=georef.control_spread_m,
        tilt_uncertainty_deg=georef.tilt_uncertainty_deg,
        model_sizes=tuple(r.num_reg_images() for r in mapped.ranked),
        left_out=mapped.left_out,
        pairing=matches.pairing,
        mapper=mapped.mapper,
        known_camera=known is not None,
        cameras=_camera_dicts(rec),
        timings_s={k: round(v, 3) for k, v in timings.items()},
        config_name=config.name,
        config_hash=config.hash,
        files=_files(out, log_path),
        levelling=georef.levelling,
        gps_track_step_m=gps_rep.get("track_step_m"),
        gps_track_step_at=gps_rep.get("track_step_at"),
        gps_track_noise_m=gps_rep.get("track_noise_m"),
        camera_priors=camera_prior_report(rec, matches.priors),
        heights=heights.to_dict() if heights is not None else None,
        focal_correction=focal_correction.to_dict() if focal_correction is not None else None,
    )


def camera_prior_report(
    rec: pycolmap.Reconstruction, priors: Mapping[str, CameraPrior]
) -> tuple[dict[str, Any], ...]:
    """Per camera of the model: its prior (:mod:`.priors`), the focal length bundle
    adjustment gave it and how far apart they are (``focal_deviation``, a fraction)."""
    first: dict[int, str] = {}
    for image_id in rec.reg_image_ids():
        image = rec.image(image_id)
        first.setdefault(image.camera_id, image.name)
    out = []
    for camera_id, name in sorted(first.items()):
        prior = priors.get(name)
        focal = float(rec.camera(camera_id).mean_focal_length())
        row: dict[str, Any] = {"camera_id": int(camera_id), "focal_px": round(focal, 2)}
        if prior is not None:
            row |= {
                "prior_focal_px": None if prior.focal_px is None else round(prior.focal_px, 2),
                "prior_source": prior.source,
                "prior_detail": prior.detail,
                "focal_deviation": (
                    None if prior.focal_px is None else round(focal / prior.focal_px - 1.0, 5)
                ),
            }
        out.append(row)
    return tuple(out)


def write_summary(out: SparseLayout, result: SparseResult) -> None:
    """``summary.json``: the result (:func:`~.result.read_sparse_result` reads it back)."""
    out.summary.write_text(json.dumps(result.to_dict(), indent=2), encoding="utf-8")


def _files(out: SparseLayout, log_path: Path) -> dict[str, str]:
    """The outputs, relative to the stage folder (``log``: empty when outside it)."""

    def rel(path: Path) -> str:
        return path.relative_to(out.dir).as_posix()

    return {
        "model": rel(out.model_dir),
        "georeference": rel(out.georeference),
        "summary": rel(out.summary),
        "plot": rel(out.cameras_over_gps),
        "database": rel(out.database),
        "log": str(log_path.relative_to(out.dir)) if log_path.is_relative_to(out.dir) else "",
    }


def _camera_dicts(rec: pycolmap.Reconstruction) -> tuple[dict[str, Any], ...]:
    """The model's cameras: id, COLMAP model, size (pixels) and parameters."""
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
    """Top-down plot of the camera centres over the GPS positions and GCPs (local frame,
    metres; model axes and units when not georeferenced)."""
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
