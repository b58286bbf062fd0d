"""One photo's defects lifted to 3-D: an :class:`Observation` per defect and view.

For each defect of ``defect_masks`` the points of the cloud that the photo sees around it
(:class:`~bridge_pipeline.mapping.project.FrontBuffer`) give the surface plane; each
defect pixel's ray meets that plane. Lengths, widths and areas are then measured on the
surface, in metres, so an oblique view measures the same as a square-on one: the width
of a crack at a skeleton pixel is its width in pixels times the distance on the surface
between the two pixel edges across the crack.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from bridge_pipeline.defects.measure import skeletonize
from bridge_pipeline.defects.widths import linear_gray, median_along, photometric_widths
from bridge_pipeline.mapping.config import MappingConfig
from bridge_pipeline.mapping.project import (
    CameraView,
    Chunks,
    FrontBuffer,
    Plane,
    chunk_order,
    fit_plane,
    front_buffer,
    lift_pixels,
    point_spacing,
    project_cloud,
)
from bridge_pipeline.mapping.skeleton import (
    KULPA_DIAGONAL,
    KULPA_STRAIGHT,
    chain_edges,
    prune_corners,
)

__all__ = ["Cloud", "Observation", "observe_image"]

MAX_SAMPLES = 400


@dataclasses.dataclass(frozen=True)
class Cloud:
    """The inspection's cloud in the local frame, with its element index per point.

    ``element_index`` is -1 for points on no element (or all -1 without element labels).
    ``chunks`` is set by :meth:`chunked` (points sorted by cube, for frustum culling), and
    so is ``spacing_m`` (:func:`~bridge_pipeline.mapping.project.point_spacing`, measured
    once instead of per photo).
    """

    xyz: np.ndarray
    element_index: np.ndarray
    chunks: Chunks | None = None
    spacing_m: float | None = None

    def chunked(self, size_m: float = 2.0) -> Cloud:
        """The same cloud sorted by cubes of ``size_m`` (photos then project only the cubes
        they can see), with its point spacing."""
        order, chunks = chunk_order(self.xyz, size_m)
        return Cloud(
            np.ascontiguousarray(self.xyz[order]),
            self.element_index[order],
            chunks,
            point_spacing(self.xyz),
        )

    def __post_init__(self) -> None:
        if self.xyz.ndim != 2 or self.xyz.shape[1] != 3:
            raise ValueError(f"cloud xyz must be (n, 3), got {self.xyz.shape}")
        if len(self.element_index) != len(self.xyz):
            raise ValueError("element_index must have one entry per point")


@dataclasses.dataclass
class Observation:
    """A defect of one photo, on the surface in 3-D (local frame, metres)."""

    image: str
    defect_id: int
    type: str
    score: float
    element_index: int
    element_share: float
    centroid: np.ndarray
    normal: np.ndarray
    samples: np.ndarray  # (k, 3) lifted skeleton (cracks) or footprint (areas)
    outline: np.ndarray  # (m, 3) the lifted contour (areas); cracks: their samples
    length_m: float
    max_width_mm: float
    mean_width_mm: float
    area_m2: float
    gsd_mm: float
    truncated: bool
    plane_rms_mm: float
    # cracks: what one pixel spans on the surface across the crack (median along it),
    # the resolution its widths were read at; ``gsd_mm`` on an oblique view is finer
    width_gsd_mm: float = math.nan


def _across_directions(comp: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Unit image direction across the crack at skeleton pixels (structure tensor)."""
    f = cv2.GaussianBlur(comp.astype(np.float32), (0, 0), 1.5)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3)
    jxx = cv2.GaussianBlur(gx * gx, (0, 0), 2.0)[ys, xs]
    jyy = cv2.GaussianBlur(gy * gy, (0, 0), 2.0)[ys, xs]
    jxy = cv2.GaussianBlur(gx * gy, (0, 0), 2.0)[ys, xs]
    theta = 0.5 * np.arctan2(2.0 * jxy, jxx - jyy)  # direction of the strongest gradient
    return np.stack([np.cos(theta), np.sin(theta)], axis=1)


