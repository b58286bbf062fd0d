"""The default crack detector: a two-stage pixel classifier on candidate pixels.

Stage 1 scores every candidate pixel (see :mod:`bridge_pipeline.defects.features`) from
its multi-scale ridge, black-hat and line-continuity features; stage 2 re-scores those
that stage 1 did not rule out with
the same features plus the context of the stage-1 scores around it (auto-context, Tu &
Bai 2010), which is what rejects pits, aggregate texture and the straight formwork joints
that a purely local detector confuses with cracks. The probability map is then cut with
a threshold (by default the one stored in the model, chosen on its training images), with
optional hysteresis and a minimum piece size.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from bridge_pipeline.defects.features import (
    _context_features,
    candidate_features,
    context_feature_names,
)
from bridge_pipeline.defects.model import CrackModel

__all__ = ["ClassifierParams", "crack_mask", "crack_probability", "hysteresis_mask"]


@dataclasses.dataclass(frozen=True)
class ClassifierParams:
    """Post-processing of the crack probability map.

    Attributes
    ----------
    threshold : float or None
        Pixels above this crack probability (0-1) are crack; None uses the threshold
        stored in the model (chosen at training time on the training images).
    high : float or None
        Hysteresis: keep a connected piece only if it reaches this probability
        somewhere; None disables hysteresis.
    min_component_px : int or None
        Connected crack pieces smaller than this (px, 8-connected) are dropped; None
        uses the size stored in the model (chosen with its threshold).
    """

    threshold: float | None = None
    high: float | None = None
    min_component_px: int | None = None

    def __post_init__(self) -> None:
        for name in ("threshold", "high"):
            v = getattr(self, name)
            if v is not None and not 0.0 <= v <= 1.0:
                raise ValueError(f"ClassifierParams.{name} must be in [0, 1], got {v}")
        if self.min_component_px is not None and self.min_component_px < 0:
            raise ValueError(f"min_component_px must be >= 0, got {self.min_component_px}")


def crack_probability(gray: np.ndarray, model: CrackModel) -> np.ndarray:
    """Per-pixel crack probability of one grayscale image.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    model : CrackModel

    Returns
    -------
    ndarray, shape (H, W), float32
        Probability in [0, 1]; 0 at pixels that are not candidates.
    """
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"expected a 2-D uint8 image, got {gray.dtype} {gray.shape}")
    prob = np.zeros(gray.shape, np.float32)
    fp = model.feature_params
    cand, x1 = candidate_features(gray, fp)
    if len(cand) == 0:
        return prob
    p = model.stage1.predict(x1)
    flat = prob.reshape(-1)
    # The stage-1 probabilities, scattered into the photo, are what the context features
    # are computed from; the stage-2 ones then replace them where stage 2 runs.
    flat[cand.flat[0]] = p
    rows = np.flatnonzero(p >= fp.context_min_p1)
    if rows.size:
        n1 = x1.shape[0]
        x2 = np.empty((n1 + len(context_feature_names(fp)), rows.size), np.float32)
        np.take(x1, rows, axis=1, out=x2[:n1], mode="clip")
        _context_features(prob, p, cand, fp, rows, x2[n1:])
        flat[np.take(cand.flat[0], rows, mode="clip")] = model.stage2.predict(x2)
    return prob


def hysteresis_mask(
    prob: np.ndarray, threshold: float, *, high: float | None = None, min_component_px: int = 0
) -> np.ndarray:
    """Cut a probability map into a crack mask, with optional hysteresis and size filter.

    Parameters
    ----------
    prob : ndarray, shape (H, W), float
    threshold : float
        Pixels above it are crack candidates.
    high : float, optional
        Keep only connected pieces that exceed ``high`` somewhere.
    min_component_px : int
        Drop connected pieces smaller than this (px).

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    mask = prob > threshold
    if (high is None or high <= threshold) and min_component_px <= 1:
        return mask
    if not mask.any():
        return mask
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    keep = np.ones(n, bool)
    if high is not None and high > threshold:
        keep[:] = False
        keep[np.unique(labels[prob > high])] = True
    keep &= stats[:, cv2.CC_STAT_AREA] >= min_component_px
    keep[0] = False
    return keep[labels]


def crack_mask(prob: np.ndarray, model: CrackModel, params: ClassifierParams) -> np.ndarray:
    """Apply ``params`` (threshold defaulting to the model's) to a probability map."""
    t = params.threshold if params.threshold is not None else model.threshold
    n = params.min_component_px if params.min_component_px is not None else model.min_component_px
    return hysteresis_mask(prob, t, high=params.high, min_component_px=n)
