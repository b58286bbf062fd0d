"""Dense stage, CPU depth maps: semi-global matching on rectified pairs.

Each image with neighbours gets one depth map (metres along the camera z axis, 0 =
unknown) from its rectified pair with every neighbour (:func:`~.depth.depth_from_pair`),
kept where two pairs agree, and a normal map from the depth (camera frame); with
``config.planes`` the plane sweep (:mod:`.sweep`) then rewrites them
(:func:`cpu_depth_maps`). The maps go where COLMAP's fusion reads them
(:meth:`DenseLayout.depth_map <bridge_pipeline.core.layout.DenseLayout.depth_map>`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
import pycolmap

from bridge_pipeline.core.layout import DenseLayout
from bridge_pipeline.dense.config import DenseConfig
from bridge_pipeline.dense.depth import depth_from_pair, normals_from_depth
from bridge_pipeline.dense.neighbours import Neighbour
from bridge_pipeline.dense.sweep import plane_pass
from bridge_pipeline.dense.views import (
    GrayImages,
    back_project,
    depth_range,
    point_depths,
    view,
    write_maps,
)

__all__ = ["cpu_depth_maps"]

# the stage's one logger (the name its log lines have always had)
log = logging.getLogger("bridge_pipeline.dense")


def cpu_depth_maps(
    ws: DenseLayout,
    rec: pycolmap.Reconstruction,
    neighbours: Mapping[str, list[Neighbour]],
    config: DenseConfig,
) -> tuple[dict[str, float], dict[str, Any]]:
    """Depth and normal maps of every image with neighbours.

    ``rec`` is the undistorted model of the workspace ``ws``. Returns the valid-pixel
    share per image and a summary of the plane step (empty when ``config.planes`` is off).
    """
    by_name = {rec.image(i).name: i for i in rec.reg_image_ids()}
    gray = GrayImages(ws, config)
    shares: dict[str, float] = {}
    samples: list[np.ndarray] = []  # thinned back-projected points, for the planes
    todo = [n for n in sorted(neighbours) if neighbours[n]]
    for k, name in enumerate(todo, start=1):
        ref = view(rec, by_name[name])
        depth = _matched_depth(rec, by_name, name, neighbours[name], gray, config)
        normals = normals_from_depth(depth, ref.K)
        depth[~np.any(normals != 0, axis=-1)] = 0.0
        write_maps(ws, name, depth, normals)
        shares[name] = float(np.mean(depth > 0))
        if config.planes:
            samples.append(back_project(depth, ref, step=4))
        log.info("depth map %d/%d %s: %.0f%% of pixels", k, len(todo), name, 100 * shares[name])
    if not config.planes:
        return shares, {}
    return plane_pass(ws, rec, config, samples, gray, shares)


def _matched_depth(
    rec: pycolmap.Reconstruction,
    by_name: Mapping[str, int],
    name: str,
    neighbours: list[Neighbour],
    gray: GrayImages,
    config: DenseConfig,
) -> np.ndarray:
    """The depth map of ``name`` (h, w) float32 metres: one per neighbour, in the depth
    range of the sparse points both images see, combined (zeros without a usable pair)."""
    ref_id = by_name[name]
    ref = view(rec, ref_id)
    ref_depths = point_depths(rec, ref_id)
    pair_depths = []
    for nb in neighbours:
        src_id = by_name[nb.name]
        shared = set(ref_depths) & set(point_depths(rec, src_id))
        # The range of the points both images see: tighter than the image's own range.
        near, far = depth_range([ref_depths[i] for i in shared], config.depth_margin)
        if not far > near > 0:
            continue
        pair = depth_from_pair(
            gray(name),
            gray(nb.name),
            ref,
            view(rec, src_id),
            (near, far),
            block_size_px=config.sgbm_block_size_px,
            uniqueness_pct=config.sgbm_uniqueness_pct,
            max_disparities_px=config.max_disparities_px,
            speckle_window_px=config.sgbm_speckle_window_px,
        )
        pair_depths.append(pair)
    if not pair_depths:
        return np.zeros((ref.height, ref.width), np.float32)
    return _combine(pair_depths, config.pair_consistency)


def _combine(depths: list[np.ndarray], rel_tol: float) -> np.ndarray:
    """Keep a depth where at least two pairs agree (one pair: as is); 0 elsewhere."""
    if len(depths) == 1:
        return depths[0]
    stack = np.stack(depths)
    valid = stack > 0
    # median of the valid values per pixel: sort with the invalid ones last
    ordered = np.sort(np.where(valid, stack, np.inf), axis=0)
    n = valid.sum(axis=0)
    lo = np.take_along_axis(ordered, np.maximum(n - 1, 0)[None] // 2, axis=0)[0]
    hi = np.take_along_axis(ordered, (n // 2)[None], axis=0)[0]
    with np.errstate(invalid="ignore"):
        med = np.where(n > 0, 0.5 * (lo + hi), 0.0)
    agree = valid & (np.abs(stack - med[None]) <= rel_tol * med[None])
    n_agree = agree.sum(axis=0)
    mean = np.where(agree, stack, 0.0).sum(axis=0) / np.maximum(n_agree, 1)
    return np.where(n_agree >= 2, mean, 0.0).astype(np.float32)
