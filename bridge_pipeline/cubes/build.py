"""Damage cubes: the mapped defects as a georeferenced, element-wise damage record.

Input: ``mapped_defects/defects3d.parquet`` (one row per physical defect, merged over
views), the inspection's georeference, the element table ``element_labels/
elements.parquet`` and the previous inspection's damage cubes of the same bridge.
Output (:class:`CubesResult`): the damage cube table (the research report's Table 5.1
fields plus tracking and AASHTO fields, one row per defect) and the element condition
record (the national element data: per element and per element defect, the quantity in
each condition state), with summary figures. See ``docs/cubes.md``.

Condition states follow the AASHTO Manual for Bridge Element Inspection (MBEI, 2nd ed.
2019) through :mod:`bridge_pipeline.core.aashto`; quantities follow the rules of
:mod:`bridge_pipeline.cubes.conditions`; stable ids come from
:mod:`bridge_pipeline.cubes.tracking`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
import pyproj

from bridge_pipeline.core.aashto import (
    AASHTO_DEFECTS,
    AASHTO_ELEMENT_NAMES,
    AASHTO_ELEMENTS,
    MM_PER_IN,
    ConditionAssessment,
    crack_condition_state,
    efflorescence_condition_state,
    spall_condition_state,
)
from bridge_pipeline.core.ids import validate_bridge_id, validate_inspection_date
from bridge_pipeline.core.layout import DefectsLayout
from bridge_pipeline.core.units import IN_PER_M, SQIN_PER_M2
from bridge_pipeline.cubes.conditions import (
    ElementInfo,
    defect_quantity,
    element_conditions,
    element_infos,
    unit_of,
)
from bridge_pipeline.cubes.config import CODE_VERSION, CubesConfig
from bridge_pipeline.cubes.geometry import cube_frame, extent_along
from bridge_pipeline.cubes.schema import (
    DAMAGE_CUBE_SCHEMA,
    DEFECTS3D_REQUIRED,
    conform,
    empty_frame,
    require_columns,
)
from bridge_pipeline.cubes.tracking import PreviousCubes, Track, match_tracks, reproject, uid_number

__all__ = [
    "DEFECT_BY_TYPE",
    "IN_PER_M",
    "SQIN_PER_M2",
    "STATUSES",
    "TYPES",
    "UNASSIGNED",
    "CubesResult",
    "build_damage_cubes",
]

log = logging.getLogger("bridge_pipeline.cubes")

TYPES = ("crack", "spall", "other")
DEFECT_BY_TYPE = {"crack": 1130, "spall": 1080, "other": 1120}
STATUSES = ("baseline", "new", "unchanged", "grown")
UNASSIGNED = "Unassigned"
_CRS_TOL_M = 0.01  # defects3d's CRS columns must agree with the georeference this well

_FLOATS = (
    "centroid_x_m",
    "centroid_y_m",
    "centroid_z_m",
    "normal_x",
    "normal_y",
    "normal_z",
    *(f"box_{a}_{c}" for a in "uv" for c in "xyz"),
    "box_extent_u_m",
    "box_extent_v_m",
    "length_m",
    "max_width_mm",
    "mean_width_mm",
    "area_m2",
)
_CRS_COLS = ("easting_m", "northing_m", "height_m")


@dataclasses.dataclass(frozen=True)
class CubesResult:
    """What :func:`build_damage_cubes` made.

    Attributes
    ----------
    cubes : pandas.DataFrame
        The damage cube table (section 2 of the contract, plus ``polyline_crs_m``).
    conditions : pandas.DataFrame
        The element condition record (section 3, plus ``note``).
    summary : dict
        Counts per type, condition state and status; ``matched``, ``new``, ``grown``,
        ``unchanged``; ``not_found_again`` (the previous defects that were not matched,
        as short records); ``unassigned`` (defects on no element); ``unquantified``
        (defects on an NBE element whose quantity a missing measure prevents);
        ``capped_elements``; ``uid_high_water`` (highest defect number given on the
        bridge); the config and its hash. JSON-ready.
    not_found_again : pandas.DataFrame
        The previous inspection's damage-cube rows that no current defect matched.
    """

    cubes: pd.DataFrame
    conditions: pd.DataFrame
    summary: dict[str, Any]
    not_found_again: pd.DataFrame


@dataclasses.dataclass(frozen=True)
class _Defect:
    key: str
    type: str
    element_id: str
    element_name: str
    element_type: str
    aashto_element: int | None
    centroid: np.ndarray
    frame: np.ndarray
    ext_u: float
    ext_v: float
    length_m: float
    max_width_mm: float
    mean_width_mm: float
    area_m2: float
    polyline: np.ndarray
    n_views: int
    images: list[str]
    best_image: str


def _text(v: object) -> str:
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return ""
    return str(v)


def _list_cell(v: object, col: str, key: str) -> list:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return []
    if isinstance(v, str):
        try:
            v = json.loads(v)
        except json.JSONDecodeError as exc:
            raise ValueError(f"defects3d column {col!r}, defect {key!r}: not a list") from exc
    if not isinstance(v, (list, tuple, np.ndarray)):
        raise ValueError(f"defects3d column {col!r}, defect {key!r}: not a list ({v!r})")
    return list(v)


def _numeric(df: pd.DataFrame, col: str, what: str = "defects3d") -> np.ndarray:
    try:
        return pd.to_numeric(df[col].astype(object)).to_numpy(dtype=float, na_value=np.nan)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} column {col!r} must be numeric: {exc}") from exc


def _read_defects(df: pd.DataFrame) -> list[_Defect]:
    require_columns(df, DEFECTS3D_REQUIRED, "defects3d")
    if len(df) == 0:
        return []
    num = {c: _numeric(df, c) for c in _FLOATS}
    keys = [_text(v) for v in df["defect_key"]]
    if any(not k for k in keys):
        raise ValueError("defects3d column 'defect_key' has empty values")
    if len(set(keys)) != len(keys):
        dup = sorted(k for k, n in Counter(keys).items() if n > 1)
        raise ValueError(f"defects3d column 'defect_key' repeats {dup[:5]}")
    types = [_text(v) for v in df["type"]]
    bad = sorted(set(types) - set(TYPES))
    if bad:
        raise ValueError(f"defects3d column 'type' has {bad}; expected one of {TYPES}")
    try:
        aashto = pd.to_numeric(df["aashto_element"].astype(object)).astype("Int64")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"defects3d column 'aashto_element' must hold integers: {exc}") from exc
    n_views = _numeric(df, "n_views")
    out = []
    for i, key in enumerate(keys):
        row = df.iloc[i]
        pts = _list_cell(row["polyline_local_m"], "polyline_local_m", key)
        try:
            poly = (
                np.stack([np.asarray(p, dtype=float) for p in pts]).reshape(-1, 3)
                if pts
                else np.zeros((0, 3))
            )
            if len(pts) and poly.shape[0] != len(pts):
                raise ValueError("points are not [x, y, z]")
        except ValueError as exc:
            raise ValueError(
                f"defects3d column 'polyline_local_m', defect {key!r}: expected a list of "
                f"[x, y, z] points ({exc})"
            ) from exc
        if not np.isfinite(poly).all():
            raise ValueError(f"defects3d column 'polyline_local_m', defect {key!r}: NaN points")
        images = [str(s) for s in _list_cell(row["images"], "images", key)]
        centroid = np.array([num[f"centroid_{c}_m"][i] for c in "xyz"])
        if not np.isfinite(centroid).all():
            if not len(poly):
                raise ValueError(
                    f"defects3d column 'centroid_x_m' (or y, z), defect {key!r}: no centroid "
                    "and no polyline to take one from"
                )
            centroid = poly.mean(axis=0)
        nv = n_views[i]
        element_id = _text(row["element_id"])
        out.append(
            _Defect(
                key=key,
                type=types[i],
                element_id=element_id,
                element_name=_text(row["element_name"]),
                element_type=_text(row["element_type"]),
                aashto_element=None if pd.isna(aashto.iloc[i]) else int(aashto.iloc[i]),
                centroid=centroid,
                frame=cube_frame(
                    np.array([num[f"normal_{c}"][i] for c in "xyz"]),
                    np.array([num[f"box_u_{c}"][i] for c in "xyz"]),
                ),
                ext_u=float(num["box_extent_u_m"][i]),
                ext_v=float(num["box_extent_v_m"][i]),
                length_m=float(num["length_m"][i]),
                max_width_mm=float(num["max_width_mm"][i]),
                mean_width_mm=float(num["mean_width_mm"][i]),
                area_m2=float(num["area_m2"][i]),
                polyline=poly,
                n_views=int(nv) if math.isfinite(nv) else len(images),
                images=images,
                best_image=_text(row["best_image"]),
            )
        )
    return out


def _crs_origin(
    df: pd.DataFrame, defects: list[_Defect], georeference: Any
) -> tuple[np.ndarray | None, int, str]:
    """(origin_crs_m, epsg, source): from the georeference, else from defects3d's columns."""
    has_cols = all(c in df.columns for c in (*_CRS_COLS, "epsg"))
    col_epsg: set[int] = set()
    if has_cols and len(df):
        e = _numeric(df, "epsg")
        col_epsg = {int(v) for v in e[np.isfinite(e)] if v > 0}
        if len(col_epsg) > 1:
            raise ValueError(f"defects3d column 'epsg' mixes {sorted(col_epsg)}")
    centroids = np.array([d.centroid for d in defects]).reshape(-1, 3)
    offsets = None
    if has_cols and len(df):
        crs = np.column_stack([_numeric(df, c) for c in _CRS_COLS])
        ok = np.isfinite(crs).all(axis=1)
        offsets = crs[ok] - centroids[ok] if ok.any() else None
    geo_ok = georeference is not None and getattr(georeference, "georeferenced", True)
    origin = getattr(georeference, "origin_crs_m", None) if geo_ok else None
    epsg = getattr(georeference, "epsg", None) if geo_ok else None
    if origin is not None and epsg:
        origin = np.asarray(origin, dtype=float).reshape(3)
        if col_epsg and col_epsg != {int(epsg)}:
            raise ValueError(
                f"defects3d column 'epsg' is {sorted(col_epsg)} but the georeference's EPSG "
                f"is {epsg}: the defects and the georeference are of different inspections?"
            )
        if offsets is not None and len(offsets):
            worst = float(np.abs(offsets - origin).max())
            if worst > _CRS_TOL_M:
                raise ValueError(
                    f"defects3d columns 'easting_m', 'northing_m', 'height_m' disagree with "
                    f"the georeference origin by up to {worst:.3f} m: the defects and the "
                    "georeference are of different inspections?"
                )
        return origin, int(epsg), "georeference"
    if offsets is not None and len(offsets) == len(defects) and len(col_epsg) == 1:
        origin = np.median(offsets, axis=0)
        spread = float(np.abs(offsets - origin).max())
        if spread > _CRS_TOL_M:
            raise ValueError(
                f"defects3d columns 'easting_m', 'northing_m', 'height_m' minus the centroid "
                f"vary by {spread:.3f} m between defects: not one local frame"
            )
        return origin, col_epsg.pop(), "defects3d"
    return None, 0, "none"


