"""Stage 4's parts: the filters that clean the fused cloud and the writers of its PLY,
LAS 1.4 and LAZ files. The entry, :func:`bridge_pipeline.dense.stage.clean_cloud`, sits in
``stage.py`` beside ``run_dense``.

Filters, in order (each records how many points it removed):

1. Density (the research report's *j*, section 3.2): a point with fewer than
   ``density_min_points`` neighbours within ``density_radius_m`` is dropped.
2. Distance (the report's *k*): the centre is the mean of the remaining points' x, y, z;
   points farther than ``distance_max_m`` from it are dropped.
3. Statistical outliers: mean distance to ``statistical_neighbours`` neighbours above
   the mean + ``statistical_std_ratio`` standard deviations.
4. Ground and water: the dominant near-horizontal plane among the low points, when it
   holds enough points and lies well below the structure; the points on it (within
   ``ground_band_m``) and below it (reflections, noise) are dropped.

Outputs in ``out_dir``::

    cloud_local.ply   x y z in the sparse model's frame (metres relative to
                      georeference.origin_crs_m), normals, colours (binary PLY)
    cloud.las         LAS 1.4, point format 7 (RGB), CRS coordinates (scale 1 mm, offset
                      near the local origin), the CRS as a WKT VLR (global-encoding WKT bit
                      set), normals as extra bytes NormalX/Y/Z; every fused point, the
                      ones the filters set aside classified (FILTER_CLASSES: noise 7,
                      ground 2), nothing deleted; only when georeferenced
    cloud.laz         the same, compressed; only when laspy has a LAZ backend
    cloud.json        the CloudResult (counts, density, extent, filters)
    top.png, side.png orthographic renders of the coloured points
"""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import laspy
import numpy as np
import open3d as o3d

from bridge_pipeline.core.atomic import atomic_file
from bridge_pipeline.core.imagefile import write_image_atomic
from bridge_pipeline.core.layout import CloudLayout
from bridge_pipeline.dense.config import DenseConfig

__all__ = [
    "FILTER_CLASSES",
    "MIN_CLEAN_POINTS",
    "CloudResult",
    "FilterStep",
    "filter_cloud",
    "point_classes",
    "principal_horizontal",
    "read_cloud_result",
    "read_ply",
    "render_view",
    "surface_density_pts_per_m2",
    "write_las",
    "write_ply",
    "write_png",
]

log = logging.getLogger(__name__)

MIN_CLEAN_POINTS = 100


@dataclasses.dataclass(frozen=True)
class FilterStep:
    """One cleaning filter: its name, the threshold it used and the points it removed."""

    name: str
    parameters: dict[str, Any]
    removed: int
    remaining: int


@dataclasses.dataclass(frozen=True)
class CloudResult:
    """What :func:`clean_cloud` made (also written as ``cloud.json``).

    Attributes
    ----------
    config_name, config_hash : str
    n_points_in, n_points : int
        Fused points read, and points kept.
    filters : tuple of FilterStep
    density_pts_per_m2 : float
        Median local surface density (points per square metre, from the 16 nearest
        neighbours of a sample of points).
    extent_local_m : dict
        ``min`` and ``max`` (x, y, z) in the model frame.
    georeferenced : bool
    epsg : int or None
    extent_crs_m : dict or None
        ``min`` and ``max`` (easting, northing, height) in the CRS.
    message : str
        Why no LAS was written, when none was.
    laz_written : bool
    files : dict
        Paths relative to the stage folder.
    """

    config_name: str
    config_hash: str
    n_points_in: int
    n_points: int
    filters: tuple[FilterStep, ...]
    density_pts_per_m2: float
    extent_local_m: dict[str, list[float]]
    georeferenced: bool
    epsg: int | None
    extent_crs_m: dict[str, list[float]] | None
    message: str
    laz_written: bool
    files: dict[str, str]

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["filters"] = [dataclasses.asdict(f) for f in self.filters]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CloudResult:
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        kw["filters"] = tuple(FilterStep(**f) for f in kw["filters"])
        return cls(**kw)


