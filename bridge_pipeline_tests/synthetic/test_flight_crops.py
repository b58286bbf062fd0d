"""Training crops cut from a rendered flight, and the detector trained on them via the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bridge_pipeline.cli import main
from bridge_pipeline.defects.synthetic import flight_crops


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("flight")
    args = ["synth", "--out", str(out), "--bridge", "CROP-1", "--dates", "2024-03-04",
            "--seed", "2", "--images", "6", "--width", "640", "--height", "512",
            "--standoff", "3", "--cracks", "30", "--workers", "1", "--no-progress"]  # fmt: skip
    assert main(args) == 0
    return out / "CROP-1" / "2024-03-04"


def test_synth_takes_standoff_and_cracks(flight):
    defects = json.loads((flight / "_truth" / "defects.json").read_text())
    cracks = [d for d in defects if d["kind"] == "crack"]
    assert len(cracks) > 14  # more than the default
    truth = json.loads((flight / "_truth" / "truth.json").read_text())
    assert truth["config"]["standoff_m"] == 3.0


def test_flight_crops_are_labelled_with_the_truth(flight):
    crops = flight_crops(flight, per_photo=4, size=256, seed=1)
    assert 1 <= len(crops) <= 24
    for img, crack in crops:
        assert img.shape == (256, 256, 3) and img.dtype == np.uint8
        assert crack.shape == (256, 256) and crack.dtype == bool
    # the first half of each photo's crops is centred on a crack pixel when there is one
    assert any(c[120:136, 120:136].any() for _, c in crops)
    assert (
        flight_crops(flight, per_photo=4, size=256, seed=1)[0][0].tobytes() == crops[0][0].tobytes()
    )


def test_flight_crops_refuse_what_is_not_a_rendered_flight(tmp_path, flight):
    with pytest.raises(ValueError, match="_truth"):
        flight_crops(tmp_path)
    with pytest.raises(ValueError, match="smaller than"):
        flight_crops(flight, size=1024)


def test_train_detector_with_flight_crops(tmp_path, flight, capsys):
    model = tmp_path / "m.npz"
    args = ["train-detector", "--synthetic", "2", "--flight-crops", str(flight),
            "--out", str(model)]  # fmt: skip
    assert main(args) == 0
    side = json.loads(model.with_suffix(".json").read_text())
    n_crops = side["training_data"]["flight_crops"]["n_crops"]
    assert n_crops >= 1
    assert side["training_data"]["n_images"] == 2 + n_crops
    bad = ["train-detector", "--images", str(tmp_path), "--masks", str(tmp_path),
           "--flight-crops", str(flight), "--out", str(tmp_path / "x.npz")]  # fmt: skip
    assert main(bad) == 2
    assert "--flight-crops goes with --synthetic" in capsys.readouterr().err
