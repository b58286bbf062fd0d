"""Aligning a previous photo to a current one: SIFT, ratio test, RANSAC (report section 4.2).

:func:`align_images` fits a homography or an affine transform that maps previous-photo
pixels onto current-photo pixels and says how well it fits; :func:`warp_to_current` applies
it; :func:`valid_region` marks the current-photo pixels where the comparison means
something (inside the warped previous photo, within the inliers' hull, and locally
similar after alignment).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import cv2
import numpy as np

from bridge_pipeline.growth.config import GrowthConfig

__all__ = [
    "Alignment",
    "align_images",
    "align_planes",
    "plane_labels",
    "sift_features",
    "valid_region",
    "warp_planes",
    "warp_to_current",
]


@dataclasses.dataclass(frozen=True, eq=False)
class Alignment:
    """Result of aligning a previous photo to a current one.

    Attributes
    ----------
    ok : bool
        True when the fit passed ``min_inliers``, ``max_residual_px`` and
        ``min_support_fraction``.
    reason : str
        Why it did not (empty when ``ok``).
    model : str
        ``"homography"`` or ``"affine"``.
    matrix : ndarray, shape (3, 3), float64, or None
        ``x_current ~ matrix @ x_previous`` in homogeneous pixel coordinates (pixel centres
        at ``(c + 0.5, r + 0.5)`` or integer positions alike: the map is the same).
    n_keypoints_previous, n_keypoints_current, n_matches, n_inliers : int
        SIFT keypoints per photo, matches passing the ratio test, RANSAC inliers.
    residual_px_median, residual_px_p90 : float
        Inlier transfer residuals (px, current photo), NaN without a fit.
    support_fraction : float
        Area of the inliers' convex hull as a fraction of the current photo.
    hull_xy_px : ndarray, shape (k, 2), float32
        Convex hull of the inliers in the current photo (px).
    """

    ok: bool
    reason: str
    model: str
    matrix: np.ndarray | None
    n_keypoints_previous: int = 0
    n_keypoints_current: int = 0
    n_matches: int = 0
    n_inliers: int = 0
    residual_px_median: float = float("nan")
    residual_px_p90: float = float("nan")
    support_fraction: float = 0.0
    hull_xy_px: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), np.float32))

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "reason": self.reason,
            "model": self.model,
            "matrix": None if self.matrix is None else self.matrix.tolist(),
            "n_keypoints_previous": self.n_keypoints_previous,
            "n_keypoints_current": self.n_keypoints_current,
            "n_matches": self.n_matches,
            "n_inliers": self.n_inliers,
            "residual_px_median": self.residual_px_median,
            "residual_px_p90": self.residual_px_p90,
            "support_fraction": self.support_fraction,
        }


def sift_features(gray: np.ndarray, config: GrowthConfig) -> tuple[np.ndarray, np.ndarray]:
    """SIFT keypoints and descriptors of one grayscale photo.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    config : GrowthConfig

    Returns
    -------
    xy_px : ndarray, shape (n, 2), float32
        Keypoint positions at full resolution (OpenCV convention: integer at pixel centre).
    descriptors : ndarray, shape (n, 128), float32
    """
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"expected a 2-D uint8 image, got {gray.dtype} {gray.shape}")
    scale = 1.0
    img = gray
    if config.max_side_px and max(gray.shape) > config.max_side_px:
        scale = config.max_side_px / max(gray.shape)
        img = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    sift = cv2.SIFT_create(
        nfeatures=config.sift_features, contrastThreshold=config.sift_contrast_threshold
    )
    kps, desc = sift.detectAndCompute(img, None)
    if desc is None or not kps:
        return np.zeros((0, 2), np.float32), np.zeros((0, 128), np.float32)
    xy = np.array([k.pt for k in kps], np.float32)
    if scale != 1.0:
        xy = (xy + 0.5) / scale - 0.5
    return xy, desc.astype(np.float32)


def _match(d_prev: np.ndarray, d_cur: np.ndarray, ratio: float) -> np.ndarray:
    """Index pairs (m, 2) ``[i_prev, i_cur]`` passing the ratio test, mutually unique."""
    if len(d_prev) < 2 or len(d_cur) < 2:
        return np.zeros((0, 2), int)
    matcher = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64})
    knn = matcher.knnMatch(d_prev, d_cur, k=2)
    pairs = [
        (m[0].queryIdx, m[0].trainIdx, m[0].distance)
        for m in knn
        if len(m) == 2 and m[0].distance < ratio * m[1].distance
    ]
    if not pairs:
        return np.zeros((0, 2), int)
    arr = np.array(pairs)
    # keep one match per current keypoint (the closest): repeated texture maps many to one
    order = np.argsort(arr[:, 2])
    _, first = np.unique(arr[order, 1], return_index=True)
    return arr[order[first], :2].astype(int)


def _transfer(matrix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    h = np.c_[xy, np.ones(len(xy))] @ matrix.T
    return h[:, :2] / h[:, 2:3]


def align_images(
    previous_gray: np.ndarray,
    current_gray: np.ndarray,
    config: GrowthConfig | None = None,
    *,
    model: str | None = None,
    features: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> Alignment:
    """Fit the transform that maps the previous photo onto the current one.

    Parameters
    ----------
    previous_gray, current_gray : ndarray, shape (H, W), uint8
        Grayscale photos (they may differ in size).
    config : GrowthConfig, optional
    model : {"homography", "affine"}, optional
        Overrides ``config.alignment_model``.
    features : ((xy_prev, desc_prev), (xy_cur, desc_cur)), optional
        Precomputed :func:`sift_features` of both photos (to fit both models once).

    Returns
    -------
    Alignment
        ``ok`` False with a reason when the photos do not align; never raises for that.
    """
    config = config or GrowthConfig()
    model = model or config.alignment_model
    if model not in ("homography", "affine"):
        raise ValueError(f"unknown alignment model {model!r}")
    src, dst, base, failed = _matched(previous_gray, current_gray, config, model, features)
    if failed is not None:
        return failed
    return _fit(src, dst, current_gray.shape, config, model, base)


def _matched(previous_gray, current_gray, config, model, features):
    """Matched keypoint positions ``(src, dst)``, the Alignment's counts, and an
    Alignment that says why not when there are too few matches (else None)."""
    if features is None:
        features = (sift_features(previous_gray, config), sift_features(current_gray, config))
    (xy_p, d_p), (xy_c, d_c) = features
    base: dict[str, Any] = {
        "model": model,
        "n_keypoints_previous": len(xy_p),
        "n_keypoints_current": len(xy_c),
    }
    idx = _match(d_p, d_c, config.ratio)
    base["n_matches"] = len(idx)
    need = max(config.min_inliers, 4)
    if len(idx) < need:
        failed = Alignment(False, f"too few matches ({len(idx)} < {need})", matrix=None, **base)
        return None, None, base, failed
    src = xy_p[idx[:, 0]].astype(np.float64)
    dst = xy_c[idx[:, 1]].astype(np.float64)
    return src, dst, base, None


def _fit(
    src: np.ndarray,
    dst: np.ndarray,
    shape: tuple[int, int],
    config: GrowthConfig,
    model: str,
    base: dict[str, Any],
    min_support: float | None = None,
) -> Alignment:
    """One RANSAC fit of ``model`` to the matches, checked (``ok`` False with the reason)."""
    if model == "homography":
        matrix, inl = cv2.findHomography(
            src, dst, cv2.USAC_MAGSAC, config.ransac_px, maxIters=10000, confidence=0.9999
        )
    else:
        a, inl = cv2.estimateAffine2D(
            src,
            dst,
            method=cv2.RANSAC,
            ransacReprojThreshold=config.ransac_px,
            maxIters=10000,
            confidence=0.9999,
            refineIters=20,
        )
        matrix = None if a is None else np.vstack([a, [0.0, 0.0, 1.0]])
    if matrix is None or inl is None or not np.isfinite(matrix).all():
        return Alignment(False, "RANSAC found no consistent transform", matrix=None, **base)
    inl = inl.ravel().astype(bool)
    res = np.linalg.norm(_transfer(matrix, src[inl]) - dst[inl], axis=1)
    h, w = shape
    hull = (
        cv2.convexHull(dst[inl].astype(np.float32)).reshape(-1, 2)
        if inl.sum() >= 3
        else np.zeros((0, 2), np.float32)
    )
    support = float(cv2.contourArea(hull)) / float(h * w) if len(hull) >= 3 else 0.0
    fit = Alignment(
        True,
        "",
        matrix=matrix,
        n_inliers=int(inl.sum()),
        residual_px_median=float(np.median(res)) if res.size else float("nan"),
        residual_px_p90=float(np.percentile(res, 90)) if res.size else float("nan"),
        support_fraction=support,
        hull_xy_px=hull.astype(np.float32),
        **base,
    )
    reason = ""
    min_support = config.min_support_fraction if min_support is None else min_support
    det = np.linalg.det(matrix[:2, :2] / (matrix[2, 2] if matrix[2, 2] else 1.0))
    if fit.n_inliers < config.min_inliers:
        reason = f"too few inliers ({fit.n_inliers} < {config.min_inliers})"
    elif not fit.residual_px_median <= config.max_residual_px:
        reason = (
            f"residual too large ({fit.residual_px_median:.2f} px > "
            f"{config.max_residual_px} px median)"
        )
    elif support < min_support:
        reason = f"inliers cover too little of the photo ({support:.1%} < {min_support:.0%})"
    elif not 0.1 < abs(det) < 10.0:
        reason = f"degenerate transform (scale change x{abs(det) ** 0.5:.2f})"
    if reason:
        return dataclasses.replace(fit, ok=False, reason=reason)
    return fit


def align_planes(
    previous_gray: np.ndarray,
    current_gray: np.ndarray,
    config: GrowthConfig | None = None,
    *,
    features: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> list[Alignment]:
    """Fit one transform per planar face that the two photos share (sequential RANSAC).

    A homography maps one plane exactly; a photo of a bridge shows several faces (a
    girder's side and soffit, the deck, a pier). The first fit is :func:`align_images`'s;
    each further one is fitted to the matches that no earlier transform explains (farther
    than ``2 x ransac_px``) and kept when it passes the same checks, its inliers covering
    at least ``min_plane_support_fraction`` of the photo. At most ``max_planes`` fits.

    Returns
    -------
    list of Alignment
        The first is the primary fit (``ok`` False with its reason when the photos do not
        align: then it is the only entry); the others are all ``ok``.
    """
    config = config or GrowthConfig()
    model = config.alignment_model
    src, dst, base, failed = _matched(previous_gray, current_gray, config, model, features)
    if failed is not None:
        return [failed]
    need = max(config.min_inliers, 4)
    planes = [_fit(src, dst, current_gray.shape, config, model, base)]
    if not planes[0].ok:
        return planes
    left = np.ones(len(src), bool)
    while len(planes) < config.max_planes:
        # the matches the newest transform explains leave the pool
        left &= (
            np.linalg.norm(_transfer(planes[-1].matrix, src) - dst, axis=1) > 2 * config.ransac_px
        )
        if left.sum() < need:
            break
        sub = dict(base, n_matches=int(left.sum()))
        fit = _fit(
            src[left], dst[left], current_gray.shape, config, model, sub,
            min_support=config.min_plane_support_fraction,
        )  # fmt: skip
        if not fit.ok:
            break
        planes.append(fit)
    return planes


def warp_to_current(
    image: np.ndarray,
    alignment: Alignment,
    current_shape: tuple[int, int],
    *,
    interpolation: int = cv2.INTER_LINEAR,
) -> np.ndarray:
    """Warp a previous-photo array into the current photo's pixel grid.

    Parameters
    ----------
    image : ndarray, shape (H', W') or (H', W', C)
    alignment : Alignment
        With a matrix.
    current_shape : (H, W)
    interpolation : int
        OpenCV interpolation flag.

    Returns
    -------
    ndarray, shape (H, W) or (H, W, C)
        Zero outside the previous photo.
    """
    if alignment.matrix is None:
        raise ValueError("the alignment has no transform to apply")
    h, w = current_shape[:2]
    return cv2.warpPerspective(
        image,
        alignment.matrix,
        (w, h),
        flags=interpolation,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def _block_ncc(a: np.ndarray, b: np.ndarray, block: int) -> np.ndarray:
    """Zero-mean NCC of ``a`` and ``b`` per ``block`` x ``block`` tile (tile grid)."""
    h, w = a.shape
    gh, gw = -(-h // block), -(-w // block)
    pa = np.zeros((gh * block, gw * block), np.float32)
    pb = np.zeros_like(pa)
    pa[:h, :w] = a
    pb[:h, :w] = b
    ta = pa.reshape(gh, block, gw, block).transpose(0, 2, 1, 3).reshape(gh, gw, -1)
    tb = pb.reshape(gh, block, gw, block).transpose(0, 2, 1, 3).reshape(gh, gw, -1)
    ta = ta - ta.mean(axis=2, keepdims=True)
    tb = tb - tb.mean(axis=2, keepdims=True)
    den = np.sqrt((ta * ta).sum(axis=2) * (tb * tb).sum(axis=2))
    with np.errstate(invalid="ignore", divide="ignore"):
        ncc = np.where(den > 1e-6, (ta * tb).sum(axis=2) / den, 0.0)
    return ncc


def _covered(
    previous_shape: tuple[int, ...], alignment: Alignment, shape: tuple[int, int], config
) -> np.ndarray:
    """Current-photo pixels inside the warped previous photo (with a margin of
    ``tolerance_px + 1``) and inside the inliers' convex hull."""
    h, w = shape
    ones = np.full(previous_shape[:2], 255, np.uint8)
    covered = warp_to_current(ones, alignment, (h, w), interpolation=cv2.INTER_NEAREST) > 0
    r = config.tolerance_px + 1
    covered = cv2.erode(covered.view(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
    if len(alignment.hull_xy_px) >= 3:
        hull = np.zeros((h, w), np.uint8)
        cv2.fillPoly(hull, [np.round(alignment.hull_xy_px).astype(np.int32)], 1)
        covered &= hull > 0
    return covered


def valid_region(
    previous_gray: np.ndarray,
    current_gray: np.ndarray,
    alignment: Alignment,
    config: GrowthConfig | None = None,
) -> np.ndarray:
    """Current-photo pixels where the aligned photos can be compared.

    A pixel is valid when the previous photo covers it (with a margin of
    ``tolerance_px``), it lies inside the inliers' convex hull, and its block of
    ``ncc_block_px`` correlates (zero-mean NCC) above ``min_block_ncc`` between the current
    photo and the aligned previous photo.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    config = config or GrowthConfig()
    h, w = current_gray.shape
    if alignment.matrix is None:
        return np.zeros((h, w), bool)
    covered = _covered(previous_gray.shape, alignment, (h, w), config)
    if config.ncc_block_px:
        warped = warp_to_current(previous_gray, alignment, (h, w)).astype(np.float32)
        b = config.ncc_block_px
        ncc = _block_ncc(current_gray.astype(np.float32), warped, b)
        good = np.repeat(np.repeat(ncc >= config.min_block_ncc, b, axis=0), b, axis=1)[:h, :w]
        covered &= good
    return covered


def plane_labels(
    previous_gray: np.ndarray,
    current_gray: np.ndarray,
    planes: list[Alignment],
    config: GrowthConfig | None = None,
) -> np.ndarray:
    """Which transform of ``planes`` each current-photo pixel is compared under.

    Per block of ``ncc_block_px``, the plane whose aligned previous photo correlates best
    with the current photo, when that NCC reaches ``min_block_ncc``; a pixel takes its
    block's plane where that plane's warped previous photo and inlier hull cover it
    (as :func:`valid_region` does for one transform).

    Returns
    -------
    ndarray, shape (H, W), int8
        Index into ``planes``, -1 where nothing is compared.
    """
    config = config or GrowthConfig()
    h, w = current_gray.shape
    labels = np.full((h, w), -1, np.int8)
    planes = [p for p in planes if p.matrix is not None]
    if not planes:
        return labels
    if len(planes) == 1 or not config.ncc_block_px:
        labels[valid_region(previous_gray, current_gray, planes[0], config)] = 0
        return labels
    b = config.ncc_block_px
    cur = current_gray.astype(np.float32)
    scores, covers = [], []
    for p in planes:
        covered = _covered(previous_gray.shape, p, (h, w), config)
        warped = warp_to_current(previous_gray, p, (h, w)).astype(np.float32)
        ncc = _block_ncc(cur, warped, b)
        # a block counts for a plane only where the plane covers most of it
        gh, gw = ncc.shape
        pad = np.zeros((gh * b, gw * b), np.float32)
        pad[:h, :w] = covered
        frac = pad.reshape(gh, b, gw, b).mean(axis=(1, 3))
        scores.append(np.where(frac >= 0.5, ncc, -np.inf))
        covers.append(covered)
    scores = np.stack(scores)
    best = np.argmax(scores, axis=0)
    ok = np.take_along_axis(scores, best[None], axis=0)[0] >= config.min_block_ncc
    block = np.where(ok, best, -1).astype(np.int8)
    full = np.repeat(np.repeat(block, b, axis=0), b, axis=1)[:h, :w]
    for k, covered in enumerate(covers):
        labels[(full == k) & covered] = k
    return labels


def warp_planes(
    image: np.ndarray,
    planes: list[Alignment],
    labels: np.ndarray,
    *,
    interpolation: int = cv2.INTER_LINEAR,
) -> np.ndarray:
    """Warp a previous-photo array into the current photo, each pixel under its plane.

    ``labels`` comes from :func:`plane_labels`; pixels labelled -1 are zero.
    """
    h, w = labels.shape
    out = np.zeros((h, w, *image.shape[2:]), image.dtype)
    for k, p in enumerate(planes):
        sel = labels == k
        if sel.any():
            out[sel] = warp_to_current(image, p, (h, w), interpolation=interpolation)[sel]
    return out
