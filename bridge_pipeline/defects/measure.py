"""Measuring connected defects in a mask: one row per defect.

For each 8-connected component of a defect mask: outer contour (pixel coordinates),
bounding box, area, skeleton length, crack width along the skeleton, orientation, type
and score. Widths follow the usual image-based crack-width measurement: the Euclidean
distance transform of the mask sampled on the skeleton is half the local width, so the
width is ``2 * d - 1`` px for a crack drawn ``w`` px wide (a 1-px line has ``d = 1``).

Skeleton length counts each skeleton step between 8-neighbours as 1 px (edge) or
sqrt(2) px (diagonal), so a straight diagonal line is measured at its true length.

Types: a component is a ``spall`` when most of its pixels come from the spall detector;
otherwise ``crack`` when it is elongated (skeleton length at least
``crack_min_elongation`` times its mean width), else ``other`` (another area defect:
a blob the detector found that is not line-like).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np

from bridge_pipeline.core.contracts import DEFECT_COLUMNS

__all__ = [
    "DEFECT_COLUMNS",
    "DEFECT_TYPES",
    "MeasureParams",
    "measure_and_clean",
    "measure_defects",
    "remove_small_components",
    "skeleton_length",
    "skeletonize",
]

DEFECT_TYPES = ("crack", "spall", "other")


@dataclasses.dataclass(frozen=True)
class MeasureParams:
    """How components are typed and which are too small to report.

    Attributes
    ----------
    min_area_px : int
        Components smaller than this get no table row (they stay in the mask: on
        UAV75, dropping pieces under 5 px from the mask loses 0.045 F1 at 2 px, as
        faint cracks come out as chains of small fragments).
    crack_min_elongation : float
        Crack when ``length_px >= crack_min_elongation * mean_width_px``.
    spall_min_fraction : float
        Spall when at least this fraction of the component is spall-detector output.
    max_contour_points : int
        Contours are simplified (Douglas-Peucker, growing tolerance) to at most this many
        vertices so the table stays small.
    """

    min_area_px: int = 5
    crack_min_elongation: float = 4.0
    spall_min_fraction: float = 0.5
    max_contour_points: int = 400

    def __post_init__(self) -> None:
        if self.min_area_px < 1:
            raise ValueError(f"min_area_px must be >= 1, got {self.min_area_px}")
        if self.max_contour_points < 3:
            raise ValueError(f"max_contour_points must be >= 3, got {self.max_contour_points}")


def remove_small_components(mask: np.ndarray, min_area_px: int) -> np.ndarray:
    """Drop 8-connected components smaller than ``min_area_px`` from a mask.

    Parameters
    ----------
    mask : ndarray, shape (H, W)
        Nonzero is foreground.
    min_area_px : int

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    m = np.asarray(mask) != 0
    if min_area_px <= 1 or not m.any():
        return m
    _, labels, stats, _ = cv2.connectedComponentsWithStats(m.view(np.uint8), connectivity=8)
    return _drop_labels(m, labels, stats, stats[:, cv2.CC_STAT_AREA] < min_area_px)


def _drop_labels(m: np.ndarray, labels: np.ndarray, stats: np.ndarray, drop: np.ndarray):
    """Clear the components flagged in ``drop`` (component 0 is background)."""
    out = m.copy()
    # Component by component inside its bounding box: far cheaper than a full-image
    # lookup when (as usual) few, small components go.
    for k in np.flatnonzero(drop[1:]) + 1:
        x, y, w, h = stats[k, :4]
        crop = out[y : y + h, x : x + w]
        crop[labels[y : y + h, x : x + w] == k] = False
    return out


# Zhang-Suen thinning with lookup tables over the 8-neighbourhood code.
# Neighbour weights, clockwise from north: P2..P9 -> bits 0..7.
_WEIGHTS = np.array([[128, 1, 2], [64, 0, 4], [32, 16, 8]], dtype=np.float32)


def _zhang_suen_tables() -> tuple[np.ndarray, np.ndarray]:
    t1 = np.zeros(256, bool)
    t2 = np.zeros(256, bool)
    for code in range(256):
        p = [(code >> i) & 1 for i in range(8)]  # P2, P3, ..., P9
        b = sum(p)
        a = sum(p[i] == 0 and p[(i + 1) % 8] == 1 for i in range(8))
        if not (2 <= b <= 6 and a == 1):
            continue
        p2, _, p4, _, p6, _, p8, _ = p
        t1[code] = p2 * p4 * p6 == 0 and p4 * p6 * p8 == 0
        t2[code] = p2 * p4 * p8 == 0 and p2 * p6 * p8 == 0
    return t1, t2


