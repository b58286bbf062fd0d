"""The research report's black-hat + Canny crack detector (section 4.1), implemented as
written (``detector="report"``).

Chain: grayscale; contrast up and brightness down; OpenCV non-local-means denoising
(Eq. 5); convolution with the 4x4 kernel of Eq. 6; black-hat transform (Eq. 7-9) with a
3x1 and a 1x3 rectangular structuring element; Gaussian blur; Canny edge detection with
thresholds 50/150 (Eq. 10-12); outlines enclosing fewer than 20 px are dropped.

The report leaves three details open, and these are the readings taken here (each is a
parameter of :class:`ReportParams`): the contrast/brightness correction is
``alpha * g + beta`` with ``alpha = 1.3``, ``beta = -30``; the two black-hat responses
are combined by their pixelwise maximum; the black-hat image is stretched to 0-255 before
the blur and Canny (the report calls it a "black and white image" and its Figure 4.1 row 3
shows it stretched; unstretched, its values stay below ~50 grey levels and Canny 50/150
finds nothing at all on the labelled photos); the kept outlines are filled to give an area
mask (a mask of the outlines alone would miss the inside of every wide crack).

It is kept as a baseline: on real labelled photos it mostly finds texture and formwork
lines (see ``docs/defects.md``), and the denoising makes it slow on 12 MP photos.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

__all__ = ["EQ6_KERNEL", "ReportParams", "detect_report", "report_blackhat"]

# Eq. (6) exactly as printed (its corners are not all equal; kept as written).
EQ6_KERNEL = np.array(
    [
        [0.0145, 0.0467, 0.0467, 0.0154],
        [0.0467, 0.1413, 0.1413, 0.0467],
        [0.0467, 0.1413, 0.1413, 0.0467],
        [0.0154, 0.0467, 0.0467, 0.0154],
    ],
    dtype=np.float32,
)


@dataclasses.dataclass(frozen=True)
class ReportParams:
    """Parameters of the section 4.1 chain.

    Attributes
    ----------
    contrast_gain, brightness_offset : float
        Colour correction ``g' = contrast_gain * g + brightness_offset`` (grey levels).
    nlm_h : float
        Filter strength of ``cv2.fastNlMeansDenoising`` (grey levels).
    nlm_template_px, nlm_search_px : int
        Patch and search window sizes of the denoising (px, odd).
    blackhat_shapes_px : tuple of (width, height)
        Rectangular structuring elements of the black-hat transforms (px).
    stretch_blackhat : bool
        Stretch the combined black-hat response to 0-255 before blurring.
    blur_px : int
        Side of the Gaussian blur applied to the black-hat image (px, odd).
    canny_low, canny_high : float
        Canny hysteresis thresholds (gradient units on the 0-255 scale).
    min_outline_area_px : float
        Outlines enclosing fewer pixels than this are discarded.
    """

    contrast_gain: float = 1.3
    brightness_offset: float = -30.0
    nlm_h: float = 10.0
    nlm_template_px: int = 7
    nlm_search_px: int = 21
    blackhat_shapes_px: tuple[tuple[int, int], ...] = ((3, 1), (1, 3))
    stretch_blackhat: bool = True
    blur_px: int = 3
    canny_low: float = 50.0
    canny_high: float = 150.0
    min_outline_area_px: float = 20.0

    def __post_init__(self) -> None:
        for name in ("nlm_template_px", "nlm_search_px", "blur_px"):
            v = getattr(self, name)
            if v < 1 or v % 2 == 0:
                raise ValueError(f"ReportParams.{name} must be a positive odd integer, got {v}")
        if not self.blackhat_shapes_px:
            raise ValueError("ReportParams.blackhat_shapes_px needs at least one shape")


def report_blackhat(gray: np.ndarray, params: ReportParams | None = None) -> np.ndarray:
    """The section 4.1 chain up to the black-hat transform (uint8, same shape).

    Contrast and brightness correction, non-local-means denoising, the Eq. 6 kernel and
    the maximum of the black-hat transforms (stretched to the full range when
    ``params.stretch_blackhat``). :func:`detect_report` goes on from here; growth
    differencing compares these images between inspections.
    """
    p = params or ReportParams()
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"expected a 2-D uint8 image, got {gray.dtype} {gray.shape}")
    corrected = cv2.convertScaleAbs(gray, alpha=p.contrast_gain, beta=p.brightness_offset)
    denoised = cv2.fastNlMeansDenoising(
        corrected, None, h=p.nlm_h, templateWindowSize=p.nlm_template_px,
        searchWindowSize=p.nlm_search_px,
    )  # fmt: skip
    smoothed = cv2.filter2D(denoised, -1, EQ6_KERNEL, borderType=cv2.BORDER_REFLECT)
    blackhat = np.zeros_like(smoothed)
    for w, h in p.blackhat_shapes_px:
        se = cv2.getStructuringElement(cv2.MORPH_RECT, (int(w), int(h)))
        np.maximum(blackhat, cv2.morphologyEx(smoothed, cv2.MORPH_BLACKHAT, se), out=blackhat)
    if p.stretch_blackhat and blackhat.max() > 0:
        blackhat = cv2.normalize(blackhat, None, 0, 255, cv2.NORM_MINMAX)
    return blackhat


def detect_report(gray: np.ndarray, params: ReportParams | None = None) -> np.ndarray:
    """Run the section 4.1 chain on one grayscale image.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
        Grayscale photo.
    params : ReportParams, optional

    Returns
    -------
    ndarray, shape (H, W), uint8
        Defect mask, 0 background, 255 defect.
    """
    p = params or ReportParams()
    blackhat = report_blackhat(gray, p)
    blurred = cv2.GaussianBlur(blackhat, (p.blur_px, p.blur_px), 0)
    edges = cv2.Canny(blurred, p.canny_low, p.canny_high)
    contours, _ = cv2.findContours(edges, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    mask = np.zeros_like(gray)
    kept = [c for c in contours if cv2.contourArea(c) >= p.min_outline_area_px]
    if kept:
        cv2.drawContours(mask, kept, -1, 255, thickness=cv2.FILLED)
        cv2.drawContours(mask, kept, -1, 255, thickness=1)
    return mask
