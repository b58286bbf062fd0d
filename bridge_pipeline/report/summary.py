"""The inspection summary page: element condition record, growth and the worst defects.

One self-contained HTML file (inline CSS, images embedded as base64 JPEG, no script, no
network): the header (bridge, date, CRS), the element condition table in the shape of the
national element record (element number, name, total quantity and unit, CS1-CS4
quantities and percentages; AASHTO *Manual for Bridge Element Inspection*), the growth
since the previous inspection, the worst defects with a thumbnail each, all defects, and
links to the 3-D viewer and the export files. See ``docs/viewer.md``.
"""

from __future__ import annotations

import base64
import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge_pipeline.core.aashto import AASHTO_DEFECTS, CONDITION_STATE_NAMES
from bridge_pipeline.core.atomic import write_text_atomic
from bridge_pipeline.core.layout import BRIDGE_RECIPE_FILE, MappingLayout
from bridge_pipeline.cubes.schema import require_columns
from bridge_pipeline.report._html import (
    CS_COLOURS,
    cube_type,
    fmt_num,
    relative_href,
    text,
)

__all__ = [
    "CONDITIONS_REQUIRED",
    "REPORT_CUBES_REQUIRED",
    "make_thumbnail",
    "worst_defects",
    "write_report",
]

log = logging.getLogger("bridge_pipeline.report")

REPORT_CUBES_REQUIRED: tuple[str, ...] = (
    "defect_uid",
    "status",
    "component",
    "aashto_defect",
    "condition_state",
    "length_m",
    "max_width_mm",
    "area_m2",
)
"""Damage-cube columns the report needs (others are used when present)."""

CONDITIONS_REQUIRED: tuple[str, ...] = (
    "element_id",
    "element_name",
    "aashto_element",
    "aashto_defect",
    "total_quantity",
    "unit",
    "cs1_quantity",
    "cs2_quantity",
    "cs3_quantity",
    "cs4_quantity",
    "defect_count",
)
"""Element-condition columns the report needs (``note`` is shown when present)."""

THUMB_MAX_PX = 360
# where the page sends a reader for more, relative to the inspection folder
_MAPPING = MappingLayout.relative()
_MISSING = {"", "none", "nan", "<na>", "null"}

_CSS = """
body { font: 14px/1.4 system-ui, sans-serif; color: #1b1f24; margin: 24px auto;
  max-width: 1180px; padding: 0 16px; }
h1 { font-size: 22px; margin: 0 0 8px; }
h2 { font-size: 17px; margin: 28px 0 8px; border-bottom: 2px solid #c9ced6; padding-bottom: 3px; }
table { border-collapse: collapse; margin: 6px 0; }
th, td { border: 1px solid #d0d5dc; padding: 3px 7px; vertical-align: top; }
th { background: #eef0f3; text-align: left; font-weight: 600; }
td.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.n small { display: block; color: #5a6270; }
table.meta th { width: 190px; }
tr.defect td { background: #fafbfc; font-size: 13px; }
tr.defect td:first-child { padding-left: 22px; }
.cs { display: inline-block; min-width: 34px; text-align: center; border-radius: 3px;
  padding: 0 4px; font-weight: 600; }
.cards { display: grid; grid-template-columns: repeat(auto-fill, minmax(270px, 1fr));
  gap: 12px; }
.card { border: 1px solid #d0d5dc; border-radius: 6px; padding: 8px; break-inside: avoid; }
.card img { width: 100%; height: auto; max-height: 360px; object-fit: contain; display: block;
  margin-bottom: 6px; }
.card h3 { font-size: 14px; margin: 0 0 4px; word-break: break-all; }
.card p { margin: 3px 0; font-size: 13px; }
.muted { color: #5a6270; }
.alert { border: 2px solid #b3261e; background: #fdecea; padding: 8px 12px; border-radius: 6px; }
.counts span { display: inline-block; margin-right: 18px; }
.counts b { font-size: 18px; }
footer { margin-top: 32px; color: #5a6270; font-size: 12px; }
@media print { body { margin: 0; max-width: none; } a { color: inherit; } }
"""

