"""Nadir-only flights: the focal length from the drone's height record.

On a flight whose photos all look straight down, focal length and depth trade off: with
the cameras placed by GPS, a model whose focal length is k times too long has every depth
k times too long, and bundle adjustment cannot tell them apart (a flat site has nothing
that breaks the tie). Photogrammetry tools answer this with a prior: OpenSfM/ODM keep
the EXIF focal length as a prior of small spread in bundle adjustment; Pix4D and
Metashape fix it to the EXIF value unless told otherwise. COLMAP has no soft prior on
intrinsics, so the stage does this instead:

1. self-calibrate as usual, from the EXIF prior (:mod:`.priors`);
2. when at least ``MIN_NADIR_FRACTION`` of the registered photos look within 20 deg of
   straight down, the model has one camera that ``flight.json`` does not fix, and the
   photos carry DJI's ``RelativeAltitude``: compare the camera heights above the
   reconstructed ground with it (:func:`~.heights.compare_heights`);
3. when they disagree by a ratio between ``MIN_CORRECTION`` and ``MAX_CORRECTION``, set
   the focal length to ``ratio`` times the self-calibrated one, keep it fixed, and map
   again from the same matches (then georeference again).

This assumes the drone took off from ground at the height of the ground it photographs
(the check ``heights_match_flight`` reports the heights either way, so a take-off from a
roof shows). Without ``RelativeAltitude`` the self-calibrated focal length stands and
``focal_matches_prior`` says how far it is from the EXIF value.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import pycolmap

from bridge_pipeline.reconstruction.camera import KnownCamera
from bridge_pipeline.reconstruction.heights import HeightComparison, nadir_fraction

__all__ = ["MIN_NADIR_FRACTION", "FocalCorrection", "plan_focal_correction"]

MIN_NADIR_FRACTION = 0.9
MIN_CORRECTION = 0.01  # below this the heights agree as well as they can be measured
MAX_CORRECTION = 0.20  # beyond this the take-off point is not on the photographed ground


@dataclasses.dataclass(frozen=True)
class FocalCorrection:
    """What the stage did about the focal/depth trade-off of a nadir-only flight.

    Attributes
    ----------
    applied : bool
    reason : str
        Why it was (or was not) applied, for a person.
    nadir_fraction : float
        Share of the photos looking within 20 deg of straight down.
    ratio : float or None
        ``RelativeAltitude`` over the reconstructed height (before the correction).
    focal_before_px, focal_after_px : float or None
    camera : KnownCamera or None
        The corrected camera to map again with (fixed), when applied.
    """

    applied: bool
    reason: str
    nadir_fraction: float
    ratio: float | None = None
    focal_before_px: float | None = None
    focal_after_px: float | None = None
    camera: KnownCamera | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("camera")
        return d


def plan_focal_correction(
    rec: pycolmap.Reconstruction,
    heights: HeightComparison,
    known: KnownCamera | None,
) -> FocalCorrection:
    """Whether (and to what) to correct the focal length of the georeferenced ``rec``."""
    frac = nadir_fraction(rec)
    if frac < MIN_NADIR_FRACTION:
        return FocalCorrection(
            False,
            f"{100 * frac:.0f} % of the photos look straight down (< "
            f"{100 * MIN_NADIR_FRACTION:.0f} %): oblique views fix the focal length",
            frac,
        )
    if known is not None and known.fixed:
        return FocalCorrection(False, "flight.json fixes the calibration", frac)
    if rec.num_cameras() != 1:
        return FocalCorrection(
            False, f"{rec.num_cameras()} cameras: corrected one at a time only", frac
        )
    if not heights.compared:
        return FocalCorrection(False, f"no height record to correct from: {heights.reason}", frac)
    cam = next(iter(rec.cameras.values()))
    f = float(cam.mean_focal_length())
    ratio = float(heights.ratio)
    off = abs(ratio - 1.0)
    base = dict(nadir_fraction=frac, ratio=ratio, focal_before_px=f)
    if off < MIN_CORRECTION:
        return FocalCorrection(
            False, f"heights agree with RelativeAltitude to {100 * off:.1f} %", **base
        )
    if off > MAX_CORRECTION:
        return FocalCorrection(
            False,
            f"heights differ from RelativeAltitude by {100 * off:.0f} % (> "
            f"{100 * MAX_CORRECTION:.0f} %): the take-off point is not on the photographed "
            "ground, or the record is wrong; the focal length is left as calibrated",
            **base,
        )
    params = [float(p) for p in cam.params]
    for idx in cam.focal_length_idxs():
        params[idx] *= ratio
    new_f = f * ratio
    return FocalCorrection(
        True,
        f"nadir-only flight: camera heights were {100 * (1 / ratio - 1):+.1f} % of "
        f"RelativeAltitude, so the focal length {f:.1f} px became {new_f:.1f} px (fixed)",
        focal_after_px=new_f,
        camera=KnownCamera(
            model=str(cam.model_name),
            params=tuple(params),
            width_px=int(cam.width),
            height_px=int(cam.height),
            fixed=True,
        ),
        **base,
    )
