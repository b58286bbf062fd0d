"""Differencing detector responses of two aligned photos into a growth mask (section 4.2).

The report runs its crack chain on both photos, stops after the black-hat transform,
subtracts the aligned previous black-hat image from the current one, then blurs,
thresholds and outlines the difference. :func:`growth_mask` does the same for any
response in 0-1 (the defect masks, the default detector's probability, or the black-hat
image), with two additions that the photos of a bridge need: the previous response is
dilated by ``tolerance_px`` before the subtraction (residual misalignment and the widening
of an existing crack are not growth in length), and growth is kept only where the photos
can be compared (:func:`~bridge_pipeline.growth.align.valid_region`) and, optionally,
where the current defect mask is set.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from bridge_pipeline.defects.blackhat import ReportParams, report_blackhat
from bridge_pipeline.defects.classifier import crack_probability
from bridge_pipeline.defects.config import DetectorConfig
from bridge_pipeline.defects.detect import cached_model
from bridge_pipeline.defects.measure import skeleton_length, skeletonize
from bridge_pipeline.growth.config import GrowthConfig

__all__ = [
    "GrowthMap",
    "blackhat_response",
    "growth_mask",
    "probability_response",
    "skeleton_length_px",
]


@dataclasses.dataclass(frozen=True, eq=False)
class GrowthMap:
    """Growth found in one aligned pair.

    Attributes
    ----------
    mask : ndarray, shape (H, W), bool
        Grown pixels in the current photo.
    difference : ndarray, shape (H, W), float32
        Blurred response difference (0-1) before the threshold.
    grown_area_px : int
        Pixels of ``mask``.
    grown_length_px : float
        Skeleton length of the grown *crack* pixels (px; 1 per edge step, sqrt(2) per
        diagonal step): ``mask`` outside ``area_mask``.
    n_regions : int
        Connected pieces of ``mask`` (8-connected).
    area_mask : ndarray, shape (H, W), bool
        The part of ``mask`` on area defects of the current photo (spalls and other area
        defects): their growth is an area, not a crack length.
    """

    mask: np.ndarray
    difference: np.ndarray
    grown_area_px: int
    grown_length_px: float
    n_regions: int
    area_mask: np.ndarray | None = None

    @property
    def crack_mask(self) -> np.ndarray:
        """Grown crack pixels (``mask`` outside ``area_mask``)."""
        return self.mask if self.area_mask is None else self.mask & ~self.area_mask

    @property
    def grown_area_defect_px(self) -> int:
        """Grown pixels on area defects."""
        return 0 if self.area_mask is None else int(self.area_mask.sum())


def skeleton_length_px(mask: np.ndarray) -> float:
    """Length (px) of the one-pixel skeleton of a binary mask.

    1 per edge step and sqrt(2) per diagonal step between skeleton pixels, a diagonal
    step counted only where no edge path joins the two pixels (the convention of
    :mod:`bridge_pipeline.defects.measure`).
    """
    m = np.asarray(mask) != 0
    if not m.any():
        return 0.0
    return skeleton_length(skeletonize(m))


def probability_response(gray: np.ndarray, detector: DetectorConfig | None = None) -> np.ndarray:
    """The default detector's crack probability (0-1, float32) of a grayscale photo."""
    detector = detector or DetectorConfig()
    return crack_probability(gray, cached_model(detector.resolved_model_path))


def blackhat_response(gray: np.ndarray, params: ReportParams | None = None) -> np.ndarray:
    """The report's chain up to the black-hat transform (section 4.1), scaled to 0-1.

    Contrast and brightness correction, non-local-means denoising, the Eq. 6 kernel, the
    maximum of the black-hat transforms, stretched to the full range as in
    :func:`~bridge_pipeline.defects.blackhat.detect_report`.

    Returns
    -------
    ndarray, shape (H, W), float32
    """
    return report_blackhat(gray, params).astype(np.float32) / 255.0


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def growth_mask(
    current_response: np.ndarray,
    previous_response_aligned: np.ndarray,
    valid: np.ndarray,
    config: GrowthConfig | None = None,
    *,
    current_defect: np.ndarray | None = None,
    current_area_defect: np.ndarray | None = None,
) -> GrowthMap:
    """Difference, blur, threshold and clean: the growth of one aligned pair.

    Parameters
    ----------
    current_response : ndarray, shape (H, W), float
        Response of the current photo, 0-1 (a mask as 0/1).
    previous_response_aligned : ndarray, shape (H, W), float
        Response of the previous photo warped into the current photo, 0-1.
    valid : ndarray, shape (H, W), bool
        Pixels where the two photos can be compared.
    config : GrowthConfig, optional
        Uses ``tolerance_px``, ``blur_sigma_px`` (not for ``response="mask"``),
        ``threshold``,
        ``require_current_defect`` and ``min_grown_area_px``.
    current_defect : ndarray, shape (H, W), bool, optional
        The current defect mask; growth is kept only there when
        ``config.require_current_defect``.
    current_area_defect : ndarray, shape (H, W), bool, optional
        Pixels of the current photo's area defects (spalls, other): growth there is
        reported as area (``area_mask``), not as crack length.

    Returns
    -------
    GrowthMap
    """
    config = config or GrowthConfig()
    cur = np.asarray(current_response, np.float32)
    prev = np.asarray(previous_response_aligned, np.float32)
    if cur.shape != prev.shape or cur.shape != valid.shape or cur.ndim != 2:
        raise ValueError(
            f"responses and valid region must share one 2-D shape, got {cur.shape}, "
            f"{prev.shape}, {valid.shape}"
        )
    if config.tolerance_px:
        prev = cv2.dilate(prev, _disk(config.tolerance_px))
    diff = np.clip(cur - prev, 0.0, 1.0)
    # Binary masks are differenced as they are: blurring a one-pixel-wide crack line by
    # sigma 1 px leaves at most 0.4 of it, under any useful threshold, and the thin new
    # crack tips are what growth is about.
    if config.blur_sigma_px > 0 and config.response != "mask":
        diff = cv2.GaussianBlur(diff, (0, 0), config.blur_sigma_px)
    mask = (diff > config.threshold) & valid
    if config.require_current_defect and current_defect is not None:
        mask &= np.asarray(current_defect) != 0
    n = 0
    if mask.any():
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
        keep = stats[:, cv2.CC_STAT_AREA] >= max(config.min_grown_area_px, 1)
        keep[0] = False
        mask = keep[labels]
        n = int(keep.sum())
    area = None
    if current_area_defect is not None:
        area = mask & (np.asarray(current_area_defect) != 0)
    return GrowthMap(
        mask=mask,
        difference=diff.astype(np.float32),
        grown_area_px=int(mask.sum()),
        grown_length_px=skeleton_length_px(mask if area is None else mask & ~area),
        n_regions=n,
        area_mask=area,
    )