def _component(mask: np.ndarray, box: tuple[int, int, int, int], area: int) -> np.ndarray | None:
    """The connected defect of a table row, cut out of the mask by its box: the component
    of the crop whose box is the whole crop and whose area is the row's (labelling the
    crop, not the whole photo)."""
    x, y, w, h = box
    crop = (mask[y : y + h, x : x + w] != 0).astype(np.uint8)
    if crop.shape != (h, w) or not crop.any():
        return None
    n, labels, stats, _ = cv2.connectedComponentsWithStats(crop, connectivity=8)
    for k in range(1, n):
        sx, sy, sw, sh, sa = (int(v) for v in stats[k])
        if (sx, sy, sw, sh) == (0, 0, w, h) and sa == area:
            return labels == k
    return None


Lifter = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclasses.dataclass(frozen=True, eq=False)
class _Shape:
    """What :func:`_measure` reads of a defect's shape on the surface (local frame).

    ``length_m`` metres; ``max_width_mm``, ``mean_width_mm`` millimetres (NaN for areas);
    ``samples`` (k, 3) and ``outline`` (m, 3) metres; ``centroid`` (3,) metres;
    ``width_gsd_mm`` what a pixel spans across a crack (NaN for areas).
    """

    length_m: float
    max_width_mm: float
    mean_width_mm: float
    samples: np.ndarray
    outline: np.ndarray
    centroid: np.ndarray
    width_gsd_mm: float = math.nan


def _pixel_area_m2(lift: Lifter, centroid_uv: np.ndarray, c_xyz: np.ndarray, gsd_m: float) -> float:
    """Area on the surface of one pixel at the centroid (m^2): the footprint spanned by
    one pixel step in u and in v; ``gsd_m ** 2`` where that is undefined."""
    du, _ = lift(centroid_uv + np.array([[1.0, 0.0]]))
    dv, _ = lift(centroid_uv + np.array([[0.0, 1.0]]))
    px_area = float(np.linalg.norm(np.cross(du[0] - c_xyz[0], dv[0] - c_xyz[0])))
    if not math.isfinite(px_area) or px_area <= 0.0:
        px_area = gsd_m**2
    return px_area


def _truncated(view: CameraView, row: dict[str, Any], border_px: int) -> bool:
    """Whether the defect's box touches the photo's border (within ``border_px``)."""
    h, w = view.height, view.width
    b = border_px
    bx, by, bw, bh = row["bbox_x_px"], row["bbox_y_px"], row["bbox_w_px"], row["bbox_h_px"]
    return bool(bx <= b or by <= b or bx + bw >= w - b or by + bh >= h - b)


def _skeleton_length(
    comp: np.ndarray, skel: np.ndarray, sy: np.ndarray, sx: np.ndarray, pts: np.ndarray
) -> tuple[float, np.ndarray]:
    """Length (m) of the lifted skeleton ``skel`` of ``comp`` along its chained edges
    (Kulpa weights), and the length-weighted sum of the edge midpoints (m^2, local frame)."""
    lut = np.full(comp.size, -1, np.int64)
    lut[sy * comp.shape[1] + sx] = np.arange(len(sy))
    straight, diagonal = chain_edges(skel)
    length, mid_sum = 0.0, np.zeros(3)
    for pairs, weight in ((straight, KULPA_STRAIGHT), (diagonal, KULPA_DIAGONAL)):
        if len(pairs):
            e = lut[pairs]
            a, b = pts[e[:, 0]], pts[e[:, 1]]
            seg = weight * np.linalg.norm(a - b, axis=1)
            ok = np.isfinite(seg)
            length += float(seg[ok].sum())
            mid_sum += (0.5 * (a[ok] + b[ok]) * seg[ok, None]).sum(axis=0)
    return length, mid_sum


