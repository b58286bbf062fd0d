"""Configuration of the growth stage: alignment, response difference and pairing.

A :class:`GrowthConfig` is a frozen dataclass; its :attr:`~GrowthConfig.hash` covers every
parameter and :data:`CODE_VERSION` (bumped when a change of code changes the results), so
an asset can use it as its code version and record it in the artefact metadata.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

from bridge_pipeline.core.config import HashedConfig

__all__ = ["ALIGNMENT_MODELS", "CODE_VERSION", "GROWTH_PRESETS", "RESPONSES", "GrowthConfig"]

# Bump when a change of code (not of parameters) changes masks or tables.
CODE_VERSION = "growth-2"

ALIGNMENT_MODELS = ("homography", "affine")
RESPONSES = ("mask", "probability", "blackhat")


@dataclasses.dataclass(frozen=True)
class GrowthConfig(HashedConfig):
    """Everything that decides the output of the growth stage.

    Attributes
    ----------
    alignment_model : {"homography", "affine"}
        Transform fitted from the previous photo to the current one. The research report
        (section 4.2) uses an affine transform; a homography is exact for a planar face
        seen by two pinhole cameras, which is what ``docs/growth.md`` measures.
    sift_features : int
        Most SIFT keypoints kept per photo (OpenCV ``nfeatures``).
    sift_contrast_threshold : float
        OpenCV SIFT ``contrastThreshold``; lower finds more keypoints on smooth concrete.
    max_side_px : int
        Photos are matched at most this large on their longer side (keypoints are scaled
        back to full resolution); 0 matches at full resolution.
    ratio : float
        Lowe's ratio test: keep a match when its distance is below ``ratio`` times the
        second best.
    ransac_px : float
        RANSAC inlier threshold (px, full resolution).
    min_inliers : int
        Fewer inliers than this: the pair is reported ``not_aligned``.
    max_residual_px : float
        Median inlier residual above this: the pair is reported ``not_aligned``.
    min_support_fraction : float
        The convex hull of the inliers must cover at least this fraction of the current
        photo, else the pair is reported ``not_aligned`` (a fit on a small patch does not
        say where the rest of the photo lies).
    max_planes : int
        Most transforms fitted per pair, one per planar face the photos share (sequential
        RANSAC on the matches the earlier ones leave unexplained); each pixel is compared
        under the one that aligns its block best. 1: a single transform for the photo.
    min_plane_support_fraction : float
        Inlier hull a further transform needs (fraction of the photo).
    ncc_block_px : int
        Side of the blocks in which the aligned photos are compared (px); 0 disables it.
    min_block_ncc : float
        Blocks whose zero-mean normalised cross-correlation between the current photo and
        the aligned previous photo is below this are excluded from the comparison (another
        surface than the fitted plane, occlusion, a moved shadow).
    response : {"mask", "probability", "blackhat"}
        What is differenced: ``mask`` the defect stage's masks; ``probability`` the default
        detector's crack probability (recomputed on both photos); ``blackhat`` the report's
        chain stopped after the black-hat transform (section 4.2, as written).
    previous_probability_gate : float
        With ``response="mask"``: previous-photo pixels whose crack probability (the
        default detector's) reaches this count as crack at the earlier date too, so a
        crack the detector missed then by a small margin is not reported as growth.
        0 disables it (and skips the probability map). The default 0.3 removed 44 % of
        the reported crack growth on the bench's close flight, none of it true growth
        (docs/growth.md).
    tolerance_px : int
        The aligned previous response is dilated by this radius (px) before it is
        subtracted: it absorbs the residual misalignment and the widening of an existing
        crack, which is not growth in length.
    blur_sigma_px : float
        Gaussian blur of the difference image (px), as in the report's chain; continuous
        responses only (a difference of binary masks is used as it is).
    threshold : float
        Difference (0-1 response units) above which a pixel is growth.
    require_current_defect : bool
        Keep growth only where the current defect mask is set (the pixel is a defect now).
    min_grown_area_px : int
        Connected growth pieces smaller than this are dropped (px, 8-connected).
    max_view_angle_deg : float
        Pairing: most angle between the two cameras' rays to the surface (degrees).
    min_overlap : float
        Pairing: least fraction of the current photo's surface footprint that the
        previous photo sees.
    max_scale_ratio : float
        Pairing: most ratio between the two cameras' distances to the surface.
    pairing_grid : tuple of int
        Cells (columns, rows) of the coarse grid on which footprints are compared.
    """

    HASH_DIGITS: ClassVar[int] = 16

    alignment_model: Literal["homography", "affine"] = "homography"
    sift_features: int = 8000
    sift_contrast_threshold: float = 0.02
    max_side_px: int = 0
    ratio: float = 0.8
    ransac_px: float = 2.0
    min_inliers: int = 40
    max_residual_px: float = 1.5
    min_support_fraction: float = 0.05
    max_planes: int = 4
    min_plane_support_fraction: float = 0.02
    ncc_block_px: int = 48
    min_block_ncc: float = 0.3
    response: Literal["mask", "probability", "blackhat"] = "mask"
    previous_probability_gate: float = 0.3
    tolerance_px: int = 3
    blur_sigma_px: float = 1.0
    threshold: float = 0.5
    require_current_defect: bool = True
    min_grown_area_px: int = 8
    max_view_angle_deg: float = 30.0
    min_overlap: float = 0.3
    max_scale_ratio: float = 2.0
    pairing_grid: tuple[int, int] = (32, 24)

    def __post_init__(self) -> None:
        if self.alignment_model not in ALIGNMENT_MODELS:
            raise ValueError(
                f"unknown alignment_model {self.alignment_model!r}; choose one of "
                f"{ALIGNMENT_MODELS}"
            )
        if self.response not in RESPONSES:
            raise ValueError(f"unknown response {self.response!r}; choose one of {RESPONSES}")
        if self.sift_features < 100:
            raise ValueError(f"sift_features must be >= 100, got {self.sift_features}")
        if not 0.0 < self.ratio < 1.0:
            raise ValueError(f"ratio must be in (0, 1), got {self.ratio}")
        for name in ("ransac_px", "max_residual_px", "max_scale_ratio"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_planes < 1:
            raise ValueError(f"max_planes must be >= 1, got {self.max_planes}")
        if not 0.0 <= self.min_plane_support_fraction <= 1.0:
            raise ValueError("min_plane_support_fraction must be in [0, 1]")
        if self.min_inliers < 4:
            raise ValueError(f"min_inliers must be >= 4, got {self.min_inliers}")
        if self.tolerance_px < 0 or self.min_grown_area_px < 0 or self.ncc_block_px < 0:
            raise ValueError("tolerance_px, min_grown_area_px and ncc_block_px must be >= 0")
        if self.blur_sigma_px < 0:
            raise ValueError(f"blur_sigma_px must be >= 0, got {self.blur_sigma_px}")
        if not 0.0 <= self.previous_probability_gate < 1.0:
            raise ValueError(
                f"previous_probability_gate must be in [0, 1), got {self.previous_probability_gate}"
            )
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"threshold must be in (0, 1), got {self.threshold}")
        if not 0.0 <= self.min_overlap <= 1.0 or not 0.0 <= self.min_support_fraction <= 1.0:
            raise ValueError("min_overlap and min_support_fraction must be in [0, 1]")
        if not 0.0 < self.max_view_angle_deg <= 180.0:
            raise ValueError(
                f"max_view_angle_deg must be in (0, 180], got {self.max_view_angle_deg}"
            )
        if len(self.pairing_grid) != 2 or min(self.pairing_grid) < 2:
            raise ValueError(f"pairing_grid must be two ints >= 2, got {self.pairing_grid}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["pairing_grid"] = list(self.pairing_grid)
        return d

    def _hash_payload(self) -> Any:
        # 16 hex digits over every parameter and CODE_VERSION
        return {"code_version": CODE_VERSION, "config": self.to_dict()}


GROWTH_PRESETS: dict[str, GrowthConfig] = {
    # the default: homography, differencing the defect stage's masks
    "default": GrowthConfig(),
    # the report's method as written: affine alignment, black-hat difference
    "report": GrowthConfig(alignment_model="affine", response="blackhat", threshold=0.2),
    # the default detector's probability map instead of its mask
    "probability": GrowthConfig(response="probability", threshold=0.3),
}
