"""Depth maps on CPU: semi-global matching on rectified image pairs.

For a reference view and one neighbour (both undistorted pinhole cameras), both images are
rotated onto a common image plane whose x axis runs along the baseline (reference to
neighbour), so that epipolar lines are image rows and the reference is always the left
image. OpenCV's ``StereoSGBM`` finds the disparity; it is converted back to depth along
each reference-image ray. No ``cv2.stereoRectify`` is needed: its vertical-baseline case
would need a transposed matcher.

Depth maps are written in COLMAP's dense workspace format (``Mat<float>``: the text header
``width&height&channels&`` then float32 values, channel-major, row-major), which
``pycolmap.stereo_fusion`` reads and :func:`read_colmap_array` reads back.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "PinholeView",
    "depth_from_pair",
    "normals_from_depth",
    "read_colmap_array",
    "write_colmap_array",
]


@dataclasses.dataclass(frozen=True)
class PinholeView:
    """An undistorted view.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
        Calibration matrix, pixels.
    R : ndarray, shape (3, 3)
        Rotation ``cam_from_world``.
    t : ndarray, shape (3,)
        Translation ``cam_from_world`` (``x_cam = R @ x_world + t``), metres.
    width, height : int
        Image size, pixels.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    @property
    def centre_world(self) -> np.ndarray:
        return -self.R.T @ self.t

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Camera-frame rays ``K^-1 [u, v, 1]`` (z = 1) of pixels ``(u, v)``, shape
        ``u.shape + (3,)``."""
        uv1 = np.stack([u, v, np.ones_like(u)], axis=-1).astype(np.float64)
        return uv1 @ np.linalg.inv(self.K).T


def write_colmap_array(path: Path, array: np.ndarray) -> None:
    """Write a (h, w) or (h, w, c) float32 array as a COLMAP ``Mat<float>`` file."""
    arr = np.asarray(array, dtype=np.float32)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    h, w, c = arr.shape
    with open(path, "wb") as fh:
        fh.write(f"{w}&{h}&{c}&".encode("ascii"))
        fh.write(np.ascontiguousarray(arr.transpose(2, 0, 1)).astype("<f4").tobytes())


def read_colmap_array(path: Path) -> np.ndarray:
    """Read a COLMAP ``Mat<float>`` file: (h, w) for one channel, else (h, w, c) float32."""
    data = Path(path).read_bytes()
    fields, pos = [], 0
    while len(fields) < 3:
        end = data.index(b"&", pos)
        fields.append(int(data[pos:end]))
        pos = end + 1
    w, h, c = fields
    arr = np.frombuffer(data, dtype="<f4", offset=pos, count=w * h * c).reshape(c, h, w)
    arr = arr.transpose(1, 2, 0)
    return np.ascontiguousarray(arr[:, :, 0] if c == 1 else arr)


def _rectifying_rotation(ref: PinholeView, src: PinholeView) -> tuple[np.ndarray, float]:
    """``rect_from_world`` rotation (x along the baseline) and the baseline length (m)."""
    baseline = src.centre_world - ref.centre_world
    b = float(np.linalg.norm(baseline))
    x = baseline / b
    z_mean = ref.R[2] + src.R[2]
    z = z_mean - x * (z_mean @ x)
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    return np.stack([x, y, z]), b


def _homography(k_new: np.ndarray, r_rect_from_cam: np.ndarray, k_old: np.ndarray) -> np.ndarray:
    return k_new @ r_rect_from_cam @ np.linalg.inv(k_old)


def linear_in_pixels(
    row: np.ndarray,
    width: int,
    height: int,
    *,
    x0: int = 0,
    y0: int = 0,
    dtype: type = np.float64,
) -> np.ndarray:
    """``row . [u, v, 1]`` for the pixels ``x0 <= u < x0 + width``, ``y0 <= v < y0 +
    height``, shape (height, width). With ``row = K^-T a`` it is ``a`` dotted with each
    pixel's ray ``K^-1 [u, v, 1]``: no (h, w, 3) array of rays is needed."""
    g = np.asarray(row).astype(dtype)
    u = np.arange(x0, x0 + width, dtype=dtype)[None, :]
    v = np.arange(y0, y0 + height, dtype=dtype)[:, None]
    return g[0] * u + (g[1] * v + g[2])


def _sampling_maps(h_src_from_out: np.ndarray, width: int, height: int) -> tuple[np.ndarray, ...]:
    """``cv2.remap`` maps: for each output pixel, where to sample the source image."""
    pz = linear_in_pixels(h_src_from_out[2], width, height)
    with np.errstate(divide="ignore", invalid="ignore"):
        mx = (linear_in_pixels(h_src_from_out[0], width, height) / pz).astype(np.float32)
        my = (linear_in_pixels(h_src_from_out[1], width, height) / pz).astype(np.float32)
    bad = ~(pz > 0)
    mx[bad] = -1.0
    my[bad] = -1.0
    return mx, my


