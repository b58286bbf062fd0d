"""Piecewise-planar depth: the bridge's planar faces found once, then swept in every view.

Concrete bridges are mostly planes (deck top and soffit, girder webs and flanges, pier
walls and caps, abutment stems and wing walls). Rectified semi-global matching (:mod:`.depth`)
matches a square window, which fails where two photos see a face from directions 30-40 deg
apart (the window is foreshortened differently in each). A plane hypothesis does not have
that problem: the homography a plane induces between two views maps a patch of the plane
in one photo exactly onto the same patch in the other, at any baseline (piecewise-planar
stereo, e.g. Sinha, Steedly and Szeliski, ICCV 2009; Gallup, Frahm and Pollefeys, CVPR
2010).

Two steps:

1. :func:`detect_planes`: sequential RANSAC (open3d ``segment_plane``) on the points of a
   first set of depth maps (the semi-global ones), and on the sparse model's points for
   faces those maps missed; each plane's inliers split into connected patches (DBSCAN),
   each patch refit by least squares and bounded by the rectangle of its points in the
   plane (plus a margin): a bounded plane per face.
2. :func:`plane_sweep_depth`: for a reference view, each bounded plane that it sees is
   tested at every pixel it covers: the neighbours are warped onto the reference by the
   plane's homography (``cv2.warpPerspective``), and the zero-mean normalised
   cross-correlation (NCC) over a small window scores the fit in each neighbour. A pixel's
   score for a plane is the mean of its best ``min_views`` neighbour NCCs (a neighbour that
   sees another surface there, an occluder, does not veto it); the best plane wins where
   its score passes ``min_ncc``.

The cost per reference is a warp and three box filters per plane and neighbour, restricted
to the plane's bounding box in the image: it does not grow with the disparity range (which
wide baselines make large for sweeps and semi-global matching alike).
"""

from __future__ import annotations

import dataclasses
import itertools

import cv2
import numpy as np

from bridge_pipeline.dense.depth import PinholeView, linear_in_pixels

__all__ = ["Plane", "PlaneSweepResult", "coplanar_groups", "detect_planes", "plane_sweep_depth"]


@dataclasses.dataclass(frozen=True)
class Plane:
    """A bounded plane ``normal . x + offset = 0`` (model frame, metres).

    Attributes
    ----------
    normal : ndarray, shape (3,)
        Unit normal.
    offset : float
    centre : ndarray, shape (3,)
        Centroid of the support points (on the plane).
    axes : ndarray, shape (2, 3)
        Orthonormal in-plane axes.
    extent : ndarray, shape (2, 2)
        ``[[u_min, u_max], [v_min, v_max]]`` along ``axes`` from ``centre``, margin included.
    support : int
        Points (after voxel thinning) the plane was fitted to.
    rms_m : float
        RMS distance of the support points to the fitted plane.
    """

    normal: np.ndarray
    offset: float
    centre: np.ndarray
    axes: np.ndarray
    extent: np.ndarray
    support: int
    rms_m: float

    def to_dict(self) -> dict:
        return {
            "normal": [float(v) for v in self.normal],
            "offset_m": float(self.offset),
            "centre_m": [float(v) for v in self.centre],
            "axes": [[float(v) for v in axis] for axis in self.axes],
            "extent_m": [[float(a), float(b)] for a, b in self.extent],
            "support": int(self.support),
            "rms_m": float(self.rms_m),
        }


def _fit(points: np.ndarray, margin_m: float) -> Plane:
    centre = points.mean(axis=0)
    _, s, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2] / np.linalg.norm(vt[2])
    axes = vt[:2]
    uv = (points - centre) @ axes.T
    extent = np.stack([uv.min(axis=0) - margin_m, uv.max(axis=0) + margin_m], axis=1)
    rms = float(s[2] / np.sqrt(max(len(points), 1)))
    return Plane(
        normal=normal,
        offset=float(-normal @ centre),
        centre=centre,
        axes=axes,
        extent=extent,
        support=len(points),
        rms_m=rms,
    )


