import dataclasses

import pytest

from bridge_pipeline.reconstruction import LeftOutImage, SparseResult, assess
from bridge_pipeline.reconstruction.pipeline import NOT_GEOREFERENCED
from bridge_pipeline_tests.reconstruction.results import make_result


def by_name(result):
    return {c.name: c for c in assess(result)}


def test_good_flight_passes_everything():
    checks = by_name(make_result())
    assert set(checks) == {
        "registered_images",
        "georeferenced",
        "gps_residual",
        "model_fits_gps",
        "gcp_residual",
        "control_geometry",
        "focal_matches_prior",
        "heights_match_flight",
    }
    assert all(c.passed for c in checks.values()), [c.description for c in checks.values()]


@pytest.mark.parametrize(
    "n_reg, passed, severity",
    [
        (100, True, None),
        (95, True, None),
        (94, False, "WARN"),
        (80, False, "WARN"),
        (79, False, "ERROR"),
    ],
)
def test_registered_fraction_thresholds(n_reg, passed, severity):
    left = tuple(LeftOutImage(f"{i}.jpg", "no_verified_match", "x") for i in range(100 - n_reg))
    c = by_name(make_result(n_registered=n_reg, left_out=left))["registered_images"]
    assert c.passed is passed
    if not passed:
        assert c.severity == severity
        assert f"{n_reg} of 100" in c.description
        assert c.metadata["left_out_by_reason"] == {"no_verified_match": 100 - n_reg}


def test_split_models_are_named():
    c = by_name(make_result(n_registered=60, model_sizes=(60, 40)))["registered_images"]
    assert not c.passed and c.severity == "ERROR" and "split into 2 models" in c.description


def test_no_gps_no_gcps_is_a_blocking_error_said_plainly():
    r = make_result(
        georeferenced=False,
        georeference_method="none",
        message=NOT_GEOREFERENCED,
        epsg=None,
        scale=None,
        n_images_with_gps=0,
        gps_n_used=0,
        gps_n_outliers=0,
        gps_rms_horizontal_m=None,
        gps_rms_vertical_m=None,
        control_spread_m=None,
    )
    checks = by_name(r)
    geo = checks["georeferenced"]
    assert not geo.passed and geo.severity == "ERROR"
    assert "cannot be placed" in geo.description and "scaled" in geo.description
    assert checks["gps_residual"].passed  # nothing to judge


def test_gps_residual_far_above_consumer_noise_warns():
    c = by_name(make_result(gps_rms_horizontal_m=8.2))["gps_residual"]
    assert not c.passed and c.severity == "WARN" and "8.20 m" in c.description
    some_outliers = by_name(make_result(gps_n_used=85, gps_n_outliers=15))["gps_residual"]
    assert not some_outliers.passed and "15 of 100" in some_outliers.description
    assert some_outliers.severity == "WARN"


def test_model_that_disagrees_with_most_gps_is_an_error():
    """Measured on synthetic flights whose repeated textures folded the model."""
    for used, outliers in ((16, 14), (46, 14)):
        c = by_name(make_result(gps_n_used=used, gps_n_outliers=outliers))["gps_residual"]
        assert not c.passed and c.severity == "ERROR" and "probably wrong" in c.description


def test_gcp_residual_and_untriangulated_gcps_warn():
    ok = make_result(
        gcp_n_given=4,
        gcp_n_used=4,
        gcp_rms_horizontal_m=0.02,
        gcp_rms_vertical_m=0.03,
        gcp_max_check_error_m=0.05,
        georeference_method="gps+gcps",
    )
    assert by_name(ok)["gcp_residual"].passed
    bad = dataclasses.replace(ok, gcp_rms_vertical_m=0.4, gcp_n_used=3)
    c = by_name(bad)["gcp_residual"]
    assert not c.passed and "1 of 4 GCPs" in c.description and "0.400 m" in c.description


def test_gps_on_a_line_warns():
    """Lund's street: 55.7 m along, 3.4 m across, 4.2 m GPS noise (measured)."""
    line = make_result(control_spread_m=(55.7, 3.4, 1.9), tilt_uncertainty_deg=14.0)
    c = by_name(line)["control_geometry"]
    assert not c.passed and c.severity == "WARN" and "line" in c.description
    assert "14.0 deg" in c.description
    fixed = dataclasses.replace(line, tilt_uncertainty_deg=0.2)
    assert by_name(fixed)["control_geometry"].passed


def test_result_round_trips_through_json():
    r = make_result(left_out=(LeftOutImage("a.jpg", "smaller_model", "x"),), model_sizes=(9, 3))
    back = SparseResult.from_dict(r.to_dict())
    assert back == r
    assert back.registered_fraction == 1.0 and back.n_models == 2


