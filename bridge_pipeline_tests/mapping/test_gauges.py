"""Site crack-width readings: reading the file, and calibrating photometric widths."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pycolmap
import pytest

from bridge_pipeline.defects.measure import measure_defects
from bridge_pipeline.mapping import (
    CameraView,
    Cloud,
    GaugeError,
    MappingConfig,
    calibrate_defects,
    fit_width_calibration,
    merge_observations,
    observe_image,
    read_crack_gauges,
    widths_at_marks,
)

W, H, F = 1200, 900, 1000.0
SS = 4  # supersampling of the rendered photo


def _view(name, centre, look_at, scale=1):
    centre, look_at = np.asarray(centre, float), np.asarray(look_at, float)
    z = look_at - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, (0.0, 0.0, 1.0))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    cam = pycolmap.Camera(
        model="SIMPLE_PINHOLE",
        width=W * scale,
        height=H * scale,
        params=[F * scale, W * scale / 2, H * scale / 2],
    )
    return CameraView(name=name, camera=cam, rotation=r, translation=-r @ centre)


def _band(view, p0, p1, width_m):
    """1 where the pixel's centre sees the wall y = 3 within ``width_m / 2`` of the
    segment p0-p1 (exact, by ray casting the pixels around it)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    out = np.zeros((view.height, view.width), np.float32)
    ends = np.asarray(view.camera.img_from_cam(view.to_camera(np.stack([p0, p1]))), float)
    pad = 8 + width_m * view.focal_px / 1.0
    x0, y0 = np.floor(ends.min(axis=0) - pad).astype(int)
    x1, y1 = np.ceil(ends.max(axis=0) + pad).astype(int)
    gx, gy = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
    uv = np.stack([gx.ravel() + 0.5, gy.ravel() + 0.5], axis=1)
    d = view.rays(uv) @ view.rotation  # local-frame directions
    c = view.centre_local
    hit = c + d * ((3.0 - c[1]) / d[:, 1])[:, None]
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    t = np.clip((hit - p0) @ axis, 0.0, np.linalg.norm(p1 - p0))
    dist = np.linalg.norm(hit - (p0 + t[:, None] * axis), axis=1)
    out[gy.ravel(), gx.ravel()] = dist < width_m / 2
    return out


# Cracks on the wall: (start, end, opening m). The photo shows each with a darkened
# margin 1.5 mm each side at 0.6 strength, so it reads 1.8 mm wider than the opening.
CRACKS = [
    ((-0.30, 3.0, 1.10), (-0.05, 3.0, 1.12), 0.0005),
    ((0.05, 3.0, 1.10), (0.30, 3.0, 1.12), 0.0010),
    ((-0.30, 3.0, 1.60), (-0.05, 3.0, 1.62), 0.0020),
    ((0.05, 3.0, 1.60), (0.30, 3.0, 1.62), 0.0015),
]
MARGIN_M = 0.0015


def _scene():
    centre, look = (0.0, 1.5, 1.35), (0.0, 3.0, 1.35)
    view = _view("v", centre, look)
    fine = _view("v", centre, look, SS)
    core = np.zeros((H * SS, W * SS), np.float32)
    outer = np.zeros_like(core)
    mask = np.zeros((H, W), np.uint8)
    for p0, p1, w in CRACKS:
        core = np.maximum(core, _band(fine, p0, p1, w))
        outer = np.maximum(outer, _band(fine, p0, p1, w + 2 * MARGIN_M))
        mask |= _band(view, p0, p1, max(w, 0.0016)).astype(np.uint8)  # >= a pixel: as detected
    c = cv2.resize(core, (W, H), interpolation=cv2.INTER_AREA)
    o = cv2.resize(outer, (W, H), interpolation=cv2.INTER_AREA)
    dark = c + 0.6 * (o - c)
    linear = 0.5 * (1.0 - 0.85 * dark)
    srgb = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    gray = np.clip(255 * srgb + 0.5, 0, 255).astype(np.uint8)
    xs = np.arange(-1.0, 1.0, 0.01)
    zs = np.arange(0.6, 2.1, 0.01)
    gx, gz = np.meshgrid(xs, zs)
    pts = np.stack([gx.ravel(), np.full(gx.size, 3.0), gz.ravel()], axis=1)
    cloud = Cloud(pts, np.zeros(len(pts), np.int64))
    rows = measure_defects(mask * 255, image="v")
    for r in rows:
        r["type"] = "crack"
    return view, mask * 255, rows, gray, cloud


def _mark(view, p0, p1):
    mid = (np.asarray(p0) + np.asarray(p1)) / 2
    return np.asarray(view.camera.img_from_cam(view.to_camera(mid[None])), float)[0]


