"""Checks that a damage record is plausible for a concrete bridge (pure, no dagster).

Each check looks at the record as a whole and says, in one line an inspector can act
on, what is implausible about it. They flag a record to review; none changes it:

- ``defects_on_elements``: at least half the defects lie on a bridge element. A record
  whose defects lie on no element comes from a cloud with no elements labelled
  (``element_labels`` not run) or from a flight with no bridge in it.
- ``crack_widths_plausible``: at most 5 % of the cracks read wider than
  :data:`MAX_CRACK_WIDTH_MM` (beyond any crack the AASHTO condition states describe: a
  joint, a spall's edge, a seam, or not concrete) or narrower than half the resolution
  across the crack their width was read at (a width finer than the photos can show).
- ``defect_density_plausible``: no element carries more separate defects than
  :data:`MAX_DEFECTS_PER_UNIT` per m2 of its area (decks, slabs, walls) or per m of its
  length (girders, caps). Cracks closer than about 0.3-0.7 m are map or pattern cracking,
  which the record keeps as one area defect; hundreds of separate cracks on a few square
  metres are texture, formwork marks or staining read as cracks.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pandas as pd

from bridge_pipeline.core.layout import BRIDGE_RECIPE_FILE, ElementsLayout

__all__ = ["MAX_CRACK_WIDTH_MM", "MAX_DEFECTS_PER_UNIT", "Finding", "check_record"]

MAX_CRACK_WIDTH_MM = 25.0
MIN_ON_ELEMENTS = 0.5
MAX_IMPLAUSIBLE_WIDTHS = 0.05
MAX_DEFECTS_PER_UNIT = 2.0  # separate defects per m2 (area elements) or per m (linear ones)


@dataclasses.dataclass(frozen=True)
class Finding:
    name: str
    passed: bool
    description: str
    metadata: dict[str, Any]


def _on_element(cubes: pd.DataFrame) -> Finding:
    n = len(cubes)
    ids = cubes["element_id"].astype(str).str.strip() if n else pd.Series([], dtype=str)
    on = int((~ids.isin(["", "nan", "None"])).sum()) if n else 0
    share = on / n if n else 1.0
    passed = share >= MIN_ON_ELEMENTS
    text = (
        f"{on} of {n} defects lie on a bridge element ({100 * share:.0f} %)"
        if n
        else "no defects in the record"
    )
    if not passed:
        text += (
            f"; the others are on no element: run {ElementsLayout.stage} (or add "
            f"{BRIDGE_RECIPE_FILE}), and check that the flight shows a bridge"
        )
    return Finding("defects_on_elements", passed, text, {"on_element": on, "defects": n})


def _widths(cubes: pd.DataFrame, mapped: pd.DataFrame | None) -> Finding:
    # the Table 5.1 "cracking" box marks a crack's cube
    cracks = cubes[cubes["cracking"].fillna(False).astype(bool)] if len(cubes) else cubes
    res: dict[str, float] = {}
    if mapped is not None and len(mapped) and "width_gsd_mm" in mapped.columns:
        res = dict(zip(mapped["defect_key"], mapped["width_gsd_mm"], strict=True))
    wide = fine = 0
    for r in cracks.itertuples():
        w = float(r.max_width_mm)
        if not math.isfinite(w):
            continue
        if w > MAX_CRACK_WIDTH_MM:
            wide += 1
        g = float(res.get(r.defect_key, math.nan))
        if math.isfinite(g) and w < 0.5 * g:
            fine += 1
    n = len(cracks)
    bad = wide + fine
    share = bad / n if n else 0.0
    passed = share <= MAX_IMPLAUSIBLE_WIDTHS
    text = (
        f"{wide} of {n} cracks read wider than {MAX_CRACK_WIDTH_MM:.0f} mm and {fine} narrower "
        "than half the resolution their width was read at"
    )
    if not passed:
        text += (
            " (more than 5 %): such widths are joints, seams, spall edges or texture, or "
            "claim more than the photos show; review them before the condition states"
        )
    return Finding(
        "crack_widths_plausible",
        passed,
        text,
        {"cracks": n, "wider_than_max": wide, "finer_than_resolution": fine},
    )


def _density(cubes: pd.DataFrame, elements: pd.DataFrame | None) -> Finding:
    """Separate defects per m2 (or per m) of each element they lie on."""
    dense: list[dict[str, Any]] = []
    if elements is not None and len(elements) and len(cubes):
        counts = cubes["element_id"].astype(str).value_counts()
        for e in elements.itertuples():
            n = int(counts.get(str(e.element_id), 0))
            size = float(e.quantity_metric) if pd.notna(e.quantity_metric) else math.nan
            unit = str(e.metric_unit)
            if not n or unit not in ("m2", "m") or not size > 0:
                continue
            if n / size > MAX_DEFECTS_PER_UNIT:
                dense.append(
                    {"element_id": str(e.element_id), "defects": n, "size": size, "unit": unit}
                )
    text = (
        "no element carries more than "
        f"{MAX_DEFECTS_PER_UNIT:g} separate defects per m2 of area or per m of length"
    )
    if dense:
        worst = ", ".join(
            f"{d['element_id']}: {d['defects']} on {d['size']:.1f} {d['unit']}" for d in dense[:5]
        )
        text = (
            f"{len(dense)} element(s) carry more than {MAX_DEFECTS_PER_UNIT:g} separate "
            f"defects per m2 or per m ({worst}): closer than that, cracking is map or pattern "
            "cracking, one area defect; so many separate ones are usually texture, formwork "
            "marks or stains read as cracks. Review them before the condition states"
        )
    return Finding(
        "defect_density_plausible",
        not dense,
        text,
        {"limit_per_unit": MAX_DEFECTS_PER_UNIT, "elements_over": dense},
    )


def check_record(
    cubes: pd.DataFrame,
    mapped: pd.DataFrame | None = None,
    elements: pd.DataFrame | None = None,
) -> list[Finding]:
    """The plausibility findings of one inspection's damage cubes (``mapped``: its
    ``defects3d.parquet``, for the resolution each crack's width was read at;
    ``elements``: its element table, for each element's area or length)."""
    return [_on_element(cubes), _widths(cubes, mapped), _density(cubes, elements)]
