"""Dense stage: the sparse model's cameras as the depth steps see them, and their files.

Pinhole views and sparse-point depths of the registered images, the grey undistorted
images, the neighbours of each image, and the depth and normal maps written where
COLMAP's fusion reads them
(:meth:`DenseLayout.depth_map <bridge_pipeline.core.layout.DenseLayout.depth_map>`).
"""

from __future__ import annotations

import cv2
import numpy as np
import pycolmap

from bridge_pipeline.core.layout import DenseLayout
from bridge_pipeline.dense.config import DenseConfig
from bridge_pipeline.dense.depth import PinholeView, write_colmap_array
from bridge_pipeline.dense.errors import DenseError
from bridge_pipeline.dense.neighbours import Neighbour, select_neighbours

__all__ = [
    "GrayImages",
    "back_project",
    "depth_range",
    "point_depths",
    "stereo_neighbours",
    "view",
    "write_maps",
]


class GrayImages:
    """The undistorted images, grey, read on demand; the last few kept in memory
    (``4 * (num_neighbours + 1)``: the images of a reference and its neighbours)."""

    def __init__(self, ws: DenseLayout, config: DenseConfig) -> None:
        self.ws, self.limit = ws, 4 * (config.num_neighbours + 1)
        self.cache: dict[str, np.ndarray] = {}

    def __call__(self, name: str) -> np.ndarray:
        if name not in self.cache:
            if len(self.cache) > self.limit:
                self.cache.pop(next(iter(self.cache)))
            path = self.ws.undistorted_images_dir / name
            img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise DenseError(f"cannot read the undistorted image {path}")
            self.cache[name] = img
        return self.cache[name]


def stereo_neighbours(
    rec: pycolmap.Reconstruction, config: DenseConfig, *, sweep: bool
) -> dict[str, list[Neighbour]]:
    """Matching neighbours, or (``sweep``) the plane sweep's: more of them, wider view
    angles, no baseline condition (a plane's homography needs no rectification)."""
    return select_neighbours(
        rec,
        num_neighbours=config.plane_num_neighbours if sweep else config.num_neighbours,
        min_shared_points=config.min_shared_points,
        min_angle_deg=config.min_triangulation_angle_deg,
        max_angle_deg=config.max_triangulation_angle_deg,
        best_angle_deg=config.best_triangulation_angle_deg,
        max_view_angle_deg=(
            config.plane_max_view_angle_deg if sweep else config.max_view_angle_deg
        ),
        min_baseline_axis_angle_deg=0.0 if sweep else config.min_baseline_axis_angle_deg,
    )


def view(rec: pycolmap.Reconstruction, image_id: int) -> PinholeView:
    """The pinhole camera of a registered image (intrinsics, pose, size in pixels)."""
    im = rec.image(image_id)
    cam = rec.camera(im.camera_id)
    pose = im.cam_from_world()
    return PinholeView(
        K=np.asarray(cam.calibration_matrix(), float),
        R=np.asarray(pose.rotation.matrix(), float),
        t=np.asarray(pose.translation, float).reshape(3),
        width=int(cam.width),
        height=int(cam.height),
    )


def point_depths(rec: pycolmap.Reconstruction, image_id: int) -> dict[int, float]:
    """Sparse point id to its depth in the image (positive depths only)."""
    im = rec.image(image_id)
    ids = [p.point3D_id for p in im.points2D if p.has_point3D()]
    if not ids:
        return {}
    xyz = np.array([rec.points3D[i].xyz for i in ids], dtype=float)
    v = view(rec, image_id)
    z = (xyz @ v.R.T + v.t)[:, 2]
    return {i: float(d) for i, d in zip(ids, z, strict=True) if d > 0}


def depth_range(depths: list[float], margin: float) -> tuple[float, float]:
    """2nd-98th percentile of sparse-point depths, widened by ``margin``; (0, 0) if too few."""
    if len(depths) < 5:
        return 0.0, 0.0
    lo, hi = np.percentile(depths, [2, 98])
    return float(lo * (1 - margin)), float(hi * (1 + margin))


def write_maps(ws: DenseLayout, name: str, depth: np.ndarray, normals: np.ndarray) -> None:
    """The depth and normal maps of image ``name`` (its COLMAP name), COLMAP's format."""
    for path, arr in ((ws.depth_map(name), depth), (ws.normal_map(name), normals)):
        path.parent.mkdir(parents=True, exist_ok=True)
        write_colmap_array(path, arr)


def back_project(depth: np.ndarray, view: PinholeView, *, step: int) -> np.ndarray:
    """Model-frame points of every ``step``-th pixel (both ways) with a depth."""
    sub = depth[::step, ::step]
    ys, xs = np.nonzero(sub > 0)
    cam = view.rays(xs * step, ys * step) * sub[ys, xs][:, None]
    return (cam - view.t) @ view.R
