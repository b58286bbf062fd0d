"""A nadir-only generated flight whose EXIF states a focal length 5 % too long (slow).

The camera's prior comes from the EXIF; with the focal length held at it (as a tool that
trusts the EXIF would), the camera heights above the reconstructed ground disagree with
the drone's RelativeAltitude, and the stage sets the focal length from them.
"""

from __future__ import annotations

import dataclasses
import json

import pytest

from bridge_pipeline.images import read_image_info
from bridge_pipeline.reconstruction import SPARSE_PRESETS, assess, run_sparse
from bridge_pipeline.synthetic import SynthConfig, generate


@pytest.fixture(scope="module")
def nadir_upload(tmp_path_factory):
    cfg = SynthConfig(
        bridge_id="NADIR-1",
        dates=("2025-06-01",),
        seed=11,
        bridge=False,
        survey_pitch_deg=-90.0,
        exif_focal_error=0.05,
        calibration_in_flight_json=False,
        n_images=16,
        width_px=1024,
        height_px=768,
    )
    return generate(cfg, tmp_path_factory.mktemp("landing"))[0]


def _catalogue(upload):
    import pandas as pd

    names = sorted(p.name for p in upload.glob("*.JPG"))
    rows = [{**read_image_info(upload / n).as_row(), "file": n} for n in names]
    return names, pd.DataFrame(rows)


@pytest.mark.slow
def test_heights_set_the_focal_length_of_a_nadir_flight(nadir_upload, tmp_path):
    truth = json.loads((nadir_upload / "_truth" / "truth.json").read_text())["camera"]
    flight = json.loads((nadir_upload / "flight.json").read_text())
    assert "params" not in flight["camera"]  # nothing but the EXIF to start from
    names, catalogue = _catalogue(nadir_upload)
    # hold the focal length where the EXIF puts it: what self-calibration cannot escape
    # on a flat site
    config = dataclasses.replace(SPARSE_PRESETS["fast"], refine_focal_length=False)
    result = run_sparse(
        nadir_upload, names, tmp_path / "sparse", config, gps=catalogue, flight=flight
    )
    assert result.n_registered == len(names)
    prior = result.camera_priors[0]
    assert prior["prior_source"] == "exif_focal_plane"
    assert prior["prior_focal_px"] == pytest.approx(1.05 * truth["focal_length_px"], rel=1e-3)
    fc = result.focal_correction
    assert fc["applied"] and fc["nadir_fraction"] >= 0.9, fc
    assert fc["ratio"] < 0.99  # the heights came out too large with the EXIF focal length
    focal = result.cameras[0]["params"][0]
    assert abs(focal / truth["focal_length_px"] - 1) < 0.02, focal
    h = result.heights
    assert h["n_images"] >= 10 and abs(h["ratio"] - 1) < 0.01, h
    checks = {c.name: c for c in assess(result)}
    assert checks["heights_match_flight"].passed
    assert "FocalPlaneXResolution" in checks["focal_matches_prior"].description
    assert checks["focal_matches_prior"].metadata["cameras"][0]["focal_deviation"] < -0.02