_CSP = (
    "default-src 'none'; style-src 'unsafe-inline'; img-src data:; base-uri 'none'; "
    "form-action 'none'"
)


def _missing(v: Any) -> bool:
    if v is None or v is pd.NA:
        return True
    if isinstance(v, float) and math.isnan(v):
        return True
    return isinstance(v, str) and v.strip().lower() in _MISSING


def _num(v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f if math.isfinite(f) else math.nan


def _cs_badge(cs: Any) -> str:
    if _missing(cs):
        return '<span class="cs">—</span>'
    cs = int(cs)
    r, g, b = CS_COLOURS.get(cs, (200, 200, 200))
    fg = "#000" if cs in (2, 3) else "#fff"
    return (
        f'<span class="cs" style="background:rgb({r},{g},{b});color:{fg}" '
        f'title="{text(CONDITION_STATE_NAMES.get(cs, ""))}">CS{cs}</span>'
    )


def _defect_label(row: Mapping[str, Any]) -> str:
    name = row.get("aashto_defect_name")
    num = row.get("aashto_defect")
    if _missing(name) and not _missing(num):
        name = AASHTO_DEFECTS.get(int(num), "")
    if _missing(num):
        return str(name or cube_type(row))
    return f"{int(num)} {name or ''}".strip()


def _fmt_q(q: Any, unit: Any) -> str:
    f = _num(q)
    if math.isnan(f):
        return "—"
    if str(unit) == "each":
        return fmt_num(f, 0) if float(f).is_integer() else fmt_num(f, 2)
    return fmt_num(f, 1)


def _thumb_uri(path: Path, max_px: int = THUMB_MAX_PX) -> str | None:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR) if path.is_file() else None
    if img is None:
        return None
    h, w = img.shape[:2]
    s = min(1.0, max_px / max(h, w))
    if s < 1.0:
        img = cv2.resize(img, (max(1, round(w * s)), max(1, round(h * s))), cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        return None
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def _with_context(x0, x1, y0, y1, w, h, min_px: int, max_aspect: float):
    """Widen a crop to ``min_px`` a side and ``max_aspect`` at most, then move it inside
    the ``w`` x ``h`` photo (clipped only where the photo is smaller)."""
    cw, ch = max(x1 - x0, min_px), max(y1 - y0, min_px)
    cw, ch = max(cw, ch / max_aspect), max(ch, cw / max_aspect)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    cw, ch = min(cw, w), min(ch, h)
    cx = min(max(cx, cw / 2), w - cw / 2)
    cy = min(max(cy, ch / 2), h - ch / 2)
    return cx - cw / 2, cx + cw / 2, cy - ch / 2, cy + ch / 2


def make_thumbnail(
    photo_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    bbox_px: Sequence[float] | None = None,
    centre_px: Sequence[float] | None = None,
    crop_px: int = 512,
    margin: float = 0.25,
    size_px: int = THUMB_MAX_PX,
    min_crop_px: int = 256,
    max_aspect: float = 2.0,
) -> Path:
    """Crop a photo around a defect, shrink it and write it as a JPEG (atomically).

    Parameters
    ----------
    photo_path : path-like
        The photo or overlay image.
    out_path : path-like
        The ``.jpg`` to write.
    bbox_px : (x0, y0, x1, y1), optional
        The defect's box in pixels; the crop adds ``margin`` x the box size on each side,
        and is widened to at least ``min_crop_px`` a side and at most ``max_aspect`` long
        to short, around the box's centre and moved inside the photo, so that a small or
        thin defect is shown with the surface around it, not blown up into a blob.
    centre_px : (x, y), optional
        Without a box: a ``crop_px`` square around this pixel. With neither, the whole
        image is kept.
    size_px : int
        Longest side of the thumbnail (px); never enlarged.

    Raises
    ------
    ValueError
        When the photo cannot be read or the box lies outside it.
    """
    import cv2

    from bridge_pipeline.core.imagefile import write_image_atomic

    img = cv2.imread(str(photo_path), cv2.IMREAD_COLOR) if Path(photo_path).is_file() else None
    if img is None:
        raise ValueError(f"cannot read image {photo_path} (missing or not an image)")
    h, w = img.shape[:2]
    if bbox_px is not None:
        x0, y0, x1, y1 = (float(v) for v in bbox_px)
        mx, my = margin * abs(x1 - x0), margin * abs(y1 - y0)
        x0, x1 = min(x0, x1) - mx, max(x0, x1) + mx
        y0, y1 = min(y0, y1) - my, max(y0, y1) + my
        if x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h:
            raise ValueError(f"crop {bbox_px} lies outside the {w}x{h} image")
        x0, x1, y0, y1 = _with_context(x0, x1, y0, y1, w, h, min_crop_px, max_aspect)
    elif centre_px is not None:
        cx, cy = (float(v) for v in centre_px)
        x0, x1, y0, y1 = cx - crop_px / 2, cx + crop_px / 2, cy - crop_px / 2, cy + crop_px / 2
    else:
        x0, y0, x1, y1 = 0.0, 0.0, float(w), float(h)
    ix0, iy0 = max(0, math.floor(x0)), max(0, math.floor(y0))
    ix1, iy1 = min(w, math.ceil(x1)), min(h, math.ceil(y1))
    if ix1 <= ix0 or iy1 <= iy0:
        raise ValueError(f"crop {bbox_px or centre_px} lies outside the {w}x{h} image")
    crop = img[iy0:iy1, ix0:ix1]
    s = min(1.0, size_px / max(crop.shape[:2]))
    if s < 1.0:
        size = (max(1, round(crop.shape[1] * s)), max(1, round(crop.shape[0] * s)))
        crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
    return write_image_atomic(out_path, crop, [cv2.IMWRITE_JPEG_QUALITY, 85])


def worst_defects(cubes: pd.DataFrame, *, n: int = 12) -> pd.DataFrame:
    """The ``n`` worst defects: highest condition state, then widest, largest, longest.

    Ties are broken by ``defect_uid``; NaN measures sort last.
    """
    require_columns(cubes, REPORT_CUBES_REQUIRED, "cubes")
    if not len(cubes):
        return cubes.copy()

    def neg(col: str) -> pd.Series:
        return -pd.to_numeric(cubes[col], errors="coerce").fillna(-np.inf)

    key = pd.DataFrame(
        {
            "cs": neg("condition_state"),
            "w": neg("max_width_mm"),
            "a": neg("area_m2"),
            "l": neg("length_m"),
            "uid": cubes["defect_uid"].astype(str),
        }
    )
    order = key.sort_values(["cs", "w", "a", "l", "uid"], kind="stable").index
    return cubes.loc[order[:n]].reset_index(drop=True)


MAX_CANDIDATE_ROWS = 200


def _candidates_section(candidates: pd.DataFrame | None) -> str:
    """The defects the photos did not confirm: listed, marked unconfirmed, not counted."""
    if candidates is None or not len(candidates):
        return '<p class="muted">None: every mapped defect was confirmed across views.</p>'
    records = sorted(
        candidates.to_dict("records"),
        key=lambda r: (-_num(r.get("views_detecting")), str(r.get("defect_key"))),
    )
    rows = [
        "<tr>"
        f"<td>{text(r['defect_key'])}</td><td>{text(r.get('type', ''))}</td>"
        f"<td>{text(r.get('element_name') or r.get('element_id') or 'none')}</td>"
        f'<td class="n">{fmt_num(r.get("length_m"), 2)}</td>'
        f'<td class="n">{fmt_num(r.get("max_width_mm"), 2)}</td>'
        f'<td class="n">{fmt_num(r.get("area_m2"), 4)}</td>'
        f'<td class="n">{int(_num(r.get("views_detecting")) or 0)} of '
        f"{int(_num(r.get('views_looking')) or 0)}</td>"
        f"<td>{text(r.get('confirm_reason', ''))}</td></tr>"
        for r in records[:MAX_CANDIDATE_ROWS]
    ]
    head = ["Candidate", "Type", "Element", "Length (m)", "Max width (mm)", "Area (m²)"]
    head += ["Photos detecting / seeing", "Why unconfirmed"]
    more = (
        f'<p class="muted">{len(records) - MAX_CANDIDATE_ROWS} more in '
        f"{_MAPPING.candidates.as_posix()}.</p>"
        if len(records) > MAX_CANDIDATE_ROWS
        else ""
    )
    return (
        f"<details><summary>{len(records)} unconfirmed candidates</summary>"
        f"{_table(head, rows)}{more}</details>"
    )


def _table(head: Sequence[str], rows: Sequence[str], cls: str = "") -> str:
    th = "".join(f"<th>{h}</th>" for h in head)
    c = f' class="{cls}"' if cls else ""
    return f"<table{c}><thead><tr>{th}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def _condition_table(conditions: pd.DataFrame, defect_names: Mapping[int, str]) -> str:
    if not len(conditions):
        return '<p class="muted">No element condition rows.</p>'
    recs = conditions.to_dict("records")
    is_el = [_missing(r["aashto_defect"]) for r in recs]
    children: dict[str, list[dict]] = {}
    orphans: list[dict] = []
    element_ids = {str(r["element_id"]) for r, e in zip(recs, is_el, strict=True) if e}
    for r, e in zip(recs, is_el, strict=True):
        if not e:
            eid = str(r["element_id"])
            (children.setdefault(eid, []) if eid in element_ids else orphans).append(r)
    has_note = "note" in conditions.columns and any(not _missing(r.get("note")) for r in recs)

    def row(r: dict, defect: bool) -> str:
        total, unit = _num(r["total_quantity"]), r["unit"]
        if defect:
            num = int(r["aashto_defect"])
            en = str(num)
            name = defect_names.get(num) or AASHTO_DEFECTS.get(num, "defect")
        else:
            en = "—" if _missing(r["aashto_element"]) else str(int(r["aashto_element"]))
            name = r["element_name"] or r["element_id"]
        cells = [
            f"<td>{text(en)}</td>",
            f"<td>{text(name)}</td>",
            f'<td class="n">{_fmt_q(total, unit)}</td>',
            f"<td>{'' if _missing(unit) else text(unit)}</td>",
        ]
        for k in range(1, 5):
            q = _num(r[f"cs{k}_quantity"])
            pct = q / total * 100 if total > 0 and not math.isnan(q) else math.nan
            p = "—" if math.isnan(pct) else f"{pct:.1f} %"
            cells.append(f'<td class="n">{_fmt_q(q, unit)}<small>{p}</small></td>')
        cells.append(f'<td class="n">{int(_num(r["defect_count"]) or 0)}</td>')
        if has_note:
            note = r.get("note")
            cells.append(f"<td>{'' if _missing(note) else text(note)}</td>")
        return f'<tr class="{"defect" if defect else "element"}">{"".join(cells)}</tr>'

    rows = []
    for r, e in zip(recs, is_el, strict=True):
        if e:
            rows.append(row(r, False))
            kids = children.get(str(r["element_id"]), [])
            rows += [row(c, True) for c in sorted(kids, key=lambda c: int(c["aashto_defect"]))]
    rows += [row(r, True) for r in orphans]
    head = ["EN / defect", "Element", "Total qty", "Unit", "CS1", "CS2", "CS3", "CS4", "Defects"]
    if has_note:
        head.append("Note")
    return _table(head, rows)


def _status_counts(cubes: pd.DataFrame) -> dict[str, int]:
    s = cubes["status"].astype(str).str.lower()
    return {k: int((s == k).sum()) for k in ("grown", "new", "unchanged", "baseline")}


def _growth_section(cubes: pd.DataFrame, previous_date: str | None) -> str:
    counts = _status_counts(cubes)
    if previous_date is None:
        if counts["grown"] + counts["new"] + counts["unchanged"] == 0:
            return (
                '<p class="muted">Baseline inspection: no previous inspection to compare '
                f"with ({counts['baseline']} defects recorded as baseline).</p>"
            )
        previous_date = "the previous inspection"
    parts = [
        f'<p class="counts"><span><b>{counts["grown"]}</b> grown</span>'
        f"<span><b>{counts['new']}</b> new</span>"
        f"<span><b>{counts['unchanged']}</b> unchanged</span>"
        f'<span class="muted">since {text(previous_date)}</span></p>'
    ]
    recs = cubes.to_dict("records")
    grown = [r for r in recs if str(r["status"]).lower() == "grown"]
    if grown:
        rows = []
        for r in sorted(grown, key=lambda r: str(r["defect_uid"])):
            rows.append(
                "<tr>"
                f"<td>{text(r['defect_uid'])}</td><td>{text(r['component'])}</td>"
                f"<td>{text(_defect_label(r))}</td><td>{_cs_badge(r['condition_state'])}</td>"
                f'<td class="n">{fmt_num(r.get("length_m"), 2)}</td>'
                f'<td class="n">{fmt_num(r.get("length_change_m"), 2, signed=True)}</td>'
                f'<td class="n">{fmt_num(r.get("max_width_mm"), 2)}</td>'
                f'<td class="n">{fmt_num(r.get("max_width_change_mm"), 2, signed=True)}</td>'
                f'<td class="n">{fmt_num(r.get("area_m2"), 4)}</td>'
                f'<td class="n">{fmt_num(r.get("area_change_m2"), 4, signed=True)}</td>'
                f"<td>{text(r.get('general_comments') or '')}</td></tr>"
            )
        head = [
            "Defect",
            "Component",
            "AASHTO defect",
            "CS",
            "Length (m)",
            "Δ length (m)",
            "Max width (mm)",
            "Δ width (mm)",
            "Area (m²)",
            "Δ area (m²)",
            "Comment",
        ]
        parts.append("<h3>Grown defects</h3>" + _table(head, rows))
    new = [r for r in recs if str(r["status"]).lower() == "new"]
    if new:
        rows = [
            "<tr>"
            f"<td>{text(r['defect_uid'])}</td><td>{text(r['component'])}</td>"
            f"<td>{text(_defect_label(r))}</td><td>{_cs_badge(r['condition_state'])}</td>"
            f'<td class="n">{fmt_num(r.get("length_m"), 2)}</td>'
            f'<td class="n">{fmt_num(r.get("max_width_mm"), 2)}</td>'
            f'<td class="n">{fmt_num(r.get("area_m2"), 4)}</td></tr>'
            for r in sorted(new, key=lambda r: str(r["defect_uid"]))
        ]
        head = ["Defect", "Component", "AASHTO defect", "CS", "Length (m)", "Max width (mm)"]
        parts.append("<h3>New defects</h3>" + _table([*head, "Area (m²)"], rows))
    return "".join(parts)


def _worst_section(cubes: pd.DataFrame, thumbnails: Mapping[str, Path], n: int) -> str:
    worst = worst_defects(cubes, n=n)
    if not len(worst):
        return '<p class="muted">No defects recorded.</p>'
    cards = []
    for r in worst.to_dict("records"):
        uid = str(r["defect_uid"])
        img = ""
        path = thumbnails.get(uid)
        if path is not None:
            uri = _thumb_uri(Path(path))
            if uri is None:
                log.warning("report: thumbnail of %s not readable: %s", uid, path)
                img = f'<p class="muted">Image not readable: {text(Path(path).name)}</p>'
            else:
                img = f'<img src="{uri}" alt="{text("Defect " + uid)}">'
        measures = [
            f"length {fmt_num(r.get('length_m'), 2)} m",
            f"max width {fmt_num(r.get('max_width_mm'), 2)} mm"
            if not math.isnan(_num(r.get("max_width_mm")))
            else "",
            f"area {fmt_num(r.get('area_m2'), 4)} m²",
        ]
        basis = r.get("condition_basis")
        photo = r.get("original_image")
        cards.append(
            '<div class="card">'
            f"{img}<h3>{_cs_badge(r['condition_state'])} {text(uid)}</h3>"
            f"<p>{text(r['component'])} · {text(_defect_label(r))} · "
            f"{text(str(r['status']))}</p>"
            f"<p>{text(', '.join(m for m in measures if m))}</p>"
            + (f"<p>{text(r['general_comments'])}</p>" if r.get("general_comments") else "")
            + (f'<p class="muted">{text(basis)}</p>' if not _missing(basis) else "")
            + (f'<p class="muted">Photo: {text(photo)}</p>' if not _missing(photo) else "")
            + "</div>"
        )
    return f'<div class="cards">{"".join(cards)}</div>'


def _all_defects(cubes: pd.DataFrame) -> str:
    if not len(cubes):
        return ""
    rows = [
        "<tr>"
        f"<td>{text(r['defect_uid'])}</td><td>{text(r['component'])}</td>"
        f"<td>{text(_defect_label(r))}</td><td>{_cs_badge(r['condition_state'])}</td>"
        f"<td>{text(r['status'])}</td>"
        f'<td class="n">{fmt_num(r.get("length_m"), 2)}</td>'
        f'<td class="n">{fmt_num(r.get("max_width_mm"), 2)}</td>'
        f'<td class="n">{fmt_num(r.get("area_m2"), 4)}</td>'
        f'<td class="n">{_fmt_q(r.get("quantity"), r.get("quantity_unit"))} '
        f"{'' if _missing(r.get('quantity_unit')) else text(r.get('quantity_unit'))}</td></tr>"
        for r in sorted(cubes.to_dict("records"), key=lambda r: str(r["defect_uid"]))
    ]
    head = ["Defect", "Component", "AASHTO defect", "CS", "Status", "Length (m)"]
    head += ["Max width (mm)", "Area (m²)", "Quantity"]
    return f"<details><summary>All {len(rows)} defects</summary>{_table(head, rows)}</details>"


def _crs_line(cubes: pd.DataFrame) -> tuple[str, str]:
    epsg = 0
    if "epsg" in cubes.columns and len(cubes):
        codes = pd.to_numeric(cubes["epsg"], errors="coerce").fillna(0).astype(int)
        codes = codes[codes > 0]
        if len(codes):
            epsg = int(codes.mode().iloc[0])
    if not epsg:
        return "local frame only (no CRS)", ""
    crs = f"EPSG:{epsg}"
    try:
        import pyproj

        crs += f" ({pyproj.CRS.from_epsg(epsg).name})"
    except Exception:  # an unknown code still prints the number
        log.debug("report: no name for EPSG:%s", epsg)
    where = ""
    if {"lat_deg", "lon_deg"} <= set(cubes.columns):
        lat = pd.to_numeric(cubes["lat_deg"], errors="coerce").dropna()
        lon = pd.to_numeric(cubes["lon_deg"], errors="coerce").dropna()
        if len(lat) and len(lon):
            la, lo = float(lat.mean()), float(lon.mean())
            where = (
                f"{abs(la):.6f}° {'N' if la >= 0 else 'S'}, {abs(lo):.6f}° "
                f"{'E' if lo >= 0 else 'W'} (WGS 84, mean of the defects)"
            )
    return crs, where


def write_report(
    out_path: str | os.PathLike[str],
    *,
    bridge_id: str,
    inspection_date: str,
    cubes: pd.DataFrame,
    conditions: pd.DataFrame,
    previous_date: str | None = None,
    thumbnails: Mapping[str, str | os.PathLike[str]] | None = None,
    viewer_href: str | None = None,
    files: Mapping[str, str] | None = None,
    max_worst: int = 12,
    candidates: pd.DataFrame | None = None,
    no_bridge: str | None = None,
    bridge_name: str | None = None,
) -> Path:
    """Write the inspection summary of one inspection as a self-contained HTML file.

    Parameters
    ----------
    out_path : path-like
        The ``.html`` file (written atomically; folders are created).
    bridge_id, inspection_date : str
        Shown in the header.
    cubes : DataFrame
        ``damage_cubes.parquet`` of the inspection (at least
        :data:`REPORT_CUBES_REQUIRED`).
    conditions : DataFrame
        ``element_conditions.parquet`` (at least :data:`CONDITIONS_REQUIRED`).
    previous_date : str, optional
        The inspection compared against; by default the cubes'
        ``previous_inspection_date``. None and only ``baseline`` rows: a baseline.
    thumbnails : mapping of defect_uid to path, optional
        An image per defect (e.g. its ``defect_masks/overlays/<photo>.jpg`` or a
        :func:`make_thumbnail` crop); shown, shrunk to 360 px and re-encoded as JPEG,
        on the worst defects' cards. An unreadable file is named on its card.
    viewer_href : str, optional
        Relative link to the viewer page (e.g. ``"viewer.html"``).
    files : mapping of label to relative href, optional
        Export files to link (``{"Damage cubes (CSV)": "../damage_cubes/damage_cubes.csv"}``).
    max_worst : int, default 12
        Number of worst defects shown with a card.
    candidates : DataFrame, optional
        The mapped defects' candidates: detections the photos did not confirm,
        listed as unconfirmed and kept out of every count and condition state.
    no_bridge : str, optional
        Why the element stage found no bridge in the flight: said at the top of the page,
        which then explains the empty record.
    bridge_name : str, optional
        The bridge's name, for the page's title (the bridge id without it); the header
        still shows the bridge id.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ValueError
        A missing column, or a link that is not relative (``https:``, ``javascript:``,
        ``//host``): the page links only to files of the inspection folder.
    """
    require_columns(cubes, REPORT_CUBES_REQUIRED, "cubes")
    require_columns(conditions, CONDITIONS_REQUIRED, "conditions")
    if max_worst < 0:
        raise ValueError(f"max_worst must be >= 0, got {max_worst}")
    links = []
    if viewer_href is not None:
        links.append(("3-D viewer (damage cubes on the point cloud)", relative_href(viewer_href)))
    links += [(label, relative_href(href)) for label, href in (files or {}).items()]

    if previous_date is None and "previous_inspection_date" in cubes.columns:
        prev = sorted({str(v) for v in cubes["previous_inspection_date"] if not _missing(v)})
        previous_date = ", ".join(prev) if prev else None
    thumbs = {str(k): Path(v) for k, v in (thumbnails or {}).items()}
    meta = _meta(bridge_id, inspection_date, previous_date, cubes, candidates, no_bridge)
    meta_rows = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in meta)
    page = _page(
        title=text(f"Bridge {bridge_name or bridge_id}: inspection {inspection_date}"),
        meta_rows=meta_rows,
        alert=_no_bridge_alert(no_bridge),
        conditions=_condition_table(conditions, _defect_names(cubes)),
        growth=_growth_section(cubes, previous_date),
        worst=f"{_worst_section(cubes, thumbs, max_worst)}\n{_all_defects(cubes)}",
        candidates=_candidates_section(candidates),
        links=_links_html(links),
    )
    path = write_text_atomic(out_path, page)
    log.info("report %s: %d defects, %d condition rows", path, len(cubes), len(conditions))
    return path


