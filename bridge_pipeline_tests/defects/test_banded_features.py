"""The banded feature path used for detection equals the whole-image maps used in training."""

import numpy as np
import pytest

from bridge_pipeline.defects.features import (
    FeatureParams,
    candidate_features,
    candidate_pixels,
    compute_maps,
    pixel_features,
)


def _photo(shape, seed):
    rng = np.random.default_rng(seed)
    img = rng.normal(128, 12, shape).clip(0, 255).astype(np.uint8)
    # a few dark ridges of different widths across band boundaries
    for k, w in enumerate((1, 3, 6)):
        r = 20 + 37 * k
        img[r : r + w, 10:-10] = 60
        img[10:-10, 25 + 41 * k : 25 + 41 * k + w] = 70
    return img


@pytest.mark.parametrize("shape", [(131, 197), (64, 64), (257, 130), (9, 300)])
def test_candidate_features_equal_the_whole_image_path(shape):
    params = FeatureParams()
    gray = _photo(shape, seed=shape[0])
    maps = compute_maps(gray, params)
    cand = candidate_pixels(maps, params)
    expected = pixel_features(maps, cand, params)
    got_cand, got = candidate_features(gray, params)
    assert len(cand) > 0 or shape[0] < 16
    np.testing.assert_array_equal(got_cand.rows, cand.rows)
    np.testing.assert_array_equal(got_cand.cols, cand.cols)
    for a, b in zip(got_cand.flat, cand.flat, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got, expected)


def test_on_a_synthetic_cracked_photo():
    from bridge_pipeline.defects.synthetic import synthetic_photo

    params = FeatureParams()
    gray, _ = synthetic_photo(np.random.default_rng(5), (700, 530), n_cracks=3)
    gray = np.asarray(gray)
    if gray.ndim == 3:
        gray = gray[..., 0]
    maps = compute_maps(gray.astype(np.uint8), params)
    cand = candidate_pixels(maps, params)
    assert len(cand) > 1000
    got_cand, got = candidate_features(gray.astype(np.uint8), params)
    np.testing.assert_array_equal(got_cand.rows, cand.rows)
    np.testing.assert_array_equal(got, pixel_features(maps, cand, params))
