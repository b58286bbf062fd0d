"""Camera heights above the reconstructed ground against the drone's own height record.

DJI writes ``drone-dji:RelativeAltitude`` into every photo: the barometric height above
the take-off point, good to a few decimetres. Where a photo looks down, the ground it
sees is the sparse points near its image centre, and the camera's height above them can
be compared with that record. Where the take-off point is on the ground the photos see
(most mapping flights over flat land), the two agree in a right model. They disagree by a
ratio when the focal length is off: with the cameras placed by GPS, every depth scales
with the focal length (the focal/depth trade-off of near-parallel, near-nadir views). A
constant offset instead says the take-off point is above or below that ground, or the
GPS heights are biased.

:func:`compare_heights` makes the comparison (the ``heights_match_flight`` check reads
it); :func:`nadir_fraction` says how much of a flight looks straight down (the flights on
which the focal length cannot be self-calibrated reliably).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pycolmap

__all__ = ["HeightComparison", "compare_heights", "nadir_fraction", "off_nadir_deg"]

MAX_OFF_NADIR_DEG = 30.0  # photos that see the ground below them
CENTRE_FRACTION = 0.3  # the central part of the image whose points are "below"
MIN_POINTS = 10
MIN_IMAGES = 3


@dataclasses.dataclass(frozen=True)
class HeightComparison:
    """Heights above the reconstructed ground against ``RelativeAltitude`` (metres).

    Attributes
    ----------
    n_images : int
        Photos compared (looking within ``MAX_OFF_NADIR_DEG`` of straight down, with a
        height record and at least ``MIN_POINTS`` points near their centre).
    height_m : float or None
        Median camera height above the ground points below it.
    relative_altitude_m : float or None
        Median ``RelativeAltitude`` of the same photos.
    ratio : float or None
        Median over photos of ``RelativeAltitude / height``: 1 in a right model over
        ground at take-off height; the focal length is off by about this factor.
    difference_m : float or None
        Median of ``height - RelativeAltitude``.
    ground_spread_m : float or None
        Interquartile range of the ground heights below the photos (how flat the site
        is: the comparison assumes the take-off point is on that ground).
    reason : str
        Why nothing was compared (empty when ``n_images >= MIN_IMAGES``).
    """

    n_images: int
    height_m: float | None = None
    relative_altitude_m: float | None = None
    ratio: float | None = None
    difference_m: float | None = None
    ground_spread_m: float | None = None
    reason: str = ""

    @property
    def compared(self) -> bool:
        return self.n_images >= MIN_IMAGES and self.ratio is not None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in d.items()}


def off_nadir_deg(image: pycolmap.Image) -> float:
    """Angle between the optical axis and straight down (z up), degrees."""
    axis = image.cam_from_world().rotation.matrix()[2]  # the optical axis in world axes
    return math.degrees(math.acos(float(np.clip(-axis[2], -1.0, 1.0))))


def nadir_fraction(rec: pycolmap.Reconstruction, max_off_nadir_deg: float = 20.0) -> float:
    """Share of the registered photos looking within ``max_off_nadir_deg`` of straight
    down (the model must be levelled: z up)."""
    ids = list(rec.reg_image_ids())
    if not ids:
        return 0.0
    return sum(off_nadir_deg(rec.image(i)) <= max_off_nadir_deg for i in ids) / len(ids)


def _ground_below(rec: pycolmap.Reconstruction, image: pycolmap.Image) -> float | None:
    cam = rec.camera(image.camera_id)
    centre = np.array([cam.principal_point_x, cam.principal_point_y])
    radius = CENTRE_FRACTION * max(cam.width, cam.height) / 2
    zs = [
        rec.point3D(p.point3D_id).xyz[2]
        for p in image.points2D
        if p.has_point3D() and np.hypot(*(p.xy - centre)) <= radius
    ]
    return float(np.median(zs)) if len(zs) >= MIN_POINTS else None


def compare_heights(
    rec: pycolmap.Reconstruction, relative_altitude_m: Mapping[str, float]
) -> HeightComparison:
    """Compare the georeferenced, levelled model ``rec`` (z up, metres) with the height
    record ``relative_altitude_m`` (image name to metres above take-off)."""
    if not relative_altitude_m:
        return HeightComparison(0, reason="the photos carry no RelativeAltitude (DJI XMP)")
    heights, rels, grounds = [], [], []
    for image_id in rec.reg_image_ids():
        image = rec.image(image_id)
        rel = relative_altitude_m.get(image.name)
        if rel is None or not math.isfinite(rel) or rel <= 1.0:
            continue
        if off_nadir_deg(image) > MAX_OFF_NADIR_DEG:
            continue
        ground = _ground_below(rec, image)
        if ground is None:
            continue
        height = float(image.projection_center()[2]) - ground
        if height <= 0.5:
            continue
        heights.append(height)
        rels.append(float(rel))
        grounds.append(ground)
    n = len(heights)
    if n < MIN_IMAGES:
        return HeightComparison(
            n,
            reason=(
                f"{n} photo(s) look within {MAX_OFF_NADIR_DEG:g} deg of straight down with a "
                f"RelativeAltitude and ground points below them; {MIN_IMAGES} are needed"
            ),
        )
    h, r = np.array(heights), np.array(rels)
    q75, q25 = np.percentile(grounds, [75, 25])
    return HeightComparison(
        n,
        height_m=float(np.median(h)),
        relative_altitude_m=float(np.median(r)),
        ratio=float(np.median(r / h)),
        difference_m=float(np.median(h - r)),
        ground_spread_m=float(q75 - q25),
    )
