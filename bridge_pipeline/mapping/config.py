"""Configuration of the mapping stage: visibility, plane fits, merging across photos.

A :class:`MappingConfig` is a frozen dataclass; its :attr:`~MappingConfig.hash` covers every
parameter and :data:`CODE_VERSION`, so the asset uses it in its code version and records it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

from bridge_pipeline.core.config import HashedConfig

__all__ = ["CODE_VERSION", "MAPPING_METHODS", "MAPPING_PRESETS", "MappingConfig"]

# Bump when a change of code (not of parameters) changes the mapped defects.
CODE_VERSION = "mapping-13"

MAPPING_METHODS = ("zbuffer", "nearest")


@dataclasses.dataclass(frozen=True)
class MappingConfig(HashedConfig):
    """Everything that decides where a defect lands in 3-D and what it measures.

    Attributes
    ----------
    method : {"zbuffer", "nearest"}
        ``zbuffer``: project the cloud, keep per cell of ``cell_px`` pixels only the points
        on the surface nearest the camera (a hole in that surface smaller than
        ``occlusion_cells`` cells is filled by its neighbours, so hidden points never show
        through it), fit the surface plane under each defect and intersect each defect
        pixel's ray with it. ``nearest``: the research report's method (section 4.3.2):
        each defect pixel takes the nearest projected point, visible or not. Kept for
        comparison; it lets a surface hidden behind another take its defects.
    cell_px : int
        Side of a visibility cell (px of the photo). 0 chooses it from the cloud's spacing
        as seen in the photo (about two points per cell).
    occlusion_cells : int
        Widest hole in a near surface's cloud that hidden points cannot show through
        (cells, odd); half of it is the farthest a point hides what lies behind it (each
        point hides out to 1.5 point spacings at its own depth, at least one cell, at
        most this; :func:`~bridge_pipeline.mapping.project.hidden_cells`).
    reach_past_silhouettes : bool
        Whether a near surface's points also hide what lies beside its outermost points,
        out to their reach (True), or only fill the gaps between its points (False: the
        z-buffer's depth is opened, not eroded, so a far surface stays visible right up
        to a near one's silhouette).
    depth_tolerance_rel, depth_tolerance_m : float
        A point is hidden by a nearer one when it is deeper by more than ``rel * depth +
        m``.
    plane_margin_px : int
        Cells within this margin around a defect's box supply the points of its plane.
    min_plane_points : int
        Fewer front points around a defect than this: the defect is not mapped (reported
        as ``no_surface``).
    plane_inlier_m : float
        RANSAC inlier distance for the defect's plane (m); also scaled up with depth.
    ransac_iterations : int
    max_incidence_deg : float
        A photo that sees the defect's surface more obliquely than this (angle between
        the ray and the surface normal) does not map it: along such a surface one pixel
        spans a long way and a small error in the plane moves the defect by metres.
    merge_distance_m : float
        Two observations of the same type on the same element are one defect when their
        3-D samples come closer than this.
    merge_cell_mm : float
        Smallest cell on the crack's plane in which lifted skeleton points are averaged
        before the centre line of a crack longer than every photo is measured (mm); at
        least four times the photo's GSD is used.
    width_method : {"mask", "photometric"}
        ``mask``: crack width from the defect mask (twice the distance to its edge, whole
        pixels, as the defect stage measures it). ``photometric``: from the darkening
        across the crack in the photo (:mod:`bridge_pipeline.defects.widths`), below a
        pixel; it reads the crack as photographed, edge shadow and spalling included.
    dark_ratio : float
        Inside-to-beside brightness of an open crack, for photometric widths of cracks
        too thin to show their inside (:mod:`bridge_pipeline.defects.widths`).
    photometric_margin_px : float
        Photometric widths sum the darkening out to this many pixels past the edge of the
        crack's mask on each side. Each pixel more adds its texture and sensor noise, and
        the darkening of whatever lies beside the crack, to the width; a blur wider than
        the margin puts part of the crack's darkening outside it (with 1 px, a 1 px crack
        with a 2 px mask reads 3 % thin under a 0.8 px blur, 15 % under 1.2 px), which
        site readings calibrate away.
    width_window_mm : float
        Crack widths are taken as the running median along the crack over this length on
        the surface (at least 5 pixels) before the maximum is taken, about the span a
        comparator card is read over: a junction, a stain or a pore under a few pixels
        does not make the maximum.
    max_width_quantile : float
        The reported maximum width is this quantile of the averaged widths along the
        crack (1.0: the largest).
    border_px : int
        An observation within this many pixels of the photo's edge is ``truncated``: it is
        used for position but not for length or area when a complete view exists.
    confirm_min_views : int
        A defect enters the record only when at least this many photos detect it
        (:mod:`bridge_pipeline.mapping.confirm`); the others are candidates. 1 turns the
        confirmation off.
    confirm_min_share : float
        ... and when those are at least this share of the photos that see its spot at
        adequate resolution.
    confirm_min_width_gsd : float
        A photo resolves a crack when the crack's widest point spans at least this many
        of its pixels (the ground sampling distance on the spot).
    confirm_min_area_px : float
        A photo resolves an area defect when the defect covers at least this many pixels.
    confirm_radius_mm : float
        A photo's mask marks a defect when it has a defect pixel this close (on the
        surface, at least 3 px) to enough of the defect's projected samples.
    confirm_mask_share : float
        The share of the projected samples that must have a marked pixel that close.
    confirm_on_element : bool
        When the cloud is labelled (``element_labels``), a defect on no bridge element
        (terrain, vegetation, or a part of the bridge the labelling left out) is a
        candidate, not part of the record; with no bridge found, every defect is.
    """

    method: Literal["zbuffer", "nearest"] = "zbuffer"
    cell_px: int = 0
    occlusion_cells: int = 9
    reach_past_silhouettes: bool = False
    depth_tolerance_rel: float = 0.02
    depth_tolerance_m: float = 0.03
    plane_margin_px: int = 32
    min_plane_points: int = 8
    plane_inlier_m: float = 0.01
    ransac_iterations: int = 48
    max_incidence_deg: float = 75.0
    merge_distance_m: float = 0.03
    merge_cell_mm: float = 20.0
    width_method: Literal["mask", "photometric"] = "mask"
    dark_ratio: float = 0.2
    photometric_margin_px: float = 1.0
    width_window_mm: float = 10.0
    max_width_quantile: float = 0.95
    border_px: int = 3
    confirm_min_views: int = 2
    confirm_min_share: float = 0.5
    confirm_min_width_gsd: float = 0.5
    confirm_min_area_px: float = 64.0
    confirm_radius_mm: float = 30.0
    confirm_mask_share: float = 0.3
    confirm_on_element: bool = True

    HASH_DIGITS: ClassVar[int] = 16

    def __post_init__(self) -> None:
        if self.method not in MAPPING_METHODS:
            raise ValueError(f"method must be one of {MAPPING_METHODS}, got {self.method!r}")
        if self.cell_px < 0:
            raise ValueError(f"cell_px must be >= 0 (0 = automatic), got {self.cell_px}")
        if self.occlusion_cells < 1 or self.occlusion_cells % 2 == 0:
            raise ValueError(f"occlusion_cells must be odd and >= 1, got {self.occlusion_cells}")
        for name in (
            "depth_tolerance_rel",
            "depth_tolerance_m",
            "plane_inlier_m",
            "merge_distance_m",
            "merge_cell_mm",
            "width_window_mm",
            "photometric_margin_px",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.confirm_min_views < 1:
            raise ValueError(f"confirm_min_views must be >= 1, got {self.confirm_min_views}")
        for name in ("confirm_min_share", "confirm_mask_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("confirm_min_width_gsd", "confirm_min_area_px", "confirm_radius_mm"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.width_method not in ("mask", "photometric"):
            raise ValueError(
                f"width_method must be 'mask' or 'photometric', got {self.width_method!r}"
            )
        if not 0.0 <= self.dark_ratio < 1.0:
            raise ValueError(f"dark_ratio must be in [0, 1), got {self.dark_ratio}")
        if not 0.5 <= self.max_width_quantile <= 1.0:
            raise ValueError(
                f"max_width_quantile must be in [0.5, 1], got {self.max_width_quantile}"
            )
        if self.min_plane_points < 3:
            raise ValueError(f"min_plane_points must be >= 3, got {self.min_plane_points}")
        if not 0.0 < self.max_incidence_deg <= 90.0:
            raise ValueError(f"max_incidence_deg must be in (0, 90], got {self.max_incidence_deg}")
        if self.ransac_iterations < 1:
            raise ValueError(f"ransac_iterations must be >= 1, got {self.ransac_iterations}")

    def _hash_payload(self) -> Any:
        return {"code_version": CODE_VERSION, **self.to_dict()}


MAPPING_PRESETS: dict[str, MappingConfig] = {
    "default": MappingConfig(),
    # The report's nearest-projected-point method, for comparison.
    "report": MappingConfig(method="nearest"),
    # Sub-pixel crack widths read from the photos (reads the photos: slower).
    "photometric": MappingConfig(width_method="photometric"),
}