def read_cloud_result(stage_dir: CloudLayout | Path) -> CloudResult:
    """Read ``cloud.json`` of a finished cloud stage folder."""
    path = CloudLayout.of(stage_dir).summary
    return CloudResult.from_dict(json.loads(path.read_text(encoding="utf-8")))


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``xyz`` (n, 3) float64, ``normals`` (n, 3) float32 (zeros if none), ``rgb`` (n, 3) uint8."""
    pcd = o3d.io.read_point_cloud(str(path))
    xyz = np.asarray(pcd.points, dtype=float)
    normals = (
        np.asarray(pcd.normals, dtype=np.float32)
        if pcd.has_normals()
        else np.zeros((len(xyz), 3), np.float32)
    )
    rgb = (
        np.clip(np.asarray(pcd.colors) * 255.0 + 0.5, 0, 255).astype(np.uint8)
        if pcd.has_colors()
        else np.full((len(xyz), 3), 128, np.uint8)
    )
    return xyz, normals, rgb


def _pcd(xyz: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, float)))


def median_spacing_m(xyz: np.ndarray, *, sample: int = 20000, seed: int = 0) -> float:
    """Median distance from a point to its nearest neighbour (over a sample), metres."""
    if len(xyz) < 2:
        return 0.0
    d = np.asarray(_pcd(xyz).compute_nearest_neighbor_distance())
    if len(d) > sample:
        d = np.random.default_rng(seed).choice(d, sample, replace=False)
    return float(np.median(d))


def surface_density_pts_per_m2(xyz: np.ndarray, *, k: int = 16, sample: int = 5000) -> float:
    """Median of ``k / (pi r_k^2)`` over a sample, ``r_k`` the distance to the k-th neighbour."""
    if len(xyz) <= k:
        return 0.0
    tree = o3d.geometry.KDTreeFlann(_pcd(xyz))
    idx = np.linspace(0, len(xyz) - 1, min(sample, len(xyz))).astype(int)
    dens = []
    for i in idx:
        _, _, d2 = tree.search_knn_vector_3d(xyz[i], k + 1)
        r2 = float(np.asarray(d2)[-1])
        if r2 > 0:
            dens.append(k / (np.pi * r2))
    return float(np.median(dens)) if dens else 0.0


def filter_cloud(
    xyz: np.ndarray,
    config: DenseConfig,
    *,
    camera_centres: np.ndarray | None = None,
    z_up_metres: bool = True,
) -> tuple[np.ndarray, list[FilterStep], np.ndarray]:
    """Indices of the points kept, the filter steps (see the module docstring) and which
    step set each point aside.

    Parameters
    ----------
    xyz : ndarray, shape (n, 3)
        Points in a metric frame with z up, metres.
    config : DenseConfig
    camera_centres : ndarray, shape (m, 3), optional
        Projection centres in the same frame; set the automatic distance threshold.
    z_up_metres : bool
        The frame is metric with z up (a georeferenced model); the ground filter runs
        only then.

    Returns
    -------
    keep : ndarray of int
        Indices into ``xyz``.
    steps : list of FilterStep
    removed_by : ndarray of int8, shape (n,)
        For each point, the index in ``steps`` of the filter that set it aside; -1 for a
        point kept.
    """
    keep = np.arange(len(xyz))
    steps: list[FilterStep] = []
    removed_by = np.full(len(xyz), -1, dtype=np.int8)

    def record(name: str, params: dict[str, Any], new_keep: np.ndarray) -> None:
        nonlocal keep
        removed_by[keep[~np.isin(keep, new_keep)]] = len(steps)
        steps.append(FilterStep(name, params, int(len(keep) - len(new_keep)), len(new_keep)))
        keep = new_keep

    # 1. density (report's j)
    radius = config.density_radius_m
    if radius is None:
        radius = 10.0 * median_spacing_m(xyz[keep], seed=config.seed)
    if len(keep) and radius > 0:
        _, idx = _pcd(xyz[keep]).remove_radius_outlier(config.density_min_points, radius)
        record(
            "density",
            {"radius_m": radius, "min_points": config.density_min_points},
            keep[np.asarray(idx, int)],
        )
    # 2. distance from the centre (report's k)
    if len(keep):
        centre = xyz[keep].mean(axis=0)
        k = config.distance_max_m
        if k is None and camera_centres is not None and len(camera_centres):
            k = config.distance_factor * float(
                np.max(np.linalg.norm(np.asarray(camera_centres) - centre, axis=1))
            )
        if k is not None:
            dist = np.linalg.norm(xyz[keep] - centre, axis=1)
            record(
                "distance",
                {"centre_local_m": centre.tolist(), "max_distance_m": k},
                keep[dist <= k],
            )
    # 3. statistical outliers
    if len(keep) > config.statistical_neighbours:
        _, idx = _pcd(xyz[keep]).remove_statistical_outlier(
            config.statistical_neighbours, config.statistical_std_ratio
        )
        record(
            "statistical",
            {
                "neighbours": config.statistical_neighbours,
                "std_ratio": config.statistical_std_ratio,
            },
            keep[np.asarray(idx, int)],
        )
    # 4. ground / water plane well below the structure
    if config.ground_filter and z_up_metres and len(keep) > 100:
        z = xyz[keep, 2]
        low = keep[z < np.median(z) - config.ground_min_clearance_m]
        params: dict[str, Any] = {"band_m": config.ground_band_m, "found": False}
        new_keep = keep
        if len(low) >= max(50, config.ground_min_fraction * len(keep)):
            o3d.utility.random.seed(config.seed)
            # probability 1: all iterations, whatever the threads' timing (see planes.py)
            plane, inliers = _pcd(xyz[low]).segment_plane(
                config.ground_band_m, 3, 500, probability=1.0
            )
            a, b, c, d = (float(v) for v in plane)
            norm = float(np.linalg.norm([a, b, c]))
            horizontal = abs(c) / norm > np.cos(np.radians(15.0))
            if horizontal and len(inliers) >= config.ground_min_fraction * len(keep):
                if c < 0:
                    a, b, c, d = -a, -b, -c, -d
                height = (xyz[keep] @ np.array([a, b, c]) + d) / norm
                new_keep = keep[height > config.ground_band_m]
                params.update(
                    {"found": True, "plane_abcd": [a / norm, b / norm, c / norm, d / norm]}
                )
        record("ground", params, new_keep)
    return keep, steps, removed_by


# ASPRS (LAS 1.4) class of a fused point in cloud.las, by the filter that set it aside:
# isolated and statistical outliers are noise (7, low point), the ground plane is ground
# (2), points beyond the distance limit and the points kept are unclassified (1; the
# element stage classifies the structure in labelled.las).
LAS_UNCLASSIFIED, LAS_GROUND, LAS_NOISE = 1, 2, 7
FILTER_CLASSES = {
    "density": LAS_NOISE,
    "statistical": LAS_NOISE,
    "ground": LAS_GROUND,
    "distance": LAS_UNCLASSIFIED,
}


def point_classes(
    steps: list[FilterStep] | tuple[FilterStep, ...], removed_by: np.ndarray
) -> np.ndarray:
    """The ASPRS class (uint8) of every fused point (:data:`FILTER_CLASSES`)."""
    by_step = np.array(
        [FILTER_CLASSES.get(s.name, LAS_UNCLASSIFIED) for s in steps] + [LAS_UNCLASSIFIED],
        dtype=np.uint8,
    )
    return by_step[np.where(removed_by < 0, len(steps), removed_by)]


def render_view(
    xyz: np.ndarray,
    rgb: np.ndarray,
    axes: tuple[np.ndarray, np.ndarray, np.ndarray],
    *,
    size_px: int = 1200,
    background: tuple[int, int, int] = (40, 40, 40),
) -> np.ndarray:
    """Orthographic render (h, w, 3) uint8 RGB of coloured points, nearest point wins.

    Parameters
    ----------
    xyz : ndarray, shape (n, 3)
    rgb : ndarray, shape (n, 3), uint8
    axes : (right, up, towards_viewer) unit vectors (3,)
        Image right, image up, and the direction towards the viewer.
    size_px : int
        Longer side of the image.
    """
    right, up, toward = (np.asarray(a, float) for a in axes)
    u, v, depth = xyz @ right, xyz @ up, xyz @ toward
    if len(xyz) == 0:
        return np.full((size_px, size_px, 3), background, np.uint8)
    u0, u1 = np.percentile(u, [0.5, 99.5])
    v0, v1 = np.percentile(v, [0.5, 99.5])
    span = max(u1 - u0, v1 - v0, 1e-9) * 1.04
    px = span / size_px
    w = max(8, int(np.ceil((u1 - u0) * 1.04 / px)))
    h = max(8, int(np.ceil((v1 - v0) * 1.04 / px)))
    col = ((u - u0 + 0.02 * span) / px).astype(int)
    row = ((v1 + 0.02 * span - v) / px).astype(int)
    ok = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    col, row, depth, rgb = col[ok], row[ok], depth[ok], rgb[ok]
    pix = row * w + col
    order = np.lexsort((-depth, pix))  # per pixel, nearest (largest depth towards viewer) first
    first = order[np.unique(pix[order], return_index=True)[1]]
    img = np.zeros((h * w, 3), np.uint8)
    filled = np.zeros(h * w, bool)
    img[pix[first]] = rgb[first]
    filled[pix[first]] = True
    img = img.reshape(h, w, 3)
    filled = filled.reshape(h, w)
    # One-pixel splat: fill empty pixels from a filled neighbour.
    grown = cv2.dilate(img, np.ones((3, 3), np.uint8))
    grown_mask = cv2.dilate(filled.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    out = np.where(filled[..., None], img, np.where(grown_mask[..., None], grown, background))
    return out.astype(np.uint8)


def principal_horizontal(xyz: np.ndarray) -> np.ndarray:
    xy = xyz[:, :2] - xyz[:, :2].mean(axis=0)
    if len(xy) < 3:
        return np.array([1.0, 0.0, 0.0])
    _, vecs = np.linalg.eigh(xy.T @ xy)
    d = vecs[:, -1]
    return np.array([d[0], d[1], 0.0]) / np.linalg.norm(d)


def write_png(path: Path, rgb: np.ndarray) -> None:
    write_image_atomic(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def write_ply(path: Path, xyz: np.ndarray, normals: np.ndarray, rgb: np.ndarray) -> None:
    pcd = _pcd(xyz)
    pcd.normals = o3d.utility.Vector3dVector(normals.astype(float))
    pcd.colors = o3d.utility.Vector3dVector(rgb.astype(float) / 255.0)
    with atomic_file(path) as tmp:
        tmp_ply = tmp.with_suffix(path.suffix)  # open3d picks the format by the suffix
        if not o3d.io.write_point_cloud(str(tmp_ply), pcd, write_ascii=False):
            raise RuntimeError(f"writing {path} failed")
        tmp_ply.replace(tmp)


def write_las(
    path: Path,
    xyz_crs: np.ndarray,
    rgb: np.ndarray,
    crs_wkt: str | None,
    *,
    offset_m: np.ndarray,
    classification: np.ndarray | None = None,
    extra: Mapping[str, np.ndarray] | None = None,
    laz_path: Path | None = None,
) -> None:
    """LAS 1.4 point format 7: 1 mm scale, the CRS as WKT (when given), 16-bit colour,
    ``classification`` (ASPRS classes, default 1, unclassified) and ``extra`` dimensions
    (name -> array, in the array's dtype); the same points compressed to ``laz_path``
    when given (needs a LAZ backend)."""
    import pyproj

    header = laspy.LasHeader(point_format=7, version="1.4")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.asarray(offset_m, float)
    if crs_wkt:
        header.add_crs(pyproj.CRS.from_wkt(crs_wkt))
    extra = dict(extra or {})
    header.add_extra_dims([laspy.ExtraBytesParams(name=n, type=v.dtype) for n, v in extra.items()])
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz_crs[:, 0], xyz_crs[:, 1], xyz_crs[:, 2]
    rgb16 = rgb.astype(np.uint16) * 257
    las.red, las.green, las.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
    las.classification = (
        np.full(len(xyz_crs), LAS_UNCLASSIFIED, np.uint8)
        if classification is None
        else np.asarray(classification, np.uint8)
    )
    for name, values in extra.items():
        setattr(las, name, values)
    for target, compress in ((path, False), (laz_path, True)):
        if target is not None:
            with atomic_file(target) as tmp, open(tmp, "wb") as fh:
                las.write(fh, do_compress=compress)
