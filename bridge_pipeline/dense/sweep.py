"""Dense stage, CPU plane step: bounded planes swept in every view (``config.planes``).

Planes are found in the points of the first depth maps and in the sparse points
(:func:`~.planes.detect_planes`); each image's sweep neighbours then test every plane
(:func:`~.planes.plane_sweep_depth`) and the pixels a plane explains take its depth and
normal in the maps (:func:`plane_pass`). Lengths scale with the ground sample distance
(GSD, metres per pixel at the median sparse-point depth).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
import pycolmap

from bridge_pipeline.core.layout import DenseLayout
from bridge_pipeline.dense.config import DenseConfig
from bridge_pipeline.dense.depth import PinholeView, read_colmap_array
from bridge_pipeline.dense.planes import (
    Plane,
    coplanar_groups,
    detect_planes,
    plane_sweep_depth,
)
from bridge_pipeline.dense.views import (
    GrayImages,
    back_project,
    depth_range,
    point_depths,
    stereo_neighbours,
    view,
    write_maps,
)

__all__ = ["plane_pass"]

# the stage's one logger (the name its log lines have always had)
log = logging.getLogger("bridge_pipeline.dense")


def plane_pass(
    ws: DenseLayout,
    rec: pycolmap.Reconstruction,
    config: DenseConfig,
    samples: list[np.ndarray],
    gray: GrayImages,
    shares: dict[str, float],
) -> tuple[dict[str, float], dict[str, Any]]:
    """Planes from the first depth maps, swept in every view; rewrites the maps.

    ``samples``: thinned model-frame points of the first maps; ``shares``: the valid-pixel
    share per image, updated. With ``plane_iterations`` > 1 the planes are found again in
    the rewritten maps (which reach further along each face) and swept again.
    """
    by_name = {rec.image(i).name: i for i in rec.reg_image_ids()}
    depths = {i: point_depths(rec, i) for i in by_name.values()}
    gsd = _gsd_m(rec, depths)
    summary: dict[str, Any] = {"gsd_m": gsd, "n_planes": 0, "plane_share": 0.0}
    if gsd <= 0:
        return shares, summary
    sweep_neighbours = stereo_neighbours(rec, config, sweep=True)
    todo = [n for n in sorted(sweep_neighbours) if sweep_neighbours[n]]
    ranges = {n: depth_range(list(depths[by_name[n]].values()), config.depth_margin) for n in todo}
    sparse_planes = _sparse_planes(rec, config, gsd)
    summary["n_sparse_planes"] = len(sparse_planes)
    on_plane: dict[str, np.ndarray] = {}
    for iteration in range(config.plane_iterations):
        points = np.concatenate(samples) if samples else np.zeros((0, 3))
        planes = detect_planes(
            points,
            voxel_m=config.plane_voxel_gsd * gsd,
            distance_m=config.plane_distance_gsd * gsd,
            min_support=config.plane_min_support,
            max_planes=config.max_planes,
            margin_m=config.plane_margin_gsd * gsd,
            sample=config.plane_ransac_sample,
            seed=config.seed,
        )
        planes += sparse_planes
        summary["n_planes"] = len(planes)
        summary["planes"] = [p.to_dict() for p in planes]
        if not planes:
            break
        # the same face found twice (in the maps and in the sparse points) is one surface
        # for the sweep's interior test
        surfaces = coplanar_groups(planes, config.plane_distance_gsd * gsd)
        summary["n_surfaces"] = len(set(surfaces.tolist()))
        samples = []
        for k, name in enumerate(todo, start=1):
            ref = view(rec, by_name[name])
            near, far = ranges[name]
            if not far > near > 0:
                continue
            sources = [
                (gray(nb.name), view(rec, by_name[nb.name])) for nb in sweep_neighbours[name]
            ]
            depth, won = _sweep_image(
                ws, name, gray(name), ref, sources, planes, surfaces, (near, far), config
            )
            shares[name] = float(np.mean(depth > 0))
            on_plane[name] = on_plane.get(name, np.zeros_like(won)) | won
            samples.append(back_project(depth, ref, step=4))
            log.info(
                "plane sweep %d, %d/%d %s: %.0f%% of pixels on a plane, %.0f%% with a depth",
                iteration + 1,
                k,
                len(todo),
                name,
                100 * float(np.mean(on_plane[name])),
                100 * shares[name],
            )
    if on_plane:
        summary["plane_share"] = float(np.mean([np.mean(m) for m in on_plane.values()]))
    return shares, summary


def _sparse_planes(rec: pycolmap.Reconstruction, config: DenseConfig, gsd: float) -> list[Plane]:
    """Planes through the sparse points seen by >= 3 images, with patches as wide as the
    points are apart: faces the matching missed entirely (the deck soffit seen from under
    the deck) still have SIFT points."""
    sparse_xyz = np.array(
        [p.xyz for p in rec.points3D.values() if p.track.length() >= 3], float
    ).reshape(-1, 3)
    return detect_planes(
        sparse_xyz,
        voxel_m=gsd,
        distance_m=config.plane_distance_gsd * gsd,
        min_support=config.plane_sparse_min_support,
        min_patch_support=config.plane_sparse_min_patch_support,
        max_planes=config.max_planes,
        margin_m=config.plane_margin_gsd * gsd,
        patch_radius_m=config.plane_sparse_patch_gsd * gsd,
        sample=config.plane_ransac_sample,
        seed=config.seed,
    )


def _sweep_image(
    ws: DenseLayout,
    name: str,
    ref_gray: np.ndarray,
    ref: PinholeView,
    sources: list[tuple[np.ndarray, PinholeView]],
    planes: list[Plane],
    surfaces: np.ndarray,
    near_far: tuple[float, float],
    config: DenseConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Sweep the planes in image ``name`` (depths ``near_far``, metres); the pixels a plane
    explains take its depth and normal in the image's maps, which are rewritten.

    Returns the new depth map (h, w) float32 metres and those pixels (h, w) bool.
    """
    swept = plane_sweep_depth(
        ref_gray,
        ref,
        sources,
        planes,
        near_far,
        window_px=config.plane_window_px,
        min_ncc=config.plane_min_ncc,
        min_views=config.plane_min_views,
        score_scale=config.plane_score_scale,
        interior_px=config.plane_interior_px,
        surfaces=surfaces,
        single_view_ncc=config.plane_single_view_ncc,
    )
    won = swept.depth > 0
    if ws.depth_map(name).is_file():
        depth = np.array(read_colmap_array(ws.depth_map(name)))
        normals = np.array(read_colmap_array(ws.normal_map(name)))
    else:  # no semi-global neighbour, but sweep neighbours
        depth = np.zeros((ref.height, ref.width), np.float32)
        normals = np.zeros((ref.height, ref.width, 3), np.float32)
    depth[won] = swept.depth[won]
    normals[won] = swept.normals[won]
    write_maps(ws, name, depth, normals)
    return depth, won


def _gsd_m(rec: pycolmap.Reconstruction, point_depths: Mapping[int, Mapping[int, float]]) -> float:
    """Median sparse-point depth / focal length (pixels) over the images: metres/pixel.

    ``point_depths``: image id to :func:`~.views.point_depths` of that image.
    """
    values = []
    for image_id, depths in point_depths.items():
        if depths:
            cam = rec.camera(rec.image(image_id).camera_id)
            values.append(float(np.median(list(depths.values()))) / cam.mean_focal_length())
    return float(np.median(values)) if values else 0.0