def detect_planes(
    points: np.ndarray,
    *,
    voxel_m: float,
    distance_m: float,
    min_support: int = 200,
    max_planes: int = 60,
    margin_m: float = 0.1,
    iterations: int = 1000,
    sample: int = 20000,
    patch_radius_m: float | None = None,
    min_patch_support: int | None = None,
    seed: int = 0,
) -> list[Plane]:
    """Bounded planes in a point cloud, largest first.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Model-frame points (for example back-projected depth maps).
    voxel_m : float
        Points are thinned to one per voxel of this size first (even density, speed).
    distance_m : float
        RANSAC inlier distance.
    min_support : int
        A plane needs at least this many thinned points (all its patches together).
    max_planes : int
        At most this many patches are returned.
    margin_m : float
        The patch's rectangle is widened by this on every side.
    iterations, seed : int
        RANSAC iterations per plane; random seed.
    patch_radius_m : float or None
        A plane's inliers are split into patches of points closer than this (DBSCAN);
        ``None``: 3 voxels.
    min_patch_support : int or None
        A patch needs at least this many points; ``None``: ``min_support`` (every patch
        must hold a plane's worth). Smaller values keep the pieces of a plane that shows
        in several places, such as the bottoms of a row of girders.
    sample : int
        RANSAC runs on at most this many of the remaining points (inliers are then
        counted over all of them).
    """
    import open3d as o3d

    pts = np.asarray(points, float)
    if len(pts) < min_support:
        return []
    patch_min = min_support if min_patch_support is None else int(min_patch_support)
    o3d.utility.random.seed(seed)
    rng = np.random.default_rng(seed)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(voxel_m)
    rest = np.asarray(pcd.points)
    planes: list[Plane] = []
    failures = 0
    while len(rest) >= min_support and len(planes) < max_planes and failures < 8:
        # RANSAC on a random subset (the plane with the most support there is, with
        # high probability, the one with the most support overall), inliers from all
        sub = rest if len(rest) <= sample else rest[rng.choice(len(rest), sample, replace=False)]
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sub))
        # probability 1: every iteration runs. Below 1, open3d stops its parallel RANSAC
        # early at a point that depends on thread timing, so a loaded machine found other
        # planes (depth maps differed run to run under load, never on an idle one)
        model, _ = cloud.segment_plane(
            distance_threshold=distance_m, ransac_n=3, num_iterations=iterations, probability=1.0
        )
        a, b, c, d = (float(v) for v in model)
        inliers = np.flatnonzero(np.abs(rest @ np.array([a, b, c]) + d) <= distance_m)
        if len(inliers) < min_support:
            break
        on = rest[inliers]
        labels = np.asarray(
            o3d.geometry.PointCloud(o3d.utility.Vector3dVector(on)).cluster_dbscan(
                eps=patch_radius_m or 3.0 * voxel_m, min_points=min(6, patch_min)
            )
        )
        found = 0
        for label in np.unique(labels[labels >= 0]):
            patch = on[labels == label]
            if len(patch) >= patch_min:
                planes.append(_fit(patch, margin_m))
                found += 1
        failures = failures + 1 if found == 0 else 0
        rest = np.delete(rest, inliers, axis=0)
    planes.sort(key=lambda p: -p.support)
    return planes[:max_planes]


def _corners(plane: Plane) -> np.ndarray:
    (u0, u1), (v0, v1) = plane.extent
    return np.array(
        [plane.centre + u * plane.axes[0] + v * plane.axes[1] for u in (u0, u1) for v in (v0, v1)]
    )


