"""Stage assets, in the order the data flows."""

from bridge_pipeline.orchestration.assets.damage_cubes import damage_cubes
from bridge_pipeline.orchestration.assets.defect_masks import defect_masks
from bridge_pipeline.orchestration.assets.dense_reconstruction import dense_reconstruction
from bridge_pipeline.orchestration.assets.element_labels import element_labels
from bridge_pipeline.orchestration.assets.flight_images import flight_images
from bridge_pipeline.orchestration.assets.georeferenced_cloud import georeferenced_cloud
from bridge_pipeline.orchestration.assets.gis_layers import gis_layers
from bridge_pipeline.orchestration.assets.growth_diffs import growth_diffs
from bridge_pipeline.orchestration.assets.ifc_export import ifc_export
from bridge_pipeline.orchestration.assets.inspection_report import inspection_report
from bridge_pipeline.orchestration.assets.mapped_defects import mapped_defects
from bridge_pipeline.orchestration.assets.revit_csv import revit_csv
from bridge_pipeline.orchestration.assets.sparse_reconstruction import sparse_reconstruction

ALL_ASSETS = [
    flight_images,
    sparse_reconstruction,
    dense_reconstruction,
    georeferenced_cloud,
    element_labels,
    defect_masks,
    growth_diffs,
    mapped_defects,
    damage_cubes,
    ifc_export,
    revit_csv,
    gis_layers,
    inspection_report,
]

__all__ = [
    "ALL_ASSETS",
    "damage_cubes",
    "defect_masks",
    "dense_reconstruction",
    "element_labels",
    "flight_images",
    "georeferenced_cloud",
    "gis_layers",
    "growth_diffs",
    "ifc_export",
    "inspection_report",
    "mapped_defects",
    "revit_csv",
    "sparse_reconstruction",
]
