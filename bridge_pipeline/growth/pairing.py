"""Pairing the photos of two inspections by their georeferenced camera poses.

Each current photo is paired with the previous photo that sees the same surface, judged
from the poses and the sparse points alone (never from file names): the current photo's
surface footprint (one sparse point per cell of a coarse image grid, the nearest surface
in that cell) is carried into the previous model's frame through the shared projected
CRS (``xyz_crs = xyz_local + origin_crs_m``; the two models may have different local
origins) and projected into every previous camera. The previous photo that sees the
largest share of the footprint, from a similar direction and distance, wins.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pycolmap

from bridge_pipeline.core.layout import SparseLayout
from bridge_pipeline.growth.config import GrowthConfig
from bridge_pipeline.reconstruction.model import SparseModel, load_sparse_model

__all__ = ["GrowthError", "ImagePair", "pair_images", "pair_models"]

# footprints need at least this many observed points before the image's own track is
# trusted over a projection of all points
_MIN_OBSERVED = 50
# a previous camera's surface this much nearer than a footprint point hides it
_OCCLUSION_RATIO = 1.2
_OCCLUSION_MARGIN_M = 0.3


class GrowthError(ValueError):
    """The growth stage cannot compare the two inspections (the message says why)."""


@dataclasses.dataclass(frozen=True)
class ImagePair:
    """A current photo and the previous photo chosen for it (or none).

    Attributes
    ----------
    current_image : str
        Image name in the current model (the photo's path in the upload, ``PhotoId.path``).
    previous_image : str or None
        Image name in the previous model; None when no previous photo qualifies.
    overlap : float
        Fraction of the current photo's footprint cells the previous photo sees (0-1).
    view_angle_deg : float
        Median angle between the two cameras' rays to the footprint (degrees).
    scale_ratio : float
        Median ground sampling distance of the previous photo over the current one.
    n_footprint_cells : int
        Grid cells of the current photo holding a surface point.
    reason : str
        Why there is no pair (empty when paired).
    """

    current_image: str
    previous_image: str | None
    overlap: float
    view_angle_deg: float
    scale_ratio: float
    n_footprint_cells: int
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class _View:
    name: str
    r: np.ndarray  # cam_from_world rotation (3, 3)
    t: np.ndarray  # (3,)
    centre: np.ndarray  # (3,) local frame
    camera: pycolmap.Camera
    width: int
    height: int
    focal_px: float
    observed: np.ndarray  # (n, 3) xyz_local of observed points


def _views(model: SparseModel) -> list[_View]:
    rec = model.reconstruction
    out = []
    for iid in sorted(rec.reg_image_ids()):
        im = rec.image(iid)
        cam = rec.camera(im.camera_id)
        pose = im.cam_from_world()
        ids = [p.point3D_id for p in im.points2D if p.has_point3D()]
        xyz = np.array([rec.point3D(i).xyz for i in ids], float) if ids else np.zeros((0, 3))
        out.append(
            _View(
                name=im.name,
                r=np.asarray(pose.rotation.matrix(), float),
                t=np.asarray(pose.translation, float),
                centre=np.asarray(im.projection_center(), float),
                camera=cam,
                width=int(cam.width),
                height=int(cam.height),
                focal_px=float(np.mean(cam.calibration_matrix()[[0, 1], [0, 1]])),
                observed=xyz,
            )
        )
    return out


def _project(view: _View, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (n, 2), depth (n,) and in-image flag (n,) of ``xyz`` in ``view``'s frame."""
    cam = xyz @ view.r.T + view.t
    z = cam[:, 2]
    uv = np.full((len(xyz), 2), np.nan)
    front = z > 1e-3
    if front.any():
        uv[front] = np.asarray(view.camera.img_from_cam(cam[front]), float)
    inside = (
        front
        & (uv[:, 0] >= 0)
        & (uv[:, 0] < view.width)
        & (uv[:, 1] >= 0)
        & (uv[:, 1] < view.height)
    )
    return uv, z, inside


def _cells(view: _View, uv: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    gx, gy = grid
    cx = np.clip((uv[:, 0] / view.width * gx).astype(int), 0, gx - 1)
    cy = np.clip((uv[:, 1] / view.height * gy).astype(int), 0, gy - 1)
    return cy * gx + cx


def _surface(
    view: _View, xyz_all: np.ndarray, grid: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """The nearest surface per grid cell: cell ids (k,) and one point each (k, 3)."""
    xyz = view.observed if len(view.observed) >= _MIN_OBSERVED else xyz_all
    if len(xyz) == 0:
        return np.zeros(0, int), np.zeros((0, 3))
    uv, z, inside = _project(view, xyz)
    xyz, uv, z = xyz[inside], uv[inside], z[inside]
    if len(xyz) == 0:
        return np.zeros(0, int), np.zeros((0, 3))
    cell = _cells(view, uv, grid)
    order = np.lexsort((z, cell))
    cell, xyz = cell[order], xyz[order]
    ids, start, count = np.unique(cell, return_index=True, return_counts=True)
    # the 20th-percentile depth in a cell: the visible surface, robust to a stray point
    pick = start + (0.2 * (count - 1)).astype(int)
    return ids, xyz[pick]


def _depth_grid(view: _View, xyz_all: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """Depth (m) of the nearest surface per grid cell of ``view``; inf where unknown."""
    ids, pts = _surface(view, xyz_all, grid)
    depth = np.full(grid[0] * grid[1], np.inf)
    if len(ids):
        depth[ids] = (pts @ view.r.T + view.t)[:, 2]
    return depth


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    na = a / np.linalg.norm(a, axis=1, keepdims=True)
    nb = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip((na * nb).sum(axis=1), -1.0, 1.0)))


def _offset_current_to_previous(current: SparseModel, previous: SparseModel) -> np.ndarray:
    for label, m in (("current", current), ("previous", previous)):
        g = m.georeference
        if not g.georeferenced or g.origin_crs_m is None:
            raise GrowthError(
                f"the {label} sparse model ({m.stage_dir}) is not georeferenced "
                f"({g.message or 'no CRS origin'}); photos of two inspections are paired by "
                "their georeferenced poses: rerun sparse_reconstruction with GPS or GCPs"
            )
    if current.georeference.epsg != previous.georeference.epsg:
        raise GrowthError(
            f"the inspections use different CRSs (EPSG {current.georeference.epsg} now, "
            f"{previous.georeference.epsg} before); reconstruct both in the same CRS"
        )
    return np.asarray(current.georeference.origin_crs_m, float) - np.asarray(
        previous.georeference.origin_crs_m, float
    )


def pair_models(
    current: SparseModel, previous: SparseModel, config: GrowthConfig | None = None
) -> list[ImagePair]:
    """Pair every registered current photo with its best previous photo (or none).

    Parameters
    ----------
    current, previous : SparseModel
        Georeferenced models in the same projected CRS (any local origins).
    config : GrowthConfig, optional
        Uses ``max_view_angle_deg``, ``min_overlap``, ``max_scale_ratio``, ``pairing_grid``.

    Returns
    -------
    list of ImagePair
        One per registered current photo, sorted by name.

    Raises
    ------
    GrowthError
        When a model is not georeferenced or the CRSs differ.
    """
    config = config or GrowthConfig()
    offset = _offset_current_to_previous(current, previous)
    grid = tuple(config.pairing_grid)
    cur_all = current.points_local()[0]
    prev_all = previous.points_local()[0]
    prev_views = _views(previous)
    prev_depth = [_depth_grid(v, prev_all, grid) for v in prev_views]
    out = []
    for cv in sorted(_views(current), key=lambda v: v.name):
        _, pts = _surface(cv, cur_all, grid)
        n = len(pts)
        if n == 0:
            out.append(
                ImagePair(cv.name, None, 0.0, math.nan, math.nan, 0, "no sparse points in view")
            )
            continue
        pts_prev = pts + offset
        ray_cur = pts - cv.centre
        d_cur = np.linalg.norm(ray_cur, axis=1)
        best: tuple[float, ImagePair] | None = None
        best_any = (0.0, math.nan)
        for pv, depth in zip(prev_views, prev_depth, strict=True):
            uv, z, inside = _project(pv, pts_prev)
            if not inside.any():
                continue
            cell = _cells(pv, np.nan_to_num(uv), grid)
            seen = inside & (z <= depth[cell] * _OCCLUSION_RATIO + _OCCLUSION_MARGIN_M)
            ang = _angle_deg(ray_cur, pts_prev - pv.centre)
            ok = seen & (ang <= config.max_view_angle_deg)
            overlap = float(ok.sum()) / n
            med_ang = float(np.median(ang[seen])) if seen.any() else math.nan
            if overlap > best_any[0]:
                best_any = (overlap, med_ang)
            if overlap < config.min_overlap:
                continue
            scale = float(
                np.median((z[ok] / pv.focal_px) / (d_cur[ok] / cv.focal_px))
            )  # GSD ratio; z along the axis vs range: close enough for a ratio
            if not 1.0 / config.max_scale_ratio <= scale <= config.max_scale_ratio:
                continue
            ang_ok = float(np.median(ang[ok]))
            score = overlap * math.cos(math.radians(ang_ok)) / math.sqrt(max(scale, 1 / scale))
            if best is None or score > best[0]:
                best = (score, ImagePair(cv.name, pv.name, overlap, ang_ok, scale, n))
        if best is not None:
            out.append(best[1])
        else:
            ov, ang = best_any
            out.append(
                ImagePair(
                    cv.name,
                    None,
                    ov,
                    ang,
                    math.nan,
                    n,
                    f"no previous photo sees this surface (best overlap {ov:.0%}; need "
                    f"{config.min_overlap:.0%} within {config.max_view_angle_deg:g} deg)",
                )
            )
    return out


def pair_images(
    current_sparse_dir: SparseLayout | str | Path,
    previous_sparse_dir: SparseLayout | str | Path,
    config: GrowthConfig | None = None,
) -> list[ImagePair]:
    """:func:`pair_models` on two sparse-reconstruction stages (layouts or folders).

    Raises
    ------
    FileNotFoundError
        When a folder holds no finished sparse model.
    GrowthError
        When a model is not georeferenced or the CRSs differ.
    """
    return pair_models(
        load_sparse_model(SparseLayout.of(current_sparse_dir)),
        load_sparse_model(SparseLayout.of(previous_sparse_dir)),
        config,
    )