@functools.lru_cache(maxsize=16)
def _to_wgs84(epsg: int) -> pyproj.Transformer:
    return pyproj.Transformer.from_crs(
        pyproj.CRS.from_epsg(epsg), pyproj.CRS.from_epsg(4326), always_xy=True
    )


def _lonlat(xyz_crs: np.ndarray, epsg: int) -> tuple[np.ndarray, np.ndarray]:
    if epsg <= 0 or len(xyz_crs) == 0:
        nan = np.full(len(xyz_crs), np.nan)
        return nan, nan
    lon, lat = _to_wgs84(epsg).transform(xyz_crs[:, 0], xyz_crs[:, 1])
    return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)


def _spall_diameter_mm(d: _Defect, poly_ext: np.ndarray) -> float:
    sizes = [x for x in (d.ext_u, d.ext_v) if math.isfinite(x)]
    if not sizes:
        sizes = [x for x in poly_ext[:2] if math.isfinite(x)]
    if sizes:
        return 1000.0 * max(sizes)
    if math.isfinite(d.area_m2) and d.area_m2 >= 0:
        return 1000.0 * 2.0 * math.sqrt(d.area_m2 / math.pi)
    return float("nan")


def _assess(d: _Defect, poly_ext: np.ndarray, config: CubesConfig) -> ConditionAssessment:
    if d.type == "crack":
        return crack_condition_state(d.max_width_mm, if_unmeasured=config.if_unmeasured)
    if d.type == "spall":
        return spall_condition_state(
            diameter_mm=_spall_diameter_mm(d, poly_ext), if_unmeasured=config.if_unmeasured
        )
    return efflorescence_condition_state()


