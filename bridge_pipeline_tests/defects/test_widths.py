"""Photometric crack widths: below a pixel, independent of blur."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bridge_pipeline.defects.widths import (
    linear_gray,
    median_along,
    photometric_widths,
    smooth_along,
)


def _crack_image(width_px: float, *, blur: float = 0.0, dark: float = 0.2, angle_deg: float = 0.0):
    """A straight crack through the middle of a 64 x 64 grey patch, by pixel coverage
    (supersampled 16x), then display-encoded to 8 bits."""
    ss = 16
    n = 64 * ss
    yy, xx = (np.mgrid[0:n, 0:n] + 0.5) / ss
    a = np.radians(angle_deg)
    d = np.abs((xx - 32) * -np.sin(a) + (yy - 32) * np.cos(a))
    inside = (d < width_px / 2).astype(np.float32)
    cover = cv2.resize(inside, (64, 64), interpolation=cv2.INTER_AREA)
    lin = 0.5 * (1.0 - (1.0 - dark) * cover)
    if blur:
        lin = cv2.GaussianBlur(lin, (0, 0), blur)
    return np.clip(255 * lin ** (1 / 2.2) + 0.5, 0, 255).astype(np.uint8)


def _along_the_middle():
    """Skeleton pixels of the horizontal crack of :func:`_crack_image` and the direction
    across it."""
    xs = np.arange(12, 52)
    return (np.full(len(xs), 32), xs), np.tile([[0.0, 1.0]], (len(xs), 1))


@pytest.mark.parametrize("width", [0.3, 0.6, 1.0, 2.5])
@pytest.mark.parametrize("blur", [0.0, 0.8])
def test_width_below_a_pixel_is_read_from_the_darkening(width, blur):
    img = _crack_image(width, blur=blur)
    (ys, xs), across = _along_the_middle()
    mask_w = np.full(len(xs), max(1.0, np.ceil(width)))
    w, ratio = photometric_widths(linear_gray(img), (ys, xs), across, mask_w, dark_ratio=0.2)
    assert ratio == 0.2  # nothing resolved: the given ratio is used
    assert abs(np.median(w) - width) < 0.12 + 0.05 * width, np.median(w)


def test_resolved_crack_gives_its_own_dark_ratio():
    img = _crack_image(6.0, dark=0.3)
    (ys, xs), across = _along_the_middle()
    w, ratio = photometric_widths(linear_gray(img), (ys, xs), across, np.full(len(xs), 6.0))
    assert abs(ratio - 0.3) < 0.05
    assert abs(np.median(w) - 6.0) < 0.4


def test_a_mask_wider_than_a_blurred_crack_does_not_pale_its_inside():
    # A 2.5 px crack under a 0.8 px blur never gets as dark as its inside; with a 4 px mask
    # its minimum was taken for the inside's darkness and it read 3.1 px.
    img = _crack_image(2.5, blur=0.8)
    (ys, xs), across = _along_the_middle()
    w, ratio = photometric_widths(linear_gray(img), (ys, xs), across, np.full(len(xs), 4.0))
    assert ratio == 0.2
    assert abs(np.median(w) - 2.5) < 0.12 + 0.05 * 2.5, np.median(w)


def test_oblique_crack_with_its_across_direction():
    img = _crack_image(0.8, angle_deg=30.0)
    t = np.arange(-18, 18)
    xs = np.round(32 + t * np.cos(np.radians(30))).astype(int)
    ys = np.round(32 + t * np.sin(np.radians(30))).astype(int)
    n = np.array([-np.sin(np.radians(30)), np.cos(np.radians(30))])
    w, _ = photometric_widths(
        linear_gray(img), (ys, xs), np.tile(n, (len(xs), 1)), np.full(len(xs), 2.0)
    )
    assert abs(np.median(w) - 0.8) < 0.2


def test_empty_skeleton():
    w, ratio = photometric_widths(
        np.zeros((8, 8), np.float32),
        (np.zeros(0, int), np.zeros(0, int)),
        np.zeros((0, 2)),
        np.zeros(0),
    )
    assert w.shape == (0,) and ratio > 0


def test_texture_noise_does_not_add_to_the_width():
    """Concrete texture beside a thin crack is as often lighter as darker than its
    surroundings: on average it must not add to the width (clipping the darkening at
    zero made it read 0.1 px wider here)."""
    img = _crack_image(0.4)
    xs = np.arange(8, 56)
    ys = np.full(len(xs), 32)
    across = np.tile([[0.0, 1.0]], (len(xs), 1))

    def mean_width(photo):
        w, _ = photometric_widths(
            linear_gray(photo), (ys, xs), across, np.full(len(xs), 1.0), smooth_px=0
        )
        assert np.isfinite(w).mean() > 0.8
        return float(np.nanmean(w))

    clean = mean_width(img)
    noisy = []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        noise = cv2.GaussianBlur(rng.normal(0.0, 14.0, img.shape).astype(np.float32), (0, 0), 0.7)
        noisy.append(mean_width(np.clip(img + noise, 0, 255).astype(np.uint8)))
    assert abs(np.mean(noisy) - clean) < 0.05, (np.mean(noisy), clean)


def test_widths_are_averaged_along_the_crack():
    ys = np.full(9, 5)
    xs = np.arange(9)
    values = np.array([1.0, 1, 1, 1, 5, 1, 1, 1, 1])
    out = smooth_along(values, (ys, xs), 2)
    assert out[4] == pytest.approx(9.0 / 5.0)
    assert out[0] == pytest.approx(1.0)
    assert np.array_equal(smooth_along(values, (ys, xs), 0), values)


def test_running_median_ignores_a_short_spike():
    ys = np.full(21, 5)
    xs = np.arange(21)
    values = np.ones(21)
    values[10:12] = 9.0  # a junction or a stain: two pixels
    out = median_along(values, (ys, xs), 3)
    assert np.allclose(out, 1.0)
    assert smooth_along(values, (ys, xs), 3)[10] > 2.0  # a running mean does not


def test_a_crack_along_a_shadow_edge_gives_no_width():
    img = _crack_image(0.6).astype(np.float32)
    img[:31, :] *= 0.6  # one side of the crack in shadow
    (ys, xs), across = _along_the_middle()
    w, _ = photometric_widths(
        linear_gray(img.astype(np.uint8)), (ys, xs), across, np.full(len(xs), 1.0)
    )
    assert np.isnan(w).all()


def test_a_narrow_margin_leaves_a_dark_line_beside_the_crack_out():
    # A form-tie line or a second crack 3 px from the crack: a window 2 px past the
    # 2 px mask takes part of its darkening into the width, 1 px past it does not.
    img = _crack_image(0.6, blur=0.5).astype(np.float32)
    beside = _crack_image(1.0, blur=0.5).astype(np.float32)
    img = np.minimum(img, np.roll(beside, 3, axis=0)).astype(np.uint8)
    (ys, xs), across = _along_the_middle()
    mask_w = np.full(len(xs), 2.0)
    lin = linear_gray(img)
    wide = np.median(photometric_widths(lin, (ys, xs), across, mask_w, margin_px=2.0)[0])
    narrow = np.median(photometric_widths(lin, (ys, xs), across, mask_w, margin_px=1.0)[0])
    assert wide > 0.6 + 0.3, wide
    assert abs(narrow - 0.6) < 0.15, narrow
