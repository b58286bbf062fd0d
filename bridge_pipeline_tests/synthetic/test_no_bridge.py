"""A generated site with no bridge on it: the same banks, creek, roads and trees as the
bridge of the same seed, flown as a mapping survey, with no defects in its truth."""

from __future__ import annotations

import dataclasses

import numpy as np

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
