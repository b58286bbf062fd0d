import shutil

import pandas as pd
import pytest
from PIL import Image

from bridge_pipeline.core.landing import inspect_upload, write_ready
from bridge_pipeline.images import IngestError, build_catalogue, ingest_upload, read_image_info
from bridge_pipeline.images.exif import ImageReadError
from bridge_pipeline_tests.factories import make_upload, write_jpeg


@pytest.mark.shared_data
def test_real_exif_gps_from_opensfm_lund(shared_data):
    images = sorted((shared_data / "gps" / "opensfm_lund" / "images").glob("*.jpg"))[:5]
    assert images, "lund images missing"
    for p in images:
        info = read_image_info(p)
        assert info.has_gps
        # Lund, Sweden
        assert 55.6 < info.gps_latitude < 55.8 and 13.1 < info.gps_longitude < 13.3
        assert {info.width, info.height} == {1024, 768}
        assert info.focal_length_mm == pytest.approx(4.3)  # iPhone 4S


def test_gps_sign_and_fields_round_trip(tmp_path):
    p = write_jpeg(tmp_path / "a.jpg", gps=(-33.5, -70.25, -12.5))
    info = read_image_info(p)
    assert info.gps_latitude == pytest.approx(-33.5, abs=1e-6)
    assert info.gps_longitude == pytest.approx(-70.25, abs=1e-6)
    assert info.gps_altitude_m == pytest.approx(-12.5)
    assert (info.camera_make, info.camera_model, info.focal_length_mm, info.focal_length_35mm) == (
        "DJI",
        "FC6310",
        8.8,
        24.0,
    )


def test_dji_xmp_gimbal(tmp_path):
    p = write_jpeg(tmp_path / "a.jpg")
    xmp = (
        '<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF><rdf:Description '
        'drone-dji:RelativeAltitude="+35.20" drone-dji:GimbalPitchDegree="-30.5" '
        'drone-dji:GimbalYawDegree="+120.0" drone-dji:GimbalRollDegree="0.0" '
        'drone-dji:FlightYawDegree="118.4"/></rdf:RDF></x:xmpmeta>'
    )
    with Image.open(p) as im:
        im.load()
        im.save(tmp_path / "b.jpg", exif=im.getexif(), xmp=xmp.encode())
    info = read_image_info(tmp_path / "b.jpg")
    assert info.relative_altitude_m == pytest.approx(35.2)
    assert info.gimbal_pitch_deg == pytest.approx(-30.5)
    assert info.gimbal_yaw_deg == pytest.approx(120.0)
    assert info.flight_yaw_deg == pytest.approx(118.4)


def test_bad_files_are_classified(tmp_path):
    good = write_jpeg(tmp_path / "good.jpg", size=(256, 192))
    (tmp_path / "empty.jpg").write_bytes(b"")
    (tmp_path / "cut.jpg").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    (tmp_path / "text.jpg").write_text("this is not an image")
    reasons = {}
    for name in ("empty.jpg", "cut.jpg", "text.jpg"):
        with pytest.raises(ImageReadError) as err:
            read_image_info(tmp_path / name)
        reasons[name] = err.value.reason
    assert reasons == {"empty.jpg": "truncated", "cut.jpg": "truncated", "text.jpg": "not_an_image"}


def test_catalogue_excludes_with_reasons_and_keeps_no_exif_images(tmp_path):
    up = make_upload(tmp_path, n_images=3)
    shutil.copy(up / "DJI_0000.JPG", up / "DJI_0000_copy.JPG")
    write_jpeg(up / "other_cam.jpg", make="Canon", model="EOS R5", seed=7)
    Image.new("RGB", (32, 32), (90, 90, 90)).save(up / "noexif.jpg")
    (up / "zero.jpg").write_bytes(b"")
    (up / "text.JPEG").write_text("hello")
    gray16 = Image.new("I;16", (40, 30))
    gray16.save(up / "thermal.png")
    write_ready(up)
    res = build_catalogue(up, list(inspect_upload(up).images))
    reasons = dict(zip(res.excluded["file"], res.excluded["reason"], strict=True))
    assert reasons == {
        "DJI_0000_copy.JPG": "duplicate",
        "other_cam.jpg": "different_camera",
        "text.JPEG": "not_an_image",
        "zero.jpg": "truncated",
    }
    cat = res.catalogue.set_index("file")
    assert set(cat.index) == {
        "DJI_0000.JPG",
        "DJI_0001.JPG",
        "DJI_0002.JPG",
        "noexif.jpg",
        "thermal.png",
    }
    assert not cat.loc["noexif.jpg", "has_gps"] and cat.loc["DJI_0001.JPG", "has_gps"]
    assert cat.loc["thermal.png", "bit_depth"] == 16
    assert res.camera == ("DJI", "FC6310")
    assert res.gps_coverage == pytest.approx(3 / 5)


def test_photos_whose_names_differ_only_in_the_suffix_keep_one_mask_each(tmp_path):
    """``a.jpg`` and ``a.png`` would write the same mask: the second is left out and
    kept, with the reason; photos of the same name in different folders are both kept."""
    up = make_upload(tmp_path, n_images=1)
    write_jpeg(up / "DJI_0000.jpeg", seed=3)
    (up / "a").mkdir()
    (up / "b").mkdir()
    write_jpeg(up / "a" / "DJI_0009.JPG", seed=4)
    write_jpeg(up / "b" / "DJI_0009.JPG", seed=5)
    write_ready(up)
    res = build_catalogue(up, list(inspect_upload(up).images))
    reasons = dict(zip(res.excluded["file"], res.excluded["reason"], strict=True))
    assert reasons == {"DJI_0000.jpeg": "same_name"}
    assert "DJI_0000.JPG" in res.excluded["detail"].iloc[0]
    assert set(res.catalogue["file"]) == {"DJI_0000.JPG", "a/DJI_0009.JPG", "b/DJI_0009.JPG"}


def test_ingest_writes_tables_and_refuses_empty(tmp_path):
    up = make_upload(tmp_path / "landing", n_images=2)
    out = tmp_path / "out"
    out.mkdir()
    res = ingest_upload(inspect_upload(up), out)
    cat = pd.read_parquet(out / "catalogue.parquet")
    assert list(cat["file"]) == ["DJI_0000.JPG", "DJI_0001.JPG"] and res.n_images == 2
    for col in (
        "sha256",
        "bytes",
        "width",
        "height",
        "camera_make",
        "camera_model",
        "focal_length_mm",
        "focal_length_35mm",
        "capture_time",
        "gps_latitude",
        "gps_longitude",
        "gps_altitude_m",
        "relative_altitude_m",
        "gimbal_pitch_deg",
        "has_gps",
    ):
        assert col in cat.columns
    assert (out / "images" / "DJI_0000.JPG").read_bytes() == (up / "DJI_0000.JPG").read_bytes()
    assert (out / "flight.json").is_file() and (out / "contact_sheet.jpg").is_file()
    assert pd.read_parquet(out / "excluded.parquet").empty

    bad = tmp_path / "landing" / "B2" / "2026-05-01"
    bad.mkdir(parents=True)
    (bad / "a.jpg").write_text("x")
    write_ready(bad)
    with pytest.raises(IngestError, match=r"no usable image.*a\.jpg: not a JPEG"):
        ingest_upload(inspect_upload(bad), tmp_path / "out2")
