"""Dense stage, fusion: the depth maps fused across views into ``fused.ply`` (COLMAP, CPU).

A point is kept where at least ``fusion_min_num_pixels`` depth maps agree in position,
depth and normal (:func:`fuse`). The cloud is written under a temporary name and renamed
once it holds enough points; nothing temporary is left in the stage folder.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import pycolmap

from bridge_pipeline.core.layout import DenseLayout
from bridge_pipeline.dense.config import DenseConfig
from bridge_pipeline.dense.errors import DenseError
from bridge_pipeline.reconstruction.colmap import colmap_log

__all__ = ["MIN_FUSED_POINTS", "fuse"]

MIN_FUSED_POINTS = 100


def fuse(ws: DenseLayout, fused_list: Sequence[str], n_depth: int, config: DenseConfig) -> int:
    """Fuse the geometric depth maps of the workspace ``ws`` into ``ws.fused``.

    ``fused_list``: the images with a depth map (``stereo/fusion.cfg`` lists them);
    ``n_depth``: how many, for the message. Returns the number of fused points.

    Raises
    ------
    DenseError
        Fewer than :data:`MIN_FUSED_POINTS` points (``ws.fused`` is not written then).
    """
    fopts = pycolmap.StereoFusionOptions()
    fopts.num_threads = config.fusion_num_threads
    fopts.min_num_pixels = min(config.fusion_min_num_pixels, len(fused_list))
    fopts.max_reproj_error = config.fusion_max_reproj_error_px
    fopts.max_depth_error = config.fusion_max_depth_error
    fopts.max_normal_error = config.fusion_max_normal_error_deg
    fopts.max_image_size = config.max_image_size_px
    fused_tmp = ws.partial(ws.fused.name)
    with colmap_log(ws.log):
        pycolmap.stereo_fusion(
            fused_tmp,
            ws.dir,
            workspace_format="COLMAP",
            input_type="geometric",
            options=fopts,
            output_type="PLY",
        )
        n_points = _ply_vertex_count(fused_tmp)
    # COLMAP writes the points' visibility beside the PLY; nothing here reads it (meshing
    # would), and under the temporary name it would be left behind in the stage folder
    _visibility_file(fused_tmp).unlink(missing_ok=True)
    if n_points < MIN_FUSED_POINTS:
        raise DenseError(
            f"fusion kept {n_points} points from {n_depth} depth maps: the depth maps do not "
            "agree across views. Check the sparse model's poses and the image overlap; with "
            f"few images lower fusion_min_num_pixels (now {fopts.min_num_pixels})."
        )
    os.replace(fused_tmp, ws.fused)
    return n_points


def _visibility_file(ply: Path) -> Path:
    """Where ``pycolmap.stereo_fusion`` writes the visibility of the points of ``ply``
    (COLMAP's naming: the output path with ``.vis`` appended)."""
    return ply.with_name(ply.name + ".vis")


def _ply_vertex_count(path: Path) -> int:
    """The ``element vertex`` count of a PLY header; 0 for no file or no such line."""
    if not path.is_file():
        return 0
    with open(path, "rb") as fh:
        for raw in fh:
            line = raw.decode("ascii", "replace").strip()
            if line.startswith("element vertex"):
                return int(line.split()[-1])
            if line == "end_header":
                break
    return 0
