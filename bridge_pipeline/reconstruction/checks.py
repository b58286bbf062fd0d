"""Quality checks of a sparse reconstruction, as plain data (the asset checks wrap these)."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from bridge_pipeline.reconstruction.pipeline import SparseResult
from bridge_pipeline.reconstruction.refocus import MIN_NADIR_FRACTION

__all__ = ["CheckOutcome", "CheckThresholds", "assess", "assess_record_tilt"]

Severity = Literal["ERROR", "WARN"]


@dataclasses.dataclass(frozen=True)
class CheckOutcome:
    """One check.

    Attributes
    ----------
    name : str
        Stable identifier (use it as the asset check's name).
    passed : bool
    severity : {"ERROR", "WARN"}
        How bad a failure is: ``ERROR`` should block the downstream stages.
    description : str
        One sentence for a person, with the figures.
    metadata : dict
        The figures behind it (JSON-able).
    """

    name: str
    passed: bool
    severity: Severity
    description: str
    metadata: dict[str, Any]


@dataclasses.dataclass(frozen=True)
class CheckThresholds:
    """Limits of :func:`assess` (fractions of images, metres).

    ``warn_gps_rms_horizontal_m``: consumer (non-RTK) drone GPS is good to about 1-3 m
    horizontally, so a residual RMS above 5 m means bad fixes or a distorted model.
    ``error_gps_outlier_fraction``: when the model disagrees with the GPS by more than the
    RANSAC threshold (10 m) for this share of the images, the model itself is suspect
    (e.g. folded by repetitive structure matched to the wrong place), not a few fixes:
    phone GPS on OpenSfM's lund gave 1 outlier in 29 (3 %); folded synthetic models gave
    14 of 30 and 14 of 60.
    ``error_gps_track_step_m`` / ``error_gps_track_step_ratio``: a right model's GPS
    residual wanders along the flight by the receiver's short-term noise; a part of the
    model displaced from the rest steps it by the displacement. Measured (median of 3 fixes
    against the 3 before; noise: the median change between consecutive fixes): right
    models of 11 generated inspections step by 0.8-3.5 m (at most 5.6 x their noise); the
    real phone-GPS walk of OpenSfM's lund by 10.1 m, 3.3 x its 3.1 m noise; a generated
    model folded at two places (30 of 30 registered at 0.23 px, cameras 5.7 m from the
    true ones) by 13.0 m, 9.6 x its 1.35 m noise. A step fails when it is above both
    limits. The limits rest on one folded model: they catch that kind, not every kind.
    ``warn_focal_deviation``: the self-calibrated focal length against the EXIF/XMP prior;
    makers' nominal focal lengths are good to a few per cent, so more than 5 % means a
    wrong prior or a badly determined focal length (on a nadir-only flight focal length
    and depth trade off).
    ``warn_height_ratio`` / ``warn_height_difference_m``: camera heights above the
    reconstructed ground against ``RelativeAltitude``; depths scale with the focal length,
    so 5 % matches the focal limit; below 1 m the barometer and the ground estimate
    cannot tell.
    """

    error_registered_fraction: float = 0.80
    warn_registered_fraction: float = 0.95
    warn_gps_rms_horizontal_m: float = 5.0
    warn_gps_rms_vertical_m: float = 10.0
    warn_gps_outlier_fraction: float = 0.10
    error_gps_outlier_fraction: float = 0.20
    error_gps_track_step_m: float = 6.0
    error_gps_track_step_ratio: float = 6.0
    warn_gcp_rms_m: float = 0.10
    warn_tilt_uncertainty_deg: float = 1.0
    warn_focal_deviation: float = 0.05
    warn_height_ratio: float = 0.05
    warn_height_difference_m: float = 1.0


def _fmt(x: float | None, unit: str = "m", digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f} {unit}"


def _check_registered(result: SparseResult, th: CheckThresholds) -> CheckOutcome:
    """``registered_images``: the share of the images in the kept model."""
    frac = result.registered_fraction
    left = {}
    for item in result.left_out:
        left[item.reason] = left.get(item.reason, 0) + 1
    reg_meta = {
        "registered": result.n_registered,
        "images": result.n_images,
        "registered_pct": round(100 * frac, 1),
        "models": list(result.model_sizes),
        "left_out_by_reason": left,
    }
    text = f"{result.n_registered} of {result.n_images} images registered ({100 * frac:.1f} %)"
    if result.n_models > 1:
        text += f"; the images split into {result.n_models} models, the largest is kept"
    if frac < th.error_registered_fraction:
        return CheckOutcome(
            "registered_images",
            False,
            "ERROR",
            f"{text}: below {100 * th.error_registered_fraction:.0f} %; "
            "the model misses parts of the structure. Check overlap and image quality.",
            reg_meta,
        )
    if frac < th.warn_registered_fraction:
        return CheckOutcome(
            "registered_images",
            False,
            "WARN",
            f"{text}: below {100 * th.warn_registered_fraction:.0f} %.",
            reg_meta,
        )
    return CheckOutcome("registered_images", True, "ERROR", text, reg_meta)


def _check_georeferenced(result: SparseResult) -> CheckOutcome:
    """``georeferenced``: whether the model was put into a projected CRS."""
    geo_meta = {
        "georeferenced": result.georeferenced,
        "method": result.georeference_method,
        "epsg": result.epsg,
        "scale": result.scale,
        "images_with_gps": result.n_images_with_gps,
        "gcps_used": result.gcp_n_used,
    }
    if result.georeferenced:
        return CheckOutcome(
            "georeferenced",
            True,
            "ERROR",
            f"georeferenced in EPSG:{result.epsg} from {result.georeference_method}",
            geo_meta,
        )
    return CheckOutcome("georeferenced", False, "ERROR", result.message, geo_meta)


def _check_gps(result: SparseResult, th: CheckThresholds) -> CheckOutcome:
    """``gps_residual``: camera centres against their GPS fixes (metres)."""
    gps_meta = {
        "rms_horizontal_m": result.gps_rms_horizontal_m,
        "rms_vertical_m": result.gps_rms_vertical_m,
        "used": result.gps_n_used,
        "outliers": result.gps_n_outliers,
    }
    if result.gps_rms_horizontal_m is None:
        return CheckOutcome("gps_residual", True, "WARN", "no GPS residual (no GPS used)", gps_meta)
    n_all = result.gps_n_used + result.gps_n_outliers
    outlier_frac = result.gps_n_outliers / n_all if n_all else 0.0
    problems = []
    if result.gps_rms_horizontal_m > th.warn_gps_rms_horizontal_m:
        problems.append(
            f"horizontal RMS {_fmt(result.gps_rms_horizontal_m)} > "
            f"{th.warn_gps_rms_horizontal_m:g} m (consumer GPS noise is 1-3 m)"
        )
    if (result.gps_rms_vertical_m or 0.0) > th.warn_gps_rms_vertical_m:
        problems.append(
            f"vertical RMS {_fmt(result.gps_rms_vertical_m)} > {th.warn_gps_rms_vertical_m:g} m"
        )
    if outlier_frac > th.warn_gps_outlier_fraction:
        problems.append(f"{result.gps_n_outliers} of {n_all} GPS positions are outliers")
    desc = (
        f"GPS residual RMS horizontal {_fmt(result.gps_rms_horizontal_m)}, vertical "
        f"{_fmt(result.gps_rms_vertical_m)}, {result.gps_n_outliers} outliers"
    )
    severity: Severity = "WARN"
    if outlier_frac > th.error_gps_outlier_fraction:
        severity = "ERROR"
        desc += (
            f": the model disagrees with the GPS for {result.gps_n_outliers} of {n_all} "
            "images; the reconstruction is probably wrong (repetitive structure matched "
            "to the wrong place) or the GPS is broken. Inspect cameras_over_gps.png; "
            "add GCPs or refly with more overlap."
        )
    elif problems:
        desc += ": " + "; ".join(problems) + ". Check the GPS fixes or add GCPs."
    return CheckOutcome("gps_residual", not problems, severity, desc, gps_meta)


def _check_model_fits_gps(result: SparseResult, th: CheckThresholds) -> CheckOutcome:
    """``model_fits_gps``: whether a part of the model is displaced from the rest, as seen
    from the photos' own GPS track (metres)."""
    step, at, noise = result.gps_track_step_m, result.gps_track_step_at, result.gps_track_noise_m
    limit = max(th.error_gps_track_step_m, th.error_gps_track_step_ratio * (noise or 0.0))
    meta = {"track_step_m": step, "track_step_at": at, "track_noise_m": noise, "limit_m": limit}
    if step is None:
        return CheckOutcome(
            "model_fits_gps", True, "ERROR", "too few GPS positions to judge the model", meta
        )
    text = (
        f"along the flight the GPS residual shifts by at most {step:.1f} m (median of 3 "
        f"fixes against the 3 before{f', at {at}' if at else ''}); consecutive fixes differ "
        f"by {noise or 0.0:.1f} m (median)"
    )
    if step > limit:
        return CheckOutcome(
            "model_fits_gps",
            False,
            "ERROR",
            f"{text}: the shift is more than {limit:.1f} m "
            f"({th.error_gps_track_step_ratio:g} x that noise, and at least "
            f"{th.error_gps_track_step_m:g} m). Part of the model is displaced from the rest: "
            "it is probably folded (repetitive structure matched to the wrong place), so "
            "every position in the record would be wrong. Inspect cameras_over_gps.png; "
            "refly with more overlap or add GCPs (gcps.csv), then run the inspection again.",
            meta,
        )
    return CheckOutcome("model_fits_gps", True, "ERROR", text, meta)


def _check_gcp(result: SparseResult, th: CheckThresholds) -> CheckOutcome:
    """``gcp_residual``: ground control points against the model (metres)."""
    gcp_meta = {
        "given": result.gcp_n_given,
        "used": result.gcp_n_used,
        "rms_horizontal_m": result.gcp_rms_horizontal_m,
        "rms_vertical_m": result.gcp_rms_vertical_m,
        "max_check_error_m": result.gcp_max_check_error_m,
    }
    if result.gcp_n_given == 0:
        return CheckOutcome("gcp_residual", True, "WARN", "no ground control points", gcp_meta)
    worst = max(
        (v for v in (result.gcp_rms_horizontal_m, result.gcp_rms_vertical_m) if v is not None),
        default=None,
    )
    problems = []
    if result.gcp_n_used < result.gcp_n_given:
        problems.append(
            f"{result.gcp_n_given - result.gcp_n_used} of {result.gcp_n_given} GCPs could "
            "not be triangulated (see georeference.json)"
        )
    if worst is not None and worst > th.warn_gcp_rms_m:
        problems.append(f"GCP residual RMS {_fmt(worst, digits=3)} > {th.warn_gcp_rms_m:g} m")
    desc = (
        f"{result.gcp_n_used} GCPs used, residual RMS horizontal "
        f"{_fmt(result.gcp_rms_horizontal_m, digits=3)}, vertical "
        f"{_fmt(result.gcp_rms_vertical_m, digits=3)}, worst check-point error "
        f"{_fmt(result.gcp_max_check_error_m, digits=3)}"
    )
    if problems:
        desc += ": " + "; ".join(problems) + ". Check the GCP clicks and coordinates."
    return CheckOutcome("gcp_residual", not problems, "WARN", desc, gcp_meta)


def _check_control_geometry(result: SparseResult, th: CheckThresholds) -> CheckOutcome:
    """``control_geometry``: whether the control's spread pins the roll (metres, degrees)."""
    spread = result.control_spread_m
    tilt = result.tilt_uncertainty_deg
    geom_meta = {
        "control_spread_m": list(spread) if spread else None,
        "tilt_uncertainty_deg": tilt,
        "levelled_with_gimbal": bool((result.levelling or {}).get("applied")),
    }
    if not result.georeferenced or spread is None or tilt is None:
        return CheckOutcome("control_geometry", True, "WARN", "no control to judge", geom_meta)
    if tilt > th.warn_tilt_uncertainty_deg:
        kind = "GCPs" if result.gcp_n_used >= 3 else "GPS positions"
        return CheckOutcome(
            "control_geometry",
            False,
            "WARN",
            f"the {kind} lie nearly on a line (spread {spread[0]:.1f} m along it, "
            f"{spread[1]:.1f} m across): the model's roll about that line is uncertain by "
            f"about {tilt:.1f} deg (1 sigma). Fly a second pass at another height or offset, "
            "or add GCPs away from the line.",
            geom_meta,
        )
    lev = result.levelling or {}
    levelled = (
        f" (levelled with the gimbal angles of {lev.get('n_used')} photos: turned by "
        f"{lev.get('correction_deg', 0.0):.2f} deg; GPS alone "
        f"{lev.get('gps_tilt_uncertainty_deg', 0.0):.2f} deg)"
        if lev.get("applied")
        else ""
    )
    return CheckOutcome(
        "control_geometry",
        True,
        "WARN",
        f"control spread {spread[0]:.1f} x {spread[1]:.1f} x {spread[2]:.1f} m, "
        f"roll uncertainty {tilt:.2f} deg{levelled}",
        geom_meta,
    )


def _check_focal_prior(result: SparseResult, th: CheckThresholds) -> CheckOutcome:
    """``focal_matches_prior``: the calibrated focal length against the EXIF/XMP prior."""
    rows = [r for r in result.camera_priors if r.get("focal_deviation") is not None]
    meta = {"cameras": [dict(r) for r in result.camera_priors]}
    if not rows:
        return CheckOutcome(
            "focal_matches_prior",
            True,
            "WARN",
            "no focal-length prior to compare with (no EXIF focal length, XMP calibration "
            "or flight.json camera)",
            meta,
        )
    worst = max(rows, key=lambda r: abs(r["focal_deviation"]))
    dev = float(worst["focal_deviation"])
    text = (
        f"calibrated focal length {worst['focal_px']:.1f} px is {100 * dev:+.1f} % from the "
        f"prior {worst['prior_focal_px']:.1f} px ({worst['prior_detail']})"
    )
    if abs(dev) <= th.warn_focal_deviation:
        return CheckOutcome("focal_matches_prior", True, "WARN", text, meta)
    fc = result.focal_correction or {}
    h_ratio = (result.heights or {}).get("ratio")
    if fc.get("applied"):
        cause = (
            "the focal length was set from the camera heights (RelativeAltitude) of this "
            "nadir-only flight, so the EXIF focal length is probably wrong"
        )
    elif h_ratio is not None and abs(h_ratio - 1.0) <= 0.02:
        cause = (
            f"the camera heights agree with RelativeAltitude to {100 * abs(h_ratio - 1):.1f} "
            "%, so the calibrated value is probably right and the EXIF focal length wrong"
        )
    elif (fc.get("nadir_fraction") or 0.0) >= MIN_NADIR_FRACTION:
        cause = (
            "the photos all look straight down, where focal length and depth trade off and "
            "self-calibration is unreliable: every height and depth in the model may be off "
            "by the same share"
        )
    else:
        cause = "the EXIF focal length is wrong, or the camera was not calibrated well"
    return CheckOutcome(
        "focal_matches_prior",
        False,
        "WARN",
        f"{text}: more than {100 * th.warn_focal_deviation:g} %; {cause}. Give the "
        "camera's calibration in flight.json, fly some oblique photos, or add GCPs.",
        meta,
    )


def _check_heights(result: SparseResult, th: CheckThresholds) -> CheckOutcome:
    """``heights_match_flight``: camera heights above the reconstructed ground against the
    drone's RelativeAltitude (metres)."""
    h = result.heights or {}
    meta = dict(h)
    if h.get("ratio") is None:
        return CheckOutcome(
            "heights_match_flight",
            True,
            "WARN",
            "camera heights not compared: " + (h.get("reason") or "no height record"),
            meta,
        )
    ratio, diff = float(h["ratio"]), float(h["difference_m"])
    text = (
        f"{h['n_images']} downward photos sit {h['height_m']:.2f} m above the ground below "
        f"them (median); their RelativeAltitude says {h['relative_altitude_m']:.2f} m "
        f"({diff:+.2f} m, ratio {ratio:.3f}; ground heights spread {h['ground_spread_m']:.2f} m)"
    )
    if abs(diff) <= th.warn_height_difference_m or abs(ratio - 1.0) <= th.warn_height_ratio:
        return CheckOutcome("heights_match_flight", True, "WARN", text, meta)
    return CheckOutcome(
        "heights_match_flight",
        False,
        "WARN",
        f"{text}: they disagree by more than {100 * th.warn_height_ratio:g} % and "
        f"{th.warn_height_difference_m:g} m. Either the model's depths are off (a wrong focal "
        "length scales them; see focal_matches_prior), or the drone took off from ground at "
        "another height than the ground it photographed (then this check does not apply).",
        meta,
    )


def assess(
    result: SparseResult, thresholds: CheckThresholds = CheckThresholds()
) -> list[CheckOutcome]:
    """Which quality checks a reconstruction passes.

    Returns
    -------
    list of CheckOutcome
        ``registered_images`` (ERROR below 80 %, WARN below 95 %), ``georeferenced``
        (ERROR without georeference), ``gps_residual`` (WARN above 5 m horizontal RMS,
        10 m vertical, or 10 % outliers; ERROR above 20 % outliers), ``model_fits_gps``
        (ERROR when the GPS residual steps along the flight by more than 6 m and 6 x the
        flight's fix-to-fix noise: a part of the model displaced from the rest),
        ``gcp_residual``
        (WARN above 0.10 m RMS),
        ``control_geometry`` (WARN when the control lies so nearly on a line that the
        roll about it is uncertain by more than 1 deg), ``focal_matches_prior`` (WARN
        when the calibrated focal length is more than 5 % from the EXIF/XMP prior),
        ``heights_match_flight`` (WARN when the camera heights above the reconstructed
        ground and RelativeAltitude differ by more than 5 % and 1 m).
    """
    th = thresholds
    return [
        _check_registered(result, th),
        _check_georeferenced(result),
        _check_gps(result, th),
        _check_model_fits_gps(result, th),
        _check_gcp(result, th),
        _check_control_geometry(result, th),
        _check_focal_prior(result, th),
        _check_heights(result, th),
    ]


def assess_record_tilt(
    result: SparseResult, thresholds: CheckThresholds = CheckThresholds()
) -> CheckOutcome:
    """``record_tilt_known``: whether the model's vertical is fixed well enough for a
    damage record (ERROR above ``warn_tilt_uncertainty_deg``, 1 deg).

    The cloud can be used tilted (it is flagged by ``control_geometry``), but the record
    cannot: element faces, heights, "soffit" and "pier" and every defect's place on them
    follow the vertical. Gimbal angles, GCPs or control spread over the site fix it."""
    tilt = result.tilt_uncertainty_deg
    limit = thresholds.warn_tilt_uncertainty_deg
    lev = result.levelling or {}
    meta = {
        "tilt_uncertainty_deg": tilt,
        "limit_deg": limit,
        "levelled_with_gimbal": bool(lev.get("applied")),
        "gcps_used": result.gcp_n_used,
    }
    if not result.georeferenced or tilt is None:
        return CheckOutcome(
            "record_tilt_known", True, "ERROR", "no georeference: judged by the sparse checks", meta
        )
    text = f"the model's vertical is uncertain by {tilt:.2f} deg (1 sigma)"
    if tilt <= limit:
        return CheckOutcome("record_tilt_known", True, "ERROR", text, meta)
    why = (
        "the photos carry no gimbal angles to level it with"
        if not lev.get("n_images")
        else f"levelling with the gimbal did not fix it ({lev.get('reason') or 'too uncertain'})"
    )
    return CheckOutcome(
        "record_tilt_known",
        False,
        "ERROR",
        f"{text}: more than {limit:g} deg, and {why}; the GPS alone cannot fix the tilt of "
        f"a flight this short or straight. The cloud is kept; the damage record (elements, "
        "defects in 3-D, cubes, exports) is not made, since every face and height in it "
        "would lean. Add GCPs (gcps.csv) or fly with a gimbal that records its angles, "
        "then run the inspection again.",
        meta,
    )
