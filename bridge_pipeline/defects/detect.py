"""Detecting and measuring defects in one photo: the function every caller shares.

``detect_defects(image, config)`` runs the configured crack detector (the default pixel
classifier or the report's chain), the spall flagger, and the measurement of each
connected defect, and returns the mask, the score map and the rows of the defect table.
Large photos are processed in overlapping tiles so that memory stays bounded.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path
from typing import Any

import numpy as np

from bridge_pipeline.defects.blackhat import detect_report
from bridge_pipeline.defects.classifier import crack_mask, crack_probability
from bridge_pipeline.defects.config import DetectorConfig
from bridge_pipeline.defects.imageio import to_gray8
from bridge_pipeline.defects.measure import measure_defects
from bridge_pipeline.defects.model import CrackModel, load_model
from bridge_pipeline.defects.spall import detect_spalls

__all__ = ["MIN_SIDE_PX", "Detection", "cached_model", "detect_defects"]

# Photos with a side shorter than this hold nothing measurable: empty result, no error.
MIN_SIDE_PX = 16


@dataclasses.dataclass(frozen=True, eq=False)
class Detection:
    """What one photo gave.

    Attributes
    ----------
    mask : ndarray, shape (H, W), uint8
        0 background, 255 defect (cracks and area defects): the detector's pixel output,
        including pieces too small for a table row (``MeasureParams.min_area_px``).
    score : ndarray, shape (H, W), float32
        Per-pixel defect score (0-1): crack probability, or spall confidence.
    spall_mask : ndarray, shape (H, W), bool
        Pixels flagged by the spall flagger.
    defects : list of dict
        One row per connected defect of at least ``min_area_px`` pixels (see
        :func:`~bridge_pipeline.defects.measure.measure_defects`).
    """

    mask: np.ndarray
    score: np.ndarray
    spall_mask: np.ndarray
    defects: list[dict[str, Any]]


@functools.lru_cache(maxsize=4)
def _load_cached(path: str, mtime_ns: int, size: int) -> CrackModel:
    return load_model(path)


def cached_model(path: str | Path) -> CrackModel:
    """:func:`~bridge_pipeline.defects.model.load_model`, cached per file version."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return load_model(path)  # raises with the explanatory message
    return _load_cached(str(path), st.st_mtime_ns, st.st_size)


def _tiles(n: int, tile: int, overlap: int) -> list[tuple[int, int, int, int]]:
    """(read_start, read_stop, keep_start, keep_stop) along one axis."""
    if n <= tile:
        return [(0, n, 0, n)]
    step = tile - 2 * overlap
    out = []
    start = 0
    while start < n:
        stop = min(start + step, n)
        out.append((max(start - overlap, 0), min(stop + overlap, n), start, stop))
        start = stop
    return out


def _crack_score(gray: np.ndarray, config: DetectorConfig, model: CrackModel | None):
    """Crack mask (bool) and score map (float32) of the configured detector."""
    if config.detector == "report":
        mask = detect_report(gray, config.report) > 0
        return mask, mask.astype(np.float32)
    assert model is not None
    h, w = gray.shape
    prob = np.zeros((h, w), np.float32)
    t, o = config.tile_px, config.tile_overlap_px
    for r0, r1, k0, k1 in _tiles(h, t, o):
        for c0, c1, j0, j1 in _tiles(w, t, o):
            p = crack_probability(np.ascontiguousarray(gray[r0:r1, c0:c1]), model)
            prob[k0:k1, j0:j1] = p[k0 - r0 : k1 - r0, j0 - c0 : j1 - c0]
    return crack_mask(prob, model, config.classifier), prob


def detect_defects(
    image: np.ndarray,
    config: DetectorConfig | None = None,
    *,
    name: str = "",
    model: CrackModel | None = None,
) -> Detection:
    """Detect, type and measure the defects of one photo.

    Parameters
    ----------
    image : ndarray, shape (H, W), (H, W, 3) or (H, W, 4)
        uint8 or uint16 (BGR(A) as OpenCV reads it), or float in 0-1.
    config : DetectorConfig, optional
        Default: the default detector with default parameters.
    name : str
        Image name written into the defect rows.
    model : CrackModel, optional
        Crack model to use instead of loading ``config.model_path``.

    Returns
    -------
    Detection
        Empty mask and no defects for a blank, uniform or tiny photo.
    """
    config = config or DetectorConfig()
    gray = to_gray8(image)
    h, w = gray.shape
    if min(h, w) < MIN_SIDE_PX:
        zeros = np.zeros((h, w), np.float32)
        return Detection(np.zeros((h, w), np.uint8), zeros, zeros > 0, [])
    if config.detector == "default" and model is None:
        model = cached_model(config.resolved_model_path)
    crack, score = _crack_score(gray, config, model)
    spall, spall_score = detect_spalls(gray, config.spall)
    if spall.any():
        union = crack | spall
        score = np.where(spall & ~crack, spall_score, score).astype(np.float32)
    else:
        union = crack  # (a fresh array: nothing else holds it)
    rows = measure_defects(union, image=name, prob=score, spall_mask=spall, params=config.measure)
    score *= union
    return Detection(union.view(np.uint8) * np.uint8(255), score, spall, rows)