def _crack_widths(
    comp: np.ndarray,
    sy: np.ndarray,
    sx: np.ndarray,
    uv: np.ndarray,
    x0: int,
    y0: int,
    across_scale: Callable[[np.ndarray, np.ndarray], np.ndarray],
    gsd_m: float,
    config: MappingConfig,
    gray: np.ndarray | None,
) -> tuple[float, float, float]:
    """Maximum and mean width (mm) of a crack at its skeleton pixels ``(sy, sx)`` of
    ``comp``, and what a pixel spans across it on the surface (mm, median along it).

    Widths in pixels come from the mask's distance transform, or from the darkening
    across the crack in ``gray`` when given; ``across_scale`` turns them into metres.
    """
    width_gsd_mm = math.nan
    padded = cv2.copyMakeBorder(comp.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    w_px = np.maximum(2.0 * dist[sy, sx] - 1.0, 1.0)
    n_img = _across_directions(comp, sy, sx)
    half_px = max(2, round(0.5 * config.width_window_mm / max(1000.0 * gsd_m, 1e-6)))
    if gray is not None:
        pad = int(np.ceil(w_px.max() / 2.0)) + 8
        gy0, gx0 = max(y0 - pad, 0), max(x0 - pad, 0)
        crop = gray[gy0 : y0 + comp.shape[0] + pad, gx0 : x0 + comp.shape[1] + pad]
        w_px, _ = photometric_widths(
            linear_gray(crop),
            (sy + y0 - gy0, sx + x0 - gx0),
            n_img,
            2.0 * dist[sy, sx],
            dark_ratio=config.dark_ratio,
            margin_px=config.photometric_margin_px,
            smooth_px=0,
        )
    scale = across_scale(uv, n_img)
    widths_mm = 1000.0 * w_px * scale
    finite_scale = scale[np.isfinite(scale)]
    if len(finite_scale):
        width_gsd_mm = 1000.0 * float(np.median(finite_scale))
    ok = np.isfinite(widths_mm)
    if ok.any():
        along = median_along(widths_mm[ok], (sy[ok], sx[ok]), half_px)
        max_w = float(np.nanquantile(along, config.max_width_quantile))
        mean_w = float(widths_mm[ok].mean())
    else:
        max_w = mean_w = math.nan
    return max_w, mean_w, width_gsd_mm


def _measure_crack(
    comp: np.ndarray,
    x0: int,
    y0: int,
    lift: Lifter,
    across_scale: Callable[[np.ndarray, np.ndarray], np.ndarray],
    gsd_m: float,
    config: MappingConfig,
    gray: np.ndarray | None,
) -> _Shape:
    """A crack: its lifted skeleton, length along it and widths across it."""
    skel = prune_corners(skeletonize(comp))
    if not skel.any():
        skel = comp.astype(bool)
    sy, sx = np.nonzero(skel)
    uv = np.stack([sx + x0 + 0.5, sy + y0 + 0.5], axis=1)
    pts, _ = lift(uv)
    length, mid_sum = _skeleton_length(comp, skel, sy, sx, pts)
    length = max(length, gsd_m)
    max_w, mean_w, width_gsd_mm = _crack_widths(
        comp, sy, sx, uv, x0, y0, across_scale, gsd_m, config, gray
    )
    samples = pts[np.isfinite(pts).all(axis=1)]
    outline = samples  # a merged crack gets its ordered centre line in merge
    # Along the crack on the surface, not per pixel (an oblique view crowds the far end).
    centroid = mid_sum / length if length > 0 else np.nanmean(pts, axis=0)
    return _Shape(length, max_w, mean_w, samples, outline, centroid, width_gsd_mm)


def _measure_area(
    row: dict[str, Any], uv_all: np.ndarray, c_xyz: np.ndarray, lift: Lifter, gsd_m: float
) -> _Shape:
    """An area defect: lifted footprint samples and contour, length along its main axis."""
    pts, _ = lift(uv_all[:: max(1, len(uv_all) // MAX_SAMPLES)])
    samples = pts[np.isfinite(pts).all(axis=1)]
    contour = np.array([list(p) for p in row["contour_xy_px"]], float).reshape(-1, 2) + 0.5
    outline, _ = lift(contour)
    outline = outline[np.isfinite(outline).all(axis=1)]
    centroid = c_xyz[0]
    if len(samples) >= 2:
        c = samples - samples.mean(axis=0)
        axis = np.linalg.svd(c, full_matrices=False)[2][0]
        t = (outline - centroid) @ axis if len(outline) else c @ axis
        length = float(t.max() - t.min())
    else:
        length = gsd_m
    return _Shape(length, math.nan, math.nan, samples, outline, centroid)


def _measure(
    view: CameraView,
    row: dict[str, Any],
    comp: np.ndarray,
    x0: int,
    y0: int,
    lift: Lifter,
    across_scale: Callable[[np.ndarray, np.ndarray], np.ndarray],
    element: tuple[int, float],
    normal_local: np.ndarray,
    plane_rms_m: float,
    config: MappingConfig,
    gray: np.ndarray | None = None,
) -> Observation | None:
    """The :class:`Observation` of defect ``row`` (``comp`` at ``(x0, y0)`` in the photo)
    on the surface that ``lift`` maps pixels onto; None where it cannot be placed."""
    ys, xs = np.nonzero(comp)
    if len(xs) == 0:
        return None
    uv_all = np.stack([xs + x0 + 0.5, ys + y0 + 0.5], axis=1)
    centroid_uv = uv_all.mean(axis=0, keepdims=True)
    c_xyz, c_depth = lift(centroid_uv)
    if not np.isfinite(c_xyz).all():
        return None
    gsd_m = float(c_depth[0]) / view.focal_px
    # Area on the surface: the footprint of one pixel there, times the pixel count.
    area = _pixel_area_m2(lift, centroid_uv, c_xyz, gsd_m) * len(xs)
    truncated = _truncated(view, row, config.border_px)
    kind = row["type"]
    if kind == "crack":
        shape = _measure_crack(comp, x0, y0, lift, across_scale, gsd_m, config, gray)
    else:
        shape = _measure_area(row, uv_all, c_xyz, lift, gsd_m)
    return Observation(
        image=view.name,
        defect_id=int(row["defect_id"]),
        type=kind,
        score=float(row["score"]),
        element_index=element[0],
        element_share=element[1],
        centroid=np.asarray(shape.centroid, float),
        normal=normal_local,
        samples=shape.samples,
        outline=shape.outline,
        length_m=shape.length_m,
        max_width_mm=shape.max_width_mm,
        mean_width_mm=shape.mean_width_mm,
        area_m2=area,
        gsd_mm=1000.0 * gsd_m,
        truncated=truncated,
        plane_rms_mm=1000.0 * plane_rms_m,
        width_gsd_mm=shape.width_gsd_mm,
    )


def _element_vote(labels: np.ndarray, weights: np.ndarray) -> tuple[int, float]:
    ok = labels >= 0
    if not ok.any():
        return -1, 0.0
    votes = np.bincount(labels[ok], weights=weights[ok])
    best = int(np.argmax(votes))
    return best, float(votes[best] / max(weights.sum(), 1e-12))


@dataclasses.dataclass(frozen=True, eq=False)
class _Visible:
    """The cloud as one photo sees it: ``idx`` of the projected points, their ``uv``
    (pixels) and ``depth`` (metres, camera z); the front buffer (``zbuffer`` method) or a
    k-d tree of ``uv`` (``nearest`` method, None without points)."""

    idx: np.ndarray
    uv: np.ndarray
    depth: np.ndarray
    fb: FrontBuffer | None
    tree: cKDTree | None


def _visible_points(
    view: CameraView,
    cloud: Cloud,
    cfg: MappingConfig,
    projected: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> _Visible:
    """Project the cloud into the photo and index what it sees, per ``cfg.method``."""
    idx, uv, depth = (
        projected if projected is not None else project_cloud(view, cloud.xyz, chunks=cloud.chunks)
    )
    fb: FrontBuffer | None = None
    tree = None
    if cfg.method == "zbuffer":
        fb = front_buffer(
            view,
            idx,
            uv,
            depth,
            cell_px=cfg.cell_px,
            occlusion_cells=cfg.occlusion_cells,
            depth_tolerance_rel=cfg.depth_tolerance_rel,
            depth_tolerance_m=cfg.depth_tolerance_m,
            point_spacing_m=(
                cloud.spacing_m if cloud.spacing_m is not None else point_spacing(cloud.xyz)
            ),
            max_incidence_deg=cfg.max_incidence_deg,
            reach_past_silhouettes=cfg.reach_past_silhouettes,
        )
    elif len(idx):
        tree = cKDTree(uv)
    return _Visible(idx, uv, depth, fb, tree)


@dataclasses.dataclass(frozen=True, eq=False)
class _Surface:
    """The surface under a defect, as :func:`_measure` takes it: ``lift`` pixels to
    local-frame points (m) and depths (m), ``across`` the metres a pixel spans across a
    crack, the ``element`` vote, the surface normal (local frame) and the plane's RMS (m,
    NaN without a plane)."""

    lift: Lifter
    across: Callable[[np.ndarray, np.ndarray], np.ndarray]
    element: tuple[int, float]
    normal_local: np.ndarray
    rms: float


def _front_cells_near(fb: FrontBuffer, box: tuple, cfg: MappingConfig) -> np.ndarray:
    """Front points around the defect's box (pixels), the margin grown until there are
    ``min_plane_points`` of them (or it is 4 margins wide)."""
    x, y, w, h = box
    m = cfg.plane_margin_px
    near = np.empty(0, np.int64)
    for grow in (1, 2, 4):
        near = fb.cells(x - m * grow, y - m * grow, x + w + m * grow, y + h + m * grow)
        if len(near) >= cfg.min_plane_points:
            break
    return near


def _off_plane_m(
    view: CameraView,
    comp: np.ndarray,
    x: int,
    y: int,
    puv: np.ndarray,
    xc: np.ndarray,
    plane: Plane,
) -> float:
    """Median depth difference (m) between the plane and the nearest front points under
    the defect's pixels (``inf`` where the plane is not met)."""
    ys_, xs_ = np.nonzero(comp)
    step = max(1, len(xs_) // 200)
    probe = np.stack([xs_[::step] + x + 0.5, ys_[::step] + y + 0.5], axis=1)
    tree_f = cKDTree(puv)
    kk = min(6, len(puv))
    _, nn = tree_f.query(probe, k=kk)
    nn = np.asarray(nn).reshape(len(probe), kk)
    z_knn = np.median(xc[nn, 2], axis=1)
    _, z_plane = lift_pixels(view, probe, plane)
    return float(np.nanmedian(np.abs(z_plane - z_knn))) if np.isfinite(z_plane).any() else np.inf


def _plane_surface(
    view: CameraView,
    comp: np.ndarray,
    box: tuple,
    fb: FrontBuffer,
    cloud: Cloud,
    cfg: MappingConfig,
    rng: np.random.Generator,
) -> _Surface | str:
    """The plane of the front points around the defect (camera frame, RANSAC), or the
    ``counts`` key of why there is none (``no_surface``, ``grazing``, ``off_plane``)."""
    x, y, w, h = box
    cx, cy = x + 0.5 * w, y + 0.5 * h
    near = _front_cells_near(fb, box, cfg)
    if len(near) < cfg.min_plane_points:
        return "no_surface"
    xc = view.to_camera(cloud.xyz[near])
    puv = np.asarray(view.camera.img_from_cam(xc), float).reshape(-1, 2)
    dpx = np.hypot(puv[:, 0] - cx, puv[:, 1] - cy) / max(w, h, 8)
    weights = 1.0 / (1.0 + dpx**2)
    depth0 = float(np.median(xc[:, 2]))
    tol = max(cfg.plane_inlier_m, 3.0 * depth0 / view.focal_px)
    plane = fit_plane(xc, inlier_m=tol, iterations=cfg.ransac_iterations, rng=rng, weights=weights)
    if plane is None or len(plane.inliers) < cfg.min_plane_points:
        return "no_surface"
    ray = view.rays(np.array([[cx, cy]]))[0]
    cos_inc = abs(float(ray @ plane.normal)) / float(np.linalg.norm(ray))
    if cos_inc < math.cos(math.radians(cfg.max_incidence_deg)):
        # A surface seen edge-on: a pixel spans centimetres to metres along it, so
        # the photo cannot place or measure the defect. Other photos will.
        return "grazing"
    inl = near[plane.inliers]
    element = _element_vote(cloud.element_index[inl], weights[plane.inliers])
    normal_local = plane.normal @ view.rotation  # camera -> local
    # Does the plane hold under the defect itself (not a column, a corner, a small
    # part in front of a bigger one)? Compare it with the front points' depths there.
    off = _off_plane_m(view, comp, x, y, puv, xc, plane)
    if not off <= max(2.0 * tol, 0.02):
        # The plane does not hold under the defect (a corner, a column, a small part
        # in front of a larger one): this photo does not place it; others may.
        return "off_plane"

    def lift(uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return lift_pixels(view, uv_px, plane)

    def across(uv_px: np.ndarray, n_img: np.ndarray) -> np.ndarray:
        a, _ = lift(uv_px + 0.5 * n_img)
        b, _ = lift(uv_px - 0.5 * n_img)
        return np.linalg.norm(a - b, axis=1)

    return _Surface(lift, across, element, normal_local, plane.rms_m)


def _nearest_surface(
    view: CameraView, comp: np.ndarray, x: int, y: int, vis: _Visible, cloud: Cloud
) -> _Surface | str:
    """The report's method: each pixel takes the nearest projected point (visible or
    not); ``"no_surface"`` where none projects."""
    tree, idx, depth = vis.tree, vis.idx, vis.depth
    if tree is None:
        return "no_surface"

    def lift(uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, j = tree.query(np.asarray(uv_px, float).reshape(-1, 2))
        return cloud.xyz[idx[j]], depth[j]

    def across(uv_px: np.ndarray, n_img: np.ndarray) -> np.ndarray:
        _, d = lift(uv_px)
        return d / view.focal_px

    ys, xs = np.nonzero(comp)
    _, j = tree.query(np.stack([xs + x + 0.5, ys + y + 0.5], axis=1))
    element = _element_vote(cloud.element_index[idx[j]], np.ones(len(j)))
    nrm = -(view.rotation.T @ np.array([0.0, 0.0, 1.0]))
    return _Surface(lift, across, element, nrm, math.nan)


def observe_image(
    view: CameraView,
    mask: np.ndarray,
    rows: Sequence[dict[str, Any]],
    cloud: Cloud,
    config: MappingConfig | None = None,
    *,
    projected: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    gray: np.ndarray | None = None,
) -> tuple[list[Observation], dict[str, int]]:
    """Lift the defects of one photo to 3-D.

    Parameters
    ----------
    view : CameraView
    mask : ndarray (H, W)
        The photo's defect mask (nonzero = defect), as written by ``defect_masks``.
    rows : sequence of dict
        The photo's rows of ``defects.parquet`` (bbox, type, contour, score, defect_id).
    cloud : Cloud
    config : MappingConfig, optional
    projected : tuple, optional
        ``project_cloud(view, cloud.xyz)`` when the caller has it already.
    gray : ndarray (H, W) uint8, optional
        The photo in grey; crack widths are then measured from the darkening across the
        crack (:mod:`bridge_pipeline.defects.widths`, below a pixel) instead of the mask.

    Returns
    -------
    observations : list of Observation
    counts : dict
        ``mapped``, ``no_surface`` (too few visible points or no plane), ``grazing`` (the
        surface is seen more obliquely than ``max_incidence_deg``), ``off_plane`` (the
        front points under the defect do not lie on the fitted plane), ``no_component``.
    """
    cfg = config or MappingConfig()
    counts = {"mapped": 0, "no_surface": 0, "no_component": 0, "grazing": 0, "off_plane": 0}
    if mask.shape != (view.height, view.width):
        raise ValueError(
            f"mask of {view.name} is {mask.shape[1]}x{mask.shape[0]} px but its camera is "
            f"{view.width}x{view.height}: the masks do not belong to this model"
        )
    if not rows:
        return [], counts
    vis = _visible_points(view, cloud, cfg, projected)
    rng = np.random.default_rng(0)
    out: list[Observation] = []
    for row in rows:
        box = (row["bbox_x_px"], row["bbox_y_px"], row["bbox_w_px"], row["bbox_h_px"])
        comp = _component(mask, tuple(int(v) for v in box), int(row["area_px"]))
        if comp is None:
            counts["no_component"] += 1
            continue
        x, y = box[0], box[1]
        if vis.fb is not None:
            surface = _plane_surface(view, comp, box, vis.fb, cloud, cfg, rng)
        else:
            surface = _nearest_surface(view, comp, x, y, vis, cloud)
        if isinstance(surface, str):
            counts[surface] += 1
            continue
        obs = _measure(
            view,
            row,
            comp,
            x,
            y,
            surface.lift,
            surface.across,
            surface.element,
            surface.normal_local,
            surface.rms,
            cfg,
            gray,
        )
        if obs is None:
            counts["no_surface"] += 1
            continue
        counts["mapped"] += 1
        out.append(obs)
    return out, counts
