"""Configuration of the damage-cube stage: cube size, quantities, matching, growth.

A :class:`CubesConfig` is a frozen dataclass; its :attr:`~CubesConfig.hash` covers every
setting and :data:`CODE_VERSION` (bumped when a change of code changes the tables), so an
asset can use it as its code version and record it in the artefact metadata.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from bridge_pipeline.core.config import HashedConfig
from bridge_pipeline.core.layout import DefectsLayout, ImagesLayout, ReportLayout

__all__ = ["CODE_VERSION", "CUBES_PRESETS", "CubesConfig"]

# Bump when a change of code (not of parameters) changes the tables.
CODE_VERSION = "cubes-2"

# Where the damage-cube links point by default, relative to the inspection folder.
_IMAGE_DIR = ImagesLayout.relative().images_dir.as_posix()
_OVERLAY_DIR = DefectsLayout.relative().overlays_dir.as_posix()
_REPORT = ReportLayout.relative().index.as_posix()


@dataclasses.dataclass(frozen=True)
class CubesConfig(HashedConfig):
    """Everything that decides the damage cubes and the element condition record.

    Attributes
    ----------
    min_dim_length_m, min_dim_width_m, min_dim_depth_m : float
        Floors of the visualisation cube's size along u, v and the surface normal (m), so
        that a hairline crack still shows as a box. Depth is not measured from photos:
        every cube is ``min_dim_depth_m`` deep.
    crack_band_ft : float
        Width of the band a crack affects on an area ("sq ft") element: its quantity is
        its length (ft) times this (ft). A project convention, not an MBEI rule;
        inspectors may adjust the quantities.
    min_linear_ft : float
        Least quantity (ft) a defect affects on a linear ("ft") element.
    match_tolerance_m : float
        A previous polyline point within this 3-D distance (m, CRS) of the current
        polyline (or inside the current outline) counts as covered. It must absorb the
        georeferencing error between the two inspections.
    min_overlap : float
        Least share (0-1) of either polyline covered by the other for two defects with
        polylines to be matched.
    max_centre_distance_m : float
        Defects without a polyline (either side) match when their cube centres are this
        close (m, CRS).
    centre_weight_per_m : float
        Matching cost = (1 - overlap) + ``centre_weight_per_m`` x centre distance (m):
        the distance breaks ties between equally covered candidates.
    grown_length_fraction : float
        A matched crack has grown when its length increased by more than this fraction
        of the previous length.
    grown_width_mm : float
        ... or its max width by more than this (mm).
    grown_area_fraction : float
        A matched area defect has grown when its area increased by more than this
        fraction of the previous area. These are also the tolerances for a decrease: a
        defect with a measure smaller by more than its tolerance has not grown (a partial
        re-detection), whatever its other measures did.
    if_unmeasured : int
        Condition state of a crack with no measured width or a spall with no measured
        size (the reason string says so).
    image_dir : str
        Folder of the original photos relative to the inspection folder.
    default_image_ext : str
        Extension appended to a photo name missing from ``image_suffix``.
    overlay_dir : str
        Folder of the defect stage's overlays relative to the inspection folder (one
        ``<name>.jpg`` per photo).
    linked_report : str
        Path of the inspection report relative to the inspection folder.
    """

    min_dim_length_m: float = 0.05
    min_dim_width_m: float = 0.05
    min_dim_depth_m: float = 0.02
    crack_band_ft: float = 1.0
    min_linear_ft: float = 1.0
    match_tolerance_m: float = 0.10
    min_overlap: float = 0.5
    max_centre_distance_m: float = 0.25
    centre_weight_per_m: float = 0.1
    grown_length_fraction: float = 0.10
    grown_width_mm: float = 0.1
    grown_area_fraction: float = 0.10
    if_unmeasured: int = 2
    image_dir: str = _IMAGE_DIR
    default_image_ext: str = ".JPG"
    overlay_dir: str = _OVERLAY_DIR
    linked_report: str = _REPORT

    def __post_init__(self) -> None:
        for name in (
            "min_dim_length_m",
            "min_dim_width_m",
            "min_dim_depth_m",
            "crack_band_ft",
            "match_tolerance_m",
            "max_centre_distance_m",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "min_linear_ft",
            "centre_weight_per_m",
            "grown_length_fraction",
            "grown_width_mm",
            "grown_area_fraction",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 < self.min_overlap <= 1.0:
            raise ValueError(f"min_overlap must be in (0, 1], got {self.min_overlap}")
        if self.if_unmeasured not in (1, 2, 3):
            raise ValueError(f"if_unmeasured must be 1, 2 or 3, got {self.if_unmeasured}")

    def _hash_payload(self) -> Any:
        return {"code_version": CODE_VERSION, "config": self.to_dict()}


CUBES_PRESETS: dict[str, CubesConfig] = {
    # GCP- or RTK-grade georeferencing of both inspections (a few cm between them)
    "default": CubesConfig(),
    # survey-grade control: tighter matching and a finer growth tolerance
    "survey": CubesConfig(
        match_tolerance_m=0.03, max_centre_distance_m=0.10, grown_length_fraction=0.05
    ),
    # GPS-only georeferencing: the inspections may sit decimetres apart
    "gps_only": CubesConfig(match_tolerance_m=0.5, max_centre_distance_m=1.0, min_overlap=0.3),
}