def _fmt(x: float, spec: str, unit: str) -> str:
    return f"{x:{spec}} {unit}" if math.isfinite(x) else "not measured"


def _fmt_area(x: float, sign: str = "") -> str:
    """An area for the comments: m2 with 3 decimals from 0.01 m2, below that cm2 with 3
    significant figures, so a nonzero area never reads 0. ``sign="+"`` signs it."""
    if not math.isfinite(x):
        return "not measured"
    if x == 0 or abs(x) >= 0.01:
        return f"{x:{sign}.3f} m2"
    return f"{x * 1e4:{sign}.3g} cm2"


# The measures a matched defect's growth is judged on, and how a change of each is written.
_JUDGED = {"crack": ("length_m", "max_width_mm"), "area": ("area_m2",)}
_CHANGE_TEXT = {
    "length_m": lambda x: f"length {x:+.2f} m",
    "max_width_mm": lambda x: f"width {x:+.2f} mm",
    "area_m2": lambda x: f"area {_fmt_area(x, '+')}",
}


def _comment(
    d: _Defect,
    cs: int,
    component: str,
    status: str,
    prev_date: str | None,
    change: dict[str, float],
    trend: Mapping[str, int],
) -> str:
    if d.type == "crack":
        width = (
            f"up to {d.max_width_mm:.2f} mm wide"
            if math.isfinite(d.max_width_mm)
            else "width not measured"
        )
        text = f"Crack {_fmt(d.length_m, '.2f', 'm')} long, {width} (CS{cs})"
    elif d.type == "spall":
        text = (
            f"Spall {_fmt_area(d.area_m2)}, {_fmt(d.ext_u, '.2f', 'm')} x "
            f"{_fmt(d.ext_v, '.2f', 'm')} (CS{cs})"
        )
    else:
        text = f"Stain-like area {_fmt_area(d.area_m2)}, efflorescence/rust? (CS{cs})"
    text += f" on {component}" if component != UNASSIGNED else ", on no element"

    def listed(keep) -> list[str]:
        return [_CHANGE_TEXT[k](change[k]) for k, t in trend.items() if keep(t, change[k])]

    if status == "grown":
        parts = []
        if math.isfinite(change["length_m"]) and change["length_m"] > 0:
            parts.append(f"length +{change['length_m']:.2f} m")
        if math.isfinite(change["max_width_mm"]) and change["max_width_mm"] > 0:
            parts.append(f"width +{change['max_width_mm']:.2f} mm")
        if d.type != "crack" and math.isfinite(change["area_m2"]) and change["area_m2"] > 0:
            parts.append(f"area {_fmt_area(change['area_m2'], '+')}")
        text += f"; grown since {prev_date}: {', '.join(parts)}"
        smaller = listed(lambda t, x: t == 0 and x < 0)
        if smaller:
            text += f" ({', '.join(smaller)}: within the tolerance)"
    elif status == "unchanged" and any(t < 0 for t in trend.values()):
        text += (
            f"; unchanged since {prev_date}, seen smaller: "
            f"{', '.join(listed(lambda t, x: t < 0))} (a partial re-detection?)"
        )
        larger = listed(lambda t, x: t > 0)
        if larger:
            text += f"; {', '.join(larger)} not counted as growth"
    elif status in ("new", "unchanged"):
        text += f"; {status} since {prev_date}"
    return text


