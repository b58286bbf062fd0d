"""What the sparse stage made: :class:`SparseResult` (its ``summary.json``) and the images
it left out."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bridge_pipeline.core.layout import SparseLayout

__all__ = ["LeftOutImage", "SparseResult", "read_sparse_result"]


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
    the run, so absolute paths would go stale). ``gps_track_step_m`` is the largest shift
    of the horizontal GPS residual along the flight (median of 3 fixes after against 3
    before, metres), ``gps_track_step_at`` the first image after it and
    ``gps_track_noise_m`` the median change of the residual between consecutive fixes
    (:func:`~bridge_pipeline.reconstruction.georef.gps_track_step`).
    ``camera_priors``: per camera its EXIF/XMP prior and the calibrated focal length
    (:func:`~.writing.camera_prior_report`); ``heights``: camera heights against
    ``RelativeAltitude`` (:class:`~.heights.HeightComparison`); ``focal_correction``: the
    nadir-only treatment (:class:`~.refocus.FocalCorrection`).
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
    gps_track_step_m: float | None = None
    gps_track_step_at: str | None = None
    gps_track_noise_m: float | None = None
    camera_priors: tuple[dict[str, Any], ...] = ()
    heights: dict[str, Any] | None = None
    focal_correction: dict[str, Any] | None = None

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
        kw["camera_priors"] = tuple(kw.get("camera_priors", ()))
        if kw.get("control_spread_m") is not None:
            kw["control_spread_m"] = tuple(kw["control_spread_m"])
        return cls(**kw)


def read_sparse_result(stage_dir: SparseLayout | Path) -> SparseResult:
    """Read ``summary.json`` of a finished stage folder."""
    path = SparseLayout.of(stage_dir).summary
    return SparseResult.from_dict(json.loads(path.read_text(encoding="utf-8")))
