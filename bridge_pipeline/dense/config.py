"""The dense stage's configuration: one frozen dataclass, named presets.

The cloud-cleaning defaults stand in for the research report's two unnamed thresholds
(section 3.2: "points that did not have a specified density, *j*, were deleted" and
"points farther than *k* away [from the mean of x, y, z] were deleted"). The report gives
no values for *j* or *k*; the defaults here are stated in ``docs/dense.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Literal

from bridge_pipeline.core.config import HashedConfig

__all__ = [
    "CLOUD_CODE_VERSION",
    "CLOUD_FIELDS",
    "DENSE_CODE_VERSION",
    "DENSE_PRESETS",
    "DenseConfig",
]

Method = Literal["auto", "cpu", "cuda"]

# Bumped when a change of code changes what the stage writes: the dense stereo and fusion
# (dense_reconstruction), and the cleaning, georeferencing and previews of the cloud
# (georeferenced_cloud). Each goes into its own asset's code version.
DENSE_CODE_VERSION = "dense-4"  # 4: RANSAC planes found whatever the load
CLOUD_CODE_VERSION = "cloud-4"  # 4: cloud.las keeps every fused point, classified; LAZ

# The settings only georeferenced_cloud reads (cleaning and previews): a change of one of
# them re-runs the cloud and what follows, never dense stereo.
CLOUD_FIELDS = (
    "density_radius_m",
    "density_min_points",
    "distance_max_m",
    "distance_factor",
    "statistical_neighbours",
    "statistical_std_ratio",
    "ground_filter",
    "ground_band_m",
    "ground_min_fraction",
    "ground_min_clearance_m",
    "render_size_px",
)


@dataclasses.dataclass(frozen=True)
class DenseConfig(HashedConfig):
    """Settings of :func:`~bridge_pipeline.dense.run_dense` and ``clean_cloud``.

    Attributes
    ----------
    name : str
        Preset name, recorded with the artefact.
    method : {"auto", "cpu", "cuda"}
        Depth-map source. ``cpu``: semi-global matching (OpenCV ``StereoSGBM``) on
        rectified pairs; ``cuda``: COLMAP's ``patch_match_stereo`` (needs a CUDA build of
        pycolmap); ``auto``: ``cuda`` when ``pycolmap.has_cuda``, else ``cpu``.
    max_image_size_px : int
        Working resolution: images are undistorted and downscaled so that their longer
        side is at most this; depth maps have this size.
    num_neighbours : int
        Source images per reference image (one stereo pair each). With two or more, a
        depth is kept only where at least two pairs agree (``pair_consistency``).
    min_shared_points : int
        A neighbour must see at least this many of the reference image's sparse points.
    min_triangulation_angle_deg, max_triangulation_angle_deg : float
        Neighbours whose median triangulation angle over the shared sparse points lies
        outside this range are not used (too little parallax, or too different a view).
    best_triangulation_angle_deg : float
        Neighbour score = shared points x min(1, angle / best)^2; prefers a wide enough
        baseline among the images that overlap most.
    max_view_angle_deg : float
        A neighbour's optical axis must be within this angle of the reference's.
    min_baseline_axis_angle_deg : float
        The baseline must make at least this angle with the reference's optical axis
        (forward motion does not rectify).
    depth_margin : float
        Depth search range per image: the 1st to 99th percentile of its sparse points'
        depths, widened by this fraction on both sides.
    sgbm_block_size_px : int
        Matching window of the semi-global matcher (odd).
    sgbm_uniqueness_pct : int
        Uniqueness ratio (percent) of the semi-global matcher.
    sgbm_speckle_window_px : int
        Speckle filter of the matcher: disparity blobs smaller than this are removed (0:
        off; the pair and fusion checks remove most such blobs anyway).
    max_disparities_px : int
        Cap on the disparity search range of one pair (the cost grows with it).
    pair_consistency : float
        Relative depth difference within which two pairs must agree.
    planes : bool
        CPU method: after the semi-global depth maps, find the scene's bounded planes in
        them (:func:`~bridge_pipeline.dense.planes.detect_planes`) and sweep those planes
        in every view (:func:`~bridge_pipeline.dense.planes.plane_sweep_depth`); a pixel a
        plane explains takes the plane's depth and normal, the others keep the semi-global
        depth. Wide baselines foreshorten a face differently in two photos, which square
        matching windows do not survive; a plane's homography does.
    plane_voxel_gsd, plane_distance_gsd, plane_margin_gsd : float
        Plane detection, in ground sampling distances (median sparse-point depth / focal
        length at the working resolution): points thinned to one per voxel of this size,
        RANSAC inlier distance, margin around a patch's rectangle.
    plane_min_support : int
        A plane patch needs at least this many thinned points.
    max_planes : int
        At most this many plane patches (largest first).
    plane_window_px : int
        NCC window of the sweep (odd), at the scoring scale.
    plane_min_ncc : float
        A pixel takes its best plane only when that plane's score reaches this.
    plane_min_views : int
        A pixel's score for a plane is the mean NCC of its best this-many neighbours.
    plane_single_view_ncc : float or None
        Where a face is in the frame of the reference and only one neighbour (a third of
        what the sample flight sees is in two or three photos), a plane that fits that
        one neighbour at this NCC gives the depth; fusion still needs two depth maps to
        agree. ``None``: such pixels get no depth from the planes.
    plane_sparse_min_support : int
        Planes are also found in the sparse model's points (track length >= 3), which
        reach faces the matching missed entirely; a plane there needs this many points.
    plane_sparse_min_patch_support : int
        ... each of its patches this many (a plane that shows in several places, such as
        the bottoms of a row of girders, has a few points in each).
    plane_sparse_patch_gsd : float
        ... and a patch's points may be this far apart (GSD; sparse points are spaced
        widely).
    plane_iterations : int
        Rounds of plane detection and sweep; each round finds the planes again in the
        maps the previous one wrote, which reach further along each face.
    plane_num_neighbours : int
        Neighbours per image in the sweep. They are chosen like the semi-global ones
        (shared points, triangulation angle) but without the baseline condition: a plane's
        homography needs no rectification, so photos taken one behind the other (under
        the deck, along the axis) pair up too.
    plane_max_view_angle_deg : float
        A sweep neighbour's optical axis must be within this angle of the reference's.
    plane_interior_px : int
        A pixel keeps its plane only if all pixels within this radius (at the scoring
        scale) took the same plane: a window straddling a face's edge scores the edge and
        would otherwise extend the face past it.
    plane_score_scale : float
        Planes are scored on images resized by this factor (0.5: a quarter of the
        pixels); depths are then computed at full size from the winning plane.
    plane_ransac_sample : int
        Each plane's RANSAC runs on at most this many of the remaining points (its
        inliers are then counted over all of them).
    fusion_min_num_pixels : int
        A fused point needs at least this many consistent depth-map pixels (views).
    fusion_max_reproj_error_px : float
    fusion_max_depth_error : float
        Relative depth error of COLMAP's fusion.
    fusion_max_normal_error_deg : float
    density_radius_m : float or None
        Density filter (report's *j*): radius of the neighbourhood; ``None``: 10 x the
        median spacing of the fused points.
    density_min_points : int
        Density filter: points with fewer neighbours within ``density_radius_m`` are
        dropped (the report's *j*, expressed as a count in a ball).
    distance_max_m : float or None
        Distance filter (report's *k*): points farther than this from the centre (mean
        x, y, z of the points) are dropped. ``None``: ``distance_factor`` x the largest
        distance of a camera centre from that centre.
    distance_factor : float
    statistical_neighbours : int
        Statistical outlier filter: neighbours per point.
    statistical_std_ratio : float
        ... points whose mean neighbour distance exceeds mean + ratio x std are dropped.
    ground_filter : bool
        Only for a georeferenced model (z up, metres). Find the dominant near-horizontal
        plane below the structure (ground or water surface) and drop the points below it
        (reflections, noise) and on it.
    ground_band_m : float
        Thickness of the plane band that counts as "on" the ground.
    ground_min_fraction : float
        The plane must hold this share of the points to count as ground.
    ground_min_clearance_m : float
        ... and lie at least this far below the median height of the cloud.
    render_size_px : int
        Longer side of the rendered top and side views.
    num_threads : int
        Threads for OpenCV and COLMAP's undistortion (-1: all cores).
    fusion_num_threads : int
        Threads for COLMAP's fusion. 1 (the default) makes the same depth maps give the
        same cloud; with more, points are fused in another order on each run. Fusion on
        the sample used one core's time anyway (52.7 CPU s in 54.7 s wall).
    seed : int
        Random seed (plane fit).
    """

    name: str = "default"
    method: Method = "auto"
    max_image_size_px: int = 1600
    num_neighbours: int = 4
    min_shared_points: int = 15
    min_triangulation_angle_deg: float = 3.0
    max_triangulation_angle_deg: float = 45.0
    best_triangulation_angle_deg: float = 12.0
    max_view_angle_deg: float = 40.0
    min_baseline_axis_angle_deg: float = 50.0
    depth_margin: float = 0.2
    sgbm_block_size_px: int = 5
    sgbm_uniqueness_pct: int = 5
    sgbm_speckle_window_px: int = 0
    max_disparities_px: int = 256
    pair_consistency: float = 0.01
    planes: bool = True
    plane_voxel_gsd: float = 5.0
    plane_distance_gsd: float = 3.0
    plane_margin_gsd: float = 50.0
    plane_min_support: int = 100
    max_planes: int = 200
    plane_window_px: int = 7
    plane_min_ncc: float = 0.6
    plane_min_views: int = 2
    plane_single_view_ncc: float | None = 0.7
    plane_sparse_min_support: int = 30
    plane_sparse_min_patch_support: int = 5
    plane_sparse_patch_gsd: float = 100.0
    plane_iterations: int = 2
    plane_num_neighbours: int = 6
    plane_max_view_angle_deg: float = 60.0
    plane_score_scale: float = 0.5
    plane_interior_px: int = 1
    plane_ransac_sample: int = 8000
    fusion_min_num_pixels: int = 2
    fusion_max_reproj_error_px: float = 2.0
    fusion_max_depth_error: float = 0.01
    fusion_max_normal_error_deg: float = 20.0
    density_radius_m: float | None = None
    density_min_points: int = 8
    distance_max_m: float | None = None
    distance_factor: float = 1.2
    statistical_neighbours: int = 20
    statistical_std_ratio: float = 3.0
    ground_filter: bool = True
    ground_band_m: float = 0.15
    ground_min_fraction: float = 0.05
    ground_min_clearance_m: float = 1.5
    render_size_px: int = 1200
    num_threads: int = -1
    fusion_num_threads: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in ("auto", "cpu", "cuda"):
            raise ValueError(f"method must be auto, cpu or cuda, got {self.method!r}")
        if self.max_image_size_px < 64:
            raise ValueError(f"max_image_size_px must be >= 64, got {self.max_image_size_px}")
        if self.num_neighbours < 1:
            raise ValueError(f"num_neighbours must be >= 1, got {self.num_neighbours}")
        if self.sgbm_block_size_px < 1 or self.sgbm_block_size_px % 2 == 0:
            raise ValueError(f"sgbm_block_size_px must be odd, got {self.sgbm_block_size_px}")
        if not 0 < self.min_triangulation_angle_deg < self.max_triangulation_angle_deg:
            raise ValueError(
                "need 0 < min_triangulation_angle_deg < max_triangulation_angle_deg, got "
                f"{self.min_triangulation_angle_deg} and {self.max_triangulation_angle_deg}"
            )
        if self.plane_window_px < 3 or self.plane_window_px % 2 == 0:
            raise ValueError(f"plane_window_px must be odd and >= 3, got {self.plane_window_px}")
        if not 0.1 <= self.plane_score_scale <= 1.0:
            raise ValueError(f"plane_score_scale must be in [0.1, 1], got {self.plane_score_scale}")
        if not -1.0 < self.plane_min_ncc < 1.0:
            raise ValueError(f"plane_min_ncc must be in (-1, 1), got {self.plane_min_ncc}")
        single = self.plane_single_view_ncc
        if single is not None and not -1.0 < single < 1.0:
            raise ValueError(f"plane_single_view_ncc must be in (-1, 1) or None, got {single}")
        if self.max_disparities_px < 16:
            raise ValueError(f"max_disparities_px must be >= 16, got {self.max_disparities_px}")
        for field in (
            "pair_consistency",
            "depth_margin",
            "distance_factor",
            "ground_band_m",
            "plane_voxel_gsd",
            "plane_distance_gsd",
            "plane_margin_gsd",
        ):
            if not getattr(self, field) > 0:
                raise ValueError(f"{field} must be > 0, got {getattr(self, field)!r}")
        if self.plane_ransac_sample < 100:
            raise ValueError(f"plane_ransac_sample must be >= 100, got {self.plane_ransac_sample}")
        if not 3 <= self.plane_sparse_min_patch_support <= self.plane_sparse_min_support:
            raise ValueError(
                "plane_sparse_min_patch_support must be >= 3 and <= plane_sparse_min_support, "
                f"got {self.plane_sparse_min_patch_support}"
            )
        for field in ("density_radius_m", "distance_max_m"):
            value = getattr(self, field)
            if value is not None and not value > 0:
                raise ValueError(f"{field} must be > 0 or None, got {value!r}")

    def _part_hash(self, cloud: bool) -> str:
        d = self.to_dict()
        part = {k: v for k, v in d.items() if (k in CLOUD_FIELDS) == cloud and k != "name"}
        blob = json.dumps(part, sort_keys=True).encode("utf-8")
        return hashlib.sha256(blob).hexdigest()[: self.HASH_DIGITS]

    @property
    def stereo_hash(self) -> str:
        """Hash of the settings dense stereo and fusion read (all but :data:`CLOUD_FIELDS`
        and the preset's name)."""
        return self._part_hash(cloud=False)

    @property
    def cloud_hash(self) -> str:
        """Hash of the settings the cloud's cleaning and previews read
        (:data:`CLOUD_FIELDS`)."""
        return self._part_hash(cloud=True)


DENSE_PRESETS: dict[str, DenseConfig] = {
    # 1600 px working resolution, four stereo pairs and six sweep neighbours per image,
    # two rounds of planes.
    "default": DenseConfig(),
    # Previews and CI: 800 px, one pair per image (no pair check), two sweep neighbours,
    # one round of planes.
    "fast": DenseConfig(
        name="fast",
        max_image_size_px=800,
        num_neighbours=1,
        plane_num_neighbours=2,
        plane_iterations=1,
    ),
    # Sparse flights: more pairs and sweep neighbours, a third round of planes (slower).
    "complete": DenseConfig(
        name="complete", num_neighbours=6, plane_num_neighbours=8, plane_iterations=3
    ),
    # Finer clouds for crack mapping: 3200 px, three pairs.
    "fine": DenseConfig(name="fine", max_image_size_px=3200, num_neighbours=3),
}