def depth_from_pair(
    ref_gray: np.ndarray,
    src_gray: np.ndarray,
    ref: PinholeView,
    src: PinholeView,
    depth_range_m: tuple[float, float],
    *,
    block_size_px: int = 5,
    uniqueness_pct: int = 5,
    max_disparities_px: int = 256,
    speckle_window_px: int = 0,
) -> np.ndarray:
    """Depth map of ``ref`` (h, w) float32 metres from one neighbour; 0 where unknown.

    Parameters
    ----------
    ref_gray, src_gray : ndarray, uint8
        Undistorted grey images of the two views, sizes ``(ref.height, ref.width)`` and
        ``(src.height, src.width)``.
    ref, src : PinholeView
    depth_range_m : (float, float)
        Nearest and farthest depth searched along the reference rays, metres.
    block_size_px, uniqueness_pct, max_disparities_px, speckle_window_px
        Semi-global matcher settings (see :class:`~bridge_pipeline.dense.DenseConfig`).

    Notes
    -----
    Depth is the z coordinate in the reference camera frame (COLMAP's convention).
    """
    r_rect, baseline_m = _rectifying_rotation(ref, src)
    r1 = r_rect @ ref.R.T  # rect_from_ref_cam
    r2 = r_rect @ src.R.T
    f = float(np.sqrt(abs(np.linalg.det(ref.K[:2, :2]))))
    # Canvas: the reference image's footprint on the rectified plane.
    corners = np.array(
        [[0, 0, 1], [ref.width, 0, 1], [0, ref.height, 1], [ref.width, ref.height, 1]], float
    )
    rays = corners @ np.linalg.inv(ref.K).T @ r1.T
    if np.any(rays[:, 2] <= 0.05):
        return np.zeros((ref.height, ref.width), np.float32)
    xy = f * rays[:, :2] / rays[:, 2:3]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    z_near, z_far = depth_range_m
    # Disparity of the rectified pair (same K apart from cx): d = f_r * B / z_rect; z_rect of
    # a ray is its reference depth times (r1 @ ray).z, extreme at the image corners.
    d_min = f * baseline_m / (z_far * float(np.max(rays[:, 2])))
    d_max = f * baseline_m / (z_near * float(np.min(rays[:, 2])))
    max_disp = (max_disparities_px // 16) * 16
    # Downscale the pair when the canvas would be much larger than the image, or when the
    # disparity range exceeds the search budget (wide baselines): the cost stays bounded.
    scale = min(
        1.0,
        1.5 * max(ref.width, ref.height) / float(max(hi - lo)),
        (max_disp - 4) / max(d_max - d_min, 1e-9),
    )
    f_r = f * scale
    lo, hi = lo * scale, hi * scale
    width_r, height_r = int(np.ceil(hi[0] - lo[0])), int(np.ceil(hi[1] - lo[1]))
    shift = float(np.floor(d_min * scale))
    num_disp = int(np.ceil((d_max * scale - shift + 2) / 16.0)) * 16
    num_disp = min(max(num_disp, 16), max_disp)
    pad = num_disp  # SGBM leaves the first num_disp columns of the left image undefined
    k1 = np.array([[f_r, 0, -lo[0] + pad], [0, f_r, -lo[1]], [0, 0, 1]])
    k2 = k1.copy()
    k2[0, 2] += shift
    h1 = _homography(k1, r1, ref.K)
    h2 = _homography(k2, r2, src.K)
    size = (width_r + pad, height_r)
    left = cv2.warpPerspective(ref_gray, h1, size, flags=cv2.INTER_LINEAR)
    right = cv2.warpPerspective(src_gray, h2, size, flags=cv2.INTER_LINEAR)
    block = block_size_px
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num_disp,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=uniqueness_pct,
        speckleWindowSize=speckle_window_px,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )
    disp = sgbm.compute(left, right).astype(np.float32) / 16.0
    valid = disp > 0
    # A pixel without texture in the right image (outside its footprint) gives nothing.
    right_mask = cv2.warpPerspective(
        np.full(src_gray.shape, 255, np.uint8), h2, size, flags=cv2.INTER_NEAREST
    )
    valid &= cv2.erode(right_mask, np.ones((3, 3), np.uint8)) > 0
    z_rect = np.where(valid, f_r * baseline_m / np.maximum(disp + shift, 1e-6), 0.0)
    # Back to the reference image: sample z_rect along each reference pixel's ray.
    mx, my = _sampling_maps(h1, ref.width, ref.height)
    # Linear interpolation, kept only where all four canvas neighbours have a depth.
    z_ref_rect = cv2.remap(z_rect.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderValue=0)
    full = cv2.remap(valid.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderValue=0)
    z_ref_rect[full < 0.999] = 0.0
    # z in the rectified frame of each reference ray K^-1 [u, v, 1]: linear in u and v
    ray_rect_z = linear_in_pixels(np.linalg.inv(ref.K).T @ r1[2], ref.width, ref.height)
    depth = np.where(z_ref_rect > 0, z_ref_rect / ray_rect_z, 0.0).astype(np.float32)
    depth[(depth < z_near) | (depth > z_far)] = 0.0
    return depth


def normals_from_depth(depth: np.ndarray, K: np.ndarray, *, step_px: int = 2) -> np.ndarray:
    """Unit normals (h, w, 3) float32 in the camera frame, facing the camera; 0 where unknown.

    From central differences of the back-projected points ``step_px`` pixels apart (a
    wider step smooths the matcher's quantisation).
    """
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    kinv = np.linalg.inv(K).astype(np.float32)
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ kinv.T
    pts = rays * depth[..., None]
    s = step_px
    du = np.zeros_like(pts)
    dv = np.zeros_like(pts)
    du[:, s:-s] = pts[:, 2 * s :] - pts[:, : -2 * s]
    dv[s:-s] = pts[2 * s :] - pts[: -2 * s]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    ok = depth > 0
    for shift_u, shift_v in ((s, 0), (-s, 0), (0, s), (0, -s)):
        ok &= np.roll(depth, (shift_v, shift_u), axis=(0, 1)) > 0
    # Rejects normals across depth jumps (e.g. an edge of the deck against the ground).
    ok &= norm[..., 0] > 1e-12
    n = np.where(ok[..., None], n / np.maximum(norm, 1e-12), 0.0)
    facing = np.sum(n * rays, axis=-1) > 0
    n[facing] *= -1.0
    return n.astype(np.float32)
