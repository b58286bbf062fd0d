"""EXIF (and DJI-style XMP) for the synthetic photos, written and read with Pillow.

Tags written: Make, Model, Software, DateTime, Orientation; ExposureTime, FNumber, ISO,
DateTimeOriginal/Digitized, OffsetTimeOriginal, SubSecTimeOriginal, FocalLength,
FocalLengthIn35mmFilm, FocalPlaneX/YResolution (so the sensor width is recoverable),
PixelX/YDimension; GPS version, latitude, longitude, altitude (WGS 84 ellipsoidal height,
see :mod:`.geo`), UTC time and date stamps, map datum and the horizontal positioning
error. The XMP packet carries DJI's ``drone-dji`` gimbal and flight angles and the
absolute and relative altitudes, as DJI drones write them.
"""

from __future__ import annotations

import datetime as dt
import math
from fractions import Fraction

from PIL import ExifTags, Image
from PIL.TiffImagePlugin import IFDRational

from bridge_pipeline.synthetic.camera import CameraIntrinsics, CameraPreset

__all__ = ["build_exif", "build_xmp", "read_gps"]

_SOFTWARE = "bridge_pipeline.synthetic"


def _rat(x: float, denom: int = 10000) -> IFDRational:
    f = Fraction(x).limit_denominator(denom)
    return IFDRational(f.numerator, f.denominator)


def _dms(deg: float) -> tuple[IFDRational, IFDRational, IFDRational]:
    """Degrees to (deg, min, sec) rationals; seconds to 1e-5 arc-second (0.3 mm)."""
    a = abs(deg)
    d = int(a)
    m = int((a - d) * 60)
    s = (a - d - m / 60.0) * 3600.0
    return IFDRational(d, 1), IFDRational(m, 1), IFDRational(round(s * 100000), 100000)


