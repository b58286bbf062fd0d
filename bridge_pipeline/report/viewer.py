"""The offline 3-D viewer: the segmented cloud and the damage cubes in one HTML file.

Like the research report's Figure 5.1 (damage cubes on the segmented point cloud), but
interactive: orbit, zoom, pan, click a cube to read its damage-cube record, filter by
element, defect type and condition state, and show the previous inspection's cubes.

The page is self-contained: its WebGL code is written here (no library, no CDN), the
cloud is embedded as base64 typed arrays (float32 positions relative to the cloud centre,
uint8 element ids) and the cubes as JSON. A Content-Security-Policy forbids every
network request. See ``docs/viewer.md``.
"""

from __future__ import annotations

import base64
import colorsys
import dataclasses
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.aashto import CONDITION_STATE_NAMES
from bridge_pipeline.core.atomic import write_text_atomic
from bridge_pipeline.cubes.schema import DAMAGE_CUBE_COLUMNS, require_columns
from bridge_pipeline.report._html import CS_COLOURS, cube_type, jsonable, script_json, text
from bridge_pipeline.report._viewer_assets import VIEWER_CSS, VIEWER_JS

__all__ = [
    "CUBE_BLUE",
    "CUBE_REQUIRED",
    "ELEMENT_PALETTE",
    "PREVIOUS_COLOUR",
    "element_colours",
    "viewer_data",
    "write_viewer",
]

log = logging.getLogger("bridge_pipeline.report")

CUBE_REQUIRED: tuple[str, ...] = (
    "defect_uid",
    "component",
    "element_id",
    "condition_state",
    "x_local_m",
    "y_local_m",
    "z_local_m",
    *(f"{a}_{c}" for a in "uvw" for c in "xyz"),
    "dim_length_m",
    "dim_width_m",
    "dim_depth_m",
)
"""Damage-cube columns the viewer needs; every other column is shown in the panel."""

# Muted colours for the cloud, so the saturated cube colours stand out on it.
ELEMENT_PALETTE: tuple[tuple[int, int, int], ...] = (
    (143, 184, 222),
    (181, 207, 143),
    (217, 179, 140),
    (195, 166, 216),
    (143, 209, 198),
    (224, 163, 182),
    (191, 191, 160),
    (159, 176, 200),
    (214, 194, 143),
    (168, 213, 162),
    (201, 160, 122),
    (163, 196, 224),
)
CUBE_BLUE = (31, 95, 214)  # the report's Figure 5.1 blue boxes
PREVIOUS_COLOUR = (176, 92, 255)
NOT_BRIDGE_COLOUR = (110, 114, 120)
BACKGROUND = (32, 36, 43)
MIN_DIM_M = 0.01
TYPE_LABELS = {"crack": "Crack", "spall": "Spall", "other": "Other area defect"}
UNASSIGNED_LABEL = "Unassigned (no element)"


def element_colours(n: int) -> np.ndarray:
    """``n`` distinct muted RGB colours (n, 3) uint8: the palette, then golden-angle hues."""
    out = np.zeros((n, 3), np.uint8)
    for i in range(n):
        if i < len(ELEMENT_PALETTE):
            out[i] = ELEMENT_PALETTE[i]
        else:
            h = (i * 0.618033988749895) % 1.0
            out[i] = np.round(np.array(colorsys.hsv_to_rgb(h, 0.35, 0.85)) * 255)
    return out


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _elements_table(elements: Any) -> pd.DataFrame:
    df = elements if isinstance(elements, pd.DataFrame) else pd.DataFrame(elements)
    require_columns(df, ("element_id", "name"), "elements")
    df = df.reset_index(drop=True).copy()
    if "element_index" not in df.columns:
        df["element_index"] = np.arange(len(df))
    idx = pd.to_numeric(df["element_index"], errors="coerce")
    if idx.isna().any() or (idx < 0).any() or (idx % 1 != 0).any():
        raise ValueError("elements: column 'element_index' must hold integers >= 0")
    df["element_index"] = idx.astype("int64")
    if df["element_index"].duplicated().any():
        dup = sorted(set(df.loc[df["element_index"].duplicated(), "element_index"]))
        raise ValueError(f"elements: repeated element_index {dup[:5]}")
    return df.sort_values("element_index", kind="stable").reset_index(drop=True)


