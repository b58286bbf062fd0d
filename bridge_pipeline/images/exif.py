"""Read what an image file says about itself: size, camera, capture time, GPS, gimbal.

EXIF through Pillow (GPS IFD 0x8825, Exif IFD 0x8769); DJI's XMP ``drone-dji:``
fields (relative altitude, gimbal and flight angles) from the XMP packet. Every image
is decoded fully (at reduced DCT scale for JPEG) so a truncated file is caught here
rather than in reconstruction.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
import re
import warnings
from fractions import Fraction
from pathlib import Path
from typing import Any

from PIL import Image, UnidentifiedImageError

__all__ = ["ImageInfo", "ImageReadError", "max_image_pixels", "read_image_info"]

# The largest image a flight may hold, in megapixels. The largest survey cameras are
# about 100 MP (11,664 x 8,750); a bigger header is a mistake or a decompression bomb
# (a 140 KB PNG can claim 12,000^2 px and take 2 GB to decode).
# $BRIDGE_PIPELINE_MAX_IMAGE_MP overrides it.
DEFAULT_MAX_IMAGE_MP = 110.0


def max_image_pixels() -> int:
    """The pixel limit for one image (``$BRIDGE_PIPELINE_MAX_IMAGE_MP``, else 110 MP)."""
    mp = float(os.environ.get("BRIDGE_PIPELINE_MAX_IMAGE_MP", DEFAULT_MAX_IMAGE_MP))
    return int(mp * 1e6)


_GPS_IFD = 0x8825
_EXIF_IFD = 0x8769
# EXIF tag numbers
_MAKE, _MODEL, _DATETIME = 0x010F, 0x0110, 0x0132
_DATETIME_ORIGINAL, _FOCAL, _FOCAL35 = 0x9003, 0x920A, 0xA405
_FP_XRES, _FP_UNIT = 0xA20E, 0xA210
_GPS_LATREF, _GPS_LAT, _GPS_LONREF, _GPS_LON, _GPS_ALTREF, _GPS_ALT = 1, 2, 3, 4, 5, 6

_XMP_FIELDS = {
    "RelativeAltitude": "relative_altitude_m",
    "GimbalPitchDegree": "gimbal_pitch_deg",
    "GimbalYawDegree": "gimbal_yaw_deg",
    "GimbalRollDegree": "gimbal_roll_deg",
    "FlightYawDegree": "flight_yaw_deg",
}
_XMP_RE = re.compile(r"drone-dji:(" + "|".join(_XMP_FIELDS) + r')(?:="([^"]*)"|>([^<]*)<)')


class ImageReadError(ValueError):
    """A file that cannot be used as an image; ``reason`` is a short code."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


@dataclasses.dataclass(frozen=True)
class ImageInfo:
    width: int
    height: int
    camera_make: str | None = None
    camera_model: str | None = None
    focal_length_mm: float | None = None
    focal_length_35mm: float | None = None
    capture_time: dt.datetime | None = None
    gps_latitude: float | None = None
    gps_longitude: float | None = None
    gps_altitude_m: float | None = None
    relative_altitude_m: float | None = None
    gimbal_pitch_deg: float | None = None
    gimbal_yaw_deg: float | None = None
    gimbal_roll_deg: float | None = None
    flight_yaw_deg: float | None = None
    bit_depth: int = 8
    mode: str = ""

    @property
    def has_gps(self) -> bool:
        return self.gps_latitude is not None and self.gps_longitude is not None

    def as_row(self) -> dict[str, Any]:
        row = dataclasses.asdict(self)
        row["has_gps"] = self.has_gps
        return row


def _num(value: Any) -> float | None:
    if value is None:
        return None
    try:
        if isinstance(value, tuple) and len(value) == 2:  # raw (num, den)
            return float(Fraction(int(value[0]), int(value[1]))) if value[1] else None
        f = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return f if f == f else None  # NaN -> None


def _dms(value: Any) -> float | None:
    try:
        d, m, s = (_num(v) for v in value)
    except (TypeError, ValueError):
        return None
    if d is None or m is None or s is None:
        return None
    return d + m / 60.0 + s / 3600.0


def _text(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, bytes):
        value = value.decode("ascii", errors="replace")
    text = str(value).strip("\x00 ").strip()
    return text or None