def build_exif(
    *,
    preset: CameraPreset,
    intr: CameraIntrinsics,
    capture_local: dt.datetime,
    lat_deg: float,
    lon_deg: float,
    height_m: float,
    h_error_m: float,
    exposure_s: float,
    iso: int,
    f_number: float = 5.6,
    focal_scale: float = 1.0,
) -> bytes:
    """EXIF bytes for ``Image.save(..., exif=...)``. ``capture_local`` must be tz-aware.

    ``focal_scale`` scales the focal length written (``FocalLength`` and
    ``FocalLengthIn35mmFilm``): a camera whose EXIF misstates its lens."""
    if capture_local.tzinfo is None:
        raise ValueError("capture_local must be timezone-aware")
    ex = Image.Exif()
    stamp = capture_local.strftime("%Y:%m:%d %H:%M:%S")
    ex[ExifTags.Base.Make] = preset.make
    ex[ExifTags.Base.Model] = preset.model
    ex[ExifTags.Base.Software] = _SOFTWARE
    ex[ExifTags.Base.DateTime] = stamp
    ex[ExifTags.Base.Orientation] = 1
    e = ex.get_ifd(ExifTags.IFD.Exif)
    e[ExifTags.Base.ExposureTime] = _rat(exposure_s, 100000)
    e[ExifTags.Base.FNumber] = _rat(f_number, 100)
    e[ExifTags.Base.ISOSpeedRatings] = int(iso)
    e[ExifTags.Base.DateTimeOriginal] = stamp
    e[ExifTags.Base.DateTimeDigitized] = stamp
    off = capture_local.utcoffset() or dt.timedelta(0)
    mins = int(off.total_seconds() // 60)
    e[ExifTags.Base.OffsetTimeOriginal] = (
        f"{'+' if mins >= 0 else '-'}{abs(mins) // 60:02d}:{abs(mins) % 60:02d}"
    )
    e[ExifTags.Base.SubsecTimeOriginal] = f"{capture_local.microsecond // 10000:02d}"
    e[ExifTags.Base.FocalLength] = _rat(intr.focal_length_mm * focal_scale, 100)
    e[ExifTags.Base.FocalLengthIn35mmFilm] = round(intr.focal_length_35mm * focal_scale)
    # resolution unit 3 = centimetre
    e[ExifTags.Base.FocalPlaneXResolution] = _rat(intr.width_px / (intr.sensor_width_mm / 10), 1000)
    e[ExifTags.Base.FocalPlaneYResolution] = _rat(
        intr.height_px / (intr.sensor_height_mm / 10), 1000
    )
    e[ExifTags.Base.FocalPlaneResolutionUnit] = 3
    e[ExifTags.Base.ExifImageWidth] = intr.width_px
    e[ExifTags.Base.ExifImageHeight] = intr.height_px
    g = ex.get_ifd(ExifTags.IFD.GPSInfo)
    utc = capture_local.astimezone(dt.UTC)
    g[ExifTags.GPS.GPSVersionID] = b"\x02\x03\x00\x00"
    g[ExifTags.GPS.GPSLatitudeRef] = "N" if lat_deg >= 0 else "S"
    g[ExifTags.GPS.GPSLatitude] = _dms(lat_deg)
    g[ExifTags.GPS.GPSLongitudeRef] = "E" if lon_deg >= 0 else "W"
    g[ExifTags.GPS.GPSLongitude] = _dms(lon_deg)
    g[ExifTags.GPS.GPSAltitudeRef] = b"\x00" if height_m >= 0 else b"\x01"
    g[ExifTags.GPS.GPSAltitude] = IFDRational(round(abs(height_m) * 1000), 1000)
    g[ExifTags.GPS.GPSTimeStamp] = (
        IFDRational(utc.hour, 1),
        IFDRational(utc.minute, 1),
        IFDRational(round((utc.second + utc.microsecond * 1e-6) * 100), 100),
    )
    g[ExifTags.GPS.GPSDateStamp] = utc.strftime("%Y:%m:%d")
    g[ExifTags.GPS.GPSMapDatum] = "WGS-84"
    g[ExifTags.GPS.GPSHPositioningError] = _rat(h_error_m, 100)
    return ex.tobytes()


def build_xmp(
    *,
    gimbal_yaw_deg: float,
    gimbal_pitch_deg: float,
    gimbal_roll_deg: float,
    absolute_altitude_m: float,
    relative_altitude_m: float,
) -> bytes:
    """A DJI-style XMP packet (``drone-dji`` namespace)."""
    fields = {
        "AbsoluteAltitude": f"{absolute_altitude_m:+.2f}",
        "RelativeAltitude": f"{relative_altitude_m:+.2f}",
        "GimbalRollDegree": f"{gimbal_roll_deg:+.2f}",
        "GimbalYawDegree": f"{_signed(gimbal_yaw_deg):+.2f}",
        "GimbalPitchDegree": f"{gimbal_pitch_deg:+.2f}",
        "FlightRollDegree": "+0.00",
        "FlightYawDegree": f"{_signed(gimbal_yaw_deg):+.2f}",
        "FlightPitchDegree": "+0.00",
    }
    attrs = "\n".join(f'   drone-dji:{k}="{v}"' for k, v in fields.items())
    return (
        '<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>\n'
        '<x:xmpmeta xmlns:x="adobe:ns:meta/">\n'
        ' <rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n'
        '  <rdf:Description rdf:about="" xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/"\n'
        f"{attrs}/>\n"
        " </rdf:RDF>\n"
        "</x:xmpmeta>\n"
        '<?xpacket end="w"?>'
    ).encode()


def _signed(deg: float) -> float:
    d = math.fmod(deg, 360.0)
    return d - 360.0 if d > 180.0 else (d + 360.0 if d <= -180.0 else d)


def read_gps(path) -> tuple[float, float, float]:
    """Latitude (deg), longitude (deg) and altitude (m) from a JPEG's EXIF, via Pillow."""
    with Image.open(path) as im:
        g = im.getexif().get_ifd(ExifTags.IFD.GPSInfo)
    if not g:
        raise ValueError(f"{path}: no GPS EXIF")

    def deg(v) -> float:
        return float(v[0]) + float(v[1]) / 60.0 + float(v[2]) / 3600.0

    lat = deg(g[ExifTags.GPS.GPSLatitude]) * (-1 if g[ExifTags.GPS.GPSLatitudeRef] == "S" else 1)
    lon = deg(g[ExifTags.GPS.GPSLongitude]) * (-1 if g[ExifTags.GPS.GPSLongitudeRef] == "W" else 1)
    ref = g.get(ExifTags.GPS.GPSAltitudeRef, b"\x00")
    alt = float(g[ExifTags.GPS.GPSAltitude]) * (-1 if ref in (b"\x01", 1) else 1)
    return lat, lon, alt
