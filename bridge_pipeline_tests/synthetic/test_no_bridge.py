"""A generated site with no bridge on it: the same banks, creek, roads and trees as the
bridge of the same seed, flown as a mapping survey, with no defects in its truth."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from bridge_pipeline.synthetic import SynthConfig
from bridge_pipeline.synthetic.bridges import build_scene
from bridge_pipeline.synthetic.generator import GENERATOR_VERSION, plan_shots


def test_the_site_without_its_bridge_keeps_everything_else():
    bridge = build_scene("girder", np.random.default_rng(4))
    site = build_scene("girder", np.random.default_rng(4), with_bridge=False)
    assert any(e.is_bridge for e in bridge.elements)
    assert not any(e.is_bridge for e in site.elements)
    assert [e.element_id for e in site.elements] == [
        e.element_id for e in bridge.elements if not e.is_bridge
    ]
    assert site.layout == bridge.layout  # the same draws: the same valley
    assert "no bridge" in site.bridge_name
    assert len(site.surface_element) == len(site.surfaces) and len(site.prims.surface)


def test_a_no_bridge_flight_is_a_survey_over_the_site():
    config = SynthConfig(bridge_id="T-NB", dates=("2024-05-02",), seed=3, n_images=14, bridge=False)
    shots = plan_shots(config)
    assert len(shots) == 14
    assert {s.pass_name for s in shots} == {"survey-1", "survey-2"}
    assert all(s.centre_world[2] > 15 for s in shots)  # well above the banks
    assert all(-80 < s.pitch_deg < -70 for s in shots)
    assert not any(s.under_deck for s in shots)
    # a bridge's uploads keep the hash they had before the option existed (the literal is
    # that hash, from generator 1.3 before it: a new GENERATOR_VERSION changes it on purpose)
    with_bridge = dataclasses.replace(config, bridge=True)
    assert with_bridge.to_dict()["bridge"] is True
    assert GENERATOR_VERSION == "1.3"
    assert with_bridge.upload_hash(0) == (
        "6cfcfd6fe445f193a2356e2f8359b2c2f49ec330ede17d3da17306d75620f1ea"
    )
    assert config.upload_hash(0) != with_bridge.upload_hash(0)


def test_a_nadir_survey_with_a_wrong_exif_focal_length(tmp_path):
    from PIL import Image

    from bridge_pipeline.reconstruction.priors import camera_prior
    from bridge_pipeline.synthetic import generate

    config = SynthConfig(
        bridge_id="T-ND",
        dates=("2024-05-02",),
        seed=3,
        n_images=6,
        width_px=320,
        height_px=240,
        bridge=False,
        survey_pitch_deg=-90.0,
        exif_focal_error=0.05,
        calibration_in_flight_json=False,
    )
    assert all(s.pitch_deg < -84 for s in plan_shots(config))  # nadir, within the jitter
    # at their defaults the options leave earlier uploads' hashes alone (the literal in
    # the test above); set, they change it
    plain = dataclasses.replace(
        config, survey_pitch_deg=-75.0, exif_focal_error=0.0, calibration_in_flight_json=True
    )
    assert config.upload_hash(0) != plain.upload_hash(0)
    upload = generate(config, tmp_path / "landing", workers=1)[0]
    flight = json.loads((upload / "flight.json").read_text())
    assert "params" not in flight["camera"] and flight["camera"]["model"] == "FC6310"
    truth = json.loads((upload / "_truth" / "truth.json").read_text())
    photo = next(upload.glob("*.JPG"))
    prior = camera_prior(photo)
    assert prior.focal_px == pytest.approx(1.05 * truth["camera"]["focal_length_px"], rel=1e-3)
    with Image.open(photo) as im:
        assert im.size == (320, 240)
