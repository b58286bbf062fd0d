"""Project a cloud into a photo, keep what the camera sees, lift pixels back to 3-D.

Frames: ``xyz_local`` is the inspection's local CRS frame (metres); a view's
``cam_from_world`` (R, t) maps it to the camera frame (x right, y down, z forward);
``uv_px`` are pixel coordinates of the original (distorted) photo, pixel centres at
integer + 0.5 as in COLMAP.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pycolmap
from scipy.spatial import cKDTree

from bridge_pipeline.core.layout import PhotoId

__all__ = [
    "CameraView",
    "Chunks",
    "FrontBuffer",
    "Plane",
    "chunk_order",
    "fit_plane",
    "front_buffer",
    "hidden_cells",
    "lift_pixels",
    "point_spacing",
    "project_cloud",
    "views_from_reconstruction",
]


# How far a point's surface reaches around it in a photo, in point spacings: in points
# scattered at random, a disc of 1.5 spacings' radius is empty with probability 0.1 %.
REACH_SPACINGS = 1.5


@dataclasses.dataclass(frozen=True)
class CameraView:
    """One registered photo: its camera (intrinsics with distortion) and pose.

    ``name`` is the photo's file-safe name (:attr:`PhotoId.name
    <bridge_pipeline.core.layout.PhotoId.name>`: its mask's name, and the defect table's
    ``image``); ``path`` its path in the upload (the COLMAP image name), when known.
    """

    name: str
    camera: pycolmap.Camera
    rotation: np.ndarray  # (3, 3) cam_from_world
    translation: np.ndarray  # (3,)
    path: str | None = None

    @property
    def photo(self) -> PhotoId | None:
        return None if self.path is None else PhotoId(self.path)

    @property
    def width(self) -> int:
        return int(self.camera.width)

    @property
    def height(self) -> int:
        return int(self.camera.height)

    @property
    def focal_px(self) -> float:
        return 0.5 * float(self.camera.focal_length_x + self.camera.focal_length_y)

    @property
    def centre_local(self) -> np.ndarray:
        return -self.rotation.T @ self.translation

    def to_camera(self, xyz_local: np.ndarray) -> np.ndarray:
        return np.asarray(xyz_local, float) @ self.rotation.T + self.translation

    def to_local(self, xyz_cam: np.ndarray) -> np.ndarray:
        return (np.asarray(xyz_cam, float) - self.translation) @ self.rotation

    def rays(self, uv_px: np.ndarray) -> np.ndarray:
        """Camera-frame ray directions (n, 3) with z = 1 through pixels (distortion undone)."""
        uv = np.asarray(uv_px, float).reshape(-1, 2)
        if len(uv) == 0:
            return np.zeros((0, 3))
        xy = np.asarray(self.camera.cam_from_img(uv), float).reshape(-1, 2)
        return np.concatenate([xy, np.ones((len(xy), 1))], axis=1)


def views_from_reconstruction(rec: pycolmap.Reconstruction) -> dict[str, CameraView]:
    """Every registered image of a pycolmap model, keyed by its photo's file-safe name
    (``PhotoId(image name).name``: ``a/DJI_0001.JPG`` -> ``a__DJI_0001``, so photos of one
    name in two folders stay apart and match their masks)."""
    views = {}
    for iid in rec.reg_image_ids():
        im = rec.image(iid)
        pose = im.cam_from_world()
        photo = PhotoId(im.name)
        views[photo.name] = CameraView(
            name=photo.name,
            camera=rec.cameras[im.camera_id],
            rotation=np.asarray(pose.rotation.matrix(), float),
            translation=np.asarray(pose.translation, float),
            path=photo.path,
        )
    return views


@dataclasses.dataclass(frozen=True)
class Chunks:
    """Points grouped in cubes of ``size_m`` (the cloud sorted by cube): a photo projects
    only the cubes whose bounding sphere meets its view frustum."""

    size_m: float
    counts: np.ndarray  # (k,) points per cube, in the cloud's order
    centres: np.ndarray  # (k, 3)
    radii: np.ndarray  # (k,)


def chunk_order(xyz_local: np.ndarray, size_m: float = 2.0) -> tuple[np.ndarray, Chunks]:
    """The order that sorts a cloud by cube of ``size_m``, and the cubes."""
    xyz = np.asarray(xyz_local, float)
    if len(xyz) == 0:
        return np.zeros(0, np.int64), Chunks(
            size_m, np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
        )
    ijk = np.floor((xyz - xyz.min(axis=0)) / size_m).astype(np.int64)
    key = (ijk[:, 0] * 1_000_003 + ijk[:, 1]) * 1_000_003 + ijk[:, 2]
    order = np.argsort(key, kind="stable")
    _, first, counts = np.unique(key[order], return_index=True, return_counts=True)
    sums = np.add.reduceat(xyz[order], first, axis=0)
    centres = sums / counts[:, None]
    d = np.linalg.norm(xyz[order] - np.repeat(centres, counts, axis=0), axis=1)
    radii = np.maximum.reduceat(d, first)
    return order, Chunks(size_m, counts, centres, radii)


def _visible_chunks(view: CameraView, chunks: Chunks, near_m: float) -> np.ndarray:
    c = view.to_camera(chunks.centres)
    r = chunks.radii + 1e-3
    # Half-angle tangents of the photo, 10 % wider (the distortion moves points a little).
    tx = 0.55 * view.width / max(view.focal_px, 1.0)
    ty = 0.55 * view.height / max(view.focal_px, 1.0)
    ok = c[:, 2] + r > near_m
    for t, axis in ((tx, 0), (ty, 1)):
        k = 1.0 / np.sqrt(1.0 + t * t)
        ok &= (c[:, axis] - t * c[:, 2]) * k <= r
        ok &= (-c[:, axis] - t * c[:, 2]) * k <= r
    return ok


def project_cloud(
    view: CameraView,
    xyz_local: np.ndarray,
    *,
    near_m: float = 0.05,
    chunks: Chunks | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project a cloud into a photo (distortion applied).

    With ``chunks`` (the cloud sorted by :func:`chunk_order`), only the cubes that meet
    the photo's frustum are transformed: a close photo sees a small part of a bridge.

    Returns
    -------
    index : ndarray (m,) int64
        Indices into ``xyz_local`` of the points in front of the camera and inside the photo.
    uv_px : ndarray (m, 2) float64
    depth_m : ndarray (m,) float64
        Camera-frame z.
    """
    if chunks is not None and len(chunks.counts):
        # The cloud is sorted by cube: the visible cubes are runs of rows, copied as slices.
        vis = _visible_chunks(view, chunks, near_m)
        ends = np.cumsum(chunks.counts)
        edges = np.flatnonzero(np.diff(np.concatenate([[False], vis, [False]]).astype(np.int8)))
        runs = [
            (int(ends[a] - chunks.counts[a]), int(ends[b - 1])) for a, b in edges.reshape(-1, 2)
        ]
        if not runs:
            return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0)
        starts = np.array([a for a, _ in runs], np.int64)
        offsets = np.cumsum([0] + [b - a for a, b in runs])
        pts = np.concatenate([xyz_local[a:b] for a, b in runs])
    else:
        starts = offsets = None
        pts = np.asarray(xyz_local, float)
    xc = pts @ view.rotation.T + view.translation
    # In front, and inside a cone 20 % wider than the photo: a radial distortion polynomial
    # folds points far outside the field of view back into the frame.
    z = xc[:, 2]
    tx = 0.6 * view.width / max(view.focal_px, 1.0)
    ty = 0.6 * view.height / max(view.focal_px, 1.0)
    idx = np.flatnonzero((z > near_m) & (np.abs(xc[:, 0]) < tx * z) & (np.abs(xc[:, 1]) < ty * z))
    if len(idx) == 0:
        return idx, np.zeros((0, 2)), np.zeros(0)
    uv = np.asarray(view.camera.img_from_cam(xc[idx]), float).reshape(-1, 2)
    u, v = uv[:, 0], uv[:, 1]
    # NaN compares False, so non-finite projections drop out here too.
    inside = (u >= 0) & (v >= 0) & (u < view.width) & (v < view.height)
    sel = idx[inside]
    depth = xc[sel, 2]
    if starts is None:
        return sel, uv[inside], depth
    run = np.searchsorted(offsets, sel, side="right") - 1
    return starts[run] + (sel - offsets[run]), uv[inside], depth


@dataclasses.dataclass(frozen=True)
class FrontBuffer:
    """What a photo sees of the cloud, on a grid of ``cell_px`` cells.

    ``index[r, c]`` is the cloud index of the nearest point in the cell (-1: none, or the
    nearest point lies behind a surface closer to the camera, i.e. seen through a hole);
    ``depth[r, c]`` its depth (m, inf where none).
    """

    cell_px: int
    index: np.ndarray
    depth: np.ndarray
    n_projected: int

    def cells(self, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
        """Cloud indices of the front points in a pixel box (clipped to the photo)."""
        c = self.cell_px
        h, w = self.index.shape
        c0, r0 = max(int(x0 // c), 0), max(int(y0 // c), 0)
        c1, r1 = min(int(x1 // c) + 1, w), min(int(y1 // c) + 1, h)
        block = self.index[r0:r1, c0:c1]
        return block[block >= 0]


def auto_cell_px(n_points: int, width: int, height: int, points_per_cell: float = 2.0) -> int:
    """Cell size so that the projected points give about ``points_per_cell`` per cell."""
    if n_points <= 0:
        return 8
    return int(np.clip(np.ceil(np.sqrt(points_per_cell * width * height / n_points)), 1, 64))


def point_spacing(xyz: np.ndarray, *, sample: int = 20_000, seed: int = 0) -> float:
    """Typical distance between neighbouring points of a cloud (m), ``1 / sqrt(density)``.

    The density comes from the median nearest-neighbour distance ``d`` of a sample of the
    points, as for points scattered at random on a surface (``d = sqrt(ln 2 / (pi *
    density))``). 0 for fewer than two points.
    """
    p = np.asarray(xyz, float)
    if len(p) < 2:
        return 0.0
    pick = np.random.default_rng(seed).choice(len(p), min(len(p), sample), replace=False)
    d, _ = cKDTree(p).query(p[pick], k=2)
    return float(np.median(d[:, 1]) * math.sqrt(math.pi / math.log(2.0)))


def _shifted(padded: np.ndarray, pad: int, dy: int, dx: int, shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    return padded[pad + dy : pad + dy + h, pad + dx : pad + dx + w]


_FAR = np.float32(3.0e38)  # "no point" for cv2 (inf does not survive its filters everywhere)


def hidden_cells(
    depth: np.ndarray,
    reach_cells: np.ndarray | int,
    *,
    occlusion_cells: int = 5,
    depth_tolerance_rel: float = 0.02,
    depth_tolerance_m: float = 0.03,
    slope_per_cell: np.ndarray | float = 0.0,
    reach_past_silhouettes: bool = False,
) -> np.ndarray:
    """Cells of a z-buffer whose nearest point lies behind a nearer surface (bool, same
    shape as ``depth``; ``inf`` = empty cell).

    A cell is behind a nearer point when it is deeper by more than ``rel * depth + m``.
    Two tests, each out to ``occlusion_cells // 2`` cells:

    1. Each point stands for the surface around it, out to ``reach_cells`` (its own, per
       cell: about one and a half point spacings at its depth, so near points reach far
       and far points little); a cell within the reach of a nearer point is hidden. This
       fills the gaps between the points of a near surface, which at a close view are
       several cells apart, and it keeps a far surface visible up to a cell or two from
       a near one's silhouette, and a far surface seen obliquely from hiding itself
       (over a cell or two its depth changes less than the tolerance).
       With ``reach_past_silhouettes=False`` (the stage's default) the reach fills only
       the gaps *between* a near surface's points: the z-buffer's depth is opened (the
       erosion followed by a dilation of the same size), so a far surface stays visible
       right up to the outermost near points. Scored against ray-cast truth on 24 photos
       of the mapping bench, this drops 0.5 % of the visible cells instead of 11.5 %
       (2.2 % instead of 44 % within 3 cells of a silhouette) and keeps 0.36 % of the
       hidden ones instead of 0.003 % (``bench/bench_mapping.py --visibility 4``).
    2. A hole in the near surface's cloud (plain concrete often has none) wider than its
       points reach: the surface of test 1 lies on *both* sides of the cell along one of
       four lines (across, down, the two diagonals). A far surface beside a near one's
       silhouette has it on one side only, and so has a plane seen obliquely (``1 /
       depth`` is linear along a line across a plane). Here ``k`` cells along the line,
       the tolerance grows by ``k * slope_per_cell``: how much deeper a surface inclined
       to the rays as steeply as the mapping accepts gets over ``k`` cells, so that the
       two sides of a concave corner between two such surfaces do not hide it.
    """
    z = np.asarray(depth, np.float32)
    shape = z.shape
    reach_max = occlusion_cells // 2
    if reach_max < 1:
        return np.zeros(shape, bool)
    finite = np.isfinite(z)
    zf = np.where(finite, z, _FAR)
    slope = np.broadcast_to(np.asarray(slope_per_cell, np.float32), shape)
    reach = np.clip(np.broadcast_to(np.asarray(reach_cells), shape), 1, reach_max)

    def behind(z_other: np.ndarray, slope_cells: int = 0) -> np.ndarray:
        tol = depth_tolerance_m + slope_cells * slope
        return finite & (z > z_other * (1.0 + depth_tolerance_rel) + tol)

    front = zf.copy()
    for r in range(1, reach_max + 1):
        zr = np.where(reach >= r, zf, _FAR)
        kernel = np.ones((2 * r + 1, 2 * r + 1), np.uint8)
        filled = cv2.erode(zr, kernel, borderType=cv2.BORDER_REPLICATE)
        if not reach_past_silhouettes:
            # grey opening: the near surface fills the gaps between its points but stops
            # at its outermost points (a cell beyond them has an r-square of cells the
            # near points do not reach within r of it)
            filled = cv2.dilate(filled, kernel, borderType=cv2.BORDER_REPLICATE)
        np.minimum(front, filled, out=front)
    hidden = behind(front)
    padded = np.pad(front, reach_max, constant_values=_FAR)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ahead = np.zeros(shape, bool)
        back = np.zeros(shape, bool)
        for k in range(1, reach_max + 1):
            ahead |= behind(_shifted(padded, reach_max, k * dy, k * dx, shape), k)
            back |= behind(_shifted(padded, reach_max, -k * dy, -k * dx, shape), k)
        hidden |= ahead & back
    return hidden


def front_buffer(
    view: CameraView,
    index: np.ndarray,
    uv_px: np.ndarray,
    depth_m: np.ndarray,
    *,
    cell_px: int = 0,
    occlusion_cells: int = 5,
    depth_tolerance_rel: float = 0.02,
    depth_tolerance_m: float = 0.03,
    point_spacing_m: float | None = None,
    max_incidence_deg: float | None = None,
    reach_past_silhouettes: bool = False,
) -> FrontBuffer:
    """Z-buffer the projected points; drop cells whose nearest point lies behind a nearer
    surface (:func:`hidden_cells`).

    ``point_spacing_m`` (:func:`point_spacing` of the cloud) sets how far each point's
    surface reaches in the photo: 1.5 spacings at its depth. Without it every point
    reaches ``occlusion_cells // 2`` cells. ``max_incidence_deg`` (the steepest incidence
    mapped) sets the slope allowance of the hole test (``slope_per_cell``).
    """
    cell = cell_px or auto_cell_px(len(index), view.width, view.height)
    gw, gh = -(-view.width // cell), -(-view.height // cell)
    zbuf = np.full(gw * gh, np.inf)
    flat = (uv_px[:, 1] // cell).astype(np.int64) * gw + (uv_px[:, 0] // cell).astype(np.int64)
    np.minimum.at(zbuf, flat, depth_m)
    winner = np.full(gw * gh, -1, np.int64)
    is_min = depth_m <= zbuf[flat]
    winner[flat[is_min]] = index[is_min]
    zimg = zbuf.reshape(gh, gw)
    if point_spacing_m is None:
        reach: np.ndarray | int = occlusion_cells // 2
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            r = REACH_SPACINGS * point_spacing_m * view.focal_px / (zimg * cell)
        reach = np.ceil(np.nan_to_num(r, nan=1.0, posinf=1.0)).astype(np.int64)
    slope: np.ndarray | float = 0.0
    if max_incidence_deg is not None:
        tan = math.tan(math.radians(min(max_incidence_deg, 89.0)))
        slope = np.where(np.isfinite(zimg), zimg * tan * cell / view.focal_px, 0.0)
    hidden = hidden_cells(
        zimg,
        reach,
        occlusion_cells=occlusion_cells,
        depth_tolerance_rel=depth_tolerance_rel,
        depth_tolerance_m=depth_tolerance_m,
        slope_per_cell=slope,
        reach_past_silhouettes=reach_past_silhouettes,
    )
    win = winner.reshape(gh, gw)
    win[hidden] = -1
    zimg = np.where(win >= 0, zimg, np.inf)
    return FrontBuffer(cell_px=cell, index=win, depth=zimg, n_projected=len(index))


@dataclasses.dataclass(frozen=True)
class Plane:
    """``normal . x = offset`` in the camera frame; ``normal`` points to the camera (z < 0)."""

    normal: np.ndarray
    offset: float
    inliers: np.ndarray  # indices into the points given to fit_plane
    rms_m: float


def fit_plane(
    xyz_cam: np.ndarray,
    *,
    inlier_m: float,
    iterations: int = 48,
    rng: np.random.Generator | None = None,
    weights: np.ndarray | None = None,
) -> Plane | None:
    """Robust plane through camera-frame points: RANSAC, then least squares on the inliers.

    ``weights`` (n,) favour samples near the defect (drawn with that probability, and
    scoring inliers by weight). Returns None for fewer than 3 points or a degenerate set.
    """
    p = np.asarray(xyz_cam, float)
    n = len(p)
    if n < 3:
        return None
    rng = rng or np.random.default_rng(0)
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    prob = w / w.sum() if w.sum() > 0 else None
    # All hypotheses at once: (iterations, 3) samples, their normals, every distance.
    s = rng.choice(n, size=(iterations, 3), p=prob)  # repeated picks give no normal: dropped
    nrm = np.cross(p[s[:, 1]] - p[s[:, 0]], p[s[:, 2]] - p[s[:, 0]])
    norm = np.linalg.norm(nrm, axis=1)
    good = norm > 1e-12
    if not good.any():
        return None
    nrm, s = nrm[good] / norm[good, None], s[good]
    d = np.abs(p @ nrm.T - np.einsum("ij,ij->i", p[s[:, 0]], nrm)[None, :])
    score = ((d < inlier_m) * w[:, None]).sum(axis=0)
    best = d[:, int(np.argmax(score))] < inlier_m
    if best.sum() < 3:
        return None
    q = p[best]
    centre = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - centre, full_matrices=False)
    normal = vt[2]
    if normal @ centre > 0:  # point the normal back to the camera (origin)
        normal = -normal
    dist = np.abs((p - centre) @ normal)
    inl = np.flatnonzero(dist < inlier_m)
    if len(inl) < 3:
        return None
    rms = float(np.sqrt(np.mean(dist[inl] ** 2)))
    return Plane(normal=normal, offset=float(normal @ centre), inliers=inl, rms_m=rms)


def lift_pixels(view: CameraView, uv_px: np.ndarray, plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """Intersect the rays through pixels with a camera-frame plane.

    Returns ``xyz_local`` (n, 3) and the depth (n,) of each intersection; rays nearly
    parallel to the plane (or meeting it behind the camera) give NaN.
    """
    rays = view.rays(uv_px)
    denom = rays @ plane.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = plane.offset / denom
    bad = ~np.isfinite(s) | (s <= 0) | (np.abs(denom) < 1e-3)
    s = np.where(bad, np.nan, s)
    xc = rays * s[:, None]
    return view.to_local(xc), s