def coplanar_groups(planes: list[Plane], distance_m: float) -> np.ndarray:
    """One label per plane: planes that are the same surface share it.

    The same face is often found more than once (in the depth maps of each round and in
    the sparse points, or as two patches of one RANSAC plane). Plane ``a`` joins the
    group of a larger plane ``b`` when every corner of ``a``'s rectangle lies within
    ``distance_m`` of ``b``'s plane and the two rectangles overlap (transitively).

    Returns an int array of length ``len(planes)`` (the smallest index in each group).
    """
    n = len(planes)
    parent = np.arange(n)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return int(i)

    corners = [_corners(p) for p in planes]
    for i, j in itertools.combinations(range(n), 2):
        # the smaller plane joins the larger; of two the same size, the later one
        a, b = (i, j) if planes[i].support < planes[j].support else (j, i)
        pb = planes[b]
        if np.max(np.abs(corners[a] @ pb.normal + pb.offset)) > distance_m:
            continue
        # overlap of a's rectangle with b's, in b's in-plane coordinates
        uv = (corners[a] - pb.centre) @ pb.axes.T
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        if np.all(lo <= pb.extent[:, 1]) and np.all(hi >= pb.extent[:, 0]):
            ra, rb = root(a), root(b)
            parent[max(ra, rb)] = min(ra, rb)
    return np.array([root(i) for i in range(n)], dtype=np.int32)


@dataclasses.dataclass(frozen=True)
class PlaneSweepResult:
    """Per-pixel outcome of :func:`plane_sweep_depth` (all maps (h, w)).

    Attributes
    ----------
    depth : ndarray, float32
        Depth along the camera z axis (metres); 0 where no plane won.
    normals : ndarray, float32, shape (h, w, 3)
        The winning plane's unit normal in the camera frame, facing the camera; 0 elsewhere.
    score : ndarray, float32
        The winning plane's score (mean of the best ``min_views`` NCCs); -1 where none.
    plane : ndarray, int32
        Index of the winning plane; -1 where none.
    """

    depth: np.ndarray
    normals: np.ndarray
    score: np.ndarray
    plane: np.ndarray


def _in_camera(plane: Plane, view: PinholeView) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane in the camera frame: ``n_c . x + d_c = 0``, and its normal facing the
    camera (``n . x < 0`` on the plane)."""
    n_c = view.R @ plane.normal
    d_c = float(plane.offset - n_c @ view.t)
    return n_c, d_c, (-n_c if d_c < 0 else n_c)


def _plane_box(plane: Plane, view: PinholeView, *, pad: int) -> tuple[int, int, int, int] | None:
    """Pixel box ``(x0, y0, x1, y1)`` of the plane's rectangle in the view; None if off it."""
    cam = _corners(plane) @ view.R.T + view.t
    if np.all(cam[:, 2] <= 0):
        return None
    if np.any(cam[:, 2] <= 1e-3):  # the rectangle crosses the camera plane: no tight box
        x0, y0, x1, y1 = 0, 0, view.width, view.height
    else:
        px = cam @ view.K.T
        px = px[:, :2] / px[:, 2:3]
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - pad
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + pad + 1
    x0, y0 = max(int(x0), 0), max(int(y0), 0)
    x1, y1 = min(int(x1), view.width), min(int(y1), view.height)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    return x0, y0, x1, y1


def _box(img: np.ndarray, k: int) -> np.ndarray:
    return cv2.boxFilter(img, cv2.CV_32F, (k, k), borderType=cv2.BORDER_REFLECT)