def test_readings_calibrate_the_other_cracks(tmp_path):
    view, mask, rows, gray, cloud = _scene()
    assert len(rows) == len(CRACKS)
    # the inspector read three of the four cracks
    lines = ["image,x_px,y_px,width_mm"]
    for p0, p1, w in CRACKS[:3]:
        x, y = _mark(view, p0, p1)
        lines.append(f"v.JPG,{x:.1f},{y:.1f},{1000 * w:.2f}")
    (tmp_path / "crack_gauges.csv").write_text("\n".join(lines) + "\n")
    gauges = read_crack_gauges(tmp_path / "crack_gauges.csv")
    cfg = MappingConfig(width_method="photometric")
    obs, counts = observe_image(view, mask, rows, cloud, cfg, gray=gray)
    assert counts["mapped"] == 4
    merged = merge_observations(obs, cfg)
    assert len(merged) == 4
    photo = widths_at_marks(gauges, {"v": view}, merged)
    assert sorted(photo) == [1, 2, 3]
    cal = fit_width_calibration(gauges, photo)
    # the margin adds 0.6 x 3 mm = 1.8 mm (and the default dark ratio, 0.2 where this
    # render's crack is at 0.15, about 6 % more of the photographed width)
    assert abs(cal.offset_mm - 1.8) < 0.4, cal.offset_mm
    assert cal.used == 3 and cal.residual_max_mm < 0.3
    calibrated = calibrate_defects(merged, cal)
    unread = next(
        m for m in calibrated if abs(m.centroid[0] - 0.175) < 0.05 and m.centroid[2] > 1.4
    )
    raw = next(
        m for m in merged if abs(m.centroid[0] - 0.175) < 0.05 and m.centroid[2] > 1.4
    ).max_width_mm
    assert raw > 1.5 + 1.0  # uncalibrated: the margin is in it
    assert abs(unread.max_width_mm - 1.5) < 0.3, unread.max_width_mm
    # the area is the length times the calibrated mean width, not the photographed one
    assert unread.area_m2 == pytest.approx(unread.length_m * unread.mean_width_mm / 1000)


def test_too_few_readings_on_cracks_is_refused(tmp_path):
    (tmp_path / "g.csv").write_text("image,x_px,y_px,width_mm\nv.JPG,10,10,0.3\nv.JPG,20,20,0.4\n")
    gauges = read_crack_gauges(tmp_path / "g.csv")
    with pytest.raises(GaugeError, match="at least 3"):
        fit_width_calibration(gauges, {1: (1.5, 1.0)})


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("image,x_px,width_mm\nv.JPG,1,0.3\n", "missing column"),
        ("image,x_px,y_px,width_mm\n", "no readings"),
        ("image,x_px,y_px,width_mm\nv.JPG,1,2,wide\n", "line 2: width_mm"),
        ("image,x_px,y_px,width_mm\nv.JPG,1,2,0.3\nv.JPG,1,2,-1\n", "line 3: width_mm"),
        ("image,x_px,y_px,width_mm\n,1,2,0.3\n", "line 2: no image"),
    ],
)
def test_bad_gauge_files_name_the_problem(tmp_path, text, match):
    (tmp_path / "g.csv").write_text(text)
    with pytest.raises(GaugeError, match=match):
        read_crack_gauges(tmp_path / "g.csv")


def test_calibration_never_makes_a_width_negative():
    gauges = pd.DataFrame(
        {"reading": [1, 2, 3], "image": "v", "x_px": 0.0, "y_px": 0.0, "width_mm": 0.2}
    )
    # the same excess at 1, 2 and 3 mm GSD: a margin in millimetres
    cal = fit_width_calibration(gauges, {1: (1.4, 1.0), 2: (1.5, 2.0), 3: (1.6, 3.0)})
    assert cal.model == "offset" and cal.per_gsd == 0.0
    assert cal.offset_mm == pytest.approx(1.3)
    assert cal.apply(1.0) == 0.0 and cal.apply(2.0) == pytest.approx(0.7)
    assert np.isnan(cal.apply(float("nan")))


def test_an_excess_that_grows_with_the_pixel_is_fitted_with_a_slope():
    # photos read 1.2 mm + 0.8 px too wide; one reading is wrong by 3 mm
    gsd = np.array([1.0, 1.2, 1.4, 1.6, 2.0, 2.2, 2.5, 3.0])
    opening = np.array([0.3, 0.5, 0.2, 1.0, 0.4, 1.5, 2.0, 0.8])
    photo = opening + 1.2 + 0.8 * gsd
    photo[4] += 3.0
    gauges = pd.DataFrame(
        {"reading": np.arange(1, 9), "image": "v", "x_px": 0.0, "y_px": 0.0,
         "width_mm": opening}
    )  # fmt: skip
    cal = fit_width_calibration(gauges, {i + 1: (photo[i], gsd[i]) for i in range(8)})
    assert cal.model == "offset + per_gsd x gsd"
    errs = [abs(cal.apply(0.8 + 1.2 + 0.8 * g, g) - 0.8) for g in (1.0, 2.0, 3.0)]
    assert max(errs) < 0.2, errs
    # one offset (the median excess) would be far off at 1 mm GSD
    flat = float(np.median(photo - opening))
    assert abs(1.2 + 0.8 * 1.0 - flat) > 0.5
    assert cal.residual_max_mm > 2.5  # the bad reading shows


