"""Stages 3 and 4: dense reconstruction on CPU (or CUDA) and the cleaned, georeferenced cloud.

Pure domain code (no Dagster). Entry points :func:`run_dense` (depth maps and fused
cloud) and :func:`clean_cloud` (filters, PLY / LAS / LAZ, renders). See ``docs/dense.md``.
"""

from bridge_pipeline.dense.cloud import (
    CloudResult,
    FilterStep,
    filter_cloud,
    point_classes,
    read_cloud_result,
    read_ply,
    render_view,
    surface_density_pts_per_m2,
    write_las,
)
from bridge_pipeline.dense.config import DENSE_PRESETS, DenseConfig
from bridge_pipeline.dense.depth import (
    PinholeView,
    depth_from_pair,
    normals_from_depth,
    read_colmap_array,
    write_colmap_array,
)
from bridge_pipeline.dense.errors import DenseError
from bridge_pipeline.dense.neighbours import Neighbour, select_neighbours
from bridge_pipeline.dense.result import DenseResult, read_dense_result
from bridge_pipeline.dense.stage import clean_cloud, run_dense

__all__ = [
    "DENSE_PRESETS",
    "CloudResult",
    "DenseConfig",
    "DenseError",
    "DenseResult",
    "FilterStep",
    "Neighbour",
    "PinholeView",
    "clean_cloud",
    "depth_from_pair",
    "filter_cloud",
    "normals_from_depth",
    "point_classes",
    "read_cloud_result",
    "read_colmap_array",
    "read_dense_result",
    "read_ply",
    "render_view",
    "run_dense",
    "select_neighbours",
    "surface_density_pts_per_m2",
    "write_colmap_array",
    "write_las",
]