def _defect_names(cubes: pd.DataFrame) -> dict[int, str]:
    """AASHTO defect number -> the name the cubes give it (where they give one)."""
    defect_names: dict[int, str] = {}
    if "aashto_defect_name" in cubes.columns:
        for num, name in zip(cubes["aashto_defect"], cubes["aashto_defect_name"], strict=True):
            if not _missing(num) and not _missing(name):
                defect_names[int(num)] = str(name)
    return defect_names


def _meta(
    bridge_id: str,
    inspection_date: str,
    previous_date: str | None,
    cubes: pd.DataFrame,
    candidates: pd.DataFrame | None,
    no_bridge: str | None,
) -> list[tuple[str, str]]:
    """The header table's rows, (label, HTML): bridge, dates, CRS, location, counts."""
    crs, where = _crs_line(cubes)
    cs = pd.to_numeric(cubes["condition_state"], errors="coerce")
    types = [cube_type(r) for r in cubes.to_dict("records")]
    by_type = ", ".join(f"{types.count(t)} {t}" for t in ("crack", "spall", "other") if t in types)
    unassigned = (
        int((cubes["element_id"].astype(str).isin(["", "nan", "None"])).sum())
        if "element_id" in cubes.columns
        else 0
    )
    meta = [
        ("Bridge", text(bridge_id)),
        ("Inspection date", text(inspection_date)),
        ("Previous inspection", text(previous_date) if previous_date else "none (baseline)"),
        ("Coordinate reference", text(crs)),
    ]
    if where:
        meta.append(("Location", text(where)))
    meta.append(
        (
            "Defects",
            f"{len(cubes)}"
            + (f" ({text(by_type)})" if by_type else "")
            + (f"; {unassigned} not on an element" if unassigned else ""),
        )
    )
    if candidates is not None:
        meta.append(
            (
                "Unconfirmed candidates",
                f"{len(candidates)} (not in the record: too few of the photos that see "
                "the spot show them, or they lie on no bridge element; listed below)",
            )
        )
    meta.append(
        (
            "By condition state",
            " ".join(f"{_cs_badge(k)} {int((cs == k).sum())}" for k in (1, 2, 3, 4)),
        )
    )
    if no_bridge:
        meta.insert(4, ("Bridge elements", f"none: {text(no_bridge)}"))
    return meta


