"""pycolmap registers the sample's photos with its default settings (slow; runs in CI).

One date of the default sample (30 photos at the default 1600x1200; the other date flies
the same plan, shifted), COLMAP's default extraction, exhaustive matching and incremental
mapping: several minutes on 2 cores. At half the resolution the concrete's millimetre
texture falls below a pixel and fewer photos register (22 of 30 measured), so the test
keeps the sample's resolution. ``bench/bench_synth.py`` runs both dates.
"""

from __future__ import annotations

import json

import numpy as np
import pycolmap
import pytest

from bridge_pipeline.synthetic import generate, sample_config


@pytest.mark.slow
def test_pycolmap_registers_95_percent_with_default_settings(tmp_path):
    cfg = sample_config(dates=("2026-09-15",))
    upload = generate(cfg, tmp_path / "landing")[0]
    names = sorted(p.name for p in upload.glob("*.JPG"))
    assert len(names) == 30
    db = tmp_path / "database.db"
    pycolmap.extract_features(db, upload, image_names=names)
    pycolmap.match_exhaustive(db)
    models = pycolmap.incremental_mapping(db, upload, tmp_path / "sparse")
    assert models, "pycolmap reconstructed nothing"
    best = max(models.values(), key=lambda r: r.num_reg_images())
    registered = best.num_reg_images()
    assert registered >= 0.95 * len(names), f"registered {registered}/{len(names)}"

    # Registered is not enough: repeated texture once folded such models onto themselves
    # (30/30 registered at 0.24 px, camera centres 12 m off). After the best similarity
    # to the true centres, the model's centres must agree to a few centimetres.
    truth = {
        c["name"]: c["projection_center_world_m"]
        for c in json.loads((upload / "_truth" / "cameras.json").read_text())
    }
    images = [best.image(i) for i in best.reg_image_ids()]
    ours = np.array([im.projection_center() for im in images], dtype=float)
    true = np.array([truth[im.name] for im in images], dtype=float)
    sim = pycolmap.estimate_sim3d(ours, true)
    err = np.linalg.norm(np.array([sim * p for p in ours]) - true, axis=1)
    assert np.median(err) < 0.05, f"median camera-centre error {np.median(err):.3f} m"
    assert np.max(err) < 0.25, f"max camera-centre error {np.max(err):.3f} m"