def _exif_time(value: Any) -> dt.datetime | None:
    text = _text(value)
    if not text:
        return None
    try:
        return dt.datetime.strptime(text[:19], "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None


def _gps(gps: dict[int, Any]) -> tuple[float | None, float | None, float | None]:
    lat, lon = _dms(gps.get(_GPS_LAT)), _dms(gps.get(_GPS_LON))
    if lat is not None and _text(gps.get(_GPS_LATREF)) in ("S", "s"):
        lat = -lat
    if lon is not None and _text(gps.get(_GPS_LONREF)) in ("W", "w"):
        lon = -lon
    if (lat is not None and not -90 <= lat <= 90) or (lon is not None and not -180 <= lon <= 180):
        lat = lon = None
    if lat == 0.0 and lon == 0.0:  # "null island": a receiver without a fix
        lat = lon = None
    alt = _num(gps.get(_GPS_ALT))
    ref = gps.get(_GPS_ALTREF)
    if alt is not None and ref in (1, b"\x01"):
        alt = -alt
    return lat, lon, alt


def _xmp(im: Image.Image) -> dict[str, float]:
    raw = im.info.get("xmp")
    if raw is None:
        return {}
    text = raw.decode("utf-8", errors="replace") if isinstance(raw, bytes) else str(raw)
    out: dict[str, float] = {}
    for name, attr, elem in _XMP_RE.findall(text):
        value = _num((attr or elem).strip().lstrip("+"))
        if value is not None:
            out[_XMP_FIELDS[name]] = value
    return out


def _focal35(
    exif_ifd: dict[int, Any], focal_mm: float | None, width: int, height: int
) -> float | None:
    f35 = _num(exif_ifd.get(_FOCAL35))
    if f35:
        return f35
    # From the focal-plane resolution: sensor width = pixels / (pixels per unit).
    xres, unit = _num(exif_ifd.get(_FP_XRES)), exif_ifd.get(_FP_UNIT)
    unit_mm = {2: 25.4, 3: 10.0, 4: 1.0}.get(unit) if isinstance(unit, int) else None
    if focal_mm and xres and unit_mm:
        sensor_w_mm = max(width, height) / xres * unit_mm
        if sensor_w_mm > 0:
            return round(focal_mm * 36.0 / sensor_w_mm, 1)
    return None


def _check_pixels(width: int, height: int) -> None:
    limit = max_image_pixels()
    if width * height > limit:
        raise ImageReadError(
            "too_large",
            f"{width} x {height} px ({width * height / 1e6:.0f} MP) is over the "
            f"{limit / 1e6:.0f} MP limit for one image ($BRIDGE_PIPELINE_MAX_IMAGE_MP); "
            "a damaged header or not a drone photo",
        )


def read_image_info(path: Path) -> ImageInfo:
    """Decode ``path`` and read its metadata.

    Raises
    ------
    ImageReadError
        ``reason`` is one of ``unreadable`` (I/O error), ``not_an_image``,
        ``truncated`` (includes empty files: a partial upload), ``too_large`` (more
        pixels than :func:`max_image_pixels`; only the header is read).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ImageReadError("unreadable", f"cannot read file: {exc.strerror}") from None
    if size == 0:
        raise ImageReadError("truncated", "file is empty (0 bytes): partial upload")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                width, height, mode = im.width, im.height, im.mode
                _check_pixels(width, height)
                exif = im.getexif()
                xmp = _xmp(im)
                if im.format == "JPEG":
                    im.draft(im.mode, (max(1, width // 8), max(1, height // 8)))
                im.load()
    except ImageReadError:
        raise
    except UnidentifiedImageError:
        raise ImageReadError("not_an_image", "not a JPEG, PNG or TIFF image") from None
    except Image.DecompressionBombError as exc:
        raise ImageReadError("too_large", f"image too large to decode safely: {exc}") from None
    except (OSError, SyntaxError, ValueError) as exc:
        msg = str(exc)
        reason = (
            "truncated" if "truncat" in msg.lower() or "broken" in msg.lower() else "unreadable"
        )
        raise ImageReadError(reason, f"cannot decode image: {msg}") from None
    exif_ifd = dict(exif.get_ifd(_EXIF_IFD))
    gps_ifd = dict(exif.get_ifd(_GPS_IFD))
    lat, lon, alt = _gps(gps_ifd)
    focal = _num(exif_ifd.get(_FOCAL))
    bit_depth = 16 if mode in ("I;16", "I;16B", "I;16L", "I") else 8
    return ImageInfo(
        width=width,
        height=height,
        camera_make=_text(exif.get(_MAKE)),
        camera_model=_text(exif.get(_MODEL)),
        focal_length_mm=focal or None,
        focal_length_35mm=_focal35(exif_ifd, focal, width, height),
        capture_time=_exif_time(exif_ifd.get(_DATETIME_ORIGINAL))
        or _exif_time(exif.get(_DATETIME)),
        gps_latitude=lat,
        gps_longitude=lon,
        gps_altitude_m=alt if lat is not None else None,
        bit_depth=bit_depth,
        mode=mode,
        **xmp,
    )