def _previous_tracks(previous: PreviousCubes, epsg: int) -> tuple[list[Track], pd.DataFrame]:
    pdf = previous.damage_cubes.reset_index(drop=True)
    if len(pdf) == 0:
        return [], pdf
    p_epsg = {int(v) for v in _numeric(pdf, "epsg", "previous damage_cubes")}
    if len(p_epsg) > 1:
        raise ValueError(f"previous damage_cubes column 'epsg' mixes {sorted(p_epsg)}")
    src = p_epsg.pop()
    centres = np.column_stack([_numeric(pdf, c, "previous damage_cubes") for c in _CRS_COLS])
    if src <= 0 or not np.isfinite(centres).all():
        raise ValueError(
            "previous damage_cubes have no CRS coordinates (column 'epsg' is 0 or "
            "'easting_m' is NaN): the previous inspection was not georeferenced, so its "
            "defects cannot be matched; pass previous=None to start a new baseline"
        )
    centres = reproject(centres, src, epsg)
    axes = {
        c: _numeric(pdf, c, "previous damage_cubes")
        for c in (f"{a}_{x}" for a in "uw" for x in "xyz")
    }
    polys = [reproject(p, src, epsg) for p in previous.polylines()]
    defects = pd.to_numeric(pdf["aashto_defect"]).to_numpy(int)
    tracks = [
        Track(
            family="crack" if defects[j] == DEFECT_BY_TYPE["crack"] else "area",
            element_id=_text(pdf["element_id"].iloc[j]),
            centre=centres[j],
            frame=cube_frame(
                np.array([axes[f"w_{x}"][j] for x in "xyz"]),
                np.array([axes[f"u_{x}"][j] for x in "xyz"]),
            ),
            polyline=polys[j],
        )
        for j in range(len(pdf))
    ]
    return tracks, pdf


def _grown(
    d: _Defect, prev: pd.Series, config: CubesConfig
) -> tuple[bool, dict[str, float], dict[str, int]]:
    """Whether a matched defect has grown, its changes and their trends.

    Returns ``(grown, change, trend)``: ``change`` is current - previous of each measure;
    ``trend`` has, for each measure growth is judged on (a crack's length and max width,
    an area defect's area), +1 where it grew by more than its tolerance, -1 where it
    shrank by more than it, 0 where the change is within it or not measured. A crack has
    grown when it is longer beyond the tolerance, or wider beyond it and not shorter
    beyond it (a shorter crack is a partial re-detection, not growth); an area defect
    when its area grew beyond the tolerance.
    """
    p_len, p_w, p_a = (float(prev[c]) for c in ("length_m", "max_width_mm", "area_m2"))
    change = {
        "length_m": d.length_m - p_len,
        "max_width_mm": d.max_width_mm - p_w,
        "area_m2": d.area_m2 - p_a,
    }
    tolerance = {
        "length_m": config.grown_length_fraction * p_len,
        "max_width_mm": config.grown_width_mm,
        "area_m2": config.grown_area_fraction * p_a,
    }
    trend = {}
    for k in _JUDGED["crack" if d.type == "crack" else "area"]:
        delta, tol = change[k], tolerance[k]
        if not (math.isfinite(delta) and math.isfinite(tol)):
            trend[k] = 0
        else:
            trend[k] = 1 if delta > tol else -1 if -delta > tol else 0
    if d.type == "crack":
        # The length is the robust measure (widths scatter by about a pixel between
        # inspections): a longer crack has grown whatever its width reads; a wider one only
        # when it is not also seen shorter (a partial re-detection).
        grown = trend["length_m"] > 0 or (trend["max_width_mm"] > 0 and trend["length_m"] == 0)
    else:
        grown = trend["area_m2"] > 0
    return grown, change, trend


