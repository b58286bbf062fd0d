"""Choose the projected CRS of a flight and convert WGS 84 positions into it (pyproj).

The model is stored in a *local* frame: CRS coordinates minus a round-numbered origin,
``xyz_local = xyz_crs - origin_crs``, so that 32-bit consumers (viewers, point-cloud
files) keep millimetres. Axes: x = easting, y = northing (``always_xy`` order), z = the
height as recorded by GPS / in ``gcps.csv`` (not transformed to another vertical datum),
all in metres.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyproj
from pyproj.exceptions import CRSError

from bridge_pipeline.core.layout import UPLOAD_FLIGHT_FILE

__all__ = [
    "ProjectedCRS",
    "choose_crs",
    "grid_scale_factor",
    "lonlat_from_crs",
    "utm_epsg",
    "wgs84_to_crs",
]

_WGS84 = "EPSG:4326"


@dataclasses.dataclass(frozen=True)
class ProjectedCRS:
    """A projected, metric CRS.

    Attributes
    ----------
    epsg : int
        EPSG code of the horizontal CRS.
    name : str
        Its name, e.g. ``"WGS 84 / UTM zone 33N"``.
    wkt : str
        WKT2 definition (what GIS software needs if it does not know the code).
    source : str
        ``"flight.json"`` or ``"utm_zone_of_flight"``.
    """

    epsg: int
    name: str
    wkt: str
    source: str

    @property
    def crs(self) -> pyproj.CRS:
        return pyproj.CRS.from_epsg(self.epsg)


def utm_epsg(lat_deg: float, lon_deg: float) -> int:
    """EPSG code of the WGS 84 / UTM zone that contains a point.

    Includes the two exceptions of the UTM grid: zone 32V is widened over south-west
    Norway, and zones 31X-37X over Svalbard have odd widths.

    Parameters
    ----------
    lat_deg, lon_deg : float
        WGS 84 latitude and longitude in degrees.

    Returns
    -------
    int
        326zz (northern hemisphere) or 327zz (southern).
    """
    if not (-80.0 <= lat_deg <= 84.0):
        raise ValueError(
            f"latitude {lat_deg:.4f} is outside the UTM range [-80, 84]; "
            f"give a polar projected CRS as 'epsg' in {UPLOAD_FLIGHT_FILE}"
        )
    if not (-180.0 <= lon_deg <= 180.0):
        raise ValueError(f"longitude {lon_deg!r} is outside [-180, 180]")
    zone = int((lon_deg + 180.0) // 6.0) + 1
    zone = min(zone, 60)
    if 56.0 <= lat_deg < 64.0 and 3.0 <= lon_deg < 12.0:
        zone = 32
    if 72.0 <= lat_deg <= 84.0 and lon_deg >= 0.0:
        if lon_deg < 9.0:
            zone = 31
        elif lon_deg < 21.0:
            zone = 33
        elif lon_deg < 33.0:
            zone = 35
        elif lon_deg < 42.0:
            zone = 37
    return (32600 if lat_deg >= 0.0 else 32700) + zone


def _horizontal(crs: pyproj.CRS) -> pyproj.CRS:
    if crs.is_compound:
        for sub in crs.sub_crs_list:
            if sub.is_projected or sub.is_geographic:
                return sub
    return crs


def choose_crs(flight: Mapping[str, Any] | None, lat_deg: float, lon_deg: float) -> ProjectedCRS:
    """The CRS the model is stored in.

    Parameters
    ----------
    flight : mapping or None
        Parsed ``flight.json``; its ``epsg`` (a projected CRS in metres) wins.
    lat_deg, lon_deg : float
        A representative WGS 84 position of the flight (e.g. the mean of the GPS fixes),
        used to pick the UTM zone when ``flight.json`` has no ``epsg``.

    Raises
    ------
    ValueError
        An ``epsg`` that is unknown, geographic (degrees) or not in metres.
    """
    epsg = (flight or {}).get("epsg")
    if epsg is not None:
        try:
            crs = pyproj.CRS.from_epsg(int(epsg))
        except (CRSError, TypeError, ValueError) as exc:
            raise ValueError(
                f"{UPLOAD_FLIGHT_FILE}: epsg {epsg!r} is not a known EPSG code"
            ) from exc
        horiz = _horizontal(crs)
        if not horiz.is_projected:
            raise ValueError(
                f"{UPLOAD_FLIGHT_FILE}: EPSG:{epsg} ({crs.name}) is not a projected CRS (its "
                "coordinates "
                "are degrees); give a projected CRS in metres, e.g. "
                f"EPSG:{utm_epsg(lat_deg, lon_deg)} (the UTM zone of this flight)"
            )
        units = {ax.unit_name for ax in horiz.axis_info[:2]}
        if not units <= {"metre", "meter"}:
            raise ValueError(
                f"{UPLOAD_FLIGHT_FILE}: EPSG:{epsg} ({crs.name}) has axes in {sorted(units)}, "
                "not metres; "
                "give a projected CRS in metres"
            )
        code = horiz.to_epsg() or int(epsg)
        return ProjectedCRS(int(code), horiz.name, horiz.to_wkt(), UPLOAD_FLIGHT_FILE)
    code = utm_epsg(lat_deg, lon_deg)
    crs = pyproj.CRS.from_epsg(code)
    return ProjectedCRS(code, crs.name, crs.to_wkt(), "utm_zone_of_flight")


def wgs84_to_crs(
    lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray, crs: ProjectedCRS
) -> np.ndarray:
    """WGS 84 latitude, longitude (degrees) and height (m) to ``xyz_crs`` (n, 3), metres.

    The height passes through unchanged (see the module docstring).
    """
    transformer = pyproj.Transformer.from_crs(_WGS84, crs.crs, always_xy=True)
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    x, y = transformer.transform(lon, lat)
    return np.column_stack([np.asarray(x, float), np.asarray(y, float), np.asarray(alt_m, float)])


def lonlat_from_crs(xyz_crs: np.ndarray, crs: ProjectedCRS) -> np.ndarray:
    """``xyz_crs`` (n, 3) back to (n, 3) longitude, latitude (degrees) and height (m)."""
    xyz = np.atleast_2d(np.asarray(xyz_crs, dtype=float))
    transformer = pyproj.Transformer.from_crs(crs.crs, _WGS84, always_xy=True)
    lon, lat = transformer.transform(xyz[:, 0], xyz[:, 1])
    return np.column_stack([lon, lat, xyz[:, 2]])


def grid_scale_factor(crs: ProjectedCRS, lat_deg: float, lon_deg: float) -> float:
    """Point scale factor of the projection (map distance / ellipsoid distance)."""
    factors = pyproj.Proj(crs.crs).get_factors(lon_deg, lat_deg)
    k = float(factors.meridional_scale)
    return k if math.isfinite(k) else 1.0
