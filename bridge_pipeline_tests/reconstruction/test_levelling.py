"""Levelling a GPS fit with the gimbal's pitch and roll."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge_pipeline.reconstruction import Similarity
from bridge_pipeline.reconstruction.config import LevellingConfig, SparseConfig
from bridge_pipeline.reconstruction.georef import fit_control
from bridge_pipeline.reconstruction.levelling import level_fit, up_in_camera
from bridge_pipeline.synthetic.camera import look_at_cam_from_world

Z = np.array([0.0, 0.0, 1.0])


def _flight(rng, n=30):
    """Photos along both sides of a 30 m bridge, 4 m across: a long, narrow control."""
    x = np.linspace(-15, 15, n)
    side = np.where(np.arange(n) % 2 == 0, -2.0, 2.0)
    centres = np.stack([x, side, 5 + rng.normal(0, 0.5, n)], axis=1)
    heading = np.where(side < 0, 0.0, 180.0) + rng.normal(0, 3, n)
    pitch = rng.uniform(-30, 20, n)
    roll = rng.normal(0, 0.6, n)
    poses = zip(centres, heading, pitch, roll, strict=True)
    rot = np.array([look_at_cam_from_world(c, h, p, r)[0] for c, h, p, r in poses])
    return centres, rot, pitch, roll


def _scene(seed=3, gps_noise=(1.0, 1.0, 2.0)):
    """(sfm centres, cam_from_sfm rotations, GPS, true pitch, roll, world_from_sfm)."""
    rng = np.random.default_rng(seed)
    centres, rot_world, pitch, roll = _flight(rng)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    world_from_sfm = Similarity(2.5, q, rng.normal(0, 20, 3))
    sfm_from_world = world_from_sfm.inverse()
    cam_sfm = sfm_from_world.apply(centres)
    rot_sfm = rot_world @ world_from_sfm.rotation  # cam_from_world @ world_from_sfm
    gps = centres + rng.normal(0, gps_noise, centres.shape)
    return cam_sfm, rot_sfm, gps, pitch, roll, world_from_sfm


def _tilt_deg(sim: Similarity, world_from_sfm: Similarity) -> float:
    """Angle between the fit's vertical and the true one."""
    r = sim.rotation @ world_from_sfm.rotation.T  # fit local from true world
    return math.degrees(math.acos(np.clip((r @ Z) @ Z, -1, 1)))


def test_up_in_camera_matches_the_gimbal_convention():
    for pitch, roll in [(0, 0), (-89, 0), (25, 0), (-30, 5), (10, -3)]:
        rot, _ = look_at_cam_from_world(np.zeros(3), 40.0, pitch, roll)
        assert np.allclose(up_in_camera(pitch, roll), rot @ Z, atol=1e-12)


def test_levelling_recovers_the_vertical_from_noisy_gimbal_angles():
    cam, rot, gps, pitch, roll, truth = _scene()
    fit = fit_control(cam, gps, np.zeros((0, 3)), np.zeros((0, 3)))
    before = _tilt_deg(fit.local_from_sfm, truth)
    rng = np.random.default_rng(9)
    noisy_p = pitch + rng.normal(0, 0.5, len(pitch)) + 0.2
    noisy_r = roll + rng.normal(0, 0.5, len(roll)) - 0.2
    levelled, res = level_fit(fit, cam, gps, rot, noisy_p, noisy_r)
    after = _tilt_deg(levelled.local_from_sfm, truth)
    assert before > 1.0  # GPS alone leaves this narrow flight tilted
    assert res.applied and res.n_used == len(cam)
    assert after < 0.4 and after < before / 3
    assert res.gimbal_tilt_deg == pytest.approx(before, abs=0.5)
    assert res.tilt_uncertainty_deg < res.gps_tilt_uncertainty_deg
    assert levelled.tilt_uncertainty_deg == pytest.approx(res.tilt_uncertainty_deg)
    # heading, scale and position still come from the GPS: within its noise
    err = np.linalg.norm(levelled.local_from_sfm.apply(cam) - truth.apply(cam), axis=1)
    assert np.median(err) < 1.5
    assert levelled.local_from_sfm.scale == pytest.approx(truth.scale, rel=0.05)
    assert np.allclose(levelled.gps_residuals_local, levelled.local_from_sfm.apply(cam) - gps)


