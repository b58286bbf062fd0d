"""Crack widths below the pixel size, from how much light the crack takes away.

A crack narrower than a pixel still darkens the pixels it crosses, in proportion to the
part of each pixel it covers (optics and demosaicing blur that darkening, but do not
change its sum). Across the crack, the integral of the darkening in linear intensity,
divided by the darkening of a fully open crack, is the crack's width in pixels:

    w_px = sum_s clip((b - I(s)) / (b - c), 0, 1) * ds

with ``b`` the concrete beside the crack (the ends of the profile) and ``c`` the level
inside an open crack, ``c = dark_ratio * b``. ``dark_ratio`` comes from the crack itself
where it is wide enough to show its inside (mask at least ``resolved_px`` wide), else
from the caller. Mask-based widths (twice the distance to the mask's edge) cannot go below
one pixel and step by whole pixels; this measure is what lets a 0.3 mm crack at 1 mm GSD
read 0.3 mm, which the condition-state thresholds of the element manual need.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "DEFAULT_DARK_RATIO",
    "linear_gray",
    "median_along",
    "photometric_widths",
    "smooth_along",
]

DEFAULT_DARK_RATIO = 0.2

_CODE = np.arange(256, dtype=np.float64) / 255.0
# the sRGB transfer function, which JPEGs from drone cameras are encoded with
_LINEAR = np.where(_CODE <= 0.04045, _CODE / 12.92, ((_CODE + 0.055) / 1.055) ** 2.4).astype(
    np.float32
)


def linear_gray(gray8: np.ndarray) -> np.ndarray:
    """8-bit grey (sRGB-encoded) to linear intensity 0-1."""
    return _LINEAR[np.asarray(gray8, np.uint8)]


def photometric_widths(
    linear: np.ndarray,
    skel_yx: tuple[np.ndarray, np.ndarray],
    across: np.ndarray,
    mask_width_px: np.ndarray,
    *,
    dark_ratio: float = DEFAULT_DARK_RATIO,
    resolved_px: float = 4.0,
    margin_px: float = 2.0,
    smooth_px: int = 2,
    flank_tolerance: float = 0.2,
) -> tuple[np.ndarray, float]:
    """Width (px) at each skeleton pixel of one crack from the intensity profile across it.

    Parameters
    ----------
    linear : ndarray (H, W) float32
        Linear intensity of the photo (or a crop holding the crack with a margin).
    skel_yx : (ys, xs)
        Skeleton pixels in ``linear``'s coordinates.
    across : ndarray (k, 2)
        Unit image direction (x, y) across the crack at each skeleton pixel.
    mask_width_px : ndarray (k,)
        The mask's width there (px); the profile reaches ``margin_px`` past it.
    dark_ratio : float
        Inside-to-beside ratio of an open crack when the crack shows no resolved part.
    flank_tolerance : float
        Where the concrete on the two sides differs by more than this share of its level
        (a shadow edge, another surface, a stain along one side), the profile says
        nothing reliable about the crack: the width there is NaN.

    Returns
    -------
    widths_px : ndarray (k,) float
        Smoothed along the crack over ``2 * smooth_px + 1`` pixels.
    dark_ratio_used : float
    """
    ys, xs = (np.asarray(a) for a in skel_yx)
    k = len(ys)
    if k == 0:
        return np.zeros(0), dark_ratio
    half = np.asarray(mask_width_px, float) / 2.0 + margin_px
    reach = float(np.ceil(half.max())) + 3.0
    s = np.arange(-reach, reach + 1e-6, 0.5, dtype=np.float32)
    px = xs[:, None] + s[None, :] * across[:, :1]
    py = ys[:, None] + s[None, :] * across[:, 1:]
    prof = cv2.remap(
        np.ascontiguousarray(linear, np.float32),
        px.astype(np.float32),
        py.astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT,
    )
    # The concrete beside the crack: the median of each flank, joined by a straight line
    # (shading and texture change across a few pixels; one level for both sides would
    # read a slope as darkening).
    inside = np.abs(s)[None, :] <= half[:, None]
    left = np.where((s[None, :] < 0) & ~inside, prof, np.nan)
    right = np.where((s[None, :] > 0) & ~inside, prof, np.nan)
    b_left = np.nanmedian(left, axis=1)
    b_right = np.nanmedian(right, axis=1)
    b = 0.5 * (b_left + b_right)
    slope = (b_right - b_left) / (reach + half)  # flank centres at +-(reach + half) / 2
    b_at = b[:, None] + slope[:, None] * s[None, :]

    def summed(ratio: float) -> np.ndarray:
        # Clipped on both sides: clipping texture noise at zero alone would add to every
        # width.
        depth = np.maximum(b * (1.0 - ratio), 1e-6)
        return (np.clip((b_at - prof) / depth[:, None], -1.0, 1.0) * inside).sum(axis=1) * 0.5

    # A crack shows its inside where it is wider than the blur: its mask (which may be a
    # pixel or two wider than the crack) and its width read with the given ratio are
    # both at least ``resolved_px``. A crack that is not, blurred, never reaches the
    # darkness of its inside, and its minimum would read as a paler inside (and every
    # width of the crack too wide).
    ratio = dark_ratio
    w = summed(ratio)
    resolved = (np.asarray(mask_width_px) >= resolved_px) & (w >= resolved_px)
    if resolved.sum() >= 5:
        centre = np.abs(s) <= 0.5
        r = np.min(prof[resolved][:, centre], axis=1) / np.maximum(b[resolved], 1e-6)
        ratio = float(np.clip(np.median(r), 0.0, 0.8))
        w = summed(ratio)
    w[np.abs(b_right - b_left) > flank_tolerance * np.maximum(b, 1e-6)] = np.nan
    return smooth_along(w, (ys, xs), smooth_px), ratio


def smooth_along(
    values: np.ndarray, skel_yx: tuple[np.ndarray, np.ndarray], half_px: int
) -> np.ndarray:
    """Mean of ``values`` over the skeleton pixels within a ``2 * half_px + 1`` square of
    each skeleton pixel: along a crack, a running mean over about that many pixels. NaN
    values are left out; NaN where no neighbour has a value."""
    ys, xs = (np.asarray(a) for a in skel_yx)
    w = np.asarray(values, float)
    if half_px <= 0 or len(w) < 2:
        return w.astype(float)
    h, wd = int(ys.max()) + half_px + 2, int(xs.max()) + half_px + 2
    acc = np.zeros((h, wd), np.float32)
    cnt = np.zeros((h, wd), np.float32)
    finite = np.isfinite(w)
    acc[ys[finite], xs[finite]] = w[finite]
    cnt[ys[finite], xs[finite]] = 1.0
    size = (2 * half_px + 1, 2 * half_px + 1)
    acc = cv2.boxFilter(acc, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
    cnt = cv2.boxFilter(cnt, -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
    n = cnt[ys, xs]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, acc[ys, xs] / n, np.nan).astype(float)


def median_along(
    values: np.ndarray, skel_yx: tuple[np.ndarray, np.ndarray], half_px: int
) -> np.ndarray:
    """Median of ``values`` over the ``2 * half_px + 1`` skeleton pixels nearest each
    skeleton pixel: along a crack, a running median over about that many pixels. Unlike
    a mean, a junction, a stain or a shadow edge under a few pixels does not move it."""
    ys, xs = (np.asarray(a) for a in skel_yx)
    w = np.asarray(values, float)
    k = min(2 * half_px + 1, len(w))
    if half_px <= 0 or k < 2:
        return w.astype(float)
    pts = np.stack([xs, ys], axis=1).astype(float)
    dist, idx = cKDTree(pts).query(pts, k=k)
    near = np.where(dist <= half_px + 0.5, w[idx], np.nan)
    out = np.full(len(w), np.nan)
    some = np.isfinite(near).any(axis=1)
    out[some] = np.nanmedian(near[some], axis=1)
    return out
