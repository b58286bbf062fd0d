"""The camera's starting intrinsics from what its photos say about it (EXIF and DJI XMP).

Self-calibration starts from this prior and is checked against it afterwards
(``focal_matches_prior``). In order of trust, the focal length in pixels comes from:

1. ``dji_calibrated``: DJI XMP ``drone-dji:CalibratedFocalLength`` (pixels, the maker's
   per-unit calibration), with ``CalibratedOpticalCenterX/Y`` as the principal point; or
   the ``fx, fy`` of ``drone-dji:DewarpData`` (``date;fx,fy,cx,cy,k1,k2,p1,p2,k3``; its
   ``cx, cy`` are offsets from the image centre). DJI's distortion coefficients are not
   used: the stage's camera model refines its own.
2. ``exif_focal_plane``: EXIF ``FocalLength`` (mm) times ``FocalPlaneXResolution`` (pixels
   per ``FocalPlaneResolutionUnit`` on the sensor), scaled to the delivered width when
   ``ExifImageWidth`` says the photo was resized.
3. ``sensor_table``: EXIF ``FocalLength`` (mm) with the nominal sensor width of a common
   drone camera (:data:`SENSOR_WIDTH_MM`, from the makers' specification sheets).
4. ``exif_35mm``: EXIF ``FocalLengthIn35mmFilm``, taken as defined on the diagonal
   (43.27 mm for 36 x 24 mm film), as COLMAP reads it.
5. ``none``: nothing usable; COLMAP's default start, 1.2 x the longer side, and no
   check against it.

Values outside 0.3-5 x the longer image side (a corrupt or nonsense tag) are ignored.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import pycolmap
from PIL import Image

__all__ = ["SENSOR_WIDTH_MM", "CameraPrior", "camera_prior", "prior_params"]

_EXIF_IFD = 0x8769
_MAKE, _MODEL = 0x010F, 0x0110
_FOCAL, _FOCAL35, _FP_XRES, _FP_UNIT, _EXIF_WIDTH = 0x920A, 0xA405, 0xA20E, 0xA210, 0xA002
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}  # inch, cm, mm, micrometre
_DIAGONAL_35MM = math.hypot(36.0, 24.0)

# Nominal sensor widths (mm) of common drone cameras, by EXIF Model (makers' spec sheets:
# 1" = 13.2 mm, 1/2.3" = 6.17 mm, 1/2" = 6.4 mm, 4/3" = 17.3 mm, APS-C 23.5 mm, full
# frame 35.9 mm).
SENSOR_WIDTH_MM: dict[str, float] = {
    "FC6310": 13.2,  # Phantom 4 Pro / Advanced
    "FC6310S": 13.2,  # Phantom 4 Pro V2.0
    "FC6310R": 13.2,  # Phantom 4 RTK
    "FC330": 6.17,  # Phantom 4
    "FC300X": 6.17,  # Phantom 3 Professional
    "FC300S": 6.17,  # Phantom 3 Advanced
    "FC220": 6.17,  # Mavic Pro
    "FC2103": 6.17,  # Mavic Air
    "FC3170": 6.4,  # Mavic Air 2
    "FC3411": 13.2,  # Air 2S
    "L1D-20C": 13.2,  # Mavic 2 Pro (Hasselblad)
    "FC2220": 6.17,  # Mavic 2 Enterprise
    "M3E": 17.3,  # Mavic 3 Enterprise, wide camera
    "FC6520": 17.3,  # Zenmuse X5S
    "FC6540": 23.5,  # Zenmuse X7
    "ZENMUSEP1": 35.9,  # Zenmuse P1
}

_XMP_KEYS = ("CalibratedFocalLength", "CalibratedOpticalCenterX", "CalibratedOpticalCenterY")
_XMP_RE = re.compile(r'drone-dji:(\w+)(?:="([^"]*)"|>([^<]*)<)')


@dataclasses.dataclass(frozen=True)
class CameraPrior:
    """Starting intrinsics of one camera (pixels of the delivered image).

    Attributes
    ----------
    focal_px : float or None
        None: no usable prior (``source == "none"``).
    cx_px, cy_px : float
        Principal point (COLMAP's convention: the image centre is ``(w/2, h/2)``).
    source : str
        ``dji_calibrated``, ``exif_focal_plane``, ``sensor_table``, ``exif_35mm``,
        ``flight_json`` or ``none`` (see the module docstring).
    detail : str
        What the prior was computed from, for a person.
    width_px, height_px : int
        Size of the photo the prior is for (0: not known).
    """

    focal_px: float | None
    cx_px: float
    cy_px: float
    source: str
    detail: str
    width_px: int = 0
    height_px: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _num(value: Any) -> float | None:
    try:
        f = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return f if math.isfinite(f) and f > 0 else None


def _xmp_fields(im: Image.Image) -> dict[str, str]:
    raw = im.info.get("xmp")
    if raw is None:
        return {}
    text = raw.decode("utf-8", errors="replace") if isinstance(raw, bytes) else str(raw)
    return {k: (a or e).strip() for k, a, e in _XMP_RE.findall(text)}


def _dji_prior(xmp: dict[str, str], w: int, h: int) -> CameraPrior | None:
    f = _num(xmp.get("CalibratedFocalLength"))
    cx = _num(xmp.get("CalibratedOpticalCenterX"))
    cy = _num(xmp.get("CalibratedOpticalCenterY"))
    if f is not None:
        ok_pp = cx is not None and cy is not None and 0 < cx < w and 0 < cy < h
        return CameraPrior(
            f,
            cx if ok_pp else w / 2,
            cy if ok_pp else h / 2,
            "dji_calibrated",
            "DJI XMP CalibratedFocalLength" + (" and CalibratedOpticalCenterX/Y" if ok_pp else ""),
        )
    dewarp = xmp.get("DewarpData")
    if dewarp and ";" in dewarp:
        values = [_num(v) if i < 2 else v for i, v in enumerate(dewarp.split(";", 1)[1].split(","))]
        if len(values) >= 4 and values[0] and values[1]:
            try:
                dx, dy = float(values[2]), float(values[3])
            except ValueError:
                dx = dy = 0.0
            return CameraPrior(
                (values[0] + values[1]) / 2,
                w / 2 + dx,
                h / 2 + dy,
                "dji_calibrated",
                "DJI XMP DewarpData fx, fy (cx, cy as offsets from the centre)",
            )
    return None


def _exif_prior(exif: Image.Exif, w: int, h: int) -> CameraPrior | None:
    ifd = exif.get_ifd(_EXIF_IFD)
    focal_mm = _num(ifd.get(_FOCAL))
    model = str(exif.get(_MODEL) or "").strip().upper().replace(" ", "")
    if focal_mm is not None:
        xres, unit = _num(ifd.get(_FP_XRES)), ifd.get(_FP_UNIT)
        unit_mm = _UNIT_MM.get(int(unit)) if isinstance(unit, int) else None
        if xres is not None and unit_mm is not None:
            px_per_mm = xres / unit_mm
            exif_w = _num(ifd.get(_EXIF_WIDTH))
            scale = w / exif_w if exif_w else 1.0
            return CameraPrior(
                focal_mm * px_per_mm * scale,
                w / 2,
                h / 2,
                "exif_focal_plane",
                f"EXIF FocalLength {focal_mm:g} mm x FocalPlaneXResolution ({px_per_mm:.1f} px/mm)",
            )
        sensor_w = SENSOR_WIDTH_MM.get(model)
        if sensor_w is not None:
            return CameraPrior(
                focal_mm * max(w, h) / sensor_w,
                w / 2,
                h / 2,
                "sensor_table",
                f"EXIF FocalLength {focal_mm:g} mm on the {sensor_w:g} mm wide sensor of a {model}",
            )
    f35 = _num(ifd.get(_FOCAL35))
    if f35 is not None:
        return CameraPrior(
            f35 * math.hypot(w, h) / _DIAGONAL_35MM,
            w / 2,
            h / 2,
            "exif_35mm",
            f"EXIF FocalLengthIn35mmFilm {f35:g} mm (on the diagonal)",
        )
    return None


def camera_prior(path: Path) -> CameraPrior:
    """The prior of the camera that took ``path`` (see the module docstring)."""
    with Image.open(path) as im:
        w, h = im.size
        exif = im.getexif()
        xmp = _xmp_fields(im)
    for prior in (_dji_prior(xmp, w, h), _exif_prior(exif, w, h)):
        if prior is not None and 0.3 * max(w, h) <= prior.focal_px <= 5.0 * max(w, h):
            return dataclasses.replace(prior, width_px=w, height_px=h)
    return CameraPrior(None, w / 2, h / 2, "none", "no focal length in EXIF or XMP", w, h)


def prior_params(
    prior: CameraPrior, model: str, width: int | None = None, height: int | None = None
) -> list[float] | None:
    """COLMAP parameters of ``model`` that start at ``prior`` (distortion zero), for a
    ``width`` x ``height`` image (default: the prior's photo), or None without a focal
    length."""
    if prior.focal_px is None:
        return None
    width = width or prior.width_px
    height = height or prior.height_px
    cam = pycolmap.Camera.create_from_model_name(1, model, prior.focal_px, width, height)
    cam.principal_point_x, cam.principal_point_y = prior.cx_px, prior.cy_px
    return [float(p) for p in cam.params]
