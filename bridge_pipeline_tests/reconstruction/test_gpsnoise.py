"""GPS errors correlated along the flight: the generalised least-squares similarity."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd
import pytest

from bridge_pipeline.reconstruction import Similarity
from bridge_pipeline.reconstruction.config import GpsNoiseConfig, SparseConfig
from bridge_pipeline.reconstruction.georef import cauchy_weights, fit_control
from bridge_pipeline.reconstruction.gpsnoise import (
    GpsCovariance,
    gls_similarity,
    robust_gls_similarity,
)
from bridge_pipeline.reconstruction.levelling import level_fit
from bridge_pipeline.reconstruction.pipeline import capture_order
from bridge_pipeline_tests.reconstruction.conftest import random_similarity
from bridge_pipeline_tests.reconstruction.test_levelling import _flight

NOISE = GpsNoiseConfig()


def _cov(n: int, noise: GpsNoiseConfig = NOISE) -> GpsCovariance:
    return GpsCovariance.for_flight(np.arange(1, n + 1), noise)


def _gps_error(rng, n, drift=(0.12, 0.12, 0.25), white=(0.3, 0.3, 0.6), bias=(1.2, 1.2, 2.5)):
    """Bias + a random walk over the fixes + independent noise, metres (n, 3)."""
    walk = np.cumsum(rng.normal(0, drift, size=(n, 3)), axis=0)
    return rng.normal(0, bias) + walk + rng.normal(0, white, size=(n, 3))


def test_gls_is_exact_on_exact_data_with_and_without_the_tilt_held():
    rng = np.random.default_rng(0)
    truth = random_similarity(rng, 2.5)
    src = rng.normal(0, 10, size=(20, 3))
    tgt = truth.apply(src)
    start = (2.4, truth.rotation @ _small_rotation(0.02), truth.translation + 1.0)
    s, rot, t = gls_similarity(src, tgt, _cov(20), start)
    assert s == pytest.approx(2.5, rel=1e-9)
    assert rot == pytest.approx(truth.rotation, abs=1e-9)
    assert t == pytest.approx(truth.translation, abs=1e-7)
    # held tilt: a start that differs from the truth by a heading only converges to it
    yaw = np.array([[np.cos(0.1), -np.sin(0.1), 0], [np.sin(0.1), np.cos(0.1), 0], [0, 0, 1]])
    s, rot, t = gls_similarity(
        src, tgt, _cov(20), (2.6, yaw @ truth.rotation, truth.translation), yaw_only=True
    )
    assert s == pytest.approx(2.5, rel=1e-9)
    assert rot == pytest.approx(truth.rotation, abs=1e-9)


def _small_rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_a_wandering_gps_misleads_weighted_least_squares_more():
    """The same flight, 60 draws of GPS that wanders: the correlated fit's median scale
    error is clearly smaller than that of independent weights."""
    rng = np.random.default_rng(5)
    centres, _, _, _ = _flight(rng)
    n = len(centres)
    cov = _cov(n)
    wls, gls = [], []
    for _ in range(60):
        gps = centres + _gps_error(rng, n)
        fit = fit_control(centres, gps, np.zeros((0, 3)), np.zeros((0, 3)))
        fit_c = fit_control(centres, gps, np.zeros((0, 3)), np.zeros((0, 3)), gps_covariance=cov)
        assert fit.gps_covariance is None and fit_c.gps_error_model == "correlated"
        wls.append(abs(fit.local_from_sfm.scale - 1))
        gls.append(abs(fit_c.local_from_sfm.scale - 1))
    assert np.median(gls) < 0.85 * np.median(wls)


def test_the_wander_does_not_make_a_fix_an_outlier():
    """Residuals that drift smoothly plus one fix off by 3 m: only that fix loses weight."""
    n = 30
    src = np.column_stack([np.linspace(-15, 15, n), np.tile([-3.0, 3.0], n // 2), np.full(n, 5.0)])
    rng = np.random.default_rng(2)
    err = _gps_error(rng, n, drift=(0.3, 0.3, 0.5))
    err[12] += [3.0, -2.0, 0.0]
    tgt = src + err
    _, factor = robust_gls_similarity(
        src, tgt, _cov(n), (1.0, np.eye(3), np.zeros(3)), cauchy_weights
    )
    assert int(np.argmin(factor)) == 12
    assert factor[12] < 0.3
    assert np.median(np.delete(factor, 12)) > 0.7


def test_gcp_fits_stay_weighted_least_squares():
    rng = np.random.default_rng(1)
    truth = random_similarity(rng, 3.0)
    cam = rng.normal(0, 5, size=(15, 3))
    gps = truth.apply(cam) + rng.normal(0, 1.0, size=(15, 3))
    gcp_s = rng.normal(0, 5, size=(4, 3))
    fit = fit_control(cam, gps, gcp_s, truth.apply(gcp_s), gps_covariance=_cov(15))
    assert fit.method == "gps+gcps"
    assert fit.gps_covariance is None
    assert fit.local_from_sfm.scale == pytest.approx(3.0, rel=1e-3)


def test_levelling_refits_with_the_gps_error_model():
    rng = np.random.default_rng(3)
    centres, rot_world, pitch, roll = _flight(rng)
    n = len(centres)
    gps = centres + _gps_error(rng, n)
    world_from_sfm = Similarity(1.0, np.eye(3), np.zeros(3))
    for cov in (None, _cov(n)):
        fit = fit_control(centres, gps, np.zeros((0, 3)), np.zeros((0, 3)), gps_covariance=cov)
        levelled, result = level_fit(fit, centres, gps, rot_world, pitch, roll)
        assert result.applied
        assert levelled.gps_covariance is fit.gps_covariance
        # the tilt the levelling chose is kept by the refit
        up = levelled.local_from_sfm.rotation @ world_from_sfm.rotation.T @ [0, 0, 1]
        assert np.degrees(np.arccos(up[2])) < 0.5
    assert SparseConfig(gps_noise={"correlated": False}).gps_noise == GpsNoiseConfig(
        correlated=False
    )
    with pytest.raises(ValueError, match="white_h_m"):
        GpsNoiseConfig(white_h_m=0)


def test_capture_order_uses_capture_times_else_file_names():
    names = ["b.jpg", "a.jpg", "c.jpg"]
    t0 = dt.datetime(2025, 9, 16, 10, 0, 0)
    cat = pd.DataFrame(
        {
            "file": ["a.jpg", "b.jpg", "c.jpg"],
            "capture_time": [t0 + dt.timedelta(seconds=9), t0, t0 + dt.timedelta(seconds=3)],
        }
    )
    order, by = capture_order(names, cat)
    assert by == "capture time"
    assert order == {"b.jpg": 0, "c.jpg": 1, "a.jpg": 2}
    cat.loc[2, "capture_time"] = pd.NaT
    order, by = capture_order(names, cat)
    assert by == "file name"
    assert order == {"a.jpg": 0, "b.jpg": 1, "c.jpg": 2}
    assert capture_order(names, None)[1] == "file name"


def test_tilt_uncertainty_under_shared_gps_errors_matches_their_spread():
    """25 photos around a 20 m scene, GPS errors that wander along the flight: the GLS
    estimate of the tilt's spread agrees with the tilt of 200 fits to drawn errors, and
    says the tilt is not fixed to 1 deg (the independent estimate said it was)."""
    import math

    from bridge_pipeline.reconstruction.config import GpsNoiseConfig
    from bridge_pipeline.reconstruction.gpsnoise import (
        GpsCovariance,
        gls_similarity,
        gls_tilt_uncertainty_deg,
    )

    rng = np.random.default_rng(5)
    a = np.linspace(0, 1.5 * np.pi, 25)
    cams = np.c_[10 * np.cos(a), 10 * np.sin(a), np.full(25, 5.0)]
    cov = GpsCovariance.for_flight(np.arange(1, 26), GpsNoiseConfig())
    chol = cov.cholesky()
    tilt_x = []
    for _ in range(200):
        err = np.stack([chol[k] @ rng.normal(size=25) for k in range(3)], axis=1)
        _, rot, _ = gls_similarity(cams, cams + err, cov, (1.0, np.eye(3), np.zeros(3)))
        tilt_x.append(math.degrees(math.atan2(rot[2, 1], rot[2, 2])))
        tilt_x.append(math.degrees(math.atan2(-rot[2, 0], rot[2, 2])))
    drawn = float(np.std(tilt_x))
    predicted = gls_tilt_uncertainty_deg(cams, cov)
    assert predicted > 1.0
    assert 0.8 * drawn < predicted < 1.5 * drawn, (predicted, drawn)
    # residuals twice the model's noise double it; smaller ones do not shrink it
    err = np.stack([chol[k] @ rng.normal(size=25) for k in range(3)], axis=1)
    assert gls_tilt_uncertainty_deg(cams, cov, 0.01 * err) == pytest.approx(predicted)
    assert gls_tilt_uncertainty_deg(cams, cov, 20 * err) > 5 * predicted