def _along(kinv: np.ndarray, vec: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """float32 (y1 - y0, x1 - x0): camera-frame ``vec`` dotted with each pixel's ray
    ``K^-1 [x, y, 1]`` over ``box = (x0, y0, x1, y1)`` (linear in the pixel coordinates)."""
    x0, y0, x1, y1 = box
    row = kinv.T @ vec
    return linear_in_pixels(row, x1 - x0, y1 - y0, x0=x0, y0=y0, dtype=np.float32)


@dataclasses.dataclass(frozen=True, eq=False)
class _Reference:
    """The reference view and its window statistics (all (h, w)).

    ``ref_f`` grey levels, float32; ``mu_i``, ``var_i`` their windowed mean and variance;
    ``textured`` where the standard deviation exceeds ``min_texture``; ``kinv`` the
    inverse intrinsics; ``ray_norm`` the length of each pixel's ray ``K^-1 [x, y, 1]``.
    """

    view: PinholeView
    ref_f: np.ndarray
    mu_i: np.ndarray
    var_i: np.ndarray
    textured: np.ndarray
    kinv: np.ndarray
    ray_norm: np.ndarray


def _reference(ref_gray: np.ndarray, ref: PinholeView, k: int, min_texture: float) -> _Reference:
    """Window statistics of the reference image (window ``k`` px) and its pixel rays."""
    h, w = ref.height, ref.width
    ref_f = ref_gray.astype(np.float32)
    mu_i = _box(ref_f, k)
    var_i = _box(ref_f * ref_f, k) - mu_i * mu_i
    textured = var_i > min_texture**2
    # A camera-frame vector's dot product with each pixel's ray is linear in the pixel
    # coordinates: per plane, depth and in-plane coordinates are a few (h, w) operations.
    kinv = np.linalg.inv(ref.K)
    ray_norm = np.sqrt(sum(_along(kinv, e, (0, 0, w, h)) ** 2 for e in np.eye(3)))
    return _Reference(ref, ref_f, mu_i, var_i, textured, kinv, ray_norm)


@dataclasses.dataclass(frozen=True, eq=False)
class _PlaneInView:
    """A plane where the reference may see it.

    ``box`` ``(x0, y0, x1, y1)`` pixels; ``z`` float32 depth (metres, camera z) and
    ``mask`` the pixels to test, both over the box; ``n_c . x + d_c = 0`` the plane in
    the reference camera frame.
    """

    box: tuple[int, int, int, int]
    z: np.ndarray
    mask: np.ndarray
    n_c: np.ndarray
    d_c: float


def _plane_in_view(
    plane: Plane,
    r: _Reference,
    k: int,
    depth_range_m: tuple[float, float],
    cos_max: np.float32,
) -> _PlaneInView | None:
    """The reference pixels that may see ``plane``: within the depth range, not too
    oblique, textured, inside its bounds; None with fewer than 50 of them."""
    ref = r.view
    box = _plane_box(plane, ref, pad=k)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    roi = (slice(y0, y1), slice(x0, x1))
    z_near, z_far = depth_range_m
    n_c, d_c, _ = _in_camera(plane, ref)
    denom = _along(r.kinv, n_c, box)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(-d_c) / denom
    mask = (z > z_near) & (z < z_far) & (np.abs(denom) > cos_max * r.ray_norm[roi])
    mask &= r.textured[roi]
    if mask.sum() < 50:
        return None
    # in-plane coordinates, in the camera frame: (z ray - centre_cam) . axes_cam
    centre_c = ref.R @ plane.centre + ref.t
    for j in range(2):
        axis_c = ref.R @ plane.axes[j]
        coord = z * _along(r.kinv, axis_c, box)
        coord -= np.float32(centre_c @ axis_c)
        mask &= (coord >= plane.extent[j, 0]) & (coord <= plane.extent[j, 1])
    if mask.sum() < 50:
        return None
    return _PlaneInView(box, z, mask, n_c, d_c)


def _warped_ncc(
    src_f: np.ndarray,
    one: np.ndarray,
    hom: np.ndarray,
    size: tuple[int, int],
    ri: np.ndarray,
    mi: np.ndarray,
    vi: np.ndarray,
    k: int,
    kernel: np.ndarray,
    min_texture: float,
) -> np.ndarray | None:
    """float32 NCC (box shape) of the reference window with the neighbour warped by the
    plane's homography ``hom`` (box pixels -> neighbour pixels); -1 where the neighbour is
    textureless or off its frame. None where the neighbour does not see the box at all."""
    inside = cv2.warpPerspective(one, hom, size, flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
    if not cv2.countNonZero(inside):  # the neighbour does not see this box
        return None
    warped = cv2.warpPerspective(src_f, hom, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    mu_w = _box(warped, k)
    var_w = _box(warped * warped, k)
    var_w -= mu_w * mu_w
    cov = _box(ri * warped, k)
    cov -= mi * mu_w
    denom = vi * var_w
    np.maximum(denom, 1e-6, out=denom)
    np.sqrt(denom, out=denom)
    cov /= denom
    ok = (var_w > min_texture**2) & (cv2.erode(inside, kernel) > 0)
    return np.where(ok, cov, np.float32(-1.0))


def _top_nccs(
    r: _Reference,
    pv: _PlaneInView,
    srcs: list[tuple[np.ndarray, PinholeView]],
    ones: list[np.ndarray],
    need: int,
    k: int,
    kernel: np.ndarray,
    min_texture: float,
) -> np.ndarray:
    """float32 (need, box h, box w): each pixel's best ``need`` neighbour NCCs for the
    plane, descending; -1 where fewer neighbours see it."""
    ref, kinv = r.view, r.kinv
    n_c, d_c = pv.n_c, pv.d_c
    x0, y0, x1, y1 = pv.box
    roi = (slice(y0, y1), slice(x0, x1))
    size = (x1 - x0, y1 - y0)
    shift = np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]])
    ri, mi, vi = r.ref_f[roi], r.mu_i[roi], r.var_i[roi]
    # running mean of the best ``need`` NCCs: keep the top ``need`` per pixel
    top = np.full((need, y1 - y0, x1 - x0), -1.0, np.float32)
    for (src_f, src), one in zip(srcs, ones, strict=True):
        r_rel = src.R @ ref.R.T
        t_rel = src.t - r_rel @ ref.t
        hom = src.K @ (r_rel - np.outer(t_rel, n_c) / d_c) @ kinv @ shift
        value = _warped_ncc(src_f, one, hom, size, ri, mi, vi, k, kernel, min_texture)
        if value is None:
            continue
        for slot in top:  # insertion into the sorted (descending) top list
            higher = np.maximum(slot, value)
            np.minimum(slot, value, out=value)
            slot[...] = higher
    return top


