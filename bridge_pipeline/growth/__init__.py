"""Crack growth between two inspections of a bridge (pure domain code, no dagster).

Implements the research report's section 4.2: a previous photo is aligned to a current
one with SIFT keypoints and a RANSAC-fitted transform (the report's affine, or a
homography), the detector responses are differenced, blurred, thresholded and outlined.
Photos are paired from the georeferenced camera poses of both inspections, not from file
names.

Entry points: :func:`run_growth` (the stage, called by the ``growth_diffs`` asset),
:func:`no_baseline_result` (the explicit result when there is no earlier inspection),
:func:`pair_images` (pairing alone), :func:`compare_pair` (one pair of arrays).
"""

from bridge_pipeline.growth.align import Alignment, align_images, sift_features, valid_region
from bridge_pipeline.growth.config import (
    ALIGNMENT_MODELS,
    CODE_VERSION,
    GROWTH_PRESETS,
    RESPONSES,
    GrowthConfig,
)
from bridge_pipeline.growth.difference import GrowthMap, growth_mask, skeleton_length_px
from bridge_pipeline.growth.pairing import GrowthError, ImagePair, pair_images, pair_models
from bridge_pipeline.growth.stage import (
    PAIR_SCHEMA,
    REGION_SCHEMA,
    STATUSES,
    GrowthResult,
    PairComparison,
    compare_pair,
    no_baseline_result,
    run_growth,
)

__all__ = [
    "ALIGNMENT_MODELS",
    "CODE_VERSION",
    "GROWTH_PRESETS",
    "PAIR_SCHEMA",
    "REGION_SCHEMA",
    "RESPONSES",
    "STATUSES",
    "Alignment",
    "GrowthConfig",
    "GrowthError",
    "GrowthMap",
    "GrowthResult",
    "ImagePair",
    "PairComparison",
    "align_images",
    "compare_pair",
    "growth_mask",
    "no_baseline_result",
    "pair_images",
    "pair_models",
    "run_growth",
    "sift_features",
    "skeleton_length_px",
    "valid_region",
]