def test_exact_angles_and_an_untrusted_gps_tilt_level_exactly():
    cam, rot, gps, pitch, roll, truth = _scene(seed=5)
    fit = fit_control(cam, gps, np.zeros((0, 3)), np.zeros((0, 3)))
    params = LevellingConfig(sigma_deg=1e-3, bias_deg=0.0)
    levelled, res = level_fit(fit, cam, gps, rot, pitch, roll, params)
    assert res.applied
    assert _tilt_deg(levelled.local_from_sfm, truth) < 0.01
    assert res.residual_max_deg < 0.01


def test_outlier_photos_are_dropped():
    cam, rot, gps, pitch, roll, truth = _scene(seed=7)
    fit = fit_control(cam, gps, np.zeros((0, 3)), np.zeros((0, 3)))
    bad_p = pitch.copy()
    bad_p[:3] += 40.0  # e.g. photos taken while the gimbal was still moving
    levelled, res = level_fit(fit, cam, gps, rot, bad_p, roll)
    assert res.applied and res.n_used == len(cam) - 3
    assert _tilt_deg(levelled.local_from_sfm, truth) < 0.4


def test_angles_that_are_not_the_camera_attitude_are_not_used():
    cam, rot, gps, _, roll, _ = _scene()
    fit = fit_control(cam, gps, np.zeros((0, 3)), np.zeros((0, 3)))
    rng = np.random.default_rng(1)
    same, res = level_fit(fit, cam, gps, rot, rng.uniform(-90, 30, len(cam)), roll)
    assert not res.applied and "disagree" in res.reason
    assert same is fit


def test_no_or_few_gimbal_angles_and_gcp_fits_are_left_alone():
    cam, rot, gps, pitch, roll, _ = _scene()
    fit = fit_control(cam, gps, np.zeros((0, 3)), np.zeros((0, 3)))
    nan = np.full(len(cam), np.nan)
    same, res = level_fit(fit, cam, gps, rot, nan, nan)
    assert same is fit and not res.applied and "0 photo(s)" in res.reason
    few = nan.copy()
    few[:4] = pitch[:4]
    assert not level_fit(fit, cam, gps, rot, few, roll)[1].applied
    gcp_fit = fit_control(cam[:0], gps[:0], cam[:4], gps[:4])
    assert gcp_fit.method == "gcps"
    same, res = level_fit(gcp_fit, cam, gps, rot, pitch, roll)
    assert same is gcp_fit and "ground control" in res.reason


def test_config_validation_and_nesting():
    with pytest.raises(ValueError, match="sigma_deg"):
        LevellingConfig(sigma_deg=0)
    with pytest.raises(ValueError, match="min_images"):
        LevellingConfig(min_images=2)
    cfg = SparseConfig(levelling={"bias_deg": 0.5})
    assert cfg.levelling == LevellingConfig(bias_deg=0.5)
    assert cfg.hash != SparseConfig().hash
    with pytest.raises(ValueError, match="LevellingConfig"):
        SparseConfig(levelling=3)


def test_exact_gps_and_exact_gimbal_do_not_divide_by_zero():
    cam, rot, gps, pitch, roll, truth = _scene(seed=2, gps_noise=(0.0, 0.0, 0.0))
    fit = fit_control(cam, gps, np.zeros((0, 3)), np.zeros((0, 3)))
    params = LevellingConfig(sigma_deg=1e-6, bias_deg=0.0)
    levelled, res = level_fit(fit, cam, gps, rot, pitch, roll, params)
    assert res.applied and math.isfinite(res.tilt_uncertainty_deg)
    assert _tilt_deg(levelled.local_from_sfm, truth) < 1e-3