@dataclasses.dataclass(frozen=True, eq=False)
class _Winners:
    """The best plane so far per pixel, all (h, w) and updated in place: ``score``
    float32 (-1: none), ``depth`` float32 metres (0: none), ``index`` int32 (-1: none)."""

    score: np.ndarray
    depth: np.ndarray
    index: np.ndarray

    @classmethod
    def empty(cls, h: int, w: int) -> _Winners:
        return cls(
            np.full((h, w), -1.0, np.float32),
            np.zeros((h, w), np.float32),
            np.full((h, w), -1, np.int32),
        )

    def take(
        self, roi: tuple[slice, slice], win: np.ndarray, score: np.ndarray, z: np.ndarray, p: int
    ) -> None:
        """Plane ``p`` wins the pixels ``win`` of ``roi`` with these scores and depths."""
        self.score[roi][win] = score[win]
        self.depth[roi][win] = z[win]
        self.index[roi][win] = p


def _keep_winners(
    best: _Winners,
    single: _Winners | None,
    *,
    min_ncc: float,
    single_view_ncc: float | None,
    interior_px: int,
    surfaces: np.ndarray | None,
    n_planes: int,
) -> None:
    """Clear (in place) the pixels of ``best`` that score too low or lie on a face's rim;
    fill from ``single`` (single-neighbour winners) where it is given and strict enough."""
    keep = best.score >= min_ncc
    if single is not None:
        fill = ~keep & (single.score >= single_view_ncc)
        best.score[fill], best.depth[fill], best.index[fill] = (
            single.score[fill],
            single.depth[fill],
            single.index[fill],
        )
        keep |= fill
    if interior_px > 0:
        # a window that straddles a face's edge scores the edge, not the pixel: keep only
        # pixels whose neighbourhood took the same plane
        table = np.append(
            np.arange(n_planes) if surfaces is None else np.asarray(surfaces), -1
        ).astype(np.float32)
        lab = np.where(keep, table[best.index], -1.0).astype(np.float32)
        kern = np.ones((2 * interior_px + 1, 2 * interior_px + 1), np.uint8)
        keep &= (cv2.erode(lab, kern) == lab) & (cv2.dilate(lab, kern) == lab)
    best.depth[~keep] = 0.0
    best.index[~keep] = -1
    best.score[~keep] = -1.0


