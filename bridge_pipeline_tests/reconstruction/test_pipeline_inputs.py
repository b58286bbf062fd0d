"""run_sparse on bad input: clear exceptions, nothing that looks like a finished model."""

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from bridge_pipeline.reconstruction import ReconstructionError, SparseConfig, run_sparse
from bridge_pipeline.reconstruction.matching import _choose_pairing

FAST = SparseConfig(name="test", max_image_size_px=320, max_num_features=1024)


def noise_images(folder, n, size=(320, 240)):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    names = []
    for i in range(n):
        arr = rng.integers(0, 256, (size[1], size[0]), dtype=np.uint8)
        Image.fromarray(arr).save(folder / f"noise_{i}.png")
        names.append(f"noise_{i}.png")
    return names


def test_single_image_is_refused(tmp_path):
    names = noise_images(tmp_path / "img", 1)
    with pytest.raises(ReconstructionError, match="at least 2 overlapping images; got 1"):
        run_sparse(tmp_path / "img", names, tmp_path / "out", FAST)
    assert not (tmp_path / "out" / "model").exists()


def test_missing_and_repeated_images_are_named(tmp_path):
    names = noise_images(tmp_path / "img", 2)
    with pytest.raises(ReconstructionError, match=r"not found.*gone\.jpg"):
        run_sparse(tmp_path / "img", [*names, "gone.jpg"], tmp_path / "out", FAST)
    with pytest.raises(ReconstructionError, match="repeat"):
        run_sparse(tmp_path / "img", [names[0], names[0]], tmp_path / "out", FAST)


def test_images_without_overlap_raise_and_leave_no_model(tmp_path):
    names = noise_images(tmp_path / "img", 3)
    out = tmp_path / "out"
    with pytest.raises(ReconstructionError, match=r"(share enough features|no model)") as exc:
        run_sparse(tmp_path / "img", names, out, FAST)
    assert "overlap" in str(exc.value)
    assert not (out / "model").exists() and not (out / "summary.json").exists()
    assert (out / "colmap.log").stat().st_size > 0  # COLMAP's log went to the stage folder


def test_bad_flight_json_is_refused_before_any_work(tmp_path):
    names = noise_images(tmp_path / "img", 2)
    bad_camera = {"camera": {"model": "PINHOLE", "params": [1, 2]}}
    with pytest.raises(ReconstructionError, match=r"camera block.*takes 4 parameters"):
        run_sparse(tmp_path / "img", names, tmp_path / "out", FAST, flight=bad_camera)
    gps = pd.DataFrame(
        {
            "file": names,
            "gps_latitude": [46.0, 46.0001],
            "gps_longitude": [-96.0, -96.0],
            "gps_altitude_m": [280.0, 280.0],
        }
    )
    with pytest.raises(ReconstructionError, match="not a projected CRS"):
        run_sparse(tmp_path / "img", names, tmp_path / "out", FAST, gps=gps, flight={"epsg": 4326})
    assert not (tmp_path / "out" / "database.db").exists()


def test_pairing_choice():
    cfg = SparseConfig()
    assert _choose_pairing(cfg, 100, 100) == "spatial"
    assert _choose_pairing(cfg, 100, 50) == "spatial"
    assert _choose_pairing(cfg, 100, 10) == "sequential"
    assert _choose_pairing(cfg, 30, 0) == "exhaustive"
    assert _choose_pairing(cfg.replace(pairing="sequential"), 30, 30) == "sequential"
    with pytest.raises(ReconstructionError, match="only 0 of 30"):
        _choose_pairing(cfg.replace(pairing="spatial"), 30, 0)


def test_domain_package_never_imports_dagster():
    code = (
        "import sys; sys.modules['dagster'] = None\n"
        "import bridge_pipeline.reconstruction as r\n"
        "import bridge_pipeline.reconstruction.colmap, bridge_pipeline.reconstruction.plot\n"
        "assert 'dagster' not in {m.split('.')[0] for m, v in sys.modules.items() if v}\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
