import numpy as np
import pytest

from bridge_pipeline.reconstruction import (
    Georeference,
    Similarity,
    fit_control,
    georeference_reconstruction,
    weighted_similarity,
)
from bridge_pipeline.reconstruction.georef import residual_stats
from bridge_pipeline_tests.reconstruction.conftest import centres, random_similarity


def test_weighted_similarity_is_exact_on_exact_data():
    rng = np.random.default_rng(1)
    truth = random_similarity(rng, 3.7)
    src = rng.normal(size=(10, 3))
    est = weighted_similarity(src, truth.apply(src), rng.uniform(0.1, 2.0, 10))
    assert est.scale == pytest.approx(3.7, rel=1e-12)
    assert est.rotation == pytest.approx(truth.rotation, abs=1e-12)
    assert est.translation == pytest.approx(truth.translation, abs=1e-9)
    inv = est.inverse()
    assert inv.apply(est.apply(src)) == pytest.approx(src, abs=1e-9)
    assert Similarity.from_pycolmap(est.to_pycolmap()).matrix == pytest.approx(est.matrix)


def test_weighted_similarity_refuses_degenerate_input():
    with pytest.raises(ValueError, match="at least 3"):
        weighted_similarity(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.outer(np.arange(5.0), [1.0, 2.0, 0.5])
    with pytest.raises(ValueError, match="collinear"):
        weighted_similarity(line, line * 2)


def test_gps_georeference_recovers_scale_and_rejects_outliers(rec):
    """Known similarity + 1.5 m GPS noise + 3 gross errors: scale within 1 %."""
    rng = np.random.default_rng(7)
    truth = random_similarity(rng, 25.0)  # ~ 60-90 m flight from a unit-scale model
    names, c_sfm = centres(rec)
    gps = truth.apply(c_sfm) + rng.normal(scale=[1.5, 1.5, 3.0], size=c_sfm.shape)
    gps[[2, 11, 20]] += [[40.0, 0, 0], [0, -35.0, 10.0], [25.0, 25.0, 0]]
    fit, fit_names = georeference_reconstruction(
        rec, dict(zip(names, gps, strict=True)), np.zeros((0, 3)), np.zeros((0, 3))
    )
    assert fit_names == names
    assert fit.method == "gps"
    assert fit.local_from_sfm.scale == pytest.approx(25.0, rel=0.01)
    assert set(np.flatnonzero(~fit.gps_inliers)) == {2, 11, 20}
    # camera centres after georeferencing: consistent with the GPS noise, not the outliers
    err = np.linalg.norm(fit.local_from_sfm.apply(c_sfm) - truth.apply(c_sfm), axis=1)
    assert np.median(err) < 1.5
    stats = residual_stats(fit.gps_residuals_local[fit.gps_inliers])
    assert 1.0 < stats["rms_horizontal_m"] < 3.0
    # the similarity applied to the model moves every camera onto the fit
    rec.transform(fit.local_from_sfm.to_pycolmap())
    _, c_local = centres(rec)
    assert c_local == pytest.approx(fit.local_from_sfm.apply(c_sfm), abs=1e-6)


def test_gcps_outweigh_biased_gps():
    """GPS with a 4 m bias; three GCPs at 1 cm: the fit follows the GCPs."""
    rng = np.random.default_rng(3)
    truth = random_similarity(rng, 10.0)
    cam = rng.normal(scale=4.0, size=(25, 3))
    gps = truth.apply(cam) + np.array([4.0, 0.0, 0.0]) + rng.normal(scale=1.0, size=cam.shape)
    gcp_sfm = np.array([[5.0, 0, 0], [0, 5.0, 0], [-5.0, -5.0, 1.0], [0, 0, -3.0]])
    gcp_local = truth.apply(gcp_sfm) + rng.normal(scale=0.01, size=gcp_sfm.shape)
    fit = fit_control(cam, gps, gcp_sfm, gcp_local)
    assert fit.method == "gps+gcps"
    gcp_err = np.linalg.norm(fit.gcp_residuals_local, axis=1)
    assert gcp_err.max() < 0.05
    cam_err = np.linalg.norm(fit.local_from_sfm.apply(cam) - truth.apply(cam), axis=1)
    assert np.median(cam_err) < 0.1  # GPS alone would be ~4 m off
    assert np.all(fit.gcp_loo_error_m < 0.1)
    assert fit.tilt_uncertainty_deg < 0.5


def test_tilt_uncertainty_flags_control_on_a_line():
    rng = np.random.default_rng(6)
    truth = random_similarity(rng, 10.0)
    along = np.linspace(-5, 5, 30)
    cam_line = np.column_stack([along, 0.02 * rng.normal(size=30), 0.02 * rng.normal(size=30)])
    gps = truth.apply(cam_line) + rng.normal(scale=2.0, size=cam_line.shape)
    line = fit_control(cam_line, gps, np.zeros((0, 3)), np.zeros((0, 3)))
    cam_area = rng.normal(scale=4.0, size=(30, 3))
    gps_area = truth.apply(cam_area) + rng.normal(scale=2.0, size=cam_area.shape)
    area = fit_control(cam_area, gps_area, np.zeros((0, 3)), np.zeros((0, 3)))
    assert line.tilt_uncertainty_deg > 5.0
    assert area.tilt_uncertainty_deg < 1.0


def test_gcps_alone_and_too_little_control():
    rng = np.random.default_rng(4)
    truth = random_similarity(rng, 2.0)
    gcp_sfm = rng.normal(size=(4, 3))
    fit = fit_control(np.zeros((0, 3)), np.zeros((0, 3)), gcp_sfm, truth.apply(gcp_sfm))
    assert fit.method == "gcps" and fit.local_from_sfm.scale == pytest.approx(2.0)
    none = fit_control(np.zeros((0, 3)), np.zeros((0, 3)), gcp_sfm[:2], truth.apply(gcp_sfm[:2]))
    assert none.local_from_sfm is None and "3 needed" in none.message
    two_gps = fit_control(gcp_sfm[:2], truth.apply(gcp_sfm[:2]), np.zeros((0, 3)), np.zeros((0, 3)))
    assert two_gps.local_from_sfm is None and "only 2" in two_gps.message


def test_georeference_json_round_trip():
    rng = np.random.default_rng(5)
    geo = Georeference(
        georeferenced=True,
        epsg=32614,
        crs_name="WGS 84 / UTM zone 14N",
        crs_wkt="PROJCRS[...]",
        crs_source="utm_zone_of_flight",
        origin_crs_m=(669000.0, 5194000.0, 280.0),
        local_from_sfm=random_similarity(rng, 3.0),
        scale=3.0,
        method="gps",
        control_spread_m=(30.0, 10.0, 2.0),
    )
    back = Georeference.from_dict(geo.to_dict())
    assert back.origin_crs_m == geo.origin_crs_m
    assert back.local_from_sfm.matrix == pytest.approx(geo.local_from_sfm.matrix)
    expected = np.array([[669001.0, 5194002.0, 283.0]])
    assert back.to_crs(np.array([[1.0, 2.0, 3.0]])) == pytest.approx(expected)
    lonlat = back.to_lonlat(np.zeros((1, 3)))
    assert 46.8 < lonlat[0, 1] < 46.9 and -97 < lonlat[0, 0] < -96.7
    with pytest.raises(ValueError, match="not georeferenced"):
        Georeference(georeferenced=False, message="no GPS").to_crs(np.zeros((1, 3)))


def _track(rng, n=40, white=0.3, drift=0.12, multipath=1.2):
    """GPS residuals of a right model along a flight: shared bias, random-walk drift,
    per-fix noise, extra multipath on every third fix (under the deck)."""
    walk = np.cumsum(rng.normal(0, drift, (n, 3)), axis=0)
    noise = rng.normal(0, white, (n, 3))
    noise[::3] += rng.normal(0, multipath, (len(noise[::3]), 3))
    return rng.normal(0, 1.2, 3) + walk + noise


def test_the_gps_track_of_a_right_model_steps_little_and_a_fold_steps_by_its_displacement():
    from bridge_pipeline.reconstruction.georef import gps_track_step

    rng = np.random.default_rng(3)
    right = [gps_track_step(_track(rng)) for _ in range(200)]
    assert max(r[0] for r in right) < 6.0  # the check's absolute limit
    assert max(r[0] / r[2] for r in right) < 6.0  # and its limit relative to the noise
    folded = _track(rng)
    folded[17:29] += [7.0, 5.0, 0.0]  # these photos' cameras sit 8.6 m from the rest
    step, at, noise = gps_track_step(folded)
    assert 6.0 < step < 11.0 and at in (17, 29) and step > 6 * noise
    # one bad fix is an outlier, not a fold: the medians ignore it
    glitch = _track(rng)
    glitch[20] += [15.0, 0.0, 0.0]
    assert gps_track_step(glitch)[0] < 6.0
    assert gps_track_step(np.zeros((5, 3))) == (None, None, None)