_ZS1, _ZS2 = _zhang_suen_tables()


def _foreground_xy(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x and y of the nonzero pixels of a 2-D uint8 array, in raster order (int64)."""
    pts = cv2.findNonZero(m)
    if pts is None:
        empty = np.zeros(0, np.int64)
        return empty, empty
    pts = pts.reshape(-1, 2).astype(np.int64)
    return pts[:, 0], pts[:, 1]


def _thin(m: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Zhang-Suen thinning of the foreground pixels (``xs``, ``ys``) of a 0/1 mask.

    The same parallel sub-iterations as a whole-image thinning (every pixel's
    neighbourhood code is taken before any pixel of the sub-iteration is removed), but
    evaluated only at the pixels still set, which are a few per cent of a photo.

    Returns
    -------
    img : ndarray, shape (H + 2, W + 2), uint8
        The skeleton (1) on a one-pixel background frame.
    idx : ndarray of int64
        Raveled indices into ``img`` of the skeleton pixels, in raster order.
    row : int
        Row length of ``img`` (W + 2).
    """
    h, w = m.shape
    img = np.zeros((h + 2, w + 2), np.uint8)
    row = w + 2
    idx = (ys + 1) * row + (xs + 1)
    flat = img.reshape(-1)
    flat[idx] = 1
    # Raveled offsets of the neighbours with weights 1, 2, 4, ..., 128 in _WEIGHTS.
    offsets = (-row, -row + 1, 1, row + 1, row, row - 1, -1, -row - 1)
    # Bit t of ``dirty``: the pixel's neighbourhood may have changed since sub-iteration
    # t last kept it. A kept pixel whose neighbours stay is kept again, so only the
    # dirty ones are looked at (after the first passes, a few per cent).
    dirty = np.zeros_like(flat)
    dirty[idx] = 3
    while idx.size:
        changed = False
        for bit, table in ((1, _ZS1), (2, _ZS2)):
            look = idx[(dirty[idx] & bit) != 0]
            if not look.size:
                continue
            dirty[look] &= np.uint8(~bit & 3)
            code = flat[look + offsets[0]]
            for k in range(1, 8):
                code |= flat[look + offsets[k]] << np.uint8(k)
            remove = look[table[code]]
            if remove.size:
                flat[remove] = 0
                for off in offsets:
                    dirty[remove + off] = 3
                idx = idx[flat[idx] != 0]
                changed = True
        if not changed:
            break
    return img, idx, row


def skeletonize(mask: np.ndarray) -> np.ndarray:
    """One-pixel-wide skeleton of a binary mask (Zhang-Suen thinning).

    Parameters
    ----------
    mask : ndarray, shape (H, W)
        Nonzero is foreground.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    m = (np.asarray(mask) != 0).view(np.uint8)
    xs, ys = _foreground_xy(m)
    if not xs.size:
        return np.zeros(m.shape, bool)
    img, _, _ = _thin(m, xs, ys)
    return img[1:-1, 1:-1].astype(bool)


def skeleton_length(skel: np.ndarray) -> float:
    """Length of a skeleton (px): 1 per edge step, sqrt(2) per diagonal step."""
    s = skel.astype(np.uint8)
    if s.sum() <= 1:
        return float(s.sum())
    edge = int((s[:, 1:] & s[:, :-1]).sum() + (s[1:, :] & s[:-1, :]).sum())
    diag1 = s[1:, 1:] & s[:-1, :-1]
    diag2 = s[1:, :-1] & s[:-1, 1:]
    # A diagonal step is redundant when an edge path joins the same two pixels already.
    d1 = diag1 & ~(s[1:, :-1] | s[:-1, 1:])
    d2 = diag2 & ~(s[1:, 1:] | s[:-1, :-1])
    return edge + math.sqrt(2.0) * int(d1.sum() + d2.sum())


def _simplify(contour: np.ndarray, max_points: int) -> np.ndarray:
    c = contour
    eps = 0.5
    while len(c) > max_points:
        c = cv2.approxPolyDP(contour, eps, True)
        eps *= 2
    return c.reshape(-1, 2)


def measure_defects(
    mask: np.ndarray,
    *,
    image: str = "",
    prob: np.ndarray | None = None,
    spall_mask: np.ndarray | None = None,
    params: MeasureParams | None = None,
) -> list[dict[str, Any]]:
    """Measure each connected defect of a mask (see :func:`measure_and_clean`)."""
    return _measure(mask, image, prob, spall_mask, params, want_clean=False)[0]


def measure_and_clean(
    mask: np.ndarray,
    *,
    image: str = "",
    prob: np.ndarray | None = None,
    spall_mask: np.ndarray | None = None,
    params: MeasureParams | None = None,
) -> tuple[list[dict[str, Any]], np.ndarray]:
    """Measure each connected defect of a mask.

    Parameters
    ----------
    mask : ndarray, shape (H, W)
        Defect mask, nonzero is defect (cracks and area defects together).
    image : str
        Image name written into each row.
    prob : ndarray, shape (H, W), float, optional
        Defect probability; a defect's ``score`` is its mean over the component (1.0
        without it).
    spall_mask : ndarray, shape (H, W), optional
        Pixels flagged by the spall detector (see :mod:`bridge_pipeline.defects.spall`).
    params : MeasureParams, optional

    Returns
    -------
    rows : list of dict
        One dict per defect with the keys of :data:`DEFECT_COLUMNS`: ``area_px`` (px),
        ``length_px`` (skeleton length, px), ``max_width_px`` and ``mean_width_px``
        (px), ``orientation_deg`` (major axis, degrees counter-clockwise from the image
        x axis, in [0, 180)), ``bbox_*_px`` (x, y of the top-left corner, width,
        height), ``centroid_*_px``, ``contour_xy_px`` (list of [x, y] vertices of the
        outer contour), ``score`` (0-1), ``type`` (one of :data:`DEFECT_TYPES`).
        Empty when the mask is empty.
    clean : ndarray, shape (H, W), bool
        The mask without the components too small to report.
    """
    rows, clean = _measure(mask, image, prob, spall_mask, params, want_clean=True)
    assert clean is not None
    return rows, clean


def _component_stats(labels, n, xs, ys):
    """Per-label area, bounding box and centroid from the foreground pixels (raster order).

    The same values as ``cv2.connectedComponentsWithStats`` (sums of integer
    coordinates divided by the area), without its full-image statistics pass.

    Returns
    -------
    stats : ndarray, shape (n, 5), int64
        x, y, width, height, area (row 0, the background, is not filled in).
    centroids : ndarray, shape (n, 2), float64
    lab : ndarray
        Label of each foreground pixel.
    """
    w = labels.shape[1]
    lab = labels.reshape(-1)[ys * w + xs]
    area = np.bincount(lab, minlength=n)
    stats = np.zeros((n, 5), np.int64)
    centroids = np.zeros((n, 2))
    order = np.argsort(lab, kind="stable")
    start = np.zeros(n + 1, np.int64)
    np.cumsum(area, out=start[1:])
    first = start[1:n]  # components 1..n-1 are nonempty
    xo, yo = xs[order], ys[order]
    x_min = np.minimum.reduceat(xo, first)
    x_max = np.maximum.reduceat(xo, first)
    y_min, y_max = yo[first], yo[start[2:] - 1]  # raster order: first and last rows
    stats[1:, 0] = x_min
    stats[1:, 1] = y_min
    stats[1:, 2] = x_max - x_min + 1
    stats[1:, 3] = y_max - y_min + 1
    stats[:, 4] = area
    sx = np.bincount(lab, weights=xs, minlength=n)
    sy = np.bincount(lab, weights=ys, minlength=n)
    centroids[1:, 0] = sx[1:] / area[1:]
    centroids[1:, 1] = sy[1:] / area[1:]
    return stats, centroids, lab


def _central_moments(lab, n, xs, ys, stats):
    """m00, mu20, mu11, mu02 of each component, as ``cv2.moments(comp, binaryImage=True)``
    gives them for the component cropped with a one-pixel frame (see :func:`_measure`).

    The raw moments are sums of integer coordinates, exact in float64 as in OpenCV
    while below 2**53 (``exact``: components beyond that, tens of megapixels, are left
    to ``cv2.moments``); the central ones follow OpenCV's ``completeMomentState``
    operation by operation.
    """
    x0 = np.maximum(stats[:, 0] - 1, 0)
    y0 = np.maximum(stats[:, 1] - 1, 0)
    x = (xs - x0[lab]).astype(np.float64)
    y = (ys - y0[lab]).astype(np.float64)
    m00 = np.bincount(lab, minlength=n).astype(np.float64)
    m10 = np.bincount(lab, weights=x, minlength=n)
    m01 = np.bincount(lab, weights=y, minlength=n)
    m20 = np.bincount(lab, weights=x * x, minlength=n)
    m11 = np.bincount(lab, weights=x * y, minlength=n)
    m02 = np.bincount(lab, weights=y * y, minlength=n)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_m00 = 1.0 / m00
        cx = m10 * inv_m00
        cy = m01 * inv_m00
        mu20 = m20 - m10 * cx
        mu11 = m11 - m10 * cy
        mu02 = m02 - m01 * cy
    exact = np.maximum(m20, m02) < 2.0**53  # (and |m11| <= max(m20, m02))
    return m00, mu20, mu11, mu02, exact


def _skeleton_by_label(m, labels, n, xs, ys):
    """Zhang-Suen skeleton of every component at once, grouped by label.

    Thinning is local (3 x 3) and 8-connected components never touch, so thinning the
    whole mask gives each component exactly the skeleton it gets on its own.

    Returns
    -------
    sk_x, sk_y : ndarray
        Skeleton pixels sorted by label, raster order within a label.
    sk_start : ndarray, shape (n + 1,)
        Component ``k`` owns ``sk_x[sk_start[k]:sk_start[k + 1]]``.
    n_edge, n_diag : ndarray, shape (n,)
        Per component, the counts of :func:`skeleton_length`: 4-neighbour steps and
        diagonal steps not already joined by an edge path.
    """
    img, idx, row = _thin(m, xs, ys)
    flat = img.reshape(-1)
    w = m.shape[1]
    y, x = np.divmod(idx, row)
    y -= 1
    x -= 1
    lab = labels.reshape(-1)[y * w + x]
    right = flat[idx + 1]
    down = flat[idx + row]
    left = flat[idx - 1]
    edge = right + down
    # diagonal down-right, redundant when the pixel below or to the right is set
    d1 = flat[idx + row + 1] & ~(down | right)
    # diagonal down-left, redundant when the pixel below or to the left is set
    d2 = flat[idx + row - 1] & ~(down | left)
    n_edge = np.bincount(lab, weights=edge, minlength=n).astype(np.int64)
    n_diag = np.bincount(lab, weights=d1 + d2, minlength=n).astype(np.int64)
    count = np.bincount(lab, minlength=n)
    order = np.argsort(lab, kind="stable")
    sk_start = np.zeros(n + 1, np.int64)
    np.cumsum(count, out=sk_start[1:])
    return x[order], y[order], sk_start, n_edge, n_diag


def _measure(mask, image, prob, spall_mask, params, *, want_clean):
    p = params or MeasureParams()
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {m.shape}")
    # 0/1 bytes: a bool mask as it is, anything else compared with 0
    m = np.ascontiguousarray(m).view(np.uint8) if m.dtype == bool else (m != 0).view(np.uint8)
    if prob is not None and prob.shape != m.shape:
        raise ValueError(f"prob shape {prob.shape} differs from mask shape {m.shape}")
    if spall_mask is not None and spall_mask.shape != m.shape:
        raise ValueError(f"spall_mask shape {spall_mask.shape} differs from mask {m.shape}")
    xs, ys = _foreground_xy(m)
    if not xs.size:
        return [], (m.astype(bool) if want_clean else None)
    # The labels (and so the defect order) of connectedComponentsWithStats, whose
    # statistics are computed here from the foreground pixels alone.
    n, labels = cv2.connectedComponents(m, connectivity=8)
    stats, centroids, lab = _component_stats(labels, n, xs, ys)
    m00, mu20, mu11, mu02, exact = (v.tolist() for v in _central_moments(lab, n, xs, ys, stats))
    sk_x, sk_y, sk_start, n_edge, n_diag = _skeleton_by_label(m, labels, n, xs, ys)
    small = stats[:, 4] < p.min_area_px
    small[0] = False
    # No spall pixel at all (the flagger is off by default): every fraction is 0.
    with_spall = spall_mask is not None and bool(np.any(spall_mask))
    sqrt2 = math.sqrt(2.0)
    hm, wm = m.shape
    # Each component is measured on its bounding box grown by one pixel (within the
    # photo) and framed by one background pixel (see below); ``loc``: index of each
    # skeleton pixel in its component's framed box.
    cx0 = np.maximum(stats[:, 0] - 1, 0)
    cy0 = np.maximum(stats[:, 1] - 1, 0)
    cw = np.minimum(stats[:, 0] + stats[:, 2] + 1, wm) - cx0
    sk_lab = np.repeat(np.arange(n), np.diff(sk_start))
    loc = (sk_y - cy0[sk_lab] + 1) * (cw[sk_lab] + 2) + (sk_x - cx0[sk_lab] + 1)
    d_skel = np.zeros(sk_x.size, np.float32)  # distance to background on the skeleton
    stats_l, cent_l = stats.tolist(), centroids.tolist()
    sk_start_l, n_edge_l, n_diag_l = sk_start.tolist(), n_edge.tolist(), n_diag.tolist()
    measured = []
    for k in (np.flatnonzero(~small[1:]) + 1).tolist():
        x, y, w, h, area = stats_l[k]
        x0, y0 = max(x - 1, 0), max(y - 1, 0)
        x1, y1 = min(x + w + 1, wm), min(y + h + 1, hm)
        # The component on a one-pixel background frame: the distance to the nearest
        # background pixel is then measured so that components touching the border
        # are not widened.
        padded = np.zeros((y1 - y0 + 2, x1 - x0 + 2), np.uint8)
        comp = padded[1:-1, 1:-1]
        np.equal(labels[y0:y1, x0:x1], k, out=comp.view(bool))
        dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        s0, s1 = sk_start_l[k], sk_start_l[k + 1]
        if s1 > s0:
            np.take(dist.reshape(-1), loc[s0:s1], out=d_skel[s0:s1], mode="clip")
            if s1 - s0 <= 1:
                length = max(float(s1 - s0), 1.0)
            else:
                length = max(n_edge_l[k] + sqrt2 * n_diag_l[k], 1.0)
            widths = None
        else:
            # Zhang-Suen removes some tiny blobs entirely (a 2 x 2 square): the pixels
            # farthest from the background stand in for the skeleton.
            dist = dist[1:-1, 1:-1]
            skel = dist == dist.max()
            widths = np.maximum(2.0 * dist[skel] - 1.0, 1.0)
            length = max(skeleton_length(skel), 1.0)
        if exact[k]:
            mom = {"m00": m00[k], "mu20": mu20[k], "mu11": mu11[k], "mu02": mu02[k]}
        else:
            mom = cv2.moments(comp, binaryImage=True)
        orientation = _orientation_deg(mom)
        contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        poly = _simplify(max(contours, key=len), p.max_contour_points)
        poly += (x0, y0)
        score = cv2.mean(prob[y0:y1, x0:x1], comp)[0] if prob is not None else 1.0
        spall_frac = (
            cv2.mean((spall_mask[y0:y1, x0:x1] != 0).view(np.uint8), comp)[0] if with_spall else 0.0
        )
        measured.append((k, area, length, orientation, poly.tolist(), score, spall_frac, widths))
    # Crack width 2 d - 1 (at least 1) on every skeleton pixel at once.
    all_widths = np.maximum(2.0 * d_skel - 1.0, 1.0)
    rows: list[dict[str, Any]] = []
    for k, area, length, orientation, poly, score, spall_frac, widths in measured:
        if widths is None:
            widths = all_widths[sk_start_l[k] : sk_start_l[k + 1]]
        mean_w = float(widths.sum() / widths.size)
        if spall_frac >= p.spall_min_fraction:
            kind = "spall"
        elif length >= p.crack_min_elongation * mean_w:
            kind = "crack"
        else:
            kind = "other"
        x, y, w, h, _ = stats_l[k]
        rows.append(
            {
                "image": image,
                "defect_id": len(rows),
                "type": kind,
                "score": round(score, 4),
                "area_px": area,
                "length_px": round(length, 2),
                "max_width_px": round(float(widths.max()), 2),
                "mean_width_px": round(mean_w, 2),
                "orientation_deg": round(orientation, 2),
                "bbox_x_px": x,
                "bbox_y_px": y,
                "bbox_w_px": w,
                "bbox_h_px": h,
                "centroid_x_px": round(cent_l[k][0], 2),
                "centroid_y_px": round(cent_l[k][1], 2),
                "contour_xy_px": poly,
            }
        )
    clean = _drop_labels(m.astype(bool), labels, stats, small) if want_clean else None
    return rows, clean


def _orientation_deg(mom: dict[str, float]) -> float:
    """Major-axis direction from image moments, degrees counter-clockwise from +x, [0, 180)."""
    if mom["m00"] < 2:
        return 0.0
    # Image y points down; negate it so angles read counter-clockwise as on a drawing.
    theta = 0.5 * math.atan2(-2.0 * mom["mu11"], mom["mu20"] - mom["mu02"])
    return math.degrees(theta) % 180.0