def _element_lookup(
    elements: pd.DataFrame | None, defects: list[_Defect]
) -> tuple[list[ElementInfo], dict[str, ElementInfo]]:
    """The element table's elements, then those named only by defects (unknown totals)."""
    infos = element_infos(elements)
    by_id = {e.element_id: e for e in infos}
    for d in defects:
        if d.element_id and d.element_id not in by_id:
            num = d.aashto_element
            if num is None:
                num = AASHTO_ELEMENTS.get(d.element_type, (None, None, None))[0]
            e = ElementInfo(
                element_id=d.element_id,
                name=d.element_name or d.element_id,
                type=d.element_type,
                aashto_element=num,
                unit=unit_of(num, d.element_type) if num is not None else "",
                quantity=float("nan"),
                in_table=False,
            )
            by_id[d.element_id] = e
            infos.append(e)
    return infos, by_id


def _dim(measured: float, from_poly: float, floor: float) -> float:
    v = measured if math.isfinite(measured) else from_poly
    return max(floor, v) if math.isfinite(v) else floor


def _extent_along_axis(d: _Defect, info: ElementInfo | None, poly_ext: np.ndarray) -> float:
    """The defect's extent along its element's long axis (m), for "ft" quantities."""
    crack = d.type == "crack"
    if info is None or info.axis is None:
        if crack:
            return d.length_m
        return d.ext_u if math.isfinite(d.ext_u) else float(poly_ext[0])
    if len(d.polyline):
        return extent_along(d.polyline, info.axis)
    u, v = d.frame[0] @ info.axis, d.frame[1] @ info.axis
    if crack:
        return abs(u) * d.length_m
    return abs(u) * d.ext_u + abs(v) * d.ext_v


def _cube(
    d: _Defect,
    info: ElementInfo | None,
    origin: np.ndarray | None,
    epsg: int,
    config: CubesConfig,
    image_suffix: Mapping[str, str],
) -> tuple[dict[str, Any], Track]:
    """One damage-cube row (without the tracking columns) and the defect's track."""
    r = d.frame
    if len(d.polyline):
        # the cube is centred on the middle of the polyline's extent, so it encloses it
        rel = (d.polyline - d.centroid) @ r.T
        lo, hi = rel.min(axis=0), rel.max(axis=0)
        centre = d.centroid + ((lo + hi) / 2) @ r
        poly_ext = hi - lo
    else:
        centre, poly_ext = d.centroid, np.full(3, np.nan)
    crack = d.type == "crack"
    unit = info.unit if info is not None else ""
    quantity = defect_quantity(
        unit,
        crack=crack,
        length_m=d.length_m,
        area_m2=d.area_m2,
        extent_along_axis_m=float(_extent_along_axis(d, info, poly_ext)),
        config=config,
    )
    assessment = _assess(d, poly_ext, config)
    if info is not None:
        aashto = d.aashto_element if d.aashto_element is not None else info.aashto_element
        component, element_type = info.name, info.type or d.element_type
    else:
        aashto, component, element_type = None, UNASSIGNED, ""
    defect_no = DEFECT_BY_TYPE[d.type]
    crs_centre = centre + origin if origin is not None else np.full(3, np.nan)
    photo = image_suffix.get(d.best_image, d.best_image + config.default_image_ext)
    row = {
        "area_in2": d.area_m2 * SQIN_PER_M2,
        "width_in": d.max_width_mm / MM_PER_IN if crack else float("nan"),
        "cracking": crack,
        # delamination is found by sounding or thermography, not in photos
        "delamination": False,
        "spalling": d.type == "spall",
        "dim_length_m": _dim(d.ext_u, poly_ext[0], config.min_dim_length_m),
        "dim_width_m": _dim(d.ext_v, poly_ext[1], config.min_dim_width_m),
        "dim_depth_m": config.min_dim_depth_m,
        "component": component,
        "element_id": d.element_id,
        "element_type": element_type,
        "aashto_element": aashto,
        "aashto_element_name": AASHTO_ELEMENT_NAMES.get(aashto, "") if aashto else "",
        "aashto_defect": defect_no,
        "aashto_defect_name": AASHTO_DEFECTS[defect_no],
        "condition_state": assessment.state,
        "condition_basis": assessment.basis,
        "x_local_m": centre[0],
        "y_local_m": centre[1],
        "z_local_m": centre[2],
        "easting_m": crs_centre[0],
        "northing_m": crs_centre[1],
        "height_m": crs_centre[2],
        "epsg": epsg,
        **{f"{a}_{c}": r[k, m] for k, a in enumerate("uvw") for m, c in enumerate("xyz")},
        "length_m": d.length_m,
        "max_width_mm": d.max_width_mm,
        "mean_width_mm": d.mean_width_mm,
        "area_m2": d.area_m2,
        "quantity": quantity,
        "quantity_unit": unit,
        "original_image": f"{config.image_dir}/{photo}" if d.best_image else "",
        "detected_image": f"{config.overlay_dir}/{_overlay_name(d.best_image)}"
        if d.best_image
        else "",
        "linked_report": config.linked_report,
        "n_views": d.n_views,
        "images": d.images,
        "polyline_crs_m": (d.polyline + origin).tolist() if origin is not None else [],
    }
    track = Track(
        family="crack" if crack else "area",
        element_id=d.element_id,
        centre=crs_centre,
        frame=r,
        polyline=d.polyline + origin if origin is not None else np.zeros((0, 3)),
    )
    return row, track