def test_an_excess_in_pixels_is_chosen_when_it_fits_better():
    gsd = np.array([1.0, 1.5, 2.0, 3.0])
    opening = np.array([0.3, 0.5, 1.0, 0.4])
    photo = opening + 1.5 * gsd  # 1.5 px too wide, no margin
    gauges = pd.DataFrame(
        {"reading": np.arange(1, 5), "image": "v", "x_px": 0.0, "y_px": 0.0,
         "width_mm": opening}
    )  # fmt: skip
    cal = fit_width_calibration(gauges, {i + 1: (photo[i], gsd[i]) for i in range(4)})
    assert cal.model == "per_gsd x gsd" and cal.offset_mm == 0.0
    assert cal.per_gsd == pytest.approx(1.5)
    assert cal.apply(0.2 + 1.5 * 1.2, 1.2) == pytest.approx(0.2)


def _crack_views(opening_mm, resolutions_mm, margin_mm, per_px, truncated=()):
    from types import SimpleNamespace

    views = [
        SimpleNamespace(
            truncated=i in truncated,
            # a view cut by the frame reads some other part of the crack
            max_width_mm=(0.1 if i in truncated else opening_mm + margin_mm + per_px * r),
            gsd_mm=r,
            width_gsd_mm=r,
        )
        for i, r in enumerate(resolutions_mm)
    ]
    return SimpleNamespace(type="crack", observations=views)


def test_view_slope_is_what_a_crack_gains_per_pixel_between_its_views():
    from bridge_pipeline.mapping.gauges import view_slope

    cracks = [
        _crack_views(0.3, (1.1, 1.2, 2.8), 0.6, 0.8),
        _crack_views(1.5, (2.0, 3.0, 4.5), 0.6, 0.8, truncated=(2,)),
        _crack_views(0.5, (1.5, 2.9), 0.6, 0.8),
        _crack_views(2.0, (2.8, 3.0, 6.0, 6.1), 0.6, 0.8),
        _crack_views(0.8, (1.0, 1.5, 2.3, 3.5), 0.6, 0.8),
    ]
    s = view_slope(cracks)
    assert s is not None and s.per_gsd == pytest.approx(0.8)
    assert s.cracks == 5 and s.pairs == 14  # the cut view and near-equal pairs left out
    # two cracks seen from several distances are not enough to say
    assert view_slope(cracks[:2]) is None


def test_the_views_slope_lets_few_readings_at_one_resolution_calibrate_a_finer_photo():
    from bridge_pipeline.mapping.gauges import ViewSlope

    # photos read 0.6 mm + 0.8 px too wide; the five readings all come from photos at
    # about 2.8 mm/px, and the cracks to calibrate were photographed at 1.1 mm/px
    gsd = np.array([2.7, 2.8, 2.8, 2.9, 3.0])
    opening = np.array([0.3, 0.5, 0.2, 1.0, 0.4])
    photo = opening + 0.6 + 0.8 * gsd
    gauges = pd.DataFrame(
        {"reading": np.arange(1, 6), "image": "v", "x_px": 0.0, "y_px": 0.0,
         "width_mm": opening}
    )  # fmt: skip
    marks = {i + 1: (photo[i], gsd[i]) for i in range(5)}
    fine_true = 0.25
    fine_photo = fine_true + 0.6 + 0.8 * 1.1
    alone = fit_width_calibration(gauges, marks)
    assert abs(alone.apply(fine_photo, 1.1) - fine_true) > 0.3  # margin or share: wrong
    cal = fit_width_calibration(gauges, marks, ViewSlope(per_gsd=0.8, pairs=40, cracks=6))
    assert cal.per_gsd_source == "views" and cal.view_pairs == 40
    assert cal.per_gsd == pytest.approx(0.8) and cal.offset_mm == pytest.approx(0.6)
    assert cal.apply(fine_photo, 1.1) == pytest.approx(fine_true)


def test_readings_from_finer_photos_weigh_more_in_the_margin():
    from bridge_pipeline.mapping.gauges import ViewSlope

    # One reading from a 1.2 mm/px photo, four from photos near 2.9 mm/px whose excess
    # scatters by a share of their coarser pixel: the margin follows the fine reading
    # (weights 1 / resolution^2), not the median of the five.
    gsd = np.array([1.2, 2.8, 2.9, 3.0, 2.85])
    opening = np.array([0.4, 0.3, 0.5, 1.0, 0.6])
    noise = np.array([0.05, -0.6, -0.5, 0.9, -0.4])
    photo = opening + 0.6 + 0.8 * gsd + noise
    gauges = pd.DataFrame(
        {"reading": np.arange(1, 6), "image": "v", "x_px": 0.0, "y_px": 0.0,
         "width_mm": opening}
    )  # fmt: skip
    cal = fit_width_calibration(
        gauges, {i + 1: (photo[i], gsd[i]) for i in range(5)}, ViewSlope(0.8, 40, 6)
    )
    assert cal.offset_mm == pytest.approx(0.65)
    assert float(np.median(photo - opening - 0.8 * gsd)) == pytest.approx(0.2)  # unweighted