@pytest.mark.parametrize(
    "step, noise, passed",
    [
        (None, None, True),
        (3.5, 0.6, True),  # a right model's under-deck wander
        (6.0, 0.5, True),
        (6.1, 0.5, False),  # 6 m and 12 x its noise
        (13.0, 1.35, False),  # the folded model the limits were set on
        (10.1, 3.1, True),  # a real phone GPS track of a right model: noisy, not folded
        (19.0, 3.1, False),
    ],
)
def test_a_model_displaced_along_its_own_gps_track_is_a_blocking_error(step, noise, passed):
    c = by_name(
        make_result(
            gps_track_step_m=step, gps_track_noise_m=noise, gps_track_step_at="DJI_0009.JPG"
        )
    )["model_fits_gps"]
    assert c.passed is passed and c.severity == "ERROR"
    assert c.metadata["track_step_m"] == step
    if not passed:
        assert "folded" in c.description and "DJI_0009.JPG" in c.description
        assert "GCPs" in c.description  # what to do about it


def _prior_row(focal, prior, source="exif_focal_plane"):
    return {
        "camera_id": 1,
        "focal_px": focal,
        "prior_focal_px": prior,
        "prior_source": source,
        "prior_detail": "EXIF FocalLength 3.61 mm x FocalPlaneXResolution",
        "focal_deviation": focal / prior - 1.0,
    }


@pytest.mark.parametrize(
    "focal, passed", [(2340.0, True), (2450.0, True), (2460.0, False), (2786.0, False)]
)
def test_a_focal_length_far_from_the_exif_prior_is_flagged(focal, passed):
    c = by_name(make_result(camera_priors=(_prior_row(focal, 2340.0),)))["focal_matches_prior"]
    assert c.passed is passed and c.severity == "WARN"
    assert "2340.0 px" in c.description
    if not passed:
        assert "flight.json" in c.description  # what to do about it


def test_the_focal_warning_names_the_nadir_trade_off():
    c = by_name(
        make_result(
            camera_priors=(_prior_row(2786.0, 2340.0),),
            focal_correction={"applied": False, "nadir_fraction": 1.0, "reason": "no record"},
        )
    )["focal_matches_prior"]
    assert not c.passed and "trade off" in c.description


def test_no_prior_is_no_failure():
    row = {
        "camera_id": 1,
        "focal_px": 1200.0,
        "prior_focal_px": None,
        "prior_source": "none",
        "prior_detail": "no focal length in EXIF or XMP",
        "focal_deviation": None,
    }
    c = by_name(make_result(camera_priors=(row,)))["focal_matches_prior"]
    assert c.passed and "no focal-length prior" in c.description


def _heights(height, rel):
    return {
        "n_images": 12,
        "height_m": height,
        "relative_altitude_m": rel,
        "ratio": rel / height,
        "difference_m": height - rel,
        "ground_spread_m": 0.4,
        "reason": "",
    }


@pytest.mark.parametrize(
    "height, rel, passed",
    [
        (40.2, 40.0, True),
        (40.9, 40.0, True),
        (42.0, 40.0, True),
        (46.0, 40.0, False),
        (19.0, 20.0, True),
        (6.0, 4.0, False),
    ],
)
def test_heights_are_compared_with_relative_altitude(height, rel, passed):
    c = by_name(make_result(heights=_heights(height, rel)))["heights_match_flight"]
    assert c.passed is passed and c.severity == "WARN"
    if not passed:
        assert "focal" in c.description and "took off" in c.description


def test_heights_not_compared_say_why():
    c = by_name(
        make_result(
            heights={"n_images": 0, "ratio": None, "reason": "the photos carry no RelativeAltitude"}
        )
    )
    assert c["heights_match_flight"].passed
    assert "RelativeAltitude" in c["heights_match_flight"].description


@pytest.mark.parametrize(
    "tilt, levelling, passed",
    [
        (0.3, {"applied": True, "n_images": 30}, True),
        (1.0, None, True),
        (2.8, None, False),  # a short flight with no gimbal angles
        (2.8, {"applied": False, "n_images": 30, "reason": "gimbal angles disagree"}, False),
    ],
)
def test_a_model_whose_tilt_is_unknown_gets_no_record(tilt, levelling, passed):
    from bridge_pipeline.reconstruction import assess_record_tilt

    c = assess_record_tilt(make_result(tilt_uncertainty_deg=tilt, levelling=levelling))
    assert c.name == "record_tilt_known" and c.severity == "ERROR" and c.passed is passed
    if not passed:
        assert "cloud is kept" in c.description and "GCPs" in c.description
        assert ("no gimbal angles" in c.description) is (levelling is None)
    assert assess_record_tilt(make_result(georeferenced=False, tilt_uncertainty_deg=None)).passed