def plane_sweep_depth(
    ref_gray: np.ndarray,
    ref: PinholeView,
    sources: list[tuple[np.ndarray, PinholeView]],
    planes: list[Plane],
    depth_range_m: tuple[float, float],
    *,
    window_px: int = 7,
    min_ncc: float = 0.6,
    min_views: int = 2,
    min_texture: float = 2.0,
    max_incidence_deg: float = 80.0,
    score_scale: float = 1.0,
    interior_px: int = 0,
    surfaces: np.ndarray | None = None,
    single_view_ncc: float | None = None,
) -> PlaneSweepResult:
    """Depth of ``ref`` from the bounded planes that explain its pixels.

    Parameters
    ----------
    ref_gray : ndarray, uint8, (ref.height, ref.width)
    ref : PinholeView
    sources : list of (grey image, PinholeView)
        The neighbours.
    planes : list of Plane
    depth_range_m : (float, float)
        Depths outside this range are not considered.
    window_px : int
        NCC window (odd).
    min_ncc : float
        A pixel takes its best plane only when the plane's score is at least this.
    min_views : int
        Neighbours averaged for a pixel's score (its best ones); fewer neighbours than this
        see the plane there: no score.
    min_texture : float
        Standard deviation of grey levels (0-255) in the window below which a pixel
        (reference or warped neighbour) is textureless and scores nothing.
    max_incidence_deg : float
        A plane seen more obliquely than this at a pixel is not tested there.
    score_scale : float
        Score the planes on images resized by this factor (0.5: a quarter of the pixels);
        the winning plane's depth is then computed at full size (it is exact on the plane).
    interior_px : int
        Keep a pixel only if every pixel within this many (at the scoring scale) took the
        same plane: drops the rim where a window straddling a face's edge scored the edge.
    surfaces : int array or None
        A surface label per plane (:func:`coplanar_groups`) for the ``interior_px`` test:
        neighbouring pixels that took two planes of one surface (the same face found
        twice) count as the same; ``None``: each plane its own surface.
    single_view_ncc : float or None
        Where no plane scores in ``min_views`` neighbours (the surface is in the frame of
        the reference and one neighbour only), take the plane that fits best in a single
        neighbour when its NCC reaches this (stricter than ``min_ncc``); ``None``: such
        pixels get no depth. Fusion still needs two depth maps to agree.
    """
    if score_scale != 1.0:
        return _scaled_sweep(
            ref_gray,
            ref,
            sources,
            planes,
            depth_range_m,
            score_scale,
            window_px=window_px,
            min_ncc=min_ncc,
            min_views=min_views,
            min_texture=min_texture,
            max_incidence_deg=max_incidence_deg,
            interior_px=interior_px,
            surfaces=surfaces,
            single_view_ncc=single_view_ncc,
        )
    h, w = ref.height, ref.width
    k = window_px
    r = _reference(ref_gray, ref, k, min_texture)
    srcs = [(g.astype(np.float32), v) for g, v in sources]
    ones = [np.full(g.shape, 255, np.uint8) for g, _ in sources]
    best = _Winners.empty(h, w)
    need = min(min_views, len(srcs))
    if need == 0:
        return PlaneSweepResult(best.depth, np.zeros((h, w, 3), np.float32), best.score, best.index)
    single = _Winners.empty(h, w) if single_view_ncc is not None and need >= 2 else None
    cos_max = np.float32(np.cos(np.radians(max_incidence_deg)))
    kernel = np.ones((k, k), np.uint8)
    for p_idx, plane in enumerate(planes):
        pv = _plane_in_view(plane, r, k, depth_range_m, cos_max)
        if pv is None:
            continue
        x0, y0, x1, y1 = pv.box
        roi = (slice(y0, y1), slice(x0, x1))
        mask, z = pv.mask, pv.z
        top = _top_nccs(r, pv, srcs, ones, need, k, kernel, min_texture)
        score = np.where(np.all(top > -1.0, axis=0), top.mean(axis=0), -1.0)
        best.take(roi, mask & (score > best.score[roi]), score, z, p_idx)
        if single is not None:
            # seen by one neighbour only: its NCC, for the pixels no plane wins otherwise
            alone = mask & (top[0] > single.score[roi]) & (top[1] <= -1.0)
            single.take(roi, alone, top[0], z, p_idx)
    _keep_winners(
        best,
        single,
        min_ncc=min_ncc,
        single_view_ncc=single_view_ncc,
        interior_px=interior_px,
        surfaces=surfaces,
        n_planes=len(planes),
    )
    return PlaneSweepResult(
        best.depth, _facing_normals(planes, ref, best.index), best.score, best.index
    )