def _unit_or(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if np.isfinite(n) and n > 1e-9 else fallback


def _cube_records(
    df: pd.DataFrame,
    centres_local: np.ndarray,
    view_centre: np.ndarray,
    why_not_placed: str,
) -> list[dict[str, Any]]:
    """One JSON record per cube: all properties, geometry relative to ``view_centre``."""
    cols = [c for c in DAMAGE_CUBE_COLUMNS if c in df.columns]
    cols += [c for c in df.columns if c not in cols]
    eye = np.eye(3)
    out = []
    for i, row in enumerate(df.to_dict("records")):
        c = centres_local[i]
        placed = bool(np.all(np.isfinite(c)))
        u = _unit_or(np.array([row[f"u_{k}"] for k in "xyz"], float), eye[0])
        v = _unit_or(np.array([row[f"v_{k}"] for k in "xyz"], float), eye[1])
        w = _unit_or(np.array([row[f"w_{k}"] for k in "xyz"], float), eye[2])
        dims = np.array([row["dim_length_m"], row["dim_width_m"], row["dim_depth_m"]], float)
        dims = np.where(np.isfinite(dims) & (dims > 0), dims, 0.05)
        cs = row["condition_state"]
        props = {
            k: jsonable(row[k], decimals=3 if k.startswith("polyline") else None) for k in cols
        }
        out.append(
            {
                "props": props,
                "placed": placed,
                "why": "" if placed else why_not_placed,
                "g": {
                    "c": [round(float(x), 4) for x in (c - view_centre)] if placed else None,
                    "u": [round(float(x), 6) for x in u],
                    "v": [round(float(x), 6) for x in v],
                    "w": [round(float(x), 6) for x in w],
                    "d": [round(max(float(x), MIN_DIM_M), 4) for x in dims],
                },
                "f": {
                    "element": str(row["element_id"] or "")
                    if not pd.isna(row["element_id"])
                    else "",
                    "type": cube_type(row),
                    "cs": "?" if pd.isna(cs) else str(int(cs)),
                },
            }
        )
    return out


def _local_centres(df: pd.DataFrame) -> np.ndarray:
    return df[["x_local_m", "y_local_m", "z_local_m"]].to_numpy(float).reshape(-1, 3)


def _current_origin(cubes: pd.DataFrame) -> tuple[np.ndarray | None, int]:
    """The inspection's local origin in its CRS (from cube centres) and its EPSG code."""
    need = ("easting_m", "northing_m", "height_m", "epsg")
    if cubes is None or not len(cubes) or any(c not in cubes.columns for c in need):
        return None, 0
    crs = cubes[list(need[:3])].to_numpy(float)
    loc = _local_centres(cubes)
    ok = np.all(np.isfinite(crs), axis=1) & np.all(np.isfinite(loc), axis=1)
    epsg = pd.to_numeric(cubes["epsg"], errors="coerce").fillna(0).astype(int).to_numpy()
    ok &= epsg > 0
    if not ok.any():
        return None, 0
    return np.median(crs[ok] - loc[ok], axis=0), int(np.bincount(epsg[ok]).argmax())


def _previous_centres(
    previous: pd.DataFrame, origin: np.ndarray | None, epsg: int
) -> tuple[np.ndarray, str]:
    """The previous cubes' centres in the current local frame, and a note for the page."""
    need = ("easting_m", "northing_m", "height_m", "epsg")
    has_crs = all(c in previous.columns for c in need)
    if origin is None or not has_crs or epsg <= 0:
        why = (
            "the current inspection has no CRS coordinates"
            if origin is None
            else "the previous cubes have no CRS columns"
        )
        return _local_centres(previous), (
            f"Previous cubes drawn at their own local coordinates ({why}): each inspection "
            "has its own origin, so they may sit offset from this cloud."
        )
    from bridge_pipeline.cubes.tracking import reproject

    crs = previous[list(need[:3])].to_numpy(float).reshape(-1, 3)
    p_epsg = pd.to_numeric(previous["epsg"], errors="coerce").fillna(0).astype(int).to_numpy()
    ok = np.all(np.isfinite(crs), axis=1) & (p_epsg > 0)
    out = np.full_like(crs, np.nan)
    notes = ["Previous cubes placed by their CRS coordinates."]
    for src in sorted(set(p_epsg[ok].tolist())):
        m = ok & (p_epsg == src)
        out[m] = reproject(crs[m], src, epsg) - origin
        if src != epsg:
            notes.append(f"{int(m.sum())} reprojected from EPSG:{src} to EPSG:{epsg}.")
    if (~ok).any():
        notes.append(f"{int((~ok).sum())} without CRS coordinates are not drawn.")
    return out, " ".join(notes)


def _checked_points(
    points_xyz_local: np.ndarray,
    point_element_index: np.ndarray,
    points_rgb: np.ndarray | None,
    max_points: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The cloud (n, 3) float (local metres), its element indices (n,) int64 and its
    colours (n, 3) uint8 (or None), checked; ``ValueError`` naming the bad input."""
    xyz = np.asarray(points_xyz_local, dtype=float)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"points_xyz_local must have shape (n, 3), got {xyz.shape}")
    if not np.all(np.isfinite(xyz)):
        bad = int((~np.all(np.isfinite(xyz), axis=1)).sum())
        raise ValueError(f"points_xyz_local has {bad} rows with NaN or infinite coordinates")
    labels = np.asarray(point_element_index)
    if labels.shape != (len(xyz),):
        raise ValueError(f"point_element_index must have shape ({len(xyz)},), got {labels.shape}")
    if labels.size and not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"point_element_index must hold integers, got dtype {labels.dtype}")
    labels = labels.astype(np.int64)
    rgb = None
    if points_rgb is not None:
        rgb = np.asarray(points_rgb)
        if rgb.shape != (len(xyz), 3):
            raise ValueError(f"points_rgb must have shape ({len(xyz)}, 3), got {rgb.shape}")
        rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)):
        raise ValueError(f"max_points must be an integer, got {max_points!r}")
    if max_points < 0:
        raise ValueError(f"max_points must be >= 0, got {max_points}")
    return xyz, labels, rgb


@dataclasses.dataclass(frozen=True, eq=False)
class _Ids:
    """Compact element ids of the points: the table's elements in ``element_index``
    order are ``0..k-1``, points on no element ``not_bridge`` (stored as ``id_dtype``)."""

    compact: np.ndarray
    k: int
    id_dtype: type
    not_bridge: int


def _compact_ids(labels: np.ndarray, el: pd.DataFrame) -> _Ids:
    """Map the points' ``element_index`` onto compact ids (``ValueError`` for unknown ones)."""
    k = len(el)
    id_dtype, not_bridge = (np.uint8, 255) if k < 255 else (np.uint16, 65535)
    if k >= 65535:
        raise ValueError(f"elements: {k} elements, the viewer shows at most 65534")
    max_idx = int(el["element_index"].max()) if k else -1
    lut = np.full(max_idx + 1, -1, np.int64)
    lut[el["element_index"].to_numpy()] = np.arange(k)
    bridge = labels >= 0
    unknown = bridge.copy()
    if k:
        unknown &= (labels > max_idx) | (lut[np.clip(labels, 0, max_idx)] < 0)
    if unknown.any():
        vals = sorted(set(labels[unknown].tolist()))
        raise ValueError(
            f"point_element_index holds {vals[:5]} which are not in elements['element_index']"
            " (pass the element table written with the same labelled cloud)"
        )
    compact = np.full(len(labels), not_bridge, np.int64)
    compact[bridge] = lut[labels[bridge]]
    return _Ids(compact, k, id_dtype, not_bridge)


def _view_centre(xyz: np.ndarray, cubes: pd.DataFrame) -> np.ndarray:
    """Centre of the view (local metres): of the cloud's box, else the cubes' median."""
    if len(xyz):
        return (xyz.min(axis=0) + xyz.max(axis=0)) / 2
    if len(cubes) and np.isfinite(_local_centres(cubes)).all(axis=1).any():
        c = _local_centres(cubes)
        return np.nanmedian(c[np.isfinite(c).all(axis=1)], axis=0)
    return np.zeros(3)


@dataclasses.dataclass(frozen=True, eq=False)
class _Sample:
    """The points shown: indices ``keep`` into the cloud of ``n_all``, positions ``rel``
    relative to the view centre (little-endian float32, metres), compact ``ids``."""

    n_all: int
    keep: np.ndarray
    rel: np.ndarray
    ids: np.ndarray


def _sample_points(
    xyz: np.ndarray, ids: _Ids, centre: np.ndarray, max_points: int, seed: int
) -> _Sample:
    """At most ``max_points`` of the cloud, a seeded random subsample when there are more."""
    n_all = len(xyz)
    keep = np.arange(n_all)
    if n_all > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(n_all, max_points, replace=False))
    rel = (xyz[keep] - centre).astype("<f4")
    return _Sample(n_all, keep, rel, ids.compact[keep].astype(ids.id_dtype))


def _crs_of(
    cubes: pd.DataFrame,
    previous_cubes: pd.DataFrame | None,
    origin_crs_m: Sequence[float] | None,
) -> tuple[np.ndarray | None, int]:
    """The inspection's local origin in its CRS (E, N, H metres) and its EPSG code."""
    if origin_crs_m is not None:
        origin = np.asarray(origin_crs_m, float).reshape(3)
        # an inspection with no cubes (nothing confirmed, or no bridge found) names no
        # CRS of its own: the bridge's previous record is in the bridge's CRS
        epsg = _current_origin(cubes)[1] or _current_origin(previous_cubes)[1]
        return origin, epsg
    return _current_origin(cubes)


def _previous_record(
    previous_cubes: pd.DataFrame | None, origin: np.ndarray | None, epsg: int, centre: np.ndarray
) -> dict[str, Any] | None:
    """The previous inspection's cubes for the page (date, placement note, records)."""
    if previous_cubes is None:
        return None
    p_centres, note = _previous_centres(previous_cubes, origin, epsg)
    dates = sorted(set(previous_cubes.get("inspection_date", pd.Series(dtype=str)).astype(str)))
    return {
        "date": ", ".join(dates) or "previous",
        "note": note,
        "cubes": _cube_records(previous_cubes, p_centres, centre, "no CRS position"),
    }


def _view_radius(rel: np.ndarray, cur: list[dict[str, Any]]) -> float:
    """View radius (m): 98 % of the cloud (sample) and the cubes, so outliers do not
    shrink it; 5 % more, at least 1 m."""
    cube_c = np.array([c["g"]["c"] for c in cur if c["placed"]], float).reshape(-1, 3)
    allp = np.vstack([rel.astype(float).reshape(-1, 3), cube_c])
    radius = float(np.percentile(np.linalg.norm(allp, axis=1), 98)) if len(allp) else 1.0
    return max(radius * 1.05, 1.0)


def _element_items(
    el: pd.DataFrame,
    ids: _Ids,
    sample: _Sample,
    cubes: pd.DataFrame,
    cur: list[dict[str, Any]],
    prev: dict[str, Any] | None,
) -> tuple[list[dict[str, Any]], np.ndarray]:
    """The element filter's entries (the table's elements, then those named only by
    cubes), and the shown points per compact id."""
    colours = element_colours(ids.k)
    cube_el = pd.Series([c["f"]["element"] for c in cur], dtype=object)
    prev_el = pd.Series([c["f"]["element"] for c in (prev["cubes"] if prev else [])], dtype=object)
    counts_pts = np.bincount(sample.ids.astype(np.int64), minlength=ids.not_bridge + 1)
    el_items = []
    for i, row in el.iterrows():
        eid = str(row["element_id"])
        el_items.append(
            {
                "key": eid,
                "label": str(row["name"]) or eid,
                "colour": colours[i].tolist(),
                "n_points": int(counts_pts[i]),
                "n_cubes": int((cube_el == eid).sum()),
            }
        )
    known = {e["key"] for e in el_items}
    names = dict(zip(cubes["element_id"].astype(str), cubes["component"].astype(str), strict=True))
    for eid in sorted((set(cube_el) | set(prev_el)) - known):
        el_items.append(
            {
                "key": eid,
                "label": UNASSIGNED_LABEL if eid == "" else names.get(eid, eid) or eid,
                "colour": None,
                "n_points": 0,
                "n_cubes": int((cube_el == eid).sum()),
            }
        )
    return el_items, counts_pts


def _filters(
    el_items: list[dict[str, Any]], cur: list[dict[str, Any]], prev: dict[str, Any] | None
) -> dict[str, Any]:
    """Filter options: those of either inspection; counts: this inspection's cubes."""
    cur_f = [c["f"] for c in cur]
    all_f = cur_f + [c["f"] for c in (prev["cubes"] if prev else [])]
    types = [t for t in TYPE_LABELS if any(f["type"] == t for f in all_f)]
    states = sorted({f["cs"] for f in all_f}, key=lambda s: (not s.isdigit(), s))
    return {
        "elements": el_items,
        "types": [
            {"key": t, "label": TYPE_LABELS[t], "n": sum(f["type"] == t for f in cur_f)}
            for t in types
        ],
        "states": [
            {
                "key": s,
                "label": f"CS{s} {CONDITION_STATE_NAMES.get(int(s), '')}".strip()
                if s.isdigit()
                else "no condition state",
                "n": sum(f["cs"] == s for f in cur_f),
            }
            for s in states
        ],
    }


def _info_text(sample: _Sample, seed: int, cur: list[dict[str, Any]], epsg: int) -> str:
    """The page's one-line summary of what it shows."""
    n_all = sample.n_all
    n_placed = sum(c["placed"] for c in cur)
    return (
        f"{len(sample.keep):,} of {n_all:,} points shown"
        + (f" (random subsample, seed {seed})" if len(sample.keep) < n_all else "")
        + f"; {len(cur)} damage cubes"
        + (f" ({len(cur) - n_placed} without a position)" if n_placed < len(cur) else "")
        + (f"; CRS EPSG:{epsg}" if epsg else "; local frame only (no CRS)")
        + ". Coordinates in the panel are the damage-cube table's own."
    )


def viewer_data(
    *,
    points_xyz_local: np.ndarray,
    point_element_index: np.ndarray,
    elements: Any,
    cubes: pd.DataFrame,
    previous_cubes: pd.DataFrame | None = None,
    title: str = "",
    max_points: int = 300_000,
    points_rgb: np.ndarray | None = None,
    origin_crs_m: Sequence[float] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """The JSON-ready data the viewer page embeds (see :func:`write_viewer`)."""
    xyz, labels, rgb = _checked_points(
        points_xyz_local, point_element_index, points_rgb, max_points
    )
    el = _elements_table(elements)
    require_columns(cubes, CUBE_REQUIRED, "cubes")
    if previous_cubes is not None:
        require_columns(previous_cubes, CUBE_REQUIRED, "previous_cubes")

    # Element ids: the table's elements in element_index order -> 0..k-1, "not bridge" last.
    ids = _compact_ids(labels, el)
    k, id_dtype, not_bridge = ids.k, ids.id_dtype, ids.not_bridge
    centre = _view_centre(xyz, cubes)
    sample = _sample_points(xyz, ids, centre, max_points, seed)
    keep, rel, pt_ids = sample.keep, sample.rel, sample.ids

    cur_centres = _local_centres(cubes)
    origin, epsg = _crs_of(cubes, previous_cubes, origin_crs_m)
    cur = _cube_records(cubes, cur_centres, centre, "no local position (x/y/z_local_m)")
    prev = _previous_record(previous_cubes, origin, epsg, centre)
    radius = _view_radius(rel, cur)
    el_items, counts_pts = _element_items(el, ids, sample, cubes, cur, prev)
    return {
        "title": title,
        "info": _info_text(sample, seed, cur, epsg),
        "centre_local_m": jsonable(centre),
        "view": {"target": [0.0, 0.0, 0.0], "radius": radius},
        "points": {
            "count": len(keep),
            "count_total": sample.n_all,
            "positions": _b64(rel),
            "ids": _b64(pt_ids.astype("<u2") if id_dtype is np.uint16 else pt_ids),
            "id_bytes": 2 if id_dtype is np.uint16 else 1,
            "rgb": _b64(rgb[keep]) if rgb is not None else None,
            "not_bridge_id": not_bridge,
            "n_not_bridge": int(counts_pts[not_bridge]),
        },
        "elements": [
            {"id": i, "key": e["key"], "colour": e["colour"]} for i, e in enumerate(el_items[:k])
        ],
        "cubes": cur,
        "previous": prev,
        "filters": _filters(el_items, cur, prev),
        "colours": {
            "cs": {str(k_): list(v) for k_, v in CS_COLOURS.items()},
            "blue": list(CUBE_BLUE),
            "previous": list(PREVIOUS_COLOUR),
            "not_bridge": list(NOT_BRIDGE_COLOUR),
            "background": list(BACKGROUND),
        },
        "cs_names": {str(k_): v for k_, v in CONDITION_STATE_NAMES.items()},
    }


_CSP = (
    "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
    "img-src data:; base-uri 'none'; form-action 'none'"
)


def _page(data: dict[str, Any], title: str) -> str:
    t = text(title)
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{_CSP}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="bridge_pipeline.report">
<title>{t}</title>
<style>{VIEWER_CSS}</style>
</head>
<body>
<div id="bp-app">
<aside id="bp-side">
<h1 id="bp-title">{t}</h1>
<div id="bp-info"></div>
<h2>Elements (point colour)</h2>
<div id="bp-f-element"></div>
<h2>Defect type</h2>
<div id="bp-f-type"></div>
<h2>Condition state</h2>
<div id="bp-f-cs"></div>
<div id="bp-prev">
<h2>Previous inspection</h2>
<label class="bp-wrap"><input type="checkbox" id="bp-prev-toggle">
<span id="bp-prev-label"></span></label>
<p class="bp-note" id="bp-prev-note"></p>
</div>
<h2>Display</h2>
<div class="bp-row">Cubes:
<label><input type="radio" name="bp-cubecol" value="cs" checked> by condition state</label>
<label><input type="radio" name="bp-cubecol" value="blue"> blue</label></div>
<div class="bp-row">Points:
<label><input type="radio" name="bp-ptcol" value="element" checked> by element</label>
<label><input type="radio" name="bp-ptcol" value="rgb"> photo colour</label></div>
<div class="bp-row">Point size <input type="range" id="bp-ptsize" min="1" max="8" step="0.5"
 value="2"></div>
<div class="bp-row">Cube size <input type="range" id="bp-cubescale" min="1" max="20" step="1"
 value="1"><span id="bp-cubescale-v">x1</span></div>
<div class="bp-row"><button type="button" class="bp-btn" id="bp-reset">Reset view (R)</button></div>
<div id="bp-cube-legend"></div>
<h2>Defects <span id="bp-list-count" class="bp-note"></span></h2>
<ul id="bp-list"></ul>
</aside>
<main id="bp-main">
<canvas id="bp-canvas" tabindex="0"></canvas>
<div id="bp-nogl" hidden></div>
<div id="bp-help">Drag: orbit · right-drag or shift-drag: pan · wheel: zoom · click a cube:
 its record · F: centre on it · R: reset · Esc: clear</div>
<section id="bp-panel" hidden>
<button type="button" id="bp-close" title="Close">×</button>
<h2 id="bp-panel-title"></h2>
<div id="bp-panel-body"></div>
</section>
</main>
</div>
<script type="application/json" id="bp-data">{script_json(data)}</script>
<script>{VIEWER_JS}</script>
</body>
</html>
"""


def write_viewer(
    out_path: str | os.PathLike[str],
    *,
    points_xyz_local: np.ndarray,
    point_element_index: np.ndarray,
    elements: Any,
    cubes: pd.DataFrame,
    previous_cubes: pd.DataFrame | None = None,
    title: str,
    max_points: int = 300_000,
    points_rgb: np.ndarray | None = None,
    origin_crs_m: Sequence[float] | None = None,
    seed: int = 0,
) -> Path:
    """Write the offline 3-D viewer of one inspection as one self-contained HTML file.

    Parameters
    ----------
    out_path : path-like
        The ``.html`` file to write (atomically; folders are created).
    points_xyz_local : ndarray, shape (n, 3), float
        The labelled cloud in the inspection's local frame (m), e.g. from
        ``bridge_pipeline.elements.io.read_labelled(element_labels_dir)``.
    point_element_index : ndarray, shape (n,), int
        Each point's ``element_index`` in ``elements``; -1 = not bridge.
    elements : DataFrame or sequence of dict
        ``element_labels/elements.parquet``: ``element_index`` (row order when absent),
        ``element_id``, ``name``.
    cubes : DataFrame
        ``damage_cubes/damage_cubes.parquet`` of this inspection (at least
        :data:`CUBE_REQUIRED`; every column is shown when a cube is clicked).
    previous_cubes : DataFrame, optional
        The previous inspection's damage cubes, drawn semi-transparent in violet behind a
        toggle. Placed by their CRS columns (``easting_m`` ... minus this inspection's
        origin, reprojected when the EPSG code differs), since each inspection has its own
        local origin; at their own local coordinates when either side has no CRS.
    title : str
        Page title (escaped).
    max_points : int, default 300_000
        At most this many points are embedded (a seeded random subsample).
    points_rgb : ndarray, shape (n, 3), uint8, optional
        Photo colours (``bridge_pipeline.dense.read_ply``); adds a "photo colour" mode.
    origin_crs_m : sequence of 3 float, optional
        This inspection's local origin in its CRS (``georeference.json``); by default
        derived from the cubes (``easting_m - x_local_m``). Only used for
        ``previous_cubes``.
    seed : int, default 0
        Seed of the point subsample.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ValueError
        Naming the bad argument: wrong shapes, non-finite points, point element indices
        not in ``elements``, missing cube columns.

    Notes
    -----
    Cubes are coloured by condition state (CS1 green, CS2 yellow, CS3 orange, CS4 red) by
    default; the page can switch to the report's single blue. Sizes are
    ``dim_length_m`` x ``dim_width_m`` x ``dim_depth_m`` along ``u``, ``v``, ``w`` at
    ``x/y/z_local_m``; a "cube size" slider enlarges them on screen.
    """
    data = viewer_data(
        points_xyz_local=points_xyz_local,
        point_element_index=point_element_index,
        elements=elements,
        cubes=cubes,
        previous_cubes=previous_cubes,
        title=title,
        max_points=max_points,
        points_rgb=points_rgb,
        origin_crs_m=origin_crs_m,
        seed=seed,
    )
    page = _page(data, title)
    path = write_text_atomic(out_path, page)
    log.info(
        "viewer %s: %d points, %d cubes, %.1f MB",
        path,
        data["points"]["count"],
        len(data["cubes"]),
        len(page) / 1e6,
    )
    return path