def _check_previous(previous: PreviousCubes, bridge_id: str, inspection_date: str) -> int:
    """Validate the previous inspection; return the bridge's highest defect number."""
    pdf = previous.damage_cubes
    bridges = sorted(set(pdf["bridge_id"].dropna().astype(str)))
    if bridges and bridges != [bridge_id]:
        raise ValueError(
            f"previous damage_cubes column 'bridge_id' is {bridges}, not {bridge_id!r}"
        )
    prev_date = previous.inspection_date
    if prev_date is not None and prev_date >= inspection_date:
        raise ValueError(
            f"previous damage_cubes column 'inspection_date' is {prev_date}, not before "
            f"{inspection_date}"
        )
    uids = pdf["defect_uid"].astype(str).tolist()
    if len(set(uids)) != len(uids):
        raise ValueError("previous damage_cubes column 'defect_uid' has repeated values")
    nums = [n for n in (uid_number(u, bridge_id) for u in uids) if n is not None]
    return max([int(previous.uid_high_water), *nums])


def _summary(
    *,
    bridge_id: str,
    inspection_date: str,
    prev_date: str | None,
    config: CubesConfig,
    origin: np.ndarray | None,
    epsg: int,
    crs_source: str,
    cubes: pd.DataFrame,
    conditions: pd.DataFrame,
    not_found: pd.DataFrame,
    matched: int,
    capped: list[str],
    high: int,
) -> dict[str, Any]:
    status = Counter(cubes["status"].tolist())
    types = Counter(
        "crack" if c else ("spall" if s else "other")
        for c, s in zip(cubes["cracking"], cubes["spalling"], strict=True)
    )
    element_rows = conditions["aashto_defect"].isna()
    return {
        "bridge_id": bridge_id,
        "inspection_date": inspection_date,
        "previous_inspection_date": prev_date,
        "code_version": CODE_VERSION,
        "config_hash": config.hash,
        "config": config.to_dict(),
        "crs": {
            "epsg": epsg,
            "origin_crs_m": origin.tolist() if origin is not None else None,
            "source": crs_source,
        },
        "defect_count": len(cubes),
        "by_type": {t: int(types.get(t, 0)) for t in TYPES},
        "by_condition_state": {
            f"CS{k}": int((cubes["condition_state"] == k).sum()) for k in range(1, 5)
        },
        "by_status": {s: int(status.get(s, 0)) for s in STATUSES},
        "matched": matched,
        "new": int(status.get("new", 0) + status.get("baseline", 0)),
        "grown": int(status.get("grown", 0)),
        "unchanged": int(status.get("unchanged", 0)),
        "not_found_again_count": len(not_found),
        "not_found_again": [
            {
                "defect_uid": _text(r["defect_uid"]),
                "defect_key": _text(r["defect_key"]),
                "aashto_defect": int(r["aashto_defect"]),
                "component": _text(r["component"]),
                "condition_state": int(r["condition_state"]),
            }
            for _, r in not_found.iterrows()
        ],
        "unassigned": int((cubes["element_id"] == "").sum()),
        "unquantified": int(
            ((cubes["quantity_unit"] != "") & ~np.isfinite(cubes["quantity"].to_numpy(float))).sum()
        ),
        "element_count": int(element_rows.sum()),
        "elements_with_defects": int((element_rows & (conditions["defect_count"] > 0)).sum()),
        "capped_elements": capped,
        "uid_high_water": int(high),
    }