def _facing_normals(planes: list[Plane], view: PinholeView, index: np.ndarray) -> np.ndarray:
    """(h, w, 3) float32: the normal (camera frame, facing the camera) of plane
    ``index``; 0 where ``index`` is -1."""
    table = np.zeros((len(planes) + 1, 3), np.float32)  # the last row: index -1
    for k, plane in enumerate(planes):
        table[k] = _in_camera(plane, view)[2]
    return table[index]


def _scaled_view(view: PinholeView, s: float) -> PinholeView:
    width, height = max(round(view.width * s), 1), max(round(view.height * s), 1)
    sx, sy = width / view.width, height / view.height
    scale = np.diag([sx, sy, 1.0])
    # pixel centres: x' + 0.5 = s (x + 0.5)
    scale[0, 2] = 0.5 * sx - 0.5
    scale[1, 2] = 0.5 * sy - 0.5
    return dataclasses.replace(view, K=scale @ view.K, width=width, height=height)


def _scaled_sweep(ref_gray, ref, sources, planes, depth_range_m, s, **kw) -> PlaneSweepResult:
    small = _scaled_view(ref, s)
    shrink = lambda g, v: cv2.resize(g, (v.width, v.height), interpolation=cv2.INTER_AREA)  # noqa: E731
    srcs = []
    for g, v in sources:
        sv = _scaled_view(v, s)
        srcs.append((shrink(g, sv), sv))
    coarse = plane_sweep_depth(shrink(ref_gray, small), small, srcs, planes, depth_range_m, **kw)
    h, w = ref.height, ref.width
    index = cv2.resize(coarse.plane, (w, h), interpolation=cv2.INTER_NEAREST)
    score = cv2.resize(coarse.score, (w, h), interpolation=cv2.INTER_NEAREST)
    # depth of pixel (u, v) on plane n . x + d = 0: -d / (n . K^-1 [u, v, 1]), linear in
    # u and v below the fraction
    kinv = np.linalg.inv(ref.K)
    cam = [_in_camera(p, ref) for p in planes]
    g = np.array([kinv.T @ c[0] for c in cam]).reshape(-1, 3)
    d_c = np.array([c[1] for c in cam])
    on = index >= 0
    sel = index[on]
    ys, xs = np.nonzero(on)
    z_near, z_far = depth_range_m
    with np.errstate(divide="ignore", invalid="ignore"):
        z = -d_c[sel] / (g[sel, 0] * xs + g[sel, 1] * ys + g[sel, 2])
    z = np.where((z > z_near) & (z < z_far), z, 0.0)
    depth = np.zeros((h, w), np.float32)
    depth[on] = z
    # the winner's normal, as its index: nearest-neighbour upsampling of the coarse map
    normals = cv2.resize(coarse.normals, (w, h), interpolation=cv2.INTER_NEAREST)
    bad = depth <= 0
    index[bad] = -1
    score[bad] = -1.0
    normals[bad] = 0.0
    return PlaneSweepResult(depth, normals, score, index)