def _no_bridge_alert(no_bridge: str | None) -> str:
    """The warning at the top of the page when the element stage found no bridge."""
    if not no_bridge:
        return ""
    return (
        f'<p class="alert" id="no-bridge"><b>No bridge found in this flight.</b> '
        f"{text(no_bridge)}. The inspection has no damage cubes and no condition states; "
        "what the detector marked is listed under the unconfirmed candidates. Check that "
        "the upload is of a bridge and that the flight looked under the deck, or name the "
        f"elements in the bridge's {BRIDGE_RECIPE_FILE}.</p>"
    )


def _links_html(links: Sequence[tuple[str, str]]) -> str:
    """The list of links to the viewer and the export files (hrefs already checked)."""
    if not links:
        return '<p class="muted">No links given.</p>'
    return (
        "<ul>"
        + "".join(f'<li><a href="{h}">{text(label)}</a></li>' for label, h in links)
        + "</ul>"
    )


def _page(
    *,
    title: str,
    meta_rows: str,
    alert: str,
    conditions: str,
    growth: str,
    worst: str,
    candidates: str,
    links: str,
) -> str:
    """The whole HTML page around its sections (each already HTML)."""
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{_CSP}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="bridge_pipeline.report">
<title>{title}</title>
<style>{_CSS}</style>
</head>
<body>
<header>
<h1>{title}</h1>
<table class="meta">{meta_rows}</table>
{alert}
</header>
<section id="conditions">
<h2>Element condition record</h2>
<p class="muted">National Bridge Elements: quantity in each condition state (CS1 Good, CS2 Fair,
CS3 Poor, CS4 Severe; AASHTO Manual for Bridge Element Inspection). Element-defect rows are
indented under their element.</p>
{conditions}
</section>
<section id="growth">
<h2>Growth since the last inspection</h2>
{growth}
</section>
<section id="worst">
<h2>Worst defects</h2>
<p class="muted">Highest condition state first, then widest crack, largest area, longest.</p>
{worst}
</section>
<section id="candidates">
<h2>Unconfirmed candidates</h2>
<p class="muted">Detections that too few of the photos seeing their spot at adequate
resolution show, or that lie on no bridge element ({_MAPPING.summary.as_posix()} states the
rule; each row says why). They are not defects of the record: not in the damage cubes, the
condition states or the exports. Review them in the photos.</p>
{candidates}
</section>
<section id="links">
<h2>Viewer and export files</h2>
{links}
</section>
<footer>Written by bridge_pipeline.report from the damage cubes and the element condition
record of this inspection. Quantities and states are as computed from the photos; an
inspector should review them.</footer>
</body>
</html>
"""
