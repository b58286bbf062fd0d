"""Stage assets, in the order the data flows."""

from bridge_pipeline.orchestration.assets.defect_masks import defect_masks
from bridge_pipeline.orchestration.assets.dense_reconstruction import (
    dense_reconstruction,
    georeferenced_cloud,
)
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.growth_diffs import growth_diffs
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction

ALL_ASSETS = [
    flight_images,
    sparse_reconstruction,
    dense_reconstruction,
    georeferenced_cloud,
    element_labels,
    defect_masks,
    growth_diffs,
]

__all__ = [
    "ALL_ASSETS",
    "defect_masks",
    "dense_reconstruction",
    "element_labels",
    "flight_images",
    "georeferenced_cloud",
    "growth_diffs",
    "sparse_reconstruction",
]
