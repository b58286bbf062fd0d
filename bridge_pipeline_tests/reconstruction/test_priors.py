"""The camera prior read from a photo's EXIF and DJI XMP."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import ExifTags, Image
from PIL.TiffImagePlugin import IFDRational

from bridge_pipeline.reconstruction.priors import camera_prior, prior_params


def _photo(
    path: Path,
    *,
    size=(400, 300),
    focal_mm=None,
    focal35=None,
    fp_xres=None,
    unit=3,
    model="FC330",
    exif_width=None,
    xmp: dict | None = None,
) -> Path:
    ex = Image.Exif()
    ex[ExifTags.Base.Make] = "DJI"
    ex[ExifTags.Base.Model] = model
    e = ex.get_ifd(ExifTags.IFD.Exif)
    if focal_mm is not None:
        e[ExifTags.Base.FocalLength] = IFDRational(round(focal_mm * 100), 100)
    if focal35 is not None:
        e[ExifTags.Base.FocalLengthIn35mmFilm] = focal35
    if fp_xres is not None:
        e[ExifTags.Base.FocalPlaneXResolution] = IFDRational(round(fp_xres * 1000), 1000)
        e[ExifTags.Base.FocalPlaneResolutionUnit] = unit
    if exif_width is not None:
        e[ExifTags.Base.ExifImageWidth] = exif_width
    kw = {"exif": ex.tobytes()}
    if xmp:
        fields = " ".join(f'drone-dji:{k}="{v}"' for k, v in xmp.items())
        kw["xmp"] = (
            '<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="http://www.w3.org/1999/'
            '02/22-rdf-syntax-ns#"><rdf:Description xmlns:drone-dji="http://www.dji.com/'
            f'drone-dji/1.0/" {fields}/></rdf:RDF></x:xmpmeta>'
        ).encode()
    Image.new("RGB", size, (120, 120, 120)).save(path, "JPEG", **kw)
    return path


def test_dji_calibration_comes_first(tmp_path):
    p = _photo(
        tmp_path / "a.jpg",
        focal_mm=3.61,
        fp_xres=400 / 0.617,
        xmp={
            "CalibratedFocalLength": "231.5",
            "CalibratedOpticalCenterX": "201.0",
            "CalibratedOpticalCenterY": "149.5",
        },
    )
    prior = camera_prior(p)
    assert prior.source == "dji_calibrated"
    assert (prior.focal_px, prior.cx_px, prior.cy_px) == (231.5, 201.0, 149.5)


def test_dewarp_data_gives_the_focal_and_the_centre_offset(tmp_path):
    p = _photo(
        tmp_path / "a.jpg",
        xmp={"DewarpData": "2020-01-01;230.0,232.0,3.0,-2.0,-0.27,0.11,0,0,-0.03"},
    )
    prior = camera_prior(p)
    assert prior.source == "dji_calibrated"
    assert prior.focal_px == pytest.approx(231.0)
    assert (prior.cx_px, prior.cy_px) == (203.0, 148.0)


def test_focal_plane_resolution_gives_the_pixel_pitch(tmp_path):
    # 3.61 mm on a 6.17 mm wide sensor of 400 px: 234.0 px
    p = _photo(tmp_path / "a.jpg", focal_mm=3.61, fp_xres=400 / 0.617, unit=3)
    prior = camera_prior(p)
    assert prior.source == "exif_focal_plane"
    assert prior.focal_px == pytest.approx(3.61 * 400 / 6.17, rel=1e-3)


def test_a_resized_photo_scales_the_focal_plane_prior(tmp_path):
    # EXIF written for the 4000 px original, delivered at 400 px
    p = _photo(tmp_path / "a.jpg", focal_mm=3.61, fp_xres=4000 / 0.617, exif_width=4000)
    assert camera_prior(p).focal_px == pytest.approx(3.61 * 400 / 6.17, rel=1e-3)


def test_sensor_table_for_a_known_drone_camera(tmp_path):
    p = _photo(tmp_path / "a.jpg", focal_mm=3.61, model="FC330")
    prior = camera_prior(p)
    assert prior.source == "sensor_table" and "6.17 mm" in prior.detail
    assert prior.focal_px == pytest.approx(3.61 * 400 / 6.17, rel=1e-6)


def test_35mm_equivalent_on_the_diagonal(tmp_path):
    p = _photo(tmp_path / "a.jpg", focal35=24, model="UNKNOWN-CAM")
    prior = camera_prior(p)
    assert prior.source == "exif_35mm"
    assert prior.focal_px == pytest.approx(24 * 500 / 43.2666, rel=1e-4)


def test_nothing_usable_says_so(tmp_path):
    p = _photo(tmp_path / "a.jpg", focal_mm=3.61, model="UNKNOWN-CAM")  # mm, no sensor size
    prior = camera_prior(p)
    assert prior.source == "none" and prior.focal_px is None
    assert prior_params(prior, "SIMPLE_RADIAL", 400, 300) is None


def test_a_nonsense_value_is_ignored(tmp_path):
    p = _photo(tmp_path / "a.jpg", xmp={"CalibratedFocalLength": "5"}, focal35=24, model="X")
    assert camera_prior(p).source == "exif_35mm"


def test_prior_params_follow_the_model(tmp_path):
    p = _photo(
        tmp_path / "a.jpg",
        xmp={
            "CalibratedFocalLength": "231.5",
            "CalibratedOpticalCenterX": "201.0",
            "CalibratedOpticalCenterY": "149.5",
        },
    )
    prior = camera_prior(p)
    assert prior_params(prior, "SIMPLE_RADIAL", 400, 300) == [231.5, 201.0, 149.5, 0.0]
    assert prior_params(prior, "PINHOLE", 400, 300) == [231.5, 231.5, 201.0, 149.5]