def _cube_rows(
    defects: list[_Defect],
    by_id: Mapping[str, ElementInfo],
    origin: np.ndarray | None,
    epsg: int,
    config: CubesConfig,
    image_suffix: Mapping[str, str],
    *,
    bridge_id: str,
    inspection_date: str,
) -> tuple[list[dict[str, Any]], list[Track]]:
    """A damage-cube row (without the tracking columns, with WGS 84 lon/lat in degrees)
    and a track (CRS frame, metres) per defect."""
    rows: list[dict[str, Any]] = []
    tracks: list[Track] = []
    for d in defects:
        info = by_id.get(d.element_id) if d.element_id else None
        row, track = _cube(d, info, origin, epsg, config, image_suffix)
        rows.append(
            {"bridge_id": bridge_id, "inspection_date": inspection_date, "defect_key": d.key, **row}
        )
        tracks.append(track)
    if rows:
        lon, lat = _lonlat(np.array([t.centre for t in tracks]), epsg)
        for row, lo, la in zip(rows, lon, lat, strict=True):
            row["lon_deg"], row["lat_deg"] = float(lo), float(la)
    return rows, tracks


def _match_previous(
    previous: PreviousCubes | None,
    defects: list[_Defect],
    tracks: list[Track],
    origin: np.ndarray | None,
    epsg: int,
    config: CubesConfig,
    *,
    bridge_id: str,
    inspection_date: str,
) -> tuple[pd.DataFrame, int, list[tuple[int, int, float]]]:
    """The previous inspection's damage cubes (empty without one), the bridge's highest
    defect number so far, and the matches ``(current, previous, cost)`` of the tracks."""
    pdf = pd.DataFrame()
    high = 0
    matches: list[tuple[int, int, float]] = []
    if previous is not None:
        high = _check_previous(previous, bridge_id, inspection_date)
        pdf = previous.damage_cubes.reset_index(drop=True)
        if len(pdf) and defects:
            if origin is None:
                raise ValueError(
                    "the current defects have no CRS coordinates (no georeference, and "
                    "defects3d has no 'easting_m'/'epsg' values), so they cannot be matched "
                    "to the previous inspection's; georeference the inspection or pass "
                    "previous=None to start a new baseline"
                )
            prev_tracks, pdf = _previous_tracks(previous, epsg)
            matches = match_tracks(tracks, prev_tracks, config)
    return pdf, high, matches


def _new_uids(
    rows: list[dict[str, Any]], matched: Mapping[int, int], bridge_id: str, high: int
) -> dict[int, str]:
    """Ids for the unmatched rows, numbered above ``high`` in the order of their keys."""
    new_order = sorted(
        (i for i in range(len(rows)) if i not in matched), key=lambda i: rows[i]["defect_key"]
    )
    return {i: f"{bridge_id}-D{high + k + 1:04d}" for k, i in enumerate(new_order)}


def _track_columns(
    rows: list[dict[str, Any]],
    defects: list[_Defect],
    matched: Mapping[int, int],
    new_uid: Mapping[int, str],
    pdf: pd.DataFrame,
    previous: PreviousCubes | None,
    prev_date: str | None,
    config: CubesConfig,
) -> None:
    """Fill (in place) each row's id, status, changes since the previous inspection and
    comment."""
    nan = float("nan")
    for i, (row, d) in enumerate(zip(rows, defects, strict=True)):
        change = {"length_m": nan, "max_width_mm": nan, "area_m2": nan}
        trend: dict[str, int] = {}
        if i in matched:
            prev = pdf.iloc[matched[i]]
            grown, change, trend = _grown(d, prev, config)
            row.update(
                defect_uid=str(prev["defect_uid"]),
                status="grown" if grown else "unchanged",
                previous_defect_key=str(prev["defect_key"]),
            )
        else:
            row.update(
                defect_uid=new_uid[i],
                status="baseline" if previous is None else "new",
                previous_defect_key=None,
            )
        row.update(
            previous_inspection_date=prev_date,
            length_change_m=change["length_m"],
            max_width_change_mm=change["max_width_mm"],
            area_change_m2=change["area_m2"],
            general_comments=_comment(
                d, row["condition_state"], row["component"], row["status"], prev_date, change, trend
            ),
        )


def _not_found_again(
    pdf: pd.DataFrame, matched: Mapping[int, int], no_bridge: str | None
) -> pd.DataFrame:
    """The previous rows no current defect matched (none when the flight saw no bridge)."""
    matched_prev = set(matched.values())
    lost = [] if no_bridge else [j for j in range(len(pdf)) if j not in matched_prev]
    return pdf.iloc[lost].reset_index(drop=True)


def _log_summary(bridge_id: str, inspection_date: str, summary: Mapping[str, Any]) -> None:
    """One log line of the inspection's defect counts."""
    log.info(
        "%s %s: %d defects (%d matched, %d new, %d grown), %d not found again",
        bridge_id,
        inspection_date,
        summary["defect_count"],
        summary["matched"],
        summary["new"],
        summary["grown"],
        summary["not_found_again_count"],
    )


