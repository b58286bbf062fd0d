import numpy as np
import pytest

from bridge_pipeline.defects import DetectorConfig, detect_defects
from bridge_pipeline.defects.imageio import read_image, to_bgr8, to_gray8
from bridge_pipeline.defects.scoring import match_counts


def test_to_gray8_handles_depths_and_layouts():
    g16 = np.full((8, 8), 65535, np.uint16)
    assert to_gray8(g16).max() == 255
    g12 = np.full((8, 8), 4095, np.uint16)  # 12-bit data in a 16-bit container
    assert to_gray8(g12).max() == 255
    assert to_gray8(np.zeros((8, 8), np.uint16)).max() == 0
    rgba = np.zeros((8, 8, 4), np.uint8)
    rgba[..., :3] = 200
    assert to_gray8(rgba).min() == 200
    assert to_gray8(np.ones((8, 8), np.float32)).max() == 255
    assert to_bgr8(np.zeros((8, 8, 1), np.uint8)).shape == (8, 8, 3)
    with pytest.raises(ValueError, match="shape"):
        to_gray8(np.zeros((8, 8, 2), np.uint8))
    with pytest.raises(ValueError, match="no pixels"):
        to_gray8(np.zeros((0, 8), np.uint8))


def test_read_image_errors_name_the_file(tmp_path):
    bad = tmp_path / "DJI_0001.JPG"
    bad.write_bytes(b"\xff\xd8 not really a jpeg")
    with pytest.raises(ValueError, match=r"DJI_0001\.JPG"):
        read_image(bad)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.png"):
        read_image(empty)
    with pytest.raises(FileNotFoundError):
        read_image(tmp_path / "missing.jpg")


BAD_INPUTS = {
    "black": np.zeros((300, 300, 3), np.uint8),
    "white": np.full((300, 300, 3), 255, np.uint8),
    "tiny": np.full((1, 1, 3), 90, np.uint8),
    "small": np.full((12, 20), 90, np.uint8),
    "gray16_flat": np.full((200, 240), 30000, np.uint16),
    "rgba_flat": np.full((200, 200, 4), 128, np.uint8),
    "gradient": np.tile(np.linspace(60, 200, 320, dtype=np.float32), (240, 1)).astype(np.uint8),
}


@pytest.mark.parametrize("detector", ["default", "report"])
@pytest.mark.parametrize("name", sorted(BAD_INPUTS))
def test_bad_inputs_give_an_empty_result(name, detector):
    image = BAD_INPUTS[name]
    det = detect_defects(image, DetectorConfig(detector=detector), name=name)
    assert det.mask.shape == image.shape[:2] and det.mask.dtype == np.uint8
    assert det.defects == []
    assert not det.mask.any()


def test_noise_only_photo_does_not_crash():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (257, 301), dtype=np.uint8)
    for detector in ("default", "report"):
        det = detect_defects(image, DetectorConfig(detector=detector))
        assert det.mask.shape == image.shape
        assert set(np.unique(det.mask)) <= {0, 255}


def test_default_detector_finds_a_synthetic_crack_in_any_layout(crack_photo):
    bgr, crack = crack_photo
    variants = {
        "bgr8": bgr,
        "gray8": to_gray8(bgr),
        "gray16": to_gray8(bgr).astype(np.uint16) * 257,
        "rgba8": np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)]),
    }
    masks = {k: detect_defects(v).mask for k, v in variants.items()}
    for k, m in masks.items():
        c = match_counts(m, crack)[2.0]
        assert c.recall > 0.3, k
        assert c.precision > 0.5, k
    assert np.array_equal(masks["gray8"], masks["gray16"])
    det = detect_defects(bgr, name="p1")
    assert {r["type"] for r in det.defects} >= {"crack"}
    assert all(r["image"] == "p1" for r in det.defects)


def test_shipped_model_finds_cracks_on_held_out_generated_photos():
    """Eight generated photos the shipped model never saw (seed 99; it was trained on
    seed 0): summed 2 px F1 0.52 for the model of 2026-12-23, 0.53 for the one before."""
    from bridge_pipeline.defects.scoring import summed_scores
    from bridge_pipeline.defects.synthetic import synthetic_training_set

    data = synthetic_training_set(8, seed=99)
    s = summed_scores([match_counts(detect_defects(b).mask, lab) for b, lab in data])[2.0]
    assert s.f1 >= 0.45 and s.precision >= 0.4 and s.recall >= 0.4


def test_tiling_bounds_memory_without_breaking_results(crack_photo):
    bgr, _ = crack_photo
    big = np.tile(bgr, (2, 2, 1))  # 512 x 512
    whole = detect_defects(big)
    tiled = detect_defects(big, DetectorConfig(tile_px=256, tile_overlap_px=64))
    assert tiled.mask.shape == whole.mask.shape
    assert whole.mask.any()
    assert match_counts(tiled.mask, whole.mask)[2.0].f1 > 0.8


def test_report_detector_returns_a_binary_mask(crack_photo):
    bgr, crack = crack_photo
    det = detect_defects(bgr, DetectorConfig(detector="report"))
    assert set(np.unique(det.mask)) <= {0, 255}
    assert match_counts(det.mask, crack)[5.0].recall > 0.2


def test_spall_flagger_types_a_dark_rough_patch():
    import dataclasses

    import cv2

    rng = np.random.default_rng(1)
    img = (150 + rng.normal(0, 3, (512, 512))).astype(np.float32)
    patch = np.zeros((512, 512), np.uint8)
    cv2.circle(patch, (256, 256), 60, 1, -1)
    rough = 70 + rng.normal(0, 25, (512, 512))
    img = np.where(patch > 0, rough, img).clip(0, 255).astype(np.uint8)
    config = DetectorConfig()
    assert detect_defects(img, config).defects == [] or all(
        r["type"] != "spall" for r in detect_defects(img, config).defects
    )
    on = dataclasses.replace(config, spall=dataclasses.replace(config.spall, enabled=True))
    rows = detect_defects(img, on).defects
    spalls = [r for r in rows if r["type"] == "spall"]
    assert len(spalls) == 1
    assert abs(spalls[0]["centroid_x_px"] - 256) < 10 and spalls[0]["area_px"] > 8000
