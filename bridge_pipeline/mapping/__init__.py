"""Defects in 3-D: lift each photo's defect masks onto the surface the camera sees,
merge the views of one defect and measure it in real units (m, mm, m2).

Pure domain code (no Dagster). ``run_mapping`` is the stage entry point.
"""

from bridge_pipeline.mapping.config import CODE_VERSION, MAPPING_PRESETS, MappingConfig
from bridge_pipeline.mapping.confirm import Support, confirm_defects
from bridge_pipeline.mapping.gauges import (
    GaugeError,
    WidthCalibration,
    calibrate_defects,
    fit_width_calibration,
    read_crack_gauges,
    widths_at_marks,
)
from bridge_pipeline.mapping.merge import MappedDefect, merge_observations
from bridge_pipeline.mapping.observe import Cloud, Observation, observe_image
from bridge_pipeline.mapping.project import (
    CameraView,
    FrontBuffer,
    fit_plane,
    front_buffer,
    lift_pixels,
    project_cloud,
    views_from_reconstruction,
)
from bridge_pipeline.mapping.stage import (
    DEFECTS3D_COLUMNS,
    MappingError,
    MappingResult,
    defects3d_table,
    load_cloud,
    read_candidates,
    read_defects3d,
    run_mapping,
)

__all__ = [
    "CODE_VERSION",
    "DEFECTS3D_COLUMNS",
    "MAPPING_PRESETS",
    "CameraView",
    "Cloud",
    "FrontBuffer",
    "GaugeError",
    "MappedDefect",
    "MappingConfig",
    "MappingError",
    "MappingResult",
    "Observation",
    "Support",
    "WidthCalibration",
    "calibrate_defects",
    "confirm_defects",
    "defects3d_table",
    "fit_plane",
    "fit_width_calibration",
    "front_buffer",
    "lift_pixels",
    "load_cloud",
    "merge_observations",
    "observe_image",
    "project_cloud",
    "read_candidates",
    "read_crack_gauges",
    "read_defects3d",
    "run_mapping",
    "views_from_reconstruction",
    "widths_at_marks",
]