def build_damage_cubes(
    defects3d: pd.DataFrame,
    *,
    bridge_id: str,
    inspection_date: str,
    georeference: Any = None,
    elements: pd.DataFrame | None = None,
    previous: PreviousCubes | None = None,
    config: CubesConfig | None = None,
    image_suffix: Mapping[str, str] | None = None,
    no_bridge: str | None = None,
) -> CubesResult:
    """Damage cubes and the element condition record of one inspection.

    Parameters
    ----------
    defects3d : pandas.DataFrame
        ``mapped_defects/defects3d.parquet`` (section 1 of the contract; the CRS columns
        ``easting_m``, ``northing_m``, ``height_m``, ``epsg`` are optional).
    bridge_id, inspection_date : str
        The partition; the date is ``YYYY-MM-DD``.
    georeference : object with ``origin_crs_m`` (E, N, H in m) and ``epsg``, or None
        The inspection's georeference (``sparse_reconstruction/georeference.json``).
        None (or ``georeferenced`` False): the CRS is taken from defects3d's own CRS
        columns when every row has them; else the CRS columns are NaN, ``epsg`` is 0,
        ``polyline_crs_m`` is empty and the defects cannot be matched to a previous
        inspection (a ``previous`` with defects then raises ``ValueError``).
    elements : pandas.DataFrame, optional
        ``element_labels/elements.parquet``. Every element gets a row in the condition
        record (no defects: all of it in CS1). None: only the elements named by the
        defects are listed, with unknown totals.
    previous : PreviousCubes, optional
        The previous inspection of the bridge (:func:`~bridge_pipeline.cubes.io.
        read_damage_cubes`). None: every defect is a ``"baseline"`` defect.
    config : CubesConfig, optional
        Defaults to ``CubesConfig()``.
    image_suffix : mapping of str to str, optional
        Photo name (stem) -> file name with extension, for ``original_image``; a name
        not in it gets ``config.default_image_ext``.
    no_bridge : str, optional
        Why the element stage found no bridge in the flight (``element_labels``). The
        summary says so, and no previous defect is declared "not found again": the
        flight did not look at the bridge.

    Returns
    -------
    CubesResult

    Raises
    ------
    ValueError
        Naming the column: missing columns, values of the wrong kind, repeated keys,
        CRS columns that disagree with the georeference, a previous inspection of
        another bridge or not earlier than this one, or one that cannot be matched.
    """
    validate_bridge_id(bridge_id)
    validate_inspection_date(inspection_date)
    config = config or CubesConfig()
    image_suffix = dict(image_suffix or {})
    defects = _read_defects(defects3d)
    origin, epsg, crs_source = _crs_origin(defects3d, defects, georeference)
    infos, by_id = _element_lookup(elements, defects)
    rows, tracks = _cube_rows(
        defects,
        by_id,
        origin,
        epsg,
        config,
        image_suffix,
        bridge_id=bridge_id,
        inspection_date=inspection_date,
    )

    # stable ids: match to the previous inspection, number the rest above its highest
    prev_date = previous.inspection_date if previous is not None else None
    pdf, high, matches = _match_previous(
        previous,
        defects,
        tracks,
        origin,
        epsg,
        config,
        bridge_id=bridge_id,
        inspection_date=inspection_date,
    )
    matched = {i: j for i, j, _ in matches}
    new_uid = _new_uids(rows, matched, bridge_id, high)
    high += len(new_uid)
    _track_columns(rows, defects, matched, new_uid, pdf, previous, prev_date, config)
    cubes = (
        conform(pd.DataFrame(rows), DAMAGE_CUBE_SCHEMA) if rows else empty_frame(DAMAGE_CUBE_SCHEMA)
    )
    conditions, capped = element_conditions(
        infos, cubes, bridge_id=bridge_id, inspection_date=inspection_date
    )
    not_found = _not_found_again(pdf, matched, no_bridge)
    summary = _summary(
        bridge_id=bridge_id,
        inspection_date=inspection_date,
        prev_date=prev_date,
        config=config,
        origin=origin,
        epsg=epsg,
        crs_source=crs_source,
        cubes=cubes,
        conditions=conditions,
        not_found=not_found,
        matched=len(matched),
        capped=capped,
        high=high,
    )
    summary["no_bridge"] = no_bridge
    _log_summary(bridge_id, inspection_date, summary)
    return CubesResult(
        cubes=cubes, conditions=conditions, summary=summary, not_found_again=not_found
    )


def _overlay_name(photo_name: str) -> str:
    """File name of a photo's overlay in the defect stage (its file-safe name's)."""
    return DefectsLayout.relative().overlay(photo_name).name
